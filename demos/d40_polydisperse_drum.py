"""polydisperse_drum: radial size segregation of a continuously polydisperse bed in a rotating
drum (the MercuryDPM review's Figure 1).

Scene (full mode). Glass-like spheres (density 2500 kg/m^3), every one a different size: the
particle *volume* is uniform between V(r_min) and V(r_max) (``distributions.UniformVolume``),
r_min : r_max = 1 : 10 (0.4 mm : 4 mm); being uniform in volume, most particles are large
(median radius 0.79 r_max, 12 % below 0.5 r_max). The drum (``geometry.RotatingDrum``,
radius 80 mm = 20 r_max, periodic along its axis over 96 mm = 24 r_max) is filled to half
its volume by random insertion (4315 particles), the bed settles for 0.3 s, then the drum
spins up over 0.1 s to omega = sqrt(Fr g / R) with Froude number Fr = omega^2 R / g = 0.1
(rolling to cascading; omega = 3.50 rad/s) and turns two full revolutions (3.6 s).
Contacts: Hertz spring-dashpot with speed-independent restitution e = 0.5
(``laws.HertzianViscoelastic``, E = 2 MPa, nu = 0.3: soft, so that the time step is
affordable; static overlap of the biggest beads at the bottom ~2 % of their radius) and
Mindlin friction mu = 0.5 (``laws.MindlinFriction``). A linear spring with a constant dashpot
would make the smallest beads (1000x lighter) overdamped; the Hertz law keeps e the same for
every size, and its collision time scales like the radius, so the time step (t_c of two of the
smallest beads at 0.5 m/s, / 20) is 3x larger than with a linear spring (t_c ~ r^1.5) that
gives the biggest beads the same collision time.

What "centre" means. In a rotating drum the small particles do not collect at the drum axis
but in the *core of the circulating bed*: the flowing layer at the free surface acts as a sieve
(small particles percolate through it and are deposited in the interior of the bed), large
ones roll over the surface to the periphery. The measured distance is therefore
``d = |x - c|`` in the drum cross-section (x, y), with c the bed's centre of mass
(``RotatingDrum.bed_coordinates``), which for a rolling bed lies close to the centre of the
circulation. The demo also reports the mean radius against the distance from the drum axis,
where the core shows up as the band of smaller mean radius at intermediate distances.

Measured quantities.

* mean particle radius in bins of d (and in bins of the distance from the drum axis), after
  filling and after two revolutions;
* segregation index ``S(t)`` = Spearman rank correlation between particle radius r_i and
  distance d_i from the bed centre of mass (all particles, equal weight): S = 0 for a mixed
  bed, S > 0 when the small particles sit nearer the core than the large ones, S = 1 for
  radius increasing strictly with d. Also the ratio ``<d>_small / <d>_large`` of the mean
  distance of the smallest fifth (by radius) to that of the largest fifth (< 1: small nearer
  the core);
* the hierarchical grid's speed-up over the single-level linked cell on this scene, in the
  same invocation: (1) the whole time step - the state after two revolutions is saved as a
  restart file and continued for 3000 steps with ``detection.HGrid()`` (automatic levels),
  ``HGrid(levels=2)``, ``HGrid(levels=3)`` and ``LinkedCell()``, alternating, best of 3
  (process CPU time, the reliable one on this shared machine, and wall time; Verlet rebuilds
  counted); (2) detection alone - ``build`` + ``pairs`` of the four variants on the states
  saved after filling, after one and after two revolutions (CPU time, best of 15), beside the
  cost model's estimate for each level count (``HGrid.table_``), to check the model's choice.

Output: VTK (ParaView; particles with ``Radius``, contacts, the drum wall) every eighth of a
revolution, the PNGs ``drum_pattern.png`` (cross-sections, coloured by radius),
``drum_segregation.png`` (profiles, index against time) and ``drum_hgrid.png`` (the detector
comparison), and ``drum_results.json``.

Measured full-mode runtime on the shared 2-core machine (2026-12-13, nice 10, load average 5-9
with other jobs, the jet demo's trials and the test suite alongside): 3016 s wall (50.3 min)
in all, of which 2681 s wall / 739 s CPU for the 441 673 steps of two revolutions with 4315
particles and ~165 s for the detector comparison; on an idle core the simulation is ~13 min.
Measured: S = 0.04 after filling, 0.26 averaged over the last half revolution; whole time
step HGrid (automatic: one level) / LinkedCell CPU time ratio 1.015 (x0.97 with 2 or 3
forced levels); detection alone x0.92-1.02 (automatic), x0.72-0.91 (2 levels), x0.57-0.59
(3 levels). Numbers in docs/showcase_drum_screw.md.

    python demos/d40_polydisperse_drum.py [--smoke] [--reduced] [--quiet] [--out DIR]

``--smoke`` runs a tiny drum for a fraction of a revolution (tests); ``--reduced`` a small drum
(~200 particles, size ratio 1:3, Fr = 0.2, E = 1 MPa) for two revolutions (used by
tests/test_showcase_drum_screw.py).
"""
import json
import math
import os
import re
import shutil
import sys
import time as _time
import warnings

