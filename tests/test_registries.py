"""Every list of choices is its owner's, the configuration accepts exactly it, and an
unknown name is a named error in the API and in a configuration (one test per registry)."""

import numpy as np
import pytest

from helpers import stamp
from pqrshear import Jacobian
from pqrshear.config import config_from_dict, load_measure_config
from pqrshear.errors import ConfigError, ModelError, UnknownChoiceError
from pqrshear.fitting import PSF_METHODS, SAMPLERS, FitOptions, fit_galaxy, fit_psf
from pqrshear.fitting.samplers import TARGETS
from pqrshear.fitting.stages import sample_likelihood
from pqrshear.gmix.models import MODELS
from pqrshear.gmix.pixel import PIXEL_INTEGRATIONS
from pqrshear.methods import ModelFitMethod
from pqrshear.sim.backends import MixtureBackend
from pqrshear.sim.spec import PSF_PROFILES, SIM_MODELS, SimSpec

try:
    import galsim  # noqa: F401

    from pqrshear.sim.backends import GalSimBackend
except ImportError:  # pragma: no cover
    GalSimBackend = None


@pytest.fixture(scope="module")
def obs():
    return stamp("gauss", np.array([0, 0, 0.1, 0.0, 4.0, 100]), Jacobian.centred((21, 21)),
                 shape=(21, 21), noise=1.0, rng=np.random.default_rng(0))


def _config_refuses(key, value):
    for build in (lambda d: config_from_dict(d),
                  lambda d: load_measure_config(overrides={key: value})):
        data = {}
        node = data
        *head, last = key.split(".")
        for part in head:
            node = node.setdefault(part, {})
        node[last] = value
        with pytest.raises(ConfigError) as err:
            build(data)
        assert err.value.key == key
        if key.startswith("sim."):
            break  # campaigns only


def _config_accepts(key, values, extra=None):
    for v in values:
        cfg = config_from_dict({**(extra or {}), key.split(".")[0]: {key.split(".")[1]: v}})
        assert cfg.get(key) == v


def test_galaxy_models(obs):
    with pytest.raises(UnknownChoiceError, match="unknown model 'nope'"):
        fit_galaxy(obs, "nope", rng=np.random.default_rng(1))
    with pytest.raises(ModelError):  # the same error, as the model family sees it
        fit_galaxy(obs, "nope", rng=np.random.default_rng(1))
    with pytest.raises(UnknownChoiceError, match="galaxy model"):
        ModelFitMethod("nope")
    with pytest.raises(UnknownChoiceError):
        MixtureBackend("nope", 4.0, (21, 21), Jacobian.centred((21, 21)), 4)
    if GalSimBackend is not None:
        with pytest.raises(UnknownChoiceError, match="galaxy model of the GalSim backend"):
            GalSimBackend("nope", 4.0, (21, 21), Jacobian.centred((21, 21)))
    _config_accepts("fit.model", (*MODELS, "bdf", "bd:0.3"))
    _config_refuses("fit.model", "nope")
    _config_accepts("sim.model", tuple(m for m in SIM_MODELS if m != "bd"))
    _config_refuses("sim.model", "nope")


def test_psf_profiles():
    jac = Jacobian.centred((21, 21))
    with pytest.raises(UnknownChoiceError, match="PSF profile of the mixture backend"):
        MixtureBackend("exp", 4.0, (21, 21), jac, 4, psf=("moffat", 3.5, (0.0, 0.0)))
    if GalSimBackend is not None:
        with pytest.raises(UnknownChoiceError, match="unknown PSF profile 'nope'"):
            GalSimBackend("exp", 4.0, (21, 21), jac, psf=("nope", 3.5, (0.0, 0.0)))
        for kind in PSF_PROFILES:  # every profile of the list draws
            be = GalSimBackend("exp", 4.0, (21, 21), jac, psf=(kind, 3.5, (0.0, 0.0)))
            assert abs(be.psf().sum() - 1.0) < 1e-12
    with pytest.raises(ConfigError):
        SimSpec(psf="nope")
    _config_accepts("sim.psf", PSF_PROFILES, {"sim": {"backend": "galsim"}}
                    if GalSimBackend is not None else None)
    _config_refuses("sim.psf", "nope")


def test_psf_fits(obs):
    with pytest.raises(UnknownChoiceError, match="unknown PSF fit 'nope'"):
        fit_psf(obs.psf, method="nope")
    with pytest.raises(UnknownChoiceError):
        FitOptions(psf_method="nope")
    with pytest.raises(UnknownChoiceError):
        fit_galaxy(obs, rng=np.random.default_rng(1), psf_method="nope")
    _config_accepts("fit.psf_fit", PSF_METHODS)
    _config_refuses("fit.psf_fit", "nope")


def test_samplers(obs):
    with pytest.raises(UnknownChoiceError, match="unknown sampler 'nope'"):
        fit_galaxy(obs, rng=np.random.default_rng(1), sampler="nope")
    with pytest.raises(UnknownChoiceError):
        FitOptions(sampler="nope")
    with pytest.raises(UnknownChoiceError):
        sample_likelihood("nope", None, None, np.random.default_rng(1))
    with pytest.raises(UnknownChoiceError, match="target must be one of"):
        FitOptions(sampler_kw={"target": "nope"})
    # the configuration takes every sampler that gives samples, and the targets
    _config_accepts("fit.sampler", tuple(s for s in SAMPLERS if s != "none"))
    _config_refuses("fit.sampler", "nope")
    _config_refuses("fit.sampler", "none")  # no samples: nothing for P, Q, R
    for t in TARGETS:
        cfg = config_from_dict({"fit": {"isample": {"target": t}}})
        assert cfg.fit.options().sampler_kw["target"] == t
    _config_refuses("fit.isample.target", "nope")


def test_pixel_integrations(obs):
    with pytest.raises(UnknownChoiceError, match="unknown pixel_integration 1"):
        FitOptions(pixel_integration=1)
    with pytest.raises(UnknownChoiceError):
        fit_galaxy(obs, rng=np.random.default_rng(1), pixel_integration=True)
    _config_accepts("fit.pixel_integration", PIXEL_INTEGRATIONS)
    _config_refuses("fit.pixel_integration", 1)
