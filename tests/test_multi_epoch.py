"""Joint fits of an object's exposures (``ObservationList``): likelihood, LM, sampling."""

from __future__ import annotations

import math

import numpy as np
import pytest

from helpers import assert_lm_jacobian, stamp
from pqrshear import Jacobian, Observation, ObservationList
from pqrshear import flags as F
from pqrshear.campaign.task import from_fit_result
from pqrshear.errors import ModelError, ObservationError
from pqrshear.fitting import fit_galaxy, fit_lm, fit_psf
from pqrshear.gmix import Likelihood
from pqrshear.gmix.pixel import prepare_psf

PARS = np.array([0.1, -0.2, 0.25, -0.1, 6.0, 100.0])


def _rotated(theta, scale=1.0, row0=16.0, col0=16.0):
    c, s = np.cos(theta) * scale, np.sin(theta) * scale
    return Jacobian(row0, col0, dvdrow=c, dvdcol=-s, dudrow=s, dudcol=c)


def _epochs(n, noise=1e-3, rng=None, model="exp", pars=PARS):
    """``n`` exposures of one galaxy: each with its own rotation, scale and PSF size."""
    out = []
    for k in range(n):
        jac = _rotated(0.4 * k + 0.1, 1.0 + 0.03 * k, 16.0 + 0.2 * k, 15.8 + 0.1 * k)
        out.append(stamp(model, pars, jac, psf_T=3.0 + 0.5 * k, noise=noise, rng=rng,
                         nsub=8))
    return out


def _prepared(obs, mode="box"):
    return prepare_psf(fit_psf(obs.psf).gmix, obs.jacobian, mode, obs.psf.jacobian)[0]


@pytest.mark.parametrize("box", [False, True])
def test_joint_likelihood_is_the_sum_over_exposures(box, rng):
    exposures = _epochs(3, rng=rng)
    psfs = [_prepared(o, "box" if box else 0) for o in exposures]
    joint = Likelihood("exp", ObservationList(exposures), psfs, box=box)
    singles = [Likelihood("exp", o, p, box=box) for o, p in zip(exposures, psfs, strict=False)]
    for x in (PARS, PARS + [0.05, 0.1, -0.1, 0.05, 0.5, -5.0]):
        assert joint(x) == pytest.approx(sum(s(x) for s in singles), rel=1e-12)
    many = PARS + 0.01 * rng.standard_normal((5, 6))
    np.testing.assert_allclose(joint.batch(many), sum(s.batch(many) for s in singles),
                               rtol=1e-12)
    assert joint.npix == sum(s.npix for s in singles)
    # one exposure in a list is the exposure itself, to the last bit
    one = Likelihood("exp", ObservationList(exposures[:1]), psfs[:1], box=box)
    assert one(PARS) == singles[0](PARS)


def test_joint_lm_derivatives_match_finite_differences(rng):
    exposures = _epochs(3, rng=rng, model="dev")
    psfs = [_prepared(o) for o in exposures]
    like = Likelihood("dev", ObservationList(exposures), psfs, box=True)
    assert_lm_jacobian(like, PARS + np.array([0.05, -0.03, 0.02, 0.03, 0.2, 2.0]))


def test_bad_lists_are_refused():
    with pytest.raises(ObservationError, match="at least one"):
        ObservationList([])
    with pytest.raises(ObservationError, match="element 1"):
        ObservationList([Observation(np.ones((3, 3))), np.ones((3, 3))])
    exposures = _epochs(2)
    with pytest.raises(ModelError, match="2 PSF mixtures for 2|1 PSF mixtures for 2"):
        Likelihood("exp", ObservationList(exposures), [_prepared(exposures[0])])


def _g1_width(fit):
    s = fit.samples
    w = s.weights / s.weights.sum()
    mean = w @ s.samples[:, 2]
    return float(np.sqrt(w @ (s.samples[:, 2] - mean) ** 2))


