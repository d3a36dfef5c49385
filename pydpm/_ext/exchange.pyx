# Compiled kernels of the MPI rebuild exchange (pydpm/parallel/mpi.py, Parallel._exchange_fast).
#
# Python orchestrates; every pass over particles or contact lists is here:
#   classify      wrap periodic coordinates, owner cell of every owned particle, emigrants
#   near_faces    owned particles within `band` of a cut face of their cell
#   ghost_select  of those, the ones within `band` of each neighbour's cell (ordered by rank)
#   pack_rows / unpack_rows / move_rows   particle rows as bytes, one row per particle, over a
#                 list of (capacity, row bytes) uint8 views of the buffers
#   placement     where immigrants go (emigrant holes first) and which tail rows fill the rest
#   route_pairs / route_walls   history rows (key, history) of the emigrants' pairs and wall
#                 contacts, ordered by destination rank
#   renumber_pairs   the old pair list in the new indices (pairs with a vanished particle or of
#                 two ghosts dropped) plus the received rows, for the engine's index merge
#   lookup_ids    id -> new index in a small sorted set (immigrants and ghosts)
#   refresh_pack / refresh_unpack   the per-step ghost refresh with the two step flags
from libc.string cimport memcpy
from libc.math cimport floor

import numpy as np

cdef long long MASK32 = 0xFFFFFFFF


def classify(double[:, ::1] x, int n, double[::1] lo, double[::1] hi, int[::1] per,
             double[::1] cutv, int[::1] coff, int[::1] dims, int me, long long[::1] owner):
    """Wrap periodic coordinates of rows [0, n) in place (the engine's formula), write the
    owner rank of each row; returns the number of rows whose owner is not `me`."""
    cdef int i, a, k, c0, c1, o, e = 0
    cdef int cc[3]
    cdef double xa, L
    with nogil:
        for i in range(n):
            for a in range(3):
                xa = x[i, a]
                if per[a]:
                    L = hi[a] - lo[a]
                    xa = xa - floor((xa - lo[a]) / L) * L
                    if xa >= hi[a]:
                        xa = lo[a]
                    x[i, a] = xa
                c0 = coff[a]
                c1 = coff[a + 1]
                k = c0
                while k < c1 and cutv[k] <= xa:      # searchsorted(cuts, x, side="right")
                    k += 1
                cc[a] = k - c0
            o = (cc[0] * dims[1] + cc[1]) * dims[2] + cc[2]
            owner[i] = o
            if o != me:
                e += 1
    return e


def near_faces(double[:, ::1] x, int n, double[::1] blo, double[::1] bhi, int[::1] cut_axis,
               double band, int[::1] out):
    """Rows [0, n) within `band` of a face of the box [blo, bhi) on an axis that is cut
    (cut_axis[a]): their indices into out; returns their number."""
    cdef int i, a, m = 0
    cdef double d
    with nogil:
        for i in range(n):
            for a in range(3):
                if not cut_axis[a]:
                    continue
                d = x[i, a] - blo[a]
                if bhi[a] - x[i, a] < d:
                    d = bhi[a] - x[i, a]
                if d < band:
                    out[m] = i
                    m += 1
                    break
    return m


cdef inline double _axis_gap(double xa, double lo, double hi, int per, double L) noexcept nogil:
    cdef double d = lo - xa, d2, s
    cdef int t
    if xa - hi > d:
        d = xa - hi
    if d < 0.0:
        d = 0.0
    if per:
        for t in range(2):
            s = -L if t == 0 else L
            d2 = lo - xa - s
            if xa + s - hi > d2:
                d2 = xa + s - hi
            if d2 < 0.0:
                d2 = 0.0
            if d2 < d:
                d = d2
    return d


