import pickle

import numpy as np
import pytest

import naive
from pqrshear import GMix, Jacobian, Observation
from pqrshear.errors import ModelError, ShapeRangeError
from pqrshear.gmix import MODELS, Likelihood, loglike_batch
from pqrshear.gmix._fastexp import CHI2_MAX, CHI2_TAPER_START, fast_exp, tapered_gauss

galsim = pytest.importorskip("galsim")


@pytest.mark.parametrize("model", sorted(MODELS))
def test_tables_normalised(model):
    p, f = MODELS[model]
    assert abs(p.sum() - 1) < 1e-7
    assert abs((p * f).sum() - 1) < 1e-7
    assert len(p) == {"gauss": 1, "exp": 6, "dev": 10}[model]


def test_bulge_disk_tables():
    """``bd:F``: the exp and dev mixtures, flux fractions 1 - F and F, the bulge's r50 half
    the disk's, normalised like the others; F = 0 is exp and F = 1 is dev (its sizes
    rescaled); bad fractions are refused by name."""
    from pqrshear.gmix.models import BULGE_R50_RATIO, T_OVER_R50_SQ, model_table

    for f in (0.0, 0.3, 1.0):
        p, fac = model_table(f"bd:{f}")
        assert len(p) == 16 and abs(p.sum() - 1) < 1e-7 and abs((p * fac).sum() - 1) < 1e-7
        g = GMix.from_model(f"bd:{f}", (0.1, 0.0, 0.2, -0.1, 4.0, 10.0))
        np.testing.assert_allclose(g.moments(), [4.0, 0.2, -0.1], rtol=1e-6, atol=1e-7)
    p, fac = model_table("bd:0.0")
    np.testing.assert_allclose(p[:6], MODELS["exp"][0])
    np.testing.assert_allclose(fac[:6], MODELS["exp"][1])
    assert not p[6:].any()
    # the bulge's r50 is BULGE_R50_RATIO times the disk's: its T per unit disk r50^2
    p, fac = model_table("bd:0.5")
    t_bulge = (p[6:] * fac[6:]).sum() / p[6:].sum()
    t_disk = (p[:6] * fac[:6]).sum() / p[:6].sum()
    assert t_bulge / t_disk == pytest.approx(
        T_OVER_R50_SQ["dev"] * BULGE_R50_RATIO**2 / T_OVER_R50_SQ["exp"], rel=1e-9)
    # the one name of a fraction, read back exactly (bdf's fits and the sim's mixtures)
    from pqrshear.gmix.models import bulge_disk_name, bulge_disk_table
    f = 0.1 + 0.2  # not 0.3 in binary: the name must keep every digit
    np.testing.assert_array_equal(model_table(bulge_disk_name(f)), bulge_disk_table(f))
    for bad in ("bd:1.5", "bd:x", "bd:"):
        with pytest.raises(ModelError, match="bd"):
            model_table(bad)


@pytest.mark.parametrize("model", sorted(MODELS))
def test_analytic_moments(model):
    g = GMix.from_model(model, (0.3, -0.2, 0.25, -0.1, 5.0, 42.0))
    T, g1, g2 = g.moments()
    np.testing.assert_allclose([T, g1, g2], [5.0, 0.25, -0.1], rtol=1e-6, atol=1e-7)
    assert g.flux == pytest.approx(42.0, rel=1e-7)
    np.testing.assert_allclose(g.centroid, (0.3, -0.2))


@pytest.mark.parametrize("model", sorted(MODELS))
def test_render_recovers_flux_moments_centroid(model, skew_jacobian):
    """A convolved model rendered through a skew Jacobian keeps flux, centre and moments."""
    pars = (1.1, -0.7, 0.2, -0.15, 4.0, 100.0)
    g = GMix.from_model(model, pars).convolve(GMix.gaussian(4.0))
    jac = skew_jacobian.with_origin(40.3, 41.6)
    im = g.render((81, 83), jac, nsub=1)
    # dev wings reach beyond the stamp at the 1e-4 level
    tol = 2e-3 if model == "dev" else 1e-6
    flux, (vc, uc), cov = naive.image_moments(im, jac)
    assert flux == pytest.approx(100.0, rel=tol)
    np.testing.assert_allclose([vc, uc], [1.1, -0.7], atol=10 * tol)
    np.testing.assert_allclose(cov, g.covariance(), rtol=50 * tol, atol=50 * tol)
    # the centroid lands on the pixel the Jacobian maps it to
    r, c = jac.sky_to_pixel(1.1, -0.7)
    rows, cols = np.mgrid[0:81, 0:83]
    np.testing.assert_allclose([(im * rows).sum() / im.sum(), (im * cols).sum() / im.sum()],
                               [r, c], atol=10 * tol)


def _galsim_image(prof, shape, jac, method):
    nrow, ncol = shape
    img = galsim.ImageD(ncol, nrow, wcs=jac.to_galsim())
    offset = galsim.PositionD(jac.col0 - (ncol - 1) / 2, jac.row0 - (nrow - 1) / 2)
    prof.drawImage(img, method=method, offset=offset)
    return img.array