def test_n_exposures_give_the_width_of_one_deeper_stamp():
    """4 exposures at S/N about 20 each (each its own rotation of the pixel grid)
    against one stamp with half the noise (S/N 40): the same posterior width of g1.
    The ratio scatters by 12 % per galaxy (the two have their own noise; measured 0.127
    with 4000 importance samples, 0.122 with the 1500 used here, mean 0.9996 and 0.9986),
    so over 40 galaxies the mean has an error of 2 % and the tolerance, 7.5 %, is about 4
    sigma; one exposure alone (negative control) is over 1.6 times as wide (2 for a
    Gaussian posterior, more at its S/N of 20; measured 2.41)."""
    noise = 0.65
    ratios, single = [], []
    for seed in range(40):
        rng = np.random.default_rng(100 + seed)
        pars = PARS.copy()
        pars[2:4] = rng.uniform(-0.3, 0.3, 2)
        exposures = []
        for k in range(4):
            jac = _rotated(0.5 * k, row0=16.0, col0=16.0)
            exposures.append(stamp("exp", pars, jac, psf_T=4.0, noise=noise, rng=rng,
                                   nsub=4))
        deep = stamp("exp", pars, _rotated(0.0), psf_T=4.0, noise=noise / 2, rng=rng, nsub=4)
        kw = dict(sampler="isample", pixel_integration="box", psf_method="lm",
                  sampler_kw=dict(n_samples=1500))
        joint = fit_galaxy(ObservationList(exposures), rng=rng, **kw)
        one = fit_galaxy(deep, rng=rng, **kw)
        alone = fit_galaxy(exposures[0], rng=rng, **kw)
        assert joint.flags & ~(F.LOW_ESS) == 0 and joint.n_epochs == 4
        assert 15 < joint.s2n / 2 < 35   # per-exposure S/N about 20
        ratios.append(_g1_width(joint) / _g1_width(one))
        single.append(_g1_width(alone) / _g1_width(one))
    assert abs(np.mean(ratios) - 1) < 0.075, (np.mean(ratios), np.std(ratios))
    assert np.mean(single) > 1.6, single


def test_joint_shape_is_the_combination_of_the_exposures(rng):
    """At S/N 80 per exposure the joint LM shape equals the inverse-covariance
    combination of the exposures' own fits to well within its error (< 0.2 sigma; the
    two differ only by the fits' non-linearity)."""
    for seed in range(5):
        r = np.random.default_rng(seed)
        exposures = _epochs(4, noise=0.06, rng=r)
        psfs = [_prepared(o) for o in exposures]
        joint = fit_lm(ObservationList(exposures), psfs, model="exp", box=True)
        assert joint.flags == 0
        fisher = np.zeros((6, 6))
        vec = np.zeros(6)
        for o, p in zip(exposures, psfs, strict=False):
            fit = fit_lm(o, p, model="exp", box=True)
            inv = np.linalg.inv(fit.cov)
            fisher += inv
            vec += inv @ fit.pars
        combined = np.linalg.solve(fisher, vec)
        err = np.sqrt(np.diag(joint.cov))
        assert np.all(np.abs(joint.pars - combined)[2:4] < 0.2 * err[2:4])
        np.testing.assert_allclose(np.sqrt(np.diag(np.linalg.inv(fisher)))[2:4], err[2:4],
                                   rtol=0.1)


def test_a_broken_exposure_is_dropped_and_flagged(rng):
    exposures = _epochs(4, noise=0.05, rng=rng)
    good = exposures[1]
    exposures[1] = Observation(np.zeros(good.shape), good.weight, good.jacobian, good.psf)
    fit = fit_galaxy(ObservationList(exposures), rng=rng, pixel_integration="box",
                     psf_method="lm")
    assert list(fit.epoch_flags) == [0, F.EMPTY_IMAGE, 0, 0]
    assert fit.n_epochs == 3 and fit.flags & F.EPOCHS_DROPPED
    assert list(fit.unused_epoch_flags) == [0, F.EMPTY_IMAGE, 0, 0]
    row = from_fit_result({}, fit)  # what a campaign catalog records
    assert row.n_epochs == 3 and row.epoch_flags_or == F.EMPTY_IMAGE
    assert fit.usable and "exposure 1" in fit.error
    assert not F.EPOCHS_DROPPED & F.DEFAULT_DROP_MASK
    # every exposure broken: the object carries their flags and has no fit
    dead = [Observation(np.zeros(o.shape), o.weight, o.jacobian, o.psf) for o in exposures]
    fit = fit_galaxy(ObservationList(dead), rng=rng)
    assert fit.flags == F.EMPTY_IMAGE and fit.n_epochs == 0 and fit.lm is None
    # a single stamp reports itself as one exposure
    fit = fit_galaxy(good, rng=rng)
    assert list(fit.epoch_flags) == [0] and fit.n_epochs == 1
    assert list(fit.unused_epoch_flags) == [0]


