"""Showcase demos d41 (granular jet) and d43 (chute segregation): the physics they show, in
reduced runs (each well under 20 s of CPU time).

* the jump locator of d41 finds a known Froude-number crossing on a synthetic profile to within
  the interpolation error, skips empty columns and reports no jump when there is none;
* on the coarse-grained, depth-averaged fields of a real plane carrying a known jump (a thin
  fast layer downslope of a thick slow block, run a few steps) the Froude number is above one
  on the fast side and below one on the thick side, the located jump sits at the step, and the
  heights and speed are those built (the full jet run shows the same chain on a real jet);
* the Gray-Chugunov steady profile of d43 conserves the mean and its Peclet fit recovers a
  known Pe;
* after a reduced real segregation run the small-particle fraction is higher at the base than
  at the top, and the large beads' centre of mass has risen above the small beads'.
"""
import numpy as np
import pytest

from demos import d41_granular_jet as jet
from demos import d43_chute_segregation as seg


# ------------------------------------------------------------------------ jump locator
def test_jump_locator_synthetic_profile():
    x = np.linspace(0.0, 0.06, 61)                      # m, 1 mm spacing
    xi = 0.04
    # F decays away from the impact on both sides: F = 4 exp(-|x - xi| / l), F = 1 at
    # |x - xi| = l ln 4
    ell = 0.006
    fr = 4.0 * np.exp(-np.abs(x - xi) / ell)
    x_up, f_in, f_out = jet.locate_jump(x, fr, xi, -1)
    exact = xi - ell * np.log(4.0)
    # linear interpolation of a convex profile over 1 mm: error below 0.1 mm
    assert x_up == pytest.approx(exact, abs=1e-4)
    assert f_in > 1.0 > f_out
    x_dn = jet.locate_jump(x, fr, xi, +1)[0]
    assert x_dn == pytest.approx(xi + ell * np.log(4.0), abs=1e-4)
    # empty columns (NaN) between impact and jump are skipped, not taken as subcritical
    fr2 = fr.copy()
    fr2[(x > xi - 0.004) & (x < xi - 0.002)] = np.nan
    assert jet.locate_jump(x, fr2, xi, -1)[0] == pytest.approx(exact, abs=1e-4)
    # all supercritical: no jump
    assert np.isnan(jet.locate_jump(x, fr + 1.0, xi, -1)[0])
    # a subcritical impact zone followed by a supercritical patch and a drop: the walk
    # starts at the first supercritical point, the crossing is the drop after it
    fr3 = np.full(len(x), 0.5)
    fr3[21:35] = 2.0                                 # x = 21 mm .. 34 mm
    assert jet.locate_jump(x, fr3, xi, -1)[0] == pytest.approx(0.021 - 0.001 / 1.5, abs=1e-9)


def test_steadiness_of_a_synthetic_history():
    """The full mode's steadiness numbers on a made-up history: the spreads over the last
    three windows (not the earlier, drifting ones), the relative count spread and drift, the
    outflow over the inflow."""
    D = jet.D
    xi = 0.0
    hist = dict(t=[0.25, 0.5, 0.75, 1.0, 1.25],
                n=[1000, 3000, 3900, 4000, 4100],
                x_jump=[xi + 0.1 * D] * 5,
                x_tail=[xi + 30 * D, xi + 20 * D, xi + 15 * D, xi + 14 * D, xi + 15.5 * D],
                y_plus=[10 * D] * 4 + [10.5 * D], y_minus=[-10 * D] * 5,
                inflow=[15000.0] * 5, outflow=[5000.0, 10000.0, 14000.0, 15000.0, 16000.0])
    st = jet.steadiness(hist, 3)
    assert st["windows"] == 3
    assert st["tail_range"] == pytest.approx(1.5, abs=1e-9)
    assert st["head_range"] == pytest.approx(0.0, abs=1e-9)
    assert st["width_range"] == pytest.approx(0.25, abs=1e-9)       # half-width 10 -> 10.25 d
    assert st["n_mean"] == pytest.approx(4000.0)
    assert st["n_spread"] == pytest.approx(200 / 4000)
    assert st["n_drift"] == pytest.approx(100 / 4000)              # +100 beads per window
    assert st["out_in"] == pytest.approx(45000 / 45000)
    # a missing crossing makes the spread NaN (not steady), not a small number
    hist["x_tail"][-1] = float("nan")
    assert np.isnan(jet.steadiness(hist, 3)["tail_range"])


