"""Build the Cython kernels. Only the Extension list and the compiler directives live here.

PYDPM_DEBUG_CYTHON=1 builds with bounds checks, wraparound and initialisation checks on.
PYDPM_NATIVE=1 adds -march=native (not for wheels that travel).
"""
import glob
import os

from Cython.Build import cythonize
from setuptools import Extension, setup

DEBUG = os.environ.get("PYDPM_DEBUG_CYTHON", "0") == "1"
NATIVE = os.environ.get("PYDPM_NATIVE", "0") == "1"
OPENMP = os.environ.get("PYDPM_OPENMP", "1") == "1"

cflags = ["-O0", "-g"] if DEBUG else ["-O3", "-fno-math-errno"]
if NATIVE:
    cflags.append("-march=native")
omp = ["-fopenmp"] if OPENMP else []

extensions = [
    Extension(
        "pydpm._ext." + os.path.splitext(os.path.basename(src))[0],
        [src],
        # the C headers the kernels include (a changed header rebuilds them)
        depends=sorted(glob.glob("pydpm/_ext/*.h")),
        extra_compile_args=cflags + omp,
        extra_link_args=omp,
    )
    for src in sorted(glob.glob("pydpm/_ext/*.pyx"))
]

directives = {
    "language_level": 3,
    "boundscheck": DEBUG,
    "wraparound": False,
    "initializedcheck": DEBUG,
    "nonecheck": DEBUG,
    "cdivision": True,
    "embedsignature": True,
}

setup(
    ext_modules=cythonize(
        extensions,
        compiler_directives=directives,
        compile_time_env={"PYDPM_DEBUG": DEBUG, "PYDPM_OPENMP": OPENMP, "PYDPM_NATIVE": NATIVE},
    )
)
