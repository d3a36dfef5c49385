# Contact-detection kernels: brute force, and a multi-level cell grid (the linked cell is the
# one-level case of the hierarchical grid).
#
# Data layout of a built grid (all arrays owned by the Python class in pydpm/detection.py):
#   sx    (n, 4) f8   particles sorted by global cell key: x, y, z, reach (z = 0 in 2D)
#   sidx  (n,)   i4   original index of each sorted particle
#   cstart(C+1,) i8   first sorted particle of each cell; the cells of all levels are numbered
#                     consecutively, level l owning cells cell0[l] .. cell0[l+1]-1, and inside a
#                     level a cell (cx, cy, cz) is cell0[l] + (cz * ny + cy) * nx + cx, so a row of
#                     cells along x is one contiguous run of sorted particles.
#   lp0   (L+1,) i8   first sorted particle of each level (levels are contiguous as well)
#   org, w (L, 3) f8, nc (L, 3) i8: origin, cell width and cell count of each level per axis
#   maxr  (L,)   f8   largest reach stored on each level
# Periodic axes: coordinates lie in [lo, hi); separations use the nearest image (the Python
# layer guarantees that box length >= 2 * largest reach sum, so the nearest image is the only
# one within reach). A periodic axis with fewer than 3 cells is enumerated without wrapping (all
# its cells are mutual neighbours), so no cell pair is ever visited twice.
from libc.math cimport floor
from libc.stdlib cimport malloc, realloc, free
from libc.string cimport memcpy
from cython.parallel cimport prange

import numpy as np


cdef struct PairBuf:
    int* i
    int* j
    int* im          # image code (ix+1) + 3 (iy+1) + 9 (iz+1), expanded to (P, 3) at the end
    Py_ssize_t n
    Py_ssize_t cap
    int err


cdef struct Box:
    double L[3]      # box length on periodic axes, 0 elsewhere
    double half[3]   # L/2 on periodic axes, +huge elsewhere


DEF UNKNOWN = 127    # image shift along an axis not known from the cell walk: use nearest image


cdef int buf_init(PairBuf* b, Py_ssize_t cap) noexcept nogil:
    if cap < 1024:
        cap = 1024
    b.n = 0
    b.cap = cap
    b.err = 0
    b.i = <int*> malloc(cap * sizeof(int))
    b.j = <int*> malloc(cap * sizeof(int))
    b.im = <int*> malloc(cap * sizeof(int))
    if b.i == NULL or b.j == NULL or b.im == NULL:
        b.err = 1
        return -1
    return 0


cdef void buf_free(PairBuf* b) noexcept nogil:
    free(b.i)
    free(b.j)
    free(b.im)
    b.i = NULL
    b.j = NULL
    b.im = NULL


cdef int buf_reserve(PairBuf* b, Py_ssize_t extra) noexcept nogil:
    # make room for `extra` more candidates (the scans store every candidate, then advance
    # the count only for hits: branch-free)
    cdef Py_ssize_t cap = b.cap
    if b.n + extra <= cap:
        return 0
    while cap < b.n + extra:
        cap *= 2
    cdef int* ni = <int*> realloc(b.i, cap * sizeof(int))
    if ni == NULL:
        b.err = 1
        return -1
    b.i = ni
    cdef int* nj = <int*> realloc(b.j, cap * sizeof(int))
    if nj == NULL:
        b.err = 1
        return -1
    b.j = nj
    cdef int* nim = <int*> realloc(b.im, cap * sizeof(int))
    if nim == NULL:
        b.err = 1
        return -1
    b.im = nim
    b.cap = cap
    return 0


cdef inline void scan_shifted(const double* p, int oi, const double* sx, const int* sidx,
                              Py_ssize_t b0, Py_ssize_t b1, double ox, double oy, double oz,
                              int code, PairBuf* b) noexcept nogil:
    # Candidates sx[b0:b1] against p whose image is known: displacement p + o - q.
    if b1 <= b0 or buf_reserve(b, b1 - b0) != 0:
        return
    cdef double px = p[0] + ox, py = p[1] + oy, pz = p[2] + oz, pr = p[3]
    cdef double dx, dy, dz, rs
    cdef int* bi = b.i
    cdef int* bj = b.j
    cdef int* bm = b.im
    cdef Py_ssize_t n = b.n, k
    cdef const double* q
    for k in range(b0, b1):
        q = sx + 4 * k
        dx = px - q[0]
        dy = py - q[1]
        dz = pz - q[2]
        rs = pr + q[3]
        bi[n] = oi
        bj[n] = sidx[k]
        bm[n] = code
        n += (dx * dx + dy * dy + dz * dz < rs * rs)
    b.n = n


cdef inline void scan_nearest(const double* p, int oi, const double* sx, const int* sidx,
                              Py_ssize_t b0, Py_ssize_t b1, const Box* bx,
                              PairBuf* b) noexcept nogil:
    # Candidates sx[b0:b1] against p, nearest image on every periodic axis.
    if b1 <= b0 or buf_reserve(b, b1 - b0) != 0:
        return
    cdef double dx, dy, dz, rs
    cdef int ix, iy, iz
    cdef int* bi = b.i
    cdef int* bj = b.j
    cdef int* bm = b.im
    cdef Py_ssize_t n = b.n, k
    cdef const double* q
    for k in range(b0, b1):
        q = sx + 4 * k
        dx = p[0] - q[0]
        dy = p[1] - q[1]
        dz = p[2] - q[2]
        rs = p[3] + q[3]
        ix = 1
        iy = 1
        iz = 1
        if dx > bx.half[0]:
            dx -= bx.L[0]
            ix = 0
        elif dx < -bx.half[0]:
            dx += bx.L[0]
            ix = 2
        if dy > bx.half[1]:
            dy -= bx.L[1]
            iy = 0
        elif dy < -bx.half[1]:
            dy += bx.L[1]
            iy = 2
        if dz > bx.half[2]:
            dz -= bx.L[2]
            iz = 0
        elif dz < -bx.half[2]:
            dz += bx.L[2]
            iz = 2
        bi[n] = oi
        bj[n] = sidx[k]
        bm[n] = ix + 3 * iy + 9 * iz
        n += (dx * dx + dy * dy + dz * dz < rs * rs)
    b.n = n


