"""Tests of the ring-test simulations (pqrshear.sim)."""

import math
import pickle

import numpy as np
import pytest

import naive
from pqrshear import GMix, Observation
from pqrshear._numba import njit
from pqrshear.errors import ConfigError, PqrshearValueError, ShapeRangeError
from pqrshear.shapes import e_to_g, shear_shape
from pqrshear.sim import (
    PSF_NOISE_FRACTION,
    ZERO_NOISE_REFERENCE_S2N,
    Pair,
    SimSpec,
    fwhm_ratio,
    get_backend,
    lognormal_params,
    mean_galaxy_image,
    noise_sigma,
    psf_observation,
    sample_population,
    simulate_pair,
    simulate_pairs,
    weight_sigma,
)
from pqrshear.sim._kernels import exp_neg, render_subpixel
from pqrshear.sim.backends import GalSimBackend, MixtureBackend, trace_from_round

try:
    import galsim
except ImportError:  # the mixture backend needs no GalSim
    galsim = None

needs_galsim = pytest.mark.skipif(galsim is None, reason="galsim is not installed")
BACKENDS = ["mixture", pytest.param("galsim", marks=needs_galsim)]


@njit
def _exp_array(x, out):
    for i in range(x.size):
        out[i] = exp_neg(x[i])


def _shape_from_cov(cov):
    """``(T, g1, g2)`` of a (v, u) covariance (e1 = (Icc - Irr)/T, e2 = 2 Irc/T)."""
    T = cov[0, 0] + cov[1, 1]
    g1, g2 = e_to_g((cov[1, 1] - cov[0, 0]) / T, 2.0 * cov[0, 1] / T)
    return T, float(g1), float(g2)


# ---------------------------------------------------------------------------- spec
def test_spec_defaults_and_geometry():
    spec = SimSpec()
    assert (spec.model, spec.backend, spec.nsub, spec.s2n) == ("exp", "mixture", 16, 100.0)
    assert spec.mean_sigma_pixels == pytest.approx(2.0)
    # 2 ceil(5 sigma) + 1: odd, so the centre is the centre of pixel (10, 10)
    assert spec.size == 21 and spec.shape == (21, 21)
    assert (spec.jacobian.row0, spec.jacobian.col0) == (10.0, 10.0)
    assert SimSpec(stamp_size=24).jacobian.row0 == 11.5
    assert SimSpec(T_mean=30.0).size == 2 * math.ceil(5 * math.sqrt(17.0)) + 1
    assert spec.replace(s2n=math.inf).noisy is False
    assert SimSpec.from_dict(spec.to_dict()) == spec
    assert pickle.loads(pickle.dumps(spec)) == spec
    assert SimSpec(shear=[0.01, 0.02]).shear == (0.01, 0.02)


@pytest.mark.parametrize("kwargs, key", [
    ({"model": "sersic"}, "model"),
    ({"backend": "webgl"}, "backend"),
    ({"s2n": 0.0}, "s2n"),
    ({"s2n": -10.0}, "s2n"),
    ({"s2n": math.nan}, "s2n"),
    ({"s2n": "high"}, "s2n"),
    ({"T_mean": 0.0}, "T_mean"),
    ({"T_mean": math.inf}, "T_mean"),
    ({"T_scatter": -0.1}, "T_scatter"),
    ({"flux_mean": -1.0}, "flux_mean"),
    ({"flux_sd": -1.0}, "flux_sd"),
    ({"cen_sigma": -0.1}, "cen_sigma"),
    ({"shape_sigma": 0.0}, "shape_sigma"),
    ({"psf_T": 0.0}, "psf_T"),
    ({"scale": 0.0}, "scale"),
    ({"nsub": 0}, "nsub"),
    ({"nsub": 2.5}, "nsub"),
    ({"nsub": True}, "nsub"),
    ({"stamp_size": 2}, "stamp_size"),
    ({"stamp_nsigma": 0.0}, "stamp_nsigma"),
    ({"noise_cancel": "yes"}, "noise_cancel"),
    ({"shear": 0.1}, "shear"),
])
def test_bad_spec_raises_config_error(kwargs, key):
    with pytest.raises(ConfigError) as info:
        SimSpec(**kwargs)
    assert info.value.key == key
    assert isinstance(info.value, ValueError)
    err = pickle.loads(pickle.dumps(info.value))
    assert err.key == key


