"""Threaded rebuild (OpenMP): the detector's pair list, the grid it builds, and the engine's
candidate lists with their carried history are the same for serial mode and any thread count
(the work is cut into runs of the serial order, each into its own buffer, concatenated in
order)."""
import numpy as np
import pytest

import pydpm
from pydpm import laws
from pydpm._ext import _config
from pydpm.detection import BruteForce, HGrid, LinkedCell

pytestmark = pytest.mark.skipif(not _config.OPENMP, reason="built without OpenMP")


def _poly_scene(n, dim, seed=5):
    """Polydisperse (interaction diameters 0.3..3, log-uniform) in a box periodic on x and y."""
    rng = np.random.default_rng(seed)
    L = (n * 6.0) ** (1.0 / dim)
    x = rng.uniform(0, L, (n, 3))
    if dim == 2:
        x[:, 2] = 0.0
    r = 0.5 * np.exp(rng.uniform(np.log(0.3), np.log(3.0), n))
    return x, r, np.zeros(3), np.full(3, L), (True, True, False)


@pytest.mark.parametrize("dim", [3, 2])
@pytest.mark.parametrize("make", [lambda: HGrid(), lambda: HGrid(search="bottom_up"),
                                  lambda: LinkedCell()], ids=["top_down", "bottom_up", "linked"])
def test_pair_list_identical_for_serial_and_1_2_3_threads(dim, make):
    x, r, lo, hi, per = _poly_scene(12000 if dim == 3 else 8000, dim)
    ref = make()
    ref.build(x, r, lo, hi, per, dim)
    i0, j0, m0 = ref.pairs()
    assert ref.threads == 0 and len(i0) > 2000
    if isinstance(ref, HGrid) and ref.search == "top_down" and dim == 3:
        assert len(ref.cell_sizes_) >= 2          # cross-level queries are cut into runs too
        assert np.any(m0[:, 0] != 0) and np.any(m0[:, 1] != 0)   # pairs across both seams
    for th in (1, 2, 3):
        det = make()
        det.threads = th
        det.build(x, r, lo, hi, per, dim)
        for name in ("sx", "sidx", "cstart", "level", "count", "maxr"):
            np.testing.assert_array_equal(getattr(det._grid, name), getattr(ref._grid, name),
                                          err_msg=name)
        i, j, m = det.pairs()
        assert i.dtype == np.int32 and m.dtype == np.int8 and m.shape == (len(i), 3)
        np.testing.assert_array_equal(i, i0)
        np.testing.assert_array_equal(j, j0)
        np.testing.assert_array_equal(m, m0)
        i, j, m = det.pairs()                     # the second call reuses the buffers
        np.testing.assert_array_equal(i, i0)


def test_threaded_pairs_match_brute_force():
    x, r, lo, hi, per = _poly_scene(3000, 3, seed=9)
    det = HGrid()
    det.threads = 2
    det.build(x, r, lo, hi, per, 3)
    bf = BruteForce()
    bf.build(x, r, lo, hi, per, 3)

    def keyed(p):
        i, j, m = p
        a, b = np.minimum(i, j), np.maximum(i, j)
        s = np.where((i <= j)[:, None], m, -m).astype(np.int64)
        return set(zip(a.tolist(), b.tolist(), map(tuple, s.tolist())))

    got, want = keyed(det.pairs()), keyed(bf.pairs())
    assert len(got) == len(det.pairs()[0]) and got == want and len(want) > 500


def test_detector_threads_validated():
    det = HGrid()
    with pytest.raises(pydpm.ConfigurationError, match="threads"):
        det.threads = -1
    with pytest.raises(pydpm.ConfigurationError, match="threads"):
        det.threads = 1.5


def _bed(threads):
    """5000 frictional spheres (radii 0.8..1 mm) in a box periodic on x with a floor and side
    walls, shaken for 60 steps so that the contacts carry tangential history."""
    sp = pydpm.SpeciesMatrix(normal=laws.LinearViscoelastic(), tangential=laws.SlidingFriction())
    s = sp.add("g", 2500.0)
    sp["g", "g"] = laws.LinearViscoelastic.from_collision(tc=2e-4, e=0.7, mass=s.mass(1e-3)) | {
        "mu": 0.4}
    L, W, H = 0.05, 0.04, 0.03
    sim = pydpm.Simulation(sp, gravity=(0, 0, -9.81), domain=((0, 0, 0), (L, W, H)),
                           periodic=(True, False, False), threads=threads)
    sim.add_walls(pydpm.box_walls((0, 0, 0), (L, W, H), species="g")[2:])
    rng = np.random.default_rng(2)
    g = np.arange(1.0e-3, L - 0.9e-3, 1.9e-3)
    gy = np.arange(1.0e-3, W - 0.9e-3, 1.9e-3)
    x = np.array([(a, b, c) for c in np.arange(1.0e-3, 0.016, 1.9e-3) for b in gy for a in g])
    x += rng.uniform(-1e-4, 1e-4, x.shape)
    sim.particles.add_many(x, rng.uniform(0.8e-3, 1e-3, len(x)), species="g",
                           velocity=rng.normal(0, 0.2, x.shape))
    sim.run(steps=60, progress=False)
    return sim


