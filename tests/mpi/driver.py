"""MPI test driver: the same script runs serially and under ``mpirun -n K``.

    python tests/mpi/driver.py SCENE STEPS OUT.npz [--restart-in F] [--restart-out F]

Scenes: ``box`` (1,500 frictional spheres settling between six walls), ``periodic`` (a
periodic-in-x-and-y bed on a floor, the box long in x so that the ranks cut along the seam
axis), ``flow`` (spheres inserted from above and deleted at the floor), ``shear`` (a dense
Lees-Edwards shear cell of 400 frictional spheres, flow x, gradient y, the particles of the
first lattice layer close to the sheared seam). Writes the final state of all particles (in
id order), the contacts and a few counters to OUT.npz (rank 0).
"""
import argparse
import faulthandler
import signal
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))
import pydpm  # noqa: E402
from pydpm import boundaries, io, laws  # noqa: E402


def species():
    sp = pydpm.SpeciesMatrix(normal=laws.LinearViscoelastic(), tangential=laws.SlidingFriction())
    g = sp.add("g", density=2500.0)
    sp["g", "g"] = laws.LinearViscoelastic.from_collision(tc=2e-4, e=0.7, mass=g.mass(0.5e-3)) \
        | {"mu": 0.4}
    return sp


def lattice(n, lo, hi, r, rng):
    """n sphere centres on a jittered lattice inside [lo, hi] (no overlaps)."""
    lo, hi = np.asarray(lo, float) + r, np.asarray(hi, float) - r
    step = 2.2 * r
    nx = np.maximum(((hi - lo) / step).astype(int), 1)
    g = np.stack(np.meshgrid(*[lo[a] + step * np.arange(nx[a]) for a in range(3)],
                             indexing="ij"), -1).reshape(-1, 3)
    g = g[np.lexsort((g[:, 0], g[:, 1], g[:, 2]))][:n]
    return g + rng.uniform(-0.05 * r, 0.05 * r, g.shape)