@pytest.mark.parametrize("shear", [(0.8, 0.7), (1.0, 0.0), (math.nan, 0.0)])
def test_bad_shear_raises_shape_range_error(shear):
    with pytest.raises(ShapeRangeError):
        SimSpec(shear=shear)


def test_bad_arguments():
    with pytest.raises(ConfigError) as info:
        SimSpec.from_dict({"model": "exp", "sn": 10})
    assert info.value.key == "sn"
    with pytest.raises(PqrshearValueError):
        simulate_pair({"model": "exp"}, 1)
    with pytest.raises(PqrshearValueError):
        simulate_pairs(SimSpec(), -1, 1)  # raised at the call, not on iteration
    with pytest.raises(PqrshearValueError):
        simulate_pairs(SimSpec(), 2.0, 1)


# ------------------------------------------------------------------ population
def test_lognormal_params_moments():
    mu, sig = lognormal_params(4.0, 1.2)
    assert math.exp(mu + sig**2 / 2) == pytest.approx(4.0, rel=1e-12)
    assert math.sqrt((math.exp(sig**2) - 1) * math.exp(2 * mu + sig**2)) == pytest.approx(1.2)
    assert lognormal_params(100.0, 0.0) == (math.log(100.0), 0.0)


def test_population_distributions():
    n = 200_000
    pop = sample_population(SimSpec(), n, np.random.default_rng(7))
    for key, mean, sd in [("T", 4.0, 1.2), ("flux", 100.0, 30.0), ("v", 0.0, 0.1),
                          ("u", 0.0, 0.1)]:
        x = pop[key]
        assert abs(x.mean() - mean) < 4 * sd / math.sqrt(n), key
        assert abs(x.std() - sd) < 5 * sd / math.sqrt(2 * n) * 2, key
    gsq = pop["g1"] ** 2 + pop["g2"] ** 2
    assert gsq.max() < 1.0
    assert abs(pop["g1"].mean()) < 4 * 0.25 / math.sqrt(n)


# ---------------------------------------------------------------------- kernel
@pytest.mark.parametrize("nsub", [1, 4, 16])
def test_subpixel_kernel_matches_naive_sum(nsub, skew_jacobian):
    """The recurrence renderer equals a plain sub-pixel midpoint sum (exact exp)."""
    comps = naive.model_pars_mixture("exp", (0.4, -0.3, 0.35, -0.2, 5.0, 70.0),
                                     GMix.gaussian(2.0).data)
    shape = (23, 25)
    jac = skew_jacobian.with_origin(11.2, 12.4)
    ours = np.zeros(shape)
    render_subpixel(np.ascontiguousarray(comps), jac.asarray(), nsub, ours)
    rows, cols = np.mgrid[0:shape[0], 0:shape[1]]
    ref = np.zeros(shape)
    offs = -0.5 + (np.arange(nsub) + 0.5) / nsub
    for a in offs:
        for b in offs:
            v, u = jac.pixel_to_sky(rows + a, cols + b)
            ref += naive.eval_mixture(comps, v, u, jac.area) / nsub**2
    # exact to round-off, pixel by pixel, far tails included
    assert np.abs(ours / ref - 1).max() < 1e-12
    # and GMix.render (the likelihood kernel's tail cut-off is at 1e-7 of a peak)
    gm = GMix(comps)
    assert np.abs(ours - gm.render(shape, jac, nsub=nsub)).max() < 1e-6 * ref.max()


def test_kernel_exp_is_accurate():
    """The renderer's own exp: about 1 ulp on [-700, 0], independent of the fitter's."""
    x = -np.concatenate([np.linspace(0, 1, 20001), np.linspace(0, 700, 200001)[:-1]])
    out = np.empty_like(x)
    _exp_array(x, out)
    np.testing.assert_allclose(out, np.exp(x), rtol=1e-15, atol=0)


# ----------------------------------------------------------------------- noise
@pytest.mark.parametrize("model, backend", [("exp", "mixture"), ("dev", "mixture"),
                                            pytest.param("exp", "galsim", marks=needs_galsim)])
