"""Pair-loop cost: CPU time per particle-step of a peer scene, old build against new build.

Runs the scene (``d10``, ``d30``, ``d1``, ``s1`` of ``shared/peers``, or ``bidisperse10`` of
``share/beds``) with the peers' set-up (``benchmarks/settle.py build``: linear spring-dashpot,
sliding friction with history, plain velocity Verlet unless ``--predictor``) in child processes,
one per build, interleaved (old, new, old, new, ...), and prints the best CPU time per
particle-step of each and the ratio. The builds are pydpm trees given by their paths (the child
runs with ``PYTHONPATH=<tree>``), so a copy of the old package can be timed against the
working tree on a loaded machine. ``--dump FILE`` (child mode) writes the positions and
velocities after the run; ``--check`` compares the builds' final states (bit-identical?).

    python benchmarks/pairloop.py --trees /tmp/old,. [--scene d10] [--steps 300] [--repeat 5]
                                  [--predictor] [--check]
    python benchmarks/pairloop.py --trees .,. --generic --check   # fast path vs generic kernels
    python benchmarks/pairloop.py --child [--scene d10] [--steps 300] [--dump out.npz]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def child(a):
    import warnings
    warnings.simplefilter("ignore")
    sys.path.insert(0, str(HERE))
    import numpy as np
    import _peers
    import _scenes
    from settle import build
    if a.restart:
        from pydpm.io.restart import load_restart
        sim = load_restart(a.restart)
        sim.engine.predict = bool(a.predictor)
    elif a.scene in _peers.STORED_SCENES or a.scene in _peers.GENERATED_SCENES:
        d = _peers.make_scene(a.scene, outdir=tempfile.mkdtemp())
    else:
        d = HERE.parent / "share" / "beds" / a.scene
    if not a.restart:
        arr = _scenes.scene_to_pydpm_arrays(_peers.load_scene(d))
        sim = build(arr, "predictor" if a.predictor else "verlet")
    if a.generic:
        sim.engine.fast_path = False
    sim.run(steps=a.warmup, progress=False)
    c0 = time.process_time()
    w0 = time.perf_counter()
    sim.run(steps=a.steps, progress=False)
    cpu = time.process_time() - c0
    wall = time.perf_counter() - w0
    n = sim.particles.n
    if a.dump:
        o = np.argsort(np.asarray(sim.particles.id))
        np.savez(a.dump, x=np.asarray(sim.particles.position)[o],
                 v=np.asarray(sim.particles.velocity)[o],
                 w=np.asarray(sim.particles.angular_velocity)[o],
                 wf=np.array([np.asarray(wl.force) for wl in sim.walls]).reshape(-1),
                 wt=np.array([np.asarray(wl.torque) for wl in sim.walls]).reshape(-1))
    print(json.dumps(dict(cpu=cpu / (a.steps * n) * 1e6, wall=wall / (a.steps * n) * 1e6,
                          pairs=sim.engine.npairs, n=n)))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--child", action="store_true")
    ap.add_argument("--scene", default="d10")
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--warmup", type=int, default=20)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--predictor", action="store_true")
    ap.add_argument("--dump", default=None)
    ap.add_argument("--restart", default=None, help="start from this restart file instead "
                    "(engine.predict set by --predictor)")
    ap.add_argument("--generic", action="store_true",
                    help="engine.fast_path = False (generic kernels) in the first tree's runs")
    ap.add_argument("--trees", default=None, help="comma-separated pydpm trees (old,new)")
    ap.add_argument("--check", action="store_true", help="compare the final states")
    a = ap.parse_args(argv)
    if a.child:
        return child(a)
    trees = [str(Path(t).resolve()) for t in (a.trees or str(HERE.parent)).split(",")]
    label = [t + (" (generic kernels)" if a.generic and k == 0 else "")
             for k, t in enumerate(trees)]
    best = [None] * len(trees)
    dumps = {}
    for rep in range(a.repeat):
        for k, t in enumerate(trees):
            cmd = [sys.executable, str(Path(__file__).resolve()), "--child", "--scene", a.scene,
                   "--steps", str(a.steps), "--warmup", str(a.warmup)]
            if a.predictor:
                cmd.append("--predictor")
            if a.restart:
                cmd += ["--restart", a.restart]
            if a.generic and k == 0:
                cmd.append("--generic")
            if a.check and rep == 0:
                dumps[k] = os.path.join(tempfile.mkdtemp(), f"state{k}.npz")
                cmd += ["--dump", dumps[k]]
            env = dict(os.environ, PYTHONPATH=t)
            out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
            r = json.loads(out.stdout.strip().splitlines()[-1])
            print(f"rep {rep + 1} {label[k]}: {r['cpu']:.4f} us/p-step CPU "
                  f"({r['wall']:.4f} wall), {r['pairs']} pairs", flush=True)
            if best[k] is None or r["cpu"] < best[k]["cpu"]:
                best[k] = r
    print(f"scene {a.restart or a.scene}, {a.steps} steps, "
          f"{'predictor' if a.predictor else 'verlet'}, load {os.getloadavg()[0]:.1f}")
    for k in range(len(trees)):
        print(f"  {label[k]}: best {best[k]['cpu']:.4f} us/p-step CPU")
    if len(trees) == 2:
        print(f"  ratio second/first {best[1]['cpu'] / best[0]['cpu']:.3f}")
    if a.check and len(trees) == 2:
        import numpy as np
        s0, s1 = np.load(dumps[0]), np.load(dumps[1])
        for key in ("x", "v", "w", "wf", "wt"):
            dif = np.max(np.abs(s0[key] - s1[key])) if s0[key].size else 0.0
            scale = np.max(np.abs(s0[key])) if s0[key].size else 0.0
            print(f"  {key}: max |second - first| {dif:.3e} (max |first| {scale:.3e})"
                  + ("  bit-identical" if np.array_equal(s0[key], s1[key]) else ""))

if __name__ == "__main__":
    main()