def _two_state_plane(x0_d=8.0, h_slow_d=6.0, u_slow=0.05, u_fast=1.0):
    """A real plane of the jet demo (its rough base, gravity and domain) carrying, upslope of
    x0, a block of beads h_slow deep moving slowly and, downslope of x0, a single fast layer:
    a hydraulic jump of known position, heights and speeds, run for a few steps, then
    coarse-grained and depth-averaged exactly as the demo does."""
    D = jet.D
    sim, chute, _jet, _sides, info = jet.build(**jet.SMOKE)
    sim.boundaries.clear()                          # no jet, no deletion: a fixed state
    zt, L, W = info["base_top"], chute.length, chute.width
    r = 0.47 * D
    pts, vel = [], []
    for x in np.arange(0.5 * D, x0_d * D, D):
        for y in np.arange(0.5 * D, W - 0.4 * D, D):
            for z in np.arange(zt + 0.55 * D, zt + h_slow_d * D, D):
                pts.append((x, y, z))
                vel.append((u_slow, 0.0, 0.0))
    for x in np.arange(x0_d * D + 0.6 * D, L - 0.4 * D, 1.2 * D):
        for y in np.arange(0.5 * D, W - 0.4 * D, 1.2 * D):
            pts.append((x, y, zt + 0.55 * D))
            vel.append((u_fast, 0.0, 0.0))
    pts, vel = np.array(pts), np.array(vel)
    sim.particles.add_many(pts, np.full(len(pts), r), velocity=vel, species="glass")
    sim.run(steps=20, progress=False)
    grid = jet.cg_grid(sim, chute)
    c = jet.cg.CG(grid, jet.cg.Lucy(cutoff=1.5 * D))
    p = sim.particles
    f = c.evaluate(p.position, p.velocity, p.mass, p.radius, mask=jet.on_plane(sim, info))
    info = dict(info)
    info["impact"] = np.array([(x0_d + 4.0) * D, 0.5 * W, zt])   # walk upslope from here
    return jet.analyse(f, sim, chute, info), x0_d * D


def test_jump_located_on_real_cg_fields_of_a_known_jump():
    """Depth-averaged CG fields of a known two-state flow: Froude number above one on the fast
    (upstream, supercritical) side, below one on the slow thick side, the F = 1 crossing at
    the step, the heights and the speed of the fast layer as built."""
    D = jet.D
    res, x0 = _two_state_plane()
    x, fr_c, h_c, u = res["x"], res["fr_c"], res["h_c"], res["u"]
    xj = res["x_jump"]
    assert xj == pytest.approx(x0, abs=1.5 * D)
    fast = (x > x0 + 2 * D) & (x < x0 + 6 * D)
    slow = (x < x0 - 2 * D) & (x > 2 * D)
    assert np.all(fr_c[fast] > 1.0) and np.all(fr_c[slow] < 1.0)
    assert np.nanmin(fr_c[fast]) > 3.0 and np.nanmax(fr_c[slow]) < 0.3
    # the thick side: the block's height (6 d, top centres at 5.55 d) within 15 %
    assert np.nanmean(h_c[slow]) == pytest.approx(6.0 * D, rel=0.15)
    assert np.nanmean(h_c[slow]) > 3.0 * np.nanmean(h_c[fast])     # the jump thickens
    # the fast layer's depth-averaged speed as built (gravity adds < 1 % in 20 steps)
    yc = np.abs(res["y"] - 0.5 * res["y"].max()) < 3 * D
    ufast = np.nanmean(u[fast][:, yc, 0])
    assert ufast == pytest.approx(1.0, rel=0.03)