def _galsim_mixture(gm):
    profs = []
    for p, v, u, irr, irc, icc in gm.data:
        # GalSim's x is u, y is v: covariance [[icc, irc], [irc, irr]] = A A^T
        a = np.linalg.cholesky(np.array([[icc, irc], [irc, irr]]))
        # transform() keeps the surface brightness, so the flux scales by det(A)
        profs.append(galsim.Gaussian(sigma=1.0, flux=p / np.linalg.det(a))
                     .transform(a[0, 0], a[0, 1], a[1, 0], a[1, 1]).shift(u, v))
    return galsim.Sum(profs)


@pytest.mark.parametrize("model", ["gauss", "exp"])
def test_matches_galsim_gaussians(model, skew_jacobian):
    g = GMix.from_model(model, (0.4, -0.3, 0.3, 0.2, 6.0, 10.0)).convolve(GMix.gaussian(2.0))
    shape = (33, 35)
    ours = g.render(shape, skew_jacobian)
    theirs = _galsim_image(_galsim_mixture(g), shape, skew_jacobian, "no_pixel")
    assert np.abs(ours - theirs).max() < 1e-6 * theirs.max()


def test_subpixel_matches_galsim_pixel(skew_jacobian):
    g = GMix.gaussian(3.0, flux=5.0, g1=0.2, g2=-0.1, v=0.3, u=0.2)
    shape = (31, 31)
    ours = g.render(shape, skew_jacobian, nsub=16)
    theirs = _galsim_image(_galsim_mixture(g), shape, skew_jacobian, "auto")
    # the 16x16 midpoint rule errs by (1/16)^2/24 of the curvature per axis: about
    # 2e-4 of the peak for this sigma ~ 1.2 pixel Gaussian (measured 2.2e-4)
    assert np.abs(ours - theirs).max() < 5e-4 * theirs.max()
    # and without sub-pixels the difference is much larger: the test can fail
    coarse = g.render(shape, skew_jacobian, nsub=1)
    assert np.abs(coarse - theirs).max() > 5e-3 * theirs.max()


def test_exp_mixture_matches_galsim_exponential():
    T0 = 6.0
    r50 = np.sqrt(T0 / 2.0912)
    psf = GMix.gaussian(4.0)
    jac = Jacobian.centred((48, 48))
    g1, g2 = 0.2, -0.1
    # GalSim's shear keeps the area; our T is the trace, which grows by 1/sqrt(1-|e|^2)
    e = galsim.Shear(g1=g1, g2=g2).e
    gm = GMix.from_model("exp", (0, 0, g1, g2, T0 / np.sqrt(1 - e * e), 1.0)).convolve(psf)
    ours = gm.render((48, 48), jac)
    prof = galsim.Convolve(galsim.Exponential(half_light_radius=r50).shear(g1=g1, g2=g2),
                           galsim.Gaussian(sigma=np.sqrt(2.0)))
    theirs = _galsim_image(prof, (48, 48), jac, "no_pixel")
    diff = np.abs(ours - theirs).max() / theirs.max()
    assert diff < 1e-3, diff


def _obs(rng, shape=(32, 32), jac=None, psf=None, noise=0.1):
    gm = GMix.from_model("exp", (0.2, -0.1, 0.1, 0.05, 4.0, 80.0)).convolve(GMix.gaussian(4))
    jac = jac or Jacobian.centred(shape)
    im = gm.render(shape, jac) + rng.normal(0, noise, shape)
    w = np.full(shape, 1 / noise**2)
    w[3, 4] = 0.0  # a masked pixel
    return Observation(im, w, jac, psf=psf)


@pytest.mark.parametrize("model", sorted(MODELS))
@pytest.mark.parametrize("with_psf", [True, False])
def test_loglike_matches_numpy(model, with_psf, rng, skew_jacobian):
    obs = _obs(rng, jac=skew_jacobian.with_origin(15.5, 16.2))
    psf = GMix([[0.7, 0.0, 0.0, 2.0, 0.1, 2.2], [0.3, 0.1, -0.1, 5.0, -0.2, 4.0]]) \
        if with_psf else None
    like = Likelihood(model, obs, psf)
    pars = np.array([[0.2, -0.1, 0.1, 0.05, 4.0, 80.0],
                     [-0.5, 0.3, -0.4, 0.3, 9.0, 60.0],
                     [0.0, 0.0, 0.0, 0.0, 1.0, 100.0]])
    batch = like.batch(pars)
    for k, p in enumerate(pars):
        comps = naive.model_pars_mixture(model, p, None if psf is None else psf.data)
        ref = naive.loglike(comps, obs)
        assert like(p) == pytest.approx(ref, rel=1e-6)
        assert batch[k] == like(p)
    np.testing.assert_array_equal(loglike_batch(model, pars, psf, obs), batch)
    # the GMix method agrees with the compiled path
    gm = GMix.from_model(model, pars[0])
    if psf is not None:
        gm = gm.convolve(psf)
    assert gm.loglike(obs) == pytest.approx(batch[0], rel=1e-12)


