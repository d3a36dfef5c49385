"""Normal contact laws against analytic impacts (Hertz, Luding, linear), through the public API.

Every impact starts (2 + 0.37) steps of travel from contact so that contact start and end do
not align with step boundaries; durations come from interpolated overlap zero crossings.
"""
import functools
import math

import numpy as np
import pytest
from test_laws_util import hertz_pair, impact, reduced

import pydpm
from pydpm import laws

H = laws.HertzianViscoelastic
LU = laws.LudingElastoPlastic
R0, RHO = 1e-3, 2500.0


def test_tsuji_map_is_exact_without_floor_and_wrong_with_floor():
    # the closed-form map is exact for the unfloored force (to 1e-9) ...
    for e in (0.2, 0.5, 0.9):
        assert H.damping(e, floor=False) == pytest.approx(H.tsuji_damping(e), rel=1e-8)
    # ... but floored at zero it gives a larger e (the Thornton-Cummins-Cleary issue)
    assert H.restitution(H.tsuji_damping(0.5), floor=True) > 0.54
    assert H.restitution(H.damping(0.5, floor=True), floor=True) == pytest.approx(0.5, abs=1e-9)


@pytest.mark.parametrize("wall", [False, True])
def test_hertz_elastic_peak_force_overlap_duration(wall):
    # Chung & Ooi tests 1 (two equal spheres) and 2 (sphere on a rigid plane): elastic Hertz
    # against the closed forms, 0.5% (we get ~2e-4 at t_c/50)
    E, nu = 7.0e10, 0.33
    pair = hertz_pair(E, nu, wall=wall)
    reff, meff = reduced(R0, RHO, wall)
    for v in (0.2, 1.0, 5.0):
        tc = H.collision_time(pair["effective_modulus"], reff, meff, v)
        res = impact(H(), pair, v, R0, RHO, wall=wall, tc=tc)
        assert res["restitution"] == pytest.approx(1.0, abs=1e-3)
        assert res["collision_time"] == pytest.approx(tc, rel=5e-3)
        assert res["max_overlap"] == pytest.approx(
            H.max_overlap(pair["effective_modulus"], reff, meff, v), rel=5e-3)
        assert res["max_force"] == pytest.approx(
            H.max_force(pair["effective_modulus"], reff, meff, v), rel=5e-3)


@pytest.mark.parametrize("floor", [0.0, 1.0])
def test_hertz_restitution_speed_independent(floor):
    # Chung & Ooi test 3: inelastic normal impacts, e set exactly for both force conventions;
    # e independent of the impact speed; 1e-3 at t_c/100
    reff, meff = reduced(R0, RHO, True)
    for e in (0.3, 0.8):
        pair = hertz_pair(e=e, floor=floor, wall=True)
        g = H.damping(e, bool(floor))
        for v in (0.1, 3.0):
            th = H.impact(pair["effective_modulus"], reff, meff, v, g, bool(floor))
            res = impact(H(), pair, v, R0, RHO, wall=True, tc=th["collision_time"],
                         steps_per_tc=100)
            assert res["restitution"] == pytest.approx(e, abs=1e-3)
            assert res["collision_time"] == pytest.approx(th["collision_time"], rel=2e-3)
            assert res["max_overlap"] == pytest.approx(th["max_overlap"], rel=2e-3)


def test_hertz_tcc_switch_changes_restitution_when_floored():
    reff, meff = reduced(R0, RHO, True)
    pair = hertz_pair(e=0.5, floor=1.0, wall=True, tcc_correction=0.0)
    tc = H.impact(pair["effective_modulus"], reff, meff, 1.0, H.tsuji_damping(0.5), True)
    res = impact(H(), pair, 1.0, R0, RHO, wall=True, tc=tc["collision_time"])
    assert res["restitution"] == pytest.approx(tc["restitution"], abs=2e-3)
    assert res["restitution"] > 0.54          # not the e = 0.5 that was asked for


