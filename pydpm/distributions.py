"""Particle size distributions for inserters (radii in m).

Every distribution has ``sample(rng, n) -> (n,) radii``, ``r_min``/``r_max`` (bounds of the
support, used for overlap search and time-step estimates) and ``mean_volume()`` (m^3, for
total-volume and mass-rate insertion), computed by quadrature or Monte Carlo once.

* :class:`Mono` -- one radius;
* :class:`UniformRadius` -- radius uniform in [r_min, r_max] (number-weighted);
* :class:`UniformVolume` -- particle volume uniform in [V(r_min), V(r_max)];
* :class:`PowerLaw` -- number density ~ r^exponent (``-3``: equal volume in every radius
  interval, i.e. a size distribution uniform by volume);
* :class:`Normal` -- normal in radius, truncated to [r_min, r_max] (default mean +- 3 std);
* :class:`LogNormal` -- log-normal in radius with median ``median`` and log-std ``sigma``,
  truncated to [r_min, r_max] (default median exp(+-3 sigma));
* :class:`Table` -- user table of (radius, probability) pairs (discrete, number-weighted).

``make_distribution(spec)`` turns a float into :class:`Mono`, a ``(lo, hi)`` pair into
:class:`UniformRadius` and passes distributions through.
"""
from __future__ import annotations

import math

import numpy as np

from ._record import RecordsInit

from . import _validation as V
from .errors import ConfigurationError

__all__ = [
    "LogNormal",
    "Mono",
    "Normal",
    "PowerLaw",
    "SizeDistribution",
    "Table",
    "UniformRadius",
    "UniformVolume",
    "make_distribution",
]


def _sphere_volume(r):
    return 4.0 / 3.0 * np.pi * np.asarray(r, float) ** 3


class SizeDistribution(RecordsInit):
    """Base class: number distribution of radii on [r_min, r_max] (m)."""

    r_min: float
    r_max: float

    def sample(self, rng, n: int) -> np.ndarray:
        raise NotImplementedError

    def mean_volume(self) -> float:
        """Mean particle volume (m^3), by a fixed-seed Monte Carlo estimate unless exact."""
        if not hasattr(self, "_mv"):
            r = self.sample(np.random.default_rng(12345), 200_000)
            self._mv = float(np.mean(_sphere_volume(r)))
        return self._mv

    def mean_radius(self) -> float:
        if not hasattr(self, "_mr"):
            self._mr = float(np.mean(self.sample(np.random.default_rng(12345), 200_000)))
        return self._mr

    def __repr__(self):
        return f"{type(self).__name__}(r_min={self.r_min:g}, r_max={self.r_max:g})"


class Mono(SizeDistribution):
    """All particles of radius ``radius`` (m)."""

    def __init__(self, radius):
        self.r_min = self.r_max = V.positive("radius", radius)

    def sample(self, rng, n):
        return np.full(int(n), self.r_min)

    def mean_volume(self):
        return float(_sphere_volume(self.r_min))

    def mean_radius(self):
        return self.r_min


def _bounds(r_min, r_max):
    lo, hi = V.positive("r_min", r_min), V.positive("r_max", r_max)
    if hi < lo:
        raise ConfigurationError(f"r_max: must be >= r_min = {lo:g}, got {hi:g}")
    return lo, hi


class UniformRadius(SizeDistribution):
    """Radius uniform in [r_min, r_max] (m)."""

    def __init__(self, r_min, r_max):
        self.r_min, self.r_max = _bounds(r_min, r_max)

    def sample(self, rng, n):
        return rng.uniform(self.r_min, self.r_max, int(n))

    def mean_volume(self):
        a, b = self.r_min, self.r_max
        if b == a:
            return float(_sphere_volume(a))
        return float(4.0 / 3.0 * np.pi * (b ** 4 - a ** 4) / (4.0 * (b - a)))


class UniformVolume(SizeDistribution):
    """Particle volume uniform between V(r_min) and V(r_max) (r = cbrt(3V / 4 pi))."""

    def __init__(self, r_min, r_max):
        self.r_min, self.r_max = _bounds(r_min, r_max)

    def sample(self, rng, n):
        v = rng.uniform(self.r_min ** 3, self.r_max ** 3, int(n))
        return np.cbrt(v)

    def mean_volume(self):
        return float(0.5 * (_sphere_volume(self.r_min) + _sphere_volume(self.r_max)))


def _moment(lo, hi, k):
    """Integral of r^k over [lo, hi]."""
    if k == -1:
        return math.log(hi / lo)
    return (hi ** (k + 1) - lo ** (k + 1)) / (k + 1)


