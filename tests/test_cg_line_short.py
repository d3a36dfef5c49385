"""The contact-stress line integral on a 1D grid for nearly perpendicular branch vectors.

A contact whose branch vector is almost normal to the resolved axis (a horizontal contact on a
Z grid) spans a tiny interval dz along the axis; int_0^1 phi(Z - z(s)) ds is then the
Lucy function at the midpoint plus the midpoint rule's dz^2/24 phi''. Antiderivative
differences over dz lose digits there (2.6e-5 relative at dz = 5e-11 before the
piece-by-piece form).
"""
import numpy as np
import pytest

from pydpm._ext import cg as _k
from pydpm.cg.functions import Lucy

C = 0.4e-3                                   # cutoff (m)


def _line(rz):
    f = Lucy(cutoff=C)
    a = np.array([[0.0, 0.0, 0.5e-3]])
    b = np.array([[1e-3, 0.0, 0.5e-3 + rz]])  # long in x (averaged), short in z
    gmin, gh, n = np.array([0.013e-3]), np.array([0.1e-3]), 10
    out = np.zeros((n, 1))
    _k.line_sum(a, b, np.ones((1, 1)), np.array([2], np.int32), gmin, gh,
                np.array([n], np.int32), f.ftype, C, f.width, 1.0, out, np.zeros((1, 1, 3)),
                False)
    r = np.abs(gmin[0] + gh[0] * np.arange(n) - (0.5e-3 + 0.5 * rz)) / C
    # unnormalised Lucy 1 - 6 r^2 + 8 r^3 - 3 r^4 at the midpoint, plus dz^2/24 times its
    # second derivative (the next term, dz^4/1920 times the fourth, is below 2e-16 for dz <= 1e-7)
    ref = (1 + 3 * r) * (1 - r) ** 3 + rz ** 2 / 24 * (-12 + 48 * r - 36 * r ** 2) / C ** 2
    return out[:, 0], np.where(r < 1, ref, 0.0)


@pytest.mark.parametrize("rz", [0.0, 5e-11, -5e-11, 1e-9, 1e-7])
def test_short_segment_equals_the_midpoint_value(rz):
    out, ref = _line(rz)
    inside = ref > 0.05                      # relative rounding grows where phi -> 0
    assert inside.sum() >= 5
    np.testing.assert_allclose(out[inside], ref[inside], rtol=1e-12)
    assert np.all(out[ref == 0.0] == 0.0)
