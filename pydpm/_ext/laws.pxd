# Contact-law parts: one inline function per part, one dispatch (`contact_force`).
#
# A contact is described to the law by its geometry only: unit normal n (from the partner toward
# particle i), overlap delta (> 0 when touching), relative velocity of i's contact point against
# the partner's contact point `vrel`, relative angular velocity `wrel` = w_i - w_partner,
# reduced radius `reff` and reduced mass `meff` (a wall is the limit R, m -> infinity).
# The same function serves particle-particle and particle-wall contacts.
#
# Law ids per species pair live in `law[L_*]` (int32), parameters in `P[P_*]` (float64),
# history in `hist[lay[H_*]]` (float64), with columns only for the parts the scene uses.
from libc.math cimport sqrt, fabs, pow, log, exp, cos, M_PI
from pydpm._ext._vec cimport dot3, cross3, zero3

# ---- law-part slots --------------------------------------------------------------------------
cdef enum:
    L_NORMAL = 0
    L_TANGENTIAL = 1
    L_ROLLING = 2
    L_TORSION = 3
    L_ADHESION = 4
    NLAW = 5

cdef enum NormalLaw:
    NORMAL_NONE = 0
    NORMAL_LINEAR = 1          # F = k delta + gamma d(delta)/dt
    NORMAL_HERTZ = 2           # F = 4/3 E* sqrt(R* delta) delta + g' sqrt(m* k_h) d(delta)/dt
    NORMAL_LUDING = 3          # Luding (2008) linear elasto-plastic adhesive
    NORMAL_SINTER = 4          # Luding model + growth of the plastic overlap (viscous sintering)

cdef enum TangentialLaw:
    TANG_NONE = 0
    TANG_SLIDING = 1           # linear spring + dashpot, static/dynamic Coulomb limits
    TANG_MINDLIN = 2           # Mindlin no-slip stiffness 8 G* sqrt(R* delta), incremental

cdef enum SpringLaw:
    SPRING_NONE = 0
    SPRING_LINEAR = 1          # rolling / torsion: Luding 2008 objective springs

cdef enum AdhesionLaw:
    ADH_NONE = 0
    ADH_REVERSIBLE = 1         # linear adhesion, acts whenever within range
    ADH_IRREVERSIBLE = 2       # linear adhesion, acts after first contact until out of range
    ADH_JKR = 3                # simplified JKR: -sqrt(8 pi w E* a^3), a = sqrt(R* delta)
    ADH_LIQUID_BRIDGE = 4      # Willett et al. (2000) capillary bridge, Lian rupture distance

# ---- parameter slots (float64 per pair) --------------------------------------------------------
cdef enum:
    P_KN = 0            # normal stiffness k (N/m)
    P_GN = 1            # normal dissipation gamma (N s/m)
    P_KT = 2            # tangential stiffness (N/m)
    P_GT = 3            # tangential dissipation (N s/m)
    P_MUS = 4           # static sliding friction coefficient
    P_MUD = 5           # dynamic sliding friction coefficient
    P_KR = 6            # rolling stiffness (N/m)
    P_GR = 7            # rolling dissipation (N s/m)
    P_MUR = 8           # rolling friction coefficient
    P_KO = 9            # torsion stiffness (N/m)
    P_GO = 10           # torsion dissipation (N s/m)
    P_MUO = 11          # torsion friction coefficient
    P_RANGE = 12        # interaction range beyond contact (m), adhesive laws
    P_FLOOR = 13        # 1: normal force floored at zero (no tension), 0: not
    # Hertz / Mindlin / JKR (elastic constants of the pair)
    P_EEFF = 14         # effective modulus E* (Pa)
    P_HDAMP = 15        # Hertz dimensionless damping g' (from the restitution)
    P_REST = 16         # restitution e (kept for mixing and helpers; kernel does not read it)
    P_VIMP = 17         # characteristic impact speed (m/s; helpers only)
    P_TCC = 18          # 1: damping from the exact e(g') map of the chosen force convention
    P_GEFF = 19         # effective shear modulus G* (Pa), Mindlin
    P_TDAMP = 20        # Mindlin dimensionless damping: F_d = -g_t sqrt(m* k_t) v_t
    # Luding elasto-plastic adhesive / sintering
    P_K1 = 21           # loading stiffness k1 (N/m)
    P_K2 = 22           # maximal unloading stiffness k2max (N/m)
    P_KC = 23           # cohesion stiffness kc (N/m)
    P_PHIF = 24         # plastic depth phi_f (fraction of d_eff = 2 R*)
    P_K2CONST = 25      # 1: unloading stiffness constant (= k2max), 0: grows with delta_max
    P_SRATE = 26        # sintering rate d(delta0)/dt (m/s) at the pair's temperature
    P_SMAX = 27         # sintering: largest plastic overlap (fraction of d_eff)
    # adhesion
    P_AF0 = 28          # adhesion force at contact F0 (N), linear adhesion
    P_AW = 29           # work of adhesion w (J/m^2), JKR (pull-off 3/2 pi w R*)
    P_LBV = 30          # liquid-bridge volume V (m^3)
    P_LBTH = 31         # contact angle theta (rad)
    P_LBG = 32          # surface tension (N/m)
    NPARAM = 40         # slots 33..39 are free

