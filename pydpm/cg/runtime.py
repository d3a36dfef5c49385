"""Runtime coarse-graining: continuum fields from the live state of a running Simulation.

A :class:`RuntimeCG` is a writer (``needs_simulation = True``): append it to ``sim.writers``
and it coarse-grains the current particles, particle-particle contacts and wall contacts on its
trigger (``every`` seconds or ``every_steps`` steps; every step if neither is given)::

    from pydpm import cg
    grid = cg.Grid("Z", domain=sim.domain, n=100)
    rcg = cg.RuntimeCG(grid, cg.Lucy(2e-3), every_steps=10, average="time",
                       file="out/run.stat")
    sim.writers.append(rcg)
    sim.run(time=1.0)
    rcg.latest.density, rcg.times, rcg.average.stress

What is coarse-grained at each evaluation (SI units, compression-positive stress, see
:mod:`pydpm.cg.fields`):

* particles: ``sim.particles.position``, ``velocity``, ``mass``, ``radius`` (and ``species``
  for a species selection);
* particle pairs: the rows of ``sim.contacts()`` with ``j >= 0``: force on ``i``, contact point;
* wall contacts: the rows with ``j < 0``: force on the particle, contact point on the wall.

The state is that after the last completed step (positions, velocities and forces of the same
time). Periodic axes of the simulation are passed to the CG (minimum-image branch vectors).
With Lees-Edwards boundaries the pairs across the sheared face take the engine's branch vectors
(``sim.contacts()["branch"]``: the image shifted by the offset along the flow), and images of
items across that face sit downstream by the offset where the grid resolves flow and gradient.

Output as it goes (``file=`` text in the ``.stat`` format of :func:`pydpm.cg.write_stat`,
``hdf5=`` in the layout of :func:`pydpm.cg.write_hdf5`): without averaging every evaluation is
appended; with ``average="time"`` the files hold the time average over the evaluations in
``[t_min, t_max]``, rewritten at the end of every ``sim.run`` (``flush``) and on ``close()``.

How it is computed. **Compiled accumulation** (``average="time"``, no ``keep``, no selection,
a 1D Cartesian grid, on a periodic axis spanning the period, no gradients, ``every_steps``, a
serial run):
``Simulation.run`` installs the object's :class:`pydpm._ext.cg.Accumulator` as a hook of the
engine's compiled step loop (``pydpm/_ext/cg_hook.pxd``); after every ``every_steps``-th step
the engine calls it without the GIL and without returning to Python, and Python reads the time
sums at the end of the run (``average``, ``times``, the files). The force pass of an evaluated
step writes light records (active flag and force of each pair; force and contact point of each
wall contact), only if a requested field needs contacts; with a polynomial function and contact
stress the engine instead sums ``-+ f (x) r / r_z`` per particle in a lean pass over its
light records after the pair loop (``Accumulator.pair_sums``, ``_ext/cg_hook.pxd``), so the
accumulator has no pair loop (under Lees-Edwards along the flow axis it reads records and
sums them itself). Only the field groups the ``fields`` names need are
computed (e.g. ``fields=("density", "velocity", "kinetic_stress")`` records no contacts).
Polynomial functions (Lucy, linear, Heaviside) accumulate per *bucket* of particles (same first
grid point at or above, same first point within reach below and above) the moments
``sum value * t^q`` (``t`` = height above the bucket's grid point; q < 5 for particle values,
q < 6 for the contact sums weighted with the non-compact cumulative function Phi), exactly, in
a C kernel with AVX-512 and AVX2 + FMA clones, the particles counting-sorted by bucket so that
each bucket's sums are made in registers; the grid values follow from the moments when read,
so an evaluation costs O(particles + contacts) independent of the grid. The Gaussian sorts the
particles by their points in reach (up to 8 of them; beyond, each particle is scattered per
point): the weights on a bucket's points are norm C_o e y^o (C_o = exp(-(o h)^2 / 2 w^2),
e and y two exps per particle, vector exp) and Phi comes from a vector erf per particle, each
bucket's sums added to its rows once. On threaded engines the particle kernels and the engine's
pair-sum pass run on two fixed halves in parallel (the same result for any thread count). Near-horizontal contacts (|r_z| < ``REGROUP_TOL`` cutoff) are
scattered directly (Lucy: the midpoint rule with its second-order term; else the exact line
integral), wall contacts with the exact line integrals. A periodic resolved axis (its grid from
the domain's lo to hi, so that the first and last points are one place) is accumulated on the
lattice extended by the cutoff and a margin (the skin: how far particles stray beyond the
period between the engine's rebuilds) as if open, and the extension folded onto the points a
period away; the pairs across the period add ``s f (x) r / r_z`` (s the image) to every point,
which the per-particle form leaves out (the records' own pair loops scatter them whole instead).
Under Lees-Edwards the pass shifts the images across the sheared face along the flow; along the
flow axis the engine writes light records and the accumulator forms the branch vectors with the
shifted images itself (``CGView.le_s``). The time average equals the mean of
:meth:`CG.evaluate` on every evaluated step's ``sim.contacts()`` to round-off
(``tests/test_cg_compiled.py``, ``tests/test_cg_pair_sums.py``), and the trajectory is
unchanged (bit for bit). ``latest`` is then the state at the end of the run (coarse-grained when
read), ``keep`` and ``series`` are unavailable.

**Python-level evaluation** (everything else: snapshots, selections, 2D/3D and cylindrical grids,
gradients, ``every`` in seconds, MPI): on the trigger, one compiled nogil pass
(:func:`pydpm._ext.cg.runtime_sum`) reads the engine's records of the last step through
``Engine.cg_records()`` and the particle arrays (Cartesian and O grids without selection; on a
1D grid each contact's line integral is regrouped exactly into per-particle sums plus a step on
the grid points between its ends); selections and cylindrical grids use the general
:meth:`CG.evaluate` on ``sim.contacts()``.

Cost (``python benchmarks/cg.py --runtime``: 10^4 particles, 2.3 x 10^4 contacts, Z grid of
100 points, cutoff one diameter, every step, steady state (the evaluation at the start of a run
excluded), CPU time on the shared 2-core development machine; each variant's block between two
blocks without CG, the median over 9 rounds of the paired ratio; five invocations in session 11,
a time step 0.84-0.93 ms): the pair sums and the hook call alone +16..18 % (since then a hook
before its time window costs nothing: the engine makes no sums for it); Lucy with density,
velocity and kinetic stress +9..11 % (under the 20 % aimed at); Lucy with contact stress too
+27..33 % (not under 20 %); Lucy with every field +54..64 %; the Gaussian +15..20 % (kinetic)
and +70..79 % (with contact stress: an erf per particle and grid point); the Python-level path
with every field +233..312 %. On 2 engine threads (``--threads 2``, wall time, the last
invocation): Lucy kinetic +10 %, with contact stress +37 %, every field +72 %; the Gaussian
+21 % and +78 %.
"""
from __future__ import annotations

