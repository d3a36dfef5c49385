# cython: language_level=3
"""The interface between the engine's run loop and compiled runtime coarse-graining.

A hook is a C function ``fn(state, view)`` with an opaque state pointer (owned by a
``pydpm._ext.cg.Accumulator``). The engine calls it from its compiled step loop, without the
GIL, after every ``every``-th completed step (``step % every == 0``), with a view of the state
after that step: particle positions, velocities and radii, and, if the hook asked for contacts,
the light contact records of that step's force pass (``record & CG_REC_LIGHT``): for every
candidate pair its active flag and the force on ``i`` (3 doubles), for every wall candidate its
active flag, the force on the particle and the contact point (6 doubles).

A hook that coarse-grains contact stress on a 1D grid of axis ``dz`` can ask for per-particle
pair sums instead of pair records (``record & CG_REC_PSUM``; after every pair loop, serial or
threaded, fast or generic, from its light records or the fast loop's compact records:
pairsum.h ``pydpm_psum_light``, ``pydpm_psum_crec``): for every
interacting pair (i, j) with force f on i and branch vector
r = x_i - x_j, T = f (x) r / r_dz (9 doubles, T[3a + b] = f_a r_b / r_dz) is subtracted from
row i and added to row j of ``psum`` (n, 10: 9 values and a zero pad; or n, 18 if the hook asks
for fabric too: then 10 .. 16 hold the sums over both particles' contacts of n (x) n, xx xy xz
yy yz zz with n = r / |r|, and the contact count, 17 a zero pad). The columns T[3a + dz] (f_a
itself) hold, for every particle, minus its total pair force (made from the forces after the
pair loop, so they cover every pair); the other six columns are summed per pair (serial
engines: in list order; threaded ones: two fixed halves of the list, the same for any count),
except for pairs with |r_dz| < ``tol`` (the division would cost precision): these are listed in
``pdir`` (nd, 11) as x_i[dz], x_i[dz] - r_dz, f (x) r with the columns dz zero. Wall candidates
get light records as above. If the axis dz is periodic, a pair whose image crosses the period
along dz (image s = +-1) is summed into the rows like the others, and s T is added to row n
(serial pass; on threads row n + 1 for the second half of the list): the per-particle form puts
that pair's far end at x_j, a whole period from x_i - r, which with the periodic antiderivative
of phi (Phi(u + L) = Phi(u) + 1) misses s T on every point; the hook adds it (pairsum.h; psum
has at least n + 2 rows). The hook must leave rows 0 .. n + 1 of ``psum`` zero when it returns
(it clears them as it reads them); the engine keeps them zero between passes. Under
Lees-Edwards the pass shifts an image across the sheared face along the flow, as the pair loop
does; with the flow axis as dz (the far end of such a pair moves by a fraction of the period)
the engine writes light records instead and the view's ``psum`` is NULL (the view's ``le_f``,
``le_g``, ``le_s`` let the hook form the branch vectors). ``threads`` is the engine's thread count (0: serial): a hook may run an OpenMP
region of that many threads (the engine is between passes); its result must not depend on the
count (pydpm._ext.cg: fixed chunks).
"""

cdef enum:
    CG_REC_FULL = 1        # record flag bit: full records (prec, pgeo) as for sim.contacts()
    CG_REC_LIGHT = 2       # record flag bit: light records (pfl, qfl) for the CG hooks
    CG_REC_PSUM = 4        # record flag bit: per-particle pair sums (psum, pdir) + light wall records
    CG_MAX_HOOKS = 8

cdef struct CGView:
    int n
    const double* x            # (n, 3)
    const double* v            # (n, 3) at the end of the step (with its closing kick: the
                               # engine may keep the kick for its next step and hand the hooks
                               # a kicked copy, Engine.vkick)
    const double* r            # (n,)
    int P                      # candidate pairs (0 without contacts)
    const int* pi
    const int* pj
    const unsigned char* pact
    const double* pforce       # (P, 3): force on i
    int Q                      # wall candidates (0 without contacts)
    const int* qp
    const unsigned char* qact
    const double* qforce       # (Q, 6): force on the particle, contact point
    const double* psum         # (n, pw) per-particle pair sums, or NULL (then P, pi, ... are set)
    int pw                     # their row width (10, or 18 with the fabric sums)
    int nd                     # pairs listed in pdir
    const double* pdir         # (nd, 11): z_i, z_i - r_z, f (x) r
    double time
    long long step
    int threads                # the engine's thread count (0: serial); the hook may use as many
    int le_f                   # Lees-Edwards: flow axis (-1: off), gradient axis, offset (the
    int le_g                   # images across the sheared face are shifted by le_s along the
    double le_s                # flow: pair branch vectors from light records need it)

ctypedef void (*cg_hook_fn)(void* state, const CGView* view) noexcept nogil
