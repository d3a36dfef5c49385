"""Wall geometry kernels (_ext/wallgeom.pxd) against analytic values and sampled oracles."""
import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from pydpm._ext import wallgeom_py as G
from pydpm.errors import ConfigurationError
from pydpm.walls import (AxisymmetricIntersectionOfWalls, InfinitePlane, IntersectionOfWalls,
                         Screw, TriangleMeshWall, UnionOfWalls, rotation_matrix)


# --------------------------------------------------------------------------- oracles (NumPy)
def tri_dist(T, p):
    """Unsigned distance of point p to each triangle of T (F,3,3): plane projection if inside,
    else the nearest of the three edge segments."""
    a, b, c = T[:, 0], T[:, 1], T[:, 2]
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n, axis=1)[:, None]
    h = np.einsum("ij,ij->i", p - a, n)
    q = p - h[:, None] * n
    inside = np.ones(len(T), bool)
    for u, w in ((a, b), (b, c), (c, a)):
        inside &= np.einsum("ij,ij->i", np.cross(w - u, q - u), n) >= 0
    best = np.where(inside, np.abs(h), np.inf)
    for u, w in ((a, b), (b, c), (c, a)):
        e = w - u
        t = np.clip(np.einsum("ij,ij->i", p - u, e) / np.einsum("ij,ij->i", e, e), 0, 1)
        best = np.minimum(best, np.linalg.norm(p - (u + t[:, None] * e), axis=1))
    return best


def polyhedron_oracle(wall, x):
    """Signed distance to a convex obstacle: -min plane gap inside, min triangle distance
    outside."""
    N, c = wall.normals, wall.offsets
    s = x @ N.T - c
    V, F = wall.vertices, np.array([[f[0], f[k], f[k + 1]] for f in wall.faces
                                    for k in range(1, len(f) - 1)])
    T = V[F]
    out = np.array([tri_dist(T, p).min() for p in x])
    return np.where(s.max(axis=1) <= 0, s.max(axis=1), out)


def seg2d(p, a, b):
    e = b - a
    t = np.clip(((p - a) @ e) / (e @ e), 0, 1)
    return np.linalg.norm(p - (a + t[:, None] * e), axis=1)


def check_normals(x, d, n, cp, tol=1e-12):
    """n unit; cp = x - d n (n points from the surface toward x, or outward if d < 0)."""
    assert np.abs(np.linalg.norm(n, axis=1) - 1).max() < 1e-12
    assert np.abs(x - d[:, None] * n - cp).max() < tol


# --------------------------------------------------------------------------- plane
def test_plane_type0_unchanged():
    w = InfinitePlane([0, 0, 2.0], point=(0, 0, 0.5))
    t, dp, ip = w.geometry()
    assert t == 0 == G.WALL_TYPE_IDS["plane"]
    x = np.array([[1.0, 2.0, 3.0], [0.0, 0.0, -1.0]])
    d, n, cp = G.distance(t, dp, ip, x, np.zeros(2, np.int32))
    np.testing.assert_allclose(d, [3.0, -1.0])        # body frame: plane through the origin


# --------------------------------------------------------------------------- polyhedron
def test_box_obstacle_exact_against_analytic():
    rng = np.random.default_rng(0)
    lo, hi = np.array([0.0, -1.0, 0.5]), np.array([1.0, 2.0, 3.0])
    b = IntersectionOfWalls.box(lo, hi)
    assert b.type_id == 1 and b.n_sub() == 1
    # random points plus points near edges and vertices
    x = rng.uniform(lo - 1, hi + 1, (3000, 3))
    corners = np.array([[a, bb, c] for a in (lo[0], hi[0]) for bb in (lo[1], hi[1])
                        for c in (lo[2], hi[2])])
    near = corners[rng.integers(0, 8, 1000)] + rng.normal(0, 1e-3, (1000, 3))
    x = np.vstack([x, near])
    d, n, cp = b.body_distance(x)
    q = np.clip(x, lo, hi)
    inside = np.all((x > lo) & (x < hi), axis=1)
    ref = np.where(inside, -np.min(np.minimum(x - lo, hi - x), axis=1),
                   np.linalg.norm(x - q, axis=1))
    np.testing.assert_allclose(d, ref, rtol=1e-12, atol=1e-15)
    check_normals(x, d, n, cp)
    np.testing.assert_allclose(cp[~inside], q[~inside], atol=1e-14)


