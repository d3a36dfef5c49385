"""Coarse-grained continuum fields from particle and contact arrays.

Sign convention: **compression positive**. With ``f_ij`` the force on i from j, ``r_ij = x_i -
x_j`` and ``phi`` the CG function (Goldhirsch 2010; Weinhart, Thornton, Luding & Bokhove 2012),

* density            ``rho = sum_i m_i phi(r - x_i)``, momentum ``p = sum_i m_i v_i phi``,
  velocity ``V = p / rho``, volume fraction ``nu = sum_i V_i phi`` (``V_i = 4/3 pi a_i^3``);
* kinetic stress     ``sigma_k = sum_i m_i v'_i (x) v'_i phi``, ``v'_i = v_i - V(r)``
  (computed as ``momentum_flux - p (x) p / rho``);
* contact stress     ``sigma_c = sum_{i<j} f_ij (x) r_ij int_0^1 phi(r - x_i + s r_ij) ds``;
* boundary stress    ``sigma_b = sum_k f_k (x) a_k int_0^1 phi(r - x_i + s a_k) ds`` with
  ``a_k = x_i - c_k`` from the contact point to the particle centre, and the boundary
  interaction force density (traction) ``t = sum_k f_k phi(r - c_k)``;
* stress ``sigma = sigma_k + sigma_c + sigma_b`` so that (summation over beta)
  ``d p_a/dt + d_b (rho V_a V_b) = -d_b sigma_ab + rho g_a + t_a`` and, for a static packing,
  ``-div sigma + rho g + t = 0`` pointwise, also within one width of a wall;
  ``d rho/dt + div p = 0``. The integral of ``sigma_c`` over space is the virial
  ``sum_{i<j} f_ij (x) r_ij``; a compressed packing has positive pressure ``tr(sigma)/3``.
* fabric ``F = sum_i V_i sum_{j in contacts(i)} n_ij (x) n_ij phi(r - x_i)`` (particle-particle
  contacts, ``n_ij = r_ij/|r_ij|``), contact-number density ``sum_i z_i phi``, coordination
  number ``sum_i z_i phi / sum_i phi``, granular temperature ``tr(sigma_k) / (3 rho)`` (m^2/s^2).

Particle selections (``species=`` or ``mask=``): particles outside the selection are treated as
boundary. A contact with both particles selected adds its full branch line; a contact with one
selected particle adds the line from that particle's centre to the contact point (like a wall
contact) and its force to ``interaction_force_density`` ``t_s = sum f phi(r - c)``, so the
selection obeys ``-div sigma + rho g + t + t_s = 0`` for a static packing (mixture theory).

Additive fields (sums over particles, averaged linearly in time) are stored in ``Fields.data``;
derived fields (velocity, kinetic stress, temperature, ...) are properties computed from them,
so time averages of the derived fields use the averaged additive fields (MercuryCG's choice).
"""
from __future__ import annotations

import numpy as np

from .._ext import cg as _k
from ..errors import ConfigurationError
from .coordinates import Grid
from .functions import CGFunction, make_function

__all__ = ["ADDITIVE_FIELDS", "CG", "Fields"]

# additive fields and their per-point shape
ADDITIVE_FIELDS = {
    "density": (), "number_density": (), "volume_fraction": (), "momentum": (3,),
    "momentum_flux": (3, 3), "contact_stress": (3, 3), "boundary_stress": (3, 3),
    "boundary_force_density": (3,), "interaction_force_density": (3,), "fabric": (3, 3),
    "contact_number_density": (),
}
GRADIENT_FIELDS = ("density", "momentum", "momentum_flux", "contact_stress", "boundary_stress")