cdef inline void scan(const double* p, int oi, const double* sx, const int* sidx,
                      Py_ssize_t b0, Py_ssize_t b1, int kx, int ky, int kz, const Box* bx,
                      PairBuf* b) noexcept nogil:
    # k = image shift of the scanned cells per axis (q + k L is near p), or UNKNOWN
    if kx == UNKNOWN or ky == UNKNOWN or kz == UNKNOWN:
        scan_nearest(p, oi, sx, sidx, b0, b1, bx, b)
    else:
        scan_shifted(p, oi, sx, sidx, b0, b1, -kx * bx.L[0], -ky * bx.L[1], -kz * bx.L[2],
                     (1 - kx) + 3 * (1 - ky) + 9 * (1 - kz), b)


cdef inline Py_ssize_t floor_idx(double v) noexcept nogil:
    return <Py_ssize_t> floor(v)


cdef inline int segments(Py_ssize_t lo, Py_ssize_t hi, Py_ssize_t n, int mode,
                         Py_ssize_t* seg) noexcept nogil:
    # Cell index range [lo, hi] on an axis of n cells -> up to two runs seg[3s], seg[3s+1]
    # (inclusive) with image shift seg[3s+2].
    # mode 0: open axis (clamp, shift 0); 1: periodic with n >= 3 (wrap, known shift);
    # 2: periodic with n < 3 (every cell neighbours every other: all cells, shift UNKNOWN).
    cdef Py_ssize_t cnt, a, k0
    if mode == 2:
        # (a clamped range would miss the wrapped-around cells; for [c-1, c+1] of the own
        # level this is the same as clamping)
        seg[0] = 0
        seg[1] = n - 1
        seg[2] = UNKNOWN
        return 1
    if mode == 0:
        if lo < 0:
            lo = 0
        if hi > n - 1:
            hi = n - 1
        if lo > hi:
            return 0
        seg[0] = lo
        seg[1] = hi
        seg[2] = 0
        return 1
    cnt = hi - lo + 1
    if cnt > n:
        seg[0] = 0
        seg[1] = n - 1
        seg[2] = UNKNOWN
        return 1
    a = lo % n
    if a < 0:
        a += n
    k0 = (lo - a) // n
    if k0 < -1 or k0 > 0:
        k0 = UNKNOWN
    seg[0] = a
    if a + cnt - 1 < n:
        seg[1] = a + cnt - 1
        seg[2] = k0
        return 1
    seg[1] = n - 1
    seg[2] = k0
    seg[3] = 0
    seg[4] = a + cnt - 1 - n
    seg[5] = k0 + 1 if k0 != UNKNOWN else UNKNOWN
    return 2


cdef inline Py_ssize_t neighbour(Py_ssize_t c, int o, Py_ssize_t n, int mode,
                                 int* shift) noexcept nogil:
    cdef Py_ssize_t t = c + o
    shift[0] = 0
    if mode == 1:
        if t < 0:
            t += n
            shift[0] = -1
        elif t >= n:
            t -= n
            shift[0] = 1
        return t
    if mode == 2:
        shift[0] = UNKNOWN
    if t < 0 or t >= n:
        return -1
    return t


cdef inline void query_level(const double* p, int oi, double reach_q, int lev,
                             const double* sx, const int* sidx, const long long* cstart,
                             const long long* cell0, const long long* nc, const double* org,
                             const double* w, const double* maxr, const int* mode, int dim,
                             const Box* bx, PairBuf* b) noexcept nogil:
    # All particles of level `lev` within reach of point p (reach reach_q): scan the box of
    # cells covered by p +- (reach_q + maxr[lev]), row by row along x.
    cdef double R = (reach_q + maxr[lev]) * (1.0 + 1e-12) + 1e-300
    cdef Py_ssize_t sxg[6]
    cdef Py_ssize_t syg[6]
    cdef Py_ssize_t szg[6]
    cdef int nsx, nsy, nsz, a, s, t
    cdef Py_ssize_t lo, hi, cy, cz, row, base
    cdef Py_ssize_t nx = nc[3 * lev], ny = nc[3 * lev + 1], nz = nc[3 * lev + 2]
    base = cell0[lev]
    lo = floor_idx((p[0] - R - org[3 * lev]) / w[3 * lev])
    hi = floor_idx((p[0] + R - org[3 * lev]) / w[3 * lev])
    nsx = segments(lo, hi, nx, mode[3 * lev], sxg)
    if nsx == 0:
        return
    lo = floor_idx((p[1] - R - org[3 * lev + 1]) / w[3 * lev + 1])
    hi = floor_idx((p[1] + R - org[3 * lev + 1]) / w[3 * lev + 1])
    nsy = segments(lo, hi, ny, mode[3 * lev + 1], syg)
    if nsy == 0:
        return
    if dim == 2:
        nsz = 1
        szg[0] = 0
        szg[1] = 0
        szg[2] = 0
    else:
        lo = floor_idx((p[2] - R - org[3 * lev + 2]) / w[3 * lev + 2])
        hi = floor_idx((p[2] + R - org[3 * lev + 2]) / w[3 * lev + 2])
        nsz = segments(lo, hi, nz, mode[3 * lev + 2], szg)
        if nsz == 0:
            return
    for a in range(nsz):
        for cz in range(szg[3 * a], szg[3 * a + 1] + 1):
            for s in range(nsy):
                for cy in range(syg[3 * s], syg[3 * s + 1] + 1):
                    row = base + (cz * ny + cy) * nx
                    for t in range(nsx):
                        scan(p, oi, sx, sidx, cstart[row + sxg[3 * t]],
                             cstart[row + sxg[3 * t + 1] + 1], <int> sxg[3 * t + 2],
                             <int> syg[3 * s + 2], <int> szg[3 * a + 2], bx, b)


