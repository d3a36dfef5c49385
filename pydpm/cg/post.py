"""Post-processing: the CG objects of :mod:`pydpm.cg` on saved output.

* pydpm HDF5 trajectories (:class:`pydpm.io.Trajectory`): :func:`evaluate_trajectory`;
* MercuryDPM ``.data`` (+ ``.fstat``) files (:func:`pydpm.io.read_data`,
  :func:`pydpm.io.read_fstat`): :func:`evaluate_mercury`. ``.data`` files hold no masses: give
  the particle ``density`` (kg/m^3; one value or one per species index); the mass is
  ``density * 4/3 pi r^3`` (3D) or ``density * pi r^2`` (2D files, mass per unit thickness).
  Snapshots are paired with ``.fstat`` frames of the same time; contact forces are the
  reader's ``force = fn n + ft t`` (pydpm's convention, see :mod:`pydpm.io.xballs`);
* any :class:`pydpm.io.Snapshot`: :func:`evaluate_snapshot`;
* the command line ``pydpm cg`` (:func:`cg_main`)::

      pydpm cg INPUT [--coordinates Z] [--n 100] [--function lucy] [--width W]
                     [--min ...] [--max ...] [--tmin T] [--tmax T] [--average]
                     [--periodic xy] [--density RHO] [--fstat FILE] [--out FILE.stat]
                     [--hdf5 FILE.h5] [--fields NAME ...]

  ``INPUT`` is a pydpm trajectory (``.h5``/``.hdf5``) or a MercuryDPM ``.data`` file (its
  ``.fstat`` is found next to it unless ``--fstat`` names it). ``--width`` is the standard
  deviation for ``gaussian`` (cut off at 3 W) and the cutoff radius for ``lucy``,
  ``heaviside`` and ``linear`` (m). The domain is that of the first snapshot. Output: one block
  per snapshot, or the time average with ``--average``; ``--fields`` picks the fields
  written (default ``pydpm.cg.stat.DEFAULT_FIELDS``).

Particle-wall contacts (``j < 0``) are boundary contacts; particle pairs (``j >= 0``) contact
stress. Sign convention: compression positive.
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from ..errors import ConfigurationError
from .coordinates import COORDINATES, Grid
from .fields import CG, Fields
from .functions import Gaussian, Heaviside, Linear, Lucy
from .stat import DEFAULT_FIELDS, write_hdf5, write_stat
from .temporal import TimeAverage

__all__ = ["cg_main", "evaluate_mercury", "evaluate_snapshot", "evaluate_trajectory",
           "snapshot_arrays"]


def _split(contacts):
    """(pairs, walls) tuples for CG.evaluate from a ContactArrays (or None)."""
    if contacts is None or len(contacts) == 0:
        return None, None
    j = contacts.j
    pp = j >= 0
    pair = (contacts.i[pp], j[pp], contacts.force[pp], contacts.point[pp])
    wall = (contacts.i[~pp], contacts.force[~pp], contacts.point[~pp])
    return pair, wall


# a pair whose minimum-image branch vector is further than this fraction of its length from
# its contact geometry's (normal times centre distance) takes the latter
_BRANCH_TOL = 1e-4


def _le_branch(cg, x, pair, le):
    """The pairs with their branch vectors under Lees-Edwards (le: flow axis, gradient axis,
    offset): the minimum image, an image across the sheared face shifted along the flow."""
    fa, ga, off = le
    if not cg.periodic[ga]:
        return pair
    L = cg.grid.hi - cg.grid.lo
    r = x[pair[0]] - x[pair[1]]
    ng = np.round(r[:, ga] / L[ga])
    r[:, ga] -= ng * L[ga]
    r[:, fa] -= ng * off
    return pair + (cg._min_image(r),)


def _with_branch(cg, x, radius, contacts, pair):
    """The pairs with branch vectors where the snapshot's contact geometry says the minimum
    image is wrong: a pair across the sheared face of a Lees-Edwards run whose file did not
    record the offset (the image is shifted along the flow). The branch is normal (unit from j
    to i) times r_i + r_j - overlap; other pairs keep x_i - x_j (minimum image)."""
    if pair is None or not len(pair[0]):
        return pair
    pp = contacts.j >= 0
    nrm, ov = contacts.normal[pp], contacts.overlap[pp]
    i, j = pair[0], pair[1]
    r = cg._min_image(x[i] - x[j])
    if not np.any(nrm):
        return pair
    geo = nrm * (radius[i] + radius[j] - ov)[:, None]
    far = np.linalg.norm(r - geo, axis=1) > _BRANCH_TOL * np.linalg.norm(geo, axis=1)
    far &= np.linalg.norm(nrm, axis=1) > 0.5
    if not far.any():
        return pair
    r[far] = geo[far]
    return pair + (r,)


def _masses(parts, dim, density):
    m = np.asarray(parts.mass, dtype=float)
    if density is None:
        if len(m) and not np.any(m > 0):
            raise ConfigurationError(
                "density: these particles have no masses (a .data file): give the particle "
                "density in kg/m^3 (one value or one per species)")
        return m
    r = parts.radius
    vol = 4.0 / 3.0 * np.pi * r ** 3 if dim == 3 else np.pi * r ** 2
    if np.ndim(density) == 0:
        rho = float(density)
        if not (rho > 0 and math.isfinite(rho)):
            raise ConfigurationError(f"density must be positive (kg/m^3), got {density!r}")
        return rho * vol
    if isinstance(density, dict):
        table = density
    else:
        table = dict(enumerate(density))
    sp = np.asarray(parts.species)
    missing = sorted(set(sp.tolist()) - set(table))
    if missing:
        raise ConfigurationError(f"density: no value for species {missing}")
    return np.array([table[s] for s in sp.tolist()], dtype=float) * vol


def snapshot_arrays(snapshot, contacts=None, density=None):
    """Arguments of :meth:`CG.evaluate` from a Snapshot: (x, v, m, a, species, pairs, walls).

    ``contacts`` overrides the snapshot's contacts (e.g. a ``.fstat`` frame's).
    """
    p = snapshot.particles
    m = _masses(p, snapshot.dim, density)
    pair, wall = _split(snapshot.contacts if contacts is None else contacts)
    return p.position, p.velocity, m, p.radius, p.species, pair, wall


def evaluate_snapshot(cg: CG, snapshot, contacts=None, density=None, mask=None) -> Fields:
    """Coarse-grain one :class:`pydpm.io.Snapshot` with the CG object ``cg``."""
    x, v, m, a, sp, pair, wall = snapshot_arrays(snapshot, contacts, density)
    c = snapshot.contacts if contacts is None else contacts
    le = getattr(snapshot, "lees_edwards", None)
    if le is not None and pair is not None and len(pair[0]):
        pair = _le_branch(cg, x, pair, le)
    elif c is not None and len(c):
        pair = _with_branch(cg, x, a, c, pair)
    return cg.evaluate(x, v, m, a, species=sp, contacts=pair, walls=wall, mask=mask,
                       time=snapshot.time, lees_edwards=le)


def _finish(results, average, tmin, tmax):
    if not average:
        return results
    avg = TimeAverage(tmin, tmax)
    for f in results:
        avg.add(f)
    return avg.result


def _in_window(t, tmin, tmax):
    return tmin <= t <= tmax


def evaluate_trajectory(cg: CG, trajectory, tmin=-math.inf, tmax=math.inf, average=False,
                        density=None, mask=None):
    """Coarse-grain the snapshots of an HDF5 trajectory with ``tmin <= time <= tmax``.

    ``trajectory`` is a path or an open :class:`pydpm.io.Trajectory`. Returns a list of Fields,
    or their time average (one Fields) with ``average=True``. Snapshots are read one at a time.
    """
    from ..io import Trajectory
    own = not isinstance(trajectory, Trajectory)
    traj = Trajectory(trajectory) if own else trajectory
    try:
        out = [evaluate_snapshot(cg, traj[k], density=density, mask=mask)
               for k in range(len(traj)) if _in_window(traj.times[k], tmin, tmax)]
    finally:
        if own:
            traj.close()
    if not out:
        raise ConfigurationError(f"no snapshot with {tmin} <= time <= {tmax}")
    return _finish(out, average, tmin, tmax)


def _pair_fstat(frames, time):
    if not frames:
        return None
    ts = np.array([f.time for f in frames])
    k = int(np.argmin(np.abs(ts - time)))
    if abs(ts[k] - time) <= 1e-9 * max(1.0, abs(time)):
        return frames[k].contacts
    return None


def evaluate_mercury(cg: CG, data, fstat=None, density=None, tmin=-math.inf, tmax=math.inf,
                     average=False, mask=None, require_contacts=None):
    """Coarse-grain MercuryDPM ``.data`` snapshots (and the ``.fstat`` contacts of the same
    times).

    Parameters
    ----------
    data : path or list of paths (numbered files)
    fstat : path or list of paths, optional
        Without it, the fields have no contact or boundary stress.
    density : float, sequence or dict
        Particle density (kg/m^3), per species index for a sequence or dict. Required.
    require_contacts : bool, optional
        Raise if a snapshot has no ``.fstat`` frame of its time (default: when ``fstat`` is
        given).
    """
    from ..io import read_data, read_fstat
    if density is None:
        raise ConfigurationError("density: .data files hold no masses; give the particle "
                                 "density (kg/m^3)")
    snaps = [s for s in read_data(data) if _in_window(s.time, tmin, tmax)]
    if not snaps:
        raise ConfigurationError(f"no snapshot with {tmin} <= time <= {tmax} in {data}")
    frames = read_fstat(fstat) if fstat is not None else []
    need = (fstat is not None) if require_contacts is None else require_contacts
    out = []
    for s in snaps:
        c = _pair_fstat(frames, s.time)
        if c is None and need:
            raise ConfigurationError(f"{fstat}: no contact frame at t = {s.time!r}")
        from ..io import ContactArrays
        out.append(evaluate_snapshot(cg, s, contacts=c if c is not None else ContactArrays(),
                                     density=density, mask=mask))
    return _finish(out, average, tmin, tmax)


# ----------------------------------------------------------------------------- command line
FUNCTIONS = {"lucy": Lucy, "gaussian": Gaussian, "heaviside": Heaviside, "linear": Linear}


def _parser():
    ap = argparse.ArgumentParser(
        prog="pydpm cg", description="Coarse-grain saved particle output (pydpm HDF5 "
        "trajectory or MercuryDPM .data/.fstat) into continuum fields (.stat text, HDF5).")
    ap.add_argument("input", help="trajectory .h5/.hdf5 or MercuryDPM .data file")
    ap.add_argument("--coordinates", default="Z", choices=list(COORDINATES),
                    help="resolved directions (default Z)")
    ap.add_argument("--n", type=int, nargs="+", default=[100],
                    help="grid points per resolved direction (default 100)")
    ap.add_argument("--function", default="lucy", choices=sorted(FUNCTIONS))
    ap.add_argument("--width", type=float, default=None,
                    help="m: Gaussian standard deviation, or cutoff of lucy/heaviside/linear "
                         "(default: 2 x the largest radius)")
    ap.add_argument("--min", type=float, nargs="+", default=None,
                    help="grid lower bounds per resolved direction (m; default the domain)")
    ap.add_argument("--max", type=float, nargs="+", default=None,
                    help="grid upper bounds per resolved direction (m)")
    ap.add_argument("--tmin", type=float, default=-math.inf)
    ap.add_argument("--tmax", type=float, default=math.inf)
    ap.add_argument("--average", action="store_true", help="write the time average only")
    ap.add_argument("--periodic", default="", help="periodic axes, e.g. 'xy'")
    ap.add_argument("--density", type=float, nargs="+", default=None,
                    help="particle density (kg/m^3; one per species) for .data input")
    ap.add_argument("--fstat", default=None, help=".fstat file (default: next to the .data)")
    ap.add_argument("--out", default=None, help="output .stat file (default INPUT.stat)")
    ap.add_argument("--hdf5", default=None, help="also write the fields to this HDF5 file")
    ap.add_argument("--fields", nargs="+", default=None, metavar="NAME",
                    help="fields to write (default: " + " ".join(DEFAULT_FIELDS) + ")")
    ap.add_argument("--quiet", action="store_true")
    return ap


def _first_snapshot_info(path, kind):
    if kind == "h5":
        from ..io import Trajectory
        with Trajectory(path) as t:
            if not len(t):
                raise ConfigurationError(f"{path}: the trajectory has no snapshots")
            s = t[0]
    else:
        from ..io import read_data
        snaps = read_data(path)
        if not snaps:
            raise ConfigurationError(f"{path}: no snapshot")
        s = snaps[0]
    return s.domain_lo, s.domain_hi, float(s.particles.radius.max()), s.dim


def cg_main(argv=None) -> int:
    """``pydpm cg``: see the module docstring. Returns the exit status (0 ok, 2 usage or
    input error)."""
    ap = _parser()
    try:
        args = ap.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    try:
        path = Path(args.input)
        if not path.exists():
            raise ConfigurationError(f"{path}: no such file")
        kind = "h5" if path.suffix in (".h5", ".hdf5") else "data"
        lo, hi, rmax, dim = _first_snapshot_info(path, kind)
        if dim == 2:
            lo, hi = lo.copy(), hi.copy()
            if hi[2] <= lo[2]:
                lo[2], hi[2] = -0.5, 0.5        # 2D files: unit thickness
        width = args.width if args.width is not None else 2.0 * rmax
        f = FUNCTIONS[args.function](width)
        d = len(COORDINATES[args.coordinates])
        from .runtime import check_fields
        names = DEFAULT_FIELDS if args.fields is None else check_fields(args.fields,
                                                                        option="--fields")
        n = args.n if len(args.n) != 1 else args.n * max(d, 1)
        grid = Grid(args.coordinates, domain=(lo, hi), n=n if d else 1,
                    min=args.min, max=args.max)
        bad = set(args.periodic.lower()) - set("xyz")
        if bad:
            raise ConfigurationError(f"--periodic takes letters x, y, z, got {args.periodic!r}")
        per = tuple(a in args.periodic.lower() for a in "xyz")
        cg = CG(grid, f, periodic=per)
        if kind == "h5":
            dens = None if args.density is None else (
                args.density[0] if len(args.density) == 1 else list(args.density))
            res = evaluate_trajectory(cg, path, args.tmin, args.tmax, args.average, dens)
        else:
            fstat = args.fstat
            if fstat is None and path.with_suffix(".fstat").exists():
                fstat = path.with_suffix(".fstat")
            if args.density is None:
                raise ConfigurationError("--density: .data files hold no masses; give the "
                                         "particle density (kg/m^3)")
            dens = args.density[0] if len(args.density) == 1 else list(args.density)
            res = evaluate_mercury(cg, path, fstat, dens, args.tmin, args.tmax, args.average)
        out = args.out or str(path.with_suffix(".stat"))
        write_stat(out, res, names)
        if args.hdf5:
            write_hdf5(args.hdf5, res, None if args.fields is None else names)
        if not args.quiet:
            k = 1 if args.average else len(res)
            print(f"pydpm cg: {k} snapshot(s) on {grid!r} with {f!r} -> {out}")
        return 0
    except (ConfigurationError, OSError, ValueError) as exc:
        print(f"pydpm cg: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(cg_main(sys.argv[1:]))
