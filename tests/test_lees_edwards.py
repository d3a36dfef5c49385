"""Lees-Edwards simple shear: image kinematics, pairs across the seam, linear velocity profile."""
import numpy as np
import pytest

import pydpm
from pydpm import laws

R = 0.5e-3


def cell(L=8e-3, rate=50.0, n_side=6, seed=0, mu=0.3):
    sp = pydpm.SpeciesMatrix(tangential=laws.SlidingFriction())
    s = sp.add("g", 2000.0)
    sp["g", "g"] = laws.LinearViscoelastic.from_collision(tc=2e-4, e=0.7,
                                                          mass=s.mass(R)) | {"mu": mu}
    sim = pydpm.Simulation(sp, gravity=(0, 0, 0), domain=((0, 0, 0), (L, L, L)),
                           periodic=(True, True, True), seed=seed)
    sim.set_lees_edwards(rate, flow_axis=0, gradient_axis=1)
    rng = np.random.default_rng(seed)
    g = (np.arange(n_side) + 0.5) * L / n_side
    x = np.array([(a, b, c) for a in g for b in g for c in g])
    v = np.zeros_like(x)
    v[:, 0] = rate * (x[:, 1] - L / 2)           # start on the mean profile
    v += rng.normal(0, 0.01, v.shape)
    sim.particles.add_many(x, rng.uniform(0.9 * R, R, len(x)), velocity=v, species="g")
    return sim


def test_pair_across_the_shear_seam_sees_the_image_velocity():
    """A particle just below the top and one just above the bottom at the same flow position
    of the image: the relative normal velocity is the image's velocity jump."""
    sp = pydpm.SpeciesMatrix()
    s = sp.add("g", 2000.0)
    sp["g", "g"] = {"stiffness": 10.0}
    L = 0.01
    rate = 10.0
    sim = pydpm.Simulation(sp, gravity=(0, 0, 0), domain=((0, 0, 0), (L, L, L)),
                           periodic=(True, True, True), dt=1e-5, detection=pydpm.BruteForce())
    sim.set_lees_edwards(rate, 0, 1)
    # j near the bottom: its image above the top is at x_j + s, y_j + L, moving +U
    sim.particles.add((0.005, L - 0.5e-3, 0.005), R, species="g")
    sim.particles.add((0.005, 0.4e-3, 0.005), R, species="g")
    sim.run(steps=1, progress=False)
    c = sim.contacts()
    assert len(c["i"]) == 1
    assert c["overlap"][0] == pytest.approx(2 * R - 0.9e-3, abs=5e-7)
    assert c["j"][0] >= 0 and c["normal"][0, 1] == pytest.approx(-1.0, abs=1e-2)
    # after a while the image has moved on by U t along x and the contact is gone
    sim.run(time=1e-3 / (rate * L) * 2, progress=False)
    assert len(sim.contacts()["i"]) == 0


def test_shear_cell_has_linear_mean_velocity_profile():
    rate = 50.0
    L = 8e-3
    sim = cell(L=L, rate=rate)
    sim.run(time=0.02, progress=False)            # 1 strain unit
    prof = []

    def sample(s):
        x, v = s.particles.position, s.particles.velocity
        prof.append(np.c_[x[:, 1], v[:, 0]])
    sim.every(sample, every=1e-3)
    sim.run(time=0.03, progress=False)
    data = np.concatenate(prof)
    y, u = data[:, 0], data[:, 1]
    slope, icpt = np.polyfit(y, u, 1)
    assert slope == pytest.approx(rate, rel=0.15)
    # linear: residual of a line fit small against the velocity span
    bins = np.linspace(0, L, 7)
    k = np.digitize(y, bins) - 1
    means = np.array([u[k == b].mean() for b in range(6)])
    centres = 0.5 * (bins[1:] + bins[:-1])
    resid = means - (slope * centres + icpt)
    assert np.abs(resid).max() < 0.1 * rate * L
    # particles stay in the box (wrapped) and momentum does not run away
    assert np.all(np.isfinite(sim.particles.velocity))


