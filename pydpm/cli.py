"""The ``pydpm`` command (also ``python -m pydpm``).

::

    pydpm run DRIVER.py [args ...]          run a driver script (like ``python DRIVER.py``)
    pydpm restart FILE (--time T | --steps N) [--set KEY=VALUE ...]
                                            continue a run from a restart file, with changes
    pydpm info FILE                         what a restart, .h5, .data, .fstat, .ene, .vtu/.vtp
                                            or .pvd file holds
    pydpm demo [NAME] [--smoke] [args ...]  run demos/dNN_NAME.py (no NAME: list the demos)
    pydpm convert FILE.data [--fstat FILE.fstat] --to vtk|hdf5 OUT
                                            MercuryDPM output to ParaView or HDF5

``--set`` keys (validated by the same rules as the Python API, see
:func:`pydpm.io.restart.apply_overrides`): ``dt`` (s), ``gravity`` (``gx,gy,gz``),
``max_overlap``, ``skin`` (m), ``name``, ``detection`` (``HGrid``, ``LinkedCell`` or
``BruteForce``, default settings) and ``species.A.B.PARAMETER`` for any parameter of the
pair's law parts (``SpeciesMatrix.update``), plus ``species.A.B.restitution``: for a linear
(``LinearViscoelastic``) pair, stiffness and dissipation are recomputed with
``LinearViscoelastic.from_collision`` keeping the pair's current collision time, with the mass of
the lightest particle of each species as reference (reduced mass ``ma mb/(ma + mb)``; a species
without particles, such as a wall's, counts as infinitely heavy). Values are parsed strictly,
never evaluated: numbers (``1e-5``, ``3``, ``inf``), comma lists of numbers (``0,0,-9.81``),
booleans (``true``/``false``) and plain strings.

Exit status: 0 on success, 2 for a usage or configuration error (the message names the problem),
1 if the run itself failed (SimulationError), 130 when interrupted.
"""
from __future__ import annotations

import argparse
import re
import runpy
import sys
from pathlib import Path

__all__ = ["main", "parse_value", "parse_settings"]

_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")
_INT = re.compile(r"[+-]?\d+")
_SPECIAL = {"inf": float("inf"), "+inf": float("inf"), "-inf": float("-inf")}
TOP_KEYS = {"dt": "number", "gravity": "vector", "max_overlap": "number", "skin": "number",
            "name": "string", "detection": "string"}


class CLIError(Exception):
    """A usage error of the command line (exit status 2)."""


def _number(text):
    t = text.strip()
    if t.lower() in _SPECIAL:
        return _SPECIAL[t.lower()]
    if _INT.fullmatch(t):
        return int(t)
    if _NUMBER.fullmatch(t):
        return float(t)
    return None


def parse_value(text: str):
    """A ``--set`` value: bool (true/false), int, float, list of numbers (comma separated) or
    string. Nothing is evaluated."""
    t = text.strip()
    if t == "":
        raise CLIError("empty value")
    if t.lower() in ("true", "false"):
        return t.lower() == "true"
    if "," in t:
        items = [x.strip() for x in t.split(",")]
        vals = [_number(x) for x in items]
        if any(v is None for v in vals):
            bad = items[[v is None for v in vals].index(True)]
            raise CLIError(f"comma lists must be numbers, {bad!r} is not a number")
        return [float(v) for v in vals]
    v = _number(t)
    return t if v is None else v


def _valid_keys_text(species_names=None):
    sp = "species.<A>.<B>.<parameter>"
    if species_names:
        sp += f" (species: {', '.join(species_names)})"
    return ", ".join(list(TOP_KEYS) + [sp])


def parse_settings(items, species_names=None) -> dict:
    """``["key=value", ...]`` to ``load_restart`` overrides; CLIError for bad keys, values or
    types (the message lists the valid keys)."""
    out = {}
    species = {}
    for item in items:
        if "=" not in item:
            raise CLIError(f"--set {item!r}: expected KEY=VALUE")
        key, _, text = item.partition("=")
        key = key.strip()
        try:
            value = parse_value(text)
        except CLIError as err:
            raise CLIError(f"--set {key}: {err}") from None
        if key in TOP_KEYS:
            kind = TOP_KEYS[key]
            if kind == "number":
                if isinstance(value, bool) or not isinstance(value, (int, float)):
                    raise CLIError(f"--set {key}={text}: expected a number, got {value!r}")
                value = float(value)
            elif kind == "vector":
                if not (isinstance(value, list) and len(value) == 3):
                    raise CLIError(f"--set {key}={text}: expected three comma-separated "
                                   f"numbers such as 0,0,-9.81")
            else:
                value = text.strip()
            out[key] = value
        elif key.startswith("species."):
            parts = key.split(".")
            if len(parts) != 4 or not all(parts[1:]):
                raise CLIError(f"--set {key}: species keys are species.<A>.<B>.<parameter>")
            _, a, b, param = parts
            if species_names is not None:
                for s in (a, b):
                    if s not in species_names:
                        raise CLIError(f"--set {key}: unknown species {s!r}; the file has "
                                       f"{', '.join(species_names)}")
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise CLIError(f"--set {key}={text}: a pair parameter must be a number, got "
                               f"{value!r}")
            species.setdefault((a, b), {})[param] = float(value)
        else:
            raise CLIError(f"--set {key}: unknown key; valid keys are "
                           f"{_valid_keys_text(species_names)}")
    if species:
        out["species"] = species
    return out


