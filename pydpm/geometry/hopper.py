"""Hopper / silo with an orifice, filled by insertion, discharging into a deletion boundary.

Frame: the orifice is centred at the origin in the plane z = 0, the hopper opens upward (+z),
gravity is -z. Shapes:

* ``"conical"`` (3D): a cone from radius D/2 at z = 0 to ``radius`` at the top of the cone
  (half-angle ``half_angle`` from the vertical; ``AxisymmetricIntersectionOfWalls.cone`` with a
  wall thickness, so the wall ends at the orifice rim), then a cylinder of ``radius`` up to
  ``height``; ``half_angle=90`` gives a flat-bottomed cylindrical silo (a revolved flat plate
  with a circular hole).
* ``"wedge"`` (quasi-2D): two inclined slabs (``IntersectionOfWalls`` prisms) with a slit of
  width D, vertical planes at x = +-radius above, and front/back planes at y = +-depth/2 (or
  periodic y).

A shutter plate just below z = 0 closes the orifice while filling; :meth:`Hopper.open` removes
it (``Simulation.remove_wall``) or slides it sideways out of the way. Particles below
``z = -drop`` are removed by ``hopper.outlet`` (a DeletionBoundary whose time series gives the
discharge rate), and ``keep=N`` refills at the top to keep N particles.
"""
from __future__ import annotations

import math

import numpy as np

from .. import _validation as V
from ..boundaries import (
    BoxRegion,
    CylinderRegion,
    DeletionBoundary,
    InsertionBoundary,
    collision_dt,
)
from ..distributions import make_distribution
from .._record import RecordsInit
from ..errors import ConfigurationError, RestartError
from ..wallbase import InfinitePlane, rotation_matrix
from ..walls import AxisymmetricIntersectionOfWalls, IntersectionOfWalls

__all__ = ["Hopper"]


class _ShutterMotion(RecordsInit):
    """Slides the shutter sideways (along ``direction``) at ``speed`` until it has moved
    ``travel``, then stops it (a moving wall forces frequent candidate rebuilds). Stored in
    restart files as data (the shutter by its index in ``sim.walls``)."""

    every_steps = 20

    def __init__(self, wall, direction, speed, travel):
        self.wall, self.direction, self.speed, self.travel = wall, direction, speed, travel
        self.start = np.array(wall.position, copy=True)
        self.phase = "closed"

    def open(self):
        self.start = np.array(self.wall.position, copy=True)
        self.wall.set_velocity(self.speed * self.direction)
        self.phase = "opening"

    def state(self) -> dict:
        return {"start": [float(x) for x in self.start], "phase": self.phase}

    def set_state(self, st) -> None:
        if st.get("phase") not in ("closed", "opening", "open"):
            raise RestartError(f"shutter phase: 'closed', 'opening' or 'open', got "
                               f"{st.get('phase')!r}")
        self.start = np.array(st["start"], float)
        self.phase = st["phase"]

    def apply(self, sim):
        if self.phase == "opening" and \
                (self.wall.position - self.start) @ self.direction >= self.travel:
            self.wall.set_velocity((0.0, 0.0, 0.0))
            self.phase = "open"


