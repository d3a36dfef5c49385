"""Benchmark S1 (10,000 spheres settling in a box) and the settled bed d1 against the peers.

The scenes and parameters are the peers' (../shared/peers): linear spring-dashpot with absolute
damping, tangential spring kt = 2/7 kn with mu = 0.5 (also on the walls), dt = t_c/50, six plane
walls, read from the same state files LIGGGHTS reads. Prints microseconds per particle per step
and, where LIGGGHTS is installed, runs it on the same scene in the same invocation and prints the
ratio. Also: kinetic energy after 3,000 steps of S1 (the peers agree to 0.1%), and the step rate
of a two-particle collision (per-step overhead).

    python benchmarks/settle.py [--steps N] [--dense-steps N] [--quick] [--no-peers]
                                [--convention verlet|predictor] [--scenes s1,d1]
                                [--frictionless] [--friction-cost]

--frictionless drops the tangential part (normal force only: no tangential history).
--friction-cost times each scene with and without friction in the same invocation
(alternating, best of three) and prints the ratio; the peers are not run.
"""
import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _peers
import _scenes

import pydpm
from pydpm import laws

OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "out", "scenes")


def build(arr, convention="verlet", detection=None, sort_every=1000, frictionless=False):
    """The peer scene in pydpm. Particles are sorted in space every 1000 steps, as LIGGGHTS
    and LAMMPS do by default (atom_modify sort). frictionless: no tangential part."""
    species = pydpm.SpeciesMatrix(normal=laws.LinearViscoelastic(),
                                  tangential=None if frictionless else laws.SlidingFriction())
    species.add("bead", density=arr["density"])
    pair = {"stiffness": arr["kn"], "dissipation": arr["gn"]}
    if not frictionless:
        pair |= {"mu": arr["mu"], "tangential_stiffness": arr["kt"],
                 "tangential_dissipation": 0.0}
    species["bead", "bead"] = pair
    sim = pydpm.Simulation(species, gravity=arr["gravity"], dt=arr["dt"],
                           domain=(arr["box_lo"], arr["box_hi"]), skin=arr["skin"],
                           detection=detection, max_overlap=0.9, sort_every=sort_every)
    sim.engine.predict = convention == "predictor"
    for p, nrm in zip(arr["wall_points"], arr["wall_normals"]):
        sim.add_wall(pydpm.InfinitePlane(nrm, p, species="bead"))
    sim.particles.add_many(arr["positions"], arr["radii"], velocity=arr["velocities"],
                           species="bead")
    return sim


def time_pydpm(arr, steps, convention, ke_at=None, frictionless=False):
    sim = build(arr, convention, frictionless=frictionless)
    sim.run(steps=1, progress=False)            # set-up, first rebuild
    ke = None
    t0 = time.perf_counter()
    if ke_at:
        sim.run(steps=ke_at - 1, progress=False)
        ke = sim.particles.kinetic_energy()
        sim.run(steps=steps - ke_at, progress=False)
    else:
        sim.run(steps=steps - 1, progress=False)
    el = time.perf_counter() - t0
    return dict(seconds=el, us=el / ((steps - 1) * arr["n"]) * 1e6, ke=ke,
                ke_end=sim.particles.kinetic_energy(), rebuilds=sim.engine.rebuilds,
                pairs=sim.engine.npairs, sim=sim)


def two_particle_rate(steps=200_000):
    species = pydpm.SpeciesMatrix()
    g = species.add("glass", 2000.0)
    species["glass", "glass"] = laws.LinearViscoelastic.from_collision(
        tc=5e-4, e=0.8, mass=g.mass(0.5e-3))
    sim = pydpm.Simulation(species, gravity=(0, 0, 0), dt=1e-5)
    sim.particles.add((0, 0, 0), 0.5e-3, velocity=(0.01, 0, 0), species="glass")
    sim.particles.add((1.5e-3, 0, 0), 0.5e-3, velocity=(-0.01, 0, 0), species="glass")
    sim.run(steps=10, progress=False)
    t0 = time.perf_counter()
    sim.run(steps=steps, progress=False)
    return steps / (time.perf_counter() - t0)


