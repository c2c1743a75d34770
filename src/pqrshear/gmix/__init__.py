"""Gaussian mixtures: galaxy models, PSF mixtures, convolution, rendering, likelihood."""

from .gmix import GMix, check_pars
from .likelihood import Likelihood, loglike_batch
from .models import MODELS, T_OVER_R50_SQ, model_table

__all__ = ["GMix", "check_pars", "Likelihood", "loglike_batch", "MODELS", "model_table",
           "T_OVER_R50_SQ"]
