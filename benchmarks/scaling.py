"""Strong scaling on this machine (threads and MPI ranks) and a weak-scaling model for a cluster.

Scenes: S1 (the peers' 10,000 spheres settling in a box, benchmarks/settle.py; its first
thousands of steps are a dilute falling cloud, so candidate-list rebuilds dominate) and
S1x10, a 10^5-particle variant (ten copies of S1 side by side in a box ten times as long in
x); D1 and D1x10, the same for the peers' settled dense bed d1 (contact forces dominate,
rebuilds are rare); LE1 and LE1x10, Lees-Edwards shear cells of 10^4 and 10^5 frictional
spheres (solid fraction ~0.5, flow x, gradient y: the ranks cut along the gradient, the flow
axis is never cut). Each
configuration runs in its own process, one after the other in this invocation, so that the
ratios are measured under the same machine load:

    serial (threads=0), 2 serial, threads=1, threads=2, mpirun -n 1, mpirun -n 2

("2 serial": two serial processes at once, counted as half their time: the machine's
capacity for two copies of the serial work under the current load, i.e. the best speed-up
any 2-way split could show in that round; on this shared VM it swings between ~1.0x and
~1.95x) and prints microseconds per particle per step, the speed-up over serial, and for MPI the
ghosts per rank and the time spent exchanging. Then the communication model (below) is
checked against the measured two-rank figures and extrapolated to 10^8 particles.

    python benchmarks/scaling.py [--scenes s1,s1x10] [--steps N] [--quick] [--no-mpi]
                                 [--rebalance-compare]

--repeat K runs K interleaved rounds over the configurations; each speed-up is printed as
best-of (fastest round of each) and as the median over rounds of serial round k / round k.

For the runs in one process (serial, threads) the fastest round also prints its candidate-list
rebuilds: their count, wall seconds (share of the run) and the seconds per rebuild of each
phase (engine.rebuild_phases: prepare, detector build, pair search, pair list and history,
wall candidates, finish), and the CPU seconds of the process and of its main thread (under
load, their ratio shows how much of the work the second thread took).

--quiet-pairs K (instead of the rounds) runs K pairs of serial and threads=2, each pair
after >= 90 % idle over 3 s, and measures for each run the CPU that other processes used
meanwhile (machine busy time from /proc/stat less the run's own CPU); the median counts the
pairs where no run had more than 0.1 core of other work beside it; --wait-policies
passive,active runs the threaded configuration once under each OpenMP wait policy per pair
(and per round with --repeat). The default is pydpm's: GOMP_SPINCOUNT=5000, set when pydpm
is imported unless OMP_WAIT_POLICY or GOMP_SPINCOUNT is in the environment.

--rebalance-compare adds ``mpirun -n 2`` with the cut fixed at its first position (no dynamic
re-balancing), to measure what moving the cut buys where the particles drift (S1 settles).

Writes benchmarks/out/scaling.json and benchmarks/out/scaling.png.

Communication model (weak scaling). A rank owning a cubic subdomain of N_r particles at
volume fraction phi and diameter d has side l = (N_r pi d^3 / (6 phi))^(1/3); its ghost layer
of width b = 2 r_max + skin holds N_g = N_r ((1 + 2b/l)^3 - 1) particles (slab cuts: only the
faces that are cut). Per step it sends and receives N_g x 15 doubles (position, velocity,
angular velocity and the two dashpot velocity estimates) = 120 N_g bytes, in one message
per neighbour (26 in 3D; up to 8 ranks the two step flags ride on it, beyond they take one
16-byte all-reduce). Rebuild exchanges (every ~10 steps: migrants and re-sent ghosts as
packed rows) are not in the model; the benchmark measures them per phase. With a per-particle compute cost
c (s), latency L (s) and bandwidth B (bytes/s), the time per step is

    t = c (N_r + N_g) + 26 L + 120 N_g / B + L log2(K)

(ghosts cost force evaluations too, pairs of two ghosts are skipped: the (N_r + N_g) term is
an upper bound). Efficiency = c N_r / t. On two ranks of this machine the measured ghost
count and exchange time fix the model's numbers for shared memory; for a cluster we take
L = 2 us and B = 10 GB/s (a common InfiniBand figure).
"""
import argparse
import json
import os
import shutil
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.dirname(HERE))
OUT = os.path.join(HERE, "out")


