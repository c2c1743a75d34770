"""The pixel's box response (pqrshear.gmix.pixel): its cumulants on every convolved
Gaussian, and the copies of the PSF components, against the truth summed over 32 x 32
points per pixel."""

import numpy as np
import pytest

from helpers import assert_lm_jacobian, stamp
from pqrshear import GMix, Jacobian
from pqrshear import flags as F
from pqrshear.config import config_from_dict
from pqrshear.errors import ConfigError, ModelError
from pqrshear.fitting import fit_galaxy, fit_lm, fit_psf
from pqrshear.gmix import Likelihood
from pqrshear.gmix.pixel import BOX_SERIES, box_table, pixel_integrated, prepare_psf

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


def test_box_series_constants_are_the_box_cumulants():
    c4, c6, amax, b2 = BOX_SERIES
    assert c4 == pytest.approx(-1 / 120 / 24, rel=1e-15)   # kappa4 / 4!
    assert c6 == pytest.approx(1 / 252 / 720, rel=1e-15)   # kappa6 / 6!
    assert b2 == pytest.approx((1 / 240) ** 0.5, rel=1e-15) and amax == 1.0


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
    psf_b, box = prepare_psf(psf, jac, "box", obs.psf.jacobian)
    like = Likelihood("exp", obs, psf_b, box=box)
    resid["box"] = np.abs(like.model_pixels(pars) - image).max() / image.max()
    # the paper's pixel-centre model is off by ~2e-4 of the peak; with the box, as copies
    # or from its cumulants, what is left is below 1e-6 (the 32-point truth's own error
    # is ~2e-7)
    assert resid[0] > 1e-4
    assert resid[2] < 1e-6 and resid[3] < 1e-6 and resid["box"] < 1e-6


@pytest.mark.parametrize("model", ["exp", "dev"])
def test_box_as_accurate_as_the_copies(model, skew_jacobian):
    """Against the truth the cumulant series is within the 2 x 2 copies' error (they
    differ in the sixth cumulant and beyond), on a noiseless and on a noisy stamp."""
    jac = skew_jacobian.with_origin(16.0, 16.2)
    pars = np.array([0.3, -0.2, 0.2, -0.1, 3.0, 100.0])
    obs = stamp(model, pars, jac, nsub=NSUB)
    psf = fit_psf(obs.psf).gmix
    image = obs.pixels.data
    two = Likelihood(model, obs, pixel_integrated(psf, jac, 2, obs.psf.jacobian))
    three = Likelihood(model, obs, pixel_integrated(psf, jac, 3, obs.psf.jacobian))
    psf_b, _ = prepare_psf(psf, jac, "box", obs.psf.jacobian)
    box = Likelihood(model, obs, psf_b, box=True)
    err = {name: np.abs(like.model_pixels(pars) - image).max() / image.max()
           for name, like in (("two", two), ("three", three), ("box", box))}
    assert err["box"] < 1.2 * err["two"] and err["box"] < 1e-6
    assert np.abs(box.model_pixels(pars) - three.model_pixels(pars)).max() < 4e-7 * image.max()
    # log-likelihoods on a noisy stamp: the box and the copies differ by far less than
    # the paper's model does from either
    noisy = stamp(model, pars, jac, noise=0.05, rng=np.random.default_rng(2))
    zero = Likelihood(model, noisy, psf)
    two = Likelihood(model, noisy, pixel_integrated(psf, jac, 2, obs.psf.jacobian))
    box = Likelihood(model, noisy, psf_b, box=True)
    for p in (pars, pars + [0.1, 0, 0.05, 0.02, -0.4, 3.0]):
        assert abs(box(p) - two(p)) < 1e-2 * abs(zero(p) - two(p))


@pytest.mark.parametrize("mode", [0, "box"])
def test_lm_derivatives_with_the_box(mode, skew_jacobian):
    jac = skew_jacobian.with_origin(16.0, 16.2)
    pars = np.array([0.3, -0.2, 0.2, -0.1, 3.0, 100.0])
    obs = stamp("dev", pars, jac, nsub=8)
    psf, box = prepare_psf(fit_psf(obs.psf).gmix, jac, mode, obs.psf.jacobian)
    like = Likelihood("dev", obs, psf, box=box)
    assert_lm_jacobian(like, pars + np.array([0.05, -0.03, 0.02, 0.03, 0.2, 2.0]))


def test_narrow_components_take_the_copies():
    """A convolved Gaussian narrower than a pixel (a narrow PSF core) is beyond the
    series; the kernel evaluates it as the 2 x 2 copies, equal to pixel_integrated's."""
    jac = Jacobian.centred((25, 25))
    psf = GMix([[0.6, 0, 0, 0.35, 0.02, 0.33], [0.4, 0, 0, 3.0, 0.1, 2.8]])
    obs = stamp("gauss", np.array([0.2, 0.1, 0.1, 0.0, 0.3, 100.0]), jac, shape=(25, 25))
    pars = np.array([0.2, 0.1, 0.1, 0.0, 0.3, 100.0])
    two = Likelihood("gauss", obs, pixel_integrated(psf, jac, 2)).model_pixels(pars)
    psf_b, _ = prepare_psf(psf, jac, "box")
    box = Likelihood("gauss", obs, psf_b, box=True).model_pixels(pars)
    # the narrow component (A ~ 1.5) is the copies exactly; the wide one the series
    wide = Likelihood("gauss", obs, GMix(psf.data[1:]), box=True).model_pixels(pars) * 0.4
    narrow = Likelihood("gauss", obs, pixel_integrated(GMix(psf.data[:1]), jac, 2)) \
        .model_pixels(pars) * 0.6
    np.testing.assert_allclose(box, wide + narrow, rtol=0, atol=1e-12 * pars[5])
    assert np.abs(box - two).max() < 1e-5 * two.max()