def friction_cost(name, arr, steps, convention, repeats=3):
    """Best-of-`repeats` time of the scene with and without friction, alternating runs."""
    best = {False: float("inf"), True: float("inf")}
    info = {}
    for _ in range(repeats):
        for fl in (True, False):
            r = time_pydpm(arr, steps, convention, frictionless=fl)
            best[fl] = min(best[fl], r["seconds"])
            info[fl] = r
    for fl in (False, True):
        r = info[fl]
        print(f"{name} {'frictionless' if fl else 'with friction'}: N={arr['n']} steps={steps} "
              f"best {best[fl] / ((steps - 1) * arr['n']) * 1e6:.3f} us/particle/step "
              f"({best[fl]:.2f} s, {r['rebuilds']} rebuilds, {r['pairs']} candidate pairs, "
              f"KE end {r['ke_end']:.4e} J)", flush=True)
    print(f"{name}: time frictionless / with friction = {best[True] / best[False]:.3f}")
    return best


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=10_000, help="S1 steps (peers: 10000)")
    ap.add_argument("--dense-steps", type=int, default=2000, help="d1 steps (peers: 2000)")
    ap.add_argument("--quick", action="store_true", help="short runs (a smoke test)")
    ap.add_argument("--no-peers", action="store_true", help="do not run LIGGGHTS")
    ap.add_argument("--convention", default="verlet", choices=["verlet", "predictor"],
                    help="dashpot velocity: half-step (peers' convention) or predictor")
    ap.add_argument("--scenes", default="s1,d1")
    ap.add_argument("--frictionless", action="store_true", help="drop the tangential part")
    ap.add_argument("--friction-cost", action="store_true",
                    help="time with and without friction in this invocation (ratio)")
    a = ap.parse_args(argv)
    if a.quick:
        a.steps, a.dense_steps = 300, 200
    print(f"# pydpm {pydpm.__version__}; command: python benchmarks/settle.py "
          f"{' '.join(argv if argv is not None else sys.argv[1:])}")
    rows = []
    for name in a.scenes.split(","):
        steps = a.steps if name.startswith("s") else a.dense_steps
        d = _peers.make_scene(name, os.path.join(OUT, name)) if name.startswith("s") \
            else _peers.make_scene(name)
        arr = _scenes.scene_to_pydpm_arrays(_peers.load_scene(d))
        ke_at = 3000 if (name == "s1" and steps >= 3000) else None
        if a.friction_cost:
            friction_cost(name, arr, steps, a.convention)
            continue
        r = time_pydpm(arr, steps, a.convention, ke_at, a.frictionless)
        line = (f"{name}: N={arr['n']} steps={steps} pydpm {r['us']:.3f} us/particle/step "
                f"({r['seconds']:.2f} s, {r['rebuilds']} rebuilds, {r['pairs']} candidate pairs)")
        if ke_at:
            line += f"  KE(3000 steps) = {r['ke']:.6e} J"
        peer = None
        if not a.no_peers and not a.frictionless and _peers.have_liggghts():
            peer = _peers.run_liggghts(d, steps)
            ratio = r["seconds"] / peer["seconds"]
            line += (f"\n    LIGGGHTS {peer['us_per_particle_step']:.3f} us/particle/step "
                     f"({peer['seconds']:.2f} s); ratio pydpm/LIGGGHTS = {ratio:.2f}")
            if ke_at:
                pk = _peers.run_liggghts(d, 3000)
                if pk.get("ke") is not None:
                    line += (f"\n    LIGGGHTS KE(3000 steps) = {pk['ke']:.6e} J; relative "
                             f"difference {(r['ke'] - pk['ke']) / pk['ke']:+.2e}")
        print(line, flush=True)
        rows.append((name, r, peer))
    rate = two_particle_rate(20_000 if a.quick else 200_000)
    print(f"two particles: {rate:,.0f} steps per second")
    return rows


if __name__ == "__main__":
    main()