def test_noise_level_gives_requested_matched_s2n(model, backend):
    spec = SimSpec(model=model, backend=backend, s2n=23.0)
    sigma = noise_sigma(spec)
    image = mean_galaxy_image(spec)
    assert math.sqrt(np.sum(image**2)) / sigma == pytest.approx(23.0, rel=1e-12)
    assert weight_sigma(spec) == sigma
    # independently rendered: GMix.render, or GalSim called directly
    if backend == "mixture":
        gm = GMix.from_model(model, (0, 0, 0, 0, spec.T_mean, spec.flux_mean))
        gm = gm.convolve(GMix.gaussian(spec.psf_T))
        ref = gm.render(spec.shape, spec.jacobian, nsub=spec.nsub)
        # the package's matched S/N evaluates the model at pixel centres (no pixel
        # integration): a per cent higher for these small galaxies
        obs = Observation(image, np.full(spec.shape, sigma**-2.0), spec.jacobian)
        assert 1.0 < gm.s2n(obs) / 23.0 < 1.03
    else:
        prof = galsim.Convolve(galsim.Exponential(half_light_radius=math.sqrt(4.0 / 2.0912),
                                                  flux=100.0),
                               galsim.Gaussian(sigma=math.sqrt(2.0)))
        ref = prof.drawImage(nx=21, ny=21, scale=1.0, dtype=np.float64).array
    assert math.sqrt(np.sum(ref**2)) / sigma == pytest.approx(23.0, rel=1e-5)
    # the noise level scales as 1/s2n and is the same for all galaxies of the run
    assert noise_sigma(spec.replace(s2n=46.0)) == pytest.approx(sigma / 2, rel=1e-12)


def test_empirical_noise_and_weights():
    spec = SimSpec(s2n=15.0)
    sigma = noise_sigma(spec)
    noise = []
    for pair in simulate_pairs(spec, 150, np.random.default_rng(3)):
        for obs, truth in zip(pair.obs, pair.truth, strict=True):
            assert truth.noise_sigma == sigma
            np.testing.assert_array_equal(obs.weight, sigma**-2.0)
            resid = obs.image - truth.image  # the stamp with its galaxy removed
            np.testing.assert_allclose(resid, truth.noise, atol=1e-12 * pair.truth[0].flux)
            noise.append(truth.noise.ravel())
    noise = np.concatenate(noise)
    n = noise.size
    assert abs(noise.mean()) < 4 * sigma / math.sqrt(n)
    assert abs(noise.std() / sigma - 1) < 4 / math.sqrt(2 * n)


def test_s2n_true_per_member():
    spec = SimSpec(model="exp", s2n=40.0)
    pair = simulate_pair(spec, 11)
    for truth in pair.truth:
        assert truth.s2n_true == pytest.approx(
            math.sqrt(np.sum(truth.image**2)) / noise_sigma(spec), rel=1e-12)
    # brighter-than-mean galaxies have higher S/N (flux scales the image)
    t = pair.truth[0]
    mean_like = get_backend(spec).galaxy(*t.g, t.T_round, spec.flux_mean, *t.cen)
    ratio = t.s2n_true / (math.sqrt(np.sum(mean_like**2)) / noise_sigma(spec))
    assert ratio == pytest.approx(t.flux / spec.flux_mean, rel=1e-10)


def test_zero_noise_run():
    spec = SimSpec(s2n=math.inf)
    assert noise_sigma(spec) == 0.0
    ref = noise_sigma(spec.replace(s2n=ZERO_NOISE_REFERENCE_S2N))
    assert weight_sigma(spec) == ref > 0
    pair = simulate_pair(spec, 5)
    for obs, truth in zip(pair.obs, pair.truth, strict=True):
        np.testing.assert_array_equal(obs.image, truth.image)
        np.testing.assert_array_equal(obs.weight, ref**-2.0)
        assert truth.s2n_true == math.inf and truth.noise_sigma == 0.0


