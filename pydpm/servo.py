"""Servo-controlled walls: walls whose velocity is set by a controller between blocks.

Both controllers are boundary objects (``sim.boundaries.append(servo)``): ``apply(sim)`` runs
between compiled blocks on the servo's own trigger (``every_steps`` steps, or ``every``
seconds), reads a measurement, and sets the wall's velocity along ``axis`` with
``wall.set_velocity``; the wall then moves at that constant velocity until the next call.

* :class:`ForceControlledWall`: the measurement is the normal force the particles exert on the
  wall, ``F = -wall.force . axis`` (N; the wall force is accumulated by the engine in the last
  step of the block);
* :class:`PressureControlledWall`: the measurement is a pressure (Pa): the wall force divided
  by an ``area``, or, without an area, the coarse-grained stress in a slab of the packing next
  to the wall (``measure="normal"``: ``sigma_nn``; ``"pressure"``: ``tr(sigma)/3``), so that the
  pressure inside the material, not the wall position, is controlled.

Control law (proportional, with a speed limit)::

    v = clip(gain * (target - measured), -max_speed, max_speed) * axis

``axis`` is the unit direction in which the wall moves to compress the packing; for an
:class:`~pydpm.wallbase.InfinitePlane` the default is its normal (toward the particles). Choice
of the gain: with ``K`` the stiffness of the packing against the wall (N/m, roughly the contact
stiffness times the contacts per layer divided by the number of layers), the measured force
relaxes toward the target with time constant ``1/(K gain)``; keep it well above the contact
duration ``t_c`` (``10-50 t_c``) and the controller interval well below it. A pressure gain is
in m/s/Pa (the force gain divided by the area).
"""
from __future__ import annotations

import math

import numpy as np

from . import _validation as V
from ._record import RecordsInit
from .errors import ConfigurationError
from .wallbase import MOTION_VELOCITY, Wall

__all__ = ["ForceControlledWall", "PressureControlledWall"]

_AXES = {0: "X", 1: "Y", 2: "Z"}


