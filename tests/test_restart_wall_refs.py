"""Restart files store boundaries that act on walls (a servo's piston, a drum's rate ramp, a
hopper's sliding shutter) as data, the wall by its index in ``sim.walls``: the continued run
matches the uninterrupted one bit for bit, and the rebuilt boundary drives the rebuilt wall,
not a detached copy."""
import shutil
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import pydpm
from pydpm import laws
from pydpm._record import plain, unplain, wall_references
from pydpm.errors import PydpmWarning, RestartError
from pydpm.geometry.drum import AngularVelocityRamp
from pydpm.io.restart import Restart, load_restart
from pydpm.servo import ForceControlledWall, PressureControlledWall

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
from test_restart import assert_same_state  # noqa: E402
from test_servo import piston_scene  # noqa: E402


def _continue(make, steps, split, tmp_path):
    """(uninterrupted, continued) after ``steps`` steps; restart written at ``split``."""
    a = make()
    a.run(steps=steps, progress=False)
    b = make()
    b.writers.append(Restart(tmp_path / "wr", every_steps=10 ** 7))
    b.run(steps=split, progress=False)
    # the continued run's own Restart writer overwrites wr.restart: keep the split point
    shutil.copyfile(tmp_path / "wr.restart", tmp_path / "split.restart")
    with warnings.catch_warnings():
        warnings.simplefilter("error", PydpmWarning)   # nothing may be left out
        c = load_restart(tmp_path / "split.restart")
    c.run(steps=steps - split, progress=False)
    return a, c


@pytest.mark.parametrize("kind", ["force", "pressure_cg"])
def test_servo_continues_bit_for_bit(tmp_path, kind):
    def make():
        sim, piston = piston_scene(n=48)
        if kind == "force":
            s = ForceControlledWall(piston, 0.01, gain=5.0, max_speed=0.1, every_steps=10)
        else:
            s = PressureControlledWall(piston, 300.0, gain=5.0 * 0.008 ** 2, max_speed=0.1,
                                       width=2e-3, every_steps=10)
        sim.boundaries.append(s)
        return sim
    a, c = _continue(make, 700, 350, tmp_path)
    assert_same_state(a, c)
    sa, sc = a.boundaries[0], c.boundaries[0]
    assert type(sc) is type(sa)
    assert sc.wall is c.walls[1]                   # the rebuilt piston itself
    for key in ("time", "measured", "speed", "position"):
        assert np.array_equal(sa.history()[key], sc.history()[key]), key
    assert np.array_equal(c.walls[1].velocity, sc.speeds[-1] * sc.axis)


def _drum():
    species = pydpm.SpeciesMatrix(normal=laws.LinearViscoelastic(),
                                  tangential=laws.SlidingFriction())
    g = species.add("g", density=2500.0)
    species["g", "g"] = laws.LinearViscoelastic.from_collision(
        tc=5e-4, e=0.5, mass=g.mass(1e-3)) | {"mu": 0.5}
    sim = pydpm.Simulation(species, seed=2)
    drum = pydpm.geometry.RotatingDrum(0.012, 0.01, 4.0, (0.95e-3, 1.05e-3), "g", count=60,
                                       ends="periodic", start=0.0, ramp=0.02, seed=2)
    drum.install(sim)
    sim.dt = 2.5e-5
    return sim


def test_drum_rate_ramp_continues_bit_for_bit(tmp_path):
    """The restart falls inside the ramp: the rebuilt ramp goes on raising the rebuilt
    cylinder's rate."""
    a, c = _continue(_drum, 1200, 400, tmp_path)
    assert_same_state(a, c)
    ramps = [b for b in c.boundaries if isinstance(b, AngularVelocityRamp)]
    assert len(ramps) == 1
    assert all(any(w is v for v in c.walls) for w in ramps[0].walls)
    assert np.linalg.norm(ramps[0].walls[0].angular_velocity) == pytest.approx(4.0)


def test_wall_reference_errors():
    w = pydpm.InfinitePlane((0, 0, 1), (0, 0, 0))
    with wall_references([w]):
        assert plain(w) == {"__wall__": 0}
        assert unplain({"__wall__": 0}) is w
        with pytest.raises(RestartError, match="wall reference 3"):
            unplain({"__wall__": 3})
    with pytest.raises(RestartError, match="no such wall"):
        unplain({"__wall__": 0})
    # outside a simulation's context a wall is stored by its configuration (a copy)
    assert "__object__" in plain(w)


def test_hopper_shutter_motion_round_trip():
    """The shutter's slide (phase, start point) is rebuilt onto the rebuilt shutter wall."""
    from pydpm._record import build
    from pydpm.geometry.hopper import _ShutterMotion
    walls = [pydpm.InfinitePlane((0, 0, 1), (0, 0, 0)), pydpm.InfinitePlane((0, 0, 1),
                                                                            (0, 0, 0.1))]
    m = _ShutterMotion(walls[1], np.array([1.0, 0, 0]), 1.0, 0.05)
    m.phase = "opening"
    m.start = np.array([0.01, 0, 0.1])
    with wall_references(walls):
        cfg, st = m.init_config(), plain(m.state())
        m2 = build(cfg)
    m2.set_state(st)
    assert m2.wall is walls[1] and m2.phase == "opening"
    assert np.array_equal(m2.start, m.start) and m2.travel == 0.05
    with pytest.raises(RestartError, match="shutter phase"):
        m2.set_state({"start": [0, 0, 0], "phase": "ajar"})


def test_detection_override_continues_to_round_off(tmp_path):
    """``load_restart(detection=...)`` (and ``--set detection=LinkedCell``) swaps the
    detector: the candidate lists are rebuilt, the history is kept, the run continues to
    round-off of the uninterrupted one."""
    from pydpm.cli import parse_settings
    from pydpm.detection import LinkedCell
    from pydpm.errors import ConfigurationError
    a, _ = _continue(_drum, 800, 400, tmp_path)
    for value in (LinkedCell(), parse_settings(["detection=LinkedCell"])["detection"]):
        c = load_restart(tmp_path / "split.restart", detection=value)
        assert isinstance(c.detection, LinkedCell)
        c.run(steps=400, progress=False)
        assert c.engine.rebuilds >= 1
        ia, ic = np.argsort(a.particles.id), np.argsort(c.particles.id)
        assert np.array_equal(a.particles.id[ia], c.particles.id[ic])
        xa, xc = a.particles.position[ia], c.particles.position[ic]
        va, vc = a.particles.velocity[ia], c.particles.velocity[ic]
        assert np.abs(xc - xa).max() < 1e-12 * np.abs(xa).max()
        assert np.abs(vc - va).max() < 1e-9 * np.abs(va).max()
    with pytest.raises(ConfigurationError, match="detection: one of HGrid, LinkedCell"):
        load_restart(tmp_path / "split.restart", detection="octree")
    with pytest.raises(ConfigurationError, match="detection: expected a detector"):
        load_restart(tmp_path / "split.restart", detection=3)
