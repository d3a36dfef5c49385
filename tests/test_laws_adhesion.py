"""Adhesive and short-range parts: force-separation curves of driven pairs (both particles
fixed, one moving at a set speed), pull-off forces, bond formation and rupture."""
import math

import numpy as np
import pytest

import pydpm
from pydpm import laws

R, RHO = 1e-3, 2500.0
REFF = R / 2


def driven(sp, gap0, u, steps, dt=1e-6):
    """Particle 1 at surface gap ``gap0`` (m; negative = overlap) from particle 0, moving
    along +x at u (m/s); returns overlaps (m) and normal forces on 0 (N, + repulsive)."""
    sim = pydpm.Simulation(sp, gravity=(0, 0, 0), detection=pydpm.BruteForce(), dt=dt)
    sim.particles.add((0, 0, 0), R, fixed=True, species="p")
    sim.particles.add((2 * R + gap0, 0, 0), R, velocity=(u, 0, 0), fixed=True, species="p")
    d, f = [], []
    for _ in range(steps):
        sim.run(steps=1, progress=False)
        x = sim.particles.position
        d.append(2 * R - (x[1, 0] - x[0, 0]))
        f.append(-sim.particles.force[0, 0])
    return np.array(d), np.array(f), sim


def spring_samples(d, s, fpoint, phi):
    """Normal force of a driven pair at overlaps d (travel s per step, constant speed, one
    direction): the point value fpoint(d) where the step window lies inside the contact; a
    sample whose window meets the contact edge takes the mean force over its window,
    phi(d + s/2)/s (laws.pxd normal_force). Approaching, that is the first sample in contact
    (0 < d <= s; it reaches back to the contact start); separating, the samples with
    -s/2 < d <= s/2 (the last ones in contact and the first one out, whose window starts
    in contact)."""
    dp = np.maximum(d, 0.0)
    edge = phi(np.maximum(d + 0.5 * s, 0.0)) / s
    if d[-1] > d[0]:
        return np.where(d > s, fpoint(dp), np.where(d > 0, edge, 0.0))
    return np.where(d > 0.5 * s, fpoint(dp), np.where(d > -0.5 * s, edge, 0.0))


def linear_samples(d, s, k=None):
    k = K if k is None else k
    return spring_samples(d, s, lambda x: k * x, lambda x: 0.5 * k * x * x)


def species(**pair):
    sp = pydpm.SpeciesMatrix(normal=pair.pop("normal", laws.LinearViscoelastic()),
                             adhesion=pair.pop("adhesion", None))
    sp.add("p", RHO)
    sp["p", "p"] = pair
    return sp


F0, RA, K = 1e-4, 2e-5, 1e3


def test_reversible_adhesion_curve_and_range():
    sp = species(stiffness=K, adhesion_force_max=F0, adhesion_range=RA)
    assert type(sp.parts("p", "p")["adhesion"]) is laws.ReversibleAdhesion   # implied
    # the interaction range reaches the detection: particles get R + range
    d, f, sim = driven(sp, -1e-6, 0.5, 100)
    assert sim.particles.interaction_radius[0] == pytest.approx(R + RA)
    expect = linear_samples(d, 0.5e-6) + laws.ReversibleAdhesion.force(d, F0, RA)
    assert np.allclose(f, expect, rtol=1e-9, atol=1e-12)
    # pull-off force: the adhesive part (the elastic share of the samples at the contact
    # edge taken off; the sample at d = 0 takes the elastic force of its window)
    assert (f - linear_samples(d, 0.5e-6)).min() == pytest.approx(-F0, rel=1e-6)
    assert f.min() < -0.97 * F0
    assert np.all(f[d < -RA] == 0.0) and np.any(d < -RA)
    # also acts on approach (reversible)
    d2, f2, _ = driven(sp, 1.5 * RA, -0.5, 60)
    sel = (d2 < 0) & (d2 > -RA)
    assert sel.sum() > 10
    assert np.allclose(f2[sel], -F0 * (1 + d2[sel] / RA), rtol=1e-9)