# ----------------------------------------------------------------------------- commands

def _run_script(path: Path, argv):
    path = Path(path)
    if not path.is_file():
        raise CLIError(f"{path}: no such driver script")
    old_argv, old_path = sys.argv, list(sys.path)
    sys.argv = [str(path)] + list(argv)
    sys.path.insert(0, str(path.resolve().parent))
    try:
        runpy.run_path(str(path), run_name="__main__")
    finally:
        sys.argv = old_argv
        sys.path[:] = old_path
    return 0


def cmd_run(args):
    return _run_script(Path(args.driver), args.args)


def cmd_restart(args):
    from .io.restart import _read, load_restart
    if (args.time is None) == (args.steps is None):
        raise CLIError("give exactly one of --time T or --steps N")
    names = [s["name"] for s in _read(args.file)["species"]["species"]]
    overrides = parse_settings(args.set or [], names)
    import warnings

    from .errors import PydpmWarning
    from .io.restart import Restart
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", PydpmWarning)
        sim = load_restart(args.file, **overrides)
    for w in caught:
        if issubclass(w.category, PydpmWarning):
            print(f"pydpm restart: warning: {w.message}", file=sys.stderr)
    if not any(isinstance(w, Restart) for w in sim.writers) and not args.quiet:
        print("pydpm restart: note: the run has no Restart writer, no new restart point will "
              "be written", file=sys.stderr)
    t0, s0 = sim.time, sim.step
    if args.time is not None:
        sim.run(time=args.time, progress=False if args.quiet else None)
    else:
        sim.run(steps=args.steps, progress=False if args.quiet else None)
    for w in sim.writers:
        if hasattr(w, "close"):
            w.close()
    if not args.quiet:
        print(f"continued {args.file}: t = {t0:.9g} s (step {s0}) -> t = {sim.time:.9g} s "
              f"(step {sim.step}), {sim.particles.n} particles")
    return 0


def _print(d: dict):
    for k, v in d.items():
        print(f"{k:24s} {v}")


def _species_counts(sp):
    import numpy as np
    u, c = np.unique(sp, return_counts=True)
    return {int(a): int(b) for a, b in zip(u, c)}


