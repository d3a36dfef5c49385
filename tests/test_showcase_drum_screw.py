"""Showcase demos of the MercuryDPM review (issue 10, items 1 and 3), checked in their reduced
modes: radial size segregation in a rotating drum, screw-feeder discharge rising with the
rotation rate. The numbers the thresholds are set against are in docs/showcase_drum_screw.md."""
import numpy as np

from demos import d40_polydisperse_drum as drum_demo
from demos import d42_screw_feeder as screw_demo


def test_drum_small_particles_gather_in_the_bed_core():
    # 1:3 uniform-in-volume sizes, ~200 particles, two revolutions at Fr = 0.2
    sim, drum, hist, first, last = drum_demo.simulate(drum_demo.REDUCED)
    assert sim.particles.radius.max() / sim.particles.radius.min() > 2.5
    assert abs(drum_demo.revolutions(drum, sim.time) - 2.0) < 0.01
    late = hist["rev"] >= 1.5                       # the last half revolution, time-averaged
    S_late = float(hist["S"][late].mean())
    ratio_late = float(hist["d_ratio"][late].mean())
    # the segregation index (rank correlation of radius with distance from the bed's centre
    # of mass) grows from the filled state and is clearly positive: small ones in the core
    assert S_late > first["S"] + 0.07, (first["S"], S_late)
    assert S_late > 0.12, S_late
    # the smallest fifth sits nearer the core than the largest fifth
    assert ratio_late < 0.9, ratio_late
    # and in the final snapshot: mean radius in the inner third of the bed below the outer third
    d, r = last["d"], last["r"]
    inner, outer = d < np.quantile(d, 1 / 3), d > np.quantile(d, 2 / 3)
    assert r[inner].mean() < 0.95 * r[outer].mean(), (r[inner].mean(), r[outer].mean())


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
    res = screw_demo.run(screw_demo.REDUCED)            # 8 rev/s, then 3 rev/s
    rows = {r["f"]: r for r in res["rows"]}
    hi, lo = rows[8.0], rows[3.0]
    assert lo["rate"] > 0.0
    assert hi["rate"] > 1.5 * lo["rate"], (hi["rate"], lo["rate"])
    assert hi["rate_in"] > 1.5 * lo["rate_in"], (hi["rate_in"], lo["rate_in"])
    assert res["outlet"].n_removed > 0 and res["keep"].n_inserted > 0   # fed and discharged
