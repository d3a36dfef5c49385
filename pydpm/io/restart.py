"""Restart files: the complete state of a Simulation in one HDF5 file, and continuing from it.

A run continued from a restart file matches the uninterrupted run bit for bit: positions,
velocities, forces, contact history, time and step, and the output files (writers continue
appending where the restart point was taken).

Layout of a restart file (format ``pydpm-restart``, version 1; plain h5py, no pickles; nothing
in it is executed on load: objects are rebuilt from ``pydpm`` classes and plain arguments)::

    /                 attrs: format, format_version, created_by, complete (written last)
    /simulation       attrs: time, step, dt, dt_user, gravity, dim, domain_lo, domain_hi,
                      has_domain, periodic, skin, skin_user, max_overlap, seed, name, rng (JSON
                      of sim.rng.bit_generator.state), predict, rebuilds, needs_rebuild,
                      forces_valid, mid_step, wall_disp, n_callbacks
    /species          attr config: JSON of SpeciesMatrix.to_config() (species, pairs, parts)
    /detection        attr config: JSON {"class", "kwargs"} (HGrid / LinkedCell / BruteForce)
    /particles/<buf>  every particle buffer [:n] (position, velocity, angular_velocity, force,
                      torque, reference, radius, interaction_radius, mass, inv_mass, inertia,
                      inv_inertia, species, id, fixed); attrs n, next_id
    /walls            attr config: JSON list of wall init_config() plus motion kind;
                      datasets position, rotation, velocity, angular_velocity, origin, motion,
                      force, torque (the engine's wall_views()), reference_position,
                      reference_rotation (engine.reference())
    /contacts/<key>   engine.history(): candidate pairs (keys, i, j, image, history) and wall
                      candidates (keys, particle, wall, sub-element, history)
    /writers          attr config: JSON list of {config, state, trigger} per writer
    /boundaries       attr config: JSON list of {config, state} per boundary

Restart points are written atomically (a temporary file in the same folder, then
``os.replace``): by a :class:`Restart` writer on its trigger, at the end of every ``run`` and
when a run is interrupted (Ctrl-C, SIGTERM, an error), so an interrupted run loses nothing.

Not stored (cannot be, they are code): callbacks added with ``sim.every`` and writers or
boundaries that are not pydpm classes; ``load_restart`` warns about them, add them again.
"""
from __future__ import annotations

import copy
import json
import math
import os
import tempfile
import warnings
import weakref
from pathlib import Path

import h5py
import numpy as np

from .. import __version__
from .._record import RecordsInit, build, plain, wall_references
from ..errors import ConfigurationError, PydpmWarning, RestartError, UnstableTimeStepWarning
from .snapshot import Writer

__all__ = ["Restart", "save_restart", "load_restart", "read_restart_info", "load_data_into",
           "apply_overrides", "FORMAT_NAME", "FORMAT_VERSION", "restart_path"]

FORMAT_NAME = "pydpm-restart"
FORMAT_VERSION = 2
# version 2: the wall motion row is (A d (3), f, phase, pivot offset (3)); version 1 stored
# (A, f, phase, d (3), -, -) and is converted on reading

_PARTICLE_BUFFERS = ("position", "velocity", "angular_velocity", "force", "torque", "reference",
                     "radius", "interaction_radius", "mass", "inv_mass", "inertia",
                     "inv_inertia", "species", "id", "fixed")
_WALL_VIEWS = ("position", "rotation", "velocity", "angular_velocity", "origin", "motion",
               "force", "torque")
_HISTORY_KEYS = ("pair_key", "pair_i", "pair_j", "pair_image", "pair_history", "wall_key",
                 "wall_particle", "wall_index", "wall_sub", "wall_history")
_DETECTORS = ("HGrid", "LinkedCell", "BruteForce")
_ENGINE_LE = ("le_on", "le_f", "le_g", "le_U", "le_offset", "le_offset_ref")
_HGRID_ATTRS = ("levels", "cell_sizes", "spacing", "search", "max_levels", "cell_ratio")


def restart_path(name) -> Path:
    """``name.restart`` unless ``name`` ends in ``.restart``, ``.h5`` or ``.hdf5`` already."""
    p = Path(name)
    return p if p.suffix in (".restart", ".h5", ".hdf5") else Path(f"{name}.restart")


# ============================================================================ the writer

