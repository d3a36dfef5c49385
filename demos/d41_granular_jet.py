"""granular_jet: a granular jet falling onto a rough inclined plane, and its steady granular jump.

After Johnson & Gray (2011), "Granular jets and hydraulic jumps on an inclined plane",
J. Fluid Mech. 675:87-116, and the MercuryDPM review (Thornton et al.), Figure 2. A jet of glass
beads (d = 2 mm +-5 %, t_c = 0.5 ms, e = 0.8, mu = 0.5, dt = t_c/25) falls vertically (in the
lab frame) onto a plane inclined at 17 deg with a rough base (a disordered monolayer of fixed
beads of the same size, :class:`pydpm.geometry.Chute` with gravity rotated; x downslope, y
across, z normal to the plane). The plane (52 d x 32 d) is open on all four edges: no back wall
at the upper end, beads are deleted just inside the upper and side edges and beyond the lower
edge (the Chute's outflow), so whatever the jet brings can leave, as it leaves Johnson & Gray's
plane. The jet is a dense plug inflow (:class:`LatticeJet`: discs of beads on a hexagonal
lattice, solid fraction ~0.45, radius R_j = 3.5 d, 12 d above the impact point, which is 12 d
below the upper edge, speed w0 = 1.25 m/s along the lab vertical, 15,000 beads/s = 0.157 kg/s),
so it hits the plane at 73 deg to it with a downslope velocity component. The impact spreads
the beads in a fast, thin layer, supercritical (Froude number F > 1) around and mostly downslope
of the jet's axis; all around it the flow becomes subcritical (F < 1) across a granular jump,
the F = 1 contour, closed around the impact: its head within the jet's footprint (upslope
gravity stops the layer), its tail ~10 d downslope on the centre line, its sides ~8 d from the
centre line. Across the tail the flow slows (F ~1.7 -> 0.2-0.4) and thickens (h ~3.75 d inside,
~4.2 d just beyond, ~4.5 d 10-20 d further down) until it thins and accelerates over the open
lower edge.

Steady state. The run is cut into windows of 0.25 s; in each the fields are averaged and the
jump located (head, tail, half-width), and the beads on the plane and the beads inserted and
deleted are counted (history figure). After ~3 s the outflow over the edges equals the inflow
and the jump stops moving; :func:`steadiness` reports the drift over the last three windows
(3.25-4.0 s, over which the result fields are averaged), printed and in the figure.

Why these levers (trial runs, 2026-12-13). At 16 deg on a 64 d x 40 d plane with a back wall at
the upper end (the previous full mode) the jump was closed with a thickening across the tail
(4.4 -> 5 d) but not steady: the subcritical flow outside the jump (16-18 deg is close to the
slope below which a layer of these beads on this base stops: it decelerates) could not carry
the inflow to the edges, material accumulated on the plane (11,500 beads at 1.5 s and
rising) and the tail crept from ~18 d to ~7 d below the impact. Opening
the upper end alone does not help in the available time: on the 64 d x 40 d plane at 17 and 18
deg the outflow reached only 72 and 76 % of the inflow at 1.5 s (10,000 and 9,200 beads,
growing 4,000/s; relaxation time N / (d outflow / dN) ~1 s, steady after ~5 s, beyond the hour
on this machine), the tail still creeping (22 -> 10 d and 33 -> 13 d). A smaller open plane
drains faster: on 44 d x 32 d (impact 32 d above the lower edge) 17 and 18 deg are steady from
~2 s (3,900 / 3,500 beads, tail 14.4 / 17.9 d below the impact, 10 min wall), but the outer
layer is then thin (~3 d) and set by the nearby edges: F falls across the tail (to ~0.5 / 0.65)
by deceleration and sideways spreading with no thickening (h 3.3 -> 3.1 d): a teardrop without a
depth step. 52 d x 32 d (40 d of plane below the impact) is the compromise: steady from ~3 s,
with the outer flow thick enough to show the thickening across the tail. (16 deg on the same
plane was still drifting at 2.25 s, the tail -1 d and the count +3 % per window.) Faster jets
(w0 = 2 m/s) blow up at this contact stiffness (overlaps > r/2). The edges still matter: over
the lower edge the flow passes through F = 1 again (the last 3 d are left out of the search), and
the jump's size depends on the plane's size through the depth of the outer flow.

Coarse-graining (:mod:`pydpm.cg`): Lucy function of cutoff 1.5 d on an XYZ grid (spacing d in x
and y, d/2 in z, 10 d high), of the beads on the plane (free, and not part of the falling
jet), averaged in time over the last ``t_avg`` of the run, then depth-averaged
(:func:`pydpm.cg.depth_average`): flow height h (the density falls through half its column
maximum), depth-averaged velocity (u, v) and the local Froude number F = |u| / sqrt(g cos(theta)
h). The jump is located from the supercritical core (:func:`supercritical_core`, the largest F
on the centre line near the impact) by :func:`locate_jump`: along the centre line y = W/2 (a
band of +-1.5 d) upslope (head) and downslope (tail), and along y at the core's x (sides), the
first point where F falls through one (linear interpolation).

Figures: ``showcase_jet_maps.png`` (h, |u| with streamlines, F with the F = 1 contour),
``showcase_jet_centreline.png`` (h and F along the centre line, jumps marked),
``showcase_jet_history.png`` (beads on the plane, inflow and outflow, jump head, tail and
half-width against time, from the window-averaged fields, with the steadiness numbers). VTK:
``granular_jetParticle.pvd`` for ParaView. ``jet_fields.npz``.

Scale. Johnson & Gray's DPM jet (the review's Figure 2) has about 500,000 particles; the full
mode here has ~5,600 beads on the plane in the steady state (about 90 times fewer; ~60,000
inserted in 4 s, plus ~970 fixed base beads) with a jet of radius 3.5 d, so the supercritical
region is ~10 d long and ~16 d wide instead of hundreds of d: the same structure, coarsely
resolved.

Full mode (default): 4.0 s simulated (200,000 steps); measured runtime FULL_MODE_RUNTIME.
Result (fields averaged over 3.25-4.0 s): core F = 1.82 at x_i + 5.5 d; F = 1 at x_i + 0.1 d
(head, F 1.11 -> 0.85), at x_i + 9.9 d (tail, F 1.08 -> 0.84) and 7.7 d to the sides; mean F
1.59 between head and tail (h 3.75 d), 0.40 over 1-8 d beyond the tail (h 4.15 d), 0.21 over
8-20 d beyond (h 4.37 d), 0.49 upslope of the head, 0.62 beyond the sides. Steadiness over the
last three windows (3.25-4.0 s): tail spread 0.4 d, head 0.1 d, half-width 0.6 d; beads on the
plane 5,590 (spread 1.4 %, drift +0.4 % per window); outflow / inflow 1.002. See
docs/showcase_jet_chute.md.
``--test`` (= ``--reduced``): the same open plane at 17 deg, 36 d x 26 d, R_j = 3 d, w0 = 1
m/s, 0.8 s (still filling: the count grows ~5 % per 0.1 s window), ~22 s CPU
(tests/test_showcase_jet_chute.py asserts F > 1 inside and < 1 beyond the jump on it).
``--smoke``: a few seconds, checks that everything runs.

    python demos/d41_granular_jet.py [--smoke | --test | --reduced] [--quiet] [--out DIR]
"""
import math
import os
import sys
import time

