"""Showcase demos of the MercuryDPM review (issue 10, items 1 and 3), checked in their reduced
modes: radial size segregation in a rotating drum, screw-feeder discharge rising with the
rotation rate. The numbers the thresholds are set against are in docs/showcase_drum_screw.md."""
import numpy as np

from demos import d40_polydisperse_drum as drum_demo
from demos import d42_screw_feeder as screw_demo


def test_drum_small_particles_gather_in_the_bed_core():
    """1:3 uniform-in-volume sizes, ~200 particles, two revolutions at Fr = 0.2, over the
    first three seeds. A 200-bead bed is noisy: over seeds 1-10 the late segregation index S
    ranges 0.03-0.19 (mean ~0.1), the filled bed is already weakly ordered (S = -0.02..0.12,
    percolation while it fills), so single seeds cannot show the growth; an ensemble of three
    shows where the small beads are. The run is chaotic: on another CPU (glibc picks its math
    functions by CPU) it rounds differently and gives another member of the ensemble for the
    same seed (on an AMD EPYC, seeds 1-10: S 0.00-0.18, distance ratio 0.78-1.02), so the
    thresholds hold for the ensemble, not for one machine's numbers."""
    S, ratio, inout = [], [], []
    for seed in (1, 2, 3):
        sim, drum, hist, first, last = drum_demo.simulate(dict(drum_demo.REDUCED, seed=seed))
        assert sim.particles.radius.max() / sim.particles.radius.min() > 2.5
        assert abs(drum_demo.revolutions(drum, sim.time) - 2.0) < 0.01
        late = hist["rev"] >= 1.5                   # the last half revolution, time-averaged
        # segregation index: rank correlation of radius with distance from the bed's centre
        # of mass (> 0: small ones in the core)
        S.append(float(hist["S"][late].mean()))
        # mean distance of the smallest fifth over that of the largest fifth
        ratio.append(float(hist["d_ratio"][late].mean()))
        # final snapshot: mean radius in the inner third of the bed over the outer third
        d, r = last["d"], last["r"]
        inner, outer = d < np.quantile(d, 1 / 3), d > np.quantile(d, 2 / 3)
        inout.append(float(r[inner].mean() / r[outer].mean()))
    # measured (seeds 1, 2, 3) on an AMD EPYC: S 0.076, 0.114, 0.168; ratio 0.953,
    # 0.887, 0.779; inner/outer 0.956, 0.914, 0.898 (an Intel CPU, seeds 1, 2: S 0.099,
    # 0.085; ratio 0.878, 0.883; inner/outer 0.940, 0.984). A bed mixed at random has ratio near 1.
    assert min(S) > 0.02 and np.mean(S) > 0.05, S
    assert max(ratio) < 0.98 and np.mean(ratio) < 0.93, ratio
    assert np.mean(inout) < 0.98, inout


def test_detector_comparison_same_pairs_on_a_polydisperse_state():
    # the detection-alone benchmark of d40 on a saved state of a short drum run: every
    # variant (automatic HGrid, 2 and 3 forced levels, linked cell) finds the same candidate
    # pairs, the forced variants have the levels asked for, and the cost model's table is
    # filled for the automatic candidates
    snaps = []
    sim, drum, hist, first, last = drum_demo.simulate(drum_demo.SMOKE, snapshots=snaps)
    assert [s["label"] for s in snaps][0] == "after filling" and len(snaps) >= 2
    rows = drum_demo.detection_alone(snaps[-1:], repeats=1)
    row = rows[0]
    counts = set(row["pairs"].values())
    assert len(counts) == 1 and counts.pop() > sim.particles.n / 2, row["pairs"]
    assert row["levels"]["HGrid (2 levels)"] == 2 and row["levels"]["HGrid (3 levels)"] == 3
    assert row["levels"]["LinkedCell"] == 1
    assert 1 in row["model_auto_table_ms"] and row["model_ms"]["HGrid (2 levels)"] > 0


def test_segregation_index_limits():
    x = np.arange(50.0)
    assert abs(drum_demo.spearman(x, x ** 3) - 1.0) < 1e-12
    assert abs(drum_demo.spearman(x, -x) + 1) < 1e-12
    rng = np.random.default_rng(0)
    assert abs(drum_demo.spearman(rng.random(4000), rng.random(4000))) < 0.05


def test_screw_feeder_flow_rate_rises_with_rotation_rate():
    """8 rev/s, then 3 rev/s, summed over seeds 1-4. One reduced window (0.1 s) sees only a
    few beads leave the tube (single seeds at 8 rev/s: 0.7-4.8 g/s), so the check is on the
    ensemble: summed discharge 9.4 vs 7.3 g/s (x1.29; seeds 5-8: x1.97), summed inflow into
    the tube 52.7 vs 26.1 g/s (x2.0; seeds 5-8: x1.3)."""
    out = {8.0: 0.0, 3.0: 0.0}
    inflow = {8.0: 0.0, 3.0: 0.0}
    for seed in (1, 2, 3, 4):
        res = screw_demo.run(dict(screw_demo.REDUCED, seed=seed))
        for r in res["rows"]:
            assert r["rate"] >= 0.0
            out[r["f"]] += r["rate"]
            inflow[r["f"]] += r["rate_in"]
    assert out[3.0] > 0.0 and inflow[3.0] > 0.0
    assert out[8.0] > 1.15 * out[3.0], out
    assert inflow[8.0] > 1.15 * inflow[3.0], inflow
