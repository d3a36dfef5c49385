"""CG width against noise, resolution and cost on a synthetic settled column and a real bed.

Scene (synthetic, no engine): particles of diameter ~d (radius jitter +-10%) on a jittered simple
cubic lattice, nx x ny x nz, resting on a flat wall at z = 0. Vertical neighbours touch; the
contact force on a particle from the one below is the weight of its column above it (itself
included), and the bottom layer rests on the wall: every particle is in static equilibrium
under gravity, so the stress is lithostatic sigma_zz(z) = (weight above z) / area.

Measured for Lucy functions of cutoff c = (1 ... 6) d on a Z profile and an XYZ grid:

* noise: relative rms deviation of the density in the bulk from its mean and of sigma_zz from
  the straight-line (lithostatic) fit, over points more than c from base and surface;
* resolution: 10-90 % width of the density step at the free surface;
* cost: CPU time (process_time, robust on a shared machine) of one evaluation on an XYZ grid of spacing d/2 (particles + contacts +
  wall contacts), and the time against the particle number at fixed c.

The same on a real packing (second row of the chart, where the shared peer scenes are
found): the settled bed d1 of ``shared/peers/scenes`` (10^4 beads of 1 mm in a closed box, its
linear law with friction, also on the walls; ``benchmarks/settle.py build``) after
``BED_STEPS`` steps in pydpm (the stored state has no tangential history; the bed readjusts
and comes to rest, kinetic energy ~1e-8 J), coarse-grained from the live state (particles,
contacts, wall contacts) on a Z grid of spacing d/20: density noise in the bulk and the
surface width (the surface: the 95 % point of z + r). Its sigma_zz is not lithostatic: the
side walls' friction carries part of the weight (Janssen), shown against the weight above
each height over the box's area; the CG boundary force density balances the difference.

Run: ``python benchmarks/cg.py`` (writes ``benchmarks/out/cg.png`` and prints the tables).

Runtime mode, ``python benchmarks/cg.py --runtime``: the cost of a :class:`pydpm.cg.RuntimeCG`
(``average="time"``, evaluated every step: the compiled accumulation in the engine's step loop)
on a Z grid of 100 points (Lucy and Gaussian of cutoff one diameter) on a 10^4-particle packing
relaxing on a base (``pydpm.cg.runtime.benchmark_scene``), as ``(time per step with CG) / (time per step without CG) - 1``, measured in one
invocation (variants interleaved, each between two blocks without CG; the median over the
rounds of its CPU time over theirs): the hook called before its time window
(nothing made for it: the hook call alone), density/velocity/kinetic stress, plus contact stress, all fields, and the
Python-level path for comparison; writes ``docs/charts/cg_runtime.png``. With ``--hertz`` the
same on the scene with Hertz contacts and Mindlin friction (the engine's generic pair loop, a
step about 2.5 times as long), ``docs/charts/cg_runtime_hertz.png``. With ``--threads N`` on N
engine threads, wall time (``docs/charts/cg_runtime_threadsN.png``, or ``_hertz_threadsN``).

Monolayer mode, ``python benchmarks/cg.py --monolayer``: runtime CG (Lucy, density, velocity,
kinetic and contact stress, every step) on 100 x 100 beads of 1 mm in one layer on a plane
base (a slightly compressed square lattice, periodic in x and y): every pair is nearly
perpendicular to the Z grid (100 points over the 10 mm domain, cutoff 2 mm: ~40 points in
each particle's reach), the case of the engine's direct list; blocks with and without CG
alternate, and the hook's own CPU time per evaluation is printed.

Kernel mode, ``python benchmarks/cg.py --kernel``: one compiled accumulation of the particle
part alone (Lucy, density/velocity/kinetic stress, Z grid of 100 points) on the benchmark
scene's state, repeated in one process with the AVX-512 forms on and off
(``pydpm._ext.cg.set_wide``: the bucket keys 8 at a time; on a machine without AVX-512 both
are the same); the least and the median time per accumulation of each.
"""
from __future__ import annotations

import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from pydpm import cg

G = 9.81