import numpy as np

import pydpm
from pydpm import cg, geometry, io, laws
from pydpm.boundaries import DeletionBoundary
from pydpm.distributions import UniformRadius

try:
    from demos._common import parse
except ImportError:  # run as a script from the demos folder
    from _common import parse

FULL_MODE_RUNTIME = ("900 s wall (15.0 min; 385 s CPU), measured 2026-12-13 on the shared "
                     "2-core machine, nice -n 10, load average 3.4-6.8 (other jobs)")

D = 2e-3            # bead diameter (m)
G = 9.81

FULL = dict(angle=17.0, length=52, width=32, x_jet=12, r_jet=3.5, w0=1.25, open_top=True,
            t_end=4.0, t_avg=0.75, every=0.25, n_steady=3)
TEST = dict(angle=17.0, length=36, width=26, x_jet=10, r_jet=3.0, w0=1.0, open_top=True,
            t_end=0.8, t_avg=0.3, every=0.1)
REDUCED = TEST        # --reduced and --test are the same run
SMOKE = dict(angle=20.0, length=16, width=12, x_jet=6, r_jet=2.0, w0=1.0,
             t_end=0.03, t_avg=0.015, every=0.015)


class LatticeJet:
    """Dense jet inflow (a callback): discs of beads on a hexagonal lattice of spacing
    ``spacing`` (in units of the largest diameter) in the plane normal to ``axis`` through
    ``point``, added every ``period`` = layer spacing / speed, with velocity ``speed * axis``.
    A new disc does not overlap the previous one, which has moved on by one spacing; new beads
    that would overlap a bead splashed up from the impact are skipped (counted in
    ``n_failed``)."""

    def __init__(self, sim, point, axis, radius, speed, sizes, species, spacing=1.05, seed=0):
        self.point = np.asarray(point, float)
        self.axis = np.asarray(axis, float) / np.linalg.norm(axis)
        e = np.eye(3)[int(np.argmin(np.abs(self.axis)))]
        self.u = np.cross(self.axis, e)
        self.u /= np.linalg.norm(self.u)
        self.w = np.cross(self.axis, self.u)
        self.radius, self.speed, self.sizes, self.species = radius, speed, sizes, species
        self.a = spacing * 2 * sizes.r_max
        self.period = self.a / speed
        self.rng = np.random.default_rng(seed)
        n = int(np.ceil(radius / self.a)) + 1
        i, j = np.meshgrid(np.arange(-n, n + 1), np.arange(-n, n + 1), indexing="ij")
        px = (i + 0.5 * j).ravel() * self.a
        py = (j * math.sqrt(3) / 2).ravel() * self.a
        self.lattice = np.c_[px, py]
        self.n_inserted = 0
        self.n_failed = 0
        cell = math.sqrt(3) / 2 * self.a ** 2 * self.a          # volume per bead
        self.fraction = sizes.mean_volume() / cell
        self.rate = self.speed / self.a * math.pi * radius ** 2 / (math.sqrt(3) / 2 * self.a ** 2)

    def __call__(self, sim):
        phi = self.rng.uniform(0, 2 * math.pi)
        c, s = math.cos(phi), math.sin(phi)
        xy = self.lattice @ np.array([[c, s], [-s, c]])
        xy = xy + self.rng.uniform(-0.5, 0.5, 2) * self.a           # random lattice offset
        r_edge = self.radius - self.sizes.r_max
        xy = xy[np.einsum("ij,ij->i", xy, xy) <= r_edge ** 2]
        m = len(xy)
        if not m:
            return
        jitter = self.rng.uniform(-0.02, 0.02, (m, 3)) * self.a
        pos = (self.point + xy[:, :1] * self.u + xy[:, 1:] * self.w + jitter)
        rad = self.sizes.sample(self.rng, m)
        # beads splashed up from the impact can reach the inflow plane: skip new beads that
        # would overlap one of them
        p = sim.particles
        if p.n:
            rel = p.position - self.point
            near = np.flatnonzero(np.abs(rel @ self.axis) < 2.5 * self.sizes.r_max)
            if near.size:
                d = np.linalg.norm(pos[:, None, :] - p.position[near][None, :, :], axis=2)
                ok = ~np.any(d < rad[:, None] + p.radius[near][None, :], axis=1)
                self.n_failed += int((~ok).sum())
                pos, rad = pos[ok], rad[ok]
                m = len(rad)
                if not m:
                    return
        sim.particles.add_many(pos, rad, velocity=np.tile(self.speed * self.axis, (m, 1)),
                               species=self.species)
        self.n_inserted += m


