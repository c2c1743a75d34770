"""The pixel's box response built into the PSF (pqrshear.gmix.pixel)."""

import numpy as np
import pytest

from helpers import stamp
from pqrshear import GMix, Jacobian
from pqrshear import flags as F
from pqrshear.config import config_from_dict
from pqrshear.errors import ConfigError, ModelError
from pqrshear.fitting import fit_galaxy, fit_lm, fit_psf
from pqrshear.gmix.pixel import box_table, pixel_integrated

NSUB = 32  # the truth: a 32 x 32 midpoint sum over each pixel


def _cumulants(points):
    off, w, var = box_table(points)
    m2, m4, m6 = (float(w @ off**k) for k in (2, 4, 6))
    # cumulants of the points plus those of the Gaussian (variance only)
    return m2 + var, m4 - 3 * m2**2, m6 - 15 * m4 * m2 + 30 * m2**3


@pytest.mark.parametrize("points", [2, 3])
def test_box_table_matches_the_box_cumulants(points):
    k2, k4, k6 = _cumulants(points)
    off, w, var = box_table(points)
    assert w.sum() == pytest.approx(1.0, abs=1e-15) and var > 0
    assert k2 == pytest.approx(1 / 12, rel=1e-13)
    assert k4 == pytest.approx(-1 / 120, rel=1e-12)
    if points == 3:
        assert k6 == pytest.approx(1 / 252, rel=1e-9)
    else:
        assert abs(k6 - 1 / 252) > 3e-4  # two points do not reach the sixth cumulant


def test_pixel_integrated_keeps_flux_centroid_and_moments(skew_jacobian):
    psf = GMix([[0.7, 0.1, -0.05, 1.5, 0.1, 1.4], [0.3, 0.1, -0.05, 6.0, 0.3, 5.5]])
    assert pixel_integrated(psf, skew_jacobian, 0) is psf
    for points in (2, 3):
        out = pixel_integrated(psf, skew_jacobian, points)
        assert len(out) == len(psf) * points**2
        assert out.flux == pytest.approx(psf.flux, rel=1e-14)
        np.testing.assert_allclose(out.centroid, psf.centroid, atol=1e-14)
        np.testing.assert_allclose(out.covariance(), psf.covariance(), rtol=1e-13, atol=1e-14)
    # a PSF image sampled on other pixels: its box is removed, the galaxy's is added
    big = Jacobian.from_scale(2.0)
    out = pixel_integrated(psf, Jacobian.from_scale(1.0), 2, psf_jacobian=big)
    np.testing.assert_allclose(out.covariance() - psf.covariance(), -(4 - 1) / 12 * np.eye(2),
                               atol=1e-13)


def test_pixel_integrated_rejects_a_psf_without_a_pixel():
    with pytest.raises(ModelError, match="too small to remove the pixel"):
        pixel_integrated(GMix.gaussian(0.1), Jacobian(), 2)
    with pytest.raises(ValueError, match="must be one of"):
        pixel_integrated(GMix.gaussian(4.0), Jacobian(), 1)


def _exactstamp(model, pars, jac):
    return stamp(model, pars, jac, nsub=NSUB)  # noise-free, weight 1e6


def test_integrated_model_matches_the_pixelised_image(skew_jacobian):
    jac = skew_jacobian.with_origin(16.0, 16.2)
    pars = [0.3, -0.2, 0.2, -0.1, 3.0, 100.0]
    obs = _exactstamp("exp", pars, jac)
    psf = fit_psf(obs.psf).gmix
    gal = GMix.from_model("exp", pars)
    image = obs.pixels.data
    resid = {p: np.abs(gal.convolve(pixel_integrated(psf, jac, p, obs.psf.jacobian))
                       .model_at(obs) - image).max() / image.max() for p in (0, 2, 3)}
    # the paper's pixel-centre model is off by ~2e-4 of the peak; with the box built in
    # what is left is the truth's own 32-point sum (~1e-6)
    assert resid[0] > 1e-4
    assert resid[2] < 3e-6 and resid[3] < 3e-6


@pytest.mark.parametrize("model", ["exp", "dev"])
def test_lm_on_noiseless_stamps_is_exact_with_the_box(model, skew_jacobian):
    jac = skew_jacobian.with_origin(16.0, 16.2)
    truth = np.array([0.3, -0.2, 0.2, -0.1, 3.0, 100.0])
    obs = _exactstamp(model, truth, jac)
    psf = fit_psf(obs.psf).gmix
    err = {}
    for points in (0, 2):
        res = fit_lm(obs, pixel_integrated(psf, jac, points, obs.psf.jacobian), model)
        assert res.flags == 0
        err[points] = np.abs(res.pars[2:5] - truth[2:5]).max()
    # shapes and T: a few 1e-4 off at pixel centres, exact (to the truth's own 32-point
    # sum) with the box in the PSF
    assert err[0] > 1e-4
    assert err[2] < 1e-5


def test_fit_galaxy_pixel_integration(skew_jacobian, rng):
    jac = skew_jacobian.with_origin(16.0, 16.2)
    obs = _exactstamp("exp", [0.0, 0.0, 0.1, 0.0, 3.0, 100.0], jac)
    res = fit_galaxy(obs, "exp", sampler="none", pixel_integration=2)
    assert res.flags == 0 and abs(res.pars[2] - 0.1) < 1.5e-5
    with pytest.raises(ValueError, match="pixel_integration"):
        fit_galaxy(obs, "exp", sampler="none", pixel_integration=4)
    # a given PSF mixture narrower than the pixel: flagged, not a wrong answer
    tiny = fit_galaxy(obs, "exp", sampler="none", psf_gmix=GMix.gaussian(0.05),
                      pixel_integration=2)
    assert tiny.flags & F.PSF_FIT_FAILED and "too small" in tiny.error
    assert tiny.lm is None


def test_config_key_and_hash():
    cfg = config_from_dict({"fit": {"pixel_integration": 0}})
    two = cfg.replace(**{"fit.pixel_integration": 2})
    assert two.hash() != cfg.hash() and config_from_dict({}).fit.pixel_integration == 2
    # the key at 0 leaves the hash of configurations written before it unchanged
    d = cfg.science_dict()
    d["fit"].pop("pixel_integration")
    d["estimate"]["expand"] = "truth"
    d["estimate"].pop("center")
    d.pop("prior")
    d["run"]["measure"] = None
    import hashlib

    from pqrshear.config.schema import canonical_json

    assert hashlib.sha256(canonical_json(d).encode()).hexdigest()[:16] == cfg.hash()
    with pytest.raises(ConfigError, match="fit.pixel_integration"):
        cfg.replace(**{"fit.pixel_integration": 1})