def column(nx=16, ny=16, nz=40, d=1e-3, seed=0):
    rng = np.random.default_rng(seed)
    ix, iy, _ = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij")
    a = 0.5 * d * rng.uniform(0.9, 1.1, ix.shape)
    x = np.stack([(ix + 0.5) * d, (iy + 0.5) * d, np.zeros(ix.shape)], -1)
    x[..., :2] += rng.uniform(-0.05, 0.05, x[..., :2].shape) * d
    # stack each column so that vertical neighbours touch
    z = np.cumsum(2 * a, axis=2) - a
    x[..., 2] = z
    m = 2500.0 * 4 / 3 * np.pi * a ** 3
    idx = np.arange(ix.size).reshape(ix.shape)
    above = np.cumsum(m[..., ::-1], axis=2)[..., ::-1]        # weight of k and everything above
    i = idx[:, :, 1:].ravel()
    j = idx[:, :, :-1].ravel()
    x, m, a = x.reshape(-1, 3), m.ravel(), a.ravel()
    f = np.zeros((len(i), 3))
    f[:, 2] = G * above[:, :, 1:].ravel()
    cp = x[j] + (a[j] / (a[i] + a[j]))[:, None] * (x[i] - x[j])
    k = idx[:, :, 0].ravel()
    fw = np.zeros((len(k), 3))
    fw[:, 2] = G * above[:, :, 0].ravel()
    wp = x[k].copy()
    wp[:, 2] = 0.0
    lo = np.zeros(3)
    hi = np.array([nx * d, ny * d, (nz + 5) * d])
    top = float((x.reshape(ix.shape + (3,))[..., -1, 2] + a.reshape(ix.shape)[..., -1]).mean())
    return {"x": x, "v": np.zeros_like(x), "m": m, "a": a, "contacts": (i, j, f, cp),
            "walls": (k, fw, wp), "lo": lo, "hi": hi, "top": top}


BED_STEPS = 3000


def settled_bed(steps=BED_STEPS):
    """The peers' settled bed d1 in pydpm (its box, law and time step) after ``steps`` steps,
    or None if the shared scenes are not found."""
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    try:
        import _peers
        import _scenes
        import settle
        arr = _scenes.scene_to_pydpm_arrays(_peers.load_scene(_peers.make_scene("d1")))
    except (FileNotFoundError, OSError, KeyError) as exc:
        print(f"settled bed: skipped ({exc})")
        return None
    sim = settle.build(arr)
    sim.run(steps=steps, progress=False)
    return sim


def evaluate(s, grid, f):
    c = cg.CG(grid, f)
    t0 = time.process_time()
    res = c.evaluate(s["x"], s["v"], s["m"], s["a"], contacts=s["contacts"], walls=s["walls"])
    return res, time.process_time() - t0


def noise_and_resolution(res, c, top):
    z = res.grid.axes[0]
    rho = res.density
    szz = res.stress[:, 2, 2]
    bulk = (z > c) & (z < top - c)
    if bulk.sum() < 3:
        return np.nan, np.nan, np.nan
    nrho = np.std(rho[bulk]) / np.mean(rho[bulk])
    fit = np.polyval(np.polyfit(z[bulk], szz[bulk], 1), z[bulk])
    nsig = np.sqrt(np.mean((szz[bulk] - fit) ** 2)) / np.abs(fit).max()
    ref = np.mean(rho[bulk])
    upper = z > top - 3 * c
    zz, rr = z[upper], rho[upper] / ref
    z90 = zz[np.flatnonzero(rr >= 0.9)[-1]] if np.any(rr >= 0.9) else np.nan
    z10 = zz[np.flatnonzero(rr >= 0.1)[-1]] if np.any(rr >= 0.1) else np.nan
    return nrho, nsig, z10 - z90


