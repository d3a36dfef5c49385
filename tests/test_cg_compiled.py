"""Compiled every-step runtime CG: the engine's step loop calls a cg.Accumulator (cg_hook.pxd).

The time average it accumulates must equal the mean of post-processing evaluations
(``cg.CG.evaluate`` on ``sim.contacts()``) of every evaluated step's state, to round-off; it must
not change the trajectory, continue across runs without double counting, compute only the
requested field groups, and fall back to the Python path where it does not apply.
"""
import numpy as np
import pytest

from pydpm import cg
from pydpm.errors import ConfigurationError

from test_cg_runtime import L, column


class PostEachStep:
    """A Python writer that coarse-grains every ``every_steps``-th step's state with the
    post-processing CG (records of that very step: the simulation records the last step of
    each block for writers that need contacts) and sums the additive fields."""

    needs_simulation = True
    needs_contacts = True
    every = None

    def __init__(self, c, every_steps, t_min):
        self.c, self.every_steps, self.t_min = c, every_steps, t_min
        self.sum, self.count, self.times = None, 0, []

    def write_simulation(self, sim):
        if sim.time < self.t_min:
            return
        r = cg.evaluate_simulation(self.c, sim)
        self.times.append(sim.time)
        if self.sum is None:
            self.sum = {k: np.array(v) for k, v in r.data.items()}
        else:
            for k in self.sum:
                self.sum[k] += r.data[k]
        self.count += 1

    def mean(self):
        return {k: v / self.count for k, v in self.sum.items()}


@pytest.fixture(scope="module")
def falling():
    sim = column(n=120, seed=5)
    sim.run(time=0.03, progress=False)          # falling and colliding: contacts and walls
    return sim


FUNCTIONS = {"lucy": cg.Lucy(2e-3), "gauss": cg.Gaussian(0.7e-3), "linear": cg.Linear(2e-3),
             "heaviside": cg.Heaviside(2e-3)}


@pytest.mark.parametrize("fname", sorted(FUNCTIONS))
@pytest.mark.parametrize("every", [1, 3])
def test_compiled_average_equals_post_processing_of_each_step(falling, fname, every):
    sim = falling
    f = FUNCTIONS[fname]
    grid = cg.Grid("Z", domain=((0, 0, -2e-3), (L, L, 0.03)), n=60)
    # the window starts after the current state: the run's first evaluation (recomputed forces
    # at the start of a run) is not one of the steps' own force passes
    t_min = sim.time + 0.5 * sim.dt
    comp = cg.RuntimeCG(grid, f, every_steps=every, average="time", t_min=t_min)
    post = PostEachStep(comp.cg_for(sim), every, t_min)
    sim.writers[:] = [comp, post]
    s0 = sim.engine.step
    try:
        sim.run(steps=12, progress=False)
    finally:
        sim.writers[:] = []
    assert comp.compiled is not None                       # the compiled path ran
    avg = comp.average
    assert avg.meta["averaged"] == post.count == 12 // every
    assert np.allclose(avg.time, np.mean(post.times), rtol=1e-14)
    ref = post.mean()
    assert set(avg.data) == set(ref)
    for name, b in ref.items():
        scale = max(np.abs(b).max(), 1e-300)
        assert np.abs(avg.data[name] - b).max() <= 1e-12 * scale, name
    # the test has teeth: contacts and wall contacts were coarse-grained
    assert np.abs(avg.contact_stress).max() > 0 and np.abs(avg.boundary_stress).max() > 0
    # the evaluation times include the run's first state if due (outside the window)
    assert comp.count == 12 // every + (s0 % every == 0)


def test_compiled_cg_does_not_change_the_trajectory():
    a, b = column(n=64, seed=2), column(n=64, seed=2)
    a.run(steps=200, progress=False)
    b.run(steps=200, progress=False)
    grid = cg.Grid("Z", domain=((0, 0, -2e-3), (L, L, 0.03)), n=40)
    rcg = cg.RuntimeCG(grid, cg.Lucy(2e-3), average="time")
    b.writers.append(rcg)
    a.run(steps=50, progress=False)
    b.run(steps=50, progress=False)
    assert rcg.compiled is not None and rcg.count == 51
    assert np.array_equal(a.particles.position, b.particles.position)
    assert np.array_equal(a.particles.velocity, b.particles.velocity)


