"""Coarse-graining under Lees-Edwards boundaries: the images across the sheared face are shifted
along the flow by the offset, so branch vectors of pairs across it are not minimum images, and
images of items across it (grids resolving flow and gradient) sit downstream.

Oracles: the virial sum f (x) r / V with r = the normal times the centre distance (r_i + r_j -
overlap: the engine's contact geometry, no images involved); density from explicit copies of
every particle in the neighbouring cells of the sheared lattice, with an open CG; and between the
paths (post-processing CG, the fused kernel of RuntimeCG.evaluate, the compiled accumulator).
"""
import numpy as np
import pytest

from pydpm import cg
from pydpm.cg.runtime import evaluate_simulation

from test_cg_pair_sums import compiled_and_post
from test_lees_edwards import cell

L = 8e-3


@pytest.fixture(scope="module")
def sheared():
    sim = cell(L=L, rate=200.0, n_side=8)
    sim.run(time=0.013, progress=False)        # offset about 0.6 L
    return sim


def geometric_virial(sim):
    c = sim.contacts()
    m = c["j"] >= 0
    r = sim.particles.radius
    dist = r[c["i"][m]] + r[c["j"][m]] - c["overlap"][m]
    br = c["normal"][m] * dist[:, None]
    return np.einsum("ka,kb->ab", c["force"][m], br) / L ** 3, c, m


def test_pairs_across_the_sheared_face_exist_and_their_branch_is_not_the_minimum_image(
        sheared):
    vir, c, m = geometric_virial(sheared)
    x = sheared.particles.position
    raw = x[c["i"][m]] - x[c["j"][m]]
    mi = raw - L * np.round(raw / L)
    off = np.abs(mi - c["branch"][m]).max(axis=1) > 1e-9
    assert off.sum() >= 2
    # the engine's branch vectors are its contact geometry
    r = sheared.particles.radius
    dist = r[c["i"][m]] + r[c["j"][m]] - c["overlap"][m]
    assert np.abs(c["branch"][m] - c["normal"][m] * dist[:, None]).max() < 1e-15
    assert 0.1 * L < sheared.engine.le_offset < 0.9 * L


def test_fully_averaged_contact_stress_is_the_virial(sheared):
    vir, _, _ = geometric_virial(sheared)
    g = cg.Grid("O", domain=sheared.domain)
    post = evaluate_simulation(cg.CG(g, cg.Lucy(1e-3), periodic=(True,) * 3), sheared)
    fused = cg.RuntimeCG(g, cg.Lucy(1e-3), fields=("contact_stress",)).evaluate(sheared)
    scale = np.abs(vir).max()
    assert scale > 0
    for res in (post, fused):
        assert np.abs(res.contact_stress.reshape(3, 3) - vir).max() <= 1e-12 * scale
    # the shear stress is where the minimum image goes wrong (sigma_yx: f_y r_x)
    assert abs(vir[1, 0]) > 0.1 * scale


@pytest.mark.parametrize("coords", ["X", "Y", "Z", "XY", "XYZ"])
def test_post_processing_and_the_fused_kernel_agree(sheared, coords):
    g = cg.Grid(coords, domain=sheared.domain, n=9)
    post = evaluate_simulation(cg.CG(g, cg.Lucy(1.5e-3), periodic=(True,) * 3), sheared)
    fused = cg.RuntimeCG(g, cg.Lucy(1.5e-3)).evaluate(sheared)
    for name in ("density", "momentum", "contact_stress", "fabric"):
        a, b = post.data[name], fused.data[name]
        assert np.abs(a - b).max() <= 1e-11 * np.abs(a).max(), name