class Restart(Writer):
    """Writer of restart files (``name.restart``, HDF5); see the module docstring.

    Parameters
    ----------
    name : str or path
        Output prefix (``name.restart``) or a path ending in ``.restart``/``.h5``.
    every : float, optional
        Simulated time between restart points [s].
    every_steps : int, optional
        Steps between restart points.

    Besides its trigger, the writer saves at the end of every ``Simulation.run`` and when a run
    is interrupted (Ctrl-C, SIGTERM: the step in progress is completed and the writers due at
    it are written first, so that the restart point is a clean step boundary). The file is
    replaced atomically each time. Put it last in ``sim.writers`` (it moves itself there on its
    first save), so that the other writers of the same step are written before it.
    """

    needs_simulation = True
    needs_contacts = False

    def __init__(self, name, *, every=None, every_steps=None):
        super().__init__(name, every=every, every_steps=every_steps)
        self.path = restart_path(self.name)
        self.count = 0
        self._sim_ref = None

    def _attach(self, sim):
        self._sim_ref = weakref.ref(sim)

    def _simulation(self):
        return None if self._sim_ref is None else self._sim_ref()

    def write_simulation(self, sim) -> None:
        """Write a restart point of ``sim`` (called by the Simulation on the trigger)."""
        self._attach(sim)
        ws = sim.writers
        if ws and ws[-1] is not self and self in ws:
            # later writers of this step must be written before the restart point
            ws.remove(self)
            ws.append(self)
        save_restart(sim, self.path)
        self._last_time, self._last_step = sim.time, sim.step
        self.count += 1

    def write(self, snapshot) -> None:
        """Restart points need the whole simulation (``write_simulation``); a bare snapshot
        (the Simulation's final output after a blow-up) is not a restart point: ignored."""

    def end_of_run(self, sim) -> None:
        """End of a run: write the final restart point (unless written at this state)."""
        self._attach(sim)
        par = getattr(sim, "parallel", None)
        # the same decision on every MPI rank (their own version counters differ)
        version = par.allreduce(sim.particles._version) if par is not None and par.active \
            else sim.particles._version
        if sim.engine.error or self.__dict__.get("_saved_at") == (sim.step, sim.time, version):
            return
        save_restart(sim, self.path)
        self._last_time, self._last_step = sim.time, sim.step
        self._saved_at = (sim.step, sim.time, version)

    def flush(self) -> None:
        """Called at the end of a run: write the final restart point of the simulation this
        writer saved before (see ``end_of_run``)."""
        sim = self._simulation()
        if sim is not None:
            self.end_of_run(sim)

    def on_interrupt(self, sim) -> None:
        """The run was interrupted: complete the step in progress and the outputs due at it,
        then write the restart point (nothing is written after a blow-up: the last restart
        point is kept)."""
        self._attach(sim)
        if sim.engine.error:
            return
        finish_pending(sim)
        save_restart(sim, self.path)
        self._last_time, self._last_step = sim.time, sim.step

    def _state(self) -> dict:
        return {"count": self.count}

    def _set_state(self, st) -> None:
        self.count = int(st.get("count", 0))


def finish_pending(sim) -> None:
    """Bring an interrupted simulation to a clean step boundary: complete a step that was
    interrupted during its candidate-list rebuild, and write the outputs due at the current
    step that were not (or only partly) written."""
    e = sim.engine
    if e.mid_step and not e.error:
        # interrupted inside the rebuild that follows a drift: redo it and finish the step
        e.rebuild()
        e.run(1, record=True)
        sim._sync_walls_from_engine()
    if e.error:
        return
    snap = None
    for w in list(sim.writers):
        if isinstance(w, Restart):
            continue
        trig = getattr(w, "_pydpm_trigger", None)
        if trig is None:
            continue
        st = w.state() if hasattr(w, "state") else {}
        inflight = w.__dict__.get("_inflight") is not None
        if not inflight and st.get("last_step") == e.step and trig._fired_step != e.step:
            trig.fired(e.step, e.time)     # written, the trigger was not told
            continue
        if sim._steps_until(w) != 0:
            continue
        if inflight:
            w.set_state(st)                 # roll back the partial write
        if getattr(w, "needs_simulation", False):
            w.write_simulation(sim)
        else:
            if snap is None:
                snap = sim.snapshot(contacts=True)
            w.write(snap)
        trig.fired(e.step, e.time)


# ============================================================================ saving

def _json(obj) -> str:
    return json.dumps(obj, allow_nan=True)


def _unjson(text, what):
    try:
        if isinstance(text, bytes):
            text = text.decode()
        return json.loads(text)
    except (TypeError, ValueError) as err:
        raise RestartError(f"restart file: {what} is not valid JSON ({err})") from None


def _detector_config(det) -> dict:
    from .. import detection
    if isinstance(det, RecordsInit):
        return det.init_config()
    name = type(det).__name__
    if name not in _DETECTORS or getattr(detection, name) is not type(det):
        raise RestartError(f"detection: cannot store a detector of type {type(det).__name__} "
                           f"(only {', '.join(_DETECTORS)})")
    kwargs = {}
    if name == "HGrid":
        kwargs = {k: plain(getattr(det, k)) for k in _HGRID_ATTRS}
    return {"class": f"pydpm.detection.{name}", "args": [], "kwargs": kwargs}


def _object_entry(obj, what) -> dict:
    """{"config", "state"} of a writer/boundary, or {"skipped": class} if it cannot be stored."""
    cls = f"{type(obj).__module__}.{type(obj).__qualname__}"
    if not isinstance(obj, RecordsInit) or not type(obj).__module__.startswith("pydpm."):
        return {"skipped": cls}
    try:
        entry = {"config": obj.init_config()}
        if hasattr(obj, "state"):
            entry["state"] = plain(obj.state())
    except RestartError:
        # arguments that are code (a velocity function, ...) cannot be stored as data
        return {"skipped": cls}
    return entry


