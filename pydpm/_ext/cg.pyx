"""Coarse-graining kernels: scatter point and line (segment) contributions onto a regular grid.

Conventions (shared with ``pydpm/cg/fields.py``):

* The grid lives in the *resolved* subspace, given by ``dims`` (axis indices, length d = 1..3),
  with ``gn[k]`` points from ``gmin[k]`` spaced ``gh[k]``; grid points are numbered in C order
  (the last resolved axis fastest).
* ``ftype``: 0 Gaussian (standard deviation ``width``, cut off at ``cutoff`` = 3 widths),
  1 Lucy, 2 Heaviside, 3 linear (cone). ``norm`` is the full normalisation constant, including
  the division by the lengths of the averaged directions, so that the scattered weight is
  ``norm * shape(|u|)``, ``u`` the distance vector in the resolved subspace.
* Point items add ``val[p, k] * phi(r - x_p)`` to ``out[g, k]``; with ``want_grad`` also
  ``val[p, k] * d phi / d r_j`` to ``grad[g, k, j]`` (regular part of the gradient).
* Line items add ``val[q, k] * I(r)``, ``I(r) = int_0^1 phi(r - a_q + s (a_q - b_q)) ds`` (the
  function along the segment from ``a_q`` to ``b_q``), computed in closed form: polynomial
  functions through antiderivatives of ``(h^2 + t^2)^(k/2)``, the Gaussian through ``erf``.
  The gradient of ``I`` includes the jump terms where the segment crosses the cutoff sphere
  (nonzero for the truncated Gaussian and Heaviside), so ``(a - b) . grad I = phi(r - b) -
  phi(r - a)`` holds exactly off the cutoff spheres.

Cost: every item visits only the grid points inside its cutoff box (segment bounding box
grown by the cutoff), so the work is items times points within reach.
"""
from libc.math cimport sqrt, exp, log, erf, erfc, ceil, floor, fabs, nearbyint, M_PI
from libc.string cimport memset

cdef enum:
    GAUSS = 0
    LUCY = 1
    HEAVISIDE = 2
    LINEAR = 3

cdef inline double shape(int f, double r2, double c, double w) noexcept nogil:
    """Unnormalised function of the squared distance, r2 < c^2 assumed."""
    cdef double x
    if f == GAUSS:
        return exp(-0.5 * r2 / (w * w))
    elif f == LUCY:
        x = sqrt(r2) / c
        return 1.0 + x * x * (-6.0 + x * (8.0 - 3.0 * x))
    elif f == HEAVISIDE:
        return 1.0
    else:
        return 1.0 - sqrt(r2) / c


cdef inline double dshape_over_r(int f, double r2, double c, double w) noexcept nogil:
    """phi'(r)/r of the unnormalised function (regular part), r2 < c^2 assumed."""
    cdef double r
    if f == GAUSS:
        return -exp(-0.5 * r2 / (w * w)) / (w * w)
    elif f == LUCY:
        r = sqrt(r2)
        return (-12.0 + r * (24.0 - 12.0 * r / c) / c) / (c * c)
    elif f == HEAVISIDE:
        return 0.0
    else:
        r = sqrt(r2)
        if r == 0.0:
            return 0.0
        return -1.0 / (c * r)


cdef inline double asinh_diff(double ta, double tb, double Ra, double Rb, double h2) noexcept nogil:
    """asinh(tb/h) - asinh(ta/h) with one logarithm, free of cancellation (Ra = sqrt(h2+ta^2))."""
    if ta >= 0.0:
        return log((tb + Rb) / (ta + Ra))
    if tb <= 0.0:
        return log((Ra - ta) / (Rb - tb))
    return log((tb + Rb) * (Ra - ta) / h2)


cdef inline void antider(int f, double t, double R, double h2, double c,
                         double* F, double* A) noexcept nogil:
    """Antiderivatives at t of shape(R) (F) and of phi'(R)/R (A), R = sqrt(h2 + t^2), for the
    polynomial kinds, without their asinh(t/h) terms (added once by the caller through
    ``asinh_coef``)."""
    cdef double t2, J0, J1, J2, J3, J4
    t2 = t * t
    J0 = t
    J2 = h2 * t + t * t2 / 3.0
    if f == HEAVISIDE:
        F[0] = J0
        A[0] = 0.0
        return
    J1 = 0.5 * t * R
    if f == LINEAR:
        F[0] = J0 - J1 / c
        A[0] = 0.0
        return
    # Lucy
    J3 = 0.25 * t * R * R * R + 0.375 * h2 * t * R
    J4 = h2 * h2 * t + (2.0 / 3.0) * h2 * t * t2 + 0.2 * t2 * t2 * t
    F[0] = J0 - 6.0 * J2 / (c * c) + 8.0 * J3 / (c * c * c) - 3.0 * J4 / (c * c * c * c)
    A[0] = (-12.0 * J0 + 24.0 * J1 / c - 12.0 * J2 / (c * c)) / (c * c)


cdef inline void asinh_coef(int f, double h2, double c, double* cF, double* cA) noexcept nogil:
    """Coefficients of asinh(t/h) in the antiderivatives F and A of ``antider``:
    int R dt = (tR + h2 asinh)/2, int R^3 dt = tR^3/4 + 3 h2 tR/8 + 3 h2^2 asinh/8,
    int dt/R = asinh."""
    if f == LUCY:
        cF[0] = 8.0 * 0.375 * h2 * h2 / (c * c * c)
        cA[0] = 24.0 * 0.5 * h2 / (c * c * c)
    elif f == LINEAR:
        cF[0] = -0.5 * h2 / c
        cA[0] = -1.0 / c      # multiplied by the perpendicular vector (length h) outside
    else:
        cF[0] = 0.0
        cA[0] = 0.0


cdef inline double gauss_int(double ta, double tb, double h2, double w) noexcept nogil:
    """int_ta^tb exp(-(h2 + t^2)/(2 w^2)) dt with erf/erfc chosen against cancellation."""
    cdef double s = 1.0 / (sqrt(2.0) * w)
    cdef double d
    if ta >= 0.0:
        d = erfc(ta * s) - erfc(tb * s)
    elif tb <= 0.0:
        d = erfc(-tb * s) - erfc(-ta * s)
    else:
        d = erf(tb * s) - erf(ta * s)
    return exp(-0.5 * h2 / (w * w)) * w * sqrt(0.5 * M_PI) * d


cdef inline double line_integral(int f, int d, const double* u0, const double* dh, double L,
                                 double c, double w, bint want_grad, double* g) noexcept nogil:
    """I = int_0^1 shape(|u0 + s L dh|) ds (unnormalised) and, if want_grad, its gradient in g.

    ``dh`` is the unit direction and ``L`` the length of the segment vector (L = 0: a point).
    """
    cdef double t0 = 0.0, h2 = 0.0, T, ta, tb, Fa, Fb, Aa, Ab, I, A, Ra, Rb, cF, cA, D
    cdef double perp[3]
    cdef double r2 = 0.0, phic, dphi, cross
    cdef int k
    if want_grad:
        for k in range(d):
            g[k] = 0.0
    if L <= 1e-14 * c:
        # degenerate segment: the point value
        for k in range(d):
            r2 += u0[k] * u0[k]
        if r2 >= c * c:
            return 0.0
        if want_grad:
            dphi = dshape_over_r(f, r2, c, w)
            for k in range(d):
                g[k] = dphi * u0[k]
        return shape(f, r2, c, w)
    for k in range(d):
        t0 += u0[k] * dh[k]
    for k in range(d):
        perp[k] = u0[k] - t0 * dh[k]
        h2 += perp[k] * perp[k]
    if h2 >= c * c:
        return 0.0
    T = sqrt(c * c - h2)
    ta = t0 if t0 > -T else -T
    tb = t0 + L
    if tb > T:
        tb = T
    if ta >= tb:
        return 0.0
    if f == GAUSS:
        I = gauss_int(ta, tb, h2, w)
        A = -I / (w * w)
    else:
        Ra = sqrt(h2 + ta * ta)
        Rb = sqrt(h2 + tb * tb)
        antider(f, ta, Ra, h2, c, &Fa, &Aa)
        antider(f, tb, Rb, h2, c, &Fb, &Ab)
        I = Fb - Fa
        A = Ab - Aa
        if f != HEAVISIDE and h2 > 1e-300 * c * c:
            # h -> 0: the asinh terms carry a factor h2 (or h) and vanish
            asinh_coef(f, h2, c, &cF, &cA)
            D = asinh_diff(ta, tb, Ra, Rb, h2)
            I += cF * D
            A += cA * D
    if want_grad:
        # regular part: (1/L) [perp A + dh (phi(tb) - phi(ta))]
        dphi = shape(f, h2 + tb * tb, c, w) - shape(f, h2 + ta * ta, c, w)
        for k in range(d):
            g[k] = (perp[k] * A + dh[k] * dphi) / L
        # jump terms where the segment crosses the cutoff sphere inside (0, 1)
        if f == GAUSS or f == HEAVISIDE:
            phic = shape(f, c * c, c, w)
            if t0 < -T and -T < t0 + L:
                cross = -phic / (L * T)
                for k in range(d):
                    g[k] += cross * (perp[k] - T * dh[k])
            if t0 < T and T < t0 + L:
                cross = -phic / (L * T)
                for k in range(d):
                    g[k] += cross * (perp[k] + T * dh[k])
    return I / L


cdef inline bint index_range(double xmin, double xmax, double c, double gmin, double gh, int gn,
                             int* lo, int* hi) noexcept nogil:
    """Grid indices [lo, hi] with coordinates inside [xmin - c, xmax + c]; False if empty."""
    cdef double a, b
    if gn == 1:
        lo[0] = 0
        hi[0] = 0
        return gmin >= xmin - c and gmin <= xmax + c
    a = ceil((xmin - c - gmin) / gh)
    b = floor((xmax + c - gmin) / gh)
    if a < 0.0:
        a = 0.0
    if b > gn - 1.0:
        b = gn - 1.0
    if a > b:
        return False
    lo[0] = <int>a
    hi[0] = <int>b
    return True


cdef inline void strides(int d, const int[::1] gn, int* stride) noexcept nogil:
    cdef int k
    stride[d - 1] = 1
    for k in range(d - 2, -1, -1):
        stride[k] = stride[k + 1] * gn[k + 1]


cdef inline bint next_row(int d, int* idx, const int* lo, const int* hi) noexcept nogil:
    """Odometer over the outer resolved directions 0..d-2; False when exhausted."""
    cdef int k = d - 2
    while k >= 0:
        idx[k] += 1
        if idx[k] <= hi[k]:
            return True
        idx[k] = lo[k]
        k -= 1
    return False


def point_sum(const double[:, ::1] pos, const double[:, ::1] val, const int[::1] dims,
              const double[::1] gmin, const double[::1] gh, const int[::1] gn,
              int ftype, double cutoff, double width, double norm,
              double[:, ::1] out, double[:, :, ::1] grad, bint want_grad):
    """Scatter ``val[p] * phi(r - pos[p])`` (and gradients) onto the grid; see the module doc.

    Rows along the last resolved direction are clipped to the cutoff sphere, so only points
    within the cutoff (plus at most one per row end) are visited.
    """
    cdef Py_ssize_t n = pos.shape[0], nv = val.shape[1], p, gi, base
    cdef int d = dims.shape[0], k, m, i, i0, i1, last = dims.shape[0] - 1
    cdef int lo[3]
    cdef int hi[3]
    cdef int idx[3]
    cdef int stride[3]
    cdef double x[3]
    cdef double u[3]
    cdef double r2, r2o, wgt, dphi, c2 = cutoff * cutoff
    cdef bint ok, more
    with nogil:
        strides(d, gn, stride)
        for p in range(n):
            ok = True
            for k in range(d):
                x[k] = pos[p, dims[k]]
                if not index_range(x[k], x[k], cutoff, gmin[k], gh[k], gn[k], &lo[k], &hi[k]):
                    ok = False
            if not ok:
                continue
            for k in range(d):
                idx[k] = lo[k]
            more = True
            while more:
                r2o = 0.0
                base = 0
                for k in range(last):
                    u[k] = gmin[k] + idx[k] * gh[k] - x[k]
                    r2o += u[k] * u[k]
                    base += idx[k] * stride[k]
                if r2o < c2 and index_range(x[last], x[last], sqrt(c2 - r2o), gmin[last],
                                            gh[last], gn[last], &i0, &i1):
                    for i in range(i0, i1 + 1):
                        u[last] = gmin[last] + i * gh[last] - x[last]
                        r2 = r2o + u[last] * u[last]
                        if r2 >= c2:
                            continue
                        gi = base + i
                        wgt = norm * shape(ftype, r2, cutoff, width)
                        for m in range(nv):
                            out[gi, m] += val[p, m] * wgt
                        if want_grad:
                            dphi = norm * dshape_over_r(ftype, r2, cutoff, width)
                            for m in range(nv):
                                for k in range(d):
                                    grad[gi, m, dims[k]] += val[p, m] * dphi * u[k]
                more = next_row(d, idx, lo, hi)


cdef inline bint row_clip(int d, const double* u, const double* dh, const double* Pe,
                          double AA, double c2, double xl, double gmin_l, double gh_l, int gn_l,
                          int lo_l, int hi_l, int* i0, int* i1) noexcept nogil:
    """Grid indices [i0, i1] (within [lo_l, hi_l]) of the row u + tau e_last that lie within
    distance sqrt(c2) of a segment's line (unit direction dh; Pe = the part of e_last normal to
    it, AA = |Pe|^2): distance^2 = AA tau^2 + 2 BB tau + CC. False if the row misses."""
    cdef int k
    cdef double ud = 0.0, BB = 0.0, CC = 0.0, p, disc
    cdef bint ok = True
    for k in range(d):
        ud += u[k] * dh[k]
    for k in range(d):
        p = u[k] - ud * dh[k]
        BB += p * Pe[k]
        CC += p * p
    i0[0] = lo_l
    i1[0] = hi_l
    if AA > 1e-12:
        disc = BB * BB - AA * (CC - c2)
        if disc <= 0.0:
            return False
        disc = sqrt(disc)
        ok = index_range(xl + (-BB - disc) / AA, xl + (-BB + disc) / AA, 0.0, gmin_l, gh_l,
                         gn_l, i0, i1)
        if i0[0] < lo_l:
            i0[0] = lo_l
        if i1[0] > hi_l:
            i1[0] = hi_l
    elif CC >= c2:
        return False
    return ok


def line_sum(const double[:, ::1] a, const double[:, ::1] b, const double[:, ::1] val,
             const int[::1] dims, const double[::1] gmin, const double[::1] gh, const int[::1] gn,
             int ftype, double cutoff, double width, double norm,
             double[:, ::1] out, double[:, :, ::1] grad, bint want_grad):
    """Scatter ``val[q] * int_0^1 phi(r - a_q + s (a_q - b_q)) ds`` (and gradients).

    Each row along the last resolved direction is clipped to the infinite cylinder of radius
    ``cutoff`` about the segment's line (a superset of the support), within the segment's
    bounding box grown by the cutoff.
    """
    cdef Py_ssize_t n = a.shape[0], nv = val.shape[1], q, gi, base
    cdef int d = dims.shape[0], k, m, i, i0, i1, last = dims.shape[0] - 1
    cdef int lo[3]
    cdef int hi[3]
    cdef int idx[3]
    cdef int stride[3]
    cdef double xa[3]
    cdef double dv[3]
    cdef double dh[3]
    cdef double u[3]
    cdef double g[3]
    cdef double Pe[3]
    cdef double I, xmin, xmax, L, AA, c2 = cutoff * cutoff
    cdef double pc[5]
    cdef bint ok, more
    poly_coef(ftype, cutoff, pc)
    with nogil:
        strides(d, gn, stride)
        for q in range(n):
            ok = True
            L = 0.0
            for k in range(d):
                xa[k] = a[q, dims[k]]
                dv[k] = xa[k] - b[q, dims[k]]
                L += dv[k] * dv[k]
                xmin = xa[k] if dv[k] < 0.0 else xa[k] - dv[k]
                xmax = xa[k] - dv[k] if dv[k] < 0.0 else xa[k]
                if not index_range(xmin, xmax, cutoff, gmin[k], gh[k], gn[k], &lo[k], &hi[k]):
                    ok = False
            if not ok:
                continue
            if d == 1:
                # piece by piece (seg1): free of the cancellation of the antiderivative
                # differences for short (nearly perpendicular) segments
                for i in range(lo[0], hi[0] + 1):
                    xmin = gmin[0] + i * gh[0]
                    I = norm * seg1(ftype, xmin - xa[0], xmin - xa[0] + dv[0], cutoff, width,
                                    pc, want_grad, g)
                    if I != 0.0:
                        for m in range(nv):
                            out[i, m] += val[q, m] * I
                    if want_grad and g[0] != 0.0:
                        for m in range(nv):
                            grad[i, m, dims[0]] += val[q, m] * norm * g[0]
                continue
            L = sqrt(L)
            for k in range(d):
                dh[k] = dv[k] / L if L > 1e-14 * cutoff else 0.0
            # perpendicular part of the row direction e = e_last
            for k in range(d):
                Pe[k] = -dh[last] * dh[k]
            Pe[last] += 1.0
            AA = 0.0
            for k in range(d):
                AA += Pe[k] * Pe[k]
            for k in range(d):
                idx[k] = lo[k]
            more = True
            while more:
                base = 0
                for k in range(last):
                    u[k] = gmin[k] + idx[k] * gh[k] - xa[k]
                    base += idx[k] * stride[k]
                u[last] = 0.0
                ok = row_clip(d, u, dh, Pe, AA, c2, xa[last], gmin[last], gh[last],
                              gn[last], lo[last], hi[last], &i0, &i1)
                if ok:
                    for i in range(i0, i1 + 1):
                        u[last] = gmin[last] + i * gh[last] - xa[last]
                        gi = base + i
                        I = line_integral(ftype, d, u, dh, L, cutoff, width, want_grad, g)
                        if I != 0.0:
                            for m in range(nv):
                                out[gi, m] += val[q, m] * norm * I
                        if want_grad:
                            for m in range(nv):
                                for k in range(d):
                                    grad[gi, m, dims[k]] += val[q, m] * norm * g[k]
                more = next_row(d, idx, lo, hi)


def line_integral_py(int ftype, const double[::1] u0, const double[::1] dv, double cutoff,
                     double width):
    """Unnormalised line integral and gradient for one segment (for tests), d = len(u0)."""
    cdef double g[3]
    cdef double dh[3]
    cdef int d = u0.shape[0], k
    cdef double L = 0.0
    for k in range(d):
        L += dv[k] * dv[k]
    L = sqrt(L)
    for k in range(d):
        dh[k] = dv[k] / L if L > 1e-14 * cutoff else 0.0
    cdef double I = line_integral(ftype, d, &u0[0], dh, L, cutoff, width, True, g)
    return I, [g[k] for k in range(d)]


# =======================================================================================
# Fused runtime kernel: one nogil pass over the engine's contact records and particles.
# =======================================================================================
#
# ``runtime_sum`` coarse-grains every particle with its particle-particle and wall contacts
# straight from the engine's arrays (positions, velocities, the records ``prec``/``pgeo``
# of the last recorded step), without building item arrays. Accumulation columns of the
# work buffer (one row per grid point):
cdef enum:
    W_RHO = 0          # density
    W_NUM = 1          # number density
    W_VOL = 2          # volume fraction
    W_MOM = 3          # momentum (3)
    W_MF = 6           # momentum flux, symmetric (xx xy xz yy yz zz)
    W_FAB = 12         # fabric, symmetric (6)
    W_Z = 18           # contact-number density
    NPV = 19           # values of a particle item
    W_CS = 19          # contact stress (9)
    W_BS = 28          # boundary stress (9)
    W_BF = 37          # boundary force density (3)
    NW = 40
    # gradient columns (each with 3 derivative directions)
    G_RHO = 0
    G_MOM = 1
    G_MF = 4           # symmetric (6)
    NGP = 10           # gradient values of a particle item
    G_CS = 10
    G_BS = 19
    NG = 28
    # per-particle accumulators (zero on entry and exit of runtime_sum)
    A_FAB = 0          # sum over the particle's contacts of n (x) n (6)
    A_Z = 6            # contact count
    A_B = 7            # 1D regrouping: sum of -+ f (x) r / r_z (9)
    NA = 16

# symmetric index pairs of the 6 stored components
cdef int SYM_A[6]
cdef int SYM_B[6]
SYM_A[:] = [0, 0, 0, 1, 1, 2]
SYM_B[:] = [0, 1, 2, 1, 2, 2]
cdef int SYM_OF[9]
SYM_OF[:] = [0, 1, 2, 1, 3, 4, 2, 4, 5]


cdef inline double half_mass(int f, double c, double w) noexcept nogil:
    """int_0^c shape(t) dt (unnormalised): half the 1D integral of the function."""
    if f == GAUSS:
        return w * sqrt(0.5 * M_PI) * erf(c / (sqrt(2.0) * w))
    elif f == LUCY:
        return 0.4 * c
    elif f == HEAVISIDE:
        return c
    return 0.5 * c


cdef inline double cum_half(int f, double t, double c, double w) noexcept nogil:
    """Q(t) = int_0^t shape(s) ds for 0 <= t <= c (unnormalised)."""
    cdef double x
    if f == GAUSS:
        return w * sqrt(0.5 * M_PI) * erf(t / (sqrt(2.0) * w))
    x = t / c
    if f == LUCY:
        return c * x * (1.0 + x * x * (-2.0 + x * (2.0 - 0.6 * x)))
    elif f == HEAVISIDE:
        return t
    return c * x * (1.0 - 0.5 * x)


cdef inline double psi1(int f, double u, double c, double w, double half) noexcept nogil:
    """Psi(u) = Phi(u) - 2 half H(u), Phi(u) = int_{-c}^u shape: compactly supported part of
    the 1D cumulative function (H(0) = 1), |u| < c assumed."""
    if u >= 0.0:
        return cum_half(f, u, c, w) - half
    return half - cum_half(f, -u, c, w)


cdef inline void poly_coef(int f, double c, double* p) noexcept nogil:
    """shape(t) = sum_k p[k] t^k on 0 <= t <= c for the polynomial kinds (degree <= 4)."""
    cdef int k
    for k in range(5):
        p[k] = 0.0
    p[0] = 1.0
    if f == LUCY:
        p[2] = -6.0 / (c * c)
        p[3] = 8.0 / (c * c * c)
        p[4] = -3.0 / (c * c * c * c)
    elif f == LINEAR:
        p[1] = -1.0 / c