def test_general_convex_polyhedron_against_triangle_oracle():
    rng = np.random.default_rng(1)
    # an irregular, rotated convex polyhedron: 14 random tangent planes of an ellipsoid
    dirs = rng.normal(size=(14, 3))
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    dirs = np.vstack([dirs, np.eye(3), -np.eye(3)])
    pts = dirs * np.array([1.0, 0.7, 0.5])
    w = IntersectionOfWalls(dirs, pts)
    x = rng.uniform(-1.6, 1.6, (600, 3))
    # points hugging vertices and edges (where face / edge / vertex contacts switch)
    v = w.vertices
    x = np.vstack([x, v[rng.integers(0, len(v), 200)] + rng.normal(0, 2e-3, (200, 3))])
    d, n, cp = w.body_distance(x)
    ref = polyhedron_oracle(w, x)
    np.testing.assert_allclose(d, ref, rtol=1e-9, atol=1e-13)
    check_normals(x, d, n, cp)
    # cp on the surface: max plane residual zero
    res = (cp @ w.normals.T - w.offsets).max(axis=1)
    assert np.abs(res).max() < 1e-12


def test_polyhedron_against_dense_surface_samples():
    """The exact distance is <= the distance to any sampled surface point and within the
    sampling spacing of the nearest sample."""
    rng = np.random.default_rng(2)
    w = IntersectionOfWalls.prism([(0, 0), (1, 0), (1.3, 0.8), (0.4, 1.2), (-0.2, 0.6)],
                                  0.0, 0.5, rotation=None)
    V, F = w.to_triangles([-1] * 3, [2] * 3)
    T = V[F]
    m = 200000
    area = np.linalg.norm(np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]), axis=1)
    k = rng.choice(len(T), m, p=area / area.sum())
    r1, r2 = rng.random(m), rng.random(m)
    s = np.sqrt(r1)
    S = ((1 - s)[:, None] * T[k, 0] + (s * (1 - r2))[:, None] * T[k, 1]
         + (s * r2)[:, None] * T[k, 2])
    x = rng.uniform(-0.6, 1.8, (200, 3))
    d, _, _ = w.body_distance(x)
    from scipy.spatial import cKDTree
    dmin, _ = cKDTree(S).query(x)
    assert np.all(np.abs(d) <= dmin + 1e-12)
    assert np.all(np.abs(d) >= dmin - 0.01)


def test_container_faces_are_sub_elements():
    b = IntersectionOfWalls.box([0, 0, 0], [1, 2, 3], inside=True)
    assert b.n_sub() == 6
    x = np.array([[0.05, 0.04, 2.97]])                   # near a corner
    idx, sub, d, n, cp = b.body_contacts(x, 0.1)
    assert len(sub) == 3
    np.testing.assert_allclose(np.sort(d), [0.03, 0.04, 0.05], atol=1e-15)
    # normals point into the container (from the face toward the particle)
    assert np.all(np.einsum("ij,ij->i", n, x[idx] - cp) > 0)
    # open-top prism container: 4 sides + bottom
    p = IntersectionOfWalls.prism([(0, 0), (1, 0), (1, 1), (0, 1)], 0, 1, inside=True,
                                  caps="bottom")
    assert p.n_sub() == 5
    V, F = p.to_triangles([-1, -1, -1], [2, 2, 5])
    assert V[:, 2].max() == pytest.approx(5.0)            # clipped at the drawing box


def test_union_counts_each_contact_once():
    A = IntersectionOfWalls.box([-1, -1, -1], [0, 1, 1])
    B = IntersectionOfWalls.box([0, -1, -1], [2, 0, 1])   # L shape, shared face at x = 0
    u = UnionOfWalls([A, B])
    assert u.type_id == 2 and u.n_sub() == 2
    rng = np.random.default_rng(3)
    x = rng.uniform(-2, 3, (3000, 3))
    dA, _, _ = A.body_distance(x)
    dB, _, _ = B.body_distance(x)
    ref = np.minimum(dA, dB)
    out = ref > 0
    got = u.body_signed_distance(x, reach=10.0)
    np.testing.assert_allclose(got[out], ref[out], rtol=1e-12)
    # a sphere resting across the seam (flat bottom face y = -1 spans both pieces)
    for xs in (-1e-3, 0.0, 1e-3, 0.3):
        idx, sub, d, n, cp = u.body_contacts([[xs, -1.05, 0.0]], 0.1)
        assert len(d) == 1
        assert d[0] == pytest.approx(0.05, rel=1e-12)
        np.testing.assert_allclose(n[0], [0, -1, 0], atol=1e-12)
    # inner corner of the L: two genuine contacts
    idx, sub, d, n, cp = u.body_contacts([[0.05, 0.05, 0.0]], 0.1)
    assert sorted(sub.tolist()) == [0, 1]
    np.testing.assert_allclose(d, [0.05, 0.05], rtol=1e-12)


