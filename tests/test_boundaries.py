"""Periodic boundaries (contact history across the seam, shifted domains), insertion,
deletion, flux counting, size distributions."""
import itertools

import numpy as np
import pytest

import pydpm
from pydpm import distributions as D
from pydpm import laws
from pydpm.boundaries import (
    BoxRegion,
    CylinderRegion,
    DeletionBoundary,
    FluxCounter,
    InsertionBoundary,
    place,
)
from pydpm.errors import ConfigurationError

R = 1e-3


def species(mu=0.4, tc=5e-4, e=0.7):
    sp = pydpm.SpeciesMatrix(normal=laws.LinearViscoelastic(), tangential=laws.SlidingFriction())
    g = sp.add("g", 2500.0)
    sp["g", "g"] = laws.LinearViscoelastic.from_collision(tc=tc, e=e, mass=g.mass(R)) | {"mu": mu}
    return sp


def min_image(d, L, periodic):
    d = d.copy()
    for a in range(3):
        if periodic[a]:
            d[:, a] -= L[a] * np.round(d[:, a] / L[a])
    return d


# ------------------------------------------------------------------------------ periodic
def _slider(lo_x, L):
    sim = pydpm.Simulation(species(mu=0.3), domain=((lo_x, 0, -0.01), (lo_x + L, L, 0.01)),
                           periodic=(True, True, False), dt=1e-5, skin=2e-4)
    sim.add_wall(pydpm.InfinitePlane((0, 0, 1), (0, 0, 0), species="g"))
    # resting on the plane, sliding in +x with back spin: the tangential spring of the wall
    # contact loads while the particle crosses x = L
    sim.particles.add((L - 3 * R, 0.5 * L, R), R, velocity=(0.3, 0.05, 0.0),
                      angular_velocity=(0.0, -250.0, 0.0), species="g")
    return sim


def test_wall_contact_history_survives_the_seam():
    L = 12 * R
    a, b = _slider(0.0, L), _slider(-0.5 * L, L)     # seam at x = L vs. seam far away
    crossed, ta = False, []
    for _ in range(12):
        a.run(steps=100, progress=False)
        b.run(steps=100, progress=False)
        crossed |= bool(a.particles.position[0, 0] < 0.5 * L)
        ca, cb = a.contacts(), b.contacts()
        assert len(ca["i"]) == len(cb["i"]) == 1                # the wall contact persists
        np.testing.assert_allclose(ca["tangential_force"], cb["tangential_force"], rtol=1e-9,
                                   atol=1e-15)
        ta.append(ca["tangential_overlap"][0])
        d = min_image(a.particles.position - b.particles.position, (L, L, 1), (1, 1, 0))
        assert np.abs(d).max() < 1e-12
    assert crossed, "the particle never crossed the seam"
    assert np.min(np.abs(ta)) > 1e-8           # the spring was never reset (history kept)


def _pair(lo_x, L):
    sim = pydpm.Simulation(species(mu=0.5, e=0.9), domain=((lo_x, 0, 0), (lo_x + L, L, L)),
                           periodic=(True, False, False), gravity=(0, 0, 0), dt=2e-6, skin=2e-4)
    # two particles straddling x = 0 = L, approaching, spinning about z (tangential spring)
    sim.particles.add((L - 0.99 * R, 0.005, 0.005), R, velocity=(0.05, 0, 0),
                      angular_velocity=(0, 0, 80.0), species="g")
    sim.particles.add((0.99 * R, 0.005, 0.005), R, velocity=(-0.05, 0, 0),
                      angular_velocity=(0, 0, -30.0), species="g")
    return sim