import math
import os

import numpy as np

from .._ext import cg as _k
from ..errors import ConfigurationError
from .coordinates import Grid
from .fields import CG, Fields
from .functions import make_function
from .stat import DEFAULT_FIELDS, _components
from .temporal import TimeAverage

__all__ = ["RuntimeCG", "evaluate_simulation", "simulation_arrays"]


def simulation_arrays(sim, contacts=True):
    """The arrays a CG evaluation needs from a live simulation.

    Returns ``(x, v, m, a, species, contacts, walls)`` with ``contacts = (i, j, f_ij, c_ij)``
    (particle pairs) and ``walls = (k, f_k, c_k)`` (wall contacts), or ``None`` for both when
    ``contacts`` is false. Particle arrays are views of the simulation's buffers.
    """
    p = sim.particles
    pair = wall = None
    if contacts and p.n:
        c = sim.contacts()
        j = c["j"]
        pp = j >= 0
        # the engine's branch vectors (exact under Lees-Edwards, whose images shift)
        if pp.all():
            pair = (c["i"], j, c["force"], c["point"], c["branch"])
            wall = (np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3)))
        else:
            wk = ~pp
            pair = (c["i"][pp], j[pp], c["force"][pp], c["point"][pp], c["branch"][pp])
            wall = (c["i"][wk], c["force"][wk], c["point"][wk])
    return p.position, p.velocity, p.mass, p.radius, p.species, pair, wall


def evaluate_simulation(cg: CG, sim, mask=None, contacts=True) -> Fields:
    """Coarse-grain the current state of ``sim`` with the CG object ``cg`` (one snapshot)."""
    x, v, m, a, sp, pair, wall = simulation_arrays(sim, contacts)
    le = _le_args(sim)
    return cg.evaluate(x, v, m, a, species=sp, contacts=pair, walls=wall, mask=mask,
                       time=float(sim.time), lees_edwards=le if le[0] >= 0 else None)


# block layout of the fused kernel's output (name, per-point shape), see _k.runtime_sum
FUSED_LAYOUT = (("density", ()), ("number_density", ()), ("volume_fraction", ()),
                ("momentum", (3,)), ("momentum_flux", (3, 3)), ("contact_stress", (3, 3)),
                ("boundary_stress", (3, 3)), ("boundary_force_density", (3,)),
                ("interaction_force_density", (3,)), ("fabric", (3, 3)),
                ("contact_number_density", ()))
FUSED_GRADIENT_LAYOUT = (("density_gradient", (3,)), ("momentum_gradient", (3, 3)),
                         ("momentum_flux_gradient", (3, 3, 3)),
                         ("contact_stress_gradient", (3, 3, 3)),
                         ("boundary_stress_gradient", (3, 3, 3)))
# contacts with |r_z| below this fraction of the cutoff skip the 1D regrouping (whose
# division by r_z costs ~ eps * cutoff / |r_z| relative precision) and are scattered directly
REGROUP_TOL = 1e-4


def _sizes(layout):
    return [int(np.prod(shape)) for _, shape in layout]


_NOUT = sum(_sizes(FUSED_LAYOUT))
_NGOUT = sum(_sizes(FUSED_GRADIENT_LAYOUT))


class _Fused:
    """Buffers and constants of the fused kernel for one CG object (reused every evaluation:
    the per-particle accumulators grow with the particle number and stay zero between
    evaluations, the grid scratch is zeroed by the kernel)."""

    def __init__(self, cg: CG):
        g, f = cg.grid, cg.function
        self.grid, self.function = g, f
        G = g.npoints
        L = g.hi - g.lo
        self.Lper = np.where(cg.periodic, L, 0.0).astype(float)
        self.dlo, self.dhi = g.lo.astype(float), g.hi.astype(float)
        self.dims = np.ascontiguousarray(g.dims, dtype=np.int32)
        self.gmin = np.ascontiguousarray(g.gmin, dtype=float)
        self.gh = np.ascontiguousarray(g.gh, dtype=float)
        self.gn = np.ascontiguousarray(g.n, dtype=np.int32)
        self.norm = (f.norm(g.dim) if g.dim else 1.0) / g.averaged_length
        self.gradients = cg.gradients and g.dim > 0
        self.zero_gradients = cg.gradients and g.dim == 0     # O grids: gradients vanish
        self.work = np.zeros((G, 40))
        self.gwork = np.zeros((G, 28, 3)) if self.gradients else np.zeros((1, 1, 3))
        self.gdummy = np.zeros(1)
        self.acc = np.zeros((0, 16))
        self.gidx = np.zeros(0, np.int32)
        i0 = np.zeros(0, np.int32)
        u0 = np.zeros(0, np.uint8)
        r0 = np.zeros((0, 6))
        g0 = np.zeros((0, 7))
        self.none = (i0, i0, u0, r0, g0, i0, u0, r0, g0)

    def evaluate(self, sim, contacts, time):
        p = sim.particles
        n = p.n
        if self.acc.shape[0] < n:
            self.acc = np.zeros((max(n, 2 * self.acc.shape[0]), 16))
            self.gidx = np.zeros(self.acc.shape[0], np.int32)
        recs = self.none
        if contacts and n:
            eng = sim.engine
            if not eng.recorded or not eng.forces_valid or eng.needs_rebuild:
                # not recorded by the last step, or particles inserted/removed since
                sim._prepare()
                eng.compute_forces(record=True)
            recs = eng.cg_records()
        G = self.grid.npoints
        out = np.empty(G * _NOUT)
        gout = np.empty(G * _NGOUT) if self.gradients else self.gdummy
        f = self.function
        _k.runtime_sum(p.position, p.velocity, p.mass, p.radius, *recs, self.Lper, self.dlo,
                       self.dhi, self.dims, self.gmin, self.gh, self.gn, f.ftype, f.cutoff,
                       f.width, self.norm, self.acc[:n], self.gidx[:n], self.work, self.gwork,
                       self.gradients, REGROUP_TOL, out, gout, *_le_args(sim))
        data = {}
        off = 0
        for name, shape in FUSED_LAYOUT:
            size = G * int(np.prod(shape))
            data[name] = out[off:off + size].reshape((G,) + shape)
            off += size
        if self.gradients:
            off = 0
            for name, shape in FUSED_GRADIENT_LAYOUT:
                size = G * int(np.prod(shape))
                data[name] = gout[off:off + size].reshape((G,) + shape)
                off += size
        elif self.zero_gradients:
            for name, shape in FUSED_GRADIENT_LAYOUT:
                data[name] = np.zeros((G,) + shape)
        return data