cdef inline void piece_mean(int f, double t0, double t1, double c, double w, const double* p,
                            double* mean, double* dd) noexcept nogil:
    """Mean of shape(t) over [t0, t1] (0 <= t0 <= t1 <= c) and the divided difference
    (shape(t1) - shape(t0)) / (t1 - t0), both free of cancellation for short pieces
    (polynomials through complete homogeneous sums, the Gaussian by Gauss-Legendre nodes)."""
    cdef double h[6]
    cdef double pw, s, m, d, x, e, wt
    cdef int k, q
    cdef double GLX[5]
    cdef double GLW[5]
    if f == GAUSS:
        if t1 - t0 < 0.1 * w:
            GLX[0] = 0.0
            GLX[1] = 0.5384693101056831
            GLX[2] = -0.5384693101056831
            GLX[3] = 0.9061798459386640
            GLX[4] = -0.9061798459386640
            GLW[0] = 0.5688888888888889
            GLW[1] = 0.4786286704993665
            GLW[2] = 0.4786286704993665
            GLW[3] = 0.2369268850561891
            GLW[4] = 0.2369268850561891
            m = 0.0
            d = 0.0
            for q in range(5):
                x = 0.5 * (t0 + t1) + 0.5 * (t1 - t0) * GLX[q]
                e = exp(-0.5 * x * x / (w * w))
                wt = 0.5 * GLW[q]
                m += wt * e
                d += wt * (-x / (w * w)) * e
            mean[0] = m
            dd[0] = d
        else:
            mean[0] = gauss_int(t0, t1, 0.0, w) / (t1 - t0)
            dd[0] = (exp(-0.5 * t1 * t1 / (w * w)) - exp(-0.5 * t0 * t0 / (w * w))) / (t1 - t0)
        return
    # h[k] = sum_{j=0}^{k} t0^j t1^(k-j)
    h[0] = 1.0
    pw = 1.0
    for k in range(1, 6):
        pw *= t1
        h[k] = t0 * h[k - 1] + pw
    m = 0.0
    d = 0.0
    for k in range(5):
        m += p[k] * h[k] / (k + 1.0)
        if k >= 1:
            d += p[k] * h[k - 1]
    mean[0] = m
    dd[0] = d


cdef inline double seg1(int f, double a, double b, double c, double w, const double* p,
                        bint want_grad, double* g) noexcept nogil:
    """1D line integral int_0^1 shape(a + s (b - a)) ds (unnormalised) and, in g, its
    derivative (shape(b) - shape(a)) / (b - a) (truncated function: jumps included), evaluated
    piece by piece between the breakpoints -c, 0, c without cancellation for short segments."""
    cdef double lo = a if a < b else b
    cdef double hi = b if a < b else a
    cdef double Lr = hi - lo, l2, h2, I = 0.0, D = 0.0, mean, dd, s, e, phic
    g[0] = 0.0
    if Lr <= 1e-14 * c:
        if lo * lo >= c * c:
            return 0.0
        if want_grad:
            g[0] = dshape_over_r(f, lo * lo, c, w) * lo
        return shape(f, lo * lo, c, w)
    l2 = lo if lo > -c else -c
    h2 = hi if hi < c else c
    if l2 >= h2:
        return 0.0
    if l2 < 0.0:
        e = h2 if h2 < 0.0 else 0.0
        piece_mean(f, -e, -l2, c, w, p, &mean, &dd)
        I += (e - l2) * mean
        D -= (e - l2) * dd
    if h2 > 0.0:
        s = l2 if l2 > 0.0 else 0.0
        piece_mean(f, s, h2, c, w, p, &mean, &dd)
        I += (h2 - s) * mean
        D += (h2 - s) * dd
    if want_grad:
        if f == GAUSS or f == HEAVISIDE:
            phic = shape(f, c * c, c, w)
            if lo < -c:
                D += phic
            if hi > c:
                D -= phic
        g[0] = D / Lr
    return I / Lr


cdef inline double grid_coord(const double* gmin, const double* gh, int k, int i) noexcept nogil:
    return gmin[k] + i * gh[k]


cdef inline int nimages(int d, const int* dims, const double* lo, const double* hi,
                        const double* dlo, const double* dhi, const double* Lper, double c,
                        double* shifts, int lef=-1, int leg=0, double les=0.0) noexcept nogil:
    """Images of an item (coordinates between lo and hi per resolved direction) across the
    faces of resolved periodic directions, as CG._images makes them: shifts (m, d), returns m
    (the first one is no shift). Each image is tested against the faces with its own shift.
    Under Lees-Edwards (lef >= 0) with the flow axis resolved, the gradient axis is imaged first
    and an image across the sheared face (+-L_g) is shifted by +-les along the flow."""
    cdef int m = 1, k, q, mm, a, kk, kf = -1, kg = -1, o
    for a in range(d):
        shifts[a] = 0.0
        if dims[a] == lef:
            kf = a
        if dims[a] == leg:
            kg = a
    if lef < 0 or kf < 0:
        kg = -1
    for kk in range(-1, d):
        # the gradient axis first (kk = -1) if its images shift along the resolved flow axis
        if kk < 0:
            if kg < 0:
                continue
            k = kg
        else:
            k = kk
            if k == kg:
                continue
        if Lper[dims[k]] <= 0.0:
            continue
        mm = m
        for q in range(mm):
            if lo[k] + shifts[q * d + k] < dlo[dims[k]] + c:
                for a in range(d):
                    shifts[m * d + a] = shifts[q * d + a]
                shifts[m * d + k] += Lper[dims[k]]
                if k == kg:
                    shifts[m * d + kf] += les
                m += 1
            if hi[k] + shifts[q * d + k] > dhi[dims[k]] - c:
                for a in range(d):
                    shifts[m * d + a] = shifts[q * d + a]
                shifts[m * d + k] -= Lper[dims[k]]
                if k == kg:
                    shifts[m * d + kf] -= les
                m += 1
    return m


cdef inline void point_item(int d, const double* x, const double* val, int nv, int col,
                            const double* val2, int nv2, int col2, int ftype, double c, double w,
                            double norm, double half, const double* gmin, const double* gh,
                            const int* gn, const int* stride, double* work,
                            const double* gval, int ngv, int gcol, double* gwork,
                            bint want_grad) noexcept nogil:
    """Scatter one point item at x (resolved coordinates): ``val[:nv] * phi`` into work
    columns col.., and for 1D regrouping ``val2[:nv2] * Psi`` into columns col2.. (nv2 > 0;
    the gradient of that part is ``val2 * phi`` into gradient columns gcol + ngv..); with
    want_grad ``gval[:ngv] * grad phi`` into gradient columns gcol.."""
    cdef int lo[3]
    cdef int hi[3]
    cdef int idx[3]
    cdef double u[3]
    cdef int k, m, i, i0, i1, last = d - 1
    cdef Py_ssize_t gi, base
    cdef double r2, r2o, wgt, dphi, ps, c2 = c * c
    cdef double* row
    cdef double* grow
    cdef bint more
    for k in range(d):
        if not index_range(x[k], x[k], c, gmin[k], gh[k], gn[k], &lo[k], &hi[k]):
            return
    for k in range(d):
        idx[k] = lo[k]
    more = True
    while more:
        r2o = 0.0
        base = 0
        for k in range(last):
            u[k] = grid_coord(gmin, gh, k, idx[k]) - x[k]
            r2o += u[k] * u[k]
            base += idx[k] * stride[k]
        if r2o < c2 and index_range(x[last], x[last], sqrt(c2 - r2o), gmin[last], gh[last],
                                    gn[last], &i0, &i1):
            for i in range(i0, i1 + 1):
                u[last] = grid_coord(gmin, gh, last, i) - x[last]
                r2 = r2o + u[last] * u[last]
                if r2 >= c2:
                    continue
                gi = base + i
                row = work + gi * NW
                wgt = norm * shape(ftype, r2, c, w)
                for m in range(nv):
                    row[col + m] += val[m] * wgt
                if nv2:
                    ps = norm * psi1(ftype, u[0], c, w, half)
                    for m in range(nv2):
                        row[col2 + m] += val2[m] * ps
                if want_grad:
                    grow = gwork + gi * NG * 3
                    dphi = norm * dshape_over_r(ftype, r2, c, w)
                    for m in range(ngv):
                        for k in range(d):
                            grow[(gcol + m) * 3 + k] += gval[m] * dphi * u[k]
                    if nv2:
                        for m in range(nv2):
                            grow[(gcol + ngv + m) * 3] += val2[m] * wgt
        more = next_row(d, idx, lo, hi)


cdef inline void line_item(int d, const double* xa, const double* xb, const double* val, int col,
                           int gcol, int ftype, double c, double w, double norm,
                           const double* p, const double* gmin, const double* gh, const int* gn,
                           const int* stride, double* work, double* gwork,
                           bint want_grad) noexcept nogil:
    """Scatter one segment item (9 values) from xa to xb (resolved coordinates) into work
    columns col.. (and gradient columns gcol..): the closed-form line integral (1D: piece by
    piece, see seg1; 2D/3D: line_integral over rows clipped to the segment's cylinder)."""
    cdef int lo[3]
    cdef int hi[3]
    cdef int idx[3]
    cdef double dv[3]
    cdef double dh[3]
    cdef double u[3]
    cdef double g[3]
    cdef double Pe[3]
    cdef double I, xmin, xmax, L, AA, ud, c2 = c * c
    cdef int k, m, i, i0, i1, last = d - 1
    cdef Py_ssize_t gi, base
    cdef double* row
    cdef double* grow
    cdef bint ok, more
    L = 0.0
    for k in range(d):
        dv[k] = xa[k] - xb[k]
        L += dv[k] * dv[k]
        xmin = xa[k] if dv[k] < 0.0 else xb[k]
        xmax = xb[k] if dv[k] < 0.0 else xa[k]
        if not index_range(xmin, xmax, c, gmin[k], gh[k], gn[k], &lo[k], &hi[k]):
            return
    if d == 1:
        for i in range(lo[0], hi[0] + 1):
            ud = grid_coord(gmin, gh, 0, i)
            I = norm * seg1(ftype, ud - xa[0], ud - xb[0], c, w, p, want_grad, g)
            row = work + i * NW
            if I != 0.0:
                for m in range(9):
                    row[col + m] += val[m] * I
            if want_grad and g[0] != 0.0:
                grow = gwork + i * NG * 3
                for m in range(9):
                    grow[(gcol + m) * 3] += val[m] * norm * g[0]
        return
    L = sqrt(L)
    for k in range(d):
        dh[k] = dv[k] / L if L > 1e-14 * c else 0.0
    for k in range(d):
        Pe[k] = -dh[last] * dh[k]
    Pe[last] += 1.0
    AA = 0.0
    for k in range(d):
        AA += Pe[k] * Pe[k]
    for k in range(d):
        idx[k] = lo[k]
    more = True
    while more:
        base = 0
        for k in range(last):
            u[k] = grid_coord(gmin, gh, k, idx[k]) - xa[k]
            base += idx[k] * stride[k]
        u[last] = 0.0
        ok = row_clip(d, u, dh, Pe, AA, c2, xa[last], gmin[last], gh[last], gn[last],
                      lo[last], hi[last], &i0, &i1)
        if ok:
            for i in range(i0, i1 + 1):
                u[last] = grid_coord(gmin, gh, last, i) - xa[last]
                gi = base + i
                I = line_integral(ftype, d, u, dh, L, c, w, want_grad, g)
                row = work + gi * NW
                if I != 0.0:
                    for m in range(9):
                        row[col + m] += val[m] * norm * I
                if want_grad:
                    grow = gwork + gi * NG * 3
                    for m in range(9):
                        for k in range(d):
                            grow[(gcol + m) * 3 + k] += val[m] * norm * g[k]
        more = next_row(d, idx, lo, hi)


cdef inline double min_image(double d, double L) noexcept nogil:
    """d - L round(d / L) (as CG._min_image) for a periodic axis (L > 0)."""
    if L > 0.0 and (d > 0.5 * L or d < -0.5 * L):
        return d - L * nearbyint(d / L)
    return d


cdef inline double shape1(int f, double t, double ic, double iw2) noexcept nogil:
    """shape at distance t (0 <= t < c) in 1D, ic = 1/c, iw2 = 1/w^2."""
    cdef double x
    if f == LUCY:
        x = t * ic
        return 1.0 + x * x * (-6.0 + x * (8.0 - 3.0 * x))
    elif f == GAUSS:
        return exp(-0.5 * t * t * iw2)
    elif f == HEAVISIDE:
        return 1.0
    return 1.0 - t * ic


cdef inline int ceil_index(double s, int G) noexcept nogil:
    """ceil(s) clamped to [0, G]."""
    cdef int i
    if s <= 0.0:
        return 0
    if s >= G:
        return G
    i = <int>s
    if s > i:
        i += 1
    return i


cdef inline int floor_index(double s, int G) noexcept nogil:
    """floor(s) clamped to [-1, G - 1]."""
    if s < 0.0:
        return -1
    if s >= G - 1:
        return G - 1
    return <int>s


cdef inline int first_at_or_above(double z, double gmin, double gh, double ih,
                                  int G) noexcept nogil:
    """Smallest grid index g with gmin + g * gh >= z (G if none), exact in floating point."""
    cdef int g = ceil_index((z - gmin) * ih, G)
    while g > 0 and gmin + (g - 1) * gh >= z:
        g -= 1
    while g < G and gmin + g * gh < z:
        g += 1
    return g


cdef inline int first_in_reach(double z, double c, double gmin, double gh, double ih,
                               int G) noexcept nogil:
    """The first grid point with z_g - z > -c (exact floating-point classification), G if none."""
    cdef int i0 = ceil_index((z - c - gmin) * ih, G)
    while i0 > 0 and gmin + (i0 - 1) * gh - z > -c:
        i0 -= 1
    while i0 < G and gmin + i0 * gh - z <= -c:
        i0 += 1
    return i0


cdef void fast_1d(Py_ssize_t n, const double* x, const double* v, const double* mass,
                  const double* rad, Py_ssize_t P, const int* pi, const int* pj,
                  const unsigned char* pact, const double* prec, int nrec, const double* pgeo,
                  const double* Lper, int dz, double gmin, double gh, int G, int ftype,
                  double c, double w, double norm, double half, double tol, double* acc,
                  int* gidx, double* W, int lef, int leg, double les) noexcept nogil:
    """The 1D regrouped path of runtime_sum without gradients, unrolled: pairs with |r_z|
    >= tol (and the steps), then every particle (its point values and its Psi-weighted sum
    of contact lines). Pairs with |r_z| < tol * c are left to the caller, which scatters them
    directly (and adds their fabric) beforehand. Grid point coordinates are computed as
    gmin + g * gh everywhere, so the steps and the jumps of Psi cancel exactly."""
    cdef Py_ssize_t k, i, j
    cdef int m, a, i0, i1, g
    cdef const double* pr
    cdef const double* pg
    cdef const double* xi
    cdef const double* xj
    cdef double* ai
    cdef double* aj
    cdef double* row
    cdef double f0, f1, f2, r0, r1, r2, rr, inv, rz, q, zlo, zhi, zg, st, t, u, wgt, ps, z, vol
    cdef double ci[NA]
    cdef double cj[NA]
    cdef double vals[NPV]
    cdef double B[9]
    cdef double L0 = Lper[0], L1 = Lper[1], L2 = Lper[2]
    cdef double tot = norm * 2.0 * half, ih = 1.0 / gh, ic = 1.0 / c, iw2 = 1.0 / (w * w)
    cdef double ctol = tol * c
    cdef double si[NA]
    cdef double rb[3]
    cdef Py_ssize_t cur = -1
    # first grid index at or above each particle: the steps of a contact cover the grid
    # points z_lo <= z_g < z_hi, i.e. the indices gidx[lo] .. gidx[hi] - 1
    for k in range(n):
        gidx[k] = first_at_or_above(x[3 * k + dz], gmin, gh, ih, G)
    for m in range(NA):
        si[m] = 0.0
    for k in range(P):
        if not pact[k]:
            continue
        i = pi[k]
        j = pj[k]
        pr = prec + k * nrec
        pg = pgeo + k * 7
        xi = x + 3 * i
        xj = x + 3 * j
        cg_pair_branch(xi, xj, Lper, lef, leg, les, rb)
        r0 = rb[0]
        r1 = rb[1]
        r2 = rb[2]
        rz = r0 if dz == 0 else (r1 if dz == 1 else r2)
        if fabs(rz) < ctol:
            continue                      # scattered directly by the caller
        f0 = pr[0] * pg[0] + pr[1]
        f1 = pr[0] * pg[1] + pr[2]
        f2 = pr[0] * pg[2] + pr[3]
        rr = r0 * r0 + r1 * r1 + r2 * r2
        inv = 1.0 / rr if rr > 0.0 else 0.0
        # the contribution to the accumulators of i (ci) and j (cj): fabric n (x) n, one
        # contact, and -+ f (x) r / r_z; added as two contiguous 16-vectors
        ci[A_FAB] = r0 * r0 * inv
        ci[A_FAB + 1] = r0 * r1 * inv
        ci[A_FAB + 2] = r0 * r2 * inv
        ci[A_FAB + 3] = r1 * r1 * inv
        ci[A_FAB + 4] = r1 * r2 * inv
        ci[A_FAB + 5] = r2 * r2 * inv
        ci[A_Z] = 1.0
        q = 1.0 / rz
        ci[A_B] = f0 * r0 * q
        ci[A_B + 1] = f0 * r1 * q
        ci[A_B + 2] = f0 * r2 * q
        ci[A_B + 3] = f1 * r0 * q
        ci[A_B + 4] = f1 * r1 * q
        ci[A_B + 5] = f1 * r2 * q
        ci[A_B + 6] = f2 * r0 * q
        ci[A_B + 7] = f2 * r1 * q
        ci[A_B + 8] = f2 * r2 * q
        for m in range(A_B):
            cj[m] = ci[m]
        for m in range(A_B, NA):
            cj[m] = ci[m]
            ci[m] = -ci[m]
        # i's share is summed locally while consecutive pairs have the same i (the engine's
        # pairs are sorted by i); j's goes to its accumulator now
        if i != cur:
            if cur >= 0:
                ai = acc + NA * cur
                for m in range(NA):
                    ai[m] += si[m]
            cur = i
            for m in range(NA):
                si[m] = ci[m]
        else:
            for m in range(NA):
                si[m] += ci[m]
        aj = acc + NA * j
        for m in range(NA):
            aj[m] += cj[m]
        # step part tot f (x) r / |r_z| on the grid points z_lo <= z_g < z_hi
        if rz > 0.0:
            i0 = gidx[j]
            i1 = gidx[i]
        else:
            i0 = gidx[i]
            i1 = gidx[j]
        st = tot * fabs(q)
        for g in range(i0, i1):
            if True:
                row = W + g * NW + W_CS
                row[0] += st * f0 * r0
                row[1] += st * f0 * r1
                row[2] += st * f0 * r2
                row[3] += st * f1 * r0
                row[4] += st * f1 * r1
                row[5] += st * f1 * r2
                row[6] += st * f2 * r0
                row[7] += st * f2 * r1
                row[8] += st * f2 * r2
    if cur >= 0:
        ai = acc + NA * cur
        for m in range(NA):
            ai[m] += si[m]
    for k in range(n):
        ai = acc + NA * k
        z = x[3 * k + dz]
        vol = 4.0 / 3.0 * M_PI * rad[k] * rad[k] * rad[k]
        vals[W_RHO] = mass[k]
        vals[W_NUM] = 1.0
        vals[W_VOL] = vol
        vals[W_MOM] = mass[k] * v[3 * k]
        vals[W_MOM + 1] = mass[k] * v[3 * k + 1]
        vals[W_MOM + 2] = mass[k] * v[3 * k + 2]
        vals[W_MF] = vals[W_MOM] * v[3 * k]
        vals[W_MF + 1] = vals[W_MOM] * v[3 * k + 1]
        vals[W_MF + 2] = vals[W_MOM] * v[3 * k + 2]
        vals[W_MF + 3] = vals[W_MOM + 1] * v[3 * k + 1]
        vals[W_MF + 4] = vals[W_MOM + 1] * v[3 * k + 2]
        vals[W_MF + 5] = vals[W_MOM + 2] * v[3 * k + 2]
        for m in range(6):
            vals[W_FAB + m] = vol * ai[A_FAB + m]
        vals[W_Z] = ai[A_Z]
        for m in range(9):
            B[m] = ai[A_B + m]
        for m in range(NA):
            ai[m] = 0.0
        # grid points with |z_g - z| < c (exactly the ones with a nonzero weight)
        i0 = first_in_reach(z, c, gmin, gh, ih, G)
        i1 = i0
        while i1 < G and gmin + i1 * gh - z < c:
            i1 += 1
        for g in range(i0, i1):
            zg = gmin + g * gh
            u = zg - z
            t = fabs(u)
            wgt = norm * shape1(ftype, t, ic, iw2)
            ps = norm * psi1(ftype, u, c, w, half) if P else 0.0
            row = W + g * NW
            if P:
                for m in range(NPV):
                    row[m] += wgt * vals[m]
                for m in range(9):
                    row[W_CS + m] += ps * B[m]
            else:
                # no pairs: fabric, contact numbers and contact lines vanish
                for m in range(W_FAB):
                    row[m] += wgt * vals[m]