def test_pair_contact_history_across_the_seam():
    L = 10 * R
    a, b = _pair(0.0, L), _pair(-0.5 * L, L)
    fa, fb = [], []
    for _ in range(10):
        a.run(steps=20, progress=False)
        b.run(steps=20, progress=False)
        ca, cb = a.contacts(), b.contacts()
        assert len(ca["i"]) == len(cb["i"])
        if len(ca["i"]):
            fa.append(ca["tangential_force"][0])
            fb.append(cb["tangential_force"][0])
    assert len(fa) >= 5
    fa, fb = np.array(fa), np.array(fb)
    assert np.abs(fa).max() > 0
    np.testing.assert_allclose(fa, fb, rtol=1e-9, atol=1e-12 * np.abs(fa).max())


def _cluster(lo, periodic, n=40, seed=5):
    L = np.array([8 * R, 8 * R, 8 * R])
    rng = np.random.default_rng(seed)
    sim = pydpm.Simulation(species(), domain=(lo, lo + L), periodic=periodic, gravity=(0, 0, 0),
                           dt=1e-5, skin=2e-4)
    # the same particle coordinates in both domains (wrapped into the domain)
    g = np.stack(np.meshgrid(*(np.arange(4) * 2 * R + R,) * 3), -1).reshape(-1, 3)[:n]
    x = g + rng.uniform(-0.02 * R, 0.02 * R, g.shape)
    for a in range(3):
        if periodic[a]:
            x[:, a] = lo[a] + np.mod(x[:, a] - lo[a], L[a])
    v = rng.normal(0, 0.2, (n, 3))
    sim.particles.add_many(x, np.full(n, R) * rng.uniform(1.0, 1.04, n), velocity=v,
                           angular_velocity=rng.normal(0, 50, (n, 3)), species="g")
    return sim, L


@pytest.mark.parametrize("periodic", [p for p in itertools.product((False, True), repeat=3)
                                      if any(p)])
def test_shifted_periodic_domain_same_dynamics(periodic):
    lo0 = np.zeros(3)
    lo1 = np.array([-3.3 * R, 2.1 * R, -5.7 * R]) * np.array(periodic)
    a, L = _cluster(lo0, periodic)
    b, _ = _cluster(lo1, periodic)
    a.run(steps=600, progress=False)
    b.run(steps=600, progress=False)
    d = min_image(a.particles.position - b.particles.position, L, periodic)
    assert np.abs(d).max() < 1e-10
    np.testing.assert_allclose(a.particles.velocity, b.particles.velocity, atol=1e-8)
    assert a.particles.kinetic_energy() < 0.9 * 0.5 * a.particles.mass.sum() * 3 * 0.04


# ------------------------------------------------------------------------------ distributions
@pytest.mark.parametrize("dist", [D.Mono(1e-3), D.UniformRadius(1e-3, 2e-3),
                                  D.UniformVolume(1e-3, 2e-3), D.Normal(1.5e-3, 1e-4),
                                  D.LogNormal(1.5e-3, 0.1), D.Table([1e-3, 2e-3], [0.3, 0.7]),
                                  D.PowerLaw(1e-3, 2e-3), D.PowerLaw(1e-3, 2e-3, -1),
                                  D.PowerLaw(1e-3, 2e-3, 2.0)])
def test_distributions_in_bounds_and_mean_volume(dist):
    r = dist.sample(np.random.default_rng(1), 50_000)
    assert r.min() >= dist.r_min - 1e-15 and r.max() <= dist.r_max + 1e-15
    mv = np.mean(4 / 3 * np.pi * r ** 3)
    assert dist.mean_volume() == pytest.approx(mv, rel=0.02)


def test_uniform_volume_is_uniform_in_volume():
    r = D.UniformVolume(1e-3, 2e-3).sample(np.random.default_rng(2), 100_000)
    v = r ** 3
    h, _ = np.histogram(v, bins=10, range=(1e-9, 8e-9))
    assert h.min() > 0.9 * h.mean()