def _le_args(sim):
    """(flow axis, gradient axis, offset) of the simulation's Lees-Edwards boundaries, or
    (-1, 0, 0.0) without."""
    e = sim.engine
    if getattr(e, "le_on", 0):
        return int(e.le_f), int(e.le_g), float(e.le_offset)
    return -1, 0, 0.0


def _evaluate_all(cg: CG, sim, contacts=True) -> Fields:
    """Every particle selected, Cartesian or O grid: one pass of the fused compiled kernel
    (:func:`pydpm._ext.cg.runtime_sum`) over the engine's contact records and the particle
    arrays, without item arrays; equal to ``cg.evaluate`` on ``sim.contacts()`` up to
    round-off."""
    st = cg.__dict__.get("_fused")
    if st is None or st.grid is not cg.grid or st.function is not cg.function:
        st = _Fused(cg)
        cg._fused = st
    data = st.evaluate(sim, contacts, float(sim.time))
    cg.fields = Fields(cg.grid, data, time=float(sim.time),
                       meta={"function": repr(cg.function), "selected": sim.particles.n})
    return cg.fields


# ---------------------------------------------------------------- compiled accumulation
# field groups of the compiled accumulator (bit flags, see pydpm._ext.cg.Accumulator) and the
# additive fields each group yields
GROUPS = {"density": 1, "momentum": 2, "kinetic": 4, "number": 8, "fabric": 16, "contact": 32,
          "boundary": 64}
_ALL_GROUPS = 127
# which groups a field name needs (derived names: the additive fields they are computed from)
FIELD_GROUPS = {
    "density": 1, "momentum": 2, "velocity": 1 | 2, "momentum_flux": 4,
    "kinetic_stress": 1 | 2 | 4, "temperature": 1 | 2 | 4,
    "number_density": 8, "volume_fraction": 8, "fabric": 16, "contact_number_density": 16,
    "coordination_number": 8 | 16, "contact_stress": 32, "boundary_stress": 64,
    "boundary_force_density": 64, "stress": 1 | 2 | 4 | 32 | 64, "pressure": 1 | 2 | 4 | 32 | 64,
    "interaction_force_density": 0,
}
# the gradients Fields holds with gradients=True (fields.py)
_GRADIENT_FIELDS = ("density_gradient", "momentum_gradient", "momentum_flux_gradient",
                    "contact_stress_gradient", "boundary_stress_gradient")
# accumulator columns (AC_* in cg.pyx): name, first column, per-point shape, group
_AC_LAYOUT = (("density", 0, (), 1), ("momentum", 1, (3,), 2), ("momentum_flux", 4, "sym", 4),
              ("number_density", 10, (), 8), ("volume_fraction", 11, (), 8),
              ("fabric", 12, "sym", 16), ("contact_number_density", 18, (), 16),
              ("contact_stress", 19, (3, 3), 32), ("boundary_stress", 28, (3, 3), 64),
              ("boundary_force_density", 37, (3,), 64))
_SYM = np.array([0, 1, 2, 1, 3, 4, 2, 4, 5])


def check_fields(fields, gradients=False, option="fields"):
    """``fields`` (a name or names) as a tuple, each a field a Fields can give (gradients:
    their names also with ``gradients``); a ConfigurationError naming ``option`` otherwise."""
    fields = (fields,) if isinstance(fields, str) else tuple(fields)
    for name in fields:
        if name in _GRADIENT_FIELDS:
            if not gradients:
                raise ConfigurationError(f"{option}: {name!r} needs gradients=True")
        elif not isinstance(name, str) or name not in FIELD_GROUPS:
            raise ConfigurationError(
                f"{option}: unknown field {name!r}; fields are {sorted(FIELD_GROUPS)}, "
                f"and with gradients=True {list(_GRADIENT_FIELDS)}")
    if not fields:
        raise ConfigurationError(f"{option} must name at least one field")
    return fields


def groups_for(fields, contacts=True):
    """Group flags of the accumulator for the field names ``fields`` (unknown names: all)."""
    g = 0
    for name in fields:
        g |= FIELD_GROUPS.get(name, _ALL_GROUPS)
    if not contacts:
        g &= ~(16 | 32 | 64)
    return g or 1


