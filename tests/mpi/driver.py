"""MPI test driver: the same script runs serially and under ``mpirun -n K``.

    python tests/mpi/driver.py SCENE STEPS OUT.npz [--restart-in F] [--restart-out F]

Scenes: ``box`` (1,500 frictional spheres settling between six walls), ``periodic`` (a
periodic-in-x-and-y bed on a floor, the box long in x so that the ranks cut along the seam
axis), ``flow`` (spheres inserted from above and deleted at the floor). Writes the final
state of all particles (in id order) and a few counters to OUT.npz (rank 0).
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
    else:
        raise SystemExit(f"unknown scene {scene}")
    return sim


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
    a = ap.parse_args(argv)
    if a.flags_by_allreduce:
        import pydpm.parallel.mpi as M
        M._FLAGS_IN_REFRESH_MAX_RANKS = 1
    comm = False if a.serial else None
    if a.restart_in:
        sim = io.load_restart(a.restart_in)
    else:
        sim = build(a.scene, comm)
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
    if rank == 0:
        P = s.particles
        o = np.argsort(P.id)                 # serial snapshots are in index order
        np.savez(a.out, id=P.id[o], position=P.position[o], velocity=P.velocity[o],
                 angular_velocity=P.angular_velocity[o], radius=P.radius[o], mass=P.mass[o],
                 n_contacts=len(s.contacts.i), kinetic=en["kinetic"], elastic=en["elastic"],
                 wall_force=np.array([w.force for w in sim.walls]).reshape(-1, 3),
                 ranks=sim.parallel.size if sim.parallel is not None else 1,
                 exchanges=sim.parallel.exchanges if sim.parallel is not None else 0,
                 rebuilds=sim.engine.rebuilds, **extra)


if __name__ == "__main__":
    main()