# --------------------------------------------------------------------------- axisymmetric
def test_axisymmetric_drum_shaft_and_casing():
    rng = np.random.default_rng(4)
    x = rng.uniform(-2, 2, (2000, 3))
    r = np.hypot(x[:, 0], x[:, 1])
    drum = AxisymmetricIntersectionOfWalls.cylinder(1.0, inside=True)
    d, n, cp = drum.body_distance(x)
    np.testing.assert_allclose(d, 1.0 - r, rtol=1e-12, atol=1e-15)
    check_normals(x, d, n, cp)
    shaft = AxisymmetricIntersectionOfWalls.cylinder(0.5, inside=False, z0=-1.0, z1=1.0)
    d, n, cp = shaft.body_distance(x)
    qr, qz = np.clip(r, 0, 0.5), np.clip(x[:, 2], -1, 1)
    ins = (r < 0.5) & (np.abs(x[:, 2]) < 1)
    ref = np.where(ins, -np.minimum(0.5 - r, 1 - np.abs(x[:, 2])),
                   np.hypot(r - qr, x[:, 2] - qz))
    np.testing.assert_allclose(d, ref, rtol=1e-12, atol=1e-15)
    check_normals(x, d, n, cp)
    # hopper casing: a conical shell (quadrilateral profile); oracle = 2D segment distances
    cas = AxisymmetricIntersectionOfWalls.cone(0.2, 0.0, 1.0, 1.0, thickness=0.1)
    d, n, cp = cas.body_distance(x)
    E = cas.edges
    p2 = np.column_stack([r, x[:, 2]])
    segs = []
    for ar, az, c, slo, shi in E:
        a0 = np.array([c * ar - az * slo, c * az + ar * slo])
        a1 = np.array([c * ar - az * shi, c * az + ar * shi])
        segs.append(seg2d(p2, a0, a1))
    inside = np.all(p2 @ E[:, :2].T - E[:, 2] <= 0, axis=1)
    ref = np.where(inside, -1, 1) * np.min(segs, axis=0)
    np.testing.assert_allclose(d, ref, rtol=1e-12, atol=1e-15)
    check_normals(x, d, n, cp)
    # cp at the azimuth of x
    ok = r > 1e-9
    np.testing.assert_allclose(np.arctan2(cp[ok, 1], cp[ok, 0])[np.hypot(cp[ok, 0], cp[ok, 1])
                                                               > 1e-9],
                               np.arctan2(x[ok, 1], x[ok, 0])[np.hypot(cp[ok, 0], cp[ok, 1])
                                                              > 1e-9], atol=1e-12)
    assert len(E) == 4


def test_axisymmetric_against_sampled_surface():
    """Funnel (particles inside a cone) vs a dense sampling of its revolved surface."""
    rng = np.random.default_rng(5)
    f = AxisymmetricIntersectionOfWalls.cone(0.1, 0.0, 0.6, 1.0, inside=True)
    V, F = f.to_triangles([-1, -1, -0.2], [1, 1, 1.2], n_phi=720)
    x = np.column_stack([rng.uniform(-0.3, 0.3, 300), rng.uniform(-0.3, 0.3, 300),
                         rng.uniform(0.2, 0.8, 300)])
    x = x[np.hypot(x[:, 0], x[:, 1]) < 0.1 + 0.5 * x[:, 2]]      # inside the funnel
    assert len(x) > 100
    d, _, _ = f.body_distance(x)
    # sample the exact cone surface densely
    s = rng.uniform(0, 1, 300000)
    ph = rng.uniform(0, 2 * np.pi, 300000)
    zz = -0.2 + 1.4 * s
    rr = 0.1 + 0.5 * zz
    ok = rr > 0
    S = np.column_stack([rr * np.cos(ph), rr * np.sin(ph), zz])[ok]
    from scipy.spatial import cKDTree
    dmin, _ = cKDTree(S).query(x)
    assert np.all(d > 0)
    assert np.all(np.abs(d) <= dmin + 1e-12) and np.all(np.abs(d) >= dmin - 5e-3)
    assert np.all(np.isfinite(V)) and F.max() < len(V)


def test_axisymmetric_rotation_invariance_and_bounds():
    drum = AxisymmetricIntersectionOfWalls.cylinder(1.0, angular_velocity=(0, 0, 2.0))
    assert drum.bounding_radius() == 0.0                  # rotating about its own axis
    tilted = AxisymmetricIntersectionOfWalls.cylinder(1.0, angular_velocity=(1.0, 0, 0))
    assert tilted.bounding_radius() == np.inf
    shaft = AxisymmetricIntersectionOfWalls.cylinder(0.5, inside=False, z0=0, z1=2.0)
    assert shaft.bounding_radius_geometry() == pytest.approx(np.hypot(0.5, 2.0))


