"""HDF5 trajectories (h5py): one group per snapshot plus an index, readable with plain h5py.

Layout of ``name.h5`` (format ``pydpm-trajectory``, version 1)::

    /                      attrs: format, format_version, created_by, dim, domain_lo, domain_hi
    /index/time  (S,)      f8, extendible: time of snapshot k [s]
    /index/step  (S,)      i8           time-step count
    /index/n_particles (S,) i8,  /index/n_contacts (S,) i8
    /snapshots/000000/     attrs: time, step, dim, domain_lo, domain_hi, gravity, elastic_energy,
                           lees_edwards (flow axis, gradient axis, offset; only under
                           Lees-Edwards)
        particles/position (n,3) velocity angular_velocity force orientation (n,3) f8,
                  radius mass inertia (n,) f8, species (n,) i4, id (n,) i8, fixed (n,) bool
        contacts/i j (c,) i8, point normal force tangential_force (c,3) f8,
                 overlap tangential_overlap normal_force (c,) f8
        energies           attrs only (if the snapshot had energies)
        walls/000/vertices (v,3) f8, triangles (t,3) i8, attr name
    /snapshots/000001/ ...

Group names are the snapshot number, zero-padded to six digits (more digits beyond 999999); the
index order is the snapshot order. Non-empty datasets are chunked and compressed (``lzf`` by
default, or ``gzip`` with a level, with the shuffle filter). Snapshot ``k`` in plain h5py::

    f["snapshots/%06d/particles/position" % k][:]

The file is flushed after every snapshot; to read it while a run is still writing, open it with
``h5py.File(path, "r", locking=False)`` (HDF5 file locking refuses a second open otherwise).
``HDF5(name, append=True)`` continues an existing file (restarts); :meth:`HDF5.discard_after`
drops the snapshots written after the restart time.

Cost: compression of full-precision floats is the main expense (1e5 particles: about 0.35 s per
snapshot with lzf, 0.04 s with ``compression=None``, on the development machine); random
mantissas compress to ~90 %, integer and zero arrays far better.
"""
from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from .. import __version__
from ..errors import ConfigurationError
from .snapshot import (ContactArrays, FileFormatError, ParticleArrays, Snapshot, WallSurface,
                       Writer)

__all__ = ["HDF5", "Trajectory", "read_hdf5", "FORMAT_NAME", "FORMAT_VERSION"]

FORMAT_NAME = "pydpm-trajectory"
FORMAT_VERSION = 1
PARTICLE_FIELDS = ("position", "velocity", "angular_velocity", "radius", "mass", "inertia",
                   "species", "id", "force", "fixed", "orientation")
CONTACT_FIELDS = ("i", "j", "point", "overlap", "tangential_overlap", "normal", "force",
                  "normal_force", "tangential_force")
INDEX_FIELDS = (("time", np.float64), ("step", np.int64), ("n_particles", np.int64),
                ("n_contacts", np.int64))
COMPRESSIONS = ("lzf", "gzip", None)


def _h5path(name) -> Path:
    p = Path(name)
    return p if p.suffix in (".h5", ".hdf5") else Path(f"{name}.h5")