# ---- history columns (offsets into hist; -1 when the scene does not use the part) ----------
cdef enum:
    H_TAN = 0           # tangential spring, 3 doubles
    H_ROLL = 1          # rolling spring, 3 doubles
    H_TOR = 2           # torsion spring, 1 double
    H_PLASTIC = 3       # plastic state, 2 doubles: delta_max, sintered plastic overlap
    H_BOND = 4          # bond / aux state, 2 doubles
    H_SIZE = 5          # number of columns in all
    LAY_PRED = 6        # not a column: 1 when the step uses the dashpot predictor (Ctx copy only)
    NLAY = 7

# ---- record slots (what a writer asks for on the last step of a block) ---------------------
cdef enum:
    R_FN = 0            # normal force magnitude (signed: + repulsive)
    R_FT = 1            # 3: tangential force on i
    R_TOVL = 4          # tangential overlap |spring|
    R_EEL = 5           # elastic energy stored in the contact
    NREC = 6


cdef inline void rotate_spring(double* s, const double* n) noexcept nogil:
    # Keep a history spring in the current tangent plane, with its length (objective).
    cdef double len0 = s[0] * s[0] + s[1] * s[1] + s[2] * s[2]
    if len0 == 0.0:
        return
    cdef double sn = dot3(s, n)
    s[0] -= sn * n[0]
    s[1] -= sn * n[1]
    s[2] -= sn * n[2]
    cdef double len1 = s[0] * s[0] + s[1] * s[1] + s[2] * s[2]
    cdef double f
    if len1 > 0.0:
        f = sqrt(len0 / len1)
        s[0] *= f
        s[1] *= f
        s[2] *= f


# ---- normal parts ------------------------------------------------------------------------------
# Each normal part evaluates, at the current overlap delta, its elastic force fe (on the branch
# the history selects), its dashpot coefficient eta (the dashpot force is eta d(delta)/dt) and
# its elastic stiffness dfe/d(delta) (returned). `normal_force` combines them.
cdef inline double normal_linear(const double* P, double delta, double* fe, double* eta,
                                 double* eel) noexcept nogil:
    fe[0] = P[P_KN] * delta
    eta[0] = P[P_GN]
    if eel != NULL:
        eel[0] += 0.5 * P[P_KN] * delta * delta
    return P[P_KN]


cdef inline double normal_hertz(const double* P, double delta, double reff, double meff,
                                double* fe, double* eta, double* eel) noexcept nogil:
    # k_h = 4/3 E* sqrt(R* delta); F = k_h delta + g' sqrt(m* k_h) d(delta)/dt
    cdef double kh = (4.0 / 3.0) * P[P_EEFF] * sqrt(reff * delta)
    fe[0] = kh * delta
    eta[0] = P[P_HDAMP] * sqrt(meff * kh)
    if eel != NULL:
        eel[0] += 0.4 * kh * delta * delta
    return 1.5 * kh