def test_engine_lists_and_history_identical_for_serial_and_threads():
    """One state with history; the rebuild from it (detection, orientation and (i, j) order,
    history merge, wall scan) gives the same lists and history rows for threads 0, 1, 2, 3,
    also with ghost rows (nlocal < n: pairs of two ghosts dropped, no ghost wall contacts)."""
    sim = _bed(2)
    e = sim.engine
    assert e.n >= 4096
    e.rebuild()
    h0 = e.history()
    assert len(h0["pair_key"]) > 8000 and len(h0["wall_key"]) > 500
    assert np.count_nonzero(h0["pair_history"]) > 100    # tangential springs carried
    x0 = np.array(sim.particles.position)
    for nloc in (e.n, e.n - 700):
        e.nlocal = nloc
        out = {}
        for th in (0, 1, 2, 3):
            e.set_threads(th)
            e.set_history(h0)
            np.asarray(sim.particles.position)[:] = x0
            e.rebuild()
            out[th] = e.history()
        for th in (1, 2, 3):
            for k, v in out[0].items():
                np.testing.assert_array_equal(out[th][k], v, err_msg=f"{k}, {th} threads")
        if nloc < e.n:
            assert np.all(out[0]["wall_particle"] < nloc)
            assert np.all(np.minimum(out[0]["pair_i"], out[0]["pair_j"]) < nloc)
            assert len(out[0]["pair_key"]) < len(h0["pair_key"])
        else:
            np.testing.assert_array_equal(out[0]["pair_history"], h0["pair_history"])
    e.nlocal = e.n
    ph = e.rebuild_phases
    assert set(ph) >= {"build", "pairs", "set_pairs", "walls"} and ph["pairs"] > 0


def test_threaded_bed_runs_identical_for_1_and_2_threads():
    a, b = _bed(1), _bed(2)
    assert a.engine.rebuilds >= 1
    for name in ("position", "velocity", "angular_velocity"):
        np.testing.assert_array_equal(getattr(a.particles, name), getattr(b.particles, name))


def _layout_oracle(e, n):
    """thread_layout's phase test and gather count from the pair list, in NumPy: each of the
    8 chunks of the list sets its bit on both particles of its pairs."""
    h = e.history()
    pi, pj = h["pair_i"], h["pair_j"]
    P = len(pi)
    mask = np.zeros(n, np.int64)
    for ch in range(8):
        k0, k1 = P * ch // 8, P * (ch + 1) // 8
        np.bitwise_or.at(mask, pi[k0:k1], 1 << ch)
        np.bitwise_or.at(mask, pj[k0:k1], 1 << ch)
    phased = not any(_collides(int(m)) for m in np.unique(mask))
    return phased, 0 if phased else int(np.count_nonzero(mask & 0xFE))


def _collides(m):
    """The phased layout's rule: the 8 chunks form 2 runs (chunks 0-2 and 4-6, each scattered
    in order, the two in parallel) and 2 separators (3 and 7, scattered after them); a
    particle may be touched by one run and by one separator at most."""
    runs = ((m & 0x07) != 0) + ((m & 0x70) != 0)
    seps = ((m >> 3) & 1) + ((m >> 7) & 1)
    return runs > 1 or seps > 1


def test_phase_rule_matches_the_engine_for_every_touch_mask():
    """The engine's per-particle phase test (two runs or two separators collide) against the
    rule above for all 256 masks of 8 chunks; the even/odd split it replaced would accept
    mask 0b00010010 (chunks 1 and 4), which two runs in parallel cannot."""
    from pydpm._ext import engine as E
    assert E._pair_runs() == (8, 2, 4)
    for m in range(256):
        assert bool(E._phase_collides(m)) == _collides(m), bin(m)
    assert _collides(0b00010010) and not _collides(0b00001111) and _collides(0b10001000)


def _layer(threads):
    """A monolayer of 4800 spheres on a floor in lattice order: the pair list runs along the
    particle order, so the 8 chunks of the fast path overlap their neighbours only (phased)."""
    sp = pydpm.SpeciesMatrix(normal=laws.LinearViscoelastic(), tangential=laws.SlidingFriction())
    s = sp.add("g", 2500.0)
    sp["g", "g"] = laws.LinearViscoelastic.from_collision(tc=2e-4, e=0.7, mass=s.mass(1e-3)) | {
        "mu": 0.4}
    sim = pydpm.Simulation(sp, gravity=(0, 0, -9.81), domain=((0, 0, 0), (0.2, 0.15, 0.01)),
                           threads=threads)
    sim.add_wall(pydpm.InfinitePlane((0, 0, 1), (0, 0, 0), species="g"))
    g = (np.arange(80) + 0.5) * 2.05e-3
    h = (np.arange(60) + 0.5) * 2.05e-3
    x = np.array([(a, b, 1.0e-3) for b in h for a in g])
    sim.particles.add_many(x, np.full(len(x), 1e-3), species="g")
    sim.run(steps=1, progress=False)
    return sim


@pytest.mark.parametrize("case", ["layer", "bed", "shuffled"])
def test_threaded_chunk_layout_matches_oracle(case):
    """_ensure_threads (parallel from 4096 particles: the chunks' bits by atomic OR) finds the
    same phase layout and gather list size as a NumPy oracle, for 1, 2 and 3 threads."""
    sim = _layer(2) if case == "layer" else _bed(2)
    shuffle = case == "shuffled"
    if shuffle:
        sim.particles.reorder(np.random.default_rng(1).permutation(sim.particles.n))
    e = sim.engine
    e.rebuild()
    want = _layout_oracle(e, e.n)
    if shuffle:
        assert want[0] is False and want[1] > e.n // 2
    if case == "layer":
        assert want == (True, 0) and e.npairs > 5000
    for th in (1, 2, 3):
        e.set_threads(th)
        e._ensure_threads()
        lay = e.thread_layout()
        assert (lay["phased"], lay["gathered"]) == want
    sim.run(steps=5, progress=False)                 # and the force pass runs with it
    assert np.isfinite(sim.particles.velocity).all()
