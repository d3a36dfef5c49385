"""Physics of the core against analytic results: linear law, free fall, friction, rolling.

Tolerances are stated per test; every test compares numbers, never text.
"""
import math

import numpy as np
import pytest

import pydpm
from pydpm import laws

R = 0.5e-3
RHO = 2000.0
TC = 5e-4


def two_particles(e=0.8, v=0.1, nper=50, gap_steps=0.37, predict=True, tangential=None,
                  detection=None):
    sp = pydpm.SpeciesMatrix(tangential=tangential)
    g = sp.add("g", RHO)
    sp["g", "g"] = laws.LinearViscoelastic.from_collision(tc=TC, e=e, mass=g.mass(R))
    dt = TC / nper
    sim = pydpm.Simulation(sp, gravity=(0, 0, 0), dt=dt,
                           detection=detection or pydpm.BruteForce())
    sim.engine.predict = predict
    # the gap closes after a non-integer number of steps (no alignment with step boundaries)
    gap = 2 * v * dt * (1 + gap_steps)
    sim.particles.add((0, 0, 0), R, velocity=(v, 0, 0), species="g")
    sim.particles.add((2 * R + gap, 0, 0), R, velocity=(-v, 0, 0), species="g")
    return sim


def collide(sim, v):
    """Run until the pair separates; return (restitution, contact duration by interpolating the
    overlap zero crossings)."""
    t_prev, d_prev = sim.time, 0.0
    t_in = t_out = None
    for _ in range(100000):
        sim.run(steps=1, progress=False)
        x = sim.particles.position
        ov = 2 * R - (x[1, 0] - x[0, 0])
        if t_in is None and ov > 0:
            t_in = t_prev + (sim.time - t_prev) * (-d_prev) / (ov - d_prev)
        if t_in is not None and ov <= 0:
            t_out = t_prev + (sim.time - t_prev) * d_prev / (d_prev - ov)
            break
        t_prev, d_prev = sim.time, ov
    vrel = sim.particles.velocity[1, 0] - sim.particles.velocity[0, 0]
    return vrel / (2 * v), t_out - t_in


@pytest.mark.parametrize("v", [0.01, 0.1, 0.5])
@pytest.mark.parametrize("e", [0.5, 0.8, 0.95])
def test_linear_restitution_and_collision_time_at_tc_over_50(e, v):
    sim = two_particles(e=e, v=v)
    e_num, tc_num = collide(sim, v)
    assert e_num == pytest.approx(e, rel=2e-3)          # within 0.2 %
    assert tc_num == pytest.approx(TC, rel=2e-3)


def test_restitution_independent_of_impact_speed():
    es = [collide(two_particles(v=v), v)[0] for v in (0.003, 0.03, 0.3, 0.6)]
    assert max(es) - min(es) < 1e-3


def test_plain_verlet_convention_is_first_order_predictor_second_order():
    """The half-step dashpot velocity (MercuryDPM/LAMMPS convention) makes the restitution
    error first order in dt; the predictor (with the stiffness-corrected dashpot velocity and
    the edge-resolved contact start and end) makes it at least second order (we get ~8 per
    halving, 9e-6 at t_c/50)."""
    err = {}
    for pred in (False, True):
        err[pred] = [abs(collide(two_particles(nper=n, predict=pred), 0.1)[0] - 0.8)
                     for n in (50, 100)]
    assert err[False][0] / err[False][1] == pytest.approx(2.0, rel=0.25)
    assert err[True][0] / err[True][1] > 3.5
    assert err[True][0] < 1e-4 < err[False][0] / 10


def test_elastic_collision_conserves_energy():
    sim = two_particles(e=1.0 - 1e-12, v=0.2)
    m = sim.particles.mass.copy()
    e0 = sim.particles.kinetic_energy()
    collide(sim, 0.2)
    assert sim.particles.kinetic_energy() == pytest.approx(e0, rel=1e-4)
    # momentum exactly conserved (Newton's third law in the pair loop)
    p = (m[:, None] * sim.particles.velocity).sum(axis=0)
    assert np.abs(p).max() < 1e-18


def test_collision_time_matches_law_helper():
    k, gam = laws.LinearViscoelastic.from_collision(TC, 0.7, 1e-6).values()
    assert laws.LinearViscoelastic.collision_time(k, gam, 0.5e-6) == pytest.approx(TC)
    assert laws.LinearViscoelastic.restitution(k, gam, 0.5e-6) == pytest.approx(0.7)