def info(path) -> dict:
    """A summary of what ``path`` holds (restart, HDF5 trajectory, .data, .fstat, .ene, VTK)."""
    import numpy as np
    path = Path(path)
    if not path.exists():
        raise CLIError(f"{path}: no such file")
    suffix = path.suffix
    if suffix in (".restart", ".h5", ".hdf5"):
        import h5py
        try:
            with h5py.File(path, "r") as f:
                fmt = f.attrs.get("format")
        except OSError:
            fmt = None
        fmt = fmt.decode() if isinstance(fmt, bytes) else fmt
        if fmt == "pydpm-trajectory":
            from .io.hdf5 import Trajectory
            with Trajectory(path) as t:
                first, last = (t[0], t[len(t) - 1]) if len(t) else (None, None)
                out = {"file": str(path), "type": "pydpm HDF5 trajectory",
                       "snapshots": len(t),
                       "time range": f"{t.times.min():.9g} .. {t.times.max():.9g} s"
                       if len(t) else "-",
                       "steps": f"{t.steps.min()} .. {t.steps.max()}" if len(t) else "-"}
                if first is not None:
                    out.update({"dim": last.dim, "particles (first, last)":
                                f"{first.n}, {last.n}",
                                "contacts (last)": len(last.contacts),
                                "species (index: count)": _species_counts(
                                    last.particles.species),
                                "walls": [w.name for w in last.walls]})
            return out
        from .io.restart import read_restart_info
        d = read_restart_info(path)
        return {"file": str(path), "type": "pydpm restart file", **d}
    if suffix == ".pvd":
        from .io.vtk import read_pvd, read_vtk
        e = read_pvd(path)
        out = {"file": str(path), "type": "ParaView collection (.pvd)", "datasets": len(e)}
        if e:
            times = [t for t, _ in e]
            out["time range"] = f"{min(times):.9g} .. {max(times):.9g} s"
            last = e[-1][1]
            if last.exists():
                d = read_vtk(last)
                out["points (last)"] = len(d["points"])
                out["point data"] = sorted(d["point_data"])
        return out
    if suffix in (".vtu", ".vtp"):
        from .io.vtk import read_vtk
        d = read_vtk(path)
        out = {"file": str(path), "type": f"VTK XML ({suffix})", "points": len(d["points"]),
               "cells": len(d["offsets"]), "point data": sorted(d["point_data"]),
               "cell data": sorted(d["cell_data"])}
        if "Species" in d["point_data"] or "species" in d["point_data"]:
            out["species (index: count)"] = _species_counts(
                d["point_data"].get("Species", d["point_data"].get("species")))
        return out
    name = path.name
    if suffix == ".data" or re.search(r"\.data\.\d+$", name):
        from .io.xballs import read_data
        snaps = read_data(path)
        out = {"file": str(path), "type": "MercuryDPM .data (xballs)", "snapshots": len(snaps)}
        if snaps:
            out.update({"dim": snaps[-1].dim,
                        "time range": f"{snaps[0].time:.9g} .. {snaps[-1].time:.9g} s",
                        "particles (first, last)": f"{snaps[0].n}, {snaps[-1].n}",
                        "species (info: count)": _species_counts(snaps[-1].particles.species),
                        "domain": f"{snaps[-1].domain_lo.tolist()} .. "
                                  f"{snaps[-1].domain_hi.tolist()}"})
        return out
    if suffix == ".fstat":
        from .io.xballs import read_fstat
        fr = read_fstat(path)
        out = {"file": str(path), "type": "MercuryDPM .fstat (contacts)", "snapshots": len(fr)}
        if fr:
            nc = [len(f.contacts) for f in fr]
            walls = int(sum(np.sum(f.contacts.j < 0) for f in fr))
            out.update({"time range": f"{fr[0].time:.9g} .. {fr[-1].time:.9g} s",
                        "contacts (first, last)": f"{nc[0]}, {nc[-1]}",
                        "wall contacts (all)": walls})
        return out
    if suffix == ".ene":
        from .io.xballs import read_ene
        e = read_ene(path)
        t = e["time"]
        return {"file": str(path), "type": "MercuryDPM .ene (energies)", "rows": len(t),
                "time range": f"{t.min():.9g} .. {t.max():.9g} s" if len(t) else "-",
                "columns": list(e)}
    raise CLIError(f"{path}: unknown file type {suffix!r} (restart/.h5, .data, .fstat, .ene, "
                   f".vtu, .vtp, .pvd)")


def cmd_info(args):
    _print(info(args.file))
    return 0


def demos_dir() -> Path:
    return Path(__file__).resolve().parent.parent / "demos"


def list_demos():
    d = demos_dir()
    if not d.is_dir():
        raise CLIError(f"no demos folder at {d} (demos ship with the source tree)")
    out = []
    for p in sorted(d.glob("d[0-9]*_*.py")):
        m = re.fullmatch(r"d(\d+)_(.+)\.py", p.name)
        if m:
            doc = ""
            for line in p.read_text().splitlines():
                line = line.strip().strip('"').strip()
                if line:
                    doc = line
                    break
            out.append((m.group(2), p, doc))
    return out


def cmd_demo(args):
    demos = list_demos()
    if not args.name:
        for name, p, doc in demos:
            print(f"{name:28s} {p.name:34s} {doc}")
        return 0
    key = args.name[:-3] if args.name.endswith(".py") else args.name
    hits = [(n, p) for n, p, _ in demos
            if key in (n, p.stem, p.stem.split("_", 1)[0], p.stem.split("_", 1)[0][1:])]
    if not hits:
        raise CLIError(f"demo {args.name!r}: unknown; available: "
                       f"{', '.join(n for n, _, _ in demos)}")
    extra = list(args.args)
    if args.smoke:
        extra = ["--smoke"] + extra
    d = demos_dir()
    old = list(sys.path)
    sys.path.insert(0, str(d.parent))   # for "from demos._common import ..."
    try:
        return _run_script(hits[0][1], extra)
    finally:
        sys.path[:] = old