class HDF5(Writer):
    """Writer of an HDF5 trajectory; see the module docstring for the layout.

    Parameters
    ----------
    name : str
        Output prefix (``name.h5``) or a path ending in ``.h5`` / ``.hdf5``.
    compression : {'lzf', 'gzip', None}
    compression_level : int 0..9, optional
        gzip level (default 4); only with ``compression='gzip'``.
    contacts, walls : bool
        Store contacts / wall surfaces.
    append : bool
        Continue an existing file (it must be a pydpm trajectory) instead of overwriting it.
    every, every_steps : optional
        Save interval, see :class:`pydpm.io.snapshot.Writer`.
    """

    def __init__(self, name, *, compression="lzf", compression_level=None, contacts=True,
                 walls=True, append=False, every=None, every_steps=None):
        super().__init__(name, every=every, every_steps=every_steps)
        if compression not in COMPRESSIONS:
            raise ConfigurationError(f"compression must be one of 'lzf', 'gzip', None; "
                                     f"got {compression!r}")
        if compression_level is not None and (
                compression != "gzip" or isinstance(compression_level, bool)
                or not isinstance(compression_level, int) or not 0 <= compression_level <= 9):
            raise ConfigurationError("compression_level must be an integer 0..9 and is allowed "
                                     f"only with compression='gzip'; got {compression_level!r}")
        for key, val in (("contacts", contacts), ("walls", walls), ("append", append)):
            if not isinstance(val, bool):
                raise ConfigurationError(f"{key} must be True or False, got {val!r}")
        self.path = _h5path(self.name)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.compression = compression
        self.compression_opts = (compression_level if compression_level is not None else 4) \
            if compression == "gzip" else None
        self.store_contacts = contacts
        self.store_walls = walls
        if append and self.path.exists():
            self.file = h5py.File(self.path, "a")
            if self.file.attrs.get("format") != FORMAT_NAME:
                self.file.close()
                raise FileFormatError(f"{self.path}: append=True needs a {FORMAT_NAME} file")
        else:
            self.file = h5py.File(self.path, "w")
            self.file.attrs["format"] = FORMAT_NAME
            self.file.attrs["format_version"] = FORMAT_VERSION
            self.file.attrs["created_by"] = f"pydpm {__version__}"
            idx = self.file.create_group("index")
            for key, dt in INDEX_FIELDS:
                idx.create_dataset(key, shape=(0,), maxshape=(None,), dtype=dt, chunks=(1024,))
            self.file.create_group("snapshots")
            self.file.flush()

    def __len__(self):
        return self.file["index/time"].shape[0]

    def _dataset(self, group, key, a):
        a = np.ascontiguousarray(a)
        if a.size == 0:
            return group.create_dataset(key, data=a)
        return group.create_dataset(key, data=a, chunks=True, compression=self.compression,
                                    compression_opts=self.compression_opts,
                                    shuffle=self.compression is not None)

    def write(self, snapshot: Snapshot) -> None:
        """Append one snapshot and flush the file."""
        self._mark(snapshot)
        s = snapshot
        k = len(self)
        g = self.file["snapshots"].create_group(f"{k:06d}")
        for key, val in (("time", s.time), ("step", s.step), ("dim", s.dim),
                         ("domain_lo", s.domain_lo), ("domain_hi", s.domain_hi),
                         ("gravity", s.gravity), ("elastic_energy", s.elastic_energy)):
            g.attrs[key] = val
        if s.lees_edwards is not None:
            g.attrs["lees_edwards"] = np.array(s.lees_edwards, dtype=np.float64)
        gp = g.create_group("particles")
        for key in PARTICLE_FIELDS:
            self._dataset(gp, key, getattr(s.particles, key))
        if self.store_contacts:
            gc = g.create_group("contacts")
            for key in CONTACT_FIELDS:
                self._dataset(gc, key, getattr(s.contacts, key))
        if s.energies:
            ge = g.create_group("energies")
            for key, val in s.energies.items():
                ge.attrs[key] = val
        if self.store_walls and s.walls:
            gw = g.create_group("walls")
            for q, w in enumerate(s.walls):
                gq = gw.create_group(f"{q:03d}")
                gq.attrs["name"] = w.name
                self._dataset(gq, "vertices", w.vertices)
                self._dataset(gq, "triangles", w.triangles)
        for key, val in (("time", s.time), ("step", s.step), ("n_particles", s.n),
                         ("n_contacts", len(s.contacts))):
            d = self.file["index"][key]
            d.resize((k + 1,))
            d[k] = val
        self.file.attrs["dim"] = s.dim
        self.file.attrs["domain_lo"] = s.domain_lo
        self.file.attrs["domain_hi"] = s.domain_hi
        self.file.flush()

    def discard_after(self, time: float) -> int:
        """Delete the snapshots with time > ``time`` (before continuing a restarted run).

        Returns the number of snapshots deleted. (HDF5 does not shrink the file on disk.)
        """
        t = self.file["index/time"][:]
        over = np.nonzero(t > time)[0]
        keep = int(over[0]) if over.size else len(t)   # everything from the first later one
        for k in range(keep, len(t)):
            del self.file["snapshots"][f"{k:06d}"]
        for key, _ in INDEX_FIELDS:
            self.file["index"][key].resize((keep,))
        self.file.flush()
        return len(t) - keep

    def close(self) -> None:
        if self.file.id.valid:
            self._closed_len = len(self)
            self.file.close()
        super().close()

    # restart support: the number of complete snapshots
    def _state(self) -> dict:
        if not self.file.id.valid:
            return {"snapshots": self.__dict__.get("_closed_len", 0)}
        return {"snapshots": len(self)}

    def _set_state(self, st) -> None:
        keep = int(st.get("snapshots", 0))
        n = len(self)
        for name in list(self.file["snapshots"]):
            if name.isdigit() and int(name) >= keep:   # later or partly written snapshots
                del self.file["snapshots"][name]
        if n > keep:
            for key, _ in INDEX_FIELDS:
                self.file["index"][key].resize((keep,))
        self.file.flush()