# --------------------------------------------------------------------------- screw
def screw_oracle(s, x, blade=0):
    """Distance to the blade solid by brute force over the helix angle: dense sampling of
    g(t) = min_rho |x - S(rho, t)|^2 (rho explicit), then a bounded 1D refinement."""
    k = s.length / (2 * np.pi * s.turns)
    T = 2 * np.pi * s.turns
    t = np.linspace(0, T, int(2000 * s.turns) + 1)
    beta = 2 * np.pi * blade / s.blades
    out = []
    for p in x:
        r = np.hypot(p[0], p[1])
        ph = np.arctan2(p[1], p[0])

        def g(tt):
            rs = np.clip(r * np.cos(tt + beta - ph), s.inner_radius, s.blade_radius)
            return r * r + rs * rs - 2 * r * rs * np.cos(tt + beta - ph) + \
                (p[2] - s.start - k * tt) ** 2
        gv = g(t)
        best = np.inf
        for i in np.argsort(gv)[:6]:
            lo, hi = t[max(i - 1, 0)], t[min(i + 1, len(t) - 1)]
            res = minimize_scalar(g, bounds=(lo, hi), method="bounded",
                                  options={"xatol": 1e-14})
            best = min(best, res.fun, gv[i])
        out.append(np.sqrt(max(best, 0.0)) - 0.5 * s.thickness)
    return np.array(out)


@pytest.mark.parametrize("kw", [
    dict(inner_radius=0.0, blades=1, turns=2.5, length=1.0),
    dict(inner_radius=0.1, blades=2, turns=2.0, length=1.2),
    dict(inner_radius=0.2, blades=1, turns=1.3, length=0.5),
])
def test_screw_against_brute_force(kw):
    rng = np.random.default_rng(6)
    s = Screw(start=-0.2, blade_radius=0.5, thickness=0.02, **kw)
    assert s.type_id == 4
    x = np.column_stack([rng.uniform(-0.7, 0.7, 150), rng.uniform(-0.7, 0.7, 150),
                         rng.uniform(-0.4, kw["length"] + 0.0, 150)])
    for b in range(s.blades):
        d, n, cp = s.body_distance(x, b)
        ref = screw_oracle(s, x, b)
        np.testing.assert_allclose(d, ref, rtol=1e-9, atol=1e-11)
        check_normals(x, d, n, cp, tol=1e-12)


def test_screw_newton_converges_across_the_blade():
    s = Screw(start=0.0, length=0.2, blade_radius=0.05, inner_radius=0.01, turns=4.0,
              thickness=2e-3, shaft_radius=0.01)
    t, dp, ip = s.geometry()
    rng = np.random.default_rng(7)
    # a sweep across the blade: every radius (axis to beyond the rim), every height, and points
    # hugging the mid-surface on both sides
    n = 20000
    th = rng.uniform(-0.5, 2 * np.pi * 4 + 0.5, n)
    rho = rng.uniform(0.0, 0.06, n)
    k = 0.2 / (8 * np.pi)
    off = rng.normal(0, 3e-3, n)
    x = np.column_stack([rho * np.cos(th), rho * np.sin(th), k * th + off])
    it, d = G.screw_iterations(dp, ip, np.ascontiguousarray(x), 0)
    assert np.all(it < 1000000), "a Newton search hit the iteration limit"
    assert it.max() <= 40
    near = np.abs(d) < 4e-3
    assert np.percentile(it[near], 99) <= 6              # Newton, not bisection, near contact
    # the same distance with a tiny iteration cap flags non-convergence instead of lying
    s2 = Screw(start=0.0, length=0.2, blade_radius=0.05, inner_radius=0.01, turns=4.0,
               thickness=2e-3, max_iterations=5)
    _, dp2, ip2 = s2.geometry()
    it2, d2 = G.screw_iterations(dp2, ip2, np.ascontiguousarray(x), 0)
    conv = it2 < 1000000
    np.testing.assert_allclose(d2[conv], d[conv], rtol=1e-9, atol=1e-13)


def test_screw_double_helix_symmetry_shaft_and_motion():
    s = Screw(start=0.0, length=1.0, blade_radius=0.4, inner_radius=0.05, turns=2, blades=2,
              thickness=0.01, shaft_radius=0.05, omega=3.0,
              rotation=rotation_matrix([1, 0, 0], np.pi / 2))
    assert s.n_sub() == 3
    np.testing.assert_allclose(s.angular_velocity, 3.0 * s.axis)
    np.testing.assert_allclose(s.axis, [0, -1, 0], atol=1e-15)
    rng = np.random.default_rng(8)
    x = rng.uniform(-0.5, 0.5, (500, 3)) + [0, 0, 0.5]
    Rz = rotation_matrix([0, 0, 1], np.pi)
    d1, _, _ = s.body_distance(x, 1)
    d0, _, _ = s.body_distance(x @ Rz, 0)                  # blade 1 = blade 0 turned by pi
    np.testing.assert_allclose(d1, d0, rtol=1e-9, atol=1e-12)
    ds, n, cp = s.body_distance(x, 2)                      # shaft
    r = np.hypot(x[:, 0], x[:, 1])
    out = (r > 0.05) & (x[:, 2] > 0) & (x[:, 2] < 1)
    np.testing.assert_allclose(ds[out], r[out] - 0.05, rtol=1e-12)
    V, F = s.to_triangles()
    assert np.linalg.norm(V - s.position, axis=1).max() <= s.bounding_radius_geometry() + 1e-12
    assert s.bounding_radius() == s.bounding_radius_geometry() > 0


