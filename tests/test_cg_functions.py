"""CG functions: normalisation per dimension, kernel values and line integrals vs oracles."""
import itertools
import math

import numpy as np
import pytest
from scipy.integrate import quad

from pydpm import cg
from pydpm._ext import cg as kernel
from pydpm.errors import ConfigurationError

FUNCTIONS = [cg.Gaussian(0.7), cg.Lucy(1.3), cg.Heaviside(0.9), cg.Linear(1.1)]
SURFACE = {1: lambda r: 2.0, 2: lambda r: 2 * math.pi * r, 3: lambda r: 4 * math.pi * r * r}


@pytest.mark.parametrize("f", FUNCTIONS, ids=repr)
@pytest.mark.parametrize("dim", [1, 2, 3])
def test_integrates_to_one(f, dim):
    val, _ = quad(lambda r: SURFACE[dim](r) * float(f(r, dim)), 0.0, f.cutoff,
                    epsabs=1e-13, epsrel=1e-13)
    assert abs(val - 1.0) < 1e-12


@pytest.mark.parametrize("f", FUNCTIONS, ids=repr)
def test_averaged_directions_divide_by_length(f):
    """A Z grid over a box integrates density to the mass: phi_1 / (Lx Ly)."""
    lo, hi = np.zeros(3), np.array([2.0, 3.0, 40.0])
    grid = cg.Grid("Z", domain=(lo, hi), n=40001)
    x = np.array([[0.5, 1.0, 20.0]])
    res = cg.CG(grid, f).evaluate(x, np.zeros((1, 3)), np.array([2.5]), np.array([0.1]))
    total = np.trapezoid(res.density, grid.axes[0]) * 2.0 * 3.0
    assert abs(total - 2.5) < 2e-6 * (1 if f.ftype in (1, 3) else 10)


@pytest.mark.parametrize("f", FUNCTIONS, ids=repr)
def test_kernel_density_integrates_to_the_mass_1d(f):
    """The compiled kernel's normalisation on a Z grid, to 1e-10: a grid spanning one particle's
    support (ends a relative 1e-12 inside the cutoff, where each function jumps or has a kink)
    with the particle on its middle node, integrated by Simpson's rule with panels meeting at
    the nodes where the pieces meet (error ~ (h / c)^4; a 1e-6 error in a normalisation
    constant fails this, while the trapezoid checks above only resolve 1e-5)."""
    z0, m, N = 20.0, 2.5, 2000
    c = f.cutoff * (1.0 - 1e-12)
    lo, hi = np.zeros(3), np.array([2.0, 3.0, 40.0])
    grid = cg.Grid("Z", domain=(lo, hi), n=2 * N + 1, min=z0 - c, max=z0 + c)
    z = grid.axes[0]
    assert z[N] == pytest.approx(z0, abs=1e-12)
    x = np.array([[0.5, 1.0, z[N]]])
    rho = cg.CG(grid, f).evaluate(x, np.zeros((1, 3)), np.array([m]), np.array([0.1])).density
    h = z[1] - z[0]
    simpson = h / 3.0 * (rho[0] + rho[-1] + 4.0 * rho[1:-1:2].sum() + 2.0 * rho[2:-1:2].sum())
    assert simpson * 2.0 * 3.0 == pytest.approx(m, rel=1e-10)


def test_gaussian_cutoff_and_std():
    g = cg.Gaussian(0.5)
    assert g.cutoff == pytest.approx(1.5)
    assert g.shape(1.5) == 0.0 and g.shape(1.4999) > 0.0
    assert g.std == pytest.approx(0.5 * math.sqrt(1 - 3 * math.sqrt(2 / math.pi) * math.exp(-4.5)
                                                  / math.erf(3 / math.sqrt(2))), rel=1e-6)
    assert cg.Lucy(1.0).std == pytest.approx(1 / math.sqrt(10.5), rel=1e-6)


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), "x", None])
def test_invalid_size_raises(bad):
    with pytest.raises(ConfigurationError, match="cutoff"):
        cg.Lucy(bad)
    with pytest.raises(ConfigurationError, match="width"):
        cg.Gaussian(bad)