# ------------------------------------------------------------------ ring pairs
def test_size_under_shear_T_keeps_the_fitted_T():
    """The paper's set-up: the drawn T is the trace of the sheared galaxy."""
    spec = SimSpec(model="exp", shear=(0.05, -0.03), s2n=30.0)
    assert spec.size_under_shear == "T"
    pair = simulate_pair(spec, np.random.default_rng(4))
    for t in pair.truth:
        assert t.T_sheared == pytest.approx(t.T, rel=1e-12)
        assert t.pars[4] == pytest.approx(t.T, rel=1e-12)
    with pytest.raises(ConfigError, match="size_under_shear"):
        SimSpec(size_under_shear="volume")


def test_ring_partners():
    spec = SimSpec(model="dev", shear=(0.05, -0.03), s2n=30.0, size_under_shear="area")
    pair = simulate_pair(spec, np.random.default_rng(21))
    assert isinstance(pair, Pair) and pair.index is None
    t1, t2 = pair.truth
    np.testing.assert_array_equal(t2.g0, -np.asarray(t1.g0))
    for name in ("T", "T_round", "flux", "cen", "noise_sigma"):
        assert getattr(t1, name) == getattr(t2, name), name
    for t in pair.truth:
        np.testing.assert_allclose(t.g, shear_shape(*t.g0, *spec.shear), rtol=0, atol=1e-15)
        gsq0 = t.g0[0] ** 2 + t.g0[1] ** 2
        e0sq = (2 * math.sqrt(gsq0) / (1 + gsq0)) ** 2
        assert t.T_round == pytest.approx(t.T * math.sqrt(1 - e0sq), rel=1e-12)
        assert t.T_sheared == pytest.approx(trace_from_round(t.T_round, *t.g), rel=1e-12)
        np.testing.assert_array_equal(t.pars, [*t.cen, *t.g, t.T_sheared, t.flux])
        # the rendered image is the model with these parameters
        gm = GMix.from_model("dev", t.pars).convolve(GMix.gaussian(spec.psf_T))
        ref = gm.render(spec.shape, spec.jacobian, nsub=spec.nsub)
        assert np.abs(t.image - ref).max() < 1e-6 * ref.max()
    assert pair.truth[0].g != pair.truth[1].g
    assert pair.psf_T == spec.psf_T and pair.shear == spec.shear
    o1, o2 = pair.obs
    assert o1.psf is not None and o1.psf is o2.psf
    assert (o1.meta["member"], o2.meta["member"]) == (0, 1)
    assert list(pair) == [o1, o2]
    assert pickle.loads(pickle.dumps(pair)).truth[1].g == t2.g


@pytest.mark.parametrize("backend", BACKENDS)
def test_image_moments_follow_the_shear(backend):
    """Noise-free large gauss galaxies: unweighted image moments minus PSF and pixel give
    the sheared shapes and sizes of the truth."""
    shear = (0.06, -0.04)
    spec = SimSpec(model="gauss", backend=backend, T_mean=30.0, T_scatter=0.0,
                   cen_sigma=0.0, s2n=math.inf, shear=shear, stamp_size=81)
    # pixel response: the midpoint rule's sub-pixel offsets, or the exact box
    pix_var = (1 - spec.nsub**-2.0) / 12 if backend == "mixture" else 1 / 12
    extra = np.diag([spec.psf_T / 2 + pix_var] * 2)
    # measured: 1e-11 (the fine-grid sum of a Gaussian has exact moments) and 2e-9 (GalSim's
    # FFT with GALSIM_GSPARAMS)
    tol = 1e-10 if backend == "mixture" else 1e-8
    g_meas = []
    for pair in simulate_pairs(spec, 3, np.random.default_rng(4)):
        for obs, truth in zip(pair.obs, pair.truth, strict=True):
            flux, cen, cov = naive.image_moments(obs.image, obs.jacobian)
            assert flux == pytest.approx(truth.flux, rel=tol)
            np.testing.assert_allclose(cen, (0, 0), atol=tol)
            T, g1, g2 = _shape_from_cov(cov - extra)
            np.testing.assert_allclose([g1, g2], truth.g, rtol=0, atol=tol)
            assert T == pytest.approx(truth.T_sheared, rel=10 * tol)
            g_meas.append((g1, g2))
        # the pair's mean shape: the Moebius map of +-g0, close to the shear itself
        g0 = complex(*pair.truth[0].g0)
        s = complex(*shear)
        mean = 0.5 * ((g0 + s) / (1 + s.conjugate() * g0) + (-g0 + s) / (1 - s.conjugate() * g0))
        got = 0.5 * (np.asarray(g_meas[-2]) + np.asarray(g_meas[-1]))
        np.testing.assert_allclose(got, (mean.real, mean.imag), rtol=0, atol=tol)
        assert abs(got[0] - shear[0]) < 0.3 * abs(shear[0])


