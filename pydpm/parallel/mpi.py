"""MPI domain decomposition (mpi4py): every rank runs one Simulation on its part of the box.

How it works (see ARCHITECTURE.md, "Parallel"):

* **Decomposition.** The simulation box is cut into a Cartesian grid of ``px x py x pz`` slabs
  (the factorisation of the rank count with the smallest cut area); the cut positions along
  each axis are quantiles of the particle positions at the first run, so that every rank
  starts with about the same number of particles. A rank *owns* the particles in its cell.
  ``sim.parallel.set_dims((px, py, pz))`` (or ``PYDPM_MPI_DIMS=px,py,pz`` in the
  environment) forces the grid before the first run. At a rebuild where the owned counts
  differ from their mean by more than ``sim.parallel.rebalance_tolerance`` (10 %) the cuts
  move to the quantiles of the current positions (a global histogram per cut axis) and the
  full re-distribution runs (re-balancing; the grid itself stays).
* **Lees-Edwards shear.** The flow axis is never cut (the grid is chosen among the
  factorisations with one cell along it; a forced grid that cuts it is refused). Every cell
  then spans the whole flow period, so a sheared image (shifted along the flow axis only)
  is as near to a cell as the particle itself: ghosts are selected as without shear, and
  every rank's engine images its owned particles and ghosts across the sheared seam with
  the common offset (advanced by U dt each step and wrapped at the same rebuilds on every
  rank), pairing them with the serial engine's image counts and velocity jump. At a
  rebuild the engine's own Lees-Edwards wrap runs on the owned particles before their
  owners are found, so a particle crossing the seam migrates with its shifted position and
  flow velocity, history rows and all.
* **Ghosts.** A rank also holds copies of the particles of other ranks that lie within
  ``band = 2 max(interaction radius) + skin`` of its cell (periodic seams included: ghosts
  keep their true wrapped coordinates and the local detector, which knows the global periodic
  box, finds pairs across the seam). Ghosts sit in the particle buffers after the owned rows
  (``engine.nlocal`` marks the split); they get no wall contacts and pairs of two ghosts are
  dropped. A pair of particles owned by two ranks is computed on both, from identical inputs,
  so both ranks hold the same contact history for it.
* **Every step.** ``engine.half_step()`` (kick, drift, walls move) on every rank; then one
  message to every other rank (persistent point-to-point requests, made at each exchange)
  carries this rank's two step flags (needs a rebuild, error) followed by the new position,
  velocity, angular velocity and dashpot velocity estimates of the ghosts it owns there (15
  numbers per ghost; packed and unpacked in Cython, pydpm/_ext/exchange.pyx). If no rank
  raised a flag the ghosts' rows are written and ``engine.finish_step()`` computes forces
  and kicks; otherwise all ranks rebuild first. A block of steps ends with one reduction
  that sums the wall forces and spreads errors.
* **Waiting.** The step loop's messages and collectives are non-blocking requests completed
  by ``Parallel._wait``: it tests for ``WAIT_SPIN`` (100 us), then sleeps ``WAIT_NAP``
  (20 us) between tests, so that a waiting rank gives its core to whatever else runs on the
  machine instead of spinning on it (Open MPI's blocking calls spin; they are set to yield,
  ``OMPI_MCA_mpi_yield_when_idle=1``, unless the environment says otherwise).
* **Rebuild (incremental).** When some particle anywhere moved more than skin/2 (the same
  Verlet rule as in serial): a compiled pass wraps periodic coordinates and finds the owned
  particles that left the cell; only these migrate, in one message per rank holding their
  packed rows (every buffer and the dashpot estimates), the history rows of their pairs (not
  those the new owner holds already, i.e. pairs whose other particle is its own) and of their
  wall contacts. Immigrants take the emigrants' rows. Ghosts are re-selected by a compiled
  pass over the particles within ``band`` of a cut face only, and sent as packed rows. The
  old pair list, renumbered to the new rows (by id for ghosts and migrants), plus the rows
  that came with the immigrants, carries history onto the new lists by the engine's index
  merge. After insertion, deletion or a reorder (``dirty``) the full re-distribution runs
  instead (every particle re-routed, history by key).
* **Output and restart.** Writers see a snapshot gathered on rank 0 (particles in id order,
  contacts once each) and only rank 0 writes; a force pass outside the step loop (contacts
  recorded for output) first refreshes the ghosts from their owners (the step's last half
  kick leaves each rank's ghosts kicked by its part of their forces only); wall forces are
  summed over ranks; restart files are gathered and written by rank 0, and read by any
  number of ranks (every rank loads the whole file, the first run keeps its part).
* **Insertion and deletion.** Deletion acts on each rank's own particles (the boundary's
  counters are summed over ranks after every application). Insertion runs on every rank
  with the same random generator over the same gathered neighbourhood, so all ranks place
  the same particles with the same ids; each keeps those it owns.

A driver script runs unchanged under ``mpirun -n K python driver.py``: every rank builds the
same scene, and ``Simulation`` uses MPI.COMM_WORLD when it was started by mpirun with K > 1
(``Simulation(..., comm=None)``; ``comm=False`` forces serial, or pass a communicator).
"""
from __future__ import annotations

import os
import time as _time

import numpy as np

_FLOAT_VEC = ("position", "velocity", "angular_velocity", "force", "torque", "reference")
_FLOAT_SCALAR = ("radius", "interaction_radius", "mass", "inv_mass", "inertia", "inv_inertia")
_INT_COLS = ("species", "id", "fixed")
NF = 3 * len(_FLOAT_VEC) + len(_FLOAT_SCALAR) + 6      # + the dashpots' vd, wd
NI = len(_INT_COLS)


def launched_by_mpirun() -> bool:
    """True when this process was started by mpirun/mpiexec (Open MPI, MPICH, Slurm PMI)
    with more than one process."""
    for var in ("OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMIX_SIZE", "MPI_LOCALNRANKS"):
        try:
            if int(os.environ.get(var, "1")) > 1:
                return True
        except ValueError:
            pass
    return False


def import_mpi():
    """mpi4py's MPI module. The first import initialises MPI: before it, under Open MPI, a
    waiting process is set to yield its core (``OMPI_MCA_mpi_yield_when_idle=1`` unless the
    environment sets it): Open MPI otherwise spins on the core while it waits, which on a
    machine with more runnable processes than cores takes the core from the very process the
    rank waits for (see `_wait`)."""
    if "OMPI_COMM_WORLD_SIZE" in os.environ:
        os.environ.setdefault("OMPI_MCA_mpi_yield_when_idle", "1")
    from mpi4py import MPI
    return MPI


def _short_timer_slack():
    """Timer slack of this process 1 us (Linux prctl; default 50 us): the naps of `_wait`
    end close to when they were asked to."""
    try:
        import ctypes
        ul = ctypes.c_ulong
        ctypes.CDLL(None).prctl(29, ul(1000), ul(0), ul(0), ul(0))   # PR_SET_TIMERSLACK
    except (OSError, AttributeError, TypeError):          # pragma: no cover (not Linux)
        pass


def resolve_comm(comm):
    """The communicator a Simulation uses: None -> MPI.COMM_WORLD when launched by mpirun
    with several processes (else serial), False -> serial, else the given communicator."""
    if comm is False:
        return None
    if comm is None:
        if not launched_by_mpirun():
            return None
        comm = import_mpi().COMM_WORLD
    return comm if comm.Get_size() > 1 else None