cdef inline double normal_luding(const double* P, double* hist, const int* lay, double delta,
                                 double reff, double dt, int sinter, double peak, double* fe,
                                 double* eta, double* dz, double* eel) noexcept nogil:
    # Luding (2008): loading k1 delta, unloading k2 (delta - delta0), bounded below by -kc delta;
    # delta_max (history) capped at delta* = k2max/(k2max - k1) phi_f 2R*; k2 constant or
    # k1 + (k2max - k1) delta_max/delta*; delta0 = (1 - k1/k2) delta_max. Sintering adds a
    # plastic overlap that grows at a rate P_SRATE up to P_SMAX 2R*; delta0 is the larger one.
    # The history is written only when dt > 0.
    # dz (2 doubles): on the unloading branch without cohesion the elastic force is
    # k2 max(delta - delta0, 0), with a kink at delta0: dz[0] = delta0, dz[1] = k2; else dz
    # is left at 0. peak: the largest overlap of the smooth path within this step's window
    # when it turns there (>= delta), else 0.
    cdef double k1 = P[P_K1], k2max = P[P_K2], kc = P[P_KC]
    cdef double* h = hist + lay[H_PLASTIC]
    cdef double dstar, dmax, k2, d0, f, ds, stiff, delta_top
    dstar = k2max / (k2max - k1) * P[P_PHIF] * 2.0 * reff if k2max > k1 else 1e300
    dmax = h[0]
    if peak > delta:
        delta_top = peak
    else:
        delta_top = delta
    if delta_top > dmax:
        dmax = delta_top if delta_top < dstar else dstar
        if dt > 0.0:
            h[0] = dmax
    if P[P_K2CONST] != 0.0:
        k2 = k2max
    else:
        k2 = k1 + (k2max - k1) * dmax / dstar
    d0 = (1.0 - k1 / k2) * dmax
    if sinter:
        ds = h[1]
        if dt > 0.0:
            ds += P[P_SRATE] * dt
            if ds > P[P_SMAX] * 2.0 * reff:
                ds = P[P_SMAX] * 2.0 * reff
            h[1] = ds
        if ds > d0:
            d0 = ds
    f = k2 * (delta - d0)
    stiff = k2
    if f > k1 * delta and delta < dstar:
        f = k1 * delta
        stiff = k1
        if eel != NULL:
            eel[0] += 0.5 * k1 * delta * delta
    elif f < -kc * delta:
        f = -kc * delta
        stiff = -kc
        if kc == 0.0:
            stiff = 0.0
            dz[0] = d0
            dz[1] = k2
    elif delta > d0:
        if delta >= dmax and delta < dstar:
            stiff = k1      # loading: the two branches meet here (to rounding)
        elif kc == 0.0:
            dz[0] = d0
            dz[1] = k2
        if eel != NULL:
            eel[0] += 0.5 * k2 * (delta - d0) * (delta - d0)
    fe[0] = f
    eta[0] = P[P_GN]
    return stiff


cdef inline double _edge_pow(double x, int hz, int dashpot) noexcept nogil:
    # x^p for the elastic force ~ delta^p, x^q for the dashpot coefficient ~ delta^q, 0 for
    # x <= 0; p, q = 3/2, 1/4 (Hertz) or 1, 0 (linear branches)
    if x <= 0.0:
        return 0.0
    if hz:
        return sqrt(sqrt(x)) if dashpot else x * sqrt(x)
    return 1.0 if dashpot else x


cdef inline double _edge_seg(double A, double a, double b, double span, double scale,
                             int hz) noexcept nogil:
    # integral over `span` seconds of A max(x, 0)^p, x linear from a to b: the change of the
    # potential A x^(p+1)/(p+1) over the rate (b - a)/span
    cdef double ap
    if fabs(b - a) > 1e-6 * scale:
        ap = 0.4 if hz else 0.5
        return span * ap * A * (_edge_pow(b, hz, 0) * b - _edge_pow(a, hz, 0) * a) / (b - a)
    return span * A * _edge_pow(0.5 * (a + b), hz, 0)


cdef inline double normal_window_force(double A, double B, double lo, double mid, double hi,
                                       double dt, int back, double scale,
                                       int hz) noexcept nogil:
    """Mean normal force over the step window [t - dt/2, t + dt/2] of a sample whose window
    meets the start or the end of the contact.

    The overlap x runs linearly from `lo` at t - dt/2 (from the half-step velocity, exact for
    the drift) to `mid` at t and on to `hi` at t + dt/2 (from the predicted velocity); the
    elastic force is A x^p and the dashpot force B x^q dx/dt where x > 0, nothing elsewhere.
    The elastic impulse of a piece of the path is the change of the potential over the rate,
    the dashpot impulse the change of the dissipation potential B x^(q+1)/(q+1) (exact
    whatever the speed). back = 1: the previous sample saw no overlap (`lo` is then that
    sample's overlap, at t - dt): the window reaches back to the contact start, so the part
    of the previous window in contact is taken here.
    """
    cdef double aq = 0.8 if hz else 1.0
    cdef double j
    if back:
        j = _edge_seg(A, lo, mid, dt, scale, hz)
    else:
        j = _edge_seg(A, lo, mid, 0.5 * dt, scale, hz)
    j += _edge_seg(A, mid, hi, 0.5 * dt, scale, hz)
    j += aq * B * (_edge_pow(hi, hz, 1) * hi - _edge_pow(lo, hz, 1) * lo)
    return j / dt


