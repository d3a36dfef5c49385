"""Contact detection: candidate pairs of particles within reach of each other.

Three detectors share one interface (see ``ARCHITECTURE.md``, "Detection"):

``BruteForce``
    O(n^2) oracle.
``LinkedCell``
    One grid level whose cell size is the largest interaction diameter (``2 * max(reach)``),
    half-shell search (13 forward cells in 3D, 4 in 2D).
``HGrid``
    Hierarchical grid (Ogarko & Luding 2012; Krijgsman, Ogarko & Luding 2014): particles go to
    the level whose cell size just exceeds their interaction diameter; own-level half-shell
    search; cross-level range queries top-down (default) or bottom-up; the number of levels and
    the cell sizes are chosen by minimising a cost model over the size distribution.

Every detector::

    build(position (n,3) f8, reach (n,) f8, box_lo (3,), box_hi (3,), periodic (3,) bool, dim)
    pairs() -> (i int32 (P,), j int32 (P,), image int8 (P,3))
    insert(position_new (m,3), reach_new (m,), first_index) -> (i, j, image)
    describe() -> str

A pair is each unordered ``{i, j}``, reported once, with
``|x_i - x_j + image * L| < reach_i + reach_j``, ``L = box_hi - box_lo``; image is nonzero only
on periodic axes (nearest image only). ``pairs()`` returns the pairs among every particle in the
structure: those of the last ``build`` and all inserted since. Lengths in metres (any consistent
unit works: nothing here depends on the unit).
"""
from __future__ import annotations

import math

import numpy as np

from pydpm._ext import detection as _k
from pydpm.errors import ConfigurationError

__all__ = ["BruteForce", "LinkedCell", "HGrid", "hgrid_cost"]

_EMPTY = (np.empty(0, np.int32), np.empty(0, np.int32), np.empty((0, 3), np.int8))

# fewest particles for the threaded build passes and pair search (below, serial is cheaper)
_THREADED_MIN = 4096


# ---------------------------------------------------------------------------------------------
# Validation (strict at the boundary; the kernels trust their input)


