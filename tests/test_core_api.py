"""Particle handler, species matrix, simulation set-up: behaviour and every bad input."""
import math

import numpy as np
import pytest

import pydpm
from pydpm import ConfigurationError, UnstableTimeStepWarning, laws


def species(mu=None):
    sp = pydpm.SpeciesMatrix()
    g = sp.add("glass", 2500.0)
    vals = laws.LinearViscoelastic.from_collision(tc=1e-4, e=0.8, mass=g.mass(1e-3))
    if mu is not None:
        vals["mu"] = mu
    sp["glass", "glass"] = vals
    return sp


# ------------------------------------------------------------------ particles
def test_add_many_grows_capacity_and_keeps_data():
    sim = pydpm.Simulation(species())
    p = sim.particles
    cap0 = p.capacity
    ids = []
    for k in range(100):
        ids.append(p.add((k, 0, 0), 1e-3, velocity=(0, k, 0), species="glass"))
    assert p.n == 100 and p.capacity >= 100 and p.capacity > cap0
    assert ids == list(range(100))
    np.testing.assert_array_equal(p.position[:, 0], np.arange(100))
    np.testing.assert_array_equal(p.velocity[:, 1], np.arange(100))
    assert p.mass[0] == pytest.approx(2500 * 4 / 3 * math.pi * 1e-9)
    assert p.inertia[0] == pytest.approx(0.4 * p.mass[0] * 1e-6)
    assert p.inv_mass[0] == pytest.approx(1 / p.mass[0])


def test_remove_keeps_ids_stable():
    sim = pydpm.Simulation(species())
    p = sim.particles
    p.add_many(np.c_[np.arange(10.0), np.zeros(10), np.zeros(10)], 1e-3, species="glass")
    p.remove([2, 5, 9])
    assert p.n == 7
    assert sorted(p.id.tolist()) == [0, 1, 3, 4, 6, 7, 8]
    for i, pid in zip(range(p.n), p.id):
        assert p.position[i, 0] == pid          # x was set to the id
    np.testing.assert_array_equal(p.index_of([8, 0]), [np.flatnonzero(p.id == 8)[0], 0])
    new = p.add((42, 0, 0), 1e-3, species="glass")
    assert new == 10                             # ids are never reused


def test_views_are_writable():
    sim = pydpm.Simulation(species())
    sim.particles.add((0, 0, 0), 1e-3, species="glass")
    sim.particles.velocity[0] = (1, 2, 3)
    assert sim.particles.buffers["velocity"][0].tolist() == [1, 2, 3]


@pytest.mark.parametrize("radius,msg", [(0.0, "radius"), (-1e-3, "radius"),
                                        (float("nan"), "radius"), (float("inf"), "radius")])
def test_bad_radius(radius, msg):
    sim = pydpm.Simulation(species())
    with pytest.raises(ConfigurationError, match=msg):
        sim.particles.add((0, 0, 0), radius, species="glass")


def test_bad_position_and_species():
    sim = pydpm.Simulation(species())
    with pytest.raises(ConfigurationError, match="position"):
        sim.particles.add((0, float("nan"), 0), 1e-3, species="glass")
    with pytest.raises(ConfigurationError, match="unknown species 'steel'"):
        sim.particles.add((0, 0, 0), 1e-3, species="steel")
    with pytest.raises(ConfigurationError, match="species index 3"):
        sim.particles.add_many(np.zeros((2, 3)), 1e-3, species=np.array([0, 3]))
    with pytest.raises(ConfigurationError, match="velocity"):
        sim.particles.add_many(np.zeros((2, 3)), 1e-3, velocity=np.zeros((3, 3)))


def test_fixed_particles_do_not_move():
    sim = pydpm.Simulation(species(), gravity=(0, 0, -9.81))
    sim.particles.add((0, 0, 0), 1e-3, species="glass", fixed=True)
    sim.particles.add((0, 0, 1.9e-3), 1e-3, species="glass")
    sim.run(time=0.01, progress=False)
    assert sim.particles.position[0].tolist() == [0, 0, 0]
    assert sim.particles.position[1, 2] > 1.9e-3     # pushed out of the overlap, resting on it


def test_2d_disks():
    sp = pydpm.SpeciesMatrix()
    sp.add("disk", 1000.0)
    sp["disk", "disk"] = {"stiffness": 1e3}
    sim = pydpm.Simulation(sp, dim=2, gravity=(0, -9.81, 0))
    sim.particles.add((0, 0, 0), 1e-2, species="disk")
    assert sim.particles.mass[0] == pytest.approx(1000 * math.pi * 1e-4)
    assert sim.particles.inertia[0] == pytest.approx(0.5 * sim.particles.mass[0] * 1e-4)
    with pytest.raises(ConfigurationError, match="z = 0"):
        sim.particles.add((0, 0, 1), 1e-2, species="disk")
    with pytest.raises(ConfigurationError, match="gravity"):
        pydpm.Simulation(sp, dim=2, gravity=(0, 0, -9.81))


