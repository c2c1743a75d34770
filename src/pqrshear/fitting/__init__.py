"""Fitting: PSF mixtures, maximum-likelihood galaxy fits, likelihood sampling."""

from .galaxy import SAMPLERS, GalaxyFit, fit_galaxy, sampler_table
from .lm import LMFit, fit_lm, guess_pars
from .posterior import LogPosterior
from .proposals import effective_sample_size
from .psf import PSFFit, fit_psf
from .samplers import (
                       SampleResult,
                       safe_start,
                       sample_emcee,
                       sample_ensemble,
                       sample_importance,
                       start_walkers,
)

__all__ = ["GalaxyFit", "fit_galaxy", "sampler_table", "SAMPLERS", "LMFit", "fit_lm", "guess_pars",
           "LogPosterior", "PSFFit", "fit_psf", "SampleResult", "sample_emcee",
           "sample_importance", "start_walkers", "sample_ensemble", "safe_start",
           "effective_sample_size"]