# --------------------------------------------------------------------------- triangle meshes
def grid_mesh(n, size=1.0, z=None):
    """Flat (or height-field) mesh of n x n squares, two triangles each, normals +z."""
    g = np.linspace(0, size, n + 1)
    X, Y = np.meshgrid(g, g, indexing="ij")
    Z = np.zeros_like(X) if z is None else z(X, Y)
    V = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])
    F = []
    for i in range(n):
        for j in range(n):
            a, b, c, d = i * (n + 1) + j, (i + 1) * (n + 1) + j, (i + 1) * (n + 1) + j + 1, \
                i * (n + 1) + j + 1
            F += [[a, b, c], [a, c, d]]
    return V, np.array(F)


def test_cube_mesh_matches_box_polyhedron():
    b = IntersectionOfWalls.box([0, 0, 0], [1, 1, 1])
    V, F = b.to_triangles([0] * 3, [1] * 3)
    m = TriangleMeshWall(V, F, max_penetration=0.3)
    assert m.type_id == 5
    rng = np.random.default_rng(9)
    x = rng.uniform(-0.5, 1.5, (3000, 3))
    db, nb_, _ = b.body_distance(x)
    sel = db > -0.25
    dm = m.body_signed_distance(x[sel], reach=4.0)
    np.testing.assert_allclose(dm, db[sel], rtol=1e-12, atol=1e-15)
    idx, sub, d, n, cp = m.body_contacts(x[db > 0], 4.0)
    assert np.all(np.bincount(idx, minlength=int((db > 0).sum())) == 1)   # one contact each
    np.testing.assert_allclose(n, nb_[db > 0][idx], atol=1e-12)


@pytest.mark.parametrize("xy", [(0.5, 0.5), (0.25, 0.25), (0.5, 0.5 + 1e-13), (0.0, 0.5),
                                (0.25, 0.5), (0.5 + 1e-9, 0.25), (0.3, 0.3 - 1e-12)])
def test_sphere_on_flat_mesh_across_shared_edge_or_vertex_has_one_contact(xy):
    V, F = grid_mesh(4)                                    # shared edges at 0.25 spacing
    m = TriangleMeshWall(V, F, two_sided=False)
    r = 0.05
    idx, sub, d, n, cp = m.body_contacts([[xy[0], xy[1], 0.04]], r + 0.01)
    assert len(d) == 1
    assert d[0] == pytest.approx(0.04, rel=1e-12)          # force from overlap r - d, along +z
    np.testing.assert_allclose(n[0], [0, 0, 1], atol=1e-10)   # cp may sit eps-close on the edge


def test_mesh_valley_gives_one_contact_per_face_and_ridge_one():
    V = np.array([[0, -1, 1.0], [0, 1, 1], [1, -1, 0], [1, 1, 0], [2, -1, 1], [2, 1, 1]])
    F = np.array([[0, 2, 3], [0, 3, 1], [2, 4, 5], [2, 5, 3]])   # V groove along y at x = 1
    m = TriangleMeshWall(V, F, two_sided=True)
    idx, sub, d, n, cp = m.body_contacts([[1.0, 0.0, 0.3]], 0.5)
    assert len(d) == 2
    np.testing.assert_allclose(d, 0.3 / np.sqrt(2), rtol=1e-12)
    ridge = TriangleMeshWall(V * [1, 1, -1], F, two_sided=True)
    idx, sub, d, n, cp = ridge.body_contacts([[1.0, 0.2, 0.3]], 0.5)
    assert len(d) == 1 and d[0] == pytest.approx(0.3, rel=1e-12)