def _as_positions(position, name):
    p = np.asarray(position, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ConfigurationError(f"{name} must have shape (n, 3), got {p.shape}")
    return np.ascontiguousarray(p)


def _as_reach(reach, n, name):
    r = np.asarray(reach, dtype=np.float64)
    if r.ndim != 1 or r.shape[0] != n:
        raise ConfigurationError(f"{name} must have shape ({n},), got {r.shape}")
    return np.ascontiguousarray(r)


def _summary(p, r, pname, rname, threads=0):
    """One compiled pass: finite checks and bounds. Returns (pmin (3,), pmax (3,), rmin, rmax)."""
    out = np.empty(8)
    if threads > 0 and len(p) >= _THREADED_MIN:
        badp, badr = _k.summarize_threaded(p, r, out, threads)
    else:
        badp, badr = _k.summarize(p, r, out)
    if badp:
        raise ConfigurationError(f"{pname} must be finite (found {badp} NaN or inf values)")
    if badr or (len(r) and out[6] <= 0.0):
        raise ConfigurationError(f"{rname} must be finite and > 0 (allowed range (0, inf))")
    return out[:3], out[3:6], out[6], out[7]


def _check_dim(dim):
    if isinstance(dim, (bool, np.bool_)) or not isinstance(dim, (int, np.integer)) or dim not in (2, 3):
        raise ConfigurationError(f"dim must be 2 or 3, got {dim!r}")
    return int(dim)


def _as_box(box_lo, box_hi, periodic, dim):
    lo = np.asarray(box_lo, dtype=np.float64).reshape(-1)
    hi = np.asarray(box_hi, dtype=np.float64).reshape(-1)
    if lo.shape != (3,):
        raise ConfigurationError(f"box_lo must have shape (3,), got {np.shape(box_lo)}")
    if hi.shape != (3,):
        raise ConfigurationError(f"box_hi must have shape (3,), got {np.shape(box_hi)}")
    per = np.asarray(periodic)
    if per.shape != (3,):
        raise ConfigurationError(f"periodic must have shape (3,), got {per.shape}")
    if per.dtype != np.bool_ and not np.isin(per, (0, 1)).all():
        raise ConfigurationError("periodic must hold booleans (True/False per axis)")
    per = per.astype(bool)
    per[dim:] = False  # dim=2: z ignored
    for a in np.flatnonzero(per):
        if not (np.isfinite(lo[a]) and np.isfinite(hi[a]) and hi[a] > lo[a]):
            raise ConfigurationError(
                f"box_lo/box_hi on periodic axis {a} must be finite with box_hi > box_lo, "
                f"got [{lo[a]}, {hi[a]}]")
    length = np.where(per, hi - lo, 0.0)
    return lo, hi, per, np.ascontiguousarray(length)


def _check_periodic(pmin, pmax, n, reach_max, lo, hi, per, length, name):
    for a in np.flatnonzero(per):
        if 4.0 * reach_max > length[a]:
            raise ConfigurationError(
                f"periodic length box_hi - box_lo on axis {a} ({length[a]:g}) must be >= "
                f"2 * (largest reach_i + reach_j) = {4.0 * reach_max:g}: only the nearest "
                f"image is supported (reduce reach or enlarge the box)")
        if n:
            if pmin[a] < lo[a] or pmax[a] >= hi[a]:
                raise ConfigurationError(
                    f"{name}[:, {a}] must be wrapped into [box_lo, box_hi) = "
                    f"[{lo[a]:g}, {hi[a]:g}) on the periodic axis {a}")


class _State:
    """Validated scene of a build (positions, reach, box)."""

    def __init__(self, position, reach, box_lo, box_hi, periodic, dim, threads=0):
        self.dim = _check_dim(dim)
        self.position = _as_positions(position, "position")
        n = self.position.shape[0]
        if n >= 2**31:
            raise ConfigurationError(f"position must have fewer than 2**31 rows, got {n}")
        self.reach = _as_reach(reach, n, "reach")
        self.lo, self.hi, self.periodic, self.length = _as_box(box_lo, box_hi, periodic, self.dim)
        self.periodic_u8 = np.ascontiguousarray(self.periodic.astype(np.uint8))
        self.pmin, self.pmax, rmin, rmax = _summary(self.position, self.reach, "position", "reach",
                                                    threads)
        self.reach_min = float(rmin) if n else 0.0
        self.reach_max = float(rmax) if n else 0.0
        _check_periodic(self.pmin, self.pmax, n, self.reach_max, self.lo, self.hi,
                        self.periodic, self.length, "position")
        self.n = n

    def validate_new(self, position_new, reach_new, first_index, n_total):
        p = _as_positions(position_new, "position_new")
        r = _as_reach(reach_new, p.shape[0], "reach_new")
        if isinstance(first_index, (bool, np.bool_)) or not isinstance(first_index, (int, np.integer)):
            raise ConfigurationError(f"first_index must be an int, got {first_index!r}")
        if first_index != n_total:
            raise ConfigurationError(
                f"first_index must equal the number of particles already in the structure "
                f"({n_total}); got {first_index} (rebuild after removing particles)")
        pmin, pmax, _, rnew = _summary(p, r, "position_new", "reach_new")
        rmax = max(self.reach_max, float(rnew) if len(r) else 0.0)
        _check_periodic(pmin, pmax, len(p), rmax, self.lo, self.hi, self.periodic, self.length,
                        "position_new")
        if first_index + len(p) >= 2**31:
            raise ConfigurationError("first_index + len(position_new) must be < 2**31")
        return p, r, rmax


def _check_build_called(obj):
    if obj._state is None:
        raise ConfigurationError("build() must be called before pairs(), insert() or describe()")


# ---------------------------------------------------------------------------------------------
# Cost model (Ogarko & Luding 2012; Krijgsman et al. 2014): estimated work of one build+search


# Costs in ns, fitted (non-negative least squares on relative error) to build+pairs timings of
# 94 configurations (N = 1e5, phi 0.6 and 0.1, size ratios 1..100, 1..6 levels, both search
# directions; fit within +-25 % for most). A run's cost includes its cache misses.
COST_CHECK = 3.2      # one distance check
COST_RUN = 26.0       # one contiguous run of cells scanned (offset reads, loop setup, misses)
COST_CELL = 0.5       # one cell of the dense cell table (sort, prefix sum, own-level sweep)
COST_QUERY = 7.5      # setting up one cross-level range query (particle x level)


def _extents(state):
    """Extent of the region holding the particles per axis (box on periodic axes)."""
    ext = np.ones(3)
    if state.n:
        # at least one largest diameter thick (a flat layer still fills one cell)
        ext = np.maximum(state.pmax - state.pmin, 2.0 * state.reach_max)
    for a in range(state.dim):
        if state.periodic[a]:
            ext[a] = state.length[a]
    return ext[: state.dim]


def hgrid_cost(sizes, diam, weight, extent, dim, search="top_down"):
    """Estimated cost (ns) of build + pair search of an HGrid with the given cell sizes.

    Parameters
    ----------
    sizes : (L,) increasing cell sizes; the last must be >= max(diam).
    diam : (s,) sample of interaction diameters (2 * reach); weight : (s,) particles each
        sample stands for.
    extent : (dim,) extent of the particle region per axis; dim : 2 or 3.
    search : "top_down" or "bottom_up".

    Returns
    -------
    total : float, and a dict of the parts (own-level checks, cross-level checks, runs, cells,
    queries) and per-level particle counts.

    Model: level l holds n_l particles at number density rho_l = n_l / V in cells of size h_l.
    Own level: n_l * rho_l * h_l^D * (3^D / 2) distance checks (half shell), V / h_l^D cells
    swept and (3^(D-1)+1)/2 + 1 runs of cells per particle. Cross level: a particle of diameter d
    queries level k over a box of side d + dmax_k, which meets (d + dmax_k)/h_k + 1 cells per
    axis, hence (...)^(D-1) runs along x and rho_k * prod(d + dmax_k + h_k) distance checks
    (each side capped at the extent of the region).
    """
    sizes = np.asarray(sizes, dtype=float)
    D = dim
    ext = np.asarray(extent, dtype=float)
    V = float(np.prod(ext))
    L = len(sizes)
    lev = np.minimum(np.searchsorted(sizes, diam, side="left"), L - 1)
    n_l = np.bincount(lev, weights=weight, minlength=L)
    dmax_l = np.array([diam[lev == l].max() if n_l[l] > 0 else 0.0 for l in range(L)])
    rho = n_l / V
    # a level's cell table holds at most max(8 n_l, 64) cells (_Grid._geometry enlarges the
    # cells beyond that): model the enlarged cells
    cap = np.maximum(8.0 * n_l, 64.0)
    full = np.prod(np.maximum(1.0, ext[None, :] / sizes[:, None]), axis=1)
    sizes = np.where(full > cap, sizes * (full / cap) ** (1.0 / D), sizes)
    half_shell = 0.5 * 3**D
    runs_per_cell = (3 ** (D - 1) + 1) / 2 + 1
    own_checks = float(np.sum(n_l * rho * sizes**D * half_shell))
    ncell = np.maximum(1.0, np.prod(np.maximum(1.0, ext[None, :] / sizes[:, None]), axis=1))
    ncell = np.where(n_l > 0, ncell, 1.0)
    cells = float(ncell.sum())
    runs = float(np.sum(n_l * runs_per_cell))  # the own-level scans run per particle
    cross_checks = 0.0
    queries = 0.0
    for l in range(L):
        sel = lev == l
        if not sel.any():
            continue
        d = diam[sel]
        wt = weight[sel]
        ks = range(l) if search == "top_down" else range(l + 1, L)
        for k in ks:
            if n_l[k] <= 0:
                continue
            s = d[:, None] + dmax_l[k]
            side = np.minimum(s + sizes[k], ext[None, :])
            cross_checks += float(np.sum(wt * rho[k] * np.prod(side, axis=1)))
            if D > 1:
                rows = np.prod(np.minimum(s / sizes[k] + 1.0, np.maximum(1.0, ext[None, 1:] / sizes[k])), axis=1)
            else:
                rows = np.ones(len(d))
            runs += float(np.sum(wt * rows))
            queries += float(wt.sum())
    total = (COST_CHECK * (own_checks + cross_checks) + COST_RUN * runs + COST_CELL * cells
             + COST_QUERY * queries)
    parts = {"own_checks": own_checks, "cross_checks": cross_checks, "runs": runs,
             "cells": cells, "queries": queries, "count": n_l}
    return total, parts


def _family(kind, L, dmin, dmax, ratio):
    """Cell sizes of L levels: exponential h_i = dmin (dmax/dmin)^((i+1)/L), or linear."""
    i = np.arange(1, L + 1)
    if kind == "exponential":
        h = dmin * (dmax / dmin) ** (i / L)
    else:
        h = dmin + (dmax - dmin) * i / L
    h = h * ratio
    h[-1] = dmax * ratio
    return h


def _compact(h, dsorted, ratio):
    """Drop the levels of cell sizes h that no particle falls in and shrink every level to its
    own largest interaction diameter (times ratio): the same particles per level (a particle
    goes to the first level with size >= its diameter), less work per level. dsorted: all
    interaction diameters, ascending."""
    n = len(dsorted)
    upto = np.searchsorted(dsorted, h, side="right")
    upto[-1] = n
    counts = np.diff(np.concatenate([[0], upto]))
    top = upto[counts > 0] - 1
    out = dsorted[top] * ratio
    out[-1] = max(out[-1], dsorted[-1] * ratio)
    # strictly increasing by construction (disjoint ascending ranges); guard round-off
    keep = np.concatenate([[True], np.diff(out) > 0])
    return out[keep]


def _choose_levels(diam_sample, weight, dmin, dmax, extent, dim, levels, spacing, search,
                   max_levels, ratio, dsorted=None):
    """Pick cell sizes by minimising hgrid_cost. Returns (sizes, reason, table).

    With dsorted (all interaction diameters, ascending) and an automatic level count, each
    candidate is compacted (`_compact`): levels without particles are dropped and each level's
    cell size is its own largest diameter, so the model compares grids without empty levels."""
    if dmax <= dmin * (1.0 + 1e-9):
        note = "" if levels in (None, 1) else f" (levels={levels} asked, but one size needs one)"
        return (np.array([dmax * ratio]),
                "one size of particle (monodisperse): one level of cell size "
                f"{ratio:g} x diameter" + note, [])
    if levels is None:
        # beyond ~ a factor 1.5 per level more levels cannot pay off
        lmax = max(1, min(max_levels, int(math.ceil(math.log(dmax / dmin) / math.log(1.5))) + 1))
        counts = range(1, lmax + 1)
    else:
        counts = [levels]
    kinds = ["exponential", "linear"] if spacing == "auto" else [spacing]
    table = []
    seen = set()
    compact = dsorted is not None and levels is None and len(dsorted) > 0
    for kind in kinds:
        for L in counts:
            h = _family(kind, L, dmin, dmax, ratio)
            if np.any(np.diff(h) <= 0):
                continue
            if compact:
                h = _compact(h, dsorted, ratio)
                if h.tobytes() in seen:
                    continue
                seen.add(h.tobytes())
            c, parts = hgrid_cost(h, diam_sample, weight, extent, dim, search)
            table.append((c, len(h), kind, h))
    table.sort(key=lambda t: (t[0], t[1]))
    # the model is good to ~25 %: take the fewest levels within 15 % of the minimum, so a
    # level is added only when it clearly pays (near-monodisperse scenes keep one level)
    near = [t for t in table if t[0] <= 1.15 * table[0][0]]
    c, L, kind, h = min(near, key=lambda t: (t[1], t[0]))
    if levels is None:
        why = (f"cost model over {len(kinds)} spacing(s) x levels 1..{max(counts)}"
               f"{', empty levels dropped and cells fitted to each level' if compact else ''} "
               f"(fewest levels within 15 % of the minimum): {L} level(s), {kind} spacing, "
               f"estimated {c * 1e-6:.3g} ms")
        one = [t for t in table if t[1] == 1]
        if one and L != 1:
            why += f" (one level: {one[0][0] * 1e-6:.3g} ms)"
    else:
        why = f"levels={levels} given; {kind} spacing, estimated {c * 1e-6:.3g} ms"
    return h, why, table


# ---------------------------------------------------------------------------------------------
# Grid (array structure shared by LinkedCell and HGrid)


class _Grid:
    """Particles sorted into the cells of one or more grid levels (all arrays)."""

    def __init__(self, position, reach, sizes, state, index_offset=0, reuse=None, threads=0):
        n = position.shape[0]
        threads = threads if n >= _THREADED_MIN and len(sizes) <= 32 else 0
        dim = state.dim
        L = len(sizes)
        self.sizes = np.ascontiguousarray(sizes, dtype=np.float64)
        self.level = np.empty(n, np.int32)
        self.count = np.empty(L, np.int64)
        self.maxr = np.empty(L, np.float64)
        bounds = np.empty((2, 3), np.float64)
        if threads > 0:
            _k.classify_threaded(position, reach, self.sizes, self.level, self.count, self.maxr,
                                 bounds, dim, threads)
        else:
            _k.classify(position, reach, self.sizes, self.level, self.count, self.maxr, bounds,
                        dim)
        self.nc = np.ones((L, 3), np.int64)
        self.org = np.zeros((L, 3), np.float64)
        self.w = np.ones((L, 3), np.float64)
        for l in range(L):
            if self.count[l]:
                self._geometry(l, bounds, state)
        ncell = np.prod(self.nc, axis=1)
        self.cell0 = np.zeros(L + 1, np.int64)
        np.cumsum(ncell, out=self.cell0[1:])
        self.lp0 = np.zeros(L + 1, np.int64)
        np.cumsum(self.count, out=self.lp0[1:])
        C = int(self.cell0[-1]) + 1
        if reuse is not None and reuse.n == n and len(reuse.cstart_all) >= C:
            # same particle count as the previous build: keep its buffers (no page faults)
            self.cstart_all, self.sx, self.sidx, key = (reuse.cstart_all, reuse.sx, reuse.sidx,
                                                        reuse.key)
            self._fill = reuse._fill
        else:
            self._fill = None
            self.cstart_all = np.empty(C + C // 4 + 16, np.int64)
            self.sx = np.empty((n, 4), np.float64)
            self.sidx = np.empty(n, np.int32)
            key = np.empty(n, np.int64)
        self.cstart = self.cstart_all[:C]
        self.key = key
        if threads > 0:
            if self._fill is None or len(self._fill) < C:
                self._fill = np.empty(len(self.cstart_all), np.int64)
            _k.bin_sort_threaded(position, reach, self.level, self.cell0, self.nc, self.org,
                                 self.w, key, self.cstart, self.sx, self.sidx, dim, index_offset,
                                 threads, self._fill)
        else:
            _k.bin_sort(position, reach, self.level, self.cell0, self.nc, self.org, self.w, key,
                        self.cstart, self.sx, self.sidx, dim, index_offset)
        self.state = state
        self.n = n

    def _geometry(self, l, bounds, st):
        h = self.sizes[l] * (1.0 + 1e-9)  # a hair above the diameter: roundoff never splits
        cap = max(8.0 * float(self.count[l]), 64.0)
        dims = range(st.dim)
        ext = [bounds[1, a] - bounds[0, a] for a in dims]
        scale = 1.0
        while True:
            hh = h * scale
            nc = []
            for a in dims:
                if st.periodic[a]:
                    nc.append(max(1.0, math.floor(st.length[a] / hh)))
                else:
                    nc.append(math.floor(ext[a] / hh) + 1.0)
            total = float(np.prod(nc))
            if total <= cap:
                break
            scale *= max(1.05, (total / cap) ** (1.0 / st.dim))
        for a in dims:
            self.nc[l, a] = int(nc[a])
            if st.periodic[a]:
                self.org[l, a] = st.lo[a]
                self.w[l, a] = st.length[a] / nc[a]
            else:
                self.org[l, a] = bounds[0, a]
                self.w[l, a] = hh

    def pairs(self, bottom_up=False, buffer=None, threads=0, buffers=None):
        st = self.state
        if threads > 0:
            return _k.grid_pairs_threaded(self.sx, self.sidx, self.cstart, self.lp0, self.cell0,
                                          self.nc, self.org, self.w, self.maxr, st.length,
                                          st.periodic_u8, st.dim, int(bool(bottom_up)),
                                          int(threads), buffers or _k.PairBuffers())
        return _k.grid_pairs(self.sx, self.sidx, self.cstart, self.lp0, self.cell0, self.nc,
                             self.org, self.w, self.maxr, st.length, st.periodic_u8, st.dim,
                             int(bool(bottom_up)), buffer)

    def query(self, position, reach, first_index):
        st = self.state
        return _k.grid_query(position, reach, int(first_index), self.sx, self.sidx, self.cstart,
                             self.lp0, self.cell0, self.nc, self.org, self.w, self.maxr,
                             st.length, st.periodic_u8, st.dim)

    def nbytes(self):
        return sum(a.nbytes for a in (self.sx, self.sidx, self.cstart_all, self.level, self.key))


def _concat(parts):
    parts = [p for p in parts if len(p[0])]
    if not parts:
        return tuple(a.copy() for a in _EMPTY)
    if len(parts) == 1:
        return parts[0]
    return (np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]),
            np.concatenate([p[2] for p in parts]))