def scene_arrays(name):
    import _peers
    import _scenes
    base = name.split("x")[0]
    if base not in ("s1", "d1") or name not in ("s1", "d1", "s1x10", "d1x10"):
        raise SystemExit(f"unknown scene {name} (s1, d1, s1x10, d1x10)")
    # the base scene's arrays are cached (generating S1 takes a minute; every configuration
    # runs in its own process)
    cache = os.path.join(OUT, "scenes", f"{base}_arrays.npz")
    arr = None
    if os.path.exists(cache):
        with np.load(cache, allow_pickle=False) as f:
            arr = {k: (f[k] if f[k].ndim else f[k][()]) for k in f.files}
    if arr is None:
        d = _peers.make_scene("s1", os.path.join(OUT, "scenes", "s1")) if base == "s1" \
            else _peers.make_scene("d1")
        arr = _scenes.scene_to_pydpm_arrays(_peers.load_scene(d))
        os.makedirs(os.path.dirname(cache), exist_ok=True)
        np.savez(cache, **{k: np.asarray(v) for k, v in arr.items()})
    if name == base:
        return arr
    L = arr["box_hi"][0] - arr["box_lo"][0]
    k = np.arange(10)
    x = np.concatenate([arr["positions"] + [i * L, 0, 0] for i in k])
    arr = dict(arr)
    arr["positions"] = x
    arr["velocities"] = np.tile(arr["velocities"], (10, 1))
    arr["radii"] = np.tile(arr["radii"], 10)
    arr["n"] = len(x)
    hi = np.array(arr["box_hi"], float)
    hi[0] = arr["box_lo"][0] + 10 * L
    arr["box_hi"] = hi
    pts, nrm = _scenes.box_walls(arr["box_lo"], hi)
    arr["wall_points"], arr["wall_normals"] = pts, nrm
    return arr


def shear_scene(name, threads, comm):
    """LE1 (cells 14 x 14 x 13 of a jittered FCC lattice: 10,192 spheres) or LE1x10 (30 x 30 x
    28: 100,800): tests/mpi/driver.py's shear cell, larger."""
    import pydpm
    from pydpm import laws
    cells = {"le1": (14, 14, 13), "le1x10": (30, 30, 28)}[name]
    R, U = 0.5e-3, 1.0
    sp = pydpm.SpeciesMatrix(normal=laws.LinearViscoelastic(), tangential=laws.SlidingFriction())
    g = sp.add("g", density=2000.0)
    sp["g", "g"] = laws.LinearViscoelastic.from_collision(tc=2e-4, e=0.7, mass=g.mass(R)) \
        | {"mu": 0.4}
    a = 2.9 * R
    L = a * np.asarray(cells, float)
    sim = pydpm.Simulation(sp, gravity=(0, 0, 0), domain=(np.zeros(3), L),
                           periodic=(True, True, True), threads=threads, comm=comm,
                           sort_every=1000)
    sim.set_lees_edwards(U / L[1], flow_axis=0, gradient_axis=1)
    rng = np.random.default_rng(7)
    base = np.array([(0, 0, 0), (.5, .5, 0), (.5, 0, .5), (0, .5, .5)])
    c = np.stack(np.meshgrid(*[np.arange(k) for k in cells], indexing="ij"),
                 -1).reshape(-1, 1, 3)
    x = ((c + base[None]) * a).reshape(-1, 3) + 0.02 * a
    x += rng.uniform(-0.01 * a, 0.01 * a, x.shape)
    v = rng.normal(0, 0.2 * U, x.shape)
    v[:, 0] += U / L[1] * (x[:, 1] - L[1] / 2)
    sim.particles.add_many(x, rng.uniform(0.85 * R, R, len(x)), velocity=v, species="g")
    return sim


def worker(a):
    """One configuration (run as its own process, under mpirun for the MPI ones)."""
    sim, n = build(a)
    return _timed(a, sim, n)


def build(a):
    """The simulation of scene a.scene with a.threads threads (a.mpi: on the MPI ranks),
    and its particle count."""
    import pydpm
    from pydpm import laws
    comm = None if a.mpi else False
    if a.scene.startswith("le"):
        sim = shear_scene(a.scene, a.threads, comm)
        sim.engine.predict = False
        return sim, sim.particles.n
    arr = scene_arrays(a.scene)
    species = pydpm.SpeciesMatrix(normal=laws.LinearViscoelastic(),
                                  tangential=laws.SlidingFriction())
    species.add("bead", density=arr["density"])
    species["bead", "bead"] = {"stiffness": arr["kn"], "dissipation": arr["gn"], "mu": arr["mu"],
                               "tangential_stiffness": arr["kt"], "tangential_dissipation": 0.0}
    # --sort-order (passed to the worker processes through the environment)
    order = os.environ.get("PYDPM_SCALING_SORT_ORDER", "zyx")
    sim = pydpm.Simulation(species, gravity=arr["gravity"], dt=arr["dt"],
                           domain=(arr["box_lo"], arr["box_hi"]), skin=arr["skin"],
                           max_overlap=0.9, sort_every=1000, threads=a.threads, comm=comm,
                           sort_order=order)
    sim.engine.predict = False
    for p, nrm in zip(arr["wall_points"], arr["wall_normals"]):
        sim.add_wall(pydpm.InfinitePlane(nrm, p, species="bead"))
    sim.particles.add_many(arr["positions"], arr["radii"], velocity=arr["velocities"],
                           species="bead")
    return sim, int(arr["n"])