def test_simulated_exposures():
    """``sim.n_epochs``: each exposure its own rotated grid, PSF and noise at the run's
    level; the same seed gives the same pair; member 2's noise is member 1's rotated."""
    from pqrshear.sim import SimSpec, simulate_pair

    spec = SimSpec(model="exp", s2n=15.0, n_epochs=3, noise_cancel=True)
    pair = simulate_pair(spec, np.random.default_rng(5))
    again = simulate_pair(spec, np.random.default_rng(5))
    one = simulate_pair(spec.replace(n_epochs=1), np.random.default_rng(5))
    assert all(isinstance(o, ObservationList) and len(o) == 3 for o in pair.obs)
    jacs = [o.jacobian for o in pair.obs[0]]
    assert len(set(jacs)) == 3 and all(j.area == pytest.approx(1.0) for j in jacs)
    assert [o.jacobian for o in pair.obs[1]] == jacs
    psf_T = [fit_psf(o.psf).gmix.moments()[0] for o in pair.obs[0]]
    assert len(set(np.round(psf_T, 6))) == 3
    for a, b in zip(pair.obs[0], again.obs[0], strict=False):
        np.testing.assert_array_equal(a.image, b.image)
    # the galaxy is drawn first: the same galaxy as the single-stamp run of the seed
    np.testing.assert_array_equal(pair.truth[0].pars, one.truth[0].pars)
    sigma = pair.truth[0].noise_sigma
    assert sigma == one.truth[0].noise_sigma > 0
    for e, (m1, m2) in enumerate(zip(pair.obs[0], pair.obs[1], strict=False)):
        n1 = m1.image - _noise_free(spec, pair, 0, e)
        n2 = m2.image - _noise_free(spec, pair, 1, e)
        np.testing.assert_allclose(n2, np.rot90(n1), atol=1e-12)
        assert np.std(n1) == pytest.approx(sigma, rel=0.15)
    # the S/N of three exposures together is about sqrt(3) times one stamp's
    assert pair.truth[0].s2n_true / one.truth[0].s2n_true == pytest.approx(math.sqrt(3),
                                                                           rel=0.1)


def test_simulated_wcs_distortion():
    """``sim.wcs_distortion``: each exposure's WCS is sheared and scaled as well as rotated
    (a pair its own WCS also with one exposure); the galaxies do not change, and without
    it nothing does."""
    from pqrshear.errors import ConfigError
    from pqrshear.sim import SimSpec, simulate_pair

    spec = SimSpec(model="exp", s2n=30.0, noise_cancel=True)
    plain = simulate_pair(spec, np.random.default_rng(8))
    assert plain.obs[0].jacobian == spec.jacobian  # one square grid for all pairs
    one = simulate_pair(spec.replace(wcs_distortion=0.05), np.random.default_rng(8))
    assert isinstance(one.obs[0], Observation)  # one exposure: fitted as one stamp
    jac = one.obs[0].jacobian
    m = np.array([[jac.dvdrow, jac.dvdcol], [jac.dudrow, jac.dudcol]])
    skew = abs(m[:, 0] @ m[:, 1]) / np.sqrt((m[:, 0] @ m[:, 0]) * (m[:, 1] @ m[:, 1]))
    assert 1e-4 < skew < 0.3 and jac.area != pytest.approx(1.0, abs=1e-6)
    assert one.obs[1].jacobian == jac and one.obs[0].psf.jacobian == jac
    np.testing.assert_array_equal(one.truth[0].pars, plain.truth[0].pars)
    several = simulate_pair(spec.replace(n_epochs=3, wcs_distortion=0.05),
                            np.random.default_rng(8))
    areas = [o.jacobian.area for o in several.obs[0]]
    assert len(set(np.round(areas, 12))) == 3
    np.testing.assert_array_equal(several.truth[0].pars, plain.truth[0].pars)
    with pytest.raises(ConfigError, match="wcs_distortion"):
        spec.replace(wcs_distortion=0.2)


