# cython: language_level=3
"""The time loop: velocity Verlet over particle and wall arrays, many steps per call.

Step order (one step, t -> t + dt), as `Simulation.run` documents it:
  1. v += dt/2 F/m, w += dt/2 T/I          (free particles; fixed ones keep v, w)
  2. x += dt v                              (all particles; fixed ones move with their v)
  3. walls move (prescribed motion), time += dt
  4. if some particle (or wall) moved more than skin/2 since the last rebuild: rebuild the
     candidate lists (detection, wall candidates) and move contact history to them
  5. F = m g, T = 0; contact forces of every candidate pair and wall candidate
  6. v += dt/2 F/m, w += dt/2 T/I
"""
import numpy as np

from cython.parallel cimport prange

from libc.math cimport sqrt, sin, cos, fabs, isfinite, M_PI, INFINITY
from libc.string cimport memset, memcpy, memmove
from libc.stdlib cimport malloc, realloc, free
from libc.stdint cimport uintptr_t

cdef extern from "pairsum.h":
    # a compact record of an interacting candidate for the CG pair sums' pass (pairs_fast)
    ctypedef struct pydpm_crec:
        double f[3]
        double r[3]
        int i, j, cross, pad
    # the rows a chunk of the threaded pass wrote into psum2 (listed once each)
    ctypedef struct pydpm_touch:
        unsigned char* mark
        int* list
        long n
from pydpm._ext._vec cimport dot3, cross3, sub3, zero3, copy3, matvec3, matTvec3
from pydpm._ext.laws cimport (contact_force, normal_force, NORMAL_LINEAR, NORMAL_NONE,
                              TANG_MINDLIN, TANG_NONE, TANG_SLIDING, P_KN, P_GN, P_KT, P_GT,
                              P_MUS, P_MUD, P_FLOOR, L_NORMAL, L_TANGENTIAL, L_ROLLING, L_TORSION,
                              L_ADHESION, NLAW, NPARAM, P_RANGE, H_TAN, H_ROLL, H_TOR,
                              H_PLASTIC, H_BOND, H_SIZE, NLAY, LAY_PRED, NREC, R_FN, R_FT,
                              R_EEL)
from pydpm._ext.wallgeom cimport (wall_distance, wall_candidates, wall_contact, WALL_MESH,
                                  WALL_UNION, WALL_PLANE)
from pydpm._ext.cg_hook cimport CGView, cg_hook_fn, CG_REC_FULL, CG_REC_LIGHT, CG_REC_PSUM, \
    CG_MAX_HOOKS

cdef enum:
    MOTION_NONE = 0
    MOTION_VELOCITY = 1       # constant pivot velocity and angular velocity about the pivot
    MOTION_OSCILLATE = 2      # pivot = x0 + a sin(2 pi f t + phase), constant angular velocity
    NMOTION_PAR = 8           # motion parameter row: (a_xyz, f, phase, pivot offset b_xyz)

cdef enum:
    # threaded fast path: the pair list is cut into this many fixed chunks, each scattered
    # serially in list order: in runs and separators (PAIR_RUNS) straight into F and T when
    # no particle is in two runs or two separators, else into own buffers summed in chunk
    # order (independent of the thread count either way)
    # (at most 8: every chunk has one bit in the uint8 touch_mask)
    FAST_CHUNKS = 8
    # phased threaded fast path: the chunks form PAIR_RUNS runs (run r: chunks r K/R ..
    # (r + 1) K/R - 2, K = FAST_CHUNKS, R = PAIR_RUNS), each followed by one separator chunk;
    # the runs scatter in parallel, each in chunk order, then the separators. Each run sweeps
    # along the pair list as the serial loop does, so the particles a chunk shares with the
    # next one are still in cache (an even/odd split, R = K/2, re-reads them from memory:
    # on a dense bed of 10^5 particles threads=1 ran at 0.91-0.94x the serial speed with
    # it, 0.96-0.97x with runs, in alternating blocks in one process). R is
    # fixed, so the result does not depend on the thread count; at most R threads scatter
    # pairs at once.
    PAIR_RUNS = 2
    RUN_LEN = 4             # FAST_CHUNKS / PAIR_RUNS: chunks per run, its separator included
    # threaded per-particle and per-contact loops: dynamic schedule in blocks of this many
    # (each index is computed alone, so the result does not depend on the schedule)
    PCHUNK = 2048
    # threaded fast path: the wall list (grouped by particle, key order) in this many fixed
    # chunks cut between particles, so that each particle's wall contacts stay in one chunk
    WCHUNKS = 8

cdef enum:
    ERR_NONE = 0
    ERR_OVERLAP = 1
    ERR_NONFINITE = 2


cdef struct Ctx:
    # raw pointers and scalars of one force evaluation (filled by Engine._fill_ctx)
    double* x
    double* v
    double* w
    double* vd
    double* wd
    double* r
    double* im
    const unsigned char* fixed
    const int* sp
    const int* pi
    const int* pj
    const signed char* img
    double* phist
    int hstride
    const int* qp
    const int* qw
    const int* qs
    double* qhist
    int qstride
    const double* par
    const int* law
    int S
    int hs
    int lay[NLAY]
    double L[3]
    int anyper
    int le_on
    int le_f
    int le_g
    double le_s
    double le_U
    double maxov
    int record
    int pred
    double dt
    double edge_reach   # laws (issue 4): bound on dt/2 |d(delta)/dt| (dashpot predictor), else 0
    int rows            # 1: pair_one/wall_one must zero `out` when not interacting (threaded rows)
    int need_rm         # 1: some law part (or the predictor) reads the reduced radius and mass
    int spin            # 1: some law part gives tangential forces or torques (else torques are 0)
    double* prec
    double* pgeo
    unsigned char* pact
    double* qrec
    double* qgeo
    unsigned char* qact
    double* pfl              # light records (record & CG_REC_LIGHT): force on i (3)
    pydpm_crec* pcr          # the fast pair loop's compact records for the pair sums' pass
                             # (pairsum.h; _psum_pass), or NULL (light records)
    Py_ssize_t pcn           # the records one pairs_fast call wrote, from pcr + k0
    int pcz                  # the axis whose image index they keep (the resolved axis, if
                             # periodic), or -1
    double* qfl              # light wall records: force on the particle, contact point (6)
    double* psum             # record & CG_REC_PSUM: per-particle pair sums (n, pw), cg_hook.pxd
    int pw                   # their row width: 10, or 18 with the fabric sums
    double* pdir             # pairs nearly perpendicular to the axis (capacity P, 11)
    int psum_dz
    double psum_tol
    int nd
    const int* wtype
    const int* wdp_off
    const int* wip_off
    const int* wsp
    const double* wdp
    const int* wip
    const double* wpos
    const double* wrot
    const double* wvel
    const double* wang
    int error
    int err_i
    int err_j
    double err_value


cdef inline void rotation_increment(const double* w, double dt, double* R) noexcept nogil:
    # R <- exp([w] dt) R (Rodrigues), R row-major 3x3
    cdef double th = sqrt(dot3(w, w)) * dt
    if th == 0.0:
        return
    cdef double k[3]
    cdef double c = cos(th), s = sin(th), oc = 1.0 - c
    cdef double A[9]
    cdef double B[9]
    cdef int a, b, m
    k[0] = w[0] * dt / th
    k[1] = w[1] * dt / th
    k[2] = w[2] * dt / th
    A[0] = c + k[0] * k[0] * oc
    A[1] = k[0] * k[1] * oc - k[2] * s
    A[2] = k[0] * k[2] * oc + k[1] * s
    A[3] = k[1] * k[0] * oc + k[2] * s
    A[4] = c + k[1] * k[1] * oc
    A[5] = k[1] * k[2] * oc - k[0] * s
    A[6] = k[2] * k[0] * oc - k[1] * s
    A[7] = k[2] * k[1] * oc + k[0] * s
    A[8] = c + k[2] * k[2] * oc
    for a in range(3):
        for b in range(3):
            B[3 * a + b] = A[3 * a] * R[b] + A[3 * a + 1] * R[3 + b] + A[3 * a + 2] * R[6 + b]
    for m in range(9):
        R[m] = B[m]


cdef inline void kick_view_one(int i, double h, const unsigned char* fixed, const double* im,
                               const double* v, const double* f, double* vk) noexcept nogil:
    # vk = v after kick_one (the same operations), v itself for a fixed particle
    cdef double hm
    cdef Py_ssize_t b = 3 * <Py_ssize_t>i
    if not fixed[i]:
        hm = h * im[i]
        vk[b] = v[b] + hm * f[b]
        vk[b + 1] = v[b + 1] + hm * f[b + 1]
        vk[b + 2] = v[b + 2] + hm * f[b + 2]
    else:
        vk[b] = v[b]
        vk[b + 1] = v[b + 1]
        vk[b + 2] = v[b + 2]


cdef inline void kick_one(int i, double h, const unsigned char* fixed, const double* im,
                          const double* ii, double* v, double* w, const double* f,
                          const double* t) noexcept nogil:
    # v += h F/m, w += h T/I (free particles). The operands are read into locals before the
    # stores (the stores could alias them otherwise, which would reload every operand); the
    # index is 64-bit (int arithmetic is compiled with wrap-around, -fwrapv: a sign
    # extension per access).
    cdef double hm, hi, f0, f1, f2, t0, t1, t2, v0, v1, v2, w0, w1, w2
    cdef Py_ssize_t b = 3 * <Py_ssize_t>i
    if not fixed[i]:
        hm = h * im[i]
        hi = h * ii[i]
        f0 = f[b]
        f1 = f[b + 1]
        f2 = f[b + 2]
        t0 = t[b]
        t1 = t[b + 1]
        t2 = t[b + 2]
        v0 = v[b]
        v1 = v[b + 1]
        v2 = v[b + 2]
        w0 = w[b]
        w1 = w[b + 1]
        w2 = w[b + 2]
        v[b] = v0 + hm * f0
        v[b + 1] = v1 + hm * f1
        v[b + 2] = v2 + hm * f2
        w[b] = w0 + hi * t0
        w[b + 1] = w1 + hi * t1
        w[b + 2] = w2 + hi * t2


cdef inline void kick_drift_one(int i, double h, double dt, int pred,
                                const unsigned char* fixed, const double* im,
                                const double* ii, double* x, double* v, double* w,
                                double* f, double* t, double* vd,
                                double* wd, bint pend, bint finit, double gx, double gy,
                                double gz) noexcept nogil:
    # kick_one, then (predictor) the second-order estimate of v(t + dt) for the dashpots,
    # vd = v + h F/m, wd = w + h T/I (fixed particles: their v, w), then x += dt v.
    # pend: the last step's closing kick (kick_one with the same F, T) comes first, in the
    # same pass, with the same operations (so the same numbers as two passes). finit: F and
    # T are read here for the last time before the next force pass, which starts from
    # F = m g, T = 0: they are set to that here (Engine._forces skips its own pass).
    cdef double hm, hi, f0, f1, f2, t0, t1, t2, v0, v1, v2, w0, w1, w2, m
    cdef Py_ssize_t b = 3 * <Py_ssize_t>i
    v0 = v[b]
    v1 = v[b + 1]
    v2 = v[b + 2]
    w0 = w[b]
    w1 = w[b + 1]
    w2 = w[b + 2]
    if not fixed[i]:
        hm = h * im[i]
        hi = h * ii[i]
        f0 = f[b]
        f1 = f[b + 1]
        f2 = f[b + 2]
        t0 = t[b]
        t1 = t[b + 1]
        t2 = t[b + 2]
        if pend:
            # written out twice: as a loop of 1 or 2 rounds GCC's code costs 2 % more
            # instructions per step (callgrind, CG benchmark scene)
            v0 = v0 + hm * f0
            v1 = v1 + hm * f1
            v2 = v2 + hm * f2
            w0 = w0 + hi * t0
            w1 = w1 + hi * t1
            w2 = w2 + hi * t2
        v0 = v0 + hm * f0
        v1 = v1 + hm * f1
        v2 = v2 + hm * f2
        w0 = w0 + hi * t0
        w1 = w1 + hi * t1
        w2 = w2 + hi * t2
        v[b] = v0
        v[b + 1] = v1
        v[b + 2] = v2
        w[b] = w0
        w[b + 1] = w1
        w[b + 2] = w2
        if pred:
            vd[b] = v0 + hm * f0
            vd[b + 1] = v1 + hm * f1
            vd[b + 2] = v2 + hm * f2
            wd[b] = w0 + hi * t0
            wd[b + 1] = w1 + hi * t1
            wd[b + 2] = w2 + hi * t2
    elif pred:
        vd[b] = v0
        vd[b + 1] = v1
        vd[b + 2] = v2
        wd[b] = w0
        wd[b + 1] = w1
        wd[b + 2] = w2
    x[b] = x[b] + dt * v0
    x[b + 1] = x[b + 1] + dt * v1
    x[b + 2] = x[b + 2] + dt * v2
    if finit:
        # as Engine._forces' first pass
        m = 1.0 / im[i] if im[i] > 0.0 else 0.0
        f[b] = m * gx
        f[b + 1] = m * gy
        f[b + 2] = m * gz
        t[b] = 0.0
        t[b + 1] = 0.0
        t[b + 2] = 0.0


cdef inline void law_needs(Ctx* c, int pred) noexcept nogil:
    # What the pair kernel may skip for every pair of this scene: the reduced radius and mass
    # (read by Hertz, Luding, Mindlin, rolling, torsion, adhesion and the predictor; not by the
    # linear normal force and sliding friction under plain velocity Verlet), and the torques
    # (zero without tangential, rolling and torsion parts)
    cdef int a
    cdef const int* lw
    c.need_rm = pred
    c.spin = 0
    for a in range(c.S * c.S):
        lw = c.law + a * NLAW
        if ((lw[L_NORMAL] != NORMAL_LINEAR and lw[L_NORMAL] != NORMAL_NONE)
                or lw[L_TANGENTIAL] == TANG_MINDLIN or lw[L_ROLLING] != 0
                or lw[L_TORSION] != 0 or lw[L_ADHESION] != 0):
            c.need_rm = 1
        if lw[L_TANGENTIAL] != 0 or lw[L_ROLLING] != 0 or lw[L_TORSION] != 0:
            c.spin = 1


cdef inline double edge_reach(Ctx* c, int n) noexcept nogil:
    # laws (issue 4): dt/2 times a bound on |d(delta)/dt| over the last step for any pair
    # (2 max|v| + the Lees-Edwards speed): a candidate out of contact but closer than this may
    # have left the contact within the first half of its step window; it is given to pair_one
    cdef int i
    cdef double a, va = 0.0
    for i in range(n):
        a = c.v[3 * i] * c.v[3 * i] + c.v[3 * i + 1] * c.v[3 * i + 1] + c.v[3 * i + 2] * c.v[3 * i + 2]
        if a > va:
            va = a
    return 0.5 * c.dt * (2.01 * sqrt(va) + 1.01 * fabs(c.le_U if c.le_on else 0.0))


cdef inline double max_range(Ctx* c) noexcept nogil:
    # Largest interaction range over the species table (pair_far's margin); 1e300 (no early
    # out) if a range is negative or not finite.
    cdef int a
    cdef double v, m = 0.0
    for a in range(c.S * c.S):
        v = c.par[a * NPARAM + P_RANGE]
        if not (v >= 0.0 and v < 1e300):
            return 1e300
        if v > m:
            m = v
    # a candidate out of contact whose step window reaches into it still gets its share of
    # the normal impulse (laws.pxd normal_force): it is not far
    return m + c.edge_reach


cdef inline bint pair_far(Ctx* c, int k, int i, int j, double maxr) noexcept nogil:
    # True if candidate k = (i, j) is beyond reach r_i + r_j + maxr, so that pair_one would
    # find it not interacting: the separation is computed exactly as pair_one computes it.
    cdef const double* x = c.x
    cdef double d0, d1, d2, rs
    cdef int ig
    d0 = x[3 * i] - x[3 * j]
    d1 = x[3 * i + 1] - x[3 * j + 1]
    d2 = x[3 * i + 2] - x[3 * j + 2]
    if c.anyper:
        d0 += c.img[3 * k] * c.L[0]
        d1 += c.img[3 * k + 1] * c.L[1]
        d2 += c.img[3 * k + 2] * c.L[2]
        if c.le_on:
            ig = c.img[3 * k + c.le_g]
            if ig != 0:
                if c.le_f == 0:
                    d0 += ig * c.le_s
                elif c.le_f == 1:
                    d1 += ig * c.le_s
                else:
                    d2 += ig * c.le_s
    rs = c.r[i] + c.r[j] + maxr
    return d0 * d0 + d1 * d1 + d2 * d2 >= rs * rs