@pytest.mark.parametrize("const", [1.0, 0.0])
def test_luding_restitution_and_duration(const):
    # e = sqrt(k1/k2(delta_max)): constant with constant unloading, falling with speed
    # otherwise; duration pi/2 (sqrt(m/k1) + sqrt(m/k2)) + delta0/v_out; 1e-3
    reff, meff = reduced(R0, RHO)
    pair = dict(loading_stiffness=1e4, unloading_stiffness_max=5e4,
                penetration_depth_max=0.05, constant_unloading=const)
    es = []
    for v in (0.1, 0.7, 1.5):
        th = LU.impact(pair, reff, meff, v)
        res = impact(LU(), pair, v, R0, RHO, tc=th["force_time"])
        assert res["restitution"] == pytest.approx(th["restitution"], rel=1e-3)
        assert res["collision_time"] == pytest.approx(th["collision_time"], rel=1e-3)
        assert res["max_overlap"] == pytest.approx(th["max_overlap"], rel=1e-3)
        es.append(res["restitution"])
    if const:
        assert es[0] == pytest.approx(math.sqrt(1e4 / 5e4), rel=1e-3)
        assert es[2] == pytest.approx(es[0], rel=1e-3)
    else:
        assert es[0] > es[1] > es[2]


def test_luding_beyond_delta_star_follows_k2max_branch():
    # above delta* the unloading stiffness is k2max and the loading continues on the limit
    # branch k2max (delta - delta0*): energy balance gives the rebound speed
    reff, meff = reduced(R0, RHO)
    k1, k2, phi = 1e4, 5e4, 0.005
    pair = dict(loading_stiffness=k1, unloading_stiffness_max=k2, penetration_depth_max=phi)
    dstar = k2 / (k2 - k1) * phi * 2 * reff
    v = 2.0 * dstar * math.sqrt(k1 / meff)          # would reach 2 delta* on k1
    # loading work to delta*: k1 d*^2/2; beyond on slope k2: 1/2 m v^2 = k1 d*^2/2 + k2 x^2/2
    #   + k1 d* x  (x = delta - delta*); rebound energy = elastic energy on k2: f^2/(2 k2)
    x = (-k1 * dstar + math.sqrt((k1 * dstar) ** 2 + k2 * (meff * v * v - k1 * dstar**2))) / k2
    fmax = k1 * dstar + k2 * x
    e = math.sqrt(fmax**2 / k2 / (meff * v * v))
    tc = LU.collision_time(k1, k2, meff)
    res = impact(LU(), pair, v, R0, RHO, tc=tc)
    assert res["max_overlap"] == pytest.approx(dstar + x, rel=2e-3)
    assert res["restitution"] == pytest.approx(e, rel=2e-3)


def test_luding_cohesion_reduces_restitution():
    reff, meff = reduced(R0, RHO)
    base = dict(loading_stiffness=1e4, unloading_stiffness_max=5e4, penetration_depth_max=0.05)
    tc = LU.collision_time(1e4, 5e4, meff)
    e0 = impact(LU(), base, 0.5, R0, RHO, tc=tc)["restitution"]
    e1 = impact(LU(), base | {"cohesion_stiffness": 5e3}, 0.5, R0, RHO, tc=tc)["restitution"]
    assert e1 < e0 - 0.01


def test_linear_reference_unchanged():
    # the pre-existing linear law still hits its closed form (regression guard)
    reff, meff = reduced(R0, RHO)
    m = RHO * 4 / 3 * math.pi * R0**3
    pair = laws.LinearViscoelastic.from_collision(tc=1e-4, e=0.6, mass=m)
    res = impact(laws.LinearViscoelastic(), pair, 0.5, R0, RHO, tc=1e-4)
    assert res["restitution"] == pytest.approx(0.6, abs=1e-3)
    assert res["collision_time"] == pytest.approx(1e-4, rel=1e-3)


def test_sintering_overlap_grows_at_frenkel_rate():
    import pydpm
    gs, eta = 0.5, 2.0e3                       # J/m^2, Pa s -> rate 3.75e-4 m/s
    rate = laws.LudingSintering.frenkel_rate(gs, eta)
    assert rate == pytest.approx(1.5 * gs / eta)
    sp = pydpm.SpeciesMatrix(normal=laws.LudingSintering())
    sp.add("p", RHO)
    reff, meff = reduced(R0, RHO)
    k1, k2 = 1e3, 5e3
    gcrit = 2 * math.sqrt(k2 * meff)
    sp["p", "p"] = dict(loading_stiffness=k1, unloading_stiffness_max=k2,
                        cohesion_stiffness=4e3, penetration_depth_max=0.5,
                        dissipation=0.7 * gcrit, sinter_surface_energy=gs,
                        sinter_viscosity=eta, sinter_overlap_max=0.2)
    dt = 2e-6
    sim = pydpm.Simulation(sp, gravity=(0, 0, 0), detection=pydpm.BruteForce(), dt=dt)
    d0 = 1e-6
    sim.particles.add((0, 0, 0), R0)
    sim.particles.add((2 * R0 - d0, 0, 0), R0)

    def ov():
        x = sim.particles.position
        return 2 * R0 - np.linalg.norm(x[1] - x[0])
    sim.run(steps=5000)
    t1, o1 = sim.time, ov()
    sim.run(steps=10000)
    t2, o2 = sim.time, ov()
    assert (o2 - o1) / (t2 - t1) == pytest.approx(rate, rel=0.02)
    # the cap: 0.2 * 2R*, reached at t = 0.53 s
    sim.run(steps=300000)
    assert ov() == pytest.approx(0.2 * 2 * reff, rel=0.02)