@pytest.mark.parametrize("model", ["exp", "dev"])
def test_lm_on_noiseless_stamps_is_exact_with_the_box(model, skew_jacobian):
    jac = skew_jacobian.with_origin(16.0, 16.2)
    truth = np.array([0.3, -0.2, 0.2, -0.1, 3.0, 100.0])
    obs = _exactstamp(model, truth, jac)
    psf = fit_psf(obs.psf).gmix
    err = {}
    for points in (0, 2, "box"):
        psf_p, box = prepare_psf(psf, jac, points, obs.psf.jacobian)
        res = fit_lm(obs, psf_p, model, box=box)
        assert res.flags == 0
        err[points] = np.abs(res.pars[2:5] - truth[2:5]).max()
    # shapes and T: a few 1e-4 off at pixel centres, exact (to the truth's own 32-point
    # sum) with the box
    assert err[0] > 1e-4
    assert err[2] < 1e-5 and err["box"] < 1e-5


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
    assert two.hash() != cfg.hash() and config_from_dict({}).fit.pixel_integration == "box"
    # the key at 0 leaves the hash of configurations written before it unchanged
    d = cfg.science_dict()
    d["estimate"]["expand"] = "truth"
    from pqrshear.config.compat import NEW_FLAGS

    d["estimate"]["drop_flags"] = [f for f in d["estimate"]["drop_flags"] if f not in NEW_FLAGS]
    for key in ("fit.pixel_integration", "fit.psf_fit", "fit.psf_maxiter", "fit.psf_tol",
                "sim.paired_shear", "sim.psf", "sim.psf_beta", "sim.psf_shape",
                "sim.psf_noise", "estimate.center", "sim.n_epochs", "sim.epoch_psf_T_scatter",
                "sim.epoch_psf_shape_sd", "sim.wcs_distortion", "sim.mask_fraction",
                "sim.bulge_fraction"):
        section, name = key.split(".")
        d[section].pop(name)
    # today's default target is not the neutral likelihood: it stays in the hash
    assert d["fit"]["isample"]["target"] == "posterior"
    d.pop("prior")
    d.pop("method")  # the model fit, hash-neutral like the keys above
    d.pop("moments")  # the moment method's section: out of the hash with method fit
    d["run"]["measure"] = None
    import hashlib

    from pqrshear.config.schema import canonical_json

    assert hashlib.sha256(canonical_json(d).encode()).hexdigest()[:16] == cfg.hash()
    with pytest.raises(ConfigError, match="fit.pixel_integration"):
        cfg.replace(**{"fit.pixel_integration": 1})


@pytest.mark.parametrize("n", [21, 41, 64, 101])
def test_box_series_is_bounded_on_large_stamps(n):
    """The box's cumulant series grows like exp(+c6 z^6) far from a Gaussian's centre; it
    is applied only inside the tail cut-off, so the model of a 41 to 101 pixel stamp
    is the model of a 21 pixel one (it was 1e36 at 41 pixels and inf at 64)."""
    jac = Jacobian((n - 1) / 2, (n - 1) / 2)
    from pqrshear import Observation

    like = Likelihood("gauss", Observation(np.zeros((n, n)), jacobian=jac),
                      GMix.gaussian(1.9), box=True)
    model = like.model_pixels(np.array([0.0, 0.0, 0.0, 0.0, 0.2, 1.0]))
    assert np.all(np.isfinite(model)) and model.max() < 0.16  # the peak: 1 / (2 pi 1.05)
    assert model.sum() == pytest.approx(1.0, abs=1e-5)


def test_lm_with_the_box_is_exact_on_a_large_stamp(skew_jacobian):
    """A noiseless exp galaxy on a 64 x 64 stamp (a MEDS-sized cutout) with the box: LM
    recovers the truth (it stopped far from it, flags 0, before the bound above)."""
    jac = skew_jacobian.with_origin(31.7, 32.2)
    pars = np.array([0.2, -0.1, 0.2, -0.15, 6.0, 300.0])
    obs = stamp("exp", pars, jac, shape=(64, 64), nsub=8)
    psf, box = prepare_psf(fit_psf(obs.psf, 1, "lm", box=True).gmix, jac, "box",
                           obs.psf.jacobian, has_pixel=False)
    fit = fit_lm(obs, psf, model="exp", box=box)
    assert fit.flags == 0
    np.testing.assert_allclose(fit.pars, pars, atol=2e-3 * np.abs(pars).max())
