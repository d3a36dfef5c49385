"""Accuracy and cost of the normal contact laws against the time step.

For each normal law with a closed-form (or exactly computed) restitution e and collision
time t_c, a sphere-wall impact at 1 m/s is run at 3..400 steps per collision (n = t_c/dt), with
the default predictor for the dashpots (`sim.engine.predict = True`: stiffness-corrected
dashpot velocity, edge-resolved contact start and end, see laws.pxd `normal_force`) and with
plain velocity Verlet (`predict = False`: half-step dashpot velocity, point forces, the
MercuryDPM/LAMMPS convention).

Where the contact starts and ends within a step matters (with point forces a dashpot that
switches on with a jump gives an O(dt) error of either sign, and the errors at the start and
at the end cancel when t_c/dt happens to be an integer). So every point is the worst of
`PHASES` runs, each with its own start phase (fraction of a step) and a dt stretched by up to
10% (so t_c/dt is not an integer): n = 50 means dt in [t_c/55, t_c/50].

Printed: the worst and the mean restitution error and the worst collision-time error at
n = 20, 50, 100, 200; the largest n where the worst e error exceeds 1%; the largest n where
the run is unstable (blow-up or |de/e| > 50%); the cost (steps per second of a resting
sphere-wall contact). Charts: docs/charts/accuracy_restitution.png and
accuracy_collision_time.png.

    python benchmarks/accuracy.py            # ~5 min on one core
    python benchmarks/accuracy.py --quick    # fewer phases and step counts (~1 min)
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "tests"))

from test_laws_util import impact, reduced

import pydpm
from pydpm import laws

R, RHO, V = 1e-3, 2500.0, 1.0
H, LU, LIN = laws.HertzianViscoelastic, laws.LudingElastoPlastic, laws.LinearViscoelastic
reff, meff = reduced(R, RHO, True)
CHARTS = os.path.join(ROOT, "docs", "charts")


def cases():
    """name -> (part, pair values, exact e, exact t_c (overlap duration), steps basis).

    The steps basis is the duration that n counts steps of: t_c, except for Luding's model,
    where it is the force duration pi/2 (1/w1 + 1/w2) (Luding's t_c; the overlap lasts
    delta0/v_out longer, without force)."""
    out = {}
    for e in (0.5, 0.9):
        lin = LIN.from_collision(tc=1e-4, e=e, mass=2 * meff)       # m* = m on a wall
        out[f"linear e={e}"] = (LIN(), lin, e, 1e-4, 1e-4)
    Eeff = laws.effective_modulus(7e10, 0.3)
    for floor, tcc, label in ((0.0, 1.0, "Hertz e=0.5"),
                              (1.0, 1.0, "Hertz e=0.5 floored, TCC-corrected"),
                              (1.0, 0.0, "Hertz floored, Tsuji map (e=0.55)")):
        pair = dict(effective_modulus=Eeff, restitution=0.5, floor=floor, tcc_correction=tcc)
        g = H.damping(0.5, bool(floor)) if tcc else H.tsuji_damping(0.5)
        th = H.impact(Eeff, reff, meff, V, g, bool(floor))
        out[label] = (H(), pair, th["restitution"], th["collision_time"], th["collision_time"])
    lu = dict(loading_stiffness=1e4, unloading_stiffness_max=4e4, penetration_depth_max=0.1,
              constant_unloading=1.0)
    th = LU.impact(lu, reff, meff, V)
    out["Luding k1/k2=1/4 (e=0.5)"] = (LU(), lu, th["restitution"], th["collision_time"],
                                       th["force_time"])
    return out


def phases(k):
    """(start phase, dt stretch) of run k: golden-ratio phases, stretch 1 .. 1.1."""
    return (0.618034 * k + 0.1) % 1.0, 1.0 + 0.1 * ((0.381966 * k + 0.05) % 1.0)


def point(part, pair, e, tc, basis, n, predict, nphase):
    de, dtc = [], []
    for k in range(nphase):
        off, stretch = phases(k)
        dt = basis / (n * stretch)
        try:
            r = impact(part, pair, V, R, RHO, wall=True, dt=dt, predict=predict, offset=off,
                       max_steps=int(40 * tc / dt) + 100)
            de.append(r["restitution"] / e - 1)
            dtc.append(r["collision_time"] / tc - 1)
        except (pydpm.SimulationError, IndexError, ValueError):
            de.append(math.nan)
            dtc.append(math.nan)
    de, dtc = np.array(de), np.array(dtc)
    if np.isnan(de).any():
        return math.nan, math.nan, math.nan
    return float(np.abs(de).max()), float(de.mean()), float(np.abs(dtc).max())


def failure(rows):
    """(most steps per collision where the worst |de/e| > 1%, most steps per collision where
    the run is unstable: blow-up, non-finite, or e off by more than 50%)."""
    bad = [n for n, de, _, _ in rows if not (de <= 0.01)]
    unstable = [n for n, de, _, _ in rows if math.isnan(de) or de > 0.5]
    return (max(bad) if bad else None, max(unstable) if unstable else None)


def cost(part, pair, nsteps=200_000):
    """Steps per second of one sphere resting on a plane under gravity (one contact)."""
    sp = pydpm.SpeciesMatrix(normal=part)
    sp.add("p", RHO)
    sp["p", "p"] = dict(pair)
    sim = pydpm.Simulation(sp, gravity=(-9.81, 0, 0), detection=pydpm.BruteForce(), dt=1e-6)
    sim.add_wall(pydpm.InfinitePlane((1, 0, 0), (0, 0, 0), species="p"))
    sim.particles.add((R * 0.99999, 0, 0), R, species="p")
    sim.run(steps=1000, progress=False)
    best = 0.0
    for _ in range(3):
        t = time.perf_counter()
        sim.run(steps=nsteps, progress=False)
        best = max(best, nsteps / (time.perf_counter() - t))
    return best


def main(argv=None):
    import warnings
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args(argv)
    warnings.simplefilter("ignore", pydpm.UnstableTimeStepWarning)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    ns = (3, 5, 10, 20, 50, 100, 200) if a.quick else (3, 4, 5, 7, 10, 14, 20, 30, 50, 70,
                                                        100, 200, 400)
    nphase = 4 if a.quick else 8
    res, table = {}, []
    for name, (part, pair, e, tc, basis) in cases().items():
        c = cost(part, pair, 50_000 if a.quick else 200_000)
        for predict in (True, False):
            rows = [(n,) + point(part, pair, e, tc, basis, n, predict, nphase) for n in ns]
            res[(name, predict)] = rows
            at = {r[0]: r for r in rows}
            f1, fu = failure(rows)
            table.append((name, "predictor" if predict else "plain VV", at, f1, fu, c))
            print(f"{name:36s} {'predictor' if predict else 'plain VV':9s} "
                  + " ".join(f"n={n}: {at[n][1]:.1e}" for n in (20, 50, 100, 200)), flush=True)
    print()
    print(f"worst of {nphase} start phases and dt stretches per point; R = {R} m, "
          f"rho = {RHO} kg/m^3, v = {V} m/s, sphere on a rigid plane")
    print("| law | dashpot | max de/e n=20 | n=50 | n=100 | n=200 | mean de/e n=50 "
          "| max dtc/tc n=50 | >1% for n <= | unstable n <= | steps/s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name, conv, at, f1, fu, c in table:
        f1s = "-" if f1 is None else f"{f1}"
        fus = "-" if fu is None else f"{fu}"
        print(f"| {name} | {conv} | " + " | ".join(f"{at[n][1]:.1e}" for n in (20, 50, 100, 200))
              + f" | {at[50][2]:+.1e} | {at[50][3]:.1e} | {f1s} | {fus} | {c:.3g} |")
    os.makedirs(CHARTS, exist_ok=True)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, label in ((1, "restitution"), (3, "collision_time")):
        fig, ax = plt.subplots(figsize=(7.5, 5.0))
        for i, name in enumerate(cases()):
            for predict in (True, False):
                rows = res[(name, predict)]
                n = np.array([r[0] for r in rows], float)
                err = np.array([r[k] for r in rows], float)
                ax.loglog(n, np.maximum(err, 1e-9), "-o" if predict else "--x", ms=3,
                          color=colors[i % len(colors)],
                          label=f"{name} ({'predictor' if predict else 'plain VV'})")
        ax.axhline(1e-2, color="grey", lw=0.5)
        ax.axhline(1e-3, color="grey", lw=0.5, ls=":")
        ax.axvline(50, color="grey", lw=0.5, ls=":")
        ax.set_xlabel("steps per collision n = t_c/dt (dt stretched by up to 10%)")
        ax.set_ylabel(f"worst relative error in {label.replace('_', ' ')} ({nphase} phases)")
        ax.legend(fontsize=6)
        ax.set_title(f"Sphere-wall impact at {V} m/s: {label.replace('_', ' ')}")
        fig.tight_layout()
        fig.savefig(os.path.join(CHARTS, f"accuracy_{label}.png"), dpi=120)
        plt.close(fig)


if __name__ == "__main__":
    main()