class PowerLaw(SizeDistribution):
    """Number density of radii ~ r**exponent on [r_min, r_max] (m), sampled exactly by the
    inverse of its distribution function.

    ``exponent = -3`` puts the same total volume into every radius interval of equal width
    (a particle size distribution that is uniform by volume, q3 = const: most particles are
    small); ``0`` is :class:`UniformRadius`; ``2`` is :class:`UniformVolume` (uniform particle
    volume: most particles are large)."""

    def __init__(self, r_min, r_max, exponent=-3.0):
        self.r_min, self.r_max = _bounds(r_min, r_max)
        self.exponent = V.real("exponent", exponent)

    def sample(self, rng, n):
        u = rng.random(int(n))
        lo, hi, a = self.r_min, self.r_max, self.exponent
        if hi == lo:
            return np.full(int(n), lo)
        if a == -1.0:
            return lo * (hi / lo) ** u
        b = a + 1.0
        return np.clip((lo ** b + u * (hi ** b - lo ** b)) ** (1.0 / b), lo, hi)

    def mean_volume(self):
        lo, hi, a = self.r_min, self.r_max, self.exponent
        if hi == lo:
            return float(_sphere_volume(lo))
        return float(4.0 / 3.0 * math.pi * _moment(lo, hi, a + 3) / _moment(lo, hi, a))

    def __repr__(self):
        return (f"PowerLaw(r_min={self.r_min:g}, r_max={self.r_max:g}, "
                f"exponent={self.exponent:g})")


class _Truncated(SizeDistribution):
    def _draw(self, rng, n):
        raise NotImplementedError

    def sample(self, rng, n):
        n = int(n)
        out = np.empty(0)
        while out.size < n:
            x = self._draw(rng, 2 * (n - out.size) + 8)
            x = x[(x >= self.r_min) & (x <= self.r_max)]
            out = np.concatenate([out, x])
        return out[:n]


class Normal(_Truncated):
    """Normal in radius (mean, std in m), truncated to [r_min, r_max] (default +- 3 std,
    floored at 1e-3 mean)."""

    def __init__(self, mean, std, r_min=None, r_max=None):
        self.mean = V.positive("mean", mean)
        self.std = V.nonnegative("std", std)
        lo = max(self.mean - 3 * self.std, 1e-3 * self.mean) if r_min is None else r_min
        hi = self.mean + 3 * self.std if r_max is None else r_max
        self.r_min, self.r_max = _bounds(lo, hi)
        if not (self.r_min <= self.mean <= self.r_max) and self.std == 0:
            raise ConfigurationError("mean: must lie in [r_min, r_max] when std = 0")

    def _draw(self, rng, n):
        return rng.normal(self.mean, self.std, n)


class LogNormal(_Truncated):
    """log(r) normal: median ``median`` (m), log-std ``sigma``; truncated to [r_min, r_max]
    (default median exp(+-3 sigma))."""

    def __init__(self, median, sigma, r_min=None, r_max=None):
        self.median = V.positive("median", median)
        self.sigma = V.nonnegative("sigma", sigma)
        lo = self.median * np.exp(-3 * self.sigma) if r_min is None else r_min
        hi = self.median * np.exp(3 * self.sigma) if r_max is None else r_max
        self.r_min, self.r_max = _bounds(lo, hi)

    def _draw(self, rng, n):
        return self.median * np.exp(rng.normal(0.0, self.sigma, n))


class Table(SizeDistribution):
    """Discrete distribution: ``radii`` (k,) m with number ``probabilities`` (k,) (normalised).
    ``by="volume"`` reads the probabilities as volume fractions instead."""

    def __init__(self, radii, probabilities, by="number"):
        r0 = np.asarray(radii, float).ravel()
        r = V.positive_array("radii", r0, r0.size)
        p = np.asarray(probabilities, float).ravel()
        if p.shape != r.shape or np.any(~np.isfinite(p)) or np.any(p < 0) or p.sum() <= 0:
            raise ConfigurationError(f"probabilities: expected {r.size} non-negative finite "
                                     "numbers with a positive sum")
        V.choice("by", by, {"number", "volume"})
        if by == "volume":
            p = p / _sphere_volume(r)
        self.radii = r
        self.p = p / p.sum()
        self.r_min, self.r_max = float(r.min()), float(r.max())

    def sample(self, rng, n):
        return self.radii[rng.choice(self.radii.size, size=int(n), p=self.p)]

    def mean_volume(self):
        return float(np.sum(self.p * _sphere_volume(self.radii)))


def make_distribution(spec) -> SizeDistribution:
    """Float -> Mono, (lo, hi) -> UniformRadius, SizeDistribution -> itself."""
    if isinstance(spec, SizeDistribution):
        return spec
    if np.isscalar(spec):
        return Mono(spec)
    try:
        lo, hi = spec
    except (TypeError, ValueError):
        raise ConfigurationError(f"sizes: expected a radius, (r_min, r_max) or a "
                                 f"SizeDistribution, got {spec!r}") from None
    return UniformRadius(lo, hi)