def test_simulated_masks_are_ignored_by_the_fit():
    """``sim.mask_fraction``: masked pixels (a random fraction and one bad column) have
    weight 0 and garbage in the image, both members share them, the galaxies, grids and
    PSFs are those of the run without masks, and a noiseless fit does not see them."""
    from pqrshear.errors import ConfigError
    from pqrshear.sim import SimSpec, simulate_pair
    from pqrshear.sim.spec import MASKED_VALUE

    spec = SimSpec(model="exp", s2n=math.inf, noise_cancel=True, wcs_distortion=0.03,
                   epoch_psf_T_scatter=0.0, epoch_psf_shape_sd=0.0)
    clean = simulate_pair(spec, np.random.default_rng(4))
    masked = simulate_pair(spec.replace(mask_fraction=0.1), np.random.default_rng(4))
    np.testing.assert_array_equal(masked.truth[0].pars, clean.truth[0].pars)
    obs, ref = masked.obs[0], clean.obs[0]
    assert obs.jacobian == ref.jacobian
    bad = obs.weight == 0
    assert np.any(bad.all(axis=0))  # a bad column
    assert 0.1 < bad.mean() < 0.25 and np.all(obs.image[bad] == MASKED_VALUE)
    # the partner's mask turns with its noise (noise_cancel)
    np.testing.assert_array_equal(masked.obs[1].weight == 0, np.rot90(bad))
    np.testing.assert_array_equal(obs.image[~bad], ref.image[~bad])
    fits = [fit_lm(o, fit_psf(o.psf).gmix, "exp", box=True).pars for o in (obs, ref)]
    np.testing.assert_allclose(fits[0], fits[1], rtol=1e-3, atol=1e-4)
    with pytest.raises(ConfigError, match="mask_fraction"):
        spec.replace(mask_fraction=0.5)
    # masks alone keep the run's own exposure: its grid, its PSF, its noise
    square = SimSpec(model="exp", s2n=30.0, noise_cancel=True)
    a = simulate_pair(square, np.random.default_rng(6))
    b = simulate_pair(square.replace(mask_fraction=0.05), np.random.default_rng(6))
    assert isinstance(b.obs[0], Observation) and b.obs[0].jacobian == square.jacobian
    np.testing.assert_array_equal(b.obs[0].psf.image, a.obs[0].psf.image)
    np.testing.assert_array_equal(b.obs[0].psf.weight, a.obs[0].psf.weight)
    seen = b.obs[0].weight > 0
    np.testing.assert_array_equal(b.obs[0].image[seen], a.obs[0].image[seen])
    # the true S/N counts the pixels the fit sees
    t = b.truth[0]
    assert t.s2n_true == pytest.approx(
        math.sqrt(np.sum(a.truth[0].image[seen] ** 2)) / t.noise_sigma, rel=1e-12)
    assert t.s2n_true < a.truth[0].s2n_true


def _noise_free(spec, pair, member, epoch):
    from pqrshear.priors import BAPrior
    from pqrshear.sim.backends import backend_from_key
    from pqrshear.sim.ring import _draw_pair

    draws = _draw_pair(spec, np.random.default_rng(5), BAPrior(spec.shape_sigma))
    ep = draws[-1][epoch]
    t = pair.truth[member]
    return backend_from_key(ep.backend_key(spec)).galaxy(*t.g, t.T_round, t.flux, *t.cen)