class Fields:
    """Fields on the points of a :class:`~pydpm.cg.coordinates.Grid` at one time (or averaged).

    Every array has the grid points first: scalars ``(npoints,)``, vectors ``(npoints, 3)``,
    tensors ``(npoints, 3, 3)`` (``T[:, a, b]``, a = force/momentum component). Gradients (when
    asked for) append the derivative direction: ``density_gradient (npoints, 3)``,
    ``contact_stress_gradient (npoints, 3, 3, 3)`` with ``[:, a, b, c] = d sigma_ab / d r_c``.
    Components along averaged directions of a gradient are zero. SI units.
    """

    def __init__(self, grid: Grid, data: dict, time=None, meta=None):
        self.grid = grid
        self.data = data
        self.time = time
        self.meta = dict(meta or {})

    def __getattr__(self, name):
        data = self.__dict__.get("data")
        if data is not None and name in data:
            return data[name]
        if name.startswith("_") or data is None:
            raise AttributeError(name)
        raise AttributeError(self._unknown(name))

    def _unknown(self, name):
        return f"unknown field {name!r}; fields are {sorted(set(self.data) | set(DERIVED))}"

    # ---- derived fields -------------------------------------------------------------
    @property
    def velocity(self):
        """V = p / rho (m/s); zero where the density vanishes."""
        rho = self.data["density"]
        safe = np.where(rho > 0, rho, 1.0)
        return np.where(rho[:, None] > 0, self.data["momentum"] / safe[:, None], 0.0)

    @property
    def kinetic_stress(self):
        """sum m v' (x) v' phi = momentum_flux - p (x) p / rho (Pa), compression positive."""
        rho = self.data["density"]
        p = self.data["momentum"]
        safe = np.where(rho > 0, rho, 1.0)
        pp = np.einsum("na,nb->nab", p, p) / safe[:, None, None]
        return self.data["momentum_flux"] - np.where(rho[:, None, None] > 0, pp, 0.0)

    @property
    def stress(self):
        """Total stress: kinetic + contact + boundary (Pa), compression positive."""
        return self.kinetic_stress + self.data["contact_stress"] + self.data["boundary_stress"]

    @property
    def pressure(self):
        """tr(stress)/3 (Pa)."""
        return np.trace(self.stress, axis1=1, axis2=2) / 3.0

    @property
    def temperature(self):
        """Granular temperature tr(kinetic_stress) / (3 rho) (m^2/s^2)."""
        rho = self.data["density"]
        tr = np.trace(self.kinetic_stress, axis1=1, axis2=2)
        return np.where(rho > 0, tr / (3.0 * np.where(rho > 0, rho, 1.0)), 0.0)

    @property
    def coordination_number(self):
        """sum_i z_i phi / sum_i phi (contacts per particle, particle-particle contacts)."""
        n = self.data["number_density"]
        return np.where(n > 0, self.data["contact_number_density"] / np.where(n > 0, n, 1.0),
                        0.0)

    @property
    def stress_divergence(self):
        """d_b (sigma_c + sigma_b)_ab (Pa/m), from the analytic gradients (needs gradients).

        Cylindrical grids (components in e_R, e_theta, e_z, axisymmetric fields): the
        divergence adds the curvature terms, ``(S_RR - S_tt)/R``, ``(S_Rt + S_tR)/R`` and
        ``S_zR/R`` to the R, theta and z components."""
        g = self._grad("contact_stress") + self._grad("boundary_stress")
        div = np.einsum("nabb->na", g)
        if self.grid.cylindrical:
            S = self.data["contact_stress"] + self.data["boundary_stress"]
            R = self.grid.points[:, 0]
            div[:, 0] += (S[:, 0, 0] - S[:, 1, 1]) / R
            div[:, 1] += (S[:, 0, 1] + S[:, 1, 0]) / R
            div[:, 2] += S[:, 2, 0] / R
        return div

    @property
    def density_rate(self):
        """d rho/dt = -div p (kg/m^3/s), from the analytic gradient (needs gradients);
        cylindrical: ``-(dp_R/dR + p_R/R + dp_z/dz)``."""
        div = np.einsum("naa->n", self._grad("momentum"))
        if self.grid.cylindrical:
            div = div + self.data["momentum"][:, 0] / self.grid.points[:, 0]
        return -div

    def _grad(self, name):
        key = name + "_gradient"
        if key not in self.data:
            raise ConfigurationError(
                f"{key} was not computed: construct CG with gradients=True")
        return self.data[key]

    def get(self, name):
        """Any additive or derived field by name."""
        if name in self.data:
            return self.data[name]
        if name in DERIVED:
            return getattr(self, name)
        raise ConfigurationError(self._unknown(name))

    def __repr__(self):
        return f"Fields({self.grid!r}, time={self.time}, fields={sorted(self.data)})"