def ghost_select(double[:, ::1] x, int[::1] cand, int m, int[::1] nbr, double[:, ::1] box_lo,
                 double[:, ::1] box_hi, int[::1] per, double[::1] L, double band, int K,
                 long long[::1] counts):
    """For the candidate rows cand[:m] and each neighbour rank in nbr: rows within `band` of
    that rank's cell (minimum image on periodic axes). Returns the rows, grouped by rank in
    rank order (candidate order inside a group); counts[r] = rows for rank r."""
    cdef int t, q, r, i, a, tot = 0, c
    cdef int nn = nbr.shape[0]
    cdef double d, d2, b2 = band * band
    for r in range(K):
        counts[r] = 0
    hit = np.zeros((nn, max(m, 1)), np.uint8)
    cdef unsigned char[:, ::1] h = hit
    with nogil:
        for q in range(nn):
            r = nbr[q]
            for t in range(m):
                i = cand[t]
                d2 = 0.0
                for a in range(3):
                    d = _axis_gap(x[i, a], box_lo[r, a], box_hi[r, a], per[a], L[a])
                    d2 += d * d
                if d2 < b2:
                    h[q, t] = 1
                    counts[r] += 1
                    tot += 1
    out = np.empty(tot, np.int64)
    cdef long long[::1] o = out
    order = np.argsort(np.asarray(nbr), kind="stable").astype(np.int32)
    cdef int[::1] vo = order
    c = 0
    with nogil:
        for q in range(nn):
            for t in range(m):
                if h[vo[q], t]:
                    o[c] = cand[t]
                    c += 1
    return out


def pack_rows(list bufs, long long[::1] idx, unsigned char[:, ::1] out):
    """out[k] = the bytes of row idx[k] of every buffer, concatenated in list order."""
    cdef unsigned char[:, ::1] b
    cdef Py_ssize_t col = 0, w, k, m = idx.shape[0]
    for buf in bufs:
        b = buf
        w = b.shape[1]
        if m:
            with nogil:
                for k in range(m):
                    memcpy(&out[k, col], &b[idx[k], 0], w)
        col += w
    if col != out.shape[1]:
        raise ValueError("pack_rows: row width mismatch")


def unpack_rows(list bufs, unsigned char[:, ::1] src, long long[::1] dst):
    """Row dst[k] of every buffer = the bytes of src[k] (the layout of pack_rows)."""
    cdef unsigned char[:, ::1] b
    cdef Py_ssize_t col = 0, w, k, m = dst.shape[0]
    for buf in bufs:
        b = buf
        w = b.shape[1]
        if m:
            with nogil:
                for k in range(m):
                    memcpy(&b[dst[k], 0], &src[k, col], w)
        col += w
    if col != src.shape[1]:
        raise ValueError("unpack_rows: row width mismatch")


def move_rows(list bufs, long long[::1] src, long long[::1] dst):
    """Row dst[k] = row src[k] in every buffer (src and dst disjoint)."""
    cdef unsigned char[:, ::1] b
    cdef Py_ssize_t w, k, m = src.shape[0]
    for buf in bufs:
        b = buf
        w = b.shape[1]
        if m:
            with nogil:
                for k in range(m):
                    memcpy(&b[dst[k], 0], &b[src[k], 0], w)


def placement(long long[::1] emig, int n_old, int m):
    """Immigrants fill the emigrants' holes (emig ascending), then go after the last row; if
    fewer came than left, the last staying rows move into the remaining holes below the new
    count. Returns (imm_dst, move_src, move_dst, newpos, n_new), newpos[old] = new index of
    an old owned row (-1 for emigrants)."""
    cdef int e = emig.shape[0], k, h, t, n_new = n_old - e + m, nm = 0
    imm = np.empty(m, np.int64)
    newpos = np.arange(n_old, dtype=np.int64)
    msrc = np.empty(max(e - m, 0), np.int64)
    mdst = np.empty(max(e - m, 0), np.int64)
    cdef long long[::1] vi = imm, vp = newpos, vs = msrc, vd = mdst
    with nogil:
        for k in range(e):
            vp[emig[k]] = -1
        for k in range(m):
            vi[k] = emig[k] if k < e else n_old + (k - e)
        if m < e:
            t = n_old - 1
            for k in range(m, e):
                h = <int> emig[k]
                if h >= n_new:
                    break
                while t >= n_new and vp[t] < 0:
                    t -= 1
                # t >= n_new holds a staying row (there are as many as holes below n_new)
                vs[nm] = t
                vd[nm] = h
                vp[t] = h
                nm += 1
                t -= 1
    return imm, msrc[:nm], mdst[:nm], newpos, n_new


cdef inline int _pair_dest(const int[::1] pi, const int[::1] pj, const long long[::1] dest,
                           const long long[::1] gowner, int k, int e) noexcept nogil:
    """Destination rank of pair k's history sent with its end e (0: i, 1: j), or -1: the end
    stays, the destination holds the other end as its own ghost's owner, or both ends go to
    the same rank (sent once, with end 0)."""
    cdef int d = <int> dest[pi[k] if e == 0 else pj[k]]
    if d < 0:
        return -1
    if gowner[pj[k] if e == 0 else pi[k]] == d:
        return -1
    if e == 1 and dest[pi[k]] == d:
        return -1
    return d