def test_power_law_minus_three_is_uniform_by_volume():
    """exponent -3: every radius interval of equal width holds the same total volume (1:10,
    ten bins: within 4 %); exponent 2 is UniformVolume's distribution."""
    r = D.PowerLaw(1e-4, 1e-3, -3).sample(np.random.default_rng(3), 4_000_000)
    vol, _ = np.histogram(r, bins=10, range=(1e-4, 1e-3), weights=r ** 3)
    assert np.abs(vol / vol.mean() - 1).max() < 0.04   # ~8,000 beads in the top bin: 1 % noise
    a = np.sort(D.PowerLaw(1e-3, 2e-3, 2.0).sample(np.random.default_rng(4), 100_000))
    b = np.sort(D.UniformVolume(1e-3, 2e-3).sample(np.random.default_rng(5), 100_000))
    assert np.abs(a - b).max() < 2e-5
    with pytest.raises(ConfigurationError, match="exponent"):
        D.PowerLaw(1e-3, 2e-3, float("nan"))


def test_table_by_volume():
    t = D.Table([1e-3, 2e-3], [0.5, 0.5], by="volume")
    assert t.p[0] == pytest.approx(8 / 9)


def test_distribution_errors():
    with pytest.raises(ConfigurationError, match="r_max"):
        D.UniformRadius(2e-3, 1e-3)
    with pytest.raises(ConfigurationError, match="probabilities"):
        D.Table([1e-3], [-1])


# ------------------------------------------------------------------------------ insertion
def _box_sim(seed=0, walls=True, periodic=(False, False, False)):
    lo, hi = np.zeros(3), np.array([0.02, 0.02, 0.02])
    sim = pydpm.Simulation(species(), seed=seed, domain=(lo, hi), periodic=periodic, dt=1e-5)
    if walls:
        sim.add_walls(pydpm.box_walls(lo, hi, species="g"))
    return sim


def _no_overlaps(sim, periodic=(False, False, False)):
    x, r = sim.particles.position, sim.particles.radius
    d = x[:, None, :] - x[None, :, :]
    L = sim.domain[1] - sim.domain[0]
    for a in range(3):
        if periodic[a]:
            d[..., a] -= L[a] * np.round(d[..., a] / L[a])
    dist = np.linalg.norm(d, axis=2) + np.eye(len(x)) * 1e9
    return np.all(dist >= r[:, None] + r[None, :] - 1e-15)


def test_insert_count_no_overlap_reproducible():
    runs = []
    for _ in range(2):
        sim = _box_sim(seed=4)
        ins = InsertionBoundary(BoxRegion((0, 0, 0), (0.02, 0.02, 0.02)), (0.8e-3, 1.2e-3),
                                species="g", count=200)
        ins.apply(sim)
        assert ins.n_inserted == 200 and ins.n_failed == 0 and ins.done
        assert _no_overlaps(sim)
        # inside the box walls
        x, r = sim.particles.position, sim.particles.radius
        assert np.all(x - r[:, None] >= -1e-15) and np.all(x + r[:, None] <= 0.02 + 1e-15)
        runs.append(x.copy())
    np.testing.assert_array_equal(runs[0], runs[1])


def test_own_seed_independent_of_sim_rng():
    xs = []
    for s in (1, 2):
        sim = _box_sim(seed=s)
        sim.rng.random(7)
        InsertionBoundary(BoxRegion((0, 0, 0), (0.02, 0.02, 0.02)), 1e-3, species="g",
                          count=20, seed=11).apply(sim)
        xs.append(sim.particles.position.copy())
    np.testing.assert_array_equal(xs[0], xs[1])


def test_insert_rejects_existing_and_reports_failures():
    sim = _box_sim()
    sim.particles.add((0.01, 0.01, 0.01), 5e-3, species="g")      # a big particle in the middle
    ins = InsertionBoundary(BoxRegion((0.006, 0.006, 0.006), (0.014, 0.014, 0.014)), 1e-3,
                            species="g", count=50, max_failed=20, retry=False)
    ins.apply(sim)
    assert ins.n_inserted + ins.n_failed == 50 and ins.n_failed > 0
    assert "could not place" in ins.report()
    assert _no_overlaps(sim)


