"""The log-posterior the samplers explore: likelihood times the non-shape priors."""

from __future__ import annotations

import numpy as np

from ..errors import ModelError
from ..gmix.likelihood import Likelihood
from ..priors.nonshape import band_table, prior_table
from . import _kernels

__all__ = ["LogPosterior"]

class LogPosterior:
    """``ln L(pars) + ln p(pars)`` without the shape prior, evaluated in compiled batches.

    Parameters
    ----------
    like : Likelihood
        The galaxy likelihood (model, observation, PSF mixture).
    prior : JointPrior, optional
        Non-shape priors; its shape slot is ignored (BA14 averages P, Q, R over the
        likelihood, so the shape prior must not be in the samples).
    """

    def __init__(self, like: Likelihood, prior=None):
        self.like = like
        self.prior = prior
        self._ptable = band_table(prior_table(prior), like.n_bands)
        self.ncalls = 0

    def __call__(self, pars) -> np.ndarray:
        """Log-posterior of ``pars`` (n, ``like.npars``) -> (n,); ``-inf`` where invalid."""
        pars = np.ascontiguousarray(pars, dtype=np.float64)
        if pars.ndim == 1:
            return self(pars[None, :])[0]
        if pars.shape[1] != self.like.npars:
            raise ModelError(f"pars must have shape (n, {self.like.npars}), got {pars.shape}",
                             value=pars.shape)
        out = np.empty(pars.shape[0])
        like = self.like
        _kernels.logpost_batch(pars, like.table, like._psf, like.layout, self._ptable,
                               like._gm_obj, like._gm_conv, like._model, out)
        self.ncalls += pars.shape[0]
        return out
