"""Rotating drum: a cylinder about the z axis (gravity -y), end walls or periodic ends.

The drum wall is ``AxisymmetricIntersectionOfWalls.cylinder(R)`` (particles inside) whose body
origin sits on the axis, rotating with ``angular_velocity = (0, 0, omega)``. Its geometry is
invariant under that rotation, so ``bounding_radius()`` returns 0 and the rotation never trips
the Verlet skin (no rebuilds from the wall motion); the contact velocity of the wall surface,
``omega x (c - origin)``, still drags the particles. The end walls are planes with normals
along the axis, rotating with the drum (also invariant, bounding radius 0).
"""
from __future__ import annotations

import math

import numpy as np

from .. import _validation as V
from .._record import RecordsInit
from ..boundaries import CylinderRegion, InsertionBoundary, collision_dt
from ..distributions import make_distribution
from ..errors import ConfigurationError
from ..wallbase import InfinitePlane
from ..walls import AxisymmetricIntersectionOfWalls

__all__ = ["AngularVelocityRamp", "RotatingDrum"]


class AngularVelocityRamp(RecordsInit):
    """Boundary that sets ``wall.set_velocity(angular_velocity=omega(t) * axis)`` for each
    of ``walls``, with omega rising linearly from ``omega0`` at ``t0`` to ``omega1`` at ``t1``
    (rad/s, s), constant outside [t0, t1]. Each change recompiles the walls (a candidate
    rebuild; contact history is kept), hence the coarse default trigger (0.01 s). Stored in
    restart files as data (the walls by their index in ``sim.walls``)."""

    def __init__(self, walls, axis, omega1, omega0=0.0, t0=0.0, t1=None, every=0.01,
                 every_steps=None):
        self.walls = list(walls) if isinstance(walls, (list, tuple)) else [walls]
        a = V.vec3("axis", axis)
        if np.linalg.norm(a) == 0:
            raise ConfigurationError("axis: must be non-zero")
        self.axis = a / np.linalg.norm(a)
        self.omega0, self.omega1 = V.real("omega0", omega0), V.real("omega1", omega1)
        self.t0 = V.nonnegative("t0", t0)
        self.t1 = self.t0 if t1 is None else V.nonnegative("t1", t1)
        if self.t1 < self.t0:
            raise ConfigurationError(f"t1: must be >= t0 = {self.t0:g}, got {self.t1:g}")
        self.every = None if every_steps is not None else every
        self.every_steps = every_steps
        self._last = None

    def omega(self, t: float) -> float:
        """Prescribed rate (rad/s) at time t (s)."""
        if t < self.t0:
            return self.omega0
        if t >= self.t1:
            return self.omega1
        return self.omega0 + (t - self.t0) / (self.t1 - self.t0) * (self.omega1 - self.omega0)

    def state(self) -> dict:
        return {"last": self._last}

    def set_state(self, st) -> None:
        self._last = None if st.get("last") is None else float(st["last"])

    def apply(self, sim):
        w = self.omega(sim.time)
        if self._last is not None and w == self._last:
            return
        for wall in self.walls:
            wall.set_velocity(velocity=np.array(wall.velocity, copy=True),
                              angular_velocity=w * self.axis)
        self._last = w


