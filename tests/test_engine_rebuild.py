"""The compiled candidate-list path of the engine (`_set_pairs`, `_carry_history`, `reorder`,
`remove`, `_rebuild_walls`) against NumPy oracles, and ghost particles (`Engine.nlocal`)."""
import numpy as np
import pytest

import pydpm
from pydpm import laws


def oracle_carry(old_keys, old_hist, keys, width):
    """History by key: the first old row (in list order) with an equal key, else zeros."""
    hist = np.zeros((len(keys), width))
    if len(old_keys) and len(keys):
        srt = np.argsort(old_keys, kind="stable")
        sk = old_keys[srt]
        pos = np.searchsorted(sk, keys)
        pos[pos >= len(sk)] = len(sk) - 1
        hit = sk[pos] == keys
        hist[hit] = old_hist[srt[pos[hit]]]
    return hist


def oracle_pairs(ids, i, j, img, nlocal):
    """Orient by id (i has the lower id), key (id_lo << 32 | id_hi), order by (i, j)."""
    i = np.asarray(i, np.int64)
    j = np.asarray(j, np.int64)
    img = np.asarray(img, np.int8)
    keep = ~((i >= nlocal) & (j >= nlocal))
    i, j, img = i[keep], j[keep], img[keep]
    swap = ids[i] > ids[j]
    i2 = np.where(swap, j, i)
    j2 = np.where(swap, i, j)
    img2 = np.where(swap[:, None], -img, img).astype(np.int8)
    keys = (np.minimum(ids[i], ids[j]) << 32) | np.maximum(ids[i], ids[j])
    order = np.argsort((i2 << 32) | j2, kind="stable")
    return i2[order], j2[order], img2[order], keys[order]


def friction_engine(n, rng):
    """A bare engine with a history-carrying law (tangential spring: 3 columns), bound to
    n particles with shuffled ids."""
    sp = pydpm.SpeciesMatrix(tangential=laws.SlidingFriction())
    s = sp.add("g", 2500.0)
    sp["g", "g"] = laws.LinearViscoelastic.from_collision(tc=1e-4, e=0.5,
                                                          mass=s.mass(1e-3)) | {"mu": 0.5}
    sim = pydpm.Simulation(sp, gravity=(0, 0, 0), dt=1e-6)
    sim.particles.add_many(rng.uniform(0, 1.0, (n, 3)), np.full(n, 1e-3), species="g")
    sim.run(steps=1, progress=False)
    e = sim.engine
    ids = rng.permutation(10 * n)[:n].astype(np.int64)
    b = sim.particles.buffers
    b["id"][:n] = ids
    return sim, e, ids


def random_pairs(n, m, rng):
    i = rng.integers(0, n, 3 * m)
    j = rng.integers(0, n, 3 * m)
    keep = i != j
    i, j = i[keep], j[keep]
    lo, hi = np.minimum(i, j), np.maximum(i, j)
    _, first = np.unique(lo * n + hi, return_index=True)      # each unordered pair once
    sel = rng.permutation(first)[:m]
    flip = rng.random(len(sel)) < 0.5
    i, j = np.where(flip, hi[sel], lo[sel]), np.where(flip, lo[sel], hi[sel])
    img = rng.integers(-1, 2, (len(sel), 3)).astype(np.int8)
    return i.astype(np.int32), j.astype(np.int32), img


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_carry_history_matches_numpy_oracle_on_random_keys(seed):
    rng = np.random.default_rng(seed)
    sim, e, _ = friction_engine(4, rng)
    w = max(e.hsize, 1)
    assert e.hsize == 3
    for sorted_old, sorted_new in [(True, True), (False, True), (True, False), (False, False)]:
        old = rng.integers(0, 400, 300).astype(np.int64)      # duplicates on purpose
        new = rng.integers(0, 400, 250).astype(np.int64)
        if sorted_old:
            old.sort()
        if sorted_new:
            new.sort()
        oh = rng.normal(size=(len(old), w))
        got = e._carry_history(old, oh, new)
        want = oracle_carry(old, oh, new, w)
        np.testing.assert_array_equal(got, want)
        assert np.count_nonzero(got.any(axis=1)) > 50         # many hits: the test can fail
    # empty lists
    assert e._carry_history(np.zeros(0, np.int64), np.zeros((0, w)), new).shape == (len(new), w)
    assert not e._carry_history(np.zeros(0, np.int64), np.zeros((0, w)), new).any()


