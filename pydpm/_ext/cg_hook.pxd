# cython: language_level=3
"""The interface between the engine's run loop and compiled runtime coarse-graining.

A hook is a C function ``fn(state, view)`` with an opaque state pointer (owned by a
``pydpm._ext.cg.Accumulator``). The engine calls it from its compiled step loop, without the
GIL, after every ``every``-th completed step (``step % every == 0``), with a view of the state
after that step: particle positions, velocities and radii, and, if the hook asked for contacts,
the light contact records of that step's force pass (``record & CG_REC_LIGHT``): for every
candidate pair its active flag and the force on ``i`` (3 doubles), for every wall candidate its
active flag, the force on the particle and the contact point (6 doubles).
"""

cdef enum:
    CG_REC_FULL = 1        # record flag bit: full records (prec, pgeo) as for sim.contacts()
    CG_REC_LIGHT = 2       # record flag bit: light records (pfl, qfl) for the CG hooks
    CG_MAX_HOOKS = 8

cdef struct CGView:
    int n
    const double* x            # (n, 3)
    const double* v            # (n, 3)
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
    double time
    long long step

ctypedef void (*cg_hook_fn)(void* state, const CGView* view) noexcept nogil