def test_mesh_random_points_one_contact_per_local_feature_on_curved_sheet():
    V, F = grid_mesh(30, z=lambda X, Y: 0.1 * np.sin(3 * X) * np.cos(2 * Y))
    m = TriangleMeshWall(V, F, two_sided=True, thickness=0.01)
    rng = np.random.default_rng(10)
    x = np.column_stack([rng.uniform(0.2, 0.8, 400), rng.uniform(0.2, 0.8, 400),
                         rng.uniform(-0.2, 0.2, 400)])
    x[:, 2] += 0.1 * np.sin(3 * x[:, 0]) * np.cos(2 * x[:, 1])
    idx, sub, d, n, cp = m.body_contacts(x, 0.03)
    T = m.vertices[m.faces]
    ref = np.array([tri_dist(T, p).min() for p in x]) - 0.005
    got = m.body_signed_distance(x, 0.03)
    close = ref < 0.03
    np.testing.assert_allclose(got[close], ref[close], rtol=1e-12, atol=1e-15)
    # a gently curved sheet: within this reach each point is touched once
    cnt = np.bincount(idx, minlength=len(x))
    assert np.all(cnt[close] == 1)


def icosphere(level):
    t = (1 + 5 ** 0.5) / 2
    V = [[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t], [0, -1, -t],
         [0, 1, -t], [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]]
    F = [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4],
         [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8],
         [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]]
    V = [np.array(v, float) / np.linalg.norm(v) for v in V]
    for _ in range(level):
        cache, F2 = {}, []

        def mid(a, b):
            key = (min(a, b), max(a, b))
            if key not in cache:
                p = V[a] + V[b]
                V.append(p / np.linalg.norm(p))
                cache[key] = len(V) - 1
            return cache[key]
        for a, b, c in F:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            F2 += [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
        F = F2
    return np.array(V), np.array(F)


def test_spatial_index_matches_brute_force():
    V, F = icosphere(4)                                    # 5120 triangles
    m = TriangleMeshWall(V, F)
    rng = np.random.default_rng(11)
    x = rng.normal(size=(120, 3))
    x *= (rng.uniform(0.8, 1.3, 120) / np.linalg.norm(x, axis=1))[:, None]
    T = m.vertices[m.faces]
    dist = np.array([tri_dist(T, p) for p in x])
    for reach in (0.02, 0.1, 0.4):
        start, subs = m.body_candidates(x, reach)
        for i in range(len(x)):
            got = np.sort(subs[start[i]:start[i + 1]])
            ref = np.flatnonzero(dist[i] < reach)
            np.testing.assert_array_equal(got, ref)
    # the closed sphere mesh: signed distance vs the exact sphere within the faceting error
    d = m.body_signed_distance(x, 0.5)
    r = np.linalg.norm(x, axis=1)
    ok = np.isfinite(d)
    assert np.abs(d[ok] - (r[ok] - 1)).max() < 2e-3
    assert np.all((np.sign(d[ok]) == np.sign(r[ok] - 1)) | (np.abs(r[ok] - 1) < 2e-3))


def test_large_mesh_queries_see_as_many_candidates_as_a_small_one():
    # the spatial index keeps a query's work independent of the mesh size: the same number of
    # candidate triangles per query on 128 and on 100352 triangles (a query of the same size
    # relative to the triangles). The time per query is a benchmark's business, not a test's
    # (it failed here on a shared machine)
    small = TriangleMeshWall(*grid_mesh(8))                 # 128 triangles
    large = TriangleMeshWall(*grid_mesh(224))               # 100352 triangles
    rng = np.random.default_rng(12)
    res = []
    for m, h in ((small, 1 / 8), (large, 1 / 224)):
        x = np.column_stack([rng.uniform(0, 1, 20000), rng.uniform(0, 1, 20000),
                             np.full(20000, 0.3 * h)])
        t, dp, ip = m.geometry()
        _, nc = G.time_candidates(t, dp, ip, x, 0.5 * h, 1)
        res.append(nc / len(x))
    assert 0 < res[0] < 20
    assert res[1] == pytest.approx(res[0], rel=0.2)


# --------------------------------------------------------------------------- drawing
def test_to_triangles_every_type():
    lo, hi = np.array([-2.0, -2, -2]), np.array([2.0, 2, 2])
    walls = [InfinitePlane([0, 0, 1]), IntersectionOfWalls.box([0, 0, 0], [1, 1, 1]),
             IntersectionOfWalls.box([-1, -1, -1], [1, 1, 1], inside=True),
             UnionOfWalls([IntersectionOfWalls.box([0, 0, 0], [1, 1, 1]),
                           IntersectionOfWalls.box([1, 0, 0], [2, 1, 1])]),
             AxisymmetricIntersectionOfWalls.cylinder(1.0),
             Screw(length=1.0, blade_radius=0.5, turns=2, thickness=0.02, shaft_radius=0.05),
             TriangleMeshWall(*icosphere(1))]
    for w in walls:
        V, F = w.to_triangles(lo, hi)
        assert len(F) > 0 and np.isfinite(V).all() and F.min() >= 0 and F.max() < len(V)
    V, F = walls[4].to_triangles(lo, hi)                   # drum clipped to the box in z
    np.testing.assert_allclose(np.hypot(V[:, 0], V[:, 1]), 1.0, rtol=1e-12)
    assert V[:, 2].min() >= -2 - 1e-12 and V[:, 2].max() <= 2 + 1e-12


# --------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("make, words", [
    (lambda: Screw(length=1.0, turns=2, thickness=0.6), ["thickness", "0.5"]),
    (lambda: Screw(blades=3), ["blades", "[1, 2]"]),
    (lambda: Screw(blade_radius=0.5, inner_radius=0.5), ["inner_radius", "0.5"]),
    (lambda: Screw(length=-1.0), ["length", "> 0"]),
    (lambda: Screw(turns=0.0), ["turns", "> 0"]),
    (lambda: IntersectionOfWalls.box([0, 0, 0], [1, 0, 1]), ["hi", "lo"]),
    (lambda: IntersectionOfWalls([[0, 0, 1], [0, 0, -1], [1, 0, 0]], [[0, 0, 1]] * 3),
     ["normals"]),
    (lambda: IntersectionOfWalls([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]],
                                 [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]]),
     ["unbounded"]),
    (lambda: IntersectionOfWalls([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]],
                                 [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0]]), ["normals"]),
    (lambda: IntersectionOfWalls.prism([(0, 0), (1, 0), (1, 1), (0, 1)], 0, 1, caps="top"),
     ["caps", "both"]),
    (lambda: IntersectionOfWalls.prism([(0, 0), (1, 0), (0.2, 0.2), (0, 1)], 0, 1),
     ["polygon", "convex"]),
    (lambda: UnionOfWalls([IntersectionOfWalls.box([0] * 3, [1] * 3, inside=True)]),
     ["pieces[0]"]),
    (lambda: AxisymmetricIntersectionOfWalls([(1, 0), (-1, 0)], [(0.5, 0), (1.0, 0)]),
     ["normals/points", "empty"]),
    (lambda: AxisymmetricIntersectionOfWalls.cylinder(-1.0), ["radius", "> 0"]),
    (lambda: AxisymmetricIntersectionOfWalls.cone(0.1, 1.0, 0.5, 0.0), ["z1", "z0"]),
    (lambda: TriangleMeshWall([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 3]]), ["faces",
                                                                               "[0, 2]"]),
    (lambda: TriangleMeshWall([[0, 0, 0], [1, 0, 0], [2, 0, 0]], [[0, 1, 2]]),
     ["faces", "degenerate"]),
    (lambda: TriangleMeshWall(*grid_mesh(2), thickness=0.1), ["thickness", "two_sided"]),
])
def test_bad_input_raises_configuration_error(make, words):
    with pytest.raises(ConfigurationError) as exc:
        make()
    for w in words:
        assert w in str(exc.value)