def build(scene, comm=None):
    rng = np.random.default_rng(7)
    sp = species()
    if scene == "box":
        lo, hi = np.zeros(3), np.array([0.02, 0.02, 0.04])
        sim = pydpm.Simulation(sp, gravity=(0, 0, -9.81), comm=comm, name="box")
        sim.add_walls(pydpm.box_walls(lo, hi, species="g"))
        r = rng.uniform(0.4e-3, 0.6e-3, 1500)
        x = lattice(1500, lo, hi, 0.6e-3, rng)
        sim.particles.add_many(x, r[:len(x)], velocity=rng.normal(0, 0.3, (len(x), 3)),
                               species="g")
    elif scene == "periodic":
        lo, hi = np.zeros(3), np.array([0.04, 0.01, 0.02])
        sim = pydpm.Simulation(sp, gravity=(0, 0, -9.81), domain=(lo, hi),
                               periodic=(True, True, False), comm=comm, name="periodic")
        sim.add_wall(pydpm.InfinitePlane((0, 0, 1), (0, 0, 0), species="g"))
        x = lattice(1200, lo, hi, 0.6e-3, rng)
        r = rng.uniform(0.4e-3, 0.6e-3, len(x))
        v = rng.normal(0, 0.3, (len(x), 3))
        v[:, 0] += 0.2                          # a mean drift through the x seam
        sim.particles.add_many(x, r, velocity=v, species="g")
    elif scene == "flow":
        lo, hi = np.zeros(3), np.array([0.02, 0.02, 0.03])
        sim = pydpm.Simulation(sp, gravity=(0, 0, -9.81), domain=(lo, hi), comm=comm,
                               name="flow", skin=2e-4)
        sim.add_walls(pydpm.box_walls(lo, hi, species="g")[:4])     # side walls only
        sim.boundaries.append(boundaries.InsertionBoundary(
            boundaries.BoxRegion((0.002, 0.002, 0.012), (0.018, 0.018, 0.016)),
            (0.4e-3, 0.6e-3), species="g", rate=1e5, velocity=(0, 0, -2.0), seed=3,
            every_steps=50))
        sim.boundaries.append(boundaries.DeletionBoundary(point=(0, 0, 0.007),
                                                          normal=(0, 0, -1), every_steps=50))
    elif scene == "shear":
        sim = shear_cell(comm)
    elif scene == "fall":
        # a loose column thrown at the floor of a box: the particles crowd into the lower
        # cells, so the owned counts drift apart (the cut is along z)
        lo, hi = np.zeros(3), np.array([0.012, 0.012, 0.03])
        sim = pydpm.Simulation(sp, gravity=(0, 0, -9.81), comm=comm, name="fall")
        sim.add_walls(pydpm.box_walls(lo, hi, species="g"))
        g = np.stack(np.meshgrid((np.arange(8) + 0.5) * 1.5e-3, (np.arange(8) + 0.5) * 1.5e-3,
                                 (np.arange(14) + 0.5) * 2.1e-3, indexing="ij"), -1)
        x = g.reshape(-1, 3) + rng.uniform(-1e-4, 1e-4, (g.size // 3, 3))
        v = rng.normal(0, 0.1, x.shape)
        v[:, 2] -= 0.8
        sim.particles.add_many(x, rng.uniform(0.4e-3, 0.6e-3, len(x)), velocity=v,
                               species="g")
    else:
        raise SystemExit(f"unknown scene {scene}")
    return sim


SHEAR_CELLS = (5, 5, 4)        # FCC cells along x (flow), y (gradient), z (vorticity)
SHEAR_U = 1.0                  # velocity jump across the box (m/s)


def shear_cell(comm=None, seed=7):
    """Lees-Edwards simple shear: 400 spheres on a jittered FCC lattice (solid fraction
    ~0.5) in a periodic box 7.25 x 7.25 x 5.8 mm, the images above y = L_y moving with
    U = 1 m/s along x; velocities on the mean profile plus 0.2 U of noise. The lattice starts
    0.02 cells above every face, so that its first layer crosses the sheared seam at once."""
    R = 0.5e-3
    sp = pydpm.SpeciesMatrix(normal=laws.LinearViscoelastic(), tangential=laws.SlidingFriction())
    g = sp.add("g", density=2000.0)
    sp["g", "g"] = laws.LinearViscoelastic.from_collision(tc=2e-4, e=0.7, mass=g.mass(R)) \
        | {"mu": 0.4}
    a = 2.9 * R
    L = a * np.asarray(SHEAR_CELLS, float)
    sim = pydpm.Simulation(sp, gravity=(0, 0, 0), domain=(np.zeros(3), L),
                           periodic=(True, True, True), comm=comm, name="shear")
    rate = SHEAR_U / L[1]
    sim.set_lees_edwards(rate, flow_axis=0, gradient_axis=1)
    rng = np.random.default_rng(seed)
    base = np.array([(0, 0, 0), (.5, .5, 0), (.5, 0, .5), (0, .5, .5)])
    c = np.stack(np.meshgrid(*[np.arange(k) for k in SHEAR_CELLS], indexing="ij"),
                 -1).reshape(-1, 1, 3)
    x = ((c + base[None]) * a).reshape(-1, 3) + 0.02 * a
    x += rng.uniform(-0.01 * a, 0.01 * a, x.shape)
    r = rng.uniform(0.85 * R, R, len(x))
    v = rng.normal(0, 0.2 * SHEAR_U, x.shape)
    v[:, 0] += rate * (x[:, 1] - L[1] / 2)
    sim.particles.add_many(x, r, velocity=v, species="g")
    return sim


def le_wrap_shifts_dashpot_velocity():
    """True if the engine's Lees-Edwards wrap (at a rebuild inside a step) shifts the dashpots'
    velocity estimate vd along with v. With the shift, the step at which a particle is
    wrapped across the sheared seam does not matter (round-off); without it, the force pass
    right after the wrap sees a relative velocity off by U for that particle's pairs, so a
    rebuild at another step (an MPI set-up after a restart) changes the trajectory."""
    sp = pydpm.SpeciesMatrix()
    sp.add("g", 2000.0)
    sp["g", "g"] = {"stiffness": 10.0}
    L = 0.01
    sim = pydpm.Simulation(sp, gravity=(0, 0, 0), domain=((0, 0, 0), (L, L, L)),
                           periodic=(True, True, True), dt=1e-5, comm=False)
    sim.set_lees_edwards(10.0, 0, 1)
    sim.particles.add((0.005, L - 1e-5, 0.005), 0.5e-3, velocity=(0.0, 2.0, 0.0), species="g")
    sim.run(steps=1, progress=False)
    e = sim.engine
    e.half_step()                   # crosses y = L
    e.needs_rebuild = True          # a rebuild inside the step, as the Verlet rule triggers it
    e.finish_step()
    vd, _ = e.predicted_velocities()
    v = sim.particles.velocity
    if not (sim.particles.position[0, 1] < 0.5 * L and abs(v[0, 0] + 0.1) < 1e-12):
        raise AssertionError("the probe particle was not wrapped across the sheared seam")
    return bool(abs(vd[0, 0] - v[0, 0]) < 1e-12)


def main(argv=None):
    faulthandler.register(signal.SIGUSR1)
    ap = argparse.ArgumentParser()
    ap.add_argument("scene")
    ap.add_argument("steps", type=int)
    ap.add_argument("out")
    ap.add_argument("--restart-in")
    ap.add_argument("--restart-out")
    ap.add_argument("--serial", action="store_true", help="ignore mpirun (comm=False)")
    ap.add_argument("--flags-by-allreduce", action="store_true",
                    help="step flags by an all-reduce (the many-ranks path) on any rank count")
    ap.add_argument("--dims", help="force the rank grid, e.g. 1,1,2")
    ap.add_argument("--rebalance", type=float, default=None,
                    help="re-balancing tolerance (0: off; default: the library's)")
    ap.add_argument("--no-fuse", action="store_true",
                    help="separate particle passes in the MPI step loop (Parallel.fuse_passes)")
    ap.add_argument("--profile-every", type=int, default=0,
                    help="sample (y, v_x) of all particles every this many steps")
    a = ap.parse_args(argv)
    if a.flags_by_allreduce:
        import pydpm.parallel.mpi as M
        M._FLAGS_IN_REFRESH_MAX_RANKS = 1
    comm = False if a.serial else None
    if a.restart_in:
        sim = io.load_restart(a.restart_in)
    else:
        sim = build(a.scene, comm)
    if a.dims and sim.parallel is not None:
        sim.parallel.set_dims([int(v) for v in a.dims.split(",")])
    if a.rebalance is not None and sim.parallel is not None:
        sim.parallel.rebalance_tolerance = a.rebalance
    if a.no_fuse and sim.parallel is not None:
        sim.parallel.fuse_passes = False
    prof = []
    if a.profile_every:
        def sample(s):
            snap = s.snapshot(contacts=False)
            if snap is not None:
                prof.append(np.c_[snap.particles.position[:, 1], snap.particles.velocity[:, 0]])
        sim.every(sample, every_steps=a.profile_every)
    sim.run(steps=a.steps, progress=False)
    if a.restart_out:
        io.save_restart(sim, a.restart_out)
    s = sim.snapshot(contacts=True)
    en = sim.energies()
    rank = sim.parallel.rank if sim.parallel is not None else 0
    extra = {}
    for k, b in enumerate(sim.boundaries):
        for name in ("n_inserted", "n_removed", "mass_removed"):
            if hasattr(b, name):
                extra[f"b{k}_{name}"] = np.float64(getattr(b, name))
    par = sim.parallel
    if par is not None:
        extra["fast_exchanges"] = np.float64(par.fast_exchanges)
        extra["migrated"] = par.allreduce(float(par.migrated))
        extra["le_crossings"] = par.allreduce(float(par.le_crossings))
        extra["dims"] = np.asarray(par.decomp.dims)
        extra["rebalances"] = np.float64(par.rebalances)
        extra["imbalance"] = np.float64(par.imbalance())
        extra["cuts"] = np.concatenate(par.decomp.cuts)
    if rank == 0:
        P = s.particles
        o = np.argsort(P.id)                 # serial snapshots are in index order
        C = s.contacts
        ci, cj = P.id[C.i], np.where(C.j >= 0, P.id[np.maximum(C.j, 0)], C.j)
        co = np.lexsort((cj, ci))
        extra.update(contact_i=ci[co], contact_j=cj[co], contact_force=C.force[co],
                     contact_tangential_overlap=C.tangential_overlap[co],
                     contact_normal=C.normal[co])
        if prof:
            extra["profile"] = np.concatenate(prof)
        if sim.lees_edwards is not None:
            extra["le_offset"] = np.float64(sim.engine.le_offset)
            extra["le_U"] = np.float64(sim.engine.le_U)
        np.savez(a.out, id=P.id[o], position=P.position[o], velocity=P.velocity[o],
                 angular_velocity=P.angular_velocity[o], radius=P.radius[o], mass=P.mass[o],
                 n_contacts=len(s.contacts.i), kinetic=en["kinetic"], elastic=en["elastic"],
                 wall_force=np.array([w.force for w in sim.walls]).reshape(-1, 3),
                 ranks=sim.parallel.size if sim.parallel is not None else 1,
                 exchanges=sim.parallel.exchanges if sim.parallel is not None else 0,
                 rebuilds=sim.engine.rebuilds, **extra)


if __name__ == "__main__":
    main()
