"""Constructor recording: configuration objects (walls, writers, boundaries) remember the
arguments they were built with, so that a restart file can rebuild them as data.

Nothing read from a file is executed: a rebuilt object's class must be a subclass of
``RecordsInit`` defined in a ``pydpm`` module (checked), and its arguments are plain values.
"""
from __future__ import annotations

import contextlib
import contextvars
import functools
import importlib

import numpy as np

from .errors import RestartError


class RecordsInit:
    """Mixin: the outermost ``__init__`` call stores its arguments in ``self._init_args``."""

    def __init_subclass__(cls, **kw):
        super().__init_subclass__(**kw)
        init = cls.__dict__.get("__init__")
        if init is None or getattr(init, "_records", False):
            return

        @functools.wraps(init)
        def wrapped(self, *args, **kwargs):
            if "_init_args" not in self.__dict__:
                self.__dict__["_init_args"] = (args, dict(kwargs))
            init(self, *args, **kwargs)

        wrapped._records = True
        cls.__init__ = wrapped

    def init_config(self) -> dict:
        """{"class": dotted name, "args": [...], "kwargs": {...}} with plain values."""
        args, kwargs = self.__dict__.get("_init_args", ((), {}))
        return {"class": f"{type(self).__module__}.{type(self).__qualname__}",
                "args": [plain(a) for a in args],
                "kwargs": {k: plain(v) for k, v in kwargs.items()}}


# Wall references: while a simulation's configuration is stored or rebuilt, a wall that an
# object refers to (a servo's piston, a drum's rotating cylinder) is stored as its index in
# ``sim.walls`` ({"__wall__": k}) and rebuilt as that very wall, not as a detached copy.
_WALLS = contextvars.ContextVar("pydpm_wall_references", default=None)


@contextlib.contextmanager
def wall_references(walls):
    """Within the block, ``plain`` stores members of ``walls`` by index and ``unplain``
    resolves {"__wall__": k} to ``walls[k]``."""
    walls = list(walls)
    token = _WALLS.set((walls, {id(w): k for k, w in enumerate(walls)}))
    try:
        yield
    finally:
        _WALLS.reset(token)


def plain(v):
    """A JSON-friendly copy of v (arrays to lists, species to names); error for the rest."""
    ctx = _WALLS.get()
    if ctx is not None and id(v) in ctx[1] and ctx[0][ctx[1][id(v)]] is v:
        return {"__wall__": ctx[1][id(v)]}
    if v is None or isinstance(v, (bool, int, float, str)):
        return v
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (np.floating,)):
        return float(v)
    if isinstance(v, np.ndarray):
        return {"__array__": v.tolist(), "dtype": str(v.dtype)}
    if isinstance(v, (list, tuple)):
        return [plain(x) for x in v]
    if isinstance(v, dict):
        return {str(k): plain(x) for k, x in v.items()}
    if hasattr(v, "name") and type(v).__name__ == "Species":
        return v.name
    if isinstance(v, RecordsInit):
        return {"__object__": v.init_config()}
    if hasattr(v, "__fspath__"):
        return str(v)
    raise RestartError(f"cannot store a value of type {type(v).__name__} in a restart file")


def unplain(v):
    if isinstance(v, list):
        return [unplain(x) for x in v]
    if isinstance(v, dict):
        if "__array__" in v:
            return np.array(v["__array__"], dtype=np.dtype(v["dtype"]))
        if "__object__" in v:
            return build(v["__object__"])
        if "__wall__" in v:
            ctx = _WALLS.get()
            k = v["__wall__"]
            if ctx is None or not isinstance(k, int) or not 0 <= k < len(ctx[0]):
                raise RestartError(f"wall reference {k!r}: no such wall "
                                   f"({0 if ctx is None else len(ctx[0])} walls)")
            return ctx[0][k]
        return {k: unplain(x) for k, x in v.items()}
    return v


def resolve_class(name: str, base=None):
    """The configuration class called `name` (a pydpm module's attribute that subclasses
    ``base``, by default RecordsInit), else RestartError."""
    if not isinstance(name, str) or not name.startswith("pydpm.") or name.count(".") < 2:
        raise RestartError(f"class {name!r}: only pydpm classes can be rebuilt")
    mod, _, attr = name.rpartition(".")
    if not all(part.isidentifier() for part in name.split(".")):
        raise RestartError(f"class {name!r}: not a dotted name")
    try:
        obj = getattr(importlib.import_module(mod), attr)
    except (ImportError, AttributeError):
        raise RestartError(f"class {name!r}: no such pydpm class") from None
    if not (isinstance(obj, type) and issubclass(obj, base or RecordsInit)):
        raise RestartError(f"class {name!r}: not a configuration class")
    return obj


def build(cfg: dict, base=None):
    """Rebuild an object from ``init_config()`` output."""
    try:
        cls = resolve_class(cfg["class"], base)
        args = [unplain(a) for a in cfg.get("args", [])]
        kwargs = {k: unplain(v) for k, v in cfg.get("kwargs", {}).items()}
    except (KeyError, TypeError) as err:
        raise RestartError(f"malformed object description {cfg!r}: {err}") from None
    return cls(*args, **kwargs)