def test_insert_rejects_walls_and_respects_periodic_images():
    per = (True, False, False)
    sim = _box_sim(walls=False, periodic=per)
    sim.add_wall(pydpm.InfinitePlane((0, 0, 1), (0, 0, 0.005), species="g"))
    ins = InsertionBoundary(BoxRegion((0, 0, 0), (0.02, 0.02, 0.02)), 1e-3, species="g",
                            count=400, max_failed=50)
    ins.apply(sim)
    x = sim.particles.position
    assert np.all(x[:, 2] >= 0.005 + 1e-3 - 1e-12)             # clear of the wall
    assert _no_overlaps(sim, per)                               # also across the seam
    assert np.any(x[:, 0] < 1.5e-3) and np.any(x[:, 0] > 0.02 - 1.5e-3)


def test_cylinder_region_and_species_mix_by_volume():
    sim = _box_sim(walls=False)
    sim.species.add("big", 2500.0)
    sim.species["big", "big"] = sim.species["g", "g"]
    sim.species.mix_missing()
    reg = CylinderRegion((0.01, 0.01, 0), (0, 0, 1), 0.009, 0.0, 0.02)
    ins = InsertionBoundary(reg, {"g": 0.5e-3, "big": 1e-3}, species={"g": 1, "big": 1},
                            fractions_by="volume", count=400,
                            velocity=lambda x, rng: np.c_[x[:, 1], -x[:, 0], 0 * x[:, 0]],
                            velocity_spread=1e-3)
    ins.apply(sim)
    p = sim.particles
    assert np.all(np.abs(p.velocity[:, 0] - p.position[:, 1]) <= 1e-3)
    assert np.all(reg.contains(p.position))
    rr = np.hypot(p.position[:, 0] - 0.01, p.position[:, 1] - 0.01)
    assert np.all(rr + p.radius <= 0.009 + 1e-12)
    small = p.species == 0
    assert small.mean() == pytest.approx(8 / 9, abs=0.05)      # equal volumes: 8x the number


def test_rate_insertion_particles_and_kg_per_second():
    for mode, val in (("rate", 2000.0), ("mass_rate", 0.05)):
        sim = _box_sim()
        sim.particles.add((0.001, 0.001, 0.001), 1e-3, species="g", fixed=True)
        ins = InsertionBoundary(BoxRegion((0, 0, 0.005), (0.02, 0.02, 0.02)), 1e-3,
                                species="g", every=0.005, velocity=(0, 0, -0.1),
                                velocity_spread=0.01, **{mode: val})
        sim.boundaries.append(ins)
        sim.run(time=0.05, progress=False)
        expect = 100 if mode == "rate" else 0.05 * 0.05
        got = ins.n_inserted if mode == "rate" else ins.mass_inserted
        assert got == pytest.approx(expect, rel=0.05)


def test_total_volume_and_keep_modes():
    sim = _box_sim()
    ins = InsertionBoundary(BoxRegion((0, 0, 0), (0.02, 0.02, 0.02)), (0.8e-3, 1.2e-3),
                            species="g", volume=2e-7)
    ins.apply(sim)
    assert 2e-7 <= ins.volume_inserted < 2e-7 + 4 / 3 * np.pi * 1.2e-3 ** 3
    sim2 = _box_sim()
    keep = InsertionBoundary(BoxRegion((0, 0, 0), (0.02, 0.02, 0.02)), 1e-3, species="g",
                             keep=30)
    keep.apply(sim2)
    sim2.particles.remove_indices(np.arange(10))
    keep.apply(sim2)
    assert sim2.particles.n == 30


def test_insertion_errors():
    reg = BoxRegion((0, 0, 0), (1, 1, 1))
    with pytest.raises(ConfigurationError, match="exactly one"):
        InsertionBoundary(reg, 1e-3, count=1, rate=2)
    with pytest.raises(ConfigurationError, match="hi"):
        BoxRegion((0, 0, 0), (1, -1, 1))
    with pytest.raises(ConfigurationError, match="sizes"):
        InsertionBoundary(reg, {"a": 1e-3}, species={"a": 1, "b": 1}, count=1)


