"""Simulation: orchestrates handlers, time stepping, triggers, writers and callbacks.

The Simulation owns no physics: particle state lives in the ParticleHandler, laws in the
SpeciesMatrix, geometry in the walls, the time loop in the compiled Engine, I/O in writers.
"""
from __future__ import annotations

import gc as _gc
import math
import sys
import time as _time
import warnings

import numpy as np

from . import _validation as V
from ._ext.engine import Engine
from .errors import ConfigurationError, SimulationError, UnstableTimeStepWarning
from .particles import ParticleHandler
from .species import SpeciesMatrix
from .wallbase import Wall


def _install_stop_handlers(sim):
    """During a run, SIGINT (Ctrl-C) and SIGTERM only ask the run to stop: the run loop raises
    KeyboardInterrupt between blocks of steps, at a clean step boundary after the writers, so
    the interrupt never lands inside a rebuild, a writer or a finaliser (where Python would
    swallow it). A second signal before that raises at once. Main thread only; returns the
    previous handlers."""
    import signal
    import threading
    if threading.current_thread() is not threading.main_thread():
        return None

    def handler(signum, frame):
        if sim._stop_signal is not None:
            raise KeyboardInterrupt(signal.Signals(signum).name)
        sim._stop_signal = signum
    old = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            old[sig] = signal.signal(sig, handler)
        except (ValueError, OSError):  # pragma: no cover
            pass
    return old


def _restore_stop_handlers(old):
    import signal
    for sig, h in (old or {}).items():
        try:
            signal.signal(sig, h)
        except (ValueError, OSError, TypeError):  # pragma: no cover
            pass


class Trigger:
    """Fires every ``every`` seconds of simulated time or every ``every_steps`` steps."""

    def __init__(self, every=None, every_steps=None):
        if (every is None) == (every_steps is None):
            raise ConfigurationError("every / every_steps: give exactly one of them")
        self.every = None if every is None else V.positive("every", every)
        self.every_steps = None if every_steps is None else V.integer("every_steps",
                                                                      every_steps, 1)
        self._next_time = None
        self._fired_step = None

    def steps_until(self, step: int, time: float, dt: float) -> int:
        """Steps from now until the next firing (0: fire now; never 0 again at the step where
        it fired already)."""
        if self.every_steps is not None:
            r = step % self.every_steps
            s = 0 if r == 0 else self.every_steps - r
            if s == 0 and self._fired_step == step:
                s = self.every_steps
            return s
        if self._next_time is None:
            self._next_time = math.ceil(time / self.every - 1e-9) * self.every
        k = (self._next_time - time) / dt
        return max(0, int(math.ceil(k - 1e-6)))

    def fired(self, step: int, time: float) -> None:
        self._fired_step = step
        if self.every is not None:
            while self._next_time is not None and self._next_time <= time + 1e-12 * max(
                    1.0, abs(time)):
                self._next_time += self.every

    def state(self):
        return {"next_time": -1.0 if self._next_time is None else self._next_time}

    def set_state(self, st):
        nt = float(st.get("next_time", -1.0))
        self._next_time = None if nt < 0 else nt


class Callback:
    def __init__(self, fn, trigger):
        self.fn = fn
        self.trigger = trigger


