"""One entry point per galaxy: PSF fit, LM fit, likelihood sampling, with failures as flags.

:func:`fit_galaxy` composes the stages of :mod:`.stages` (the PSF of every exposure,
the maximum likelihood, the samples) with the settings of one
:class:`~pqrshear.fitting.options.FitOptions`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .. import flags as F
from ..errors import PqrshearValueError
from ..gmix.likelihood import Likelihood
from ..gmix.models import merge_narrow, model_table
from ..observation import ObservationList
from .lm import LMFit
from .options import NO_SAMPLER, SAMPLERS, FitOptions
from .posterior import LogPosterior
from .psf import PSFFit
from .samplers import SampleResult, check_target
from .stages import (
    BDF,
    BULGE_FRACTION_TOL,
    CAUGHT,
    MAX_CHI2_PER_PIXEL,
    fit_exposure_psfs,
    fit_max_likelihood,
    sample_likelihood,
)

__all__ = ["GalaxyFit", "fit_galaxy", "sampler_table", "SAMPLERS", "MAX_CHI2_PER_PIXEL",
           "MERGE_T_FACTOR", "BDF", "BULGE_FRACTION_TOL"]

#: the largest galaxy ``T`` a merged model table is built for (``merge_tol``), in units of
#: the larger of the LM fit's ``T`` and the PSF's; the merge error grows as its square
#: beyond it
MERGE_T_FACTOR = 4.0

_NAN6 = np.full(6, np.nan)

#: fit_galaxy's keywords that FitOptions holds (None: not given)
_OPTION_KEYWORDS = ("sampler", "psf_ngauss", "pixel_integration", "lm_kw", "sampler_kw",
                    "psf_method", "psf_maxiter", "psf_tol", "merge_tol")


@dataclass
class GalaxyFit:
    """Everything measured for one galaxy.

    Attributes
    ----------
    flags : int
        OR of all stages' flags; 0 is a clean fit.  A galaxy whose ``samples`` is None
        (PSF or LM failure) cannot enter the estimator and is counted as flagged.
    psf : PSFFit or None
    lm : LMFit or None
    samples : SampleResult or None
    model : str
    seconds : dict
        Wall time of each stage (``psf``, ``lm``, ``sample``).
    error : str
        Why the galaxy (or, for several exposures, the first dropped exposure) was not
        fitted, or the message of an exception turned into the ``EXCEPTION`` flag.
    epoch_flags : ndarray of int
        Flags of each exposure's stamp and PSF fit (one entry for a single stamp); for an
        :class:`~pqrshear.observation.ObservationList`, exposures with non-zero flags
        are left out of the fit.
    n_epochs : int
        Exposures in the galaxy fit.
    psfs : list of PSFFit or None
        Each exposure's PSF fit (None where it was given or not reached).
    bands : tuple
        The bands whose fluxes follow ``T`` in ``pars`` (several for a multi-band
        :class:`~pqrshear.observation.ObservationList`; bands whose exposures were all
        left out are not fitted).
    bulge_fraction : float
        The bulge fraction of a ``bdf`` fit (the maximum likelihood, then fixed for the
        samples); NaN for the other models.
    model_ngauss : int
        Gaussians in the galaxy model the sampler took: fewer than the model's own where
        ``merge_tol`` merged its narrowest (0 where sampling was not reached).
    """

    flags: int
    model: str
    psf: PSFFit | None = None
    lm: LMFit | None = None
    samples: SampleResult | None = None
    seconds: dict = field(default_factory=dict)
    error: str = ""
    epoch_flags: np.ndarray = field(default_factory=lambda: np.zeros(1, dtype=np.int64))
    n_epochs: int = 0
    psfs: list = field(default_factory=list)
    bands: tuple = (0,)
    bulge_fraction: float = float("nan")
    model_ngauss: int = 0

    @property
    def pars(self) -> np.ndarray:
        return self.lm.pars if self.lm is not None else _NAN6.copy()

    @property
    def pars_err(self) -> np.ndarray:
        return self.lm.pars_err if self.lm is not None else _NAN6.copy()

    @property
    def s2n(self) -> float:
        return self.lm.s2n if self.lm is not None else np.nan

    @property
    def nlike(self) -> int:
        """Likelihood evaluations: LM function evaluations plus the sampler's."""
        n = self.lm.nfev if self.lm is not None else 0
        return n + (self.samples.nlike if self.samples is not None else 0)

    @property
    def unused_epoch_flags(self) -> np.ndarray:
        """Per exposure: 0 where the galaxy fit used it, else its flags (a bare stamp with
        a flagged PSF fit is fitted still, so all zeros when every exposure was used)."""
        if self.n_epochs == len(self.epoch_flags):
            return np.zeros(len(self.epoch_flags), dtype=np.int64)
        return np.asarray(self.epoch_flags, dtype=np.int64)

    @property
    def usable(self) -> bool:
        """True when there are samples to average P, Q, R over and no flag keeps the object
        out of the ensemble by default (:data:`~pqrshear.flags.DEFAULT_DROP_MASK`: a
        single stamp whose PSF fit failed is still fitted, but not usable)."""
        return self.samples is not None and not (self.flags & F.DEFAULT_DROP_MASK)