class RotatingDrum:
    """Rotating drum builder.

    Parameters
    ----------
    radius, length : float
        Inner radius R and axial length L (m); the axis is z from 0 to L through the origin,
        gravity is set to -y.
    omega : float
        Rotation rate (rad/s, positive: counter-clockwise seen from +z).
    sizes, species :
        Particles: a size distribution, or a dict species -> distribution for a mixture (see
        :class:`pydpm.boundaries.InsertionBoundary`).
    count : int, optional
        Number of particles; or ``fill`` (fraction of the drum volume filled by the bulk at
        solid fraction 0.6).
    fractions_by : {"number", "volume"}
        How a species mix is read.
    ends : {"walls", "periodic"}
    ramp : float, optional
        Ramp omega up linearly from 0 over this time (s); default: set at once.
    start : float
        Time (s) at which the rotation starts (let the fill settle first).
    wall_species : optional
    """

    def __init__(self, radius, length, omega, sizes, species=0, count=None, fill=None,
                 fractions_by="number", ends="walls", ramp=None, start=0.0, wall_species=None,
                 seed=None):
        self.radius = V.positive("radius", radius)
        self.length = V.positive("length", length)
        self.omega = V.real("omega", omega)
        self.sizes = sizes
        self.species = species
        if (count is None) == (fill is None):
            raise ConfigurationError("count/fill: give exactly one")
        self.count = None if count is None else V.integer("count", count, 0)
        self.fill = None if fill is None else V.real("fill", fill, 0.0, 0.6, lo_open=True)
        self.fractions_by = fractions_by
        self.ends = V.choice("ends", ends, {"walls", "periodic"})
        self.ramp = None if ramp is None else V.positive("ramp", ramp)
        self.start = V.nonnegative("start", start)
        first = next(iter(species)) if isinstance(species, dict) else species
        self.wall_species = first if wall_species is None else wall_species
        self.seed = seed
        self.walls = []
        self.inserter = None
        self.driver = None

    @property
    def critical_omega(self) -> float:
        """sqrt(g / R) (rad/s): above it a particle on the wall is carried over the top."""
        return math.sqrt(9.81 / self.radius)

    def froude(self, g=9.81) -> float:
        """Fr = omega^2 R / g."""
        return self.omega ** 2 * self.radius / g

    def install(self, sim):
        from . import configure
        R, L = self.radius, self.length
        dists = ({k: make_distribution(v) for k, v in self.sizes.items()}
                 if isinstance(self.sizes, dict) else make_distribution(self.sizes))
        names = list(self.species) if isinstance(self.species, dict) else [self.species]
        dlist = list(dists.values()) if isinstance(dists, dict) else [dists]
        rmin = min(d.r_min for d in dlist)
        dt = min(collision_dt(sim.species, (dists[s] if isinstance(dists, dict) else dists), s,
                              wall_species=(self.wall_species,)) for s in names)
        periodic = (False, False, self.ends == "periodic")
        configure(sim, ((-R, -R, 0.0), (R, R, L)), periodic, dt=dt, r_min=rmin,
                  r_max=max(d.r_max for d in dlist))
        g = float(np.linalg.norm(sim.gravity)) or 9.81
        sim.set_gravity((0.0, -g, 0.0))
        ws = self.wall_species
        self.walls.append(sim.add_wall(AxisymmetricIntersectionOfWalls.cylinder(
            R, inside=True, species=ws, name="drum")))
        if self.ends == "walls":
            self.walls.append(sim.add_wall(InfinitePlane((0, 0, 1), (0, 0, 0), species=ws,
                                                         name="end0")))
            self.walls.append(sim.add_wall(InfinitePlane((0, 0, -1), (0, 0, L), species=ws,
                                                         name="end1")))
        region = CylinderRegion((0, 0, 0), (0, 0, 1), R, 0.0, L)
        ins = InsertionBoundary(region, dists, species=self.species, count=1,
                                fractions_by=self.fractions_by)
        n = self.count
        if n is None:
            n = int(self.fill * 0.6 * math.pi * R * R * L / ins.mean_volume)
        self.inserter = InsertionBoundary(region, dists, species=self.species, count=n,
                                          fractions_by=self.fractions_by, max_failed=200,
                                          every=0.02, seed=self.seed)
        self.inserter.apply(sim)
        sim.boundaries.append(self.inserter)
        t1 = self.start + (self.ramp or 0.0)
        self.driver = AngularVelocityRamp(self.walls, (0, 0, 1), self.omega, 0.0, self.start,
                                          t1)
        sim.boundaries.append(self.driver)
        return self

    def bed_coordinates(self, sim):
        """Distance (m) of each particle from the bed's centre of mass in the drum
        cross-section (x, y): small particles in the core have small values."""
        x = sim.particles.position[:, :2]
        m = sim.particles.mass
        c = (m[:, None] * x).sum(axis=0) / m.sum()
        return np.linalg.norm(x - c, axis=1)