cdef void own_level(int lev, const double* sx, const int* sidx, const long long* cstart,
                    const long long* cell0, const long long* nc, const int* mode, int dim,
                    const Box* bx, PairBuf* b) noexcept nogil:
    # Pairs within one level: own cell (later particles only) plus the forward half of the
    # neighbour cells: (+1,0,0), the row (-1..1, +1, 0) and, in 3D, the rows (-1..1, -1..1, +1).
    # Adjacent cells need no nearest-image test when an axis has >= 3 cells: a separation
    # below the cell width cannot come from the other image (box >= 3 cells).
    own_rows(lev, 0, nc[3 * lev + 1] * nc[3 * lev + 2], sx, sidx, cstart, cell0, nc, mode, dim,
             bx, b)


cdef void own_rows(int lev, Py_ssize_t r0, Py_ssize_t r1, const double* sx, const int* sidx,
                   const long long* cstart, const long long* cell0, const long long* nc,
                   const int* mode, int dim, const Box* bx, PairBuf* b) noexcept nogil:
    # own_level for the rows r0 <= cz * ny + cy < r1 of cells along x (in the same order:
    # the rows' pairs in turn are the whole level's)
    cdef Py_ssize_t nx = nc[3 * lev], ny = nc[3 * lev + 1], nz = nc[3 * lev + 2]
    cdef int mx = mode[3 * lev], my = mode[3 * lev + 1], mz = mode[3 * lev + 2]
    cdef Py_ssize_t base = cell0[lev]
    cdef Py_ssize_t cx, cy, cz, c, a0, a1, k, ty, tz, row, t1, rr
    cdef Py_ssize_t sxg[6]
    cdef int nsx, t, oy, oz, kx, ky, kz
    cdef int ownk = UNKNOWN if (mx == 2 or my == 2 or mz == 2) else 0
    for rr in range(r0, r1):
        cz = rr // ny
        cy = rr - cz * ny
        row = base + rr * nx
        for cx in range(nx):
            c = row + cx
            a0 = cstart[c]
            a1 = cstart[c + 1]
            if a0 == a1:
                continue
            # own cell
            for k in range(a0, a1):
                scan(sx + 4 * k, sidx[k], sx, sidx, k + 1, a1, ownk, ownk, ownk, bx, b)
            # (+1, 0, 0)
            t1 = neighbour(cx, 1, nx, mx, &kx)
            if t1 >= 0:
                ky = UNKNOWN if my == 2 else 0
                kz = UNKNOWN if mz == 2 else 0
                for k in range(a0, a1):
                    scan(sx + 4 * k, sidx[k], sx, sidx, cstart[row + t1],
                         cstart[row + t1 + 1], kx, ky, kz, bx, b)
            nsx = segments(cx - 1, cx + 1, nx, mx, sxg)
            # forward rows: (oy, oz) = (1, 0), and in 3D (-1, 1), (0, 1), (1, 1)
            for oz in range(0, 2 if dim == 3 else 1):
                tz = neighbour(cz, oz, nz, mz, &kz)
                if tz < 0:
                    continue
                for oy in range(-1, 2):
                    if oz == 0 and oy != 1:
                        continue
                    ty = neighbour(cy, oy, ny, my, &ky)
                    if ty < 0:
                        continue
                    t1 = base + (tz * ny + ty) * nx
                    for t in range(nsx):
                        for k in range(a0, a1):
                            scan(sx + 4 * k, sidx[k], sx, sidx, cstart[t1 + sxg[3 * t]],
                                 cstart[t1 + sxg[3 * t + 1] + 1], <int> sxg[3 * t + 2],
                                 ky, kz, bx, b)


cdef void box_init(Box* bx, const double* L, const unsigned char* periodic, int dim) noexcept nogil:
    cdef int a
    for a in range(3):
        if periodic[a] and (a < 2 or dim == 3):
            bx.L[a] = L[a]
            bx.half[a] = 0.5 * L[a]
        else:
            bx.L[a] = 0.0
            bx.half[a] = 1e308


cdef class PairBuffer:
    """A C pair buffer kept between calls (no page faults from fresh allocations)."""
    cdef PairBuf b

    def __cinit__(self, Py_ssize_t capacity=1024):
        buf_init(&self.b, capacity)
        if self.b.err:
            buf_free(&self.b)
            raise MemoryError("detection: cannot allocate the pair buffer")

    def __dealloc__(self):
        buf_free(&self.b)

    @property
    def capacity(self):
        return self.b.cap


cdef PairBuf* take_buffer(PairBuffer pb, PairBuf* local, Py_ssize_t cap):
    # the caller's persistent buffer if given (emptied), else a fresh local one
    if pb is not None:
        pb.b.n = 0
        pb.b.err = 0
        return &pb.b
    buf_init(local, cap)
    return local


cdef object finish_buffer(PairBuffer pb, PairBuf* b):
    cdef int err = b.err
    out = None
    if not err:
        out = buf_to_numpy(b)
    if pb is None:
        buf_free(b)
    if err:
        raise MemoryError("detection: cannot grow the pair buffer")
    return out


def summarize(const double[:, ::1] pos, const double[::1] reach, double[::1] out):
    """One pass over the input: out = (min x, y, z, max x, y, z, min reach, max reach).

    Returns the number of non-finite positions and the number of non-finite reaches.
    """
    cdef Py_ssize_t bad[2]
    if out.shape[0] < 8:
        raise ValueError("summarize: out needs 8 values")
    with nogil:
        summarize_range(pos, reach, 0, pos.shape[0], &out[0], bad)
    return bad[0], bad[1]


