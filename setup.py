"""Build the Cython kernels. Only the Extension list and the compiler directives live here.

PYDPM_DEBUG_CYTHON=1 builds with bounds checks, wraparound and initialisation checks on.
PYDPM_NATIVE=1 adds -march=native (not for wheels that travel).
PYDPM_MVEC=0 builds the CG kernels without glibc's vector erf (libmvec).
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


def _has_vector_erf():
    """glibc's libmvec with the vector erf and exp (glibc >= 2.35, x86-64; SSE2, AVX2 and
    AVX-512 forms): the CG kernels' Gaussian uses them where present (PYDPM_MVEC=0 turns it
    off)."""
    import ctypes
    import ctypes.util
    import platform
    if os.environ.get("PYDPM_MVEC", "1") != "1" or platform.machine() != "x86_64":
        return False
    name = ctypes.util.find_library("mvec")
    if not name:
        return False
    try:
        lib = ctypes.CDLL(name)
    except OSError:
        return False
    return all(hasattr(lib, f) for f in ("_ZGVbN2v_erf", "_ZGVdN4v_erf", "_ZGVeN8v_erf",
                                         "_ZGVbN2v_exp", "_ZGVdN4v_exp", "_ZGVeN8v_exp"))


MVEC = _has_vector_erf()


def _extra(src):
    """Per-extension macros and libraries: the CG kernels link libmvec where present."""
    if os.path.basename(src) == "cg.pyx" and MVEC:
        return dict(define_macros=[("PYDPM_MVEC", "1")], libraries=["mvec"])
    return {}

extensions = [
    Extension(
        "pydpm._ext." + os.path.splitext(os.path.basename(src))[0],
        [src],
        # the C headers the kernels include (a changed header rebuilds them)
        depends=sorted(glob.glob("pydpm/_ext/*.h")),
        extra_compile_args=cflags + omp,
        extra_link_args=omp,
        **_extra(src),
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