def ab_rounds(scene, steps, rounds, threads=2):
    """Serial and threads=k in one process, alternating blocks of `steps` steps on the same
    simulation (engine.set_threads between blocks; the order flips every round), so that a
    change of the machine's speed hits both sides of a round alike. Per round the ratio
    serial time / threaded time of its two blocks; the median over the rounds, and the
    ratio of the fastest blocks. Wall time (time.perf_counter)."""
    a = argparse.Namespace(scene=scene, threads=0, mpi=False)
    sim, n = build(a)
    sim.run(steps=2, progress=False)
    ratios, ser, thr = [], [], []
    for k in range(rounds):
        t = {}
        for th in ((0, threads) if k % 2 == 0 else (threads, 0)):
            sim.engine.set_threads(th)
            t0 = time.perf_counter()
            sim.run(steps=steps, progress=False)
            t[th] = time.perf_counter() - t0
        ser.append(t[0])
        thr.append(t[threads])
        ratios.append(t[0] / t[threads])
    import pydpm
    print(f"{scene:6s} N={n:6d} A/B in one process, {rounds} rounds of {steps} steps, serial "
          f"vs threads={threads} (OpenMP waiting: "
          f"{', '.join(f'{k}={v}' for k, v in pydpm.OPENMP_WAIT.items()) or 'libgomp default'}):"
          f" serial {min(ser):.3f}-{max(ser):.3f} s, threaded {min(thr):.3f}-{max(thr):.3f} s "
          f"per block; ratio per round {'/'.join(f'{x:.2f}' for x in ratios)}; median "
          f"{np.median(ratios):.2f}x, fastest blocks {min(ser) / min(thr):.2f}x", flush=True)
    return ratios


def _capacity_report(kind, scene, n, steps, ser, par, pair):
    """Per round: speed-up s = serial / parallel, the machine's capacity c = 2 serial / pair
    (two independent serial copies at once: the best any 2-way split could do in that round)
    and their ratio s / c; medians over the rounds."""
    s = [a / b for a, b in zip(ser, par)]
    c = [2 * a / b for a, b in zip(ser, pair)]
    e = [x / y for x, y in zip(s, c)]
    print(f"{scene:6s} N={n:6d} {kind}, {len(ser)} rounds of {steps} steps: speed-up median "
          f"{np.median(s):.2f}x (rounds {' '.join(f'{x:.2f}' for x in s)}); 2-copy capacity "
          f"median {np.median(c):.2f}x (rounds {' '.join(f'{x:.2f}' for x in c)}); speed-up / "
          f"capacity median {np.median(e):.2f} (rounds {' '.join(f'{x:.2f}' for x in e)}); "
          f"serial {1e3 * min(ser) / steps:.3f} ms/step at best", flush=True)
    return dict(scene=scene, kind=kind, steps=steps, speedup=s, capacity=c, ratio=e)


def ab_capacity(scene, steps, rounds, threads=2):
    """Threads against the machine's capacity, in one process. Two identical copies A, B of
    the scene; each round runs, in an order that rotates: both serial one after the other
    (the serial time per copy), both with `threads` threads one after the other (the
    threaded time per copy), and both serial at the same time on two Python threads (the
    engine releases the GIL in its compiled blocks: the time two serial copies take side by
    side). A and B run the same steps, so their work stays alike. Wall time."""
    import threading
    a = argparse.Namespace(scene=scene, threads=0, mpi=False)
    sims = [build(a)[0], build(a)[0]]
    n = sims[0].particles.n
    for sim in sims:
        sim.run(steps=2, progress=False)

    def one_by_one(th):
        for sim in sims:
            sim.engine.set_threads(th)
            sim.run(steps=1, progress=False)          # the mode's set-up, not timed
        t0 = time.perf_counter()
        for sim in sims:
            sim.run(steps=steps, progress=False)
        return (time.perf_counter() - t0) / 2

    def side_by_side():
        for sim in sims:
            sim.engine.set_threads(0)
            sim.run(steps=1, progress=False)
        go = threading.Barrier(3)

        def work(sim):
            go.wait()
            sim.run(steps=steps, progress=False)
        ts = [threading.Thread(target=work, args=(sim,)) for sim in sims]
        for t in ts:
            t.start()
        go.wait()
        t0 = time.perf_counter()
        for t in ts:
            t.join()
        return time.perf_counter() - t0

    ser, par, pair = [], [], []
    kinds = ("serial", "threads", "pair")
    for k in range(rounds):
        got = {}
        for kind in kinds[k % 3:] + kinds[:k % 3]:
            got[kind] = one_by_one(0) if kind == "serial" else (
                one_by_one(threads) if kind == "threads" else side_by_side())
        ser.append(got["serial"])
        par.append(got["threads"])
        pair.append(got["pair"])
    return _capacity_report(f"threads={threads} in one process", scene, n, steps, ser, par,
                            pair)


