"""The ``pydpm`` command: run, restart with --set, info, demo, convert."""
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import pydpm
from pydpm import io, laws
from pydpm.cli import CLIError, main, parse_settings, parse_value
from pydpm.io.restart import Restart, load_restart

ROOT = Path(__file__).resolve().parent.parent


def small_sim(out, n=20):
    sp = pydpm.SpeciesMatrix(normal=laws.LinearViscoelastic(), tangential=laws.SlidingFriction())
    g = sp.add("glass", density=2500.0)
    sp.add("steel", density=7800.0)
    sp["glass", "glass"] = laws.LinearViscoelastic.from_collision(
        tc=1e-4, e=0.8, mass=g.mass(1e-3)) | {"mu": 0.3}
    sp.mix_missing()
    sim = pydpm.Simulation(sp, gravity=(0, 0, -9.81), seed=1, name="c")
    sim.add_wall(pydpm.InfinitePlane((0, 0, 1), (0, 0, 0), species="steel"))
    sim.species["steel", "steel"] = sim.species["glass", "glass"]
    sim.species.mix_missing()
    x = np.column_stack([np.arange(n) * 2.2e-3, np.zeros(n), np.full(n, 1.0e-3)])
    sim.particles.add_many(x, 1e-3, species=["glass", "steel"] * (n // 2))
    sim.writers.append(io.XBalls(f"{out}/c", every_steps=100))
    sim.writers.append(io.HDF5(f"{out}/c", every_steps=100))
    sim.writers.append(Restart(f"{out}/c", every_steps=500))
    return sim


@pytest.fixture
def restart_file(tmp_path):
    sim = small_sim(tmp_path)
    sim.run(steps=300, progress=False)
    for w in sim.writers:
        w.close()
    return tmp_path / "c.restart"


# ----------------------------------------------------------------------------- value parsing

@pytest.mark.parametrize("text,value", [
    ("1e-5", 1e-5), ("3", 3), ("-2.5", -2.5), (".5", 0.5), ("inf", float("inf")),
    ("true", True), ("False", False), ("0,0,-9.81", [0.0, 0.0, -9.81]), ("glass", "glass"),
    ("__import__('os')", "__import__('os')"),       # a string, never evaluated
])
def test_parse_value(text, value):
    assert parse_value(text) == value
    assert type(parse_value(text)) is type(value)


def test_parse_value_rejects():
    with pytest.raises(CLIError, match="comma lists must be numbers, 'x' is not a number"):
        parse_value("1,x,3")
    with pytest.raises(CLIError, match="empty value"):
        parse_value(" ")


def test_parse_settings():
    s = parse_settings(["dt=1e-5", "gravity=0,0,-1", "species.glass.steel.mu=0.2",
                        "species.glass.steel.restitution=0.5", "name=run2"],
                       ["glass", "steel"])
    assert s == {"dt": 1e-5, "gravity": [0.0, 0.0, -1.0], "name": "run2",
                 "species": {("glass", "steel"): {"mu": 0.2, "restitution": 0.5}}}


@pytest.mark.parametrize("item,msg", [
    ("timestep=1e-5", "unknown key; valid keys are dt, gravity, max_overlap, skin, name, detection, "
                      "species.<A>.<B>.<parameter> (species: glass, steel)"),
    ("dt", "expected KEY=VALUE"),
    ("dt=abc", "expected a number, got 'abc'"),
    ("dt=true", "expected a number, got True"),
    ("dt=1,2", "expected a number, got [1.0, 2.0]"),
    ("gravity=1,2", "expected three comma-separated numbers"),
    ("gravity=-9.81", "expected three comma-separated numbers"),
    ("species.glass.mu=0.2", "species keys are species.<A>.<B>.<parameter>"),
    ("species.glass.sand.mu=0.2", "unknown species 'sand'; the file has glass, steel"),
    ("species.glass.glass.mu=high", "a pair parameter must be a number, got 'high'"),
])
def test_parse_settings_errors(item, msg):
    with pytest.raises(CLIError) as err:
        parse_settings([item], ["glass", "steel"])
    assert msg in str(err.value)


# ----------------------------------------------------------------------------- restart

def test_restart_command_continues(restart_file, tmp_path, capsys):
    assert main(["restart", str(restart_file), "--steps", "200", "--quiet"]) == 0
    sim = load_restart(restart_file)
    assert sim.step == 500
    # the output files continued: snapshots at steps 0, 100, ..., 500, each once
    snaps = io.read_data(tmp_path / "c.data")
    assert len(snaps) == 6
    with io.Trajectory(tmp_path / "c.h5") as t:
        assert t.steps.tolist() == [0, 100, 200, 300, 400, 500]


def test_restart_command_with_changes(restart_file, capsys):
    rc = main(["restart", str(restart_file), "--steps", "10",
               "--set", "species.glass.glass.restitution=0.5", "--set", "dt=1e-6",
               "--set", "gravity=0,0,-5", "--set", "species.glass.steel.mu=0.1"])
    assert rc == 0
    out = capsys.readouterr().out
    assert "step 300" in out and "step 310" in out
    sim = load_restart(restart_file)
    assert sim.engine.dt == 1e-6 and sim.step == 310
    np.testing.assert_array_equal(sim.gravity, [0, 0, -5])
    v = sim.species.pair_values("glass", "glass")
    m = sim.particles.mass[sim.particles.species == 0].min()
    assert laws.LinearViscoelastic.restitution(v["stiffness"], v["dissipation"], m / 2) == \
        pytest.approx(0.5, rel=1e-12)
    assert sim.species.pair_values("glass", "steel")["mu_static"] == 0.1


@pytest.mark.parametrize("args,msg", [
    (["--set", "foo=1"], "--set foo: unknown key; valid keys are dt, gravity"),
    (["--set", "dt=fast"], "expected a number, got 'fast'"),
    (["--set", "dt=-1"], "dt"),
    (["--set", "species.glass.glass.bogus=1"], "unknown parameter 'bogus'"),
    (["--set", "species.glass.glass.restitution=2"], "e"),
    (["--set", "species.glass.glass.mu=-1"], "mu"),
    (["--set", "gravity=0,0"], "expected three comma-separated numbers"),
    ([], "give exactly one of --time T or --steps N"),
])
def test_restart_command_errors(restart_file, capsys, args, msg):
    steps = [] if not args else ["--steps", "5"]
    rc = main(["restart", str(restart_file), *steps, *args])
    assert rc == 2
    err = capsys.readouterr().err
    assert err.startswith("pydpm restart: error:") and msg in err


def test_restart_command_bad_file(tmp_path, capsys):
    p = tmp_path / "bad.restart"
    p.write_text("not hdf5")
    assert main(["restart", str(p), "--steps", "5"]) == 2
    assert "not a readable HDF5 restart file" in capsys.readouterr().err


# ----------------------------------------------------------------------------- info

def test_info(restart_file, tmp_path, capsys):
    assert main(["info", str(restart_file)]) == 0
    out = capsys.readouterr().out
    assert "pydpm restart file" in out and "particles                20" in out
    assert "step                     300" in out and "['glass', 'steel']" in out
    assert "InfinitePlane" in out
    assert main(["info", str(tmp_path / "c.h5")]) == 0
    out = capsys.readouterr().out
    assert "snapshots                4" in out and "0 .. 300" in out
    assert main(["info", str(tmp_path / "c.data")]) == 0
    out = capsys.readouterr().out
    assert "MercuryDPM .data" in out and "particles (first, last)  20, 20" in out
    assert "{0: 10, 1: 10}" in out
    assert main(["info", str(tmp_path / "c.fstat")]) == 0
    assert "snapshots                4" in capsys.readouterr().out
    assert main(["info", str(tmp_path / "nope.data")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_info_vtk(tmp_path, capsys):
    s = io.Snapshot.from_arrays(np.zeros((5, 3)) + np.arange(5)[:, None], np.ones(5), time=0.5)
    with io.VTK(str(tmp_path / "v"), contacts=False, walls=False) as w:
        w.write(s)
    assert main(["info", str(tmp_path / "vParticle.pvd")]) == 0
    out = capsys.readouterr().out
    assert "datasets                 1" in out and "points (last)            5" in out
    assert main(["info", str(tmp_path / "vParticle_0.vtu")]) == 0
    out = capsys.readouterr().out
    assert "points                   5" in out and "Radius" in out


# ----------------------------------------------------------------------------- run, demo

def test_run_driver(tmp_path):
    drv = tmp_path / "drv.py"
    drv.write_text("import sys, helper\n"
                   "open(sys.argv[2], 'w').write(repr(sys.argv[1:]) + helper.X)\n")
    (tmp_path / "helper.py").write_text("X = '!'\n")     # the driver's folder is on sys.path
    out = tmp_path / "o.txt"
    assert main(["run", str(drv), "--flag", str(out)]) == 0
    assert out.read_text() == repr(["--flag", str(out)]) + "!"
    assert main(["run", str(tmp_path / "missing.py")]) == 2


def test_demo_list_and_smoke(tmp_path, capsys):
    assert main(["demo"]) == 0
    out = capsys.readouterr().out
    assert "free_fall" in out and "d01_free_fall.py" in out
    assert main(["demo", "free_fall", "--smoke", "--quiet", "--out", str(tmp_path)]) == 0
    snaps = io.read_data(tmp_path / "free_fall.data")
    assert len(snaps) == 6
    assert main(["demo", "nosuchdemo"]) == 2
    assert "unknown; available:" in capsys.readouterr().err


def test_python_dash_m_and_entry_point(tmp_path, restart_file):
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    r = subprocess.run([sys.executable, "-m", "pydpm", "info", str(restart_file)],
                       capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 0 and "pydpm restart file" in r.stdout
    r = subprocess.run([sys.executable, "-m", "pydpm", "restart", str(restart_file),
                        "--steps", "5", "--set", "skin=oops"],
                       capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 2 and "expected a number, got 'oops'" in r.stderr
    exe = shutil.which("pydpm")
    if exe:
        r = subprocess.run([exe, "info", str(restart_file)], capture_output=True, text=True,
                           env=env, timeout=120)
        assert r.returncode == 0 and "pydpm restart file" in r.stdout


# ----------------------------------------------------------------------------- convert

def _mercury_files(tmp_path):
    sim = small_sim(tmp_path)
    sim.run(steps=300, progress=False)
    for w in sim.writers:
        w.close()
    return tmp_path / "c.data", tmp_path / "c.fstat"


def test_convert_to_hdf5_round_trip(tmp_path, capsys):
    data, fstat = _mercury_files(tmp_path)
    out = tmp_path / "conv"
    assert main(["convert", str(data), "--fstat", str(fstat), "--to", "hdf5", str(out)]) == 0
    snaps = io.read_data(data)
    frames = io.read_fstat(fstat)
    back = io.read_hdf5(tmp_path / "conv.h5")
    assert len(back) == len(snaps) == 4
    for s, f, b in zip(snaps, frames, back):
        assert b.time == s.time
        np.testing.assert_array_equal(b.particles.position, s.particles.position)
        np.testing.assert_array_equal(b.particles.velocity, s.particles.velocity)
        np.testing.assert_array_equal(b.particles.species, s.particles.species)
        np.testing.assert_array_equal(b.contacts.i, f.contacts.i)
        np.testing.assert_array_equal(b.contacts.normal_force, f.contacts.normal_force)
    assert len(back[-1].contacts) > 0


def test_convert_to_vtk(tmp_path):
    data, fstat = _mercury_files(tmp_path)
    out = tmp_path / "vtk" / "conv"
    assert main(["convert", str(data), "--fstat", str(fstat), "--to", "vtk", str(out)]) == 0
    e = io.read_pvd(tmp_path / "vtk" / "convParticle.pvd")
    snaps = io.read_data(data)
    assert [t for t, _ in e] == [s.time for s in snaps]
    v = io.read_vtk(e[-1][1])
    np.testing.assert_array_equal(v["points"], snaps[-1].particles.position)
    np.testing.assert_array_equal(v["point_data"]["Radius"], snaps[-1].particles.radius)
    assert (tmp_path / "vtk" / "convInteraction.pvd").exists()
    assert main(["convert", str(data), "--to", "vtk", str(tmp_path / "x")]) == 0
    assert not (tmp_path / "xInteraction.pvd").exists()


def test_convert_errors(tmp_path, capsys):
    p = tmp_path / "bad.data"
    p.write_text("3 0.0 0 0 0 1 1 1\n1 2 3\n")
    assert main(["convert", str(p), "--to", "hdf5", str(tmp_path / "o")]) == 2
    assert "bad.data, line 1: header announces 3 particles but the file ends after 1" in \
        capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["convert", str(p), "--to", "csv", str(tmp_path / "o")])


def test_cg_command_coarse_grains_a_data_file(tmp_path):
    """`pydpm cg` on a MercuryDPM .data file writes a .stat profile and exits 0."""
    import numpy as np
    from pydpm import io
    from pydpm.cli import main
    rng = np.random.default_rng(0)
    x = rng.uniform(0.002, 0.008, (50, 3))
    snap = io.Snapshot.from_arrays(x, np.full(50, 1e-3), domain_lo=(0, 0, 0),
                                   domain_hi=(0.01, 0.01, 0.01))
    path = tmp_path / "a.data"
    with open(path, "w") as f:
        io.write_data(f, snap)
    out = tmp_path / "a.stat"
    rc = main(["cg", str(path), "--coordinates", "Z", "--n", "201", "--function", "lucy",
               "--width", "2e-3", "--density", "2500", "--out", str(out)])
    assert rc == 0 and out.exists()
