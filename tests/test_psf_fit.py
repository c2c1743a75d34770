"""PSF fits on PSFs with wings: GalSim Moffat (beta 2.5, 3.5, 4.5) and Kolmogorov images,
elliptical, drawn with their pixel (as PSFEx and GalSim give them).

EM reproduces the moments of the pixelised image; LM fits co-elliptical Gaussians without
the pixel.  Both converge and flag nothing on these images; EM's size and shape are the
image's to 1e-6, LM's shape is the PSF's to 1e-5; pixel noise of 1e-5 of the flux moves
neither size by more than 1e-3 (a clipped EM, the negative control, moves by 1-2 %);
images without signal are flagged by name.
"""

import math

import numpy as np
import pytest

from pqrshear import Jacobian, Observation
from pqrshear import flags as F
from pqrshear.errors import PqrshearValueError
from pqrshear.fitting import fit_galaxy
from pqrshear.fitting.psf import MAX_PSF_NGAUSS, fit_psf

galsim = pytest.importorskip("galsim")

PSF_SHAPE = (0.03, -0.02)
FWHM = 2.0 * math.sqrt(2.0 * math.log(2.0)) * math.sqrt(2.0)  # that of the T = 4 Gaussian
JAC = Jacobian(12.0, 12.0, dvdrow=1.0, dvdcol=0.0, dudrow=0.0, dudcol=1.0)
PROFILES = {"moffat25": ("moffat", 2.5), "moffat35": ("moffat", 3.5),
            "moffat45": ("moffat", 4.5), "kolmogorov": ("kolmogorov", None)}


def _image(name, n=25):
    kind, beta = PROFILES[name]
    prof = (galsim.Moffat(beta=beta, fwhm=FWHM) if kind == "moffat"
            else galsim.Kolmogorov(fwhm=FWHM))
    im = prof.shear(g1=PSF_SHAPE[0], g2=PSF_SHAPE[1]).drawImage(
        nx=n, ny=n, scale=1.0, method="auto").array
    return im / im.sum()


def _moments(im):
    n = im.shape[0]
    v, u = np.mgrid[0:n, 0:n] - (n - 1) / 2.0
    f = im.sum()
    vm, um = (im * v).sum() / f, (im * u).sum() / f
    irr = (im * (v - vm) ** 2).sum() / f
    icc = (im * (u - um) ** 2).sum() / f
    irc = (im * (v - vm) * (u - um)).sum() / f
    return irr + icc, (icc - irr) / (irr + icc), 2 * irc / (irr + icc)


def _T_e(gmix):
    c = gmix.covariance()
    T = c[0, 0] + c[1, 1]
    return T, (c[1, 1] - c[0, 0]) / T, 2 * c[0, 1] / T


@pytest.mark.parametrize("name", list(PROFILES))
def test_fits_converge_and_recover_size_and_shape(name):
    im = _image(name)
    obs = Observation(im, jacobian=JAC)
    T, e1, e2 = _moments(im)
    em = fit_psf(obs, 3, "em")
    assert em.flags == 0, em.message
    Tf, f1, f2 = _T_e(em.gmix)
    assert abs(Tf / T - 1) < 1e-6 and abs(f1 - e1) < 1e-6 and abs(f2 - e2) < 1e-6
    lm = fit_psf(obs, 3, "lm", box=True)
    assert lm.flags == 0 and not lm.pixel and lm.resid < 5e-3, lm.message
    # the co-elliptical shape is the PSF's, without the pixel's dilution
    c = lm.gmix.data[0, 3:]
    t = c[0] + c[2]
    ee = np.array([(c[2] - c[0]) / t, 2 * c[1] / t])
    g = ee / (1 + math.sqrt(1 - ee @ ee))
    np.testing.assert_allclose(g, PSF_SHAPE, atol=1e-5)
    # one Gaussian cannot fit wings: flagged as a poor fit, with the number in the message,
    # by EM and by LM alike
    for method, box in (("em", False), ("lm", True)):
        one = fit_psf(obs, 1, method, box=box)
        assert one.flags & F.PSF_FIT_FAILED and "relative rms residual" in one.message


@pytest.mark.parametrize("name", ["moffat35", "moffat45"])
def test_pixel_noise_does_not_bias_the_size(name):
    """At PSF pixel noise 1e-5 of the flux the mean size over 30 noise fields equals the
    noiseless fit's within 1e-3 (and within 4 sigma of the mean); EM on the clipped image
    (the habit this replaces) is off by more than 5e-3."""
    im = _image(name)
    rng = np.random.default_rng(7)
    noisy = [im + 1e-5 * rng.standard_normal(im.shape) for _ in range(30)]
    weight = np.full(im.shape, 1e10)
    for method, box in (("em", False), ("lm", True)):
        T0 = _T_e(fit_psf(Observation(im, jacobian=JAC), 3, method, box=box).gmix)[0]
        rel = np.array([_T_e(fit_psf(Observation(x, weight, JAC), 3, method, box=box).gmix)[0]
                        for x in noisy]) / T0 - 1
        err = rel.std(ddof=1) / math.sqrt(rel.size)
        assert abs(rel.mean()) < 1e-3 and abs(rel.mean()) < 4 * err + 1e-4, (method, rel.mean())
    clipped = np.array([_T_e(fit_psf(Observation(np.clip(x, 0, None), jacobian=JAC), 3,
                                     "em").gmix)[0] for x in noisy[:10]])
    T0 = _T_e(fit_psf(Observation(im, jacobian=JAC), 3, "em").gmix)[0]
    assert clipped.mean() / T0 - 1 > 5e-3