import numpy as np

import pydpm
from pydpm import detection, geometry, io, laws
from pydpm.distributions import PowerLaw, UniformVolume

try:
    from demos._common import parse
except ImportError:  # run as a script from the demos folder
    from _common import parse

RHO = 2500.0
NU, REST, MU = 0.3, 0.5, 0.5

FULL = dict(r_max=4e-3, ratio=10.0, drum_radius=0.08, length=0.096, fill=0.5, froude=0.1,
            revolutions=2.0, settle=0.3, ramp=0.1, dt_ratio=20.0, E=2e6, seed=7)
REDUCED = dict(r_max=1.5e-3, ratio=3.0, drum_radius=0.015, length=0.009, fill=0.4, froude=0.2,
               revolutions=2.0, settle=0.15, ramp=0.05, dt_ratio=20.0, E=1e6, seed=7)
SMOKE = dict(r_max=1.5e-3, ratio=3.0, drum_radius=0.01, length=0.0075, fill=0.4, froude=0.2,
             revolutions=0.05, settle=0.03, ramp=0.01, dt_ratio=20.0, E=1e6, seed=7)


def species(E):
    sp = pydpm.SpeciesMatrix(normal=laws.HertzianViscoelastic(),
                             tangential=laws.MindlinFriction())
    sp.add("glass", density=RHO)
    sp["glass", "glass"] = {"elastic_modulus": E, "poisson_ratio": NU, "restitution": REST,
                            "mu": MU, "impact_velocity": 0.5}
    return sp


def time_step(r_min, ratio, E, v=0.5):
    """t_c / ratio (s) of a head-on impact at v (m/s) of two of the smallest spheres."""
    m = RHO * 4.0 / 3.0 * math.pi * r_min ** 3
    estar = E / (2.0 * (1.0 - NU ** 2))
    tc = laws.HertzianViscoelastic.collision_time(estar, 0.5 * r_min, 0.5 * m, v)
    return tc / ratio


def build(p, detector=None):
    r_min = p["r_max"] / p["ratio"]
    omega = math.sqrt(p["froude"] * 9.81 / p["drum_radius"])
    sim = pydpm.Simulation(species(p["E"]), seed=p["seed"], name="polydisperse_drum",
                           dt=time_step(r_min, p["dt_ratio"], p["E"]), detection=detector)
    # "particle-volume" (default): each bead's volume uniform (most beads large);
    # "size-by-volume": equal total volume in every radius interval (PowerLaw -3: most beads
    # small), the other reading of "a uniform volume distribution" (benchmarks/drum_hgrid.py)
    psd = p.get("psd", "particle-volume")
    if psd not in ("particle-volume", "size-by-volume"):
        raise ValueError(f"psd: 'particle-volume' or 'size-by-volume', got {psd!r}")
    sizes = UniformVolume(r_min, p["r_max"]) if psd == "particle-volume" else \
        PowerLaw(r_min, p["r_max"], -3.0)
    drum = geometry.RotatingDrum(p["drum_radius"], p["length"], omega, sizes, species="glass",
                                 fill=p["fill"], ends="periodic", ramp=p["ramp"],
                                 start=p["settle"], seed=p["seed"]).install(sim)
    return sim, drum