def build(angle=20.0, length=50, width=36, x_jet=14, r_jet=3.5, w0=1.5,
          tc=5e-4, e=0.8, mu=0.5, steps_per_tc=25, seed=11, base_d=1.0, h_jet=12.0,
          open_top=False, **_):
    """Inclined rough plane with a jet. Lengths in bead diameters, ``w0`` (m/s) the speed of
    the jet along the lab vertical at insertion (``h_jet`` d above the plane, 12 by default),
    ``base_d`` the diameter of the fixed base beads in bead diameters (basal roughness).
    ``open_top``: no back wall at the upper end x = 0, beads leaving there are deleted (the
    plane open on all four edges). Returns (sim, chute, jet, edge deletion, info)."""
    r = 0.5 * D
    species = pydpm.SpeciesMatrix(normal=laws.LinearViscoelastic(),
                                  tangential=laws.SlidingFriction())
    glass = species.add("glass", density=2500.0)
    species["glass", "glass"] = laws.LinearViscoelastic.from_collision(
        tc=tc, e=e, mass=glass.mass(r)) | {"mu": mu}
    sim = pydpm.Simulation(species, dt=tc / steps_per_tc, seed=seed, name="granular_jet")
    L, W = length * D, width * D
    sizes = UniformRadius(0.95 * r, 1.05 * r)
    chute = geometry.Chute(angle, L, W, sizes, "glass", base="disordered",
                           base_radius=0.5 * base_d * D, periodic_flow=False,
                           periodic_width=False, height=20 * D, seed=seed).install(sim)
    zt = chute.base_top()
    th = math.radians(angle)
    down = np.array([math.sin(th), 0.0, -math.cos(th)])      # lab vertical, downward
    xi = np.array([x_jet * D, 0.5 * W, zt])                  # impact point on the plane
    # the jet: a dense plug inflow. Every time the jet has advanced by one layer spacing, a
    # disc of radius R_j of beads on a (randomly rotated, jittered) hexagonal lattice is added
    # 12 d above the impact point (along the lab vertical), moving at w0 along it: solid
    # fraction ~0.5, as a jet leaving a nozzle. (pydpm's InsertionBoundary places beads by
    # random sequential insertion and saturates near 0.25 in a moving column: too dilute.)
    jet = LatticeJet(sim, xi - h_jet * D / math.cos(th) * down, down, r_jet * D, w0, sizes,
                     "glass", seed=seed + 1)
    sim.every(jet, every=jet.period)
    # remove beads just before they touch the side walls (an open plane, not a channel)
    margin = 1.05 * sizes.r_max
    x_lo = -1.0
    if open_top:
        sim.remove_wall(next(w for w in chute.walls if w.name == "back"))
        x_lo = margin
    sides = DeletionBoundary(box=((x_lo, margin, -1.0), (L + 1.0, W - margin, 1.0)),
                             every_steps=100)
    sim.boundaries.append(sides)
    info = dict(angle=angle, length=length, width=width, x_jet=x_jet, r_jet=r_jet, w0=w0,
                base_d=base_d,
                fraction=jet.fraction, rate=jet.rate, mass_rate=jet.rate * glass.mass(r),
                impact=xi, base_top=zt, n_base=int((sim.particles.fixed != 0).sum()),
                tc=tc, e=e, mu=mu)
    return sim, chute, jet, sides, info


