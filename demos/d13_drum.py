"""drum: a rotating drum, monodisperse or bidisperse (radial segregation); a 10,000-bead run.

A drum of radius 3 cm with periodic ends turns at 4 rad/s (Froude number 0.05), its rate ramped
up over 0.1 s. ``--bidisperse`` fills equal volumes of 2 mm and 4 mm beads: the small ones
collect in the core of the circulating bed. Writes VTK (ParaView) and a PNG (cross-section and
small-particle fraction against distance from the bed centre).

``--particles N`` runs the large drum instead (see :func:`build_large`): N glass beads
(d = 2 mm +-5 %) in a drum of radius 15 d with periodic ends, 40 % filled, at Froude number
0.04; after filling and a quarter revolution of spin-up it times ``--revolutions`` revolutions
and prints the wall-clock and CPU time per revolution. Measured for N = 10,000 (74,745 steps
per revolution; docs/demos.md): on the quiet machine, with the engine's fast path (session 4),
4.0 min wall clock per revolution (3.7-3.9 min CPU, 0.30-0.31 us per particle-step, default
integrator); before it 5.3-6.1 min. ``--threads 2`` did not help while other jobs used the
cores.

    python demos/d13_drum.py [--smoke] [--bidisperse] [--out DIR]
    python demos/d13_drum.py --particles 10000 [--threads 2] [--revolutions 1] [--out DIR]
"""
import itertools
import math
import os
import sys
import time

if __name__ == "__main__":
    # OpenMP threads (--threads 2) that wait passively: with the default spin-waiting, on a
    # machine shared with other jobs, the threaded run was 13 times slower than the serial
    # one (docs/demos.md). Read when the OpenMP runtime loads, i.e. before pydpm is imported.
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np

import pydpm
from pydpm import geometry, io, laws
from pydpm.boundaries import collision_dt
from pydpm.distributions import UniformRadius

try:
    from demos._common import parse
except ImportError:  # run as a script from the demos folder
    from _common import parse


def build(bidisperse=False, radius=0.03, length=0.012, fill=0.4, omega=4.0, seed=4):
    r = 1e-3
    species = pydpm.SpeciesMatrix(normal=laws.LinearViscoelastic(),
                                  tangential=laws.SlidingFriction())
    small = species.add("small", density=2500.0)
    species.add("large", density=2500.0)
    pair = laws.LinearViscoelastic.from_collision(tc=5e-4, e=0.5, mass=small.mass(r)) | \
        {"mu": 0.5}
    for a, b in (("small", "small"), ("small", "large"), ("large", "large")):
        species[a, b] = pair
    sim = pydpm.Simulation(species, seed=seed, name="drum")
    if bidisperse:
        sizes, mix = {"small": r, "large": 2 * r}, {"small": 1, "large": 1}
    else:
        sizes, mix = (0.95 * r, 1.05 * r), "small"
    drum = geometry.RotatingDrum(radius, length, omega, sizes, species=mix,
                                 fractions_by="volume", fill=fill, ends="periodic", ramp=0.1,
                                 start=0.1).install(sim)
    return sim, drum