def fit_galaxy(obs, model: str = "exp", prior=None, sampler: str | None = None,
               rng: np.random.Generator | None = None, psf_ngauss: int | None = None,
               psf_gmix=None, pixel_integration: int | str | None = None,
               lm_kw: dict | None = None, sampler_kw: dict | None = None,
               psf_method: str | None = None, psf_maxiter: int | None = None,
               psf_tol: float | None = None, merge_tol: float | None = None, *,
               options: FitOptions | None = None) -> GalaxyFit:
    """Measure one galaxy: fit the PSF image, find the maximum likelihood, sample.

    Parameters
    ----------
    obs : Observation or ObservationList
        The galaxy stamp with its PSF observation (``obs.psf``) unless ``psf_gmix`` is
        given; or the object's exposures, each with its own PSF, fitted jointly (one
        centre, shape, size and flux in sky coordinates).  Exposures whose stamp or PSF
        fit is flagged are left out (``epoch_flags``; the object is flagged
        ``EPOCHS_DROPPED``); with none left, the object carries their flags.
    model : {"exp", "dev", "gauss", "bdf"} or "bd:F"
        The galaxy model.  ``"bd:F"``: a de Vaucouleurs bulge of flux fraction ``F`` and
        an exponential disk of one shape (:func:`~pqrshear.gmix.models.bulge_disk_table`);
        ``"bdf"``: the same with ``F`` fitted, the maximum of the LM likelihood over
        ``F`` in [0, 1] (to :data:`BULGE_FRACTION_TOL`), then fixed for the samples.
    prior : JointPrior, optional
        Non-shape priors used in LM and in sampling (the shape prior is never in the
        likelihood samples' weights; the importance sampler's ``target="posterior"``
        aims its proposals with it).
    rng : numpy.random.Generator
        Required for the samplers (the only source of randomness).
    psf_gmix : GMix or sequence of GMix, optional
        A PSF mixture (one per exposure) to use instead of fitting the PSF images; like
        a fitted one, it is taken to include the pixel response (an LM fit made with
        ``box=True`` does not: use its image through ``psf_method`` instead, or add
        :func:`~pqrshear.gmix.pixel.box_covariance` to its covariances).
    options : FitOptions, optional
        The fit's settings as one object: ``FitOptions()`` is what ``pqrshear measure``
        uses by default, ``FitOptions.paper()`` the paper's.  Without it the settings are
        the paper's, changed by the keywords below (which may not be given with it).
    sampler, sampler_kw, psf_ngauss, psf_method, psf_maxiter, psf_tol, \
pixel_integration, merge_tol, lm_kw : optional
        The fields of :class:`~pqrshear.fitting.options.FitOptions`, on top of
        :meth:`FitOptions.paper` (one EM Gaussian for the PSF, models at pixel centres,
        no merge, the importance sampler at its defaults).  ``sampler``: ``"isample"``
        (importance sampling from a Student-t around the LM point), ``"emcee"`` (the
        paper's affine-invariant MCMC with emcee), ``"ensemble"`` (the same compiled) or
        ``"none"`` (LM only).  ``pixel_integration``: 0 (the paper: models at pixel
        centres), ``"box"`` (the box's cumulants on every convolved Gaussian), 2 or 3
        (4 or 9 copies of each PSF component).  ``merge_tol``: sample with the model's
        narrowest Gaussians merged where the PSF hides them (:func:`sampler_table`).

    Returns
    -------
    GalaxyFit
        Never raises for a bad galaxy: problems become flags (``EMPTY_IMAGE``,
        ``BAD_WEIGHT``, ``BAD_INPUT``, ``NO_PSF``, ``PSF_FIT_FAILED``, ``LM_*``, ``LOW_*``,
        ``SAMPLER_FAILED``, ``EXCEPTION``).  A stamp that is zero on every weighted pixel
        (``EMPTY_IMAGE``) or whose weights give a chi^2 per pixel above
        :data:`MAX_CHI2_PER_PIXEL` against a blank model (``BAD_WEIGHT``, or ``BAD_INPUT``
        where its pixel values exceed :data:`~pqrshear.fitting.stages.MAX_PIXEL_VALUE`) is
        not fitted at all: ``error`` says why, and the galaxy has no samples.  Programming
        errors (an unknown sampler name, a missing ``rng``) do raise.
    """
    given = {k: v for k, v in zip(_OPTION_KEYWORDS, (
        sampler, psf_ngauss, pixel_integration, lm_kw, sampler_kw, psf_method, psf_maxiter,
        psf_tol, merge_tol), strict=True) if v is not None}
    opts = _resolve_options(options, given)
    _check_call(model, opts, prior, rng)
    multi = isinstance(obs, ObservationList)
    exposures = list(obs) if multi else [obs]
    psfs_given = _given_psfs(psf_gmix, len(exposures))
    result = GalaxyFit(flags=0, model=model, epoch_flags=np.zeros(len(exposures), np.int64))
    t0 = time.perf_counter()
    try:
        stage = fit_exposure_psfs(result, exposures, psfs_given, opts, multi)
        result.seconds["psf"] = time.perf_counter() - t0
        if stage.used:
            _fit_and_sample(result, obs, stage, multi, model, prior, rng, opts)
    except CAUGHT as err:
        result.flags |= F.EXCEPTION
        result.error = f"{type(err).__name__}: {err}"
    return result