def on_plane(sim, info):
    """Mask of the beads that belong to the flow on the plane: free, and not part of the
    falling jet (the jet is excluded from the depth averages as it is airborne: beads more
    than 1.5 d above the base top that still move towards the plane at more than half the
    jet's normal speed)."""
    p = sim.particles
    z = p.position[:, 2] - info["base_top"]
    vn = p.velocity[:, 2]
    falling = (z > 1.5 * D) & (vn < -0.5 * info["w0"] * math.cos(math.radians(info["angle"])))
    return (p.fixed == 0) & ~falling


def cg_grid(sim, chute, nz_per_d=2, top=10.0):
    """XYZ grid: spacing d in x, y; d/nz_per_d in z from the base top to ``top`` d above."""
    lo, hi = sim.domain
    zb = chute.base_top()
    nx = int(round(chute.length / D))
    ny = int(round(chute.width / D))
    nz = int(round(top * nz_per_d)) + 1
    return cg.Grid("XYZ", domain=(lo, hi), n=(nx, ny, nz),
                   min=(0.5 * D, 0.5 * D, zb), max=(chute.length - 0.5 * D,
                                                   chute.width - 0.5 * D, zb + top * D))


def depth_fields(fields, sim, chute):
    """Depth-averaged maps (nx, ny): height (m), velocity (nx, ny, 3), Froude number."""
    da = cg.depth_average(fields, method="density", threshold=0.5, base=chute.base_top(),
                          gravity=sim.gravity)
    # columns with (next to) no material: no height, no Froude number
    rho = fields.grid.reshape(fields.density)
    colmax = rho.max(axis=-1)
    empty = colmax < 0.05 * 2500.0
    h = np.where(empty, np.nan, da.height)
    fr = np.where(empty | ~np.isfinite(h) | (h <= 0), np.nan, da.froude)
    u = np.where(empty[..., None], np.nan, da.velocity)
    return h, u, fr


def locate_jump(x, fr, x_impact, direction=-1):
    """Position where F falls through one, walking from ``x_impact`` along ``x`` in
    ``direction`` (-1 upslope / decreasing x, +1 increasing). ``fr`` is a profile along ``x``
    (NaN = no material, skipped). Returns (x_jump or NaN, F just inside, F just outside).

    The walk starts at the first supercritical point (F > 1) near the impact and stops at the
    first subsequent point with F < 1; the crossing is interpolated linearly between them."""
    x = np.asarray(x, float)
    fr = np.asarray(fr, float)
    order = np.argsort(x)
    x, fr = x[order], fr[order]
    k0 = int(np.argmin(np.abs(x - x_impact)))
    idx = range(k0, -1, -1) if direction < 0 else range(k0, len(x))
    last_super = None
    for k in idx:
        if not np.isfinite(fr[k]):
            continue
        if fr[k] > 1.0:
            last_super = k
        elif last_super is not None:
            f0, f1 = fr[last_super], fr[k]
            t = (f0 - 1.0) / (f0 - f1)
            return x[last_super] + t * (x[k] - x[last_super]), float(f0), float(f1)
    return float("nan"), float("nan"), float("nan")


