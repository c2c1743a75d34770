"""FitOptions (one typed object for the fit's settings) and the stages fit_galaxy is made of."""

import dataclasses

import numpy as np
import pytest

from helpers import stamp
from pqrshear import Jacobian, Observation
from pqrshear import flags as F
from pqrshear.config import load_config, load_measure_config
from pqrshear.errors import PqrshearValueError
from pqrshear.fitting import FitOptions, GalaxyFit, fit_galaxy
from pqrshear.fitting.posterior import LogPosterior
from pqrshear.fitting.stages import (
    fit_exposure_psfs,
    fit_max_likelihood,
    sample_likelihood,
)
from pqrshear.gmix.likelihood import Likelihood
from pqrshear.methods import ModelFitMethod
from pqrshear.priors import JointPrior


@pytest.fixture(scope="module")
def obs():
    return stamp("exp", np.array([0.1, -0.1, 0.2, -0.1, 4.0, 100]), Jacobian.centred((25, 25)),
                 shape=(25, 25), noise=0.3, rng=np.random.default_rng(3))


def test_measure_and_the_api_share_defaults_and_the_paper_is_a_preset():
    assert load_measure_config().fit.options() == FitOptions()
    # the campaign schema's own defaults differ from measure's only in the PSF fit
    camp = load_config().fit.options()
    assert dataclasses.replace(camp, psf_method="lm", psf_ngauss=3) == FitOptions()
    paper = FitOptions.paper()
    assert (paper.psf_ngauss, paper.psf_method, paper.pixel_integration, paper.merge_tol,
            paper.sampler_kw) == (1, "em", 0, None, {})
    with pytest.raises(PqrshearValueError, match="psf_ngauss"):
        FitOptions(psf_ngauss=6)
    with pytest.raises(PqrshearValueError, match="must not hold 'prior'"):
        FitOptions(sampler_kw={"prior": None})


def test_keywords_are_the_paper_preset_changed(obs):
    a = fit_galaxy(obs, "exp", rng=np.random.default_rng(5), pixel_integration="box",
                   psf_method="lm", sampler_kw={"n_samples": 100})
    opts = FitOptions.paper().replace(pixel_integration="box", psf_method="lm",
                                      sampler_kw={"n_samples": 100})
    b = fit_galaxy(obs, "exp", rng=np.random.default_rng(5), options=opts)
    np.testing.assert_array_equal(a.pars, b.pars)
    np.testing.assert_array_equal(a.samples.samples, b.samples.samples)
    with pytest.raises(PqrshearValueError, match="not both"):
        fit_galaxy(obs, rng=np.random.default_rng(5), options=opts, psf_ngauss=2)
    with pytest.raises(PqrshearValueError, match="FitOptions"):
        fit_galaxy(obs, rng=np.random.default_rng(5), options={"psf_ngauss": 2})


def test_model_fit_method_is_fit_galaxy_with_the_configuration(obs):
    cfg = load_measure_config(overrides={"fit.isample.n_samples": 100})
    method = ModelFitMethod.from_config(cfg)
    direct = fit_galaxy(obs, cfg.fit_model, cfg.joint_prior(), rng=np.random.default_rng(2),
                        options=cfg.fit.options())
    result = method.measure(obs, np.zeros((10, 2)), np.random.default_rng(2))
    np.testing.assert_array_equal(result.samples[0], direct.samples.samples[:, 2])
    assert result.values["s2n"] == direct.s2n and result.flags == direct.flags
    assert result.values["n_samples"] == 100 and result.n_epochs == 1


# --------------------------------------------------------------------------- the stages
def _fit(n):
    return GalaxyFit(flags=0, model="exp", epoch_flags=np.zeros(n, dtype=np.int64))


def test_psf_stage(obs):
    fit = _fit(1)
    stage = fit_exposure_psfs(fit, [obs], [None], FitOptions(), multi=False)
    assert stage.used == [obs] and len(stage.gmix) == 1 and stage.box
    assert fit.flags == 0 and fit.n_epochs == 1 and fit.psf is not None
    empty = Observation(np.zeros(obs.shape), obs.weight, obs.jacobian, obs.psf)
    fit = _fit(2)
    stage = fit_exposure_psfs(fit, [obs, empty], [None, None], FitOptions(), multi=True)
    assert stage.used == [0] and fit.flags & F.EPOCHS_DROPPED
    assert list(fit.epoch_flags) == [0, F.EMPTY_IMAGE] and "exposure 1" in fit.error
    fit = _fit(1)
    stage = fit_exposure_psfs(fit, [empty], [None], FitOptions(), multi=False)
    assert not stage.used and fit.flags == F.EMPTY_IMAGE and fit.n_epochs == 0


def test_lm_and_sampling_stages(obs):
    fit = _fit(1)
    stage = fit_exposure_psfs(fit, [obs], [None], FitOptions.paper(), multi=False)
    fraction, lm, model = fit_max_likelihood(obs, stage.gmix[0], "exp", None, None,
                                             stage.box, {})
    assert np.isnan(fraction) and model == "exp" and lm.flags == 0
    # the stage is fit_galaxy's LM fit
    whole = fit_galaxy(obs, "exp", sampler="none")
    np.testing.assert_array_equal(lm.pars, whole.lm.pars)
    assert whole.samples is None and lm.s2n > 10
    fraction, _, model = fit_max_likelihood(obs, stage.gmix[0], "bdf", None, None,
                                            stage.box, {})
    assert 0.0 <= fraction <= 1.0 and model.startswith("bd:")
    logpost = LogPosterior(Likelihood("exp", obs, stage.gmix[0]), JointPrior.paper())
    for name, kw in (("isample", {"n_samples": 50}),
                     ("ensemble", {"nwalkers": 12, "burnin": 5, "nstep": 5})):
        sr = sample_likelihood(name, logpost, lm, np.random.default_rng(1), None, kw)
        assert sr.sampler == name and sr.samples.shape[1] == 6 and sr.samples.shape[0] > 0