def ab_ranks_worker(scene, steps, rounds):
    """Under ``mpirun -n 2``: serial, 2 ranks and two serial copies side by side in one
    invocation, blocks of `steps` steps in an order that rotates every round. Every rank
    holds its part of the MPI simulation and a serial copy of the whole scene. Serial block:
    rank 0 runs its copy while rank 1 sleeps (polling a non-blocking barrier every 50 us, so
    its core stays idle as in a serial run); pair block: both ranks run their copies at
    once (the machine's 2-copy capacity in that round). A change of the machine's speed hits
    all blocks of a round alike. Wall time (time.perf_counter)."""
    sim, n = build(argparse.Namespace(scene=scene, threads=0, mpi=True))
    comm = sim.parallel.comm
    rank = sim.parallel.rank
    # every rank holds a serial copy: rank 0's runs alone (serial blocks); both run at once
    # in the pair blocks (the machine's capacity for two serial copies in that round)
    ser = build(argparse.Namespace(scene=scene, threads=0, mpi=False))[0]
    sim.run(steps=2, progress=False)
    ser.run(steps=2, progress=False)

    def idle_barrier():
        req = comm.Ibarrier()
        while not req.Test():
            time.sleep(50e-6)

    ts, tp, tq = [], [], []
    kinds = ("serial", "ranks", "pair")
    for k in range(rounds):
        t = {}
        for mode in kinds[k % 3:] + kinds[:k % 3]:
            idle_barrier()
            t0 = time.perf_counter()
            if mode == "ranks":
                sim.run(steps=steps, progress=False)
                comm.Barrier()
            elif mode == "pair":
                # the two serial copies side by side; the block ends when both are done
                ser.run(steps=steps, progress=False)
                idle_barrier()
            elif rank == 0:
                ser.run(steps=steps, progress=False)
            t[mode] = time.perf_counter() - t0
            idle_barrier()
        if rank == 0:
            ts.append(t["serial"])
            tp.append(t["ranks"])
            tq.append(t["pair"])
    if rank == 0:
        return _capacity_report("2 ranks under mpirun -n 2", scene, n, steps, ts, tp, tq)
    return None


def _timed(a, sim, n):
    if sim.parallel is not None and a.rebalance is not None:
        sim.parallel.rebalance_tolerance = a.rebalance
    sim.run(steps=2, progress=False)
    par = sim.parallel
    if par is not None:
        par.comm.Barrier()
        ex0, rf0 = par.exchange_seconds, par.refresh_seconds
        ph0 = dict(par.phase)
        pc0 = dict(par.phase_cpu)
        fx0, fu0 = par.fast_exchanges, par.full_exchanges
    sim.engine.rebuild_phases = None
    rb0 = sim.engine.rebuilds
    t0 = time.perf_counter()
    c0 = time.process_time()
    m0 = time.thread_time()
    sim.run(steps=a.steps, progress=False)
    if par is not None:
        par.comm.Barrier()
    el = time.perf_counter() - t0
    cpu = time.process_time() - c0
    main_cpu = time.thread_time() - m0
    phases = dict(sim.engine.rebuild_phases or {})
    if par is not None:
        cpu = par.allreduce(cpu, "max")
    res = dict(scene=a.scene, n=n, steps=a.steps, threads=a.threads,
               ranks=par.size if par is not None else 1, mpi=bool(a.mpi), seconds=el,
               cpu_seconds=cpu,
               us=el / (a.steps * n) * 1e6, ke=sim.energies()["kinetic"],
               main_cpu_seconds=main_cpu, rebuilds=sim.engine.rebuilds - rb0,
               rebuild_seconds=sum(phases.values()), rebuild_phases=phases)
    if par is not None:
        g = par.allreduce(float(par.nghost))
        res.update(ghosts_per_rank=g / par.size,
                   exchange_seconds=par.allreduce(par.exchange_seconds - ex0, "max"),
                   refresh_seconds=par.allreduce(par.refresh_seconds - rf0, "max"),
                   band=par.band(), dims=list(par.decomp.dims),
                   fast_exchanges=par.fast_exchanges - fx0,
                   full_exchanges=par.full_exchanges - fu0,
                   rebalances=par.rebalances, imbalance=par.imbalance(),
                   migrated_per_exchange=par.allreduce(float(par.migrated)) /
                   max(par.fast_exchanges, 1))
        names = sorted(par.phase)
        vals = np.array([par.phase[k] - ph0.get(k, 0.0) for k in names])
        res["phases_max"] = dict(zip(names, par.allreduce(vals, "max").tolist()))
        res["phases_rank0"] = dict(zip(names, vals.tolist()))
        cpu = np.array([par.phase_cpu.get(k, 0.0) - pc0.get(k, 0.0) for k in names])
        res["phases_cpu_max"] = dict(zip(names, par.allreduce(cpu, "max").tolist()))
        if par.rank != 0:
            return
    print("RESULT " + json.dumps(res), flush=True)