def centreline(fields_xy, y, yc, band):
    """Mean over the columns |y - yc| <= band of an (nx, ny) map (NaN-aware)."""
    sel = np.abs(y - yc) <= band
    with np.errstate(invalid="ignore"):
        import warnings
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            return np.nanmean(fields_xy[:, sel], axis=1)


def supercritical_core(x, fr, x_impact, r_jet):
    """Position of the largest F of a centre-line profile near the impact (within
    [x_impact - r_jet - 2 d, x_impact + 3 r_jet + 4 d]), NaN if no F > 1 there: the inside of the
    teardrop, from which the jump is searched upslope (its head) and downslope (its tail).
    (A jet falling vertically onto an incline carries downslope momentum: the fastest, thinnest
    flow is downslope of the jet's axis, and upslope of the axis the flow is subcritical within
    a few d, inside the jet's footprint.)"""
    x = np.asarray(x, float)
    fr = np.asarray(fr, float)
    sel = (x >= x_impact - r_jet - 2 * D) & (x <= x_impact + 3 * r_jet + 4 * D) & np.isfinite(fr)
    if not sel.any() or np.nanmax(fr[sel]) <= 1.0:
        return float("nan")
    k = np.flatnonzero(sel)[int(np.argmax(fr[sel]))]
    return float(x[k])


def analyse(fields, sim, chute, info):
    """Maps and jump positions from (time-averaged) CG fields. The jump is located by walking
    from the supercritical core (`supercritical_core`) along the centre line (a band of
    +-1.5 d) upslope (head) and downslope (tail), and along y at the core's x (sides), to the
    first point where F falls through one (`locate_jump`). The last 3 d before the outlet
    (beads accelerating over the edge) are left out."""
    h, u, fr = depth_fields(fields, sim, chute)
    gx, gy = fields.grid.axes[0], fields.grid.axes[1]
    xi, yc = info["impact"][0], info["impact"][1]
    band = 1.5 * D
    h_c = centreline(h, gy, yc, band)
    fr_c = centreline(fr, gy, yc, band)
    inner = gx <= chute.length - 3 * D
    x_core = supercritical_core(gx, fr_c, xi, info.get("r_jet", 3.0) * D)
    nan3 = (float("nan"),) * 3
    if np.isfinite(x_core):
        x_up, f_in, f_out = locate_jump(gx, fr_c, x_core, -1)
        x_down, fd_in, fd_out = locate_jump(gx[inner], fr_c[inner], x_core, +1)
    else:
        (x_up, f_in, f_out), (x_down, fd_in, fd_out) = nan3, nan3
    # sideways: along y at x = x_core (both sides, the mean of the two half-widths)
    xs = x_core if np.isfinite(x_core) else xi
    selx = np.abs(gx - xs) <= band
    with np.errstate(invalid="ignore"):
        import warnings
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            fr_y = np.nanmean(fr[selx, :], axis=0)
    y_plus, fy_in, fy_out = locate_jump(gy, fr_y, yc, +1)
    y_minus, fym_in, fym_out = locate_jump(gy, fr_y, yc, -1)
    return dict(x=gx, y=gy, h=h, u=u, fr=fr, h_c=h_c, fr_c=fr_c, fr_y=fr_y, x_core=x_core,
                fr_core=float(np.interp(xs, gx, np.nan_to_num(fr_c))),
                x_jump=x_up, fr_inside=f_in, fr_outside=f_out,
                x_tail=x_down, fr_tail_inside=fd_in, fr_tail_outside=fd_out,
                y_plus=y_plus, y_minus=y_minus, fr_side=(fy_in, fy_out, fym_in, fym_out),
                half_width=0.5 * (y_plus - y_minus))


