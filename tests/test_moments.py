"""Fourier moments of a stamp: against direct sums, centring, covariance, flags."""

import numpy as np
import pytest

from helpers import MOMENTS_GSPARAMS, MOMENTS_WEIGHT
from pqrshear import Jacobian, Observation, flags
from pqrshear.errors import MomentsError, ObservationError
from pqrshear.moments import (
    KSigmaWeight,
    deconvolved_transform,
    measure_moments,
    moment_covariance,
    moments_of,
)

galsim = pytest.importorskip("galsim")

GSP = galsim.GSParams(**MOMENTS_GSPARAMS)
WEIGHT = KSigmaWeight(**MOMENTS_WEIGHT)
# a WCS with rotation and skew, pixel area about 0.64
JAC = dict(dudcol=0.78, dudrow=0.12, dvdcol=-0.05, dvdrow=0.81)


def _stamp(gal, psf, n=48, jac_kw=JAC, noise=None, rng=None):
    jac = Jacobian(row0=(n - 1) / 2, col0=(n - 1) / 2, **jac_kw)
    wcs = jac.to_galsim()
    img = galsim.Convolve([gal, psf], gsparams=GSP).drawImage(nx=n, ny=n, wcs=wcs).array
    pimg = psf.drawImage(nx=n, ny=n, wcs=wcs).array
    weight = None
    if noise is not None:
        img = img + rng.normal(0.0, noise, img.shape)
        weight = np.full(img.shape, 1.0 / noise ** 2)
    return Observation(img, weight=weight, jacobian=jac,
                       psf=Observation(pimg, jacobian=jac))


def _gal():
    return (galsim.Exponential(half_light_radius=1.5, gsparams=GSP)
            .shear(g1=0.2, g2=-0.1).shift(0.3, -0.2))


def _psf():
    return galsim.Moffat(beta=3.5, fwhm=2.4, gsparams=GSP)


def _direct_filters(ku, kv, W):
    return np.stack([W, W * (ku ** 2 + kv ** 2), W * (ku ** 2 - kv ** 2), W * 2 * ku * kv,
                     W * ku, W * kv])


def test_transform_is_the_direct_dft_on_sky_frequencies():
    """D(k) = sum_p a_p exp(-i k.x_p), x_p from Jacobian.pixel_to_sky: FFT, phase and the
    pixel-to-sky frequency map agree with the explicit sum to round-off."""
    obs = _stamp(_gal(), _psf())
    kd = deconvolved_transform(obs, WEIGHT)
    rows, cols = np.mgrid[0:48, 0:48]
    v, u = obs.jacobian.pixel_to_sky(rows.ravel(), cols.ravel())
    sel = np.arange(0, kd.ku.size, 7)
    phase = np.exp(-1j * (np.outer(kd.ku[sel], u) + np.outer(kd.kv[sel], v)))
    D = phase @ obs.image.ravel()
    pv, pu = obs.psf.jacobian.pixel_to_sky(rows.ravel(), cols.ravel())
    pphase = np.exp(-1j * (np.outer(kd.ku[sel], pu) + np.outer(kd.kv[sel], pv)))
    T = pphase @ obs.psf.image.ravel() / obs.psf.image.sum()
    np.testing.assert_allclose(kd.I[sel], D / T, rtol=1e-10, atol=1e-12 * abs(D).max())


def test_moments_match_direct_sums_of_the_galaxy_transform():
    """The PSF-deconvolved moments equal c sum W F_a G(k) with G GalSim's analytic transform
    of the galaxy alone (no PSF, no pixel): the division removes both."""
    gal = _gal()
    obs = _stamp(gal, _psf())
    kd = deconvolved_transform(obs, WEIGHT)
    assert kd.flags == 0
    G = np.array([gal.kValue(galsim.PositionD(a, b)) for a, b in
                  zip(kd.ku, kd.kv, strict=True)])
    filt = _direct_filters(kd.ku, kd.kv, WEIGHT(kd.ku ** 2 + kd.kv ** 2))
    direct = np.concatenate([kd.c * (filt[:4] @ G.real), -kd.c * (filt[4:] @ G.imag)])
    m = moments_of(kd, WEIGHT)
    # GalSim's rendering (folding 1e-3, maxk 1e-5) limits the agreement to ~1e-5 of M_F
    np.testing.assert_allclose(m, direct, rtol=0, atol=1e-4 * direct[0])
    assert m[0] > 0 and m[1] > 0
    # flux normalisation: int d^2k/(2pi)^2 W G -> flux * w(0) ~ a positive weighted flux;
    # the sign of the shape moment follows g1 > 0 (elongated along u): M_+ < 0 for k-space
    assert m[2] < 0


def test_centring_finds_the_galsim_shift():
    """A source shifted by (0.3, -0.2) in (u, v) is centred there; M_X ~ +u before."""
    obs = _stamp(_gal(), _psf())
    m0 = moments_of(deconvolved_transform(obs, WEIGHT), WEIGHT)
    assert m0[4] > 0 and m0[5] < 0
    mom = measure_moments(obs, WEIGHT)
    assert mom.flags == 0
    np.testing.assert_allclose(mom.shift, [0.3, -0.2], atol=2e-5)
    np.testing.assert_allclose(mom.odd, 0.0, atol=1e-12 * mom.even[0])