cdef class Engine:
    """Compiled state of a run: views on the particle arrays, the species tables, the walls,
    the candidate lists with their contact history. Built and fed by `pydpm.Simulation`."""

    # particles
    cdef double[:, ::1] x, v, w, f, t, xref, vd, wd
    cdef double[::1] r, rint, im, ii
    cdef int[::1] sp
    cdef long long[::1] pid
    cdef unsigned char[::1] fixed
    cdef public int n
    cdef public int nlocal          # particles [0, nlocal) are owned, [nlocal, n) ghosts
    cdef object _idperm             # owned particles in id order (cached, see _id_order)
    cdef public double far_fraction  # candidates beyond reach at the last serial force pass
    # species
    cdef int[:, :, ::1] law
    cdef double[:, :, ::1] par
    cdef int lay[NLAY]
    cdef public int hsize
    # candidate pairs
    cdef int[::1] pi, pj
    cdef signed char[:, ::1] pimg
    cdef long long[::1] pkey
    cdef double[:, ::1] phist
    cdef public int npairs
    # walls
    cdef public int nw
    cdef int[::1] wtype, wdp_off, wip_off, wsp, wmot
    cdef double[::1] wdp, wbound
    cdef int[::1] wip
    cdef double[:, ::1] wpos, wpos0, wrot, wvel, wang, wforce, wtorque, wmpar, wposref, wrotref
    # wvc: translation velocity of each wall's pivot (the user-visible `velocity`); wvel: the
    # velocity of the wall origin, wvc + w x (origin - pivot), which the force kernel uses
    cdef double[:, ::1] wvc
    cdef bint whand          # some wall has several sub-elements whose contacts can hand over
    cdef public bint wall_handover   # hand contact history over between sub-elements (default)
    # wall candidates
    cdef int[::1] qp, qw, qs
    cdef long long[::1] qkey
    cdef double[:, ::1] qhist
    cdef public int nq
    # records (filled on the last step of a run when asked)
    cdef double[:, ::1] prec, qrec, pgeo, qgeo
    cdef unsigned char[::1] pact, qact
    cdef public bint recorded
    # light records and compiled coarse-graining hooks called by the step loop (cg_hook.pxd)
    cdef double[:, ::1] pfl, qfl
    # the fast pair loop's compact records (Ctx.pcr, 64-byte aligned in pcrbuf) and the
    # segments of them the pass reads in order (one per pairs_fast call)
    cdef double[::1] pcrbuf
    cdef long pcs0[FAST_CHUNKS]
    cdef long pcsn[FAST_CHUNKS]
    cdef int npcs
    cdef cg_hook_fn hook_fn[CG_MAX_HOOKS]
    cdef void* hook_state[CG_MAX_HOOKS]
    cdef long long hook_every[CG_MAX_HOOKS]
    cdef long long hook_last[CG_MAX_HOOKS]
    cdef double hook_tmin[CG_MAX_HOOKS]    # the hook's time window (t_window): outside it the
    cdef double hook_tmax[CG_MAX_HOOKS]    # hook reads nothing, so nothing is made for it
    cdef int hook_contacts[CG_MAX_HOOKS]
    cdef int hook_sums[CG_MAX_HOOKS]     # 1: the hook reads per-particle pair sums (CG_REC_PSUM)
    cdef double[:, ::1] psum, pdir
    cdef double[:, ::1] psum2               # threaded engines: rows a chunk does not own
    cdef int[::1] alist
    cdef unsigned char[::1] pmark           # threaded pass: psum2 rows written (pydpm_touch)
    cdef int[::1] plist                     # and their lists, (2, psum rows)
    cdef int psum_dz, psum_ok, psum_dirty, psum_w
    cdef public int psum_nd                 # pairs of the last sums listed for direct scatter
    cdef public long long psum_passes       # force passes that made pair sums (tests)
    cdef double psum_tol
    cdef public int nhook
    cdef object hook_owners
    # scalars
    cdef double lo[3]
    cdef double hi[3]
    cdef double L[3]
    cdef int per[3]
    cdef double g[3]
    cdef public double dt, time, skin, max_overlap, wall_disp
    cdef public long long step
    cdef public int dim
    cdef public bint mid_step, forces_valid, needs_rebuild, predict, detector_built
    # serial force pass of linear / sliding-friction scenes through pairs_fast and walls_fast
    # (the same numbers as the generic kernels; False: always the generic kernels)
    cdef public bint fast_path
    cdef public long fast_passes      # force passes that took pairs_fast (tests, diagnostics)
    cdef public int error, err_i, err_j
    cdef public double err_value
    cdef public long long rebuilds
    cdef object detector
    cdef public object rebuild_phases   # seconds per rebuild phase (rebuild())
    # Lees-Edwards: flow axis f, gradient axis g, velocity jump U across the box, offset s(t)
    cdef public int threads
    cdef bint carry_by_key          # the pair list holds bare (key, history) rows
    cdef double[:, ::1] pf, qf
    cdef double[::1] fbuf, tbuf       # threaded fast path: chunks 1.. force/torque buffers
    cdef int[::1] csr_start, csr_k, wcsr_start, wcsr_q
    cdef bint csr_valid               # threaded mode: the per-rebuild structures are current
    cdef bint bound                   # bind_particles was called
    cdef bint csr_built               # the per-particle contact lists (generic threaded path)
    # threaded fast path: per particle a bit per pair chunk (bit ch: chunk ch scatters into
    # it) and, when not phased, the particles chunks 1.. touch (ascending: the gather)
    cdef int[::1] touch_list
    cdef unsigned char[::1] touch_mask
    cdef readonly int ntouch
    cdef readonly bint phased         # no particle is touched by two runs or two separators
    # _kick_drift counts the particles beyond the rebuild limit in the same pass;
    # _moved_too_far takes the count when its limit is the same (else it counts again)
    cdef int far_pre
    cdef double far_pre_lim
    cdef bint far_pre_valid
    # _steps' fused passes: the closing kick of the last step is still to be applied (by the
    # next _kick_drift); F = m g and T = 0 already (the next _forces skips its first pass)
    cdef bint kick_pending
    cdef bint v_view                        # the hooks read vkick (v with the pending kick)
    cdef double[:, ::1] vkick
    cdef bint f_ready
    cdef int wcut[WCHUNKS + 1]        # threaded fast walls: chunk ch is q in [wcut[ch], ..[ch+1])
    cdef double[::1] wfbuf            # per-chunk wall force and torque sums (6 nw per chunk)
    cdef public int le_on, le_f, le_g
    cdef public double le_U, le_offset, le_offset_ref

    def __init__(self):
        self.n = 0
        self.nlocal = 0
        self._idperm = None
        self.far_fraction = 1.0
        self.npairs = 0
        self.nq = 0
        self.nw = 0
        self.time = 0.0
        self.step = 0
        self.skin = 0.0
        self.max_overlap = 0.5
        self.mid_step = False
        self.forces_valid = False
        self.needs_rebuild = True
        self.error = ERR_NONE
        self.rebuilds = 0
        self.recorded = False
        self.wall_disp = 0.0
        self.whand = False
        self.wall_handover = True
        self.hsize = 0
        self.predict = True
        self.fast_path = True
        self.fast_passes = 0
        self.detector_built = False
        self.threads = 0
        self.csr_valid = False
        self.csr_built = False
        self.ntouch = 0
        self.phased = False
        self.far_pre_valid = False
        self.touch_list = np.zeros(1, np.int32)
        self.touch_mask = np.zeros(1, np.uint8)
        self.wfbuf = np.zeros(1)
        self.le_on = 0
        self.le_f = 0
        self.le_g = 1
        self.le_U = 0.0
        self.le_offset = 0.0
        self.le_offset_ref = 0.0
        self.vd = np.zeros((1, 3))
        self.wd = np.zeros((1, 3))
        self.pf = np.zeros((1, 9))
        self.fbuf = np.zeros(1)
        self.tbuf = np.zeros(1)
        self.qf = np.zeros((1, 9))
        self.prec = np.zeros((0, NREC))
        self.qrec = np.zeros((0, NREC))
        self.pgeo = np.zeros((0, 7))
        self.qgeo = np.zeros((0, 7))
        self.pact = np.zeros(0, np.uint8)
        self.qact = np.zeros(0, np.uint8)
        self.pfl = np.zeros((0, 3))
        self.pcrbuf = np.zeros(8)
        self.npcs = 0
        self.qfl = np.zeros((0, 6))
        self.nhook = 0
        self.psum = np.zeros((0, 10))
        self.psum_w = 10
        self.pdir = np.zeros((0, 11))
        self.psum2 = np.zeros((0, 10))
        self.alist = np.zeros(0, np.intc)
        self.pmark = np.zeros(0, np.uint8)
        self.plist = np.zeros(0, np.intc)
        self.psum_ok = 0
        self.psum_nd = 0
        self.psum_dirty = 0
        self.psum_passes = 0
        self.hook_owners = []
        for k in range(NLAY):
            self.lay[k] = -1
        self.pi = np.zeros(0, np.int32)
        self.pj = np.zeros(0, np.int32)
        self.pimg = np.zeros((0, 3), np.int8)
        self.pkey = np.zeros(0, np.int64)
        self.phist = np.zeros((0, 1), np.float64)
        self.qp = np.zeros(0, np.int32)
        self.qw = np.zeros(0, np.int32)
        self.qs = np.zeros(0, np.int32)
        self.qkey = np.zeros(0, np.int64)
        self.qhist = np.zeros((0, 1), np.float64)
        self.set_walls(np.zeros(0, np.int32), np.zeros(0, np.int32), np.zeros(0, np.int32),
                       np.zeros(0, np.int32), np.zeros(0, np.int32), np.zeros(1),
                       np.zeros(1, np.int32), np.zeros((0, 3)), np.zeros((0, 9)),
                       np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, NMOTION_PAR)),
                       np.zeros(0))

    # ---------------------------------------------------------------- configuration
    def bind_particles(self, int n, double[:, ::1] x, double[:, ::1] v, double[:, ::1] w,
                       double[:, ::1] f, double[:, ::1] t, double[::1] r, double[::1] rint,
                       double[::1] im, double[::1] ii, int[::1] sp, long long[::1] pid,
                       unsigned char[::1] fixed, double[:, ::1] xref):
        """Point the engine at the particle buffers (called whenever they are reallocated).
        Sets nlocal = n (every particle owned); a caller with ghosts sets nlocal afterwards."""
        self.bound = True
        self.f_ready = False
        self.kick_pending = False
        self.v_view = False
        self.vkick = np.zeros((0, 3))
        self.n = n
        self.nlocal = n
        self.x = x
        self.v = v
        self.w = w
        self.f = f
        self.t = t
        self.r = r
        self.rint = rint
        self.im = im
        self.ii = ii
        self.sp = sp
        self.pid = pid
        self.fixed = fixed
        self.xref = xref
        if self.vd.shape[0] < x.shape[0]:
            self.vd = np.zeros((x.shape[0], 3))
            self.wd = np.zeros((x.shape[0], 3))

    def set_species(self, int[:, :, ::1] law, double[:, :, ::1] par, layout):
        """Law-id table (S,S,NLAW), parameter table (S,S,NPARAM), history layout dict."""
        cdef int old = self.hsize
        if law.shape[2] != NLAW or par.shape[2] != NPARAM:
            raise ValueError("species tables have the wrong width")
        self.law = law
        self.par = par
        names = ("tan", "roll", "tor", "plastic", "bond")
        for k, name in enumerate(names):
            self.lay[k] = int(layout.get(name, -1))
        self.hsize = int(layout["size"])
        self.lay[H_SIZE] = self.hsize
        if self.hsize != old:
            self.phist = np.zeros((self.npairs, max(self.hsize, 1)))
            self.qhist = np.zeros((self.nq, max(self.hsize, 1)))

    def set_domain(self, lo, hi, periodic, int dim, gravity, double dt, double skin,
                   double max_overlap):
        for k in range(3):
            self.lo[k] = lo[k]
            self.hi[k] = hi[k]
            self.L[k] = hi[k] - lo[k]
            self.per[k] = 1 if periodic[k] else 0
            self.g[k] = gravity[k]
        self.dim = dim
        self.dt = dt
        self.skin = skin
        self.max_overlap = max_overlap

    def set_lees_edwards(self, bint on, int flow, int gradient, double velocity_jump):
        """Lees-Edwards images across the gradient axis: the image above the box (gradient
        coordinate + L_g) is displaced by +s(t) along the flow axis and moves with +U, with
        s(t) = U t (mod L_f); U = shear rate * L_g."""
        self.le_on = 1 if on else 0
        self.le_f = flow
        self.le_g = gradient
        self.le_U = velocity_jump
        self.needs_rebuild = True

    def set_detector(self, detector):
        self.detector = detector
        self.needs_rebuild = True

    def set_walls(self, int[::1] wtype, int[::1] wdp_off, int[::1] wip_off, int[::1] wsp,
                  int[::1] wmot, double[::1] wdp, int[::1] wip, double[:, ::1] wpos,
                  double[:, ::1] wrot, double[:, ::1] wvel, double[:, ::1] wang,
                  double[:, ::1] wmpar, double[::1] wbound):
        """Walls: type, offsets into the flat parameter buffers, species, motion kind, pose
        (position of the origin, row-major rotation), translation velocity of the pivot,
        angular velocity (about the pivot), motion parameters and a bounding radius about the
        wall origin (turns a rotation into a displacement bound).

        Motion parameter row (NMOTION_PAR doubles): (a_x, a_y, a_z, f, phase, b_x, b_y, b_z):
        oscillation amplitude vector a (m), frequency f (Hz) and phase (rad), and the pivot
        (axis point) as a body-frame offset b from the origin: pivot = position + R b (b = 0:
        the wall turns about its origin)."""
        cdef int k, a
        cdef double rb[3]
        cdef double tmp[3]
        if wmpar.shape[0] != wtype.shape[0] or (wtype.shape[0] and
                                                 wmpar.shape[1] != NMOTION_PAR):
            raise ValueError("wall motion rows: expected (walls, %d)" % NMOTION_PAR)
        self.nw = wtype.shape[0]
        self.wtype = wtype
        self.wdp_off = wdp_off
        self.wip_off = wip_off
        self.wsp = wsp
        self.wmot = wmot
        self.wdp = wdp
        self.wip = wip
        self.wpos = wpos
        self.wpos0 = np.array(wpos, copy=True)
        self.wrot = wrot
        self.wvc = wvel
        self.wvel = np.array(wvel, copy=True)
        self.wang = wang
        self.wmpar = wmpar
        self.wbound = wbound
        self.wforce = np.zeros((self.nw, 3))
        self.wtorque = np.zeros((self.nw, 3))
        self.wposref = np.array(wpos, copy=True)
        self.wrotref = np.array(wrot, copy=True)
        self.whand = False
        for k in range(self.nw):
            # origin velocity = pivot velocity + w x (origin - pivot), origin - pivot = -R b
            matvec3(&self.wrot[k, 0], &self.wmpar[k, 5], rb)
            cross3(&self.wang[k, 0], rb, tmp)
            for a in range(3):
                self.wvel[k, a] = self.wvc[k, a] - tmp[a]
            if self.wtype[k] == WALL_MESH or self.wtype[k] == WALL_UNION:
                self.whand = True
        self.needs_rebuild = True

    def set_wall_origin(self, int k, pos0):
        """Reference position of an oscillating wall's pivot (pivot = x0 + a sin(2 pi f t +
        phase)); for the other motions the pivot follows from the pose (position + R b)."""
        for a in range(3):
            self.wpos0[k, a] = pos0[a]

    def wall_views(self):
        """The engine's wall buffers (views, in place): pose, pivot velocity ("velocity"),
        angular velocity, force, torque (about the origin), the oscillation reference
        ("origin"), the motion row ("motion"), the displacement bound radius ("bound") and the
        origin velocity the contact kernel uses ("origin_velocity", read-only use)."""
        return dict(position=np.asarray(self.wpos), rotation=np.asarray(self.wrot),
                    velocity=np.asarray(self.wvc), angular_velocity=np.asarray(self.wang),
                    force=np.asarray(self.wforce), torque=np.asarray(self.wtorque),
                    origin=np.asarray(self.wpos0), motion=np.asarray(self.wmpar),
                    bound=np.asarray(self.wbound), origin_velocity=np.asarray(self.wvel))

    # ---------------------------------------------------------------- candidate lists
    def rebuild(self):
        """Wrap periodic coordinates, rebuild candidate pairs and wall candidates, and move
        the contact history onto the new lists by merging sorted keys."""
        cdef int n = self.n
        cdef int k, a
        if not self.bound:
            raise RuntimeError("Engine.rebuild: no particles bound (call bind_particles first)")
        self.f_ready = False                # (particles may be sorted, added or removed)
        from time import perf_counter
        ph = self.rebuild_phases
        if ph is None:
            ph = self.rebuild_phases = dict(prepare=0.0, build=0.0, pairs=0.0, set_pairs=0.0,
                                            walls=0.0, finish=0.0)
        t0 = perf_counter()
        xa = np.asarray(self.x)[:n]
        if not np.isfinite(xa).all():
            bad = int(np.flatnonzero(~np.isfinite(xa).all(axis=1))[0])
            self.error = ERR_NONFINITE
            self.err_i = bad
            self.err_j = -1
            return
        if self.le_on:
            # keep the offset in [0, L_f): the new pairs' flow images absorb whole periods
            self.le_offset -= np.floor(self.le_offset / self.L[self.le_f]) * self.L[self.le_f]
            self._le_wrap(xa)
        for a in range(3):
            if self.per[a]:
                col = xa[:, a]
                col -= np.floor((col - self.lo[a]) / self.L[a]) * self.L[a]
                # guard the half-open interval against round-off
                col[col >= self.hi[a]] = self.lo[a]
        reach = np.asarray(self.rint)[:n] + 0.5 * self.skin
        lo = np.array([self.lo[0], self.lo[1], self.lo[2]])
        hi = np.array([self.hi[0], self.hi[1], self.hi[2]])
        per = np.array([self.per[0], self.per[1], self.per[2]], dtype=bool)
        self._detector_threads()
        t1 = perf_counter()
        ph["prepare"] += t1 - t0
        if self.le_on and n > 1:
            i, j, img = self._le_pairs(xa, reach, lo, hi, per)
            self.detector_built = False      # the detector holds ghosts: inserts rebuild
        elif n > 1:
            self.detector.build(xa, reach, lo, hi, per, self.dim)
            t2 = perf_counter()
            ph["build"] += t2 - t1
            t1 = t2
            i, j, img = self.detector.pairs()
            self.detector_built = True
        else:
            self.detector_built = False
            i = np.zeros(0, np.int32)
            j = np.zeros(0, np.int32)
            img = np.zeros((0, 3), np.int8)
        t2 = perf_counter()
        ph["pairs"] += t2 - t1
        self._set_pairs(np.asarray(i, np.int32), np.asarray(j, np.int32),
                        np.asarray(img, np.int8))
        t1 = perf_counter()
        ph["set_pairs"] += t1 - t2
        self._rebuild_walls()
        t2 = perf_counter()
        ph["walls"] += t2 - t1
        np.asarray(self.xref)[:n] = xa
        self.wall_disp = 0.0
        self.le_offset_ref = self.le_offset
        self.needs_rebuild = False
        self.rebuilds += 1
        ph["finish"] += perf_counter() - t2

    def _detector_threads(self):
        """Give the detector the engine's thread count (detectors with a `threads` setting:
        LinkedCell and HGrid search in parallel with the same pair list)."""
        det = self.detector
        th = getattr(det, "threads", None)
        if th is not None and th != self.threads:
            det.threads = self.threads

    def _le_wrap(self, xa):
        """A particle leaving through the top of the gradient axis comes back at the bottom,
        shifted by -s along the flow axis and with -U flow velocity (and the reverse). The
        predicted velocities (the dashpots' vd, read by the forces that follow this rebuild)
        shift with v, so the forces do not depend on the step at which a particle is wrapped."""
        f, g = self.le_f, self.le_g
        va = np.asarray(self.v)[:self.n]
        k = np.floor((xa[:, g] - self.lo[g]) / self.L[g])
        if np.any(k):
            xa[:, g] -= k * self.L[g]
            xa[:, f] -= k * self.le_offset
            va[:, f] -= k * self.le_U
            if self.vd.shape[0] >= self.n:
                np.asarray(self.vd)[:self.n, f] -= k * self.le_U

    def _le_pairs(self, xa, reach, lo, hi, per):
        """Pairs with Lees-Edwards images: ghosts of the particles near the bottom of the
        gradient axis are placed above the top (shifted by +s along the flow axis), the
        detector runs with the gradient axis open, and pairs with a ghost map back to
        (particle, image) with image[g] = -1."""
        f, g = self.le_f, self.le_g
        n = xa.shape[0]
        band = 2.0 * float(reach.max())
        near = np.flatnonzero(xa[:, g] < self.lo[g] + band)
        gx = xa[near].copy()
        gx[:, g] += self.L[g]
        gx[:, f] += self.le_offset
        m = np.floor((gx[:, f] - self.lo[f]) / self.L[f])
        gx[:, f] -= m * self.L[f]
        gx[gx[:, f] >= self.hi[f], f] = self.lo[f]
        allx = np.ascontiguousarray(np.concatenate([xa, gx]))
        allr = np.ascontiguousarray(np.concatenate([reach, reach[near]]))
        per2 = per.copy()
        per2[g] = False
        hi2 = hi.copy()
        hi2[g] += band
        self.detector.build(allx, allr, lo, hi2, per2, self.dim)
        i, j, img = self.detector.pairs()
        i = np.asarray(i, np.int64)
        j = np.asarray(j, np.int64)
        img = np.asarray(img, np.int64)
        gi, gj = i >= n, j >= n
        keep = ~(gi & gj)
        i, j, img, gi, gj = i[keep], j[keep], img[keep], gi[keep], gj[keep]
        # orient so that the ghost (if any) is j
        sw = gi
        i2 = np.where(sw, j, i)
        j2 = np.where(sw, i, j)
        img2 = np.where(sw[:, None], -img, img)
        ghost = j2 >= n
        gk = j2[ghost] - n
        img2[ghost, g] = -1
        img2[ghost, f] += m[gk].astype(np.int64)
        j2[ghost] = near[gk]
        return i2.astype(np.int32), j2.astype(np.int32), img2.astype(np.int8)

    def insert(self, int first):
        """Particles first..n-1 were appended: add their candidate pairs and wall candidates
        without a full rebuild (detector.insert), and give them a reference position."""
        cdef int n = self.n
        if self.needs_rebuild or self.detector is None or first == 0 or \
                not self.detector_built:
            self.needs_rebuild = True
            return
        xa = np.asarray(self.x)[first:n]
        reach = np.asarray(self.rint)[first:n] + 0.5 * self.skin
        i, j, img = self.detector.insert(np.ascontiguousarray(xa), np.ascontiguousarray(reach),
                                         first)
        ni = np.concatenate([np.asarray(self.pi), np.asarray(i, np.int32)])
        nj = np.concatenate([np.asarray(self.pj), np.asarray(j, np.int32)])
        nimg = np.concatenate([np.asarray(self.pimg), np.asarray(img, np.int8)])
        self._set_pairs(ni, nj, nimg)
        self._rebuild_walls()
        np.asarray(self.xref)[first:n] = xa
        self.forces_valid = False

    def remove(self, new_index):
        """Particles were removed: new_index[old] is the new index or -1. Pairs and wall
        candidates of removed particles are dropped, the rest renumbered (order kept)."""
        m = np.ascontiguousarray(new_index, np.int64)
        cdef const long long[::1] vm = m
        cdef int M = vm.shape[0], P = self.npairs, Q = self.nq, hw = self.phist.shape[1]
        cdef int qhw = self.qhist.shape[1], k, c, a, x, y, bad = 0
        cdef long long u, v
        pi = np.empty(P, np.int32)
        pj = np.empty(P, np.int32)
        pimg = np.empty((P, 3), np.int8)
        pkey = np.empty(P, np.int64)
        phist = np.empty((P, hw))
        qp = np.empty(Q, np.int32)
        qw = np.empty(Q, np.int32)
        qs = np.empty(Q, np.int32)
        qkey = np.empty(Q, np.int64)
        qhist = np.empty((Q, qhw))
        cdef int[::1] opi = self.pi, opj = self.pj, npi = pi, npj = pj
        cdef signed char[:, ::1] oim = self.pimg, nim = pimg
        cdef long long[::1] okey = self.pkey, nkey = pkey
        cdef double[:, ::1] oh = self.phist, nh = phist
        cdef int[::1] oqp = self.qp, oqw = self.qw, oqs = self.qs, nqp = qp, nqw = qw, nqs = qs
        cdef long long[::1] oqk = self.qkey, nqk = qkey
        cdef double[:, ::1] oqh = self.qhist, nqh = qhist
        with nogil:
            c = 0
            for k in range(P):
                x = opi[k]
                y = opj[k]
                if x < 0 or x >= M or y < 0 or y >= M:
                    bad = 1
                    break
                u = vm[x]
                v = vm[y]
                if u < 0 or v < 0:
                    continue
                npi[c] = <int> u
                npj[c] = <int> v
                for a in range(3):
                    nim[c, a] = oim[k, a]
                nkey[c] = okey[k]
                for a in range(hw):
                    nh[c, a] = oh[k, a]
                c += 1
            P = c
            c = 0
            if not bad:
                for k in range(Q):
                    x = oqp[k]
                    if x < 0 or x >= M:
                        bad = 1
                        break
                    u = vm[x]
                    if u < 0:
                        continue
                    nqp[c] = <int> u
                    nqw[c] = oqw[k]
                    nqs[c] = oqs[k]
                    nqk[c] = oqk[k]
                    for a in range(qhw):
                        nqh[c, a] = oqh[k, a]
                    c += 1
            Q = c
        if bad:
            raise IndexError(f"new_index has {M} entries: a candidate list names a particle "
                             f"outside 0..{M - 1}")
        self.pi = pi[:P].copy()
        self.pj = pj[:P].copy()
        self.pimg = pimg[:P].copy()
        self.pkey = pkey[:P].copy()
        self.phist = phist[:P].copy()
        self.npairs = P
        self.qp = qp[:Q].copy()
        self.qw = qw[:Q].copy()
        self.qs = qs[:Q].copy()
        self.qkey = qkey[:Q].copy()
        self.qhist = qhist[:Q].copy()
        self.nq = Q
        # the detector's structure now holds stale indices: the next insert rebuilds
        self.detector_built = False
        self.csr_valid = False
        self.forces_valid = False

    cdef void _pair_order(self, const int* pi, const int* pj, int P, int nb, int* cnt,
                          int* tmp, int* order) noexcept nogil:
        # Stable order of pairs by (i, j): order[r] = the r-th pair, the same as a stable
        # argsort of (i << 32 | j). Two counting-sort passes (by j, then stably by i) over nb
        # buckets (every index < nb); cnt holds nb + 1 ints, tmp and order P ints.
        cdef int k, b, c
        for b in range(nb + 1):
            cnt[b] = 0
        for k in range(P):
            cnt[pj[k] + 1] += 1
        for b in range(nb):
            cnt[b + 1] += cnt[b]
        for k in range(P):
            c = pj[k]
            tmp[cnt[c]] = k
            cnt[c] += 1
        for b in range(nb + 1):
            cnt[b] = 0
        for k in range(P):
            cnt[pi[k] + 1] += 1
        for b in range(nb):
            cnt[b + 1] += cnt[b]
        for k in range(P):
            c = tmp[k]
            order[cnt[pi[c]]] = c
            cnt[pi[c]] += 1

    cdef int _merge_pairs(self, const int* opi, const int* opj, const long long* okey,
                          const double* oh, int ostride, int P0, const int* operm,
                          const int* npi, const int* npj, const long long* nkey, double* nh,
                          int nstride, int P, int hs) noexcept nogil:
        # History of the new pairs (sorted by (i, j)) from the old ones (sorted by (i, j), or
        # in the order operm if not NULL): a linear merge on the particle indices. Indices
        # have not changed since the old list was made (reorder and remove renumber it), so
        # equal (i, j) means equal key; checked, -1 on a mismatch (the caller falls back to
        # matching keys). The first old row of equal (i, j) wins, like a search by key.
        # (merge_range over all new pairs: its start by binary search is the first old pair)
        return merge_range(opi, opj, okey, oh, ostride, P0, operm, npi, npj, nkey, nh, nstride,
                           0, P, hs)

    cdef int _merge_keys(self, const long long* okey, const double* oh, int ostride, int P0,
                         const long long* nkey, double* nh, int nstride, int P,
                         int hs) noexcept nogil:
        # History rows for nkey (ascending) from okey (ascending): linear merge, the first old
        # row of an equal key wins (a left search). -1 if either list is not sorted.
        cdef int a, b, r
        for a in range(1, P0):
            if okey[a] < okey[a - 1]:
                return -1
        for b in range(1, P):
            if nkey[b] < nkey[b - 1]:
                return -1
        a = 0
        for b in range(P):
            while a < P0 and okey[a] < nkey[b]:
                a += 1
            if a >= P0:
                break
            if okey[a] == nkey[b]:
                for r in range(hs):
                    nh[b * nstride + r] = oh[a * ostride + r]
        return 0

    def _set_pairs(self, i, j, img):
        """Install candidate pairs. Each pair is oriented so that i has the lower id, keyed by
        (id_lo << 32 | id_hi), and the list is ordered by particle index (i, then j) so that
        the force loop walks memory in particle order; history moves over by key. Pairs of
        two ghosts (both indices >= nlocal) are dropped."""
        cdef int[::1] ai = np.ascontiguousarray(i, np.int32)
        cdef int[::1] aj = np.ascontiguousarray(j, np.int32)
        cdef signed char[:, ::1] aim = np.ascontiguousarray(
            np.asarray(img, np.int8).reshape(-1, 3))
        cdef int P = ai.shape[0], n = self.n, nloc = self.nlocal, k, c, x, y, P1 = 0, bad = 0
        cdef int hs = self.hsize, hw = max(self.hsize, 1), P0 = self.npairs, res = 0, srt = 1
        cdef int nb
        cdef signed char sgn
        cdef long long a, b
        if aj.shape[0] != P or aim.shape[0] != P:
            raise ValueError("i, j and image must have the same length")
        oi = np.empty(P, np.int32)
        oj = np.empty(P, np.int32)
        oim = np.empty((P, 3), np.int8)
        ok = np.empty(P, np.int64)
        cdef int[::1] voi = oi, voj = oj
        cdef signed char[:, ::1] voim = oim
        cdef long long[::1] vok = ok
        cdef const long long* pid = &self.pid[0] if n else NULL
        cdef int nth = self.threads
        cdef bint par = nth > 0 and P >= 2 * RB_MIN
        if par:
            P1 = orient_threaded(&ai[0], &aj[0], &aim[0, 0], P, n, nloc, pid, &voi[0], &voj[0],
                                 &voim[0, 0], &vok[0], nth)
            bad = P1 < 0
        elif P > 0:
            with nogil:
                P1 = orient_range(&ai[0], &aj[0], &aim[0, 0], 0, P, n, nloc, pid, &voi[0],
                                  &voj[0], &voim[0, 0], &vok[0], &bad)
        if bad:
            raise IndexError(f"candidate pairs must name particles 0..{n - 1}")
        if par:
            cnt = np.empty(1, np.int32)
            tmp = cnt
            order = cnt
        else:
            cnt = np.empty(n + 1, np.int32)
            tmp = np.empty(max(P1, 1), np.int32)
            order = np.empty(max(P1, 1), np.int32)
        cdef int[::1] vcnt = cnt, vtmp = tmp, vord = order
        pi = np.empty(P1, np.int32)
        pj = np.empty(P1, np.int32)
        pimg = np.empty((P1, 3), np.int8)
        pkey = np.empty(P1, np.int64)
        hist = np.zeros((P1, hw))
        cdef int[::1] npi = pi, npj = pj
        cdef signed char[:, ::1] nim = pimg
        cdef long long[::1] nk = pkey
        cdef double[:, ::1] nh = hist
        cdef int[::1] opi = self.pi, opj = self.pj
        cdef long long[::1] okey = self.pkey
        cdef double[:, ::1] oh = self.phist
        cdef int[::1] vperm
        cdef int* operm = NULL
        if par and P1 > 0:
            sort_pairs_threaded(&voi[0], &voj[0], &voim[0, 0], &vok[0], P1, n, &npi[0], &npj[0],
                                &nim[0, 0], &nk[0], nth)
        with nogil:
            if P1 > 0 and not par:
                self._pair_order(&voi[0], &voj[0], P1, n, &vcnt[0], &vtmp[0], &vord[0])
            for k in range(P1 if not par else 0):
                c = vord[k]
                npi[k] = voi[c]
                npj[k] = voj[c]
                nim[k, 0] = voim[c, 0]
                nim[k, 1] = voim[c, 1]
                nim[k, 2] = voim[c, 2]
                nk[k] = vok[c]
            # is the old list in (i, j) order? (not after a removal)
            for k in range(1, P0):
                if (opi[k] < opi[k - 1]) or (opi[k] == opi[k - 1] and opj[k] < opj[k - 1]):
                    srt = 0
                    break
        if hs > 0 and P0 > 0 and P1 > 0 and self.carry_by_key:
            # the old rows are bare (key, history) rows (seed_history): match by key
            hist = self._carry_history(np.asarray(self.pkey)[:P0],
                                       np.asarray(self.phist)[:P0], pkey)
        elif hs > 0 and P0 > 0 and P1 > 0:
            if not srt:
                nb = int(max(np.asarray(self.pi)[:P0].max(), np.asarray(self.pj)[:P0].max())) + 1
                cnt = np.empty(nb + 1, np.int32)
                tmp = np.empty(P0, np.int32)
                perm = np.empty(P0, np.int32)
                vcnt = cnt
                vtmp = tmp
                vperm = perm
                operm = &vperm[0]
                with nogil:
                    self._pair_order(&opi[0], &opj[0], P0, nb, &vcnt[0], &vtmp[0], operm)
            if par:
                res = merge_pairs_threaded(&opi[0], &opj[0], &okey[0], &oh[0, 0], oh.shape[1],
                                           P0, operm, &npi[0], &npj[0], &nk[0], &nh[0, 0], hw,
                                           P1, hs, nth)
            else:
              with nogil:
                res = self._merge_pairs(&opi[0], &opj[0], &okey[0], &oh[0, 0], oh.shape[1], P0,
                                        operm, &npi[0], &npj[0], &nk[0], &nh[0, 0], hw, P1, hs)
            if res != 0:
                hist = self._carry_history(np.asarray(self.pkey), np.asarray(self.phist), pkey)
        self.phist = hist
        self.pi = pi
        self.pj = pj
        self.pimg = pimg
        self.pkey = pkey
        self.npairs = P1
        self.carry_by_key = False
        self.csr_valid = False

    def _carry_history(self, old_keys, old_hist, keys):
        """History rows for `keys` taken from (old_keys, old_hist) where the key matches (the
        first old row of an equal key): a linear merge when both key lists are ascending,
        else a search in the sorted old keys."""
        cdef int hw = max(self.hsize, 1), hs = self.hsize, res = -1
        cdef long long[::1] ok = np.ascontiguousarray(old_keys, np.int64)
        cdef long long[::1] nk = np.ascontiguousarray(keys, np.int64)
        cdef double[:, ::1] oh = np.ascontiguousarray(old_hist, np.float64).reshape(-1, hw) \
            if len(old_keys) else np.zeros((0, hw))
        cdef int P0 = ok.shape[0], P = nk.shape[0]
        hist = np.zeros((P, hw))
        cdef double[:, ::1] nh = hist
        if hs <= 0 or P0 == 0 or P == 0:
            return hist
        if oh.shape[0] != P0:
            raise ValueError("old_hist must have one row per old key")
        with nogil:
            res = self._merge_keys(&ok[0], &oh[0, 0], hw, P0, &nk[0], &nh[0, 0], hw, P, hs)
        if res != 0:
            okn = np.asarray(ok)
            kn = np.asarray(nk)
            srt = np.argsort(okn, kind="stable")
            sk = okn[srt]
            pos = np.searchsorted(sk, kn)
            pos[pos >= len(sk)] = len(sk) - 1
            hit = sk[pos] == kn
            hist[hit] = np.asarray(oh)[srt[pos[hit]]]
        return hist

    def reorder(self, new_index):
        """Particles were permuted (new_index[old] = new): renumber the candidate lists and
        restore their particle order."""
        m = np.ascontiguousarray(new_index, np.int64)
        cdef const long long[::1] vm = m
        cdef int M = vm.shape[0], P = self.npairs, Q = self.nq, k, x, y, bad = 0
        cdef long long u, v
        pi = np.empty(P, np.int32)
        pj = np.empty(P, np.int32)
        cdef int[::1] opi = self.pi, opj = self.pj, npi = pi, npj = pj
        with nogil:
            for k in range(P):
                x = opi[k]
                y = opj[k]
                if x < 0 or x >= M or y < 0 or y >= M:
                    bad = 1
                    break
                u = vm[x]
                v = vm[y]
                if u < 0 or u >= M or v < 0 or v >= M:
                    bad = 1
                    break
                npi[k] = <int> u
                npj[k] = <int> v
        if bad:
            raise IndexError(f"new_index must map particles to 0..{M - 1}")
        cnt = np.empty(M + 1, np.int32)
        tmp = np.empty(max(P, 1), np.int32)
        order = np.empty(max(P, 1), np.int32)
        cdef int[::1] vcnt = cnt, vtmp = tmp, vord = order
        if P > 0:
            with nogil:
                self._pair_order(&npi[0], &npj[0], P, M, &vcnt[0], &vtmp[0], &vord[0])
        order = order[:P]
        self.pi = pi[order]
        self.pj = pj[order]
        self.pimg = np.ascontiguousarray(np.asarray(self.pimg)[order])
        self.pkey = np.ascontiguousarray(np.asarray(self.pkey)[order])
        self.phist = np.ascontiguousarray(np.asarray(self.phist)[order])
        self.qp = np.ascontiguousarray(m[np.asarray(self.qp)], np.int32)
        self.detector_built = False
        self.csr_valid = False
        self._idperm = None

    def _id_order(self):
        """Indices 0..nlocal-1 sorted by particle id (cached; checked on every use)."""
        cdef int nloc = self.nlocal, t, p, ok = 1
        cdef int[::1] vp
        cdef const long long* pid = &self.pid[0] if self.n else NULL
        perm = self._idperm
        if perm is None or len(perm) != nloc:
            ok = 0
        else:
            vp = perm
            with nogil:
                for t in range(nloc):
                    p = vp[t]
                    if p < 0 or p >= nloc or (t > 0 and pid[p] <= pid[vp[t - 1]]):
                        ok = 0
                        break
        if not ok:
            perm = np.ascontiguousarray(
                np.argsort(np.asarray(self.pid)[:nloc], kind="stable"), np.int32)
            self._idperm = perm
        return perm

    cdef int _wall_scan(self, const int* perm, int t0, int nloc, int* bp, int* bw, int* bs,
                        int* c, int cap, int* maxsub) noexcept nogil:
        # Wall candidates of particles perm[t0..nloc) (in id order), walls in order, sub-elements
        # ascending: the list comes out sorted by key (id, wall, sub). Appends at c until the
        # buffers (capacity cap) could overflow; returns the next t to scan (nloc when done).
        cdef int t, p, k, m, a, b, s, nw = self.nw
        cdef int subs[256]
        cdef double xl[3]
        cdef double d[3]
        cdef double reach
        cdef const double* x = &self.x[0, 0]
        cdef const double* rint = &self.rint[0]
        cdef const double* wpos = &self.wpos[0, 0]
        cdef const double* wrot = &self.wrot[0, 0]
        cdef const int* wtype = &self.wtype[0]
        cdef const int* wdo = &self.wdp_off[0]
        cdef const int* wio = &self.wip_off[0]
        cdef const double* wdp = &self.wdp[0]
        cdef const int* wip = &self.wip[0]
        cdef double skin = self.skin
        cdef const double* dpk
        for t in range(t0, nloc):
            if c[0] + 256 * nw > cap:
                return t
            p = perm[t]
            reach = rint[p] + skin
            for k in range(nw):
                for a in range(3):
                    d[a] = x[3 * p + a] - wpos[3 * k + a]
                matTvec3(wrot + 9 * k, d, xl)
                if wtype[k] == WALL_PLANE:
                    # (wall_candidates' plane test, inline: the same expression)
                    dpk = wdp + wdo[k]
                    subs[0] = 0
                    m = (dpk[0] * xl[0] + dpk[1] * xl[1] + dpk[2] * xl[2] - dpk[3]) < reach
                else:
                    m = wall_candidates(wtype[k], wdp + wdo[k], wip + wio[k], xl, reach, subs,
                                        256)
                for a in range(1, m):
                    s = subs[a]
                    b = a - 1
                    while b >= 0 and subs[b] > s:
                        subs[b + 1] = subs[b]
                        b -= 1
                    subs[b + 1] = s
                for a in range(m):
                    bp[c[0]] = p
                    bw[c[0]] = k
                    bs[c[0]] = subs[a]
                    if subs[a] > maxsub[0]:
                        maxsub[0] = subs[a]
                    c[0] += 1
        return nloc

    def _rebuild_walls(self):
        """Wall candidates of the owned particles (p < nlocal): every sub-element of every
        wall within reach, keyed by (id << 32 | wall << 20 | sub), in key order; history moves
        over by key."""
        cdef int nw = self.nw, nloc = self.nlocal, t = 0, c = 0, maxsub = -1, k
        cdef int cap = max(64, 2 * self.nq + 256 * max(nw, 1))
        cdef int[::1] vperm, vqp, vqw, vqs
        if self.threads > 0 and nw > 0 and nloc >= 2 * RB_MIN:
            qp, qw, qs, c, maxsub = self._wall_scan_threaded()
            nw = 0                     # (scanned)
        else:
            qp = np.empty(cap, np.int32)
            qw = np.empty(cap, np.int32)
            qs = np.empty(cap, np.int32)
        if nw > 0 and nloc > 0:
            perm = self._id_order()
            vperm = perm
            while True:
                vqp = qp
                vqw = qw
                vqs = qs
                with nogil:
                    t = self._wall_scan(&vperm[0], t, nloc, &vqp[0], &vqw[0], &vqs[0], &c, cap,
                                        &maxsub)
                if t >= nloc:
                    break
                cap = 2 * cap + 256 * nw
                qp = np.resize(qp, cap)
                qw = np.resize(qw, cap)
                qs = np.resize(qs, cap)
        if self.nw >= 4096 or maxsub >= (1 << 20):
            raise ValueError("at most 4095 walls and 2**20 sub-elements per wall")
        if qp.shape[0] != c:
            qp = qp[:c].copy()
            qw = qw[:c].copy()
            qs = qs[:c].copy()
        keys = np.empty(c, np.int64)
        cdef long long[::1] vk = keys
        cdef const long long* pid = &self.pid[0] if self.n else NULL
        vqp = qp
        vqw = qw
        vqs = qs
        with nogil:
            for k in range(c):
                vk[k] = (pid[vqp[k]] << 32) | (<long long> vqw[k] << 20) | vqs[k]
        hist = self._carry_history(np.asarray(self.qkey), np.asarray(self.qhist), keys)
        self.qp = qp
        self.qw = qw
        self.qs = qs
        self.qkey = keys
        self.qhist = hist
        self.nq = c
        self.csr_valid = False
        np.asarray(self.wposref)[:] = np.asarray(self.wpos)
        np.asarray(self.wrotref)[:] = np.asarray(self.wrot)

    def _wall_scan_threaded(self):
        """_wall_scan in parallel (threaded mode): the owned particles in id order cut into
        runs, each scanned into its own buffer, the buffers concatenated in run order: the
        serial list. Returns (qp, qw, qs, count, largest sub-element)."""
        cdef int nloc = self.nlocal, nth = self.threads, nit, it, k, c = 0, maxsub = -1, err = 0
        cdef WallScanView wv
        perm = self._id_order()
        cdef int[::1] vperm = perm
        nit = min(RB_ITEMS * nth, max(1, nloc // RB_MIN))
        cdef WScan* bufs = <WScan*> calloc_wscan(nit)
        cdef int* offs = <int*> malloc((nit + 1) * sizeof(int))
        if bufs == NULL or offs == NULL:
            free(bufs)
            free(offs)
            raise MemoryError("wall candidates: cannot allocate the scan buffers")
        self._wall_view(&wv)
        try:
            with nogil:
                for it in prange(nit, schedule="dynamic", chunksize=1, num_threads=nth):
                    wall_scan_range(&wv, &vperm[0], (<long long> nloc * it) // nit,
                                    (<long long> nloc * (it + 1)) // nit, &bufs[it],
                                    self.nq // nit + 64)
                for it in range(nit):
                    offs[it] = c
                    c = c + bufs[it].n
                    if bufs[it].err:
                        err = 1
                    if bufs[it].maxsub > maxsub:
                        maxsub = bufs[it].maxsub
                offs[nit] = c
            if err:
                raise MemoryError("wall candidates: cannot grow the scan buffers")
            qp = np.empty(c, np.int32)
            qw = np.empty(c, np.int32)
            qs = np.empty(c, np.int32)
            if c > 0:
                wscan_concat(bufs, offs, nit, qp, qw, qs, nth)
            return qp, qw, qs, c, maxsub
        finally:
            for it in range(nit):
                free(bufs[it].p)
                free(bufs[it].w)
                free(bufs[it].s)
            free(bufs)
            free(offs)

    cdef void _wall_view(self, WallScanView* v):
        v.x = &self.x[0, 0]
        v.rint = &self.rint[0]
        v.wpos = &self.wpos[0, 0]
        v.wrot = &self.wrot[0, 0]
        v.wtype = &self.wtype[0]
        v.wdo = &self.wdp_off[0]
        v.wio = &self.wip_off[0]
        v.wdp = &self.wdp[0]
        v.wip = &self.wip[0]
        v.skin = self.skin
        v.nw = self.nw

    # ---------------------------------------------------------------- state access
    def history(self):
        """Candidate pairs (keys, i, j, image, history) and wall candidates (keys, p, wall, sub,
        history) as arrays (copies) — for restart files and tests."""
        return dict(pair_key=np.array(self.pkey), pair_i=np.array(self.pi),
                    pair_j=np.array(self.pj), pair_image=np.array(self.pimg),
                    pair_history=np.array(self.phist)[:, :self.hsize],
                    wall_key=np.array(self.qkey), wall_particle=np.array(self.qp),
                    wall_index=np.array(self.qw), wall_sub=np.array(self.qs),
                    wall_history=np.array(self.qhist)[:, :self.hsize])

    def set_history(self, h):
        """Restore candidate lists and history written by `history()` (restart)."""
        self.pi = np.ascontiguousarray(h["pair_i"], np.int32)
        self.pj = np.ascontiguousarray(h["pair_j"], np.int32)
        self.pimg = np.ascontiguousarray(h["pair_image"], np.int8).reshape(-1, 3)
        self.pkey = np.ascontiguousarray(h["pair_key"], np.int64)
        self.npairs = len(self.pkey)
        ph = np.zeros((self.npairs, max(self.hsize, 1)))
        ph[:, :self.hsize] = np.asarray(h["pair_history"]).reshape(self.npairs, self.hsize)
        self.phist = ph
        self.qp = np.ascontiguousarray(h["wall_particle"], np.int32)
        self.qw = np.ascontiguousarray(h["wall_index"], np.int32)
        self.qs = np.ascontiguousarray(h["wall_sub"], np.int32)
        self.qkey = np.ascontiguousarray(h["wall_key"], np.int64)
        self.nq = len(self.qkey)
        qh = np.zeros((self.nq, max(self.hsize, 1)))
        qh[:, :self.hsize] = np.asarray(h["wall_history"]).reshape(self.nq, self.hsize)
        self.qhist = qh
        self.needs_rebuild = False
        self.detector_built = False      # the detector's own structure is not in the file
        self.csr_valid = False
        self.forces_valid = True         # forces and torques come back with the particles

    def set_reference(self, xref, wposref, wrotref, double wall_disp):
        np.asarray(self.xref)[:self.n] = xref
        np.asarray(self.wposref)[:] = wposref
        np.asarray(self.wrotref)[:] = wrotref
        self.wall_disp = wall_disp

    def reference(self):
        return (np.array(np.asarray(self.xref)[:self.n]), np.array(self.wposref),
                np.array(self.wrotref), self.wall_disp)

    def contacts(self):
        """Contacts of the last recorded step (active pairs and wall contacts): dict of arrays."""
        if not self.recorded:
            raise RuntimeError("no contacts recorded: run with record=True")
        pact = np.asarray(self.pact)[:self.npairs].astype(bool)
        qact = np.asarray(self.qact)[:self.nq].astype(bool)
        prec = np.asarray(self.prec)[:self.npairs][pact]
        qrec = np.asarray(self.qrec)[:self.nq][qact]
        pgeo = np.asarray(self.pgeo)[:self.npairs][pact]
        qgeo = np.asarray(self.qgeo)[:self.nq][qact]
        i = np.concatenate([np.asarray(self.pi)[:self.npairs][pact],
                            np.asarray(self.qp)[:self.nq][qact]]).astype(np.int64)
        j = np.concatenate([np.asarray(self.pj)[:self.npairs][pact],
                            -np.asarray(self.qw)[:self.nq][qact].astype(np.int64) - 1])
        rec = np.concatenate([prec, qrec])
        geo = np.concatenate([pgeo, qgeo])
        normal = geo[:, 0:3]
        fn = rec[:, R_FN]
        ft = rec[:, 1:4]
        # branch vectors: pairs x_i - x_j + image L (+ the Lees-Edwards shift of an image
        # across the sheared face), as the pair loop forms them; wall contacts x_i - point
        # (minimum image)
        xa = np.asarray(self.x)[:self.n]
        npc = int(pact.sum())
        br = np.empty((len(i), 3))
        L = np.array([self.L[0], self.L[1], self.L[2]])
        if npc:
            img = np.asarray(self.pimg)[:self.npairs][pact].astype(np.float64)
            d = xa[i[:npc]] - xa[j[:npc]]
            d += img * L
            if self.le_on:
                d[:, self.le_f] += img[:, self.le_g] * self.le_offset
            br[:npc] = d
        if len(i) > npc:
            d = xa[i[npc:]] - geo[npc:, 3:6]
            for a in range(3):
                if self.per[a]:
                    d[:, a] -= L[a] * np.round(d[:, a] / L[a])
            br[npc:] = d
        return dict(i=i, j=j, point=np.ascontiguousarray(geo[:, 3:6]), branch=br,
                    overlap=np.ascontiguousarray(geo[:, 6]),
                    normal=np.ascontiguousarray(normal),
                    normal_force=np.ascontiguousarray(fn),
                    tangential_force=np.ascontiguousarray(ft),
                    force=np.ascontiguousarray(fn[:, None] * normal + ft),
                    tangential_overlap=np.ascontiguousarray(rec[:, 4]),
                    elastic_energy=np.ascontiguousarray(rec[:, R_EEL]),
                    sub=np.concatenate([np.full(int(pact.sum()), -1, np.int64),
                                        np.asarray(self.qs)[:self.nq][qact].astype(np.int64)]))

    # ---------------------------------------------------------------- the loop
    def run(self, long long nsteps, bint record=False):
        """Run nsteps steps (see the module docstring for the order). Returns the number of
        steps done (fewer only if an error stopped the run; see `error`)."""
        cdef long long done = 0, k
        self.recorded = False
        if self.error:
            return 0
        if self.needs_rebuild:
            self.rebuild()
            if self.error:
                return 0
        if record:
            self._alloc_records()
        if self.nhook:
            self._alloc_light()
        self._ensure_threads()
        if not self.forces_valid:
            with nogil:
                self._forces(0, 0.0, 0)
            self.forces_valid = True
            if self.error:
                return 0
        while done < nsteps:
            with nogil:
                k = self._steps(nsteps - done, record)
            done += k
            if self.error:
                break
            if self.mid_step:
                self.rebuild()
                if self.error:
                    break
                if record:
                    self._alloc_records()
                if self.nhook:
                    self._alloc_light()
                self._ensure_threads()
        if record and not self.error:
            self.recorded = True
        return done

    def compute_forces(self, bint record=True):
        """Evaluate forces at the current state without advancing history (for output at
        t = 0 or after the state was edited)."""
        if self.needs_rebuild:
            self.rebuild()
        if record:
            self._alloc_records()
        self._ensure_threads()
        with nogil:
            self._forces(1 if record else 0, 0.0, 0)
        self.forces_valid = True
        self.recorded = record and not self.error

    # ---------------------------------------------------------------- stepping by halves (MPI)
    def half_step(self, bint fuse=False):
        """Steps 1-3 of one time step (kick, drift, walls move) for every particle, ghosts
        included (their state is overwritten by their owners afterwards). Returns True if some
        particle or wall moved far enough that the candidate lists must be rebuilt. The
        caller then rebuilds (or refreshes ghosts) and calls `finish_step`. A closing kick
        that `finish_step(defer_kick=True)` left pending is applied first, in the same pass.
        fuse: that pass also leaves F = m g, T = 0 for the next force pass (as `run`'s fused
        step loop does; a rebuild in between drops it and the force pass sets them itself)."""
        if not self.forces_valid:
            raise RuntimeError("half_step: forces are not valid (call compute_forces first)")
        with nogil:
            self._kick_drift(fuse)
        return bool(self._moved_too_far())

    def finish_step(self, bint record=False, bint defer_kick=False):
        """Steps 5-6 of the time step begun by `half_step`: forces (history advanced by dt),
        last half kick, step count. defer_kick: leave the last half kick pending for the next
        `half_step`, which applies it in its own pass over the particles (the same numbers;
        nothing may read v or w in between: `flush_kick` applies it). Not deferred when the
        step records contacts or ends in an error."""
        self.recorded = False
        if self.needs_rebuild:
            self.rebuild()
            if self.error:
                return
        if record:
            self._alloc_records()
        self._ensure_threads()
        with nogil:
            self._forces(1 if record else 0, self.dt, 1 if self.predict else 0)
            if defer_kick and not record and not self.error:
                self.kick_pending = True
            else:
                self._kick()
        self.step += 1
        self.forces_valid = True
        self.recorded = record and not self.error

    def flush_kick(self):
        """Apply the closing half kick that `finish_step(defer_kick=True)` left pending (if
        any): v and w are then those at the end of the step."""
        if self.kick_pending:
            with nogil:
                self._kick()
            self.kick_pending = False

    @property
    def kick_is_pending(self):
        """True between `finish_step(defer_kick=True)` and the next `half_step` or
        `flush_kick`: v and w still lack the step's closing half kick."""
        return bool(self.kick_pending)

    def predicted_velocities(self):
        """The dashpots' estimates of v and w at the end of the step (views of the whole
        buffers, one row per particle buffer row)."""
        return np.asarray(self.vd), np.asarray(self.wd)

    def list_views(self):
        """The candidate lists as views (no copies), for the MPI exchange: pair i, j, key,
        history (P, max(hsize, 1)); wall particle, key, history; the cached id order."""
        return (np.asarray(self.pi)[:self.npairs], np.asarray(self.pj)[:self.npairs],
                np.asarray(self.pkey)[:self.npairs], np.asarray(self.phist)[:self.npairs],
                np.asarray(self.qp)[:self.nq], np.asarray(self.qkey)[:self.nq],
                np.asarray(self.qhist)[:self.nq], self._idperm)

    def seed_history(self, pair_key, pair_hist, wall_key, wall_hist, pair_i=None, pair_j=None,
                     id_perm=None):
        """Replace the contact lists by bare (key, history) rows and ask for a rebuild: the
        rebuild carries history to the new lists by key. Used when particles were moved
        between processes (the lists' indices are stale then, the keys are not). A key may
        repeat (with equal rows): the carry takes the first. With pair_i/pair_j (current
        indices, lower id first) the rebuild carries pair history by a merge on the indices
        instead; wall keys must then be ascending. id_perm: the owned rows in id order (the
        rebuild checks it)."""
        if pair_i is not None:
            self._seed_indexed(pair_i, pair_j, pair_key, pair_hist, wall_key, wall_hist,
                               id_perm)
            return
        pk = np.ascontiguousarray(pair_key, np.int64)
        wk = np.ascontiguousarray(wall_key, np.int64)
        hs = max(self.hsize, 1)
        ph = np.zeros((len(pk), hs))
        qh = np.zeros((len(wk), hs))
        if self.hsize and len(pk):
            ph[:, :self.hsize] = np.asarray(pair_hist).reshape(len(pk), -1)[:, :self.hsize]
        if self.hsize and len(wk):
            qh[:, :self.hsize] = np.asarray(wall_hist).reshape(len(wk), -1)[:, :self.hsize]
        self.pkey = pk
        self.phist = ph
        self.carry_by_key = True
        self.pi = np.zeros(len(pk), np.int32)
        self.pj = np.zeros(len(pk), np.int32)
        self.pimg = np.zeros((len(pk), 3), np.int8)
        self.npairs = len(pk)
        self.qkey = wk
        self.qhist = qh
        self.qp = np.zeros(len(wk), np.int32)
        self.qw = np.zeros(len(wk), np.int32)
        self.qs = np.zeros(len(wk), np.int32)
        self.nq = len(wk)
        self.needs_rebuild = True
        self.detector_built = False
        self.csr_valid = False
        self.forces_valid = False
        self.recorded = False

    def _seed_indexed(self, pair_i, pair_j, pair_key, pair_hist, wall_key, wall_hist,
                      id_perm):
        cdef int hw = max(self.hsize, 1)
        pk = np.ascontiguousarray(pair_key, np.int64)
        wk = np.ascontiguousarray(wall_key, np.int64)
        self.pi = np.ascontiguousarray(pair_i, np.int32)
        self.pj = np.ascontiguousarray(pair_j, np.int32)
        self.pkey = pk
        self.phist = np.ascontiguousarray(pair_hist, np.float64).reshape(len(pk), hw)
        self.pimg = np.zeros((len(pk), 3), np.int8)
        self.npairs = len(pk)
        self.carry_by_key = False
        self.qkey = wk
        self.qhist = np.ascontiguousarray(wall_hist, np.float64).reshape(len(wk), hw)
        self.qp = np.zeros(len(wk), np.int32)
        self.qw = np.zeros(len(wk), np.int32)
        self.qs = np.zeros(len(wk), np.int32)
        self.nq = len(wk)
        self._idperm = None if id_perm is None else np.ascontiguousarray(id_perm, np.int32)
        self.needs_rebuild = True
        self.detector_built = False
        self.csr_valid = False
        self.forces_valid = False
        self.recorded = False

    def set_threads(self, int threads):
        """0: serial (contacts scattered in pair order); k >= 1: OpenMP with k threads, per-
        contact rows gathered per particle in a fixed order (identical for every k)."""
        if threads < 0:
            raise ValueError("threads must be >= 0")
        self.threads = threads
        self.csr_valid = False

    def _ensure_threads(self):
        """Threaded mode, once per rebuild: the particles each chunk of the fast path's pair
        list touches (O(n + P)); the chunk force buffers (all zero between force passes:
        the gather zeroes what a chunk wrote). The per-particle contact lists of the generic
        threaded path are built when that path first runs after a rebuild (_build_csr)."""
        if self.threads <= 0 or self.csr_valid:
            return
        cdef Py_ssize_t n = self.n, P = self.npairs, k, i, ch, k0, k1, nt = 0
        cdef unsigned char bit
        cdef bint phased = True
        if self.touch_mask.shape[0] < n or self.touch_list.shape[0] < n:
            self.touch_mask = np.zeros(max(n + n // 4, 1), np.uint8)
            self.touch_list = np.zeros(max(n + n // 4, 1), np.int32)
        cdef unsigned char[::1] tm = self.touch_mask
        cdef int[::1] tl = self.touch_list
        cdef const int* pi = &self.pi[0] if P else NULL
        cdef const int* pj = &self.pj[0] if P else NULL
        cdef int nth = self.threads, split2 = 0
        cdef unsigned char* ptm = &tm[0]
        if n >= 2 * RB_MIN:
            # in parallel: the chunks' bits by atomic OR, then the phase test per particle;
            # the touch list (only used when not phased) in order, serially
            with nogil:
                for i in prange(n, schedule="static", num_threads=nth):
                    ptm[i] = 0
                for ch in prange(FAST_CHUNKS, schedule="dynamic", chunksize=1,
                                 num_threads=nth):
                    touch_chunk(pi, pj, (P * ch) // FAST_CHUNKS, (P * (ch + 1)) // FAST_CHUNKS,
                                <unsigned char>(1 << ch), ptm)
                for i in prange(n, schedule="static", num_threads=nth):
                    split2 += two_in_phase(ptm[i])
                if split2:
                    phased = False
                    for i in range(n):
                        if tm[i] & 0xFE:
                            tl[nt] = <int>i
                            nt += 1
        else:
          with nogil:
            for i in range(n):
                tm[i] = 0
            for ch in range(FAST_CHUNKS):
                k0 = (P * ch) // FAST_CHUNKS
                k1 = (P * (ch + 1)) // FAST_CHUNKS
                bit = <unsigned char>(1 << ch)
                for k in range(k0, k1):
                    tm[pi[k]] |= bit
                    tm[pj[k]] |= bit
            for i in range(n):
                if tm[i] & 0xFE:
                    tl[nt] = <int>i
                    nt += 1
                if two_in_phase(tm[i]):
                    phased = False
        self.ntouch = <int>nt
        # phased: the runs touch disjoint particles, and so do the separators (the pair list
        # runs along the particle order, chunks overlap their neighbours only): the runs
        # then scatter straight into f and t in parallel, then the separators
        self.phased = phased
        if phased:
            self.ntouch = 0                     # nothing to gather
        # wall chunks: cut at Q ch / WCHUNKS, moved forward to the next change of particle
        # (the list is in key order, so each particle's wall contacts are contiguous)
        cdef Py_ssize_t Q = self.nq, b
        cdef const int* qp = &self.qp[0] if Q else NULL
        with nogil:
            self.wcut[0] = 0
            for ch in range(1, WCHUNKS):
                b = max((Q * ch) // WCHUNKS, self.wcut[ch - 1])
                while 0 < b < Q and qp[b] == qp[b - 1]:
                    b += 1
                self.wcut[ch] = <int>b
            self.wcut[WCHUNKS] = <int>Q
        # check that no particle has wall contacts in two chunks (then two threads would add
        # into its force): else the walls run serially (wcut[WCHUNKS] = -1)
        last = np.full(max(n, 1), -1, np.int32)
        cdef int[::1] vl = last
        cdef bint split = False
        with nogil:
            for ch in range(WCHUNKS):
                for k in range(self.wcut[ch], self.wcut[ch + 1]):
                    i = qp[k]
                    if vl[i] >= 0 and vl[i] != ch:
                        split = True
                    vl[i] = <int>ch
            if split:
                self.wcut[WCHUNKS] = -1
        if self.wfbuf.shape[0] < 6 * WCHUNKS * max(self.nw, 1):
            self.wfbuf = np.zeros(6 * WCHUNKS * max(self.nw, 1))
        if not phased and self.fbuf.shape[0] < 3 * n * (FAST_CHUNKS - 1):
            # zero: the gather keeps them zero (it zeroes what a chunk scattered)
            self.fbuf = np.zeros(3 * (n + n // 4) * (FAST_CHUNKS - 1))
            self.tbuf = np.zeros(3 * (n + n // 4) * (FAST_CHUNKS - 1))
        self.csr_built = False
        self.csr_valid = True

    def thread_layout(self):
        """Threaded mode, after the first force pass of the current lists (diagnostics,
        tests): {"phased": the fast path's run/separator phases apply (else chunk buffers
        and a gather), "gathered": particles the gather visits, "wall_cuts": the wall
        chunks' bounds}."""
        return {"phased": bool(self.phased), "gathered": int(self.ntouch),
                "wall_cuts": [int(self.wcut[k]) for k in range(WCHUNKS + 1)]}

    def _build_csr(self):
        """Per-particle lists of its contacts in a fixed order (generic threaded path): for
        each particle, its pairs in list order (k as i, or -k-1 as j), then its wall contacts
        in list order; a counting sort, O(n + P + Q)."""
        cdef int n = self.n, P = self.npairs, Q = self.nq, k, i, q
        cs = np.zeros(n + 1, np.int32)
        ws = np.zeros(n + 1, np.int32)
        ck = np.zeros(max(2 * P, 1), np.int32)
        wq = np.zeros(max(Q, 1), np.int32)
        fill = np.zeros(n + 1, np.int32)
        cdef int[::1] vcs = cs, vws = ws, vck = ck, vwq = wq, vf = fill
        cdef const int* pi = &self.pi[0] if P else NULL
        cdef const int* pj = &self.pj[0] if P else NULL
        cdef const int* qp = &self.qp[0] if Q else NULL
        with nogil:
            for k in range(P):
                vcs[pi[k] + 1] += 1
                vcs[pj[k] + 1] += 1
            for i in range(n):
                vcs[i + 1] += vcs[i]
                vf[i] = vcs[i]
            for k in range(P):
                vck[vf[pi[k]]] = k
                vf[pi[k]] += 1
                vck[vf[pj[k]]] = -k - 1
                vf[pj[k]] += 1
            for q in range(Q):
                vws[qp[q] + 1] += 1
            for i in range(n):
                vws[i + 1] += vws[i]
                vf[i] = vws[i]
            for q in range(Q):
                vwq[vf[qp[q]]] = q
                vf[qp[q]] += 1
        self.csr_start = cs
        self.csr_k = ck
        self.wcsr_start = ws
        self.wcsr_q = wq
        # per-contact rows: every row is written before it is read; keep the allocation
        if self.pf.shape[0] < max(P, 1):
            self.pf = np.empty((max(P, 1) + P // 4, 9))
        if self.qf.shape[0] < max(Q, 1):
            self.qf = np.empty((max(Q, 1) + Q // 4, 9))
        self.csr_built = True

    def _alloc_records(self):
        if self.prec.shape[0] < max(self.npairs, 1):
            cap = max(self.npairs, 1)
            self.prec = np.zeros((cap, NREC))
            self.pgeo = np.zeros((cap, 7))
            self.pact = np.zeros(cap, np.uint8)
        if self.qrec.shape[0] < max(self.nq, 1):
            cap = max(self.nq, 1)
            self.qrec = np.zeros((cap, NREC))
            self.qgeo = np.zeros((cap, 7))
            self.qact = np.zeros(cap, np.uint8)

    cdef long long _steps(self, long long nmax, bint record) noexcept nogil:
        cdef long long s
        cdef int rec_last
        for s in range(nmax):
            if not self.mid_step:
                # fused: the last step's closing kick, this step's kick and drift, the force
                # reset, the rebuild test: one pass over the particles (the same numbers)
                self._kick_drift(True)
                if self._moved_too_far():
                    self.mid_step = True
                    return s
            self.mid_step = False
            rec_last = CG_REC_FULL if (record and s == nmax - 1) else 0
            if self.nhook:
                rec_last |= self._hooks_record(self.step + 1)
            self._forces(rec_last, self.dt, 1 if self.predict else 0)
            if s < nmax - 1 and not self.error:
                # the closing kick goes into the next step's first pass: nothing reads v
                # or w in between but a hook due after this step, which reads the
                # velocities with the kick (vkick: v + h F/m, the kick's own numbers; a pass
                # of half the kick's traffic: no w, T, 1/I)
                if kick_view_on and self.nhook and self._hooks_due(self.step + 1) and \
                        self.vkick.shape[0] >= self.n:
                    self._kick_view()
                    self.v_view = True
                    self.kick_pending = True
                elif not (self.nhook and self._hooks_due(self.step + 1)):
                    self.kick_pending = True
                else:
                    self._kick()
            else:
                self._kick()
            self.step += 1
            if self.error:
                return s + 1
            if self.nhook:
                self._call_hooks(-1)
                self.v_view = False
        return nmax

    # ---- compiled CG hooks (see cg_hook.pxd)
    cdef bint _in_window(self, int h) noexcept nogil:
        # hook h's time window holds the time after this step (self.time, advanced by the
        # step's first pass): the hook's own test (pydpm._ext.cg accumulate_body)
        return self.hook_tmin[h] <= self.time <= self.hook_tmax[h]

    cdef bint _hooks_due(self, long long st) noexcept nogil:
        """Some hook that reads the state is called after step `st` (_call_hooks' rule, in
        its time window: outside it a hook only notes the time, so the closing kick may stay
        fused into the next step's pass)."""
        cdef int h
        for h in range(self.nhook):
            if st % self.hook_every[h] == 0 and st != self.hook_last[h] and self._in_window(h):
                return True
        return False

    cdef int _hooks_record(self, long long step) noexcept nogil:
        """The record flags the hooks due after step `step` need: CG_REC_PSUM for those that
        read pair sums, CG_REC_LIGHT for the others that need contacts."""
        cdef int h, rec = 0
        for h in range(self.nhook):
            if self.hook_contacts[h] and step % self.hook_every[h] == 0 and \
                    step != self.hook_last[h] and self._in_window(h):
                rec |= CG_REC_PSUM if self.hook_sums[h] else CG_REC_LIGHT
        return rec

    cdef void _call_hooks(self, int only) noexcept nogil:
        """Call the hooks due at the current step (or hook `only` if >= 0, due or not)."""
        cdef int h
        cdef CGView vw
        cdef long long st = self.step
        for h in range(self.nhook):
            if only >= 0:
                if h != only:
                    continue
            elif st % self.hook_every[h] != 0 or st == self.hook_last[h]:
                continue
            self.hook_last[h] = st
            vw.n = self.n
            vw.x = &self.x[0, 0] if self.n else NULL
            vw.v = (&self.vkick[0, 0] if self.v_view else &self.v[0, 0]) if self.n else NULL
            vw.r = &self.r[0] if self.n else NULL
            vw.P = 0
            vw.Q = 0
            vw.pi = NULL
            vw.pj = NULL
            vw.pact = NULL
            vw.pforce = NULL
            vw.qp = NULL
            vw.qact = NULL
            vw.qforce = NULL
            vw.psum = NULL
            vw.pw = 0
            vw.nd = 0
            vw.pdir = NULL
            if self.hook_contacts[h]:
                vw.Q = self.nq
                if self.hook_sums[h] and self.psum_ok:
                    vw.psum = &self.psum[0, 0]
                    vw.nd = self.psum_nd
                    vw.pdir = &self.pdir[0, 0]
                    vw.pw = self.psum_w
                    self.psum_dirty = 0         # the hook clears the rows
                elif self.npairs:
                    vw.P = self.npairs
                    vw.pi = &self.pi[0]
                    vw.pj = &self.pj[0]
                    vw.pact = &self.pact[0]
                    vw.pforce = &self.pfl[0, 0]
                if self.nq:
                    vw.qp = &self.qp[0]
                    vw.qact = &self.qact[0]
                    vw.qforce = &self.qfl[0, 0]
            vw.time = self.time
            vw.step = st
            vw.threads = self.threads
            vw.le_f = self.le_f if self.le_on else -1
            vw.le_g = self.le_g
            vw.le_s = self.le_offset
            self.hook_fn[h](self.hook_state[h], &vw)

    def set_cg_hooks(self, hooks):
        """Install compiled coarse-graining hooks (a sequence of objects with
        ``hook_address() -> (function address, state address)``, ``every`` (steps, >= 1),
        ``last_step`` (the step of their last evaluation, not repeated) and ``needs_contacts``);
        the engine keeps a reference to each while installed. ``set_cg_hooks([])`` removes
        them. Serial step loop only (`run`); `half_step`/`finish_step` do not call hooks."""
        hooks = list(hooks)
        if len(hooks) > CG_MAX_HOOKS:
            raise ValueError(f"at most {CG_MAX_HOOKS} compiled CG hooks, got {len(hooks)}")
        cdef int h
        cdef size_t fa, sa
        psum = None
        for h, ob in enumerate(hooks):
            # per-particle pair sums for the first hook that asks (``pair_sums`` = (axis,
            # tolerance[, fabric])): it reads and clears them; every other hook that needs
            # contacts gets light records
            ps = getattr(ob, "pair_sums", None) if ob.needs_contacts else None
            self.hook_sums[h] = 0
            if ps is not None:
                ps = (int(ps[0]), float(ps[1]), bool(ps[2]) if len(ps) > 2 else False)
                if not 0 <= ps[0] <= 2 or not ps[1] >= 0.0:
                    raise ValueError(f"pair_sums must be (axis 0..2, tolerance >= 0[, fabric]), "
                                     f"got {ps}")
                if psum is None:
                    psum = ps
                    self.hook_sums[h] = 1
        if psum is not None:
            self.psum_dz, self.psum_tol = psum[0], psum[1]
            w = 18 if psum[2] else 10
            if w != self.psum_w:
                self.psum_w = w
                self.psum = np.zeros((0, w))
        self.psum_ok = 0
        for h, ob in enumerate(hooks):
            fa, sa = ob.hook_address()
            if ob.every < 1:
                raise ValueError("hook every must be >= 1")
            self.hook_fn[h] = <cg_hook_fn>fa
            self.hook_state[h] = <void*>sa
            self.hook_every[h] = ob.every
            self.hook_last[h] = ob.last_step
            self.hook_contacts[h] = 1 if ob.needs_contacts else 0
            self.hook_tmin[h], self.hook_tmax[h] = getattr(ob, "t_window", (-INFINITY,
                                                                             INFINITY))
        self.nhook = len(hooks)
        self.hook_owners = hooks

    def hook_last_steps(self):
        """The step of the last call of each installed hook."""
        return [self.hook_last[h] for h in range(self.nhook)]

    def call_cg_hook(self, int h):
        """Evaluate installed hook `h` on the current state now: forces and light records are
        recomputed without advancing history (the dashpots with the current velocities), then
        the forces and torques of the last step and the contact history are put back (a
        non-stepping pass still rotates the friction springs into the tangent plane and caps
        them at the Coulomb limit), so the trajectory is unchanged (e.g. the evaluation at the
        start of a run). If the forces were not valid, this pass stands for the one the next
        run would make, and its forces and history are kept."""
        if not 0 <= h < self.nhook:
            raise IndexError("no such hook")
        if self.needs_rebuild:
            self.rebuild()
        self._alloc_light()
        self._ensure_threads()
        keep = self.forces_valid and self.n > 0
        if keep:
            f0 = np.array(np.asarray(self.f)[:self.n])
            t0 = np.array(np.asarray(self.t)[:self.n])
            w0 = np.array(np.asarray(self.wforce))
            m0 = np.array(np.asarray(self.wtorque))
            h0 = np.array(np.asarray(self.phist)[:self.npairs])
            q0 = np.array(np.asarray(self.qhist)[:self.nq])
        with nogil:
            self._forces(0 if not self.hook_contacts[h] else
                         (CG_REC_PSUM if self.hook_sums[h] else CG_REC_LIGHT), 0.0, 0)
        if not self.error:
            with nogil:
                self._call_hooks(h)
        if keep:
            np.asarray(self.f)[:self.n] = f0
            np.asarray(self.t)[:self.n] = t0
            np.asarray(self.wforce)[...] = w0
            np.asarray(self.wtorque)[...] = m0
            np.asarray(self.phist)[:self.npairs] = h0
            np.asarray(self.qhist)[:self.nq] = q0
        self.forces_valid = True

    def _alloc_light(self):
        if self.vkick.shape[0] < self.n:
            self.vkick = np.zeros((self.n + self.n // 4, 3))
        if self.pfl.shape[0] < max(self.npairs, 1):
            self.pfl = np.zeros((max(self.npairs, 1) + self.npairs // 4, 3))
        if self.pcrbuf.shape[0] < 8 * (self.pfl.shape[0] + 1):
            self.pcrbuf = np.zeros(8 * (self.pfl.shape[0] + 1))
        if self.qfl.shape[0] < max(self.nq, 1):
            self.qfl = np.zeros((max(self.nq, 1) + self.nq // 4, 6))
        if self.pact.shape[0] < max(self.npairs, 1) or self.qact.shape[0] < max(self.nq, 1):
            self._alloc_records()
        cdef int h
        for h in range(self.nhook):
            if self.hook_sums[h]:
                if self.psum.shape[0] < self.n + 2:
                    # rows n and n + 1: the corrections of the pairs across a periodic axis'
                    # period (pairsum.h; one per half of the threaded pass)
                    self.psum = np.zeros((self.n + 2 + self.n // 4, self.psum_w))
                    self.psum_dirty = 0
                if self.threads >= 1 and (self.psum2.shape[0] < self.psum.shape[0] or
                                          self.psum2.shape[1] != self.psum_w):
                    # zero between passes (_psum_pass_split clears the rows it merges)
                    self.psum2 = np.zeros((self.psum.shape[0], self.psum_w))
                if self.threads >= 1 and self.pmark.shape[0] < self.psum.shape[0]:
                    self.pmark = np.zeros(self.psum.shape[0], np.uint8)
                    self.plist = np.zeros(2 * self.psum.shape[0], np.intc)
                if self.pdir.shape[0] < max(self.npairs, 1):
                    # rows are written only for the few pairs nearly perpendicular to the axis
                    self.pdir = np.empty((max(self.npairs, 1) + self.npairs // 4, 11))
                if self.alist.shape[0] < max(self.npairs, 1):
                    self.alist = np.empty(max(self.npairs, 1) + self.npairs // 4, np.intc)
                break

    cdef void _kick_drift(self, bint fuse=False) noexcept nogil:
        """Kick (half a step), predictor, drift; the walls move. Counts in the same pass the
        particles beyond the rebuild limit (_moved_too_far takes the count). fuse (_steps
        only): apply the closing kick the last step left pending (kick_pending), and leave
        F = m g, T = 0 for the force pass that follows (f_ready)."""
        cdef int i, n = self.n, nth = self.threads
        cdef double h = 0.5 * self.dt, dt = self.dt
        cdef double* x = &self.x[0, 0] if n else NULL
        cdef double* v = &self.v[0, 0] if n else NULL
        cdef double* w = &self.w[0, 0] if n else NULL
        cdef double* f = &self.f[0, 0] if n else NULL
        cdef double* t = &self.t[0, 0] if n else NULL
        cdef double* vd = &self.vd[0, 0] if n else NULL
        cdef double* wd = &self.wd[0, 0] if n else NULL
        cdef const double* im = &self.im[0] if n else NULL
        cdef const double* ii = &self.ii[0] if n else NULL
        cdef const unsigned char* fx = &self.fixed[0] if n else NULL
        cdef int pred = self.predict
        cdef const double* xr = &self.xref[0, 0] if n else NULL
        cdef double le, half, lim, dx, dy, dz
        cdef double gx = self.g[0], gy = self.g[1], gz = self.g[2]
        # a pending closing kick is applied whether or not the pass fuses the force reset
        cdef bint pend = self.kick_pending
        cdef bint finit = fuse
        cdef int far = 0
        self.kick_pending = False
        # the limit _moved_too_far will use (with the offset after this step's advance)
        le = fabs(self.le_offset + self.le_U * dt - self.le_offset_ref) if self.le_on \
            else 0.0
        half = 0.5 * (self.skin - le)
        lim = half * half
        if nth <= 0:
            for i in range(n):
                kick_drift_one(i, h, dt, pred, fx, im, ii, x, v, w, f, t, vd, wd, pend,
                               finit, gx, gy, gz)
                dx = x[3 * i] - xr[3 * i]
                dy = x[3 * i + 1] - xr[3 * i + 1]
                dz = x[3 * i + 2] - xr[3 * i + 2]
                far += (dx * dx + dy * dy + dz * dz) > lim
        else:
            for i in prange(n, nogil=True, schedule="dynamic",
                    chunksize=PCHUNK, num_threads=nth):
                kick_drift_one(i, h, dt, pred, fx, im, ii, x, v, w, f, t, vd, wd, pend,
                               finit, gx, gy, gz)
                dx = x[3 * i] - xr[3 * i]
                dy = x[3 * i + 1] - xr[3 * i + 1]
                dz = x[3 * i + 2] - xr[3 * i + 2]
                far += (dx * dx + dy * dy + dz * dz) > lim
        self.far_pre = far
        self.far_pre_lim = lim
        self.far_pre_valid = True
        self.f_ready = finit
        self.time += dt
        if self.le_on:
            self.le_offset += self.le_U * dt
        self._move_walls()

    cdef void _kick_view(self) noexcept nogil:
        # vkick = the velocities after the pending closing kick (kick_one's v, for the hooks)
        cdef int i, n = self.n, nth = self.threads
        cdef double h = 0.5 * self.dt
        cdef const double* v = &self.v[0, 0] if n else NULL
        cdef double* vk = &self.vkick[0, 0] if n else NULL
        cdef const double* f = &self.f[0, 0] if n else NULL
        cdef const double* im = &self.im[0] if n else NULL
        cdef const unsigned char* fx = &self.fixed[0] if n else NULL
        if nth <= 0:
            for i in range(n):
                kick_view_one(i, h, fx, im, v, f, vk)
        else:
            for i in prange(n, nogil=True, schedule="dynamic",
                    chunksize=PCHUNK, num_threads=nth):
                kick_view_one(i, h, fx, im, v, f, vk)

    cdef void _kick(self) noexcept nogil:
        cdef int i, n = self.n, nth = self.threads
        cdef double h = 0.5 * self.dt
        cdef double* v = &self.v[0, 0] if n else NULL
        cdef double* w = &self.w[0, 0] if n else NULL
        cdef const double* f = &self.f[0, 0] if n else NULL
        cdef const double* t = &self.t[0, 0] if n else NULL
        cdef const double* im = &self.im[0] if n else NULL
        cdef const double* ii = &self.ii[0] if n else NULL
        cdef const unsigned char* fx = &self.fixed[0] if n else NULL
        if nth <= 0:
            for i in range(n):
                kick_one(i, h, fx, im, ii, v, w, f, t)
        else:
            for i in prange(n, nogil=True, schedule="dynamic",
                    chunksize=PCHUNK, num_threads=nth):
                kick_one(i, h, fx, im, ii, v, w, f, t)

    cdef void _move_walls(self) noexcept nogil:
        # Rigid motion of each wall about its pivot c = p + R b (b: body-frame offset, motion
        # row slots 5..7): the pivot translates (constant velocity, or x0 + a sin(2 pi f t +
        # phase)), the orientation turns by R_inc = exp([w] dt), and the origin follows as
        # p = c + R_inc (p - c) = c - R_new b. The origin velocity for the contact kernel is
        # v_c + w x (p - c). Then the contact-history hand-over between sub-elements (meshes,
        # unions) at the new positions, before the force pass.
        cdef int k, a, kind
        cdef double s, c, om, disp, d2
        cdef double rb[3]
        cdef double cpv[3]
        cdef double tmp[3]
        cdef Ctx ctx
        for k in range(self.nw):
            kind = self.wmot[k]
            if kind == MOTION_NONE:
                continue
            matvec3(&self.wrot[k, 0], &self.wmpar[k, 5], rb)
            if kind == MOTION_OSCILLATE:
                om = 2.0 * M_PI * self.wmpar[k, 3]
                s = sin(om * self.time + self.wmpar[k, 4])
                c = cos(om * self.time + self.wmpar[k, 4])
                for a in range(3):
                    cpv[a] = self.wpos0[k, a] + self.wmpar[k, a] * s
                    self.wvc[k, a] = self.wmpar[k, a] * om * c
            else:
                for a in range(3):
                    cpv[a] = self.wpos[k, a] + rb[a] + self.dt * self.wvc[k, a]
            rotation_increment(&self.wang[k, 0], self.dt, &self.wrot[k, 0])
            matvec3(&self.wrot[k, 0], &self.wmpar[k, 5], rb)
            cross3(&self.wang[k, 0], rb, tmp)
            for a in range(3):
                self.wpos[k, a] = cpv[a] - rb[a]
                self.wvel[k, a] = self.wvc[k, a] - tmp[a]
            # displacement bound since the last rebuild: translation of the origin + rotation
            # x bound (valid for any pivot: a body point y = p + R y_b moves by
            # (p - p_ref) + (R - R_ref) y_b, |y_b| <= bound)
            d2 = 0.0
            for a in range(3):
                d2 += (self.wpos[k, a] - self.wposref[k, a]) ** 2
            disp = sqrt(d2)
            d2 = 0.0
            for a in range(9):
                d2 += (self.wrot[k, a] - self.wrotref[k, a]) ** 2
            # ||R - Rref||_F bounds the displacement of any point at distance b: |dR b| <= ||dR|| b
            disp += sqrt(d2) * self.wbound[k]
            if disp > self.wall_disp:
                self.wall_disp = disp
        if self.whand and self.wall_handover and self.nq > 0 and self.hsize > 0:
            self._fill_ctx(&ctx, 0, 0.0, 0)
            wall_handover(&ctx, self.nq)

    cdef bint _moved_too_far(self) noexcept nogil:
        """Some particle moved more than the rebuild limit since the last rebuild (or a wall
        did). Called right after _kick_drift, which counted the particles beyond the limit;
        the loop here is the fallback where that count does not apply (a limit that differs)."""
        cdef int i, n = self.n
        cdef double le = fabs(self.le_offset - self.le_offset_ref) if self.le_on else 0.0
        cdef double half = 0.5 * (self.skin - le)
        cdef double lim = half * half, d2, dx, dy, dz
        if half <= 0.0:
            return True
        cdef double* x = &self.x[0, 0] if n else NULL
        cdef double* xr = &self.xref[0, 0] if n else NULL
        if self.wall_disp > 0.5 * self.skin:
            return True
        if self.far_pre_valid and self.far_pre_lim == lim:
            # counted by _kick_drift
            self.far_pre_valid = False
            return self.far_pre > 0
        for i in range(n):
            dx = x[3 * i] - xr[3 * i]
            dy = x[3 * i + 1] - xr[3 * i + 1]
            dz = x[3 * i + 2] - xr[3 * i + 2]
            d2 = dx * dx + dy * dy + dz * dz
            if d2 > lim:
                return True
        return False

    cdef void _fill_ctx(self, Ctx* c, int record, double dt_hist, int pred) noexcept nogil:
        # All memoryviews are read into raw pointers once per step: stores into f and t could
        # alias the memoryview structs for the compiler otherwise, which would reload every
        # data pointer and stride on every access.
        cdef int n = self.n, P = self.npairs, a
        c.x = &self.x[0, 0] if n else NULL
        c.v = &self.v[0, 0] if n else NULL
        c.w = &self.w[0, 0] if n else NULL
        c.vd = &self.vd[0, 0] if (n and pred) else c.v
        c.wd = &self.wd[0, 0] if (n and pred) else c.w
        c.r = &self.r[0] if n else NULL
        c.im = &self.im[0] if n else NULL
        c.fixed = &self.fixed[0] if n else NULL
        c.sp = &self.sp[0] if n else NULL
        c.pi = &self.pi[0] if P else NULL
        c.pj = &self.pj[0] if P else NULL
        c.img = &self.pimg[0, 0] if P else NULL
        c.phist = &self.phist[0, 0] if P else NULL
        c.hstride = self.phist.shape[1]
        c.qp = &self.qp[0] if self.nq else NULL
        c.qw = &self.qw[0] if self.nq else NULL
        c.qs = &self.qs[0] if self.nq else NULL
        c.qhist = &self.qhist[0, 0] if self.nq else NULL
        c.qstride = self.qhist.shape[1]
        c.par = &self.par[0, 0, 0]
        c.law = &self.law[0, 0, 0]
        c.S = self.par.shape[0]
        c.hs = self.hsize
        for a in range(NLAY):
            c.lay[a] = self.lay[a]
        c.lay[LAY_PRED] = 1 if pred else 0  # laws (issue 4): edge-resolved normal impulse, laws.pxd normal_force
        for a in range(3):
            c.L[a] = self.L[a]
        c.anyper = self.per[0] or self.per[1] or self.per[2]
        c.le_on = self.le_on
        c.le_f = self.le_f
        c.le_g = self.le_g
        c.le_s = self.le_offset
        c.le_U = self.le_U
        c.maxov = self.max_overlap
        c.record = record
        c.pred = pred
        c.dt = dt_hist
        c.edge_reach = edge_reach(c, n) if (pred and dt_hist > 0.0) else 0.0
        c.rows = 1 if self.threads > 0 else 0
        law_needs(c, pred)
        c.prec = &self.prec[0, 0] if record & CG_REC_FULL else NULL
        c.pgeo = &self.pgeo[0, 0] if record & CG_REC_FULL else NULL
        c.pact = &self.pact[0] if record else NULL
        c.qrec = &self.qrec[0, 0] if record & CG_REC_FULL else NULL
        c.qgeo = &self.qgeo[0, 0] if record & CG_REC_FULL else NULL
        c.qact = &self.qact[0] if record else NULL
        c.pfl = &self.pfl[0, 0] if record & CG_REC_LIGHT else NULL
        c.pcr = NULL
        c.pcn = 0
        c.pcz = -1
        c.qfl = &self.qfl[0, 0] if record & (CG_REC_LIGHT | CG_REC_PSUM) else NULL
        c.psum = &self.psum[0, 0] if record & CG_REC_PSUM else NULL
        c.pdir = &self.pdir[0, 0] if record & CG_REC_PSUM else NULL
        c.psum_dz = self.psum_dz
        c.pw = self.psum_w
        c.psum_tol = self.psum_tol
        c.nd = 0
        if self.nw:
            c.wtype = &self.wtype[0]
            c.wdp_off = &self.wdp_off[0]
            c.wip_off = &self.wip_off[0]
            c.wsp = &self.wsp[0]
            c.wdp = &self.wdp[0]
            c.wip = &self.wip[0]
            c.wpos = &self.wpos[0, 0]
            c.wrot = &self.wrot[0, 0]
            c.wvel = &self.wvel[0, 0]
            c.wang = &self.wang[0, 0]
        c.error = 0
        c.err_i = 0
        c.err_j = 0
        c.err_value = 0.0

    cdef void _take_error(self, Ctx* c) noexcept nogil:
        if c.error and self.error == 0:
            self.error = c.error
            self.err_i = c.err_i
            self.err_j = c.err_j
            self.err_value = c.err_value

    cdef void _forces(self, int record, double dt_hist, int pred) noexcept nogil:
        """F = m g, T = 0, then every candidate pair and wall contact. Serial mode scatters
        each contact straight into F and T; threaded mode (threads >= 1) computes contacts in
        parallel into per-contact rows and gathers them per particle in a fixed order, so
        the result does not depend on the number of threads."""
        cdef Ctx c
        cdef int i, k, q, a, n = self.n, P = self.npairs, Q = self.nq, nth = self.threads
        cdef double buf[9]
        cdef double m
        cdef double* f = &self.f[0, 0] if n else NULL
        cdef double* t = &self.t[0, 0] if n else NULL
        cdef double gx = self.g[0], gy = self.g[1], gz = self.g[2]
        cdef const int* cpi
        cdef const int* cpj
        cdef double* hist
        cdef double maxr
        cdef int early, nfar, fast, pw
        cdef const double* cim
        cdef double* pcol
        cdef bint fready
        self._fill_ctx(&c, record, dt_hist, pred)
        if record & CG_REC_PSUM:
            # pair sums after every pair loop (serial or threaded, fast or generic); under
            # Lees-Edwards with the flow axis resolved (the far end of a pair across the
            # sheared face is shifted along it by a fraction of the period) light records
            # (cg_hook.pxd)
            if not c.le_on or c.psum_dz != c.le_f:
                # the hook clears the rows it reads (cg_hook.pxd); cleared here only if the
                # last sums were not handed to it
                if self.psum_dirty:
                    memset(c.psum, 0, self.psum_w * self.psum.shape[0] * sizeof(double))
                self.psum_ok = 1
                self.psum_dirty = 1
                self.psum_passes += 1
                # the pair loops write light records, the fast one compact records
                # instead (pass_records_on; not if another hook reads light records; the
                # generic loops set c.pcr NULL); the pair sums follow in a lean pass of
                # their own over the interacting candidates (_psum_pass)
                c.pfl = &self.pfl[0, 0]
                if pass_records_on and not (c.record & CG_REC_LIGHT) and \
                        self.pcrbuf.shape[0] >= 8 * (P + 1):
                    c.pcr = <pydpm_crec*>((<uintptr_t>&self.pcrbuf[0] + 63) &
                                          ~(<uintptr_t>63))
                    c.pcz = c.psum_dz if self.per[c.psum_dz] else -1
            else:
                c.record = (c.record & ~CG_REC_PSUM) | CG_REC_LIGHT
                c.pfl = &self.pfl[0, 0]
                c.psum = NULL
                self.psum_ok = 0
        else:
            # no sums this pass (e.g. the hook is before its time window): none handed on
            self.psum_ok = 0
        cpi = c.pi
        cpj = c.pj
        cim = c.im
        pcol = c.psum + c.psum_dz if c.psum != NULL else NULL
        pw = c.pw
        maxr = max_range(&c)
        for k in range(self.nw):
            for a in range(3):
                self.wforce[k, a] = 0.0
                self.wtorque[k, a] = 0.0
        fready = self.f_ready
        self.f_ready = False
        if nth <= 0:
            if fready and pcol != NULL:
                # m g in the pair sums' columns dz (psum_force_column), from F = m g
                for i in range(n):
                    pcol[0] = f[3 * i]
                    pcol[3] = f[3 * i + 1]
                    pcol[6] = f[3 * i + 2]
                    pcol += pw
            elif not fready:
                for i in range(n):
                    m = 1.0 / cim[i] if cim[i] > 0.0 else 0.0
                    f[3 * i] = m * gx
                    f[3 * i + 1] = m * gy
                    f[3 * i + 2] = m * gz
                    t[3 * i] = 0.0
                    t[3 * i + 1] = 0.0
                    t[3 * i + 2] = 0.0
                    if pcol != NULL:
                        # m g in the pair sums' columns dz (psum_force_column)
                        pcol[0] = m * gx
                        pcol[3] = m * gy
                        pcol[6] = m * gz
                        pcol += pw
            # early out: a candidate beyond reach (with the largest interaction range) only
            # drops its history, pair_one is not called (same result). It costs a second
            # distance test on touching pairs, so it is used only while at least 30 % of the
            # candidates were beyond reach at the previous step (the result is the same
            # either way).
            early = self.far_fraction >= 0.3
            nfar = 0
            fast = self.fast_path and fast_ok(&c)
            if not fast:
                c.pcr = NULL
            if fast:
                self.fast_passes += 1
                nfar = pairs_fast(&c, f, t, 0, P)
                self.npcs = 1
                self.pcs0[0] = 0
                self.pcsn[0] = c.pcn
            elif early:
                for k in range(P):
                    i = cpi[k]
                    q = cpj[k]
                    if pair_far(&c, k, i, q, maxr):
                        hist = c.phist + k * c.hstride
                        for a in range(c.hs):
                            hist[a] = 0.0
                        if c.record:
                            c.pact[k] = 0
                        nfar += 1
                        continue
                    if pair_one(&c, k, buf):
                        for a in range(3):
                            f[3 * i + a] += buf[a]
                            f[3 * q + a] -= buf[a]
                        if c.spin:
                            for a in range(3):
                                t[3 * i + a] += buf[3 + a]
                                t[3 * q + a] += buf[6 + a]
            else:
                nfar = P
                for k in range(P):
                    if pair_one(&c, k, buf):
                        i = cpi[k]
                        q = cpj[k]
                        nfar -= 1
                        for a in range(3):
                            f[3 * i + a] += buf[a]
                            f[3 * q + a] -= buf[a]
                        if c.spin:
                            for a in range(3):
                                t[3 * i + a] += buf[3 + a]
                                t[3 * q + a] += buf[6 + a]
            self.far_fraction = nfar / <double> P if P > 0 else 0.0
            if c.psum != NULL:
                self._psum_pass(&c, f)
            if fast:
                if Q > 0:
                    walls_fast(&c, f, t, Q, &self.wforce[0, 0], &self.wtorque[0, 0])
            else:
                for q in range(Q):
                    if wall_one(&c, q, buf):
                        i = c.qp[q]
                        k = c.qw[q]
                        for a in range(3):
                            f[3 * i + a] += buf[a]
                            t[3 * i + a] += buf[3 + a]
                            self.wforce[k, a] -= buf[a]
                            self.wtorque[k, a] += buf[6 + a]
        else:
            self._forces_threaded(&c, f, t, gx, gy, gz, nth, fready)
        if c.psum != NULL:
            self.psum_nd = c.nd
        self._take_error(&c)

    cdef void _forces_fast_threaded(self, Ctx* c, double* f, double* t, double gx, double gy,
                                    double gz, int nth, bint fready) noexcept nogil:
        """The fast kernels on threads: the pair list is cut into FAST_CHUNKS fixed chunks,
        each scattered serially (pairs_fast, in list order). Phased (see _ensure_threads):
        the even chunks scatter into f and t (after gravity) in parallel, then the odd ones.
        Otherwise chunk 0 scatters into f and t, the others into their own buffers, added
        per particle in chunk order. Either way the result does not depend on the number of
        threads. Wall contacts follow (_walls_fast_threaded)."""
        cdef Py_ssize_t i, n = self.n, P = self.npairs, Q = self.nq, ch, a, k0, k1, ph
        cdef double m
        cdef double* fb = &self.fbuf[0]
        cdef double* tb = &self.tbuf[0]
        cdef Ctx cc[FAST_CHUNKS]
        cdef int nfc[FAST_CHUNKS]
        cdef int nfar = 0
        cdef const int* tl = &self.touch_list[0]
        cdef const unsigned char* tm = &self.touch_mask[0]
        cdef Py_ssize_t u, nt = self.ntouch
        cdef unsigned char bits
        cdef double* pb
        cdef double* pcol = c.psum + c.psum_dz if c.psum != NULL else NULL
        if not fready:                      # else _kick_drift did it
            for i in prange(n, nogil=True, schedule="dynamic",
                    chunksize=PCHUNK, num_threads=nth):
                m = 1.0 / c.im[i] if c.im[i] > 0.0 else 0.0
                f[3 * i] = m * gx
                f[3 * i + 1] = m * gy
                f[3 * i + 2] = m * gz
                for a in range(3):
                    t[3 * i + a] = 0.0
        if pcol != NULL:
            # m g in the pair sums' columns dz (psum_force_column), from F = m g
            for i in prange(n, nogil=True, schedule="static", num_threads=nth):
                pcol[c.pw * i] = f[3 * i]
                pcol[c.pw * i + 3] = f[3 * i + 1]
                pcol[c.pw * i + 6] = f[3 * i + 2]
        for ch in range(FAST_CHUNKS):
            cc[ch] = c[0]
        if self.phased:
            # the runs, each in chunk order, in parallel; then the separator chunks
            for u in prange(PAIR_RUNS, nogil=True, schedule="dynamic", chunksize=1,
                            num_threads=nth):
                for ph in range(RUN_LEN - 1):
                    ch = u * RUN_LEN + ph
                    k0 = (P * ch) // FAST_CHUNKS
                    k1 = (P * (ch + 1)) // FAST_CHUNKS
                    nfc[ch] = pairs_fast(&cc[ch], f, t, k0, k1)
            for u in prange(PAIR_RUNS, nogil=True, schedule="dynamic", chunksize=1,
                            num_threads=nth):
                ch = u * RUN_LEN + RUN_LEN - 1
                k0 = (P * ch) // FAST_CHUNKS
                k1 = (P * (ch + 1)) // FAST_CHUNKS
                nfc[ch] = pairs_fast(&cc[ch], f, t, k0, k1)
            nt = 0                              # nothing to gather
        else:
            for ch in prange(FAST_CHUNKS, nogil=True, schedule="dynamic", chunksize=1,
                             num_threads=nth):
                k0 = (P * ch) // FAST_CHUNKS
                k1 = (P * (ch + 1)) // FAST_CHUNKS
                if ch == 0:
                    nfc[ch] = pairs_fast(&cc[ch], f, t, k0, k1)
                else:
                    nfc[ch] = pairs_fast(&cc[ch], fb + 3 * (ch - 1) * n,
                                         tb + 3 * (ch - 1) * n, k0, k1)
        # gather, in chunk order, only where a chunk scattered (touch_mask), zeroing the
        # buffers behind it (they stay zero for the next pass); adding a chunk's +0.0 to the
        # others would not change a sum, so this is the sum over all chunks
        for u in prange(nt, nogil=True, schedule="dynamic",
                chunksize=PCHUNK, num_threads=nth):
            i = tl[u]
            bits = tm[i]
            for ch in range(FAST_CHUNKS - 1):
                if bits & (2 << ch):
                    pb = fb + 3 * (ch * n + i)
                    for a in range(3):
                        f[3 * i + a] += pb[a]
                        pb[a] = 0.0
                    pb = tb + 3 * (ch * n + i)
                    for a in range(3):
                        t[3 * i + a] += pb[a]
                        pb[a] = 0.0
        for ch in range(FAST_CHUNKS):
            nfar += nfc[ch]
            if cc[ch].error and c.error == 0:     # the first error in list order
                c.error = cc[ch].error
                c.err_i = cc[ch].err_i
                c.err_j = cc[ch].err_j
                c.err_value = cc[ch].err_value
        self.far_fraction = nfar / <double> P if P > 0 else 0.0
        if c.psum != NULL:
            # the chunks' compact records, each from its first candidate
            self.npcs = FAST_CHUNKS
            for ch in range(FAST_CHUNKS):
                self.pcs0[ch] = (P * ch) // FAST_CHUNKS
                self.pcsn[ch] = cc[ch].pcn
            # in two fixed halves (the same numbers for every thread count)
            self._psum_pass_split(c, f, nth)
        if Q > 0:
            self._walls_fast_threaded(c, f, t, nth)

    cdef void _walls_fast_threaded(self, Ctx* c, double* f, double* t, int nth) noexcept nogil:
        """walls_fast on WCHUNKS fixed chunks of the wall list in parallel. A particle's wall
        contacts are all in one chunk, so f and t get each particle's wall forces in list
        order (as walls_fast alone); the walls' force and torque sums are kept per chunk and
        added in chunk order (independent of the thread count). Recorded passes (records are
        indexed by list position) run walls_fast serially."""
        cdef Py_ssize_t Q = self.nq, nw = self.nw, ch, k, a, q0
        cdef Ctx cc[WCHUNKS]
        cdef double* wb
        if c.record or nw == 0 or self.wfbuf.shape[0] < 6 * WCHUNKS * nw or \
                self.wcut[WCHUNKS] != Q:
            walls_fast(c, f, t, <int>Q, &self.wforce[0, 0], &self.wtorque[0, 0])
            return
        wb = &self.wfbuf[0]
        for k in range(6 * WCHUNKS * nw):
            wb[k] = 0.0
        for ch in range(WCHUNKS):
            q0 = self.wcut[ch]
            cc[ch] = c[0]
            cc[ch].qp = c.qp + q0
            cc[ch].qw = c.qw + q0
            cc[ch].qs = c.qs + q0
            cc[ch].qhist = c.qhist + q0 * c.qstride
        for ch in prange(WCHUNKS, nogil=True, schedule="dynamic", chunksize=1,
                         num_threads=nth):
            if self.wcut[ch + 1] > self.wcut[ch]:
                walls_fast(&cc[ch], f, t, self.wcut[ch + 1] - self.wcut[ch],
                           wb + 6 * nw * ch, wb + 6 * nw * ch + 3 * nw)
        for ch in range(WCHUNKS):
            for k in range(nw):
                for a in range(3):
                    self.wforce[k, a] += wb[6 * nw * ch + 3 * k + a]
                    self.wtorque[k, a] += wb[6 * nw * ch + 3 * nw + 3 * k + a]
            if cc[ch].error and c.error == 0:     # the first error in list order
                c.error = cc[ch].error
                c.err_i = cc[ch].err_i
                c.err_j = cc[ch].err_j
                c.err_value = cc[ch].err_value

    cdef void _psum_pass(self, Ctx* c, const double* f) noexcept nogil:
        # the CG pair sums after a pair loop (before the walls): the interacting candidates
        # listed from the light records' flags (branch-free, pairsum.h pydpm_list_active), the
        # lean pass over them (pydpm_psum_light), then (f != NULL: f holds m g + the pair
        # forces) the pair forces' columns; the threaded generic loop fills those in its
        # gather (f NULL)
        cdef int* alist = &self.alist[0]
        cdef long na
        if c.pcr != NULL:
            # the fast loop's compact records, in its segments
            c.nd = pydpm_psum_crec(self.npcs, self.pcs0, self.pcsn, c.pcr, c.x, c.psum_dz,
                                   c.pw == 18, c.psum_tol, c.psum, c.pdir, c.nd, 0, 0, 0,
                                   c.psum, NULL, c.psum + c.pw * self.n)
        else:
            na = pydpm_list_active(self.npairs, c.pact, alist)
            c.nd = pydpm_psum_light(na, alist, c.pi, c.pj, c.pfl, c.x, c.img, c.anyper,
                                    c.L[0], c.L[1], c.L[2], c.psum_dz, c.pw == 18,
                                    c.psum_tol, c.psum, c.pdir, c.nd,
                                    1 if self.per[c.psum_dz] else 0, c.psum + c.pw * self.n,
                                    c.le_f if c.le_on else -1, c.le_g, c.le_s)
        if f != NULL:
            psum_force_column(c, self.n, f)

    cdef void _psum_pass_split(self, Ctx* c, const double* f, int nth) noexcept nogil:
        # _psum_pass on threaded engines: the candidates in two fixed halves, scanned and
        # summed in parallel; chunk 0 owns the rows below h (the first particle of the second
        # half's pairs), chunk 1 the others; a row a chunk does not own goes to psum2 (the
        # other chunk never writes it there) and onto the chunk's list, and the listed rows
        # are added to psum afterwards (only those: a pair across a periodic face can put a
        # row of one chunk far into the other's range). The halves do not
        # depend on the thread count, so neither do the sums (they differ from the serial
        # pass's at round-off: another order). Direct pairs: each half into pdir from its
        # first candidate, then moved together.
        cdef long P = self.npairs, K, hsplit, lo, hi, r0, m
        cdef int ch, w = c.pw
        cdef long na[2]
        cdef int nd[2]
        cdef pydpm_touch tc[2]
        cdef int* alist = &self.alist[0]
        cdef double* ps = c.psum
        cdef double* ps2
        cdef int perz = 1 if self.per[c.psum_dz] else 0
        if P < 2 or self.psum2.shape[0] < self.n or self.psum2.shape[1] != w or \
                self.pmark.shape[0] < self.n:
            self._psum_pass(c, f)
            return
        if c.pcr != NULL and self.npcs != FAST_CHUNKS:
            self._psum_pass(c, f)
            return
        ps2 = &self.psum2[0, 0]
        # P // 2: the first candidate of the fast threaded loop's chunk FAST_CHUNKS / 2
        K = (P * (FAST_CHUNKS // 2)) // FAST_CHUNKS
        hsplit = c.pi[K]
        for ch in range(2):
            tc[ch].mark = &self.pmark[0]
            tc[ch].list = &self.plist[ch * self.pmark.shape[0]]
            tc[ch].n = 0
        for ch in prange(2, nogil=True, num_threads=2 if nth >= 2 else 1, schedule="static",
                         chunksize=1):
            lo = 0 if ch == 0 else K
            hi = K if ch == 0 else P
            if c.pcr != NULL:
                # the compact records of the fast loop's chunks in this half
                nd[ch] = pydpm_psum_crec(
                    FAST_CHUNKS // 2, self.pcs0 + ch * (FAST_CHUNKS // 2),
                    self.pcsn + ch * (FAST_CHUNKS // 2), c.pcr, c.x, c.psum_dz, w == 18,
                    c.psum_tol, ps, c.pdir + 11 * (c.nd if ch == 0 else lo), 0, 1,
                    0 if ch == 0 else hsplit, hsplit if ch == 0 else self.n, ps2, &tc[ch],
                    ps + w * (self.n + ch))
            else:
                # the listed indices are relative to the chunk's first candidate, and so are
                # the candidate arrays the chunk's pass reads
                na[ch] = pydpm_list_active(hi - lo, c.pact + lo, alist + lo)
                nd[ch] = pydpm_psum_light_split(
                    na[ch], alist + lo, c.pi + lo, c.pj + lo, c.pfl + 3 * lo, c.x,
                    c.img + 3 * lo if c.img != NULL else NULL, c.anyper, c.L[0], c.L[1],
                    c.L[2], c.psum_dz, w == 18, c.psum_tol, ps,
                    c.pdir + 11 * (c.nd if ch == 0 else lo), 0, 1, 0 if ch == 0 else hsplit,
                    hsplit if ch == 0 else self.n, ps2, &tc[ch], perz,
                    ps + w * (self.n + ch), c.le_f if c.le_on else -1, c.le_g, c.le_s)
        for ch in range(2):
            for m in range(tc[ch].n):
                r0 = tc[ch].list[m]
                psum_merge_row(ps + w * r0, ps2 + w * r0, w)
                self.pmark[r0] = 0
        if nd[1]:
            memmove(c.pdir + 11 * (c.nd + nd[0]), c.pdir + 11 * K, 11 * nd[1] * sizeof(double))
        c.nd = c.nd + nd[0] + nd[1]
        if f != NULL:
            psum_force_column(c, self.n, f)

    cdef bint _fast_threaded(self, Ctx* c) noexcept nogil:
        # the threaded pass runs the fast kernels (_forces_fast_threaded): a fast scene, and
        # the phased layout or buffers for every chunk but the first
        return fast_ok(c, True) and (self.phased or
                                     self.fbuf.shape[0] >= 3 * self.n * (FAST_CHUNKS - 1))

    cdef void _forces_threaded(self, Ctx* c, double* f, double* t, double gx, double gy,
                               double gz, int nth, bint fready) noexcept nogil:
        cdef int i, k, q, a, e, n = self.n, P = self.npairs, Q = self.nq
        cdef double* pf
        cdef double* qf
        cdef const int* cs
        cdef const int* ck
        cdef const int* ws
        cdef const int* wq
        cdef double m, f0, f1, f2, t0, t1, t2
        cdef int kk, role
        cdef double maxr
        # the pair sums' columns dz (psum_force_column), filled in the gather
        cdef double* pcs = c.psum + c.psum_dz if c.psum != NULL else NULL
        cdef int pw = c.pw
        if self.fast_path and self._fast_threaded(c):
            self.fast_passes += 1
            self._forces_fast_threaded(c, f, t, gx, gy, gz, nth, fready)
            return
        c.pcr = NULL            # the generic loop writes light records
        if not self.csr_built:
            with gil:
                self._build_csr()
        pf = &self.pf[0, 0] if P else NULL
        qf = &self.qf[0, 0] if Q else NULL
        cs = &self.csr_start[0]
        ck = &self.csr_k[0] if P else NULL
        ws = &self.wcsr_start[0]
        wq = &self.wcsr_q[0] if Q else NULL
        maxr = max_range(c)
        # the serial loop's early-out rule (the same result either way): the cheap far test
        # first only while at least 30 % of the candidates were beyond reach at the last step
        cdef int early = self.far_fraction >= 0.3
        cdef int nfar = 0
        for k in prange(P, nogil=True, schedule="dynamic",
                chunksize=PCHUNK, num_threads=nth):
            if early and pair_far(c, k, c.pi[k], c.pj[k], maxr):
                # beyond reach: zero row and history, as pair_one would leave them
                for a in range(9):
                    pf[9 * k + a] = 0.0
                for a in range(c.hs):
                    c.phist[k * c.hstride + a] = 0.0
                if c.record:
                    c.pact[k] = 0
                nfar += 1
            elif not pair_one(c, k, pf + 9 * k):
                nfar += 1
        self.far_fraction = nfar / <double> P if P > 0 else 0.0
        for q in prange(Q, nogil=True, schedule="dynamic",
                chunksize=PCHUNK, num_threads=nth):
            wall_one(c, q, qf + 9 * q)
        for q in range(Q):
            k = c.qw[q]
            for a in range(3):
                self.wforce[k, a] -= qf[9 * q + a]
                self.wtorque[k, a] += qf[9 * q + 6 + a]
        for i in prange(n, nogil=True, schedule="dynamic",
                chunksize=PCHUNK, num_threads=nth):
            m = 1.0 / c.im[i] if c.im[i] > 0.0 else 0.0
            f0 = m * gx
            f1 = m * gy
            f2 = m * gz
            t0 = 0.0
            t1 = 0.0
            t2 = 0.0
            for e in range(cs[i], cs[i + 1]):
                kk = ck[e]
                if kk >= 0:
                    f0 = f0 + pf[9 * kk]
                    f1 = f1 + pf[9 * kk + 1]
                    f2 = f2 + pf[9 * kk + 2]
                    t0 = t0 + pf[9 * kk + 3]
                    t1 = t1 + pf[9 * kk + 4]
                    t2 = t2 + pf[9 * kk + 5]
                else:
                    kk = -kk - 1
                    f0 = f0 - pf[9 * kk]
                    f1 = f1 - pf[9 * kk + 1]
                    f2 = f2 - pf[9 * kk + 2]
                    t0 = t0 + pf[9 * kk + 6]
                    t1 = t1 + pf[9 * kk + 7]
                    t2 = t2 + pf[9 * kk + 8]
            if pcs != NULL:
                # minus the pair force, as psum_force_column forms it (m g - (m g + pairs))
                pcs[pw * i] = m * gx - f0
                pcs[pw * i + 3] = m * gy - f1
                pcs[pw * i + 6] = m * gz - f2
            for e in range(ws[i], ws[i + 1]):
                kk = wq[e]
                f0 = f0 + qf[9 * kk]
                f1 = f1 + qf[9 * kk + 1]
                f2 = f2 + qf[9 * kk + 2]
                t0 = t0 + qf[9 * kk + 3]
                t1 = t1 + qf[9 * kk + 4]
                t2 = t2 + qf[9 * kk + 5]
            f[3 * i] = f0
            f[3 * i + 1] = f1
            f[3 * i + 2] = f2
            t[3 * i] = t0
            t[3 * i + 1] = t1
            t[3 * i + 2] = t2
        if c.psum != NULL:
            # in two fixed halves (the same numbers for every thread count)
            self._psum_pass_split(c, NULL, nth)

    # ---- CG export (cgrun helper)
    def cg_records(self):
        """Views (no copies) of what the runtime coarse-graining kernel reads from the last
        recorded step: ``(pi, pj, pact, prec, pgeo, qp, qact, qrec, qgeo)``, the candidate
        pairs and wall candidates with their active flags, records (normal force magnitude,
        tangential force, ...) and geometry (normal, contact point, overlap). Valid until the
        next run or rebuild; raises if the last step did not record, or if particles were
        inserted or removed since (forces_valid or needs_rebuild then say that the pair list
        no longer matches the records)."""
        cdef int P = self.npairs, Q = self.nq
        if not self.recorded or not self.forces_valid or self.needs_rebuild:
            raise RuntimeError("no current contact records: run with record=True or "
                               "compute_forces(record=True)")
        if self.prec.shape[0] < P or self.pgeo.shape[0] < P or self.pact.shape[0] < P or \
                self.qrec.shape[0] < Q or self.qgeo.shape[0] < Q or self.qact.shape[0] < Q:
            raise RuntimeError("contact records are shorter than the pair list")
        return (self.pi[:P], self.pj[:P], self.pact[:P], self.prec[:P], self.pgeo[:P],
                self.qp[:Q], self.qact[:Q], self.qrec[:Q], self.qgeo[:Q])
    # ---- end CG export (cgrun helper)


cdef inline double pair_edge(Ctx* c, int k, int i, int j, const double* d, double dist2,
                             double rsum, const double* prm, double* hist,
                             double* nrm) noexcept nogil:
    # laws (issue 4): a candidate out of contact (and out of range) that left the contact
    # within the first half of its step window: its share of the normal impulse (laws.pxd
    # normal_force), history read (Luding's plastic state) but not written; the caller drops
    # the history
    cdef double dist = sqrt(dist2), m, vn = 0.0, imi, imj, meff
    cdef int a, ig
    m = 1.0 / dist
    for a in range(3):
        nrm[a] = d[a] * m
        vn += (c.v[3 * i + a] - c.v[3 * j + a]) * nrm[a]
    if c.le_on and c.anyper:
        ig = c.img[3 * k + c.le_g]
        if ig != 0:
            vn += ig * c.le_U * nrm[c.le_f]
    imi = 0.0 if c.fixed[i] else c.im[i]
    imj = 0.0 if c.fixed[j] else c.im[j]
    meff = 1.0 / (imi + imj) if imi + imj > 0.0 else 1e300
    return normal_force(c.law + (c.sp[i] * c.S + c.sp[j]) * NLAW, prm, hist, c.lay,
                        rsum - dist, -vn, -vn, c.r[i] * c.r[j] / rsum, meff, c.dt, NULL)


cdef inline void edge_full_record(double* rec, double* geo, double fn, const double* nrm,
                                  const double* xp, double ai, double delta) noexcept nogil:
    # full record row of an edge-window force (normal force only): rec, and geo = normal,
    # contact point (xp - ai n), overlap
    cdef int a
    for a in range(NREC):
        rec[a] = 0.0
    rec[R_FN] = fn
    for a in range(3):
        geo[a] = nrm[a]
        geo[3 + a] = xp[a] - ai * nrm[a]
    geo[6] = delta


cdef inline void pair_edge_record(Ctx* c, int k, int i, double fn, const double* nrm,
                                  double delta, const double* out) noexcept nogil:
    # records of an edge-window force (full and/or light records, see _fill_ctx)
    cdef int a
    c.pact[k] = 1
    if c.record & CG_REC_FULL:
        edge_full_record(c.prec + k * NREC, c.pgeo + 7 * k, fn, nrm, c.x + 3 * i,
                         c.r[i] - 0.5 * delta, delta)
    if c.pfl != NULL:
        for a in range(3):
            c.pfl[3 * k + a] = out[a]


cdef inline int pair_one(Ctx* c, int k, double* out) noexcept nogil:
    """One candidate pair: 0 if not interacting (out zeroed), else 1 with out = force on i
    (3), torque on i (3), torque on j (3)."""
    cdef int i = c.pi[k], j = c.pj[k], a, si, sj
    cdef double d[3]
    cdef double nrm[3]
    cdef double vrel[3]
    cdef double wrel[3]
    cdef double vreld[3]
    cdef double wreld[3]
    cdef double ft[3]
    cdef double trt[3]
    cdef double tmp[3]
    cdef double tmp2[3]
    cdef double* x = c.x
    cdef double* v = c.v
    cdef double* w = c.w
    cdef double* r = c.r
    cdef double* hist
    cdef const double* prm
    cdef const int* lw
    cdef double* rec = NULL
    cdef double dist2, dist, delta, rsum, reach, ai, aj, reff, meff, imi, imj, fn, m, rmin
    cdef int ig
    d[0] = x[3 * i] - x[3 * j]
    d[1] = x[3 * i + 1] - x[3 * j + 1]
    d[2] = x[3 * i + 2] - x[3 * j + 2]
    if c.anyper:
        d[0] += c.img[3 * k] * c.L[0]
        d[1] += c.img[3 * k + 1] * c.L[1]
        d[2] += c.img[3 * k + 2] * c.L[2]
        if c.le_on:
            ig = c.img[3 * k + c.le_g]
            if ig != 0:
                d[c.le_f] += ig * c.le_s
    if c.S == 1:
        si = 0
        sj = 0
    else:
        si = c.sp[i]
        sj = c.sp[j]
    prm = c.par + (si * c.S + sj) * NPARAM
    rsum = r[i] + r[j]
    reach = rsum + prm[P_RANGE]
    dist2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
    hist = c.phist + k * c.hstride
    if dist2 >= reach * reach:
        fn = 0.0
        if c.edge_reach > 0.0 and dist2 < (rsum + c.edge_reach) * (rsum + c.edge_reach):
            fn = pair_edge(c, k, i, j, d, dist2, rsum, prm, hist, nrm)
        for a in range(c.hs):
            hist[a] = 0.0
        if fn == 0.0:
            if c.record:
                c.pact[k] = 0
            if c.rows:
                for a in range(9):
                    out[a] = 0.0
            return 0
        for a in range(3):
            out[a] = fn * nrm[a]
            out[3 + a] = 0.0
            out[6 + a] = 0.0
        if c.record:
            pair_edge_record(c, k, i, fn, nrm, rsum - sqrt(dist2), out)
        return 1
    dist = sqrt(dist2)
    delta = rsum - dist
    rmin = r[i] if r[i] < r[j] else r[j]
    if delta > c.maxov * rmin and c.error == 0:
        c.error = ERR_OVERLAP
        c.err_i = i
        c.err_j = j
        c.err_value = delta
    m = 1.0 / dist
    nrm[0] = d[0] * m
    nrm[1] = d[1] * m
    nrm[2] = d[2] * m
    ai = r[i] - 0.5 * delta
    aj = r[j] - 0.5 * delta
    lw = c.law + (si * c.S + sj) * NLAW
    if lw[L_TANGENTIAL] == 0 and lw[L_ROLLING] == 0 and lw[L_TORSION] == 0:
        # normal force only: it needs the normal relative velocity, which is the centres'
        # (w x n is normal to n), so the spins are not read
        for a in range(3):
            vrel[a] = v[3 * i + a] - v[3 * j + a]
            wrel[a] = 0.0
        if c.pred:
            for a in range(3):
                vreld[a] = c.vd[3 * i + a] - c.vd[3 * j + a]
                wreld[a] = 0.0
    else:
        # contact-point velocities: v_i + w_i x (-ai n) - (v_j + w_j x (aj n))
        cross3(&w[3 * i], nrm, tmp)
        cross3(&w[3 * j], nrm, tmp2)
        for a in range(3):
            vrel[a] = v[3 * i + a] - v[3 * j + a] - ai * tmp[a] - aj * tmp2[a]
            wrel[a] = w[3 * i + a] - w[3 * j + a]
        if c.pred:
            cross3(&c.wd[3 * i], nrm, tmp)
            cross3(&c.wd[3 * j], nrm, tmp2)
            for a in range(3):
                vreld[a] = c.vd[3 * i + a] - c.vd[3 * j + a] - ai * tmp[a] - aj * tmp2[a]
                wreld[a] = c.wd[3 * i + a] - c.wd[3 * j + a]
    if c.le_on and c.anyper:
        ig = c.img[3 * k + c.le_g]
        if ig != 0:
            # the image across the gradient boundary moves with -image[g] U along flow
            vrel[c.le_f] += ig * c.le_U
            if c.pred:
                vreld[c.le_f] += ig * c.le_U
    if c.need_rm:
        reff = r[i] * r[j] / rsum
        imi = 0.0 if c.fixed[i] else c.im[i]
        imj = 0.0 if c.fixed[j] else c.im[j]
        meff = 1.0 / (imi + imj) if imi + imj > 0.0 else 1e300
    else:
        reff = 0.0          # not read by this scene's law parts
        meff = 0.0
    if c.record & CG_REC_FULL:
        rec = c.prec + k * NREC
    # plain velocity Verlet: the dashpot velocities are the half-step ones, the same buffers
    if c.pred:
        fn = contact_force(lw, prm, hist, c.lay, nrm, delta, vrel,
                           wrel, vreld, wreld, reff, meff, c.dt, ft, trt, rec)
    else:
        fn = contact_force(lw, prm, hist, c.lay, nrm, delta, vrel,
                           wrel, vrel, wrel, reff, meff, c.dt, ft, trt, rec)
    if c.spin:
        cross3(nrm, ft, tmp)
        for a in range(3):
            out[a] = fn * nrm[a] + ft[a]
            out[3 + a] = -ai * tmp[a] + trt[a]
            out[6 + a] = -aj * tmp[a] - trt[a]
    else:
        for a in range(3):
            out[a] = fn * nrm[a]
            out[3 + a] = 0.0
            out[6 + a] = 0.0
    if c.record:
        c.pact[k] = 1
        if c.record & CG_REC_FULL:
            for a in range(3):
                c.pgeo[7 * k + a] = nrm[a]
                c.pgeo[7 * k + 3 + a] = x[3 * i + a] - ai * nrm[a]
            c.pgeo[7 * k + 6] = delta
        if c.pfl != NULL:
            for a in range(3):
                c.pfl[3 * k + a] = out[a]
    return 1


# ---- the pair loop of the common scene: linear normal force, sliding friction or none --------
# `pairs_fast` gives the same numbers as the generic path (pair_one + contact_force), operation
# for operation, for scenes where every species pair has the linear normal law, sliding
# friction (or no tangential part) and no rolling, torsion, adhesion or interaction range, no
# Lees-Edwards shift and no records are due (`fast_ok`). It reads the scene's constants once,
# scatters each contact straight into F and T (no per-pair buffer) and has no per-pair tests
# of law ids; with the dashpot predictor, the point value serves every contact whose step
# window meets no contact edge (the window cases call normal_force as the generic path does).
cdef extern from *:
    """
    /* The per-particle pair sums of the CG hooks (cg_hook.pxd CG_REC_PSUM) */
    #include "pairsum.h"
    """
    long pydpm_list_active(long P, const unsigned char* pact, int* alist) noexcept nogil
    int pydpm_psum_crec(int nseg, const long* s0, const long* sn,
                        const pydpm_crec* rec, const double* x, int dz, int fab, double tol,
                        double* psum, double* pdir, int nd, int split, long lo, long hi,
                        double* psum2, pydpm_touch* tc, double* corr) noexcept nogil
    int pydpm_psum_light(long na, const int* act, const int* pi, const int* pj,
                         const double* pfl, const double* x, const signed char* img,
                         int anyper, double L0, double L1, double L2, int dz, int fab,
                         double tol, double* psum, double* pdir, int nd, int perz,
                         double* corr, int lef, int leg, double les) noexcept nogil
    int pydpm_psum_light_split(long na, const int* act, const int* pi, const int* pj,
                               const double* pfl, const double* x, const signed char* img,
                               int anyper, double L0, double L1, double L2, int dz, int fab,
                               double tol, double* psum, double* pdir, int nd, int split,
                               long lo, long hi, double* psum2, pydpm_touch* tc,
                               int perz, double* corr, int lef, int leg,
                               double les) noexcept nogil


cdef bint kick_view_on = True
cdef bint pass_records_on = True


def set_pass_records(bint on):
    """The fast pair loop writes a compact record per interacting candidate (the pair, its
    force and branch vector) for the CG pair sums' pass (the default), or light records,
    which the pass lists and forms the branch vectors from the positions again (``on``
    False: tests, benchmarks; the same numbers either way). Returns the old setting."""
    global pass_records_on
    cdef bint old = pass_records_on
    pass_records_on = on
    return old


def set_kick_view(bint on):
    """Steps after which a compiled CG hook is due keep their closing kick fused into the next
    step and hand the hooks the kicked velocities (vkick; the default), or apply the kick in a
    pass of its own (``on`` False: tests, benchmarks). Returns the old setting."""
    global kick_view_on
    cdef bint old = kick_view_on
    kick_view_on = on
    return old


cdef inline void psum_force_column(Ctx* c, Py_ssize_t n, const double* f) noexcept nogil:
    # after the fast pair loop: the pair sums' columns T[3 a + dz] of every particle are
    # -(the pair force on it)_a, the sum of -+ f_a over its pairs (f (x) r / r_dz has f in
    # column dz): m g (put there by Engine._forces with the forces' initial m g) minus the
    # forces, which hold m g + the pair forces (no wall yet)
    cdef int pw = c.pw
    cdef Py_ssize_t k
    cdef double* b = c.psum + c.psum_dz
    for k in range(n):
        b[0] = b[0] - f[3 * k]
        b[3] = b[3] - f[3 * k + 1]
        b[6] = b[6] - f[3 * k + 2]
        b += pw


cdef inline void psum_merge_row(double* a, double* b, int w) noexcept nogil:
    # a += b, b = 0 (a row of the threaded pass's second buffer)
    cdef int m
    for m in range(w):
        a[m] += b[m]
        b[m] = 0.0


cdef inline void crec_put(pydpm_crec* e, Py_ssize_t i, Py_ssize_t j, double q0, double q1,
                          double q2, const signed char* img, Py_ssize_t k,
                          int pcz) noexcept nogil:
    # the compact record of an interacting candidate k (its r written already): force q on
    # i, the pair, the image index along a periodic resolved axis
    e.f[0] = q0
    e.f[1] = q1
    e.f[2] = q2
    e.i = <int>i
    e.j = <int>j
    e.cross = img[3 * k + pcz] if pcz >= 0 else 0


cdef inline void fast_records(Ctx* c, Py_ssize_t k, double q0, double q1,
                              double q2) noexcept nogil:
    # the light record of an interacting candidate k (force q on i), cg_hook.pxd
    c.pact[k] = 1
    c.pfl[3 * k] = q0
    c.pfl[3 * k + 1] = q1
    c.pfl[3 * k + 2] = q2


cdef inline bint fast_ok(Ctx* c, bint threaded=False) noexcept nogil:
    # threaded: the chunked fast path of _forces_threaded (it needs no per-contact rows)
    cdef int a
    cdef const int* lw
    cdef const double* prm
    # light records (CG_REC_LIGHT, the CG hooks) are written by the fast kernels; full records
    # (sim.contacts()) only by the generic ones
    if (c.record & CG_REC_FULL) or c.le_on or (c.rows and not threaded):
        return False
    if c.pred and not c.dt > 0.0:
        return False
    for a in range(c.S * c.S):
        lw = c.law + a * NLAW
        prm = c.par + a * NPARAM
        if lw[L_NORMAL] != NORMAL_LINEAR or lw[L_ROLLING] != 0 or lw[L_TORSION] != 0 \
                or lw[L_ADHESION] != 0:
            return False
        if lw[L_TANGENTIAL] != TANG_NONE and (lw[L_TANGENTIAL] != TANG_SLIDING
                                              or c.lay[H_TAN] < 0):
            return False
        if prm[P_RANGE] != 0.0:
            return False
    return True


cdef inline void slide_fast(double* s, double n0, double n1, double n2, double vr0,
                            double vr1, double vr2, double vn, bint use_e, double e0,
                            double e1, double e2, double vnd, double kt, double gt,
                            double mus, double mud, double fn, double dt,
                            double* ft) noexcept nogil:
    """laws.pxd capped_spring for sliding friction on scalars (the fast kernels): rotate the
    spring s (history) into the tangent plane keeping its length, integrate it with the
    tangential part of the contact-point velocity vr, force -kt s - gt e with e the
    tangential part of the dashpot velocity (use_e: e - (e.n) n from e and vnd = e.n;
    otherwise the tangential vr), capped at the Coulomb limits; ft = the tangential force."""
    cdef double s0 = s[0], s1 = s[1], s2 = s[2], len0, len1, sn, sc, f0, f1, f2, ff, afn
    len0 = s0 * s0 + s1 * s1 + s2 * s2
    if len0 != 0.0:
        sn = s0 * n0 + s1 * n1 + s2 * n2
        s0 -= sn * n0
        s1 -= sn * n1
        s2 -= sn * n2
        len1 = s0 * s0 + s1 * s1 + s2 * s2
        if len1 > 0.0:
            sc = sqrt(len0 / len1)
            s0 *= sc
            s1 *= sc
            s2 *= sc
    vr0 = vr0 - vn * n0
    vr1 = vr1 - vn * n1
    vr2 = vr2 - vn * n2
    s0 += vr0 * dt
    s1 += vr1 * dt
    s2 += vr2 * dt
    if gt != 0.0:
        if use_e:
            e0 = e0 - vnd * n0
            e1 = e1 - vnd * n1
            e2 = e2 - vnd * n2
        else:
            e0 = vr0
            e1 = vr1
            e2 = vr2
        f0 = -kt * s0 - gt * e0
        f1 = -kt * s1 - gt * e1
        f2 = -kt * s2 - gt * e2
    else:
        f0 = -kt * s0
        f1 = -kt * s1
        f2 = -kt * s2
    ff = f0 * f0 + f1 * f1 + f2 * f2
    afn = fabs(fn)
    sc = mus * afn
    if ff > sc * sc:
        sc = mud * afn / sqrt(ff)
        f0 *= sc
        f1 *= sc
        f2 *= sc
        if kt > 0.0:
            if gt != 0.0:
                s0 = -(f0 + gt * e0) / kt
                s1 = -(f1 + gt * e1) / kt
                s2 = -(f2 + gt * e2) / kt
            else:
                s0 = -f0 / kt
                s1 = -f1 / kt
                s2 = -f2 / kt
    s[0] = s0
    s[1] = s1
    s[2] = s2
    ft[0] = f0
    ft[1] = f1
    ft[2] = f2


cdef inline int pairs_fast(Ctx* c, double* f, double* t, Py_ssize_t k0,
                           Py_ssize_t k1) noexcept nogil:
    """Candidate pairs k0 <= k < k1 of a `fast_ok` scene, scattered into f and t in list
    order, with their light records if asked (c.pfl). Returns the number of candidates not
    interacting."""
    cdef const double* x = c.x
    cdef const double* v = c.v
    cdef const double* w = c.w
    cdef const double* vd = c.vd
    cdef const double* wd = c.wd
    cdef const double* r = c.r
    cdef const double* im = c.im
    cdef const unsigned char* fixed = c.fixed
    cdef const int* pi = c.pi
    cdef const int* pj = c.pj
    cdef const int* sp = c.sp
    cdef const signed char* img = c.img
    cdef double* phist = c.phist
    cdef const double* par = c.par
    cdef const int* law = c.law
    cdef int hstride = c.hstride, hs = c.hs, toff = c.lay[H_TAN], S = c.S
    cdef int anyper = c.anyper, pred = c.pred, spin = c.spin
    cdef double L0 = c.L[0], L1 = c.L[1], L2 = c.L[2]
    cdef double dt = c.dt, maxov = c.maxov, er = c.edge_reach, hdt2 = 0.5 * dt * dt
    cdef const double* prm = par
    cdef int tang = law[L_TANGENTIAL] != TANG_NONE
    cdef double kn = prm[P_KN], gn = prm[P_GN], kt = prm[P_KT], gt = prm[P_GT]
    cdef double mus = prm[P_MUS], mud = prm[P_MUD], flo = prm[P_FLOOR]
    cdef int a, nfar = 0, si = 0
    # light records (fast_ok admits no full ones): active flag and force on i per candidate
    cdef bint lit = c.pfl != NULL
    cdef unsigned char* pact = c.pact
    # compact records for the pair sums' pass (Ctx.pcr) instead, from pcr + k0: r as formed
    # here goes into record nc before the candidate is known to interact (the next one
    # overwrites it if not), the rest follows with its force
    cdef pydpm_crec* crec = c.pcr + k0 if c.pcr != NULL else NULL
    cdef Py_ssize_t nc = 0
    cdef int pcz = c.pcz
    # 64-bit indices and per-particle base pointers: int index arithmetic is compiled with
    # wrap-around semantics (-fwrapv), which costs a sign extension per access
    cdef Py_ssize_t k, i, j
    cdef const double* xi
    cdef const double* xj
    cdef const double* vi
    cdef const double* vj
    cdef const double* wi
    cdef const double* wj
    cdef const double* vdi
    cdef const double* vdj
    cdef const double* wdi
    cdef const double* wdj
    cdef double* fi
    cdef double* fj
    cdef double* ti
    cdef double* tj
    cdef double d0, d1, d2, dist2, dist, rsum, delta, rmin, m, n0, n1, n2, ai, aj
    cdef double vr0, vr1, vr2, vn, vnd, fn, imi, imj, meff, rate_h, rate_d, rp, rn
    cdef double f0, f1, f2, tq0, tq1, tq2
    cdef double q0, q1, q2, e0, e1, e2
    cdef double ftv[3]
    cdef double nrm[3]
    cdef double d[3]
    cdef double* hist
    for k in range(k0, k1):
        i = pi[k]
        j = pj[k]
        xi = x + 3 * i
        xj = x + 3 * j
        fi = f + 3 * i
        fj = f + 3 * j
        d0 = xi[0] - xj[0]
        d1 = xi[1] - xj[1]
        d2 = xi[2] - xj[2]
        if anyper:
            if img[3 * k] | img[3 * k + 1] | img[3 * k + 2]:
                d0 += img[3 * k] * L0
                d1 += img[3 * k + 1] * L1
                d2 += img[3 * k + 2] * L2
            else:
                # no image: what adding the zero shifts gives (a -0.0 becomes +0.0)
                d0 = d0 + 0.0
                d1 = d1 + 0.0
                d2 = d2 + 0.0
        if crec != NULL:
            crec[nc].r[0] = d0
            crec[nc].r[1] = d1
            crec[nc].r[2] = d2
        if S != 1:
            si = sp[i] * S + sp[j]
            prm = par + si * NPARAM
            tang = law[si * NLAW + L_TANGENTIAL] != TANG_NONE
            kn = prm[P_KN]
            gn = prm[P_GN]
            kt = prm[P_KT]
            gt = prm[P_GT]
            mus = prm[P_MUS]
            mud = prm[P_MUD]
            flo = prm[P_FLOOR]
        rsum = r[i] + r[j]
        dist2 = d0 * d0 + d1 * d1 + d2 * d2
        hist = phist + k * hstride
        if dist2 >= rsum * rsum:
            fn = 0.0
            if er > 0.0 and dist2 < (rsum + er) * (rsum + er):
                d[0] = d0
                d[1] = d1
                d[2] = d2
                fn = pair_edge(c, k, i, j, d, dist2, rsum, prm, hist, nrm)
            if hs == 3:         # sliding friction only: the spring
                hist[0] = 0.0
                hist[1] = 0.0
                hist[2] = 0.0
            else:
                for a in range(hs):
                    hist[a] = 0.0
            if fn == 0.0:
                if lit and crec == NULL:
                    pact[k] = 0
                nfar += 1
                continue
            for a in range(3):
                fi[a] += fn * nrm[a]
                fj[a] -= fn * nrm[a]
            if crec != NULL:
                crec_put(crec + nc, i, j, fn * nrm[0], fn * nrm[1], fn * nrm[2], img, k, pcz)
                nc += 1
            elif lit:
                fast_records(c, k, fn * nrm[0], fn * nrm[1], fn * nrm[2])
            continue
        dist = sqrt(dist2)
        delta = rsum - dist
        rmin = r[i] if r[i] < r[j] else r[j]
        if delta > maxov * rmin and c.error == 0:
            c.error = ERR_OVERLAP
            c.err_i = i
            c.err_j = j
            c.err_value = delta
        m = 1.0 / dist
        n0 = d0 * m
        n1 = d1 * m
        n2 = d2 * m
        ai = r[i] - 0.5 * delta
        aj = r[j] - 0.5 * delta
        vi = v + 3 * i
        vj = v + 3 * j
        wi = w + 3 * i
        wj = w + 3 * j
        # contact-point relative velocity (centres only without friction: w x n is normal to n)
        vr0 = vi[0] - vj[0]
        vr1 = vi[1] - vj[1]
        vr2 = vi[2] - vj[2]
        if tang:
            vr0 = vr0 - ai * (wi[1] * n2 - wi[2] * n1) \
                - aj * (wj[1] * n2 - wj[2] * n1)
            vr1 = vr1 - ai * (wi[2] * n0 - wi[0] * n2) \
                - aj * (wj[2] * n0 - wj[0] * n2)
            vr2 = vr2 - ai * (wi[0] * n1 - wi[1] * n0) \
                - aj * (wj[0] * n1 - wj[1] * n0)
        vn = vr0 * n0 + vr1 * n1 + vr2 * n2
        if pred:
            # the dashpot's normal velocity from the predicted centre velocities (the spins'
            # parts of the contact-point velocities are normal to n); the predicted
            # contact-point velocities only where a tangential dashpot reads them
            vdi = vd + 3 * i
            vdj = vd + 3 * j
            e0 = vdi[0] - vdj[0]
            e1 = vdi[1] - vdj[1]
            e2 = vdi[2] - vdj[2]
            vnd = e0 * n0 + e1 * n1 + e2 * n2
            if tang and gt != 0.0:
                wdi = wd + 3 * i
                wdj = wd + 3 * j
                e0 = e0 - ai * (wdi[1] * n2 - wdi[2] * n1) \
                    - aj * (wdj[1] * n2 - wdj[2] * n1)
                e1 = e1 - ai * (wdi[2] * n0 - wdi[0] * n2) \
                    - aj * (wdj[2] * n0 - wdj[0] * n2)
                e2 = e2 - ai * (wdi[0] * n1 - wdi[1] * n0) \
                    - aj * (wdj[0] * n1 - wdj[1] * n0)
            # 1/m* = 1/m_i + 1/m_j (fixed particles: infinite mass)
            imi = 0.0 if fixed[i] else im[i]
            imj = 0.0 if fixed[j] else im[j]
            imi = imi + imj
            rate_h = -vn
            rate_d = -vnd
        if delta <= 0.0:
            # within reach by the distance test but not overlapping (rounding): contact_force's
            # out-of-contact branch (history dropped; with the predictor, the window share)
            fn = 0.0
            if pred:
                meff = 1.0 / imi if imi > 0.0 else 1e300
                fn += normal_force(law + si * NLAW, prm, hist, c.lay, delta,
                                   rate_h, rate_d, r[i] * r[j] / rsum, meff, dt, NULL)
            if toff >= 0:
                for a in range(3):
                    hist[toff + a] = 0.0
            q0 = fn * n0
            q1 = fn * n1
            q2 = fn * n2
            if spin:
                q0 = q0 + 0.0
                q1 = q1 + 0.0
                q2 = q2 + 0.0
            fi[0] += q0
            fi[1] += q1
            fi[2] += q2
            fj[0] -= q0
            fj[1] -= q1
            fj[2] -= q2
            if crec != NULL:
                crec_put(crec + nc, i, j, q0, q1, q2, img, k, pcz)
                nc += 1
            elif lit:
                fast_records(c, k, q0, q1, q2)
            continue
        if pred:
            # laws.pxd normal_force, linear law, a contact whose window meets no edge
            rp = rate_d - hdt2 * kn * rate_h * imi
            rn = 2.0 * rp - rate_h
            if delta - dt * rate_h > 0.0 and delta + dt * rn > 0.0:
                fn = kn * delta + gn * rp
                if flo != 0.0 and fn < 0.0:
                    fn = 0.0
            else:
                meff = 1.0 / imi if imi > 0.0 else 1e300
                fn = normal_force(law + si * NLAW, prm, hist, c.lay, delta,
                                  rate_h, rate_d, r[i] * r[j] / rsum, meff, dt, NULL)
        else:
            fn = kn * delta + gn * (-vn)
            if flo != 0.0 and fn < 0.0:
                fn = 0.0
        if tang:
            # laws.pxd capped_spring (sliding friction), on locals
            if pred:
                slide_fast(hist + toff, n0, n1, n2, vr0, vr1, vr2, vn, True, e0, e1, e2, vnd,
                           kt, gt, mus, mud, fn, dt, ftv)
            else:
                slide_fast(hist + toff, n0, n1, n2, vr0, vr1, vr2, vn, False, 0.0, 0.0, 0.0,
                           0.0, kt, gt, mus, mud, fn, dt, ftv)
            f0 = ftv[0]
            f1 = ftv[1]
            f2 = ftv[2]
            # torque on i: -ai n x ft, on j: -aj n x ft
            ti = t + 3 * i
            tj = t + 3 * j
            tq0 = n1 * f2 - n2 * f1
            tq1 = n2 * f0 - n0 * f2
            tq2 = n0 * f1 - n1 * f0
            q0 = fn * n0 + f0
            q1 = fn * n1 + f1
            q2 = fn * n2 + f2
            fi[0] += q0
            fi[1] += q1
            fi[2] += q2
            fj[0] -= q0
            fj[1] -= q1
            fj[2] -= q2
            ti[0] += -ai * tq0
            ti[1] += -ai * tq1
            ti[2] += -ai * tq2
            tj[0] += -aj * tq0
            tj[1] += -aj * tq1
            tj[2] += -aj * tq2
        else:
            q0 = fn * n0
            q1 = fn * n1
            q2 = fn * n2
            if spin:
                # the generic path adds the (zero) tangential force of a frictionless pair
                q0 = q0 + 0.0
                q1 = q1 + 0.0
                q2 = q2 + 0.0
            fi[0] += q0
            fi[1] += q1
            fi[2] += q2
            fj[0] -= q0
            fj[1] -= q1
            fj[2] -= q2
        if crec != NULL:
            crec_put(crec + nc, i, j, q0, q1, q2, img, k, pcz)
            nc += 1
        elif lit:
            fast_records(c, k, q0, q1, q2)
    c.pcn = nc
    return nfar


cdef inline void walls_fast(Ctx* c, double* f, double* t, int Q, double* wf,
                            double* wt) noexcept nogil:
    """Every wall candidate of a `fast_ok` scene, scattered into f, t and the walls' force
    and torque (serial): wall_one + contact_force with the law inline, operation for
    operation. A candidate out of contact whose step window may reach into it (dashpot
    predictor) goes through wall_one."""
    cdef const double* x = c.x
    cdef const double* v = c.v
    cdef const double* w = c.w
    cdef const double* r = c.r
    cdef const int* sp = c.sp
    cdef const int* qp = c.qp
    cdef const int* qw = c.qw
    cdef const int* qs = c.qs
    cdef const int* wsp = c.wsp
    cdef const double* par = c.par
    cdef const int* law = c.law
    cdef int hs = c.hs, toff = c.lay[H_TAN], S = c.S, pred = c.pred, qstride = c.qstride
    cdef double ftv[3]
    cdef double dt = c.dt, maxov = c.maxov, er = c.edge_reach
    cdef Py_ssize_t q, p, k
    cdef int a, lid
    cdef const double* prm
    cdef const double* R
    cdef const double* wp
    cdef const double* xp
    cdef const double* vp
    cdef const double* wq
    cdef const double* wv
    cdef double* hist
    cdef double d[3]
    cdef double xl[3]
    cdef double nl[3]
    cdef double cpl[3]
    cdef double buf[9]
    cdef double dist, delta, rp, wgt, ai, n0, n1, n2, rc0, rc1, rc2, vw0, vw1, vw2
    cdef double tp0, tp1, tp2, vr0, vr1, vr2, e0, e1, e2, vn, vnd, fn, imi, meff, kn, gn
    cdef double kt, gt, mus, mud, rate_h, rate_d, rp2, rn, f0, f1, f2
    cdef double q0, q1, q2, tq0, tq1, tq2
    cdef bint lit = c.qfl != NULL       # light records (fast_ok admits no full ones)
    for q in range(Q):
        p = qp[q]
        k = qw[q]
        rp = r[p]
        wgt = 1.0
        hist = c.qhist + q * qstride
        lid = sp[p] * S + wsp[k]
        prm = par + lid * NPARAM
        R = c.wrot + 9 * k
        wp = c.wpos + 3 * k
        xp = x + 3 * p
        d[0] = xp[0] - wp[0]
        d[1] = xp[1] - wp[1]
        d[2] = xp[2] - wp[2]
        matTvec3(R, d, xl)
        dist = wall_contact(c.wtype[k], c.wdp + c.wdp_off[k], c.wip + c.wip_off[k], qs[q], xl,
                            nl, cpl, &wgt)
        delta = rp - dist
        if delta <= -0.0:       # -P_RANGE, 0 in a fast_ok scene
            if er > 0.0 and delta > -rp:
                # the predictor's edge window: the generic kernel
                if wall_one(c, <int>q, buf):
                    for a in range(3):
                        f[3 * p + a] += buf[a]
                        t[3 * p + a] += buf[3 + a]
                        wf[3 * k + a] -= buf[a]
                        wt[3 * k + a] += buf[6 + a]
                continue
            if hs == 3:
                hist[0] = 0.0
                hist[1] = 0.0
                hist[2] = 0.0
            else:
                for a in range(hs):
                    hist[a] = 0.0
            if lit:
                c.qact[q] = 0
            continue
        if delta > maxov * rp and c.error == 0:
            c.error = ERR_OVERLAP
            c.err_i = <int>p
            c.err_j = <int>(-k - 1)
            c.err_value = delta
        # n = R nl (matvec3)
        n0 = R[0] * nl[0] + R[1] * nl[1] + R[2] * nl[2]
        n1 = R[3] * nl[0] + R[4] * nl[1] + R[5] * nl[2]
        n2 = R[6] * nl[0] + R[7] * nl[1] + R[8] * nl[2]
        ai = rp - 0.5 * delta
        # wall velocity at the contact point: origin velocity + w_wall x (contact - origin)
        rc0 = xp[0] - ai * n0 - wp[0]
        rc1 = xp[1] - ai * n1 - wp[1]
        rc2 = xp[2] - ai * n2 - wp[2]
        wq = c.wang + 3 * k
        wv = c.wvel + 3 * k
        vw0 = wq[1] * rc2 - wq[2] * rc1
        vw1 = wq[2] * rc0 - wq[0] * rc2
        vw2 = wq[0] * rc1 - wq[1] * rc0
        vp = w + 3 * p
        tp0 = vp[1] * n2 - vp[2] * n1
        tp1 = vp[2] * n0 - vp[0] * n2
        tp2 = vp[0] * n1 - vp[1] * n0
        vp = v + 3 * p
        vr0 = vp[0] - ai * tp0 - wv[0] - vw0
        vr1 = vp[1] - ai * tp1 - wv[1] - vw1
        vr2 = vp[2] - ai * tp2 - wv[2] - vw2
        kn = prm[P_KN]
        gn = prm[P_GN]
        vn = vr0 * n0 + vr1 * n1 + vr2 * n2
        if pred:
            vp = c.wd + 3 * p
            tp0 = vp[1] * n2 - vp[2] * n1
            tp1 = vp[2] * n0 - vp[0] * n2
            tp2 = vp[0] * n1 - vp[1] * n0
            vp = c.vd + 3 * p
            e0 = vp[0] - ai * tp0 - wv[0] - vw0
            e1 = vp[1] - ai * tp1 - wv[1] - vw1
            e2 = vp[2] - ai * tp2 - wv[2] - vw2
            vnd = e0 * n0 + e1 * n1 + e2 * n2
            imi = 0.0 if c.fixed[p] else c.im[p]
            meff = 1.0 / imi if imi > 0.0 else 1e300
            rate_h = -vn
            rate_d = -vnd
            # laws.pxd normal_force, linear law, a contact whose window meets no edge
            rp2 = rate_d - 0.5 * dt * dt * kn * rate_h / meff
            rn = 2.0 * rp2 - rate_h
            if delta - dt * rate_h > 0.0 and delta + dt * rn > 0.0:
                fn = kn * delta + gn * rp2
                if prm[P_FLOOR] != 0.0 and fn < 0.0:
                    fn = 0.0
            else:
                fn = normal_force(law + lid * NLAW, prm, hist, c.lay, delta, rate_h, rate_d,
                                  rp, meff, dt, NULL)
        else:
            e0 = vr0
            e1 = vr1
            e2 = vr2
            vnd = vn
            fn = kn * delta + gn * (-vnd)
            if prm[P_FLOOR] != 0.0 and fn < 0.0:
                fn = 0.0
        f0 = 0.0
        f1 = 0.0
        f2 = 0.0
        if law[lid * NLAW + L_TANGENTIAL] != TANG_NONE:
            kt = prm[P_KT]
            gt = prm[P_GT]
            mus = prm[P_MUS]
            mud = prm[P_MUD]
            slide_fast(hist + toff, n0, n1, n2, vr0, vr1, vr2, vn, True, e0, e1, e2, vnd, kt, gt,
                       mus, mud, fn, dt, ftv)
            f0 = ftv[0]
            f1 = ftv[1]
            f2 = ftv[2]
        if wgt != 1.0:
            # a sub-element carrying a share of a distributed contact
            fn *= wgt
            f0 *= wgt
            f1 *= wgt
            f2 *= wgt
        # torque on the particle -ai n x ft; on the wall about its origin -(rc x F)
        tq0 = n1 * f2 - n2 * f1
        tq1 = n2 * f0 - n0 * f2
        tq2 = n0 * f1 - n1 * f0
        q0 = fn * n0 + f0
        q1 = fn * n1 + f1
        q2 = fn * n2 + f2
        f[3 * p] += q0
        f[3 * p + 1] += q1
        f[3 * p + 2] += q2
        t[3 * p] += -ai * tq0 + 0.0
        t[3 * p + 1] += -ai * tq1 + 0.0
        t[3 * p + 2] += -ai * tq2 + 0.0
        wf[3 * k] -= q0
        wf[3 * k + 1] -= q1
        wf[3 * k + 2] -= q2
        wt[3 * k] += -((rc1 * q2 - rc2 * q1) + 0.0)
        wt[3 * k + 1] += -((rc2 * q0 - rc0 * q2) + 0.0)
        wt[3 * k + 2] += -((rc0 * q1 - rc1 * q0) + 0.0)
        if lit:
            c.qact[q] = 1
            c.qfl[6 * q] = q0
            c.qfl[6 * q + 1] = q1
            c.qfl[6 * q + 2] = q2
            c.qfl[6 * q + 3] = xp[0] - ai * n0
            c.qfl[6 * q + 4] = xp[1] - ai * n1
            c.qfl[6 * q + 5] = xp[2] - ai * n2


cdef inline int wall_one(Ctx* c, int q, double* out) noexcept nogil:
    """One wall candidate: 0 if not interacting (out zeroed), else 1 with out = force on the
    particle (3), torque on the particle (3), torque on the wall about its origin (3)."""
    cdef int p = c.qp[q], k = c.qw[q], sub = c.qs[q], a, si
    cdef double xl[3]
    cdef double d[3]
    cdef double nl[3]
    cdef double cpl[3]
    cdef double nrm[3]
    cdef double vw[3]
    cdef double rc[3]
    cdef double vrel[3]
    cdef double wrel[3]
    cdef double vreld[3]
    cdef double wreld[3]
    cdef double ft[3]
    cdef double trt[3]
    cdef double tmp[3]
    cdef double fvec[3]
    cdef double dist, delta, ai, fn, imi, meff, rp = c.r[p], wgt = 1.0
    cdef double* hist = c.qhist + q * c.qstride
    cdef const double* prm
    cdef double* rec = NULL
    cdef const double* R = c.wrot + 9 * k
    cdef const double* wp = c.wpos + 3 * k
    si = c.sp[p]
    prm = c.par + (si * c.S + c.wsp[k]) * NPARAM
    for a in range(3):
        d[a] = c.x[3 * p + a] - wp[a]
    matTvec3(R, d, xl)
    dist = wall_contact(c.wtype[k], c.wdp + c.wdp_off[k], c.wip + c.wip_off[k], sub, xl,
                        nl, cpl, &wgt)
    delta = rp - dist
    if delta <= -prm[P_RANGE]:
        fn = 0.0
        if c.edge_reach > 0.0 and delta > -rp:
            # laws (issue 4): out of contact, but the contact may have ended within the first
            # half of the step window: its share of the normal impulse (laws.pxd
            # normal_force), from the relative normal velocity in the wall frame (the contact
            # point's velocity on the moving or turning wall)
            matvec3(R, nl, nrm)
            ai = rp - 0.5 * delta
            for a in range(3):
                rc[a] = c.x[3 * p + a] - ai * nrm[a] - wp[a]
            cross3(c.wang + 3 * k, rc, vw)
            imi = 0.0
            for a in range(3):
                imi += (c.v[3 * p + a] - c.wvel[3 * k + a] - vw[a]) * nrm[a]
            fn = normal_force(c.law + (si * c.S + c.wsp[k]) * NLAW, prm, hist, c.lay, delta,
                              -imi, -imi, rp, 1.0 / c.im[p] if (c.im[p] > 0.0 and not c.fixed[p]) else 1e300,
                              c.dt, NULL) * wgt
        for a in range(c.hs):
            hist[a] = 0.0
        if fn == 0.0:
            if c.record:
                c.qact[q] = 0
            if c.rows:
                for a in range(9):
                    out[a] = 0.0
            return 0
        for a in range(3):
            fvec[a] = fn * nrm[a]
            out[a] = fvec[a]
            out[3 + a] = 0.0
        cross3(rc, fvec, tmp)
        for a in range(3):
            out[6 + a] = -tmp[a]
        if c.record:
            c.qact[q] = 1
            if c.record & CG_REC_FULL:
                edge_full_record(c.qrec + q * NREC, c.qgeo + 7 * q, fn, nrm, c.x + 3 * p, ai,
                                 delta)
            if c.qfl != NULL:
                for a in range(3):
                    c.qfl[6 * q + a] = out[a]
                    c.qfl[6 * q + 3 + a] = c.x[3 * p + a] - ai * nrm[a]
        return 1
    if delta > c.maxov * rp and c.error == 0:
        c.error = ERR_OVERLAP
        c.err_i = p
        c.err_j = -k - 1
        c.err_value = delta
    matvec3(R, nl, nrm)
    ai = rp - 0.5 * delta
    # wall velocity at the contact point (contact point = centre - ai n): the origin velocity
    # (pivot velocity + w x (origin - pivot), kept by _move_walls) + w x (contact - origin)
    for a in range(3):
        rc[a] = c.x[3 * p + a] - ai * nrm[a] - wp[a]
    cross3(c.wang + 3 * k, rc, vw)
    cross3(c.w + 3 * p, nrm, tmp)
    for a in range(3):
        vrel[a] = c.v[3 * p + a] - ai * tmp[a] - c.wvel[3 * k + a] - vw[a]
        wrel[a] = c.w[3 * p + a] - c.wang[3 * k + a]
    if c.pred:
        cross3(c.wd + 3 * p, nrm, tmp)
        for a in range(3):
            vreld[a] = c.vd[3 * p + a] - ai * tmp[a] - c.wvel[3 * k + a] - vw[a]
            wreld[a] = c.wd[3 * p + a] - c.wang[3 * k + a]
    else:
        for a in range(3):
            vreld[a] = vrel[a]
            wreld[a] = wrel[a]
    imi = 0.0 if c.fixed[p] else c.im[p]
    meff = 1.0 / imi if imi > 0.0 else 1e300
    if c.record & CG_REC_FULL:
        rec = c.qrec + q * NREC
    fn = contact_force(c.law + (si * c.S + c.wsp[k]) * NLAW, prm, hist, c.lay, nrm, delta,
                       vrel, wrel, vreld, wreld, rp, meff, c.dt, ft, trt, rec)
    if wgt != 1.0:
        # a sub-element carrying a share of a distributed contact (the ring of an axisymmetric
        # wall around a particle on its axis): its force, torque and records scale by the share
        fn *= wgt
        for a in range(3):
            ft[a] *= wgt
            trt[a] *= wgt
        if rec != NULL:
            rec[R_FN] *= wgt
            rec[R_FT] *= wgt
            rec[R_FT + 1] *= wgt
            rec[R_FT + 2] *= wgt
            rec[R_EEL] *= wgt
    cross3(nrm, ft, tmp)
    for a in range(3):
        fvec[a] = fn * nrm[a] + ft[a]
        out[a] = fvec[a]
        out[3 + a] = -ai * tmp[a] + trt[a]
    cross3(rc, fvec, tmp)
    for a in range(3):
        out[6 + a] = -(tmp[a] + trt[a])
    if c.record:
        c.qact[q] = 1
        if c.record & CG_REC_FULL:
            for a in range(3):
                c.qgeo[7 * q + a] = nrm[a]
                c.qgeo[7 * q + 3 + a] = c.x[3 * p + a] - ai * nrm[a]
            c.qgeo[7 * q + 6] = delta
        if c.qfl != NULL:
            for a in range(3):
                c.qfl[6 * q + a] = out[a]
                c.qfl[6 * q + 3 + a] = c.x[3 * p + a] - ai * nrm[a]
    return 1


cdef inline void wall_handover(Ctx* c, int Q) noexcept nogil:
    """Carry contact history between sub-elements of one wall (serial, once per step, at the
    positions of the coming force pass). The candidates of one particle and one wall are
    contiguous in the list (sorted by key). A candidate with history (it was in contact at the
    last force pass) that no longer reports a contact hands its history to the candidate of
    the same group that now reports the closest contact and has none (it starts a contact):
    a particle sliding from one triangle of a mesh (or piece of a union) to its neighbour keeps
    its tangential spring, rolling and torsion history."""
    cdef int g0 = 0, g1, q, b, best, a, p, k, wt, hs = c.hs
    cdef double xl[3]
    cdef double d[3]
    cdef double nl[3]
    cdef double cpl[3]
    cdef double dist, reach, dbest
    cdef double* h
    cdef double* hb
    cdef const double* prm
    cdef int have_x
    while g0 < Q:
        p = c.qp[g0]
        k = c.qw[g0]
        g1 = g0 + 1
        while g1 < Q and c.qp[g1] == p and c.qw[g1] == k:
            g1 += 1
        wt = c.wtype[k]
        if g1 - g0 >= 2 and (wt == WALL_MESH or wt == WALL_UNION):
            have_x = 0
            prm = c.par + (c.sp[p] * c.S + c.wsp[k]) * NPARAM
            reach = c.r[p] + prm[P_RANGE]
            for q in range(g0, g1):
                h = c.qhist + q * c.qstride
                if not _nonzero(h, hs):
                    continue
                if not have_x:
                    for a in range(3):
                        d[a] = c.x[3 * p + a] - c.wpos[3 * k + a]
                    matTvec3(c.wrot + 9 * k, d, xl)
                    have_x = 1
                dist = wall_distance(wt, c.wdp + c.wdp_off[k], c.wip + c.wip_off[k], c.qs[q],
                                     xl, nl, cpl)
                if dist < reach:
                    continue                       # still in contact: keeps its history
                best = -1
                dbest = reach
                for b in range(g0, g1):
                    hb = c.qhist + b * c.qstride
                    if b == q or _nonzero(hb, hs):
                        continue
                    dist = wall_distance(wt, c.wdp + c.wdp_off[k], c.wip + c.wip_off[k],
                                         c.qs[b], xl, nl, cpl)
                    if dist < dbest:
                        dbest = dist
                        best = b
                if best >= 0:
                    hb = c.qhist + best * c.qstride
                    for a in range(hs):
                        hb[a] = h[a]
                        h[a] = 0.0
        g0 = g1


cdef inline int _nonzero(const double* h, int n) noexcept nogil:
    cdef int a
    for a in range(n):
        if h[a] != 0.0:
            return 1
    return 0


def wall_distance_many(int wtype, double[::1] dp, int[::1] ip, int sub, double[:, ::1] x):
    """Signed distance, normal and closest point of points x (m,3) in a wall's body frame."""
    cdef Py_ssize_t m = x.shape[0], k
    d = np.zeros(m)
    nrm = np.zeros((m, 3))
    cp = np.zeros((m, 3))
    cdef double[::1] vd = d
    cdef double[:, ::1] vn = nrm, vc = cp
    with nogil:
        for k in range(m):
            vd[k] = wall_distance(wtype, &dp[0], &ip[0], sub, &x[k, 0], &vn[k, 0], &vc[k, 0])
    return d, nrm, cp


# --------------------------------------------------------------------------------------------
# Threaded rebuild helpers (Engine.rebuild and what it calls, threads >= 1). Work is cut into
# runs of the serial order, each into its own buffer, concatenated in run order, so the lists
# are the serial ones whatever the thread count.

cdef enum:
    RB_ITEMS = 8        # runs per thread (dynamic schedule)
    RB_MIN = 2048       # fewest particles per run


cdef struct WallScanView:
    const double* x
    const double* rint
    const double* wpos
    const double* wrot
    const int* wtype
    const int* wdo
    const int* wio
    const double* wdp
    const int* wip
    double skin
    int nw


cdef struct WScan:
    int* p
    int* w
    int* s
    int n
    int cap
    int maxsub
    int err


cdef WScan* calloc_wscan(int n) noexcept nogil:
    cdef WScan* b = <WScan*> malloc(max(n, 1) * sizeof(WScan))
    cdef int k
    if b == NULL:
        return NULL
    for k in range(n):
        b[k].p = NULL
        b[k].w = NULL
        b[k].s = NULL
        b[k].n = 0
        b[k].cap = 0
        b[k].maxsub = -1
        b[k].err = 0
    return b


cdef int wscan_reserve(WScan* b, int extra) noexcept nogil:
    cdef int cap = b.cap
    cdef int* np_
    cdef int* nw_
    cdef int* ns_
    if b.n + extra <= cap:
        return 0
    if cap < 64:
        cap = 64
    while cap < b.n + extra:
        cap *= 2
    np_ = <int*> realloc(b.p, cap * sizeof(int))
    if np_ == NULL:
        b.err = 1
        return -1
    b.p = np_
    nw_ = <int*> realloc(b.w, cap * sizeof(int))
    if nw_ == NULL:
        b.err = 1
        return -1
    b.w = nw_
    ns_ = <int*> realloc(b.s, cap * sizeof(int))
    if ns_ == NULL:
        b.err = 1
        return -1
    b.s = ns_
    b.cap = cap
    return 0


cdef void wall_scan_range(const WallScanView* v, const int* perm, int t0, int t1,
                          WScan* shared, int guess) noexcept nogil:
    # Engine._wall_scan for perm[t0..t1) into the buffer (grown as needed), through a copy of
    # its header on this thread's stack (the runs' headers share cache lines)
    cdef WScan ws = shared[0]
    wall_scan_local(v, perm, t0, t1, &ws, guess)
    shared[0] = ws


cdef void wall_scan_local(const WallScanView* v, const int* perm, int t0, int t1, WScan* b,
                          int guess) noexcept nogil:
    cdef int t, p, k, m, a, bb, s, nw = v.nw
    cdef const double* dp
    cdef int subs[256]
    cdef double xl[3]
    cdef double d[3]
    cdef double reach
    if wscan_reserve(b, guess) != 0:
        return
    for t in range(t0, t1):
        if b.n + 256 * nw > b.cap and wscan_reserve(b, 256 * nw) != 0:
            return
        p = perm[t]
        reach = v.rint[p] + v.skin
        for k in range(nw):
            for a in range(3):
                d[a] = v.x[3 * p + a] - v.wpos[3 * k + a]
            matTvec3(v.wrot + 9 * k, d, xl)
            if v.wtype[k] == WALL_PLANE:
                # (wall_candidates' plane test, inline: the same expression)
                dp = v.wdp + v.wdo[k]
                subs[0] = 0
                m = (dp[0] * xl[0] + dp[1] * xl[1] + dp[2] * xl[2] - dp[3]) < reach
            else:
                m = wall_candidates(v.wtype[k], v.wdp + v.wdo[k], v.wip + v.wio[k], xl, reach,
                                    subs, 256)
            for a in range(1, m):
                s = subs[a]
                bb = a - 1
                while bb >= 0 and subs[bb] > s:
                    subs[bb + 1] = subs[bb]
                    bb -= 1
                subs[bb + 1] = s
            for a in range(m):
                b.p[b.n] = p
                b.w[b.n] = k
                b.s[b.n] = subs[a]
                if subs[a] > b.maxsub:
                    b.maxsub = subs[a]
                b.n += 1


cdef void wscan_concat(WScan* bufs, const int* offs, int nit, int[::1] qp, int[::1] qw,
                       int[::1] qs, int nth):
    cdef int it, off, m
    cdef int* pp = &qp[0]
    cdef int* pw = &qw[0]
    cdef int* ps = &qs[0]
    with nogil:
        for it in prange(nit, schedule="dynamic", chunksize=1, num_threads=nth):
            off = offs[it]
            m = bufs[it].n
            if m > 0:
                memcpy(pp + off, bufs[it].p, m * sizeof(int))
                memcpy(pw + off, bufs[it].w, m * sizeof(int))
                memcpy(ps + off, bufs[it].s, m * sizeof(int))


# ---- _set_pairs in threaded mode: orientation, order by (i, j), history merge


cdef int orient_threaded(const int* ai, const int* aj, const signed char* aim, int P, int n,
                         int nloc, const long long* pid, int* oi, int* oj, signed char* oim,
                         long long* ok, int nth) noexcept:
    # _set_pairs' orientation loop in runs: count the kept pairs of each run, then write each
    # run at its offset (the serial list). Returns the count, -1 for an index out of range.
    cdef int nit = min(RB_ITEMS * nth, max(1, P // RB_MIN)), it, tot = 0, bad = 0
    cdef int* offs = <int*> malloc((nit + 1) * sizeof(int))
    cdef int* flags = <int*> malloc((nit + 1) * sizeof(int))
    if offs == NULL or flags == NULL:
        free(offs)
        free(flags)
        return -1
    with nogil:
        for it in prange(nit, schedule="dynamic", chunksize=1, num_threads=nth):
            offs[it] = orient_range(ai, aj, aim, (<long long> P * it) // nit,
                                    (<long long> P * (it + 1)) // nit, n, nloc, pid, NULL, NULL,
                                    NULL, NULL, &flags[it])
        for it in range(nit):
            if flags[it]:
                bad = 1
            tot = tot + offs[it]
            offs[it] = tot - offs[it]
        if not bad:
            for it in prange(nit, schedule="dynamic", chunksize=1, num_threads=nth):
                orient_range(ai, aj, aim, (<long long> P * it) // nit,
                             (<long long> P * (it + 1)) // nit, n, nloc, pid, oi + offs[it],
                             oj + offs[it], oim + 3 * offs[it], ok + offs[it], &flags[it])
    free(offs)
    free(flags)
    return -1 if bad else tot


cdef int orient_range(const int* ai, const int* aj, const signed char* aim, int k0, int k1,
                      int n, int nloc, const long long* pid, int* oi, int* oj, signed char* oim,
                      long long* ok, int* bad) noexcept nogil:
    # pairs k0..k1 oriented by id into oi.. (or only counted when oi is NULL); bad[0] = 1 if
    # an index is out of range
    cdef int k, x, y, c = 0
    cdef long long a, b
    cdef signed char sgn
    bad[0] = 0
    for k in range(k0, k1):
        x = ai[k]
        y = aj[k]
        if x < 0 or x >= n or y < 0 or y >= n:
            bad[0] = 1
            return c
        if x >= nloc and y >= nloc:
            continue
        if oi != NULL:
            a = pid[x]
            b = pid[y]
            sgn = 1
            if a > b:
                x, y = y, x
                a, b = b, a
                sgn = -1
            oi[c] = x
            oj[c] = y
            oim[3 * c] = sgn * aim[3 * k]
            oim[3 * c + 1] = sgn * aim[3 * k + 1]
            oim[3 * c + 2] = sgn * aim[3 * k + 2]
            ok[c] = (a << 32) | b
        c += 1
    return c


cdef void sort_pairs_threaded(const int* oi, const int* oj, const signed char* oim,
                              const long long* ok, int P, int n, int* pi, int* pj,
                              signed char* pim, long long* pk, int nth):
    # The pairs in (i, j) order, stable (the order of Engine._pair_order): each of nth runs
    # counts its pairs per i; a run's pairs of one i go after those of the runs before it; then
    # each i's pairs (a few) are put in j order by a stable insertion sort.
    cdef int nt = nth, t, i, acc = 0, v
    cnt = np.zeros((nt, n + 1), np.int32)
    start = np.empty(n + 1, np.int32)
    cdef int[:, ::1] vc = cnt
    cdef int[::1] vs = start
    with nogil:
        for t in prange(nt, schedule="static", chunksize=1, num_threads=nth):
            count_i(oi, (<long long> P * t) // nt, (<long long> P * (t + 1)) // nt, &vc[t, 0])
        for i in range(n):
            vs[i] = acc
            for t in range(nt):
                v = vc[t, i]
                vc[t, i] = acc
                acc = acc + v
        vs[n] = acc
        for t in prange(nt, schedule="static", chunksize=1, num_threads=nth):
            scatter_i(oi, oj, oim, ok, (<long long> P * t) // nt,
                      (<long long> P * (t + 1)) // nt, &vc[t, 0], pi, pj, pim, pk)
        for t in prange(RB_ITEMS * nt, schedule="dynamic", chunksize=1, num_threads=nth):
            sort_j(&vs[0], (<long long> n * t) // (RB_ITEMS * nt),
                   (<long long> n * (t + 1)) // (RB_ITEMS * nt), pj, pim, pk)


cdef void count_i(const int* oi, int k0, int k1, int* c) noexcept nogil:
    cdef int k
    for k in range(k0, k1):
        c[oi[k]] += 1


cdef void scatter_i(const int* oi, const int* oj, const signed char* oim, const long long* ok,
                    int k0, int k1, int* off, int* pi, int* pj, signed char* pim,
                    long long* pk) noexcept nogil:
    cdef int k, d
    for k in range(k0, k1):
        d = off[oi[k]]
        off[oi[k]] = d + 1
        pi[d] = oi[k]
        pj[d] = oj[k]
        pim[3 * d] = oim[3 * k]
        pim[3 * d + 1] = oim[3 * k + 1]
        pim[3 * d + 2] = oim[3 * k + 2]
        pk[d] = ok[k]


cdef void sort_j(const int* start, int i0, int i1, int* pj, signed char* pim,
                 long long* pk) noexcept nogil:
    # stable insertion sort by j of the pairs of each i in [i0, i1) (i is equal within)
    cdef int i, a, b, e, jv
    cdef long long kv
    cdef signed char m0, m1, m2
    for i in range(i0, i1):
        e = start[i + 1]
        for a in range(start[i] + 1, e):
            jv = pj[a]
            if pj[a - 1] <= jv:
                continue
            kv = pk[a]
            m0 = pim[3 * a]
            m1 = pim[3 * a + 1]
            m2 = pim[3 * a + 2]
            b = a - 1
            while b >= start[i] and pj[b] > jv:
                pj[b + 1] = pj[b]
                pk[b + 1] = pk[b]
                pim[3 * b + 3] = pim[3 * b]
                pim[3 * b + 4] = pim[3 * b + 1]
                pim[3 * b + 5] = pim[3 * b + 2]
                b -= 1
            pj[b + 1] = jv
            pk[b + 1] = kv
            pim[3 * b + 3] = m0
            pim[3 * b + 4] = m1
            pim[3 * b + 5] = m2


cdef int merge_pairs_threaded(const int* opi, const int* opj, const long long* okey,
                              const double* oh, int ostride, int P0, const int* operm,
                              const int* npi, const int* npj, const long long* nkey, double* nh,
                              int nstride, int P, int hs, int nth) noexcept:
    # Engine._merge_pairs in runs of the new list, each starting at its first pair's lower
    # bound in the old list (the first old row of equal (i, j), as the serial merge)
    cdef int nit = min(RB_ITEMS * nth, max(1, P // RB_MIN)), it, bad = 0
    cdef int* res = <int*> malloc(nit * sizeof(int))
    if res == NULL:
        return -1
    with nogil:
        for it in prange(nit, schedule="dynamic", chunksize=1, num_threads=nth):
            res[it] = merge_range(opi, opj, okey, oh, ostride, P0, operm, npi, npj, nkey, nh,
                                  nstride, (<long long> P * it) // nit,
                                  (<long long> P * (it + 1)) // nit, hs)
        for it in range(nit):
            if res[it] != 0:
                bad = 1
    free(res)
    return -1 if bad else 0


cdef inline long long old_key(const int* opi, const int* opj, const int* operm,
                              int a) noexcept nogil:
    cdef int c = operm[a] if operm != NULL else a
    return (<long long> opi[c] << 32) | opj[c]


cdef int merge_range(const int* opi, const int* opj, const long long* okey, const double* oh,
                     int ostride, int P0, const int* operm, const int* npi, const int* npj,
                     const long long* nkey, double* nh, int nstride, int b0, int b1,
                     int hs) noexcept nogil:
    cdef int lo = 0, hi = P0, mid, a, b, c = 0, r
    cdef long long ka = 0, kb
    if b0 >= b1:
        return 0
    kb = (<long long> npi[b0] << 32) | npj[b0]
    while lo < hi:
        mid = (lo + hi) // 2
        if old_key(opi, opj, operm, mid) < kb:
            lo = mid + 1
        else:
            hi = mid
    a = lo
    if a < P0:
        c = operm[a] if operm != NULL else a
        ka = (<long long> opi[c] << 32) | opj[c]
    for b in range(b0, b1):
        kb = (<long long> npi[b] << 32) | npj[b]
        while a < P0 and ka < kb:
            a += 1
            if a < P0:
                c = operm[a] if operm != NULL else a
                ka = (<long long> opi[c] << 32) | opj[c]
        if a >= P0:
            break
        if ka == kb:
            if okey[c] != nkey[b]:
                return -1
            for r in range(hs):
                nh[b * nstride + r] = oh[c * ostride + r]
    return 0


# ---- _ensure_threads in parallel (from 2 RB_MIN particles)

cdef extern from *:
    """
    static inline void pydpm_or_u8(unsigned char *p, unsigned char b)
    {
    #if defined(__GNUC__)
        __atomic_fetch_or(p, b, __ATOMIC_RELAXED);
    #elif defined(_OPENMP)
        #pragma omp atomic
        *p |= b;
    #else
        *p |= b;
    #endif
    }
    """
    void pydpm_or_u8(unsigned char* p, unsigned char b) noexcept nogil


cdef void touch_chunk(const int* pi, const int* pj, Py_ssize_t k0, Py_ssize_t k1,
                      unsigned char bit, unsigned char* tm) noexcept nogil:
    # the chunk's bit on both particles of its pairs (atomic: chunks share particles); a
    # particle's bit already set is not written again (most are: the list follows i)
    cdef Py_ssize_t k
    cdef int a, b, last = -1
    for k in range(k0, k1):
        a = pi[k]
        b = pj[k]
        if a != last:
            if not (tm[a] & bit):
                pydpm_or_u8(&tm[a], bit)
            last = a
        if not (tm[b] & bit):
            pydpm_or_u8(&tm[b], bit)


def _phase_collides(int mask):
    """(tests) two_in_phase for a touch mask: 1 if the chunks whose bits are set in mask
    include two runs or two separators (then the phased fast path cannot scatter them)."""
    return two_in_phase(<unsigned char>mask)


def _pair_runs():
    """(tests) the phased fast path's layout: (FAST_CHUNKS, PAIR_RUNS, RUN_LEN)."""
    return FAST_CHUNKS, PAIR_RUNS, RUN_LEN


cdef inline unsigned char run_mask(int r) noexcept nogil:
    # the bits of run r's chunks (its separator excluded)
    return <unsigned char>(((1 << (RUN_LEN - 1)) - 1) << (r * RUN_LEN))


cdef inline int two_in_phase(unsigned char m) noexcept nogil:
    # 1 if two runs or two separator chunks touch the particle (the phases would collide)
    cdef int r, runs = 0, seps = 0
    for r in range(PAIR_RUNS):
        runs += (m & run_mask(r)) != 0
        seps += (m >> (r * RUN_LEN + RUN_LEN - 1)) & 1
    return 1 if (runs > 1 or seps > 1) else 0