class _GridDetector:
    """Common build / pairs / insert of the grid detectors."""

    search = "top_down"

    def __init__(self):
        self._state = None
        self._grid = None
        self._buffer = None
        self._buffers = None
        self._threads = 0

    @property
    def threads(self):
        """0 (default): serial search. k >= 1: OpenMP with k threads; the pair list is the
        same (same pairs, same order) for every value. The engine sets it to its own thread
        count (`Simulation(threads=k)`)."""
        return self._threads

    @threads.setter
    def threads(self, k):
        if isinstance(k, (bool, np.bool_)) or not isinstance(k, (int, np.integer)) or k < 0:
            raise ConfigurationError(f"threads must be an int >= 0, got {k!r}")
        self._threads = int(k)

    # subclasses: _sizes(state) -> (sizes, reason)

    def build(self, position, reach, box_lo, box_hi, periodic, dim):
        """Sort the particles into the grid. See the module docstring for the arguments."""
        st = _State(position, reach, box_lo, box_hi, periodic, dim, self._threads)
        self._state = st
        if st.n:
            self.cell_sizes_, self.reason_ = self._sizes(st)
            self._grid = _Grid(st.position, st.reach, self.cell_sizes_, st, reuse=self._grid,
                               threads=self._threads)
        else:
            self.cell_sizes_, self.reason_ = np.empty(0), "no particles"
            self._grid = None
        self._n_total = st.n
        self._extra_pos = []
        self._extra_reach = []
        self._extra_grid = None
        self._extra_first = st.n
        self._inserted = []

    def pairs(self):
        """All pairs among the built and inserted particles: (i, j, image)."""
        _check_build_called(self)
        if self._threads > 0:
            if self._buffers is None:
                self._buffers = _k.PairBuffers()
            out = ([self._grid.pairs(self.search == "bottom_up", threads=self._threads,
                                     buffers=self._buffers)]
                   if self._grid is not None else [])
            return _concat(out + self._inserted)
        if self._buffer is None:
            self._buffer = _k.PairBuffer(4 * self._state.n)
        out = ([self._grid.pairs(self.search == "bottom_up", self._buffer)]
               if self._grid is not None else [])
        return _concat(out + self._inserted)

    def insert(self, position_new, reach_new, first_index):
        """Pairs of new particles (indices first_index..) with all others and among themselves.

        The new particles are kept in a second, small structure (re-sorted lazily when the next
        insert needs it), so the cost is O(m + particles inserted since the build), not a
        rebuild.
        """
        _check_build_called(self)
        st = self._state
        p, r, rmax = st.validate_new(position_new, reach_new, first_index, self._n_total)
        if len(p) == 0:
            return tuple(a.copy() for a in _EMPTY)
        if st.dim == 2:
            p = p.copy()
            p[:, 2] = 0.0
        out = []
        if self._grid is not None:
            out.append(self._grid.query(p, r, first_index))
        if self._extra_pos:
            if self._extra_grid is None:
                ep = np.concatenate(self._extra_pos)
                er = np.concatenate(self._extra_reach)
                self._extra_grid = _Grid(ep, er, self._extra_sizes(er), st, self._extra_first)
            out.append(self._extra_grid.query(p, r, first_index))
        own = _Grid(p, r, self._extra_sizes(r), st, first_index)
        out.append(own.pairs())
        self._extra_pos.append(p)
        self._extra_reach.append(r)
        self._extra_grid = None
        self._n_total += len(p)
        st.reach_max = rmax
        res = _concat(out)
        self._inserted.append(res)
        return res

    def _extra_sizes(self, r):
        d = 2.0 * r
        dmin, dmax = float(d.min()), float(d.max())
        if dmax <= 4.0 * dmin:
            return np.array([dmax])
        L = int(math.ceil(math.log(dmax / dmin) / math.log(4.0)))
        return _family("exponential", L, dmin, dmax, 1.0)

    def memory_bytes(self):
        """Bytes held by the built structure (sorted particle data, cell offsets)."""
        _check_build_called(self)
        return self._grid.nbytes() if self._grid is not None else 0

    def _describe_levels(self):
        g = self._grid
        lines = []
        if g is None:
            return ["  (no particles)"]
        for l in range(len(g.sizes)):
            cells = "x".join(str(int(v)) for v in g.nc[l, : self._state.dim])
            lines.append(f"  level {l}: cell size {g.sizes[l]:.6g} (grid {cells}, width "
                         f"{g.w[l, 0]:.6g}), {int(g.count[l])} particles, largest reach "
                         f"{g.maxr[l]:.6g}")
        return lines