cdef inline double overlap_peak(double delta, double rate_h, double rate_d,
                                double dt) noexcept nogil:
    # The overlap turns from growing (rate_h > 0 over the last step) to shrinking (predicted
    # rate 2 rate_d - rate_h < 0 over the next) within this step: the parabola through the
    # rates peaks at delta + rate_d^2 / (2 |acceleration|). The sampled maximum misses that
    # O(dt^2) bit, which shifts Luding's plastic overlap delta0 by a phase-dependent amount.
    cdef double rn = 2.0 * rate_d - rate_h
    if rate_h > 0.0 and rn < 0.0:
        return delta + 0.5 * rate_d * rate_d * dt / (rate_h - rn)
    return 0.0


cdef inline double normal_point(const int* law, const double* P, double* hist, const int* lay,
                                double delta, double rate_d, double reff, double meff,
                                double dt, double* eel) noexcept nogil:
    """Normal force at overlap delta > 0 from the point value, with rate_d as the dashpot
    velocity: plain velocity Verlet, and non-stepping passes (`normal_force` without the
    predictor, kept small so that it inlines into the dispatch)."""
    cdef int kind = law[L_NORMAL]
    cdef double fe = 0.0, eta = 0.0, f
    cdef double dz[2]
    if kind == NORMAL_LINEAR:
        normal_linear(P, delta, &fe, &eta, eel)
    elif kind == NORMAL_HERTZ:
        normal_hertz(P, delta, reff, meff, &fe, &eta, eel)
    elif kind == NORMAL_LUDING:
        normal_luding(P, hist, lay, delta, reff, dt, 0, 0.0, &fe, &eta, dz, eel)
    elif kind == NORMAL_SINTER:
        normal_luding(P, hist, lay, delta, reff, dt, 1, 0.0, &fe, &eta, dz, eel)
    else:
        return 0.0
    f = fe + eta * rate_d
    if P[P_FLOOR] != 0.0 and f < 0.0:
        f = 0.0
    return f


