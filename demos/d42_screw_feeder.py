"""screw_feeder: a helical screw pushes beads from a feed box into and through a circular tube;
discharge rate against rotation rate (the MercuryDPM review's Figure 3).

Geometry (x is the screw axis; full mode):

* feed box 0 < x < X_F = 32 mm, |y| < R_T, z > -R_T (open at the top; back, side and bottom
  walls are ``InfinitePlane`` s), kept topped up from above by an ``InsertionBoundary`` in
  ``keep`` mode (the total number of beads is held constant, so the screw is choke fed);
* tube of inner radius R_T from the box's front wall at x = X_F to the outlet at
  x = X_F + L_T (L_T = 36 mm): one ``AxisymmetricIntersectionOfWalls`` whose solid is
  {r >= R_T, x >= X_F} in the (r, x) half-plane, i.e. the front wall of the box with a circular
  hole and the tube behind it, in one wall;
* screw (``walls.Screw``, the parametric wall, right-handed single blade) from x = 2 mm to the
  outlet: blade radius 11 mm, pitch P = 16 mm, blade 1.5 mm thick, shaft radius 3 mm; it turns
  at omega < 0 about +x, which moves the blade (at fixed azimuth) toward +x at |omega| P / 2 pi;
* R_T = blade rim + 2.2 bead radii = 16.15 mm (see ``tube_radius``: with a gap narrower than a
  bead, beads get nipped between the rotating rim and the walls and the run blows up);
* the feeder conveys uphill at 20 degrees (gravity tilted toward -x): in a short horizontal
  tube the beads run out by gravity alone and the screw no longer sets the rate;
* a ``DeletionBoundary`` at the outlet plane removes the beads that leave the tube and records
  their cumulative mass: the mass flow rate is the least-squares slope over the measuring
  window of each rate; a ``FluxCounter`` just inside the tube entrance measures the inflow.

Beads: radius uniform in [1.8, 2] mm, density 2500 kg/m^3, linear spring-dashpot (t_c = 1 ms,
e = 0.5) with sliding friction mu = 0.5 (beads and walls alike), dt = t_c/25. The tube's lower
half is pre-filled and the box filled, the bed settles 0.15 s with the screw at rest, then the
screw runs at 4, 2 and 1 rev/s (descending, so that a still-filling tube cannot bias the rate
upward); each rate is measured over whole revolutions (>= 0.5 s) after a 0.3 s transient
(0.9 s for the first rate, which also fills the tube). The ideal (plug-flow) rate is
rho_bulk pi (R_blade^2 - R_shaft^2) P f with rho_bulk = 0.6 rho; the demo prints the measured
rate, its ratio to that (volumetric efficiency) and the mean torque of the beads on the screw.

Output: VTK for ParaView (``feeder`` prefix: particles with the extra point field ``Speed`` =
|velocity| (m/s), set as the active scalar, so ParaView colours the glyphs by speed at once;
contacts; the screw, tube and box surfaces) every 0.05 s; PNGs ``screw_flow_rate.png``
(cumulative discharged mass against time, mass flow rate against rotation rate) and
``screw_speed.png`` (side view of the beads coloured by speed); ``screw_results.json``.

Measured full-mode runtime on the shared 2-core machine (nice 10, load average 11-14):
936 s wall (15.6 min), 77 s CPU, 91 250 steps with ~730 beads (2026-12-13). Measured rates:
6.4, 15.3, 29.3 g/s at 1, 2, 4 rev/s (docs/showcase_drum_screw.md).

    python demos/d42_screw_feeder.py [--smoke] [--reduced] [--quiet] [--out DIR]

``--smoke``: a tiny feeder for a fraction of a second (tests); ``--reduced``: a small feeder
(~200 beads) at 8 and 3 rev/s, used by tests/test_showcase_drum_screw.py.
"""
import json
import math
import os
import sys
import time as _time

import numpy as np

import pydpm
from pydpm import laws
from pydpm.io import vtk as pvtk
from pydpm.boundaries import (BoxRegion, CylinderRegion, DeletionBoundary, FluxCounter,
                              InsertionBoundary)
from pydpm.distributions import UniformRadius
from pydpm.walls import AxisymmetricIntersectionOfWalls, InfinitePlane, Screw, rotation_matrix

try:
    from demos._common import parse
except ImportError:  # run as a script from the demos folder
    from _common import parse

RHO = 2500.0

FULL = dict(r=2e-3, RB=0.011, RS=0.003, pitch=0.016, thick=0.0015, XF=0.032, LT=0.036,
            incline=20.0, box_top=0.016, rates=(4.0, 2.0, 1.0), t_fill=0.6, t_transient=0.3,
            t_measure=0.5,
            settle=0.15, tc=1e-3, dt_ratio=25.0, vtk_every=0.05, seed=5)