def runtime_sum(const double[:, ::1] x, const double[:, ::1] v, const double[::1] mass,
                const double[::1] rad,
                const int[::1] pi, const int[::1] pj, const unsigned char[::1] pact,
                const double[:, ::1] prec, const double[:, ::1] pgeo,
                const int[::1] qp, const unsigned char[::1] qact,
                const double[:, ::1] qrec, const double[:, ::1] qgeo,
                const double[::1] Lper, const double[::1] dlo, const double[::1] dhi,
                const int[::1] dims, const double[::1] gmin, const double[::1] gh,
                const int[::1] gn, int ftype, double cutoff, double width, double norm,
                double[:, ::1] acc, int[::1] gidx, double[:, ::1] work,
                double[:, :, ::1] gwork, bint want_grad, double regroup_tol, double[::1] out,
                double[::1] gout, int le_f=-1, int le_g=0, double le_s=0.0):
    """All additive fields of every particle with its recorded contacts, in one pass.

    x, v, mass, rad: the particles (n). pi, pj, pact, prec, pgeo: the engine's candidate pairs
    with their records (active flag, normal force magnitude and tangential force in prec[:, 0:4],
    normal and contact point in pgeo[:, 0:6]); qp, qact, qrec, qgeo the same for wall contacts
    (pass empty arrays for kinetic fields only). Lper: period per axis (0: not periodic), used
    for minimum-image branch vectors and, on resolved axes, for images across the faces of the
    domain dlo..dhi; ``le_f`` >= 0: Lees-Edwards (flow axis le_f, gradient axis le_g, offset
    le_s), whose pair images across the sheared face are shifted along the flow
    (cg_pair_branch).
    Grid and function as in point_sum (norm: d = 0 means fully averaged, then ``norm`` is
    1 / domain volume).

    1D grids (resolved axis not periodic) regroup the contact lines per particle: with Phi the
    1D cumulative function and Psi = Phi - Phi(inf) H its compact part, a contact i-j adds
    (f (x) r / r_z) (Psi(z - z_j) - Psi(z - z_i)) plus a step f (x) r / |r_z| on the grid
    points between z_i and z_j; the Psi parts are summed per particle and scattered with the
    particle (cost per contact O(1) + points between its ends). Contacts with |r_z| <
    ``regroup_tol`` * cutoff (where the division would cost precision) are scattered directly.

    acc (n, 16) is per-particle scratch that must be zero on entry and is zero on exit, gidx
    (n) int scratch; work
    (G, 40) and gwork (G, 28, 3) are scratch (zeroed here). out (G * 49) and gout (G * 93)
    receive the fields in the block layout of ``pydpm.cg.runtime.FUSED_LAYOUT``.
    """
    cdef Py_ssize_t n = x.shape[0], P = pi.shape[0], Q = qp.shape[0], G = work.shape[0]
    cdef Py_ssize_t k, gi, q, off
    cdef int d = dims.shape[0], a, b, m, i, j, s, nsh, ia, ib, ii, dz = 0
    cdef double f[3]
    cdef double r[3]
    cdef double T[9]
    cdef double A[9]
    cdef double vals[NPV]
    cdef double gvals[NGP]
    cdef double B[9]
    cdef double xs[3]
    cdef double xa[3]
    cdef double xb[3]
    cdef double lo3[3]
    cdef double hi3[3]
    cdef double shifts[81]
    cdef double pc[5]
    cdef int stride[3]
    cdef double fn, rr, rz, vol, half = 0.0, tot, zlo, zhi, zg, inv
    cdef double* W = &work[0, 0]
    cdef double* GW = &gwork[0, 0, 0]
    cdef double* ap
    cdef double* row
    cdef bint regroup = False, fast = False
    with nogil:
        for k in range(G * NW):
            W[k] = 0.0
        if want_grad:
            for k in range(G * NG * 3):
                GW[k] = 0.0
        if d > 0:
            strides(d, gn, &stride[0])
            dz = dims[0]
            regroup = d == 1 and Lper[dz] <= 0.0
            fast = regroup and not want_grad and gn[0] > 1
            half = half_mass(ftype, cutoff, width)
        poly_coef(ftype, cutoff, pc)
        tot = norm * 2.0 * half
        # ---- particle pairs
        for k in range(P):
            if not pact[k]:
                continue
            i = pi[k]
            j = pj[k]
            if fast and fabs(x[i, dz] - x[j, dz]) >= regroup_tol * cutoff:
                continue                  # regrouped in fast_1d (the z axis is not periodic)
            fn = prec[k, 0]
            rr = 0.0
            cg_pair_branch(&x[i, 0], &x[j, 0], &Lper[0], le_f, le_g, le_s, r)
            for a in range(3):
                f[a] = fn * pgeo[k, a] + prec[k, 1 + a]
                rr += r[a] * r[a]
            for a in range(3):
                for b in range(3):
                    T[3 * a + b] = f[a] * r[b]
            # fabric and contact numbers at both ends
            inv = 1.0 / rr if rr > 0.0 else 0.0
            for m in range(6):
                rz = r[SYM_A[m]] * r[SYM_B[m]] * inv
                acc[i, A_FAB + m] += rz
                acc[j, A_FAB + m] += rz
            acc[i, A_Z] += 1.0
            acc[j, A_Z] += 1.0
            if d == 0:
                for m in range(9):
                    W[W_CS + m] += norm * T[m]
                continue
            if regroup:
                rz = r[dz]
                if fabs(rz) >= regroup_tol * cutoff:
                    for m in range(9):
                        A[m] = T[m] / rz
                        acc[i, A_B + m] -= A[m]
                        acc[j, A_B + m] += A[m]
                    # step part on the grid points z_lo <= z_g < z_hi
                    zlo = x[j, dz] if rz > 0.0 else x[i, dz]
                    zhi = x[i, dz] if rz > 0.0 else x[j, dz]
                    if index_range(zlo, zhi, gh[0], gmin[0], gh[0], gn[0], &ia, &ib):
                        for ii in range(ia, ib + 1):
                            zg = grid_coord(&gmin[0], &gh[0], 0, ii)
                            if zg >= zlo and zg < zhi:
                                row = W + ii * NW + W_CS
                                for m in range(9):
                                    row[m] += tot * T[m] / fabs(rz)
                    continue
            # direct: the segment from x_i to x_i - r (and its images)
            for a in range(d):
                xa[a] = x[i, dims[a]]
                xb[a] = xa[a] - r[dims[a]]
                lo3[a] = xa[a] if xa[a] < xb[a] else xb[a]
                hi3[a] = xb[a] if xa[a] < xb[a] else xa[a]
            nsh = nimages(d, &dims[0], lo3, hi3, &dlo[0], &dhi[0], &Lper[0], cutoff, shifts,
                          le_f, le_g, le_s)
            for s in range(nsh):
                for a in range(d):
                    xs[a] = xa[a] + shifts[s * d + a]
                    lo3[a] = xb[a] + shifts[s * d + a]
                line_item(d, xs, lo3, T, W_CS, G_CS, ftype, cutoff, width, norm, pc,
                          &gmin[0], &gh[0], &gn[0], stride, W, GW, want_grad)
        # ---- wall contacts: boundary stress along the arm, traction at the contact point
        for q in range(Q):
            if not qact[q]:
                continue
            i = qp[q]
            fn = qrec[q, 0]
            for a in range(3):
                f[a] = fn * qgeo[q, a] + qrec[q, 1 + a]
                r[a] = min_image(x[i, a] - qgeo[q, 3 + a], Lper[a])
            for a in range(3):
                for b in range(3):
                    T[3 * a + b] = f[a] * r[b]
            if d == 0:
                for m in range(9):
                    W[W_BS + m] += norm * T[m]
                for m in range(3):
                    W[W_BF + m] += norm * f[m]
                continue
            for a in range(d):
                xa[a] = x[i, dims[a]]
                xb[a] = xa[a] - r[dims[a]]
                lo3[a] = xa[a] if xa[a] < xb[a] else xb[a]
                hi3[a] = xb[a] if xa[a] < xb[a] else xa[a]
            nsh = nimages(d, &dims[0], lo3, hi3, &dlo[0], &dhi[0], &Lper[0], cutoff, shifts,
                          le_f, le_g, le_s)
            for s in range(nsh):
                for a in range(d):
                    xs[a] = xa[a] + shifts[s * d + a]
                    lo3[a] = xb[a] + shifts[s * d + a]
                line_item(d, xs, lo3, T, W_BS, G_BS, ftype, cutoff, width, norm, pc,
                          &gmin[0], &gh[0], &gn[0], stride, W, GW, want_grad)
            nsh = nimages(d, &dims[0], xb, xb, &dlo[0], &dhi[0], &Lper[0], cutoff, shifts,
                          le_f, le_g, le_s)
            for s in range(nsh):
                for a in range(d):
                    xs[a] = xb[a] + shifts[s * d + a]
                point_item(d, xs, f, 3, W_BF, B, 0, 0, ftype, cutoff, width, norm, half,
                           &gmin[0], &gh[0], &gn[0], stride, W, gvals, 0, 0, GW, False)
        # ---- particles (consume and clear the per-particle accumulators)
        if fast and n:
            fast_1d(n, &x[0, 0], &v[0, 0], &mass[0], &rad[0], P, &pi[0] if P else NULL,
                    &pj[0] if P else NULL, &pact[0] if P else NULL,
                    &prec[0, 0] if P else NULL, prec.shape[1], &pgeo[0, 0] if P else NULL,
                    &Lper[0], dz, gmin[0], gh[0], gn[0], ftype, cutoff, width, norm, half,
                    regroup_tol, &acc[0, 0], &gidx[0], W, le_f, le_g, le_s)
        for k in range(0 if fast else n):
            ap = &acc[k, 0]
            vol = 4.0 / 3.0 * M_PI * rad[k] * rad[k] * rad[k]
            vals[W_RHO] = mass[k]
            vals[W_NUM] = 1.0
            vals[W_VOL] = vol
            for a in range(3):
                vals[W_MOM + a] = mass[k] * v[k, a]
            for m in range(6):
                vals[W_MF + m] = mass[k] * v[k, SYM_A[m]] * v[k, SYM_B[m]]
                vals[W_FAB + m] = vol * ap[A_FAB + m]
                ap[A_FAB + m] = 0.0
            vals[W_Z] = ap[A_Z]
            ap[A_Z] = 0.0
            for m in range(9):
                B[m] = ap[A_B + m]
                ap[A_B + m] = 0.0
            gvals[G_RHO] = vals[W_RHO]
            for m in range(3):
                gvals[G_MOM + m] = vals[W_MOM + m]
            for m in range(6):
                gvals[G_MF + m] = vals[W_MF + m]
            if d == 0:
                for m in range(NPV):
                    W[m] += norm * vals[m]
                continue
            for a in range(d):
                xa[a] = x[k, dims[a]]
            nsh = nimages(d, &dims[0], xa, xa, &dlo[0], &dhi[0], &Lper[0], cutoff, shifts,
                          le_f, le_g, le_s)
            for s in range(nsh):
                for a in range(d):
                    xs[a] = xa[a] + shifts[s * d + a]
                point_item(d, xs, vals, NPV, 0, B, 9 if regroup else 0, W_CS, ftype, cutoff,
                           width, norm, half, &gmin[0], &gh[0], &gn[0], stride, W, gvals, NGP,
                           0, GW, want_grad)
        # ---- block layout of the output (see FUSED_LAYOUT)
        for gi in range(G):
            row = W + gi * NW
            out[gi] = row[W_RHO]
            out[G + gi] = row[W_NUM]
            out[2 * G + gi] = row[W_VOL]
            for a in range(3):
                out[3 * G + 3 * gi + a] = row[W_MOM + a]
            for m in range(9):
                out[6 * G + 9 * gi + m] = row[W_MF + SYM_OF[m]]
                out[15 * G + 9 * gi + m] = row[W_CS + m]
                out[24 * G + 9 * gi + m] = row[W_BS + m]
                out[39 * G + 9 * gi + m] = row[W_FAB + SYM_OF[m]]
            for a in range(3):
                out[33 * G + 3 * gi + a] = row[W_BF + a]
                out[36 * G + 3 * gi + a] = 0.0
            out[48 * G + gi] = row[W_Z]
            if want_grad:
                # density (3), momentum (3,3), momentum flux, contact, boundary stress (3,3,3)
                for a in range(3):
                    gout[3 * gi + a] = 0.0
                for m in range(9):
                    gout[3 * G + 9 * gi + m] = 0.0
                for m in range(27):
                    gout[12 * G + 27 * gi + m] = 0.0
                    gout[39 * G + 27 * gi + m] = 0.0
                    gout[66 * G + 27 * gi + m] = 0.0
                for s in range(d):
                    b = dims[s]
                    off = gi * NG * 3
                    gout[3 * gi + b] = GW[off + G_RHO * 3 + s]
                    for a in range(3):
                        gout[3 * G + 9 * gi + 3 * a + b] = GW[off + (G_MOM + a) * 3 + s]
                    for m in range(9):
                        gout[12 * G + 27 * gi + 3 * m + b] = GW[off + (G_MF + SYM_OF[m]) * 3 + s]
                        gout[39 * G + 27 * gi + 3 * m + b] = GW[off + (G_CS + m) * 3 + s]
                        gout[66 * G + 27 * gi + 3 * m + b] = GW[off + (G_BS + m) * 3 + s]


# ------------------------------------------------------------------------------------------
# Compiled every-step accumulation (runtime CG called from the engine's step loop)
#
# An Accumulator holds the time sum of the additive fields of a 1D grid (resolved axis dz,
# not periodic) over the evaluations inside its time window, in its own column layout (one
# row of NW doubles per grid point, see the AC_* enum). The engine calls ``accumulate`` (a
# C function with the Accumulator's state, cg_hook.pxd) after every ``every``-th step without
# the GIL; nothing is zeroed or copied per evaluation. Contact stress uses the exact 1D
# regrouping of runtime_sum (per-particle sums of f (x) r / r_z weighted with the compact
# cumulative function Psi, plus the steps between the contact's ends); polynomial functions
# evaluate phi and Psi by Horner's rule, the Gaussian phi by a product recurrence along the
# grid (two exp per particle) and Psi through erf.
import numpy as np

from pydpm._ext.cg_hook cimport CGView
from libc.stdlib cimport malloc, calloc, realloc, free
from cython.parallel cimport prange
from posix.time cimport clock_gettime, timespec, CLOCK_THREAD_CPUTIME_ID

