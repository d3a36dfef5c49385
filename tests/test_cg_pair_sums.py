"""Compiled runtime CG from the engine's per-particle pair sums (cg_hook.pxd CG_REC_PSUM).

With a polynomial function (Lucy, linear) and contact stress, the serial fast pair loop sums
-+ f (x) r / r_z per particle for the accumulator (pairs nearly perpendicular to the axis are
listed for direct scatter), and with fabric fields also n (x) n and the contact count, instead
of writing pair records. Oracles: the mean of post-processing
evaluations of every step (cg.CG on sim.contacts()), and the same accumulator reading light
records (use_pair_sums = False) or running on threads (the same pass after the threaded loop).
"""
import numpy as np
import pytest

import pydpm
from pydpm import cg, laws

from test_cg_compiled import PostEachStep
from test_cg_runtime import L, column

FIELDS = ("density", "velocity", "kinetic_stress", "contact_stress", "boundary_stress",
          "boundary_force_density")


def falling():
    sim = column(n=120, seed=5)
    sim.run(time=0.03, progress=False)          # falling and colliding: contacts and walls
    return sim


def compare(avg, ref, tol):
    assert set(avg.data) <= set(ref) and "contact_stress" in avg.data
    for name in avg.data:
        b = ref[name]
        scale = max(np.abs(b).max(), 1e-300)
        assert np.abs(avg.data[name] - b).max() <= tol * scale, name


@pytest.mark.parametrize("fname,fields", [("lucy", "stress"), ("lucy", "all"),
                                          ("linear", "stress"), ("linear", "all"),
                                          ("gauss", "stress"), ("gauss", "numbers")])
@pytest.mark.parametrize("every", [1, 3])
def test_pair_sums_equal_post_processing_of_each_step(fname, every, fields):
    # two copies of one run (runtime CG does not change the trajectory): the compiled
    # accumulator on one, post-processing of every step's records on the other (a writer that
    # needs records makes the engine write full records, which the fast loop does not)
    a, b = falling(), falling()
    f = {"lucy": cg.Lucy(2e-3), "linear": cg.Linear(2e-3), "gauss": cg.Gaussian(0.7e-3)}[fname]
    grid = cg.Grid("Z", domain=((0, 0, -2e-3), (L, L, 0.03)), n=60)
    t_min = a.time + 0.5 * a.dt
    # all: fabric, numbers too; numbers: number density and volume fraction (no fabric)
    kw = {"stress": {"fields": FIELDS}, "all": {},
          "numbers": {"fields": FIELDS + ("number_density", "volume_fraction")}}[fields]
    comp = cg.RuntimeCG(grid, f, every_steps=every, average="time", t_min=t_min, **kw)
    post = PostEachStep(comp.cg_for(b), every, t_min)
    a.writers[:] = [comp]
    b.writers[:] = [post]
    p0 = a.engine.psum_passes
    a.run(steps=12, progress=False)
    b.run(steps=12, progress=False)
    # the fast pair loop (a) and the generic one (b, full records) agree to round-off
    assert np.allclose(a.particles.position, b.particles.position, rtol=0, atol=1e-15)
    assert comp.compiled is not None and comp.compiled.pair_sums is not None
    # the engine made the sums on every evaluated step (and for the run's first state)
    assert a.engine.psum_passes - p0 == comp.count
    assert comp.average.meta["averaged"] == post.count == 12 // every
    compare(comp.average, post.mean(), 1e-12)
    assert np.abs(comp.average.contact_stress).max() > 0
    assert np.abs(comp.average.boundary_stress).max() > 0
    if fields == "all":
        assert comp.compiled.pair_sums[2]
        assert comp.average.contact_number_density.max() > 0
        assert np.abs(comp.average.fabric).max() > 0