def test_free_fall_is_exact():
    sp = pydpm.SpeciesMatrix()
    sp.add("g", RHO)
    sp["g", "g"] = {"stiffness": 0.1}
    dt = 1e-4
    sim = pydpm.Simulation(sp, gravity=(0, 0, -9.81), dt=dt)
    sim.particles.add((0, 0, 1.0), R, velocity=(0.3, 0, 2.0), species="g")
    sim.run(steps=1234, progress=False)
    t = 1234 * dt
    assert sim.time == pytest.approx(t, rel=1e-12)
    np.testing.assert_allclose(sim.particles.position[0],
                               [0.3 * t, 0, 1.0 + 2.0 * t - 0.5 * 9.81 * t * t], rtol=1e-12)
    np.testing.assert_allclose(sim.particles.velocity[0], [0.3, 0, 2.0 - 9.81 * t], rtol=1e-12)


def sphere_on_plane(mu=0.3, v0=0.2, theta=0.0, kn=1e3, e=0.5, spin=0.0):
    """A sphere resting on a horizontal plane; gravity tilted by theta about y."""
    sp = pydpm.SpeciesMatrix(tangential=laws.SlidingFriction())
    s = sp.add("ball", RHO)
    m = s.mass(R)
    tc = 2e-4
    sp["ball", "ball"] = laws.LinearViscoelastic.from_collision(tc=tc, e=e, mass=2 * m) | {
        "mu": mu}
    g = 9.81
    grav = (g * math.sin(theta), 0, -g * math.cos(theta))
    sim = pydpm.Simulation(sp, gravity=grav, dt=tc / 50, detection=pydpm.BruteForce())
    sim.add_wall(pydpm.InfinitePlane((0, 0, 1), (0, 0, 0), species="ball"))
    # start at the static overlap so that there is no bounce
    kn_pair = sp.pair_values("ball", "ball")["stiffness"]
    ov = m * g * math.cos(theta) / kn_pair
    sim.particles.add((0, 0, R - ov), R, velocity=(v0, 0, 0), angular_velocity=(0, spin, 0),
                      species="ball")
    return sim


def test_sliding_sphere_starts_rolling_at_2v0_over_7_mu_g():
    mu, v0, g = 0.3, 0.2, 9.81
    sim = sphere_on_plane(mu=mu, v0=v0)
    t_star = 2 * v0 / (7 * mu * g)
    slip = []
    times = []
    while sim.time < 2 * t_star:
        sim.run(steps=10, progress=False)
        v = sim.particles.velocity[0, 0]
        w = sim.particles.angular_velocity[0, 1]
        slip.append(v - w * R)
        times.append(sim.time)
    slip = np.array(slip)
    times = np.array(times)
    k = np.argmax(slip < 1e-3 * v0)
    assert times[k] == pytest.approx(t_star, rel=0.03)
    assert sim.particles.velocity[0, 0] == pytest.approx(5 * v0 / 7, rel=0.01)


@pytest.mark.parametrize("ratio,rolls", [(0.7, True), (1.4, False)])
def test_incline_rolls_below_tan_theta_7mu_over_2(ratio, rolls):
    mu = 0.2
    theta = math.atan(ratio * 3.5 * mu)
    sim = sphere_on_plane(mu=mu, v0=0.0, theta=theta)
    sim.run(time=0.02, progress=False)
    v1, t1 = sim.particles.velocity[0, 0], sim.time
    sim.run(time=0.05, progress=False)
    a = (sim.particles.velocity[0, 0] - v1) / (sim.time - t1)
    g = 9.81
    slip = sim.particles.velocity[0, 0] - sim.particles.angular_velocity[0, 1] * R
    if rolls:
        assert a == pytest.approx(5 / 7 * g * math.sin(theta), rel=0.01)
        assert abs(slip) < 1e-3 * abs(sim.particles.velocity[0, 0])
    else:
        assert a == pytest.approx(g * (math.sin(theta) - mu * math.cos(theta)), rel=0.01)
        assert slip > 0.1 * sim.particles.velocity[0, 0]


def test_ball_bounces_off_plane_with_restitution():
    sp = pydpm.SpeciesMatrix()
    s = sp.add("ball", RHO)
    m = s.mass(R)
    # wall contact: m* = m, so set (tc, e) with mass 2 m (MercuryDPM's setter halves it)
    sp["ball", "ball"] = laws.LinearViscoelastic.from_collision(tc=TC, e=0.6, mass=2 * m)
    sim = pydpm.Simulation(sp, gravity=(0, 0, 0), dt=TC / 50, detection=pydpm.BruteForce())
    sim.add_wall(pydpm.InfinitePlane((0, 0, 1), (0, 0, 0), species="ball"))
    sim.particles.add((0, 0, R + 0.37 * 0.1 * TC / 50), R, velocity=(0, 0, -0.1),
                      species="ball")
    sim.run(time=3 * TC, progress=False)
    assert sim.particles.velocity[0, 2] == pytest.approx(0.06, rel=2e-3)
    assert sim.walls[0].force[2] == 0.0          # no contact any more