def _ref_line(f, u0, dv):
    """int_0^1 shape(|u0 + s dv|) ds by adaptive quadrature split at the kinks."""
    c = f.cutoff
    A, B, C = dv @ dv, 2 * u0 @ dv, u0 @ u0 - c * c
    pts = []
    disc = B * B - 4 * A * C
    if disc > 0:
        pts += [(-B - math.sqrt(disc)) / (2 * A), (-B + math.sqrt(disc)) / (2 * A)]
    pts.append(-(u0 @ dv) / A)
    pts = sorted(p for p in pts if 0 < p < 1)
    edges = [0.0] + pts + [1.0]
    fun = lambda s: float(f.shape(np.linalg.norm(u0 + s * dv)))
    return sum(quad(fun, a, b, epsabs=1e-13, epsrel=1e-12, limit=200)[0]
               for a, b in itertools.pairwise(edges))


@pytest.mark.parametrize("f", FUNCTIONS, ids=repr)
@pytest.mark.parametrize("dim", [1, 2, 3])
def test_line_integral_closed_form(f, dim):
    rng = np.random.default_rng(dim + 10 * f.ftype)
    c = f.cutoff
    worst = 0.0
    for _ in range(150):
        u0 = rng.uniform(-1.2 * c, 1.2 * c, dim)
        dv = rng.uniform(-c, c, dim)
        I, _ = kernel.line_integral_py(f.ftype, u0, dv, c, f.width)
        worst = max(worst, abs(I - _ref_line(f, u0, dv)))
    assert worst < 1e-10  # relative to the peak value 1 of the unnormalised shape


@pytest.mark.parametrize("f", FUNCTIONS, ids=repr)
@pytest.mark.parametrize("dim", [1, 2, 3])
def test_line_integral_gradient_matches_finite_differences(f, dim):
    rng = np.random.default_rng(100 + dim + 10 * f.ftype)
    c = f.cutoff
    eps = 1e-6 * c
    errs = []
    for _ in range(100):
        u0 = rng.uniform(-1.2 * c, 1.2 * c, dim)
        dv = rng.uniform(-c, c, dim)
        _, g = kernel.line_integral_py(f.ftype, u0, dv, c, f.width)
        for k in range(dim):
            e = np.zeros(dim)
            e[k] = eps
            fd = (kernel.line_integral_py(f.ftype, u0 + e, dv, c, f.width)[0]
                  - kernel.line_integral_py(f.ftype, u0 - e, dv, c, f.width)[0]) / (2 * eps)
            errs.append(abs(fd - g[k]) * c)
    # central differences: truncation ~ eps^2, round-off ~ 1e-16/eps; kinks make rare outliers
    assert np.median(errs) < 1e-8 and np.quantile(errs, 0.98) < 1e-5


@pytest.mark.parametrize("f", FUNCTIONS, ids=repr)
def test_line_integral_fundamental_theorem(f):
    """(a - b) . grad I = phi(r - b) - phi(r - a): the identity behind momentum balance."""
    rng = np.random.default_rng(7 + f.ftype)
    c = f.cutoff
    for dim in (1, 2, 3):
        for _ in range(200):
            u0 = rng.uniform(-1.2 * c, 1.2 * c, dim)
            dv = rng.uniform(-c, c, dim)
            _, g = kernel.line_integral_py(f.ftype, u0, dv, c, f.width)
            lhs = np.dot(dv, g)
            rhs = f.shape(np.linalg.norm(u0 + dv)) - f.shape(np.linalg.norm(u0))
            assert abs(lhs - rhs) < 1e-12


def test_degenerate_segment_is_point_value():
    f = cg.Lucy(1.0)
    u0 = np.array([0.3, 0.2, 0.1])
    I, _ = kernel.line_integral_py(f.ftype, u0, np.zeros(3), 1.0, 1.0)
    assert I == pytest.approx(float(f.shape(np.linalg.norm(u0))), rel=1e-15)


def test_make_function_spec():
    from pydpm.cg.functions import make_function
    assert isinstance(make_function(("lucy", 1.0)), cg.Lucy)
    with pytest.raises(ConfigurationError, match="function must be"):
        make_function(("cubic", 1.0))