def convert(data, out, to, fstat=None) -> int:
    """MercuryDPM ``.data`` (+ ``.fstat``) to a VTK collection or an HDF5 trajectory; returns
    the number of snapshots written."""
    from .io.snapshot import Snapshot
    from .io.xballs import read_data, read_fstat
    snaps = read_data(data)
    frames = read_fstat(fstat) if fstat else []
    by_time = {}
    for fr in frames:
        by_time.setdefault(fr.time, fr)
    if fstat and len(frames) != len(snaps) and not all(s.time in by_time for s in snaps):
        raise CLIError(f"{fstat}: {len(frames)} snapshots whose times do not match the "
                       f"{len(snaps)} snapshots of {data}")
    if to == "vtk":
        from .io.vtk import VTK
        w = VTK(out, contacts=bool(fstat), walls=False)
    elif to == "hdf5":
        from .io.hdf5 import HDF5
        w = HDF5(out, contacts=bool(fstat), walls=False)
    else:
        raise CLIError(f"--to {to!r}: expected vtk or hdf5")
    with w:
        for k, s in enumerate(snaps):
            if fstat:
                fr = by_time.get(s.time, frames[k] if k < len(frames) else None)
                if fr is not None:
                    s = Snapshot(s.time, s.step, s.dim, s.domain_lo, s.domain_hi, s.gravity,
                                 s.particles, fr.contacts)
            w.write(s)
    return len(snaps)


def cmd_convert(args):
    n = convert(args.file, args.out, args.to, args.fstat)
    print(f"wrote {n} snapshots to {args.out} ({args.to})")
    return 0


# ----------------------------------------------------------------------------- main

def _parser():
    ap = argparse.ArgumentParser(prog="pydpm", description="pydpm: DEM simulations of "
                                 "granular materials (MercuryDPM style)")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    p = sub.add_parser("run", help="run a driver script (like python DRIVER.py)")
    p.add_argument("driver")
    p.add_argument("args", nargs=argparse.REMAINDER)
    p.set_defaults(fn=cmd_run)
    p = sub.add_parser("restart", help="continue a run from a restart file")
    p.add_argument("file")
    p.add_argument("--time", type=float, help="simulated time to run on (s)")
    p.add_argument("--steps", type=int, help="steps to run on")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="change a setting: " + _valid_keys_text())
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(fn=cmd_restart)
    p = sub.add_parser("info", help="what a restart/.h5/.data/.fstat/.ene/.vtu/.pvd file holds")
    p.add_argument("file")
    p.set_defaults(fn=cmd_info)
    p = sub.add_parser("demo", help="run a demo (no name: list them)")
    p.add_argument("name", nargs="?")
    p.add_argument("--smoke", action="store_true", help="tiny run")
    p.add_argument("args", nargs=argparse.REMAINDER)
    p.set_defaults(fn=cmd_demo)
    p = sub.add_parser("convert", help="MercuryDPM .data (+ .fstat) to VTK or HDF5")
    p.add_argument("file")
    p.add_argument("--fstat")
    p.add_argument("--to", required=True, choices=("vtk", "hdf5"))
    p.add_argument("out")
    p.set_defaults(fn=cmd_convert)
    p = sub.add_parser("cg", add_help=False,
                       help="coarse-grain a trajectory (.h5) or .data/.fstat (see pydpm cg -h)")
    p.add_argument("args", nargs=argparse.REMAINDER)
    p.set_defaults(fn=cmd_cg)
    return ap


def cmd_cg(args) -> int:
    from .cg.post import cg_main
    return cg_main(args.args)


def main(argv=None) -> int:
    """Entry point of the ``pydpm`` command; returns the exit status."""
    from .errors import ConfigurationError, RestartError, SimulationError
    from .io.snapshot import FileFormatError
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["cg"]:
        # the coarse-graining command has its own parser (pydpm.cg.post.cg_main)
        from .cg.post import cg_main
        return cg_main(argv[1:])
    ap = _parser()
    args = ap.parse_args(argv)
    if args.command in ("run", "demo"):
        # the user's own code: its errors and tracebacks are its own (like python DRIVER.py)
        try:
            return int(args.fn(args) or 0)
        except CLIError as err:
            print(f"pydpm {args.command}: error: {err}", file=sys.stderr)
            return 2
    try:
        return int(args.fn(args) or 0)
    except (CLIError, ConfigurationError, RestartError, FileFormatError) as err:
        print(f"pydpm {args.command}: error: {err}", file=sys.stderr)
        return 2
    except SimulationError as err:
        print(f"pydpm {args.command}: simulation failed: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"pydpm {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