def test_loglike_invalid_pars_are_minus_inf(rng):
    like = Likelihood("exp", _obs(rng), GMix.gaussian(4.0))
    bad = np.array([[0, 0, 0.8, 0.8, 4, 80], [0, 0, 0, 0, -1, 80], [np.nan, 0, 0, 0, 4, 80]])
    assert np.all(like.batch(bad) == -np.inf)
    assert np.all(np.isnan(like.residuals(bad[0])))
    with pytest.raises(ModelError):
        like.batch(np.zeros((3, 5)))


def test_s2n_and_residuals(rng):
    obs = _obs(rng)
    psf = GMix.gaussian(4.0)
    like = Likelihood("exp", obs, psf)
    pars = np.array([0.2, -0.1, 0.1, 0.05, 4.0, 80.0])
    gm = GMix.from_model("exp", pars).convolve(psf)
    assert gm.s2n(obs) == pytest.approx(like.s2n(pars), rel=1e-12)
    res = like.residuals(pars)
    assert -0.5 * np.sum(res**2) == pytest.approx(like(pars), rel=1e-12)


def test_fast_exp_accuracy():
    x = -np.linspace(0, 699, 2_000_001)
    rel = fast_exp(x) / np.exp(x) - 1
    assert np.abs(rel).max() < 2e-6  # the requirement
    assert np.abs(rel).max() < 3e-9  # what the degree-6 Chebyshev interpolant achieves
    assert abs(rel.mean()) < 1e-10  # unbiased: the error oscillates about zero
    # no jump where the integer part changes (x log2 e = n + 1/2)
    joins = -(np.arange(1, 60) + 0.5) / 1.4426950408889634
    for eps in (1e-12,):
        left = fast_exp(joins - eps) / np.exp(joins - eps)
        right = fast_exp(joins + eps) / np.exp(joins + eps)
        assert np.abs(left - right).max() < 5e-9


def _taper_is_smooth(c, k):
    """The taper k / exp(-c/2) is 1 below the start, 0 from CHI2_MAX, and C^1 in between:
    no step anywhere (steps of the ratio between grid neighbours stay at the level the
    slope of a smoothstep allows) and a slope that vanishes at both ends."""
    ratio = k / np.exp(-0.5 * c)
    h = c[1] - c[0]
    width = CHI2_MAX - CHI2_TAPER_START
    steps_ok = np.abs(np.diff(ratio)).max() <= 1.5 * 1.5 * h / width + 1e-12
    slope = np.gradient(ratio, h)
    ends = (np.abs(c - CHI2_TAPER_START) < 2 * h) | (np.abs(c - CHI2_MAX) < 2 * h)
    return bool(steps_ok and np.abs(slope[ends]).max() < 1e-2 / width)


def test_tail_cutoff_smooth():
    c = np.linspace(0, 50, 50001)
    k = tapered_gauss(c)
    ref = np.exp(-0.5 * c)
    inside = c <= CHI2_TAPER_START
    np.testing.assert_allclose(k[inside], ref[inside], rtol=3e-9)
    assert np.all(k[c >= CHI2_MAX] == 0.0)
    assert np.all(np.diff(k) <= 0)  # monotone
    assert _taper_is_smooth(c, k)
    # the check fails for a hard cut-off at CHI2_MAX, and for a linear (C^0) taper
    hard = np.where(c < CHI2_MAX, ref, 0.0)
    x = np.clip((CHI2_MAX - c) / (CHI2_MAX - CHI2_TAPER_START), 0, 1)
    assert not _taper_is_smooth(c, hard)
    assert not _taper_is_smooth(c, ref * x)


def test_bad_model_inputs():
    with pytest.raises(ModelError, match="unknown model"):
        GMix.from_model("sersic", (0, 0, 0, 0, 1, 1))
    with pytest.raises(ShapeRangeError):
        GMix.from_model("exp", (0, 0, 0.9, 0.5, 1, 1))
    with pytest.raises(ModelError, match="shape"):
        GMix.from_model("exp", (0, 0, 0, 1, 1))
    with pytest.raises(ModelError, match="T must be"):
        GMix.from_model("exp", (0, 0, 0, 0, -1, 1))
    with pytest.raises(ModelError, match="zero size"):
        GMix.from_model("exp", (0, 0, 0, 0, 0, 1)).render((5, 5))
    with pytest.raises(ModelError, match="semi-definite"):
        GMix([[1, 0, 0, 1, 2, 1]])
    gm = GMix.from_model("dev", (0, 0, 0.1, 0, 2, 3))
    back = pickle.loads(pickle.dumps(gm))
    np.testing.assert_array_equal(back.data, gm.data)