def test_images_across_the_sheared_face_sit_downstream(sheared):
    # density on an XY grid against an open CG of the particles and their copies in the eight
    # neighbouring cells of the sheared lattice (a copy one period up is shifted by +offset)
    x = sheared.particles.position
    m = sheared.particles.mass
    s = sheared.engine.le_offset
    copies = []
    for gy in (-1, 0, 1):
        for gx in (-2, -1, 0, 1, 2):
            y = x.copy()
            y[:, 1] += gy * L
            y[:, 0] += gy * s + gx * L
            copies.append(y)
    X = np.concatenate(copies)
    n = len(X)
    g = cg.Grid("XY", domain=sheared.domain, n=(11, 11))
    f = cg.Lucy(1.5e-3)
    ref = cg.CG(g, f).evaluate(X, np.zeros((n, 3)), np.tile(m, 15),
                               np.tile(sheared.particles.radius, 15)).density
    post = evaluate_simulation(cg.CG(g, f, periodic=(True,) * 3), sheared).density
    fused = cg.RuntimeCG(g, f, fields=("density",)).evaluate(sheared).density
    for a in (post, fused):
        assert np.abs(a - ref).max() <= 1e-12 * ref.max()
    # the unshifted images differ
    plain = cg.CG(g, f, periodic=(True,) * 3).evaluate(
        x, np.zeros_like(x), m, sheared.particles.radius).density
    assert np.abs(plain - ref).max() > 1e-3 * ref.max()


@pytest.mark.parametrize("axis", ["X", "Y", "Z"])
@pytest.mark.parametrize("fname,fabric", [("lucy", False), ("lucy", True), ("gauss", True)])
def test_compiled_accumulation_equals_post_processing(axis, fname, fabric):
    # along the gradient and vorticity axes the engine's pair-sum pass shifts the images
    # across the sheared face (pairsum.h); along the flow axis (and for an accumulator that
    # reads records: the Gaussian with fabric) the engine writes light records and the
    # accumulator's lean pair loop (Lucy without fabric) or its general one forms the branch
    # vectors with the shift
    a, b = cell(L=L, rate=200.0, n_side=8), cell(L=L, rate=200.0, n_side=8)
    for sim in (a, b):
        sim.run(time=0.005, progress=False)
    f = {"lucy": cg.Lucy(1.5e-3), "gauss": cg.Gaussian(0.5e-3)}[fname]
    grid = cg.Grid(axis, domain=a.domain, n=25)
    fields = ("density", "velocity", "kinetic_stress", "contact_stress") + \
        (("fabric",) if fabric else ())
    comp, post, passes = compiled_and_post(a, b, grid, f, 12, compiled=True, fields=fields)
    assert comp.compiled is not None and comp.average.meta["averaged"] == post.count == 12
    sums = comp.compiled.pair_sums is not None and axis != "X"
    assert passes == (13 if sums else 0)
    ref = post.mean()
    for name, arr in comp.average.data.items():
        scale = max(np.abs(ref[name]).max(), 1e-300)
        assert np.abs(arr - ref[name]).max() <= 1e-12 * scale, name
    assert np.abs(comp.average.contact_stress).max() > 0


def test_snapshot_post_processing_under_lees_edwards(sheared, tmp_path):
    # a snapshot records the run's Lees-Edwards offset (through an HDF5 file and back): its
    # post-processing shifts the branch vectors and the images as the live one does; without
    # the offset (older files) the pairs whose minimum image disagrees with their normal and
    # overlap take the contact geometry
    import dataclasses

    import pydpm
    from pydpm.cg.post import evaluate_snapshot

    vir, _, _ = geometric_virial(sheared)
    path = tmp_path / "le.h5"
    w = pydpm.io.HDF5(path)
    w.write(sheared.snapshot())
    w.close()
    with pydpm.io.Trajectory(path) as traj:
        snap = traj[0]
    assert snap.lees_edwards == (0, 1, pytest.approx(sheared.engine.le_offset, rel=1e-15))
    g = cg.Grid("O", domain=sheared.domain)
    per = (True,) * 3
    for s in (snap, dataclasses.replace(snap, lees_edwards=None)):
        res = evaluate_snapshot(cg.CG(g, cg.Lucy(1e-3), periodic=per), s)
        assert np.abs(res.contact_stress.reshape(3, 3) - vir).max() <= 1e-12 * np.abs(vir).max()
    gxy = cg.Grid("XY", domain=sheared.domain, n=(9, 9))
    live = evaluate_simulation(cg.CG(gxy, cg.Lucy(1.5e-3), periodic=per), sheared)
    res = evaluate_snapshot(cg.CG(gxy, cg.Lucy(1.5e-3), periodic=per), snap)
    for name in ("density", "momentum", "contact_stress"):
        a, b = live.data[name], res.data[name]
        assert np.abs(a - b).max() <= 1e-12 * np.abs(a).max(), name