# ------------------------------------------------------------------------------- analysis
def spearman(a, b):
    """Spearman rank correlation of two samples (no ties expected: continuous sizes)."""
    ra = np.empty(len(a))
    rb = np.empty(len(b))
    ra[np.argsort(a, kind="stable")] = np.arange(len(a))
    rb[np.argsort(b, kind="stable")] = np.arange(len(b))
    return float(np.corrcoef(ra, rb)[0, 1])


def measures(sim, drum):
    """Segregation index S, <d>_small/<d>_large (fifths by radius), and the raw arrays."""
    r = sim.particles.radius
    d = drum.bed_coordinates(sim)
    q1, q4 = np.quantile(r, [0.2, 0.8])
    ratio = float(d[r <= q1].mean() / d[r >= q4].mean())
    xy = sim.particles.position[:, :2].copy()
    m = sim.particles.mass
    return {"S": spearman(r, d), "d_ratio": ratio, "r": r.copy(), "d": d, "xy": xy,
            "z": sim.particles.position[:, 2].copy(),
            "centre": (m[:, None] * xy).sum(axis=0) / m.sum(),
            "axis": np.hypot(xy[:, 0], xy[:, 1])}


def profile(dist, r, nbins, hi):
    edges = np.linspace(0.0, hi, nbins + 1)
    idx = np.clip(np.digitize(dist, edges) - 1, 0, nbins - 1)
    cnt = np.bincount(idx, minlength=nbins)
    mean = np.bincount(idx, weights=r, minlength=nbins) / np.maximum(cnt, 1)
    mean[cnt < 3] = np.nan
    return 0.5 * (edges[1:] + edges[:-1]), mean


def revolutions(drum, t):
    """Drum angle / 2 pi at time t under the linear ramp from start."""
    t0, ramp = drum.start, drum.ramp or 0.0
    if t <= t0:
        return 0.0
    if t <= t0 + ramp:
        ang = 0.5 * drum.omega * (t - t0) ** 2 / ramp
    else:
        ang = 0.5 * drum.omega * ramp + drum.omega * (t - t0 - ramp)
    return ang / (2 * math.pi)


def time_to_turn(drum, revs):
    ramp = drum.ramp or 0.0
    return drum.start + ramp + (2 * math.pi * revs - 0.5 * drum.omega * ramp) / drum.omega


# ------------------------------------------------------------------------------- run
def simulate(p, out=None, quiet=True, vtk_every=None, samples_per_rev=16, snapshots=None):
    """Fill, settle and turn the drum; returns (sim, drum, history, first, last). With a list
    ``snapshots``, the detector's input (`snapshot`) after filling, after one revolution and
    at the end is appended to it."""
    sim, drum = build(p)
    if out is not None:
        T = 2 * math.pi / drum.omega
        sim.writers.append(io.VTK(os.path.join(out, "drum"), every=vtk_every or T / 8))
    sim.run(time=p["settle"], progress=False)
    first = measures(sim, drum)
    if snapshots is not None:
        snapshots.append(snapshot(sim, "after filling"))
    hist = {"t": [sim.time], "rev": [0.0], "S": [first["S"]], "d_ratio": [first["d_ratio"]],
            "cpu": [_time.process_time()], "wall": [_time.perf_counter()]}
    t_end = time_to_turn(drum, p["revolutions"])
    T = 2 * math.pi / drum.omega
    while sim.time < t_end - 0.5 * sim.dt:
        n = max(1, int(round(min(T / samples_per_rev, t_end - sim.time) / sim.dt)))
        sim.run(steps=n, progress=False)
        m = measures(sim, drum)
        hist["t"].append(sim.time)
        hist["rev"].append(revolutions(drum, sim.time))
        hist["S"].append(m["S"])
        hist["d_ratio"].append(m["d_ratio"])
        hist["cpu"].append(_time.process_time())
        hist["wall"].append(_time.perf_counter())
        if snapshots is not None and len(snapshots) == 1 and hist["rev"][-1] >= 1.0:
            snapshots.append(snapshot(sim, "after 1 revolution"))
        if not quiet:
            print(f"t = {sim.time:6.3f} s  rev {hist['rev'][-1]:5.2f}  S = {m['S']:+.3f}  "
                  f"<d>_small/<d>_large = {m['d_ratio']:.3f}  KE = "
                  f"{sim.particles.kinetic_energy():.2e} J  n = {sim.particles.n}  "
                  f"[{hist['wall'][-1] - hist['wall'][0]:.0f} s]", flush=True)
    if snapshots is not None:
        snapshots.append(snapshot(sim, f"after {p['revolutions']:g} revolutions"))
    return sim, drum, {k: np.array(v) for k, v in hist.items()}, first, measures(sim, drum)