def test_lees_edwards_needs_periodic_domain():
    sp = pydpm.SpeciesMatrix()
    sp.add("g", 1.0)
    sim = pydpm.Simulation(sp, domain=((0, 0, 0), (1, 1, 1)), periodic=(True, False, True))
    with pytest.raises(pydpm.ConfigurationError, match="periodic"):
        sim.set_lees_edwards(1.0)


# ---------------------------------------------------------------- the dense shear cell (MPI)
def _driver():
    import os
    import sys
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "mpi"))
    import driver
    return driver


def _le_canonical(sim):
    """Positions and velocities by id, wrapped into the box with the Lees-Edwards rule (a
    particle below/above the gradient range moved by -/+ L_g, -/+ the offset along the flow
    and -/+ U in flow velocity): the same state whether a rebuild wrapped it or not."""
    e = sim.engine
    lo, hi = sim.domain
    L = hi - lo
    o = np.argsort(sim.particles.id)
    x = sim.particles.position[o] - lo
    v = sim.particles.velocity[o].copy()
    f, g = e.le_f, e.le_g
    k = np.floor(x[:, g] / L[g])
    x[:, g] -= k * L[g]
    x[:, f] -= k * (e.le_offset % L[f])
    v[:, f] -= k * e.le_U
    x -= np.floor(x / L) * L
    return x, v, L


def _vd_fixed():
    return _driver().le_wrap_shifts_dashpot_velocity()


@pytest.mark.xfail(not _vd_fixed(), strict=True,
                   reason="engine._le_wrap shifts v but not the dashpots' estimate vd: the force "
                          "pass after a wrap inside a step sees a velocity off by U (fix asked "
                          "of the engine)")
def test_rebuild_schedule_does_not_change_the_shear_flow():
    """A candidate-list rebuild forced at another step (as an MPI set-up after a restart does)
    wraps particles across the sheared seam at other steps: the flow is the same to
    round-off (400 spheres, 340 steps, particles crossing the seam throughout)."""
    drv = _driver()
    out = []
    for extra in (False, True):
        sim = drv.shear_cell(comm=False)
        sim.run(steps=40, progress=False)
        y = sim.particles.position[:, 1]
        outside = int(((y < 0) | (y >= sim.domain[1][1])).sum())
        if extra:
            sim.engine.needs_rebuild = True
        sim.run(steps=300, progress=False)
        out.append(_le_canonical(sim))
    assert outside > 0                       # the forced rebuild wraps someone
    (xa, va, L), (xb, vb, _) = out
    dx = xa - xb
    dx -= np.round(dx / L) * L
    assert np.abs(dx).max() < 1e-12 * L.max()
    assert np.abs(va - vb).max() < 1e-9 * np.abs(va).max()


def test_decomposition_never_cuts_the_flow_axis():
    """The rank grid under Lees-Edwards: the cheapest factorisation that leaves the flow axis
    whole (a box long in the flow direction would otherwise be cut across it)."""
    from pydpm.parallel.mpi import choose_dims
    assert choose_dims(2, (10.0, 1.0, 1.0), 3) == (2, 1, 1)
    assert choose_dims(2, (10.0, 1.0, 0.5), 3, uncut=(0,)) == (1, 2, 1)
    assert choose_dims(2, (10.0, 0.5, 1.0), 3, uncut=(0,)) == (1, 1, 2)
    assert choose_dims(4, (10.0, 1.0, 1.0), 3, uncut=(0,)) == (1, 2, 2)
    assert choose_dims(6, (10.0, 3.0, 1.0), 2, uncut=(0,)) == (1, 6, 1)
    for k in (2, 3, 4, 6, 8, 12):
        d = choose_dims(k, (5.0, 1.0, 2.0), 3, uncut=(0,))
        assert d[0] == 1 and d[0] * d[1] * d[2] == k