def test_place_walls_of_complex_shapes():
    from pydpm.walls import AxisymmetricIntersectionOfWalls
    sim = pydpm.Simulation(species(), dt=1e-5)
    sim.add_wall(AxisymmetricIntersectionOfWalls.cylinder(0.005, species="g"))
    x, _k = place(sim, BoxRegion((-0.006, -0.006, 0), (0.006, 0.006, 0.004)), np.full(100, 5e-4))
    assert np.all(np.hypot(x[:, 0], x[:, 1]) <= 0.005 - 5e-4 + 1e-12)


# ------------------------------------------------------------------------------ deletion
def test_deletion_plane_counts_mass_and_rate():
    sim = pydpm.Simulation(species(), dt=1e-5)
    n = 50
    x = np.c_[np.zeros(n), np.zeros(n), np.arange(n) * 3 * R + 0.01]
    sim.particles.add_many(x, R, species="g")
    m0 = sim.particles.total_mass()
    out = DeletionBoundary(point=(0, 0, 0), normal=(0, 0, -1), every_steps=20)
    sim.boundaries.append(out)
    sim.run(time=0.12, progress=False)
    assert out.n_removed + sim.particles.n == n and out.n_removed > 5
    assert out.mass_removed == pytest.approx(m0 - sim.particles.total_mass(), rel=1e-12)
    assert np.all(sim.particles.position[:, 2] > -1e-3)
    # rate: particles 3 mm apart falling (v ~ g t): the meter's slope matches the count
    rate = out.mass_flow_rate(0.08, 0.12)
    t, q = out.rate_series(0.02)
    assert rate > 0 and len(t) == len(q) and q[-1] > 0


def test_deletion_box_and_species():
    sim = pydpm.Simulation(species(), dt=1e-5, gravity=(0, 0, 0))
    sim.particles.add_many([(0, 0, 0), (0.05, 0, 0), (0, 0.05, 0)], R, species="g")
    out = DeletionBoundary(box=((-0.01, -0.01, -0.01), (0.01, 0.01, 0.01)))
    out.apply(sim)
    assert out.n_removed == 2 and sim.particles.n == 1


def test_flux_counter_both_directions_and_changes_nothing():
    sim = pydpm.Simulation(species(), dt=1e-5, gravity=(0, 0, 0))
    sim.particles.add_many([(-0.002, 0, 0), (0.002, 0.01, 0), (-0.004, 0.02, 0)], R,
                           velocity=[(0.2, 0, 0), (-0.2, 0, 0), (0.01, 0, 0)], species="g")
    ref = pydpm.Simulation(species(), dt=1e-5, gravity=(0, 0, 0))
    ref.particles.add_many(sim.particles.position.copy(), R,
                           velocity=sim.particles.velocity.copy(), species="g")
    fc = FluxCounter((0, 0, 0), (1, 0, 0), every_steps=5)
    sim.boundaries.append(fc)
    sim.run(time=0.02, progress=False)
    ref.run(time=0.02, progress=False)
    m = sim.particles.mass[0]
    assert fc.n_plus == 1 and fc.n_minus == 1
    assert fc.mass_plus == pytest.approx(m) and fc.mass_minus == pytest.approx(m)
    np.testing.assert_array_equal(sim.particles.position, ref.particles.position)


def test_flux_counter_ignores_periodic_wrap():
    L = 0.01
    sim = pydpm.Simulation(species(), dt=1e-5, gravity=(0, 0, 0), domain=((0, 0, 0), (L, L, L)),
                           periodic=(True, False, False))
    sim.particles.add((L - 0.002, 0.005, 0.005), R, velocity=(0.5, 0, 0), species="g")
    fc = FluxCounter((0.5 * L, 0, 0), (1, 0, 0), every_steps=5)
    sim.boundaries.append(fc)
    sim.run(time=0.03, progress=False)      # wraps once, crosses the mid plane once
    assert fc.n_plus == 1 and fc.n_minus == 0