def test_sintering_arrhenius_temperature():
    r1 = laws.LudingSintering.frenkel_rate(1.0, 1.0, 5000.0, 1000.0)
    r2 = laws.LudingSintering.frenkel_rate(1.0, 1.0, 5000.0, 1250.0)
    assert r2 / r1 == pytest.approx(math.exp(5000.0 * (1 / 1000 - 1 / 1250)), rel=1e-12)


@functools.lru_cache(maxsize=1)
def _restitution_cases():
    reff, meff = reduced(R0, RHO, True)
    Eeff = laws.effective_modulus(7e10, 0.3)
    out = {}
    for e in (0.5, 0.9):
        out[f"linear e={e}"] = (laws.LinearViscoelastic(), laws.LinearViscoelastic.from_collision(
            tc=1e-4, e=e, mass=2 * meff), e, 1e-4)
    for floor in (0.0, 1.0):
        th = H.impact(Eeff, reff, meff, 1.0, H.damping(0.5, bool(floor)), bool(floor))
        pair = {"effective_modulus": Eeff, "restitution": 0.5, "floor": floor}
        out[f"hertz floor={floor}"] = (H(), pair, th["restitution"], th["collision_time"])
    lu = {"loading_stiffness": 1e4, "unloading_stiffness_max": 4e4,
          "penetration_depth_max": 0.1, "constant_unloading": 1.0}
    th = LU.impact(lu, reff, meff, 1.0)
    out["luding"] = (LU(), lu, th["restitution"], th["force_time"])     # Luding's t_c
    return out


def _worst_restitution_error(name, predict, n=50):
    # worst over start phases and dt stretches (t_c/dt not an integer, so that the errors at
    # the start and the end of the contact do not cancel by accident)
    part, pair, e, tc = _restitution_cases()[name]
    worst = 0.0
    for off, stretch in ((0.1, 1.0), (0.72, 1.043), (0.34, 1.071),
                         (0.95, 1.097)):
        r = impact(part, pair, 1.0, R0, RHO, wall=True, dt=tc / (n * stretch), offset=off,
                   predict=predict)
        worst = max(worst, abs(r["restitution"] / e - 1))
    return worst


@pytest.mark.parametrize("name", ["linear e=0.5", "linear e=0.9", "hertz floor=0.0",
                                  "hertz floor=1.0", "luding"])
def test_restitution_error_below_1e3_at_tc_over_50(name):
    # issue 4 target: |de/e| < 1e-3 at t_c/50 with the default dashpot predictor (we get
    # 1e-5 .. 7e-4, benchmarks/accuracy.py)
    assert _worst_restitution_error(name, True) < 1e-3


def test_point_forces_miss_the_target_that_edge_resolution_meets():
    # the same runs with plain velocity Verlet (half-step dashpot velocity, point forces at
    # the contact start and end) are off by several 1e-3: the test above can fail
    assert _worst_restitution_error("linear e=0.5", False) > 5e-3
    assert _worst_restitution_error("hertz floor=0.0", False) > 2e-3