cdef inline double normal_force(const int* law, const double* P, double* hist, const int* lay,
                                double delta, double rate_h, double rate_d, double reff,
                                double meff, double dt, double* eel) noexcept nogil:
    """Normal force (+ repulsive) at overlap delta.

    rate_h: d(delta)/dt over the last step (from the half-step velocities, exact for the
    drift); rate_d: its estimate at the force time (the dashpot velocity). Without the
    dashpot predictor (plain velocity Verlet) or in a non-stepping pass (dt == 0), the force
    is the point value at delta > 0 with rate_d as the dashpot velocity, 0 at delta <= 0.
    In a stepping pass with the predictor (dt > 0, lay[LAY_PRED] == 1):
      * the predicted velocity v + dt F/m misses the change of this contact's own force over
        the step; it is corrected by the contact's stiffness: rate_d -= dt^2/2 k rate_h / m*
        (second order for the dashpot: restitution error ~1e-4 at t_c/50 instead of 1e-3);
      * a sample whose step window [t - dt/2, t + dt/2] meets the contact start or end takes
        its mean force (`normal_window_force`) instead of its point value: the dashpot force
        jumps at contact and the Hertz dashpot ~ delta^(1/4) is singular there, so point
        values give an O(dt) error that depends on where the contact edges fall within a
        step. The edges are told from the past only, never from a prediction: the first
        sample in contact (previous overlap delta - dt rate_h <= 0) reaches back to the
        contact start; at the end, each sample takes the part of its own window in contact,
        also the first sample out of contact (delta <= 0 < delta - dt/2 rate_h; the engine
        calls the law for such candidates). So no part of a contact is counted twice or
        lost when the predicted path is off (dense packings, rotating walls).
    Only relative velocities enter (Galilean invariant; a wall's contact-point velocity is
    part of the relative velocity).
    """
    cdef int kind = law[L_NORMAL], hz = 0, back = 0
    cdef double fe = 0.0, eta = 0.0, peak = 0.0, stiff, f, r, rn, lo, hi, xs, h, dtl, A, B, near
    cdef double dz[2]
    cdef int resolve = dt > 0.0 and lay[LAY_PRED] == 1
    dz[0] = 0.0
    dz[1] = 0.0
    h = 0.5 * dt
    if delta > 0.0:
        xs = delta
        dtl = dt
        if resolve and (kind == NORMAL_LUDING or kind == NORMAL_SINTER):
            peak = overlap_peak(delta, rate_h, rate_d, dt)
    else:
        if not resolve:
            return 0.0
        # out of contact, but the contact ended within the first half of this sample's
        # window: the law is evaluated at the overlap at the window start (history left
        # untouched) and integrated from there to the contact end
        lo = delta - h * rate_h
        if lo <= 0.0:
            return 0.0
        xs = lo
        dtl = 0.0
        eel = NULL
    if kind == NORMAL_LINEAR:
        stiff = normal_linear(P, xs, &fe, &eta, eel)
    elif kind == NORMAL_HERTZ:
        stiff = normal_hertz(P, xs, reff, meff, &fe, &eta, eel)
        hz = 1
    elif kind == NORMAL_LUDING:
        stiff = normal_luding(P, hist, lay, xs, reff, dtl, 0, peak, &fe, &eta, dz, eel)
    elif kind == NORMAL_SINTER:
        stiff = normal_luding(P, hist, lay, xs, reff, dtl, 1, peak, &fe, &eta, dz, eel)
    else:
        return 0.0
    if not resolve:
        f = fe + eta * rate_d
    else:
        if delta > 0.0:
            r = rate_d - 0.5 * dt * dt * stiff * rate_h / meff
            rn = 2.0 * r - rate_h
            hi = delta + h * rn
            # a window mean also where the contact is predicted to end within the next step
            # (the point value of the Hertz dashpot ~ delta^(1/4) is poor there); it covers
            # only this sample's window, so the prediction decides nothing else
            near = delta + dt * rn
            lo = delta - dt * rate_h
            if lo <= 0.0:
                back = 1        # the previous sample saw no overlap: reach back to the start
            else:
                lo = delta - h * rate_h
        else:
            r = rate_d
            hi = delta          # the second half lies out of contact
            near = delta
        if dz[1] == 0.0:
            if back == 0 and near > 0.0 and delta > 0.0:
                f = fe + eta * r
            else:
                if hz:
                    A = fe / (xs * sqrt(xs))
                    B = eta / sqrt(sqrt(xs))
                else:
                    A = fe / xs
                    B = eta
                f = normal_window_force(A, B, lo, delta, hi, dt, back, xs, hz)
        else:
            # Luding unloading without cohesion: the elastic force k2 max(x - delta0, 0) ends
            # at delta0 > 0 (each sample takes its own window there), the dashpot at x = 0
            if lo > dz[0] and near > dz[0] and delta > dz[0]:
                f = fe
            else:
                f = normal_window_force(dz[1], 0.0, lo - dz[0], delta - dz[0], hi - dz[0], dt,
                                        0, xs, 0)
            if back == 0 and near > 0.0 and delta > 0.0:
                f += eta * r
            elif eta != 0.0:
                f += normal_window_force(0.0, eta, lo, delta, hi, dt, back, xs, 0)
    if P[P_FLOOR] != 0.0 and f < 0.0:
        f = 0.0
    return f


# ---- a history spring with a dashpot and a Coulomb limit (sliding and rolling) -----------
cdef inline void capped_spring(double* s, const double* n, const double* vel,
                               const double* veld, double k, double g, double f_static,
                               double f_dynamic, double dt, double* f,
                               double* eel) noexcept nogil:
    # s: spring (history), kept in the tangent plane and integrated with `vel` (half step);
    # f = -k s - g veld; if |f| > f_static the contact slips: f is set to f_dynamic along f
    # and the spring to what that force needs.
    cdef double f2, scale
    rotate_spring(s, n)
    s[0] += vel[0] * dt
    s[1] += vel[1] * dt
    s[2] += vel[2] * dt
    if g != 0.0:
        f[0] = -k * s[0] - g * veld[0]
        f[1] = -k * s[1] - g * veld[1]
        f[2] = -k * s[2] - g * veld[2]
    else:
        # no dashpot (the peers' scenes): the same values, without reading veld
        f[0] = -k * s[0]
        f[1] = -k * s[1]
        f[2] = -k * s[2]
    f2 = f[0] * f[0] + f[1] * f[1] + f[2] * f[2]
    if f2 > f_static * f_static:
        scale = f_dynamic / sqrt(f2)
        f[0] *= scale
        f[1] *= scale
        f[2] *= scale
        if k > 0.0:
            if g != 0.0:
                s[0] = -(f[0] + g * veld[0]) / k
                s[1] = -(f[1] + g * veld[1]) / k
                s[2] = -(f[2] + g * veld[2]) / k
            else:
                s[0] = -f[0] / k
                s[1] = -f[1] / k
                s[2] = -f[2] / k
    if eel != NULL:
        eel[0] += 0.5 * k * (s[0] * s[0] + s[1] * s[1] + s[2] * s[2])