def launch(scene, steps, threads=0, ranks=None, rebalance=None, pair=False, policy=None):
    """One configuration in its own process (under mpirun for ranks); pair=True runs two
    serial processes at the same time (the machine's capacity for two independent copies
    of the serial work: 2 x serial time / their time is the best any 2-way split of this
    work could do under the current load) and returns the slower one."""
    cmd = [sys.executable, os.path.abspath(__file__), "--worker", "--scene", scene,
           "--steps", str(steps), "--threads", str(threads)]
    if rebalance is not None:
        cmd += ["--rebalance", str(rebalance)]
    env = dict(os.environ)
    env["OMP_NUM_THREADS"] = str(max(threads, 1))
    # OpenMP waiting: pydpm's default (GOMP_SPINCOUNT=5000, set on import unless the
    # environment has a policy) or policy: "passive"/"active" (OMP_WAIT_POLICY) or "spin=N"
    # (GOMP_SPINCOUNT=N)
    if policy is not None and policy != "default":
        env.pop("OMP_WAIT_POLICY", None)
        env.pop("GOMP_SPINCOUNT", None)
        if policy.startswith("spin="):
            env["GOMP_SPINCOUNT"] = policy[5:]
        else:
            env["OMP_WAIT_POLICY"] = policy
    # NumPy's OpenBLAS threads spin after a BLAS call and take CPU from the engine's threads
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    if pair:
        ps = [subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True) for _ in range(2)]
        outs = [p.communicate() for p in ps]
        res = []
        for (out, err), p in zip(outs, ps):
            got = [json.loads(ln[7:]) for ln in out.splitlines() if ln.startswith("RESULT ")]
            if not got:
                raise RuntimeError(f"{' '.join(cmd)} failed:\n{out[-2000:]}\n{err[-2000:]}")
            res.append(got[0])
        r = max(res, key=lambda x: x["seconds"])
        # two copies of the serial work in this time: per copy, half of it
        r = dict(r, seconds=r["seconds"] / 2, cpu_seconds=r["cpu_seconds"] / 2,
                 us=r["us"] / 2)
        return r
    if ranks is not None:
        cmd = ["mpirun", "--oversubscribe", "--bind-to", "none", "-n", str(ranks)] + cmd + \
            ["--mpi"]
        env.setdefault("OMPI_ALLOW_RUN_AS_ROOT", "1")
        env.setdefault("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
    r = subprocess.run(cmd, env=env, capture_output=True, text=True)
    for line in r.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[7:])
    raise RuntimeError(f"{' '.join(cmd)} failed:\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}")


def _cpu_stat():
    """(busy, total) jiffies of the whole machine (/proc/stat)."""
    with open("/proc/stat") as f:
        v = [int(x) for x in f.readline().split()[1:]]
    return sum(v) - v[3] - v[4], sum(v)


def _wait_quiet(secs=3.0, limit=900.0, idle=0.9):
    """Wait until the machine was >= idle idle over `secs` seconds (at most `limit` seconds).
    Returns the seconds waited, or None on time-out."""
    t0 = time.time()
    while time.time() - t0 < limit:
        b0, s0 = _cpu_stat()
        time.sleep(secs)
        b1, s1 = _cpu_stat()
        if 1.0 - (b1 - b0) / max(s1 - s0, 1) >= idle:
            return time.time() - t0
    return None


def _measured(scene, steps, **kw):
    """launch() plus the CPU that other processes used meanwhile, in cores (the machine's busy
    time less this run's own CPU, per second of the run)."""
    hz = os.sysconf("SC_CLK_TCK")
    b0, _ = _cpu_stat()
    ru0 = os.times()
    t0 = time.perf_counter()
    r = launch(scene, steps, **kw)
    el = time.perf_counter() - t0
    b1, _ = _cpu_stat()
    ru1 = os.times()
    own = (ru1.children_user - ru0.children_user) + (ru1.children_system - ru0.children_system)
    r["foreign_cores"] = max(0.0, ((b1 - b0) / hz - own) / el)
    return r


def quiet_pairs(scene, steps, pairs, threads=2, max_foreign=0.1, policies=("default",)):
    """`pairs` A/B pairs (serial, then threads=k under each OpenMP wait policy), each pair
    started after a quiet spell; per run the CPU other processes used meanwhile (cores).
    Prints every pair's ratios and their medians over the pairs where no run shared the
    machine with more than max_foreign cores of other work."""
    print(f"# quiet pairs: {scene}, {steps} steps, serial vs threads={threads} "
          f"(OpenMP waiting: {', '.join(policies)})", flush=True)
    kept = {p: [] for p in policies}
    for k in range(pairs):
        w = _wait_quiet()
        if w is None:
            print("#   no quiet spell within 15 min: stop", flush=True)
            break
        ser = _measured(scene, steps, threads=0)
        thr = {}
        for pol in policies:
            thr[pol] = _measured(scene, steps, threads=threads, policy=pol)
        clean = max([ser["foreign_cores"]] + [t["foreign_cores"] for t in thr.values()]) \
            <= max_foreign
        parts = []
        for pol, t in thr.items():
            ratio = ser["seconds"] / t["seconds"]
            if clean:
                kept[pol].append(ratio)
            parts.append(f"{pol} {t['seconds']:.3f} s ({ratio:.2f}x; other work "
                         f"{t['foreign_cores']:.2f} cores; rebuilds {t.get('rebuild_seconds', 0):.3f} s)")
        print(f"  pair {k + 1} at {time.strftime('%H:%M:%S', time.gmtime())} (waited {w:.0f} s, "
              f"load {os.getloadavg()[0]:.2f}): serial {ser['seconds']:.3f} s (other work "
              f"{ser['foreign_cores']:.2f} cores; rebuilds {ser.get('rebuild_seconds', 0):.3f} s)"
              f", threads={threads}: " + ", ".join(parts) +
              ("" if clean else " (shared: not counted)"), flush=True)
    for pol, v in kept.items():
        if v:
            print(f"# {scene}: threads={threads} ({pol}) / serial over {len(v)} clean pairs: "
                  f"{'/'.join(f'{x:.2f}' for x in v)}, median {np.median(v):.2f}", flush=True)
    return kept