def _wall_bounce(vp, vw, gap_steps, wall_tangential=(0.0, 0.0), e=0.5, tc=1e-4, n=50.3,
                 predict=True):
    """Sphere (R0) moving at vp (m/s, normal) toward a plane wall z = 0 moving at vw (normal)
    and wall_tangential (in its plane), linear law set for the wall contact (m* = m); gap of
    gap_steps steps of relative travel. Returns e = -(u_out)/(u_in) in the wall frame."""
    sp = pydpm.SpeciesMatrix(normal=laws.LinearViscoelastic())
    g = sp.add("g", density=RHO)
    sp["g", "g"] = laws.LinearViscoelastic.from_collision(tc=tc, e=e, mass=2 * g.mass(R0))
    dt = tc / n
    sim = pydpm.Simulation(sp, gravity=(0, 0, 0), dt=dt, detection=pydpm.BruteForce())
    sim.engine.predict = predict
    wall = pydpm.InfinitePlane((0, 0, 1), (0, 0, 0), species="g")
    sim.add_wall(wall)
    wall.set_velocity((wall_tangential[0], wall_tangential[1], vw), (0, 0, 0))
    u = vp - vw
    sim.particles.add((0, 0, R0 - u * dt * gap_steps), R0, velocity=(0, 0, vp), species="g")
    sim.run(time=gap_steps * dt + 3 * tc, progress=False)
    assert sim.walls[0].force[2] == 0.0            # the contact is over
    return (sim.particles.velocity[0, 2] - vw) / -u


def test_wall_restitution_independent_of_wall_velocity():
    # Galilean invariance: the same relative motion in frames where the wall moves (normal
    # and in its plane) gives the same restitution to rounding (only relative velocities,
    # in the wall frame, enter the dashpot predictor and the edge resolution)
    e0 = _wall_bounce(-1.0, 0.0, 143.725)
    for vw, wt in ((-0.3, (0.0, 0.0)), (0.3, (0.0, 0.0)), (0.0, (0.4, -0.2)),
                   (0.5, (-0.3, 0.1))):
        assert _wall_bounce(-1.0 + vw, vw, 143.725, wt) == pytest.approx(e0, rel=1e-9)
    # a wall velocity that changes the impact speed (the start phase changes with it): the
    # linear law's e does not depend on the speed; left: the time-step error's dependence on
    # where the contact starts within a step (3.6e-5 of e over all phases at t_c/50)
    es = [_wall_bounce(-1.0, vw, 100.2 / (1.0 + vw)) for vw in (0.0, 0.5, -0.3)]
    assert max(es) - min(es) < 5e-5 * e0


def test_wall_restitution_has_no_jump_over_start_phases():
    # each sample takes the part of its own step window in contact; a predicted overlap is
    # never used to decide that a sample is the last one (that counted the end of a contact
    # twice in a narrow band of start phases: e off by 7e-3). The spread over start phases
    # is the smooth time-step error (1.8e-5 here); plain velocity Verlet jumps by 1.4e-2
    phases = np.linspace(0.0, 1.0, 26)
    es = [_wall_bounce(-0.7, 0.0, 100.0 + ph) for ph in phases]
    assert max(es) - min(es) < 5e-5
    vv = [_wall_bounce(-0.7, 0.0, 100.0 + ph, predict=False) for ph in phases]
    assert max(vv) - min(vv) > 5e-3           # the test can fail: point forces jump


def test_pair_restitution_independent_of_common_drift():
    # two spheres approaching head-on at relative speed 1 m/s, plus a common drift velocity
    # (along and across the line of centres): the same restitution to rounding
    def bounce(drift, n=50.3, tc=1e-4):
        sp = pydpm.SpeciesMatrix(normal=laws.LinearViscoelastic())
        g = sp.add("g", density=RHO)
        sp["g", "g"] = laws.LinearViscoelastic.from_collision(tc=tc, e=0.5, mass=g.mass(R0))
        dt = tc / n
        sim = pydpm.Simulation(sp, gravity=(0, 0, 0), dt=dt, detection=pydpm.BruteForce())
        d = np.asarray(drift, float)
        sim.particles.add((0, 0, 0), R0, velocity=tuple(d + (0.5, 0, 0)), species="g")
        sim.particles.add((2 * R0 + 2.37 * dt, 0, 0), R0, velocity=tuple(d - (0.5, 0, 0)),
                          species="g")
        sim.run(time=4 * tc, progress=False)
        v = sim.particles.velocity
        return (v[1, 0] - v[0, 0]) / 1.0
    e0 = bounce((0, 0, 0))
    assert e0 == pytest.approx(0.5, rel=1e-3)
    for drift in ((0.8, 0, 0), (-0.6, 0, 0), (0, 0.7, -0.3), (0.3, -0.5, 0.9)):
        assert bounce(drift) == pytest.approx(e0, rel=1e-9)