def main():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = 1e-3
    s = column(d=d)
    n = len(s["x"])
    ratios = [1.0, 1.5, 2.0, 3.0, 4.0, 6.0]
    print(f"column: {n} particles, {len(s['contacts'][0])} contacts, "
          f"{len(s['walls'][0])} wall contacts, top {s['top'] / d:.2f} d")
    fig, axes = plt.subplots(2, 5, figsize=(22, 8.4))
    axs = axes[0]
    rows = []
    for q in ratios:
        f = cg.Lucy(q * d)
        zgrid = cg.Grid("Z", domain=(s["lo"], s["hi"]), n=round(s["hi"][2] / (0.05 * d)) + 1)
        res, tz = evaluate(s, zgrid, f)
        nrho, nsig, wsurf = noise_and_resolution(res, q * d, s["top"])
        ngrid = np.round((s["hi"] - s["lo"]) / (0.5 * d)).astype(int) + 1
        xgrid = cg.Grid("XYZ", domain=(s["lo"], s["hi"]), n=ngrid)
        _, txyz = evaluate(s, xgrid, f)
        rows.append((q, nrho, nsig, wsurf / d, tz, txyz, xgrid.npoints))
        axs[0].plot(res.grid.axes[0] / d, res.density, label=f"c = {q:g} d")
        axs[1].plot(res.grid.axes[0] / d, res.stress[:, 2, 2], label=f"c = {q:g} d")
    print(f"{'c/d':>5} {'noise rho':>10} {'noise szz':>10} {'surface/d':>10} "
          f"{'t Z (s)':>9} {'t XYZ (s)':>10} {'XYZ pts':>9}")
    for r in rows:
        print(f"{r[0]:5.1f} {r[1]:10.2e} {r[2]:10.2e} {r[3]:10.2f} {r[4]:9.4f} {r[5]:10.3f} "
              f"{r[6]:9d}")
    # cost against particle number at fixed c = 2 d, grid spacing d/2
    sizes, times = [], []
    for nxy in (6, 10, 16, 24):
        s2 = column(nx=nxy, ny=nxy, nz=40, d=d, seed=1)
        ng = np.round((s2["hi"] - s2["lo"]) / (0.5 * d)).astype(int) + 1
        g2 = cg.Grid("XYZ", domain=(s2["lo"], s2["hi"]), n=ng)
        _, t = evaluate(s2, g2, cg.Lucy(2 * d))
        sizes.append(len(s2["x"]))
        times.append(t)
    print("cost vs particles (c = 2d, spacing d/2): " +
          ", ".join(f"N={a}: {t:.3f} s ({1e6 * t / a:.1f} us/particle)"
                    for a, t in zip(sizes, times)))
    q = np.array([r[0] for r in rows])
    axs[0].set(xlabel="z / d", ylabel="density (kg/m^3)", title="Z profiles (Lucy)")
    axs[0].legend(fontsize=7)
    axs[1].set(xlabel="z / d", ylabel="sigma_zz (Pa)",
               title="lithostatic stress (drops within c of the wall; t balances it)")
    axs[2].semilogy(q, [r[1] for r in rows], "o-", label="density noise")
    axs[2].semilogy(q, [r[2] for r in rows], "s-", label="sigma_zz noise")
    ax2 = axs[2].twinx()
    ax2.plot(q, [r[3] for r in rows], "k^--", label="surface 10-90% width")
    ax2.set_ylabel("surface width / d")
    axs[2].set(xlabel="cutoff c / d", ylabel="relative rms noise", title="noise vs resolution")
    axs[2].legend(fontsize=7, loc="lower left")
    ax2.legend(fontsize=7, loc="upper right")
    axs[3].loglog(q, [r[5] for r in rows], "o-", label=f"XYZ, spacing d/2, N={n}")
    axs[3].loglog(q, rows[0][5] * q ** 3, "k:", label="~ c^3")
    axs[3].set(xlabel="cutoff c / d", ylabel="CPU time (s)", title="cost vs width")
    axs[3].legend(fontsize=7)
    axs[4].plot(sizes, times, "s-", label="XYZ, c = 2d, spacing d/2")
    axs[4].plot(sizes, np.array(sizes) * times[-1] / sizes[-1], "k:", label="~ N")
    axs[4].set(xlabel="particles N", ylabel="CPU time (s)", title="cost vs particles")
    axs[4].legend(fontsize=7)
    bed_row(axes[1], ratios, d)
    fig.tight_layout()
    out = os.path.join(os.path.dirname(os.path.abspath(__file__)), "out")
    os.makedirs(out, exist_ok=True)
    fig.savefig(os.path.join(out, "cg.png"), dpi=110)
    print("wrote", os.path.join(out, "cg.png"))