# --------------------------------------------------------------------------- through the engine
def _resting_overlap(wall, xy):
    import pydpm
    from pydpm import laws
    species = pydpm.SpeciesMatrix()
    ball = species.add("ball", density=2500.0)
    r = 5e-3
    species["ball", "ball"] = laws.LinearViscoelastic.from_collision(tc=1e-3, e=0.3,
                                                                     mass=2 * ball.mass(r))
    sim = pydpm.Simulation(species, gravity=(0, 0, -9.81),
                           domain=((-0.1, -0.1, -0.05), (0.1, 0.1, 0.1)))
    wall.species = "ball"
    sim.add_wall(wall)
    sim.particles.add((xy[0], xy[1], 0.999 * r), r, species="ball")
    sim.run(time=0.06, progress=False)
    return r - sim.particles.position[0, 2]


def test_engine_ball_resting_on_shared_edge_and_vertex_feels_one_contact():
    """A ball at rest on a flat mesh over a shared vertex / edge, and on a union across its
    seam, sinks exactly as deep as on an infinite plane (double counting would halve it)."""
    ref = _resting_overlap(InfinitePlane((0, 0, 1)), (0.0, 0.0))
    assert ref > 0
    V, F = grid_mesh(4, size=0.08)
    V[:, :2] -= 0.04
    for xy in ((0.0, 0.0), (0.01, 0.01), (0.0, 0.005)):      # vertex of 6, diagonal, grid line
        assert _resting_overlap(TriangleMeshWall(V, F), xy) == pytest.approx(ref, rel=1e-9)
    u = UnionOfWalls([IntersectionOfWalls.box([-0.05, -0.05, -0.05], [0, 0.05, 0]),
                      IntersectionOfWalls.box([0, -0.05, -0.05], [0.05, 0.05, 0])])
    assert _resting_overlap(u, (0.0, 0.0)) == pytest.approx(ref, rel=1e-9)