# ------------------------------------------------------------------ species
def test_from_collision_and_back():
    m = 1e-5
    v = laws.LinearViscoelastic.from_collision(tc=1e-3, e=0.5, mass=m)
    assert v["dissipation"] == pytest.approx(-m * math.log(0.5) / 1e-3)
    assert laws.LinearViscoelastic.collision_time(v["stiffness"], v["dissipation"], m / 2) == \
        pytest.approx(1e-3)
    assert laws.LinearViscoelastic.restitution(v["stiffness"], v["dissipation"], m / 2) == \
        pytest.approx(0.5)


def test_unknown_pair_parameter_lists_valid_ones():
    sp = pydpm.SpeciesMatrix()
    sp.add("a", 1000.0)
    with pytest.raises(ConfigurationError, match="unknown parameter 'stifness'.*stiffness"):
        sp["a", "a"] = {"stifness": 1.0}


@pytest.mark.parametrize("vals,msg", [({"stiffness": -1.0}, "stiffness"),
                                      ({"stiffness": 1.0, "dissipation": -1}, "dissipation"),
                                      ({"stiffness": 1.0, "mu": -0.1}, "mu"),
                                      ({"stiffness": 1.0, "mu_static": 0.1, "mu_dynamic": 0.2},
                                       "mu_dynamic"),
                                      ({}, "stiffness")])
def test_bad_pair_values(vals, msg):
    sp = pydpm.SpeciesMatrix()
    sp.add("a", 1000.0)
    with pytest.raises(ConfigurationError, match=msg):
        sp["a", "a"] = vals


def test_bad_species():
    sp = pydpm.SpeciesMatrix()
    with pytest.raises(ConfigurationError, match="density"):
        sp.add("a", -1.0)
    sp.add("a", 1.0)
    with pytest.raises(ConfigurationError, match="exists"):
        sp.add("a", 2.0)
    with pytest.raises(ConfigurationError, match="unknown species"):
        sp["a", "b"] = {"stiffness": 1}


def test_mu_switches_friction_on_and_history_layout():
    sp = species()
    law, par, lay, used = sp.compile()
    assert lay["size"] == 0 and lay["tan"] == -1         # frictionless: no history at all
    sp2 = species(mu=0.4)
    law, par, lay, used = sp2.compile()
    assert lay["tan"] == 0 and lay["size"] == 3
    assert par[0, 0, laws.P["MUS"]] == 0.4 and par[0, 0, laws.P["MUD"]] == 0.4
    assert par[0, 0, laws.P["KT"]] == pytest.approx(2 / 7 * par[0, 0, laws.P["KN"]])


def test_harmonic_mixing_on_request_and_missing_pair_error():
    sp = pydpm.SpeciesMatrix()
    sp.add("a", 1000.0)
    sp.add("b", 3000.0)
    sp["a", "a"] = {"stiffness": 100.0, "dissipation": 1.0}
    sp["b", "b"] = {"stiffness": 300.0, "dissipation": 3.0}
    sim = pydpm.Simulation(sp, gravity=(0, 0, 0), dt=1e-5)
    sim.particles.add((0, 0, 0), 1e-3, species="a")
    sim.particles.add((1, 0, 0), 1e-3, species="b")
    with pytest.raises(ConfigurationError, match=r"pair \('a', 'b'\).*mix_missing"):
        sim.run(steps=1)
    sp.mix_missing()
    v = sp.pair_values("a", "b")
    assert v["stiffness"] == pytest.approx(2 * 100 * 300 / 400)
    assert v["dissipation"] == pytest.approx(2 * 1 * 3 / 4)
    sim.run(steps=1, progress=False)
    sp["a", "b"] = {"stiffness": 7.0}
    sp.mix_missing()                                   # explicit pairs are kept
    assert sp.pair_values("a", "b")["stiffness"] == 7.0


def test_wall_species_pair_required():
    sp = species()
    sp.add("steel", 7800.0)
    sim = pydpm.Simulation(sp)
    sim.add_wall(pydpm.InfinitePlane((0, 0, 1), species="steel"))
    sim.particles.add((0, 0, 1e-2), 1e-3, species="glass")
    with pytest.raises(ConfigurationError, match="steel"):
        sim.run(steps=1)


# ------------------------------------------------------------------ simulation set-up
def test_default_dt_is_tc_over_50():
    sim = pydpm.Simulation(species())
    sim.particles.add((0, 0, 0), 1e-3, species="glass")
    assert sim.dt == pytest.approx(1e-4 / 50, rel=1e-9)