class Simulation:
    """A DEM simulation.

    Parameters
    ----------
    species : SpeciesMatrix
        Species and pair laws.
    dim : {2, 3}
        2D runs use disks (mass rho pi r^2 per unit thickness, inertia m r^2/2) in the xy plane.
    gravity : (3,) m/s^2
    dt : float, optional
        Time step (s). Default: t_c/50 of the stiffest pair present (MercuryDPM's rule).
    domain : ((3,), (3,)), optional
        Box [lo, hi] (m): periodic axes wrap in it; output headers use it. Default: the
        bounding box of particles and walls at the first run.
    periodic : (3,) bool
        Periodic axes (need ``domain``).
    detection : detector, optional
        ``pydpm.detection.HGrid()`` (default), ``LinkedCell()`` or ``BruteForce()``.
    sort_every : int, optional
        Sort the particles in space (by grid cell) every this many steps, for cache locality
        in large runs (as LAMMPS/LIGGGHTS do by default). Particle indices change when they
        are sorted; ids never do. Default: off.
    sort_order : {"zyx", "longest"}
        The order of the grid cells the sort follows. "zyx" (default): rows along x, then y,
        z slowest. "longest": the axis with the most cells slowest and the one with the
        fewest fastest, so that neighbours are fewer places apart in memory in an elongated
        box: on a dense bed of 10^5 spheres in a 10:1:2 box 19 % faster serially and 31 %
        with 2 threads (benchmarks/SCALING.md); on a dilute cloud settling in the same box
        13-16 % slower (its pair loop runs slower, probably because its branches no longer
        follow the height), so it is not the default.
    threads : int
        0 (default): serial. k >= 1: OpenMP with k threads; contacts are computed in parallel
        and gathered per particle in a fixed order, so the result is the same for every k
        (it differs from the serial mode by round-off only).
    skin : float, optional
        Verlet skin (m): candidate lists are rebuilt only when something moved more than
        skin/2. Default 0.1 d_min, larger for small particle counts (see ``default_skin``).
    max_overlap : float
        Stop the run when an overlap exceeds this fraction of the smaller radius (blow-up).
    seed : int
        Seed of the simulation's random generator (``sim.rng``), used by inserters.
    name : str
        Name of the run (default output prefix).
    comm : mpi4py communicator, None or False
        MPI domain decomposition (``pydpm.parallel.mpi``). None (default): MPI.COMM_WORLD when
        the script was started by ``mpirun -n K`` with K > 1, else serial; False: serial.
        Every rank builds the same scene; at the first run each keeps the particles in its
        part of the box. ``sim.particles`` then holds this rank's particles; writers and
        ``snapshot()``/``energies()`` see the whole system (rank 0 writes the files).
    """

    def __init__(self, species: SpeciesMatrix, dim: int = 3, gravity=(0.0, 0.0, -9.81),
                 dt=None, domain=None, periodic=(False, False, False), detection=None,
                 skin=None, max_overlap: float = 0.5, seed: int = 0, name: str = "pydpm",
                 sort_every=None, threads=0, comm=None, sort_order="zyx"):
        if not isinstance(species, SpeciesMatrix):
            raise ConfigurationError(f"species: expected a SpeciesMatrix, got {species!r}")
        self.species = species
        self.dim = V.integer("dim", dim, 2, 3)
        self.gravity = V.vec3("gravity", gravity)
        if self.dim == 2 and self.gravity[2] != 0.0:
            raise ConfigurationError("gravity: a 2D simulation needs gravity[2] == 0")
        self._dt = None if dt is None else V.positive("dt", dt)
        self.periodic = tuple(bool(p) for p in np.broadcast_to(periodic, (3,)))
        self.domain = None
        if domain is not None:
            lo, hi = V.vec3("domain[0]", domain[0]), V.vec3("domain[1]", domain[1])
            if np.any(hi <= lo):
                raise ConfigurationError(f"domain: hi must exceed lo, got {lo} .. {hi}")
            self.domain = (lo, hi)
        if any(self.periodic) and self.domain is None:
            raise ConfigurationError("periodic: periodic axes need a domain=(lo, hi)")
        if self.dim == 2 and self.periodic[2]:
            raise ConfigurationError("periodic: z cannot be periodic in 2D")
        self.skin = None if skin is None else V.positive("skin", skin)
        self.sort_every = None if sort_every is None else V.integer("sort_every", sort_every, 1)
        self._last_sort = -(1 << 62)
        if sort_order not in ("zyx", "longest"):
            raise ConfigurationError(f"sort_order: expected 'zyx' or 'longest', got "
                                     f"{sort_order!r}")
        self.sort_order = sort_order
        self.max_overlap = V.positive("max_overlap", max_overlap)
        self.name = str(name)
        self.seed = V.integer("seed", seed, 0)
        self.rng = np.random.default_rng(self.seed)
        if detection is None:
            from .detection import HGrid
            detection = HGrid()
        self.detection = detection
        self.particles = ParticleHandler(species, dim=self.dim)
        self.particles._listeners.append(self._particles_changed)
        self.walls: list[Wall] = []
        self.writers: list = []
        self.callbacks: list[Callback] = []
        self.boundaries: list = []          # objects with apply(sim) and every/every_steps
        self.engine = Engine()
        self.engine.set_detector(self.detection)
        self.threads = V.integer("threads", threads, 0, 1024)
        self.engine.set_threads(self.threads)
        self._bound_version = -1
        self._species_version = -1
        self._walls_dirty = True
        self._configured = False
        self._configured_empty = False
        self._pending_insert = None
        self._stop_signal = None
        self.progress = None
        self.lees_edwards = None
        from .parallel.mpi import resolve_comm
        comm = resolve_comm(comm)
        if comm is not None:
            from .parallel.mpi import Parallel
            self.parallel = Parallel(self, comm)
        else:
            self.parallel = None

    # ------------------------------------------------------------------ properties
    @property
    def time(self) -> float:
        return self.engine.time

    @time.setter
    def time(self, t):
        self.engine.time = V.nonnegative("time", t)

    @property
    def step(self) -> int:
        return self.engine.step

    @property
    def dt(self) -> float:
        if self._dt is None:
            self._dt = self.recommended_dt()
        return self._dt

    @dt.setter
    def dt(self, value):
        self._dt = V.positive("dt", value)
        self._configured = False

    # ------------------------------------------------------------------ set-up
    def add_wall(self, wall: Wall) -> Wall:
        """Add a wall (its species must be a species of the matrix)."""
        if not isinstance(wall, Wall):
            raise ConfigurationError(f"wall: expected a pydpm wall, got {wall!r}")
        if wall.species is None:
            raise ConfigurationError("wall.species: every wall needs a species")
        self.species.get(wall.species)
        wall._sim = self
        wall._index = len(self.walls)
        self.walls.append(wall)
        self._walls_changed()
        return wall

    def add_walls(self, walls):
        return [self.add_wall(w) for w in walls]

    def every(self, fn, every=None, every_steps=None):
        """Call ``fn(sim)`` every ``every`` seconds or ``every_steps`` steps (between steps)."""
        self.callbacks.append(Callback(fn, Trigger(every, every_steps)))
        return fn

    def _walls_changed(self):
        self._walls_dirty = True

    def _particles_changed(self, kind, info):
        if self.parallel is not None and self.parallel.active:
            # the engine's lists are refreshed by a full exchange before the next step
            self.parallel.dirty = True
            if kind in ("add", "remove", "change"):
                self.engine.forces_valid = False
            if kind == "add" and self._configured and self._configured_empty:
                self._configured = False
            if kind == "remove":
                self._bind()
            return
        if kind == "add":
            self.engine.recorded = False         # the new particles have no recorded contacts
            if self._configured and self._configured_empty:
                # dt and skin were set without particles: derive them now
                self._configured = False
            first = int(info)
            if self._pending_insert is None or first < self._pending_insert:
                self._pending_insert = first if self._pending_insert is None else min(
                    self._pending_insert, first)
        elif kind == "remove":
            self._bind()
            self.engine.remove(info)
            self.engine.recorded = False     # recorded contacts refer to the old indices
        elif kind == "reorder":
            self.engine.reorder(info)
            self.engine.recorded = False     # recorded contacts are in the old order
        else:
            self.engine.forces_valid = False

    # ------------------------------------------------------------------ compile
    def _bind(self):
        b = self.particles.buffers
        ng = self.parallel.nghost if self.parallel is not None else 0
        self.engine.bind_particles(self.particles.n + ng, b["position"], b["velocity"],
                                   b["angular_velocity"], b["force"], b["torque"], b["radius"],
                                   b["interaction_radius"], b["inv_mass"], b["inv_inertia"],
                                   b["species"], b["id"], b["fixed"], b["reference"])
        self.engine.nlocal = self.particles.n          # rows beyond are MPI ghosts

    def _present_pairs(self):
        sp = np.unique(self.particles.species)
        pairs = {(int(a), int(b)) for a in sp for b in sp if a <= b}
        for w in self.walls:
            ws = self.species.index(w.species)
            pairs |= {(min(int(a), ws), max(int(a), ws)) for a in sp}
        return pairs

    def _compile_species(self):
        present = self._present_pairs()
        law, par, layout, used = self.species.compile(present)
        self._parts_in_use = used
        self.engine.set_species(law, par, layout)
        self.particles.refresh_mass()
        self._species_version = self.species._version

    def _compile_walls(self):
        W = len(self.walls)
        types = np.zeros(W, np.int32)
        dpo = np.zeros(W, np.int32)
        ipo = np.zeros(W, np.int32)
        wsp = np.zeros(W, np.int32)
        mot = np.zeros(W, np.int32)
        pos = np.zeros((W, 3))
        rot = np.zeros((W, 9))
        vel = np.zeros((W, 3))
        ang = np.zeros((W, 3))
        mpar = np.zeros((W, 8))
        bound = np.zeros(W)
        dps, ips, nd, ni = [], [], 0, 0
        for k, w in enumerate(self.walls):
            t, dp, ip = w.geometry()
            dp = np.asarray(dp, float).ravel()
            ip = np.asarray(ip, np.int32).ravel()
            if dp.size == 0:
                dp = np.zeros(1)
            if ip.size == 0:
                ip = np.zeros(1, np.int32)
            types[k] = t
            dpo[k], ipo[k] = nd, ni
            dps.append(dp)
            ips.append(ip)
            nd += dp.size
            ni += ip.size
            wsp[k] = self.species.index(w.species)
            mot[k] = w.motion
            pos[k] = w.position
            rot[k] = w.rotation.ravel()
            vel[k] = w.velocity
            ang[k] = w.angular_velocity
            mpar[k] = w.oscillation
            b = w.bounding_radius()
            bound[k] = b if np.isfinite(b) else 1e30
        self.engine.set_walls(types, dpo, ipo, wsp, mot,
                              np.concatenate(dps) if dps else np.zeros(1),
                              np.concatenate(ips) if ips else np.zeros(1, np.int32),
                              pos, rot, vel, ang, mpar, bound)
        for k, w in enumerate(self.walls):
            self.engine.set_wall_origin(k, w.origin)
        self._walls_dirty = False
        self._sync_walls_from_engine()

    def _sync_walls_from_engine(self):
        views = self.engine.wall_views()
        for k, w in enumerate(self.walls):
            w.position = views["position"][k]
            w.rotation = views["rotation"][k].reshape(3, 3)
            w.velocity = views["velocity"][k]
            w.angular_velocity = views["angular_velocity"][k]
            w.force = views["force"][k]
            w.torque = views["torque"][k]
            w.origin = views["origin"][k]

    def bounding_box(self):
        """Domain if given, else the bounding box of particles (with radius) and finite walls."""
        if self.domain is not None:
            return self.domain
        par = self.parallel if (self.parallel is not None and self.parallel.active) else None
        if self.particles.n:
            x, r = self.particles.position, self.particles.radius
            lo = (x - r[:, None]).min(axis=0)
            hi = (x + r[:, None]).max(axis=0)
        elif par is not None:
            lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
        else:
            lo, hi = np.zeros(3), np.ones(3)
        if par is not None:                  # collective: the box of all ranks' particles
            lo, hi = par.allreduce(lo, "min"), par.allreduce(hi, "max")
            if not np.all(np.isfinite(lo)):
                lo, hi = np.zeros(3), np.ones(3)
        return lo, hi

    def default_skin(self) -> float:
        """0.1 d_min, scaled up for small particle counts (where candidate lists are cheap and
        rebuilds dominate): 0.1 d_min * clip(10 sqrt(100/N), 1, 20)."""
        n = max(self._n_all(), 1)
        dmin = 2.0 * float(self.particles.interaction_radius.min()) if self.particles.n else 1.0
        if self._mpi_active():
            dmin = self.parallel.allreduce(dmin if self.particles.n else np.inf, "min")
            dmin = dmin if math.isfinite(dmin) else 1.0
        return 0.1 * dmin * float(np.clip(10.0 * math.sqrt(100.0 / n), 1.0, 20.0))

    # ------------------------------------------------------------------ time step
    def _pair_masses(self):
        """For each present species pair: (a, b, reduced mass, reduced radius) of the lightest
        particles, and for walls (a, wall species, m, r)."""
        out = []
        sp = self.particles.species
        m = self.particles.mass
        r = self.particles.radius
        mins = {}
        for s in np.unique(sp):
            sel = sp == s
            k = np.argmin(m[sel])
            mins[int(s)] = (float(m[sel][k]), float(r[sel][k]))
        for a in mins:
            for b in mins:
                if a <= b:
                    ma, ra = mins[a]
                    mb, rb = mins[b]
                    out.append((a, b, ma * mb / (ma + mb), ra * rb / (ra + rb)))
        for w in self.walls:
            ws = self.species.index(w.species)
            for a, (ma, ra) in mins.items():
                out.append((a, ws, ma, ra))
        return out

    def collision_times(self):
        """[(species a, species b, t_c, stability limit)] for the pairs present (s)."""
        self._check_species_ready()
        res = []
        for a, b, meff, reff in self._pair_masses():
            parts = self.species.parts(a, b)
            vals = self.species.pair_values(a, b)
            normal = parts["normal"]
            tc = normal.pair_collision_time(vals, meff, reff=reff) if hasattr(
                normal, "pair_collision_time") else math.inf
            lim = normal.pair_stability_limit(vals, meff, reff=reff) if hasattr(
                normal, "pair_stability_limit") else math.inf
            res.append((a, b, tc, lim))
        return res

    def _check_species_ready(self):
        self.species.compile(self._present_pairs())

    def recommended_dt(self) -> float:
        """t_c/50 of the stiffest pair present (MercuryDPM's rule of thumb)."""
        if self._n_all() == 0:
            raise ConfigurationError("dt: cannot derive a time step without particles; "
                                     "add particles or set dt")
        tcs = [tc for _, _, tc, _ in self.collision_times() if math.isfinite(tc)] \
            if self.particles.n else []
        tmin = min(tcs) if tcs else math.inf
        if self._mpi_active():          # the same time step on every rank
            tmin = self.parallel.allreduce(tmin, "min")
        if not math.isfinite(tmin):
            raise ConfigurationError("dt: no pair has a finite collision time; set dt")
        return tmin / 50.0

    def _mpi_active(self) -> bool:
        return self.parallel is not None and self.parallel.active

    def _n_all(self) -> int:
        """Number of particles (of all MPI ranks; collective under MPI)."""
        if self._mpi_active():
            return int(self.parallel.allreduce(float(self.particles.n)))
        return self.particles.n

    def _check_dt(self):
        dt = self.dt
        for a, b, tc, lim in self.collision_times():
            na, nb = self.species.names[a], self.species.names[b]
            if dt >= lim:
                raise ConfigurationError(
                    f"dt: {dt:g} s makes velocity Verlet unstable for pair ({na!r}, {nb!r}) "
                    f"(limit {lim:g} s = 2/omega0); use dt <= t_c/10 = {tc / 10:g} s")
            if math.isfinite(tc) and dt > tc / 10.0:
                warnings.warn(
                    f"dt = {dt:g} s resolves a collision of ({na!r}, {nb!r}) with only "
                    f"{tc / dt:.1f} steps (t_c = {tc:g} s); at least 10, better 50",
                    UnstableTimeStepWarning, stacklevel=3)

    # ------------------------------------------------------------------ preparing a run
    def _prepare(self):
        self._bind()
        if self._species_version != self.species._version or not self._configured:
            self._compile_species()
            self._bind()
        if self._walls_dirty:
            self._compile_walls()
        if not self._configured:
            n_all = self._n_all()
            if n_all:
                self._check_dt()
            lo, hi = self.bounding_box()
            if self.skin is None and n_all:
                self._skin_used = self.default_skin()
            elif self.skin is not None:
                self._skin_used = self.skin
            else:
                self._skin_used = 1e-3
            self._configured_empty = n_all == 0
            self.engine.set_domain(lo, hi, self.periodic, self.dim, self.gravity,
                                   self.dt if n_all else (self._dt or 1e-4),
                                   self._skin_used, self.max_overlap)
            self._configured = True
        if self._pending_insert is not None and self.parallel is not None and \
                self.parallel.active:
            # new particles join the lists at the next exchange
            self._compile_species()
            self._bind()
            self._pending_insert = None
            self.parallel.dirty = True
        if self._pending_insert is not None:
            self._bind()
            # new species or a larger interaction radius: recompile laws first
            self._compile_species()
            self._bind()
            self.engine.insert(self._pending_insert)
            self._pending_insert = None

    def set_lees_edwards(self, shear_rate: float, flow_axis: int = 0, gradient_axis: int = 1):
        """Lees-Edwards boundaries for simple shear (Lees & Edwards 1972): the periodic images
        above the box along ``gradient_axis`` move with velocity U = shear_rate * L_g along
        ``flow_axis`` (and are displaced by U t), so the mean flow is
        u_flow = shear_rate * (x_g - lo_g) - U/2 ... up to a constant. Needs a domain periodic
        along both axes. Particles crossing the gradient boundary keep their velocity relative
        to the local mean flow."""
        rate = V.real("shear_rate", shear_rate)
        f = V.integer("flow_axis", flow_axis, 0, 2)
        g = V.integer("gradient_axis", gradient_axis, 0, 2)
        if f == g:
            raise ConfigurationError("gradient_axis: must differ from flow_axis")
        if self.domain is None or not (self.periodic[f] and self.periodic[g]):
            raise ConfigurationError("set_lees_edwards: needs domain=(lo, hi) and periodic "
                                     "flow and gradient axes")
        L = self.domain[1] - self.domain[0]
        self.lees_edwards = (rate, f, g)
        self.engine.set_lees_edwards(True, f, g, rate * float(L[g]))

    def sort_particles(self):
        """Reorder the particles along rows of grid cells (cells of the largest interaction
        diameter; ``sort_order``: z slowest, then y, x fastest, or the axis with the most
        cells slowest); ids stay, indices change."""
        p = self.particles
        self._last_sort = self.engine.step
        if p.n < 2:
            return
        x = p.position
        h = 2.0 * float(p.interaction_radius.max())
        c = np.floor((x - x.min(axis=0)) / h).astype(np.int64)
        nc = c.max(axis=0) + 1
        if self.sort_order == "longest":
            axes = np.argsort(-nc, kind="stable")      # slowest first: the most cells
        else:
            axes = (2, 1, 0)
        key = np.zeros(len(c), np.int64)
        for a in axes:
            key = key * nc[a] + c[:, a]
        p.reorder(np.argsort(key, kind="stable"))

    def set_gravity(self, g):
        self.gravity = V.vec3("gravity", g)
        self._configured = False

    # ------------------------------------------------------------------ running
    def run(self, time=None, steps=None, progress=None):
        """Advance the simulation by ``time`` seconds or ``steps`` steps.

        Step order of each time step (velocity Verlet, SI units):

        1. ``v += dt/2 F/m``, ``w += dt/2 T/I`` (free particles; fixed particles keep v, w);
        2. ``x += dt v`` (fixed particles move with their set velocity);
        3. walls move by their prescribed motion; ``time += dt``;
        4. if a particle (or wall) moved more than skin/2 since the last rebuild, the
           candidate lists are rebuilt (detection) and the contact history is carried over;
        5. ``F = m g``, ``T = 0``; contact forces of all candidate pairs and wall contacts
           (normal, tangential, rolling, torsion, adhesion parts of each pair's law);
        6. ``v += dt/2 F/m``, ``w += dt/2 T/I``.

        Steps run in compiled code in blocks; between blocks (at trigger times) Python runs
        writers, callbacks and boundaries (insertion, deletion). A progress bar (tqdm) shows
        for runs longer than a few seconds on a terminal (``progress=False`` silences it).
        Raises SimulationError on blow-up (after writing output).
        """
        if (time is None) == (steps is None):
            raise ConfigurationError("run: give exactly one of time= or steps=")
        self._prepare()
        dt = self.engine.dt
        if steps is None:
            time = V.nonnegative("time", time)
            nsteps = int(round(time / dt))
        else:
            nsteps = V.integer("steps", steps, 0)
        target = self.engine.step + nsteps
        # runtime CG accumulated by the compiled step loop (not events of this loop)
        hooks = [w for w in self.writers if hasattr(w, "attach_compiled")
                 and w.attach_compiled(self)] if self.parallel is None else []
        events = [w for w in self.writers if w not in hooks] + \
            [c.trigger for c in self.callbacks] + list(self.boundaries)
        bar = self._progress_bar(nsteps, progress)
        t0 = _time.perf_counter()
        self._stop_signal = None
        old_handlers = _install_stop_handlers(self)
        try:
            if hooks:
                self.engine.set_cg_hooks([w.compiled for w in hooks])
            self._fire_events()
            for k, w in enumerate(hooks):
                w.start_compiled(self, k)
            self._check_stop()
            while self.engine.step < target:
                left = target - self.engine.step
                block = min(left, self._block_limit())
                for ev in events:
                    s = self._steps_until(ev)
                    if 0 < s < block:
                        block = s
                self._prepare()
                if self.sort_every and self.engine.step - self._last_sort >= self.sort_every:
                    self.sort_particles()
                need_record = any(self._steps_until(w) == block for w in self.writers
                                  if getattr(w, "needs_contacts", True)
                                  and w not in hooks) or any(
                    getattr(b, "needs_contacts", False) and self._steps_until(b) == block
                    for b in self.boundaries)
                if self.parallel is None:
                    for w in hooks:
                        w.bind_compiled(self)
                # no cyclic garbage collection inside a block of steps (a rebuild's
                # allocations would trigger it; with a large heap a full collection takes
                # milliseconds while the other threads, or the other ranks at the next ghost
                # refresh, wait); the block makes no cycles
                gc_on = _gc.isenabled()
                _gc.disable()
                try:
                    done = self.parallel.run_block(block, need_record) \
                        if self.parallel is not None else \
                        self.engine.run(block, record=need_record)
                finally:
                    if gc_on:
                        _gc.enable()
                if self.engine.error:
                    self._raise_engine_error()
                if self.parallel is not None:
                    self.parallel.sum_walls()
                self._sync_walls_from_engine()
                self._fire_events()
                if bar is not None:
                    bar.update(done)
                self._check_stop()
        except BaseException:
            self._on_interrupt()
            raise
        finally:
            if hooks:
                last = self.engine.hook_last_steps()
                last += [None] * (len(hooks) - len(last))      # not installed (error)
                self.engine.set_cg_hooks([])
                for w, st in zip(hooks, last):
                    w.detach_compiled(self, st)
            _restore_stop_handlers(old_handlers)
            if bar is not None:
                bar.close()
        self.wall_seconds = _time.perf_counter() - t0
        for w in self.writers:
            # writers of the whole state (restart files) save the final state of the run
            if getattr(w, "needs_simulation", False) and hasattr(w, "end_of_run"):
                w.end_of_run(self)
        for w in self.writers:
            if hasattr(w, "flush"):
                w.flush()
        return self

    def _check_stop(self):
        """Raise KeyboardInterrupt if SIGINT/SIGTERM asked the run to stop (between blocks)."""
        if self._stop_signal is not None:
            import signal
            name = signal.Signals(self._stop_signal).name
            self._stop_signal = None
            raise KeyboardInterrupt(name)

    def _block_limit(self):
        # bound the work per compiled call so that the progress bar and Ctrl-C stay responsive
        par = self.parallel
        if par is not None and par.active:
            # MPI: the same blocks on every rank, sized by the mean particles per rank; each
            # block costs collectives, and run_block steps in Python (Ctrl-C stays responsive)
            n = par.n_global // max(par.size, 1)
            return max(50, 200_000 // max(n, 1))
        # ~10^6 particle-steps: 10 steps of 10^5 particles, 30-200 ms; a block's end costs the
        # Python glue (~0.1 ms) and a separate closing kick (Engine._steps fuses it otherwise)
        return max(1, 1_000_000 // max(self.particles.n, 1))

    def _steps_until(self, ev):
        if isinstance(ev, Trigger):
            return ev.steps_until(self.engine.step, self.engine.time, self.engine.dt)
        trig = getattr(ev, "_pydpm_trigger", None)
        if trig is None:
            every, every_steps = getattr(ev, "every", None), getattr(ev, "every_steps", None)
            if every is None and every_steps is None:
                # writers without a trigger write once (at the start); boundaries act every step
                every_steps = 1 if hasattr(ev, "apply") else 10 ** 18
            trig = Trigger(every, every_steps) if (every is None) != (every_steps is None) \
                else Trigger(every_steps=every_steps)
            ev._pydpm_trigger = trig
        return trig.steps_until(self.engine.step, self.engine.time, self.engine.dt)

    def _fire_events(self):
        for b in self.boundaries:
            # boundaries (inserters, deleters, counters) act on their own trigger
            # (`every` seconds or `every_steps` steps; every step when neither is set)
            if self._steps_until(b) == 0:
                if self.parallel is not None:
                    self.parallel.apply_boundary(b)
                else:
                    b.apply(self)
                b._pydpm_trigger.fired(self.engine.step, self.engine.time)
        due = [w for w in self.writers if not getattr(w, "compiled_active", False)
               and self._steps_until(w) == 0]
        # writers of the whole state (restart files) last: the other writers of this step are
        # then part of the restart point
        due.sort(key=lambda w: bool(getattr(w, "needs_simulation", False)))
        if due:
            snap, gathered = None, False
            # MPI: every rank gathers once (collective), rank 0 writes
            writes = self.parallel is None or self.parallel.rank == 0
            for w in due:
                if getattr(w, "needs_simulation", False):
                    # writers of the whole state (restart files) get the simulation itself
                    w.write_simulation(self)
                else:
                    if not gathered:
                        snap = self._writer_snapshot(contacts=any(
                            getattr(x, "needs_contacts", True) for x in due
                            if not getattr(x, "needs_simulation", False)))
                        gathered = True
                    if writes and snap is not None:
                        w.write(snap)
                w._pydpm_trigger.fired(self.engine.step, self.engine.time)
        for c in self.callbacks:
            if c.trigger.steps_until(self.engine.step, self.engine.time, self.engine.dt) == 0:
                c.trigger.fired(self.engine.step, self.engine.time)
                c.fn(self)

    def _progress_bar(self, nsteps, progress):
        if progress is False or (progress is None and self.progress is False):
            return None
        if self.parallel is not None and self.parallel.rank != 0:
            return None
        if progress is None and not (hasattr(sys.stderr, "isatty") and sys.stderr.isatty()):
            return None
        try:
            from tqdm import tqdm
        except ImportError:  # pragma: no cover
            return None
        return tqdm(total=nsteps, unit="step", delay=2.0, leave=False, dynamic_ncols=True,
                    desc=self.name)

    def _on_interrupt(self):
        """The run stopped (Ctrl-C, SIGTERM, an error): writers flush what they have and
        restart writers write a restart point of the last completed step."""
        for w in self.writers:
            try:
                if hasattr(w, "on_interrupt"):
                    w.on_interrupt(self)
                elif hasattr(w, "flush"):
                    w.flush()
            except Exception:  # pragma: no cover - never mask the original error
                pass

    def _raise_engine_error(self):
        e = self.engine
        i, j = e.err_i, e.err_j
        ids = self.particles.id
        pi = f"particle id {ids[i]}" if 0 <= i < self.particles.n else f"particle {i}"
        if j >= 0:
            pj = f"particle id {ids[j]}"
        else:
            pj = f"wall {-j - 1}"
        try:
            self._fire_events_final()
        finally:
            if e.error == 1:
                raise SimulationError(
                    f"blow-up at t = {e.time:.6g} s (step {e.step}): overlap {e.err_value:.3g} m "
                    f"between {pi} and {pj} exceeds max_overlap = {self.max_overlap} of the "
                    f"smaller radius; likely cause: time step too large for the stiffness "
                    f"(dt = {e.dt:.3g} s) or a particle launched too fast into a wall")
            raise SimulationError(
                f"non-finite state at t = {e.time:.6g} s (step {e.step}), {pi}; likely cause: "
                f"unstable time step (dt = {e.dt:.3g} s) or bad input")

    def _fire_events_final(self):
        if self.parallel is not None:
            return          # other ranks may be gone: each rank keeps what it wrote
        snap = None
        for w in self.writers:
            try:
                if snap is None:
                    snap = self.snapshot(contacts=False)
                w.write(snap)
            except Exception:  # pragma: no cover
                pass

    def _writer_snapshot(self, contacts=True):
        if self.parallel is not None and self.parallel.active:
            return self.parallel.gather_snapshot(contacts=contacts, root=0)
        return self.snapshot(contacts=contacts)

    # ------------------------------------------------------------------ output
    def contacts(self) -> dict:
        """Current contacts (particle pairs and wall contacts) as a dict of arrays; evaluates
        the forces at the current state if they were not recorded by the last step."""
        if not self.engine.recorded:
            self._prepare()
            self.engine.compute_forces(record=True)
        return self.engine.contacts()

    def snapshot(self, contacts=True):
        """The current state as a ``pydpm.io.Snapshot`` (arrays, copies). Under MPI the whole
        system, gathered on every rank (collective)."""
        if self.parallel is not None and self.parallel.active:
            return self.parallel.gather_snapshot(contacts=contacts, root=None)
        from .io.snapshot import ContactArrays, ParticleArrays
        p = self.particles
        parts = ParticleArrays(p.position.copy(), p.radius.copy(), velocity=p.velocity.copy(),
                               angular_velocity=p.angular_velocity.copy(), mass=p.mass.copy(),
                               inertia=p.inertia.copy(), species=p.species.copy(),
                               id=p.id.copy(), force=p.force.copy(),
                               fixed=p.fixed.astype(bool))
        ca = ContactArrays()
        eel = 0.0
        if contacts and p.n:
            c = self.contacts()
            ca = ContactArrays(c["i"], c["j"], c["point"], c["overlap"],
                               c["tangential_overlap"], c["normal"], c["force"],
                               c["normal_force"], c["tangential_force"])
            eel = float(c["elastic_energy"].sum())
        return self._snapshot_of(parts, ca, eel, self.bounding_box())

    def _snapshot_of(self, parts, contacts, elastic_energy, box):
        """A Snapshot of these particle and contact arrays, with the walls as triangles."""
        from .io.snapshot import Snapshot
        lo, hi = box
        walls = [(w.name or f"wall{k}",) + tuple(w.to_triangles(lo, hi))
                 for k, w in enumerate(self.walls)]
        e = self.engine
        le = (int(e.le_f), int(e.le_g), float(e.le_offset)) if e.le_on else None
        return Snapshot(self.engine.time, self.engine.step, self.dim, lo, hi, self.gravity,
                        parts, contacts, None, elastic_energy, walls, lees_edwards=le)

    def energies(self) -> dict:
        """Kinetic, rotational, gravitational (-g . sum m x) and elastic energy (J); under MPI
        summed over ranks (collective)."""
        p = self.particles
        if self.parallel is not None and self.parallel.active:
            c = self.parallel.local_contacts()
        else:
            c = self.contacts() if p.n else {"elastic_energy": np.zeros(0)}
        loc = np.array([p.kinetic_energy(local=True), p.rotational_energy(local=True),
                        float(-self.gravity @ (p.mass[:, None] * p.position).sum(axis=0))
                        if p.n else 0.0, float(np.sum(c["elastic_energy"]))])
        if self.parallel is not None and self.parallel.active:
            loc = self.parallel.allreduce(loc)
        out = dict(zip(("kinetic", "rotational", "gravitational", "elastic"),
                       (float(v) for v in loc)))
        return out

    # ==================================================================================
    # Hooks for builders and boundaries: change the domain, remove walls.
    # (Kept together at the end of the class; see docs/geometry.md, "Simulation hooks".)
    # ==================================================================================
    def set_domain(self, lo, hi, periodic=None):
        """Set or change the domain box ``[lo, hi]`` (m) and, if given, the periodic axes,
        before the first run or between runs (also from a callback or boundary).

        What depends on them is re-derived: the engine's box and periodic lengths (at the
        next run), the candidate lists (rebuilt at the next step; coordinates on periodic axes
        are wrapped into the new box; contact history carries over by particle ids, so a pair
        in contact across a new seam keeps nothing it did not have), the Lees-Edwards
        velocity jump ``U = shear_rate * L_g``, and the time step and skin where they were
        derived (not set by the user).

        Parameters
        ----------
        lo, hi : (3,) m
            Corners of the box, ``hi > lo`` in every component.
        periodic : (3,) bool, optional
            Periodic axes; default: keep the current ones.

        Raises ConfigurationError if ``hi <= lo``, z is periodic in 2D, Lees-Edwards shear
        is on and its flow or gradient axis would stop being periodic, or a periodic length
        is below 4 times the largest reach (interaction radius + skin/2) of the particles
        present (the nearest-image rule of the detection). Returns the simulation.
        """
        lo, hi = V.vec3("lo", lo), V.vec3("hi", hi)
        if np.any(hi <= lo):
            raise ConfigurationError(f"hi: must exceed lo in every component, got lo = "
                                     f"{lo.tolist()}, hi = {hi.tolist()}")
        if periodic is None:
            per = tuple(self.periodic)
        else:
            try:
                arr = np.broadcast_to(np.asarray(periodic), (3,))
            except ValueError:
                raise ConfigurationError(f"periodic: expected 3 booleans, got {periodic!r}") \
                    from None
            if arr.dtype.kind not in "bi":
                raise ConfigurationError(f"periodic: expected 3 booleans, got {periodic!r}")
            per = tuple(bool(p) for p in arr)
        if self.dim == 2 and per[2]:
            raise ConfigurationError("periodic: z cannot be periodic in 2D")
        if self.lees_edwards is not None:
            _, f, g = self.lees_edwards
            if not (per[f] and per[g]):
                raise ConfigurationError(
                    f"periodic: Lees-Edwards shear needs its flow axis {f} and gradient axis "
                    f"{g} periodic, got {list(per)}")
        if any(per) and self.particles.n:
            skin = self.skin if self.skin is not None else getattr(self, "_skin_used", None)
            if skin is None:
                skin = self.default_skin()
            reach = float(self.particles.interaction_radius.max()) + 0.5 * skin
            for a in range(3):
                if per[a] and hi[a] - lo[a] < 4.0 * reach:
                    raise ConfigurationError(
                        f"hi - lo: the periodic length along axis {a} ({hi[a] - lo[a]:g} m) "
                        f"must be >= 4 x the largest reach (interaction radius + skin/2) = "
                        f"{4.0 * reach:g} m")
        self.domain = (lo, hi)
        self.periodic = per
        if self.lees_edwards is not None:
            rate, f, g = self.lees_edwards
            self.engine.set_lees_edwards(True, f, g, rate * float(hi[g] - lo[g]))
        self._configured = False
        self.engine.needs_rebuild = True
        self.engine.recorded = False
        return self

    def _wall_slot(self, wall) -> int:
        if isinstance(wall, Wall):
            for k, w in enumerate(self.walls):
                if w is wall:
                    return k
            raise ConfigurationError(f"wall: {wall!r} is not a wall of this simulation")
        if not self.walls:
            raise ConfigurationError("wall: the simulation has no walls to remove")
        return V.integer("wall", wall, 0, len(self.walls) - 1)

    def remove_wall(self, wall):
        """Remove a wall, given as the object or its index in ``sim.walls``, before the
        first run or between runs (also from a callback or boundary, e.g. to open an
        orifice).

        The walls after it move up one index (``-(index) - 1``, the partner code of wall
        contacts in the output, follows); their contact history and last force and torque
        are kept. The removed wall's contacts end (history dropped) and the particle forces
        are evaluated again without it before the next step, so particles resting on it
        start to fall at once. The removed wall keeps copies of its last pose, force and
        torque and may be added again (``add_wall``). Returns the removed wall.
        """
        k = self._wall_slot(wall)
        w = self.walls[k]
        e = self.engine
        in_engine = k < e.nw            # engine wall j is self.walls[j] for j < e.nw
        if in_engine:
            views = e.wall_views()
            kept = [j for j in range(e.nw) if j != k]
            old_force = np.array(views["force"][kept])
            old_torque = np.array(views["torque"][kept])
            h = e.history()
            qw = np.asarray(h["wall_index"], np.int64)
            keep = qw != k
            shift = (qw[keep] > k).astype(np.int64)
            h2 = dict(h)
            # wall candidate keys are id << 32 | wall << 20 | sub: the walls after k move
            # down one index, which keeps the list's key order
            h2["wall_key"] = np.asarray(h["wall_key"], np.int64)[keep] - (shift << 20)
            h2["wall_index"] = (qw[keep] - shift).astype(np.int32)
            h2["wall_particle"] = np.asarray(h["wall_particle"])[keep]
            h2["wall_sub"] = np.asarray(h["wall_sub"])[keep]
            h2["wall_history"] = np.asarray(h["wall_history"])[keep]
        # detach the removed wall: copies of its state instead of views of engine buffers
        for name in ("position", "velocity", "angular_velocity", "force", "torque", "origin"):
            setattr(w, name, np.array(getattr(w, name), float))
        w.rotation = np.array(w.rotation, float)
        w._sim = None
        w._index = -1
        del self.walls[k]
        for j, ww in enumerate(self.walls):
            ww._index = j
        self._walls_dirty = True
        if in_engine:
            from .io.restart import _set_history
            _set_history(e, h2, e.n)
            self._compile_walls()           # engine rows follow the list again; rebuild due
            views = e.wall_views()
            views["force"][:len(kept)] = old_force
            views["torque"][:len(kept)] = old_torque
            e.needs_rebuild = True
            # the stored forces include the removed wall: evaluate them again (no history
            # advance) before the next half kick
            e.forces_valid = False
            e.recorded = False
        return w