def test_candidate_overflow_keeps_the_nearest_triangles():
    V, F = grid_mesh(40)                                   # 3200 small triangles
    m = TriangleMeshWall(V, F)
    t, dp, ip = m.geometry()
    x = np.array([[0.5, 0.5, 0.01]])
    start, subs = G.candidates(t, dp, ip, x, 0.2)          # all of them (large buffer)
    assert len(subs) > 300
    start8, subs8 = G.candidates(t, dp, ip, x, 0.2, max_subs=8)
    assert len(subs8) == 8
    T = m.vertices[m.faces]
    d = tri_dist(T, x[0])
    assert set(subs8.tolist()) == set(np.argsort(d, kind="stable")[:8].tolist()) or \
        np.sort(d[subs8]).max() <= np.sort(d)[7] + 1e-15
    idx, sub, dd, n, cp = m.body_contacts(x, 0.2)
    assert len(dd) == 1 and sub[0] in subs8                # the reporting triangle is kept


def test_axisymmetric_ring_samples_quadrature_of_the_ring():
    """Near the axis of a funnel the contact is shared between the closest point (sub 0,
    weight 1 - s) and M generatrix samples (weight s / M): the weights sum to 1; on the axis
    every sample is at the exact distance and the weighted normals add up to the axis
    direction times sin(alpha) (no lateral part); the samples are the exact distances to the
    generatrices (checked by dense sampling); outside the zone r < beta |d| they report no
    contact; the exact distance of sub 0 is unchanged."""
    from pydpm._ext import wallgeom_py as G
    alpha = np.radians(30.0)
    f = AxisymmetricIntersectionOfWalls.cone(0.0, 0.0, np.tan(alpha), 1.0, inside=True,
                                             ring_samples=6, ring_zone=0.1)
    assert f.n_sub() == 7
    t, dp, ip = f.geometry()
    z = 0.4
    d_axis = z * np.sin(alpha)
    rng = np.random.default_rng(8)
    x = np.column_stack([rng.normal(0, 0.01 * d_axis, (50, 2)), np.full(50, z)])
    x[0, :2] = 0.0
    for p in x:
        P = np.tile(p, (7, 1))
        d, n, cp, w = G.weighted(t, dp, ip, P, np.arange(7, dtype=np.int32))
        assert w.sum() == pytest.approx(1.0, abs=1e-14)
        assert np.all(w >= 0)
        # samples: the exact distance to the generatrix line at azimuth 2 pi j / 6
        for j in range(6):
            ph = 2 * np.pi * j / 6
            e = np.array([np.cos(ph), np.sin(ph), 0.0])
            u = np.array([np.sin(alpha) * e[0], np.sin(alpha) * e[1], np.cos(alpha)])
            s = np.clip(p @ u, 0, None)
            assert d[1 + j] == pytest.approx(np.linalg.norm(p - s * u), rel=1e-12)
    P = np.tile(x[0], (7, 1))
    d, n, cp, w = G.weighted(t, dp, ip, P, np.arange(7, dtype=np.int32))
    np.testing.assert_allclose(w, [0] + [1 / 6] * 6, atol=1e-15)
    np.testing.assert_allclose(d, d_axis, rtol=1e-14)
    np.testing.assert_allclose((w[:, None] * n).sum(axis=0), [0, 0, np.sin(alpha)], atol=1e-15)
    # outside the ring zone: the samples report nothing, sub 0 carries the contact alone
    p = np.array([[0.2 * d_axis, 0.0, z]])
    d, _, _, w = G.weighted(t, dp, ip, np.tile(p, (7, 1)), np.arange(7, dtype=np.int32))
    assert w[0] == 1.0 and np.all(d[1:] == 1e300) and np.all(w[1:] == 0)
    # the exact distance (sub 0) is the same with or without the ring
    f0 = AxisymmetricIntersectionOfWalls.cone(0.0, 0.0, np.tan(alpha), 1.0, inside=True,
                                              ring_samples=0)
    np.testing.assert_array_equal(f.body_distance(x)[0], f0.body_distance(x)[0])
    # candidates: the ring samples are listed near the axis only
    start, subs = f.body_candidates(np.array([[0, 0, z], [0.95 * z * np.tan(alpha), 0, z]]),
                                    d_axis + 0.01)
    assert list(subs[start[0]:start[1]]) == list(range(7))
    assert list(subs[start[1]:start[2]]) == [0]
    with pytest.raises(ConfigurationError, match="ring_samples"):
        AxisymmetricIntersectionOfWalls.cylinder(1.0, ring_samples=2)
    with pytest.raises(ConfigurationError, match="ring_zone"):
        AxisymmetricIntersectionOfWalls.cylinder(1.0, ring_zone=0.0)