def test_compiled_runs_continue_and_write_the_average(tmp_path):
    sim = column(n=64, seed=1)
    sim.run(steps=300, progress=False)
    grid = cg.Grid("Z", domain=((0, 0, 0), (L, L, 0.02)), n=30)
    comp = cg.RuntimeCG(grid, cg.Lucy(2e-3), every_steps=4, average="time",
                        file=tmp_path / "avg.stat")
    ref = cg.RuntimeCG(grid, cg.Lucy(2e-3), every_steps=4, average="time", compiled=False,
                       keep=True)
    sim.writers += [comp, ref]
    sim.run(steps=10, progress=False)
    sim.run(steps=14, progress=False)
    # steps 0, 4, ..., 24 of the two runs: once each (not twice at the runs' boundary)
    assert comp.count == ref.count == 7
    assert np.allclose(comp.times, ref.times, rtol=0, atol=1e-12 * sim.time)
    assert comp.compiled is not None and ref.compiled is None
    # the Python path evaluates with freshly computed forces where the block had none recorded
    # (the run's first step), the compiled path with each step's own: compare the later ones
    for name in ("density", "momentum", "momentum_flux"):
        a, b = comp.average.data[name], ref.average.data[name]
        assert np.abs(a - b).max() <= 1e-12 * np.abs(b).max(), name
    hdr, cols = cg.read_stat(tmp_path / "avg.stat")
    assert len(cols["density"]) == 30
    assert np.allclose(cols["density"], comp.average.density, rtol=1e-14)
    # latest: the state at the end of the run (evaluated there), coarse-grained when read
    assert comp.latest is not None and comp.latest.time == pytest.approx(sim.time)
    assert np.allclose(comp.latest.density, ref.latest.density, rtol=1e-12)
    comp.close()


def test_compiled_computes_only_the_requested_fields(falling):
    sim = falling
    grid = cg.Grid("Z", domain=((0, 0, -2e-3), (L, L, 0.03)), n=50)
    kin = cg.RuntimeCG(grid, cg.Lucy(2e-3), average="time", fields=("density", "velocity"))
    full = cg.RuntimeCG(grid, cg.Lucy(2e-3), average="time")
    sim.writers[:] = [kin, full]
    try:
        sim.run(steps=5, progress=False)
    finally:
        sim.writers[:] = []
    assert not kin.compiled.needs_contacts and full.compiled.needs_contacts
    assert set(kin.average.data) == {"density", "momentum"}
    for name in ("density", "momentum"):
        assert np.abs(kin.average.data[name] - full.average.data[name]).max() <= \
            1e-13 * np.abs(full.average.data[name]).max()
    assert np.allclose(kin.average.velocity, full.average.velocity, rtol=1e-12, atol=1e-14)
    assert "contact_stress" in full.average.data and "fabric" in full.average.data


def test_compiled_path_applies_only_where_it_can(falling):
    sim = falling
    z = cg.Grid("Z", domain=((0, 0, -2e-3), (L, L, 0.03)), n=20)
    xz = cg.Grid("XZ", domain=((0, 0, -2e-3), (L, L, 0.03)), n=(4, 20))
    # a periodic resolved axis is compiled where the grid spans the period (its first and
    # last points one place: tests/test_cg_periodic_axis.py), not on a part of it
    x = cg.Grid("X", domain=((0, 0, 0), (L, L, 0.03)), n=8, min=1e-3, max=L - 1e-3)
    x_all = cg.Grid("X", domain=((0, 0, 0), (L, L, 0.03)), n=8)
    cases = [cg.RuntimeCG(z, cg.Lucy(2e-3)),                          # snapshots: Python
             cg.RuntimeCG(z, cg.Lucy(2e-3), average="time", keep=True),
             cg.RuntimeCG(z, cg.Lucy(2e-3), average="time", species="g"),
             cg.RuntimeCG(xz, cg.Lucy(2e-3), average="time"),
             cg.RuntimeCG(x, cg.Lucy(2e-3), average="time"),           # periodic axis
             cg.RuntimeCG(z, cg.Lucy(2e-3), average="time", gradients=True),
             cg.RuntimeCG(z, cg.Lucy(2e-3), average="time", compiled=False)]
    for rcg in cases:
        assert rcg.attach_compiled(sim) is False
    assert cg.RuntimeCG(x_all, cg.Lucy(2e-3), average="time").attach_compiled(sim) is True
    with pytest.raises(ConfigurationError, match="compiled=True"):
        cg.RuntimeCG(xz, cg.Lucy(2e-3), average="time", compiled=True).attach_compiled(sim)
    with pytest.raises(ConfigurationError, match="compiled"):
        cg.RuntimeCG(z, cg.Lucy(2e-3), compiled="yes")


def test_too_many_compiled_objects_raise_and_leave_them_detached():
    sim = column(n=32, seed=3)
    grid = cg.Grid("Z", domain=((0, 0, -2e-3), (L, L, 0.03)), n=10)
    many = [cg.RuntimeCG(grid, cg.Lucy(2e-3), average="time") for _ in range(9)]
    sim.writers += many
    with pytest.raises(ValueError, match="at most 8"):
        sim.run(steps=2, progress=False)
    assert not any(w.compiled_active for w in many)
    sim.writers[:] = many[:2]
    sim.run(steps=2, progress=False)
    assert many[0].count == 3 and many[0].average.meta["averaged"] == 3
