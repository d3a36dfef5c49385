"""The snapshot handed to every writer, and what all writers share.

A :class:`Snapshot` is a small bundle of NumPy arrays describing the state at one output time:
particles (:class:`ParticleArrays`), contacts (:class:`ContactArrays`), wall surfaces for drawing
(:class:`WallSurface`) and a few scalars. There are no per-particle objects. The arrays may be
views of the engine's buffers: a writer uses them only inside ``write()`` and never keeps them.

Conventions (SI units)
----------------------
- ``contacts.i`` is a particle index (row in the particle arrays), ``contacts.j`` a particle index
  or, for a wall partner, ``-(wall_index) - 1`` (wall 0 is ``-1``, wall 1 is ``-2``, ...).
- ``contacts.normal`` is the unit normal pointing from the partner ``j`` toward particle ``i``
  (for a wall: from the wall surface toward the particle).
- ``contacts.force`` is the total contact force on ``i``; ``normal_force`` its normal magnitude
  (positive = repulsive), ``tangential_force`` its tangential vector.
- ``particles.orientation`` holds three Euler angles (rad) or zeros; in 2D the rotation about z is
  ``orientation[:, 2]``.

Writers derive from :class:`Writer`: ``write(snapshot)`` writes unconditionally and flushes,
``close()`` releases files; ``every`` / ``every_steps`` are stored for the scheduler
(:meth:`Writer.is_due`).
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..errors import ConfigurationError
from .._record import RecordsInit

__all__ = [
    "FileFormatError", "ParticleArrays", "ContactArrays", "WallSurface", "Snapshot", "Writer",
    "FILE_TYPES", "parse_file_type", "numbered_files",
]


class FileFormatError(ValueError):
    """A file being read is malformed; the message names the file and the line."""


def _arr(value, dtype, shape, name):
    """Convert ``value`` to an array of ``dtype`` (no copy if already right) and check the shape.

    ``shape`` is a tuple with ints or None (any length) per axis.
    """
    a = np.asarray(value, dtype=dtype)
    if a.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, a.shape)):
        want = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
        raise ConfigurationError(f"{name} must have shape {want}, got {a.shape}")
    return a


@dataclass
class ParticleArrays:
    """Per-particle arrays of one snapshot (``n`` particles).

    Only ``position`` (n,3) [m] and ``radius`` (n,) [m] are required; the others default to zeros
    (``id`` to ``arange(n)``). ``velocity`` [m/s], ``angular_velocity`` [rad/s], ``mass`` [kg],
    ``inertia`` [kg m^2] (scalar moment), ``species`` int32, ``id`` int64, ``force`` [N] (n,3),
    ``fixed`` bool, ``orientation`` (n,3) Euler angles [rad].
    """

    position: np.ndarray
    radius: np.ndarray
    velocity: np.ndarray | None = None
    angular_velocity: np.ndarray | None = None
    mass: np.ndarray | None = None
    inertia: np.ndarray | None = None
    species: np.ndarray | None = None
    id: np.ndarray | None = None
    force: np.ndarray | None = None
    fixed: np.ndarray | None = None
    orientation: np.ndarray | None = None

    def __post_init__(self):
        self.position = _arr(self.position, np.float64, (None, 3), "particles.position")
        n = self.position.shape[0]
        self.radius = _arr(self.radius, np.float64, (n,), "particles.radius")
        for name in ("velocity", "angular_velocity", "force", "orientation"):
            v = getattr(self, name)
            v = np.zeros((n, 3)) if v is None else _arr(v, np.float64, (n, 3), f"particles.{name}")
            setattr(self, name, v)
        for name in ("mass", "inertia"):
            v = getattr(self, name)
            v = np.zeros(n) if v is None else _arr(v, np.float64, (n,), f"particles.{name}")
            setattr(self, name, v)
        self.species = (np.zeros(n, np.int32) if self.species is None
                        else _arr(self.species, np.int32, (n,), "particles.species"))
        self.id = (np.arange(n, dtype=np.int64) if self.id is None
                   else _arr(self.id, np.int64, (n,), "particles.id"))
        self.fixed = (np.zeros(n, bool) if self.fixed is None
                      else _arr(self.fixed, bool, (n,), "particles.fixed"))

    def __len__(self):
        return self.position.shape[0]


@dataclass
class ContactArrays:
    """Per-contact arrays of one snapshot (``c`` contacts); see the module docstring for signs.

    ``i`` (c,) int64, ``j`` (c,) int64 (``-(wall)-1`` for walls), ``point`` (c,3) [m],
    ``overlap`` (c,) [m], ``tangential_overlap`` (c,) [m], ``normal`` (c,3) unit from j to i,
    ``force`` (c,3) [N] total on i, ``normal_force`` (c,) [N], ``tangential_force`` (c,3) [N].
    All default to empty (``ContactArrays()`` has no contacts) or zeros of length ``len(i)``.
    """

    i: np.ndarray | None = None
    j: np.ndarray | None = None
    point: np.ndarray | None = None
    overlap: np.ndarray | None = None
    tangential_overlap: np.ndarray | None = None
    normal: np.ndarray | None = None
    force: np.ndarray | None = None
    normal_force: np.ndarray | None = None
    tangential_force: np.ndarray | None = None

    def __post_init__(self):
        self.i = np.zeros(0, np.int64) if self.i is None else _arr(self.i, np.int64, (None,),
                                                                    "contacts.i")
        c = self.i.shape[0]
        self.j = np.zeros(c, np.int64) if self.j is None else _arr(self.j, np.int64, (c,),
                                                                    "contacts.j")
        for name in ("point", "normal", "force", "tangential_force"):
            v = getattr(self, name)
            v = np.zeros((c, 3)) if v is None else _arr(v, np.float64, (c, 3), f"contacts.{name}")
            setattr(self, name, v)
        for name in ("overlap", "tangential_overlap", "normal_force"):
            v = getattr(self, name)
            v = np.zeros(c) if v is None else _arr(v, np.float64, (c,), f"contacts.{name}")
            setattr(self, name, v)

    def __len__(self):
        return self.i.shape[0]

    @property
    def is_wall(self) -> np.ndarray:
        """(c,) bool: the partner is a wall (``j < 0``)."""
        return self.j < 0

    @property
    def wall_index(self) -> np.ndarray:
        """(c,) int64: wall index of wall partners (``-j - 1``), -1 for particle partners."""
        return np.where(self.j < 0, -self.j - 1, -1)


class WallSurface(NamedTuple):
    """A wall drawn as triangles: ``vertices`` (v,3) [m], ``triangles`` (t,3) vertex indices."""

    name: str
    vertices: np.ndarray
    triangles: np.ndarray


@dataclass
class Snapshot:
    """The state at one output time; what the engine hands to every writer.

    Parameters
    ----------
    time : float
        Simulated time [s].
    step : int
        Time-step count.
    dim : int
        2 or 3.
    domain_lo, domain_hi : (3,) array
        Domain box corners [m].
    gravity : (3,) array
        Gravitational acceleration [m/s^2].
    particles : ParticleArrays
    contacts : ContactArrays, optional
        Defaults to no contacts.
    energies : dict, optional
        Energies computed by the engine; keys as in the ``.ene`` header (``elasticEnergy``, ...).
        The ``.ene`` writer computes missing ones itself.
    elastic_energy : float
        Elastic energy stored in the contacts [J].
    walls : list of WallSurface or (name, vertices, triangles) tuples
    lees_edwards : (flow axis, gradient axis, offset), optional
        Lees-Edwards boundaries of the run at this time (the images across the sheared face
        are shifted by ``offset`` [m] along the flow axis); None without.
    """

    time: float
    step: int
    dim: int
    domain_lo: np.ndarray
    domain_hi: np.ndarray
    gravity: np.ndarray
    particles: ParticleArrays
    contacts: ContactArrays = field(default_factory=ContactArrays)
    energies: dict | None = None
    elastic_energy: float = 0.0
    walls: list = field(default_factory=list)
    lees_edwards: tuple | None = None

    def __post_init__(self):
        self.time = float(self.time)
        self.step = int(self.step)
        if self.dim not in (2, 3):
            raise ConfigurationError(f"dim must be 2 or 3, got {self.dim!r}")
        self.dim = int(self.dim)
        self.domain_lo = _arr(self.domain_lo, np.float64, (3,), "domain_lo")
        self.domain_hi = _arr(self.domain_hi, np.float64, (3,), "domain_hi")
        self.gravity = _arr(self.gravity, np.float64, (3,), "gravity")
        if not isinstance(self.particles, ParticleArrays):
            raise ConfigurationError("particles must be a ParticleArrays instance")
        if self.contacts is None:
            self.contacts = ContactArrays()
        if not isinstance(self.contacts, ContactArrays):
            raise ConfigurationError("contacts must be a ContactArrays instance or None")
        self.elastic_energy = float(self.elastic_energy)
        walls = []
        for k, w in enumerate(self.walls or []):
            try:
                name, v, t = w
            except (TypeError, ValueError):
                raise ConfigurationError(
                    f"walls[{k}] must be a (name, vertices, triangles) tuple") from None
            v = _arr(v, np.float64, (None, 3), f"walls[{k}].vertices")
            t = _arr(t, np.int64, (None, 3), f"walls[{k}].triangles")
            if t.size and (t.min() < 0 or t.max() >= len(v)):
                raise ConfigurationError(
                    f"walls[{k}].triangles must index vertices 0..{len(v) - 1}")
            walls.append(WallSurface(str(name), v, t))
        self.walls = walls
        if self.lees_edwards is not None:
            try:
                fa, ga, off = self.lees_edwards
                fa, ga, off = int(fa), int(ga), float(off)
            except (TypeError, ValueError):
                raise ConfigurationError("lees_edwards must be (flow axis, gradient axis, "
                                         f"offset), got {self.lees_edwards!r}") from None
            if not (fa in (0, 1, 2) and ga in (0, 1, 2) and fa != ga and np.isfinite(off)):
                raise ConfigurationError("lees_edwards needs two different axes 0..2 and a "
                                         f"finite offset, got {self.lees_edwards!r}")
            self.lees_edwards = (fa, ga, off)

    @property
    def n(self) -> int:
        """Number of particles."""
        return len(self.particles)

    @classmethod
    def from_arrays(cls, position, radius, *, time=0.0, step=0, dim=3, domain_lo=None,
                    domain_hi=None, gravity=(0.0, 0.0, 0.0), contacts=None, walls=(),
                    energies=None, elastic_energy=0.0, **particle_arrays) -> "Snapshot":
        """Build a snapshot from particle arrays; the domain defaults to the particles' box."""
        p = ParticleArrays(position, radius, **particle_arrays)
        if domain_lo is None:
            domain_lo = (p.position - p.radius[:, None]).min(axis=0) if len(p) else np.zeros(3)
        if domain_hi is None:
            domain_hi = (p.position + p.radius[:, None]).max(axis=0) if len(p) else np.ones(3)
        return cls(time, step, dim, domain_lo, domain_hi, gravity, p,
                   contacts if contacts is not None else ContactArrays(), energies,
                   elastic_energy, list(walls))


