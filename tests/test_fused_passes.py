"""Engine._steps fuses the per-particle passes between two force passes: the closing half
kick of one step, the next step's kick and drift, the reset F = m g, T = 0 and the rebuild
test run in one pass. The fused passes must give the same numbers, bit for bit, as the
separate ones: here against the MPI driver's path (half_step / finish_step), which runs each
pass on its own, and against one step per run call (no pending kick between calls)."""
import numpy as np
import pytest

import pydpm
from pydpm import laws
from pydpm._ext import _config

FIELDS = ("position", "velocity", "angular_velocity", "force", "torque")


def bed(threads=0, predict=True):
    sp = pydpm.SpeciesMatrix(normal=laws.LinearViscoelastic(), tangential=laws.SlidingFriction())
    s = sp.add("g", 2500.0)
    sp["g", "g"] = laws.LinearViscoelastic.from_collision(tc=2e-4, e=0.6, mass=s.mass(1e-3)) | {
        "mu": 0.4}
    L = 0.016
    sim = pydpm.Simulation(sp, gravity=(0, 0, -9.81), domain=((0, 0, 0), (L, L, 0.03)),
                           periodic=(True, False, False), threads=threads)
    sim.add_walls(pydpm.box_walls((0, 0, 0), (L, L, 0.03), species="g")[2:])
    sim.engine.predict = predict
    rng = np.random.default_rng(11)
    g = np.arange(1.1e-3, L - 1e-3, 2.3e-3)
    x = np.array([(a, b, c) for c in np.arange(1.1e-3, 0.02, 2.3e-3) for b in g for a in g])
    sim.particles.add_many(x, rng.uniform(0.8e-3, 1e-3, len(x)), species="g",
                           velocity=rng.normal(0, 0.6, x.shape))
    sim.run(steps=1, progress=False)
    return sim


def by_halves(sim, steps):
    """The steps as the MPI driver takes them: no fused pass."""
    e = sim.engine
    for _ in range(steps):
        if e.half_step():
            e.rebuild()
        e.finish_step()


@pytest.mark.parametrize("predict", [True, False])
@pytest.mark.parametrize("threads", [0, 2])
def test_fused_passes_give_the_numbers_of_separate_ones(threads, predict):
    if threads and not _config.OPENMP:
        pytest.skip("built without OpenMP")
    steps = 400
    a = bed(threads, predict)
    r0 = a.engine.rebuilds
    a.run(steps=steps, progress=False)          # one block: every kick but the last is fused
    assert a.engine.rebuilds - r0 >= 3          # the rebuild test inside the fused pass fired
    b = bed(threads, predict)
    by_halves(b, steps)
    c = bed(threads, predict)
    for _ in range(steps):
        c.run(steps=1, progress=False)
    assert a.engine.step == b.engine.step == c.engine.step
    for name in FIELDS:
        pa = getattr(a.particles, name)
        np.testing.assert_array_equal(pa, getattr(b.particles, name), err_msg=name)
        np.testing.assert_array_equal(pa, getattr(c.particles, name), err_msg=name)
    # the bed moved: a lost or doubled kick would show
    assert np.abs(a.particles.velocity).max() > 1e-3


def test_hook_steps_keep_the_velocities_at_the_step_end():
    """A compiled CG hook reads v after its step; the steps it runs after are not fused.
    Its mean velocity profile must equal the one of the same run taken one step per call."""
    from pydpm.cg import Grid, runtime as rt
    from pydpm.cg.functions import Lucy

    def run(one_by_one):
        sim = bed()
        cg = rt.RuntimeCG(Grid("Z", domain=sim.domain, n=20), Lucy(2.5e-3), average="time",
                          fields=("density", "momentum"), every_steps=3)
        sim.writers.append(cg)
        if one_by_one:
            for _ in range(120):
                sim.run(steps=1, progress=False)
        else:
            sim.run(steps=120, progress=False)
        return sim, cg

    a, ca = run(False)
    b, cb = run(True)
    assert ca.compiled is not None and len(ca.times) == len(cb.times) >= 40
    np.testing.assert_array_equal(a.particles.velocity, b.particles.velocity)
    assert np.abs(ca.average.momentum).max() > 0
    np.testing.assert_array_equal(ca.average.momentum, cb.average.momentum)


@pytest.mark.parametrize("fuse", [False, True])
def test_halves_with_a_deferred_kick_match_the_separate_passes(fuse):
    """Engine.finish_step(defer_kick=True) leaves the closing kick pending
    (kick_is_pending) for the next half_step (with fuse: that pass also resets F = m g,
    T = 0, as the MPI loop runs it), or for flush_kick: after 300 steps, with rebuilds in
    between, bit for bit the separate passes."""
    steps = 300
    a = bed()
    by_halves(a, steps)
    b = bed()
    e = b.engine
    r0 = e.rebuilds
    for s in range(steps):
        if e.half_step(fuse):
            assert not e.kick_is_pending
            e.rebuild()
        e.finish_step(defer_kick=s < steps - 1 and s % 50 != 7)
        if s % 50 == 7:
            assert not e.kick_is_pending       # not deferred: v, w are end-of-step
        elif s < steps - 1:
            assert e.kick_is_pending
        if s % 61 == 3:
            e.flush_kick()
            assert not e.kick_is_pending
    assert e.rebuilds - r0 >= 3 and not e.kick_is_pending
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(a.particles, name), getattr(b.particles, name),
                                      err_msg=name)