REDUCED = dict(r=2e-3, RB=0.007, RS=0.002, pitch=0.012, thick=0.0012, XF=0.018, LT=0.024,
               incline=20.0, box_top=0.008, rates=(8.0, 3.0), t_fill=0.0, t_transient=0.08,
               t_measure=0.1,
               settle=0.06, tc=1e-3, dt_ratio=15.0, vtk_every=None, seed=5)
SMOKE = dict(REDUCED, rates=(4.0,), t_fill=0.0, t_transient=0.01, t_measure=0.02, settle=0.02,
             vtk_every=0.025)


def measuring_time(p, f):
    """Whole revolutions (s) covering at least t_measure at f rev/s."""
    return math.ceil(p["t_measure"] * f - 1e-9) / f


class SpeedVTK(pvtk.VTK):
    """pydpm.io.VTK plus a point field ``Speed`` = |velocity| (m/s), the active scalar."""

    def write(self, snapshot):
        self._mark(snapshot)
        for stream, build in (("Particle", self._particles), ("Interaction", pvtk.contacts_to_vtk),
                              ("Wall", pvtk.walls_to_vtk)):
            if not self.enabled[stream] or (stream == "Wall" and not snapshot.walls):
                continue
            path = pvtk.write_vtk_file(self.file_path(stream, self.count), build(snapshot),
                                         self.compression, self.compression_level)
            self.entries[stream].append((snapshot.time, path))
            pvtk.write_pvd(self.pvd_path(stream), self.entries[stream])
        self.count += 1

    @staticmethod
    def _particles(snapshot):
        grid = pvtk.particles_to_vtk(snapshot)
        speed = np.linalg.norm(snapshot.particles.velocity, axis=1)
        pd = grid.GetPointData()
        pd.AddArray(pvtk._array(speed, "Speed", np.float64))
        pd.SetActiveScalars("Speed")
        return grid


def species(r, tc):
    sp = pydpm.SpeciesMatrix(normal=laws.LinearViscoelastic(),
                             tangential=laws.SlidingFriction())
    g = sp.add("glass", density=RHO)
    sp["glass", "glass"] = laws.LinearViscoelastic.from_collision(
        tc=tc, e=0.5, mass=g.mass(r)) | {"mu": 0.5}
    return sp


def ideal_rate(p, f):
    """Plug-flow mass rate (kg/s) at f rev/s: bulk density x free annulus x pitch x f."""
    return 0.6 * RHO * math.pi * (p["RB"] ** 2 - p["RS"] ** 2) * p["pitch"] * f


def tube_radius(p):
    """Tube radius R_T (m), also the half width of the box and the depth of its floor below
    the axis: the blade rim plus 2.2 bead radii. The gap between the rim and every wall is
    then wider than a bead, so that no bead can be nipped between the rotating rim and a wall
    (a narrower gap jams beads against the box walls and the edge of the tube entrance; with
    soft contacts that ends in a blow-up)."""
    return p["RB"] + 0.5 * p["thick"] + 2.2 * p["r"]