@pytest.mark.parametrize("backend", BACKENDS)
def test_centre_offset_in_sky_coordinates(backend):
    spec = SimSpec(model="gauss", backend=backend, cen_sigma=0.5, s2n=math.inf,
                   stamp_size=41, scale=0.5, T_mean=2.0, psf_T=1.0)
    pair = simulate_pair(spec, np.random.default_rng(9))
    tol = 1e-7 if backend == "mixture" else 5e-7
    for obs, truth in zip(pair.obs, pair.truth, strict=True):
        _, (vc, uc), _ = naive.image_moments(obs.image, obs.jacobian)
        np.testing.assert_allclose([vc, uc], truth.cen, atol=tol)
        rows, cols = np.mgrid[0:41, 0:41]
        r = (obs.image * rows).sum() / obs.image.sum()
        c = (obs.image * cols).sum() / obs.image.sum()
        np.testing.assert_allclose([r, c], [20 + truth.cen[0] / 0.5, 20 + truth.cen[1] / 0.5],
                                   atol=3 * tol)


def test_zero_shear_pair_is_a_rotation():
    """At zero shear and offset, member 2 is member 1 rotated by 90 degrees (both models)."""
    for model in ("exp", "dev"):
        spec = SimSpec(model=model, shear=(0.0, 0.0), cen_sigma=0.0, s2n=math.inf)
        t1, t2 = simulate_pair(spec, 2).truth
        assert np.abs(t2.image - np.rot90(t1.image)).max() < 1e-13 * t1.image.max()


# ----------------------------------------------------------------- backends
@needs_galsim
def test_galsim_and_mixture_agree_for_gauss():
    """Pixel-level agreement of the 16x16 midpoint rule with GalSim's exact pixel.

    The composite midpoint rule's leading error per pixel is ``h^2/24`` times the
    Laplacian of the profile (``h = 1/nsub`` px); for a Gaussian with covariance eigenvalues
    ``l1, l2`` its largest value is at the peak, ``peak (1/l1 + 1/l2)``.  Higher terms are
    O(h^4) and GalSim's float64 FFT drawing is good to about 1e-7 of the peak.
    """
    spec = SimSpec(model="gauss", s2n=40.0, cen_sigma=0.2, shear=(0.03, 0.05))
    gspec = spec.replace(backend="galsim")
    for seed in range(3):
        pm, pg = simulate_pair(spec, seed), simulate_pair(gspec, seed)
        for om, og, tm, tg in zip(pm.obs, pg.obs, pm.truth, pg.truth, strict=True):
            np.testing.assert_array_equal(tm.pars, tg.pars)
            np.testing.assert_allclose(tm.noise / tm.noise_sigma, tg.noise / tg.noise_sigma,
                                       rtol=1e-14, atol=1e-14)
            cov = GMix.from_model("gauss", tm.pars).convolve(GMix.gaussian(4.0)).covariance()
            lam = np.linalg.eigvalsh(cov)
            peak = tm.flux / (2 * np.pi * math.sqrt(np.prod(lam)))
            bound = (1 / lam).sum() / (24 * spec.nsub**2) * peak
            diff = np.abs(om.image - og.image).max()  # same noise in both
            # O(h^4) terms add a few per cent at nsub = 16
            assert diff < 1.1 * bound + 1e-7 * peak
            assert diff > 0.5 * bound  # the difference is the quadrature error, not luck
    # it converges as nsub^-2
    t = pm.truth[0]
    args = (*t.g, t.T_round, t.flux, *t.cen)
    exact = get_backend(gspec).galaxy(*args)
    d16 = np.abs(get_backend(spec).galaxy(*args) - exact).max()
    d32 = np.abs(get_backend(spec.replace(nsub=32)).galaxy(*args) - exact).max()
    assert 3.6 < d16 / d32 < 4.4


