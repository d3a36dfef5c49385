"""The engine's fast serial kernels (pairs_fast, walls_fast: scenes whose pairs are all linear
normal + sliding friction or frictionless) against the generic kernels (pair_one, wall_one),
which are the oracle: ``engine.fast_path = False`` forces the generic ones.

Plain velocity Verlet: the same operations in the same order, so the trajectories are
bit-identical. With the dashpot predictor the fast kernel takes the dashpot's normal velocity
from the predicted centre velocities (the spin parts are normal to n) and 1/m* as a sum, which
changes round-off only.
"""
import numpy as np
import pytest

import pydpm
from pydpm import laws


def _scene(periodic=False, species_count=1, friction=True, n=400, seed=3):
    kw = dict(tangential=laws.SlidingFriction()) if friction else {}
    sp = pydpm.SpeciesMatrix(normal=laws.LinearViscoelastic(), **kw)
    r = 1e-3
    names = [f"s{k}" for k in range(species_count)]
    for k, name in enumerate(names):
        s = sp.add(name, density=2500.0 * (1 + 0.5 * k))
    for a in names:
        for b in names:
            if names.index(b) < names.index(a):
                continue
            p = laws.LinearViscoelastic.from_collision(tc=5e-4, e=0.7 + 0.1 * names.index(b),
                                                       mass=s.mass(r))
            sp[a, b] = p | {"mu": 0.4 + 0.1 * names.index(a)} if friction else p
    L, H = 0.016, 0.03
    sim = pydpm.Simulation(sp, gravity=(0, 0, -9.81), domain=((0, 0, 0), (L, L, H)),
                           periodic=(periodic, periodic, False), seed=seed)
    if periodic:
        sim.add_walls([pydpm.InfinitePlane((0, 0, 1), (0, 0, 0),
                                           species=names[0])])
    else:
        sim.add_walls(pydpm.box_walls((0, 0, 0), (L, L, H), species=names[0]))
    rng = np.random.default_rng(seed)
    g = (np.arange(6) + 0.5) * (L / 6)
    X, Y, Z = np.meshgrid(g, g, 1.2 * r + 2.05 * r * np.arange(12), indexing="ij")
    pos = np.c_[X.ravel(), Y.ravel(), Z.ravel()][:n]
    pos += rng.uniform(-0.15 * r, 0.15 * r, pos.shape)
    rad = r * rng.uniform(0.85, 1.0, n)
    vel = rng.uniform(-0.1, 0.1, (n, 3))
    if periodic:
        vel[:, :2] = rng.uniform(-0.6, 0.6, (n, 2))      # beads cross the seams and collide there
    for k, name in enumerate(names):
        sel = slice(k, None, species_count)
        sim.particles.add_many(pos[sel], rad[sel], velocity=vel[sel], species=name)
    return sim


def _seam_contacts(sim):
    """Touching pairs whose minimum image crosses a periodic seam (0 without periodicity)."""
    if not sim.periodic[0]:
        return 0
    x, r = sim.particles.position, sim.particles.radius
    L = np.array([sim.domain[1][0], sim.domain[1][1]])
    d = x[:, None, :2] - x[None, :, :2]
    crossed = np.any(np.abs(d) > L / 2, axis=2)
    d -= np.round(d / L) * L
    d2 = (d ** 2).sum(axis=2) + (x[:, None, 2] - x[None, :, 2]) ** 2
    touch = d2 < (r[:, None] + r[None, :]) ** 2
    return int(np.triu(touch & crossed, 1).sum())


def _run(fast, predict, steps=800, **kw):
    sim = _scene(**kw)
    sim.engine.predict = predict
    sim.engine.fast_path = fast
    sim.run(steps=steps, progress=False)
    p = sim.particles
    return dict(x=p.position.copy(), v=p.velocity.copy(), w=p.angular_velocity.copy(),
                wf=np.array([w.force for w in sim.walls]),
                wt=np.array([w.torque for w in sim.walls]),
                fast=sim.engine.fast_passes, contacts=sim.engine.npairs,
                seam=_seam_contacts(sim))


CASES = [dict(), dict(periodic=True), dict(species_count=2), dict(friction=False),
         dict(periodic=True, species_count=2)]


@pytest.mark.parametrize("kw", CASES, ids=["box", "periodic", "two-species", "frictionless",
                                           "periodic-two-species"])
def test_plain_verlet_fast_equals_generic_bitwise(kw):
    a = _run(True, False, **kw)
    b = _run(False, False, **kw)
    assert a["fast"] > 700 and b["fast"] == 0         # each path really ran
    assert a["contacts"] > 500                       # a bed, not a gas
    assert a["seam"] >= (3 if kw.get("periodic") else 0)
    for key in ("x", "v", "w", "wf", "wt"):
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


@pytest.mark.parametrize("kw", CASES[:3], ids=["box", "periodic", "two-species"])
def test_predictor_fast_equals_generic_to_round_off(kw):
    a = _run(True, True, **kw)
    b = _run(False, True, **kw)
    assert a["fast"] > 700 and b["fast"] == 0
    assert a["seam"] >= (3 if kw.get("periodic") else 0)
    # round-off (1e-16 relative per operation) grown by the bed's contacts over 800 steps
    np.testing.assert_allclose(a["x"], b["x"], rtol=0, atol=1e-14)           # m
    np.testing.assert_allclose(a["v"], b["v"], rtol=0, atol=1e-12)           # m/s
    np.testing.assert_allclose(a["w"], b["w"], rtol=0, atol=1e-9)            # rad/s


def _run_threads(threads, predict, fast=True, steps=400, **kw):
    sim = _scene(**kw)
    sim.threads = threads
    sim.engine.set_threads(threads)
    sim.engine.predict = predict
    sim.engine.fast_path = fast
    sim.run(steps=steps, progress=False)
    p = sim.particles
    return dict(x=p.position.copy(), v=p.velocity.copy(), w=p.angular_velocity.copy(),
                wf=np.array([w.force for w in sim.walls]), fast=sim.engine.fast_passes)


@pytest.mark.parametrize("predict", [False, True])
@pytest.mark.parametrize("kw", [dict(), dict(periodic=True, species_count=2)],
                         ids=["box", "periodic-two-species"])
def test_threaded_fast_path_same_for_one_and_two_threads(kw, predict):
    """Fixed chunks, each scattered in list order, added in chunk order: 1 and 2 threads
    give identical states; against the serial fast path only the summation order differs."""
    a = _run_threads(1, predict, **kw)
    b = _run_threads(2, predict, **kw)
    s = _run(True, predict, steps=400, **kw)
    assert a["fast"] > 300 and b["fast"] > 300
    for key in ("x", "v", "w", "wf"):
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    np.testing.assert_allclose(a["x"], s["x"], rtol=0, atol=1e-14)
    np.testing.assert_allclose(a["v"], s["v"], rtol=0, atol=1e-12)