def steadiness(hist, windows=3):
    """Drift of the run over its last ``windows`` averaging windows: the spread (max - min) of
    the jump's head and tail positions and half-width (d), the spread of the number of beads on
    the plane relative to its mean and its linear drift per window (fractions), the outflow
    over the inflow. NaN entries (no crossing found) make the spread NaN."""
    k = min(windows, len(hist["t"]))
    last = lambda key: np.asarray(hist[key][-k:], float)
    n = last("n")
    hw = 0.5 * (last("y_plus") - last("y_minus"))
    slope = np.polyfit(np.arange(k), n, 1)[0] if k > 1 else float("nan")
    return dict(windows=k, tail_range=float(np.ptp(last("x_tail")) / D),
                head_range=float(np.ptp(last("x_jump")) / D),
                width_range=float(np.ptp(hw) / D),
                n_mean=float(n.mean()), n_spread=float(np.ptp(n) / n.mean()),
                n_drift=float(slope / n.mean()),
                out_in=float(last("outflow").sum() / last("inflow").sum()))


def plot(res, info, hist, out):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    x, y = res["x"] / D, res["y"] / D
    X, Y = np.meshgrid(x, y, indexing="ij")
    xi, yi = info["impact"][0] / D, info["impact"][1] / D
    paths = {}
    fig, ax = plt.subplots(1, 3, figsize=(15, 4.8), sharey=True)
    speed = np.linalg.norm(np.nan_to_num(res["u"][..., :2]), axis=-1)
    speed = np.where(np.isfinite(res["h"]), speed, np.nan)
    for a, (val, lab, cm, vmax) in zip(ax, (
            (res["h"] / D, "flow height h / d", "viridis", None),
            (speed, "depth-averaged speed |u| (m/s)", "magma", None),
            (res["fr"], "Froude number F", "coolwarm", 3.0))):
        m = a.pcolormesh(X, Y, val, shading="nearest", cmap=cm, vmin=0, vmax=vmax)
        fig.colorbar(m, ax=a, label=lab, shrink=0.85)
        a.set_aspect("equal")
        a.set_xlabel("downslope x / d")
        a.plot([xi], [yi], "w+", ms=10, mew=2)
    u = np.nan_to_num(res["u"][..., 0]).T
    v = np.nan_to_num(res["u"][..., 1]).T
    ax[1].streamplot(x, y, u, v, color="w", density=1.2, linewidth=0.6, arrowsize=0.7)
    frm = np.where(np.isfinite(res["fr"]), res["fr"], 0.0)
    ax[2].contour(X, Y, frm, levels=[1.0], colors="k", linewidths=1.2)
    ax[2].streamplot(x, y, u, v, color="0.2", density=0.8, linewidth=0.5, arrowsize=0.6)
    for key in ("x_jump", "x_tail"):
        if np.isfinite(res[key]):
            for a in ax:
                a.plot([res[key] / D], [yi], "kx", ms=9, mew=2)
    ax[0].set_ylabel("cross-slope y / d")
    ax[0].set_title(f"jet on a rough plane at {info['angle']:.0f} deg")
    ax[1].set_title("speed and streamlines")
    ax[2].set_title("F, contour F = 1 (the jump); x: on the centre line", fontsize=10)
    for a in ax:
        a.set_xlim(x[0], x[-1])
        a.set_ylim(y[0], y[-1])
    fig.tight_layout()
    paths["maps"] = os.path.join(out, "showcase_jet_maps.png")
    fig.savefig(paths["maps"], dpi=110)
    plt.close(fig)
    # centre line
    fig, ax = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    ax[0].plot(x, res["h_c"] / D, "o-", ms=3)
    ax[0].set_ylabel("h / d")
    ax[1].semilogy(x, res["fr_c"], "o-", ms=3)
    ax[1].axhline(1.0, color="k", lw=0.8)
    ax[1].set_ylabel("Froude number F")
    ax[1].set_xlabel("downslope x / d (centre line)")
    for a in ax:
        a.axvline(xi, color="0.5", ls=":", label="impact")
        for key, lab in (("x_jump", "jump, head (F = 1)"), ("x_tail", "jump, tail (F = 1)")):
            if np.isfinite(res[key]):
                a.axvline(res[key] / D, color="r", ls="--", label=lab)
    ax[0].legend(fontsize=8)
    ax[0].set_title(f"centre line: F = 1 at x_i {(res['x_jump'] / D - xi):+.1f} d (head) and "
                    f"x_i {(res['x_tail'] / D - xi):+.1f} d (tail)", fontsize=10)
    fig.tight_layout()
    paths["centreline"] = os.path.join(out, "showcase_jet_centreline.png")
    fig.savefig(paths["centreline"], dpi=110)
    plt.close(fig)
    # history
    if len(hist["t"]) > 1:
        t = np.asarray(hist["t"])
        tw = t - 0.5 * np.diff(np.r_[0.0, t])          # window centres
        fig, ax = plt.subplots(1, 3, figsize=(15, 3.9))
        ax[0].plot(t, hist["n"], "o-", ms=3, color="k")
        ax[0].set_xlabel("time (s)")
        ax[0].set_ylabel("beads on the plane (end of window)")
        ax[0].set_ylim(0, None)
        ax[1].plot(tw, hist["inflow"], "o-", ms=3, label="inflow (jet)")
        ax[1].plot(tw, hist["outflow"], "s-", ms=3, label="outflow (deleted at the edges)")
        ax[1].set_xlabel("time (s)")
        ax[1].set_ylabel("beads / s (window)")
        ax[1].set_ylim(0, None)
        ax[1].legend(fontsize=8)
        hw = 0.5 * (np.asarray(hist["y_plus"]) - np.asarray(hist["y_minus"])) / D
        ax[2].plot(tw, np.asarray(hist["x_jump"]) / D - xi, "o-", ms=3, label="head x - x_i")
        ax[2].plot(tw, np.asarray(hist["x_tail"]) / D - xi, "s-", ms=3, label="tail x - x_i")
        ax[2].plot(tw, hw, "^-", ms=3, label="half-width (sides)")
        ax[2].legend(fontsize=8)
        ax[2].set_xlabel("time (s, window centre)")
        ax[2].set_ylabel("F = 1 contour position (d)")
        ax[2].set_title(f"fields averaged over {hist['window']:.2f} s windows", fontsize=10)
        st = hist.get("steady")
        if st:
            ax[0].set_title(f"last {st['windows']} windows: count {st['n_spread'] * 100:.1f} % "
                            f"spread", fontsize=10)
            ax[1].set_title(f"outflow / inflow {st['out_in']:.2f} (last {st['windows']} "
                            f"windows)", fontsize=10)
            ax[2].set_title(f"{hist['window']:.2f} s windows; last {st['windows']}: tail "
                            f"+-{0.5 * st['tail_range']:.1f} d, head +-{0.5 * st['head_range']:.1f}"
                            f" d, sides +-{0.5 * st['width_range']:.1f} d", fontsize=9)
            for a in ax:
                a.axvspan(t[-st['windows']] - hist["window"], t[-1], color="0.9", zorder=0)
        fig.tight_layout()
        paths["history"] = os.path.join(out, "showcase_jet_history.png")
        fig.savefig(paths["history"], dpi=110)
        plt.close(fig)
    return paths