def test_dt_warning_and_instability_error():
    sim = pydpm.Simulation(species(), dt=1e-4 / 8)
    sim.particles.add((0, 0, 0), 1e-3, species="glass")
    with pytest.warns(UnstableTimeStepWarning, match="8.0 steps"):
        sim.run(steps=1, progress=False)
    sim2 = pydpm.Simulation(species(), dt=0.7e-4)
    sim2.particles.add((0, 0, 0), 1e-3, species="glass")
    with pytest.raises(ConfigurationError, match="unstable"):
        sim2.run(steps=1)
    with pytest.raises(ConfigurationError, match="dt"):
        pydpm.Simulation(species(), dt=-1.0)


@pytest.mark.parametrize("kw,msg", [(dict(dim=4), "dim"), (dict(gravity=(0, 0)), "gravity"),
                                    (dict(periodic=(True, False, False)), "domain"),
                                    (dict(domain=((0, 0, 0), (1, -1, 1))), "domain"),
                                    (dict(skin=0.0), "skin"), (dict(max_overlap=0), "max_overlap")])
def test_bad_simulation_arguments(kw, msg):
    with pytest.raises(ConfigurationError, match=msg):
        pydpm.Simulation(species(), **kw)


def test_run_arguments():
    sim = pydpm.Simulation(species())
    sim.particles.add((0, 0, 0), 1e-3, species="glass")
    with pytest.raises(ConfigurationError, match="exactly one"):
        sim.run()
    with pytest.raises(ConfigurationError, match="steps"):
        sim.run(steps=-1)
    sim.run(steps=10, progress=False)
    assert sim.step == 10 and sim.time == pytest.approx(10 * sim.dt)


def test_callbacks_fire_on_trigger():
    sim = pydpm.Simulation(species(), gravity=(0, 0, 0))
    sim.particles.add((0, 0, 0), 1e-3, species="glass")
    steps, times = [], []
    sim.every(lambda s: steps.append(s.step), every_steps=7)
    sim.every(lambda s: times.append(s.time), every=10 * sim.dt)
    sim.run(steps=30, progress=False)
    assert steps == [0, 7, 14, 21, 28]
    np.testing.assert_allclose(times, np.arange(4) * 10 * sim.dt, rtol=1e-9)


def test_many_steps_per_call():
    """Python runs only between blocks: 50,000 steps of two particles are one compiled call."""
    sim = pydpm.Simulation(species(), gravity=(0, 0, 0))
    sim.particles.add((0, 0, 0), 1e-3, species="glass")
    sim.particles.add((0.1, 0, 0), 1e-3, species="glass")
    calls = []
    orig = sim._fire_events
    sim._fire_events = lambda **kw: (calls.append(sim.step), orig(**kw))
    sim.run(steps=50_000, progress=False)
    assert sim.step == 50_000
    assert calls == [0, 50_000]        # before the block and after it: nothing in between


def test_moving_wall_and_wall_force():
    sp = species()
    sim = pydpm.Simulation(sp, gravity=(0, 0, 0))
    w = sim.add_wall(pydpm.InfinitePlane((0, 0, 1), (0, 0, 0), species="glass",
                                         velocity=(0, 0, 0.05)))
    sim.particles.add((0, 0, 2e-3), 1e-3, species="glass")
    sim.run(time=0.04, progress=False)
    assert w.position[2] == pytest.approx(0.05 * sim.time, rel=1e-9)
    # the wall hits and pushes the particle upward
    v = sp.pair_values("glass", "glass")
    e_wall = laws.LinearViscoelastic.restitution(v["stiffness"], v["dissipation"],
                                                 sim.particles.mass[0])
    assert sim.particles.velocity[0, 2] == pytest.approx(0.05 * (1 + e_wall), rel=2e-3)


def test_oscillating_wall_position():
    sp = species()
    sim = pydpm.Simulation(sp, gravity=(0, 0, 0))
    w = sim.add_wall(pydpm.InfinitePlane((0, 0, 1), (0, 0, 0), species="glass"))
    w.oscillate(amplitude=1e-3, frequency=50.0)
    sim.particles.add((0, 0, 0.1), 1e-3, species="glass")
    sim.run(time=0.0033, progress=False)
    assert w.position[2] == pytest.approx(1e-3 * math.sin(2 * math.pi * 50 * sim.time),
                                          rel=1e-9)


