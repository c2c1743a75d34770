import numpy as np
import pytest

from pqrshear.errors import ShapeRangeError
from pqrshear.shapes import e_to_g, g_to_e, rotate_shape, shear_shape, unshear_shape


def _shear_matrix(g1, g2):
    # area-preserving shear matrix of a reduced shear g (acting on (x, y) = (u, v))
    f = 1.0 / np.sqrt(1 - g1 * g1 - g2 * g2)
    return f * np.array([[1 + g1, g2], [g2, 1 - g1]])


def _g_of_cov(c):
    # (x, y) covariance -> reduced shear
    T = c[0, 0] + c[1, 1]
    e1 = (c[0, 0] - c[1, 1]) / T
    e2 = 2 * c[0, 1] / T
    return e_to_g(e1, e2)


def test_composition_matches_matrix_product(rng):
    """g = (g0 + s)/(1 + conj(s) g0) is the shape of S(s) S(g0) applied to a circle."""
    for _ in range(20):
        g0 = rng.uniform(-0.5, 0.5, 2)
        s = rng.uniform(-0.2, 0.2, 2)
        m = _shear_matrix(*s) @ _shear_matrix(*g0)
        want = _g_of_cov(m @ m.T)
        got = shear_shape(g0[0], g0[1], s[0], s[1])
        np.testing.assert_allclose(got, want, atol=1e-12)


def test_inverse_and_not_commutative(rng):
    g1, g2 = rng.uniform(-0.6, 0.6, (2, 1000)) / np.sqrt(2)
    s1, s2 = 0.05, -0.03
    b1, b2 = unshear_shape(*shear_shape(g1, g2, s1, s2), s1, s2)
    np.testing.assert_allclose(b1, g1, atol=1e-14)
    np.testing.assert_allclose(b2, g2, atol=1e-14)
    # shear then shape differs from shape then shear for non-aligned shears
    a = shear_shape(0.3, 0.0, 0.0, 0.2)
    b = shear_shape(0.0, 0.2, 0.3, 0.0)
    assert not np.allclose(a, b)


def test_g_e_roundtrip_and_galsim():
    galsim = pytest.importorskip("galsim")
    for g1, g2 in [(0.1, 0.0), (0.3, -0.4), (-0.7, 0.2), (0.0, 0.0)]:
        e1, e2 = g_to_e(g1, g2)
        s = galsim.Shear(g1=g1, g2=g2)
        np.testing.assert_allclose([e1, e2], [s.e1, s.e2], atol=1e-14)
        np.testing.assert_allclose(e_to_g(e1, e2), [g1, g2], atol=1e-14)


def test_rotation():
    g1, g2 = rotate_shape(0.3, 0.0, np.pi / 2)  # 90 degrees flips the sign
    np.testing.assert_allclose([g1, g2], [-0.3, 0.0], atol=1e-15)
    g1, g2 = rotate_shape(0.3, 0.0, np.pi / 4)
    np.testing.assert_allclose([g1, g2], [0.0, 0.3], atol=1e-15)


@pytest.mark.parametrize("func", [shear_shape, unshear_shape])
def test_bad_shapes_raise(func):
    with pytest.raises(ShapeRangeError, match=r"\|g\| < 1"):
        func(np.array([0.1, 1.0]), np.array([0.0, 0.0]), 0.0, 0.0)
    with pytest.raises(ShapeRangeError, match="shear"):
        func(0.1, 0.0, 0.8, 0.8)
    with pytest.raises(ShapeRangeError):
        func(np.nan, 0.0, 0.0, 0.0)
    with pytest.raises(ValueError):  # subclasses the builtin
        g_to_e(1.2, 0.0)
