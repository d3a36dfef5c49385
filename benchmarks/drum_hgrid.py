"""HGrid vs linked cell on the polydisperse drum of demos/d40, for both readings of "sizes
drawn from a uniform volume distribution, 1:10".

* ``particle-volume``: each bead's volume uniform between V(r_min) and V(r_max) (d40's
  default). Most beads are large (12 % below r_max/2); HGrid's cost model picks one level and
  the two detectors do the same work (d40 measures this on its full scene).
* ``size-by-volume``: the same total volume in every radius interval (number density ~ r^-3,
  ``distributions.PowerLaw(r_min, r_max, -3)``), the usual meaning of a size distribution
  given "by volume". Most beads are small, a few large ones are 10x bigger: the case the
  hierarchical grid is for.

The drum (d40's builder and contact law; radius, length, stiffness below) is filled and spun
up once per reading; from that state (restart file) each detector runs ``--steps`` steps,
alternating, ``--repeat`` times; the best CPU time of each is kept. Prints the cost model's
choice, CPU microseconds per particle-step and the ratio, and the detection alone (rebuild +
candidate pairs on the final state, best of 5).

    python benchmarks/drum_hgrid.py [--psd size-by-volume|particle-volume|both] [--steps N]
        [--repeat K] [--out DIR]
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, os.path.join(os.path.dirname(HERE), "demos"))

import numpy as np  # noqa: E402

from d40_polydisperse_drum import build  # noqa: E402
from pydpm.detection import HGrid, LinkedCell  # noqa: E402
from pydpm.io.restart import load_restart, save_restart  # noqa: E402

# A smaller drum than d40's full scene (whose size-by-volume fill would be ~10^5 beads) and
# 5x stiffer beads (E = 1e7 Pa): a 0.4 mm bead under a few 4 mm beads would otherwise sink
# past half its radius.
SCENE = dict(r_max=4e-3, ratio=10.0, drum_radius=0.03, length=0.024, fill=0.5, froude=0.1,
             revolutions=0.0, settle=0.15, ramp=0.05, dt_ratio=20.0, E=1e7, seed=7)
SPIN = 0.35          # s simulated before timing: filled, settled, turning for 0.15 s


def prepare(psd, out):
    path = os.path.join(out, f"drum_hgrid_{psd}.restart")
    if not os.path.exists(path):
        sim, _ = build(dict(SCENE, psd=psd))
        sim.run(time=SPIN, progress=False)
        save_restart(sim, path)
    return path


def detection_alone(sim, det, repeat=5):
    p = sim.particles
    reach = p.buffers["interaction_radius"][:p.n] + 0.5 * sim.engine.skin
    lo, hi = p.position.min(axis=0) - reach.max(), p.position.max(axis=0) + reach.max()
    best = math.inf
    for _ in range(repeat):
        t0 = time.thread_time()
        det.build(p.position, reach, lo, hi, np.zeros(3, bool), 3)
        det.pairs()
        best = min(best, time.thread_time() - t0)
    return best


def run(psd, steps, repeat, out):
    path = prepare(psd, out)
    best = {}
    for _ in range(repeat):
        for name, make in (("HGrid", HGrid), ("LinkedCell", LinkedCell)):
            sim = load_restart(path, detection=make())
            sim.run(steps=1, progress=False)
            r0, c0 = sim.engine.rebuilds, time.process_time()
            sim.run(steps=steps, progress=False)
            cpu = time.process_time() - c0
            if cpu < best.get(name, (math.inf,))[0]:
                best[name] = (cpu, sim.engine.rebuilds - r0, sim)
    n = best["HGrid"][2].particles.n
    print(f"\n{psd}: {n} beads, r_min:r_max = 1:{SCENE['ratio']:g}, {steps} steps "
          f"(best of {repeat}, CPU time)")
    print(best["HGrid"][2].detection.describe())
    for name in ("HGrid", "LinkedCell"):
        cpu, rb, _ = best[name]
        print(f"  {name:10s} {cpu / steps / n * 1e6:7.3f} us/particle-step CPU, {rb} rebuilds")
    whole = best["LinkedCell"][0] / best["HGrid"][0]
    sim = best["HGrid"][2]
    dh, dl = detection_alone(sim, HGrid()), detection_alone(sim, LinkedCell())
    print(f"  whole step: LinkedCell / HGrid = {whole:.2f}; detection alone: "
          f"{dh * 1e3:.2f} ms vs {dl * 1e3:.2f} ms, LinkedCell / HGrid = {dl / dh:.1f}")
    return whole, dl / dh


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--psd", default="both",
                    choices=("both", "size-by-volume", "particle-volume"))
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--out", default=os.path.join(HERE, "out"))
    a = ap.parse_args(argv)
    if a.steps < 1 or a.repeat < 1:
        raise SystemExit("--steps, --repeat: must be >= 1")
    os.makedirs(a.out, exist_ok=True)
    print(f"reproduce: python benchmarks/drum_hgrid.py {' '.join(argv or sys.argv[1:])}; "
          f"load average {os.getloadavg()[0]:.1f}")
    for psd in (("size-by-volume", "particle-volume") if a.psd == "both" else (a.psd,)):
        run(psd, a.steps, a.repeat, a.out)


if __name__ == "__main__":
    main()