cdef extern from *:
    """
    /* Small dense kernels of the compiled runtime coarse-graining (pydpm/_ext/cg.pyx): outer-product
       accumulation of moment rows and the +- update of per-particle contact sums. Rows hold 10
       doubles per moment (9 contact values are padded with a zero); SSE2 (baseline on x86-64) packs
       two doubles per operation, other targets use the plain loops. */
    #ifndef PYDPM_CG_MOMENTS_H
    #define PYDPM_CG_MOMENTS_H

    #if defined(__SSE2__)
    #include <emmintrin.h>
    #endif

    /* row[q * nv + m] += tp[q] * v[m], q < nq, m < nv (any nv) */
    static inline void cg_outer_add(double *__restrict row, const double *__restrict tp, int nq,
                                    const double *__restrict v, int nv)
    {
        for (int q = 0; q < nq; q++) {
            const double p = tp[q];
            double *__restrict r = row + q * nv;
            for (int m = 0; m < nv; m++)
                r[m] += p * v[m];
        }
    }

    /* the same for nv = 10 */
    static inline void cg_outer_add10(double *__restrict row, const double *__restrict tp, int nq,
                                      const double *__restrict v)
    {
    #if defined(__SSE2__)
        const __m128d v0 = _mm_loadu_pd(v), v1 = _mm_loadu_pd(v + 2), v2 = _mm_loadu_pd(v + 4);
        const __m128d v3 = _mm_loadu_pd(v + 6), v4 = _mm_loadu_pd(v + 8);
        for (int q = 0; q < nq; q++) {
            const __m128d p = _mm_set1_pd(tp[q]);
            double *r = row + 10 * q;
            _mm_storeu_pd(r, _mm_add_pd(_mm_loadu_pd(r), _mm_mul_pd(p, v0)));
            _mm_storeu_pd(r + 2, _mm_add_pd(_mm_loadu_pd(r + 2), _mm_mul_pd(p, v1)));
            _mm_storeu_pd(r + 4, _mm_add_pd(_mm_loadu_pd(r + 4), _mm_mul_pd(p, v2)));
            _mm_storeu_pd(r + 6, _mm_add_pd(_mm_loadu_pd(r + 6), _mm_mul_pd(p, v3)));
            _mm_storeu_pd(r + 8, _mm_add_pd(_mm_loadu_pd(r + 8), _mm_mul_pd(p, v4)));
        }
    #else
        cg_outer_add(row, tp, nq, v, 10);
    #endif
    }

    #endif

    /* Function multi-versioning: on x86-64 with GCC (>= 11) the particle kernels below are also
       compiled for x86-64-v4 (AVX-512) and x86-64-v3 (AVX2 + FMA), one chosen at load time for
       the machine. */
    #if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__) && __GNUC__ >= 11
    #define CG_CLONES __attribute__((target_clones("arch=x86-64-v4", "arch=x86-64-v3", "default")))
    #else
    #define CG_CLONES
    #endif

    /* The particle part of the polynomial moments (Lucy, linear: continuous phi and Phi) for the
       lean contact path (no fabric): for every particle its bucket key (the first grid point at
       or above, the first within reach below and the first out of reach above; see
       accumulate_body), then row[q * nk + m] += t^q val_m (q < 5) and, with contact sums (B !=
       NULL, rows of bstride, values from boff), row[kb + 10 q + m] += t^q B_m (q < 6, m < 9) with
       t = z - z_bucket. vals: 0 density, 1-3 momentum, 4-9 momentum flux (xx xy xz yy yz zz),
       10 number, 11 volume. zero_b: clear the B rows after reading them. Returns 0, or 2 if a
       bucket offset is out of range. */
    /* GCC vector extensions: 8, 4 and 2 doubles (a register each in the clone that has them,
       split into narrower ones otherwise; the 8-wide form only where cg_use_wide says so) */
    typedef double cg_v8 __attribute__((vector_size(64)));
    typedef double cg_v4 __attribute__((vector_size(32)));
    typedef double cg_v2 __attribute__((vector_size(16)));
    static inline __attribute__((always_inline)) cg_v8 cg_ld8(const double *p)
    { cg_v8 v; __builtin_memcpy(&v, p, sizeof v); return v; }
    static inline __attribute__((always_inline)) void cg_st8(double *p, cg_v8 v)
    { __builtin_memcpy(p, &v, sizeof v); }
    static inline __attribute__((always_inline)) cg_v4 cg_ld4(const double *p)
    { cg_v4 v; __builtin_memcpy(&v, p, sizeof v); return v; }
    static inline __attribute__((always_inline)) void cg_st4(double *p, cg_v4 v)
    { __builtin_memcpy(p, &v, sizeof v); }
    static inline __attribute__((always_inline)) cg_v2 cg_ld2(const double *p)
    { cg_v2 v; __builtin_memcpy(&v, p, sizeof v); return v; }
    static inline __attribute__((always_inline)) void cg_st2(double *p, cg_v2 v)
    { __builtin_memcpy(p, &v, sizeof v); }

    /* a particle's values: 0 density, 1-3 momentum, 4-9 momentum flux (xx xy xz yy yz zz),
       10 number, 11 volume */
    static inline __attribute__((always_inline)) void cg_particle_values(
        double mk, double v0, double v1, double v2, double r, double *__restrict vals)
    {
        vals[0] = mk;
        vals[1] = mk * v0;
        vals[2] = mk * v1;
        vals[3] = mk * v2;
        vals[4] = vals[1] * v0;
        vals[5] = vals[1] * v1;
        vals[6] = vals[1] * v2;
        vals[7] = vals[2] * v1;
        vals[8] = vals[2] * v2;
        vals[9] = vals[3] * v2;
        vals[10] = 1.0;
        vals[11] = 4.0 / 3.0 * M_PI * r * r * r;
    }

    /* y[0..n-1] += p x[0..n-1] (any n) */
    static inline __attribute__((always_inline)) void cg_axpyn(double *__restrict y, double p,
                                                              const double *__restrict x, int n)
    {
        const cg_v4 p4 = {p, p, p, p};
        int m = 0;
        for (; m + 4 <= n; m += 4)
            cg_st4(y + m, cg_ld4(y + m) + p4 * cg_ld4(x + m));
        for (; m < n; m++)
            y[m] += p * x[m];
    }

    /* y[0..9] += p x[0..9] */
    static inline __attribute__((always_inline)) void cg_axpy10(double *__restrict y, double p,
                                                               const double *__restrict x)
    {
        const cg_v4 p4 = {p, p, p, p};
        const cg_v2 p2 = {p, p};
        cg_st4(y, cg_ld4(y) + p4 * cg_ld4(x));
        cg_st4(y + 4, cg_ld4(y + 4) + p4 * cg_ld4(x + 4));
        cg_st2(y + 8, cg_ld2(y + 8) + p2 * cg_ld2(x + 8));
    }

    /* AVX-512 in the interleaved kernel: -1 not yet asked, 0 no, 1 yes (cg_set_wide: tests) */
    static int cg_wide = -1;
    static inline int cg_use_wide(void)
    {
        if (cg_wide < 0) {
    #if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__) && __GNUC__ >= 11
            __builtin_cpu_init();
            cg_wide = __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512dq") &&
                      __builtin_cpu_supports("avx512vl");
    #else
            cg_wide = 0;
    #endif
        }
        return cg_wide;
    }
    static int cg_set_wide(int on)
    {
        const int had = cg_use_wide();
        cg_wide = -1;
        if (on && cg_use_wide())
            return had;
        cg_wide = 0;
        return had;
    }

    /* The bucket key of a particle at z (see cg_poly_particles) and t = z - z_bucket. Returns
       2 (key not set) if z is NaN or a bucket offset is out of range. */
    static inline __attribute__((always_inline)) int cg_poly_key(
        double z, double gmin, double gh, double ih, int G, int ci, double cf, double tb, int A1,
        int *keyp, double *ttp)
    {
        const int A1A1 = A1 * A1, kc = ci * A1 + ci;
        double t = (z - gmin) * ih;
        int g, key;
        if (t >= ci + 2.0 && t < G - ci - 3.0) {
            /* reach within the grid: no clamping */
            const int gi = (int)t;
            const double fr = t - gi;
            g = gi + 1;
            key = g * A1A1 + kc + (fr < cf) * A1 + (fr + cf >= 1.0);
        } else {
            if (t != t)
                return 2;
            /* far outside the grid every index is clamped anyway */
            t = t < -tb ? -tb : (t > tb ? tb : t);
            const double ft = floor(t);
            const double fr = t - ft;
            const int g1 = (int)ft + 1;
            g = g1 < 0 ? 0 : (g1 > G ? G : g1);
            int lo = g1 - ci - (fr < cf);
            int hi = g1 + ci + (fr + cf >= 1.0);
            lo = lo < 0 ? 0 : (lo > G ? G : lo);
            hi = hi < 0 ? 0 : (hi > G ? G : hi);
            if ((unsigned)(g - lo) >= (unsigned)A1 || (unsigned)(hi - g) >= (unsigned)A1)
                return 2;
            key = (g * A1 + (g - lo)) * A1 + (hi - g);
        }
        *keyp = key;
        *ttp = z - (gmin + g * gh);
        return 0;
    }

    /* The moment row (of width mw in M) of the bucket of z, marked used, and t = z - z_bucket;
       NULL if z is NaN or a bucket offset is out of range (cg_poly_key) */
    static inline __attribute__((always_inline)) double *cg_poly_row(
        double z, double gmin, double gh, double ih, int G, int ci, double cf, double tb, int A1,
        unsigned char *__restrict used, double *__restrict M, int mw, double *tt)
    {
        int key;
        if (cg_poly_key(z, gmin, gh, ih, G, ci, cf, tb, A1, &key, tt))
            return NULL;
        used[key] = 1;
        return M + (Py_ssize_t)key * mw;
    }

    /* The contacts nearly perpendicular to the grid axis (Lucy; the engine's direct list, 11
       doubles each: z_a, z_b and f (x) r) with |z_a - z_b| < ctol, by the midpoint rule with its
       second-order term, int_0^1 phi = phi(u) + L^2/24 phi''(u) (u the midpoint, L = z_a -
       z_b), as moments of the bucket of u (the particles' keys, t = u - z_bucket): row key of Mp
       (CG_PW doubles) += T[m] t^q at 9 q + m (q < 5) and L^2/24 T[m] t^q at CG_PW2 + 9 q + m
       (q < 3, phi'' of degree 2), in 8 + 1 lanes. A pair costs the same on any grid, instead of
       a weight and 9 updates per grid point in its reach (a monolayer on a fine grid: every
       pair). The others are left to the caller. Returns 2 if a key is out of range (as
       cg_poly_key), else 0. */
    #define CG_PW 72
    #define CG_PW2 45
    CG_CLONES
    static int cg_pdir_moments(int nd, const double *__restrict pdir, double ctol, double gmin,
                               double gh, double ih, int G, double c, int A1,
                               double *__restrict Mp, unsigned char *__restrict usedp)
    {
        const double cih = c * ih;
        const int ci = (int)cih;
        const double cf = cih - ci, tb = G + ci + 4.0;
        if (ci + 2 > A1)
            return 2;
        for (int q = 0; q < nd; q++) {
            const double *e = pdir + 11 * (Py_ssize_t)q, za = e[0], zb = e[1];
            if (!(fabs(za - zb) < ctol))
                continue;
            const double u = 0.5 * (za + zb), qz = (za - zb) * (za - zb) / 24.0;
            double t;
            double *__restrict row = cg_poly_row(u, gmin, gh, ih, G, ci, cf, tb, A1, usedp, Mp,
                                                 CG_PW, &t);
            if (row == NULL)
                return 2;
            const double *T = e + 2;
            const cg_v8 T8 = cg_ld8(T);
            const double t2 = t * t;
            const double tp[5] = {1.0, t, t2, t2 * t, t2 * t2};
            for (int k = 0; k < 5; k++) {
                const double a = tp[k];
                const cg_v8 A = {a, a, a, a, a, a, a, a};
                double *y = row + 9 * k;
                cg_st8(y, cg_ld8(y) + A * T8);
                y[8] += a * T[8];
            }
            for (int k = 0; k < 3; k++) {
                const double a = qz * tp[k];
                const cg_v8 A = {a, a, a, a, a, a, a, a};
                double *y = row + CG_PW2 + 9 * k;
                cg_st8(y, cg_ld8(y) + A * T8);
                y[8] += a * T[8];
            }
        }
        return 0;
    }

    /* The bucket keys and t of particles k0 .. n-1 (cg_poly_key for each), 8 at a time with
       AVX-512 (x86-64 with GCC; the caller checks cg_use_wide): the z of 8 particles from three
       loads and two permutes, the clamped form of cg_poly_key (inside the grid the same key),
       t with the same fused multiply-add as the v4 clone's scalar form; the rest one by one.
       Returns 2 if a z is NaN or a bucket offset out of range (as cg_poly_key), else 0. */
    #if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__) && __GNUC__ >= 11
    #include <immintrin.h>
    #define CG_KEYS8 1
    __attribute__((target("avx512f,avx512dq,avx512vl,fma"))) static int cg_poly_keys8(
        int n, const double *__restrict x, int dz, double gmin, double gh, double ih, int G,
        int ci, double cf, double tb, int A1, int *__restrict skey, double *__restrict stt)
    {
        const __m512d vg = _mm512_set1_pd(gmin), vih = _mm512_set1_pd(ih);
        const __m512d vtb = _mm512_set1_pd(tb), vntb = _mm512_set1_pd(-tb);
        const __m512d vcf = _mm512_set1_pd(cf), vcf1 = _mm512_set1_pd(1.0 - cf);
        const __m512d vgh = _mm512_set1_pd(gh);
        const __m256i one = _mm256_set1_epi32(1), zero = _mm256_setzero_si256();
        const __m256i vG = _mm256_set1_epi32(G), vci = _mm256_set1_epi32(ci);
        const __m256i vA1 = _mm256_set1_epi32(A1);
        long long ja[8], jb[8];
        for (int i = 0; i < 8; i++) {
            const int e = dz + 3 * i;          /* the z of particle i among the 24 loaded */
            ja[i] = e < 16 ? e : 0;             /* from the first two loads */
            jb[i] = e < 16 ? i : 8 + (e - 16);  /* kept, or from the third */
        }
        const __m512i ia = _mm512_loadu_si512(ja), ib = _mm512_loadu_si512(jb);
        __mmask8 bad = 0;
        int k = 0;
        for (; k + 8 <= n; k += 8) {
            const double *p = x + 3 * (Py_ssize_t)k;
            const __m512d v0 = _mm512_loadu_pd(p), v1 = _mm512_loadu_pd(p + 8);
            const __m512d v2 = _mm512_loadu_pd(p + 16);
            const __m512d z = _mm512_permutex2var_pd(_mm512_permutex2var_pd(v0, ia, v1), ib, v2);
            __m512d t = _mm512_mul_pd(_mm512_sub_pd(z, vg), vih);
            bad |= _mm512_cmp_pd_mask(t, t, _CMP_UNORD_Q);
            t = _mm512_max_pd(vntb, _mm512_min_pd(vtb, t));
            const __m512d ft = _mm512_roundscale_pd(t, _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC);
            const __m512d fr = _mm512_sub_pd(t, ft);
            const __m256i g1 = _mm256_add_epi32(_mm512_cvttpd_epi32(ft), one);
            const __mmask8 a = _mm512_cmp_pd_mask(fr, vcf, _CMP_LT_OQ);
            const __mmask8 b = _mm512_cmp_pd_mask(fr, vcf1, _CMP_GE_OQ);
            const __m256i g = _mm256_min_epi32(_mm256_max_epi32(g1, zero), vG);
            const __m256i l0 = _mm256_sub_epi32(g1, vci), h0 = _mm256_add_epi32(g1, vci);
            __m256i lo = _mm256_mask_sub_epi32(l0, a, l0, one);
            __m256i hi = _mm256_mask_add_epi32(h0, b, h0, one);
            lo = _mm256_min_epi32(_mm256_max_epi32(lo, zero), vG);
            hi = _mm256_min_epi32(_mm256_max_epi32(hi, zero), vG);
            const __m256i dl = _mm256_sub_epi32(g, lo), dh = _mm256_sub_epi32(hi, g);
            bad |= _mm256_cmp_epu32_mask(dl, vA1, _MM_CMPINT_NLT) |
                   _mm256_cmp_epu32_mask(dh, vA1, _MM_CMPINT_NLT);
            const __m256i key = _mm256_add_epi32(
                _mm256_mullo_epi32(_mm256_add_epi32(_mm256_mullo_epi32(g, vA1), dl), vA1), dh);
            _mm256_storeu_si256((__m256i *)(skey + k), key);
            const __m512d zg = _mm512_fmadd_pd(_mm512_cvtepi32_pd(g), vgh, vg);
            _mm512_storeu_pd(stt + k, _mm512_sub_pd(z, zg));
        }
        for (; k < n; k++)
            if (cg_poly_key(x[3 * k + dz], gmin, gh, ih, G, ci, cf, tb, A1, skey + k, stt + k))
                return 2;
        return bad ? 2 : 0;
    }
    #else
    #define CG_KEYS8 0
    #endif

    /* The bucket-sorted form of the particle kernel (1: default; cg_set_sorted: tests); it
       prefetches the rows of the particle CG_PF places on in sorted order */
    #define CG_PF 8
    /* lanes of the general moment rows (values, pair sums, zeros) per power */
    #define CG_GEN_LANES 32
    static int cg_sorted = 1;
    static int cg_sorted_on(void) { return cg_sorted; }
    static int cg_set_sorted(int on)
    {
        const int had = cg_sorted;
        cg_sorted = on != 0;
        return had;
    }

    /* the interleaved rows' value vectors of one particle (10 values, its 9 pair sums from row
       b of 10, the zero pad), in 8 + 8 + 4 lanes (AVX-512) or 4 x 5; the row cleared if
       zero_b */
    static inline __attribute__((always_inline)) void cg_inter_v8(
        double mk, double p0, double p1, double p2, double v0, double v1, double v2,
        double *__restrict b, int zero_b, cg_v8 *V0, cg_v8 *V1, cg_v4 *V2)
    {
        *V0 = (cg_v8){mk, p0, p1, p2, p0 * v0, p0 * v1, p0 * v2, p1 * v1};
        *V1 = (cg_v8){p1 * v2, p2 * v2, b[0], b[1], b[2], b[3], b[4], b[5]};
        *V2 = cg_ld4(b + 6);      /* b[9]: the zero pad */
        if (zero_b) {
            const cg_v8 z8 = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
            const cg_v2 z2 = {0.0, 0.0};
            cg_st8(b, z8);
            cg_st2(b + 8, z2);
        }
    }
    static inline __attribute__((always_inline)) void cg_inter_v4(
        double mk, double p0, double p1, double p2, double v0, double v1, double v2,
        double *__restrict b, int zero_b, cg_v4 *V0, cg_v4 *V1, cg_v4 *V2, cg_v4 *V3,
        cg_v4 *V4)
    {
        *V0 = (cg_v4){mk, p0, p1, p2};
        *V1 = (cg_v4){p0 * v0, p0 * v1, p0 * v2, p1 * v1};
        *V2 = (cg_v4){p1 * v2, p2 * v2, b[0], b[1]};
        *V3 = cg_ld4(b + 2);
        *V4 = cg_ld4(b + 6);      /* b[9]: the zero pad */
        if (zero_b) {
            const cg_v4 z4 = {0.0, 0.0, 0.0, 0.0};
            const cg_v2 z2 = {0.0, 0.0};
            cg_st4(b, z4);
            cg_st4(b + 4, z4);
            cg_st2(b + 8, z2);
        }
    }

    /* particle s of the sorted order: t, mass, velocity, momentum and (hasb) its pair-sum
       row of 10, with the rows of the particle CG_PF places on prefetched */
    typedef struct { double tt, mk, v0, v1, v2, p0, p1, p2; double *b; } cg_pv;
    static inline __attribute__((always_inline)) cg_pv cg_sorted_get(
        int s, int n, const int *__restrict sord, double *__restrict B, const int hasb,
        const double *__restrict v, const double *__restrict mass, const double *__restrict stt)
    {
        const int k = sord[s];
        if (hasb && s + CG_PF < n) {
            const int kp = sord[s + CG_PF];
            __builtin_prefetch(B + (Py_ssize_t)10 * kp, 1);
            __builtin_prefetch(B + (Py_ssize_t)10 * kp + 8, 1);
            __builtin_prefetch(v + 3 * kp);
        }
        cg_pv P;
        P.tt = stt[k];
        P.mk = mass[k];
        P.v0 = v[3 * k];
        P.v1 = v[3 * k + 1];
        P.v2 = v[3 * k + 2];
        P.p0 = P.mk * P.v0;
        P.p1 = P.mk * P.v1;
        P.p2 = P.mk * P.v2;
        P.b = hasb ? B + (Py_ssize_t)10 * k : NULL;
        return P;
    }

    /* The bucket-sorted form of cg_poly_particles for its three layouts (form): the
       interleaved rows (1: 10 values and 9 contact sums, 6 powers), the kinetic rows (0: 10
       values, 5 powers, no contact sums) and the general rows (2: CG_GEN_LANES lanes per power,
       nk values, then 9 contact sums if B, 6 powers). The particles are counting-sorted by bucket key (skey, stt:
       key and t = z - z_bucket per particle; scnt: (G + 1) A1 A1 + 1 counters; sord: the
       order), and each bucket's sums of t^q val are made in registers over its particles and
       added to its moment row once, instead of a read-modify-write of the row (up to 960
       bytes, in L2 for large grids) per particle. */
    static inline __attribute__((always_inline)) int cg_poly_sorted(
        int n, const double *__restrict x, const double *__restrict v,
        const double *__restrict mass, int dz, double gmin, double gh, double ih, int G, int ci,
        double cf, double tb, int A1, int form, int wide, double *__restrict B, int zero_b,
        double *__restrict M, int mw, unsigned char *__restrict used, int *__restrict skey,
        int *__restrict sord, double *__restrict stt, int *__restrict scnt,
        const double *__restrict r, int nk, int bstride, int boff, int fab)
    {
        const int inter = form == 1;
        const int nbk = (G + 1) * A1 * A1;
        __builtin_memset(scnt, 0, (size_t)(nbk + 1) * sizeof(int));
    #if CG_KEYS8
        if (wide) {
            if (cg_poly_keys8(n, x, dz, gmin, gh, ih, G, ci, cf, tb, A1, skey, stt))
                return 2;
            for (int k = 0; k < n; k++)
                scnt[skey[k] + 1]++;
        } else
    #endif
        for (int k = 0; k < n; k++) {
            int key;
            double tt;
            if (cg_poly_key(x[3 * k + dz], gmin, gh, ih, G, ci, cf, tb, A1, &key, &tt))
                return 2;
            skey[k] = key;
            stt[k] = tt;
            scnt[key + 1]++;
        }
        for (int key = 0; key < nbk; key++)
            scnt[key + 1] += scnt[key];
        for (int k = 0; k < n; k++)
            sord[scnt[skey[k]]++] = k;
        /* now scnt[key] is the end of key's run in sord */
        int p = 0;
        while (p < n) {
            const int key = skey[sord[p]], e = scnt[key];
            used[key] = 1;
            double *__restrict row = M + (Py_ssize_t)key * mw;
            if (inter && wide) {
                cg_v8 a0[6], a1[6];
                cg_v4 a2[6];
                for (int q = 0; q < 6; q++) {
                    a0[q] = (cg_v8){0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
                    a1[q] = a0[q];
                    a2[q] = (cg_v4){0.0, 0.0, 0.0, 0.0};
                }
                for (int s = p; s < e; s++) {
                    const cg_pv P = cg_sorted_get(s, n, sord, B, 1, v, mass, stt);
                    const double tt = P.tt, mk = P.mk, v0 = P.v0, v1 = P.v1, v2 = P.v2;
                    const double p0 = P.p0, p1 = P.p1, p2 = P.p2;
                    double *__restrict b = P.b;
                    cg_v8 V0, V1;
                    cg_v4 V2;
                    cg_inter_v8(mk, p0, p1, p2, v0, v1, v2, b, zero_b, &V0, &V1, &V2);
                    const double t2 = tt * tt;
                    const double tp[6] = {1.0, tt, t2, t2 * tt, t2 * t2, t2 * t2 * tt};
                    /* V0 holds kinetic values only: their 6th power is never read */
                    for (int q = 0; q < 6; q++) {
                        const double pq = tp[q];
                        const cg_v8 P = {pq, pq, pq, pq, pq, pq, pq, pq};
                        const cg_v4 P4 = {pq, pq, pq, pq};
                        if (q < 5)
                            a0[q] += P * V0;
                        a1[q] += P * V1;
                        a2[q] += P4 * V2;
                    }
                }
                for (int q = 0; q < 6; q++) {
                    double *__restrict y = row + 20 * q;
                    if (q < 5)
                        cg_st8(y, cg_ld8(y) + a0[q]);
                    cg_st8(y + 8, cg_ld8(y + 8) + a1[q]);
                    cg_st4(y + 16, cg_ld4(y + 16) + a2[q]);
                }
            } else if (form == 2) {
                /* the general rows (cg_poly_particles CG_GEN_LANES): nk values, then the 9
                   pair sums (B != NULL), then zeros, 6 powers (the values' 6th is never
                   read); the lanes are filled through a buffer (nk varies) and summed in
                   vectors of 8: nv of them for powers 0 .. 4, those from v5 on for power 5
                   (the ones holding pair sums), so that the sums stay in registers */
                const int nl = nk + (B != NULL ? 9 : 0);
                const int nv = (nl + 7) / 8, v5 = B != NULL ? nk / 8 : nv;
                cg_v8 a[5][4], a5[4];
                for (int m = 0; m < 4; m++) {
                    for (int q = 0; q < 5; q++)
                        a[q][m] = (cg_v8){0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
                    a5[m] = a[0][m];
                }
                double buf[32] __attribute__((aligned(64)));
                for (int m = 0; m < 32; m++)
                    buf[m] = 0.0;
                for (int s = p; s < e; s++) {
                    const int k = sord[s];
                    if (s + CG_PF < n) {
                        const int kp = sord[s + CG_PF];
                        if (B != NULL) {
                            __builtin_prefetch(B + (Py_ssize_t)bstride * kp + boff, 1);
                            __builtin_prefetch(B + (Py_ssize_t)bstride * kp + boff + 8, 1);
                            if (fab)
                                __builtin_prefetch(B + (Py_ssize_t)bstride * kp + boff + 16, 1);
                        }
                        __builtin_prefetch(v + 3 * kp);
                    }
                    const double tt = stt[k];
                    double vals[20];
                    cg_particle_values(mass[k], v[3 * k], v[3 * k + 1], v[3 * k + 2], r[k],
                                       vals);
                    double *__restrict b = B != NULL ? B + (Py_ssize_t)bstride * k + boff
                                                     : NULL;
                    if (fab) {
                        for (int m = 0; m < 6; m++)
                            vals[12 + m] = vals[11] * b[10 + m];
                        vals[18] = b[16];
                    }
                    for (int m = 0; m < nk; m++)
                        buf[m] = vals[m];
                    if (b != NULL) {
                        for (int m = 0; m < 9; m++)
                            buf[nk + m] = b[m];
                        if (zero_b)
                            for (int m = 0; m < bstride; m++)
                                B[(Py_ssize_t)bstride * k + m] = 0.0;
                    }
                    const double t2 = tt * tt;
                    const double tp[6] = {1.0, tt, t2, t2 * tt, t2 * t2, t2 * t2 * tt};
                    const cg_v8 P5 = {tp[5], tp[5], tp[5], tp[5], tp[5], tp[5], tp[5], tp[5]};
    #define CG_GEN_VEC(M)                                                                  \
                    if (M < nv) {                                                          \
                        const cg_v8 V = cg_ld8(buf + 8 * M);                               \
                        for (int q = 0; q < 5; q++) {                                      \
                            const cg_v8 P = {tp[q], tp[q], tp[q], tp[q], tp[q], tp[q],     \
                                             tp[q], tp[q]};                                \
                            a[q][M] += P * V;                                              \
                        }                                                                  \
                        if (M >= v5)                                                       \
                            a5[M] += P5 * V;                                               \
                    }
                    CG_GEN_VEC(0)
                    CG_GEN_VEC(1)
                    CG_GEN_VEC(2)
                    CG_GEN_VEC(3)
    #undef CG_GEN_VEC
                }
                for (int m = 0; m < nv; m++) {
                    for (int q = 0; q < 5; q++) {
                        double *__restrict y = row + 32 * q + 8 * m;
                        cg_st8(y, cg_ld8(y) + a[q][m]);
                    }
                    if (m >= v5) {
                        double *__restrict y = row + 32 * 5 + 8 * m;
                        cg_st8(y, cg_ld8(y) + a5[m]);
                    }
                }
            } else if (inter) {
                cg_v4 a[6][5];
                for (int q = 0; q < 6; q++)
                    for (int m = 0; m < 5; m++)
                        a[q][m] = (cg_v4){0.0, 0.0, 0.0, 0.0};
                for (int s = p; s < e; s++) {
                    const cg_pv P = cg_sorted_get(s, n, sord, B, 1, v, mass, stt);
                    const double tt = P.tt, mk = P.mk, v0 = P.v0, v1 = P.v1, v2 = P.v2;
                    const double p0 = P.p0, p1 = P.p1, p2 = P.p2;
                    double *__restrict b = P.b;
                    cg_v4 V0, V1, V2, V3, V4;
                    cg_inter_v4(mk, p0, p1, p2, v0, v1, v2, b, zero_b, &V0, &V1, &V2, &V3,
                                &V4);
                    const double t2 = tt * tt;
                    const double tp[6] = {1.0, tt, t2, t2 * tt, t2 * t2, t2 * t2 * tt};
                    /* V0 and V1 hold kinetic values only: their 6th power is never read */
                    for (int q = 0; q < 6; q++) {
                        const double pq = tp[q];
                        const cg_v4 P = {pq, pq, pq, pq};
                        if (q < 5) {
                            a[q][0] += P * V0;
                            a[q][1] += P * V1;
                        }
                        a[q][2] += P * V2;
                        a[q][3] += P * V3;
                        a[q][4] += P * V4;
                    }
                }
                for (int q = 0; q < 6; q++)
                    for (int m = q < 5 ? 0 : 2; m < 5; m++) {
                        double *__restrict y = row + 20 * q + 4 * m;
                        cg_st4(y, cg_ld4(y) + a[q][m]);
                    }
            } else {
                /* kinetic rows: value m, power q at 10 q + m */
                cg_v4 a0[5], a1[5];
                cg_v2 a2[5];
                for (int q = 0; q < 5; q++) {
                    a0[q] = (cg_v4){0.0, 0.0, 0.0, 0.0};
                    a1[q] = a0[q];
                    a2[q] = (cg_v2){0.0, 0.0};
                }
                for (int s = p; s < e; s++) {
                    const cg_pv P = cg_sorted_get(s, n, sord, NULL, 0, v, mass, stt);
                    const double tt = P.tt, mk = P.mk, v0 = P.v0, v1 = P.v1, v2 = P.v2;
                    const double p0 = P.p0, p1 = P.p1, p2 = P.p2;
                    const cg_v4 V0 = {mk, p0, p1, p2};
                    const cg_v4 V1 = {p0 * v0, p0 * v1, p0 * v2, p1 * v1};
                    const cg_v2 V2 = {p1 * v2, p2 * v2};
                    const double t2 = tt * tt;
                    const double tp[5] = {1.0, tt, t2, t2 * tt, t2 * t2};
                    for (int q = 0; q < 5; q++) {
                        const double pq = tp[q];
                        const cg_v4 P = {pq, pq, pq, pq};
                        const cg_v2 P2 = {pq, pq};
                        a0[q] += P * V0;
                        a1[q] += P * V1;
                        a2[q] += P2 * V2;
                    }
                }
                for (int q = 0; q < 5; q++) {
                    double *__restrict y = row + 10 * q;
                    cg_st4(y, cg_ld4(y) + a0[q]);
                    cg_st4(y + 4, cg_ld4(y + 4) + a1[q]);
                    cg_st2(y + 8, cg_ld2(y + 8) + a2[q]);
                }
            }
            p = e;
        }
        return 0;
    }

    CG_CLONES
    static int cg_poly_particles(int n, const double *__restrict x, const double *__restrict v,
                                 const double *__restrict r, const double *__restrict mass,
                                 int dz, double gmin, double gh, double ih, int G, double c,
                                 int A1, int nk, double *__restrict B, int bstride, int boff,
                                 int zero_b, double *__restrict M, int mw, int ks, int kb,
                                 int bs, int fab, unsigned char *__restrict used,
                                 int *__restrict skey, int *__restrict sord,
                                 double *__restrict stt, int *__restrict scnt)
    {
        /* row layout: value m, power q at q * ks + m; contact sum m, power q at kb + q * bs + m
           (interleaved for nk = 10 with contact sums: ks = bs = 20, kb = 10, 6 powers of both) */
        const int inter = nk == 10 && ks == 20 && bs == 20 && kb == 10 && B != NULL &&
                          bstride == 10 && boff == 0 && !fab;
        /* bucket keys from one floor per particle: with t = (z - gmin) / gh = gi + fr and
           c / gh = ci + cf, the first grid point at or above is gi + 1, the first within reach
           below gi + 1 - ci - (fr < cf), the first out of reach above gi + 1 + ci + (fr + cf >=
           1), each clamped to 0 .. G (Lucy and linear are continuous at the piece boundaries:
           a point within rounding of one may be put on either side) */
        const double cih = c * ih;
        const int ci = (int)cih;
        const double cf = cih - ci, tb = G + ci + 4.0;
        const int wide = cg_use_wide();
        if (ci + 2 > A1)
            return 2;
        const int kin10 = nk == 10 && ks == 10 && B == NULL && !fab;
        /* the general rows (Accumulator: more than 10 values): ks = bs = CG_GEN_LANES,
           kb = nk, 6 powers */
        const int gen = ks == CG_GEN_LANES && bs == CG_GEN_LANES && kb == nk &&
                        nk + (B != NULL ? 9 : 0) <= CG_GEN_LANES && (!fab || B != NULL) &&
                        mw >= 6 * CG_GEN_LANES;
        if (cg_sorted && skey != NULL && (inter || kin10 || gen))
            return cg_poly_sorted(n, x, v, mass, dz, gmin, gh, ih, G, ci, cf, tb, A1,
                                  inter ? 1 : (kin10 ? 0 : 2), wide, B, zero_b, M, mw, used,
                                  skey, sord, stt, scnt, r, nk, bstride, boff, fab);
        for (int k = 0; k < n; k++) {
            const double z = x[3 * k + dz], mk = mass[k];
            const double v0 = v[3 * k], v1 = v[3 * k + 1], v2 = v[3 * k + 2];
            double tt;
            double *__restrict row = cg_poly_row(z, gmin, gh, ih, G, ci, cf, tb, A1, used, M, mw,
                                                 &tt);
            if (row == NULL)
                return 2;
            double tp[6];
            tp[0] = 1.0;
            tp[1] = tt;
            tp[2] = tt * tt;
            tp[3] = tp[2] * tt;
            tp[4] = tp[2] * tp[2];
            tp[5] = tp[4] * tt;
            if (inter) {
                /* one 20-wide value vector (10 values, 9 contact sums and the rows' zero pad)
                   times 6 powers (the kinetic values' 6th power is never read): in 8 + 8 + 4
                   lanes where the machine has AVX-512 (3 registers; chosen at run time, since
                   the clones share this source), else 4 x 5 (AVX2 registers, SSE2 pairs) */
                double *__restrict b = B + (Py_ssize_t)bstride * k + boff;
                const double p0 = mk * v0, p1 = mk * v1, p2 = mk * v2;
                if (wide) {
                    cg_v8 V0, V1;
                    cg_v4 V2;
                    cg_inter_v8(mk, p0, p1, p2, v0, v1, v2, b, zero_b, &V0, &V1, &V2);
                    for (int q = 0; q < 6; q++) {
                        const double p = tp[q];
                        const cg_v8 P = {p, p, p, p, p, p, p, p};
                        const cg_v4 P4 = {p, p, p, p};
                        double *__restrict y = row + 20 * q;
                        cg_st8(y, cg_ld8(y) + P * V0);
                        cg_st8(y + 8, cg_ld8(y + 8) + P * V1);
                        cg_st4(y + 16, cg_ld4(y + 16) + P4 * V2);
                    }
                    continue;
                }
                cg_v4 V0, V1, V2, V3, V4;
                cg_inter_v4(mk, p0, p1, p2, v0, v1, v2, b, zero_b, &V0, &V1, &V2, &V3, &V4);
                for (int q = 0; q < 6; q++) {
                    const double p = tp[q];
                    const cg_v4 P = {p, p, p, p};
                    double *__restrict y = row + 20 * q;
                    cg_st4(y, cg_ld4(y) + P * V0);
                    cg_st4(y + 4, cg_ld4(y + 4) + P * V1);
                    cg_st4(y + 8, cg_ld4(y + 8) + P * V2);
                    cg_st4(y + 12, cg_ld4(y + 12) + P * V3);
                    cg_st4(y + 16, cg_ld4(y + 16) + P * V4);
                }
                continue;
            }
            double vals[20];
            cg_particle_values(mk, v0, v1, v2, r[k], vals);
            if (fab) {
                /* the fabric (volume-weighted) and contact count from the pair-sum row */
                const double *bf = B + (Py_ssize_t)bstride * k + boff;
                for (int m = 0; m < 6; m++)
                    vals[12 + m] = vals[11] * bf[10 + m];
                vals[18] = bf[16];
            }
            if (nk == 10 && ks == 10) {
                for (int q = 0; q < 5; q++)
                    cg_axpy10(row + 10 * q, tp[q], vals);
            } else {
                for (int q = 0; q < 5; q++)
                    cg_axpyn(row + q * ks, tp[q], vals, nk);
            }
            if (B != NULL) {
                double *__restrict b = B + (Py_ssize_t)bstride * k + boff;
                double bv[10];
                for (int m = 0; m < 9; m++)
                    bv[m] = b[m];
                bv[9] = 0.0;
                if (zero_b)
                    for (int m = 0; m < bstride; m++)
                        B[(Py_ssize_t)bstride * k + m] = 0.0;
                double *__restrict rb = row + kb;
                for (int q = 0; q < 6; q++)
                    cg_axpy10(rb + bs * q, tp[q], bv);
            }
        }
        return 0;
    }

    /* The Gaussian's exact classification of the points in reach of a particle at z: i0 the
       first with z_g - z > -c, i1 the first after it with z_g - z >= c (each from its estimate,
       corrected with the same comparisons: z_g - z grows with g) */
    static inline __attribute__((always_inline)) void cg_gauss_reach(
        double z, double gmin, double gh, double ih, int G, double c, int *i0p, int *i1p)
    {
        const double s = (z - c - gmin) * ih;
        int i0 = s <= 0.0 ? 0 : (s >= G ? G : (int)s + ((double)(int)s < s));
        while (i0 > 0 && gmin + (i0 - 1) * gh - z > -c)
            i0--;
        while (i0 < G && gmin + i0 * gh - z <= -c)
            i0++;
        const double s1 = (z + c - gmin) * ih;
        int i1 = s1 <= 0.0 ? 0 : (s1 >= G ? G : (int)s1 + ((double)(int)s1 < s1));
        if (i1 < i0)
            i1 = i0;
        while (i1 > i0 && gmin + (i1 - 1) * gh - z >= c)
            i1--;
        while (i1 < G && gmin + i1 * gh - z < c)
            i1++;
        *i0p = i0;
        *i1p = i1;
    }

    /* The Gaussian's particle part without contact sums (density, momentum, momentum flux,
       number and volume; nk <= 12): every particle's values times phi on the grid points with
       |z_g - z| < c (classified exactly), phi by the product recurrence of exp, into rows of nw
       of W. */
    CG_CLONES
    static void cg_gauss_particles(int n, const double *__restrict x, const double *__restrict v,
                                   const double *__restrict r, const double *__restrict mass,
                                   int dz, double gmin, double gh, double ih, int G, double c,
                                   double aa, double norm, int nk, double *__restrict W, int nw)
    {
        const double qq = exp(-2.0 * aa * gh * gh);
        for (int k = 0; k < n; k++) {
            const double z = x[3 * k + dz];
            double vals[12];
            cg_particle_values(mass[k], v[3 * k], v[3 * k + 1], v[3 * k + 2], r[k], vals);
            int i0, i1;
            cg_gauss_reach(z, gmin, gh, ih, G, c, &i0, &i1);
            if (i1 <= i0)
                continue;
            const double u = gmin + i0 * gh - z;
            double E = exp(-aa * u * u);
            double R = exp(-aa * (2.0 * u * gh + gh * gh));
            double qk = qq;
            for (int g = i0; g < i1; g++) {
                const double wgt = norm * E;
                E *= R;
                R *= qk;
                if (nk == 10)
                    cg_axpy10(W + (Py_ssize_t)g * nw, wgt, vals);
                else
                    cg_axpyn(W + (Py_ssize_t)g * nw, wgt, vals, nk);
            }
        }
    }

    /* y[k] = erf(x[k]), k < m: glibc's vector erf (libmvec, 4 lanes with AVX2, else 2) where
       the build found it (PYDPM_MVEC), else the scalar one */
    #if defined(PYDPM_MVEC) && defined(__x86_64__) && defined(__GNUC__)
    #include <immintrin.h>
    extern __m128d _ZGVbN2v_erf(__m128d);
    extern __m256d _ZGVdN4v_erf(__m256d);
    __attribute__((target("avx2"))) static void cg_erf_avx2(const double *x, double *y, int m)
    {
        int k = 0;
        for (; k + 4 <= m; k += 4)
            _mm256_storeu_pd(y + k, _ZGVdN4v_erf(_mm256_loadu_pd(x + k)));
        if (k < m) {
            double a[4] = {0.0, 0.0, 0.0, 0.0}, b[4];
            for (int j = k; j < m; j++)
                a[j - k] = x[j];
            _mm256_storeu_pd(b, _ZGVdN4v_erf(_mm256_loadu_pd(a)));
            for (int j = k; j < m; j++)
                y[j] = b[j - k];
        }
    }
    static void cg_erf_sse(const double *x, double *y, int m)
    {
        int k = 0;
        for (; k + 2 <= m; k += 2)
            _mm_storeu_pd(y + k, _ZGVbN2v_erf(_mm_loadu_pd(x + k)));
        if (k < m) {
            double b[2];
            _mm_storeu_pd(b, _ZGVbN2v_erf(_mm_set_pd(0.0, x[k])));
            y[k] = b[0];
        }
    }
    /* AVX-512: 8 lanes (the Gaussian's sorted kernels call it with one particle's 5-8
       points) */
    extern __m512d _ZGVeN8v_erf(__m512d);
    extern __m512d _ZGVeN8v_exp(__m512d);
    __attribute__((target("avx512f"))) static void cg_erf_avx512(const double *x, double *y,
                                                                 int m)
    {
        for (int k = 0; k < m; k += 8) {
            const __mmask8 mk = m - k >= 8 ? 0xFF : (__mmask8)((1u << (m - k)) - 1u);
            const __m512d e = _ZGVeN8v_erf(_mm512_maskz_loadu_pd(mk, x + k));
            _mm512_mask_storeu_pd(y + k, mk, e);
        }
    }
    __attribute__((target("avx512f"))) static void cg_exp_avx512(const double *x, double *y,
                                                                 int m)
    {
        for (int k = 0; k < m; k += 8)
            _mm512_storeu_pd(y + k, _ZGVeN8v_exp(_mm512_loadu_pd(x + k)));
    }
    /* -1 not yet asked, 0 SSE2, 1 AVX2, 2 AVX-512 */
    static int cg_erf_wide = -1;
    static inline void cg_erf_init(void)
    {
        if (cg_erf_wide < 0) {
            __builtin_cpu_init();
            cg_erf_wide = __builtin_cpu_supports("avx512f") ? 2
                          : (__builtin_cpu_supports("avx2") != 0);
        }
    }
    static void cg_erf_init_now(void) { cg_erf_init(); }
    static void cg_erf_many(const double *x, double *y, int m)
    {
        cg_erf_init();
        if (cg_erf_wide == 2)
            cg_erf_avx512(x, y, m);
        else if (cg_erf_wide)
            cg_erf_avx2(x, y, m);
        else
            cg_erf_sse(x, y, m);
    }
    /* y[k] = exp(x[k]), k < m (m a multiple of 4): libmvec's vector exp */
    extern __m128d _ZGVbN2v_exp(__m128d);
    extern __m256d _ZGVdN4v_exp(__m256d);
    __attribute__((target("avx2"))) static void cg_exp_avx2(const double *x, double *y, int m)
    {
        for (int k = 0; k < m; k += 4)
            _mm256_storeu_pd(y + k, _ZGVdN4v_exp(_mm256_loadu_pd(x + k)));
    }
    static void cg_exp_many4(const double *x, double *y, int m)
    {
        cg_erf_init();
        if (cg_erf_wide == 2 && m % 8 == 0) {
            cg_exp_avx512(x, y, m);
            return;
        }
        if (cg_erf_wide) {
            cg_exp_avx2(x, y, m);
            return;
        }
        for (int k = 0; k < m; k += 2)
            _mm_storeu_pd(y + k, _ZGVbN2v_exp(_mm_loadu_pd(x + k)));
    }
    #define CG_MVEC 1
    #else
    static void cg_erf_init_now(void) {}
    static void cg_erf_many(const double *x, double *y, int m)
    {
        for (int k = 0; k < m; k++)
            y[k] = erf(x[k]);
    }
    static void cg_exp_many4(const double *x, double *y, int m)
    {
        for (int k = 0; k < m; k++)
            y[k] = exp(x[k]);
    }
    #define CG_MVEC 0
    #endif

    /* The Gaussian's particle part without contact sums (as cg_gauss_particles), bucket-
       sorted: a particle whose points in reach are i0 .. i0 + m - 1 (classified exactly as
       there) has, with t = z - z_i0, weights norm exp(-aa (o gh - t)^2) = norm C_o e y^o on
       point i0 + o, with C_o = exp(-aa (o gh)^2), e = exp(-aa t^2) and y = exp(2 aa gh t)
       (all factors within e^+-18 for a cutoff of 3 widths). The particles are counting-sorted
       by (i0, m), each bucket's sums of e y^o val are made in registers and added to its m
       rows once, instead of m read-modify-writes per particle; e and y come from a vector exp
       in blocks of 8 particles. m <= CG_GM (else returns 1 and does nothing: the caller uses
       cg_gauss_particles). skey, sord (n ints), se, sy (n doubles), scnt ((G + 1) (CG_GM + 1)
       + 1 ints) are scratch. */
    #define CG_GM 8
    /* particle k's phi-weighted values added to a bucket's sums a0, a1 on its M points */
    static inline __attribute__((always_inline)) void cg_gauss_values_add(
        const int M, int k, const double *__restrict v, const double *__restrict mass,
        const double *__restrict r, const double *__restrict se, const double *__restrict sy,
        cg_v8 *__restrict a0, cg_v4 *__restrict a1)
    {
        double vals[12];
        cg_particle_values(mass[k], v[3 * k], v[3 * k + 1], v[3 * k + 2], r[k], vals);
        const cg_v8 V0 = {vals[0], vals[1], vals[2], vals[3], vals[4], vals[5], vals[6],
                          vals[7]};
        const cg_v4 V1 = {vals[8], vals[9], vals[10], vals[11]};
        const double y = sy[k];
        double wq = se[k];
        for (int o = 0; o < M; o++) {
            const cg_v8 P = {wq, wq, wq, wq, wq, wq, wq, wq};
            const cg_v4 P4 = {wq, wq, wq, wq};
            a0[o] += P * V0;
            a1[o] += P4 * V1;
            wq *= y;
        }
    }

    /* a bucket's value sums times C_o into its rows i0 .. i0 + M - 1 of W */
    static inline __attribute__((always_inline)) void cg_gauss_values_flush(
        const int M, double *__restrict W, int nw, int i0, int nk, const double *__restrict Cn,
        const cg_v8 *__restrict a0, const cg_v4 *__restrict a1)
    {
        for (int o = 0; o < M; o++) {
            double *__restrict row = W + (Py_ssize_t)(i0 + o) * nw;
            double t[12];
            cg_st8(t, a0[o]);
            cg_st4(t + 8, a1[o]);
            for (int m = 0; m < nk; m++)
                row[m] += Cn[o] * t[m];
        }
    }

    static inline __attribute__((always_inline)) void cg_gauss_bucket(
        const int M, int p, int e_, const int *__restrict sord, const double *__restrict v,
        const double *__restrict mass, const double *__restrict r, const double *__restrict se,
        const double *__restrict sy, double *__restrict W, int nw, int i0, int nk,
        const double *__restrict Cn)
    {
        cg_v8 a0[CG_GM];
        cg_v4 a1[CG_GM];
        for (int o = 0; o < M; o++) {
            a0[o] = (cg_v8){0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
            a1[o] = (cg_v4){0.0, 0.0, 0.0, 0.0};
        }
        for (int s = p; s < e_; s++) {
            const int k = sord[s];
            if (s + CG_PF < e_)
                __builtin_prefetch(v + 3 * sord[s + CG_PF]);
            cg_gauss_values_add(M, k, v, mass, r, se, sy, a0, a1);
        }
        cg_gauss_values_flush(M, W, nw, i0, nk, Cn, a0, a1);
    }

    /* The sorted Gaussian kernels' first passes: every particle's key i0 (CG_GM + 1) + m
       (points i0 .. i0 + m - 1 in reach), se = e = exp(-aa t^2) and sy = y = exp(2 aa gh t)
       with t = z - z_i0 (vector exp in blocks of 8), and Cn[o] = norm exp(-aa (o gh)^2).
       Returns 1 (a NaN, or more than CG_GM points in reach: the caller takes the per-point
       form) or 0. */
    static inline __attribute__((always_inline)) int cg_gauss_keys(
        int n, const double *__restrict x, int dz, double gmin, double gh, double ih, int G,
        double c, double aa, double norm, int *__restrict skey, double *__restrict se,
        double *__restrict sy, double *__restrict Cn)
    {
        const int A = CG_GM + 1;
        for (int o = 0; o < CG_GM; o++)
            Cn[o] = norm * exp(-aa * (o * gh) * (o * gh));
        for (int k = 0; k < n; k++) {
            const double z = x[3 * k + dz];
            if (z != z)
                return 1;
            int i0, i1;
            cg_gauss_reach(z, gmin, gh, ih, G, c, &i0, &i1);
            if (i1 - i0 > CG_GM)
                return 1;
            skey[k] = i0 * A + (i1 - i0);
            se[k] = z - (gmin + i0 * gh);
        }
        double ea[8], ya[8];
        for (int k0 = 0; k0 < n; k0 += 8) {
            const int k1 = k0 + 8 < n ? k0 + 8 : n;
            for (int k = k0; k < k0 + 8; k++) {
                const double t = k < k1 ? se[k] : 0.0;
                ea[k - k0] = -aa * t * t;
                ya[k - k0] = 2.0 * aa * gh * t;
            }
            cg_exp_many4(ea, ea, 8);
            cg_exp_many4(ya, ya, 8);
            for (int k = k0; k < k1; k++) {
                se[k] = ea[k - k0];
                sy[k] = ya[k - k0];
            }
        }
        return 0;
    }

    /* The walk over the sorted buckets (keys i0 A + m, runs p .. e_ - 1 of sord, nin in all):
       BUCKET(MM) with the number of points MM a constant in each copy */
    #define CG_GAUSS_WALK(BUCKET)                                                          \
        for (int p = 0; p < nin;) {                                                        \
            const int key = skey[sord[p]], e_ = scnt[key];                                 \
            const int i0 = key / A, m = key % A;                                           \
            switch (m) {                                                                   \
            case 1: BUCKET(1); break;                                                      \
            case 2: BUCKET(2); break;                                                      \
            case 3: BUCKET(3); break;                                                      \
            case 4: BUCKET(4); break;                                                      \
            case 5: BUCKET(5); break;                                                      \
            case 6: BUCKET(6); break;                                                      \
            case 7: BUCKET(7); break;                                                      \
            case 8: BUCKET(8); break;                                                      \
            }                                                                              \
            p = e_;                                                                        \
        }

    /* The particles with a point in reach counting-sorted by key into sord; then scnt[key] is
       the end of key's run. Returns their number. */
    static inline __attribute__((always_inline)) int cg_gauss_sort(
        int n, int G, const int *__restrict skey, int *__restrict sord, int *__restrict scnt)
    {
        const int A = CG_GM + 1, nbk = (G + 1) * A;
        __builtin_memset(scnt, 0, (size_t)(nbk + 1) * sizeof(int));
        for (int k = 0; k < n; k++)
            if (skey[k] % A)
                scnt[skey[k] + 1]++;
        for (int key = 0; key < nbk; key++)
            scnt[key + 1] += scnt[key];
        for (int k = 0; k < n; k++)
            if (skey[k] % A)
                sord[scnt[skey[k]]++] = k;
        return scnt[nbk];
    }

    CG_CLONES
    static int cg_gauss_sorted(int n, const double *__restrict x, const double *__restrict v,
                               const double *__restrict r, const double *__restrict mass,
                               int dz, double gmin, double gh, double ih, int G, double c,
                               double aa, double norm, int nk, double *__restrict W, int nw,
                               int *__restrict skey, int *__restrict sord,
                               double *__restrict se, double *__restrict sy,
                               int *__restrict scnt)
    {
        const int A = CG_GM + 1;
        double Cn[CG_GM];
        if (cg_gauss_keys(n, x, dz, gmin, gh, ih, G, c, aa, norm, skey, se, sy, Cn))
            return 1;
        const int nin = cg_gauss_sort(n, G, skey, sord, scnt);
    #define CG_GB(MM) cg_gauss_bucket(MM, p, e_, sord, v, mass, r, se, sy, W, nw, i0, nk, Cn)
        CG_GAUSS_WALK(CG_GB)
    #undef CG_GB
        return 0;
    }

    /* The Gaussian's particle part with the engine's pair sums (contact stress, no fabric;
       nk <= 12): cg_gauss_particles' phi-weighted values, and the pair-sum row B (9 values,
       rows of pw, cleared as read) times the non-compact Phi = norm (half +- gc erf(|u| sq))
       on the points in reach, into W's columns acs..; the saturated Phi above reach is left
       to the caller through sat ((G + 1) x 9: the sums by first point beyond reach). */
    #define CG_GPTS 64
    CG_CLONES
    static void cg_gauss_sums_particles(int n, const double *__restrict x,
                                        const double *__restrict v, const double *__restrict r,
                                        const double *__restrict mass, int dz, double gmin,
                                        double gh, double ih, int G, double c, double aa,
                                        double norm, int nk, double *__restrict W, int nw,
                                        int acs, double *__restrict B, int pw, double half,
                                        double gc, double sq, double *__restrict sat)
    {
        const double qq = exp(-2.0 * aa * gh * gh);
        double ua[CG_GPTS], ea[CG_GPTS];
        for (int k = 0; k < n; k++) {
            const double z = x[3 * k + dz];
            double vals[12], bv[10];
            cg_particle_values(mass[k], v[3 * k], v[3 * k + 1], v[3 * k + 2], r[k], vals);
            double *__restrict b = B + (Py_ssize_t)pw * k;
            for (int m = 0; m < 9; m++)
                bv[m] = b[m];
            bv[9] = 0.0;
            for (int m = 0; m < pw; m++)
                b[m] = 0.0;
            int i0, i1;
            cg_gauss_reach(z, gmin, gh, ih, G, c, &i0, &i1);
            for (int m = 0; m < 9; m++)
                sat[9 * i1 + m] += bv[m];
            if (i1 <= i0)
                continue;
            const int np = i1 - i0;
            if (np <= CG_GPTS) {
                for (int g = i0; g < i1; g++)
                    ua[g - i0] = fabs(gmin + g * gh - z) * sq;
                cg_erf_many(ua, ea, np);
            }
            const double u0 = gmin + i0 * gh - z;
            double E = exp(-aa * u0 * u0);
            double R = exp(-aa * (2.0 * u0 * gh + gh * gh));
            double qk = qq;
            for (int g = i0; g < i1; g++) {
                const double wgt = norm * E;
                E *= R;
                R *= qk;
                double *__restrict row = W + (Py_ssize_t)g * nw;
                if (nk == 10)
                    cg_axpy10(row, wgt, vals);
                else
                    cg_axpyn(row, wgt, vals, nk);
                const double u = gmin + g * gh - z;
                const double e = np <= CG_GPTS ? ea[g - i0] : erf(fabs(u) * sq);
                const double ps = gc * e;
                cg_axpy10(row + acs, u >= 0.0 ? norm * (half + ps) : norm * (half - ps), bv);
            }
        }
    }

    /* cg_gauss_sums_particles bucket-sorted (as cg_gauss_sorted): per bucket of particles with
       the same points in reach i0 .. i0 + m - 1, the phi-weighted values as there (norm C_o e
       y^o), the Phi-weighted pair sums (Phi from the vector erf of each particle's m
       distances) and the pair sums' total for sat (at i0 + m) summed in registers and added
       once. Returns 1 (nothing done) if a particle has more than CG_GM points in reach. */
    static inline __attribute__((always_inline)) void cg_gauss_sums_bucket(
        const int M, int p, int e_, const int *__restrict sord, const double *__restrict x,
        int dz, const double *__restrict v, const double *__restrict mass,
        const double *__restrict r, const double *__restrict se, const double *__restrict sy,
        double *__restrict W, int nw, int acs, double *__restrict B, int pw, double *sat,
        int i0, int nk, const double *__restrict Cn, double gmin, double gh, double norm,
        double half, double gc, double sq)
    {
        cg_v8 a0[CG_GM], b0[CG_GM];
        cg_v4 a1[CG_GM];
        double b1[CG_GM];
        double bs[9] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
        for (int o = 0; o < M; o++) {
            a0[o] = (cg_v8){0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
            b0[o] = a0[o];
            a1[o] = (cg_v4){0.0, 0.0, 0.0, 0.0};
            b1[o] = 0.0;
        }
        double zg[CG_GM];
        for (int o = 0; o < M; o++)
            zg[o] = gmin + (i0 + o) * gh;
        for (int s = p; s < e_; s++) {
            const int k = sord[s];
            if (s + CG_PF < e_) {
                const int kp = sord[s + CG_PF];
                __builtin_prefetch(v + 3 * kp);
                __builtin_prefetch(B + (Py_ssize_t)pw * kp, 1);
                __builtin_prefetch(B + (Py_ssize_t)pw * kp + 8, 1);
            }
            const double z = x[3 * k + dz];
            cg_gauss_values_add(M, k, v, mass, r, se, sy, a0, a1);
            double *__restrict b = B + (Py_ssize_t)pw * k;
            const cg_v8 BV = cg_ld8(b);
            const double b8 = b[8];
            for (int m = 0; m < 9; m++)
                bs[m] += b[m];
            for (int m = 0; m < pw; m++)
                b[m] = 0.0;
            double ua[CG_GM], ea[CG_GM];
            for (int o = 0; o < M; o++)
                ua[o] = fabs(zg[o] - z) * sq;
            cg_erf_many(ua, ea, M);
            for (int o = 0; o < M; o++) {
                const double ps = gc * ea[o];
                const double ph = zg[o] - z >= 0.0 ? norm * (half + ps) : norm * (half - ps);
                const cg_v8 PH = {ph, ph, ph, ph, ph, ph, ph, ph};
                b0[o] += PH * BV;
                b1[o] += ph * b8;
            }
        }
        cg_gauss_values_flush(M, W, nw, i0, nk, Cn, a0, a1);
        for (int o = 0; o < M; o++) {
            double *__restrict row = W + (Py_ssize_t)(i0 + o) * nw;
            double t[8];
            cg_st8(t, b0[o]);
            for (int m = 0; m < 8; m++)
                row[acs + m] += t[m];
            row[acs + 8] += b1[o];
        }
        for (int m = 0; m < 9; m++)
            sat[9 * (i0 + M) + m] += bs[m];
    }

    CG_CLONES
    static int cg_gauss_sums_sorted(int n, const double *__restrict x,
                                    const double *__restrict v, const double *__restrict r,
                                    const double *__restrict mass, int dz, double gmin,
                                    double gh, double ih, int G, double c, double aa,
                                    double norm, int nk, double *__restrict W, int nw, int acs,
                                    double *__restrict B, int pw, double half, double gc,
                                    double sq, double *__restrict sat, int *__restrict skey,
                                    int *__restrict sord, double *__restrict se,
                                    double *__restrict sy, int *__restrict scnt)
    {
        const int A = CG_GM + 1;
        double Cn[CG_GM];
        if (cg_gauss_keys(n, x, dz, gmin, gh, ih, G, c, aa, norm, skey, se, sy, Cn))
            return 1;
        for (int k = 0; k < n; k++) {
            if (skey[k] % A == 0) {
                /* no point in reach: only the saturated Phi beyond (at i0 = i1) */
                double *__restrict b = B + (Py_ssize_t)pw * k;
                const int i0 = skey[k] / A;
                for (int m = 0; m < 9; m++)
                    sat[9 * i0 + m] += b[m];
                for (int m = 0; m < pw; m++)
                    b[m] = 0.0;
            }
        }
        const int nin = cg_gauss_sort(n, G, skey, sord, scnt);
    #define CG_GSB(MM) cg_gauss_sums_bucket(MM, p, e_, sord, x, dz, v, mass, r, se, sy, W, nw,  \
                                            acs, B, pw, sat, i0, nk, Cn, gmin, gh, norm, half, \
                                            gc, sq)
        CG_GAUSS_WALK(CG_GSB)
    #undef CG_GSB
        return 0;
    }

    static inline double cg_min_image(double d, double L)
    {
        if (L > 0.0 && (d > 0.5 * L || d < -0.5 * L))
            return d - L * nearbyint(d / L);
        return d;
    }

    /* r = x_i - x_j, the minimum image (periods L, 0: not periodic); under Lees-Edwards (lef >=
       0: flow axis lef, gradient axis leg, offset les) an image across the sheared face is
       shifted by the offset along the flow, as the engine's pair loop forms it (x_i - x_j +
       image L + image_g les e_f) */
    static inline void cg_pair_branch(const double *xi, const double *xj, const double *L,
                                      int lef, int leg, double les, double *r)
    {
        for (int a = 0; a < 3; a++)
            r[a] = xi[a] - xj[a];
        if (lef >= 0 && L[leg] > 0.0) {
            const double ng = nearbyint(r[leg] / L[leg]);
            if (ng != 0.0) {
                r[leg] = r[leg] - ng * L[leg];
                r[lef] = r[lef] - ng * les;
            }
        }
        for (int a = 0; a < 3; a++)
            r[a] = cg_min_image(r[a], L[a]);
    }

    /* The lean pair loop of the polynomial path: for every active pair with |r_z| >= ctol,
       acc[i] -= f (x) r / r_z and acc[j] += f (x) r / r_z (rows of 10, the last one padding;
       pairsum.h). The pairs are sorted by i: i's share is summed in a local row while i repeats.
       The indices of the pairs with |r_z| < ctol are written to direct[]; returns their
       number. perz (axis dz periodic): the pairs whose branch vector crosses the period along
       dz are written there too (their line integrals are scattered whole: the per-particle
       form would put their ends at the positions inside the period). */
    #include "pairsum.h"
    static int cg_pair_sums(int P, const int *__restrict pi, const int *__restrict pj,
                            const unsigned char *__restrict pact, const double *__restrict pf,
                            const double *__restrict x, double L0, double L1, double L2, int dz,
                            double ctol, double *__restrict acc, int *__restrict direct,
                            int perz, int lef, int leg, double les)
    {
        const double Lg[3] = {L0, L1, L2};
        int nd = 0, cur = -1;
        double share[10] = {0};
        for (int k = 0; k < P; k++) {
            if (!pact[k])
                continue;
            const int i = pi[k], j = pj[k];
            const double *xi = x + 3 * i, *xj = x + 3 * j, *f = pf + 3 * k;
            double d[3];
            cg_pair_branch(xi, xj, Lg, lef, leg, les, d);
            const double r0 = d[0], r1 = d[1], r2 = d[2];
            const double rz = dz == 0 ? r0 : (dz == 1 ? r1 : r2);
            if (fabs(rz) < ctol || (perz && rz != xi[dz] - xj[dz])) {
                direct[nd++] = k;
                continue;
            }
            if (i != cur) {
                if (cur >= 0)
                    pydpm_psum_flush(acc + 10 * cur, share, 10);
                cur = i;
            }
            const double qz = 1.0 / rz;
            pydpm_psum_add(acc + 10 * j, share, f[0] * qz, f[1] * qz, f[2] * qz, r0, r1, r2);
        }
        if (cur >= 0)
            pydpm_psum_flush(acc + 10 * cur, share, 10);
        return nd;
    }
    """