def _columns_for(groups):
    """The columns the accumulator fills for ``groups`` (it fills a prefix of the particle
    columns: see Accumulator)."""
    if groups & 16:
        nk = 19
    elif groups & 8:
        nk = 12
    elif groups & 4:
        nk = 10
    elif groups & 2:
        nk = 4
    else:
        nk = 1
    out = []
    for name, col, shape, grp in _AC_LAYOUT:
        if col < 19 and col < nk or col >= 19 and groups & grp:
            out.append((name, col, shape))
    return out


def sums_to_data(W, groups, scale=1.0):
    """Additive field arrays from an accumulator's (G, 40) column sums times ``scale``."""
    G = W.shape[0]
    data = {}
    for name, col, shape in _columns_for(groups):
        if shape == "sym":
            a = W[:, col:col + 6][:, _SYM].reshape(G, 3, 3)
        else:
            size = int(np.prod(shape))
            a = W[:, col:col + size].reshape((G,) + shape)
        data[name] = a * scale
    if groups & 64:
        data["interaction_force_density"] = np.zeros((G, 3))
    return data


def _periodic_margin(sim):
    """How far particles may lie beyond the period of a periodic axis (the engine wraps them
    at its rebuilds, which follow a displacement of half the skin): the skin, at least a tenth
    of the smallest diameter."""
    skin = float(getattr(sim.engine, "skin", 0.0))
    r = sim.particles.radius
    dmin = 2.0 * float(r.min()) if len(r) else 0.0
    return max(skin, 0.1 * dmin)


def _compiled_reason(rcg, sim):
    """Why ``rcg`` cannot accumulate in the compiled step loop of ``sim`` (None: it can)."""
    g = rcg.grid
    if rcg.average_mode != "time":
        return "average='time' is needed (snapshots are written by Python)"
    if rcg.keep:
        return "keep=True keeps every evaluation (Python)"
    if rcg.species is not None or rcg.mask is not None:
        return "selections (species, mask) use the general CG"
    if g.cylindrical or g.dim != 1 or int(g.n[0]) < 2:
        return "only 1D Cartesian grids (X, Y or Z, at least 2 points) are compiled"
    if rcg.gradients:
        return "gradients are computed by the general path"
    if rcg.every_steps is None:
        return "a trigger in steps (every_steps) is needed"
    if getattr(sim, "parallel", None) is not None:
        return "MPI runs evaluate between steps"
    per = tuple(sim.periodic) if rcg.periodic is None else tuple(rcg.periodic)
    dz = int(g.dims[0])
    if per[dz]:
        lo, hi = sim.domain
        if not (np.isclose(g.min[0], lo[dz]) and np.isclose(g.max[0], hi[dz])):
            return ("a periodic resolved axis needs grid points from the domain's lo to hi "
                    "(the default min and max)")
    return None


class _StatAppender:
    """Append Fields to a ``.stat`` file in :func:`pydpm.cg.write_stat`'s format."""

    def __init__(self, path, names):
        self.path = os.fspath(path)
        self.names = tuple(names)
        d = os.path.dirname(self.path)
        if d:
            os.makedirs(d, exist_ok=True)
        self.fh = None

    def _header(self, fh, s):
        g = s.grid
        labels = ["time", *g.axis_names]
        for name in self.names:
            labels += _components(s, name, np.asarray(s.get(name)))[0]
        fh.write("# pydpm-cg-stat 1\n")
        fh.write(f"# coordinates {g.coordinates}\n")
        fh.write(f"# function {s.meta.get('function', '?')}\n")
        fh.write(f"# grid n={list(map(int, g.n))} min={list(map(float, g.min))} "
                 f"max={list(map(float, g.max))}\n")
        fh.write("# stress_sign compression_positive\n")
        fh.write("# columns " + " ".join(labels) + "\n")

    def _rows(self, s):
        g = s.grid
        parts = [np.full((g.npoints, 1), np.nan if s.time is None else s.time), g.points]
        for name in self.names:
            parts.append(_components(s, name, np.asarray(s.get(name)))[1])
        return np.concatenate(parts, axis=1)

    def append(self, s):
        if self.fh is None:
            self.fh = open(self.path, "w")  # noqa: SIM115 - kept open while the run goes
            self._header(self.fh, s)
        np.savetxt(self.fh, self._rows(s), fmt="%.17g")
        self.fh.flush()

    def rewrite(self, s):
        self.close()
        with open(self.path, "w") as fh:
            self._header(fh, s)
            np.savetxt(fh, self._rows(s), fmt="%.17g")

    def close(self):
        if self.fh is not None:
            self.fh.close()
            self.fh = None


class _HDF5Appender:
    """Append Fields to an HDF5 file in :func:`pydpm.cg.write_hdf5`'s layout."""

    def __init__(self, path, names):
        self.path = os.fspath(path)
        self.names = tuple(names)
        d = os.path.dirname(self.path)
        if d:
            os.makedirs(d, exist_ok=True)
        self.h = None
        self.count = 0

    def _open(self, g):
        import h5py
        self.h = h5py.File(self.path, "w")
        gg = self.h.create_group("grid")
        gg.attrs["coordinates"] = g.coordinates
        gg.attrs["n"] = np.asarray(g.n)
        gg.attrs["min"] = np.asarray(g.min)
        gg.attrs["max"] = np.asarray(g.max)
        gg.attrs["domain_lo"] = g.lo
        gg.attrs["domain_hi"] = g.hi
        gg.create_dataset("points", data=g.points)
        self.h.attrs["stress_sign"] = "compression_positive"
        self.count = 0

    def append(self, s):
        if self.h is None:
            self._open(s.grid)
        grp = self.h.create_group(f"snapshot_{self.count:06d}")
        grp.attrs["time"] = np.nan if s.time is None else s.time
        grp.attrs["function"] = s.meta.get("function", "?")
        for n in list(s.data) + [n for n in self.names if n not in s.data]:
            grp.create_dataset(n, data=np.asarray(s.get(n)))
        self.count += 1
        self.h.flush()

    def rewrite(self, s):
        self.close()
        self._open(s.grid)
        self.append(s)

    def close(self):
        if self.h is not None:
            self.h.close()
            self.h = None