class Trajectory:
    """Read access to an HDF5 trajectory: ``len``, indexing and iteration give Snapshots.

    ``times``, ``steps`` are the index arrays. Use as a context manager or call ``close()``.
    """

    def __init__(self, path):
        self.path = _h5path(path)
        try:
            self.file = h5py.File(self.path, "r")
        except OSError as exc:
            raise FileFormatError(f"{self.path}: cannot open as HDF5 ({exc})") from exc
        fmt = self.file.attrs.get("format")
        ver = self.file.attrs.get("format_version")
        if fmt != FORMAT_NAME:
            self.file.close()
            raise FileFormatError(f"{self.path}: attribute format is {fmt!r}, "
                                  f"expected {FORMAT_NAME!r}")
        if ver is None or int(ver) > FORMAT_VERSION:
            self.file.close()
            raise FileFormatError(f"{self.path}: format_version {ver!r} not supported "
                                  f"(this pydpm reads up to {FORMAT_VERSION})")
        self.times = self.file["index/time"][:]
        self.steps = self.file["index/step"][:]

    def __len__(self):
        return len(self.times)

    def __getitem__(self, k) -> Snapshot:
        if not isinstance(k, (int, np.integer)):
            raise TypeError("Trajectory indices must be integers")
        n = len(self)
        if not -n <= k < n:
            raise IndexError(f"snapshot {k} out of range (file has {n})")
        g = self.file["snapshots"][f"{k % n:06d}"]
        a = g.attrs
        parts = ParticleArrays(**{key: g["particles"][key][()] for key in PARTICLE_FIELDS})
        contacts = (ContactArrays(**{key: g["contacts"][key][()] for key in CONTACT_FIELDS})
                    if "contacts" in g else ContactArrays())
        energies = ({key: v.item() if hasattr(v, "item") else v
                     for key, v in g["energies"].attrs.items()} if "energies" in g else None)
        walls = []
        if "walls" in g:
            for q in sorted(g["walls"]):
                w = g["walls"][q]
                walls.append(WallSurface(str(w.attrs["name"]), w["vertices"][()],
                                         w["triangles"][()]))
        le = None
        if "lees_edwards" in a:
            v = np.asarray(a["lees_edwards"], dtype=np.float64)
            le = (int(v[0]), int(v[1]), float(v[2]))
        return Snapshot(float(a["time"]), int(a["step"]), int(a["dim"]), a["domain_lo"],
                        a["domain_hi"], a["gravity"], parts, contacts, energies,
                        float(a["elastic_energy"]), walls, lees_edwards=le)

    def __iter__(self):
        for k in range(len(self)):
            yield self[k]

    def close(self):
        self.file.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def read_hdf5(path) -> list[Snapshot]:
    """All snapshots of an HDF5 trajectory, as a list of Snapshots."""
    with Trajectory(path) as t:
        return list(t)