def build(p):
    r, XF, LT = p["r"], p["XF"], p["LT"]
    RT = W = tube_radius(p)
    x_out = XF + LT
    sp = species(r, p["tc"])
    tc = p["tc"]
    a = math.radians(p["incline"])           # the feeder conveys uphill at this angle
    sim = pydpm.Simulation(sp, gravity=(-9.81 * math.sin(a), 0.0, -9.81 * math.cos(a)),
                           name="screw_feeder", seed=p["seed"],
                           dt=tc / p["dt_ratio"],
                           domain=((-0.005, -W - 0.005, -W - 0.005),
                                   (x_out + 0.01, W + 0.005, p["box_top"] + 0.01)))
    rot = rotation_matrix((0, 1, 0), math.pi / 2)           # body z -> world x
    L = x_out - 0.002
    screw = Screw(start=0.002, length=L, blade_radius=p["RB"], turns=L / p["pitch"],
                  thickness=p["thick"], shaft_radius=p["RS"], rotation=rot, species="glass",
                  name="screw")
    # solid {r >= RT, x >= XF}: the box's front plate with a circular hole and the tube
    # behind it, in one wall
    tube = AxisymmetricIntersectionOfWalls([(-1.0, 0.0), (0.0, -1.0)], [(RT, 0.0), (0.0, XF)],
                                           rotation=rot, species="glass", name="tube")
    sim.add_walls([screw, tube,
                   InfinitePlane((1, 0, 0), (0, 0, 0), species="glass", name="back"),
                   InfinitePlane((0, 1, 0), (0, -W, 0), species="glass", name="side0"),
                   InfinitePlane((0, -1, 0), (0, W, 0), species="glass", name="side1"),
                   InfinitePlane((0, 0, 1), (0, 0, -W), species="glass", name="bottom")])
    sizes = UniformRadius(0.9 * r, r)
    # tube: fill its lower half once (it settles to roughly its final level)
    a = 0.9 * r
    tube_region = CylinderRegion((XF, 0, 0), (1, 0, 0), RT - 1.05 * r, a, LT - a)
    n_tube = int(0.5 * 0.55 * tube_region.volume / (4 / 3 * math.pi * r ** 3 * 0.86))
    fill_tube = InsertionBoundary(tube_region, sizes, species="glass", count=n_tube,
                                  max_failed=300, retry=False, seed=p["seed"])
    fill_tube.apply(sim)
    # box: everything below box_top, topped up to the same total number from above
    box_vol = XF * 2 * W * (p["box_top"] + W) - math.pi * p["RB"] ** 2 * XF * 0.3
    n_box = int(0.58 * box_vol / (4 / 3 * math.pi * r ** 3 * 0.86))
    keep = InsertionBoundary(BoxRegion((1.05 * r, -W + 1.05 * r, 0.4 * p["box_top"]),
                                       (XF - 1.05 * r, W - 1.05 * r, p["box_top"] + 0.008)),
                             sizes, species="glass", keep=sim.particles.n + n_box,
                             max_failed=40, every=0.01, seed=p["seed"] + 1)
    sim.boundaries.append(keep)
    outlet = DeletionBoundary(point=(x_out, 0, 0), normal=(1, 0, 0), every=0.005)
    sim.boundaries.append(outlet)
    inlet = FluxCounter(point=(XF + r, 0, 0), normal=(1, 0, 0), every=0.005)
    sim.boundaries.append(inlet)
    return sim, screw, outlet, keep, inlet


def run(p, out=None, quiet=True):
    t_start = _time.perf_counter()
    sim, screw, outlet, keep, inlet = build(p)
    if out is not None and p["vtk_every"]:
        sim.writers.append(SpeedVTK(os.path.join(out, "feeder"), every=p["vtk_every"]))
    sim.run(time=p["settle"], progress=False)
    torque = []
    sim.every(lambda s: torque.append((s.time, float(screw.torque @ screw.axis))), every=0.01)
    # the mass flow rate along the tube from the momentum of the beads inside it:
    # q = sum(m v_x) / L over the tube (the coarse-grained flux averaged over the tube's
    # length) - the same mean as the outlet's count in a steady flow, but it sees every bead in
    # the tube at every sample instead of the few that leave within the window
    flux = []
    x0, x1 = p["XF"], p["XF"] + p["LT"]

    def tube_flux(s):
        x, v, m = s.particles.position[:, 0], s.particles.velocity[:, 0], s.particles.mass
        inside = (x > x0) & (x < x1)
        flux.append((s.time, float(np.dot(m[inside], v[inside])) / (x1 - x0)))
    sim.every(tube_flux, every=0.0025)
    rows = []
    for k, f in enumerate(p["rates"]):
        omega = -2 * math.pi * f                              # pushes toward +x (see d32)
        screw.set_omega(omega)
        t0 = sim.time
        tm = measuring_time(p, f)
        sim.run(time=p["t_transient"] + (p["t_fill"] if k == 0 else 0.0) + tm,
                progress=not quiet)
        t1 = sim.time
        q = outlet.mass_flow_rate(t1 - tm, t1)
        tq = [v for t, v in torque if t >= t1 - tm]
        qt = [v for t, v in flux if t >= t1 - tm]
        rows.append({"f": f, "omega": omega, "t0": t0, "t1": t1, "t_measure": tm, "rate": q,
                     "rate_in": inlet.net_rate(t1 - tm, t1),
                     "rate_tube": float(np.mean(qt)) if qt else float("nan"),
                     "ideal": ideal_rate(p, f), "efficiency": q / ideal_rate(p, f),
                     "torque": float(np.mean(tq)) if tq else float("nan"),
                     "n": int(sim.particles.n)})
        if not quiet:
            r = rows[-1]
            print(f"f = {f:.1f} rev/s: mass flow {q * 1e3:7.2f} g/s (into the tube "
                  f"{r['rate_in'] * 1e3:.2f} g/s; along it {r['rate_tube'] * 1e3:.2f} g/s; "
                  f"plug flow "
                  f"{r['ideal'] * 1e3:.2f} g/s, efficiency {r['efficiency']:.2f}), torque of "
                  f"the beads on the screw {r['torque'] * 1e3:.2f} mN m, {r['n']} beads",
                  flush=True)
    return {"sim": sim, "screw": screw, "outlet": outlet, "keep": keep, "inlet": inlet,
            "rows": rows,
            "torque": np.array(torque), "runtime": _time.perf_counter() - t_start}