cdef extern from * nogil:
    int CG_PW
    int CG_PW2
    int cg_pdir_moments(int nd, const double* pdir, double ctol, double gmin, double gh,
                        double ih, int G, double c, int A1, double* Mp, unsigned char* usedp)
    void cg_outer_add(double* row, const double* tp, int nq, const double* v, int nv)
    void cg_outer_add10(double* row, const double* tp, int nq, const double* v)
    void pydpm_outer_fr(double* T, double f0, double f1, double f2, double r0, double r1,
                        double r2)
    void cg_gauss_particles(int n, const double* x, const double* v, const double* r,
                            const double* mass, int dz, double gmin, double gh, double ih, int G,
                            double c, double aa, double norm, int nk, double* W, int nw)
    void cg_gauss_sums_particles(int n, const double* x, const double* v, const double* r,
                                 const double* mass, int dz, double gmin, double gh, double ih,
                                 int G, double c, double aa, double norm, int nk, double* W,
                                 int nw, int acs, double* B, int pw, double half, double gc,
                                 double sq, double* sat)
    int CG_MVEC
    int CG_GM
    int cg_gauss_sums_sorted(int n, const double* x, const double* v, const double* r,
                             const double* mass, int dz, double gmin, double gh, double ih,
                             int G, double c, double aa, double norm, int nk, double* W,
                             int nw, int acs, double* B, int pw, double half, double gc,
                             double sq, double* sat, int* skey, int* sord, double* se,
                             double* sy, int* scnt)
    int cg_gauss_sorted(int n, const double* x, const double* v, const double* r,
                        const double* mass, int dz, double gmin, double gh, double ih, int G,
                        double c, double aa, double norm, int nk, double* W, int nw, int* skey,
                        int* sord, double* se, double* sy, int* scnt)
    int cg_poly_particles(int n, const double* x, const double* v, const double* r,
                          const double* mass, int dz, double gmin, double gh, double ih, int G,
                          double c, int A1, int nk, double* B, int bstride, int boff,
                          int zero_b, double* M, int mw, int ks, int kb, int bs, int fab,
                          unsigned char* used, int* skey, int* sord, double* stt, int* scnt)
    int cg_set_wide(int on)
    int cg_use_wide()
    void cg_erf_init_now()
    int cg_set_sorted(int on)
    int cg_sorted_on()
    void cg_pair_branch(const double* xi, const double* xj, const double* L, int lef, int leg,
                        double les, double* r)
    int cg_pair_sums(int P, const int* pi, const int* pj, const unsigned char* pact,
                     const double* pf, const double* x, double L0, double L1, double L2, int dz,
                     double ctol, double* acc, int* direct, int perz, int lef, int leg, double les)