def route_pairs(int[::1] pi, int[::1] pj, long long[::1] pkey, double[:, ::1] phist, int P,
                int hs, long long[::1] dest, long long[::1] gowner, int K):
    """History rows (key bits, history[hs]) of the pairs with an emigrant end (dest[end] >= 0),
    for each destination in rank order, except pairs whose other end is a ghost owned by the
    destination (it holds them). Returns (rows (R, 1 + hs) float64, counts[K])."""
    cdef int k, e, d, o, d2, r, c
    cdef int w = 1 + hs
    counts = np.zeros(K, np.int64)
    cdef long long[::1] cnt = counts
    start = np.zeros(K + 1, np.int64)
    cdef long long[::1] st = start
    with nogil:
        for k in range(P):
            for e in range(2):
                d = _pair_dest(pi, pj, dest, gowner, k, e)
                if d >= 0:
                    cnt[d] += 1
        for r in range(K):
            st[r + 1] = st[r] + cnt[r]
    rows = np.empty((st[K], w), np.float64)
    cdef double[:, ::1] out = rows
    fill = np.array(start[:K])
    cdef long long[::1] f = fill
    with nogil:
        for k in range(P):
            for e in range(2):
                d = _pair_dest(pi, pj, dest, gowner, k, e)
                if d < 0:
                    continue
                c = <int> f[d]
                f[d] += 1
                memcpy(&out[c, 0], &pkey[k], 8)
                for r in range(hs):
                    out[c, 1 + r] = phist[k, r]
    return rows, counts


def route_walls(int[::1] qp, long long[::1] qkey, double[:, ::1] qhist, int Q, int hs,
                long long[::1] dest, int K):
    """History rows (key bits, history[hs]) of the emigrants' wall contacts, by destination."""
    cdef int q, d, c, r
    counts = np.zeros(K, np.int64)
    cdef long long[::1] cnt = counts
    start = np.zeros(K + 1, np.int64)
    cdef long long[::1] st = start
    with nogil:
        for q in range(Q):
            d = <int> dest[qp[q]]
            if d >= 0:
                cnt[d] += 1
        for r in range(K):
            st[r + 1] = st[r] + cnt[r]
    rows = np.empty((st[K], 1 + hs), np.float64)
    cdef double[:, ::1] out = rows
    fill = np.array(start[:K])
    cdef long long[::1] f = fill
    with nogil:
        for q in range(Q):
            d = <int> dest[qp[q]]
            if d < 0:
                continue
            c = <int> f[d]
            f[d] += 1
            memcpy(&out[c, 0], &qkey[q], 8)
            for r in range(hs):
                out[c, 1 + r] = qhist[q, r]
    return rows, counts


def lookup_ids(long long[::1] sids, long long[::1] sidx, long long[::1] ids):
    """Index of each id in the sorted ids sids (sidx[k] is the row of sids[k]); -1 if absent."""
    cdef Py_ssize_t k, m = ids.shape[0], S = sids.shape[0], lo, hi, mid
    cdef long long v
    out = np.empty(m, np.int64)
    cdef long long[::1] o = out
    with nogil:
        for k in range(m):
            v = ids[k]
            lo = 0
            hi = S
            while lo < hi:
                mid = (lo + hi) >> 1
                if sids[mid] < v:
                    lo = mid + 1
                else:
                    hi = mid
            o[k] = sidx[lo] if (lo < S and sids[lo] == v) else -1
    return out