def main(argv=None):
    argv = list(sys.argv[1:] if argv is None else argv)
    reduced = "--reduced" in argv
    test = "--test" in argv
    argv = [a for a in argv if a not in ("--reduced", "--test")]
    args = parse("granular_jet: a granular jet on a rough inclined plane", argv)
    t0 = time.time()
    c0 = time.process_time()
    par = SMOKE if args.smoke else TEST if test else REDUCED if reduced else FULL
    reduced = reduced or test
    sim, chute, jet, sides, info = build(**par)
    t_end, t_avg, every = par["t_end"], par["t_avg"], par["every"]
    if not reduced:
        sim.writers.append(io.VTK(os.path.join(args.out, "granular_jet"),
                                  every=max(every / 2, t_end / 40), contacts=False))
    grid = cg_grid(sim, chute)
    func = cg.Lucy(cutoff=1.5 * D)
    rcg = cg.RuntimeCG(grid, func, every=max(sim.dt, t_avg / 25),
                       mask=lambda s: on_plane(s, info), average="time",
                       t_min=t_end - t_avg, contacts=False)
    sim.writers.append(rcg)
    # history: fields averaged over consecutive windows of ``every`` s (one RuntimeCG per
    # window, attached for that window only), the beads on the plane, the beads inserted and
    # deleted (outflow over the edges) in each window
    hist = dict(t=[], n=[], x_jump=[], x_tail=[], y_plus=[], y_minus=[], fr_core=[],
                inflow=[], outflow=[])
    removed = lambda: sides.n_removed + (chute.outflow.n_removed if chute.outflow else 0)
    n_in0, n_out0 = jet.n_inserted, removed()
    nblk = max(1, int(round(t_end / every)))
    for k in range(nblk):
        win = cg.RuntimeCG(grid, func, every=max(sim.dt, every / 10),
                           mask=lambda s: on_plane(s, info), average="time",
                           t_min=sim.time + 0.5 * sim.dt, contacts=False)
        sim.writers.append(win)
        sim.run(time=t_end / nblk, progress=False)
        sim.writers.remove(win)
        r = analyse(win.average, sim, chute, info)
        hist["t"].append(sim.time)
        hist["n"].append(int(on_plane(sim, info).sum()))
        for key in ("x_jump", "x_tail", "y_plus", "y_minus", "fr_core"):
            hist[key].append(r[key])
        n_in, n_out = jet.n_inserted, removed()
        hist["inflow"].append((n_in - n_in0) / (t_end / nblk))
        hist["outflow"].append((n_out - n_out0) / (t_end / nblk))
        n_in0, n_out0 = n_in, n_out
        if not args.quiet:
            xi = info["impact"][0]
            print(f"t = {sim.time:5.3f} s  on plane {hist['n'][-1]:6d}  in {hist['inflow'][-1]:6.0f}"
                  f"/s out {hist['outflow'][-1]:6.0f}/s  F = 1 at x_i "
                  f"{(r['x_jump'] - xi) / D:+5.1f} d (head), x_i {(r['x_tail'] - xi) / D:+5.1f} d"
                  f" (tail), half-width {0.5 * (r['y_plus'] - r['y_minus']) / D:4.1f} d, core F "
                  f"{r['fr_core']:.2f}  [{time.time() - t0:.0f} s]", flush=True)
    hist["window"] = t_end / nblk
    hist["steady"] = steadiness(hist, par.get("n_steady", 3)) if nblk > 1 else None
    res = analyse(rcg.average, sim, chute, info)
    np.savez(os.path.join(args.out, "jet_fields.npz"), x=res["x"], y=res["y"], h=res["h"],
             u=res["u"], fr=res["fr"], h_c=res["h_c"], fr_c=res["fr_c"],
             impact=info["impact"], x_jump=res["x_jump"], x_tail=res["x_tail"],
             x_core=res["x_core"], y_plus=res["y_plus"], y_minus=res["y_minus"],
             t=np.asarray(hist["t"]), n=np.asarray(hist["n"]),
             x_jump_t=np.asarray(hist["x_jump"]), x_tail_t=np.asarray(hist["x_tail"]),
             y_plus_t=np.asarray(hist["y_plus"]), y_minus_t=np.asarray(hist["y_minus"]),
             inflow_t=np.asarray(hist["inflow"]), outflow_t=np.asarray(hist["outflow"]))
    paths = plot(res, info, hist, args.out)
    s = dict(x_jump_d=(res["x_jump"] - info["impact"][0]) / D,
             x_tail_d=(res["x_tail"] - info["impact"][0]) / D,
             fr_tail_inside=res["fr_tail_inside"], fr_tail_outside=res["fr_tail_outside"],
             half_width_d=res["half_width"] / D, fr_inside=res["fr_inside"],
             fr_outside=res["fr_outside"], n_final=hist["n"][-1], inserted=jet.n_inserted,
             not_placed=jet.n_failed, runtime=time.time() - t0,
             cpu=time.process_time() - c0, x_core_d=(res["x_core"] - info["impact"][0]) / D,
             fr_core=res["fr_core"], fr_side=res["fr_side"], steady=hist["steady"])
    if not args.quiet:
        print(f"Froude number F = 1 (the jump) on the centre line, from the supercritical core "
              f"at x_i {s['x_core_d']:+.1f} d (F = {s['fr_core']:.2f}): head at x_i "
              f"{s['x_jump_d']:+.1f} d (F {s['fr_inside']:.2f} -> {s['fr_outside']:.2f}), tail "
              f"at x_i {s['x_tail_d']:+.1f} d (F {s['fr_tail_inside']:.2f} -> "
              f"{s['fr_tail_outside']:.2f}); half-width at the core {s['half_width_d']:.1f} d "
              f"(F {s['fr_side'][0]:.2f} -> {s['fr_side'][1]:.2f} and {s['fr_side'][2]:.2f} -> "
              f"{s['fr_side'][3]:.2f}); {s['n_final']} beads on the plane, {s['inserted']} "
              f"inserted ({s['not_placed']} not placed); {s['runtime']:.0f} s wall, "
              f"{s['cpu']:.0f} s CPU")
        st = hist["steady"]
        if st:
            print(f"steadiness over the last {st['windows']} windows of {hist['window']:.2f} s: "
                  f"tail spread {st['tail_range']:.1f} d, head {st['head_range']:.1f} d, "
                  f"half-width {st['width_range']:.1f} d; beads on the plane {st['n_mean']:.0f}"
                  f" (spread {100 * st['n_spread']:.1f} %, drift {100 * st['n_drift']:+.1f} % "
                  f"per window); outflow / inflow {st['out_in']:.3f}")
    return sim, res, s, paths


if __name__ == "__main__":
    main(sys.argv[1:])