VARIANTS = (("HGrid (auto)", "pydpm.detection.HGrid", {}),
            ("HGrid (2 levels)", "pydpm.detection.HGrid", {"levels": 2}),
            ("HGrid (3 levels)", "pydpm.detection.HGrid", {"levels": 3}),
            ("LinkedCell", "pydpm.detection.LinkedCell", {}))


def _detector(cls, kwargs):
    return (detection.HGrid if cls.endswith("HGrid") else detection.LinkedCell)(**kwargs)


def snapshot(sim, label):
    """What the detector sees at a rebuild: positions, reaches (radius + skin/2), the box."""
    p = sim.particles
    lo, hi = sim.domain
    return {"label": label, "position": p.position.copy(),
            "reach": p.interaction_radius + 0.5 * (sim.skin or 0.0),
            "lo": np.array(lo, float), "hi": np.array(hi, float),
            "periodic": np.array(sim.periodic)}


def detection_alone(snapshots, repeats=15):
    """build + pairs of every detector variant on saved states (CPU time, best of
    ``repeats``, variants alternating). Also the cost model's estimate of each level count."""
    out = []
    for snap in snapshots:
        row = {"label": snap["label"], "n": int(len(snap["reach"])), "cpu_s": {}, "pairs": {},
               "levels": {}, "model_ms": {}, "describe": {}}
        dets = {name: _detector(cls, kw) for name, cls, kw in VARIANTS}
        best = {name: math.inf for name in dets}
        for _ in range(repeats):
            for name, det in dets.items():
                t0 = _time.process_time()
                det.build(snap["position"], snap["reach"], snap["lo"], snap["hi"],
                          snap["periodic"], 3)
                i, j, _img = det.pairs()
                best[name] = min(best[name], _time.process_time() - t0)
                row["pairs"][name] = int(len(i))
        for name, det in dets.items():
            row["cpu_s"][name] = best[name]
            desc = det.describe()
            row["describe"][name] = desc
            row["levels"][name] = int(len(det.cell_sizes_))
            mm = re.search(r"estimated ([0-9.eE+-]+) ms", desc)
            row["model_ms"][name] = float(mm.group(1)) if mm else float("nan")
        # the cost model's estimate per level count (automatic candidates, compacted)
        auto = dets["HGrid (auto)"]
        per_l = {}
        for c, L, kind, _h in getattr(auto, "table_", []):
            per_l[int(L)] = min(per_l.get(int(L), math.inf), c * 1e-6)
        row["model_auto_table_ms"] = per_l
        out.append(row)
    return out