def _fit_and_sample(result, obs, stage, multi, model, prior, rng, opts) -> None:
    """The LM and sampling stages on the exposures the PSF stage kept."""
    t1 = time.perf_counter()
    fit_obs = stage.used[0] if not multi else obs.subset(stage.used)
    if multi:
        result.bands = fit_obs.band_names
    psf = stage.gmix[0] if not multi else stage.gmix
    result.bulge_fraction, result.lm, fit_model = fit_max_likelihood(
        fit_obs, psf, model, prior, rng, stage.box, dict(opts.lm_kw))
    result.flags |= result.lm.flags
    t2 = time.perf_counter()
    result.seconds["lm"] = t2 - t1
    if opts.sampler == NO_SAMPLER or not np.all(np.isfinite(result.lm.pars)):
        return
    table = sampler_table(fit_model, result.lm.pars[4], stage.gmix, opts.merge_tol)
    result.model_ngauss = table.shape[1]
    logpost = LogPosterior(Likelihood(fit_model, fit_obs, psf, box=stage.box, table=table),
                           prior)
    result.samples = sample_likelihood(opts.sampler, logpost, result.lm, rng, prior,
                                       opts.sampler_kw)
    result.flags |= result.samples.flags
    result.seconds["sample"] = time.perf_counter() - t2


def _resolve_options(options, given: dict) -> FitOptions:
    if options is None:
        base = FitOptions.paper()
        return base.replace(**given) if given else base
    if not isinstance(options, FitOptions):
        raise PqrshearValueError("options must be a FitOptions", value=options)
    if given:
        raise PqrshearValueError(f"give options= or the keywords {sorted(given)}, not both "
                                 "(options.replace(...) changes a field)", value=sorted(given))
    return options


def _check_call(model, opts: FitOptions, prior, rng) -> None:
    """Programming errors, raised before any fit (errors inside it become flags)."""
    if model != BDF:
        model_table(model)  # UnknownModelError (or ModelError for a bad bd:F)
    if opts.sampler != NO_SAMPLER and rng is None:
        raise PqrshearValueError("fit_galaxy needs rng=numpy.random.Generator for sampling",
                                 value=rng)
    if opts.sampler == "isample":
        check_target(opts.sampler_kw.get("target", "likelihood"), prior)


def _given_psfs(psf_gmix, n: int) -> list:
    if isinstance(psf_gmix, (list, tuple, np.ndarray)):
        if len(psf_gmix) != n:
            raise PqrshearValueError(f"{len(psf_gmix)} PSF mixtures for {n} exposures",
                                     value=len(psf_gmix))
        return list(psf_gmix)
    return [psf_gmix] * n


def sampler_table(model: str, T_lm: float, psfs, merge_tol: float | None) -> np.ndarray:
    """``model``'s mixture table for the sampler (``fit_galaxy``'s ``merge_tol``).

    Parameters
    ----------
    model : str
        The galaxy model.
    T_lm : float
        The LM fit's ``T``.
    psfs : sequence of GMix
        The PSF mixture of each exposure, as the likelihood takes them.
    merge_tol : float or None
        :func:`~pqrshear.gmix.models.merge_narrow`'s ``tol``; None or 0: no merge.

    Returns
    -------
    array (2, ncomp)
        The table with its narrowest Gaussians merged for a ``T`` up to
        :data:`MERGE_T_FACTOR` times the larger of ``T_lm`` and the PSFs', over the PSFs'
        smallest variance (none merged if that is not positive and finite).
    """
    table = model_table(model)
    if not merge_tol:
        return table
    var_min = min(_smallest_variance(p) for p in psfs)
    if not var_min > 0.0:
        return table
    psf_T = max(float(np.trace(p.covariance())) for p in psfs)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        size = MERGE_T_FACTOR * max(float(T_lm), psf_T) / var_min
    if not (np.isfinite(size) and size > 0.0):
        return table
    return merge_narrow(table, size, merge_tol)


def _smallest_variance(psf) -> float:
    """The smallest eigenvalue of the covariances of a PSF mixture's components."""
    irr, irc, icc = psf.data[:, 3], psf.data[:, 4], psf.data[:, 5]
    half = 0.5 * (irr + icc)
    return float(np.min(half - np.sqrt(0.25 * (irr - icc) ** 2 + irc**2)))