def bed_row(axs, ratios, d):
    """The second row: noise and resolution on the settled bed (see the module docstring)."""
    sim = settled_bed()
    if sim is None:
        for ax in axs:
            ax.set_visible(False)
        return
    p = sim.particles
    top = float(np.percentile(p.position[:, 2] + p.radius, 95))
    lo, hi = np.asarray(sim.domain[0], float), np.asarray(sim.domain[1], float)
    hi = hi.copy()
    hi[2] = top + 6 * d
    nb = sim.contacts()
    print(f"settled bed d1: {p.n} particles, {int((nb['j'] >= 0).sum())} contacts, "
          f"{int((nb['j'] < 0).sum())} wall contacts, surface {top / d:.2f} d, "
          f"kinetic energy {p.kinetic_energy():.2e} J after {BED_STEPS} steps")
    rows = []
    for q in ratios:
        grid = cg.Grid("Z", domain=(lo, hi), n=round((hi[2] - lo[2]) / (0.05 * d)) + 1)
        res = cg.RuntimeCG(grid, cg.Lucy(q * d)).evaluate(sim)
        nrho, _nsig, wsurf = noise_and_resolution(res, q * d, top)
        rows.append((q, nrho, wsurf / d))
        axs[0].plot(grid.axes[0] / d, res.density, label=f"c = {q:g} d")
        axs[1].plot(grid.axes[0] / d, res.stress[:, 2, 2], label=f"c = {q:g} d")
    z = grid.axes[0]
    order = np.argsort(p.position[:, 2])
    above = p.mass.sum() - np.concatenate([[0.0], np.cumsum(p.mass[order])])
    area = (hi[0] - lo[0]) * (hi[1] - lo[1])
    w = np.abs(sim.gravity[2]) * above[np.searchsorted(p.position[order, 2], z)] / area
    axs[1].plot(z / d, w, "k--", label="weight above / area")
    print(f"{'c/d':>5} {'noise rho':>10} {'surface/d':>10}   (settled bed)")
    for r in rows:
        print(f"{r[0]:5.1f} {r[1]:10.2e} {r[2]:10.2f}")
    q = np.array([r[0] for r in rows])
    axs[0].set(xlabel="z / d", ylabel="density (kg/m^3)",
               title="settled bed d1 (closed box): Z profiles")
    axs[0].legend(fontsize=7)
    axs[1].set(xlabel="z / d", ylabel="sigma_zz (Pa)",
               title="settled bed: sigma_zz (side walls carry part of the weight)")
    axs[1].legend(fontsize=7)
    axs[2].semilogy(q, [r[1] for r in rows], "o-", label="density noise")
    ax2 = axs[2].twinx()
    ax2.plot(q, [r[2] for r in rows], "k^--", label="surface 10-90% width")
    ax2.set_ylabel("surface width / d")
    axs[2].set(xlabel="cutoff c / d", ylabel="relative rms noise",
               title="settled bed: noise vs resolution")
    axs[2].legend(fontsize=7, loc="lower left")
    ax2.legend(fontsize=7, loc="upper right")
    for ax in axs[3:]:
        ax.set_visible(False)


LABELS = {"record": "before its time window (hook call only)",
          "lucy_kinetic": "Lucy: density, velocity, kinetic stress",
          "lucy": "Lucy: + contact stress",
          "lucy_all": "Lucy: all fields",
          "lucy_x": "Lucy + contact stress, X grid (periodic axis)",
          "gauss_kinetic": "Gaussian: density, velocity, kinetic stress",
          "gauss": "Gaussian: + contact stress",
          "python": "Python path (compiled=False), all fields"}