class RuntimeCG:
    """Coarse-graining of a running simulation, attached as a writer.

    Parameters
    ----------
    grid : Grid
        Evaluation points (:class:`pydpm.cg.Grid`).
    function : CGFunction or (name, size)
        e.g. ``cg.Lucy(2e-3)``.
    every : float, optional
        Evaluate every this many seconds of simulated time.
    every_steps : int, optional
        Evaluate every this many steps. With neither, every step.
    species : int, str or sequence, optional
        Coarse-grain only these species (names or indices; the others act as boundary).
    mask : callable or (n,) bool array, optional
        Particle selection; a callable gets the simulation and returns an (n,) bool array
        (evaluated at each evaluation, so it follows particles that move or are reordered).
    average : None or "time"
        ``"time"``: also accumulate the equal-weight average of the evaluations with
        ``t_min <= t <= t_max`` (``.average``); the output files then hold the average.
    file : str, optional
        ``.stat`` text output.
    hdf5 : str, optional
        HDF5 output.
    fields : sequence of str
        Fields written to the text file (additive or derived names). The compiled accumulation
        computes only the additive fields these names need.
    gradients : bool
        Also compute analytic gradients (Cartesian grids), e.g. ``stress_divergence``.
    keep : bool
        Keep every evaluation in ``.snapshots`` (memory grows with the run).
    contacts : bool
        Include contact and wall forces (``False``: kinetic fields only, cheaper).
    t_min, t_max : float
        Time window of the average (s).
    periodic : 3 bools, optional
        Periodic axes for branch vectors; default the simulation's.
    compiled : None, True or False
        Accumulate in the engine's compiled step loop (see the module docstring): ``None``
        where it applies, ``True`` to require it (``ConfigurationError`` naming the reason
        where it does not, raised when a run starts), ``False`` for the Python-level path.

    Attributes
    ----------
    latest : Fields or None
        The last evaluation (``latest.density``, ``latest.stress`` ...); with the compiled
        accumulation the state at the end of the last run.
    times : list of float
        Times of all evaluations (s).
    average : Fields
        Time average so far (``average="time"`` only).
    snapshots : list of Fields
        All evaluations (``keep=True`` only).
    seconds : float
        Wall-clock time spent in Python-level evaluations (s); the compiled accumulation's CPU
        time is ``compiled.seconds``.
    """

    needs_simulation = True
    needs_contacts = True

    def __init__(self, grid, function, every=None, every_steps=None, species=None, mask=None,
                 average=None, file=None, hdf5=None, fields=DEFAULT_FIELDS, gradients=False,
                 keep=False, contacts=True, t_min=-math.inf, t_max=math.inf, periodic=None,
                 compiled=None):
        if not isinstance(grid, Grid):
            raise ConfigurationError(f"grid must be a pydpm.cg.Grid, got {type(grid).__name__}")
        if every is not None and every_steps is not None:
            raise ConfigurationError("every / every_steps: give at most one of them")
        if every is not None and not (isinstance(every, (int, float)) and every > 0
                                      and math.isfinite(every)):
            raise ConfigurationError(f"every must be a positive time (s), got {every!r}")
        if every_steps is None and every is None:
            every_steps = 1
        if every_steps is not None and (isinstance(every_steps, bool) or
                                        int(every_steps) != every_steps or every_steps < 1):
            raise ConfigurationError(
                f"every_steps must be a positive integer, got {every_steps!r}")
        if compiled not in (None, True, False):
            raise ConfigurationError(f"compiled must be None, True or False, got {compiled!r}")
        if average not in (None, "time"):
            raise ConfigurationError(f"average must be None or 'time', got {average!r}")
        if mask is not None and not callable(mask):
            mask = np.asarray(mask, dtype=bool)
            if mask.ndim != 1:
                raise ConfigurationError("mask must be a callable or an (n,) bool array")
        fields = check_fields(fields, gradients)
        self.grid = grid
        self.function = make_function(function)
        self.every = every
        self.every_steps = None if every_steps is None else int(every_steps)
        self.species = species
        self.mask = mask
        self.average_mode = average
        self.fields = tuple(fields)
        self.gradients = bool(gradients)
        self.keep = bool(keep)
        self.contacts = bool(contacts)
        self.needs_contacts = self.contacts     # the simulation records the contacts for us
        self.periodic = periodic
        self._avg = TimeAverage(t_min, t_max) if average == "time" else None
        self._stat = None if file is None else _StatAppender(file, self.fields)
        self._h5 = None if hdf5 is None else _HDF5Appender(hdf5, self.fields)
        self.file, self.hdf5 = file, hdf5
        self._cg = None
        self._cg_key = None
        self._latest: Fields | None = None
        self.times: list[float] = []
        self.snapshots: list[Fields] = []
        self.seconds = 0.0
        self.closed = False
        # compiled accumulation (see attach_compiled)
        self.compiled_mode = compiled
        self.compiled = None            # pydpm._ext.cg.Accumulator while attached / after use
        self.compiled_active = False
        self.groups = groups_for(self.fields, self.contacts)
        self._acc_key = None
        self._last_step = -1
        self._pending = None            # (sim, step) of the last compiled evaluation

    # ------------------------------------------------------------------ evaluation
    def _species_indices(self, sim):
        if self.species is None:
            return None
        items = self.species if isinstance(self.species, (list, tuple, np.ndarray)) \
            else [self.species]
        return [sim.species.index(s) if isinstance(s, str) else int(s) for s in items]

    def cg_for(self, sim) -> CG:
        """The CG object used for ``sim`` (built on first use with the simulation's periodic
        axes and species indices)."""
        per = tuple(sim.periodic) if self.periodic is None else tuple(self.periodic)
        key = (per, id(sim.species))
        if self._cg is None or self._cg_key != key:
            if any(per) and sim.domain is not None:
                lo, hi = sim.domain
                g = self.grid
                for k in np.flatnonzero(per):
                    if not (np.isclose(g.lo[k], lo[k]) and np.isclose(g.hi[k], hi[k])):
                        raise ConfigurationError(
                            f"grid domain on periodic axis {'xyz'[k]} must be the "
                            f"simulation's ({lo[k]:g} .. {hi[k]:g}), got {g.lo[k]:g} .. "
                            f"{g.hi[k]:g} (branch vectors use its length as the period)")
            self._cg = CG(self.grid, self.function, species=self._species_indices(sim),
                          periodic=per, gradients=self.gradients)
            self._cg_key = key
        return self._cg

    def _mask(self, sim):
        if self.mask is None:
            return None
        m = self.mask(sim) if callable(self.mask) else self.mask
        m = np.asarray(m, dtype=bool)
        if m.shape != (sim.particles.n,):
            raise ConfigurationError(
                f"mask must give {sim.particles.n} booleans (one per particle), got {m.shape}")
        return m

    def evaluate(self, sim) -> Fields:
        """Coarse-grain the current state of ``sim`` now (without recording it)."""
        cg = self.cg_for(sim)
        if self.species is None and self.mask is None and not self.grid.cylindrical:
            return _evaluate_all(cg, sim, self.contacts)
        return evaluate_simulation(cg, sim, mask=self._mask(sim), contacts=self.contacts)

    def write_simulation(self, sim) -> None:
        """Writer hook: evaluate the live state, store, accumulate, write."""
        self._record(lambda: self.evaluate(sim))

    def write(self, snapshot) -> None:
        """Coarse-grain a :class:`pydpm.io.Snapshot` (its particles and contacts) and record it
        like a live evaluation (e.g. to feed saved snapshots through the same object; a
        selection ``mask`` callable then receives the snapshot)."""
        from .post import evaluate_snapshot

        sp = None if self.species is None else list(np.atleast_1d(self.species))
        if sp is not None and any(isinstance(s, str) for s in sp):
            raise ConfigurationError("species: a snapshot has species indices only; give "
                                     "indices instead of names")

        def run():
            cg = CG(self.grid, self.function, species=sp,
                    periodic=(False,) * 3 if self.periodic is None else self.periodic,
                    gradients=self.gradients)
            mask = self.mask(snapshot) if callable(self.mask) else self.mask
            return evaluate_snapshot(cg, snapshot, mask=mask)
        self._record(run)

    def _record(self, evaluate):
        import time as _t
        if self.closed:
            raise ConfigurationError("RuntimeCG is closed")
        t0 = _t.perf_counter()
        f = evaluate()
        self.latest = f
        self.times.append(f.time)
        if self.keep:
            self.snapshots.append(f)
        if self._avg is not None:
            self._avg.add(f)
        else:
            for out in (self._stat, self._h5):
                if out is not None:
                    out.append(f)
        self.seconds += _t.perf_counter() - t0

    # ------------------------------------------------------------------ compiled path
    def attach_compiled(self, sim) -> bool:
        """Called by ``Simulation.run`` at its start: if this object can accumulate in the
        compiled step loop (``average="time"``, no ``keep``, no selection, a 1D Cartesian grid
        (on a periodic axis from the domain's lo to hi), no gradients,
        ``every_steps``, a serial run; and
        ``compiled`` is not False), prepare its :class:`pydpm._ext.cg.Accumulator` and return
        True. The engine then calls it after every ``every_steps``-th step without returning
        to Python; ``average``, ``times``, ``count`` and the files are brought up to date at
        the end of the run. ``compiled=True`` raises if this object cannot be compiled."""
        if self.compiled_mode is False or self.closed:
            return False
        why = _compiled_reason(self, sim)
        if why is not None:
            if self.compiled_mode:
                raise ConfigurationError(f"compiled=True: {why}")
            return False
        from .._ext.cg import Accumulator

        cg = self.cg_for(sim)
        g, f = cg.grid, cg.function
        key = (id(cg), id(sim))
        if self.compiled is None or self._acc_key != key:
            if self.compiled is not None and self.compiled.sums()[1]:
                raise ConfigurationError("RuntimeCG: the compiled time average was started on "
                                         "another simulation or grid")
            L = g.hi - g.lo
            lper = np.where(cg.periodic, L, 0.0).astype(float)
            norm = f.norm(1) / g.averaged_length
            self.compiled = Accumulator(int(g.dims[0]), float(g.gmin[0]), float(g.gh[0]),
                                        int(g.n[0]), int(f.ftype), float(f.cutoff),
                                        float(f.width), float(norm), lper, int(self.groups),
                                        float(self._avg.t_min), float(self._avg.t_max),
                                        float(REGROUP_TOL), int(self.every_steps),
                                        margin=_periodic_margin(sim))
            self._acc_key = key
        self.compiled.last_step = self._last_step
        self.bind_compiled(sim)
        self.compiled_active = True
        self._pending = None
        return True

    def bind_compiled(self, sim) -> None:
        """Before every block of steps: point the accumulator at the particle buffers."""
        self.compiled.bind(sim.particles.mass, sim.particles.n)

    def start_compiled(self, sim, index) -> None:
        """At the start of a run: the evaluation of the current state if it is due (the
        Python trigger's rule: ``step % every_steps == 0``, not twice at one step)."""
        step = int(sim.engine.step)
        if step % self.every_steps == 0 and step != self._last_step:
            self.bind_compiled(sim)
            sim.engine.call_cg_hook(index)
            self._last_step = step

    def detach_compiled(self, sim, last_step) -> None:
        """At the end of a run: collect the evaluation times; ``latest`` becomes the state at
        the end of the run if it was evaluated there (computed when first read)."""
        self.compiled_active = False
        if last_step is None:                  # the hooks were not installed
            return
        if self.compiled.error == 4:
            raise ConfigurationError("RuntimeCG: a particle lay beyond the periodic resolved "
                                     "axis' extension (the skin changed during the average?)")
        if self.compiled.error:
            raise ConfigurationError("RuntimeCG: more particles than the accumulator was bound "
                                     "to (internal error)")
        self._last_step = int(last_step)
        self.times.extend(float(t) for t in self.compiled.take_times())
        if self._last_step == int(sim.engine.step) and self._last_step >= 0:
            self._pending = (sim, self._last_step)

    @property
    def latest(self) -> Fields | None:
        """The last evaluation. Compiled accumulation keeps no snapshots: there it is the state
        at the end of the last run (if evaluated at that step), coarse-grained when first read
        while the simulation is still at that step (else the one before)."""
        p = self._pending
        if p is not None:
            sim, step = p
            self._pending = None
            if int(sim.engine.step) == step:
                self._latest = self.evaluate(sim)
        return self._latest

    @latest.setter
    def latest(self, value):
        self._latest = value
        self._pending = None

    def _compiled_sums(self):
        """(additive sums, count, time sum) of the compiled accumulation, or None."""
        if self.compiled is None:
            return None
        W, count, tsum = self.compiled.sums()
        if not count:
            return None
        return sums_to_data(W, self.groups), count, tsum

    # ------------------------------------------------------------------ results
    @property
    def average(self) -> Fields:
        """Time average of the evaluations so far (``average="time"``), compiled and Python
        evaluations together."""
        if self._avg is None:
            raise ConfigurationError("average: construct RuntimeCG with average='time'")
        comp = self._compiled_sums()
        if comp is None:
            return self._avg.result
        data, count, tsum = comp
        if self._avg.count:
            py = self._avg._sum
            data = {k: a + py[k] for k, a in data.items() if k in py}
            ts = [t for t in self._avg.times if t is not None]
            count += self._avg.count
            tsum += float(np.sum(ts))
        data = {k: a / count for k, a in data.items()}
        lo, hi = self._avg.t_min, self._avg.t_max
        return Fields(self.grid, data, time=tsum / count,
                      meta={"function": repr(self.function), "averaged": count,
                            "window": (lo, hi), "compiled": True})

    @property
    def count(self) -> int:
        return len(self.times)

    def series(self, name):
        """(times (T,), values (T, npoints, ...)) of field ``name`` (needs ``keep=True``)."""
        if not self.keep:
            raise ConfigurationError("series: construct RuntimeCG with keep=True")
        if not self.snapshots:
            raise ConfigurationError("series: no evaluation yet")
        return np.array(self.times), np.stack([s.get(name) for s in self.snapshots])

    # ------------------------------------------------------------------ output
    def flush(self) -> None:
        """End of a run: with averaging, (re)write the average to the output files."""
        if self._stat is None and self._h5 is None:
            return
        comp = self.compiled is not None and self.compiled.sums()[1] > 0
        if self._avg is not None and (self._avg.count or comp):
            res = self.average
            for out in (self._stat, self._h5):
                if out is not None:
                    out.rewrite(res)

    def close(self) -> None:
        if self.closed:
            return
        self.flush()
        for out in (self._stat, self._h5):
            if out is not None:
                out.close()
        self.closed = True

    def on_interrupt(self, sim) -> None:
        self.flush()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __repr__(self):
        trig = f"every={self.every}" if self.every is not None else \
            f"every_steps={self.every_steps}"
        return f"RuntimeCG({self.grid!r}, {self.function!r}, {trig})"