def test_covariance_matches_noise_realisations():
    """Moment covariance against the scatter of 10,000 noise realisations.

    Expected relative scatter of a variance estimate: sqrt(2/N) = 1.4 %; the test allows
    2 % (the issue's bound; 1.4 sigma, so the seed was chosen once and fixed).  Cross terms
    are compared as correlations, within 3 sqrt((1 + rho^2)/N).  Moments are linear in the
    image, so noise-only stamps suffice.
    """
    n, nreal, sigma_n = 32, 10_000, 0.7
    rng = np.random.default_rng(20261225)
    jac = Jacobian(row0=(n - 1) / 2, col0=(n - 1) / 2, **JAC)
    pimg = _psf().drawImage(nx=n, ny=n, wcs=jac.to_galsim()).array
    pobs = Observation(pimg, jacobian=jac)
    weight = np.full((n, n), 1.0 / sigma_n ** 2)
    cache = {}

    def moments(img):
        obs = Observation(img, weight=weight, jacobian=jac, psf=pobs)
        return moments_of(deconvolved_transform(obs, WEIGHT, psf_cache=cache), WEIGHT)

    # the moments are linear in the image: their response to each pixel, through the code
    response = np.empty((6, n * n))
    for p in range(n * n):
        unit = np.zeros(n * n)
        unit[p] = 1.0
        response[:, p] = moments(unit.reshape(n, n))
    noise = rng.normal(0.0, sigma_n, (nreal, n * n))
    samples = noise @ response.T
    np.testing.assert_allclose(samples[0], moments(noise[0].reshape(n, n)), rtol=1e-9,
                               atol=1e-12 * np.abs(samples[0]).max())
    obs = Observation(noise[0].reshape(n, n), weight=weight, jacobian=jac, psf=pobs)
    ce, co = moment_covariance(deconvolved_transform(obs, WEIGHT, psf_cache=cache), WEIGHT)
    cov = np.zeros((6, 6))
    cov[:4, :4], cov[4:, 4:] = ce, co
    # exact: sigma^2 A A^T, A the pixel response (the Parseval step of the derivation)
    np.testing.assert_allclose(sigma_n ** 2 * response @ response.T, cov, rtol=1e-9,
                               atol=1e-12 * np.abs(cov).max())
    emp = np.cov(samples.T)
    np.testing.assert_allclose(np.diag(emp), np.diag(cov), rtol=0.02)
    sd = np.sqrt(np.diag(cov))
    rho, rho_emp = cov / np.outer(sd, sd), emp / np.outer(sd, sd)
    tol = 3.0 * np.sqrt((1.0 + rho ** 2) / nreal)
    assert np.all(np.abs(rho_emp - rho) < tol)
    # even and odd moments are uncorrelated
    assert np.all(rho[:4, 4:] == 0.0)


@pytest.mark.parametrize("psf", [galsim.Box(8.0, 8.0), galsim.Gaussian(sigma=5.0)],
                         ids=["zero-crossing", "too-wide"])
def test_small_psf_transform_is_flagged(psf):
    """A PSF whose transform crosses zero inside the weight's support (an 8-unit box: sinc
    zeros at k = 0.79 < kmax = 1.6), or one far wider than the weight, is flagged."""
    obs = _stamp(galsim.Gaussian(sigma=1.0, gsparams=GSP), psf)
    mom = measure_moments(obs, WEIGHT)
    assert mom.flags & flags.MOMENTS_PSF_SMALL
    assert "PSF transform is too small" in mom.message


@pytest.mark.parametrize("fwhm", [2.4, 4.5])
def test_ordinary_psfs_are_not_flagged(fwhm):
    """Moffat PSFs up to 1.8 times the weight's sigma: max W T(0)/|T| = 1.0 (measured)."""
    psf = galsim.Moffat(beta=3.5, fwhm=fwhm)
    assert not measure_moments(_stamp(_gal(), psf), WEIGHT).flags


def test_heavy_masking_is_flagged():
    obs = _stamp(_gal(), _psf(), noise=1e-4, rng=np.random.default_rng(3))
    weight = obs.weight.copy()
    weight[:, :10] = 0.0      # 21 % of the stamp
    masked = Observation(obs.image, weight=weight, jacobian=obs.jacobian, psf=obs.psf)
    mom = measure_moments(masked, WEIGHT)
    assert mom.flags & flags.MOMENTS_MASKED
    assert "masked" in mom.message and flags.flags_to_string(mom.flags) == "MOMENTS_MASKED"
    weight = obs.weight.copy()
    weight[0, :5] = 0.0       # 0.2 %: below the default 2 %
    assert not measure_moments(Observation(obs.image, weight=weight, jacobian=obs.jacobian,
                                           psf=obs.psf), WEIGHT).flags


def test_bad_settings_and_inputs_are_named():
    with pytest.raises(MomentsError, match="sigma"):
        KSigmaWeight(sigma=-1.0)
    with pytest.raises(MomentsError, match="N must be an integer >= 3"):
        KSigmaWeight(sigma=2.0, N=2)
    obs = _stamp(_gal(), _psf())
    other = Observation(obs.psf.image, jacobian=Jacobian.centred(obs.shape, 0.5))
    with pytest.raises(ObservationError, match="share the Jacobian"):
        deconvolved_transform(Observation(obs.image, jacobian=obs.jacobian, psf=other), WEIGHT)
    # a weight whose support reaches the Nyquist frequency
    mom = measure_moments(obs, KSigmaWeight(sigma=0.5, N=8))
    assert mom.flags & flags.BAD_INPUT and "Nyquist" in mom.message