def model(n_rank, band, d, phi, c, L, B, K, faces=6):
    l = (n_rank * np.pi * d ** 3 / (6 * phi)) ** (1 / 3)
    if faces == 6:
        ng = n_rank * ((1 + 2 * band / l) ** 3 - 1)
    else:
        ng = n_rank * faces * band / l
    t = c * (n_rank + ng) + 26 * L + 120 * ng / B + L * np.log2(max(K, 2))
    return ng, t, c * n_rank / t


def _paired_mode(a, argv):
    """--ab-ranks, --ab-capacity, --ab: one paired measurement per scene, with the command and
    the load average before and after."""
    print(f"# command: python benchmarks/scaling.py {' '.join(argv or sys.argv[1:])}")
    print(f"# load average before: {os.getloadavg()}")
    env = dict(os.environ, OMP_NUM_THREADS="1")
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    env.setdefault("OMPI_ALLOW_RUN_AS_ROOT", "1")
    env.setdefault("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
    for scene in a.scenes.split(","):
        steps = a.steps or (250 if scene in ("s1", "d1", "le1") else 100)
        if a.ab_ranks:
            subprocess.run(["mpirun", "--oversubscribe", "--bind-to", "none", "-n", "2",
                            sys.executable, os.path.abspath(__file__), "--ab-ranks-worker",
                            "--scene", scene, "--steps", str(steps), "--ab-ranks",
                            str(a.ab_ranks)], env=env, check=True)
        elif a.ab_capacity:
            ab_capacity(scene, steps, a.ab_capacity)
        else:
            ab_rounds(scene, steps, a.ab)
    print(f"# load average after: {os.getloadavg()}")
    return None


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--mpi", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--scene", default="s1")
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--rebalance", type=float, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--rebalance-compare", action="store_true",
                    help="also mpirun -n 2 with the cut fixed (no dynamic re-balancing)")
    ap.add_argument("--scenes", default="s1,s1x10,d1,d1x10")
    ap.add_argument("--steps", type=int, default=None, help="steps (default 2000 for S1, "
                                                           "400 for S1x10)")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--no-mpi", action="store_true")
    ap.add_argument("--repeat", type=int, default=1, help="rounds over the configurations "
                    "(interleaved); each configuration keeps its fastest")
    ap.add_argument("--quiet-pairs", type=int, default=0, metavar="K",
                    help="instead: K pairs (serial, threads=2), each after a quiet spell, with "
                         "the CPU other processes used during each run")
    ap.add_argument("--ab", type=int, default=0, metavar="K",
                    help="instead: K rounds of serial and threads=2 blocks alternating in one "
                         "process (--steps per block; default 100, 250 for S1/D1/LE1)")
    ap.add_argument("--ab-ranks", type=int, default=0, metavar="K",
                    help="instead: K rounds of serial, 2-rank and two serial copies side by side "
                         "in one mpirun -n 2 invocation (--steps per block; default as --ab)")
    ap.add_argument("--ab-ranks-worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--ab-capacity", type=int, default=0, metavar="K",
                    help="instead: K rounds of serial, threads=2 and two serial copies side "
                         "by side in one process (the machine's 2-copy capacity in each "
                         "round); with --ab-ranks the 2-rank worker does the same")
    ap.add_argument("--sort-order", default="zyx", choices=("zyx", "longest"),
                    help="Simulation(sort_order=...) of the S1/D1 scenes (default zyx)")
    ap.add_argument("--wait-policies", default="default",
                    help="OpenMP waiting of the threaded runs (comma-separated: default = "
                         "pydpm's GOMP_SPINCOUNT=5000, passive, active, spin=N); with "
                         "--repeat, threads=2 runs once per policy in each round")
    a = ap.parse_args(argv)
    if a.sort_order != "zyx":
        os.environ["PYDPM_SCALING_SORT_ORDER"] = a.sort_order
    if a.worker:
        a.steps = a.steps or 200
        return worker(a)
    if a.ab_ranks_worker:
        return ab_ranks_worker(a.scene, a.steps, a.ab_ranks)
    if a.ab_ranks or a.ab_capacity or a.ab:
        return _paired_mode(a, argv)
    if a.quiet_pairs:
        for scene in a.scenes.split(","):
            steps = a.steps or (2000 if scene in ("s1", "d1", "le1") else 400)
            quiet_pairs(scene, steps, a.quiet_pairs, policies=tuple(a.wait_policies.split(",")))
        return None
    have_mpi = shutil.which("mpirun") is not None and not a.no_mpi
    print(f"# command: python benchmarks/scaling.py {' '.join(argv or sys.argv[1:])}")
    print(f"# load average before: {os.getloadavg()}")
    rows = []
    for scene in a.scenes.split(","):
        steps = a.steps or (2000 if scene in ("s1", "d1", "le1") else 400)
        if a.quick:
            steps = max(steps // 10, 20)
        confs = [("serial", dict(threads=0)), ("2 serial", dict(pair=True)),
                 ("threads=1", dict(threads=1)), ("threads=2", dict(threads=2))]
        confs += [(f"threads=2 {pol}", dict(threads=2, policy=pol))
                  for pol in a.wait_policies.split(",") if pol != "default"]
        if have_mpi:
            confs += [("ranks=1", dict(ranks=1)), ("ranks=2", dict(ranks=2))]
            if a.rebalance_compare:
                confs += [("ranks=2 fixed cut", {"ranks": 2, "rebalance": 0.0})]
        # rounds over the configurations (interleaved, so that a change of the machine's load
        # hits all of them); each keeps its fastest round
        runs = {label: [] for label, _ in confs}
        for rep in range(a.repeat):
            for label, kw in confs:
                r = launch(scene, steps, **kw)
                r["label"] = label
                runs[label].append(r)
        best = {}
        for label, rs in runs.items():
            best[label] = dict(min(rs, key=lambda x: x["seconds"]))
            best[label]["rounds"] = [x["seconds"] for x in rs]
        base = best["serial"]["seconds"]
        base_cpu = best["serial"]["cpu_seconds"]
        for label, kw in confs:
            r = best[label]
            r["speedup"] = base / r["seconds"]
            r["cpu_speedup"] = base_cpu / r["cpu_seconds"]
            # the rounds are interleaved: serial round k / this round k, median over rounds
            r["round_speedups"] = [a / b for a, b in zip(best["serial"]["rounds"],
                                                          r["rounds"])]
            r["median_speedup"] = float(np.median(r["round_speedups"]))
            rows.append(r)
            extra = ""
            if "ghosts_per_rank" in r:
                extra = (f"  ghosts/rank {r['ghosts_per_rank']:.0f}, exchanges "
                         f"{r['exchange_seconds']:.2f} s, ghost refresh "
                         f"{r['refresh_seconds']:.2f} s, cells {r['dims']}, "
                         f"{r.get('rebalances', 0)} re-balancings, imbalance at the end "
                         f"{r.get('imbalance', 0.0):.0%}")
            rounds = "/".join(f"{x:.2f}" for x in r["rounds"])
            print(f"{scene:6s} N={r['n']:6d} {label:10s} {r['us']:.3f} us/particle/step "
                  f"({r['seconds']:.2f} s; rounds {rounds})  speed-up {r['speedup']:.2f} "
                  f"(best of each; per round "
                  f"{'/'.join(f'{x:.2f}' for x in r['round_speedups'])}, median "
                  f"{r['median_speedup']:.2f})  "
                  f"CPU-time speed-up {r['cpu_speedup']:.2f}{extra}", flush=True)
            if r.get("rebuilds") and not r.get("mpi") and label != "2 serial":
                ph = r["rebuild_phases"]
                print(f"    {r['rebuilds']} rebuilds, {r['rebuild_seconds']:.3f} s "
                      f"({r['rebuild_seconds'] / r['seconds']:.0%} of the run; per rebuild ms: "
                      + ", ".join(f"{k} {v / r['rebuilds'] * 1e3:.2f}" for k, v in ph.items())
                      + f"); CPU {r['cpu_seconds']:.2f} s, of it the main thread "
                      f"{r['main_cpu_seconds']:.2f} s", flush=True)
            if label != "serial" and "2 serial" in best and label != "2 serial":
                # this configuration's speed-up over what two serial copies reached in the
                # same round (the machine's capacity then): the share of it the split keeps
                cap = [a / b for a, b in zip(r["round_speedups"],
                                             best["2 serial"]["round_speedups"])]
                r["of_capacity"] = cap
                print(f"    of the round's 2-serial capacity: "
                      f"{'/'.join(f'{x:.2f}' for x in cap)}", flush=True)
            if "phases_max" in r:
                ph = r["phases_max"]
                pc = r["phases_cpu_max"]
                tot = r["seconds"] / r["steps"] * 1e3
                print("    per step (ms, wall max over ranks / CPU): " + ", ".join(
                    f"{k} {ph[k] / r['steps'] * 1e3:.3f}/{pc.get(k, 0) / r['steps'] * 1e3:.3f}"
                    for k in sorted(ph, key=lambda k: -ph[k]) if ph[k] > 0) +
                    f"; total {tot:.3f}; exchanges {r['fast_exchanges']} incremental + "
                    f"{r['full_exchanges']} full, {r['migrated_per_exchange']:.1f} migrants "
                    f"per exchange", flush=True)
    print(f"# load average after: {os.getloadavg()}")
    # model check against the measured 2-rank runs, then 10^8 particles on a cluster
    lines = []
    for r in rows:
        if r["label"] != "ranks=2":
            continue
        ser = next(x for x in rows if x["scene"] == r["scene"] and x["label"] == "serial")
        c = ser["seconds"] / (ser["steps"] * ser["n"])
        n_rank = r["n"] / 2
        lines.append(f"{r['scene']}: measured ghosts/rank {r['ghosts_per_rank']:.0f}; "
                     f"per-step time {r['seconds'] / r['steps'] * 1e3:.2f} ms, of which "
                     f"exchanges (rebuilds) {r['exchange_seconds'] / r['steps'] * 1e3:.2f} ms "
                     f"and ghost refresh {r['refresh_seconds'] / r['steps'] * 1e3:.3f} ms; "
                     f"compute-only estimate c(N_r + N_g) = "
                     f"{c * (n_rank + r['ghosts_per_rank']) * 1e3:.2f} ms")
        if "phases_max" in r:
            ph, pc, st = r["phases_max"], r["phases_cpu_max"], r["steps"]
            cc = ser["cpu_seconds"] / (ser["steps"] * ser["n"])
            wait = sum(ph.get(k, 0.0) for k in ("refresh_sync", "block_start", "block_end",
                                                 "x_allgather", "x_migrate_comm",
                                                 "x_ghost_comm"))
            work = sum(pc.get(k, 0.0) for k in ("half_step", "finish_step", "x_rebuild",
                                                 "x_classify_pack", "x_place",
                                                 "x_ghost_select", "x_history"))
            lines.append(
                f"{r['scene']}: model check (per step): predicted c(N_r + N_g) = "
                f"{c * (n_rank + r['ghosts_per_rank']) * 1e3:.2f} ms wall / "
                f"{cc * (n_rank + r['ghosts_per_rank']) * 1e3:.2f} ms CPU (c from the serial "
                f"run) + ghost traffic {120 * r['ghosts_per_rank'] / 1e6:.3f} MB; measured "
                f"{r['seconds'] / st * 1e3:.2f} ms wall, of which {wait / st * 1e3:.2f} ms "
                f"waiting in collectives; the ranks' own work (CPU, slowest rank) "
                f"{work / st * 1e3:.2f} ms, exchange overhead without the local rebuild "
                f"{sum(pc.get(k, 0.0) for k in ('x_classify_pack', 'x_place', 'x_ghost_select', 'x_history')) / max(r['fast_exchanges'], 1) * 1e3:.2f}"
                f" ms CPU per exchange ({r['fast_exchanges']} exchanges); serial CPU per step "
                f"/ the slowest rank's work = "
                f"{ser['cpu_seconds'] / ser['steps'] / max(work / st, 1e-12):.2f}x (the "
                f"speed-up if waiting cost nothing)")
    d, phi, band = 1.0, 0.6, 1.1     # lengths in diameters: skin 0.1 d, monodisperse
    c = 0.3e-6
    for n_rank in (1e4, 1e5, 1e6):
        K = 1e8 / n_rank
        ng, t, eff = model(n_rank, band, d, phi, c, 2e-6, 10e9, K)
        lines.append(f"model, 10^8 particles on {K:,.0f} ranks of {n_rank:,.0f}: ghosts "
                     f"{ng:,.0f}/rank ({ng / n_rank:.0%}), {120 * ng / 1e6:.2f} MB/step/rank, "
                     f"step {t * 1e3:.2f} ms, parallel efficiency {eff:.0%}")
    # Lees-Edwards: the flow axis is never cut, so a rank's cell is a rod spanning the box
    # along the flow (side L of a cubic box of 10^8 particles) with a square l x l section
    # (l = L / sqrt(K)); its ghost layer covers the four long faces
    Lbox = (1e8 * np.pi * d ** 3 / (6 * phi)) ** (1 / 3)
    for K in (100, 1000, 10000):
        n_rank = 1e8 / K
        l = Lbox / np.sqrt(K)
        ng = n_rank * ((1 + 2 * band / l) ** 2 - 1)
        t = c * (n_rank + ng) + 8 * 2e-6 + 120 * ng / 10e9 + 2e-6 * np.log2(K)
        lines.append(f"model, Lees-Edwards, 10^8 particles on {K:,} ranks (flow axis uncut: "
                     f"rods {Lbox:.0f} d long, section {l:.1f} d): ghosts {ng:,.0f}/rank "
                     f"({ng / n_rank:.0%}), parallel efficiency {c * n_rank / t:.0%}")
    for ln in lines:
        print(ln)
    os.makedirs(OUT, exist_ok=True)
    with open(os.path.join(OUT, "scaling.json"), "w") as f:
        json.dump(dict(rows=rows, model=lines), f, indent=1)
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(figsize=(7, 4))
        scenes = sorted({r["scene"] for r in rows})
        w = 0.8 / len(scenes)
        labels = [lab for lab, _ in confs]
        for k, s in enumerate(scenes):
            sp = [next((r["speedup"] for r in rows if r["scene"] == s and r["label"] == lab),
                       0) for lab in labels]
            ax.bar(np.arange(len(labels)) + k * w, sp, w, label=s)
        ax.axhline(1.7, ls="--", c="k", lw=0.8, label="target 1.7x")
        ax.set_xticks(np.arange(len(labels)) + 0.4 - w / 2, labels)
        ax.set_ylabel("speed-up over serial (same invocation)")
        ax.set_title("pydpm strong scaling on this 2-core machine")
        ax.legend()
        fig.tight_layout()
        fig.savefig(os.path.join(OUT, "scaling.png"), dpi=120)
    except ImportError:  # pragma: no cover
        pass
    return rows


if __name__ == "__main__":
    main()