# ----------------------------------------------------------------------------- writer base

#: MercuryDPM file types: 0 none, 1 one file (appended), 2 numbered, 3 zero-padded numbered.
FILE_TYPES = {0: "none", 1: "one", 2: "numbered", 3: "padded",
              "none": "none", "one": "one", "numbered": "numbered", "padded": "padded"}


def parse_file_type(value, name="file_type") -> str:
    """Map a MercuryDPM file type (0-3) or its name to ``'none'|'one'|'numbered'|'padded'``."""
    if isinstance(value, (bool, np.bool_)) or value not in FILE_TYPES:
        raise ConfigurationError(
            f"{name} must be one of 0/'none', 1/'one', 2/'numbered', 3/'padded'; got {value!r}")
    return FILE_TYPES[value]


def numbered_files(base) -> list[Path]:
    """The numbered files ``base.0, base.1, ...`` (also zero-padded) that exist, in index order."""
    base = Path(base)
    parent = base.parent
    if not parent.is_dir():
        return []
    prefix = base.name + "."
    found = []
    for p in parent.iterdir():
        suffix = p.name[len(prefix):]
        if p.name.startswith(prefix) and suffix.isdigit():
            found.append((int(suffix), p))
    return [p for _, p in sorted(found)]


def _tracked_write(fn):
    """Wrap a writer's ``write``: while it runs, ``state()`` reports the state before it, so
    that a write cut short (Ctrl-C, SIGTERM) is rolled back by ``set_state(state())``."""
    import functools

    @functools.wraps(fn)
    def write(self, snapshot):
        d = self.__dict__
        outer = not d.get("_writing", False)
        if outer:
            d["_inflight"] = self.state()
            d["_writing"] = True
        try:
            fn(self, snapshot)
        except BaseException:
            if outer:
                d["_writing"] = False
            raise
        if outer:
            d["_inflight"] = None
            d["_writing"] = False

    write._tracked = True
    return write