class LinkedCell(_GridDetector):
    """Linked cell list: one level, cell size = largest interaction diameter 2 * max(reach).

    Half-shell search (13 forward neighbour cells in 3D, 4 in 2D). Cells are a dense table of
    offsets into the particles sorted by cell (counting sort), not linked lists.
    """

    def _sizes(self, st):
        return np.array([2.0 * st.reach_max]), "linked cell: one level sized for the largest particle"

    def describe(self):
        _check_build_called(self)
        return "\n".join([f"LinkedCell, dim={self._state.dim}, {self._n_total} particles",
                          *self._describe_levels(), f"  why: {self.reason_}"])


class HGrid(_GridDetector):
    """Hierarchical grid for polydisperse particles.

    Parameters
    ----------
    levels : int, optional
        Number of levels (1..32). Default: chosen by the cost model (`hgrid_cost`) from
        1..max_levels.
    cell_sizes : sequence of float, optional
        Cell sizes per level, increasing, the last >= the largest interaction diameter
        2 * max(reach). Overrides levels and spacing.
    spacing : {"auto", "exponential", "linear"}
        Cell sizes between the smallest and largest interaction diameter: exponential
        h_i = d_min (d_max/d_min)^((i+1)/L) or linear; "auto" (default) lets the cost model
        pick the cheaper.
    search : {"top_down", "bottom_up"}
        Cross-level search: each particle scans the finer levels (top-down, default) or the
        coarser levels (bottom-up).
    max_levels : int
        Largest level count the automatic choice tries (1..32, default 8).
    cell_ratio : float
        Cell size over the level's largest diameter (>= 1, default 1).
    """

    def __init__(self, levels=None, cell_sizes=None, spacing="auto", search="top_down",
                 max_levels=8, cell_ratio=1.0):
        super().__init__()
        if levels is not None:
            if isinstance(levels, bool) or not isinstance(levels, (int, np.integer)) or not 1 <= levels <= 32:
                raise ConfigurationError(f"levels must be an int in 1..32, got {levels!r}")
            levels = int(levels)
        if cell_sizes is not None:
            cs = np.asarray(cell_sizes, dtype=np.float64).reshape(-1)
            if cs.size == 0 or cs.size > 32 or not np.isfinite(cs).all() or cs.min() <= 0 \
                    or np.any(np.diff(cs) <= 0):
                raise ConfigurationError(
                    "cell_sizes must be 1..32 finite positive strictly increasing values")
            if levels is not None and levels != cs.size:
                raise ConfigurationError(
                    f"levels ({levels}) must equal len(cell_sizes) ({cs.size}) when both are given")
            cell_sizes = cs
        if spacing not in ("auto", "exponential", "linear"):
            raise ConfigurationError(
                f"spacing must be 'auto', 'exponential' or 'linear', got {spacing!r}")
        if search not in ("top_down", "bottom_up"):
            raise ConfigurationError(f"search must be 'top_down' or 'bottom_up', got {search!r}")
        if isinstance(max_levels, bool) or not isinstance(max_levels, (int, np.integer)) \
                or not 1 <= max_levels <= 32:
            raise ConfigurationError(f"max_levels must be an int in 1..32, got {max_levels!r}")
        if not (isinstance(cell_ratio, (int, float, np.floating)) and math.isfinite(cell_ratio)
                and cell_ratio >= 1.0):
            raise ConfigurationError(f"cell_ratio must be a number >= 1, got {cell_ratio!r}")
        self.levels = levels
        self.cell_sizes = cell_sizes
        self.spacing = spacing
        self.search = search
        self.max_levels = int(max_levels)
        self.cell_ratio = float(cell_ratio)
        self._cache = None
        self.table_ = []

    def _sizes(self, st):
        dmin, dmax = 2.0 * st.reach_min, 2.0 * st.reach_max
        if self.cell_sizes is not None:
            if self.cell_sizes[-1] < dmax:
                raise ConfigurationError(
                    f"cell_sizes[-1] ({self.cell_sizes[-1]:g}) must be >= the largest "
                    f"interaction diameter 2 * max(reach) = {dmax:g}")
            return self.cell_sizes.copy(), "cell sizes given by the user (cell_sizes=)"
        ext = _extents(st)
        key = (st.dim, st.n, dmin, dmax)
        c = self._cache
        # the size distribution rarely changes between rebuilds: reuse the choice while the
        # count and the extreme diameters are the same and the region changed by < 10 %
        if c is not None and c[0] == key and np.all(np.abs(c[1] / ext - 1.0) < 0.1):
            return c[2], c[3]
        stride = max(1, st.n // 8192)
        sample = 2.0 * st.reach[::stride]
        weight = np.full(len(sample), st.n / len(sample))
        sample = np.concatenate([sample, [dmin, dmax]])
        weight = np.concatenate([weight, [1e-9, 1e-9]])
        dsorted = np.sort(2.0 * st.reach) if self.levels is None else None
        h, why, table = _choose_levels(sample, weight, dmin, dmax, ext, st.dim, self.levels,
                                       self.spacing, self.search, self.max_levels,
                                       self.cell_ratio, dsorted)
        self.table_ = table
        self._cache = (key, ext, h, why)
        return h, why

    def describe(self):
        _check_build_called(self)
        g = self._grid
        nlev = 0 if g is None else len(g.sizes)
        return "\n".join([
            f"HGrid, dim={self._state.dim}, {self._n_total} particles, {nlev} level(s), "
            f"cross-level search {self.search.replace('_', '-')}",
            *self._describe_levels(), f"  why: {self.reason_}"])


class BruteForce:
    """O(n^2) oracle: checks every pair. Same interface as the grids."""

    def __init__(self):
        self._state = None

    def build(self, position, reach, box_lo, box_hi, periodic, dim):
        st = _State(position, reach, box_lo, box_hi, periodic, dim)
        self._state = st
        self._pos = [st.position]
        self._reach = [st.reach]
        self._n_total = st.n
        self._inserted = []

    def pairs(self):
        _check_build_called(self)
        st = self._state
        return _concat([_k.brute_pairs(st.position, st.reach, st.length, st.periodic_u8, st.dim)]
                       + self._inserted)

    def insert(self, position_new, reach_new, first_index):
        _check_build_called(self)
        st = self._state
        p, r, rmax = st.validate_new(position_new, reach_new, first_index, self._n_total)
        out = []
        off = 0
        for bp, br in zip(self._pos, self._reach):
            out.append(_k.brute_cross(p, r, first_index, bp, br, off, st.length,
                                      st.periodic_u8, st.dim))
            off += len(bp)
        i, j, im = _k.brute_pairs(p, r, st.length, st.periodic_u8, st.dim)
        out.append((i + np.int32(first_index), j + np.int32(first_index), im))
        self._pos.append(p)
        self._reach.append(r)
        self._n_total += len(p)
        st.reach_max = rmax
        res = _concat(out)
        self._inserted.append(res)
        return res

    def describe(self):
        _check_build_called(self)
        return (f"BruteForce, dim={self._state.dim}, {self._n_total} particles: checks all "
                f"n(n-1)/2 pairs (oracle)")