DERIVED = ("velocity", "kinetic_stress", "stress", "pressure", "temperature",
           "coordination_number")


def combine(fields_list, weights):
    """Weighted sum of the additive data of several Fields on the same grid."""
    data = {}
    for k in fields_list[0].data:
        data[k] = sum(w * f.data[k] for f, w in zip(fields_list, weights))
    return data


# ---------------------------------------------------------------------------------------
def _arr(name, a, shape, dtype=float):
    try:
        out = np.ascontiguousarray(a, dtype=dtype)
    except (TypeError, ValueError):
        raise ConfigurationError(f"{name} must be an array of shape {shape}")
    want = tuple(s if s is not None else out.shape[k] for k, s in enumerate(shape))
    if out.ndim != len(shape) or out.shape != want:
        raise ConfigurationError(f"{name} must have shape {shape}, got {out.shape}")
    if dtype is float and not np.all(np.isfinite(out)):
        raise ConfigurationError(f"{name} must be finite")
    return out


def _outer(a, b):
    return np.einsum("na,nb->nab", a, b).reshape(len(a), 9)


def _local_basis(rel, axis):
    """Rows e_R, e_theta, e_z at points ``rel`` (relative to the axis origin), shape (n,3,3)."""
    z = rel @ axis
    perp = rel - np.outer(z, axis)
    R = np.linalg.norm(perp, axis=1)
    # any perpendicular direction on the axis itself
    ref = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    fallback = np.cross(axis, ref)
    fallback /= np.linalg.norm(fallback)
    er = np.where(R[:, None] > 0, perp / np.where(R > 0, R, 1.0)[:, None], fallback)
    et = np.cross(axis, er)
    ez = np.broadcast_to(axis, er.shape)
    return np.stack([er, et, ez], axis=1), R, z


def _mirror_signs(layout):
    """Per-column signs of a value row (layout 's' scalar, 'v' vector, 't' tensor) under the
    reflection through the axis (e_R, e_theta -> -e_R, -e_theta)."""
    vec = np.array([-1.0, -1.0, 1.0])
    cols = []
    for kind in layout:
        if kind == "s":
            cols.append([1.0])
        elif kind == "v":
            cols.append(vec)
        else:
            cols.append(np.outer(vec, vec).ravel())
    return np.concatenate(cols)


