import pickle

import numpy as np
import pytest

from pqrshear import Jacobian, Observation
from pqrshear.errors import JacobianError, MissingPSFError, ObservationError


def test_big_endian_converted_and_read_only():
    im = np.arange(12, dtype=">f4").reshape(3, 4)
    obs = Observation(im, np.ones((3, 4), dtype=">f8"))
    assert obs.image.dtype == np.float64 and obs.image.dtype.isnative
    assert not obs.image.flags.writeable and not obs.weight.flags.writeable
    with pytest.raises(ValueError):
        obs.image[0, 0] = 1.0
    im[0, 0] = 99  # a copy was taken
    assert obs.image[0, 0] == 0


@pytest.mark.parametrize(
    "image, weight, match",
    [
        (np.ones(5), None, "2-D"),
        (np.ones((3, 3)), np.ones((3, 4)), "does not match"),
        (np.array([[1.0, np.nan], [0, 0]]), None, "non-finite"),
        (np.array([[1.0, np.inf], [0, 0]]), None, "non-finite"),
        (np.ones((2, 2)), np.array([[1.0, -1.0], [1, 1]]), ">= 0"),
        (np.ones((2, 2)), np.zeros((2, 2)), "zero everywhere"),
        (np.ones((2, 2)), np.array([[1.0, np.nan], [1, 1]]), "weight has"),
        (np.ones((2, 2), dtype=complex), None, "real numeric"),
        (None, None, "required"),
    ],
)
def test_bad_inputs_named(image, weight, match):
    with pytest.raises(ObservationError, match=match):
        Observation(image, weight)


def test_jacobian_checks():
    with pytest.raises(JacobianError, match="determinant"):
        Jacobian(dvdrow=1, dvdcol=2, dudrow=0.5, dudcol=1)
    with pytest.raises(JacobianError, match="finite"):
        Jacobian(row0=np.nan)
    with pytest.raises(JacobianError, match="pqrshear.Jacobian"):
        Observation(np.ones((2, 2)), jacobian="unit")
    with pytest.raises(ObservationError, match="psf must be an Observation"):
        Observation(np.ones((2, 2)), psf=np.ones((2, 2)))
    with pytest.raises(MissingPSFError):
        Observation(np.ones((2, 2))).require_psf()


def test_jacobian_roundtrips(skew_jacobian):
    pytest.importorskip("galsim")
    j = skew_jacobian
    back = Jacobian.from_galsim(j.to_galsim(), row0=j.row0, col0=j.col0)
    assert back == j
    gw = j.to_galsim()
    # GalSim: x is column (u), y is row (v)
    assert gw.dudx == j.dudcol and gw.dvdy == j.dvdrow
    np.testing.assert_allclose(gw.pixelArea(), j.area)
    r, c = j.sky_to_pixel(*j.pixel_to_sky(3.2, 7.7))
    np.testing.assert_allclose([r, c], [3.2, 7.7])
    assert pickle.loads(pickle.dumps(j)) == j


def test_pixels_layout(skew_jacobian):
    w = np.ones((5, 6))
    w[1, 2] = 0.0
    w[3, :] = 0.0
    im = np.arange(30.0).reshape(5, 6)
    obs = Observation(im, w * 4.0, skew_jacobian)
    pix = obs.pixels
    assert pix.npix == 30 - 1 - 6
    assert pix.row_start.tolist() == [0, 6, 11, 17, 17, 23]
    np.testing.assert_array_equal(pix.data, im[w > 0])
    np.testing.assert_allclose(pix.sqrtw, 2.0)
    v, u = skew_jacobian.pixel_to_sky(pix.rows, pix.cols)
    np.testing.assert_allclose(pix.v, v)
    np.testing.assert_allclose(pix.u, u)
    back = pickle.loads(pickle.dumps(obs))
    np.testing.assert_array_equal(back.image, obs.image)
    assert not back.image.flags.writeable