def runtime(n=10_000, npoints=100, rounds=9, steps=60, chart=True, law="linear", threads=0):
    from pydpm.cg import runtime as rt

    r = rt.benchmark(n=n, npoints=npoints, rounds=rounds, steps=steps, law=law,
                     threads=threads)
    print(f"runtime CG ({law} law): {r['n']} particles, {r['contacts_count']} contacts, "
          f"{r['wall_contacts_count']} wall contacts, Z grid of {npoints} points, cutoff 2 mm "
          f"(one diameter; Gaussian width 2/3 mm), evaluated every step, time-averaged "
          f"(compiled accumulation in the engine's step loop)" +
          (f"; {threads} threads, wall time" if threads else "; serial, CPU time"))
    print(f"  time step without CG {1e3 * r['step']:8.3f} ms   (ms: the least over {rounds} rounds; "
          f"%: the median over the rounds of each block against the blocks without CG on either "
          f"side, [quartiles])")
    for k, label in LABELS.items():
        if k not in r:
            continue
        acc = (f"   accumulate {1e3 * r['acc_' + k]:6.3f} ms "
               f"({100 * r['acc_' + k] / r['step']:5.1f} % of a step)") if "acc_" + k in r else ""
        q0, q1 = r["quartiles_" + k]
        print(f"  {label:44s} {1e3 * r[k]:8.3f} ms  ({100 * r['fraction_' + k]:+6.1f} % "
              f"[{100 * q0:+.0f}, {100 * q1:+.0f}]){acc}")
    print(f"target: < +20 %; Lucy (density, velocity, kinetic + contact stress): "
          f"{100 * r['fraction_lucy']:+.1f} %, Gaussian: {100 * r['fraction_gauss']:+.1f} %")
    name = "cg_runtime" + ("" if law == "linear" else f"_{law}") + \
        (f"_threads{threads}" if threads else "")
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    os.makedirs(os.path.join(root, "benchmarks", "out"), exist_ok=True)
    data = os.path.join(root, "benchmarks", "out", name + ".json")
    with open(data, "w") as fh:
        json.dump({"r": r, "law": law, "threads": threads, "npoints": npoints}, fh, indent=1)
    print("wrote", data)
    if chart:
        runtime_chart(data)
    return r