class Writer(RecordsInit):
    """Base of all writers: name and scheduling validation, output directory, context manager.

    Parameters
    ----------
    name : str or path
        Output prefix, e.g. ``"out/drum"``; the directory is created.
    every : float, optional
        Simulated-time interval between saves [s] (used by :meth:`is_due`).
    every_steps : int, optional
        Step interval between saves (used by :meth:`is_due`).
    """

    def __init_subclass__(cls, **kw):
        super().__init_subclass__(**kw)
        w = cls.__dict__.get("write")
        if w is not None and not getattr(w, "_tracked", False) and \
                not getattr(w, "__isabstractmethod__", False):
            cls.write = _tracked_write(w)

    def __init__(self, name, *, every=None, every_steps=None):
        if not isinstance(name, (str, os.PathLike)) or not str(name) or str(name).endswith(
                ("/", os.sep)):
            raise ConfigurationError(
                f"name must be a non-empty file prefix such as 'out/run', got {name!r}")
        if every is not None and not (np.isfinite(every) and every > 0):
            raise ConfigurationError(f"every must be a positive time in s or None, got {every!r}")
        if every_steps is not None and (int(every_steps) != every_steps or every_steps < 1):
            raise ConfigurationError(
                f"every_steps must be a positive integer or None, got {every_steps!r}")
        self.name = str(name)
        self.every = every
        self.every_steps = every_steps
        self._last_time = None
        self._last_step = None
        self.closed = False
        Path(self.name).parent.mkdir(parents=True, exist_ok=True)

    def is_due(self, time: float, step: int) -> bool:
        """Whether a save is due at (time, step): the first call, or an interval has passed."""
        if self._last_time is None:
            return True
        if self.every_steps is not None and step - self._last_step >= self.every_steps:
            return True
        if self.every is not None:
            return time - self._last_time >= self.every * (1 - 1e-9)
        return self.every_steps is None

    def _mark(self, snapshot: Snapshot):
        if self.closed:
            raise ConfigurationError(f"{type(self).__name__}({self.name!r}) is closed")
        if not isinstance(snapshot, Snapshot):
            raise ConfigurationError(
                f"write() needs a pydpm.io.Snapshot, got {type(snapshot).__name__}")
        self._last_time, self._last_step = snapshot.time, snapshot.step

    def write(self, snapshot: Snapshot) -> None:  # pragma: no cover - interface
        raise NotImplementedError

    # ------------------------------------------------------------------ restart support
    def state(self) -> dict:
        """The writer's counters as plain data (for restart files): what it has written so far
        (file sizes, snapshot counts, next file number) and the time/step of its last save.
        During a ``write()`` that was cut short, the state from before that write."""
        inflight = self.__dict__.get("_inflight")
        if inflight is not None:
            return dict(inflight)
        st = dict(self._state())
        st["last_time"] = self._last_time
        st["last_step"] = self._last_step
        return st

    def set_state(self, st: dict) -> None:
        """Continue from ``state()`` output: later output already on disk (written after that
        state was taken, or a partial write) is cut off, so the next save appends exactly
        where the state was taken (restarted runs)."""
        self._last_time = st.get("last_time")
        self._last_step = st.get("last_step")
        self.__dict__["_inflight"] = None
        self.__dict__["_writing"] = False
        self._set_state(st)

    def _state(self) -> dict:
        return {}

    def _set_state(self, st: dict) -> None:
        pass

    def close(self) -> None:
        self.closed = True

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __repr__(self):
        return f"{type(self).__name__}({self.name!r})"