# ---- sliding friction --------------------------------------------------------------------------
cdef inline void tangential_sliding(const double* P, double* s, const double* n,
                                    const double* vt, const double* vtd, double fn, double dt,
                                    double* ft, double* eel) noexcept nogil:
    # s: spring (history); vt: tangential relative velocity at the half step (integrates the
    # spring); vtd: its estimate at the force time (the dashpot); ft: tangential force on i.
    capped_spring(s, n, vt, vtd, P[P_KT], P[P_GT], P[P_MUS] * fabs(fn), P[P_MUD] * fabs(fn),
                  dt, ft, eel)


# ---- Mindlin no-slip tangential stiffness -------------------------------------------------------
cdef inline double tangential_mindlin(const double* P, double* fe, const double* n,
                                      const double* vt, const double* vtd, double fn,
                                      double delta, double reff, double meff, double dt,
                                      double* ft, double* eel) noexcept nogil:
    # Incremental: the history holds the elastic tangential force fe (3 doubles), rotated with
    # the contact and advanced by -k_t v_t dt with the current k_t = 8 G* sqrt(R* delta);
    # dashpot -g_t sqrt(m* k_t) v_t; Coulomb limits as for sliding friction.
    # Returns k_t (for the tangential overlap |fe|/k_t).
    cdef double kt = 8.0 * P[P_GEFF] * sqrt(reff * delta)
    cdef double gt = P[P_TDAMP] * sqrt(meff * kt)
    cdef double f2, fs, scale
    rotate_spring(fe, n)
    fe[0] -= kt * vt[0] * dt
    fe[1] -= kt * vt[1] * dt
    fe[2] -= kt * vt[2] * dt
    ft[0] = fe[0] - gt * vtd[0]
    ft[1] = fe[1] - gt * vtd[1]
    ft[2] = fe[2] - gt * vtd[2]
    f2 = ft[0] * ft[0] + ft[1] * ft[1] + ft[2] * ft[2]
    fs = P[P_MUS] * fabs(fn)
    if f2 > fs * fs:
        scale = P[P_MUD] * fabs(fn) / sqrt(f2)
        ft[0] *= scale
        ft[1] *= scale
        ft[2] *= scale
        fe[0] = ft[0] + gt * vtd[0]
        fe[1] = ft[1] + gt * vtd[1]
        fe[2] = ft[2] + gt * vtd[2]
    if kt > 0.0:
        if eel != NULL:
            eel[0] += 0.5 * dot3(fe, fe) / kt
    return kt


# ---- rolling and torsion (Luding 2008) ---------------------------------------------------------
cdef inline void rolling_spring(const double* P, double* s, const double* n, const double* wrel,
                                const double* wreld, double reff, double fn, double dt,
                                double* torque, double* eel) noexcept nogil:
    # rolling velocity v_r = reff (wrel x n); force f_r = -k s - g v_r, |f_r| <= mu_r |fn|;
    # torque on i = reff (n x f_r) (on the partner: the opposite).
    cdef double vr[3]
    cdef double vrd[3]
    cdef double fr[3]
    cdef double kr = P[P_KR], gr = P[P_GR]
    cross3(wrel, n, vr)
    cross3(wreld, n, vrd)
    vr[0] *= reff
    vr[1] *= reff
    vr[2] *= reff
    vrd[0] *= reff
    vrd[1] *= reff
    vrd[2] *= reff
    capped_spring(s, n, vr, vrd, kr, gr, P[P_MUR] * fabs(fn), P[P_MUR] * fabs(fn), dt, fr,
                  eel)
    cdef double t[3]
    cross3(n, fr, t)
    torque[0] += reff * t[0]
    torque[1] += reff * t[1]
    torque[2] += reff * t[2]


