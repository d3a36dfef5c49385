"""Coordinates (which directions are resolved) and the regular grid of evaluation points.

Cartesian: ``O`` (fully averaged), ``X``, ``Y``, ``Z``, ``XY``, ``XZ``, ``YZ``, ``XYZ``; the
directions not named are averaged over the domain, i.e. the d-dimensional function is divided by
the domain lengths of the averaged directions (so that every field integrates over the domain to
the particle sum). Cylindrical about an axis (point ``origin``, direction ``axis``): ``R``
(averaged over angle and axial length) and ``RZ`` (averaged over angle); field components are
then in the local basis (e_R, e_theta, e_z). Cylindrical fields are shell averages: an item at
radius R_i adds ``phi_d(R - R_i [, z - z_i]) / (2 pi R [L_z])`` plus a mirror image at
``-R_i`` (so that no mass is lost at the axis), i.e. the content of the shell divided by its
volume; the 1/R factor makes fields within one cutoff of the axis grow like 1/R there. The
mirror carries the values seen through the axis: components with an odd number of R/theta
indices change sign (R-odd fields vanish on the axis). Gradients are the partial derivatives
d/dR, d/dz of the local-basis components; the divergences add the curvature terms. Mass, the
continuity equation (d rho/dt = -div p) and the axial momentum balance hold exactly (up to the
line-integral quadrature); the radial and hoop balance hold only to O(cutoff / R), as the shell
function divides by the grid point's radius, not the item's.

Grid points: ``n[k]`` points per resolved direction from ``min[k]`` to ``max[k]`` inclusive
(``numpy.linspace``; one point sits at the midpoint). Points are ordered in C order, the last
resolved direction fastest; :meth:`Grid.reshape` turns ``(npoints, ...)`` into
``(n0, n1, ..., ...)``.
"""
from __future__ import annotations

import numpy as np

from ..errors import ConfigurationError

__all__ = ["COORDINATES", "Grid"]

COORDINATES = {
    "O": (), "X": (0,), "Y": (1,), "Z": (2,), "XY": (0, 1), "XZ": (0, 2), "YZ": (1, 2),
    "XYZ": (0, 1, 2), "R": (0,), "RZ": (0, 2),
}
AXIS_NAMES = {"O": (), "X": ("x",), "Y": ("y",), "Z": ("z",), "XY": ("x", "y"),
              "XZ": ("x", "z"), "YZ": ("y", "z"), "XYZ": ("x", "y", "z"), "R": ("r",),
              "RZ": ("r", "z")}


def _vec3(name, value):
    try:
        v = np.asarray(value, dtype=float).reshape(3)
    except (TypeError, ValueError):
        raise ConfigurationError(f"{name} must be a 3-vector of finite numbers, got {value!r}")
    if not np.all(np.isfinite(v)):
        raise ConfigurationError(f"{name} must be a 3-vector of finite numbers, got {value!r}")
    return v