@pytest.mark.parametrize("seed", [3, 4])
@pytest.mark.parametrize("shuffle_old", [False, True])
def test_set_pairs_matches_numpy_oracle(seed, shuffle_old):
    rng = np.random.default_rng(seed)
    n = 300
    sim, e, ids = friction_engine(n, rng)
    i1, j1, m1 = random_pairs(n, 2000, rng)
    e._set_pairs(i1, j1, m1)
    h = e.history()
    oi, oj, om, ok = oracle_pairs(ids, i1, j1, m1, n)
    np.testing.assert_array_equal(h["pair_i"], oi)
    np.testing.assert_array_equal(h["pair_j"], oj)
    np.testing.assert_array_equal(h["pair_image"], om)
    np.testing.assert_array_equal(h["pair_key"], ok)
    # give the list random history, possibly out of index order (as after a removal)
    h["pair_history"] = rng.normal(size=(len(ok), e.hsize))
    if shuffle_old:
        p = rng.permutation(len(ok))
        for k in ("pair_i", "pair_j", "pair_image", "pair_key", "pair_history"):
            h[k] = h[k][p]
    e.set_history(h)
    # a new list sharing half of the old pairs (some in the other orientation)
    keep = rng.random(len(i1)) < 0.5
    i2, j2, m2 = random_pairs(n, 1000, rng)
    flip = rng.random(int(keep.sum())) < 0.5
    ia = np.where(flip, j1[keep], i1[keep])
    ja = np.where(flip, i1[keep], j1[keep])
    ma = np.where(flip[:, None], -m1[keep], m1[keep]).astype(np.int8)
    ci = np.concatenate([ia, i2])
    cj = np.concatenate([ja, j2])
    cm = np.concatenate([ma, m2])
    lo, hi = np.minimum(ci, cj), np.maximum(ci, cj)
    _, first = np.unique(lo.astype(np.int64) * n + hi, return_index=True)
    first = rng.permutation(first)
    ci, cj, cm = ci[first], cj[first], cm[first]
    e._set_pairs(ci, cj, cm)
    g = e.history()
    oi, oj, om, nk = oracle_pairs(ids, ci, cj, cm, n)
    np.testing.assert_array_equal(g["pair_i"], oi)
    np.testing.assert_array_equal(g["pair_key"], nk)
    np.testing.assert_array_equal(g["pair_image"], om)
    want = oracle_carry(h["pair_key"], h["pair_history"], nk, e.hsize)
    np.testing.assert_array_equal(g["pair_history"], want)
    assert np.count_nonzero(want.any(axis=1)) > 300


def test_reorder_and_remove_match_numpy_oracle():
    rng = np.random.default_rng(7)
    n = 200
    sim, e, ids = friction_engine(n, rng)
    i1, j1, m1 = random_pairs(n, 1500, rng)
    e._set_pairs(i1, j1, m1)
    h = e.history()
    h["pair_history"] = rng.normal(size=(len(h["pair_key"]), e.hsize))
    e.set_history(h)
    new_index = rng.permutation(n).astype(np.int64)
    e.reorder(new_index)
    g = e.history()
    pi = new_index[h["pair_i"]]
    pj = new_index[h["pair_j"]]
    order = np.argsort((pi << 32) | pj, kind="stable")
    np.testing.assert_array_equal(g["pair_i"], pi[order])
    np.testing.assert_array_equal(g["pair_j"], pj[order])
    np.testing.assert_array_equal(g["pair_key"], h["pair_key"][order])
    np.testing.assert_array_equal(g["pair_history"], h["pair_history"][order])
    # removal: drop particles, renumber, keep the order
    gone = rng.random(n) < 0.2
    m = np.full(n, -1, np.int64)
    m[~gone] = np.arange(int((~gone).sum()))
    e.remove(m)
    r = e.history()
    keep = (m[g["pair_i"]] >= 0) & (m[g["pair_j"]] >= 0)
    np.testing.assert_array_equal(r["pair_i"], m[g["pair_i"]][keep])
    np.testing.assert_array_equal(r["pair_j"], m[g["pair_j"]][keep])
    np.testing.assert_array_equal(r["pair_key"], g["pair_key"][keep])
    np.testing.assert_array_equal(r["pair_history"], g["pair_history"][keep])
    with pytest.raises(IndexError, match="new_index"):
        e.remove(np.arange(3))