cdef enum:
    AC_RHO = 0         # density
    AC_MOM = 1         # momentum (3)
    AC_MF = 4          # momentum flux, symmetric (xx xy xz yy yz zz)
    AC_NUM = 10        # number density
    AC_VOL = 11        # volume fraction
    AC_FAB = 12        # fabric, symmetric (6)
    AC_Z = 18          # contact-number density
    AC_CS = 19         # contact stress (9)
    AC_BS = 28         # boundary stress (9)
    AC_BF = 37         # boundary force density (3)
    # field groups (bit flags)
    GR_DENSITY = 1
    GR_MOMENTUM = 2
    GR_KINETIC = 4     # momentum flux
    GR_NUMBER = 8      # number density and volume fraction
    GR_FABRIC = 16     # fabric and contact numbers
    GR_CONTACT = 32    # contact stress
    GR_BOUNDARY = 64   # boundary stress and boundary force density


cdef struct AccState:
    int dz
    int G              # grid points accumulated (with a periodic axis: the period's, extended)
    int Gout           # the grid's points (sums() folds the extended lattice onto them)
    int K              # periodic axis: lattice points added below and above the grid
    int perz           # the resolved axis is periodic (its period is Gout - 1 spacings)
    double zlo         # periodic axis: the particles must lie in zlo .. zhi (within the
    double zhi         # extension: margin beyond the period)
    double gmin
    double gh
    double ih
    int ftype
    double c
    double w
    double norm
    double half
    double tot
    double ctol
    double Lper[3]
    double pc[5]       # shape(t) = sum pc[k] t^k (polynomial kinds)
    double qc[6]       # Q(t) = int_0^t shape = sum qc[k] t^k
    double p2[3]       # shape''(t) = sum p2[k] t^k (Lucy: the pairs of cg_pdir_moments)
    double* Mp         # Lucy with contact stress: (buckets, CG_PW) moments of the contacts
    unsigned char* usedp   # nearly perpendicular to the axis (cg_pdir_moments), or NULL
    int groups
    int nk             # particle columns AC_RHO .. nk-1 scattered with phi
    double tmin
    double tmax
    const double* mass
    int ncap
    double* acc        # (ncap, NA), zero between evaluations
    int* gidx          # (ncap)
    double* W          # (G, NW) time sum
    long long count    # evaluations accumulated (inside the window)
    double tsum        # sum of their times
    double* times      # times of all evaluations (inside the window or not)
    long long ntimes
    long long tcap
    int error          # 1: more particles than bound, 2: bucket out of range
    # polynomial functions: moments per bucket of particles (see accumulate_body)
    int A1             # bucket offsets s - lo and hi - s range over 0 .. A1 - 1
    int mw             # moment row width: nk * 5 (+ 60 with contact stress: 6 x (9 + 1 pad))
    int ks             # row layout: value m, power q at q ks + m (ks = nk) and contact sum m,
    int kb             # power q at kb + q bs + m (kb = 5 nk, bs = 10); interleaved for nk = 10
    int bs             # with contact stress (polynomial, no fabric): ks = bs = 20, kb = 10
    double* M          # (nbk, mw) time-summed moments
    unsigned char* used  # (nbk) bucket touched
    double seconds     # CPU time spent in accumulate (thread CPU clock)
    int* direct        # pair indices scattered directly (|r_z| < ctol), capacity dcap
    int dcap
    int* skey          # (ncap) the bucket-sorted particle kernel's keys (cg_poly_sorted),
    int* sord          # (ncap) order,
    double* stt        # (ncap) z - z_bucket (the Gaussian's sorted kernel: e)
    double* sy         # (ncap) the Gaussian's sorted kernel: y (cg_gauss_sorted)
    int* scnt          # ((G + 1) A1 A1 + 1) and counters
    # threaded engines (CGView.threads >= 1, at least cg_chunk_min particles): the particle
    # kernel runs on two fixed halves of the particles in parallel, the second into a moment
    # set of its own (allocated on first use; the sums add both), so the result does not
    # depend on the thread count
    double* M2
    unsigned char* used2
    int* scnt2
    long long halves   # evaluations whose particle kernel ran on the two halves
    long long gsorted  # evaluations whose Gaussian particle kernel ran bucket-sorted


cdef inline double horner5(const double* p, double t) noexcept nogil:
    return p[0] + t * (p[1] + t * (p[2] + t * (p[3] + t * p[4])))


cdef inline double horner6(const double* p, double t) noexcept nogil:
    return t * (p[1] + t * (p[2] + t * (p[3] + t * (p[4] + t * p[5]))))


cdef int cg_chunk_min = 1024     # particles from which threaded engines split the kernel


cdef int poly_chunk(AccState* s, const CGView* vw, int k0, int k1, int second, double* Bp,
                    int bst, int bof, int zb, int fb) noexcept nogil:
    # cg_poly_particles on the particles k0 <= k < k1, into the first moment set or the second
    return cg_poly_particles(k1 - k0, vw.x + 3 * k0, vw.v + 3 * k0, vw.r + k0, s.mass + k0,
                             s.dz, s.gmin, s.gh, s.ih, s.G, s.c, s.A1, s.nk,
                             Bp + <Py_ssize_t>bst * k0 if Bp != NULL else NULL, bst, bof, zb,
                             s.M2 if second else s.M, s.mw, s.ks, s.kb, s.bs, fb,
                             s.used2 if second else s.used, s.skey + k0, s.sord + k0,
                             s.stt + k0, s.scnt2 if second else s.scnt)


cdef int gauss_chunk(AccState* s, const CGView* vw, int k0, int k1, int second, int sums,
                     double* sat) noexcept nogil:
    # the Gaussian's particle part on the particles k0 <= k < k1 into the time-summed grid
    # (second: the second one): bucket-sorted, per point where a particle has more than CG_GM
    # points in reach; sums: with the engine's pair sums (contact stress, saturated Phi into
    # sat). Returns 1 if the sorted form ran.
    cdef int n = k1 - k0
    cdef double* W = s.M2 if second else s.W
    cdef int* scnt = s.scnt2 if second else s.scnt
    cdef double aa = 0.5 / (s.w * s.w), sq = 1.0 / (sqrt(2.0) * s.w)
    cdef double gc = s.w * sqrt(0.5 * M_PI)
    cdef const double* x = vw.x + 3 * k0
    cdef const double* v = vw.v + 3 * k0
    cdef const double* r = vw.r + k0
    cdef const double* mass = s.mass + k0
    cdef double* B = <double*>vw.psum + <Py_ssize_t>vw.pw * k0 if sums else NULL
    if n <= 0:
        return 1
    if not sums:
        if s.sy != NULL and cg_sorted_on() and not cg_gauss_sorted(
                n, x, v, r, mass, s.dz, s.gmin, s.gh, s.ih, s.G, s.c, aa, s.norm, s.nk, W, NW,
                s.skey + k0, s.sord + k0, s.stt + k0, s.sy + k0, scnt):
            return 1
        cg_gauss_particles(n, x, v, r, mass, s.dz, s.gmin, s.gh, s.ih, s.G, s.c, aa, s.norm,
                           s.nk, W, NW)
        return 0
    if s.sy != NULL and cg_sorted_on() and not cg_gauss_sums_sorted(
            n, x, v, r, mass, s.dz, s.gmin, s.gh, s.ih, s.G, s.c, aa, s.norm, s.nk, W, NW, AC_CS,
            B, vw.pw, s.half, gc, sq, sat, s.skey + k0, s.sord + k0, s.stt + k0, s.sy + k0,
            scnt):
        return 1
    cg_gauss_sums_particles(n, x, v, r, mass, s.dz, s.gmin, s.gh, s.ih, s.G, s.c, aa, s.norm,
                            s.nk, W, NW, AC_CS, B, vw.pw, s.half, gc, sq, sat)
    return 0