def test_several_bands_share_the_shape_and_fit_a_flux_each(rng):
    """Two bands (2 exposures each) with fluxes 100 and 40: one shape and size, a flux per
    band; LM derivatives of the band fluxes match finite differences, and the samplers
    work in the 7 parameters."""
    pars_r, pars_i = PARS.copy(), PARS.copy()
    pars_i[5] = 40.0
    exposures = (_epochs(2, noise=0.02, rng=rng, pars=pars_r)
                 + _epochs(2, noise=0.02, rng=rng, pars=pars_i))
    obs = ObservationList(exposures, bands=["r", "r", "i", "i"])
    assert obs.n_bands == 2 and obs.band_names == ("r", "i")
    assert list(obs.band_index) == [0, 0, 1, 1]
    psfs = [_prepared(o) for o in exposures]
    like = Likelihood("exp", obs, psfs, box=True)
    assert like.npars == 7
    x = np.r_[PARS, 40.0]
    singles = [Likelihood("exp", o, p, box=True) for o, p in zip(exposures, psfs, strict=True)]
    expect = sum(s(x[:6]) for s in singles[:2]) + sum(s(np.r_[x[:5], 40.0]) for s in singles[2:])
    assert like(x) == pytest.approx(expect, rel=1e-12)
    # a larger step steps over the tail cut-off's tiny jumps
    assert_lm_jacobian(like, x + np.array([0.05, -0.03, 0.02, 0.03, 0.2, 2.0, -1.0]), 1e-4)
    fit = fit_galaxy(obs, rng=rng, pixel_integration="box", psf_method="lm")
    assert fit.flags == 0 and fit.bands == ("r", "i") and fit.pars.shape == (7,)
    err = fit.pars_err
    assert np.all(np.abs(fit.pars - x) < 4 * err), (fit.pars, x, err)
    assert fit.samples.samples.shape[1] == 7
    mean = fit.samples.mean()
    assert np.all(np.abs(mean[2:4] - x[2:4]) < 4 * err[2:4])
    # a band whose exposures are all broken is left out, with its flux
    dead = [Observation(np.zeros(o.shape), o.weight, o.jacobian, o.psf) for o in exposures[2:]]
    fit = fit_galaxy(ObservationList(exposures[:2] + dead, bands=["r", "r", "i", "i"]),
                     rng=rng, pixel_integration="box", psf_method="lm")
    assert fit.bands == ("r",) and fit.pars.shape == (6,) and fit.n_epochs == 2
    with pytest.raises(ObservationError, match="3 bands for 4"):
        ObservationList(exposures, bands=["r", "r", "i"])


def test_an_exception_in_one_exposure_drops_only_that_exposure(rng, monkeypatch):
    import pqrshear.fitting.stages as stages  # the PSF stage of fit_galaxy

    exposures = _epochs(3, noise=0.05, rng=rng)
    real = stages.fit_psf

    def flaky(psf_obs, **kw):
        if psf_obs is exposures[1].psf:
            raise np.linalg.LinAlgError("Singular matrix")
        return real(psf_obs, **kw)

    monkeypatch.setattr(stages, "fit_psf", flaky)
    fit = fit_galaxy(ObservationList(exposures), rng=rng, pixel_integration="box",
                     psf_method="lm")
    assert list(fit.epoch_flags) == [0, F.EXCEPTION, 0]
    assert fit.n_epochs == 2 and fit.flags == F.EPOCHS_DROPPED and fit.usable
    assert "exposure 1: LinAlgError" in fit.error


def test_bad_arguments_are_named():
    from pqrshear.errors import PqrshearValueError

    exposures = _epochs(2)
    with pytest.raises(ObservationError, match="hashable"):
        ObservationList(exposures, bands=[["r"], ["i"]])
    with pytest.raises(ModelError, match="None"):
        Likelihood("exp", ObservationList(exposures), [_prepared(exposures[0]), None])
    with pytest.raises(PqrshearValueError, match="ngauss"):
        fit_psf(exposures[0].psf, 2.0)
    with pytest.raises(PqrshearValueError, match="maxiter"):
        fit_psf(exposures[0].psf, 2, "lm", maxiter=1.5)
    import pickle

    again = pickle.loads(pickle.dumps(ObservationList(exposures, bands=["r", "i"])))
    assert again.band_names == ("r", "i") and not again.band_index.flags.writeable