class Hopper:
    """Hopper or silo builder.

    Parameters
    ----------
    orifice : float
        Orifice diameter D (m) (slit width for the wedge).
    radius : float
        Radius of the silo section above the cone (m) (half-width for the wedge).
    height : float
        Top of the walls (m above the orifice).
    sizes, species :
        Particles (see :class:`pydpm.boundaries.InsertionBoundary`).
    count : int
        Particles to fill in.
    half_angle : float
        Hopper half-angle from the vertical (degrees, 0 < angle <= 90; 90: flat bottom).
    shape : {"conical", "wedge"}
    depth : float, optional
        Wedge thickness in y (m), default 5 mean diameters.
    periodic_depth : bool
        Wedge: periodic in y instead of front/back walls.
    wall_species : optional
        Default the first particle species.
    drop : float
        Particles below z = -drop are removed (m; default 2 orifice diameters).
    keep : bool
        Refill at the top to keep ``count`` particles (steady discharge).
    fill_region : region, optional
        Default: the silo section from ``fill_bottom`` to ``height``.
    thickness : float
        Wall thickness (m) of the cone / wedge slabs (default 2 mean diameters).
    """

    def __init__(self, orifice, radius, height, sizes, species=0, count=1000, half_angle=30.0,
                 shape="conical", depth=None, periodic_depth=False, wall_species=None,
                 drop=None, keep=False, fill_region=None, thickness=None, insert_every=None,
                 position=(0.0, 0.0, 0.0), axis=(0.0, 0.0, 1.0), outlet=True, seed=None):
        self.orifice = V.positive("orifice", orifice)
        self.radius = V.positive("radius", radius)
        if self.radius <= 0.5 * self.orifice:
            raise ConfigurationError(f"radius: must exceed orifice/2 = {0.5 * self.orifice:g}")
        self.height = V.positive("height", height)
        self.sizes = make_distribution(sizes)
        self.species = species
        self.count = V.integer("count", count, 0)
        self.half_angle = V.real("half_angle", half_angle, 0.0, 90.0, lo_open=True)
        self.shape = V.choice("shape", shape, {"conical", "wedge"})
        d = 2 * self.sizes.mean_radius()
        self.depth = 5 * d if depth is None else V.positive("depth", depth)
        self.periodic_depth = bool(periodic_depth)
        first = next(iter(species)) if isinstance(species, dict) else species
        self.wall_species = first if wall_species is None else wall_species
        self.drop = 2 * self.orifice if drop is None else V.positive("drop", drop)
        self.keep = bool(keep)
        self.thickness = 2 * d if thickness is None else V.positive("thickness", thickness)
        self.fill_region = fill_region
        self.insert_every = insert_every
        self.seed = seed
        self.position = V.vec3("position", position)
        ax = V.vec3("axis", axis)
        if np.linalg.norm(ax) == 0:
            raise ConfigurationError("axis: must be non-zero")
        self.axis = ax / np.linalg.norm(ax)
        ez = np.array([0.0, 0.0, 1.0])
        c = np.cross(ez, self.axis)
        if np.linalg.norm(c) < 1e-14:
            self.rotation = np.eye(3) if self.axis[2] > 0 else rotation_matrix((1, 0, 0), math.pi)
        else:
            self.rotation = rotation_matrix(c, math.acos(np.clip(self.axis[2], -1.0, 1.0)))
        self.tilted = not np.allclose(self.rotation, np.eye(3))
        if self.tilted and self.shape == "wedge":
            raise ConfigurationError("axis: a wedge hopper must be upright (axis = z)")
        self.with_outlet = bool(outlet)
        self.walls = []
        self.shutter = None
        self.outlet = None
        self.inserter = None
        self._motion = None
        self.cone_top = self._cone_top()
        if self.cone_top >= self.height:
            raise ConfigurationError(f"height: must exceed the cone top {self.cone_top:g} m")

    def _cone_top(self):
        if self.half_angle >= 90.0:
            return 0.0
        return (self.radius - 0.5 * self.orifice) / math.tan(math.radians(self.half_angle))

    # --------------------------------------------------------------------------- walls
    def _conical_walls(self):
        R, r0, zc, t = self.radius, 0.5 * self.orifice, self.cone_top, self.thickness
        ws = self.wall_species
        pose = dict(position=self.position, rotation=self.rotation)
        walls = []
        if self.half_angle >= 90.0:
            # flat plate with a hole: solid {r >= D/2, -t <= z <= 0}
            walls.append(AxisymmetricIntersectionOfWalls(
                [(0.0, 1.0), (-1.0, 0.0), (0.0, -1.0)], [(0.0, 0.0), (r0, 0.0), (0.0, -t)],
                species=ws, name="bottom", **pose))
        else:
            walls.append(AxisymmetricIntersectionOfWalls.cone(r0, 0.0, R, zc, thickness=t,
                                                              species=ws, name="cone", **pose))
        walls.append(AxisymmetricIntersectionOfWalls(
            [(-1.0, 0.0), (0.0, -1.0)], [(R, 0.0), (0.0, zc)], species=ws, name="silo", **pose))
        return walls

    def _wedge_walls(self):
        R, r0, zc, t = self.radius, 0.5 * self.orifice, self.cone_top, self.thickness
        ws = self.wall_species
        Rot = rotation_matrix((1.0, 0.0, 0.0), -0.5 * math.pi)   # body z -> world y
        Y = self.depth
        walls = []
        for s in (1.0, -1.0):
            top = max(zc, 1e-9 * R)
            poly = [(r0, 0.0), (R, -top), (R + t, -top), (r0 + t, 0.0)] if zc > 0 else \
                [(r0, 0.0), (R + t, 0.0), (R + t, t), (r0, t)]
            poly = np.array(poly) * np.array([s, 1.0])
            if zc == 0:
                poly[:, 1] = -poly[:, 1] + t
            walls.append(IntersectionOfWalls.prism(poly, -Y, Y, rotation=Rot, species=ws,
                                                   position=self.position,
                                                   name=f"wedge{'+' if s > 0 else '-'}"))
        o = self.position
        walls.append(InfinitePlane((1, 0, 0), o + (-R, 0, 0), species=ws, name="side-"))
        walls.append(InfinitePlane((-1, 0, 0), o + (R, 0, 0), species=ws, name="side+"))
        if not self.periodic_depth:
            walls.append(InfinitePlane((0, 1, 0), o + (0, -0.5 * Y, 0), species=ws,
                                       name="front"))
            walls.append(InfinitePlane((0, -1, 0), o + (0, 0.5 * Y, 0), species=ws,
                                       name="back"))
        return walls

    # --------------------------------------------------------------------------- install
    def domain(self):
        R, t = self.radius, self.thickness
        lo = np.array([-R - t, -R - t, -self.drop - 2 * self.sizes.r_max])
        hi = np.array([R + t, R + t, self.height])
        if self.shape == "wedge":
            lo[1], hi[1] = -0.5 * self.depth, 0.5 * self.depth
        if self.tilted:
            ext = R + t + self.height + self.drop
            return self.position - ext, self.position + ext
        return lo + self.position, hi + self.position

    def install(self, sim, closed=True, configure=True):
        """Add walls, shutter (``closed=True``), fill inserter and outlet to ``sim``;
        ``configure=False`` leaves domain, periodic axes and dt of ``sim`` alone (a hopper
        added to another builder's scene)."""
        from . import configure as _configure
        names = list(self.species) if isinstance(self.species, dict) else [self.species]
        dt = min(collision_dt(sim.species, self.sizes, s, wall_species=(self.wall_species,))
                 for s in names)
        per = (False, self.shape == "wedge" and self.periodic_depth, False)
        if configure:
            _configure(sim, self.domain(), per, dt=dt, r_min=self.sizes.r_min,
                       r_max=self.sizes.r_max)
        elif sim._dt is None:
            sim.dt = dt
        walls = self._conical_walls() if self.shape == "conical" else self._wedge_walls()
        self.walls = sim.add_walls(walls)
        if closed:
            # a bounded plate under the orifice (an infinite plane would cut through
            # whatever lies below the hopper), slid sideways to open
            r0, t = 0.5 * self.orifice, self.thickness
            if self.shape == "conical":
                plate = AxisymmetricIntersectionOfWalls.cylinder(
                    r0 + t, inside=False, z0=-t, z1=0.0, species=self.wall_species,
                    position=self.position, rotation=self.rotation, name="shutter")
            else:
                o = self.position
                plate = IntersectionOfWalls.box(o + (-r0 - t, -self.depth, -t),
                                                o + (r0 + t, self.depth, 0.0),
                                                species=self.wall_species, name="shutter")
            self.shutter = sim.add_wall(plate)
            self._motion = _ShutterMotion(self.shutter, self.rotation[:, 0], 1.0,
                                          2.2 * (r0 + t))
            sim.boundaries.append(self._motion)
        if self.with_outlet:
            self.outlet = DeletionBoundary(point=self.position - self.drop * self.axis,
                                           normal=-self.axis, every_steps=50)
            sim.boundaries.append(self.outlet)
        region = self.fill_region
        if region is None:
            z0 = self.cone_top
            if self.shape == "conical":
                region = CylinderRegion(self.position, self.axis, self.radius, max(z0, 0.0),
                                        self.height)
            else:
                region = BoxRegion(self.position + (-self.radius, -0.5 * self.depth, z0),
                                   self.position + (self.radius, 0.5 * self.depth, self.height))
        every = self.insert_every
        if every is None:
            every = max(0.5 * math.sqrt(2 * self.sizes.r_max * 4 / 9.81), 20 * sim.dt)
        kw = dict(keep=self.count) if self.keep else dict(count=self.count)
        self.inserter = InsertionBoundary(region, self.sizes, species=self.species,
                                          max_failed=30, every=every, seed=self.seed, **kw)
        self.inserter.apply(sim)
        sim.boundaries.append(self.inserter)
        return self

    def open(self, sim, mode="remove"):
        """Open the orifice: ``mode="remove"`` (default) takes the shutter plate away at once
        (``sim.remove_wall``: the particles on it start to fall in the next step);
        ``"slide"`` slides it sideways at 1 m/s and stops it clear of the orifice (a moving
        wall: frequent candidate rebuilds while it moves)."""
        mode = V.choice("mode", mode, {"remove", "slide"})
        if self.shutter is None or self._motion.phase != "closed":
            return
        if mode == "slide":
            self._motion.open()
            return
        sim.remove_wall(self.shutter)
        self._motion.phase = "open"
        if self._motion in sim.boundaries:
            sim.boundaries.remove(self._motion)

    def discharge_rate(self, t0=None, t1=None) -> float:
        """Mass-flow rate through the outlet (kg/s), least squares over [t0, t1]."""
        return self.outlet.mass_flow_rate(t0, t1)