@needs_galsim
@pytest.mark.parametrize("model, tol", [("exp", 1e-3), ("dev", 3e-2)])
def test_galsim_profiles_close_to_mixtures(model, tol):
    """Same r50 and shape: exp agrees to 5e-4 of the peak, dev to about 2 % (FACTS)."""
    spec = SimSpec(model=model)
    args = (0.2, -0.1, 4.0, 100.0, 0.05, -0.03)
    mix = get_backend(spec).galaxy(*args)
    gal = get_backend(spec.replace(backend="galsim")).galaxy(*args)
    assert np.abs(mix - gal).max() < tol * gal.max()


@needs_galsim
def test_bulge_plus_disk_galaxies():
    """``model="bd"``: with no bulge it is the exp galaxy; a bulge makes the profile more
    concentrated at the same T (the mixture convention) and keeps the flux; the mixture
    backend draws the ``bd:F`` mixture; a fit model must be named."""
    from pqrshear.config import load_config

    args = (0.2, -0.1, 4.0, 100.0, 0.05, -0.03)
    exp = get_backend(SimSpec(model="exp", backend="galsim")).galaxy(*args)
    disk = get_backend(SimSpec(model="bd", backend="galsim", bulge_fraction=0.0)).galaxy(*args)
    np.testing.assert_allclose(disk, exp, rtol=1e-10, atol=1e-12 * exp.max())
    bd = get_backend(SimSpec(model="bd", backend="galsim", bulge_fraction=0.3)).galaxy(*args)
    # the bulge's wings reach past the stamp: a little less flux on it
    assert bd.sum() == pytest.approx(exp.sum(), rel=1e-2) and bd.max() > 1.02 * exp.max()
    assert fwhm_ratio(SimSpec(model="bd", backend="galsim")) < fwhm_ratio(
        SimSpec(model="exp", backend="galsim"))
    # the mixture backend renders the bulge + disk mixture of the same fraction
    mix = get_backend(SimSpec(model="bd", bulge_fraction=0.3)).galaxy(*args)
    assert np.abs(mix - bd).max() < 0.05 * bd.max()  # the mixtures' accuracy (dev's)
    with pytest.raises(ConfigError, match="bulge_fraction"):
        SimSpec(model="bd", backend="galsim", bulge_fraction=1.5)
    with pytest.raises(ConfigError, match="fit.model"):
        load_config(overrides={"sim.model": "bd", "sim.backend": "galsim"})
    cfg = load_config(overrides={"sim.model": "bd", "sim.backend": "galsim",
                                 "fit.model": "exp"})
    assert cfg.fit_model == "exp"
    assert cfg.replace(**{"sim.bulge_fraction": 0.5}).hash() != cfg.hash()


@needs_galsim
def test_fwhm_ratio_of_mean_galaxy():
    assert fwhm_ratio(SimSpec(model="gauss")) == pytest.approx(math.sqrt(2), rel=1e-9)
    exp = fwhm_ratio(SimSpec(model="exp"))
    dev = fwhm_ratio(SimSpec(model="dev"))
    assert exp == pytest.approx(1.281, abs=2e-3)
    assert dev == pytest.approx(1.130, abs=2e-3)
    assert fwhm_ratio(SimSpec(model="exp", backend="galsim")) == pytest.approx(exp, abs=2e-3)


@pytest.mark.parametrize("backend", BACKENDS)
def test_psf_observation(backend):
    spec = SimSpec(backend=backend)
    psf = psf_observation(spec)
    assert psf.psf is None and psf.jacobian == spec.jacobian
    assert psf.image.sum() == pytest.approx(1.0, rel=1e-12)
    np.testing.assert_allclose(psf.weight, (PSF_NOISE_FRACTION * psf.image.max()) ** -2.0)
    pix_var = (1 - spec.nsub**-2.0) / 12 if backend == "mixture" else 1 / 12
    _, cen, cov = naive.image_moments(psf.image, psf.jacobian)
    np.testing.assert_allclose(cen, (0, 0), atol=1e-12)
    # the stamp holds the PSF to 5 sigma: second moments low by ~3e-4
    np.testing.assert_allclose(np.diag(cov), spec.psf_T / 2 + pix_var, rtol=1e-3)
    assert simulate_pair(spec, 1).obs[0].psf.image.tolist() == psf.image.tolist()