def test_spatial_sort_keeps_ids_and_dynamics():
    def run(sort_every):
        sp = species(mu=0.4)
        sim = pydpm.Simulation(sp, gravity=(0, 0, -9.81), sort_every=sort_every,
                               domain=((0, 0, 0), (0.02, 0.02, 0.04)))
        sim.add_walls(pydpm.box_walls((0, 0, 0), (0.02, 0.02, 0.04), species="glass"))
        rng = np.random.default_rng(1)
        g = np.arange(1.2e-3, 0.02 - 1e-3, 2.5e-3)
        x = np.array([(a, b, c) for c in g for b in g for a in g])
        rng.shuffle(x)
        sim.particles.add_many(x, 1e-3, velocity=rng.normal(0, 0.05, x.shape),
                               species="glass")
        sim.run(steps=300, progress=False)
        o = np.argsort(sim.particles.id)
        return sim, sim.particles.position[o], sim.particles.velocity[o]
    a, xa, va = run(None)
    b, xb, vb = run(50)
    assert not np.array_equal(b.particles.id, np.sort(b.particles.id))   # it did reorder
    np.testing.assert_allclose(xb, xa, rtol=0, atol=1e-12)
    np.testing.assert_allclose(vb, va, rtol=0, atol=1e-9)


def test_sort_order_longest_puts_the_longest_axis_slowest():
    """sort_order="longest": in a box 4:1:2 the particles follow rows of cells with x (the
    most cells) slowest and y (the fewest) fastest, the dynamics are those of the unsorted
    run (to round-off), and a restart keeps the setting; a bad value is refused by name."""
    sp = species(mu=0.4)
    lo, hi = (0, 0, 0), (0.04, 0.01, 0.02)

    def build(**kw):
        sim = pydpm.Simulation(sp, gravity=(0, 0, -9.81), domain=(lo, hi), **kw)
        sim.add_walls(pydpm.box_walls(lo, hi, species="glass"))
        rng = np.random.default_rng(3)
        g = [np.arange(1.2e-3, h - 1e-3, 2.5e-3) for h in hi]
        x = np.array([(a, b, c) for c in g[2] for b in g[1] for a in g[0]])
        rng.shuffle(x)
        sim.particles.add_many(x, 1e-3, velocity=rng.normal(0, 0.05, x.shape),
                               species="glass")
        return sim
    a = build()
    b = build(sort_every=40, sort_order="longest")
    b.sort_particles()
    x = b.particles.position
    c = np.floor((x - x.min(axis=0)) / (2 * b.particles.interaction_radius.max())).astype(int)
    key = (c[:, 0] * (c[:, 2].max() + 1) + c[:, 2]) * (c[:, 1].max() + 1) + c[:, 1]
    assert np.all(np.diff(key) >= 0) and not np.all(np.diff(c[:, 2]) >= 0)
    a.run(steps=200, progress=False)
    b.run(steps=200, progress=False)
    oa, ob = np.argsort(a.particles.id), np.argsort(b.particles.id)
    np.testing.assert_allclose(b.particles.position[ob], a.particles.position[oa], rtol=0,
                               atol=1e-12)
    import tempfile
    from pydpm import io
    with tempfile.TemporaryDirectory() as d:
        io.save_restart(b, d + "/r.h5")
        r = io.load_restart(d + "/r.h5")
    assert r.sort_order == "longest" and r.sort_every == 40
    with pytest.raises(pydpm.ConfigurationError, match="sort_order"):
        pydpm.Simulation(sp, sort_order="xyz")


def test_run_leaves_the_garbage_collector_as_it_found_it():
    """Simulation.run turns cyclic garbage collection off inside each compiled block only
    (a rebuild within the block runs without it; callbacks between blocks run with it); on
    before a run, on after it; off before, still off after."""
    import gc
    sp = species(mu=0.4)
    sim = pydpm.Simulation(sp, gravity=(0, 0, -9.81))
    sim.add_wall(pydpm.InfinitePlane((0, 0, 1), (0, 0, 0), species="glass"))
    sim.particles.add((0, 0, 0.05), 1e-3, velocity=(0, 0, -2.0), species="glass")
    sim.particles.add((0.01, 0, 0.05), 1e-3, velocity=(0, 0, -2.0), species="glass")
    seen, in_block = [], []
    sim.every(lambda s: seen.append(gc.isenabled()), every_steps=500)
    sim.run(steps=1, progress=False)
    det = sim.detection
    build = det.build

    def spy(*a, **k):
        in_block.append(gc.isenabled())
        return build(*a, **k)
    det.build = spy
    assert gc.isenabled()
    sim.run(steps=2000, progress=False)
    # the falling spheres move past skin/2 many times: rebuilds inside the blocks
    assert len(in_block) >= 3 and not any(in_block)
    assert gc.isenabled() and seen and all(seen)
    gc.disable()
    try:
        sim.run(steps=10, progress=False)
        assert not gc.isenabled()
    finally:
        gc.enable()
