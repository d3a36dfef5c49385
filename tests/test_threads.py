"""Threaded mode (OpenMP): the state after a run does not depend on the number of threads."""
import numpy as np
import pytest

import pydpm
from pydpm import laws
from pydpm._ext import _config


def run(threads, steps=600):
    sp = pydpm.SpeciesMatrix(tangential=laws.SlidingFriction(), rolling=laws.RollingFriction())
    s = sp.add("g", 2500.0)
    sp["g", "g"] = laws.LinearViscoelastic.from_collision(tc=2e-4, e=0.6, mass=s.mass(1e-3)) | {
        "mu": 0.4, "mu_rolling": 0.02}
    L = 0.02
    sim = pydpm.Simulation(sp, gravity=(0, 0, -9.81), domain=((0, 0, 0), (L, L, 0.04)),
                           periodic=(True, False, False), threads=threads)
    sim.add_walls(pydpm.box_walls((0, 0, 0), (L, L, 0.04), species="g")[2:])
    sim.walls[0].set_velocity((0, 0, 0), (0, 0, 0))
    rng = np.random.default_rng(4)
    g = np.arange(1.1e-3, L - 1e-3, 2.3e-3)
    x = np.array([(a, b, c) for c in np.arange(1.1e-3, 0.03, 2.3e-3) for b in g for a in g])
    sim.particles.add_many(x, rng.uniform(0.8e-3, 1e-3, len(x)), species="g",
                           velocity=rng.normal(0, 0.1, x.shape))
    sim.run(steps=steps, progress=False)
    return sim


@pytest.mark.skipif(not _config.OPENMP, reason="built without OpenMP")
def test_one_and_two_threads_give_identical_states():
    a = run(1)
    b = run(2)
    assert a.engine.rebuilds > 1
    for name in ("position", "velocity", "angular_velocity", "force", "torque"):
        np.testing.assert_array_equal(getattr(a.particles, name), getattr(b.particles, name))
    np.testing.assert_array_equal(a.walls[0].force, b.walls[0].force)


def test_threaded_mode_matches_serial_to_round_off():
    a = run(0, steps=200)
    b = run(1, steps=200)
    np.testing.assert_allclose(b.particles.position, a.particles.position, rtol=0, atol=1e-12)
    np.testing.assert_allclose(b.particles.velocity, a.particles.velocity, rtol=0, atol=1e-8)


def test_bad_thread_count():
    sp = pydpm.SpeciesMatrix()
    sp.add("g", 1.0)
    with pytest.raises(pydpm.ConfigurationError, match="threads"):
        pydpm.Simulation(sp, threads=-1)


def _bed(threads, shuffle, steps=300):
    """A frictional bed in a box (linear + sliding friction: the fast kernels), particles in
    lattice order (the pair list runs along the particle order) or shuffled."""
    sp = pydpm.SpeciesMatrix(normal=laws.LinearViscoelastic(), tangential=laws.SlidingFriction())
    s = sp.add("g", 2500.0)
    sp["g", "g"] = laws.LinearViscoelastic.from_collision(tc=3e-4, e=0.7, mass=s.mass(1e-3)) | {
        "mu": 0.4}
    L, H = 0.03, 0.03
    sim = pydpm.Simulation(sp, gravity=(0, 0, -9.81), domain=((0, 0, 0), (L, L, H)),
                           threads=threads)
    sim.engine.predict = False
    sim.add_walls(pydpm.box_walls((0, 0, 0), (L, L, H), species="g"))
    rng = np.random.default_rng(11)
    g = np.arange(1.1e-3, L - 1e-3, 2.15e-3)
    x = np.array([(a, b, c) for c in np.arange(1.1e-3, 0.02, 2.15e-3) for b in g for a in g])
    if shuffle:
        x = x[rng.permutation(len(x))]
    sim.particles.add_many(x, rng.uniform(0.9e-3, 1e-3, len(x)), species="g",
                           velocity=rng.normal(0, 0.05, x.shape))
    sim.run(steps=steps, progress=False)
    return sim


@pytest.mark.skipif(not _config.OPENMP, reason="built without OpenMP")
@pytest.mark.parametrize("shuffle", [False, True], ids=["phased", "buffered"])
def test_threaded_fast_path_both_layouts_identical_for_1_2_3_threads(shuffle):
    """The threaded fast path scatters two runs of pair chunks in parallel (each in chunk
    order), then the two separator chunks, straight into the forces when no particle is in
    two runs or two separators (the pair list follows the particle order), else into chunk
    buffers added in chunk order; wall contacts go in chunks
    cut between particles. Either way 1, 2 and 3 threads give identical states and wall
    forces, and the serial run agrees to round-off."""
    runs = [_bed(k, shuffle) for k in (1, 2, 3)]
    lay = runs[0].engine.thread_layout()
    assert lay["phased"] is (not shuffle)
    assert (lay["gathered"] > 0) is shuffle
    cuts = lay["wall_cuts"]
    assert cuts[-1] == runs[0].engine.nq and all(a <= b for a, b in zip(cuts, cuts[1:]))
    assert runs[0].engine.fast_passes > 250
    for sim in runs[1:]:
        for name in ("position", "velocity", "angular_velocity", "force", "torque"):
            np.testing.assert_array_equal(getattr(runs[0].particles, name),
                                          getattr(sim.particles, name), err_msg=name)
        for wa, wb in zip(runs[0].walls, sim.walls):
            np.testing.assert_array_equal(wa.force, wb.force)
    ser = _bed(0, shuffle)
    # only the summation order differs (bed at rest within ~0.1 mm/s after 300 steps)
    np.testing.assert_allclose(runs[0].particles.position, ser.particles.position, rtol=0,
                               atol=1e-13)
    np.testing.assert_allclose(runs[0].particles.velocity, ser.particles.velocity, rtol=0,
                               atol=1e-10)
    wf = np.array([w.force for w in ser.walls])
    np.testing.assert_allclose(np.array([w.force for w in runs[0].walls]), wf, rtol=1e-9,
                               atol=1e-12 * np.abs(wf).max())


def test_openmp_wait_default_and_user_choice():
    """pydpm sets GOMP_SPINCOUNT=5000 before its compiled modules load (libgomp reads it
    then), unless the environment already has a wait policy."""
    import os
    import subprocess
    import sys
    code = "import os, pydpm; print(pydpm.OPENMP_WAIT, os.environ.get('GOMP_SPINCOUNT'))"
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT")}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "{'GOMP_SPINCOUNT': '5000'} 5000", out
    env["OMP_WAIT_POLICY"] = "passive"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "{'OMP_WAIT_POLICY': 'passive'} None", out