def compare_detectors(sim, out, steps, repeats=2):
    """Continue the final state with every detector variant (the whole time step, CPU and
    wall time per step, best of ``repeats``, variants alternating)."""
    path = os.path.join(out, "drum_restart.h5")
    io.save_restart(sim, path)
    import h5py
    files = {}
    for k, (name, cls, kw) in enumerate(VARIANTS):
        f = os.path.join(out, f"drum_restart_{k}.h5")
        shutil.copyfile(path, f)
        with h5py.File(f, "r+") as h:
            h["detection"].attrs["config"] = json.dumps({"class": cls, "args": [],
                                                         "kwargs": kw})
        files[name] = f
    best = {n: math.inf for n in files}
    best_cpu = {n: math.inf for n in files}
    ke, desc, rebuilds, nlev = {}, {}, {}, {}
    for _ in range(repeats):
        for name, f in files.items():
            with warnings.catch_warnings():      # the spin-up ramp is over: not needed
                warnings.simplefilter("ignore", pydpm.errors.PydpmWarning)
                s = io.load_restart(f)
            s.writers.clear()
            s.run(steps=1, progress=False)                 # set-up (first build) untimed
            r0 = s.engine.rebuilds
            t0, c0 = _time.perf_counter(), _time.process_time()
            s.run(steps=steps, progress=False)
            best[name] = min(best[name], (_time.perf_counter() - t0) / steps)
            best_cpu[name] = min(best_cpu[name], (_time.process_time() - c0) / steps)
            rebuilds[name] = int(s.engine.rebuilds - r0)
            ke[name] = s.particles.kinetic_energy()
            desc[name] = s.detection.describe()
            nlev[name] = int(len(s.detection.cell_sizes_))
    for f in list(files.values()) + [path]:
        os.remove(f)
    return {"steps": steps, "repeats": repeats, "s_per_step": best, "cpu_s_per_step": best_cpu,
            "kinetic_energy": ke, "rebuilds": rebuilds, "describe": desc,
            "levels": nlev}