# ----------------------------------------------------------------------------- text helpers

def format_rows(floats, ints=None, prefix=None) -> str:
    """Format rows of numbers as text, floats in shortest round-trip (full double) precision.

    Parameters
    ----------
    floats : (n, k) float array
    ints : (n, m) int array, optional
        Written after the floats with ``%d``.
    prefix : (n,) sequence of str, optional
        A first column of words (XYZ element names).
    """
    floats = np.asarray(floats, dtype=np.float64)
    n, k = floats.shape
    if n == 0:
        return ""
    m = 0 if ints is None else np.asarray(ints).shape[1]
    p = 0 if prefix is None else 1
    fmt = " ".join(["%s"] * p + ["%r"] * k + ["%d"] * m) + "\n"
    if m == 0 and p == 0:
        flat = floats.ravel().tolist()
    else:
        obj = np.empty((n, p + k + m), dtype=object)
        if p:
            obj[:, 0] = np.asarray(prefix, dtype=object)
        obj[:, p:p + k] = floats
        if m:
            obj[:, p + k:] = np.asarray(ints, dtype=np.int64)
        flat = obj.ravel().tolist()
    return (fmt * n) % tuple(flat)


def read_lines(path):
    """Read a text file; return its name and a list of (line number, tokens) of non-blank lines."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise FileFormatError(f"cannot read {path}: {exc}") from exc
    rows = []
    for no, line in enumerate(text.splitlines(), 1):
        tok = line.split()
        if tok:
            rows.append((no, tok))
    return str(path), rows


def parse_block(fname, rows, ncol, what):
    """Parse ``rows`` (list of (line number, tokens)) into an (len(rows), ncol) float array."""
    for no, tok in rows:
        if len(tok) != ncol:
            raise FileFormatError(
                f"{fname}, line {no}: expected {ncol} columns in a {what} line, got {len(tok)}")
    try:
        return np.array([t for _, tok in rows for t in tok], dtype=np.float64).reshape(
            len(rows), ncol)
    except ValueError:
        for no, tok in rows:
            for t in tok:
                try:
                    float(t)
                except ValueError:
                    raise FileFormatError(
                        f"{fname}, line {no}: {t!r} is not a number ({what} line)") from None
        raise