cdef int gauss_particles(AccState* s, const CGView* vw, int sums, double* sat) noexcept nogil:
    # gauss_chunk on all particles, or (threaded engines, at least cg_chunk_min particles) on
    # two fixed halves in parallel, the second into the second grid (and its own sat, added
    # to sat); the same sums on any number of threads. Returns 1 if the sorted form ran
    # throughout, -1 if out of memory.
    cdef int n = vw.n, h, ch
    cdef int rc[2]
    cdef double* sat2 = NULL
    cdef int m
    if not (vw.threads >= 1 and n >= cg_chunk_min and second_set(s)):
        return gauss_chunk(s, vw, 0, n, 0, sums, sat)
    if sums:
        sat2 = <double*>calloc((s.G + 1) * 9, sizeof(double))
        if sat2 == NULL:
            return -1
    cg_erf_init_now()           # the kernels' one-time machine tests, before the threads
    h = n // 2
    for ch in prange(2, num_threads=2 if vw.threads >= 2 else 1, schedule="static",
                     chunksize=1):
        rc[ch] = gauss_chunk(s, vw, 0 if ch == 0 else h, h if ch == 0 else n, ch, sums,
                             sat if ch == 0 else sat2)
    if sums:
        for m in range((s.G + 1) * 9):
            sat[m] += sat2[m]
        free(sat2)
    s.halves += 1
    return 1 if (rc[0] and rc[1]) else 0


cdef void free_second_set(AccState* s) noexcept nogil:
    free(s.M2)
    free(s.used2)
    free(s.scnt2)
    s.M2 = NULL
    s.used2 = NULL
    s.scnt2 = NULL


cdef bint second_set(AccState* s) noexcept nogil:
    # the second moment set (threaded engines), allocated on first use; for the Gaussian a
    # second time-summed grid (G, NW) and the counters of its sort
    cdef Py_ssize_t nbk = (s.G + 1) * s.A1 * s.A1
    if s.M2 != NULL:
        return True
    if s.ftype == GAUSS:
        s.M2 = <double*>calloc(<Py_ssize_t>s.G * NW, sizeof(double))
        s.used2 = <unsigned char*>calloc(1, 1)
        s.scnt2 = <int*>calloc((s.G + 1) * (CG_GM + 1) + 1, sizeof(int))
    else:
        s.M2 = <double*>calloc(nbk * s.mw, sizeof(double))
        s.used2 = <unsigned char*>calloc(nbk, 1)
        s.scnt2 = <int*>calloc(nbk + 1, sizeof(int))
    if s.M2 == NULL or s.used2 == NULL or s.scnt2 == NULL:
        free_second_set(s)
        return False
    return True


cdef void accumulate(void* state, const CGView* vw) noexcept nogil:
    cdef timespec t0, t1
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t0)
    if not accumulate_body(<AccState*>state, vw) and vw.psum != NULL and vw.n > 0:
        # the engine's pair sums must be left zero (cg_hook.pxd)
        # (with rows n and n + 1: the corrections of the pairs across a periodic axis' period)
        memset(<double*>vw.psum, 0, vw.pw * (vw.n + 2) * sizeof(double))
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t1)
    (<AccState*>state).seconds += (t1.tv_sec - t0.tv_sec) + 1e-9 * (t1.tv_nsec - t0.tv_nsec)


cdef int accumulate_body(AccState* s, const CGView* vw) noexcept nogil:
    # returns 1 if it cleared the engine's pair sums (vw.psum) as it read them
    cdef int n = vw.n, P = vw.P, Q = vw.Q, G = s.G, dz = s.dz, ft = s.ftype, nk = s.nk
    cdef int k, i, j, m, g, i0, i1, q, gr = s.groups
    cdef int ione = 1
    cdef double* W = s.W
    cdef double* acc = s.acc
    cdef int* gidx = s.gidx
    cdef const double* x = vw.x
    cdef const double* v = vw.v
    cdef const double* pf
    cdef const double* xi
    cdef const double* xj
    cdef double* ai
    cdef double* row
    cdef double gmin = s.gmin, gh = s.gh, ih = s.ih, c = s.c, w = s.w, norm = s.norm
    cdef double half = s.half, tot = s.tot, ctol = s.ctol
    cdef double L0 = s.Lper[0], L1 = s.Lper[1], L2 = s.Lper[2]
    cdef double f0, f1, f2, r0, r1, r2, rz, qz, st, inv, z, u, t, wgt, ps, mk, vol, E, R, qq
    cdef double aa = 0.5 / (w * w), sq = 1.0 / (sqrt(2.0) * w), gc = w * sqrt(0.5 * M_PI)
    cdef double ci[NA]
    cdef double cj[NA]
    cdef double si[NA]
    cdef double vals[19]
    cdef double B[10]
    cdef double T[10]
    cdef double za, zb
    cdef double* tnew
    cdef int* dnew
    cdef double* sat = NULL
    cdef int nd
    cdef int dstride[1]
    # sums: the engine's per-particle pair sums (cg_hook.pxd CG_REC_PSUM) instead of pair records
    cdef bint sums = vw.psum != NULL
    cdef bint fab = (gr & GR_FABRIC) != 0, cst = (gr & GR_CONTACT) != 0 and (P > 0 or sums)
    cdef bint bnd = (gr & GR_BOUNDARY) != 0 and Q > 0, psi, pmid
    cdef bint poly = ft != GAUSS
    cdef int A1 = s.A1, mw = s.mw, lo, hi, key
    cdef double tp[6]
    cdef double* mrow
    cdef Py_ssize_t cur = -1
    cdef int bstride = NA, boff = A_B
    cdef double* Bp
    cdef int bst, bof, zbf, fb, h, ch
    cdef int rc[2]
    cdef double* bi
    cdef double* bj
    cdef double a0, a1, a2
    cdef double rb[3]
    # record the time of the evaluation
    if s.ntimes >= s.tcap:
        tnew = <double*>realloc(s.times, (2 * s.tcap + 64) * sizeof(double))
        if tnew != NULL:
            s.times = tnew
            s.tcap = 2 * s.tcap + 64
    if s.ntimes < s.tcap:
        s.times[s.ntimes] = vw.time
        s.ntimes += 1
    if vw.time < s.tmin or vw.time > s.tmax:
        return 0
    if n > s.ncap:
        s.error = 1
        return 0
    if s.perz:
        # a periodic axis: every particle within the extended lattice (the engine keeps them
        # within half its skin of the period between rebuilds)
        for k in range(n):
            z = x[3 * k + dz]
            if not (s.zlo <= z <= s.zhi):
                s.error = 4
                return 0
    s.count += 1
    s.tsum += vw.time
    dstride[0] = 1
    if n == 0:
        return 0
    B[9] = 0.0
    if sums and cst:
        # ---- the pair sums were made by the engine's pair loop: only the pairs nearly
        # perpendicular to the grid axis are left, their line integrals scattered directly
        pmid = ft == LUCY and s.Mp != NULL
        if pmid:
            # |z_a - z_b| < tol c (Lucy): the midpoint rule with its second-order term,
            # int_0^1 phi = phi(u_m) + L^2/24 phi''(u_m) + O(L^3 phi''') (Lucy is C^2:
            # relative error below 1e-11 for tol = 1e-4), as moments of u's bucket
            if cg_pdir_moments(vw.nd, vw.pdir, ctol, gmin, gh, ih, G, c, A1, s.Mp, s.usedp):
                s.error = 2
                return 0
        for q in range(vw.nd):
            za = vw.pdir[11 * q]
            zb = vw.pdir[11 * q + 1]
            if not (pmid and fabs(za - zb) < ctol):
                line_item(1, &za, &zb, vw.pdir + 11 * q + 2, AC_CS, 0, ft, c, w, norm, s.pc,
                          &s.gmin, &s.gh, &s.G, dstride, W, NULL, False)
        # the pairs across the period of a periodic axis (pairsum.h): s T on every point of
        # the period, from rows n and n + 1 of the sums; cleared here in any case (the engine
        # fills them whenever its axis dz is periodic; the particle kernel clears 0 .. n-1)
        bi = <double*>vw.psum + vw.pw * n
        for m in range(9):
            B[m] = tot * (bi[m] + bi[vw.pw + m])
            bi[m] = 0.0
            bi[vw.pw + m] = 0.0
        if s.perz:
            for g in range(s.K, s.K + s.Gout - 1):
                row = W + g * NW + AC_CS
                for m in range(9):
                    row[m] += B[m]
        B[9] = 0.0
    elif P and cst and poly and not fab:
        # ---- particle pairs, lean loop (polynomial function, no fabric): per-particle sums
        # -+ f (x) r / r_z in rows of 9 (the moments use the non-compact Phi: no steps)
        bstride = 10
        boff = 0
        T[9] = 0.0
        if s.dcap < P:
            dnew = <int*>realloc(s.direct, P * sizeof(int))
            if dnew == NULL:
                s.error = 3
                return 0
            s.direct = dnew
            s.dcap = P
        nd = cg_pair_sums(P, vw.pi, vw.pj, vw.pact, vw.pforce, x, L0, L1, L2, dz, ctol, acc,
                          s.direct, s.perz, vw.le_f, vw.le_g, vw.le_s)
        for q in range(nd):
            # nearly perpendicular to the grid axis: the line integral scattered directly
            k = s.direct[q]
            pf = vw.pforce + 3 * k
            xi = x + 3 * vw.pi[k]
            xj = x + 3 * vw.pj[k]
            cg_pair_branch(xi, xj, s.Lper, vw.le_f, vw.le_g, vw.le_s, rb)
            r0 = rb[0]
            r1 = rb[1]
            r2 = rb[2]
            rz = r0 if dz == 0 else (r1 if dz == 1 else r2)
            outer_fr(pf, r0, r1, r2, T)
            za = xi[dz]
            zb = za - rz
            line_item(1, &za, &zb, T, AC_CS, 0, ft, c, w, norm, s.pc, &s.gmin, &s.gh,
                      &s.G, dstride, W, NULL, False)
    elif P and (cst or fab):
        # ---- particle pairs: per-particle sums (fabric, contact count, -+ f (x) r / r_z)
        # and the steps of the regrouped contact lines
        if not poly:
            for k in range(n):
                gidx[k] = first_at_or_above(x[3 * k + dz], gmin, gh, ih, G)
        for m in range(NA):
            si[m] = 0.0
            ci[m] = 0.0
            cj[m] = 0.0
        for k in range(P):
            if not vw.pact[k]:
                continue
            i = vw.pi[k]
            j = vw.pj[k]
            pf = vw.pforce + 3 * k
            xi = x + 3 * i
            xj = x + 3 * j
            cg_pair_branch(xi, xj, s.Lper, vw.le_f, vw.le_g, vw.le_s, rb)
            r0 = rb[0]
            r1 = rb[1]
            r2 = rb[2]
            rz = r0 if dz == 0 else (r1 if dz == 1 else r2)
            f0 = pf[0]
            f1 = pf[1]
            f2 = pf[2]
            if fab:
                inv = r0 * r0 + r1 * r1 + r2 * r2
                inv = 1.0 / inv if inv > 0.0 else 0.0
                ci[A_FAB] = r0 * r0 * inv
                ci[A_FAB + 1] = r0 * r1 * inv
                ci[A_FAB + 2] = r0 * r2 * inv
                ci[A_FAB + 3] = r1 * r1 * inv
                ci[A_FAB + 4] = r1 * r2 * inv
                ci[A_FAB + 5] = r2 * r2 * inv
                ci[A_Z] = 1.0
                for m in range(A_B):
                    cj[m] = ci[m]
            if cst and (fabs(rz) < ctol or (s.perz and rz != xi[dz] - xj[dz])):
                # nearly perpendicular to the grid axis (or across the period of a periodic
                # axis): the line integral scattered directly
                outer_fr(pf, r0, r1, r2, T)
                za = xi[dz]
                zb = za - rz
                line_item(1, &za, &zb, T, AC_CS, 0, ft, c, w, norm, s.pc, &s.gmin, &s.gh,
                          &s.G, dstride, W, NULL, False)
                for m in range(A_B, NA):
                    ci[m] = 0.0
                    cj[m] = 0.0
            elif cst:
                qz = 1.0 / rz
                cj[A_B] = f0 * r0 * qz
                cj[A_B + 1] = f0 * r1 * qz
                cj[A_B + 2] = f0 * r2 * qz
                cj[A_B + 3] = f1 * r0 * qz
                cj[A_B + 4] = f1 * r1 * qz
                cj[A_B + 5] = f1 * r2 * qz
                cj[A_B + 6] = f2 * r0 * qz
                cj[A_B + 7] = f2 * r1 * qz
                cj[A_B + 8] = f2 * r2 * qz
                for m in range(A_B, NA):
                    ci[m] = -cj[m]
                # step part tot f (x) r / |r_z| on the grid points z_lo <= z_g < z_hi (the
                # moments of the polynomial functions use the non-compact Phi instead)
                if poly:
                    i0 = 0
                    i1 = 0
                elif rz > 0.0:
                    i0 = gidx[j]
                    i1 = gidx[i]
                else:
                    i0 = gidx[i]
                    i1 = gidx[j]
                st = tot * fabs(qz)
                for g in range(i0, i1):
                    row = W + g * NW + AC_CS
                    row[0] += st * f0 * r0
                    row[1] += st * f0 * r1
                    row[2] += st * f0 * r2
                    row[3] += st * f1 * r0
                    row[4] += st * f1 * r1
                    row[5] += st * f1 * r2
                    row[6] += st * f2 * r0
                    row[7] += st * f2 * r1
                    row[8] += st * f2 * r2
            # i's share summed locally while consecutive pairs have the same i
            if i != cur:
                if cur >= 0:
                    ai = acc + NA * cur
                    for m in range(NA):
                        ai[m] += si[m]
                cur = i
                for m in range(NA):
                    si[m] = ci[m]
            else:
                for m in range(NA):
                    si[m] += ci[m]
            ai = acc + NA * j
            for m in range(NA):
                ai[m] += cj[m]
        if cur >= 0:
            ai = acc + NA * cur
            for m in range(NA):
                ai[m] += si[m]
    if bnd:
        # ---- wall contacts: boundary stress along the arm, traction at the contact point
        for q in range(Q):
            if not vw.qact[q]:
                continue
            i = vw.qp[q]
            pf = vw.qforce + 6 * q
            xi = x + 3 * i
            r0 = min_image(xi[0] - pf[3], L0)
            r1 = min_image(xi[1] - pf[4], L1)
            r2 = min_image(xi[2] - pf[5], L2)
            rz = r0 if dz == 0 else (r1 if dz == 1 else r2)
            outer_fr(pf, r0, r1, r2, T)
            za = xi[dz]
            zb = za - rz
            line_item(1, &za, &zb, T, AC_BS, 0, ft, c, w, norm, s.pc, &s.gmin, &s.gh,
                      &s.G, dstride, W, NULL, False)
            point_item(1, &zb, pf, 3, AC_BF, NULL, 0, 0, ft, c, w, norm, half, &s.gmin,
                       &s.gh, &s.G, dstride, W, NULL, 0, 0, NULL, False)
    # ---- particles: phi-weighted values and the Psi-weighted contact sums
    psi = cst
    if poly and ft != HEAVISIDE and (sums or not fab):
        # the common case in C (cg_poly_particles, with an AVX2 + FMA version)
        if psi and sums:
            Bp, bst, bof, zbf, fb = <double*>vw.psum, vw.pw, 0, 1, (1 if fab else 0)
        elif psi:
            Bp, bst, bof, zbf, fb = acc, bstride, boff, 1, 0
        else:
            Bp, bst, bof, zbf, fb = NULL, 0, 0, 0, 0
        if vw.threads >= 1 and n >= cg_chunk_min and second_set(s):
            # two fixed halves in parallel (the same sums on any number of threads)
            cg_use_wide()                   # its one-time machine test, before the threads
            h = n // 2
            for ch in prange(2, num_threads=2 if vw.threads >= 2 else 1, schedule="static",
                             chunksize=1):
                rc[ch] = poly_chunk(s, vw, 0 if ch == 0 else h, h if ch == 0 else n, ch, Bp,
                                    bst, bof, zbf, fb)
            k = rc[0] if rc[0] else rc[1]
            s.halves += 1
        else:
            k = poly_chunk(s, vw, 0, n, 0, Bp, bst, bof, zbf, fb)
        if k:
            s.error = k
            return 0
        return 1 if (psi and sums) else 0
    if ft == GAUSS and not psi and not fab:
        # bucket-sorted (cg_gauss_sorted); per particle where a particle has more than CG_GM
        # points in reach (fine grids); on threads in two halves
        if gauss_particles(s, vw, 0, NULL) == 1:
            s.gsorted += 1
        return 0
    qq = exp(-2.0 * aa * gh * gh)      # the Gaussian's ratio recurrence (below)
    if sums and psi and not poly:
        # the Gaussian from pair sums: Phi-weighted sums on the points in reach, the saturated
        # Phi above reach by a running sum over the grid (sat: the sums by first point beyond)
        sat = <double*>calloc((G + 1) * 9, sizeof(double))
        if sat == NULL:
            s.error = 3
            return 0
        if ft == GAUSS and nk <= AC_VOL + 1:
            # in C (libmvec's vector erf where the build found it): bucket-sorted
            # (cg_gauss_sums_sorted), per particle where one has more than CG_GM points in
            # reach
            k = gauss_particles(s, vw, 1, sat)
            if k < 0:
                free(sat)
                s.error = 3
                return 0
            if k == 1:
                s.gsorted += 1
            n = 0                       # the particle loop below has nothing left to do
    for k in range(n):
        z = x[3 * k + dz]
        mk = s.mass[k]
        vals[AC_RHO] = mk
        vals[AC_MOM] = mk * v[3 * k]
        vals[AC_MOM + 1] = mk * v[3 * k + 1]
        vals[AC_MOM + 2] = mk * v[3 * k + 2]
        vals[AC_MF] = vals[AC_MOM] * v[3 * k]
        vals[AC_MF + 1] = vals[AC_MOM] * v[3 * k + 1]
        vals[AC_MF + 2] = vals[AC_MOM] * v[3 * k + 2]
        vals[AC_MF + 3] = vals[AC_MOM + 1] * v[3 * k + 1]
        vals[AC_MF + 4] = vals[AC_MOM + 1] * v[3 * k + 2]
        vals[AC_MF + 5] = vals[AC_MOM + 2] * v[3 * k + 2]
        if nk > AC_NUM:
            vol = 4.0 / 3.0 * M_PI * vw.r[k] * vw.r[k] * vw.r[k]
            vals[AC_NUM] = 1.0
            vals[AC_VOL] = vol
            if nk > AC_FAB:
                ai = acc + NA * k
                for m in range(6):
                    vals[AC_FAB + m] = vol * ai[A_FAB + m]
                vals[AC_Z] = ai[A_Z]
        if sums:
            if psi:
                ai = <double*>vw.psum + vw.pw * k
                for m in range(9):
                    B[m] = ai[m]
                for m in range(vw.pw):
                    ai[m] = 0.0
        elif psi or fab:
            ai = acc + bstride * k
            for m in range(9):
                B[m] = ai[boff + m]
            for m in range(bstride):
                ai[m] = 0.0
        if poly:
            # moments of the particle's bucket: the particles with the same first grid point
            # at or above (s), the same first point within reach below (lo) and the same
            # first point out of reach above (hi) share the polynomial pieces of phi and Phi
            # on every grid point; sums of value * t^k (t = z - z_s) are converted to grid
            # values when the sums are read (Accumulator.sums)
            if ft == HEAVISIDE:
                # phi jumps at |u| = c: the exact floating-point classification
                g = first_at_or_above(z, gmin, gh, ih, G)
                lo = first_in_reach(z, c, gmin, gh, ih, G)
                hi = ceil_index((z + c - gmin) * ih, G)
                while hi > 0 and gmin + (hi - 1) * gh - z >= c:
                    hi -= 1
                while hi < G and gmin + hi * gh - z < c:
                    hi += 1
            else:
                # phi and Phi are continuous at u = 0 and u = +-c (Lucy, linear): a grid point
                # within rounding of a piece boundary may be put on either side
                t = (z - gmin) * ih
                g = 0 if t <= 0.0 else (G if t >= G else <int>t + 1)
                u = t - c * ih
                lo = 0 if u < 0.0 else (G if u >= G else <int>u + 1)
                u = t + c * ih
                hi = 0 if u <= 0.0 else (G if u >= G else <int>u + 1)
            if g - lo >= A1 or hi - g >= A1 or g < lo or hi < g:
                s.error = 2
                return 0
            key = (g * A1 + (g - lo)) * A1 + (hi - g)
            s.used[key] = 1
            mrow = s.M + <Py_ssize_t>key * mw
            t = z - (gmin + g * gh)
            tp[0] = 1.0
            tp[1] = t
            tp[2] = t * t
            tp[3] = tp[2] * t
            tp[4] = tp[2] * tp[2]
            tp[5] = tp[4] * t
            # the rows' layout (Accumulator): [t^q value_m] at q ks + m, [t^q B_m] at
            # kb + q bs + m
            if nk == 10 and s.ks == 10:
                cg_outer_add10(mrow, tp, 5, vals)
            elif s.ks == nk:
                cg_outer_add(mrow, tp, 5, vals, nk)
            else:
                for q in range(5):
                    for m in range(nk):
                        mrow[q * s.ks + m] += tp[q] * vals[m]
            if psi:
                if s.bs == 10:
                    B[9] = 0.0
                    cg_outer_add10(mrow + s.kb, tp, 6, B)
                else:
                    for q in range(6):
                        for m in range(9):
                            mrow[s.kb + q * s.bs + m] += tp[q] * B[m]
            continue
        # grid points with |z_g - z| < c (exactly the ones with a nonzero weight)
        i0 = first_in_reach(z, c, gmin, gh, ih, G)
        i1 = i0
        while i1 < G and gmin + i1 * gh - z < c:
            i1 += 1
        if sat != NULL:
            # pair sums: the non-compact Phi saturates (2 half) on the points beyond reach above
            for m in range(9):
                sat[9 * i1 + m] += B[m]
        if i1 <= i0:
            continue
        if ft == GAUSS:
            u = gmin + i0 * gh - z
            E = exp(-aa * u * u)
            R = exp(-aa * (2.0 * u * gh + gh * gh))
        for g in range(i0, i1):
            u = gmin + g * gh - z
            t = fabs(u)
            if ft == GAUSS:
                wgt = norm * E
                E *= R
                R *= qq
            else:
                wgt = norm * horner5(s.pc, t)
            row = W + g * NW
            if nk == 10:
                cg_outer_add10(row, &wgt, 1, vals)
            else:
                cg_outer_add(row, &wgt, 1, vals, nk)
            if psi:
                if ft == GAUSS:
                    ps = gc * erf(t * sq)
                else:
                    ps = horner6(s.qc, t)
                if sat != NULL:
                    # pair sums: the non-compact Phi = int_-c^u phi (no steps)
                    ps = norm * (half + ps) if u >= 0.0 else norm * (half - ps)
                else:
                    # records: the compact Psi, and the steps made in the pair loop
                    ps = norm * (ps - half) if u >= 0.0 else norm * (half - ps)
                # B[9] = 0: the padding adds nothing to the next column
                cg_outer_add10(row + AC_CS, &ps, 1, B)
    if sat != NULL:
        for m in range(9):
            B[m] = 0.0
        for g in range(G):
            row = W + g * NW + AC_CS
            for m in range(9):
                B[m] += sat[9 * g + m]
                row[m] += norm * 2.0 * half * B[m]
        free(sat)
    return 1 if sums else 0