def runtime_chart(data):
    """The chart of a runtime run from its numbers (benchmarks/out/cg_runtime*.json):
    ``python benchmarks/cg.py --runtime-chart FILE`` redraws it without measuring again."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with open(data) as fh:
        d = json.load(fh)
    r, law, threads, npoints = d["r"], d["law"], d["threads"], d["npoints"]
    keys = [k for k in LABELS if k in r]
    fig, ax = plt.subplots(figsize=(9, 3.9))
    vals = [100 * r["fraction_" + k] for k in keys]
    # the quartiles of the per-round ratios as error bars
    err = np.array([[v - 100 * r["quartiles_" + k][0], 100 * r["quartiles_" + k][1] - v]
                    for k, v in zip(keys, vals)]).T
    ax.barh(range(len(keys)), vals, xerr=err, capsize=3, ecolor="0.3",
            color=["0.6" if k == "record" else ("C3" if k == "python" else "C0")
                   for k in keys])
    ax.axvline(20, color="k", ls="--", lw=1)
    ax.set_yticks(range(len(keys)), [LABELS[k] for k in keys], fontsize=8)
    ax.invert_yaxis()
    for i, v in enumerate(vals):
        ax.text(max(v, v + err[1, i]) + 1, i, f"{v:+.0f} %", va="center", fontsize=8)
    ax.set_xlim(0, 1.12 * max(max(vals[i] + err[1, i] for i in range(len(vals))), 25))
    what = f"wall time on {threads} threads" if threads else "CPU time"
    ax.set_xlabel(f"extra {what} per step, % of a step without CG\n(median and quartiles of "
                  "the rounds; dashed: the 20 % target)", fontsize=8)
    ax.set_title(f"runtime CG every step: {r['n']} particles ({law} law), Z grid of "
                 f"{npoints} points\n(step {1e3 * r['step']:.2f} ms"
                 f"{f', {threads} threads' if threads else ', serial'})", fontsize=9)
    fig.tight_layout()
    name = os.path.splitext(os.path.basename(data))[0]
    out = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "docs",
                       "charts", name + ".png")
    fig.savefig(out, dpi=110)
    print("wrote", out)


def kernel(rounds=40, reps=20):
    import math as _m

    from pydpm._ext import cg as K
    from pydpm.cg import Grid, Lucy
    from pydpm.cg import runtime as rt

    sim = rt.benchmark_scene(10_000, 0)
    sim.run(steps=2, progress=False)
    p = sim.particles
    x, v, r = (np.ascontiguousarray(a) for a in (p.position, p.velocity, p.radius))
    e0, u0 = np.zeros(0, np.int32), np.zeros(0, np.uint8)
    grid = Grid("Z", domain=sim.domain, n=100)
    f = Lucy(2e-3)
    acc = K.Accumulator(2, float(grid.gmin[0]), float(grid.gh[0]), 100, int(f.ftype),
                        float(f.cutoff), float(f.width), float(f.norm(1) / grid.averaged_length),
                        np.zeros(3), 1 | 2 | 4, -_m.inf, _m.inf, 1e-4, 1)
    acc.bind(p.mass, p.n)
    had = K.set_wide(True)
    res = {True: [], False: []}
    try:
        for _ in range(rounds):
            for wide in (True, False):
                K.set_wide(wide)
                t0 = time.perf_counter()
                for _ in range(reps):
                    acc.accumulate_arrays(x, v, r, e0, e0, u0, np.zeros((0, 3)), e0, u0,
                                          np.zeros((0, 6)), 0.0)
                res[wide].append((time.perf_counter() - t0) / reps)
    finally:
        K.set_wide(had)
    print(f"particle kernel (Lucy, density/velocity/kinetic stress, Z grid of 100 points), "
          f"{p.n} particles, {rounds} alternating rounds of {reps}:")
    for wide in (True, False):
        print(f"  AVX-512 forms {'on ' if wide else 'off'}: least {1e6 * min(res[wide]):7.1f} us, "
              f"median {1e6 * float(np.median(res[wide])):7.1f} us per accumulation")


def monolayer(m=100, rounds=5, steps=50):
    """Monolayer mode (see the module docstring)."""
    import pydpm
    from pydpm.cg import runtime as rt
    r = 1e-3
    species = rt.benchmark_species("linear", r)    # the runtime benchmark's beads and law
    L = m * 2 * r * 0.99
    sim = pydpm.Simulation(species, domain=((0, 0, 0), (L, L, 0.01)),
                           periodic=(True, True, False), seed=0)
    sim.add_wall(pydpm.InfinitePlane((0, 0, 1), (0, 0, 0), species="g"))
    gx = (np.arange(m) + 0.5) * L / m
    X, Y = np.meshgrid(gx, gx, indexing="ij")
    pos = np.c_[X.ravel(), Y.ravel(), np.full(m * m, r * 0.999)]
    pos[:, :2] += np.random.default_rng(0).uniform(-0.02 * r, 0.02 * r, (m * m, 2))
    sim.particles.add_many(pos, np.full(len(pos), r), species="g")
    sim.run(steps=50, progress=False)
    w = cg.RuntimeCG(cg.Grid("Z", domain=sim.domain, n=100), cg.Lucy(2 * r),
                     average="time", fields=rt.BENCH_FIELDS)
    ratios, hooks = [], []
    for _ in range(rounds):
        t0 = time.process_time()
        sim.run(steps=steps, progress=False)
        a = (time.process_time() - t0) / steps
        sim.writers.append(w)
        sim.run(steps=1, progress=False)
        s0, c0 = w.compiled.seconds, w.count
        t0 = time.process_time()
        sim.run(steps=steps, progress=False)
        b = (time.process_time() - t0) / steps
        hooks.append((w.compiled.seconds - s0) / (w.count - c0))
        sim.writers.remove(w)
        ratios.append(b / a - 1)
    print(f"monolayer: {sim.particles.n} particles, Z grid of 100 points over 10 mm, Lucy "
          f"cutoff 2 mm, contact stress every step; pairs in the direct list "
          f"{sim.engine.psum_nd}")
    print(f"  hook {1e3 * np.median(hooks):.3f} ms per evaluation (median of {rounds}); "
          f"step +{100 * np.median(ratios):.1f} % (median; blocks of {steps} steps with and "
          f"without CG alternating)")


if __name__ == "__main__":
    if "--kernel" in sys.argv[1:]:
        kernel()
    elif "--monolayer" in sys.argv[1:]:
        monolayer()
    elif "--runtime-chart" in sys.argv[1:]:
        runtime_chart(sys.argv[sys.argv.index("--runtime-chart") + 1])
    elif "--runtime" in sys.argv[1:]:
        th = 0
        if "--threads" in sys.argv[1:]:
            th = int(sys.argv[sys.argv.index("--threads") + 1])
        runtime(law="hertz" if "--hertz" in sys.argv[1:] else "linear", threads=th)
    else:
        main()