def benchmark_species(law="linear", r=1e-3):
    """The benchmark scenes' species "g" (density 2500 kg/m^3): ``law`` "linear" (linear
    spring-dashpot, t_c = 0.5 ms and e = 0.5 for beads of radius ``r``, sliding friction mu =
    0.5: the engine's fast pair loop) or "hertz" (Hertz with E = 10 MPa, Mindlin friction)."""
    import pydpm
    from pydpm import laws

    if law == "linear":
        species = pydpm.SpeciesMatrix(normal=laws.LinearViscoelastic(),
                                      tangential=laws.SlidingFriction())
        g = species.add("g", density=2500.0)
        species["g", "g"] = laws.LinearViscoelastic.from_collision(
            tc=5e-4, e=0.5, mass=g.mass(r)) | {"mu": 0.5}
    elif law == "hertz":
        species = pydpm.SpeciesMatrix(normal=laws.HertzianViscoelastic(),
                                      tangential=laws.MindlinFriction())
        species.add("g", density=2500.0)
        species["g", "g"] = {"elastic_modulus": 1e7, "poisson_ratio": 0.3, "restitution": 0.5,
                             "mu": 0.5}
    else:
        raise ValueError(f"law must be 'linear' or 'hertz', not {law!r}")
    return species


def benchmark_scene(n=10_000, seed=0, settle_steps=100, law="linear"):
    """The benchmark scene: ``n`` beads (r = 1 mm) on a slightly compressed lattice, 20 x 20 per
    layer, on a plane base in a box periodic in x and y, after ``settle_steps`` steps (about 3
    contacts per particle). ``law``: "linear" (linear spring-dashpot and sliding friction, the
    engine's fast pair loop) or "hertz" (Hertz and Mindlin friction, E = 10 MPa: its generic
    loop)."""
    import pydpm

    r = 1e-3
    species = benchmark_species(law, r)
    m = 20
    Lx = m * 2 * r * 0.99
    nz = -(-n // (m * m))
    H = nz * 2 * r + 0.02
    sim = pydpm.Simulation(species, domain=((0, 0, 0), (Lx, Lx, H)),
                           periodic=(True, True, False), seed=seed)
    sim.add_wall(pydpm.InfinitePlane((0, 0, 1), (0, 0, 0), species="g"))
    gx = (np.arange(m) + 0.5) * Lx / m
    X, Y, Z = np.meshgrid(gx, gx, (np.arange(nz) + 0.5) * 2 * r * 0.99, indexing="ij")
    pos = np.c_[X.ravel(), Y.ravel(), Z.ravel()][:n]
    pos += np.random.default_rng(seed).uniform(-0.02 * r, 0.02 * r, pos.shape)
    sim.particles.add_many(pos, np.full(len(pos), r), species="g")
    sim.run(steps=settle_steps, progress=False)
    return sim


BENCH_FIELDS = ("density", "velocity", "kinetic_stress", "contact_stress")


def benchmark(n=10_000, npoints=100, cutoff=2e-3, steps=20, rounds=5, seed=0, sim=None,
              python_path=True, law="linear", threads=0):
    """Cost of runtime CG evaluated every step on a Z grid, relative to a time step.

    Scene :func:`benchmark_scene` with ``law`` (or ``sim``); grid ``Grid("Z", domain=sim.domain,
    n=npoints)``; Lucy of cutoff ``cutoff`` and the Gaussian of the same cutoff (width
    cutoff/3). Every variant is a :class:`RuntimeCG` with ``every_steps=1`` and
    ``average="time"`` (the compiled accumulation in the engine's step loop), fields
    ``BENCH_FIELDS`` (density, velocity, kinetic and contact stress) unless said otherwise.
    The variants are run ``rounds`` times, interleaved, each for one untimed step (the
    evaluation at the start of its run) and then ``steps`` timed steps; CPU time per step
    (``time.process_time``), or with ``threads`` >= 1 (the engine's threads) wall time
    (``time.perf_counter``: the threads' CPU times would add up). Every variant's block sits between two blocks without CG, and its
    cost is the median over the rounds of its time over the mean of those two (robust on a
    shared machine whose speed drifts: both sides of a ratio are measured within seconds, on
    the same state of the scene).

    Returns a dict of seconds per step (the least over the rounds): ``step`` (no CG), ``record`` (the hook called every
    step before its time window, t_min = inf: the engine makes no records or sums for it and
    keeps the closing kick fused, so this is the hook call alone), ``lucy``,
    ``lucy_kinetic`` (density, velocity, kinetic stress: no contacts recorded), ``lucy_all``
    (every field: also boundary stress and traction, fabric, coordination, volume fraction),
    ``lucy_x`` (as ``lucy`` on an X grid of ``npoints``: the scene's periodic x axis), ``gauss``, ``gauss_kinetic``, and with ``python_path`` ``python`` (the Python-level
    evaluation every step: ``compiled=False``, all fields, one-step blocks); ``fraction_X`` the
    median over the rounds of X / (its neighbouring steps without CG) - 1 for each (the target
    is < 0.2) and ``quartiles_X`` the 25 and 75 % points of the same, ``acc_X`` the CPU time of one compiled
    accumulation (s), ``n`` and ``contacts_count``. Run it with ``python benchmarks/cg.py
    --runtime``.
    """
    import time as _t

    from .functions import Gaussian, Lucy

    if sim is None:
        sim = benchmark_scene(n, seed, law=law)
    grid = Grid("Z", domain=sim.domain, n=npoints)
    kin = ("density", "velocity", "kinetic_stress")
    variants = {
        "step": None,
        "record": RuntimeCG(grid, Lucy(cutoff), average="time", fields=BENCH_FIELDS,
                            t_min=math.inf),
        "lucy": RuntimeCG(grid, Lucy(cutoff), average="time", fields=BENCH_FIELDS),
        "lucy_kinetic": RuntimeCG(grid, Lucy(cutoff), average="time", fields=kin),
        "lucy_all": RuntimeCG(grid, Lucy(cutoff), average="time"),
        "lucy_x": RuntimeCG(Grid("X", domain=sim.domain, n=npoints), Lucy(cutoff),
                            average="time", fields=BENCH_FIELDS),
        "gauss": RuntimeCG(grid, Gaussian(cutoff / 3), average="time", fields=BENCH_FIELDS),
        "gauss_kinetic": RuntimeCG(grid, Gaussian(cutoff / 3), average="time", fields=kin),
    }
    if python_path:
        variants["python"] = RuntimeCG(grid, Lucy(cutoff), compiled=False, average="time")
    res = {k: math.inf for k in variants}
    ratios = {k: [] for k in variants if variants[k] is not None}
    if threads:
        sim.engine.set_threads(int(threads))
    clock = _t.perf_counter if threads else _t.process_time

    def block(w):
        if w is not None:
            sim.writers.append(w)
        # one untimed step first: a writer put back after the other variants' steps
        # evaluates the current state at the start of its run (a force pass of its own),
        # which a run of many steps pays once; the timed steps are the steady state
        sim.run(steps=1, progress=False)
        t0 = clock()
        sim.run(steps=steps, progress=False)
        dt = (clock() - t0) / steps
        if w is not None:
            sim.writers.remove(w)
        return dt

    sim.run(steps=2, progress=False)
    names = [k for k in variants if variants[k] is not None]
    for r in range(rounds):
        # a block without CG before and after every variant's block (order reversed every
        # other round): the variant against the mean of its two neighbours, so that the
        # machine's speed (which drifts by up to 2-3x within minutes on a shared host) and
        # the scene's state are the same for both sides of each ratio
        before = block(None)
        res["step"] = min(res["step"], before)
        for name in (names if r % 2 == 0 else names[::-1]):
            dt = block(variants[name])
            after = block(None)
            res[name] = min(res[name], dt)
            res["step"] = min(res["step"], after)
            ratios[name].append(dt / (0.5 * (before + after)))
            before = after
    for name in names:
        w = variants[name]
        res["fraction_" + name] = float(np.median(ratios[name])) - 1.0
        res["quartiles_" + name] = tuple(float(q) - 1.0 for q in
                                         np.percentile(ratios[name], (25, 75)))
        if w.compiled is not None and w.count:
            res["acc_" + name] = w.compiled.seconds / w.count
    res["n"] = sim.particles.n
    res["threads"] = int(threads)
    c = sim.contacts()
    res["contacts_count"] = int((c["j"] >= 0).sum())
    res["wall_contacts_count"] = int((c["j"] < 0).sum())
    return res