cdef inline void torsion_spring(const double* P, double* s, const double* n, const double* wrel,
                                const double* wreld, double reff, double fn, double dt,
                                double* torque, double* eel) noexcept nogil:
    # torsion velocity v_o = reff (wrel . n); f_o = -k s - g v_o, |f_o| <= mu_o |fn|;
    # torque on i = reff f_o n.
    cdef double vo = reff * dot3(wrel, n)
    cdef double vod = reff * dot3(wreld, n)
    cdef double ko = P[P_KO], go = P[P_GO], fo, fmax
    s[0] += vo * dt
    fo = -ko * s[0] - go * vod
    fmax = P[P_MUO] * fabs(fn)
    if fabs(fo) > fmax:
        fo = fmax if fo > 0.0 else -fmax
        if ko > 0.0:
            s[0] = -(fo + go * vod) / ko
    if eel != NULL:
        eel[0] += 0.5 * ko * s[0] * s[0]
    torque[0] += reff * fo * n[0]
    torque[1] += reff * fo * n[1]
    torque[2] += reff * fo * n[2]


# ---- adhesion / short range --------------------------------------------------------------------
cdef inline double adhesion_force(const int* law, const double* P, double* hist, const int* lay,
                                  double delta, double reff, double dt,
                                  double* eel) noexcept nogil:
    # Attractive part (negative = attractive) added to the normal force. The engine calls the
    # law for delta in (-P_RANGE, 0] too and drops the history beyond that range (rupture).
    # Bonds form only in a stepping pass (dt > 0). Adhesive potential energy is not recorded.
    cdef int kind = law[L_ADHESION]
    cdef double rng = P[P_RANGE], f0 = P[P_AF0], s, sh, a
    cdef double* bond
    if kind == ADH_REVERSIBLE or kind == ADH_IRREVERSIBLE:
        # -F0 while touching, -F0 (1 + delta/range) over the range, 0 beyond
        if kind == ADH_IRREVERSIBLE:
            bond = hist + lay[H_BOND]
            if delta > 0.0 and dt > 0.0:
                bond[0] = 1.0
            if delta <= 0.0 and bond[0] == 0.0:
                return 0.0
        if delta >= 0.0:
            return -f0
        if rng > 0.0 and delta > -rng:
            return -f0 * (1.0 + delta / rng)
        return 0.0
    if kind == ADH_JKR:
        if delta <= 0.0:
            return 0.0
        a = sqrt(reff * delta)
        return -sqrt(8.0 * M_PI * P[P_AW] * P[P_EEFF] * a * a * a)
    if kind == ADH_LIQUID_BRIDGE:
        # forms on contact; F = -F0/(1 + 1.05 s^ + 2.5 s^2) at separation s = -delta,
        # s^ = s sqrt(2R*/V), F0 = 4 pi R* gamma cos(theta); ruptures at s = P_RANGE
        f0 = 4.0 * M_PI * reff * P[P_LBG] * cos(P[P_LBTH])
        bond = hist + lay[H_BOND]
        if delta > 0.0:
            if dt > 0.0:
                bond[0] = 1.0
            return -f0
        if bond[0] == 0.0 or delta <= -rng:
            return 0.0
        s = -delta
        sh = s * sqrt(2.0 * reff / P[P_LBV])
        return -f0 / (1.0 + 1.05 * sh + 2.5 * sh * sh)
    return 0.0