class Grid:
    """Evaluation points for one coordinate system.

    Parameters
    ----------
    coordinates : str
        One of ``O X Y Z XY XZ YZ XYZ R RZ``.
    domain : (lo (3,), hi (3,))
        Domain box (m). Averaged Cartesian directions divide by ``hi - lo``; for ``R`` the
        axial length is the domain extent along ``axis``.
    n : int or sequence of int
        Points per resolved direction (>= 1).
    min, max : sequence of float, optional
        Bounds per resolved direction (m); default the domain (for R: ``(0, radius)`` shifted
        to cell centres, as the shell volume 2 pi R vanishes on the axis).
    origin, axis : 3-vectors, optional
        Cylinder axis for ``R``/``RZ`` (default the z axis through the domain centre).
    """

    def __init__(self, coordinates="XYZ", domain=None, n=10, min=None, max=None,
                 origin=None, axis=(0.0, 0.0, 1.0)):
        if coordinates not in COORDINATES:
            raise ConfigurationError(
                f"coordinates must be one of {list(COORDINATES)}, got {coordinates!r}")
        if domain is None:
            raise ConfigurationError("domain must be (lo, hi) with lo < hi, got None")
        lo, hi = _vec3("domain lo", domain[0]), _vec3("domain hi", domain[1])
        if not np.all(hi > lo):
            raise ConfigurationError(f"domain must have lo < hi on every axis, got {lo}, {hi}")
        self.coordinates = coordinates
        self.lo, self.hi = lo, hi
        self.cylindrical = coordinates in ("R", "RZ")
        self.dims = np.array(COORDINATES[coordinates], dtype=np.int32)
        self.axis_names = AXIS_NAMES[coordinates]
        d = len(self.dims)
        self.dim = d
        if self.cylindrical:
            self.origin = 0.5 * (lo + hi) if origin is None else _vec3("origin", origin)
            ax = _vec3("axis", axis)
            if np.linalg.norm(ax) == 0.0:
                raise ConfigurationError("axis must be a nonzero 3-vector")
            self.axis = ax / np.linalg.norm(ax)
            corners = np.array([[a, b, c] for a in (lo[0], hi[0]) for b in (lo[1], hi[1])
                                for c in (lo[2], hi[2])])
            rel = corners - self.origin
            z = rel @ self.axis
            self.zrange = (float(z.min()), float(z.max()))
            rmax = float(np.linalg.norm(rel - np.outer(z, self.axis), axis=1).max())
        for name, val in (("n", n), ("min", min), ("max", max)):
            k = np.size(val) if val is not None else 1
            if d and k not in (1, d):
                raise ConfigurationError(
                    f"{name} takes 1 or {d} value(s) for coordinates {self.coordinates}, "
                    f"got {k}: {val!r}")
        nn = np.broadcast_to(np.asarray(n), (d,)) if d else np.zeros(0, int)
        if d and (not np.all(np.equal(np.mod(nn, 1), 0)) or np.any(nn < 1)):
            raise ConfigurationError(f"n must be integers >= 1 per resolved direction, got {n!r}")
        self.n = nn.astype(np.int32).copy()
        if min is None:
            if self.cylindrical:
                dflt = [rmax / (2 * self.n[0])] + ([self.zrange[0]] if d == 2 else [])
            else:
                dflt = lo[self.dims]
            mn = np.array(dflt, dtype=float)
        else:
            mn = np.broadcast_to(np.asarray(min, dtype=float), (d,)).copy()
        if max is None:
            if self.cylindrical:
                dflt = [rmax - rmax / (2 * self.n[0])] + ([self.zrange[1]] if d == 2 else [])
            else:
                dflt = hi[self.dims]
            mx = np.array(dflt, dtype=float)
        else:
            mx = np.broadcast_to(np.asarray(max, dtype=float), (d,)).copy()
        if d and not (np.all(np.isfinite(mn)) and np.all(np.isfinite(mx)) and np.all(mx >= mn)):
            raise ConfigurationError(f"grid bounds need min <= max, got min={mn}, max={mx}")
        if self.cylindrical and mn[0] <= 0.0:
            raise ConfigurationError(
                f"min radius must be > 0 (the shell volume vanishes on the axis), got {mn[0]}")
        self.min, self.max = mn, mx
        self.axes = [np.linspace(mn[k], mx[k], self.n[k]) if self.n[k] > 1
                     else np.array([0.5 * (mn[k] + mx[k])]) for k in range(d)]
        self.gmin = np.array([a[0] for a in self.axes], dtype=float)
        self.gh = np.array([(a[-1] - a[0]) / (len(a) - 1) if len(a) > 1 else 0.0
                            for a in self.axes], dtype=float)
        self.shape = tuple(int(k) for k in self.n)
        self.npoints = int(np.prod(self.shape)) if d else 1

    @property
    def averaged_length(self) -> float:
        """Product of the domain lengths of the averaged Cartesian directions (m^(3-d))."""
        if self.cylindrical:
            return (self.zrange[1] - self.zrange[0]) if self.coordinates == "R" else 1.0
        L = self.hi - self.lo
        return float(np.prod([L[k] for k in range(3) if k not in self.dims]))

    @property
    def points(self) -> np.ndarray:
        """Coordinates of the grid points, shape (npoints, d), C order."""
        if self.dim == 0:
            return np.zeros((1, 0))
        mesh = np.meshgrid(*self.axes, indexing="ij")
        return np.stack([m.ravel() for m in mesh], axis=1)

    def reshape(self, a):
        """(npoints, ...) -> (n0, ..., n_{d-1}, ...)."""
        a = np.asarray(a)
        return a.reshape(self.shape + a.shape[1:])

    def __repr__(self):
        return f"Grid({self.coordinates!r}, n={self.n.tolist()}, min={self.min.tolist()}, " \
               f"max={self.max.tolist()})"
