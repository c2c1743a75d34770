"""The model fit as a measurement method (Sheldon 2014): the first implementation of the
seam.

:class:`ModelFitMethod` fits each object with :func:`~pqrshear.fitting.fit_galaxy` (its
model, priors and :class:`~pqrshear.fitting.FitOptions`) and hands the shape samples to the
shared estimator; its columns are the LM fit's and the sampler's
(:func:`pqrshear.io.columns.fit_columns`) and ``ess_shape``.
"""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np

from .. import flags as F
from ..errors import check_name
from ..fitting import FitOptions, GalaxyFit, effective_sample_size, fit_galaxy
from ..fitting.stages import BDF
from ..gmix.models import MODELS, model_table
from ..io.columns import PAR_NAMES, Column, fit_columns
from .base import MethodResult

__all__ = ["ModelFitMethod", "fit_values", "ESS_SHAPE"]

#: the column of the samples' effective number with the shape prior
ESS_SHAPE = Column("ess_shape", "f8", store="f4",
                   doc="effective number of samples of the weights times the shape prior "
                   "at zero shear, what P, Q, R rest on (with prior.size area or det they "
                   "carry a size factor too; with fit.isample.target posterior, LOW_ESS is "
                   "set on it; NaN: no samples)")


def _check_model(model) -> None:
    if isinstance(model, str) and model.startswith("bd:"):
        model_table(model)  # a ModelError names a bad fraction
        return
    check_name("galaxy model", model, (*MODELS, BDF))


class ModelFitMethod:
    """Measure objects by fitting a galaxy model and sampling its likelihood.

    Parameters
    ----------
    model : str
        The galaxy model (:func:`~pqrshear.fitting.fit_galaxy`).
    prior : JointPrior
        The fit's priors; its shape prior also gives ``ess_shape``.
    options : FitOptions, optional
        The fit's settings (default ``FitOptions()``, those of ``pqrshear measure``).

    Raises
    ------
    UnknownChoiceError
        An unknown galaxy model.
    """

    name: ClassVar[str] = "fit"

    def __init__(self, model: str = "exp", prior=None, options: FitOptions | None = None):
        _check_model(model)
        self.model = model
        self.prior = prior
        self.options = FitOptions() if options is None else options

    @classmethod
    def from_config(cls, config) -> ModelFitMethod:
        """The method of a campaign or measure configuration (``fit.*``, ``prior.*``)."""
        return cls(config.fit_model, config.joint_prior(), config.fit.options())

    def columns(self) -> list[Column]:
        """The fit's columns: LM parameters and errors, S/N, chi^2, PSF size, sampler
        counts, bulge fraction, ``ess_shape``."""
        return [c for c in fit_columns() if c.name != "flags"] + [ESS_SHAPE]

    def header(self) -> dict:
        o = self.options
        return {
            "FITMODEL": (self.model, "fitted galaxy model"),
            "SAMPLER": (o.sampler, "likelihood sampler"),
            "PSFFIT": (o.psf_method, "how each PSF image is fitted"),
            "PSFNGAUS": (o.psf_ngauss, "Gaussians fitted to each PSF image"),
            "PIXINT": (str(o.pixel_integration), "pixel response: 0, 2, 3 or box"),
        }

    def fit(self, obs, rng: np.random.Generator) -> GalaxyFit:
        """The :class:`~pqrshear.fitting.GalaxyFit` of one object."""
        return fit_galaxy(obs, model=self.model, prior=self.prior, rng=rng,
                          options=self.options)

    def measure(self, obs, points: np.ndarray, rng: np.random.Generator) -> MethodResult:
        """Fit ``obs`` and return its samples (P, Q, R do not depend on ``points`` here:
        the shared estimator evaluates the prior at them)."""
        fit = self.fit(obs, rng)
        shape = getattr(self.prior, "shape", None)
        values = fit_values(fit, shape)
        return MethodResult(flags=int(fit.flags) | F.chi2_flag(values["chi2per"]),
                            message=fit.error, values=values, samples=_samples(fit),
                            n_epochs=int(fit.n_epochs), epoch_flags=fit.unused_epoch_flags)


#: a fit with these flags has no samples to average P, Q, R over (a failed sampler leaves a
#: placeholder sample of zero weight)
_NO_SAMPLES = F.SAMPLER_FAILED | F.EXCEPTION


def _samples(fit):
    sr = fit.samples
    if sr is None or fit.flags & _NO_SAMPLES:
        return None
    x = np.asarray(sr.samples, dtype=np.float64)
    w = None if sr.weights is None else np.asarray(sr.weights, dtype=np.float64)
    return x[:, 2].copy(), x[:, 3].copy(), w, x[:, 4].copy()


def fit_values(fit, shape=None) -> dict:
    """The fit's catalog columns (:meth:`ModelFitMethod.columns`) of a GalaxyFit.

    ``ess_shape`` is the posterior target's own (``ess_posterior``) where it computed
    one, else that of the weights times the ``shape`` prior's density (NaN without one).
    """
    lm, psf = fit.lm, fit.psf
    sr = None if fit.flags & _NO_SAMPLES else fit.samples
    values = {p: v for p, v in zip(PAR_NAMES, fit.pars, strict=True)}
    values.update({f"{p}_err": v for p, v in zip(PAR_NAMES, fit.pars_err, strict=True)})
    values.update(
        s2n=float(fit.s2n), nlike=int(fit.nlike),
        chi2per=(lm.chi2 / lm.dof if lm is not None and lm.dof > 0 else math.nan),
        psf_T=(float(psf.T) if psf is not None else math.nan),
        bulge_fraction=float(fit.bulge_fraction),
        ess=float(sr.ess) if sr is not None else math.nan,
        n_samples=int(sr.samples.shape[0]) if sr is not None else 0,
        ess_shape=math.nan)
    if sr is not None and "ess_posterior" in sr.diagnostics:
        values["ess_shape"] = float(sr.diagnostics["ess_posterior"])
    elif sr is not None and shape is not None and sr.samples.shape[0] > 0:
        values["ess_shape"] = float(effective_sample_size(
            sr.weights * shape.density(sr.samples[:, 2], sr.samples[:, 3])))
    return values