# ---- the dispatch ------------------------------------------------------------------------------
cdef inline double contact_force(const int* law, const double* P, double* hist, const int* lay,
                                 const double* n, double delta, const double* vrel,
                                 const double* wrel, const double* vreld, const double* wreld,
                                 double reff, double meff, double dt,
                                 double* ft, double* trt, double* rec) noexcept nogil:
    """Force of one contact on particle i.

    vrel, wrel: relative velocities at the half step (they integrate the history springs);
    vreld, wreld: their estimates at the force time (they feed the dashpots). With the plain
    velocity-Verlet convention (MercuryDPM, LAMMPS) both are the half-step values.

    Returns the signed normal force magnitude fn (force on i is fn n + ft); ft receives the
    tangential force on i, trt the rolling + torsion torque on i (the partner gets -trt).
    rec (NULL or NREC doubles) receives what writers need.
    """
    cdef double eel_sum = 0.0
    # energies are summed only when a writer asks for them (rec != NULL)
    cdef double* eel = &eel_sum if rec != NULL else NULL
    # vreld == vrel (the same buffer, plain velocity Verlet): the estimates are not recomputed
    cdef int same = vreld == vrel
    cdef double vn = dot3(vrel, n)
    cdef double vnd = vn if same else dot3(vreld, n)
    cdef double vt[3]
    cdef double vtd[3]
    cdef const double* vtp
    cdef double fn, fn_adh = 0.0, kt_m = 0.0
    cdef int kind
    zero3(ft)
    zero3(trt)
    kind = law[L_TANGENTIAL]
    if law[L_ADHESION] != ADH_NONE:
        fn_adh = adhesion_force(law, P, hist, lay, delta, reff, dt, eel)
    if delta <= 0.0:
        # within an interaction range but not touching: only the adhesive part acts (and,
        # with the dashpot predictor, the part of the contact within this sample's window,
        # evaluated before the plastic state is dropped); the friction springs are released
        if lay[LAY_PRED] == 1 and dt > 0.0:
            fn_adh += normal_force(law, P, hist, lay, delta, -vn, -vnd, reff, meff, dt, NULL)
        if lay[H_TAN] >= 0:
            zero3(hist + lay[H_TAN])
        if lay[H_ROLL] >= 0:
            zero3(hist + lay[H_ROLL])
        if lay[H_TOR] >= 0:
            hist[lay[H_TOR]] = 0.0
        if lay[H_PLASTIC] >= 0:
            # contact ended: plastic state dropped (a bond, if any, stays until out of range)
            hist[lay[H_PLASTIC]] = 0.0
            hist[lay[H_PLASTIC] + 1] = 0.0
        if rec != NULL:
            rec[R_FN] = fn_adh
            rec[R_FT] = 0.0
            rec[R_FT + 1] = 0.0
            rec[R_FT + 2] = 0.0
            rec[R_TOVL] = 0.0
            rec[R_EEL] = eel_sum
        return fn_adh
    if lay[LAY_PRED] == 1 and dt > 0.0:
        fn = normal_force(law, P, hist, lay, delta, -vn, -vnd, reff, meff, dt, eel)
    else:
        fn = normal_point(law, P, hist, lay, delta, -vnd, reff, meff, dt, eel)
    if kind != TANG_NONE:
        vt[0] = vrel[0] - vn * n[0]
        vt[1] = vrel[1] - vn * n[1]
        vt[2] = vrel[2] - vn * n[2]
        if same:
            vtp = vt
        else:
            vtd[0] = vreld[0] - vnd * n[0]
            vtd[1] = vreld[1] - vnd * n[1]
            vtd[2] = vreld[2] - vnd * n[2]
            vtp = vtd
        if kind == TANG_SLIDING:
            tangential_sliding(P, hist + lay[H_TAN], n, vt, vtp, fn, dt, ft, eel)
        elif kind == TANG_MINDLIN:
            kt_m = tangential_mindlin(P, hist + lay[H_TAN], n, vt, vtp, fn, delta, reff, meff,
                                      dt, ft, eel)
    if law[L_ROLLING] == SPRING_LINEAR:
        rolling_spring(P, hist + lay[H_ROLL], n, wrel, wreld, reff, fn, dt, trt, eel)
    if law[L_TORSION] == SPRING_LINEAR:
        torsion_spring(P, hist + lay[H_TOR], n, wrel, wreld, reff, fn, dt, trt, eel)
    if rec != NULL:
        rec[R_FN] = fn + fn_adh
        rec[R_FT] = ft[0]
        rec[R_FT + 1] = ft[1]
        rec[R_FT + 2] = ft[2]
        rec[R_TOVL] = 0.0
        if lay[H_TAN] >= 0 and kind == TANG_SLIDING:
            rec[R_TOVL] = sqrt(dot3(hist + lay[H_TAN], hist + lay[H_TAN]))
        elif lay[H_TAN] >= 0 and kind == TANG_MINDLIN and kt_m > 0.0:
            rec[R_TOVL] = sqrt(dot3(hist + lay[H_TAN], hist + lay[H_TAN])) / kt_m
        rec[R_EEL] = eel_sum
    return fn + fn_adh