def box_scene(n_side=6):
    sp = pydpm.SpeciesMatrix(tangential=laws.SlidingFriction())
    s = sp.add("g", 2500.0)
    sp["g", "g"] = laws.LinearViscoelastic.from_collision(tc=1e-4, e=0.5,
                                                          mass=s.mass(1e-3)) | {"mu": 0.5}
    L = 2.05e-3 * n_side
    sim = pydpm.Simulation(sp, gravity=(0, 0, -9.81), domain=((0, 0, 0), (L, L, L)), skin=2e-4)
    sim.add_walls(pydpm.box_walls((0, 0, 0), (L, L, L), species="g"))
    g = (np.arange(n_side) + 0.5) * 2.05e-3
    x = np.array([(a, b, c) for c in g for b in g for a in g])
    rng = np.random.default_rng(1)
    sim.particles.add_many(x + rng.uniform(-5e-5, 5e-5, x.shape), np.full(len(x), 1e-3),
                           species="g")
    sim.run(steps=5, progress=False)
    return sim


def test_ghosts_have_no_ghost_pairs_and_no_wall_candidates():
    sim = box_scene()
    e = sim.engine
    n = e.n
    assert e.nlocal == n                        # bind_particles: every particle owned
    full = e.history()
    assert len(full["pair_key"]) > 100 and len(full["wall_key"]) > 50
    nloc = n - 60
    e.nlocal = nloc
    e.rebuild()
    h = e.history()
    ghost_pair = (full["pair_i"] >= nloc) & (full["pair_j"] >= nloc)
    assert ghost_pair.sum() > 20                # the test drops something
    np.testing.assert_array_equal(h["pair_key"], full["pair_key"][~ghost_pair])
    np.testing.assert_array_equal(h["pair_history"], full["pair_history"][~ghost_pair])
    assert not np.any((h["pair_i"] >= nloc) & (h["pair_j"] >= nloc))
    assert np.any(h["pair_j"] >= nloc)          # owned-ghost pairs stay
    np.testing.assert_array_equal(h["wall_key"], full["wall_key"][full["wall_particle"] < nloc])
    assert h["wall_particle"].max() < nloc
    # back to all owned: the lists come back complete
    e.nlocal = n
    e.rebuild()
    np.testing.assert_array_equal(e.history()["pair_key"], full["pair_key"])
    np.testing.assert_array_equal(e.history()["wall_key"], full["wall_key"])


def test_wall_candidates_in_key_order_after_a_spatial_sort():
    sim = box_scene()
    e = sim.engine
    before = e.history()
    rng = np.random.default_rng(5)
    sim.particles.reorder(rng.permutation(sim.particles.n))
    e.rebuild()
    h = e.history()
    ids = sim.particles.id
    keys = (ids[h["wall_particle"]] << 32) | (h["wall_index"].astype(np.int64) << 20) | \
        h["wall_sub"]
    np.testing.assert_array_equal(h["wall_key"], keys)
    assert np.all(np.diff(h["wall_key"]) > 0)
    np.testing.assert_array_equal(h["wall_key"], before["wall_key"])
    np.testing.assert_array_equal(h["wall_history"], before["wall_history"])
    assert np.any(before["wall_history"] != 0)


def test_rebuild_before_binding_particles_raises():
    # an engine without bound particle buffers: a clear error instead of a crash
    from pydpm._ext.engine import Engine
    with pytest.raises(RuntimeError, match="bind_particles"):
        Engine().rebuild()