def _trigger_state(sim, w, st) -> dict | None:
    trig = getattr(w, "_pydpm_trigger", None)
    if trig is None:
        return None
    if st is not None and w.__dict__.get("_inflight") is None and \
            st.get("last_step") == sim.step and trig._fired_step != sim.step:
        # written at this step, but the trigger was not told yet (interrupted in between)
        trig = copy.copy(trig)
        trig.fired(sim.step, sim.time)
    return {"every": trig.every, "every_steps": trig.every_steps, "state": trig.state(),
            "fired_step": trig._fired_step}


def save_restart(sim, path) -> Path:
    """Write the complete state of ``sim`` to the restart file ``path`` (atomically).

    Returns the path. Raises RestartError for objects that cannot be stored.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not sim._configured or sim._walls_dirty or sim._pending_insert is not None or \
            sim._species_version != sim.species._version:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UnstableTimeStepWarning)
            sim._prepare()
    e = sim.engine
    p = sim.particles
    n = p.n
    bufs = {key: p.buffers[key][:n] for key in _PARTICLE_BUFFERS}
    hist = None
    par = getattr(sim, "parallel", None)
    if par is not None and not par.active and par.rank != 0:
        return path                  # MPI before the first run: every rank has it all
    if par is not None and par.active:
        # MPI: rank 0 writes the whole system (particles in id order, each contact once)
        par.prepare_output()         # collective: every rank takes the same path
        P = par.gather_particles(root=0)
        hist = par.gather_history(P, root=0)
        if par.rank != 0:
            par.comm.Barrier()
            return path
        bufs = {key: P[key] for key in _PARTICLE_BUFFERS}
        n = len(P["id"])
    writers = []
    boundaries = []
    with wall_references(sim.walls):
        for w in sim.writers:
            entry = _object_entry(w, "writer")
            if "config" in entry:
                entry["trigger"] = _trigger_state(sim, w, entry.get("state"))
            writers.append(entry)
        for b in sim.boundaries:
            entry = _object_entry(b, "boundary")
            if "config" in entry:
                entry["trigger"] = _trigger_state(sim, b, None)
            boundaries.append(entry)
    wall_cfg = []
    for w in sim.walls:
        if not isinstance(w, RecordsInit):
            raise RestartError(f"wall {w!r}: not a pydpm wall, cannot be stored")
        wall_cfg.append({"config": w.init_config(), "motion": int(w.motion),
                         "oscillation": plain(np.asarray(w.oscillation, float))})
    lo, hi = (sim.domain if sim.domain is not None else (np.zeros(3), np.zeros(3)))
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        with h5py.File(tmp, "w") as f:
            f.attrs["format"] = FORMAT_NAME
            f.attrs["format_version"] = FORMAT_VERSION
            f.attrs["created_by"] = f"pydpm {__version__}"
            g = f.create_group("simulation")
            a = g.attrs
            a["time"] = e.time
            a["step"] = e.step
            a["dt"] = e.dt
            a["dt_user"] = math.nan if sim._dt is None else sim._dt
            a["gravity"] = np.asarray(sim.gravity, float)
            a["dim"] = sim.dim
            a["has_domain"] = sim.domain is not None
            a["domain_lo"] = np.asarray(lo, float)
            a["domain_hi"] = np.asarray(hi, float)
            a["periodic"] = np.asarray(sim.periodic, np.int8)
            a["skin"] = e.skin
            a["skin_user"] = math.nan if sim.skin is None else sim.skin
            a["max_overlap"] = sim.max_overlap
            a["seed"] = sim.seed
            a["name"] = sim.name
            a["rng"] = _json(sim.rng.bit_generator.state)
            a["predict"] = bool(e.predict)
            a["rebuilds"] = e.rebuilds
            a["needs_rebuild"] = bool(e.needs_rebuild)
            a["forces_valid"] = bool(e.forces_valid)
            a["mid_step"] = bool(e.mid_step)
            a["wall_disp"] = e.wall_disp
            a["n_callbacks"] = len(sim.callbacks)
            # optional features (present in this version of the Simulation/Engine)
            extra = {"sort_every": getattr(sim, "sort_every", None),
                     "sort_order": getattr(sim, "sort_order", None),
                     "last_sort": getattr(sim, "_last_sort", None),
                     "threads": getattr(sim, "threads", getattr(e, "threads", None)),
                     "lees_edwards": getattr(sim, "lees_edwards", None),
                     "wall_handover": bool(getattr(e, "wall_handover", True))}
            if extra["lees_edwards"] is not None:
                extra["engine_le"] = {k: getattr(e, k) for k in _ENGINE_LE if hasattr(e, k)}
            a["extra"] = _json(plain(extra))
            f.create_group("species").attrs["config"] = _json(sim.species.to_config())
            f.create_group("detection").attrs["config"] = _json(_detector_config(sim.detection))
            gp = f.create_group("particles")
            gp.attrs["n"] = n
            gp.attrs["next_id"] = p._next_id
            for key in _PARTICLE_BUFFERS:
                gp.create_dataset(key, data=bufs[key])
            gw = f.create_group("walls")
            gw.attrs["config"] = _json(wall_cfg)
            views = e.wall_views()
            for key in _WALL_VIEWS:
                gw.create_dataset(key, data=np.asarray(views[key])[:len(sim.walls)])
            _, wposref, wrotref, _ = e.reference()
            gw.create_dataset("reference_position", data=wposref)
            gw.create_dataset("reference_rotation", data=wrotref)
            gc = f.create_group("contacts")
            gc.attrs["history_size"] = e.hsize
            for key, val in (e.history() if hist is None else hist).items():
                gc.create_dataset(key, data=val)
            f.create_group("writers").attrs["config"] = _json(writers)
            f.create_group("boundaries").attrs["config"] = _json(boundaries)
            f.attrs["complete"] = 1
        with open(tmp, "rb+") as fh:          # on disk before it replaces the old point
            os.fsync(fh.fileno())
        os.replace(tmp, path)
        if par is not None and par.active:
            par.comm.Barrier()
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    return path


# ============================================================================ loading

def _open(path):
    path = Path(path)
    if not path.is_file():
        raise RestartError(f"{path}: no such restart file")
    try:
        f = h5py.File(path, "r")
    except OSError as err:
        raise RestartError(f"{path}: not a readable HDF5 restart file (truncated or "
                           f"corrupt?): {err}") from None
    fmt = f.attrs.get("format")
    if isinstance(fmt, bytes):
        fmt = fmt.decode()
    if fmt != FORMAT_NAME:
        f.close()
        raise RestartError(f"{path}: attribute 'format' is {fmt!r}, expected {FORMAT_NAME!r} "
                           f"(not a pydpm restart file)")
    ver = f.attrs.get("format_version")
    try:
        ver = int(ver)
    except (TypeError, ValueError):
        f.close()
        raise RestartError(f"{path}: missing or malformed 'format_version' ({ver!r})") from None
    if ver not in (1, FORMAT_VERSION):
        f.close()
        raise RestartError(f"{path}: restart format version {ver} is not supported (this "
                           f"pydpm {__version__} reads versions 1 to {FORMAT_VERSION})")
    if int(f.attrs.get("complete", 0)) != 1:
        f.close()
        raise RestartError(f"{path}: incomplete restart file (the write was cut short)")
    return f


def _motion_rows_from_v1(out) -> None:
    """Version-1 motion rows (A, f, phase, dx, dy, dz, -, -) of oscillating walls become
    (A dx, A dy, A dz, f, phase, 0, 0, 0) (no pivot)."""
    def conv(row):
        row = np.asarray(row, float).reshape(-1)
        new = np.zeros(8)
        new[0:3] = row[0] * row[3:6]
        new[3], new[4] = row[1], row[2]
        return new
    rows = out["wall_views"]["motion"]
    for k, wc in enumerate(out["walls"]):
        if int(wc.get("motion", 0)) == 2:
            rows[k] = conv(rows[k])
            osc = wc["oscillation"]
            arr = osc["__array__"] if isinstance(osc, dict) else osc
            wc["oscillation"] = conv(arr).tolist()


def _read(path) -> dict:
    """All content of a restart file as plain Python/NumPy data (validated)."""
    f = _open(path)
    where = "?"
    try:
        out = {}
        where = "/simulation"
        out["sim"] = {k: (v.decode() if isinstance(v, bytes) else v)
                      for k, v in f["simulation"].attrs.items()}
        for key in ("time", "step", "dt", "gravity", "dim", "domain_lo", "domain_hi",
                    "has_domain", "periodic", "skin", "max_overlap", "seed", "rng",
                    "forces_valid", "needs_rebuild"):
            if key not in out["sim"]:
                raise KeyError(f"attribute {key!r}")
        where = "/species"
        out["species"] = _unjson(f["species"].attrs["config"], "species")
        where = "/detection"
        out["detection"] = _unjson(f["detection"].attrs["config"], "detection")
        where = "/particles"
        gp = f["particles"]
        n = int(gp.attrs["n"])
        out["n"] = n
        out["next_id"] = int(gp.attrs["next_id"])
        out["particles"] = {}
        for key in _PARTICLE_BUFFERS:
            where = f"/particles/{key}"
            a = gp[key][()]
            if a.shape[0] != n:
                raise RestartError(f"{path}: {where} has {a.shape[0]} rows, expected n = {n}")
            out["particles"][key] = a
        where = "/walls"
        gw = f["walls"]
        out["walls"] = _unjson(gw.attrs["config"], "walls")
        out["wall_views"] = {k: gw[k][()] for k in _WALL_VIEWS}
        out["wall_ref"] = (gw["reference_position"][()], gw["reference_rotation"][()])
        nw = len(out["walls"])
        for k, v in out["wall_views"].items():
            if v.shape[0] != nw:
                raise RestartError(f"{path}: /walls/{k} has {v.shape[0]} rows for {nw} walls")
        if int(f.attrs["format_version"]) == 1:
            _motion_rows_from_v1(out)
        where = "/contacts"
        gc = f["contacts"]
        out["history_size"] = int(gc.attrs["history_size"])
        out["history"] = {k: gc[k][()] for k in _HISTORY_KEYS}
        where = "/writers"
        out["writers"] = _unjson(f["writers"].attrs["config"], "writers")
        where = "/boundaries"
        out["boundaries"] = _unjson(f["boundaries"].attrs["config"], "boundaries")
    except KeyError as err:
        raise RestartError(f"{path}: missing {where} ({err}); the file is malformed") from None
    except (OSError, ValueError, TypeError) as err:
        if isinstance(err, RestartError):
            raise
        raise RestartError(f"{path}: cannot read {where} ({err}); the file is malformed or "
                           f"truncated") from None
    finally:
        f.close()
    return out


def _build_detector(cfg):
    from .. import detection
    try:
        cls = cfg["class"]
        kwargs = dict(cfg.get("kwargs", {}))
    except (KeyError, TypeError, AttributeError):
        raise RestartError(f"detection: malformed description {cfg!r}") from None
    name = cls.rpartition(".")[2] if isinstance(cls, str) else None
    if cls != f"pydpm.detection.{name}" or name not in _DETECTORS:
        return build(cfg)
    if name == "HGrid":
        if kwargs.get("cell_sizes") is not None:
            kwargs["cell_sizes"] = [float(x) for x in (
                kwargs["cell_sizes"]["__array__"] if isinstance(kwargs["cell_sizes"], dict)
                else kwargs["cell_sizes"])]
        return detection.HGrid(**kwargs)
    return getattr(detection, name)()


def _rebuild_writer(entry):
    cfg = entry["config"]
    cls_kwargs = dict(cfg.get("kwargs", {}))
    from .._record import resolve_class
    import inspect
    cls = resolve_class(cfg["class"])
    try:
        params = inspect.signature(cls.__init__).parameters
    except (TypeError, ValueError):  # pragma: no cover
        params = {}
    if "append" in params:
        cls_kwargs["append"] = True      # continue the files, never overwrite them
    w = build({"class": cfg["class"], "args": cfg.get("args", []), "kwargs": cls_kwargs})
    if "state" in entry and hasattr(w, "set_state"):
        w.set_state(entry["state"])
    _restore_trigger(w, entry.get("trigger"))
    return w


def _restore_trigger(obj, t):
    if t is None:
        return
    from ..simulation import Trigger
    every, every_steps = t.get("every"), t.get("every_steps")
    trig = Trigger(every, every_steps) if (every is None) != (every_steps is None) \
        else Trigger(every_steps=10 ** 18)
    trig.set_state(t.get("state", {}))
    fs = t.get("fired_step")
    trig._fired_step = None if fs is None else int(fs)
    obj._pydpm_trigger = trig


def load_restart(path, **overrides):
    """Rebuild the Simulation stored in a restart file, ready to ``run`` on.

    Parameters
    ----------
    path : str or path
        The restart file.
    **overrides
        Changes applied after loading, validated like the Python API (see
        :func:`apply_overrides`): ``dt`` (s), ``gravity`` (3,), ``max_overlap``, ``skin`` (m),
        ``name``, ``species={("A", "B"): {"param": value, ...}}`` (pair parameters, set with
        ``SpeciesMatrix.update``; ``restitution`` recomputes a linear pair's stiffness and
        dissipation at its current collision time, see :func:`apply_overrides`).

    Without overrides the continued run matches the uninterrupted one bit for bit. Writers are
    rebuilt with ``append=True`` and cut their files back to the restart point, so output
    continues exactly where it was. Raises RestartError for malformed, truncated or
    wrong-version files.
    """
    from ..simulation import Simulation
    from ..species import SpeciesMatrix
    from ..wallbase import Wall
    d = _read(path)
    s = d["sim"]
    try:
        species = SpeciesMatrix.from_config(d["species"])
        detector = _build_detector(d["detection"])
        dt_user = float(s.get("dt_user", math.nan))
        skin_user = float(s.get("skin_user", math.nan))
        domain = (np.asarray(s["domain_lo"], float), np.asarray(s["domain_hi"], float)) \
            if bool(s["has_domain"]) else None
        extra = _unjson(s["extra"], "extra") if "extra" in s else {}
        import inspect
        accepted = inspect.signature(Simulation.__init__).parameters
        opt = {k: extra[k] for k in ("sort_every", "threads", "sort_order")
               if extra.get(k) is not None and k in accepted}
        sim = Simulation(species, dim=int(s["dim"]), gravity=np.asarray(s["gravity"], float),
                         dt=None if math.isnan(dt_user) else dt_user, domain=domain,
                         periodic=tuple(bool(x) for x in s["periodic"]), detection=detector,
                         skin=None if math.isnan(skin_user) else skin_user,
                         max_overlap=float(s["max_overlap"]), seed=int(s["seed"]),
                         name=str(s.get("name", "pydpm")), **opt)
        if extra.get("threads") is not None and "threads" not in opt and \
                hasattr(sim.engine, "set_threads"):
            sim.engine.set_threads(int(extra["threads"]))
        if extra.get("wall_handover") is not None and hasattr(sim.engine, "wall_handover"):
            sim.engine.wall_handover = bool(extra["wall_handover"])
        if extra.get("last_sort") is not None and hasattr(sim, "_last_sort"):
            sim._last_sort = int(extra["last_sort"])
        if extra.get("lees_edwards") is not None:
            rate, fl, gr = extra["lees_edwards"]
            sim.set_lees_edwards(float(rate), int(fl), int(gr))
        sim.rng.bit_generator.state = _unjson(s["rng"], "rng")
        # walls: rebuilt from their constructor arguments, then their motion state
        for k, wc in enumerate(d["walls"]):
            w = build(wc["config"], base=Wall)
            w.motion = int(wc["motion"])
            w.oscillation = np.array(wc["oscillation"]["__array__"], float) if isinstance(
                wc["oscillation"], dict) else np.asarray(wc["oscillation"], float)
            v = d["wall_views"]
            w.position = v["position"][k].copy()
            w.rotation = v["rotation"][k].reshape(3, 3).copy()
            w.velocity = v["velocity"][k].copy()
            w.angular_velocity = v["angular_velocity"][k].copy()
            w.origin = v["origin"][k].copy()
            sim.add_wall(w)
    except (KeyError, TypeError, ValueError) as err:
        if isinstance(err, RestartError):
            raise
        raise RestartError(f"{path}: malformed restart content ({type(err).__name__}: "
                           f"{err})") from None
    # particles: the buffers as they were (no insertion: the candidate lists come from the file)
    p = sim.particles
    n = d["n"]
    if n > p.capacity:
        p._grow(n)
    for key in _PARTICLE_BUFFERS:
        p.buffers[key][:n] = d["particles"][key]
    p._n = n
    p._next_id = d["next_id"]
    p._version += 1
    if n and (int(p.buffers["species"][:n].max()) >= len(species)
              or int(p.buffers["species"][:n].min()) < 0):
        raise RestartError(f"{path}: particle species index out of range")
    e = sim.engine
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UnstableTimeStepWarning)
        sim._prepare()
    # compiled state: engine scalars, derived buffers exactly as stored, walls, lists, history
    for key in ("mass", "inv_mass", "inertia", "inv_inertia", "interaction_radius"):
        p.buffers[key][:n] = d["particles"][key]
    e.time = float(s["time"])
    e.step = int(s["step"])
    e.dt = float(s["dt"])
    e.skin = float(s["skin"])
    sim._skin_used = e.skin
    e.max_overlap = float(s["max_overlap"])
    e.predict = bool(s.get("predict", True))
    e.rebuilds = int(s.get("rebuilds", 0))
    if sim._dt is None:
        sim._dt = e.dt
    views = e.wall_views()
    for key in _WALL_VIEWS:
        np.asarray(views[key])[:len(sim.walls)] = d["wall_views"][key]
    sim._sync_walls_from_engine()
    if d["history_size"] != e.hsize:
        raise RestartError(f"{path}: contact history has {d['history_size']} columns, the "
                           f"species' laws need {e.hsize}")
    h = d["history"]
    if np.any(h["pair_i"] >= max(n, 1)) or np.any(h["pair_j"] >= max(n, 1)) or \
            np.any(h["wall_particle"] >= max(n, 1)) or \
            np.any(h["wall_index"] >= max(len(sim.walls), 1)):
        raise RestartError(f"{path}: contact list refers to particles or walls that do not "
                           f"exist")
    _set_history(e, h, n)
    e.set_reference(d["particles"]["reference"], d["wall_ref"][0], d["wall_ref"][1],
                    float(s["wall_disp"]))
    for k, v in extra.get("engine_le", {}).items():
        if k in _ENGINE_LE and hasattr(e, k):
            setattr(e, k, v)
    e.needs_rebuild = bool(s["needs_rebuild"]) or bool(s.get("mid_step", False))
    e.forces_valid = bool(s["forces_valid"])
    e.mid_step = False
    # writers and boundaries
    skipped = []
    for entry in d["writers"]:
        if "skipped" in entry:
            skipped.append(entry["skipped"])
            continue
        w = _rebuild_writer(entry)
        if isinstance(w, Restart):
            w._attach(sim)
        sim.writers.append(w)
    with wall_references(sim.walls):
        for entry in d["boundaries"]:
            if "skipped" in entry:
                skipped.append(entry["skipped"])
                continue
            b = build(entry["config"])
            if "state" in entry and hasattr(b, "set_state"):
                b.set_state(entry["state"])
            _restore_trigger(b, entry.get("trigger"))
            sim.boundaries.append(b)
    ncb = int(s.get("n_callbacks", 0))
    if skipped or ncb:
        warnings.warn(f"{path}: not restored (code, not data): "
                      f"{', '.join(skipped) or 'no writers/boundaries'}"
                      f"{f'; {ncb} callback(s) added with sim.every' if ncb else ''}; "
                      f"add them again", PydpmWarning, stacklevel=2)
    if overrides:
        apply_overrides(sim, overrides)
    else:
        _record_due_contacts(sim)
    return sim


def _set_history(e, h, n):
    """``engine.set_history(h)``, also for empty lists and laws without history: an engine whose
    ``set_history`` uses ``reshape(rows, -1)`` cannot take zero-size arrays; then an empty list
    gets a placeholder row on particle n, dropped right after with ``engine.remove``, and
    history-free laws get a zero column."""
    try:
        e.set_history(h)
        return
    except ValueError:
        pass
    h = dict(h)
    hs = e.hsize
    pad = False
    width = max(hs, 1)
    if len(h["pair_key"]) == 0:
        h.update(pair_key=np.array([-1], np.int64), pair_i=np.array([n], np.int32),
                 pair_j=np.array([n], np.int32), pair_image=np.zeros((1, 3), np.int8),
                 pair_history=np.zeros((1, width)))
        pad = True
    if len(h["wall_key"]) == 0:
        h.update(wall_key=np.array([-1], np.int64), wall_particle=np.array([n], np.int32),
                 wall_index=np.array([0], np.int32), wall_sub=np.array([0], np.int32),
                 wall_history=np.zeros((1, width)))
        pad = True
    if hs == 0:
        h["pair_history"] = np.zeros((len(h["pair_key"]), 1))
        h["wall_history"] = np.zeros((len(h["wall_key"]), 1))
    e.set_history(h)
    if pad:
        e.remove(np.append(np.arange(n, dtype=np.int64), -1))


def _record_due_contacts(sim):
    """Writers due at the restart step that need contacts (restart point written before them):
    record the contacts without touching forces or history, so the trajectory is unchanged."""
    e = sim.engine
    if not e.forces_valid or not sim.particles.n:
        return
    due = [w for w in sim.writers if not getattr(w, "needs_simulation", False)
           and getattr(w, "needs_contacts", True) and sim._steps_until(w) == 0]
    if not due:
        return
    p = sim.particles
    f, t = p.force.copy(), p.torque.copy()
    h = e.history()
    e.compute_forces(record=True)
    p.force[:] = f
    p.torque[:] = t
    _set_history(e, h, p.n)
    e.forces_valid = True


# ============================================================================ changes

OVERRIDE_KEYS = ("dt", "gravity", "max_overlap", "skin", "name", "detection", "species")


def _lightest_mass(sim, s):
    sp = sim.particles.species
    sel = sp == s
    return float(sim.particles.mass[sel].min()) if np.any(sel) else None


def set_restitution(sim, a, b, e):
    """Restitution ``e`` of pair (a, b) with a linear normal law: stiffness and dissipation
    from ``LinearViscoelastic.from_collision`` at the pair's current collision time, with the
    reference mass of the lightest particles of the two species (reduced mass m* = ma mb /
    (ma + mb), i.e. ``mass = 2 m*``; a species without particles, such as a wall species, counts
    as infinitely heavy: m* = the other's mass)."""
    from ..laws import LinearViscoelastic
    sm = sim.species
    ia, ib = sm.index(a), sm.index(b)
    normal = sm.parts(ia, ib)["normal"]
    if not isinstance(normal, LinearViscoelastic):
        raise ConfigurationError(
            f"species.{sm.names[ia]}.{sm.names[ib]}.restitution: only for a "
            f"LinearViscoelastic normal law (this pair has {type(normal).__name__}); set its "
            f"own parameters instead")
    ma, mb = _lightest_mass(sim, ia), _lightest_mass(sim, ib)
    if ma is None and mb is None:
        raise ConfigurationError(
            f"species.{sm.names[ia]}.{sm.names[ib]}.restitution: no particles of either "
            f"species to take the reference mass from")
    meff = ma if mb is None else mb if ma is None else ma * mb / (ma + mb)
    vals = sm.pair_values(ia, ib)
    tc = LinearViscoelastic.collision_time(vals["stiffness"], vals.get("dissipation", 0.0),
                                           meff)
    if not math.isfinite(tc):
        raise ConfigurationError(f"species.{sm.names[ia]}.{sm.names[ib]}.restitution: the "
                                 f"pair is overdamped (no collision time to keep)")
    new = LinearViscoelastic.from_collision(tc=tc, e=e, mass=2.0 * meff)
    sm.update(ia, ib, **new)


def apply_overrides(sim, overrides: dict) -> None:
    """Apply changes to a loaded simulation, validated by the Python API's rules.

    Keys: ``dt``, ``gravity``, ``max_overlap``, ``skin``, ``name``, ``detection`` (a detector
    object, or the name of one of ``_DETECTORS`` for its default settings; the candidate lists
    are rebuilt, contact history is kept, results agree to round-off), and ``species`` =
    ``{(a, b): {parameter: value}}`` (``SpeciesMatrix.update``; ``restitution`` via
    :func:`set_restitution`). Unknown keys raise ConfigurationError listing the valid ones.
    """
    from .. import _validation as V
    from .. import detection
    for key, value in overrides.items():
        if key not in OVERRIDE_KEYS:
            raise ConfigurationError(f"{key}: unknown setting; valid ones are "
                                     f"{', '.join(OVERRIDE_KEYS)} and "
                                     f"species.<A>.<B>.<parameter>")
        if key == "dt":
            sim.dt = value
        elif key == "gravity":
            sim.set_gravity(value)
            if sim.dim == 2 and sim.gravity[2] != 0.0:
                raise ConfigurationError("gravity: a 2D simulation needs gravity[2] == 0")
        elif key == "max_overlap":
            sim.max_overlap = V.positive("max_overlap", value)
            sim._configured = False
        elif key == "skin":
            sim.skin = V.positive("skin", value)
            sim._configured = False
        elif key == "name":
            if not isinstance(value, str) or not value:
                raise ConfigurationError(f"name: expected a non-empty string, got {value!r}")
            sim.name = value
        elif key == "detection":
            if isinstance(value, str):
                if value not in _DETECTORS:
                    raise ConfigurationError(f"detection: one of {', '.join(_DETECTORS)}, "
                                             f"got {value!r}")
                value = getattr(detection, value)()
            elif not isinstance(value, tuple(getattr(detection, k) for k in _DETECTORS)):
                raise ConfigurationError(f"detection: expected a detector "
                                         f"({', '.join(_DETECTORS)}), got {value!r}")
            sim.detection = value
            sim.engine.set_detector(value)
        else:
            if not isinstance(value, dict):
                raise ConfigurationError("species: expected {(A, B): {parameter: value}}")
            for pair, params in value.items():
                if not (isinstance(pair, tuple) and len(pair) == 2):
                    raise ConfigurationError(f"species: pair keys are (A, B), got {pair!r}")
                a, b = pair
                sim.species.get(a)
                sim.species.get(b)
                params = dict(params)
                e = params.pop("restitution", None)
                if "mu" in params and not {"mu_static", "mu_dynamic"} & set(params):
                    # "mu sets static and dynamic": also over explicit (e.g. mixed) values
                    params["mu_static"] = params["mu_dynamic"] = params["mu"]
                if params:
                    sim.species.update(a, b, **params)
                if e is not None:
                    set_restitution(sim, a, b, e)


# ============================================================================ info

def read_restart_info(path) -> dict:
    """A summary of a restart file: time, step, dt, counts, species, walls, writers."""
    d = _read(path)
    s = d["sim"]
    h = d["history"]
    sp = d["particles"]["species"]
    names = [x["name"] for x in d["species"]["species"]]
    return {
        "format": f"{FORMAT_NAME} {FORMAT_VERSION}",
        "time": float(s["time"]), "step": int(s["step"]), "dt": float(s["dt"]),
        "dim": int(s["dim"]), "gravity": [float(x) for x in s["gravity"]],
        "particles": d["n"],
        "particles_per_species": {names[k]: int(np.sum(sp == k)) for k in range(len(names))},
        "species": names,
        "pairs": len(d["species"]["pairs"]),
        "candidate_pairs": int(len(h["pair_key"])),
        "wall_candidates": int(len(h["wall_key"])),
        "walls": [w["config"]["class"].rpartition(".")[2] for w in d["walls"]],
        "writers": [w.get("config", {}).get("class", w.get("skipped", "?")).rpartition(".")[2]
                    for w in d["writers"]],
        "detection": d["detection"].get("class", "?").rpartition(".")[2],
    }


# ============================================================================ .data input

def load_data_into(sim, path, species=None, snapshot=-1, set_time=False):
    """Add the particles of one snapshot of a MercuryDPM ``.data`` file to ``sim``.

    Parameters
    ----------
    sim : Simulation
    path : str or path
        ``.data`` file (or a list of numbered files).
    species : None, str, int or dict
        None: the ``info`` column is the species index (it must exist in the matrix); a name
        or index: all particles get it; a dict ``{info value: species}`` maps the column.
    snapshot : int
        Which snapshot of the file (default the last).
    set_time : bool
        Also set ``sim.time`` to the snapshot's time.

    Returns the ids of the new particles. Positions, velocities, radii and angular velocities
    are read in full precision; masses follow from the species' densities.
    """
    from .xballs import read_data
    snaps = read_data(path)
    if not snaps:
        raise ConfigurationError(f"{path}: the .data file has no snapshot")
    try:
        s = snaps[snapshot]
    except IndexError:
        raise ConfigurationError(f"snapshot: {snapshot} out of range, the file has "
                                 f"{len(snaps)}") from None
    if s.dim != sim.dim:
        raise ConfigurationError(f"{path}: a {s.dim}D file for a {sim.dim}D simulation")
    info = s.particles.species
    if species is None:
        sp = info.astype(np.int64)
        if len(sp) and (sp.min() < 0 or sp.max() >= len(sim.species)):
            raise ConfigurationError(
                f"species: the file's info column has values {sorted(set(sp.tolist()))}, the "
                f"species matrix has indices 0..{len(sim.species) - 1}; pass species=")
    elif isinstance(species, dict):
        missing = sorted(set(info.tolist()) - {int(k) for k in species})
        if missing:
            raise ConfigurationError(f"species: no species given for info value(s) {missing}")
        m = {int(k): sim.species.index(v) for k, v in species.items()}
        sp = np.array([m[int(x)] for x in info], np.int64)
    else:
        sp = sim.species.index(species)
    ids = sim.particles.add_many(s.particles.position, s.particles.radius,
                                 velocity=s.particles.velocity,
                                 angular_velocity=s.particles.angular_velocity, species=sp)
    if set_time:
        sim.time = s.time
    return ids