# ------------------------------------------------------------ noise cancel
def test_noise_cancel_rotates_member_one_noise():
    spec = SimSpec(s2n=20.0, noise_cancel=True)
    plain = spec.replace(noise_cancel=False)
    for seed in range(3):
        pair = simulate_pair(spec, seed)
        n1, n2 = (t.noise for t in pair.truth)
        np.testing.assert_array_equal(n2, np.rot90(n1))
        np.testing.assert_allclose(pair.obs[1].image - pair.truth[1].image, np.rot90(n1),
                                   atol=1e-12 * pair.truth[0].flux)
        # same seed without cancellation: the same galaxies and member-1 noise
        other = simulate_pair(plain, seed)
        np.testing.assert_array_equal(other.obs[0].image, pair.obs[0].image)
        np.testing.assert_array_equal(other.truth[1].image, pair.truth[1].image)
        m1, m2 = (t.noise for t in other.truth)
        assert abs(np.corrcoef(m2.ravel(), np.rot90(m1).ravel())[0, 1]) < 0.25


def test_noise_cancel_keeps_member_noise_statistics():
    spec = SimSpec(s2n=10.0, noise_cancel=True)
    sigma = noise_sigma(spec)
    second = np.concatenate([p.truth[1].noise.ravel()
                             for p in simulate_pairs(spec, 100, np.random.default_rng(8))])
    n = second.size
    assert abs(second.mean()) < 4 * sigma / math.sqrt(n)
    assert abs(second.std() / sigma - 1) < 4 / math.sqrt(2 * n)
    # neighbouring pixels stay uncorrelated
    img = second.reshape(-1, *spec.shape)
    rho = np.corrcoef(img[:, :, :-1].ravel(), img[:, :, 1:].ravel())[0, 1]
    assert abs(rho) < 4 / math.sqrt(img[:, :, 1:].size)


# -------------------------------------------------------------- determinism
def _arrays(pairs):
    return [a for p in pairs for o, t in zip(p.obs, p.truth, strict=True)
            for a in (o.image, t.image, t.pars)]


def test_determinism():
    spec = SimSpec(model="exp", s2n=25.0)
    a = _arrays(simulate_pairs(spec, 4, 123))
    b = _arrays(simulate_pairs(spec, 4, np.random.default_rng(123)))
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    rng = np.random.default_rng(123)
    c = _arrays([simulate_pair(spec, rng) for _ in range(4)])
    for x, y in zip(a, c, strict=True):
        np.testing.assert_array_equal(x, y)
    d = _arrays(simulate_pairs(spec, 4, 124))
    assert not any(np.array_equal(x, y) for x, y in zip(a[::3], d[::3], strict=True))
    pairs = list(simulate_pairs(spec, 3, 1))
    assert [p.index for p in pairs] == [0, 1, 2]
    assert [p.obs[1].meta["pair"] for p in pairs] == [0, 1, 2]


def test_same_seed_same_galaxies_at_every_s2n():
    lo, hi = SimSpec(s2n=10.0), SimSpec(s2n=1000.0)
    p_lo, p_hi = simulate_pair(lo, 5), simulate_pair(hi, 5)
    np.testing.assert_array_equal(p_lo.truth[0].pars, p_hi.truth[0].pars)
    ratio = noise_sigma(lo) / noise_sigma(hi)
    np.testing.assert_allclose(p_lo.truth[0].noise, ratio * p_hi.truth[0].noise, rtol=1e-12)


@needs_galsim
def test_general_jacobian_is_supported(skew_jacobian):
    """Both backends render through any Jacobian and agree for gauss (midpoint bound)."""
    jac = skew_jacobian.with_origin(15.0, 15.0)
    args = ("gauss", 4.0, (31, 31), jac, 16)
    gal = (0.2, 0.1, 5.0, 50.0, 0.3, -0.2)
    m = MixtureBackend(*args).galaxy(*gal)
    g = GalSimBackend(*args).galaxy(*gal)
    assert np.abs(m - g).max() < 1.5e-4 * g.max()
    _, cen, _ = naive.image_moments(g, jac)
    np.testing.assert_allclose(cen, (0.3, -0.2), atol=1e-8)