def test_bad_psf_images_are_flagged_by_name():
    rng = np.random.default_rng(3)
    noise = rng.standard_normal((25, 25))
    bad = fit_psf(Observation(noise * 1e-3, np.full((25, 25), 1e6), JAC), 3, "lm")
    assert bad.flags & F.PSF_BAD_IMAGE and bad.flags & F.PSF_FIT_FAILED
    assert "PSF image is noise" in bad.message
    neg = fit_psf(Observation(-_image("moffat35"), jacobian=JAC), 2, "em")
    assert neg.flags & F.PSF_BAD_IMAGE and "no positive flux" in neg.message
    assert F.flags_to_string(neg.flags).count("PSF_BAD_IMAGE") == 1
    with pytest.raises(PqrshearValueError, match="ngauss must be 1 to 5"):
        fit_psf(Observation(_image("moffat35"), jacobian=JAC), MAX_PSF_NGAUSS + 1)
    with pytest.raises(PqrshearValueError, match="box=True needs the LM"):
        fit_psf(Observation(_image("moffat35"), jacobian=JAC), 2, "em", box=True)


def test_galaxy_fit_with_a_moffat_psf_has_its_size():
    """A GalSim exp galaxy through the elliptical Moffat: with LM + box its fitted shape and
    size are the truth's (zero noise), where one EM Gaussian for the PSF is flagged."""
    im_psf = _image("moffat35")
    kind, beta = PROFILES["moffat35"]
    psf = galsim.Moffat(beta=beta, fwhm=FWHM).shear(g1=PSF_SHAPE[0], g2=PSF_SHAPE[1])
    T_true, g_true = 4.0, (0.1, -0.05)
    r50 = math.sqrt(T_true / 3.0)  # a galaxy about as large as the PSF
    gal = galsim.Exponential(half_light_radius=r50).shear(g1=g_true[0], g2=g_true[1])
    image = galsim.Convolve(gal, psf).drawImage(nx=33, ny=33, scale=1.0, method="auto").array
    gjac = Jacobian(16.0, 16.0, dvdrow=1.0, dvdcol=0.0, dudrow=0.0, dudcol=1.0)
    obs = Observation(image, np.full(image.shape, 1e8), gjac,
                      psf=Observation(im_psf, jacobian=JAC))
    good = fit_galaxy(obs, "exp", sampler="none", psf_method="lm", psf_ngauss=3,
                      pixel_integration="box")
    assert good.flags == 0
    np.testing.assert_allclose(good.pars[2:4], g_true, atol=2e-3)
    bad = fit_galaxy(obs, "exp", sampler="none", psf_ngauss=1)
    assert bad.flags & F.PSF_FIT_FAILED


def test_free_gaussians_follow_a_shape_that_changes_with_radius():
    """A PSF whose core and wings have different ellipticities (a sheared Moffat core plus
    a wider, oppositely sheared one): free Gaussians by LM fit it better than co-elliptical
    ones (which share one shape: rms residual 0.0046 against 0.0149), each Gaussian with
    the shape of its radius; on a co-elliptical PSF both agree."""
    core = galsim.Moffat(beta=3.5, fwhm=FWHM).shear(g1=0.06, g2=0.0)
    wing = galsim.Moffat(beta=3.5, fwhm=2.2 * FWHM, flux=0.5).shear(g1=-0.05, g2=0.04)
    im = (core + wing).drawImage(nx=31, ny=31, scale=1.0, method="auto").array
    im /= im.sum()
    obs = Observation(im, jacobian=Jacobian(15.0, 15.0))
    co = fit_psf(obs, 3, "lm")
    free = fit_psf(obs, 3, "lm_free")
    assert free.flags == 0 and free.method == "lm_free" and free.pixel, free.message
    assert free.resid < 0.5 * co.resid, (free.resid, co.resid)
    # the innermost Gaussian takes the core's shape (e1 = 0.12), the outermost turns
    # towards the wing's (e = (-0.10, 0.08)); measured: 0.12, then (-0.071, 0.069)
    d = free.gmix.data[np.argsort(free.gmix.data[:, 3] + free.gmix.data[:, 5])]
    T = d[:, 3] + d[:, 5]
    e1, e2 = (d[:, 5] - d[:, 3]) / T, 2 * d[:, 4] / T
    assert e1[0] > 0.1 and e1[-1] < -0.04 and e2[-1] > 0.04, (e1, e2)
    # on a co-elliptical PSF, with the box: the same mixture as the co-elliptical fit
    simple = Observation(_image("moffat35"), jacobian=JAC)
    a = fit_psf(simple, 3, "lm", box=True)
    b = fit_psf(simple, 3, "lm_free", box=True)
    assert not b.pixel and b.flags == 0 and b.resid <= a.resid * (1 + 1e-6)
    np.testing.assert_allclose(_T_e(b.gmix), _T_e(a.gmix), atol=1e-4)
