"""Runtime coarse-graining of live simulations and post-processing of saved output.

Exactness on a real (settled) packing: the momentum balance with the inertial term,
``-div(sigma_c + sigma_b) + rho g + t = sum_i m_i a_i phi(r - x_i)`` (a_i = F_i/m_i from the
engine's total forces), holds pointwise to round-off, also within one width of the base;
lithostatic stress, mass integral, particle-order independence, continuity in a flow.
"""
import math

import numpy as np
import pytest

import pydpm
from pydpm import cg, io, laws
from pydpm.cg import post
from pydpm.errors import ConfigurationError

R = 1e-3          # largest radius (m)
L = 0.01          # periodic box side (m)


def column(n=240, seed=3, tc=2e-3):
    """n beads (r in [0.8, 1] mm) dropped from a loose lattice onto a plane base z = 0, periodic
    in x and y."""
    species = pydpm.SpeciesMatrix(normal=laws.LinearViscoelastic(),
                                  tangential=laws.SlidingFriction())
    g = species.add("g", density=2000.0)
    species["g", "g"] = laws.LinearViscoelastic.from_collision(
        tc=tc, e=0.1, mass=g.mass(R)) | {"mu": 0.5}
    sim = pydpm.Simulation(species, domain=((0, 0, 0), (L, L, 0.05)),
                           periodic=(True, True, False), seed=seed, skin=3e-4)
    sim.add_wall(pydpm.InfinitePlane((0, 0, 1), (0, 0, 0), species="g"))
    m = 4
    gx = (np.arange(m) + 0.5) * L / m
    nz = -(-n // (m * m))
    X, Y, Z = np.meshgrid(gx, gx, 1.2e-3 + np.arange(nz) * 2.3e-3, indexing="ij")
    pos = np.c_[X.ravel(), Y.ravel(), Z.ravel()][:n]
    rng = np.random.default_rng(seed)
    pos[:, :2] += rng.uniform(-2e-4, 2e-4, (n, 2))
    sim.particles.add_many(pos, rng.uniform(0.8 * R, R, n), species="g")
    return sim


@pytest.fixture(scope="module")
def settled():
    sim = column()
    sim.run(time=0.3, progress=False)       # the column's bouncing mode has died out by then
    # "static": kinetic energy tiny compared with the potential energy scale m g h
    p = sim.particles
    scale = p.total_mass() * 9.81 * p.position[:, 2].max()
    assert p.kinetic_energy() < 1e-4 * scale
    return sim


def zgrid(sim, n=100, c=2e-3):
    top = sim.particles.position[:, 2].max() + R
    return cg.Grid("Z", domain=((0, 0, -c), (L, L, top + c)), n=n)


def inertial(grid, f, sim):
    """sum_i m_i a_i phi(r - x_i) with a_i = F_i/m_i (the 'momentum' of accelerations)."""
    p = sim.particles
    acc = p.force / p.mass[:, None]
    return cg.CG(grid, f, periodic=sim.periodic).evaluate(p.position, acc, p.mass,
                                                        p.radius).momentum


# ------------------------------------------------------------------------ exactness
@pytest.mark.parametrize("fname", ["lucy", "gauss"])
def test_momentum_balance_on_a_settled_packing(settled, fname):
    sim = settled
    f = cg.Lucy(2e-3) if fname == "lucy" else cg.Gaussian(0.7e-3)
    grid = zgrid(sim, 100, f.cutoff)
    rcg = cg.RuntimeCG(grid, f, gradients=True)
    res = rcg.evaluate(sim)
    body = res.density[:, None] * sim.gravity[None, :]
    t = res.boundary_force_density
    acc = inertial(grid, f, sim)
    resid = -res.stress_divergence + body + t - acc
    scale = np.abs(body).max()
    assert np.abs(resid).max() < 1e-10 * scale
    # the base layer is really tested: the wall traction is large within a width of z = 0
    near = grid.points[:, 0] < f.cutoff
    assert np.abs(t[near]).max() > 0.1 * scale
    # the packing is nearly static: the inertial term (elastic vibrations, a ~ delta omega^2)
    # is a correction, but without it the balance would fail far above round-off
    assert 1e-6 * scale < np.abs(acc).max() < 0.3 * scale


def test_momentum_balance_3d_grid(settled):
    sim = settled
    f = cg.Lucy(2.5e-3)
    top = sim.particles.position[:, 2].max() + R
    grid = cg.Grid("XYZ", domain=((0, 0, -f.cutoff), (L, L, top + f.cutoff)), n=(5, 5, 25))
    res = cg.RuntimeCG(grid, f, gradients=True).evaluate(sim)
    body = res.density[:, None] * sim.gravity[None, :]
    resid = -res.stress_divergence + body + res.boundary_force_density - inertial(grid, f, sim)
    assert np.abs(resid).max() < 1e-10 * np.abs(body).max()


def test_lithostatic_stress(settled):
    sim = settled
    f = cg.Lucy(2e-3)
    grid = zgrid(sim, 100)
    res = cg.RuntimeCG(grid, f).evaluate(sim)
    z = grid.points[:, 0]
    szz = res.stress[:, 2, 2]
    g = -sim.gravity[2]
    # integrated balance: sigma_zz(z) = int_z^top (rho g + sum m a_z phi) dz' (trapezoid)
    load = g * res.density + inertial(grid, f, sim)[:, 2]

    def above(q):
        return np.concatenate([np.cumsum((0.5 * (q[1:] + q[:-1]) * np.diff(z))[::-1])[::-1],
                               [0.0]])
    top = sim.particles.position[:, 2].max()
    bulk = (z > 3 * R) & (z < top - 3 * R)
    assert np.abs(szz - above(load))[bulk].max() < 2e-3 * szz[bulk].max()
    # rho_bulk g (h - z) with the bulk density and the fill height h = M / (rho_bulk A)
    rho_b = res.density[bulk].mean()
    h = sim.particles.total_mass() / (rho_b * L * L)
    lith = rho_b * g * (h - z)
    assert np.abs(szz - lith)[bulk].max() < 0.05 * szz[bulk].max()
    # compression positive
    assert szz[bulk].min() > 0


def test_integral_of_density_is_the_mass(settled):
    sim = settled
    M = sim.particles.total_mass()
    grid = zgrid(sim, 400)
    res = cg.RuntimeCG(grid, cg.Lucy(2e-3)).evaluate(sim)
    z = grid.points[:, 0]
    assert abs(np.trapezoid(res.density, z) * L * L - M) < 1e-6 * M
    box = cg.Grid("O", domain=((0, 0, 0), (L, L, 0.05)))
    o = cg.RuntimeCG(box, cg.Lucy(2e-3)).evaluate(sim)
    assert abs(o.density[0] * L * L * 0.05 - M) < 1e-12 * M


def test_results_do_not_depend_on_particle_order(settled):
    sim = settled
    grid = zgrid(sim, 60)
    rcg = cg.RuntimeCG(grid, cg.Lucy(2e-3))
    ref = rcg.evaluate(sim)
    perm = np.random.default_rng(0).permutation(sim.particles.n)
    sim.particles.reorder(perm)
    # the recorded contacts follow the reorder (test_contacts_are_fresh_after_reorder)
    try:
        new = rcg.evaluate(sim)
    finally:
        sim.particles.reorder(np.argsort(perm))
    for name in ("density", "momentum", "contact_stress", "boundary_stress", "fabric",
                 "boundary_force_density"):
        a, b = ref.data[name], new.data[name]
        assert np.abs(a - b).max() <= 1e-12 * max(np.abs(a).max(), 1e-300), name


def test_contacts_are_fresh_after_reorder():
    sim = column(n=64, seed=1)
    sim.run(time=0.02, progress=False)
    c0 = sim.contacts()
    ids = sim.particles.id.copy()
    ref = {tuple(sorted((ids[a], ids[b]))): np.abs(f) for a, b, f in
           zip(c0["i"], c0["j"], c0["force"]) if b >= 0}
    sim.particles.reorder(np.random.default_rng(0).permutation(sim.particles.n))
    c1 = sim.contacts()
    ids = sim.particles.id
    for a, b, f in zip(c1["i"], c1["j"], c1["force"]):
        if b >= 0:
            assert np.allclose(np.abs(f), ref[tuple(sorted((ids[a], ids[b])))])


def test_continuity_in_a_falling_column():
    """d rho/dt (central difference of two snapshots 2 dt apart) = -div p at the middle one."""
    sim = column(n=120, seed=5)
    sim.run(time=0.03, progress=False)          # falling and colliding
    f = cg.Lucy(2e-3)
    grid = cg.Grid("Z", domain=((0, 0, -2e-3), (L, L, 0.03)), n=120)
    c = cg.CG(grid, f, gradients=True, periodic=(True, True, False))
    p = sim.particles

    def rho():
        return c.evaluate(p.position, p.velocity, p.mass, p.radius).density
    r0 = rho()
    sim.run(steps=1, progress=False)
    mid = c.evaluate(p.position, p.velocity, p.mass, p.radius).density_rate
    sim.run(steps=1, progress=False)
    r2 = rho()
    drho = (r2 - r0) / (2 * sim.dt)
    assert np.abs(mid).max() > 0
    assert np.abs(drho - mid).max() < 2e-3 * np.abs(mid).max()


def test_continuity_over_a_step_at_round_off():
    """Mass balance over one time step of a flowing system, exactly: rho(t + dt) - rho(t) =
    -dt dJ/dz with J the mass flux of the step, sum m d_z/dt int_0^1 phi(z - z_i - s d_z) ds
    along each particle's displacement d (velocity Verlet moves it on a straight line). J is
    the contact-stress line integral of a pseudo-contact per particle (force m/dt along z,
    branch d, from its old to its new centre): the CG's density and its line integrals and
    their gradients agree to round-off, in a falling column with collisions."""
    sim = column(n=48, seed=3)
    sim.run(time=0.03, progress=False)          # falling and colliding
    p = sim.particles
    n, dt = p.n, sim.dt
    x0 = p.position.copy()
    sim.run(steps=1, progress=False)
    x1 = p.position.copy()
    d = x1 - x0
    per = np.array([L, L, 0.0])
    d[:, :2] -= per[:2] * np.round(d[:, :2] / per[:2])          # periodic x, y: the step
    assert np.abs(d[:, 2]).max() > 0
    grid = cg.Grid("Z", domain=((0, 0, -2e-3), (L, L, 0.03)), n=97)
    c = cg.CG(grid, cg.Lucy(2e-3), gradients=True, periodic=(True, True, False))
    zero, r = np.zeros((n, 3)), p.radius
    rho0 = c.evaluate(x0, zero, p.mass, r).density
    rho1 = c.evaluate(x1, zero, p.mass, r).density
    f = np.zeros((n, 3))
    f[:, 2] = p.mass / dt
    both = np.concatenate([x0 + d, x0])                          # i: new centre, j: old
    idx = np.arange(n)
    res = c.evaluate(both, np.zeros((2 * n, 3)), np.zeros(2 * n), np.concatenate([r, r]),
                     contacts=(idx, idx + n, f, x0 + 0.5 * d, d))
    dJ = res.data["contact_stress_gradient"][:, 2, 2, 2]
    rate = (rho1 - rho0) / dt
    scale = np.abs(rate).max()
    assert scale > 0
    assert np.abs(rate + dJ).max() < 1e-10 * scale
    # the flux of the step is the mid-step momentum to first order
    J = res.contact_stress[:, 2, 2]
    pm = c.evaluate(x0 + 0.5 * d, d / dt, p.mass, r).momentum[:, 2]
    assert np.abs(J - pm).max() < 1e-3 * np.abs(pm).max()


# ------------------------------------------------------------------------ the writer
def test_runtime_writer_matches_array_cg_and_writes_files(tmp_path):
    sim = column(n=64, seed=1)
    sim.run(steps=500, progress=False)
    grid = cg.Grid("Z", domain=((0, 0, 0), (L, L, 0.02)), n=30)
    rcg = cg.RuntimeCG(grid, cg.Lucy(2e-3), every_steps=5, file=tmp_path / "a.stat",
                       hdf5=tmp_path / "a.h5", keep=True)
    avg = cg.RuntimeCG(grid, cg.Lucy(2e-3), every_steps=5, average="time",
                       file=tmp_path / "avg.stat")
    sim.writers += [rcg, avg]
    sim.run(steps=20, progress=False)
    # evaluated at steps 0, 5, 10, 15, 20 of this run
    assert rcg.count == 5 and len(rcg.snapshots) == 5
    assert np.allclose(np.diff(rcg.times), 5 * sim.dt)
    # the latest equals an array-level evaluation of the same state (the writer's fused kernel
    # sums in another order: round-off)
    c = sim.contacts()
    pp = c["j"] >= 0
    p = sim.particles
    ref = cg.CG(grid, cg.Lucy(2e-3), periodic=(True, True, False)).evaluate(
        p.position, p.velocity, p.mass, p.radius,
        contacts=(c["i"][pp], c["j"][pp], c["force"][pp], c["point"][pp]),
        walls=(c["i"][~pp], c["force"][~pp], c["point"][~pp]))
    for name in ("density", "contact_stress", "boundary_stress", "momentum"):
        a, b = rcg.latest.data[name], ref.data[name]
        assert np.abs(a - b).max() <= 1e-12 * np.abs(b).max(), name
    assert rcg.latest.time == pytest.approx(sim.time)
    # time average = mean of the kept snapshots
    _times, rho = rcg.series("density")
    assert np.allclose(avg.average.density, rho.mean(axis=0), rtol=1e-12, atol=0)
    rcg.close()
    avg.close()
    hdr, cols = cg.read_stat(tmp_path / "a.stat")
    assert hdr["coordinates"] == "Z" and len(cols["density"]) == 5 * 30
    assert np.allclose(cols["density"][-30:], rcg.latest.density, rtol=1e-15)
    h5 = cg.read_hdf5(tmp_path / "a.h5")
    assert len(h5) == 5 and np.array_equal(h5[-1][1]["density"], rcg.latest.density)
    hdr, cols = cg.read_stat(tmp_path / "avg.stat")
    assert len(cols["density"]) == 30
    assert np.allclose(cols["density"], rho.mean(axis=0), rtol=1e-14)


@pytest.mark.parametrize("coords,n", [("Z", 50), ("XYZ", (4, 4, 9)), ("O", 1)])
def test_runtime_fast_path_equals_the_generic_cg(settled, coords, n):
    """RuntimeCG without a selection builds its items itself (fabric gathered per particle):
    every additive field and gradient equals cg.CG.evaluate's to round-off."""
    sim = settled
    grid = cg.Grid(coords, domain=((0, 0, -2e-3), (L, L, 0.02)), n=n)
    rcg = cg.RuntimeCG(grid, cg.Lucy(2e-3), gradients=coords != "O")
    fast = rcg.evaluate(sim)
    ref = cg.evaluate_simulation(rcg.cg_for(sim), sim)
    assert set(fast.data) == set(ref.data)
    for name, b in ref.data.items():
        tol = 1e-12 * max(np.abs(b).max(), 1e-300)
        assert np.abs(fast.data[name] - b).max() <= tol, name
    assert np.abs(fast.fabric).max() > 0 and fast.coordination_number.max() > 2


@pytest.mark.parametrize("fname", ["lucy", "gauss", "heaviside", "linear"])
@pytest.mark.parametrize("coords,n,grad", [("Z", 70, False), ("Z", 70, True), ("X", 30, False),
                                           ("XZ", (6, 20), False)])
def test_fused_kernel_paths_equal_the_generic_cg(settled, monkeypatch, fname, coords, n, grad):
    """The fused kernel's paths: the 1D regrouping (Z: the z axis is not periodic; with and
    without gradients), the direct scatter of pairs with tiny |r_z| (forced for all pairs by
    a huge tolerance) and the images across periodic faces of a resolved axis (X), for every
    function; each equals cg.CG.evaluate to round-off."""
    from pydpm.cg import runtime

    sim = settled
    f = {"lucy": cg.Lucy(2e-3), "gauss": cg.Gaussian(0.7e-3), "heaviside": cg.Heaviside(2e-3),
         "linear": cg.Linear(2e-3)}[fname]
    grid = cg.Grid(coords, domain=((0, 0, -2e-3), (L, L, 0.02)), n=n)
    ref = cg.evaluate_simulation(cg.RuntimeCG(grid, f, gradients=grad).cg_for(sim), sim)
    for tol in (runtime.REGROUP_TOL, 1e30):
        monkeypatch.setattr(runtime, "REGROUP_TOL", tol)
        fast = cg.RuntimeCG(grid, f, gradients=grad).evaluate(sim)
        for name, b in ref.data.items():
            scale = max(np.abs(b).max(), 1e-300)
            assert np.abs(fast.data[name] - b).max() <= 1e-11 * scale, (name, tol)
    assert np.abs(fast.contact_stress).max() > 0


def test_fused_kinetic_only_equals_the_generic_cg(settled):
    """contacts=False: particle fields only (the contact and wall fields are zero)."""
    sim = settled
    grid = cg.Grid("Z", domain=((0, 0, -2e-3), (L, L, 0.02)), n=70)
    fast = cg.RuntimeCG(grid, cg.Lucy(2e-3), contacts=False).evaluate(sim)
    p = sim.particles
    ref = cg.CG(grid, cg.Lucy(2e-3), periodic=sim.periodic).evaluate(
        p.position, p.velocity, p.mass, p.radius)
    for name, b in ref.data.items():
        assert np.abs(fast.data[name] - b).max() <= 1e-12 * max(np.abs(b).max(), 1e-300), name
    assert np.abs(fast.density).max() > 0 and not np.any(fast.contact_stress)


def test_runtime_cg_after_particles_were_removed():
    """Removing particles renumbers the engine's pairs but not the records of the last step:
    the fused path then recomputes the contacts (forces_valid is False) instead of reading
    stale records, and equals the generic CG on fresh contacts."""
    sim = column(n=64, seed=1)
    sim.run(time=0.02, progress=False)
    grid = cg.Grid("Z", domain=((0, 0, -2e-3), (L, L, 0.02)), n=40)
    rcg = cg.RuntimeCG(grid, cg.Lucy(2e-3))
    sim.writers.append(rcg)
    sim.run(steps=1, progress=False)                # recorded by the last step
    sim.writers.remove(rcg)
    sim.particles.remove_indices([0, 5, 17])
    fast = rcg.evaluate(sim)
    sim.engine.recorded = False                     # make sim.contacts() recompute too
    ref = cg.evaluate_simulation(rcg.cg_for(sim), sim)
    for name in ("density", "contact_stress", "boundary_stress", "fabric"):
        b = ref.data[name]
        assert np.abs(fast.data[name] - b).max() <= 1e-12 * np.abs(b).max(), name
    with pytest.raises(RuntimeError):
        sim.particles.remove_indices([1])
        sim.engine.cg_records()


def test_runtime_selection_and_validation():
    sim = column(n=32, seed=2)
    sim.run(steps=10, progress=False)
    grid = cg.Grid("Z", domain=((0, 0, 0), (L, L, 0.02)), n=10)
    low = cg.RuntimeCG(grid, cg.Lucy(2e-3), mask=lambda s: s.particles.position[:, 2] < 0.002)
    all_ = cg.RuntimeCG(grid, cg.Lucy(2e-3), species="g")
    f_low, f_all = low.evaluate(sim), all_.evaluate(sim)
    assert f_low.meta["selected"] < f_all.meta["selected"] == sim.particles.n
    with pytest.raises(AttributeError, match="unknown field 'densty'; fields are"):
        _ = f_low.densty
    with pytest.raises(ConfigurationError):
        cg.RuntimeCG(grid, cg.Lucy(2e-3), every=0.1, every_steps=2)
    with pytest.raises(ConfigurationError):
        cg.RuntimeCG(grid, cg.Lucy(2e-3), average="space")
    with pytest.raises(ConfigurationError):
        _ = cg.RuntimeCG(grid, cg.Lucy(2e-3)).average
    with pytest.raises(ConfigurationError):
        cg.RuntimeCG(grid, cg.Lucy(2e-3), mask=np.ones(3, bool)).evaluate(sim)
    # field names are checked when the writer is made, not when a run writes them
    with pytest.raises(ConfigurationError, match="unknown field 'densty'"):
        cg.RuntimeCG(grid, cg.Lucy(2e-3), fields=("density", "densty"))
    with pytest.raises(ConfigurationError, match="needs gradients=True"):
        cg.RuntimeCG(grid, cg.Lucy(2e-3), fields=("density_gradient",))
    with pytest.raises(ConfigurationError, match="at least one"):
        cg.RuntimeCG(grid, cg.Lucy(2e-3), fields=())
    assert cg.RuntimeCG(grid, cg.Lucy(2e-3), fields="density").fields == ("density",)
    assert cg.RuntimeCG(grid, cg.Lucy(2e-3), fields=("density_gradient",),
                        gradients=True).fields == ("density_gradient",)
    # along a periodic axis the grid domain must be the simulation's (it sets the period)
    bad = cg.Grid("Z", domain=((0, 0, 0), (L / 2, L, 0.02)), n=10)
    with pytest.raises(ConfigurationError, match="periodic axis x"):
        cg.RuntimeCG(bad, cg.Lucy(2e-3)).evaluate(sim)


# ------------------------------------------------------------------------ post-processing
@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    d = tmp_path_factory.mktemp("saved")
    sim = column(n=64, seed=4)
    sim.run(steps=1000, progress=False)
    sim.writers.append(io.HDF5(d / "run", every_steps=10))
    sim.writers.append(io.XBalls(str(d / "run"), every_steps=10))
    live = cg.RuntimeCG(cg.Grid("Z", domain=((0, 0, 0), (L, L, 0.02)), n=40), cg.Lucy(2e-3),
                        every_steps=10, keep=True)
    sim.writers.append(live)
    sim.run(steps=30, progress=False)
    for w in sim.writers:
        w.close()
    return d, sim, live


def test_post_hdf5_trajectory_equals_runtime(saved):
    d, sim, live = saved
    out = post.evaluate_trajectory(live.cg_for(sim), d / "run.h5")
    assert len(out) == len(live.snapshots) == 4
    for a, b in zip(out, live.snapshots):
        assert a.time == pytest.approx(b.time)
        for name in ("density", "momentum", "contact_stress", "boundary_stress"):
            assert np.allclose(a.data[name], b.data[name], rtol=1e-12,
                               atol=1e-12 * np.abs(b.data[name]).max())
    # the same snapshots fed through a RuntimeCG's write()
    again = cg.RuntimeCG(live.grid, live.function, periodic=sim.periodic, keep=True)
    with io.Trajectory(d / "run.h5") as traj:
        for snap in traj:
            again.write(snap)
    assert np.allclose(again.latest.contact_stress, live.latest.contact_stress, rtol=1e-12,
                       atol=1e-12 * np.abs(live.latest.contact_stress).max())
    avg = post.evaluate_trajectory(live.cg_for(sim), d / "run.h5", tmin=sim.time - 15 * sim.dt,
                                   average=True)
    assert avg.meta["averaged"] == 2


def test_post_mercury_data_fstat(saved):
    d, sim, live = saved
    out = post.evaluate_mercury(live.cg_for(sim), d / "run.data", d / "run.fstat",
                                density=2000.0)
    assert len(out) == 4
    b = live.snapshots[-1]
    a = out[-1]
    # .data has no masses: they are rebuilt from the density (exact up to round-off)
    for name in ("density", "contact_stress", "boundary_stress"):
        assert np.allclose(a.data[name], b.data[name], rtol=1e-10,
                           atol=1e-10 * np.abs(b.data[name]).max()), name
    with pytest.raises(ConfigurationError):
        post.evaluate_mercury(live.cg_for(sim), d / "run.data")      # no density


def test_cg_main_command_line(saved, tmp_path):
    d, _sim, live = saved
    out = tmp_path / "cli.stat"
    rc = post.cg_main([str(d / "run.h5"), "--coordinates", "Z", "--n", "40", "--function",
                       "lucy", "--width", "2e-3", "--out", str(out), "--min", "0",
                       "--max", "0.02", "--periodic", "xy"])
    assert rc == 0
    _hdr, cols = cg.read_stat(out)
    assert len(cols["density"]) == 4 * 40
    assert np.allclose(cols["density"][-40:], live.snapshots[-1].density, rtol=1e-12,
                       atol=1e-12 * live.snapshots[-1].density.max())
    out2 = tmp_path / "avg.stat"
    rc = post.cg_main([str(d / "run.data"), "--n", "40", "--width", "2e-3", "--density",
                       "2000", "--average", "--out", str(out2), "--tmin", "0"])
    assert rc == 0
    _hdr, cols = cg.read_stat(out2)
    assert len(cols["density"]) == 40
    assert post.cg_main([str(d / "missing.h5"), "--out", str(out2)]) != 0
    # --fields picks the columns; unknown names and grid sizes that do not fit are errors
    out3 = tmp_path / "some.stat"
    rc = post.cg_main([str(d / "run.h5"), "--n", "40", "--width", "2e-3", "--average",
                       "--fields", "density", "pressure", "--out", str(out3)])
    assert rc == 0
    _hdr, cols = cg.read_stat(out3)
    assert set(cols) == {"time", "z", "density", "pressure"}
    for bad in (["--fields", "densty"], ["--coordinates", "XZ", "--n", "3", "4", "5"],
                ["--coordinates", "XZ", "--min", "0", "0", "0"]):
        assert post.cg_main([str(d / "run.h5"), "--out", str(out3)] + bad) == 2


@pytest.mark.parametrize("threads", [0, 1])
def test_the_runtime_benchmark_pairs_every_variant_with_steps_without_cg(threads):
    # benchmarks/cg.py --runtime on a small scene: every compiled variant gets the median and
    # quartiles of its paired ratios (quartiles around the median), a step time and its
    # accumulation time; the scene's contacts are counted
    from pydpm.cg import runtime as rt
    r = rt.benchmark(n=400, npoints=20, steps=2, rounds=3, python_path=False, threads=threads)
    names = ("record", "lucy", "lucy_kinetic", "lucy_all", "lucy_x", "gauss", "gauss_kinetic")
    assert r["n"] == 400 and r["threads"] == threads and r["contacts_count"] > 0
    assert 0 < r["step"] < math.inf
    for k in names:
        q0, q1 = r["quartiles_" + k]
        assert q0 <= r["fraction_" + k] <= q1, k
        assert r["fraction_" + k] > -1.0 and 0 < r[k] < math.inf, k
    for k in names[1:]:
        assert r["acc_" + k] > 0, k
    assert "python" not in r