def plot(p, res, path_rate, path_speed):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Circle
    out, rows = res["outlet"], res["rows"]
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
    ax[0].plot(out.times, np.array(out.cumulative_mass) * 1e3)
    for r in rows:
        ax[0].axvspan(r["t1"] - r["t_measure"], r["t1"], alpha=0.12, color="C1")
        ax[0].text(0.5 * (r["t0"] + r["t1"]), 0, f"{r['f']:g} rev/s", ha="center",
                   va="bottom", fontsize=8)
    ax[0].set_xlabel("time (s)")
    ax[0].set_ylabel("mass discharged from the tube (g)")
    ax[0].set_title("cumulative discharge (shaded: measuring windows)", fontsize=10)
    f = np.array([r["f"] for r in rows])
    q = np.array([r["rate"] for r in rows])
    fi = np.linspace(0, f.max() * 1.1, 20)
    ax[1].plot(f, q * 1e3, "o-", label="measured, out of the tube")
    ax[1].plot(f, np.array([r["rate_in"] for r in rows]) * 1e3, "x", label="into the tube")
    ax[1].plot(fi, [ideal_rate(p, x) * 1e3 for x in fi], "--", label="plug flow (bulk 0.6)")
    ax[1].set_xlim(0, None)
    ax[1].set_ylim(0, None)
    ax[1].set_xlabel("screw rotation rate (rev/s)")
    ax[1].set_ylabel("mass flow rate out of the tube (g/s)")
    ax[1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path_rate, dpi=110)
    plt.close(fig)

    sim = res["sim"]
    x = sim.particles.position
    v = np.linalg.norm(sim.particles.velocity, axis=1)
    fig, ax = plt.subplots(figsize=(10, 4.2))
    order = np.argsort(x[:, 1])                               # far side first
    pc = PatchCollection([Circle((x[i, 0], x[i, 2]), sim.particles.radius[i]) for i in order],
                         cmap="plasma", edgecolor="k", linewidth=0.1)
    pc.set_array(v[order])
    ax.add_collection(pc)
    XF, LT = p["XF"], p["LT"]
    RT = tube_radius(p)
    ax.plot([0, 0, XF + LT], [p["box_top"], -RT, -RT], "k-", lw=1.5)
    ax.plot([XF + LT, XF, XF], [RT, RT, p["box_top"]], "k-", lw=1.5)
    ax.plot([XF + LT] * 2, [-RT, RT], "k:", lw=1)
    ax.set_xlim(-0.005, XF + LT + 0.01)
    ax.set_ylim(-RT - 0.005, p["box_top"] + 0.01)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    cb = fig.colorbar(pc, ax=ax, shrink=0.8)
    cb.set_label("speed (m/s)")
    ax.set_title(f"side view at t = {sim.time:.2f} s ({rows[-1]['f']:g} rev/s), beads "
                 f"coloured by speed", fontsize=10)
    fig.tight_layout()
    fig.savefig(path_speed, dpi=110)
    plt.close(fig)


def main(argv=None):
    argv = list(sys.argv[1:] if argv is None else argv)
    reduced = "--reduced" in argv
    argv = [a for a in argv if a != "--reduced"]
    args = parse("screw_feeder: screw feeder discharge rate", argv)
    p = SMOKE if args.smoke else REDUCED if reduced else FULL
    res = run(p, out=args.out, quiet=args.quiet)
    plot(p, res, os.path.join(args.out, "screw_flow_rate.png"),
         os.path.join(args.out, "screw_speed.png"))
    summary = {"mode": "smoke" if args.smoke else "reduced" if reduced else "full",
               "params": p, "rows": res["rows"], "runtime_s": res["runtime"],
               "dt": res["sim"].dt, "steps": int(res["sim"].step),
               "inserted": int(res["keep"].n_inserted), "removed": int(res["outlet"].n_removed)}
    with open(os.path.join(args.out, "screw_results.json"), "w") as f:
        json.dump(summary, f, indent=1, default=float)
    if not args.quiet:
        print(f"{res['sim'].step} steps of {res['sim'].dt:.2e} s, {summary['inserted']} beads "
              f"inserted, {summary['removed']} discharged; runtime {res['runtime']:.1f} s "
              f"({summary['mode']} mode)")
    res["summary"] = summary
    return res


if __name__ == "__main__":
    main(sys.argv[1:])