def renumber_pairs(int[::1] pi, int[::1] pj, long long[::1] pkey, double[:, ::1] phist, int P,
                   int hs, long long[::1] newidx, int n_new, double[:, ::1] rrows,
                   long long[::1] sids, long long[::1] sidx):
    """The old pairs with both ends present (newidx[old] >= 0) and one of them owned
    (< n_new), in the new indices, followed by the received rows (key, history) whose ends are
    found in the sorted set (sids, sidx). Orientation (lower id first) is kept. Returns
    (pi, pj, key, hist (·, max(hs, 1)))."""
    cdef int k, c = 0, r, R = rrows.shape[0], hw = hs if hs > 0 else 1
    cdef long long a, b, key
    cdef Py_ssize_t lo, hi, mid, S = sids.shape[0], t
    cdef long long ends[2]
    cdef long long found[2]
    npi = np.empty(P + R, np.int32)
    npj = np.empty(P + R, np.int32)
    nk = np.empty(P + R, np.int64)
    nh = np.zeros((P + R, hw), np.float64)
    cdef int[::1] oi = npi, oj = npj
    cdef long long[::1] ok = nk
    cdef double[:, ::1] oh = nh
    with nogil:
        for k in range(P):
            a = newidx[pi[k]]
            b = newidx[pj[k]]
            if a < 0 or b < 0 or (a >= n_new and b >= n_new):
                continue
            oi[c] = <int> a
            oj[c] = <int> b
            ok[c] = pkey[k]
            for r in range(hs):
                oh[c, r] = phist[k, r]
            c += 1
        for k in range(R):
            memcpy(&key, &rrows[k, 0], 8)
            ends[0] = key >> 32
            ends[1] = key & MASK32
            for t in range(2):
                lo = 0
                hi = S
                while lo < hi:
                    mid = (lo + hi) >> 1
                    if sids[mid] < ends[t]:
                        lo = mid + 1
                    else:
                        hi = mid
                found[t] = sidx[lo] if (lo < S and sids[lo] == ends[t]) else -1
            if found[0] < 0 or found[1] < 0 or (found[0] >= n_new and found[1] >= n_new):
                continue
            oi[c] = <int> found[0]
            oj[c] = <int> found[1]
            ok[c] = key
            for r in range(hs):
                oh[c, r] = rrows[k, 1 + r]
            c += 1
    return npi[:c], npj[:c], nk[:c], nh[:c]


def decode_keys(double[:, ::1] rows):
    """The int64 keys stored as bits in column 0 of history rows."""
    cdef Py_ssize_t k, m = rows.shape[0]
    out = np.empty(m, np.int64)
    cdef long long[::1] o = out
    with nogil:
        for k in range(m):
            memcpy(&o[k], &rows[k, 0], 8)
    return out


def refresh_pack(double[:, ::1] x, double[:, ::1] v, double[:, ::1] w, double[:, ::1] vd,
                 double[:, ::1] wd, long long[::1] idx, long long[::1] counts, int me,
                 double f0, double f1, double[::1] out, int nf=2):
    """Per destination rank in order: the two step flags (nf = 2; none if nf = 0), then 15
    numbers per ghost row (position, velocity, angular velocity, the dashpots' vd, wd); no
    segment for `me`."""
    cdef int K = counts.shape[0], r, a
    cdef Py_ssize_t c = 0, k = 0, t, i
    with nogil:
        for r in range(K):
            if r == me:
                continue
            if nf:
                out[c] = f0
                out[c + 1] = f1
                c += 2
            for t in range(counts[r]):
                i = idx[k]
                k += 1
                for a in range(3):
                    out[c + a] = x[i, a]
                    out[c + 3 + a] = v[i, a]
                    out[c + 6 + a] = w[i, a]
                    out[c + 9 + a] = vd[i, a]
                    out[c + 12 + a] = wd[i, a]
                c += 15


def refresh_flags(double[::1] buf, long long[::1] counts, int me, double[::1] flags):
    """flags = max(flags, the flags of every segment of a received refresh buffer)."""
    cdef int K = counts.shape[0], r
    cdef Py_ssize_t c = 0
    for r in range(K):
        if r == me:
            continue
        if buf[c] > flags[0]:
            flags[0] = buf[c]
        if buf[c + 1] > flags[1]:
            flags[1] = buf[c + 1]
        c += 2 + 15 * counts[r]


def refresh_unpack(double[::1] buf, long long[::1] counts, int me, int n0,
                   double[:, ::1] x, double[:, ::1] v, double[:, ::1] w, double[:, ::1] vd,
                   double[:, ::1] wd, int nf=2):
    """Write the ghosts' 15 numbers into rows n0, n0 + 1, ... (segments in rank order, each
    after nf flag slots)."""
    cdef int K = counts.shape[0], r, a
    cdef Py_ssize_t c = 0, i = n0, t
    with nogil:
        for r in range(K):
            if r == me:
                continue
            c += nf
            for t in range(counts[r]):
                for a in range(3):
                    x[i, a] = buf[c + a]
                    v[i, a] = buf[c + 3 + a]
                    w[i, a] = buf[c + 6 + a]
                    vd[i, a] = buf[c + 9 + a]
                    wd[i, a] = buf[c + 12 + a]
                c += 15
                i += 1