cdef void shifted_coef(const double* a, int deg, double sg, double D, double* e) noexcept nogil:
    """Coefficients e[0..deg] in t of sum_k a[k] (sg (t - D))^k."""
    cdef int j, k
    cdef double binom, pw, sk
    for j in range(deg + 1):
        e[j] = 0.0
    sk = 1.0
    for k in range(deg + 1):
        # (t - D)^k = sum_j C(k, j) t^j (-D)^(k - j)
        binom = 1.0
        pw = 1.0
        for j in range(k, -1, -1):
            # j from k down to 0: C(k, j) (-D)^(k - j)
            e[j] += a[k] * sk * binom * pw
            pw *= -D
            binom = binom * j / (k - j + 1.0)
        sk *= sg


cdef void moments_to_grid(const AccState* s, double* out) noexcept nogil:
    """Add the grid values of the bucket moments to out (G, NW): on the grid points within
    reach phi-weighted particle values and Phi-weighted contact sums (Phi = int_-c^u phi, the
    non-compact cumulative function, so the contact lines need no steps), and beyond reach
    above the saturated Phi = 2 half."""
    cdef int G = s.G, A1 = s.A1, nk = s.nk, kb = s.kb, mw = s.mw, g, a, b, lo, hi, m, j
    cdef int ks = s.ks, bs = s.bs
    cdef int key, nbk = (G + 1) * A1 * A1, gs, kk
    cdef bint cst = (s.groups & GR_CONTACT) != 0
    cdef double D, zs, acc_, half = s.half, norm = s.norm
    cdef double ep[6]
    cdef double eq[6]
    cdef const double* mrow
    cdef double* row
    cdef double* sat = NULL
    if cst:
        sat = <double*>malloc((G + 1) * 9 * sizeof(double))
        if sat == NULL:
            return
        for j in range((G + 1) * 9):
            sat[j] = 0.0
    for kk in range(2 * nbk):
        key = kk % nbk
        if kk < nbk:
            if not s.used[key]:
                continue
            mrow = s.M + <Py_ssize_t>key * mw
        else:
            # the second moment set (threaded engines)
            if s.used2 == NULL or not s.used2[key]:
                continue
            mrow = s.M2 + <Py_ssize_t>key * mw
        b = key % A1
        a = (key // A1) % A1
        gs = key // (A1 * A1)
        lo = gs - a
        hi = gs + b
        zs = s.gmin + gs * s.gh
        for g in range(lo, hi):
            D = (s.gmin + g * s.gh) - zs
            # |u| = sg (t - D): below the particle (g < s) u < 0
            shifted_coef(s.pc, 4, 1.0 if g < gs else -1.0, D, ep)
            row = out + g * NW
            for m in range(nk):
                acc_ = 0.0
                for j in range(5):
                    acc_ += ep[j] * mrow[j * ks + m]
                row[m] += norm * acc_
            if cst:
                shifted_coef(s.qc, 5, 1.0 if g < gs else -1.0, D, eq)
                # Phi(u) = half - Q(|u|) below, half + Q(|u|) above
                if g < gs:
                    for j in range(6):
                        eq[j] = -eq[j]
                eq[0] += half
                for m in range(9):
                    acc_ = 0.0
                    for j in range(6):
                        acc_ += eq[j] * mrow[kb + bs * j + m]
                    row[AC_CS + m] += norm * acc_
        if cst:
            for m in range(9):
                sat[9 * hi + m] += mrow[kb + m]
    if cst:
        for m in range(9):
            acc_ = 0.0
            for g in range(G):
                acc_ += sat[9 * g + m]
                out[g * NW + AC_CS + m] += norm * 2.0 * half * acc_
        free(sat)
    if s.Mp != NULL:
        # the contacts nearly perpendicular to the axis (cg_pdir_moments): phi-weighted
        # with phi''-weighted corrections on the grid points within reach
        for key in range(nbk):
            if not s.usedp[key]:
                continue
            mrow = s.Mp + <Py_ssize_t>key * CG_PW
            b = key % A1
            a = (key // A1) % A1
            gs = key // (A1 * A1)
            zs = s.gmin + gs * s.gh
            for g in range(gs - a, gs + b):
                D = (s.gmin + g * s.gh) - zs
                shifted_coef(s.pc, 4, 1.0 if g < gs else -1.0, D, ep)
                shifted_coef(s.p2, 2, 1.0 if g < gs else -1.0, D, eq)
                row = out + g * NW + AC_CS
                for m in range(9):
                    acc_ = 0.0
                    for j in range(5):
                        acc_ += ep[j] * mrow[9 * j + m]
                    for j in range(3):
                        acc_ += eq[j] * mrow[CG_PW2 + 9 * j + m]
                    row[m] += norm * acc_


cdef inline void outer_fr(const double* f, double r0, double r1, double r2,
                          double* T) noexcept nogil:
    """T = f (x) r (row-major 3x3): the contact-stress tensor of force f over branch r."""
    pydpm_outer_fr(T, f[0], f[1], f[2], r0, r1, r2)


def set_sorted(bint on):
    """Use the bucket-sorted forms of the particle kernels (the default: each bucket's sums
    made in registers over its particles; the polynomial functions' moments, the Gaussian's
    per-point sums) or the per-particle / per-point ones (``on`` False: tests compare the
    two). Returns whether it was in use before."""
    return bool(cg_set_sorted(1 if on else 0))


def set_chunk_min(int n):
    """The particle count from which threaded engines run the polynomial particle kernel on
    two halves in parallel (default 1024; tests lower it). Returns the previous value."""
    global cg_chunk_min
    cdef int had = cg_chunk_min
    if n < 2:
        raise ValueError(f"n must be >= 2, got {n}")
    cg_chunk_min = n
    return had


def set_wide(bint on):
    """Use the AVX-512 form of the interleaved particle kernel where the machine has AVX-512
    (the default), or the AVX2/SSE2 one (``on`` False: tests compare the two). Returns whether
    it was in use before."""
    return bool(cg_set_wide(1 if on else 0))


def fold_period(W, int G, int K):
    """The sums on a periodic axis' extended lattice (G + 2 K points, K below the grid) folded
    onto the G grid points that span the period (N = G - 1 spacings): point g gets every lattice
    point K + g + n N (n whole) the lattice holds, less the last lattice point (beyond every
    particle's reach: the saturated sum of the non-compact Phi, zero for the compact fields)
    for each of those with n >= 1 (the periodic antiderivative's Phi(u + n L) - 1 terms)."""
    W = np.asarray(W)
    cdef int N = G - 1, g, m, m0, above
    out = np.zeros((G,) + W.shape[1:])
    top = W[W.shape[0] - 1]
    for g in range(G):
        m0 = K + g
        m = m0
        while m - N >= 0:
            m -= N
        above = 0
        while m < W.shape[0]:
            out[g] += W[m]
            above += m > m0
            m += N
        out[g] -= above * top
    return out


cdef class Accumulator:
    """Time sum of the additive CG fields on a 1D grid, accumulated by the engine's step loop.

    Parameters: ``dz`` resolved axis, grid ``gmin``, spacing ``gh``, ``G``
    points (>= 2); function ``ftype``, ``cutoff``, ``width``, ``norm`` (as runtime_sum);
    ``Lper`` periods (3, 0: not periodic) for minimum-image branch vectors (a periodic ``dz``:
    the grid spans the period, ``(G - 1) gh = Lper[dz]``, and ``margin`` is how far particles
    may lie beyond it; the sums are made on an extended lattice and folded); ``groups`` bit flags
    of the field groups (density 1, momentum 2, momentum flux 4, number density and volume
    fraction 8, fabric and contact numbers 16, contact stress 32, boundary stress and force
    density 64); window ``tmin``..``tmax``; ``regroup_tol`` as runtime_sum; ``every`` steps.

    Use: ``bind(mass, n)`` before every block of steps (the mass buffer of the particles),
    ``Engine.set_cg_hooks([acc])``; ``sums()`` gives the time sum (G, 40) in the AC_* column
    layout and the number of evaluations accumulated; ``take_times()`` the evaluation times
    since the last call.
    """
    cdef AccState s
    cdef object _mass, _acc, _gidx, _W, _M, _used, _skey, _sord, _stt, _scnt, _sy, _Mp, _usedp
    cdef public long long every, last_step
    cdef public bint needs_contacts
    cdef public bint use_pair_sums     # offer pair_sums to the engine (False: light records)

    def __cinit__(self):
        self.s.direct = NULL
        self.s.dcap = 0
        self.s.times = NULL
        self.s.tcap = 0
        self.s.ntimes = 0
        self.s.M2 = NULL
        self.s.used2 = NULL
        self.s.Mp = NULL
        self.s.usedp = NULL
        self.s.scnt2 = NULL

    def __init__(self, int dz, double gmin, double gh, int G, int ftype, double cutoff,
                 double width, double norm, Lper, int groups, double tmin, double tmax,
                 double regroup_tol, long long every, long long last_step=-1,
                 double margin=0.0):
        cdef int k, K
        if not 0 <= dz <= 2:
            raise ValueError(f"dz must be 0, 1 or 2, got {dz}")
        if G < 2 or not gh > 0:
            raise ValueError("the grid needs at least 2 points and a positive spacing")
        if every < 1:
            raise ValueError(f"every must be >= 1, got {every}")
        self.s.dz = dz
        self.s.G = G
        self.s.Gout = G
        self.s.K = 0
        self.s.perz = 0
        self.s.gmin = gmin
        self.s.gh = gh
        self.s.ih = 1.0 / gh
        self.s.ftype = ftype
        self.s.c = cutoff
        self.s.w = width
        self.s.norm = norm
        self.s.half = half_mass(ftype, cutoff, width)
        self.s.tot = norm * 2.0 * self.s.half
        self.s.ctol = regroup_tol * cutoff
        for k in range(3):
            self.s.Lper[k] = float(Lper[k])
        if self.s.Lper[dz] > 0.0:
            # a periodic axis: the grid spans the period (its first and last points are one
            # place); the sums are made on the lattice extended by K points below and above
            # (reach: the cutoff and margin, the particles' excursion beyond the period) as if
            # the axis were open, and sums() folds each lattice point onto the grid point a
            # whole number of periods away. The pairs across the period are scattered whole
            # (the engine's pass and cg_pair_sums list them), so every per-particle sum holds
            # -+ f (x) r / r_z of pairs both of whose ends are where the particles are; the
            # non-compact Phi then folds like the compact phi: the saturated sum it adds on
            # the points above is sum_i S_i, zero by Newton's third law (up to rounding).
            if not abs((G - 1) * gh - self.s.Lper[dz]) <= 1e-9 * self.s.Lper[dz]:
                raise ValueError(f"periodic resolved axis: the grid must span the period "
                                 f"{self.s.Lper[dz]:g} ((G - 1) gh = {(G - 1) * gh:g})")
            if not margin >= 0.0 or margin != margin:
                raise ValueError(f"margin must be >= 0, got {margin}")
            K = int(ceil((cutoff + margin) / gh)) + 2
            self.s.K = K
            self.s.perz = 1
            self.s.G = G + 2 * K
            self.s.gmin = gmin - K * gh
            self.s.zlo = gmin - (K - 1) * gh + cutoff
            self.s.zhi = gmin + (G - 1 + K - 1) * gh - cutoff
            G = self.s.G
        poly_coef(ftype, cutoff, self.s.pc)
        self.s.qc[0] = 0.0
        for k in range(5):
            self.s.qc[k + 1] = self.s.pc[k] / (k + 1.0)
        self.s.groups = groups
        if groups & GR_FABRIC:
            self.s.nk = AC_Z + 1
        elif groups & GR_NUMBER:
            self.s.nk = AC_VOL + 1
        elif groups & GR_KINETIC:
            self.s.nk = AC_MF + 6
        elif groups & GR_MOMENTUM:
            self.s.nk = AC_MOM + 3
        else:
            self.s.nk = 1
        self.s.tmin = tmin
        self.s.tmax = tmax
        self.needs_contacts = (groups & (GR_FABRIC | GR_CONTACT | GR_BOUNDARY)) != 0
        self.use_pair_sums = True
        self.every = every
        self.last_step = last_step
        self._W = np.zeros((G, NW))
        cdef double[:, ::1] Wv = self._W
        self.s.W = &Wv[0, 0]
        # moments of the polynomial functions: bucket (s, s - lo, hi - s)
        self.s.A1 = int(cutoff / gh) + 3
        self.s.mw = 5 * self.s.nk + (60 if groups & GR_CONTACT else 0)
        self.s.ks = self.s.nk
        self.s.kb = 5 * self.s.nk
        self.s.bs = 10
        if self.s.nk == 10 and groups & GR_CONTACT and ftype != GAUSS and ftype != HEAVISIDE:
            # the C kernel's interleaved rows (cg_poly_particles)
            self.s.mw = 120
            self.s.ks = 20
            self.s.kb = 10
            self.s.bs = 20
        elif self.s.nk > 10 and ftype != GAUSS and ftype != HEAVISIDE:
            # its general rows (number density, volume fraction, fabric; CG_GEN_LANES): the
            # values, then the 9 contact sums, per power
            self.s.mw = 6 * 32
            self.s.ks = 32
            self.s.kb = self.s.nk
            self.s.bs = 32
        nbk = (G + 1) * self.s.A1 * self.s.A1 if ftype != GAUSS else 1
        self._M = np.zeros((nbk, self.s.mw))
        self._used = np.zeros(nbk, np.uint8)
        # counters of the bucket sorts (the Gaussian's: (first point in reach, points))
        self._scnt = np.zeros((nbk if ftype != GAUSS else (G + 1) * (CG_GM + 1)) + 1,
                              np.int32)
        cdef double[:, ::1] Mv = self._M
        cdef unsigned char[::1] uv = self._used
        cdef int[::1] cv = self._scnt
        cdef double[:, ::1] Mpv
        cdef unsigned char[::1] upv
        self.s.M = &Mv[0, 0]
        self.s.used = &uv[0]
        if ftype == LUCY and groups & GR_CONTACT:
            self._Mp = np.zeros((nbk, CG_PW))
            self._usedp = np.zeros(nbk, np.uint8)
            Mpv = self._Mp
            upv = self._usedp
            self.s.Mp = &Mpv[0, 0]
            self.s.usedp = &upv[0]
            for k in range(3):
                self.s.p2[k] = (k + 2) * (k + 1) * self.s.pc[k + 2]
        self.s.scnt = &cv[0]
        self.s.count = 0
        self.s.halves = 0
        self.s.gsorted = 0
        self.s.tsum = 0.0
        self.s.error = 0
        self.s.seconds = 0.0
        self.s.ncap = 0
        free_second_set(&self.s)
        self.s.mass = NULL
        self.s.acc = NULL
        self.s.gidx = NULL
        self.s.skey = NULL
        self.s.sord = NULL
        self.s.stt = NULL
        self.s.sy = NULL

    def __dealloc__(self):
        free_second_set(&self.s)
        if self.s.direct != NULL:
            free(self.s.direct)
            self.s.direct = NULL
        if self.s.times != NULL:
            free(self.s.times)
            self.s.times = NULL

    def bind(self, mass, int n):
        """Point at the particle masses (a float64 array of at least n) and make room for n
        particles (call before every block of steps: the buffers may have moved)."""
        cdef const double[::1] mv = mass
        cdef double[:, ::1] av
        cdef int[::1] gv
        cdef double[::1] tv
        if mv.shape[0] < n:
            raise ValueError("mass must hold at least n values")
        self._mass = mass
        self.s.mass = &mv[0] if mv.shape[0] else NULL
        if self.s.ncap < n or self._acc is None:
            cap = max(n + n // 4, 16)
            self._acc = np.zeros((cap, NA))
            self._gidx = np.zeros(cap, np.int32)
            self._skey = np.zeros(cap, np.int32)
            self._sord = np.zeros(cap, np.int32)
            self._stt = np.zeros(cap)
            self._sy = np.zeros(cap)
            av = self._acc
            gv = self._gidx
            self.s.acc = &av[0, 0]
            self.s.gidx = &gv[0]
            gv = self._skey
            self.s.skey = &gv[0]
            gv = self._sord
            self.s.sord = &gv[0]
            tv = self._stt
            self.s.stt = &tv[0]
            tv = self._sy
            self.s.sy = &tv[0]
            self.s.ncap = cap
        if n > self.s.ncap:
            raise ValueError("bind: capacity")

    def hook_address(self):
        """(address of the accumulate function, address of the state) for the engine."""
        if self._mass is None:
            raise RuntimeError("Accumulator: bind(mass, n) first")
        return <size_t>&accumulate, <size_t>&self.s

    @property
    def pair_sums(self):
        """(axis, tolerance, fabric) if this accumulator can read the engine's per-particle
        pair sums (cg_hook.pxd CG_REC_PSUM: contact stress with Lucy or linear, or with the
        Gaussian without fabric fields), else None; then it reads light pair records."""
        if not self.use_pair_sums or self.s.ftype == HEAVISIDE or \
                not self.s.groups & GR_CONTACT or \
                (self.s.ftype == GAUSS and self.s.groups & GR_FABRIC):
            return None
        return (self.s.dz, self.s.ctol, bool(self.s.groups & GR_FABRIC))

    @property
    def error(self):
        return self.s.error

    def accumulate_arrays(self, const double[:, ::1] x, const double[:, ::1] v,
                          const double[::1] r, const int[::1] pi, const int[::1] pj,
                          const unsigned char[::1] pact, const double[:, ::1] pforce,
                          const int[::1] qp, const unsigned char[::1] qact,
                          const double[:, ::1] qforce, double time, long long step=0,
                          int threads=0, int le_f=-1, int le_g=0, double le_s=0.0):
        """One evaluation from arrays (as the engine's hook gets them): particles x, v, r (n);
        pairs pi, pj, pact, pforce (P, 3: force on i); wall contacts qp, qact, qforce (Q, 6:
        force on the particle, contact point); ``threads`` as the engine's (CGView.threads).
        Call bind(mass, n) first."""
        cdef CGView vw
        cdef int n = x.shape[0]
        if self._mass is None or n > self.s.ncap:
            raise RuntimeError("Accumulator: bind(mass, n) first")
        if v.shape[0] < n or r.shape[0] < n:
            raise ValueError("v and r must have n rows")
        if pj.shape[0] != pi.shape[0] or pact.shape[0] != pi.shape[0] or \
                pforce.shape[0] != pi.shape[0] or qact.shape[0] != qp.shape[0] or \
                qforce.shape[0] != qp.shape[0]:
            raise ValueError("contact arrays must have matching lengths")
        if (pforce.shape[0] and pforce.shape[1] != 3) or (qforce.shape[0] and
                                                           qforce.shape[1] != 6):
            raise ValueError("pforce must be (P, 3) and qforce (Q, 6)")
        vw.n = n
        vw.x = &x[0, 0] if n else NULL
        vw.v = &v[0, 0] if n else NULL
        vw.r = &r[0] if n else NULL
        vw.P = pi.shape[0]
        vw.pi = &pi[0] if vw.P else NULL
        vw.pj = &pj[0] if vw.P else NULL
        vw.pact = &pact[0] if vw.P else NULL
        vw.pforce = &pforce[0, 0] if vw.P else NULL
        vw.Q = qp.shape[0]
        vw.qp = &qp[0] if vw.Q else NULL
        vw.qact = &qact[0] if vw.Q else NULL
        vw.qforce = &qforce[0, 0] if vw.Q else NULL
        vw.psum = NULL
        vw.pw = 0
        vw.nd = 0
        vw.pdir = NULL
        vw.time = time
        vw.step = step
        vw.threads = threads
        vw.le_f = le_f
        vw.le_g = le_g
        vw.le_s = le_s
        with nogil:
            accumulate(&self.s, &vw)

    @property
    def t_window(self):
        """(tmin, tmax): the engine makes no records or sums for evaluations outside it
        (the evaluation only notes its time), and keeps its closing kick fused then."""
        return (self.s.tmin, self.s.tmax)

    @property
    def halves(self):
        """Evaluations whose particle kernel ran on two halves of the particles in parallel
        (threaded engines, at least ``set_chunk_min`` particles)."""
        return self.s.halves

    @property
    def gauss_sorted(self):
        """Evaluations whose Gaussian particle kernel ran bucket-sorted (cg_gauss_sorted: at
        most 8 grid points in any particle's reach; else per particle)."""
        return self.s.gsorted

    @property
    def seconds(self):
        """CPU time spent accumulating (s, this thread's CPU clock)."""
        return self.s.seconds

    def sums(self):
        """(time sum of the fields (G, 40) in the AC_* layout, count, sum of the times)."""
        out = np.array(self._W)
        cdef double[:, ::1] ov = out
        cdef Py_ssize_t k
        if self.s.ftype != GAUSS:
            with nogil:
                moments_to_grid(&self.s, &ov[0, 0])
        elif self.s.M2 != NULL:
            # the second grid of the Gaussian's halves (threaded engines)
            for k in range(self.s.G * NW):
                (&ov[0, 0])[k] += self.s.M2[k]
        if self.s.perz:
            out = fold_period(out, self.s.Gout, self.s.K)
        return out, int(self.s.count), float(self.s.tsum)

    def take_times(self):
        """Times of the evaluations since the last call (inside the window or not)."""
        out = np.array([self.s.times[k] for k in range(self.s.ntimes)], dtype=float) \
            if self.s.ntimes else np.zeros(0)
        self.s.ntimes = 0
        return out