def test_wall_force_balances_weight_of_resting_bed():
    sp = pydpm.SpeciesMatrix()
    s = sp.add("ball", RHO)
    sp["ball", "ball"] = laws.LinearViscoelastic.from_collision(tc=2e-4, e=0.3,
                                                                mass=s.mass(R))
    sim = pydpm.Simulation(sp, gravity=(0, 0, -9.81), detection=pydpm.BruteForce())
    sim.add_wall(pydpm.InfinitePlane((0, 0, 1), (0, 0, 0), species="ball"))
    for k in range(3):
        sim.particles.add((0, 0, R + 2 * R * k * 0.999), R, species="ball")
    sim.run(time=0.05, progress=False)
    w = sim.particles.total_mass() * 9.81
    assert sim.walls[0].force[2] == pytest.approx(-w, rel=1e-4)
    assert sim.particles.kinetic_energy() < 1e-12


def test_rolling_friction_stops_rolling_sphere():
    sp = pydpm.SpeciesMatrix(tangential=laws.SlidingFriction(), rolling=laws.RollingFriction())
    s = sp.add("ball", RHO)
    m = s.mass(R)
    sp["ball", "ball"] = laws.LinearViscoelastic.from_collision(tc=2e-4, e=0.5, mass=2 * m) | {
        "mu": 0.5, "mu_rolling": 0.05, "rolling_dissipation": 0.0}
    sim = pydpm.Simulation(sp, gravity=(0, 0, -9.81), detection=pydpm.BruteForce())
    sim.add_wall(pydpm.InfinitePlane((0, 0, 1), (0, 0, 0), species="ball"))
    kn = sp.pair_values("ball", "ball")["stiffness"]
    v0 = 0.05
    sim.particles.add((0, 0, R - m * 9.81 / kn), R, velocity=(v0, 0, 0),
                      angular_velocity=(0, v0 / R, 0), species="ball")
    # rolling resistance torque mu_r F_n R* (R* = R for a wall) decelerates a rolling sphere at
    # a = mu_r g (5/7) (torque over the rolling inertia (7/5) m R^2 ... times R)
    a_expected = 0.05 * 9.81 * 5 / 7
    sim.run(time=0.02, progress=False)
    v1, t1 = sim.particles.velocity[0, 0], sim.time
    sim.run(time=0.02, progress=False)
    a = (v1 - sim.particles.velocity[0, 0]) / (sim.time - t1)
    assert a == pytest.approx(a_expected, rel=0.02)


def test_hgrid_and_brute_force_runs_are_identical():
    def run(det):
        sp = pydpm.SpeciesMatrix(tangential=laws.SlidingFriction())
        s = sp.add("g", RHO)
        sp["g", "g"] = laws.LinearViscoelastic.from_collision(tc=2e-4, e=0.5,
                                                              mass=s.mass(R)) | {"mu": 0.4}
        sim = pydpm.Simulation(sp, gravity=(0, 0, -9.81), detection=det, seed=3,
                               domain=((0, 0, 0), (0.01, 0.01, 0.02)))
        sim.add_walls(pydpm.box_walls((0, 0, 0), (0.01, 0.01, 0.02), species="g"))
        rng = np.random.default_rng(5)
        g = np.arange(R * 1.1, 0.01 - R, 2.2 * R)
        x = np.array([(a, b, c) for a in g for b in g for c in g[:4]])
        x += rng.uniform(-0.05 * R, 0.05 * R, x.shape)
        sim.particles.add_many(x, rng.uniform(0.5 * R, R, len(x)), species="g",
                               velocity=rng.uniform(-0.05, 0.05, x.shape))
        sim.run(steps=800, progress=False)
        return sim
    a = run(pydpm.HGrid())
    b = run(pydpm.BruteForce())
    c = run(pydpm.LinkedCell())
    np.testing.assert_array_equal(a.particles.position, b.particles.position)
    np.testing.assert_array_equal(a.particles.velocity, b.particles.velocity)
    np.testing.assert_array_equal(c.particles.position, b.particles.position)
