"""Ring-test simulations of the paper's validation set-up (Sheldon 2014, sec. 3).

:class:`SimSpec` describes a run (population, PSF, shear, S/N, stamps, backend);
:func:`simulate_pair` and :func:`simulate_pairs` make ring pairs of
:class:`~pqrshear.Observation` objects with their PSF observation and truth;
:func:`noise_sigma` gives the run's noise level.  Rendering backends: the paper's
Gaussian mixtures on ``nsub x nsub`` sub-pixels, or GalSim's true profiles.
"""

from .backends import GALSIM_GSPARAMS, GalSimBackend, MixtureBackend, fwhm_ratio, get_backend
from .noise import (
    PSF_NOISE_FRACTION,
    ZERO_NOISE_REFERENCE_S2N,
    mean_galaxy_image,
    noise_sigma,
    psf_observation,
    weight_sigma,
)
from .ring import (
    GalaxyTruth,
    Pair,
    sample_population,
    simulate_pair,
    simulate_pairs,
    simulate_sheared_pairs,
)
from .spec import BACKENDS, SimSpec, lognormal_params

__all__ = [
    "SimSpec",
    "BACKENDS",
    "lognormal_params",
    "simulate_pair",
    "simulate_pairs",
    "simulate_sheared_pairs",
    "sample_population",
    "Pair",
    "GalaxyTruth",
    "noise_sigma",
    "weight_sigma",
    "mean_galaxy_image",
    "psf_observation",
    "ZERO_NOISE_REFERENCE_S2N",
    "PSF_NOISE_FRACTION",
    "MixtureBackend",
    "GalSimBackend",
    "get_backend",
    "fwhm_ratio",
    "GALSIM_GSPARAMS",
]