def test_real_jet_supercritical_inside_subcritical_beyond_the_jump(tmp_path):
    """A real (reduced) jet run, ``d41 --test``: a jet of radius 3 d at 1 m/s onto a rough
    plane at 17 deg open on all four edges (36 d x 26 d), 0.8 s, fields averaged over the last
    0.3 s (measured: core F = 1.83 at x_i + 5.5 d; the F = 1 crossings 0.7 d downslope of the
    jet axis (head), 13.3 d downslope (tail) and 6.6 d to either side; mean F 0.72 over 1-8 d
    beyond the tail, 0.39 upslope of the head, 0.60 beyond the sides; ~22 s CPU). The Froude
    number is above one inside the jump and below one outside it on the centre line downslope
    and upslope and across the slope. (The full mode runs to a steady state; this reduced run
    is still filling the plane, which does not change the sign of F - 1 on either side.)"""
    D = jet.D
    sim, res, s, _ = jet.main(["--test", "--quiet", "--out", str(tmp_path)])
    x, fr_c = res["x"], res["fr_c"]
    # a supercritical core downslope of the jet axis
    assert 0.0 <= s["x_core_d"] <= 12.0, s["x_core_d"]
    assert s["fr_core"] > 1.3, s["fr_core"]
    # the jump is found on the centre line downslope (the teardrop's tail) and upslope (head),
    # enclosing a supercritical stretch several d long (every profile point inside has F > 1
    # by the construction of the walk)
    assert np.isfinite(res["x_tail"]) and np.isfinite(res["x_jump"]), (res["x_tail"],
                                                                      res["x_jump"])
    assert res["x_tail"] - res["x_jump"] > 8 * D
    assert -4.0 < s["x_jump_d"] < 4.0            # the head: within the jet's footprint
    inside = (x > res["x_jump"] + D) & (x < res["x_tail"] - D) & np.isfinite(fr_c)
    assert inside.sum() >= 6 and np.mean(fr_c[inside]) > 1.2, fr_c[inside]
    # beyond the tail (downstream of the jump): subcritical, clearly
    beyond = (x > res["x_tail"] + D) & (x < res["x_tail"] + 8 * D)
    assert beyond.sum() >= 5 and np.nanmean(fr_c[beyond]) < 0.9, fr_c[beyond]
    assert np.mean(fr_c[beyond] < 1.0) >= 0.8
    # upslope of the head: subcritical (the flow stopped by gravity)
    up = (x < res["x_jump"] - 2 * D) & (x > res["x_jump"] - 10 * D)
    assert np.nanmean(fr_c[up]) < 0.5, fr_c[up]
    # across the slope at the core: crossings on both sides, F < 1 beyond them
    assert np.isfinite(res["y_plus"]) and np.isfinite(res["y_minus"])
    assert 3.0 * D < res["half_width"] < 12.0 * D, res["half_width"] / D
    y, fr_y, yc = res["y"], res["fr_y"], 0.5 * (res["y_plus"] + res["y_minus"])
    side = (np.abs(y - yc) > res["half_width"] + D) & (np.abs(y - yc) < res["half_width"] + 5 * D)
    assert side.sum() >= 4 and np.nanmean(fr_y[side]) < 0.9, fr_y[side]


# ------------------------------------------------------------------------ segregation
def test_gray_chugunov_profile_and_fit():
    zeta = np.linspace(0.0, 1.0, 101)
    for pe, mean in ((2.0, 0.5), (8.0, 0.5), (8.0, 0.3)):
        phi, _ = seg.gray_chugunov(zeta, pe, mean)
        assert np.trapezoid(phi, zeta) == pytest.approx(mean, abs=2e-3)
        # zero net flux: d phi / d zeta = -Pe phi (1 - phi)
        dphi = np.gradient(phi, zeta)
        np.testing.assert_allclose(dphi[5:-5], -pe * phi[5:-5] * (1 - phi[5:-5]),
                                   rtol=2e-2, atol=1e-3)
    phi, _ = seg.gray_chugunov(zeta, 6.0, 0.5)
    pe, rms = seg.fit_peclet(zeta, phi, 0.5)
    assert pe == pytest.approx(6.0, abs=0.05) and rms < 1e-3


def test_segregation_small_beads_at_the_base(tmp_path):
    sim, res, s, _ = seg.main(["--test", "--quiet", "--out", str(tmp_path)])
    # well mixed at the start: the centres of mass of both species within 1 d_s
    assert abs(s["com_gap0"]) < 1.0
    # after the run the base is richer in small beads than the top, by a margin
    assert s["phi_base"] > s["phi_top"] + 0.2
    assert s["com_gap"] > 0.8                        # large beads above the small ones