def plot_detectors(dd, alone, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    names = [v[0] for v in VARIANTS]
    fig, ax = plt.subplots(1, 2, figsize=(12, 4.2))
    lc = dd["cpu_s_per_step"]["LinkedCell"]
    vals = [dd["cpu_s_per_step"][n] * 1e6 for n in names]
    bars = ax[0].bar(range(len(names)), vals, color=["C0", "C1", "C2", "0.5"])
    for b, n in zip(bars, names):
        ax[0].text(b.get_x() + b.get_width() / 2, b.get_height(),
                   f"x{lc / dd['cpu_s_per_step'][n]:.2f}\n{dd['levels'][n]} lev.",
                   ha="center", va="bottom", fontsize=8)
    ax[0].set_xticks(range(len(names)))
    ax[0].set_xticklabels(names, fontsize=8)
    ax[0].set_ylabel("CPU time per full time step (us)")
    ax[0].set_title(f"whole step, {dd['steps']} steps from the final state\n"
                    "(speed-up = LinkedCell / this)", fontsize=9)
    ax[0].set_ylim(0, max(vals) * 1.25)
    w = 0.8 / len(alone)
    for k, row in enumerate(alone):
        v = [row["cpu_s"][n] * 1e3 for n in names]
        ax[1].bar(np.arange(len(names)) + (k - (len(alone) - 1) / 2) * w, v, w,
                  label=f"{row['label']} ({row['pairs']['LinkedCell']} pairs)")
    ax[1].set_xticks(range(len(names)))
    ax[1].set_xticklabels(names, fontsize=8)
    ax[1].set_ylabel("build + pairs, CPU ms (best of repeats)")
    ax[1].set_title("detection alone on saved states", fontsize=9)
    ax[1].legend(fontsize=7)
    fig.suptitle(f"{dd['n']} particles, r_min:r_max = 1:10 uniform in volume", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot(p, drum, first, last, hist, path_pattern, path_seg):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Circle

    fig, ax = plt.subplots(1, 2, figsize=(10, 4.8))
    for a, (m, title) in zip(ax, ((first, "after filling (t = {:.2f} s)"),
                                  (last, "after {:.1f} revolutions (t = {:.2f} s)"))):
        x = m["xy"]
        # a slab of 2 r_max along the axis (a long drum projected would hide the pattern)
        zc = 0.5 * (m["z"].min() + m["z"].max())
        slab = np.abs(m["z"] - zc) <= p["r_max"]
        order = np.argsort(-m["r"])                      # small ones drawn on top
        order = order[slab[order]]
        pc = PatchCollection([Circle(x[i], m["r"][i]) for i in order], cmap="viridis",
                             edgecolor="k", linewidth=0.15)
        pc.set_array(m["r"][order] * 1e3)
        pc.set_clim(p["r_max"] / p["ratio"] * 1e3, p["r_max"] * 1e3)
        a.add_collection(pc)
        a.add_patch(plt.Circle((0, 0), drum.radius, fill=False, lw=1.5))
        a.plot(*m["centre"], "r+", ms=12, mew=2)
        a.set_xlim(-drum.radius * 1.02, drum.radius * 1.02)
        a.set_ylim(-drum.radius * 1.02, drum.radius * 1.02)
        a.set_aspect("equal")
        a.set_xticks([])
        a.set_yticks([])
        a.set_title(title.format(*m["when"]), fontsize=10)
    cb = fig.colorbar(pc, ax=ax, shrink=0.8)
    cb.set_label("particle radius (mm)")
    fig.suptitle(f"{len(last['r'])} spheres, uniform in volume, r_min:r_max = 1:"
                 f"{p['ratio']:g}, Fr = {p['froude']:g}; centres within r_max of the mid-plane "
                 f"of the {p['length'] * 1e3:g} mm periodic axis (+: bed centre of mass)",
                 fontsize=9)
    fig.savefig(path_pattern, dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(1, 3, figsize=(14, 4.2))
    hi = np.percentile(np.concatenate([first["d"], last["d"]]), 99)
    for m, lab, sty in ((first, "after filling", "o--"), (last, "after 2 revolutions", "s-")):
        c, mr = profile(m["d"], m["r"], 10, hi)
        ax[0].plot(c * 1e3, mr * 1e3, sty, label=lab)
        c, mr = profile(m["axis"], m["r"], 10, drum.radius)
        ax[1].plot(c * 1e3, mr * 1e3, sty, label=lab)
    for a in ax[:2]:
        a.axhline(np.mean(last["r"]) * 1e3, color="gray", lw=0.8, ls=":", label="mean radius")
        a.set_ylabel("mean particle radius (mm)")
        a.legend(fontsize=8)
    ax[0].set_xlabel("distance from the bed centre of mass d (mm)")
    ax[0].set_title("small particles in the core of the bed", fontsize=10)
    ax[1].set_xlabel("distance from the drum axis (mm)")
    ax[1].set_title("same, against the distance from the axis", fontsize=10)
    ax[2].plot(hist["rev"], hist["S"], "o-", ms=3, label="S = rank corr(r, d)")
    ax[2].plot(hist["rev"], 1 - hist["d_ratio"], "s-", ms=3,
               label="1 - <d>_small / <d>_large")
    ax[2].axhline(0, color="gray", lw=0.8)
    ax[2].set_xlabel("drum revolutions")
    ax[2].set_ylabel("segregation index")
    ax[2].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path_seg, dpi=110)
    plt.close(fig)


def main(argv=None):
    argv = list(sys.argv[1:] if argv is None else argv)
    reduced = "--reduced" in argv
    argv = [a for a in argv if a != "--reduced"]
    args = parse("polydisperse_drum: size segregation in a rotating drum", argv)
    p = SMOKE if args.smoke else REDUCED if reduced else FULL
    t_start = _time.perf_counter()
    snaps = []
    sim, drum, hist, first, last = simulate(p, out=args.out, quiet=args.quiet, snapshots=snaps)
    t_sim = _time.perf_counter() - t_start
    for m, sim_t in ((first, p["settle"]), (last, sim.time)):
        m["when"] = (sim_t,) if m is first else (revolutions(drum, sim_t), sim_t)
    res = {"mode": "smoke" if args.smoke else "reduced" if reduced else "full", "params": p,
           "n": int(sim.particles.n), "dt": sim.dt, "steps": int(sim.step),
           "omega": drum.omega, "S_initial": first["S"], "S_final": last["S"],
           "d_ratio_initial": first["d_ratio"], "d_ratio_final": last["d_ratio"],
           "S_last_half_revolution": float(hist["S"][hist["rev"] >= hist["rev"][-1] - 0.5]
                                           .mean()),
           "runtime_simulation_s": t_sim}
    if not args.smoke:
        steps = 3000 if not reduced else 300
        dd = compare_detectors(sim, args.out, steps, repeats=3 if not reduced else 1)
        dd["n"] = int(sim.particles.n)
        dd["alone"] = detection_alone(snaps, repeats=15 if not reduced else 3)
        dd["main_run"] = {"detector": sim.detection.describe(),
                          "rebuilds": int(sim.engine.rebuilds), "steps": int(sim.step)}
        res["detectors"] = dd
        plot_detectors(dd, dd["alone"], os.path.join(args.out, "drum_hgrid.png"))
    res["runtime_s"] = _time.perf_counter() - t_start
    plot(p, drum, first, last, hist, os.path.join(args.out, "drum_pattern.png"),
         os.path.join(args.out, "drum_segregation.png"))
    res["history"] = {k: v.tolist() for k, v in hist.items()}
    with open(os.path.join(args.out, "drum_results.json"), "w") as f:
        json.dump(res, f, indent=1, default=float)
    if not args.quiet:
        print(f"{res['n']} particles, dt = {sim.dt:.3e} s, {res['steps']} steps, "
              f"omega = {drum.omega:.3f} rad/s")
        print(f"segregation index S: {first['S']:+.3f} after filling -> {last['S']:+.3f} after "
              f"{revolutions(drum, sim.time):.2f} revolutions")
        print(f"<d>_small/<d>_large: {first['d_ratio']:.3f} -> {last['d_ratio']:.3f}; mean S "
              f"over the last half revolution {res['S_last_half_revolution']:+.3f}")
        if "detectors" in res:
            dd = res["detectors"]
            lc, lcc = dd["s_per_step"]["LinkedCell"], dd["cpu_s_per_step"]["LinkedCell"]
            print(f"whole time step, {dd['steps']} steps from the final state, best of "
                  f"{dd['repeats']} (speed-up = LinkedCell time / this time):")
            for k, v in dd["s_per_step"].items():
                c = dd["cpu_s_per_step"][k]
                print(f"  {k:17s} {dd['levels'][k]} level(s)  CPU {c * 1e6:7.1f} us/step "
                      f"(x{lcc / c:.3f})  wall {v * 1e6:7.1f} us/step (x{lc / v:.2f})  "
                      f"rebuilds {dd['rebuilds'][k]}  KE {dd['kinetic_energy'][k]:.6e} J")
            print(f"  HGrid (auto): {dd['describe']['HGrid (auto)'].splitlines()[-1].strip()}")
            print("detection alone (build + pairs, CPU ms, best of repeats; x = speed-up over "
                  "LinkedCell; model = cost-model estimate):")
            for row in dd["alone"]:
                a = row["cpu_s"]
                print(f"  {row['label']:22s} {row['n']} particles, "
                      f"{row['pairs']['LinkedCell']} pairs: " + "  ".join(
                          f"{k} {a[k] * 1e3:.3f} (x{a['LinkedCell'] / a[k]:.2f}, model "
                          f"{row['model_ms'][k]:.3g})" for k in a))
                print(f"    cost model, automatic candidates (levels: ms): "
                      + ", ".join(f"{L}: {c:.3g}" for L, c in
                                  sorted(row["model_auto_table_ms"].items())))
        print(f"runtime {res['runtime_s']:.1f} s ({res['mode']} mode)")
    res.update(first=first, last=last, hist=hist, sim=sim, drum=drum)
    return res


if __name__ == "__main__":
    main(sys.argv[1:])
