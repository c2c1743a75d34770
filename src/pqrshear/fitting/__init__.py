"""Fitting: PSF mixtures, maximum-likelihood galaxy fits, likelihood sampling.

:func:`fit_galaxy` composes the stages of :mod:`.stages` with the settings of one
:class:`FitOptions` (``FitOptions()``: ``pqrshear measure``'s; ``FitOptions.paper()``:
the paper's).
"""

from .galaxy import GalaxyFit, fit_galaxy, sampler_table
from .lm import LMFit, fit_lm
from .options import SAMPLERS, FitOptions
from .posterior import LogPosterior
from .proposals import effective_sample_size
from .psf import PSF_METHODS, PSFFit, fit_psf
from .samplers import SampleResult, sample_emcee, sample_ensemble, sample_importance
from .stages import sample_likelihood

__all__ = ["GalaxyFit", "fit_galaxy", "FitOptions", "SAMPLERS", "PSF_METHODS", "LMFit",
           "fit_lm", "LogPosterior", "PSFFit", "fit_psf", "SampleResult", "sample_emcee",
           "sample_importance", "sample_ensemble", "sample_likelihood", "sampler_table",
           "effective_sample_size"]