def choose_dims(k: int, extent, dim: int = 3, uncut=()):
    """Factor k ranks into (px, py, pz) with the smallest total cut area for a box of the
    given extents (2D: pz = 1), never cutting the axes in `uncut` (the flow axis of a
    Lees-Edwards boundary)."""
    ext = np.maximum(np.asarray(extent, float), 1e-300)
    best, best_cost = None, np.inf
    uncut = tuple(int(a) for a in uncut)
    for px in range(1, k + 1):
        if k % px:
            continue
        for py in range(1, k // px + 1):
            if (k // px) % py:
                continue
            pz = k // (px * py)
            if dim == 2 and pz != 1:
                continue
            d = (px, py, pz)
            if any(d[a] != 1 for a in uncut):
                continue
            area = [ext[1] * ext[2], ext[0] * ext[2], ext[0] * ext[1]]
            cost = sum((d[a] - 1) * area[a] for a in range(3))
            if cost < best_cost - 1e-12 * abs(best_cost if np.isfinite(best_cost) else 1):
                best, best_cost = d, cost
    return best


class Decomposition:
    """Cartesian cells of the ranks: cuts[a] are the interior cut positions along axis a."""

    def __init__(self, dims, cuts, lo, hi, periodic):
        self.dims = tuple(int(d) for d in dims)
        self.cuts = [np.asarray(c, float) for c in cuts]
        self.lo = np.asarray(lo, float)
        self.hi = np.asarray(hi, float)
        self.periodic = np.asarray(periodic, bool)
        self.size = int(np.prod(self.dims))
        K = self.size
        self.box_lo = np.empty((K, 3))
        self.box_hi = np.empty((K, 3))
        for r in range(K):
            c = np.unravel_index(r, self.dims)
            for a in range(3):
                edges = np.concatenate([[self.lo[a] if self.periodic[a] else -np.inf],
                                        self.cuts[a],
                                        [self.hi[a] if self.periodic[a] else np.inf]])
                self.box_lo[r, a] = edges[c[a]]
                self.box_hi[r, a] = edges[c[a] + 1]

    @classmethod
    def from_positions(cls, size, x, lo, hi, periodic, dim, dims=None, uncut=()):
        """Cuts at quantiles of the positions x (wrapped); dims: the rank grid (default:
        choose_dims, never cutting the axes in `uncut`)."""
        if dims is None:
            dims = choose_dims(size, np.asarray(hi) - np.asarray(lo), dim, uncut)
        cuts = []
        for a in range(3):
            if dims[a] == 1:
                cuts.append(np.zeros(0))
                continue
            q = np.arange(1, dims[a]) / dims[a]
            c = np.quantile(x[:, a], q) if len(x) else lo[a] + q * (hi[a] - lo[a])
            cuts.append(np.asarray(c, float))
        return cls(dims, cuts, lo, hi, periodic)

    def owner(self, x) -> np.ndarray:
        """Rank owning each (wrapped) position."""
        c = [np.searchsorted(self.cuts[a], x[:, a], side="right") for a in range(3)]
        return np.ravel_multi_index(c, self.dims).astype(np.int64)

    def near(self, r, x, band) -> np.ndarray:
        """Mask of positions within `band` of rank r's cell (minimum image on periodic axes)."""
        d2 = np.zeros(len(x))
        L = self.hi - self.lo
        for a in range(3):
            lo, hi = self.box_lo[r, a], self.box_hi[r, a]
            xa = x[:, a]
            d = np.maximum(np.maximum(lo - xa, xa - hi), 0.0)
            if self.periodic[a]:
                for s in (-L[a], L[a]):
                    d = np.minimum(d, np.maximum(np.maximum(lo - xa - s, xa + s - hi), 0.0))
            d2 += d * d
        return d2 < band * band

    def config(self) -> dict:
        return {"dims": list(self.dims), "cuts": [c.tolist() for c in self.cuts]}


def _imbalance(counts) -> float:
    """max / mean - 1 of per-rank particle counts (0 for none)."""
    c = np.asarray(counts, float)
    m = c.mean() if len(c) else 0.0
    return float(c.max() / m - 1.0) if m > 0 else 0.0


def _abort_on_uncaught_exception(comm):
    """An uncaught exception on one rank aborts the whole job (the others would otherwise
    wait forever in the next collective call)."""
    import sys
    if getattr(sys.excepthook, "_pydpm_mpi", False):
        return
    old = sys.excepthook

    def hook(tp, value, tb):
        old(tp, value, tb)
        sys.stderr.flush()
        if not issubclass(tp, (KeyboardInterrupt, SystemExit)):
            comm.Abort(1)

    hook._pydpm_mpi = True
    sys.excepthook = hook


def _dtype(arr):
    from mpi4py import MPI
    return MPI.DOUBLE if arr.dtype == np.float64 else MPI.INT64_T


# up to this many ranks the step flags ride on the ghost refresh (one message to every other
# rank); beyond, they take one all-reduce (log K latency) and the refresh carries ghosts only
_FLAGS_IN_REFRESH_MAX_RANKS = 8
# waiting for a message (`Parallel._wait`): test for WAIT_SPIN seconds, then nap WAIT_NAP
# seconds between tests
WAIT_SPIN = 100e-6
WAIT_NAP = 20e-6
_REFRESH_TAG = 0x7D01
_ERR_CODES = 16        # engine error codes are small integers (0 = none)

# counters of boundaries that each rank accumulates for its own particles
_COUNTERS = ("n_removed", "mass_removed", "mass_plus", "mass_minus", "n_plus", "n_minus")


class Parallel:
    """The MPI side of one Simulation (``sim.parallel``)."""

    def __init__(self, sim, comm):
        MPI = import_mpi()
        self.MPI = MPI
        _short_timer_slack()
        self._refresh_reqs = []
        self.sim = sim
        self.comm = comm
        self.rank = comm.Get_rank()
        self.size = comm.Get_size()
        self.decomp: Decomposition | None = None
        self.active = False          # decomposed (after the first run's set-up)
        self.dirty = True            # particles changed: full exchange before the next step
        self.nghost = 0
        self.send_idx = np.zeros(0, np.int64)
        self.send_counts = np.zeros(self.size, np.int64)
        self.recv_counts = np.zeros(self.size, np.int64)
        self.exchanges = 0
        self.n_global = 0
        self.exchange_seconds = 0.0      # wall time in full exchanges (rebuilds)
        self.refresh_seconds = 0.0       # wall time in per-step ghost refreshes
        _abort_on_uncaught_exception(comm)
        self.ghost_rows_sent = 0
        self.phase = {}                  # wall seconds per phase of the step (see _tick)
        self.phase_cpu = {}              # CPU seconds per phase
        self._cpu_mark = _time.process_time()
        self.full_exchanges = 0
        self.fast_exchanges = 0
        self.migrated = 0
        self._fast_ok = False            # the incremental exchange needs a previous one
        self._walls_summed = False       # run_block's last reduction summed the wall forces
        self.user_dims = None            # rank grid forced by set_dims (None: chosen)
        self.le_crossings = 0            # owned particles moved across the sheared seam
        # re-balancing: new cuts at a rebuild when max(owned) / mean(owned) - 1 exceeds this
        # (None or 0: never)
        self.rebalance_tolerance = 0.1
        self.rebalances = 0
        # the step loop's fused particle passes (as the serial engine's): a step's closing
        # kick is left pending and applied in the next step's kick-drift pass, which also
        # sets F = m g, T = 0 for the next force pass; the same numbers as separate passes
        self.fuse_passes = True
        self.counts = np.zeros(self.size, np.int64)      # owned per rank at the last exchange
        self._imbalance_floor = 0.0
        env = os.environ.get("PYDPM_MPI_DIMS")
        if env:
            # the rank grid for a driver that runs unchanged: PYDPM_MPI_DIMS=1,2,1 mpirun ...
            from ..errors import ConfigurationError
            try:
                self.set_dims(env.replace("x", ",").split(","))
            except ConfigurationError as err:
                raise ConfigurationError(f"PYDPM_MPI_DIMS={env!r}: {err}") from None

    # ------------------------------------------------------------------ small collectives
    def allreduce(self, value, op="sum"):
        """Sum (or max/min) of a number or array over ranks."""
        MPI = self.MPI
        o = {"sum": MPI.SUM, "max": MPI.MAX, "min": MPI.MIN}[op]
        scalar = np.ndim(value) == 0
        a = np.array(np.atleast_1d(np.asarray(value, dtype=float)), order="C")
        out = np.empty_like(a)
        self._wait(self.comm.Iallreduce(a, out, op=o))
        return float(out[0]) if scalar else out

    def _wait(self, req):
        """Complete a request (or a list of them) without holding the core for long: test
        for WAIT_SPIN seconds (the usual step-to-step jitter), then sleep WAIT_NAP seconds
        between tests. A rank that spins while it waits for a slower one keeps a core that
        another process on this machine could use, which then runs on the core of the rank
        being waited for and slows it further: with one extra busy process on a 2-core
        machine a spinning 2-rank run went 3x slower than serial."""
        if isinstance(req, list):
            reqs, testall = req, self.MPI.Request.Testall

            def test():
                return testall(reqs)
        else:
            test = req.Test
        if test():
            return
        pc = _time.perf_counter
        end = pc() + WAIT_SPIN
        while pc() < end:
            if test():
                return
        nap = _time.sleep
        while not test():
            nap(WAIT_NAP)

    def _alltoallv(self, send, counts):
        """Exchange rows of a 2D array: rows [displ[r], displ[r]+counts[r]) go to rank r."""
        counts = np.asarray(counts, np.int64)
        rcounts = np.empty(self.size, np.int64)
        self.comm.Alltoall(counts, rcounts)
        cols = send.shape[1]
        recv = np.empty((int(rcounts.sum()), cols), send.dtype)
        sc = (counts * cols).astype(np.int64)
        rc = (rcounts * cols).astype(np.int64)
        sd = np.concatenate([[0], np.cumsum(sc)[:-1]])
        rd = np.concatenate([[0], np.cumsum(rc)[:-1]])
        t = _dtype(send)
        self.comm.Alltoallv([np.ascontiguousarray(send), (sc, sd), t], [recv, (rc, rd), t])
        return recv, rcounts

    def gatherv(self, arr, root=0):
        """Concatenate arrays (same trailing shape) from all ranks on root (None: on all)."""
        arr = np.ascontiguousarray(arr)
        tail = arr.shape[1:]
        width = int(np.prod(tail)) if tail else 1
        n = np.array([arr.shape[0]], np.int64)
        counts = np.empty(self.size, np.int64)
        self.comm.Allgather(n, counts)
        total = int(counts.sum())
        t = _dtype(arr) if arr.dtype in (np.float64, np.int64) else None
        if t is None:
            raise TypeError("gatherv: float64 or int64 arrays only")
        c = counts * width
        d = np.concatenate([[0], np.cumsum(c)[:-1]])
        if root is None:
            out = np.empty((total,) + tail, arr.dtype)
            self.comm.Allgatherv(arr.reshape(-1), [out.reshape(-1), (c, d), t])
            return out
        out = np.empty((total,) + tail, arr.dtype) if self.rank == root else None
        self.comm.Gatherv(arr.reshape(-1), [out.reshape(-1) if out is not None else None,
                                            (c, d), t] if self.rank == root else None,
                          root=root)
        return out

    # ------------------------------------------------------------------ particle rows
    def _pack(self, idx):
        p, e = self.sim.particles, self.sim.engine
        b = p.buffers
        F = np.empty((len(idx), NF))
        c = 0
        for k in _FLOAT_VEC:
            F[:, c:c + 3] = b[k][idx]
            c += 3
        for k in _FLOAT_SCALAR:
            F[:, c] = b[k][idx]
            c += 1
        vd, wd = e.predicted_velocities()
        ok = idx < len(vd)
        F[:, c:c + 3] = 0.0
        F[:, c + 3:c + 6] = 0.0
        F[ok, c:c + 3] = vd[idx[ok]]
        F[ok, c + 3:c + 6] = wd[idx[ok]]
        Ii = np.empty((len(idx), NI), np.int64)
        for m, k in enumerate(_INT_COLS):
            Ii[:, m] = b[k][idx]
        return F, Ii

    def _unpack(self, start, F, Ii):
        """Write rows at [start, start+m) of the buffers (capacity already ensured)."""
        p = self.sim.particles
        b = p.buffers
        m = len(F)
        s = slice(start, start + m)
        c = 0
        for k in _FLOAT_VEC:
            b[k][s] = F[:, c:c + 3]
            c += 3
        for k in _FLOAT_SCALAR:
            b[k][s] = F[:, c]
            c += 1
        for j, k in enumerate(_INT_COLS):
            b[k][s] = Ii[:, j]
        return F[:, c:c + 3], F[:, c + 3:c + 6]

    def _ensure_capacity(self, need):
        """Grow the buffers (and the engine's dashpot estimates with them) to `need` rows."""
        p, e = self.sim.particles, self.sim.engine
        if need > p.capacity:
            vd, wd = e.predicted_velocities()
            rows = min(p.n, len(vd))
            keep_v, keep_w = vd[:rows].copy(), wd[:rows].copy()
            p._grow(need)
            self.sim._bind()
            vd, wd = e.predicted_velocities()
            vd[:rows] = keep_v
            wd[:rows] = keep_w

    def _compact(self, keep_idx):
        """Keep only rows keep_idx (in order) of the owned particles, without notifying."""
        p = self.sim.particles
        m = len(keep_idx)
        for arr in p.buffers.values():
            arr[:m] = arr[keep_idx]
        vd, wd = self.sim.engine.predicted_velocities()
        if len(vd) >= p.n:
            vd[:m] = vd[keep_idx]
            wd[:m] = wd[keep_idx]
        p._n = m
        p._version += 1

    # ------------------------------------------------------------------ set-up and exchange
    def set_dims(self, dims):
        """Force the rank grid (px, py, pz) of the decomposition (before the first run; the
        default is chosen from the box, see choose_dims). px * py * pz must be the number of
        ranks; pz = 1 in 2D; a Lees-Edwards flow axis cannot be cut (checked at the first
        run). Returns self."""
        from ..errors import ConfigurationError
        if self.active:
            raise ConfigurationError("set_dims: the decomposition is fixed after the first run")
        try:
            d = tuple(int(str(v).strip()) if isinstance(v, str) else int(v) for v in dims)
        except (TypeError, ValueError):
            raise ConfigurationError(f"dims: expected 3 positive integers, got {dims!r}") \
                from None
        if len(d) != 3 or min(d) < 1 or int(np.prod(d)) != self.size:
            raise ConfigurationError(f"dims: expected 3 positive integers with product "
                                     f"{self.size} (the number of ranks), got {dims!r}")
        self.user_dims = d
        return self

    def _dims_for(self, sim):
        """The forced rank grid (validated against the scene) or None; and the axes that
        must not be cut."""
        from ..errors import ConfigurationError
        uncut = ()
        if sim.lees_edwards is not None:
            uncut = (int(sim.lees_edwards[1]),)
        d = self.user_dims
        if d is None:
            return None, uncut
        if sim.dim == 2 and d[2] != 1:
            raise ConfigurationError(f"dims: a 2D simulation cannot be cut along z, got {d}")
        for a in uncut:
            if d[a] != 1:
                raise ConfigurationError(
                    f"dims: the Lees-Edwards flow axis {a} cannot be cut (its sheared images "
                    f"move along it); got {d}, allowed: dims[{a}] = 1 (cut the gradient and/or "
                    f"vorticity axes)")
        return d, uncut

    def setup(self):
        """First run: every rank holds the whole scene; cut the box and keep our part."""
        sim = self.sim
        p = sim.particles
        lo, hi = sim.bounding_box()
        per = np.asarray(sim.periodic, bool)
        # ownership needs the gradient coordinate wrapped (the flow axis, where a Lees-Edwards
        # crossing also shifts the particle, is never cut)
        x = self._wrapped(p.position.copy())
        dims, uncut = self._dims_for(sim)
        self.decomp = Decomposition.from_positions(self.size, x, lo, hi, per, sim.dim,
                                                   dims=dims, uncut=uncut)
        next_id = int(self.allreduce(p._next_id, "max"))
        p._next_id = next_id
        # every rank holds the whole scene: keep our part (history stays keyed in the engine)
        self.nghost = 0
        self.n_global = p.n
        p._reduce = self.allreduce          # particle sums (energies, mass) over all ranks
        self._compact(np.flatnonzero(self.decomp.owner(x) == self.rank))
        self.active = True
        self.dirty = True
        self._fast_ok = False

    def _le_wrap(self):
        """Lees-Edwards: move the particles that left through a gradient face to the other
        side, shifted by -/+ the offset along the flow axis and with -/+ U flow velocity,
        exactly as the engine's rebuild does (its own wrap, after the offset is wrapped into
        [0, L_f) by the engine's formula), so that ownership follows the wrapped position.
        Every rank holds the same offset (it advances by U dt each step everywhere and is
        wrapped at the same rebuilds). Rows [0, engine.n) (owned and old ghosts; a ghost's
        wrap is harmless, ghosts are re-sent)."""
        sim, e = self.sim, self.sim.engine
        if sim.lees_edwards is None or not e.le_on or sim.domain is None or e.n == 0:
            return
        lo, hi = sim.domain
        Lf = float(hi[e.le_f] - lo[e.le_f])
        e.le_offset -= np.floor(e.le_offset / Lf) * Lf
        x = np.asarray(sim.particles.buffers["position"])[:e.n]
        y = x[:sim.particles.n, e.le_g]
        self.le_crossings += int(np.count_nonzero((y < lo[e.le_g]) | (y >= hi[e.le_g])))
        e._le_wrap(x)

    def _wrapped(self, x):
        sim = self.sim
        if sim.domain is None:
            return x
        lo, hi = sim.domain
        for a in range(3):
            if sim.periodic[a]:
                L = hi[a] - lo[a]
                x[:, a] -= np.floor((x[:, a] - lo[a]) / L) * L
                x[x[:, a] >= hi[a], a] = lo[a]
        return x

    def band(self):
        sim = self.sim
        p = sim.particles
        rmax = float(p.interaction_radius.max()) if p.n else 0.0
        rmax = self.allreduce(rmax, "max")
        return 2.0 * rmax + float(sim.engine.skin) * (1.0 + 1e-9) + 1e-12 * (1.0 + rmax)

    def exchange(self):
        """Migration, ghosts and contact history (collective). After a candidate-list expiry
        (nothing changed but positions) the incremental compiled exchange; after particles
        were added, removed or reordered on some rank, or before the first step, the full
        re-distribution; and the full one on new cuts when the owned counts drifted apart
        (see rebalance_tolerance). One all-gather of (owned count, needs the full exchange)
        decides, so that every rank takes the same path."""
        t0 = _time.perf_counter()
        try:
            K = self.size
            full = self.dirty or not self._fast_ok
            # the incremental exchange's first pass (owners, emigrants, their packed rows)
            # runs before the decision, so that the sizes of its messages ride on the same
            # all-gather (no count exchange, and no migration round when nothing migrates);
            # it only wraps coordinates, which the full exchange does again
            pre = None if full else self._fast_classify()
            st = np.zeros(2 + K, np.int64)
            st[0] = self.sim.particles.n
            st[1] = 1 if full else 0
            if pre is not None:
                st[2:] = [len(x) for x in pre["segs"]]
            allst = np.empty((K, 2 + K), np.int64)
            ta = _time.perf_counter()
            self._wait(self.comm.Iallgather(st, allst))
            self._tick("x_allgather", ta)
            self.counts = allst[:, 0].copy()
            if allst[:, 1].any():
                self._exchange()
                self.full_exchanges += 1
                self._tick("exchange_full", t0)
            elif self._rebalance_due(self.counts):
                self._rebalance()
                self._exchange()
                self.full_exchanges += 1
                self.rebalances += 1
                c = np.empty(self.size, np.int64)
                self.comm.Allgather(np.array([self.sim.particles.n], np.int64), c)
                self.counts = c
                self._imbalance_floor = _imbalance(c)
                self._tick("exchange_rebalance", t0)
            else:
                # bytes every rank sends to every other: row = sender
                self._exchange_fast(pre, allst[:, 2:])
        finally:
            self.exchange_seconds += _time.perf_counter() - t0
        self._fast_ok = True

    # ------------------------------------------------------------------ re-balancing
    def imbalance(self) -> float:
        """Owned particles: max over ranks / mean - 1 at the last exchange (0: balanced)."""
        return _imbalance(self.counts)

    def _rebalance_due(self, counts) -> bool:
        """The counts drifted more than rebalance_tolerance from the mean, and further than
        tolerance/2 beyond the imbalance left by the last re-balancing (per-axis quantiles
        cannot always balance a grid of cells: no re-balancing at every rebuild then)."""
        tol = self.rebalance_tolerance
        if tol is None or tol <= 0 or self.decomp is None or self.size < 2:
            return False
        imb = _imbalance(counts)
        return imb > tol and imb > self._imbalance_floor + 0.5 * tol

    def _rebalance(self, bins=4096):
        """New cuts: on every cut axis the quantiles k / dims of all owned particles' wrapped
        coordinates, from a global histogram of `bins` bins between the global extremes (two
        all-reduces), interpolated inside the bin. The rank grid (and so the rule that a
        Lees-Edwards flow axis is never cut) stays."""
        D = self.decomp
        p = self.sim.particles
        x = self._wrapped(p.position.copy())
        axes = [a for a in range(3) if D.dims[a] > 1]
        if not axes:
            return
        mm = np.full(2 * len(axes), -np.inf)
        if p.n:
            for t, a in enumerate(axes):
                mm[2 * t] = -x[:, a].min()
                mm[2 * t + 1] = x[:, a].max()
        mm = self.allreduce(mm, "max")
        H = np.zeros((len(axes), bins))
        for t, a in enumerate(axes):
            lo_a, hi_a = -mm[2 * t], mm[2 * t + 1]
            if p.n and np.isfinite(lo_a) and hi_a > lo_a:
                H[t] = np.histogram(x[:, a], bins, range=(lo_a, hi_a))[0]
        H = self.allreduce(H.reshape(-1)).reshape(len(axes), bins)
        cuts = [c.copy() for c in D.cuts]
        for t, a in enumerate(axes):
            lo_a, hi_a = -mm[2 * t], mm[2 * t + 1]
            cum = np.cumsum(H[t])
            N = cum[-1]
            if not (N > 0 and hi_a > lo_a):
                continue
            w = (hi_a - lo_a) / bins
            new = []
            for q in np.arange(1, D.dims[a]) / D.dims[a]:
                target = q * N
                k = min(int(np.searchsorted(cum, target)), bins - 1)
                before = cum[k - 1] if k else 0.0
                frac = (target - before) / H[t, k] if H[t, k] > 0 else 0.0
                new.append(lo_a + (k + min(max(frac, 0.0), 1.0)) * w)
            cuts[a] = np.maximum.accumulate(np.asarray(new, float))
        self.decomp = Decomposition(D.dims, cuts, D.lo, D.hi, D.periodic)

    def _tick(self, name, t0):
        """Add the wall time since t0 to phase `name` (and to phase_cpu the process CPU time
        since the previous tick, wherever it was); returns now."""
        t = _time.perf_counter()
        c = _time.process_time()
        self.phase[name] = self.phase.get(name, 0.0) + (t - t0)
        self.phase_cpu[name] = self.phase_cpu.get(name, 0.0) + (c - self._cpu_mark)
        self._cpu_mark = c
        return t

    def _row_views(self):
        """Every particle buffer and the dashpots' vd, wd as (rows, bytes) uint8 views: one
        packed row per particle (the layout of the migration and ghost messages)."""
        b = self.sim.particles.buffers
        vd, wd = self.sim.engine.predicted_velocities()
        out = []
        for k in sorted(b):
            a = b[k]
            out.append(a.view(np.uint8).reshape(a.shape[0], -1))
        for a in (vd, wd):
            out.append(a.view(np.uint8).reshape(a.shape[0], -1))
        return out

    def _alltoallv_bytes(self, segs, rc=None):
        """Send segs[r] (uint8 arrays) to every rank r; returns the received segments. rc:
        the byte counts this rank receives from every rank, when known (else exchanged)."""
        MPI = self.MPI
        K = self.size
        sc = np.array([len(x) for x in segs], np.int64)
        if rc is None:
            rc = np.empty(K, np.int64)
            self._wait(self.comm.Ialltoall(sc, rc))
        else:
            rc = np.ascontiguousarray(rc, np.int64)
        send = np.concatenate(segs) if K else np.zeros(0, np.uint8)
        recv = np.empty(int(rc.sum()), np.uint8)
        sd = np.concatenate([[0], np.cumsum(sc)[:-1]])
        rd = np.concatenate([[0], np.cumsum(rc)[:-1]])
        self._wait(self.comm.Ialltoallv([send, (sc, sd), MPI.BYTE], [recv, (rc, rd), MPI.BYTE]))
        return [recv[rd[r]:rd[r] + rc[r]] for r in range(K)]

    def _neighbours(self, band):
        """Ranks whose cell lies within `band` of ours (minimum image on periodic axes)."""
        D = self.decomp
        L = D.hi - D.lo
        me = self.rank
        out = []
        for r in range(self.size):
            if r == me:
                continue
            d2 = 0.0
            for a in range(3):
                lo, hi = D.box_lo[me, a], D.box_hi[me, a]
                rlo, rhi = D.box_lo[r, a], D.box_hi[r, a]
                gaps = [max(rlo - hi, lo - rhi, 0.0)]
                if D.periodic[a]:
                    for s in (-L[a], L[a]):
                        gaps.append(max(rlo + s - hi, lo - rhi - s, 0.0))
                g = min(gaps)
                d2 += g * g
            if d2 < band * band:
                out.append(r)
        return np.asarray(out, np.int32)

    def _fast_classify(self):
        """First pass of the incremental exchange (before the all-gather that decides the
        exchange): wrap (Lees-Edwards first), owners, emigrants (sorted by destination), the
        history rows of their pairs and wall contacts, and one message per rank: [header |
        particle rows | pair rows | wall rows], empty when there is nothing for that rank."""
        from .._ext import exchange as X
        t0 = _time.perf_counter()
        sim = self.sim
        p, e = sim.particles, sim.engine
        K, me = self.size, self.rank
        n_old, g_old = p.n, self.nghost
        N_old = n_old + g_old
        b = p.buffers
        hs = max(e.hsize, 0)
        g = self._geom
        self._le_wrap()
        owner = np.empty(n_old, np.int64)
        X.classify(b["position"], n_old, g["lo"], g["hi"], g["per"], g["cutv"], g["coff"],
                   g["dims"], me, owner)
        emig = np.flatnonzero(owner != me).astype(np.int64)
        dest = np.full(N_old, -1, np.int64)
        dest[emig] = owner[emig]
        gowner = np.full(N_old, -1, np.int64)
        gowner[n_old:] = np.repeat(np.arange(K, dtype=np.int64), self.recv_counts)
        pi, pj, pk, ph, qp, qk, qh, perm = e.list_views()
        prow, pcnt = X.route_pairs(pi, pj, pk, ph, len(pk), hs, dest, gowner, K)
        qrow, qcnt = X.route_walls(qp, qk, qh, len(qk), hs, dest, K)
        by_dest = emig[np.argsort(owner[emig], kind="stable")]
        ecnt = np.bincount(owner[emig], minlength=K).astype(np.int64)
        views = self._row_views()
        RB = sum(v.shape[1] for v in views)
        F = np.empty((len(by_dest), RB), np.uint8)
        X.pack_rows(views, by_dest, F)
        old_ids = np.concatenate([b["id"][emig], b["id"][n_old:N_old]])
        segs = []
        e0 = p0 = q0 = 0
        empty = np.zeros(0, np.uint8)
        for r in range(K):
            if ecnt[r] == 0 and pcnt[r] == 0 and qcnt[r] == 0:
                segs.append(empty)
                continue
            hdr = np.array([ecnt[r], pcnt[r], qcnt[r]], np.int64).view(np.uint8)
            segs.append(np.concatenate([
                hdr, F[e0:e0 + ecnt[r]].reshape(-1),
                prow[p0:p0 + pcnt[r]].view(np.uint8).reshape(-1),
                qrow[q0:q0 + qcnt[r]].view(np.uint8).reshape(-1)]))
            e0 += ecnt[r]
            p0 += pcnt[r]
            q0 += qcnt[r]
        self._tick("x_classify_pack", t0)
        return dict(n_old=n_old, g_old=g_old, N_old=N_old, hs=hs, emig=emig, dest=dest,
                    lists=(pi, pj, pk, ph, qp, qk, qh, perm), RB=RB, old_ids=old_ids,
                    segs=segs)

    def _exchange_fast(self, pre, sizes):
        """Incremental exchange (positions changed only): emigrants (found by a compiled pass)
        go to their new owners with the history of their pairs and wall contacts, immigrants
        fill the emigrants' rows, ghosts are re-selected among the particles near the cell's
        faces, and the old pair list, renumbered, carries history by the engine's index
        merge. Particle rows travel as packed bytes, one message per rank and round."""
        from .._ext import exchange as X
        t0 = _time.perf_counter()
        sim = self.sim
        p, e = sim.particles, sim.engine
        D = self.decomp
        K, me = self.size, self.rank
        forces_valid = e.forces_valid
        n_old, N_old, hs = pre["n_old"], pre["N_old"], pre["hs"]
        emig, dest, old_ids, RB = pre["emig"], pre["dest"], pre["old_ids"], pre["RB"]
        pi, pj, pk, ph, qp, qk, qh, perm = pre["lists"]
        b = p.buffers
        g = self._geom
        # 2. the migration round (skipped when no rank sends anything; sizes known from the
        # all-gather)
        HB = (1 + hs) * 8
        if np.any(sizes):
            recv = self._alltoallv_bytes(pre["segs"], sizes[:, me])
        else:
            recv = [np.zeros(0, np.uint8)] * K
        rF, rP, rQ = [], [], []
        for seg in recv:
            if not len(seg):
                continue
            ne_, np_, nq_ = (int(v) for v in np.frombuffer(seg[:24].tobytes(), np.int64))
            c = 24
            rF.append(seg[c:c + ne_ * RB].reshape(ne_, RB))
            c += ne_ * RB
            rP.append(seg[c:c + np_ * HB].view(np.float64).reshape(np_, 1 + hs))
            c += np_ * HB
            rQ.append(seg[c:c + nq_ * HB].view(np.float64).reshape(nq_, 1 + hs))
        rF = np.ascontiguousarray(np.concatenate(rF)) if rF else np.zeros((0, RB), np.uint8)
        rP = np.ascontiguousarray(np.concatenate(rP)) if rP else np.zeros((0, 1 + hs))
        rQ = np.ascontiguousarray(np.concatenate(rQ)) if rQ else np.zeros((0, 1 + hs))
        m = len(rF)
        t0 = self._tick("x_migrate_comm", t0)
        # 3. immigrants into the emigrants' rows (then after the last row); fill the rest
        imm_dst, msrc, mdst, newpos, n_new = X.placement(emig, n_old, m)
        self._ensure_capacity(max(n_old, n_new))
        views = self._row_views()
        X.move_rows(views, msrc, mdst)
        X.unpack_rows(views, rF, imm_dst)
        p._n = n_new
        p._version += 1
        t0 = self._tick("x_place", t0)
        # 4. ghosts: our particles near a cut face, tested against each neighbour's cell
        x = b = None
        b = p.buffers
        x = b["position"]
        cand = np.empty(max(n_new, 1), np.int32)
        mc = X.near_faces(x, n_new, D.box_lo[me], D.box_hi[me], g["cut"], self._band, cand)
        cnt = np.zeros(K, np.int64)
        send_idx = X.ghost_select(x, cand, mc, self._nbr, D.box_lo, D.box_hi, g["per"], g["L"],
                                  self._band, K, cnt)
        G = np.empty((len(send_idx), RB), np.uint8)
        X.pack_rows(views, send_idx, G)
        segs, c = [], 0
        for r in range(K):
            segs.append(G[c:c + cnt[r]].reshape(-1))
            c += cnt[r]
        t0 = self._tick("x_ghost_select", t0)
        recv = self._alltoallv_bytes(segs, None)
        rc = np.array([len(s) // RB for s in recv], np.int64)
        gng = int(rc.sum())
        t0 = self._tick("x_ghost_comm", t0)
        self._ensure_capacity(n_new + gng)
        views = self._row_views()
        b = p.buffers
        if gng:
            X.unpack_rows(views, np.ascontiguousarray(np.concatenate(recv)).reshape(gng, RB),
                          np.arange(n_new, n_new + gng, dtype=np.int64))
        self.nghost = gng
        self.send_idx = send_idx
        self.send_counts = cnt
        self.recv_counts = rc
        # 5. history: the old lists in the new indices plus the immigrants' rows
        sidx = np.concatenate([imm_dst, np.arange(n_new, n_new + gng, dtype=np.int64)])
        sid = b["id"][sidx]
        o = np.argsort(sid, kind="stable")
        sids, sidx = np.ascontiguousarray(sid[o]), np.ascontiguousarray(sidx[o])
        newidx = np.empty(N_old, np.int64)
        newidx[:n_old] = newpos
        moved = X.lookup_ids(sids, sidx, old_ids)
        newidx[emig] = moved[:len(emig)]
        newidx[n_old:] = moved[len(emig):]
        npi, npj, nk, nh = X.renumber_pairs(pi, pj, pk, ph, len(pk), hs, newidx, n_new, rP,
                                            sids, sidx)
        hw = max(hs, 1)
        if len(qk):
            nq = newidx[qp]
            keep = np.flatnonzero((nq >= 0) & (nq < n_new) & (dest[qp] < 0))
        else:
            keep = np.zeros(0, np.int64)
        wk = np.concatenate([qk[keep], X.decode_keys(rQ)])
        wh = np.zeros((len(wk), hw))
        if hs:
            wh[:len(keep), :hs] = qh[keep, :hs]
            wh[len(keep):, :hs] = rQ[:, 1:]
        if len(rQ):
            o = np.argsort(wk, kind="stable")
            wk, wh = wk[o], wh[o]
        # the owned rows in id order: the old order without emigrants, merged with immigrants
        new_perm = None
        if perm is not None and len(perm) == n_old and not len(emig) and not m:
            new_perm = perm                  # the owned rows did not change
        elif perm is not None and len(perm) == n_old:
            a = newpos[np.asarray(perm)]
            a = a[a >= 0]
            ids = b["id"]
            im_sorted = imm_dst[np.argsort(ids[imm_dst], kind="stable")]
            at = np.searchsorted(ids[a], ids[im_sorted])
            new_perm = np.insert(a, at, im_sorted)
        e.seed_history(nk, nh, wk, wh, pair_i=npi, pair_j=npj, id_perm=new_perm)
        sim._bind()
        self._set_refresh_layout()
        t0 = self._tick("x_history", t0)
        e.rebuild()
        e.forces_valid = forces_valid
        self.exchanges += 1
        self.fast_exchanges += 1
        self.migrated += m
        self._tick("x_rebuild", t0)

    def _geometry(self, band):
        """Numbers of the decomposition for the compiled passes (set at each full exchange)."""
        D = self.decomp
        sim = self.sim
        if sim.domain is not None:
            lo, hi = (np.asarray(v, float) for v in sim.domain)
        else:
            lo, hi = np.zeros(3), np.ones(3)
        per = np.asarray(sim.periodic, bool) & (sim.domain is not None)
        self._geom = dict(
            lo=np.ascontiguousarray(lo, float), hi=np.ascontiguousarray(hi, float),
            per=per.astype(np.int32), L=np.ascontiguousarray(hi - lo, float),
            cutv=np.ascontiguousarray(np.concatenate([np.zeros(0)] + list(D.cuts)), float),
            coff=np.concatenate([[0], np.cumsum([len(c) for c in D.cuts])]).astype(np.int32),
            dims=np.asarray(D.dims, np.int32),
            cut=(np.asarray(D.dims) > 1).astype(np.int32))
        self._band = band
        self._nbr = self._neighbours(band)

    def _set_refresh_layout(self):
        """Message layout of the per-step ghost refresh: to every other rank the two step
        flags, then 15 numbers per ghost it holds of ours."""
        K, me = self.size, self.rank
        nf = 2 if K <= _FLAGS_IN_REFRESH_MAX_RANKS else 0
        self._nf = nf
        sc = np.where(np.arange(K) == me, 0, nf + 15 * self.send_counts).astype(np.int64)
        rc = np.where(np.arange(K) == me, 0, nf + 15 * self.recv_counts).astype(np.int64)
        self._send_buf = np.empty(int(sc.sum()))
        self._recv_buf = np.empty(int(rc.sum()))
        sd = np.concatenate([[0], np.cumsum(sc)[:-1]]).astype(np.int64)
        rd = np.concatenate([[0], np.cumsum(rc)[:-1]]).astype(np.int64)
        self._refresh_layout = ((sc, sd), (rc, rd))
        # persistent requests, one receive and one send per rank with something to say (all
        # ranks while the flags ride on the refresh), on views of the two buffers: a step
        # starts them all and waits for them (see _wait)
        for q in self._refresh_reqs:
            q.Free()
        reqs = []
        for r in range(K):
            if r != me and rc[r]:
                reqs.append(self.comm.Recv_init(self._recv_buf[rd[r]:rd[r] + rc[r]], r,
                                                _REFRESH_TAG))
        for r in range(K):
            if r != me and sc[r]:
                reqs.append(self.comm.Send_init(self._send_buf[sd[r]:sd[r] + sc[r]], r,
                                                _REFRESH_TAG))
        self._refresh_reqs = reqs

    def _exchange(self):
        sim = self.sim
        p, e = sim.particles, sim.engine
        D = self.decomp
        K, me = self.size, self.rank
        forces_valid = e.forces_valid
        self.nghost = 0
        # 1. the contact history we hold for pairs with an owned particle (keys carry ids)
        nown = p.n
        h = e.history() if (e.npairs or e.nq) else None
        if h is not None:
            pk, ph = h["pair_key"], h["pair_history"]
            qk, qh = h["wall_key"], h["wall_history"]
            if self.dirty:
                # particles were added/removed/reordered since the lists were built: keep
                # the rows of pairs with a particle we own (without changes every row has one)
                own_ids = np.sort(p.id.copy())
                lo_id, hi_id = pk >> 32, pk & 0xFFFFFFFF
                keep = np.isin(lo_id, own_ids) | np.isin(hi_id, own_ids)
                pk, ph = pk[keep], ph[keep]
                keep = np.isin(qk >> 32, own_ids)
                qk, qh = qk[keep], qh[keep]
        else:
            hs = max(e.hsize, 0)
            pk, ph = np.zeros(0, np.int64), np.zeros((0, hs))
            qk, qh = np.zeros(0, np.int64), np.zeros((0, hs))
        hs = ph.shape[1] if ph.ndim == 2 else 0
        # 2. wrap (Lees-Edwards first) and find the particles that left our cell
        sim._bind()                          # engine rows = the owned particles
        self._le_wrap()
        x = p.position
        x[:] = self._wrapped(x)
        owner = D.owner(x) if nown else np.zeros(0, np.int64)
        go = np.flatnonzero(owner != me)
        dest = owner[go]
        order = np.argsort(dest, kind="stable")
        go, dest = go[order], dest[order]
        counts = np.bincount(dest, minlength=K).astype(np.int64)
        F, Ii = self._pack(go)
        rF, rc = self._alltoallv(F, counts)
        rI, _ = self._alltoallv(Ii, counts)
        # their pair history (every pair they are in) and wall history go with them
        mig_ids = p.id[go]
        srt = np.argsort(mig_ids)
        sid, sdest = mig_ids[srt], dest[srt]

        def route(ids):
            pos = np.clip(np.searchsorted(sid, ids), 0, max(len(sid) - 1, 0))
            hit = (sid[pos] == ids) if len(sid) else np.zeros(len(ids), bool)
            return np.where(hit, sdest[pos] if len(sid) else -1, -1)

        prow_d = []
        prow_k = []
        if len(pk):
            for ids in (pk >> 32, pk & 0xFFFFFFFF):
                d = route(ids)
                sel = np.flatnonzero(d >= 0)
                prow_d.append(d[sel])
                prow_k.append(sel)
        if prow_d:
            pd = np.concatenate(prow_d)
            ps = np.concatenate(prow_k)
        else:
            pd = np.zeros(0, np.int64)
            ps = np.zeros(0, np.int64)
        o = np.argsort(pd, kind="stable")
        pd, ps = pd[o], ps[o]
        pc = np.bincount(pd, minlength=K).astype(np.int64)
        rpk, _ = self._alltoallv(pk[ps].reshape(-1, 1), pc)
        rph, _ = self._alltoallv(np.ascontiguousarray(ph[ps]).reshape(len(ps), hs) if hs
                                 else np.zeros((len(ps), 1)), pc)
        rph = rph[:, :hs] if hs else rph
        qd = route(qk >> 32) if len(qk) else np.zeros(0, np.int64)
        qs = np.flatnonzero(qd >= 0)
        o = np.argsort(qd[qs], kind="stable")
        qs = qs[o]
        qc = np.bincount(qd[qs], minlength=K).astype(np.int64)
        rqk, _ = self._alltoallv(qk[qs].reshape(-1, 1), qc)
        rqh, _ = self._alltoallv(np.ascontiguousarray(qh[qs]).reshape(len(qs), hs) if hs
                                 else np.zeros((len(qs), 1)), qc)
        rqh = rqh[:, :hs] if hs else rqh
        # 3. drop the emigrants, append the immigrants
        stay = np.flatnonzero(owner == me)
        self._compact(stay)
        m = len(rF)
        self._ensure_capacity(p.n + m)
        vdi, wdi = self._unpack(p.n, rF, rI)
        vd, wd = e.predicted_velocities()
        vd[p.n:p.n + m] = vdi
        wd[p.n:p.n + m] = wdi
        p._n += m
        # 4. ghosts: our particles within `band` of every other rank's cell
        band = self.band()
        x = p.position
        send, cnt = [], np.zeros(K, np.int64)
        for r in range(K):
            if r == me:
                continue
            sel = np.flatnonzero(D.near(r, x, band))
            send.append(sel)
            cnt[r] = len(sel)
        self.send_idx = np.concatenate(send).astype(np.int64) if send else np.zeros(0, np.int64)
        self.send_counts = cnt
        F, Ii = self._pack(self.send_idx)
        gF, rc = self._alltoallv(F, cnt)
        gI, _ = self._alltoallv(Ii, cnt)
        self.recv_counts = rc
        g = len(gF)
        self._ensure_capacity(p.n + g)
        self.nghost = g
        vdg, wdg = self._unpack(p.n, gF, gI)
        vd, wd = e.predicted_velocities()
        vd[p.n:p.n + g] = vdg
        wd[p.n:p.n + g] = wdg
        self._geometry(band)
        # 5. history: ours, then what came with the immigrants (same values where both)
        allk = np.concatenate([pk, rpk.reshape(-1)])
        hw = max(hs, 1)

        def rows(a, m):
            return np.asarray(a, float).reshape(m, hw) if hs else np.zeros((m, hw))

        # a key may come twice (ours and a migrant's copy, or with both ends of a pair):
        # the copies are equal, the rebuild takes the first
        allh = np.concatenate([rows(ph, len(pk)), rows(rph, len(rpk))])
        wk = np.concatenate([qk, rqk.reshape(-1)])
        wh = np.concatenate([rows(qh, len(qk)), rows(rqh, len(rqk))])
        e.seed_history(allk, allh, wk, wh)
        self.sim._bind()
        self._set_refresh_layout()
        self.n_global = int(self.allreduce(float(p.n)))
        e.rebuild()
        # owned particles brought their forces along: still valid unless particles were
        # added or removed (then the caller computes them)
        e.forces_valid = forces_valid
        self.dirty = False
        self.exchanges += 1

    def refresh_ghosts(self, far=False, error=0):
        """Owners send the ghosts' state after the drift, and every rank its two step flags
        (needs a rebuild, error) to every other rank in the same message: returns the flags'
        maximum over all ranks. The ghosts' rows are written only when no flag is set (a
        rebuild re-sends the ghosts anyway)."""
        from .._ext import exchange as X
        t0 = _time.perf_counter()
        e = self.sim.engine
        n = self.sim.particles.n
        b = self.sim.particles.buffers
        vd, wd = e.predicted_velocities()
        nf = self._nf
        flags = np.array([float(far), float(error)])
        if not nf:
            # many ranks: the flags by one reduction (log K), not one message per rank
            self._wait(self.comm.Iallreduce(flags.copy(), flags, op=self.MPI.MAX))
        X.refresh_pack(b["position"], b["velocity"], b["angular_velocity"], vd, wd,
                       self.send_idx, self.send_counts, self.rank, float(far), float(error),
                       self._send_buf, nf)
        reqs = self._refresh_reqs
        if reqs:
            self.MPI.Prequest.Startall(reqs)
            self._wait(reqs)
        if nf:
            X.refresh_flags(self._recv_buf, self.recv_counts, self.rank, flags)
        if not flags.any():
            X.refresh_unpack(self._recv_buf, self.recv_counts, self.rank, n, b["position"],
                             b["velocity"], b["angular_velocity"], vd, wd, nf)
            self.ghost_rows_sent += len(self.send_idx)
        self.refresh_seconds += self._tick("refresh_sync", t0) - t0
        return flags

    def prepare_output(self):
        """Collective: make the distribution current (the full or incremental exchange, on
        every rank if any rank has changed particles or an expired candidate list) before
        gathering a restart point or a snapshot."""
        e = self.sim.engine
        if self.active and self.allreduce(1.0 if (self.dirty or e.needs_rebuild) else 0.0,
                                          "max"):
            self.exchange()

    def sync_ghosts(self):
        """Collective: the ghosts' rows get their owners' current state. Needed before a
        force evaluation outside the step loop (recorded contacts for output, forces after a
        change): a step ends with the last half kick, which every rank applies to its ghosts
        with its part of their forces only; the step loop overwrites them after the next
        drift, a force pass between runs must not see them."""
        if not self.active:
            return
        if self.allreduce(1.0 if self.dirty else 0.0, "max"):
            self.exchange()                  # the ghost layout is stale somewhere
        else:
            self.refresh_ghosts(False, 0)

    # ------------------------------------------------------------------ the loop
    def run_block(self, nsteps, record):
        """nsteps steps in lockstep with the other ranks; returns the steps done."""
        sim, e = self.sim, self.sim.engine
        if not self.active:
            self.setup()
        t0 = _time.perf_counter()
        go, stale = self.allreduce([1.0 if (self.dirty or e.needs_rebuild) else 0.0,
                                    0.0 if e.forces_valid else 1.0], "max")
        self._tick("block_start", t0)
        if go:
            self.exchange()
        elif stale:
            self.refresh_ghosts(False, 0)    # forces outside the loop need current ghosts
        if not e.forces_valid:
            e.compute_forces(record=False)
        done = 0
        tick = self._tick
        # (Simulation.run turns cyclic garbage collection off around the block: its pauses,
        # up to a few ms on one rank, would hold up the others at the next refresh)
        fuse = bool(self.fuse_passes)
        try:
            for s in range(nsteps):
                # a rank whose last step failed does not start another one; all stop together
                t0 = _time.perf_counter()
                far = e.half_step(fuse) if not e.error else False
                tick("half_step", t0)
                out = self.refresh_ghosts(far, e.error)      # also all ranks' flags
                if out[1]:
                    break
                if out[0]:
                    self.exchange()
                t0 = _time.perf_counter()
                # the closing kick waits for the next half_step, except after the block's
                # last step (finish_step keeps it when it records or fails)
                e.finish_step(record and s == nsteps - 1, defer_kick=fuse and s < nsteps - 1)
                tick("finish_step", t0)
                done += 1
        finally:
            # v and w at the end of the last step done (a kick is pending only if the loop
            # was left by an exception right after a deferred one)
            e.flush_kick()
        # one reduction ends the block: every rank's error code (one count per code, the
        # highest code present wins, as a maximum would) and the wall forces and torques
        t0 = _time.perf_counter()
        self._sum_walls(extra=_ERR_CODES, error=e.error)
        self._tick("block_end", t0)
        return done

    def sum_walls(self):
        """Wall forces and torques summed over ranks (each rank holds its particles' part);
        nothing to do right after run_block, whose last reduction summed them."""
        if self._walls_summed:
            self._walls_summed = False
            return
        self._sum_walls()

    def _sum_walls(self, extra=0, error=0):
        e = self.sim.engine
        W = len(self.sim.walls)
        v = e.wall_views() if W else None
        buf = np.zeros(6 * W + extra)
        if W:
            buf[:3 * W] = v["force"][:W].reshape(-1)
            buf[3 * W:6 * W] = v["torque"][:W].reshape(-1)
        if extra and error:
            buf[6 * W + min(int(error), extra - 1)] = 1.0
        tot = np.empty_like(buf)
        self._wait(self.comm.Iallreduce(buf, tot, op=self.MPI.SUM))
        if W:
            v["force"][:W] = tot[:3 * W].reshape(W, 3)
            v["torque"][:W] = tot[3 * W:6 * W].reshape(W, 3)
        self._walls_summed = bool(extra)
        if extra:
            codes = np.flatnonzero(tot[6 * W:] > 0.5)
            if len(codes) and not e.error:
                e.error = int(codes[-1])
                e.err_i = -1
                e.err_j = -1

    # ------------------------------------------------------------------ gathering
    def local_contacts(self):
        """This rank's share of the contacts (pairs whose lower-id particle it owns, wall
        contacts of its particles), with i/j as particle ids (j = -k-1 for wall k)."""
        sim = self.sim
        c = sim.engine.contacts() if sim.engine.recorded else None
        # the same decision on every rank (the ghost sync is collective)
        if self.allreduce(0.0 if c is not None else 1.0, "max"):
            sim._prepare()
            self.sync_ghosts()
            sim.engine.compute_forces(record=True)
            self._walls_summed = False
            self.sum_walls()
            sim._sync_walls_from_engine()
            c = sim.engine.contacts()
        n = sim.particles.n
        ids = sim.particles.buffers["id"][:n + self.nghost]
        i, j = c["i"], c["j"]
        keep = i < n
        out = {k: np.asarray(v)[keep] for k, v in c.items()}
        out["i"] = ids[i[keep]]
        jj = j[keep]
        out["j"] = np.where(jj >= 0, ids[np.maximum(jj, 0)], jj)
        return out

    def gather_particles(self, root=0):
        """Every particle buffer, all ranks' owned particles in id order (on root)."""
        p = self.sim.particles
        n = p.n
        F, Ii = self._pack(np.arange(n))
        gF = self.gatherv(F, root)
        gI = self.gatherv(Ii, root)
        if gF is None:
            return None
        o = np.argsort(gI[:, 1], kind="stable")
        gF, gI = gF[o], gI[o]
        out = {}
        c = 0
        for k in _FLOAT_VEC:
            out[k] = np.ascontiguousarray(gF[:, c:c + 3])
            c += 3
        for k in _FLOAT_SCALAR:
            out[k] = np.ascontiguousarray(gF[:, c])
            c += 1
        for m, k in enumerate(_INT_COLS):
            out[k] = gI[:, m].astype(p.buffers[k].dtype)
        return out

    def gather_snapshot(self, contacts=True, root=0):
        """The global Snapshot (on root; None elsewhere; root=None: on every rank)."""
        from ..io.snapshot import ContactArrays, ParticleArrays
        sim = self.sim
        P = self.gather_particles(root)
        if contacts:
            c = self.local_contacts()
            fcols = np.concatenate([c["point"], c["overlap"][:, None],
                                    c["tangential_overlap"][:, None], c["normal"], c["force"],
                                    c["normal_force"][:, None], c["tangential_force"],
                                    c["elastic_energy"][:, None]], axis=1) \
                if len(c["i"]) else np.zeros((0, 16))
            icols = np.stack([c["i"], c["j"]], axis=1).astype(np.int64) if len(c["i"]) \
                else np.zeros((0, 2), np.int64)
            gf = self.gatherv(np.ascontiguousarray(fcols, float), root)
            gi = self.gatherv(np.ascontiguousarray(icols), root)
        lo, hi = sim.bounding_box()
        if P is None:
            return None
        parts = ParticleArrays(P["position"], P["radius"], velocity=P["velocity"],
                               angular_velocity=P["angular_velocity"], mass=P["mass"],
                               inertia=P["inertia"], species=P["species"], id=P["id"],
                               force=P["force"], fixed=P["fixed"].astype(bool))
        ca = ContactArrays()
        eel = 0.0
        if contacts and len(gi):
            ids = P["id"]
            i = np.searchsorted(ids, gi[:, 0])
            j = np.where(gi[:, 1] >= 0, np.searchsorted(ids, np.maximum(gi[:, 1], 0)), gi[:, 1])
            ca = ContactArrays(i, j, gf[:, 0:3], gf[:, 3], gf[:, 4], gf[:, 5:8], gf[:, 8:11],
                               gf[:, 11], gf[:, 12:15])
            eel = float(gf[:, 15].sum())
        return sim._snapshot_of(parts, ca, eel, (lo, hi))

    def gather_history(self, P, root=0):
        """Candidate pairs and wall candidates with history, once each, with i/j as indices
        into the gathered (id-ordered) particles P — the layout of engine.history()."""
        e = self.sim.engine
        n = self.sim.particles.n
        h = e.history()
        ids = self.sim.particles.buffers["id"][:n + self.nghost]
        pi, pj = h["pair_i"].astype(np.int64), h["pair_j"].astype(np.int64)
        # a pair belongs to the rank owning its first (lower-id) particle
        keep = pi < n
        hs = e.hsize
        prow = np.concatenate([h["pair_key"][keep, None], ids[pi[keep], None],
                               ids[pj[keep], None], h["pair_image"][keep].astype(np.int64)],
                              axis=1)
        ph = np.ascontiguousarray(h["pair_history"][keep]).reshape(-1, hs) if hs else \
            np.zeros((int(keep.sum()), 0))
        qrow = np.stack([h["wall_key"], ids[h["wall_particle"].astype(np.int64)],
                         h["wall_index"].astype(np.int64), h["wall_sub"].astype(np.int64)],
                        axis=1) if len(h["wall_key"]) else np.zeros((0, 4), np.int64)
        qh = np.ascontiguousarray(h["wall_history"]).reshape(-1, hs) if hs else \
            np.zeros((len(qrow), 0))
        gp = self.gatherv(np.ascontiguousarray(prow, np.int64), root)
        gph = self.gatherv(np.ascontiguousarray(ph if hs else np.zeros((len(prow), 1))), root)
        gq = self.gatherv(np.ascontiguousarray(qrow, np.int64), root)
        gqh = self.gatherv(np.ascontiguousarray(qh if hs else np.zeros((len(qrow), 1))), root)
        if gp is None:
            return None
        gid = P["id"]
        i = np.searchsorted(gid, gp[:, 1])
        j = np.searchsorted(gid, gp[:, 2])
        o = np.lexsort((j, i))
        q = np.searchsorted(gid, gq[:, 1])
        oq = np.argsort(gq[:, 0], kind="stable")
        return dict(pair_key=gp[o, 0], pair_i=i[o].astype(np.int32),
                    pair_j=j[o].astype(np.int32), pair_image=gp[o, 3:6].astype(np.int8),
                    pair_history=gph[o][:, :hs],
                    wall_key=gq[oq, 0], wall_particle=q[oq].astype(np.int32),
                    wall_index=gq[oq, 2].astype(np.int32), wall_sub=gq[oq, 3].astype(np.int32),
                    wall_history=gqh[oq][:, :hs])

    def describe(self) -> str:
        d = self.decomp
        return (f"MPI rank {self.rank} of {self.size}: cells {d.dims if d else None}, "
                f"{self.sim.particles.n} owned, {self.nghost} ghosts")

    def apply_boundary(self, b):
        """Apply a boundary on every rank: inserters see the whole system (identically ordered,
        same generator on every rank, so all ranks place the same particles with the same ids)
        and each rank keeps the new particles in its cell; deleters and flux counters act on the
        rank's own particles and their counters are summed over ranks."""
        from ..boundaries.insertion import InsertionBoundary
        sim = self.sim
        if not self.active:
            b.apply(sim)                    # before the first run every rank has the whole scene
            return
        if isinstance(b, InsertionBoundary):
            p = sim.particles
            mine = p.id.copy()
            F, Ii = self._pack(np.arange(p.n))
            gF = self.gatherv(F, None)
            gI = self.gatherv(Ii, None)
            o = np.argsort(gI[:, 1], kind="stable")
            gF, gI = gF[o], gI[o]
            N = len(gF)
            self.nghost = 0
            self._ensure_capacity(N)
            self._unpack(0, gF, gI)
            p._n = N
            p._version += 1
            sim._bind()
            n_before = p.n
            b.apply(sim)
            x = self._wrapped(p.position[n_before:].copy())
            new_mine = np.flatnonzero(self.decomp.owner(x) == self.rank) + n_before
            old_mine = np.flatnonzero(np.isin(p.id[:n_before], mine))
            self._compact(np.concatenate([old_mine, new_mine]))
            sim._bind()
            self.dirty = True
            sim.engine.forces_valid = False
            p._next_id = int(self.allreduce(p._next_id, "max"))
            return
        before = {k: getattr(b, k) for k in _COUNTERS if hasattr(b, k)}
        b.apply(sim)
        if before:
            keys = list(before)
            delta = self.allreduce([float(getattr(b, k)) - float(before[k]) for k in keys])
            for k, d in zip(keys, delta):
                v = before[k] + d
                setattr(b, k, int(round(v)) if isinstance(before[k], (int, np.integer)) else v)
            if hasattr(b, "net_mass") and b.net_mass and hasattr(b, "mass_plus"):
                b.net_mass[-1] = b.mass_plus - b.mass_minus