def _finite_positive(name, value):
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigurationError(f"{name}: expected a positive number, got {value!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise ConfigurationError(f"{name}: expected a positive finite number, got {value!r}")
    return v


class _Servo(RecordsInit):
    """Shared part: wall, axis, gain, speed limit, trigger, history. Stored in restart files
    as data (the wall by its index in ``sim.walls``), its history with it."""

    def __init__(self, wall, target, axis, gain, max_speed, every_steps, every, what):
        if not isinstance(wall, Wall):
            raise ConfigurationError(f"wall: expected a pydpm wall, got {wall!r}")
        self.wall = wall
        try:
            self.target = float(target)
        except (TypeError, ValueError):
            raise ConfigurationError(f"{what}: expected a number, got {target!r}") from None
        if not math.isfinite(self.target):
            raise ConfigurationError(f"{what}: must be finite, got {target!r}")
        if axis is None:
            n = getattr(wall, "normal", None)
            if n is None:
                raise ConfigurationError("axis: required for walls without a normal")
            axis = wall.rotation @ n
        ax = V.vec3("axis", axis)
        if np.linalg.norm(ax) == 0:
            raise ConfigurationError("axis: must be non-zero")
        self.axis = ax / np.linalg.norm(ax)
        self.gain = _finite_positive("gain", gain)
        self.max_speed = _finite_positive("max_speed", max_speed)
        if every is not None and every_steps is not None:
            raise ConfigurationError("every / every_steps: give at most one of them")
        self.every = None if every is None else _finite_positive("every", every)
        self.every_steps = None if every_steps is None else V.integer("every_steps",
                                                                      every_steps, 1)
        if self.every is None and self.every_steps is None:
            self.every_steps = 1
        self.times: list[float] = []
        self.measured: list[float] = []
        self.speeds: list[float] = []
        self.positions: list[float] = []

    def measure(self, sim) -> float:  # pragma: no cover - interface
        raise NotImplementedError

    def wall_force(self) -> float:
        """Normal force of the particles on the wall against the compression direction (N)."""
        return float(-np.dot(self.wall.force, self.axis))

    def apply(self, sim) -> None:
        """Measure, then set the wall velocity (boundary hook)."""
        if self.wall._sim is not sim:
            raise ConfigurationError("wall: the servo's wall is not a wall of this simulation")
        m = self.measure(sim)
        s = float(np.clip(self.gain * (self.target - m), -self.max_speed, self.max_speed))
        self._set_velocity(sim, s * self.axis)
        self.times.append(float(sim.time))
        self.measured.append(m)
        self.speeds.append(s)
        self.positions.append(float(np.dot(self.wall.position, self.axis)))

    def _set_velocity(self, sim, v):
        """Set the wall velocity. ``wall.set_velocity`` marks the walls for recompilation,
        which rebuilds the candidate lists at the next block; once the wall moves with a
        constant velocity, its ``velocity`` is a view of the engine's wall buffer (see
        ``Simulation._sync_walls_from_engine``) and is written in place instead."""
        w = self.wall
        if w.motion == MOTION_VELOCITY and not sim._walls_dirty and \
                np.shares_memory(w.velocity, sim.engine.wall_views()["velocity"]):
            w.velocity[...] = v
        else:
            w.set_velocity(v, np.array(w.angular_velocity, copy=True))

    def state(self) -> dict:
        """The controller's history, as plain data (restart files)."""
        return {"times": list(self.times), "measured": list(self.measured),
                "speeds": list(self.speeds), "positions": list(self.positions)}

    def set_state(self, st) -> None:
        for key in ("times", "measured", "speeds", "positions"):
            setattr(self, key, [float(x) for x in st.get(key, [])])

    def history(self) -> dict:
        """Times (s), measurements, speeds along axis (m/s), wall position along axis (m)."""
        return {"time": np.array(self.times), "measured": np.array(self.measured),
                "speed": np.array(self.speeds), "position": np.array(self.positions)}

    def stop(self) -> None:
        """Halt the wall (velocity zero)."""
        self.wall.set_velocity((0.0, 0.0, 0.0), self.wall.angular_velocity)


class ForceControlledWall(_Servo):
    """Wall moved along ``axis`` so that the particles' normal force on it tends to
    ``target_force`` (N).

    Parameters
    ----------
    wall : Wall
        A wall of the simulation (usually an InfinitePlane piston).
    target_force : float
        N, positive = compressive (particles pushing the wall back along ``-axis``).
    axis : 3-vector, optional
        Compression direction (default: the plane's normal, toward the particles).
    gain : float
        m/s per N of force error.
    max_speed : float
        m/s, speed limit (also the approach speed while there is no contact).
    every_steps, every : optional
        Controller interval (default every step).
    """

    def __init__(self, wall, target_force, axis=None, gain=1.0, max_speed=0.1, every_steps=None,
                 every=None):
        super().__init__(wall, target_force, axis, gain, max_speed, every_steps, every,
                         "target_force")

    def measure(self, sim) -> float:
        return self.wall_force()


class PressureControlledWall(_Servo):
    """Wall moved along ``axis`` so that a measured pressure tends to ``target_pressure`` (Pa).

    Parameters
    ----------
    wall : Wall
    target_pressure : float
        Pa, compression positive.
    area : float, optional
        m^2: measure the wall pressure ``F / area``. Without it the pressure is coarse-grained
        in a slab next to the wall (needs ``axis`` along x, y or z).
    gain : float
        m/s per Pa of pressure error.
    max_speed : float
        m/s.
    axis : 3-vector, optional
        Compression direction (default the plane's normal).
    width : float, optional
        CG cutoff (Lucy) in m; default the largest particle diameter.
    offset, thickness : float, optional
        The slab starts ``offset`` from the wall (default ``width``: one cutoff into the
        packing, past the layer next to the wall) and is ``thickness`` deep (default
        ``2 * width``), in m. The CG includes the wall contacts (boundary stress), so the
        slab may also touch the wall.
    n : int
        Grid points across the slab (averaged).
    measure : {"normal", "pressure"}
        ``sigma_nn`` (normal stress on planes parallel to the wall) or ``tr(sigma)/3``.
    domain : (lo, hi), optional
        Box whose cross-section averages the slab (default ``sim.domain`` or the bounding
        box); the slab limits replace its extent along the axis.
    every_steps, every : optional
        Controller interval (default every step).
    """

    def __init__(self, wall, target_pressure, area=None, gain=1e-6, max_speed=0.1, axis=None,
                 width=None, offset=None, thickness=None, n=5, measure="normal", domain=None,
                 every_steps=None, every=None):
        super().__init__(wall, target_pressure, axis, gain, max_speed, every_steps, every,
                         "target_pressure")
        self.area = None if area is None else _finite_positive("area", area)
        self.width = None if width is None else _finite_positive("width", width)
        self.offset = None if offset is None else V.nonnegative("offset", offset)
        self.thickness = None if thickness is None else _finite_positive("thickness",
                                                                         thickness)
        self.n = V.integer("n", n, 1)
        if measure not in ("normal", "pressure"):
            raise ConfigurationError(f"measure: 'normal' or 'pressure', got {measure!r}")
        self.measure_kind = measure
        self.domain = domain
        self.k = None
        if self.area is None:
            k = int(np.argmax(np.abs(self.axis)))
            if abs(abs(self.axis[k]) - 1.0) > 1e-12:
                raise ConfigurationError(
                    "axis: a coarse-grained pressure needs an axis along x, y or z "
                    f"(or give area=); got {self.axis}")
            self.k = k
        self.last_fields = None
        # a CG measurement reads sim.contacts(): ask the simulation to record the contacts in
        # the step before apply() (honoured once Simulation.run looks at boundaries too;
        # otherwise sim.contacts() evaluates them at the same state)
        self.needs_contacts = self.area is None

    def _slab(self, sim):
        from . import cg
        p = sim.particles
        w = self.width if self.width is not None else 2.0 * float(p.radius.max())
        off = w if self.offset is None else self.offset
        th = 2.0 * w if self.thickness is None else self.thickness
        k, sgn = self.k, float(np.sign(self.axis[self.k]))
        x0 = float(self.wall.position[k]) + sgn * off
        x1 = x0 + sgn * th
        lo, hi = self.domain if self.domain is not None else sim.bounding_box()
        lo, hi = np.array(lo, float), np.array(hi, float)
        a, b = min(x0, x1), max(x0, x1)
        lo[k], hi[k] = min(lo[k], a - w), max(hi[k], b + w)
        grid = cg.Grid(_AXES[k], domain=(lo, hi), n=self.n, min=[a], max=[b])
        return cg.CG(grid, cg.Lucy(w), periodic=sim.periodic)

    def measure(self, sim) -> float:
        if self.area is not None:
            return self.wall_force() / self.area
        from .cg.runtime import evaluate_simulation
        f = evaluate_simulation(self._slab(sim), sim)
        self.last_fields = f
        s = f.stress
        if self.measure_kind == "normal":
            vals = s[:, self.k, self.k]
        else:
            vals = np.trace(s, axis1=1, axis2=2) / 3.0
        return float(np.mean(vals))