cdef object buf_to_numpy(PairBuf* b):
    cdef Py_ssize_t n = b.n, k
    cdef int code
    i = np.empty(n, dtype=np.int32)
    j = np.empty(n, dtype=np.int32)
    im = np.empty((n, 3), dtype=np.int8)
    cdef int[::1] vi = i
    cdef int[::1] vj = j
    cdef signed char[:, ::1] vim = im
    if n > 0:
        memcpy(&vi[0], b.i, n * sizeof(int))
        memcpy(&vj[0], b.j, n * sizeof(int))
        with nogil:
            for k in range(n):
                code = b.im[k]
                vim[k, 0] = <signed char> (code % 3 - 1)
                vim[k, 1] = <signed char> ((code // 3) % 3 - 1)
                vim[k, 2] = <signed char> (code // 9 - 1)
    return i, j, im


# --------------------------------------------------------------------------------------------
# Grid build


def classify(const double[:, ::1] pos, const double[::1] reach, const double[::1] sizes,
             int[::1] level, long long[::1] count, double[::1] maxr, double[:, ::1] bounds,
             int dim):
    """Assign each particle the lowest level whose cell size >= its interaction diameter.

    Also returns per-level counts and largest reach (in `count`, `maxr`) and the data bounds
    `bounds[0] = min`, `bounds[1] = max` per axis. sizes must be increasing with
    sizes[-1] >= 2 * max(reach); a particle above every size goes to the top level.
    """
    cdef Py_ssize_t n = pos.shape[0], i
    cdef int L = sizes.shape[0], l, a
    cdef double d
    with nogil:
        for l in range(L):
            count[l] = 0
            maxr[l] = 0.0
        for a in range(3):
            bounds[0, a] = 1e308
            bounds[1, a] = -1e308
        for i in range(n):
            d = 2.0 * reach[i]
            l = 0
            while l < L - 1 and sizes[l] < d:
                l += 1
            level[i] = l
            count[l] += 1
            if reach[i] > maxr[l]:
                maxr[l] = reach[i]
            for a in range(dim):
                if pos[i, a] < bounds[0, a]:
                    bounds[0, a] = pos[i, a]
                if pos[i, a] > bounds[1, a]:
                    bounds[1, a] = pos[i, a]


def bin_sort(const double[:, ::1] pos, const double[::1] reach, const int[::1] level,
             const long long[::1] cell0, const long long[:, ::1] nc, const double[:, ::1] org,
             const double[:, ::1] w, long long[::1] key, long long[::1] cstart,
             double[:, ::1] sx, int[::1] sidx, int dim, int index_offset):
    """Counting sort of the particles by global cell key.

    Fills cstart (C+1), the sorted particle data sx (n, 4) and the original indices
    sidx (= index_offset + input row). key (n,) is work space.
    """
    cdef Py_ssize_t n = pos.shape[0], C = cstart.shape[0] - 1, i, c, dst
    cdef Py_ssize_t ci[3]
    cdef int l, a
    with nogil:
        for c in range(C + 1):
            cstart[c] = 0
        for i in range(n):
            l = level[i]
            for a in range(3):
                if a < dim:
                    ci[a] = floor_idx((pos[i, a] - org[l, a]) / w[l, a])
                    if ci[a] < 0:
                        ci[a] = 0
                    elif ci[a] >= nc[l, a]:
                        ci[a] = nc[l, a] - 1
                else:
                    ci[a] = 0
            c = cell0[l] + (ci[2] * nc[l, 1] + ci[1]) * nc[l, 0] + ci[0]
            key[i] = c
            cstart[c] += 1
        for c in range(1, C):
            cstart[c] += cstart[c - 1]
        cstart[C] = n
        for i in range(n - 1, -1, -1):
            c = key[i]
            cstart[c] -= 1
            dst = cstart[c]
            sx[dst, 0] = pos[i, 0]
            sx[dst, 1] = pos[i, 1]
            sx[dst, 2] = pos[i, 2] if dim == 3 else 0.0
            sx[dst, 3] = reach[i]
            sidx[dst] = <int> (i + index_offset)


# ---- threaded forms of the build passes (threads >= 1): the same results


cdef void summarize_range(const double[:, ::1] pos, const double[::1] reach, Py_ssize_t i0,
                          Py_ssize_t i1, double* out, Py_ssize_t* bad) noexcept nogil:
    cdef Py_ssize_t i, badp = 0, badr = 0
    cdef int a
    cdef double v
    cdef double o[8]
    for a in range(3):
        o[a] = 1e308
        o[3 + a] = -1e308
    o[6] = 1e308
    o[7] = -1e308
    for i in range(i0, i1):
        for a in range(3):
            v = pos[i, a]
            if not (v - v == 0.0):
                badp += 1
            if v < o[a]:
                o[a] = v
            if v > o[3 + a]:
                o[3 + a] = v
        v = reach[i]
        if not (v - v == 0.0):
            badr += 1
        if v < o[6]:
            o[6] = v
        if v > o[7]:
            o[7] = v
    for a in range(8):
        out[a] = o[a]
    bad[0] = badp
    bad[1] = badr


def summarize_threaded(const double[:, ::1] pos, const double[::1] reach, double[::1] out,
                       int threads):
    """summarize with OpenMP threads: the same result (minima, maxima and counts)."""
    cdef Py_ssize_t n = pos.shape[0], badp = 0, badr = 0
    cdef int nch = 4 * threads, ch, a
    part = np.empty((nch, 8))
    bads = np.zeros((nch, 2), np.intp)
    cdef double[:, ::1] vp = part
    cdef Py_ssize_t[:, ::1] vb = bads
    with nogil:
        for ch in prange(nch, schedule="dynamic", chunksize=1, num_threads=threads):
            summarize_range(pos, reach, (n * ch) // nch, (n * (ch + 1)) // nch, &vp[ch, 0],
                            &vb[ch, 0])
        for a in range(3):
            out[a] = 1e308
            out[3 + a] = -1e308
        out[6] = 1e308
        out[7] = -1e308
        for ch in range(nch):
            badp += vb[ch, 0]
            badr += vb[ch, 1]
            for a in range(3):
                if vp[ch, a] < out[a]:
                    out[a] = vp[ch, a]
                if vp[ch, 3 + a] > out[3 + a]:
                    out[3 + a] = vp[ch, 3 + a]
            if vp[ch, 6] < out[6]:
                out[6] = vp[ch, 6]
            if vp[ch, 7] > out[7]:
                out[7] = vp[ch, 7]
    return badp, badr


cdef void classify_range(const double[:, ::1] pos, const double[::1] reach,
                         const double[::1] sizes, int[::1] level, Py_ssize_t i0, Py_ssize_t i1,
                         long long* count, double* maxr, double* bounds, int dim) noexcept nogil:
    # classify for rows i0..i1: level[i]; this range's counts, largest reach and bounds
    cdef Py_ssize_t i
    cdef int L = sizes.shape[0], l, a
    cdef double d
    cdef long long cnt[32]
    cdef double mr[32]
    cdef double bd[6]
    for l in range(L):
        cnt[l] = 0
        mr[l] = 0.0
    for a in range(3):
        bd[a] = 1e308
        bd[3 + a] = -1e308
    for i in range(i0, i1):
        d = 2.0 * reach[i]
        l = 0
        while l < L - 1 and sizes[l] < d:
            l += 1
        level[i] = l
        cnt[l] += 1
        if reach[i] > mr[l]:
            mr[l] = reach[i]
        for a in range(dim):
            if pos[i, a] < bd[a]:
                bd[a] = pos[i, a]
            if pos[i, a] > bd[3 + a]:
                bd[3 + a] = pos[i, a]
    for l in range(L):
        count[l] = cnt[l]
        maxr[l] = mr[l]
    for a in range(6):
        bounds[a] = bd[a]


def classify_threaded(const double[:, ::1] pos, const double[::1] reach,
                      const double[::1] sizes, int[::1] level, long long[::1] count,
                      double[::1] maxr, double[:, ::1] bounds, int dim, int threads):
    """classify with OpenMP threads (at most 32 levels): the same result."""
    cdef Py_ssize_t n = pos.shape[0]
    cdef int L = sizes.shape[0], nch = 4 * threads, ch, l, a
    if L > 32:
        raise ValueError("at most 32 levels")
    pc = np.zeros((nch, L), np.int64)
    pm = np.zeros((nch, L))
    pb = np.zeros((nch, 6))
    cdef long long[:, ::1] vc = pc
    cdef double[:, ::1] vm = pm, vb = pb
    with nogil:
        for ch in prange(nch, schedule="dynamic", chunksize=1, num_threads=threads):
            classify_range(pos, reach, sizes, level, (n * ch) // nch, (n * (ch + 1)) // nch,
                           &vc[ch, 0], &vm[ch, 0], &vb[ch, 0], dim)
        for l in range(L):
            count[l] = 0
            maxr[l] = 0.0
        for a in range(3):
            bounds[0, a] = 1e308
            bounds[1, a] = -1e308
        for ch in range(nch):
            for l in range(L):
                count[l] += vc[ch, l]
                if vm[ch, l] > maxr[l]:
                    maxr[l] = vm[ch, l]
            for a in range(dim):
                if vb[ch, a] < bounds[0, a]:
                    bounds[0, a] = vb[ch, a]
                if vb[ch, 3 + a] > bounds[1, a]:
                    bounds[1, a] = vb[ch, 3 + a]


def bin_sort_threaded(const double[:, ::1] pos, const double[::1] reach, const int[::1] level,
                      const long long[::1] cell0, const long long[:, ::1] nc,
                      const double[:, ::1] org, const double[:, ::1] w, long long[::1] key,
                      long long[::1] cstart, double[:, ::1] sx, int[::1] sidx, int dim,
                      int index_offset, int threads, long long[::1] fill):
    """bin_sort with OpenMP threads: the same sort (particles of a cell in input order).

    Keys in parallel; then each thread counts, and later places, the particles of its own
    range of cells (reading every key, writing only its cells). fill (C,) is work space.
    """
    cdef Py_ssize_t n = pos.shape[0], C = cstart.shape[0] - 1, i, c, acc, v
    cdef int t, nt = threads
    cdef Py_ssize_t* cut = <Py_ssize_t*> malloc((nt + 1) * sizeof(Py_ssize_t))
    if cut == NULL:
        raise MemoryError("detection: cannot allocate the cell cuts")
    with nogil:
        for i in prange(n, schedule="static", num_threads=threads):
            key[i] = cell_key(pos, i, level[i], cell0, nc, org, w, dim)
        for t in prange(nt, schedule="static", chunksize=1, num_threads=threads):
            count_cells(&key[0], n, (C * t) // nt, (C * (t + 1)) // nt, &cstart[0])
        acc = 0
        for c in range(C):
            v = cstart[c]
            cstart[c] = acc
            acc = acc + v
        cstart[C] = n
        # cut the cells where the particles before them reach t n / nt
        cut[0] = 0
        c = 0
        for t in range(1, nt):
            while c < C and cstart[c] < (n * t) // nt:
                c = c + 1
            cut[t] = c
        cut[nt] = C
        for t in prange(nt, schedule="static", chunksize=1, num_threads=threads):
            place_cells(pos, reach, &key[0], n, cut[t], cut[t + 1], &cstart[0], &fill[0], sx,
                        sidx, dim, index_offset)
    free(cut)


cdef inline Py_ssize_t cell_key(const double[:, ::1] pos, Py_ssize_t i, int l,
                                const long long[::1] cell0, const long long[:, ::1] nc,
                                const double[:, ::1] org, const double[:, ::1] w,
                                int dim) noexcept nogil:
    # bin_sort's global cell key of particle i on level l
    cdef Py_ssize_t ci[3]
    cdef int a
    for a in range(3):
        if a < dim:
            ci[a] = floor_idx((pos[i, a] - org[l, a]) / w[l, a])
            if ci[a] < 0:
                ci[a] = 0
            elif ci[a] >= nc[l, a]:
                ci[a] = nc[l, a] - 1
        else:
            ci[a] = 0
    return cell0[l] + (ci[2] * nc[l, 1] + ci[1]) * nc[l, 0] + ci[0]


cdef void count_cells(const long long* key, Py_ssize_t n, Py_ssize_t c0, Py_ssize_t c1,
                      long long* cnt) noexcept nogil:
    cdef Py_ssize_t i, c
    for c in range(c0, c1):
        cnt[c] = 0
    for i in range(n):
        c = key[i]
        if c0 <= c < c1:
            cnt[c] += 1


cdef void place_cells(const double[:, ::1] pos, const double[::1] reach, const long long* key,
                      Py_ssize_t n, Py_ssize_t c0, Py_ssize_t c1, const long long* cstart,
                      long long* fill, double[:, ::1] sx, int[::1] sidx, int dim,
                      int index_offset) noexcept nogil:
    cdef Py_ssize_t i, c, dst
    for c in range(c0, c1):
        fill[c] = cstart[c]
    for i in range(n):
        c = key[i]
        if c0 <= c < c1:
            dst = fill[c]
            fill[c] = dst + 1
            sx[dst, 0] = pos[i, 0]
            sx[dst, 1] = pos[i, 1]
            sx[dst, 2] = pos[i, 2] if dim == 3 else 0.0
            sx[dst, 3] = reach[i]
            sidx[dst] = <int> (i + index_offset)


def _modes(const long long[:, ::1] nc, const unsigned char[::1] periodic, int dim):
    # 0 open axis, 1 periodic with >= 3 cells (wrap), 2 periodic with < 3 cells
    L = nc.shape[0]
    mode = np.zeros((L, 3), dtype=np.int32)
    for l in range(L):
        for a in range(dim):
            if periodic[a]:
                mode[l, a] = 1 if nc[l, a] >= 3 else 2
    return mode


def grid_pairs(const double[:, ::1] sx, const int[::1] sidx, const long long[::1] cstart,
               const long long[::1] lp0, const long long[::1] cell0, const long long[:, ::1] nc,
               const double[:, ::1] org, const double[:, ::1] w, const double[::1] maxr,
               const double[::1] L, const unsigned char[::1] periodic, int dim, int bottom_up,
               PairBuffer buffer=None):
    """All pairs of a built grid: own-level half-shell plus cross-level range queries.

    Cross-level: top-down (bottom_up=0) lets each particle scan every finer level, bottom-up
    every coarser level; each pair of different levels is thus visited once.
    Returns (i int32 (P,), j int32 (P,), image int8 (P, 3)) with i, j original indices and
    |x_i - x_j + image L| < reach_i + reach_j.
    """
    cdef int nlev = lp0.shape[0] - 1, l, k
    cdef Py_ssize_t p
    cdef Box bx
    cdef PairBuf local
    cdef int[:, ::1] mode = _modes(nc, periodic, dim)
    if sx.shape[0] == 0:
        return buf_to_numpy_empty()
    cdef PairBuf* b = take_buffer(buffer, &local, 4 * sx.shape[0])
    with nogil:
        box_init(&bx, &L[0], &periodic[0], dim)
        if b.err == 0:
            for l in range(nlev):
                if lp0[l + 1] == lp0[l]:
                    continue
                own_level(l, &sx[0, 0], &sidx[0], &cstart[0], &cell0[0], &nc[0, 0],
                          &mode[0, 0], dim, &bx, b)
                for p in range(lp0[l], lp0[l + 1]):
                    for k in range(nlev):
                        if lp0[k + 1] == lp0[k]:
                            continue
                        if (bottom_up == 0 and k < l) or (bottom_up != 0 and k > l):
                            query_level(&sx[p, 0], sidx[p], sx[p, 3], k, &sx[0, 0], &sidx[0],
                                        &cstart[0], &cell0[0], &nc[0, 0], &org[0, 0],
                                        &w[0, 0], &maxr[0], &mode[0, 0], dim, &bx, b)
    return finish_buffer(buffer, b)


# --------------------------------------------------------------------------------------------
# Threaded pair search: the serial search cut into work items (runs of cell rows of a level's
# own-level sweep, runs of sorted particles of its cross-level queries), each into its own
# buffer, concatenated in item order. The items follow the serial order, so the pair list is
# the serial one whatever the thread count and the cuts.


cdef struct Item:
    int kind             # 0: own-level rows [a0, a1) of level lev; 1: cross-level queries of
    int lev              #    the sorted particles [a0, a1) (all of level lev)
    Py_ssize_t a0
    Py_ssize_t a1


cdef class PairBuffers:
    """C pair buffers kept between calls, one per work item of the threaded pair search."""
    cdef PairBuf* b
    cdef int nb

    def __cinit__(self):
        self.b = NULL
        self.nb = 0

    cdef int reserve(self, int nb) except -1:
        cdef int k
        cdef PairBuf* nbp
        if nb <= self.nb:
            return 0
        nbp = <PairBuf*> realloc(self.b, nb * sizeof(PairBuf))
        if nbp == NULL:
            raise MemoryError("detection: cannot allocate the pair buffers")
        self.b = nbp
        for k in range(self.nb, nb):
            buf_init(&self.b[k], 1024)
            if self.b[k].err:
                buf_free(&self.b[k])
                self.nb = k
                raise MemoryError("detection: cannot allocate the pair buffers")
        self.nb = nb
        return 0

    def __dealloc__(self):
        cdef int k
        for k in range(self.nb):
            buf_free(&self.b[k])
        free(self.b)

    @property
    def buffers(self):
        """Number of buffers held (the most work items of a call so far)."""
        return self.nb


cdef inline void run_item(const Item* it, int nlev, int bottom_up, const double* sx,
                          const int* sidx, const long long* cstart, const long long* lp0,
                          const long long* cell0, const long long* nc, const double* org,
                          const double* w, const double* maxr, const int* mode, int dim,
                          const Box* bx, PairBuf* shared) noexcept nogil:
    # (into a copy of the buffer's header on this thread's stack: the headers of the items
    # share cache lines, and the scans update the count once per run of cells)
    cdef Py_ssize_t p
    cdef int k, l = it.lev
    cdef PairBuf b = shared[0]
    b.n = 0
    b.err = 0
    if it.kind == 0:
        own_rows(l, it.a0, it.a1, sx, sidx, cstart, cell0, nc, mode, dim, bx, &b)
    else:
        for p in range(it.a0, it.a1):
            for k in range(nlev):
                if lp0[k + 1] == lp0[k]:
                    continue
                if (bottom_up == 0 and k < l) or (bottom_up != 0 and k > l):
                    query_level(sx + 4 * p, sidx[p], sx[4 * p + 3], k, sx, sidx, cstart,
                                cell0, nc, org, w, maxr, mode, dim, bx, &b)
    shared[0] = b


def grid_pairs_threaded(const double[:, ::1] sx, const int[::1] sidx,
                        const long long[::1] cstart, const long long[::1] lp0,
                        const long long[::1] cell0, const long long[:, ::1] nc,
                        const double[:, ::1] org, const double[:, ::1] w,
                        const double[::1] maxr, const double[::1] L,
                        const unsigned char[::1] periodic, int dim, int bottom_up, int threads,
                        PairBuffers buffers):
    """grid_pairs with OpenMP threads (threads >= 1): the same pairs in the same order.

    The search is cut into work items in the serial order (runs of cell rows of each level's
    own-level sweep, then runs of its particles' cross-level queries), run in parallel
    (dynamic schedule), each into its own buffer of `buffers`, and the buffers are copied in
    item order into the output (in parallel).
    """
    cdef int nlev = lp0.shape[0] - 1, l, k, nit = 0, cross, cap
    cdef Py_ssize_t n = sx.shape[0], T, Tq, acc, start, rr, R, nx, base, p0, p1, tot, off, q
    cdef Py_ssize_t m
    cdef int it, err = 0, code
    cdef Box bx
    cdef int[:, ::1] mode = _modes(nc, periodic, dim)
    if n == 0:
        return buf_to_numpy_empty()
    if threads < 1:
        raise ValueError("threads must be >= 1")
    T = max(512, n // (16 * threads))
    Tq = max(128, T // 4)
    cap = 2 * nlev + 4 + <int> (n // T + 1) + <int> (n // Tq + 1)
    cdef Item* items = <Item*> malloc(cap * sizeof(Item))
    cdef Py_ssize_t* offs = <Py_ssize_t*> malloc((cap + 1) * sizeof(Py_ssize_t))
    if items == NULL or offs == NULL:
        free(items)
        free(offs)
        raise MemoryError("detection: cannot allocate the work items")
    try:
        with nogil:
            box_init(&bx, &L[0], &periodic[0], dim)
            for l in range(nlev):
                if lp0[l + 1] == lp0[l]:
                    continue
                nx = nc[l, 0]
                R = nc[l, 1] * nc[l, 2]
                base = cell0[l]
                acc = 0
                start = 0
                for rr in range(R):
                    acc = acc + cstart[base + (rr + 1) * nx] - cstart[base + rr * nx]
                    if acc >= T:
                        items[nit].kind = 0
                        items[nit].lev = l
                        items[nit].a0 = start
                        items[nit].a1 = rr + 1
                        nit += 1
                        start = rr + 1
                        acc = 0
                if acc > 0:
                    items[nit].kind = 0
                    items[nit].lev = l
                    items[nit].a0 = start
                    items[nit].a1 = R
                    nit += 1
                cross = 0
                for k in range(nlev):
                    if lp0[k + 1] > lp0[k] and ((bottom_up == 0 and k < l) or
                                                (bottom_up != 0 and k > l)):
                        cross = 1
                if cross:
                    p0 = lp0[l]
                    while p0 < lp0[l + 1]:
                        p1 = min(p0 + Tq, lp0[l + 1])
                        items[nit].kind = 1
                        items[nit].lev = l
                        items[nit].a0 = p0
                        items[nit].a1 = p1
                        nit += 1
                        p0 = p1
        buffers.reserve(nit)
        with nogil:
            for it in prange(nit, schedule="dynamic", chunksize=1, num_threads=threads):
                run_item(&items[it], nlev, bottom_up, &sx[0, 0], &sidx[0], &cstart[0],
                         &lp0[0], &cell0[0], &nc[0, 0], &org[0, 0], &w[0, 0], &maxr[0],
                         &mode[0, 0], dim, &bx, &buffers.b[it])
            tot = 0
            for it in range(nit):
                offs[it] = tot
                tot = tot + buffers.b[it].n
                if buffers.b[it].err:
                    err = 1
        if err:
            raise MemoryError("detection: cannot grow the pair buffer")
        i = np.empty(tot, dtype=np.int32)
        j = np.empty(tot, dtype=np.int32)
        im = np.empty((tot, 3), dtype=np.int8)
        if tot == 0:
            return i, j, im
        out_pairs(buffers.b, offs, nit, i, j, im, threads)
        return i, j, im
    finally:
        free(items)
        free(offs)


cdef void out_pairs(PairBuf* bufs, const Py_ssize_t* offs, int nit, int[::1] vi, int[::1] vj,
                    signed char[:, ::1] vim, int threads):
    # copy the buffers into the output at offs (in parallel), expanding the image codes
    cdef int it, code
    cdef Py_ssize_t k, off, m
    cdef int* pi = &vi[0]
    cdef int* pj = &vj[0]
    cdef signed char* pm = &vim[0, 0]
    cdef PairBuf* b
    with nogil:
        for it in prange(nit, schedule="dynamic", chunksize=1, num_threads=threads):
            b = &bufs[it]
            off = offs[it]
            m = b.n
            if m > 0:
                memcpy(pi + off, b.i, m * sizeof(int))
                memcpy(pj + off, b.j, m * sizeof(int))
                for k in range(m):
                    code = b.im[k]
                    pm[3 * (off + k)] = <signed char> (code % 3 - 1)
                    pm[3 * (off + k) + 1] = <signed char> ((code // 3) % 3 - 1)
                    pm[3 * (off + k) + 2] = <signed char> (code // 9 - 1)


def grid_query(const double[:, ::1] qpos, const double[::1] qreach, int first_index,
               const double[:, ::1] sx, const int[::1] sidx, const long long[::1] cstart,
               const long long[::1] lp0, const long long[::1] cell0, const long long[:, ::1] nc,
               const double[:, ::1] org, const double[:, ::1] w, const double[::1] maxr,
               const double[::1] L, const unsigned char[::1] periodic, int dim):
    """Pairs between query particles (index first_index + row) and every particle of a grid."""
    cdef int nlev = lp0.shape[0] - 1, k
    cdef Py_ssize_t q, m = qpos.shape[0]
    cdef double p[4]
    cdef Box bx
    cdef PairBuf b
    cdef int[:, ::1] mode = _modes(nc, periodic, dim)
    if m == 0 or sx.shape[0] == 0:
        return buf_to_numpy_empty()
    with nogil:
        box_init(&bx, &L[0], &periodic[0], dim)
        buf_init(&b, 16 * m)
        if b.err == 0:
            for q in range(m):
                p[0] = qpos[q, 0]
                p[1] = qpos[q, 1]
                p[2] = qpos[q, 2] if dim == 3 else 0.0
                p[3] = qreach[q]
                for k in range(nlev):
                    if lp0[k + 1] == lp0[k]:
                        continue
                    query_level(p, <int> (first_index + q), qreach[q], k, &sx[0, 0], &sidx[0],
                                &cstart[0], &cell0[0], &nc[0, 0], &org[0, 0], &w[0, 0],
                                &maxr[0], &mode[0, 0], dim, &bx, &b)
    if b.err:
        buf_free(&b)
        raise MemoryError("detection: cannot grow the pair buffer")
    out = buf_to_numpy(&b)
    buf_free(&b)
    return out


def buf_to_numpy_empty():
    return (np.empty(0, dtype=np.int32), np.empty(0, dtype=np.int32),
            np.empty((0, 3), dtype=np.int8))


# --------------------------------------------------------------------------------------------
# Brute force (the oracle)


def _packed(const double[:, ::1] pos, const double[::1] reach, int dim):
    cdef Py_ssize_t n = pos.shape[0], a
    out = np.empty((n, 4), dtype=np.float64)
    cdef double[:, ::1] o = out
    with nogil:
        for a in range(n):
            o[a, 0] = pos[a, 0]
            o[a, 1] = pos[a, 1]
            o[a, 2] = pos[a, 2] if dim == 3 else 0.0
            o[a, 3] = reach[a]
    return out


def brute_pairs(const double[:, ::1] pos, const double[::1] reach, const double[::1] L,
                const unsigned char[::1] periodic, int dim):
    """O(n^2) oracle: every pair a < c of one set, nearest image on periodic axes."""
    cdef Py_ssize_t n = pos.shape[0], a
    cdef Box bx
    cdef PairBuf b
    if n == 0:
        return buf_to_numpy_empty()
    cdef double[:, ::1] sb = _packed(pos, reach, dim)
    cdef int[::1] ib = np.arange(n, dtype=np.int32)
    with nogil:
        box_init(&bx, &L[0], &periodic[0], dim)
        buf_init(&b, 4 * n)
        if b.err == 0:
            for a in range(n):
                scan_nearest(&sb[a, 0], <int> a, &sb[0, 0], &ib[0], a + 1, n, &bx, &b)
    if b.err:
        buf_free(&b)
        raise MemoryError("detection: cannot grow the pair buffer")
    out = buf_to_numpy(&b)
    buf_free(&b)
    return out


def brute_cross(const double[:, ::1] apos, const double[::1] areach, int a_offset,
                const double[:, ::1] bpos, const double[::1] breach, int b_offset,
                const double[::1] L, const unsigned char[::1] periodic, int dim):
    """O(n m) oracle between two disjoint sets (indices a_offset + row, b_offset + row)."""
    cdef Py_ssize_t n = apos.shape[0], m = bpos.shape[0], a
    cdef Box bx
    cdef PairBuf b
    if n == 0 or m == 0:
        return buf_to_numpy_empty()
    cdef double[:, ::1] sa = _packed(apos, areach, dim)
    cdef double[:, ::1] sb = _packed(bpos, breach, dim)
    cdef int[::1] ib = np.arange(b_offset, b_offset + m, dtype=np.int32)
    with nogil:
        box_init(&bx, &L[0], &periodic[0], dim)
        buf_init(&b, 4 * (n + m))
        if b.err == 0:
            for a in range(n):
                scan_nearest(&sa[a, 0], <int> (a + a_offset), &sb[0, 0], &ib[0], 0, m, &bx, &b)
    if b.err:
        buf_free(&b)
        raise MemoryError("detection: cannot grow the pair buffer")
    out = buf_to_numpy(&b)
    buf_free(&b)
    return out
