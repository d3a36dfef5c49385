"""MPI domain decomposition: the same driver script serially and under ``mpirun -n 2``.

Each test runs tests/mpi/driver.py twice (plain python, then mpirun -n 2) and compares the
final states of all particles by id. Skipped, with the reason, where mpirun or mpi4py is
missing (``.ci/run`` installs Open MPI and mpi4py).
"""
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
DRIVER = os.path.join(HERE, "mpi", "driver.py")
ROOT = os.path.dirname(HERE)


def _mpi_ok():
    if shutil.which("mpirun") is None:
        return "mpirun not found (apt install openmpi-bin)"
    try:
        import mpi4py  # noqa: F401
    except ImportError:
        return "mpi4py not installed (pip install mpi4py)"
    return None


pytestmark = pytest.mark.skipif(_mpi_ok() is not None, reason=str(_mpi_ok()))


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = ROOT + os.pathsep + env.get("PYTHONPATH", "")
    env.setdefault("OMPI_ALLOW_RUN_AS_ROOT", "1")
    env.setdefault("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
    env.setdefault("OMPI_MCA_rmaps_base_oversubscribe", "1")
    env["OMP_NUM_THREADS"] = "1"
    env.pop("PYDPM_MPI_DIMS", None)
    return env


def run(args, ranks, **env):
    cmd = [sys.executable, DRIVER] + [str(a) for a in args]
    if ranks > 1:
        cmd = ["mpirun", "--oversubscribe", "-n", str(ranks)] + cmd
    else:
        cmd = cmd + ["--serial"]
    r = subprocess.run(cmd, env=dict(_env(), **env), capture_output=True, text=True,
                       timeout=900)
    assert r.returncode == 0, f"{' '.join(cmd)} failed:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"


def load(path):
    with np.load(path, allow_pickle=False) as f:
        return {k: f[k] for k in f.files}


def assert_same_state(a, b, rel):
    np.testing.assert_array_equal(a["id"], b["id"])
    for k in ("position", "velocity", "angular_velocity"):
        scale = max(np.abs(a[k]).max(), 1e-30)
        err = np.abs(a[k] - b[k]).max() / scale
        assert err <= rel, f"{k}: relative difference {err:.2e} > {rel:.0e}"


@pytest.mark.parametrize("scene", ["box", "periodic"])
def test_two_ranks_match_serial(scene, tmp_path):
    """1,200-1,500 frictional spheres, 1,500 steps (settling in a box; a bed drifting through
    the periodic x seam that the two ranks' cut runs along): the same particle states to
    round-off. Force sums are taken in another order on two ranks, so states agree to
    round-off, not bit for bit; the test allows 1e-9 of the largest value."""
    run([scene, 1500, tmp_path / "s.npz"], 1)
    run([scene, 1500, tmp_path / "p.npz"], 2)
    a, b = load(tmp_path / "s.npz"), load(tmp_path / "p.npz")
    assert int(b["ranks"]) == 2 and int(b["exchanges"]) >= 2
    # the incremental exchange ran and moved particles between the ranks
    assert int(b["fast_exchanges"]) >= 1 and float(b["migrated"]) > 0
    assert_same_state(a, b, 1e-9)
    assert int(a["n_contacts"]) == int(b["n_contacts"]) > 50
    np.testing.assert_allclose(b["kinetic"], a["kinetic"], rtol=1e-8)
    np.testing.assert_allclose(b["wall_force"], a["wall_force"],
                               atol=1e-9 * np.abs(a["wall_force"]).max())


def test_fused_passes_on_two_ranks_are_bitwise_the_separate_ones(tmp_path):
    """The MPI step loop's fused particle passes (Parallel.fuse_passes: the closing kick left
    pending for the next kick-drift pass, which also resets F = m g, T = 0) against the
    separate passes, on two ranks over 700 steps of the periodic bed (rebuilds and migrations
    in between): bit for bit the same states, contact forces and wall forces."""
    run(["periodic", 700, tmp_path / "f.npz"], 2)
    run(["periodic", 700, tmp_path / "u.npz", "--no-fuse"], 2)
    a, b = load(tmp_path / "f.npz"), load(tmp_path / "u.npz")
    assert int(a["fast_exchanges"]) >= 1 and float(a["migrated"]) > 0
    for k in ("id", "position", "velocity", "angular_velocity", "contact_force",
              "wall_force", "kinetic"):
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def test_step_flags_by_allreduce_match_serial(tmp_path):
    """The many-ranks path (step flags by an all-reduce, the refresh carries ghosts only),
    forced on two ranks: the same states as serial over 600 steps of the periodic bed."""
    run(["periodic", 600, tmp_path / "s.npz"], 1)
    run(["periodic", 600, tmp_path / "p.npz", "--flags-by-allreduce"], 2)
    a, b = load(tmp_path / "s.npz"), load(tmp_path / "p.npz")
    assert int(b["fast_exchanges"]) >= 1
    assert_same_state(a, b, 1e-9)


def test_mass_and_count_conserved_with_insertion_and_deletion(tmp_path):
    """Particles inserted at the top (the same particles and ids on every rank), deleted at the
    floor, migrating between the ranks as they fall: inserted - deleted = present, on one
    and on two ranks, and the two runs agree."""
    run(["flow", 3000, tmp_path / "s.npz"], 1)
    run(["flow", 3000, tmp_path / "p.npz"], 2)
    a, b = load(tmp_path / "s.npz"), load(tmp_path / "p.npz")
    for r in (a, b):
        assert r["b0_n_inserted"] > 50
        assert r["b1_n_removed"] > 0
        assert r["b0_n_inserted"] - r["b1_n_removed"] == len(r["id"])
    assert a["b0_n_inserted"] == b["b0_n_inserted"]
    assert int(b["fast_exchanges"]) >= 1 and float(b["migrated"]) > 0
    assert a["b1_n_removed"] == b["b1_n_removed"]
    np.testing.assert_allclose(b["b1_mass_removed"], a["b1_mass_removed"], rtol=1e-12)
    assert_same_state(a, b, 1e-8)


@pytest.mark.parametrize("first,second", [(2, 1), (1, 2)])
def test_restart_across_rank_counts(first, second, tmp_path):
    """A restart file written by `first` ranks and continued on `second` ranks gives the
    state of an uninterrupted serial run (to round-off)."""
    run(["box", 1600, tmp_path / "ref.npz"], 1)
    run(["box", 800, tmp_path / "half.npz", "--restart-out", tmp_path / "r.h5"], first)
    run(["box", 800, tmp_path / "end.npz", "--restart-in", tmp_path / "r.h5"], second)
    assert_same_state(load(tmp_path / "ref.npz"), load(tmp_path / "end.npz"), 1e-9)


def test_main_demo_unchanged_under_mpirun(tmp_path):
    """The main demo's scene (demos/d04_settle_box.py build(), not edited for MPI: 200 beads,
    writers every 0.05 s) run for 0.051 s on two ranks: rank 0 writes the same files as a
    serial run (.data, .fstat, .ene, VTK) with the same states to round-off."""
    from pydpm import io
    for ranks, out in ((1, tmp_path / "s"), (2, tmp_path / "p")):
        drv = tmp_path / f"drv{ranks}.py"
        drv.write_text(f"import sys\nsys.path.insert(0, {ROOT!r})\n"
                       f"from demos.d04_settle_box import build\n"
                       f"sim = build(200, out={str(out)!r})\n"
                       f"sim.run(time=0.051, progress=False)\n")
        cmd = [sys.executable, str(drv)]
        if ranks > 1:
            cmd = ["mpirun", "--oversubscribe", "-n", "2"] + cmd
        r = subprocess.run(cmd, env=_env(), capture_output=True, text=True, timeout=900)
        assert r.returncode == 0, r.stderr[-3000:]
    names = sorted(p.name for p in (tmp_path / "s").iterdir())
    assert names == sorted(p.name for p in (tmp_path / "p").iterdir())
    a = io.read_data(tmp_path / "s" / "settle_box.data")
    b = io.read_data(tmp_path / "p" / "settle_box.data")
    assert len(a) == len(b) == 2                 # t = 0, 0.05
    # the serial run never reorders (index order = id order); rank 0 writes in id order
    for sa, sb in zip(a, b):
        assert sa.time == pytest.approx(sb.time, abs=1e-12)
        np.testing.assert_allclose(sb.particles.position, sa.particles.position, atol=1e-12)
        np.testing.assert_allclose(sb.particles.velocity, sa.particles.velocity, atol=1e-9)
    assert np.abs(a[-1].particles.position - a[0].particles.position).max() > 1e-3   # moved


@pytest.mark.parametrize("n_old,emig,m", [(10, [2, 5, 9], 1), (10, [7, 8, 9], 1),
                                          (10, [0, 3], 5), (6, [0, 1, 2, 3, 4, 5], 0),
                                          (8, [1, 6], 2)])
def test_placement_fills_the_emigrants_rows(n_old, emig, m):
    """The incremental exchange's row plan: immigrants take the emigrants' rows first, the
    staying rows keep their place or move from the tail into a hole below the new count, and
    every new row [0, n_new) holds exactly one staying row or one immigrant."""
    from pydpm._ext import exchange as X
    e = np.asarray(emig, np.int64)
    imm, src, dst, newpos, n_new = X.placement(e, n_old, m)
    assert n_new == n_old - len(e) + m
    stay = np.setdiff1d(np.arange(n_old), e)
    assert (newpos[e] == -1).all()
    moved = dict(zip(src.tolist(), dst.tolist()))
    for r in stay:
        assert newpos[r] == moved.get(r, r)
    rows = np.concatenate([newpos[stay], imm])
    np.testing.assert_array_equal(np.sort(rows), np.arange(n_new))


@pytest.mark.parametrize("periodic", [(False, False, False), (True, True, False)])
def test_compiled_owner_and_ghost_selection_match_the_decomposition(periodic):
    """The compiled passes of the incremental exchange (owner cell, face band, ghosts per
    neighbour) select what Decomposition.owner and Decomposition.near select, on 4 ranks
    cut 2 x 2 with periodic seams."""
    from pydpm._ext import exchange as X
    from pydpm.parallel.mpi import Decomposition
    rng = np.random.default_rng(3)
    lo, hi = np.zeros(3), np.array([2.0, 1.0, 1.0])
    x = rng.uniform(lo, hi, (4000, 3))
    D = Decomposition((2, 2, 1), [np.array([0.9]), np.array([0.45]), np.zeros(0)], lo, hi,
                      periodic)
    band = 0.07
    per = np.asarray(periodic, np.int32)
    cutv = np.concatenate(D.cuts)
    coff = np.array([0, 1, 2, 2], np.int32)
    owner = np.empty(len(x), np.int64)
    X.classify(x, len(x), lo, hi, per, cutv, coff, np.array([2, 2, 1], np.int32), 0, owner)
    np.testing.assert_array_equal(owner, D.owner(x))
    for me in range(4):
        mine = np.ascontiguousarray(x[owner == me])
        cand = np.empty(len(mine), np.int32)
        mc = X.near_faces(mine, len(mine), D.box_lo[me], D.box_hi[me],
                          np.array([1, 1, 0], np.int32), band, cand)
        nbr = np.array([r for r in range(4) if r != me], np.int32)
        cnt = np.zeros(4, np.int64)
        got = X.ghost_select(mine, cand, mc, nbr, D.box_lo, D.box_hi, per, hi - lo, band, 4,
                             cnt)
        c = 0
        for r in range(4):
            want = np.flatnonzero(D.near(r, mine, band)) if r != me else np.zeros(0, int)
            np.testing.assert_array_equal(got[c:c + cnt[r]], want)
            c += cnt[r]
            if r != me:
                assert len(want) > 0


# ---------------------------------------------------------------- Lees-Edwards shear cell
SHEAR_STEPS = 400


def _le_state(d):
    """Positions and velocities (by id) wrapped into the box with the Lees-Edwards rule (a
    particle below/above the gradient range moved by -/+ L_g, -/+ the offset along the flow
    and -/+ U in flow velocity), so that two runs compare whether or not a rebuild has
    wrapped a particle yet. Flow x, gradient y (the driver's shear scene); box from 0."""
    sys.path.insert(0, os.path.join(HERE, "mpi"))
    import driver
    L = 2.9 * 0.5e-3 * np.asarray(driver.SHEAR_CELLS, float)
    x, v = d["position"].copy(), d["velocity"].copy()
    k = np.floor(x[:, 1] / L[1])
    x[:, 1] -= k * L[1]
    x[:, 0] -= k * (float(d["le_offset"]) % L[0])
    v[:, 0] -= k * float(d["le_U"])
    x -= np.floor(x / L) * L
    return x, v, L


def assert_same_shear_state(a, b, rel):
    np.testing.assert_array_equal(a["id"], b["id"])
    assert float(b["le_offset"]) == pytest.approx(float(a["le_offset"]), rel=1e-12)
    xa, va, L = _le_state(a)
    xb, vb, _ = _le_state(b)
    dx = xa - xb
    dx -= np.round(dx / L) * L
    assert np.abs(dx).max() <= rel * L.max(), f"position: {np.abs(dx).max():.2e} m"
    for name, p, q in (("velocity", va, vb),
                       ("angular_velocity", a["angular_velocity"], b["angular_velocity"])):
        err = np.abs(p - q).max() / np.abs(p).max()
        assert err <= rel, f"{name}: relative difference {err:.2e} > {rel:.0e}"
    # the same contacts with the same tangential springs and forces
    np.testing.assert_array_equal(a["contact_i"], b["contact_i"])
    np.testing.assert_array_equal(a["contact_j"], b["contact_j"])
    for k in ("contact_tangential_overlap", "contact_force"):
        scale = np.abs(a[k]).max()
        assert np.abs(a[k] - b[k]).max() <= rel * scale, k


def _seam_contacts(d):
    """Contacts between particles on opposite sides of the sheared seam (y far apart)."""
    _, _, L = _le_state(d)
    x, _, _ = _le_state(d)
    i = np.searchsorted(d["id"], d["contact_i"])
    j = np.searchsorted(d["id"], d["contact_j"])
    return int((np.abs(x[i, 1] - x[j, 1]) > 0.5 * L[1]).sum())


@pytest.fixture(scope="module")
def shear_serial(tmp_path_factory):
    out = tmp_path_factory.mktemp("shear") / "s.npz"
    run(["shear", SHEAR_STEPS, out], 1)
    return load(out)


@pytest.mark.parametrize("dims,cut", [(None, (1, 2, 1)), ("1,1,2", (1, 1, 2))])
def test_lees_edwards_two_ranks_match_serial(dims, cut, shear_serial, tmp_path):
    """The dense Lees-Edwards shear cell (400 frictional spheres, solid fraction ~0.5,
    U = 1 m/s, 400 steps) on two ranks cut along the gradient axis (chosen: the flow axis is
    never cut) or forced along the vorticity axis (by PYDPM_MPI_DIMS, the driver unchanged):
    particle states, contacts and their tangential springs as in serial to round-off (1e-9),
    with particles crossing the sheared seam (and so, cut along the gradient, migrating
    across it), contacts across it, particle count and mass conserved. The gradient-cut run
    re-balances at a 3 % drift (the cut moves while particles cross both it and the seam)
    and samples the mean velocity profile:
    linear with the imposed shear rate."""
    args = ["shear", SHEAR_STEPS, tmp_path / "p.npz"]
    env = {}
    if dims:
        env["PYDPM_MPI_DIMS"] = dims
    else:
        args += ["--profile-every", 20, "--rebalance", 0.03]
    run(args, 2, **env)
    a, b = shear_serial, load(tmp_path / "p.npz")
    assert tuple(b["dims"]) == cut
    assert_same_shear_state(a, b, 1e-9)
    assert len(b["id"]) == len(a["id"]) == 400
    assert float(b["mass"].sum()) == pytest.approx(float(a["mass"].sum()), rel=1e-14)
    assert int(b["fast_exchanges"]) >= 3
    assert float(b["le_crossings"]) >= 10                 # crossings of the sheared seam
    assert float(b["migrated"]) >= (float(b["le_crossings"]) if cut[1] == 2 else 1)
    assert _seam_contacts(a) == _seam_contacts(b) >= 10
    if not dims:
        assert int(b["rebalances"]) >= 1
        y, u = b["profile"][:, 0], b["profile"][:, 1]
        Ly = _le_state(b)[2][1]
        rate = float(b["le_U"]) / Ly
        assert len(y) >= 20 * 400 and y.min() > -0.05 * Ly and y.max() < 1.05 * Ly
        slope, icpt = np.polyfit(y, u, 1)
        assert slope == pytest.approx(rate, rel=0.1)
        bins = np.linspace(0.0, Ly, 6)
        k = np.clip(np.digitize(y, bins) - 1, 0, 4)
        means = np.array([u[k == m].mean() for m in range(5)])
        resid = means - (slope * 0.5 * (bins[1:] + bins[:-1]) + icpt)
        assert np.abs(resid).max() < 0.05 * float(b["le_U"])


def test_lees_edwards_refuses_a_cut_along_the_flow_axis(tmp_path):
    """Forcing the rank grid across the flow axis of a Lees-Edwards boundary is refused with
    an error naming the parameter and what is allowed."""
    cmd = ["mpirun", "--oversubscribe", "-n", "2", sys.executable, DRIVER, "shear", "10",
           str(tmp_path / "p.npz"), "--dims", "2,1,1"]
    r = subprocess.run(cmd, env=_env(), capture_output=True, text=True, timeout=300,
                       check=False)
    assert r.returncode != 0
    assert "dims: the Lees-Edwards flow axis 0 cannot be cut" in r.stderr


def _vd_fixed():
    sys.path.insert(0, os.path.join(HERE, "mpi"))
    import driver
    return driver.le_wrap_shifts_dashpot_velocity()


@pytest.mark.parametrize("first,second", [
    (2, 1),
    pytest.param(1, 2, marks=pytest.mark.xfail(
        not _vd_fixed(), strict=True,
        reason="the reading ranks rebuild at the restart point, wrapping particles across "
               "the sheared seam at another step than serial; engine._le_wrap leaves the "
               "dashpots' vd unshifted, so that changes the flow (fix asked of the engine)"))])
def test_lees_edwards_restart_across_rank_counts(first, second, shear_serial, tmp_path):
    """The shear cell's restart written after 200 steps by `first` ranks and continued for
    200 steps on `second` ranks: the state of the uninterrupted serial run (offset, particle
    states, contact springs across the seam) to round-off."""
    half = SHEAR_STEPS // 2
    run(["shear", half, tmp_path / "h.npz", "--restart-out", tmp_path / "r.h5"], first)
    run(["shear", half, tmp_path / "e.npz", "--restart-in", tmp_path / "r.h5"], second)
    assert_same_shear_state(shear_serial, load(tmp_path / "e.npz"), 1e-9)


def test_rebalancing_moves_the_cut_and_matches_serial(tmp_path):
    """896 spheres thrown at the floor of a box cut along z crowd into the lower cell: at a
    rebuild where the owned counts differ by more than 10 % from their mean the cut moves to
    the new median (the full re-distribution carries everything across): particle count
    conserved, counts balanced again, states as in serial to round-off."""
    run(["fall", 800, tmp_path / "s.npz"], 1)
    run(["fall", 800, tmp_path / "p.npz"], 2)
    a, b = load(tmp_path / "s.npz"), load(tmp_path / "p.npz")
    assert tuple(b["dims"]) == (1, 1, 2)
    assert int(b["rebalances"]) >= 1
    # the initial cut is the median of the lattice's heights, 14.7 mm; the particles fell
    assert float(b["cuts"][0]) < 0.0135
    assert float(b["imbalance"]) <= 0.1
    assert len(a["id"]) == len(b["id"]) == 896
    assert float(b["mass"].sum()) == pytest.approx(float(a["mass"].sum()), rel=1e-14)
    assert int(b["fast_exchanges"]) >= 5
    assert_same_state(a, b, 1e-9)
    assert int(a["n_contacts"]) == int(b["n_contacts"]) > 20


def test_set_dims_validates_the_rank_grid():
    """sim.parallel.set_dims: three positive integers with the rank count as product, else a
    ConfigurationError naming the parameter (one rank: MPI.COMM_SELF)."""
    from mpi4py import MPI

    import pydpm
    from pydpm.parallel.mpi import Parallel
    sp = pydpm.SpeciesMatrix()
    sp.add("g", 1000.0)
    sim = pydpm.Simulation(sp, comm=False)
    hook = sys.excepthook
    try:
        par = Parallel(sim, MPI.COMM_SELF)
    finally:
        sys.excepthook = hook               # Parallel aborts the job on uncaught errors
    assert par.set_dims((1, 1, 1)).user_dims == (1, 1, 1)
    assert par.set_dims(["1", " 1", "1 "]).user_dims == (1, 1, 1)
    for bad in ((2, 1, 1), (1, 1), (0, 1, 1), ("a", 1, 1), 3):
        with pytest.raises(pydpm.ConfigurationError, match="dims"):
            par.set_dims(bad)
