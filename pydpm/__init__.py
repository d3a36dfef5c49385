"""pydpm: discrete particle (DEM) simulation of granular materials.

A Python API over typed Cython kernels, in the spirit of MercuryDPM::

    import pydpm
    from pydpm import laws
    species = pydpm.SpeciesMatrix(normal=laws.LinearViscoelastic(), tangential=laws.SlidingFriction())
    glass = species.add("glass", density=2500.0)
    species["glass", "glass"] = laws.LinearViscoelastic.from_collision(tc=1e-4, e=0.8,
                                                                      mass=glass.mass(1e-3)) | {"mu": 0.5}
    sim = pydpm.Simulation(species, gravity=(0, 0, -9.81))
    sim.add_wall(pydpm.InfinitePlane((0, 0, 1), (0, 0, 0), species="glass"))
    sim.particles.add((0, 0, 0.01), 1e-3, species="glass")
    sim.run(time=0.1)
"""
__version__ = "0.1.0"

import os as _os

# How the engine's OpenMP threads wait between parallel regions. libgomp reads this once,
# when the compiled modules load (below), so it is set here unless the user chose a policy.
# A step opens ~6 parallel regions and a rebuild ~18. Sleeping at once (OMP_WAIT_POLICY=
# passive) costs ~80 us per region start on a VM (futex wake-up), ~16 % of a 3 ms step of
# 10^5 particles; libgomp's default spins ~300,000 rounds (milliseconds), which a machine
# shared with other jobs punishes hard (a spinning thread holds the core the thread with
# the work needs). GOMP_SPINCOUNT=5000 (~0.1 ms) bridges the serial gaps inside a step
# (region start ~1 us) and bounds what a spin can waste. benchmarks/SCALING.md has the figures.
if "OMP_WAIT_POLICY" not in _os.environ and "GOMP_SPINCOUNT" not in _os.environ:
    _os.environ["GOMP_SPINCOUNT"] = "5000"
OPENMP_WAIT = {k: _os.environ[k] for k in ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT")
               if k in _os.environ}

from . import laws  # noqa: E402
from .errors import (ConfigurationError, PydpmWarning, RestartError,  # noqa: E402
                     SimulationError, UnstableTimeStepWarning)
from .particles import ParticleHandler  # noqa: E402
from .simulation import Simulation, Trigger  # noqa: E402
from .species import Species, SpeciesMatrix  # noqa: E402
from .wallbase import InfinitePlane, Wall, box_walls, rotation_matrix  # noqa: E402
from .detection import BruteForce, HGrid, LinkedCell  # noqa: E402


def show_config(file=None) -> dict:
    """Print (and return) versions and build switches."""
    import platform
    import sys

    import numpy

    from ._ext import _config
    info = {
        "pydpm": __version__,
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "numpy": numpy.__version__,
        "debug_cython (PYDPM_DEBUG_CYTHON)": _config.DEBUG,
        "openmp (PYDPM_OPENMP)": _config.OPENMP,
        "openmp_max_threads": _config.openmp_max_threads(),
        "openmp_wait (at import)":
            ", ".join(f"{k}={v}" for k, v in OPENMP_WAIT.items()) or "libgomp default",
        "native (PYDPM_NATIVE)": _config.NATIVE,
        "optimized": _config.OPTIMIZED,
    }
    for mod in ("scipy", "Cython", "vtk", "h5py", "tqdm", "matplotlib", "mpi4py"):
        try:
            m = __import__(mod)
            info[mod] = getattr(m, "__version__", "?")
        except ImportError:
            info[mod] = "not installed"
    for k, v in info.items():
        print(f"{k:38s} {v}", file=file)
    return info


__all__ = ["Simulation", "SpeciesMatrix", "Species", "ParticleHandler", "InfinitePlane", "Wall",
           "box_walls", "rotation_matrix", "laws", "Trigger", "HGrid", "LinkedCell",
           "BruteForce", "ConfigurationError", "SimulationError", "RestartError",
           "UnstableTimeStepWarning", "PydpmWarning", "show_config"]