def row_on_a_base(n=8, threads=None):
    """n equal beads in a touching row along x on a plane base: every contact is exactly
    perpendicular to z (r_z = 0 up to rounding), so the pair sums must list it for direct
    scatter; the row is tilted slightly in the second half so that r_z varies across the
    tolerance."""
    species = pydpm.SpeciesMatrix(normal=laws.LinearViscoelastic(),
                                  tangential=laws.SlidingFriction())
    g = species.add("g", density=2000.0)
    r = 1e-3
    species["g", "g"] = laws.LinearViscoelastic.from_collision(
        tc=1e-3, e=0.3, mass=g.mass(r)) | {"mu": 0.5}
    kw = {} if threads is None else {"threads": threads}
    sim = pydpm.Simulation(species, domain=((0, 0, 0), (0.04, 0.02, 0.02)),
                           periodic=(False, True, False), seed=1, **kw)
    sim.add_wall(pydpm.InfinitePlane((0, 0, 1), (0, 0, 0), species="g"))
    x = 2e-3 + np.arange(n) * 1.99e-3
    z = np.full(n, r)
    z[n // 2:] += np.arange(n - n // 2) * 1e-6           # r_z of 1e-6 m: above the tolerance
    z[1] += 1.5e-7             # r_z just below the tolerance (2e-7 m): the largest direct lines
    pos = np.c_[x, np.full(n, 5e-3), z]
    sim.particles.add_many(pos, np.full(n, r), species="g")
    return sim


def test_pairs_perpendicular_to_the_axis_are_scattered_directly():
    a, b = row_on_a_base(), row_on_a_base()
    grid = cg.Grid("Z", domain=((0, 0, -2e-3), (0.04, 0.02, 5e-3)), n=40)
    comp = cg.RuntimeCG(grid, cg.Lucy(2e-3), average="time", fields=FIELDS, t_min=0.5 * a.dt)
    post = PostEachStep(comp.cg_for(b), 1, 0.5 * b.dt)
    a.writers[:] = [comp]
    b.writers[:] = [post]
    a.run(steps=5, progress=False)
    b.run(steps=5, progress=False)
    eng = a.engine
    assert eng.psum_passes == 6
    tol = comp.compiled.pair_sums[1]
    c = b.contacts()
    pp = c["j"] >= 0
    x = b.particles.position
    rz = np.abs(x[c["i"][pp], 2] - x[c["j"][pp], 2])
    # both kinds of contact are present: listed for direct scatter and summed per particle
    assert eng.psum_nd == int((rz < tol).sum()) and 0 < eng.psum_nd < pp.sum()
    compare(comp.average, post.mean(), 1e-12)
    # the compressed horizontal row carries sigma_xx > 0 (compression positive) at its height
    assert comp.average.contact_stress[:, 0, 0].max() > 0


@pytest.mark.parametrize("fields", ["stress", "all"])
def test_light_records_and_threads_give_the_same_average(fields):
    kw = {"fields": FIELDS} if fields == "stress" else {}

    def run(use_sums, threads=None):
        sim = row_on_a_base(threads=threads)
        grid = cg.Grid("Z", domain=((0, 0, -2e-3), (0.04, 0.02, 5e-3)), n=40)
        comp = cg.RuntimeCG(grid, cg.Lucy(2e-3), average="time", **kw)
        sim.writers.append(comp)
        sim.run(steps=1, progress=False)
        comp.compiled.use_pair_sums = use_sums
        sim.run(steps=20, progress=False)
        return comp.average, sim.engine.psum_passes

    a, pa = run(True)
    b, pb = run(False)
    c, pc = run(True, threads=1)          # the threaded fast loop: the same pass after it
    d, pd = run(True, threads=2)
    assert pa == pc == pd == 22 and pb == 2     # 2: the first run (start and one step)
    compare(a, b.data, 1e-12)
    compare(a, c.data, 1e-12)
    for name in c.data:                   # the sums do not depend on the thread count
        assert np.array_equal(c.data[name], d.data[name]), name


@pytest.mark.parametrize("threads", [None, 2])
def test_no_records_or_sums_before_the_time_window(threads):
    # a compiled accumulator before its t_min reads nothing: the engine makes no pair sums (or
    # records) for it and keeps its closing kick fused; inside the window the average is the
    # one post-processing gives, and the trajectory is the one without CG
    a, b, ref = falling(), falling(), falling()
    if threads:
        for s in (a, b, ref):
            s.engine.set_threads(threads)
    grid = cg.Grid("Z", domain=((0, 0, -2e-3), (L, L, 0.03)), n=60)
    t_min = a.time + 5.5 * a.dt
    comp = cg.RuntimeCG(grid, cg.Lucy(2e-3), every_steps=1, average="time", t_min=t_min,
                        fields=FIELDS)
    post = PostEachStep(comp.cg_for(b), 1, t_min)
    a.writers[:] = [comp]
    b.writers[:] = [post]
    p0 = a.engine.psum_passes
    a.run(steps=5, progress=False)
    assert comp.compiled.sums()[1] == 0             # evaluations inside the window
    assert a.engine.psum_passes - p0 <= 1          # at most the evaluation at the start
    p1 = a.engine.psum_passes
    a.run(steps=7, progress=False)
    b.run(steps=12, progress=False)
    ref.run(steps=12, progress=False)
    assert comp.compiled.sums()[1] == post.count == 7
    assert a.engine.psum_passes - p1 >= 7
    compare(comp.average, post.mean(), 1e-12)
    assert np.array_equal(a.particles.position, ref.particles.position)
    assert np.array_equal(a.particles.velocity, ref.particles.velocity)


def test_which_accumulators_read_pair_sums():
    z = cg.Grid("Z", domain=((0, 0, 0), (L, L, 0.03)), n=20)
    sim = column(n=16, seed=1)
    g = cg.RuntimeCG(z, cg.Gaussian(0.7e-3), average="time", fields=FIELDS + ("fabric",))
    gs = cg.RuntimeCG(z, cg.Gaussian(0.7e-3), average="time", fields=FIELDS)
    hs = cg.RuntimeCG(z, cg.Heaviside(2e-3), average="time", fields=FIELDS)
    kin = cg.RuntimeCG(z, cg.Lucy(2e-3), average="time", fields=("density", "fabric"))
    fab = cg.RuntimeCG(z, cg.Lucy(2e-3), average="time", fields=FIELDS + ("fabric",))
    ok = cg.RuntimeCG(z, cg.Lucy(2e-3), average="time", fields=FIELDS)
    for w in (g, gs, hs, kin, fab, ok):
        assert w.attach_compiled(sim)
    # Heaviside, the Gaussian with fabric, and fabric without contact stress read records
    assert g.compiled.pair_sums is None and hs.compiled.pair_sums is None
    assert gs.compiled.pair_sums == (2, gs.compiled.pair_sums[1], False)
    assert kin.compiled.pair_sums is None
    tol = ok.compiled.pair_sums[1]
    assert ok.compiled.pair_sums == (2, tol, False) and fab.compiled.pair_sums == (2, tol, True)


@pytest.mark.parametrize("fields", [FIELDS, ("density", "boundary_stress"), None])
def test_runtime_cg_started_on_a_colliding_state_does_not_change_it(fields):
    # the evaluation at the start of a run recomputes the forces: it must put back the friction
    # springs too (a non-stepping pass rotates them and caps slipping ones); this state has
    # slipping contacts
    a, b = falling(), falling()
    kw = {} if fields is None else {"fields": fields}
    b.writers.append(cg.RuntimeCG(cg.Grid("Z", domain=((0, 0, -2e-3), (L, L, 0.03)), n=60),
                                  cg.Lucy(2e-3), average="time", **kw))
    a.run(steps=12, progress=False)
    b.run(steps=12, progress=False)
    assert b.writers[0].compiled is not None
    assert np.array_equal(a.particles.position, b.particles.position)
    assert np.array_equal(a.particles.velocity, b.particles.velocity)
    assert np.array_equal(a.particles.angular_velocity, b.particles.angular_velocity)


def test_two_accumulators_that_could_read_the_sums_agree():
    # the first one reads (and clears) the engine's pair sums, the second gets records
    sim = falling()
    grid = cg.Grid("Z", domain=((0, 0, -2e-3), (L, L, 0.03)), n=60)
    a = cg.RuntimeCG(grid, cg.Lucy(2e-3), average="time", fields=FIELDS)
    b = cg.RuntimeCG(grid, cg.Lucy(2e-3), average="time", fields=FIELDS)
    sim.writers[:] = [a, b]
    p0 = sim.engine.psum_passes
    sim.run(steps=8, progress=False)
    assert sim.engine.psum_passes - p0 == a.count == b.count == 9
    compare(a.average, b.average.data, 1e-12)
    assert np.abs(a.average.contact_stress).max() > 0


def averages_per_form(select, forms, fields):
    """The falling scene's runtime CG (Lucy, Z grid, time-averaged over 6 steps and the first
    state), once per kernel form (select(form) chooses it)."""
    out = {}
    for form in forms:
        select(form)
        sim = falling()
        grid = cg.Grid("Z", domain=((0, 0, -2e-3), (L, L, 0.03)), n=60)
        w = cg.RuntimeCG(grid, cg.Lucy(2e-3), average="time", fields=fields)
        sim.writers[:] = [w]
        sim.run(steps=6, progress=False)
        assert w.count == 7
        out[form] = w.average
    return out


def test_avx512_and_avx2_forms_of_the_particle_kernel_agree():
    # the interleaved particle kernel has an AVX-512 form (8 + 8 + 4 lanes), used where the
    # machine has AVX-512, and the AVX2/SSE2 one (4 x 5); both sum the same products in the
    # same order per lane, so they agree to round-off (here: the same run twice, each form)
    from pydpm._ext import cg as _cg
    _cg.set_wide(True)
    if not _cg.set_wide(True):
        pytest.skip("this machine has no AVX-512: the kernel has one form here")
    try:
        out = averages_per_form(_cg.set_wide, (True, False), FIELDS)
    finally:
        _cg.set_wide(True)
    compare(out[True], out[False].data, 1e-13)
    assert np.abs(out[False].contact_stress).max() > 0


@pytest.mark.parametrize("fields", [FIELDS, ("density", "velocity", "kinetic_stress"),
                                    cg.stat.DEFAULT_FIELDS,
                                    ("density", "number_density", "volume_fraction")])
@pytest.mark.parametrize("wide", [True, False])
def test_bucket_sorted_and_per_particle_forms_of_the_particle_kernel_agree(fields, wide):
    # the polynomial particle kernel sums each bucket's moments in registers over the bucket's
    # particles (counting-sorted by bucket) for the interleaved rows (with contact stress), the
    # kinetic rows and the general rows (more values: numbers, fabric; the default: every
    # field); the per-particle form adds every particle to its row. The same run with each
    # form: the fields agree to round-off, in both the AVX-512 and the AVX2 form
    from pydpm._ext import cg as _cg
    had_wide = _cg.set_wide(wide)
    try:
        out = averages_per_form(_cg.set_sorted, (True, False), fields)
    finally:
        _cg.set_sorted(True)
        _cg.set_wide(had_wide)
    ref = out[False].data
    for name, a in out[True].data.items():
        scale = max(np.abs(ref[name]).max(), 1e-300)
        assert np.abs(a - ref[name]).max() <= 1e-12 * scale, name
    assert np.abs(out[True].density).max() > 0
    for name in ("kinetic_stress", "volume_fraction", "fabric"):
        if name in out[True].data:
            assert np.abs(out[True].data[name]).max() > 0, name


@pytest.mark.parametrize("fields", [("density", "velocity", "kinetic_stress", "number_density",
                                     "volume_fraction"), FIELDS])
@pytest.mark.parametrize("n_grid,sorted_", [(40, True), (400, False)])
def test_bucket_sorted_and_per_point_forms_of_the_gaussian_particle_kernel_agree(n_grid,
                                                                                  sorted_,
                                                                                  fields):
    # the Gaussian's particle part sums e y^o val per bucket of particles with the same
    # points in reach (weights norm C_o e y^o: a product of exps), and with the engine's pair
    # sums (contact stress) Phi(u) B from each particle's vector erf, and adds each bucket's
    # sums to its rows once; per point, every particle scatters exp recurrences. On a coarse
    # grid (at most 8 points in reach) the sorted form runs, on a fine one it falls back to
    # the per-point form; either way the same average to round-off
    from pydpm._ext import cg as _cg
    grid = cg.Grid("Z", domain=((0, 0, -2e-3), (L, L, 0.03)), n=n_grid)
    out, used = {}, {}
    try:
        for form in (True, False):
            _cg.set_sorted(form)
            sim = falling()
            w = cg.RuntimeCG(grid, cg.Gaussian(0.7e-3), average="time", fields=fields)
            sim.writers[:] = [w]
            sim.run(steps=6, progress=False)
            assert w.count == 7
            out[form], used[form] = w.average, w.compiled.gauss_sorted
    finally:
        _cg.set_sorted(True)
    assert used == {True: 7 if sorted_ else 0, False: 0}
    ref = out[False].data
    for name, a in out[True].data.items():
        scale = max(np.abs(ref[name]).max(), 1e-300)
        assert np.abs(a - ref[name]).max() <= 1e-12 * scale, name
    assert np.abs(out[True].kinetic_stress).max() > 0
    if "contact_stress" in fields:
        assert np.abs(out[True].contact_stress).max() > 0


@pytest.mark.parametrize("fname,fields", [
    ("lucy", FIELDS), ("lucy", ("density", "velocity", "kinetic_stress")), ("lucy", None),
    ("gauss", FIELDS), ("gauss", ("density", "velocity", "kinetic_stress"))])
def test_threaded_halves_of_the_particle_kernel_give_the_same_average(fname, fields):
    # on a threaded engine the particle kernel (polynomial moments, or the Gaussian's grid
    # sums) runs on two fixed halves of the particles in parallel, each into a moment set (a
    # grid) of its own: the same average as the serial kernel to round-off, and bit for bit
    # the same on 1 and 2 threads
    from pydpm._ext import cg as _cg
    kw = {} if fields is None else {"fields": fields}
    f = cg.Lucy(2e-3) if fname == "lucy" else cg.Gaussian(0.7e-3)
    had = _cg.set_chunk_min(2)              # the test scene has 120 particles
    out = {}
    try:
        for th in (0, 1, 2):
            sim = falling()
            if th:
                sim.engine.set_threads(th)
            grid = cg.Grid("Z", domain=((0, 0, -2e-3), (L, L, 0.03)), n=40)
            w = cg.RuntimeCG(grid, f, average="time", **kw)
            sim.writers[:] = [w]
            sim.run(steps=8, progress=False)
            assert w.count == 9
            assert w.compiled.halves == (9 if th else 0)
            if fname == "gauss":
                assert w.compiled.gauss_sorted == 9
            out[th] = w.average
    finally:
        _cg.set_chunk_min(had)
    ref = out[0].data
    for name in ref:
        scale = max(np.abs(ref[name]).max(), 1e-300)
        assert np.abs(out[1].data[name] - ref[name]).max() <= 1e-12 * scale, name
        assert np.array_equal(out[1].data[name], out[2].data[name]), name
    assert np.abs(out[2].density).max() > 0


def linear_species(e, mu, tc=2e-3):
    """One species "g" (2000 kg/m^3), linear viscoelastic with restitution e and contact time
    tc for 1 mm beads, sliding friction mu."""
    species = pydpm.SpeciesMatrix(normal=laws.LinearViscoelastic(),
                                  tangential=laws.SlidingFriction())
    g = species.add("g", density=2000.0)
    species["g", "g"] = laws.LinearViscoelastic.from_collision(
        tc=tc, e=e, mass=g.mass(1e-3)) | {"mu": mu}
    return species


def compiled_and_post(a, b, grid, f, steps, **kw):
    """Two copies a, b of one run: a time-averaging RuntimeCG on a (compiled where it can be),
    post-processing of every step on b, from half a step on; steps steps of each. Returns
    (the RuntimeCG, the PostEachStep, the engine's pair-sum passes on a meanwhile)."""
    t_min = a.time + 0.5 * a.dt
    comp = cg.RuntimeCG(grid, f, average="time", t_min=t_min, **kw)
    post = PostEachStep(comp.cg_for(b), 1, t_min)
    a.writers[:] = [comp]
    b.writers[:] = [post]
    p0 = a.engine.psum_passes
    a.run(steps=steps, progress=False)
    b.run(steps=steps, progress=False)
    return comp, post, a.engine.psum_passes - p0


def closed_box(n=150, seed=7):
    """n beads dropped into a closed box (no periodic axis) under gravity tilted towards the
    x = 0 and y = 0 walls: contacts at every orientation, resolvable along any axis."""
    species = linear_species(0.1, 0.5)
    B = 0.012
    sim = pydpm.Simulation(species, domain=((0, 0, 0), (B, B, 0.03)), seed=seed, skin=3e-4,
                           gravity=(-4.0, -3.0, -9.81))
    sim.add_walls(pydpm.box_walls((0, 0, 0), (B, B, 0.03), species="g"))
    rng = np.random.default_rng(seed)
    gx = np.arange(1.2e-3, B - 1e-3, 2.3e-3)
    pos = np.array([(a, b, c) for c in np.arange(1.2e-3, 0.03, 2.3e-3) for b in gx
                    for a in gx])[:n]
    sim.particles.add_many(pos, rng.uniform(0.8e-3, 1e-3, len(pos)), species="g")
    sim.run(time=0.04, progress=False)
    return sim, B


@pytest.mark.parametrize("axis", ["X", "Y", "Z"])
def test_pair_sums_along_each_axis_equal_post_processing(axis):
    # the pair loop's pair sums for a resolved x or y axis (pairs_fast's generic version with
    # the axis read per pair) and z (its version with the axis as a constant), each against
    # post-processing of every step's records
    (a, B), (b, _) = closed_box(), closed_box()
    grid = cg.Grid(axis, domain=(np.zeros(3), np.array([B, B, 0.03])), n=40)
    comp, post, passes = compiled_and_post(a, b, grid, cg.Lucy(1.5e-3), 10, fields=FIELDS)
    assert comp.compiled is not None and comp.compiled.pair_sums is not None
    assert comp.compiled.pair_sums[0] == "XYZ".index(axis)
    assert passes == comp.count
    assert comp.average.meta["averaged"] == post.count >= 10
    compare(comp.average, post.mean(), 1e-12)
    assert np.abs(comp.average.contact_stress).max() > 0


def hertz_column(n=120, seed=5, threads=None):
    """The falling column with Hertz normal forces, Mindlin friction and a reversible adhesion
    of finite range: laws the fast pair loop does not take (the engine's generic loop runs,
    and pairs attract out of contact)."""
    species = pydpm.SpeciesMatrix(normal=laws.HertzianViscoelastic(),
                                  tangential=laws.MindlinFriction(),
                                  adhesion=laws.ReversibleAdhesion())
    species.add("g", density=2000.0)
    species["g", "g"] = {"elastic_modulus": 5e6, "poisson_ratio": 0.3, "restitution": 0.3,
                         "mu": 0.4, "adhesion_force_max": 2e-5, "adhesion_range": 5e-5}
    kw = {} if threads is None else {"threads": threads}
    sim = pydpm.Simulation(species, domain=((0, 0, 0), (L, L, 0.05)),
                           periodic=(True, True, False), seed=seed, skin=3e-4, **kw)
    sim.add_wall(pydpm.InfinitePlane((0, 0, 1), (0, 0, 0), species="g"))
    ref = column(n=n, seed=seed)
    sim.particles.add_many(ref.particles.position, ref.particles.radius, species="g")
    sim.run(time=0.03, progress=False)
    return sim


@pytest.mark.parametrize("fields", ["stress", "all"])
def test_pair_sums_after_the_generic_pair_loop_equal_post_processing(fields):
    # other laws: the serial generic loop writes light records, the interacting candidates
    # are listed after it and the same pass makes the sums
    a, b = hertz_column(), hertz_column()
    grid = cg.Grid("Z", domain=((0, 0, -2e-3), (L, L, 0.03)), n=60)
    t_min = a.time + 0.5 * a.dt
    kw = {"fields": FIELDS} if fields == "stress" else {}
    comp = cg.RuntimeCG(grid, cg.Lucy(2e-3), every_steps=1, average="time", t_min=t_min, **kw)
    post = PostEachStep(comp.cg_for(b), 1, t_min)
    a.writers[:] = [comp]
    b.writers[:] = [post]
    p0, f0 = a.engine.psum_passes, a.engine.fast_passes
    a.run(steps=12, progress=False)
    b.run(steps=12, progress=False)
    assert a.engine.fast_passes == f0                   # the generic loop ran
    assert a.engine.psum_passes - p0 == comp.count == 13
    assert post.count == 12
    compare(comp.average, post.mean(), 1e-12)
    assert np.abs(comp.average.contact_stress).max() > 0
    # on threads (the threaded generic loop: no fast kernels for these laws) the pass runs
    # after it on two fixed halves of the list: the same average, bit for bit on 1 and 2
    # threads
    avg = {}
    for th in (1, 2):
        c = hertz_column(threads=th)
        w = cg.RuntimeCG(grid, cg.Lucy(2e-3), every_steps=1, average="time", t_min=t_min,
                         **kw)
        c.writers[:] = [w]
        p1, f1 = c.engine.psum_passes, c.engine.fast_passes
        c.run(steps=12, progress=False)
        assert c.engine.fast_passes == f1
        assert c.engine.psum_passes - p1 == w.count == 13
        compare(w.average, post.mean(), 1e-12)
        avg[th] = w.average
    for name in avg[1].data:
        assert np.array_equal(avg[1].data[name], avg[2].data[name]), name


def per_setting(switch, run):
    """run() once with the engine module's switch ``switch`` (set_kick_view, ...) on and once
    off, the old setting restored after; {True: ..., False: ...}"""
    from pydpm._ext import engine as _e
    out = {}
    for on in (True, False):
        old = getattr(_e, switch)(on)
        try:
            out[on] = run()
        finally:
            getattr(_e, switch)(old)
    return out


@pytest.mark.parametrize("threads", [None, 2])
def test_kicked_velocities_for_the_hooks_give_the_separate_kicks_numbers(threads):
    # a step after which a hook is due keeps its closing kick fused into the next step and
    # hands the hooks v + h F/m (Engine vkick); with a separate kick pass instead
    # (set_kick_view(False)) the averages and the trajectory are bit for bit the same
    def run():
        sim = falling()
        if threads:
            sim.engine.set_threads(threads)
        grid = cg.Grid("Z", domain=((0, 0, -2e-3), (L, L, 0.03)), n=60)
        w = cg.RuntimeCG(grid, cg.Lucy(2e-3), average="time", fields=FIELDS)
        sim.writers[:] = [w]
        sim.run(steps=8, progress=False)
        return w.average, sim.particles.position.copy(), sim.particles.velocity.copy()

    out = per_setting("set_kick_view", run)
    for name in out[True][0].data:
        assert np.array_equal(out[True][0].data[name], out[False][0].data[name]), name
    assert np.array_equal(out[True][1], out[False][1])
    assert np.array_equal(out[True][2], out[False][2])
    assert np.abs(out[True][0].momentum).max() > 0


@pytest.mark.parametrize("threads", [None, 2])
@pytest.mark.parametrize("fields", ["stress", "all"])
@pytest.mark.parametrize("axis", ["Z", "X"])
def test_compact_records_give_the_pass_the_same_numbers(threads, fields, axis):
    # the fast pair loop writes a compact record per interacting candidate (the pair, its
    # force, its branch vector with the image shift, the image index along a periodic
    # resolved axis) for the pair sums' pass; with light records instead, which the pass
    # lists and forms the branch vectors from (set_pass_records(False)), the averages are
    # bit for bit the same, serial and on two threads, along z and along the periodic x
    kw = {"fields": FIELDS} if fields == "stress" else {}

    def run():
        sim = falling()
        if threads:
            sim.engine.set_threads(threads)
        assert sim.periodic[0] and sim.periodic[1]
        grid = cg.Grid(axis, domain=((0, 0, -2e-3), (L, L, 0.03)), n=60)
        w = cg.RuntimeCG(grid, cg.Lucy(2e-3), average="time", **kw)
        sim.writers[:] = [w]
        p0, f0 = sim.engine.psum_passes, sim.engine.fast_passes
        sim.run(steps=8, progress=False)
        assert sim.engine.psum_passes - p0 == w.count == 9
        assert sim.engine.fast_passes - f0 >= 8          # the fast loop wrote them
        return w.average

    out = per_setting("set_pass_records", run)
    for name in out[True].data:
        assert np.array_equal(out[True].data[name], out[False].data[name]), name
    assert np.abs(out[True].contact_stress).max() > 0