class CG:
    """Coarse-grainer: a grid, a CG function, and an optional particle selection.

    Parameters
    ----------
    grid : Grid
        Evaluation points (see :class:`~pydpm.cg.coordinates.Grid`).
    function : CGFunction or (name, size)
        e.g. ``Lucy(cutoff=2e-3)`` or ``Gaussian(width=1e-3)``.
    species : int or sequence of int, optional
        Coarse-grain only particles of these species (others act as boundary).
    periodic : 3 bools
        Periodic domain axes: branch vectors use the minimum image, and contributions wrap
        around resolved periodic directions (images of items within the cutoff of a face).
    gradients : bool
        Also compute analytic spatial gradients. Cylindrical grids give the partial
        derivatives of the local-basis components, ``[..., 0] = d/dR``, ``[..., 2] = d/dz``
        (RZ; zero for R) and ``[..., 1] = 0`` (axisymmetric); ``stress_divergence`` and
        ``density_rate`` then add the curvature terms of the cylindrical divergence.
    quadrature : int
        Gauss-Legendre nodes per segment for line integrals in cylindrical coordinates, where
        the segment is a curve in (R, z) and has no closed form (Cartesian line integrals are
        closed form). Measured with Lucy, segments up to 1.5 cutoffs: relative error 2e-4 at
        8 nodes, 1e-5 at 16, 4e-7 at 32.

    After :meth:`evaluate`, the fields are also readable on the CG object: ``cg.density``,
    ``cg.contact_stress`` (npoints, 3, 3), ...
    """

    def __init__(self, grid: Grid, function, species=None, periodic=(False, False, False),
                 gradients=False, quadrature=16):
        if not isinstance(grid, Grid):
            raise ConfigurationError(f"grid must be a pydpm.cg.Grid, got {type(grid).__name__}")
        self.grid = grid
        self.function: CGFunction = make_function(function)
        self.species = None if species is None else np.atleast_1d(np.asarray(species, int))
        per = np.asarray(periodic, dtype=bool).reshape(-1)
        if per.shape != (3,):
            raise ConfigurationError(f"periodic must be 3 booleans, got {periodic!r}")
        self.periodic = per
        self.gradients = bool(gradients)
        if not (isinstance(quadrature, (int, np.integer)) and 1 <= quadrature <= 64):
            raise ConfigurationError(f"quadrature must be an int in [1, 64], got {quadrature!r}")
        self.quadrature = int(quadrature)
        self.fields: Fields | None = None

    def __getattr__(self, name):
        f = self.__dict__.get("fields")
        if f is None:
            raise AttributeError(f"{name} (call evaluate() first)")
        try:
            return f.get(name)
        except ConfigurationError:
            raise AttributeError(name)

    # ---- public ---------------------------------------------------------------------
    def evaluate(self, position, velocity, mass, radius, species=None, contacts=None,
                 walls=None, mask=None, time=None, lees_edwards=None) -> Fields:
        """Coarse-grain one snapshot.

        Parameters
        ----------
        position, velocity : (n, 3) float
            Particle centres (m) and velocities (m/s).
        mass, radius : (n,) float
            kg, m (mass >= 0, radius > 0).
        species : (n,) int, optional
            Needed when the CG object selects species.
        contacts : (i (c,), j (c,), force (c,3), point (c,3)[, branch (c,3)]), optional
            Particle pairs, force on i from j (N), contact point (m) and, optionally, the
            branch vectors x_i - x_j (m; default: the minimum image, which under
            Lees-Edwards misses the shift of the images across the sheared face;
            ``sim.contacts()["branch"]`` has them).
        walls : (k (b,), force (b,3), point (b,3)), optional
            Wall contacts: particle index, force on the particle (N), contact point (m).
        mask : (n,) bool, optional
            Particle selection (combined with the species selection by "and").
        time : float, optional
            Stored on the result.
        lees_edwards : (flow axis, gradient axis, offset), optional
            Lees-Edwards images: an item's image across the sheared face (the gradient axis'
            faces) is shifted by the offset along the flow (m); used where the grid resolves
            both axes. Give the contacts' branch vectors too.
        """
        x = _arr("position", position, (None, 3))
        n = len(x)
        v = _arr("velocity", velocity, (n, 3))
        m = _arr("mass", mass, (n,))
        a = _arr("radius", radius, (n,))
        if np.any(m < 0):
            raise ConfigurationError("mass must be >= 0 (kg)")
        if np.any(a <= 0):
            raise ConfigurationError("radius must be > 0 (m)")
        sel = np.ones(n, dtype=bool)
        if self.species is not None:
            if species is None:
                raise ConfigurationError("species array is required when CG selects species")
            sp = _arr("species", species, (n,), dtype=np.int64)
            sel &= np.isin(sp, self.species)
        if mask is not None:
            sel &= _arr("mask", mask, (n,), dtype=bool)
        if lees_edwards is not None:
            fa, ga, off = lees_edwards
            if not (int(fa) in (0, 1, 2) and int(ga) in (0, 1, 2) and int(fa) != int(ga)
                    and np.isfinite(off)):
                raise ConfigurationError("lees_edwards must be (flow axis, gradient axis, "
                                         f"offset) with two different axes 0..2, got "
                                         f"{lees_edwards!r}")
            le = (int(fa), int(ga), float(off))
        else:
            le = None
        items = self._items(x, v, m, a, sel, contacts, walls)
        data = self._scatter(items, le)
        self.fields = Fields(self.grid, data, time=time,
                             meta={"function": repr(self.function), "selected": int(sel.sum())})
        return self.fields

    # ---- building the items -------------------------------------------------------------
    def _min_image(self, d):
        if not self.periodic.any():
            return d
        L = self.grid.hi - self.grid.lo
        d = d.copy()
        for k in np.flatnonzero(self.periodic):
            d[:, k] -= L[k] * np.round(d[:, k] / L[k])
        return d

    def _items(self, x, v, m, a, sel, contacts, walls):
        """Point and line items per field group: dict name -> (kind, arrays, layout)."""
        n = len(x)
        vol = 4.0 / 3.0 * np.pi * a ** 3
        xs, vs, ms = x[sel], v[sel], m[sel]
        pvals = np.concatenate([ms[:, None], np.ones((len(xs), 1)), vol[sel][:, None],
                                ms[:, None] * vs, _outer(ms[:, None] * vs, vs)], axis=1)
        items = {"particles": ("point", (xs,), pvals, "sssvt")}
        e = np.zeros((0, 3))
        if contacts is not None:
            if len(contacts) not in (4, 5):
                raise ConfigurationError("contacts must be (i, j, force, point[, branch])")
            ci = _arr("contacts i", contacts[0], (None,), dtype=np.int64)
            c = len(ci)
            cj = _arr("contacts j", contacts[1], (c,), dtype=np.int64)
            cf = _arr("contact force", contacts[2], (c, 3))
            cp = _arr("contact point", contacts[3], (c, 3))
            if c and (ci.min() < 0 or cj.min() < 0 or ci.max() >= n or cj.max() >= n):
                raise ConfigurationError(f"contact indices must be in [0, {n - 1}]")
            if len(contacts) == 5:
                rij = _arr("contact branch", contacts[4], (c, 3))
            else:
                rij = self._min_image(x[ci] - x[cj])
            si, sj = sel[ci], sel[cj]
            both = si & sj
            # full branch lines
            la = [x[ci[both]]]
            lb = [x[ci[both]] - rij[both]]
            lv = [_outer(cf[both], rij[both])]
            ipts, ivals = [], []
            for side, idx, sign in ((si & ~sj, ci, 1.0), (sj & ~si, cj, -1.0)):
                xi = x[idx[side]]
                if len(contacts) == 5 and sign < 0:
                    # j's arm from i's (short: the minimum image is exact) and the branch
                    arm = self._min_image(x[ci[side]] - cp[side]) - rij[side]
                else:
                    arm = self._min_image(xi - cp[side])
                fk = sign * cf[side]
                la.append(xi)
                lb.append(xi - arm)
                lv.append(_outer(fk, arm))
                ipts.append(xi - arm)
                ivals.append(fk)
            items["contact_stress"] = ("line", (np.concatenate(la), np.concatenate(lb)),
                                       np.concatenate(lv), "t")
            items["interaction_force_density"] = ("point", (np.concatenate(ipts),),
                                                  np.concatenate(ivals), "v")
            # fabric and contact numbers at the selected ends
            nrm = rij / np.maximum(np.linalg.norm(rij, axis=1), 1e-300)[:, None]
            nn = _outer(nrm, nrm)
            fp, fv = [], []
            for side, idx in ((si, ci), (sj, cj)):
                fp.append(x[idx[side]])
                fv.append(np.concatenate([vol[idx[side]][:, None] * nn[side],
                                          np.ones((side.sum(), 1))], axis=1))
            items["fabric"] = ("point", (np.concatenate(fp),), np.concatenate(fv), "ts")
        if walls is not None:
            if len(walls) != 3:
                raise ConfigurationError("walls must be (k, force, point)")
            wk = _arr("walls k", walls[0], (None,), dtype=np.int64)
            b = len(wk)
            wf = _arr("wall force", walls[1], (b, 3))
            wp = _arr("wall point", walls[2], (b, 3))
            if b and (wk.min() < 0 or wk.max() >= n):
                raise ConfigurationError(f"wall contact indices must be in [0, {n - 1}]")
            s = sel[wk]
            xk = x[wk[s]]
            arm = self._min_image(xk - wp[s])
            items["boundary_stress"] = ("line", (xk, xk - arm), _outer(wf[s], arm), "t")
            items["boundary_force_density"] = ("point", (xk - arm,), wf[s], "v")
        for name, kind, width, layout in (("contact_stress", "line", 9, "t"),
                                          ("interaction_force_density", "point", 3, "v"),
                                          ("fabric", "point", 10, "ts"),
                                          ("boundary_stress", "line", 9, "t"),
                                          ("boundary_force_density", "point", 3, "v")):
            if name not in items:
                geo = (e, e) if kind == "line" else (e,)
                items[name] = (kind, geo, np.zeros((0, width)), layout)
        return items

    # ---- scattering -------------------------------------------------------------------------
    def _scatter(self, items, le=None):
        g = self.grid
        out = {}
        for name, (kind, geo, vals, layout) in items.items():
            if g.dim == 0:
                res = vals.sum(axis=0)[None, :] / g.averaged_length
                grad = np.zeros(res.shape + (3,))
            elif g.cylindrical:
                res, grad = self._scatter_cylindrical(kind, geo, vals, layout)
            else:
                res, grad = self._scatter_cartesian(kind, geo, vals, le)
            out[name] = (res, grad)
        data = {}
        npt = g.npoints
        pres, pgrad = out["particles"]
        fres, _ = out["fabric"]
        data["density"] = pres[:, 0].copy()
        data["number_density"] = pres[:, 1].copy()
        data["volume_fraction"] = pres[:, 2].copy()
        data["momentum"] = pres[:, 3:6].copy()
        data["momentum_flux"] = pres[:, 6:15].reshape(npt, 3, 3).copy()
        data["contact_stress"] = out["contact_stress"][0].reshape(npt, 3, 3)
        data["boundary_stress"] = out["boundary_stress"][0].reshape(npt, 3, 3)
        data["boundary_force_density"] = out["boundary_force_density"][0]
        data["interaction_force_density"] = out["interaction_force_density"][0]
        data["fabric"] = fres[:, :9].reshape(npt, 3, 3).copy()
        data["contact_number_density"] = fres[:, 9].copy()
        if self.gradients:
            data["density_gradient"] = pgrad[:, 0].copy()
            data["momentum_gradient"] = pgrad[:, 3:6].copy()
            data["momentum_flux_gradient"] = pgrad[:, 6:15].reshape(npt, 3, 3, 3).copy()
            for k in ("contact_stress", "boundary_stress"):
                data[k + "_gradient"] = out[k][1].reshape(npt, 3, 3, 3)
        return data

    def _images(self, geo, vals, le=None):
        """Replicate items near a face of a resolved periodic direction, shifted by +-L. Under
        Lees-Edwards (``le`` = (flow, gradient, offset)) with the flow axis resolved,
        the gradient axis goes first and its images are shifted by +-offset along the flow
        (the image of an item near the bottom sits above the top, offset downstream)."""
        g = self.grid
        L = g.hi - g.lo
        c = self.function.cutoff
        dims = [int(k) for k in g.dims]
        if le is not None and le[0] in dims and le[1] in dims:
            dims.remove(le[1])
            dims.insert(0, le[1])
        else:
            le = None
        for k in dims:
            if not self.periodic[k]:
                continue
            lo = np.minimum.reduce([p[:, k] for p in geo])
            hi = np.maximum.reduce([p[:, k] for p in geo])
            new_geo, new_vals = [[p] for p in geo], [vals]
            for shift, near in ((L[k], lo < g.lo[k] + c), (-L[k], hi > g.hi[k] - c)):
                for q, p in enumerate(geo):
                    pp = p[near].copy()
                    pp[:, k] += shift
                    if le is not None and k == le[1]:
                        pp[:, le[0]] += np.sign(shift) * le[2]
                    new_geo[q].append(pp)
                new_vals.append(vals[near])
            geo = tuple(np.concatenate(p) for p in new_geo)
            vals = np.concatenate(new_vals)
        return geo, vals

    def _scatter_cartesian(self, kind, geo, vals, le=None):
        g, f = self.grid, self.function
        geo, vals = self._images(geo, vals, le)
        vals = np.ascontiguousarray(vals, dtype=float)
        out = np.zeros((g.npoints, vals.shape[1]))
        grad = np.zeros((g.npoints, vals.shape[1], 3)) if self.gradients else np.zeros((1, 1, 3))
        norm = f.norm(g.dim) / g.averaged_length
        args = (g.dims, g.gmin, g.gh, g.n, f.ftype, f.cutoff, f.width, norm, out, grad,
                self.gradients)
        if len(vals):
            if kind == "point":
                _k.point_sum(np.ascontiguousarray(geo[0]), vals, *args)
            else:
                _k.line_sum(np.ascontiguousarray(geo[0]), np.ascontiguousarray(geo[1]), vals,
                            *args)
        return out, (grad if self.gradients else None)

    def _scatter_cylindrical(self, kind, geo, vals, layout):
        """Shell average: phi_d(R - R_i [, z - z_i]) / (2 pi R [L_z]) with a mirror image at
        -R_i (see _mirror_signs), and with gradients the partial derivatives d/dR, d/dz."""
        g, f = self.grid, self.function
        if kind == "line" and len(vals):
            a, b = geo
            s, w = np.polynomial.legendre.leggauss(self.quadrature)
            s, w = 0.5 * (s + 1.0), 0.5 * w
            pts = (a[:, None, :] + s[None, :, None] * (b - a)[:, None, :]).reshape(-1, 3)
            vals = (vals[:, None, :] * w[None, :, None]).reshape(-1, vals.shape[1])
        else:
            pts = geo[0]
        Q, R, z = _local_basis(pts - g.origin, g.axis)
        vals = self._rotate(vals, layout, Q)
        cyl = np.stack([R, np.zeros_like(R), z], axis=1)
        near = R < f.cutoff
        mirror = cyl[near].copy()
        mirror[:, 0] *= -1.0
        cyl = np.ascontiguousarray(np.concatenate([cyl, mirror]))
        # the mirror stands for the item seen through the axis, where e_R and e_theta point
        # the other way: components with an odd number of R/theta indices change sign (so
        # that R-odd fields vanish on the axis and continuity holds within a cutoff of it)
        vals = np.ascontiguousarray(np.concatenate([vals, vals[near] * _mirror_signs(layout)]))
        out = np.zeros((g.npoints, vals.shape[1]))
        grad = np.zeros((g.npoints, vals.shape[1], 3)) if self.gradients else \
            np.zeros((1, 1, 3))
        norm = f.norm(g.dim) / g.averaged_length / (2.0 * np.pi)
        if len(vals):
            _k.point_sum(cyl, vals, g.dims, g.gmin, g.gh, g.n, f.ftype, f.cutoff, f.width,
                         norm, out, grad, self.gradients)
        Rg = g.points[:, 0]
        res = out / Rg[:, None]
        if not self.gradients:
            return res, None
        # field = S / R with S the sum over the items in the (R, z) half plane (and mirrors):
        # d/dR = S_R / R - S / R^2, d/dz = S_z / R (slots 0 and 2: e_R and e_z)
        grad[:, :, 0] = grad[:, :, 0] / Rg[:, None] - out / (Rg * Rg)[:, None]
        grad[:, :, 2] /= Rg[:, None]
        return res, grad

    @staticmethod
    def _rotate(vals, layout, Q):
        cols, k = [], 0
        for kind in layout:
            if kind == "s":
                cols.append(vals[:, k:k + 1])
                k += 1
            elif kind == "v":
                cols.append(np.einsum("nab,nb->na", Q, vals[:, k:k + 3]))
                k += 3
            else:
                T = vals[:, k:k + 9].reshape(-1, 3, 3)
                cols.append(np.einsum("nac,ncd,nbd->nab", Q, T, Q).reshape(-1, 9))
                k += 9
        return np.concatenate(cols, axis=1) if cols else vals