def plot(sim, drum, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    x = sim.particles.position
    sm = sim.particles.species == 0
    fig, ax = plt.subplots(1, 2, figsize=(9, 4))
    ax[0].scatter(x[sm, 0], x[sm, 1], s=2, label="small")
    ax[0].scatter(x[~sm, 0], x[~sm, 1], s=8, label="large")
    ax[0].add_patch(plt.Circle((0, 0), drum.radius, fill=False))
    ax[0].set_aspect("equal")
    ax[0].legend(fontsize=8)
    ax[0].set_title(f"t = {sim.time:.2f} s, Fr = {drum.froude():.3f}")
    dist = drum.bed_coordinates(sim)
    edges = np.linspace(0, max(dist.max(), 1e-9), 8)
    vol = sim.particles.radius ** 3
    frac = [vol[(dist >= a) & (dist < b) & sm].sum() / max(vol[(dist >= a) & (dist < b)].sum(),
                                                           1e-30)
            for a, b in itertools.pairwise(edges)]
    ax[1].plot(0.5 * (edges[1:] + edges[:-1]) * 1e3, frac, "o-")
    ax[1].set_xlabel("distance from bed centre (mm)")
    ax[1].set_ylabel("small-particle volume fraction")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def build_large(n=10000, radius_d=15.0, fill=0.4, froude=0.04, tc=5e-4, dt_ratio=20,
                skin_d=0.2, sort_every=2000, threads=0, seed=4):
    """The large drum: ``n`` glass beads (d = 2 mm +-5 %, e = 0.5, mu = 0.5) in a drum of
    radius ``radius_d`` diameters (smaller for few particles, so that the length stays >= 10 d)
    with periodic ends, its length set by ``fill`` (bulk at solid fraction 0.6), turning at Froude number ``froude`` = omega^2 R / g. 0.04 (omega = 3.6
    rad/s, T = 1.74 s for R = 3 cm) lies where Mellmann's (2001) rolling (1e-4..1e-2) and
    cascading (1e-3..1e-1) ranges meet, in the cascading one; 0.01, the top of the rolling
    range, doubles the revolution period and so the cost of a revolution.

    Parameter choices (measured, see docs/demos.md): ``tc`` = 0.5 ms keeps the pair overlaps in
    the rotating bed at about 1 % of d and below (mean 0.21 %, 99th percentile 0.87 %, largest
    1.8 %); ``dt`` = t_c/20 of the smallest bead (binary restitution within 1 % of the
    converged value, against 0.16 % at t_c/50; 2.5 times fewer steps); Verlet skin 0.2 d;
    particles sorted in space every 2000 steps (they arrive in random order). Returns
    (sim, drum)."""
    r = 1e-3
    species = pydpm.SpeciesMatrix(normal=laws.LinearViscoelastic(),
                                  tangential=laws.SlidingFriction())
    glass = species.add("glass", density=2500.0)
    species["glass", "glass"] = laws.LinearViscoelastic.from_collision(
        tc=tc, e=0.5, mass=glass.mass(r)) | {"mu": 0.5}
    # few particles: a smaller drum, so that the periodic length stays >= 10 d
    radius_d = min(radius_d, math.sqrt(n / (36.0 * fill)))
    if radius_d < 4.0:
        raise ValueError(f"n: a drum of radius >= 4 d and length >= 10 d needs n >= "
                         f"{math.ceil(576.0 * fill)}, got {n}")
    R = radius_d * 2 * r
    length = n * (4.0 / 3.0) * math.pi * r ** 3 / (0.6 * fill * math.pi * R * R)
    omega = math.sqrt(froude * 9.81 / R)
    sizes = UniformRadius(0.95 * r, 1.05 * r)
    sim = pydpm.Simulation(species, seed=seed, name="drum_large", skin=skin_d * 2 * r,
                           sort_every=sort_every, threads=threads)
    sim.dt = collision_dt(species, sizes, "glass", ratio=dt_ratio, wall_species=("glass",))
    drum = geometry.RotatingDrum(R, length, omega, sizes, "glass", count=n, ends="periodic",
                                 start=0.25, ramp=0.1, seed=seed).install(sim)
    return sim, drum


def overlap_stats(sim):
    """Pair overlaps as % of the mean diameter: (mean, 99th percentile, max)."""
    c = sim.contacts()
    ov = c["overlap"][c["j"] >= 0] / (2 * float(sim.particles.radius.mean())) * 100
    if ov.size == 0:
        return 0.0, 0.0, 0.0
    return float(ov.mean()), float(np.percentile(ov, 99)), float(ov.max())


def run_large(n, threads, revolutions, out, quiet, smoke=False, froude=0.04):
    if smoke:
        sim, drum = build_large(n, radius_d=5.0, threads=threads, froude=froude)
    else:
        sim, drum = build_large(n, threads=threads, froude=froude)
    T = 2 * math.pi / drum.omega
    sim.writers.append(io.VTK(os.path.join(out, "drum_large"), every=T / 8))
    spin_up = drum.start + drum.ramp + 0.25 * T
    sim.run(time=0.02 if smoke else spin_up, progress=not quiet)
    if not smoke and not drum.inserter.done:
        raise RuntimeError(f"the fill did not complete: {drum.inserter.report()}")
    w0, c0, s0, r0 = time.perf_counter(), time.process_time(), sim.step, sim.engine.rebuilds
    sim.run(time=0.01 if smoke else revolutions * T, progress=not quiet)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    steps = sim.step - s0
    frac = 1.0 if smoke else revolutions
    ov = overlap_stats(sim)
    res = dict(n=sim.particles.n, radius=drum.radius, length=drum.length, omega=drum.omega,
               froude=drum.froude(), dt=sim.dt, steps_per_revolution=round(T / sim.dt),
               steps_timed=steps, rebuilds=sim.engine.rebuilds - r0, threads=threads,
               wall_s_per_revolution=wall / frac, cpu_s_per_revolution=cpu / frac,
               us_per_particle_step=wall / max(steps, 1) / max(sim.particles.n, 1) * 1e6,
               load_average=os.getloadavg()[0], overlap_mean_pct_d=ov[0],
               overlap_p99_pct_d=ov[1], overlap_max_pct_d=ov[2])
    if not quiet:
        print(f"{res['n']} particles, R = {drum.radius * 100:.1f} cm, L = "
              f"{drum.length * 100:.2f} cm, omega = {drum.omega:.2f} rad/s (Fr = "
              f"{drum.froude():.3f}), dt = {sim.dt:.3g} s: {res['steps_per_revolution']} steps "
              f"per revolution, {res['rebuilds']} rebuilds in {steps} steps")
        print(f"one revolution: {res['wall_s_per_revolution'] / 60:.2f} min wall clock "
              f"({res['cpu_s_per_revolution'] / 60:.2f} min CPU; load average "
              f"{res['load_average']:.1f}), {res['us_per_particle_step']:.3f} us per "
              f"particle-step; pair overlaps mean {ov[0]:.2f} %, 99th percentile {ov[1]:.2f} %,"
              f" max {ov[2]:.2f} % of d")
    plot(sim, drum, os.path.join(out, "drum_large.png"))
    return sim, drum, res


def main(argv=None):
    argv = list(sys.argv[1:] if argv is None else argv)
    bid = "--bidisperse" in argv
    argv = [a for a in argv if a != "--bidisperse"]
    extra = {"--particles": None, "--threads": "0", "--revolutions": "1", "--froude": "0.04"}
    rest = []
    it = iter(argv)
    for a in it:
        key = a.split("=", 1)[0]
        if key in extra:
            extra[key] = a.split("=", 1)[1] if "=" in a else next(it, None)
        else:
            rest.append(a)
    args = parse("drum: rotating drum", rest)
    if extra["--particles"] is not None:
        n = int(extra["--particles"])
        if n < 1:
            raise SystemExit("--particles: must be a positive integer")
        return [run_large(n, int(extra["--threads"]), float(extra["--revolutions"]), args.out,
                          args.quiet, froude=float(extra["--froude"]))[:2]]
    if args.smoke:
        sims = []
        for b in (False, True):                  # both variants, tiny
            sim, drum = build(b, radius=0.012, length=0.009, fill=0.3)
            sim.writers.append(io.VTK(os.path.join(args.out, f"drum{'_bi' if b else ''}"),
                                      every=0.01))
            sim.run(time=0.02, progress=False)
            plot(sim, drum, os.path.join(args.out, f"drum{'_bi' if b else ''}.png"))
            sims.append((sim, drum))
        sims.append(run_large(300, 0, 1, args.out, True, smoke=True)[:2])
        return sims
    sim, drum = build(bid)
    name = "drum_bi" if bid else "drum"
    sim.writers.append(io.VTK(os.path.join(args.out, name), every=0.05))
    T = 2 * math.pi / drum.omega
    for k in range(12):
        sim.run(time=T / 4, progress=not args.quiet)
        if not args.quiet:
            print(f"t = {sim.time:5.2f} s  kinetic energy {sim.particles.kinetic_energy():.3e} J")
    plot(sim, drum, os.path.join(args.out, f"{name}.png"))
    return [(sim, drum)]


if __name__ == "__main__":
    main(sys.argv[1:])
