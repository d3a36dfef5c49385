"""Compiled runtime CG along a periodic axis (pydpm._ext.cg.Accumulator on the extended lattice,
folded onto the grid that spans the period; the pairs across the period scattered whole).

Oracle: the mean of post-processing evaluations of every step (cg.CG with the simulation's
periodic axes, minimum-image branch vectors and images of every item, on sim.contacts()),
through the engine's pair sums, the accumulator's own pair loop over light records, and on
two threads.
"""
import numpy as np
import pytest

import pydpm
from pydpm import cg

from test_cg_compiled import PostEachStep
from test_cg_pair_sums import FIELDS, compare, falling, linear_species
from test_cg_runtime import L

FUNCTIONS = {"lucy": cg.Lucy(2e-3), "linear": cg.Linear(2e-3), "gauss": cg.Gaussian(0.7e-3)}


def periodic_box(n=216, seed=4, threads=None):
    """n beads in a box periodic along all three axes, packed tighter than touching and let
    go without gravity: contacts at every orientation, many across each period."""
    species = linear_species(0.5, 0.3)
    B = 0.011
    kw = {} if threads is None else {"threads": threads}
    sim = pydpm.Simulation(species, domain=((0, 0, 0), (B, B, B)), periodic=(True,) * 3,
                           seed=seed, skin=3e-4, gravity=(0.0, 0.0, 0.0), **kw)
    rng = np.random.default_rng(seed)
    m = 6
    gx = (np.arange(m) + 0.5) * B / m
    X, Y, Z = np.meshgrid(gx, gx, gx, indexing="ij")
    pos = np.c_[X.ravel(), Y.ravel(), Z.ravel()][:n] + rng.uniform(-1e-4, 1e-4, (n, 3))
    sim.particles.add_many(pos, rng.uniform(0.9e-3, 1e-3, n), species="g",
                           velocity=rng.normal(0.0, 0.05, (n, 3)))
    sim.run(steps=20, progress=False)
    return sim, B


def run_pair(make, axis, f, fields, steps=10, use_sums=True, threads=None):
    a, b = make(), make()
    sim_a, sim_b = (a[0], b[0]) if isinstance(a, tuple) else (a, b)
    lo, hi = sim_a.domain
    grid = cg.Grid(axis, domain=(lo, hi), n=37)
    t_min = sim_a.time + 0.5 * sim_a.dt
    kw = {"fields": FIELDS} if fields == "stress" else {}
    comp = cg.RuntimeCG(grid, f, average="time", t_min=t_min, compiled=True, **kw)
    post = PostEachStep(comp.cg_for(sim_b), 1, t_min)
    sim_a.writers[:] = [comp]
    sim_b.writers[:] = [post]
    if threads is not None:
        sim_a.engine.set_threads(threads)
    sim_a.run(steps=1, progress=False)
    comp.compiled.use_pair_sums = use_sums
    sim_a.run(steps=steps, progress=False)
    sim_b.run(steps=steps + 1, progress=False)
    assert comp.average.meta["averaged"] == post.count == steps + 1
    return comp, post, sim_a


@pytest.mark.parametrize("fname", sorted(FUNCTIONS))
@pytest.mark.parametrize("fields", ["stress", "all"])
def test_periodic_axis_with_walls_equals_post_processing(fname, fields):
    # the falling column resolved along x (periodic): pairs across the x period, and wall
    # contacts with the base
    comp, post, sim = run_pair(falling, "X", FUNCTIONS[fname], fields)
    ref = post.mean()
    compare(comp.average, ref, 1e-12)
    assert np.abs(comp.average.contact_stress).max() > 0
    assert np.abs(comp.average.boundary_stress).max() > 0
    # the period's ends are one place
    for name, a in comp.average.data.items():
        assert np.allclose(a[0], a[-1], rtol=0, atol=1e-12 * max(np.abs(a).max(), 1e-300)), name


@pytest.mark.parametrize("fname", sorted(FUNCTIONS))
@pytest.mark.parametrize("axis", ["X", "Z"])
@pytest.mark.parametrize("use_sums", [True, False])
def test_fully_periodic_box_equals_post_processing(fname, axis, use_sums):
    comp, post, _ = run_pair(periodic_box, axis, FUNCTIONS[fname], "stress",
                             use_sums=use_sums)
    assert (comp.compiled.pair_sums is not None) == use_sums
    compare(comp.average, post.mean(), 1e-12)
    cs = comp.average.contact_stress
    assert np.abs(cs).max() > 0


def test_the_box_has_pairs_across_each_period():
    # the scenes above exercise the pairs across the period (the engine's pass adds their
    # s T to the correction rows n and n + 1 of its sums, pairsum.h; the accumulator's own
    # pair loops scatter them whole): many of them along every axis, on every step
    sim, B = periodic_box()
    for _ in range(3):
        sim.run(steps=4, progress=False)
        c = sim.contacts()
        m = c["j"] >= 0
        x = sim.particles.position
        for a in range(3):
            d = x[c["i"][m], a] - x[c["j"][m], a]
            assert int((np.abs(d) > 0.5 * B).sum()) > 20


@pytest.mark.parametrize("fname", ["lucy", "gauss"])
def test_periodic_axis_on_two_threads_equals_serial(fname):
    one = run_pair(lambda: periodic_box(threads=1), "Z", FUNCTIONS[fname], "stress")
    two = run_pair(lambda: periodic_box(threads=2), "Z", FUNCTIONS[fname], "stress")
    for name in one[0].average.data:
        assert np.array_equal(one[0].average.data[name], two[0].average.data[name]), name
    compare(two[0].average, two[1].mean(), 1e-12)


def test_grid_that_does_not_span_the_period_takes_the_general_path():
    sim, B = periodic_box()
    grid = cg.Grid("Z", domain=sim.domain, n=20, min=1e-3, max=B - 1e-3)
    comp = cg.RuntimeCG(grid, cg.Lucy(2e-3), average="time", fields=FIELDS)
    sim.writers[:] = [comp]
    sim.run(steps=2, progress=False)
    assert comp.compiled is None
    with pytest.raises(pydpm.ConfigurationError, match="lo to hi"):
        cg.RuntimeCG(grid, cg.Lucy(2e-3), average="time", compiled=True).attach_compiled(sim)