def test_irreversible_adhesion_forms_on_contact_and_breaks_out_of_range():
    sp = species(stiffness=K, adhesion_force_max=F0, adhesion_range=RA,
                 adhesion=laws.IrreversibleAdhesion())
    # approach from outside: no force until contact
    d, f, sim = driven(sp, 1.5 * RA, -0.5, 70)
    assert np.all(f[d <= 0] == 0.0)
    assert np.any(d > 0.5e-6)
    assert np.allclose(f[d > 0], linear_samples(d, 0.5e-6)[d > 0] - F0, rtol=1e-9)
    # then pull apart: the tail acts until the range, then the bond is gone
    sim.particles.velocity[1] = (0.5, 0, 0)
    dd, ff = [], []
    for _ in range(140):
        sim.run(steps=1, progress=False)
        x = sim.particles.position
        dd.append(2 * R - (x[1, 0] - x[0, 0]))
        ff.append(-sim.particles.force[0, 0])
    dd, ff = np.array(dd), np.array(ff)
    tail = (dd < 0) & (dd > -RA)
    assert tail.sum() > 10
    assert np.allclose(ff[tail], -F0 * (1 + dd[tail] / RA), rtol=1e-9)
    assert np.all(ff[dd <= -RA] == 0.0)
    # re-approach: the bond does not come back before contact
    sim.particles.velocity[1] = (-0.5, 0, 0)
    for _ in range(20):
        sim.run(steps=1, progress=False)
        x = sim.particles.position
        if 2 * R - (x[1, 0] - x[0, 0]) < 0:
            assert sim.particles.force[0, 0] == 0.0


def test_jkr_pull_off_force():
    E, nu, w = 1e9, 0.3, 0.05
    sp = species(normal=laws.HertzianViscoelastic(), adhesion=laws.JKRAdhesion(),
                 elastic_modulus=E, poisson_ratio=nu, work_of_adhesion=w)
    assert type(sp.parts("p", "p")["adhesion"]) is laws.JKRAdhesion
    Eeff = laws.effective_modulus(E, nu, E, nu)
    fpull, dc = laws.JKRAdhesion.pull_off(w, Eeff, REFF)
    assert fpull == pytest.approx(1.5 * math.pi * w * REFF)
    # drive from 4 dc down to separation, 400 samples
    u = 4 * dc / 400 / 1e-7
    d, f, _ = driven(sp, -4 * dc, u, 420, dt=1e-7)
    kh = 4 / 3 * Eeff * np.sqrt(REFF)
    hertz = spring_samples(d, u * 1e-7, lambda x: kh * x**1.5, lambda x: 0.4 * kh * x**2.5)
    expect = hertz + laws.JKRAdhesion.force(d, w, Eeff, REFF)
    assert np.allclose(f, expect, rtol=1e-9, atol=1e-15)
    assert -f.min() == pytest.approx(fpull, rel=1e-3)
    assert d[np.argmin(f)] == pytest.approx(dc, rel=0.02)


def test_liquid_bridge_rupture_distance_and_curve():
    vol, gam, th = 1e-12, 0.072, 0.3       # 1 nL, water, 17 deg
    sc = laws.LiquidBridgeWillett.rupture_distance(vol, th)
    assert sc == pytest.approx((1 + th / 2) * vol ** (1 / 3))
    sp = species(stiffness=K, liquid_volume=vol, surface_tension=gam, contact_angle=th)
    assert type(sp.parts("p", "p")["adhesion"]) is laws.LiquidBridgeWillett
    # approach from inside the rupture distance: no bridge before contact
    d, f, sim = driven(sp, 0.5 * sc, -2.0, 40)
    assert np.all(f[d <= 0] == 0.0) and np.any(d > 0)
    f0 = 4 * math.pi * REFF * gam * math.cos(th)
    assert np.allclose(f[d > 0], linear_samples(d, 2e-6)[d > 0] - f0, rtol=1e-9)
    # pull apart: Willett's curve, rupture at s_c (within one step of travel)
    u, dt = 0.5, 1e-6
    sim.particles.velocity[1] = (u, 0, 0)
    dd, ff = [], []
    for _ in range(int(1.3 * sc / (u * dt)) + 60):
        sim.run(steps=1, progress=False)
        x = sim.particles.position
        dd.append(2 * R - (x[1, 0] - x[0, 0]))
        ff.append(-sim.particles.force[0, 0])
    s, ff = -np.array(dd), np.array(ff)
    br = (s > 0) & (s < sc)
    # (+ the elastic share of the first sample out of contact, whose window starts in it)
    expect = (laws.LiquidBridgeWillett.force(s[br], vol, gam, th, REFF)
              + linear_samples(-s, u * dt)[br])
    assert np.allclose(ff[br], expect, rtol=1e-9)
    s_last = s[ff < 0].max()
    assert s_last < sc <= s_last + u * dt * 1.0001
    assert np.all(ff[s >= sc] == 0.0)
    # Willett's closed form at s^ = 1: F0/(1 + 1.05 + 2.5)
    s1 = math.sqrt(vol / (2 * REFF))
    assert laws.LiquidBridgeWillett.force(s1, vol, gam, th, REFF) == pytest.approx(-f0 / 4.55)
