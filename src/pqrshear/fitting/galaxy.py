"""One entry point per galaxy: PSF fit, LM fit, likelihood sampling, with failures as flags."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .. import flags as F
from ..errors import ModelError, PqrshearError, PqrshearValueError
from ..flags import flags_to_string
from ..gmix.likelihood import Likelihood
from ..gmix.models import bulge_disk_name, merge_narrow, model_table
from ..gmix.pixel import PIXEL_INTEGRATIONS, prepare_psf
from ..observation import ObservationList
from .lm import LMFit, fit_lm
from .posterior import LogPosterior
from .psf import PSFFit, fit_psf
from .samplers import (
    SampleResult,
    check_target,
    sample_emcee,
    sample_ensemble,
    sample_importance,
)

__all__ = ["GalaxyFit", "fit_galaxy", "sampler_table", "SAMPLERS", "MAX_CHI2_PER_PIXEL",
           "MERGE_T_FACTOR"]

SAMPLERS = ("isample", "emcee", "ensemble", "none")

#: chi^2 per weighted pixel of a blank model above which the weight map is taken to be no
#: inverse variance (``BAD_WEIGHT``).  An honest weight map gives ``1 + (S/N)^2 / npix``,
#: under 1e8 even for a saturating star; 1e20 would need some 1e22 photons in one stamp.
#: A fit that improves on the blank model has a lower chi^2, so this bounds it too.
MAX_CHI2_PER_PIXEL = 1e20
#: a weighted pixel value above which a stamp is not in counts (``BAD_INPUT``, not
#: ``BAD_WEIGHT``: the weight is not to blame); 1e20 counts is beyond any detector
MAX_PIXEL_VALUE = 1e20

#: the largest galaxy ``T`` a merged model table is built for (``merge_tol``), in units of
#: the larger of the LM fit's ``T`` and the PSF's; the merge error grows as its square
#: beyond it
MERGE_T_FACTOR = 4.0

_NAN6 = np.full(6, np.nan)

#: exceptions turned into the EXCEPTION flag (of the object, or of one exposure)
_CAUGHT = (PqrshearError, ValueError, RuntimeError, np.linalg.LinAlgError,
           FloatingPointError)


def _check_stamp(obs):
    """``(flag, message)`` for a galaxy stamp no fit can use, or None.

    ``EMPTY_IMAGE``: every weighted pixel is zero.  ``BAD_WEIGHT``: the weighted pixels'
    chi^2 per pixel against a blank model exceeds :data:`MAX_CHI2_PER_PIXEL` (or is not
    finite).  Both are decided from the pixels alone, before any fit.
    """
    pix = obs.pixels
    if not np.any(pix.data):
        return F.EMPTY_IMAGE, (f"image is zero on all {pix.npix} weighted pixels: nothing "
                               "to fit")
    with np.errstate(over="ignore", invalid="ignore"):
        chi2 = float(np.mean((pix.data * pix.sqrtw) ** 2))
    if not chi2 <= MAX_CHI2_PER_PIXEL:
        peak = float(np.max(np.abs(pix.data)))
        if not peak <= MAX_PIXEL_VALUE:  # the image is misscaled, not (only) the weight
            return F.BAD_INPUT, (f"image is not in counts: pixel values up to {peak:.3g} "
                                 f"(> {MAX_PIXEL_VALUE:g}; chi^2 per pixel {chi2:.3g} "
                                 "against a blank model)")
        return F.BAD_WEIGHT, (f"weight map is not an inverse variance: chi^2 per pixel "
                              f"{chi2:.3g} against a blank model (> {MAX_CHI2_PER_PIXEL:g}, "
                              f"weights up to {float(np.max(pix.sqrtw)) ** 2:.3g})")
    return None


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


def fit_galaxy(obs, model: str = "exp", prior=None, sampler: str = "isample",
               rng: np.random.Generator | None = None, psf_ngauss: int = 1,
               psf_gmix=None, pixel_integration: int = 0, lm_kw: dict | None = None,
               sampler_kw: dict | None = None, psf_method: str = "em",
               psf_maxiter: int | None = None, psf_tol: float | None = None,
               merge_tol: float | None = None) -> GalaxyFit:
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
    sampler : {"isample", "emcee", "ensemble", "none"}
        ``"isample"``: importance sampling from a Student-t around the LM point (fast);
        ``"emcee"``: the paper's affine-invariant MCMC with emcee; ``"ensemble"``: the
        same MCMC compiled (same moves and settings, several times faster);
        ``"none"``: LM only.
    rng : numpy.random.Generator
        Required for the samplers (the only source of randomness).
    psf_ngauss : int
        Gaussians in the PSF fit, 1 to 5 (1 in the paper).
    psf_method : {"em", "lm", "lm_free"}
        The PSF fit (:func:`~pqrshear.fitting.psf.fit_psf`); with an LM fit and
        ``pixel_integration="box"`` the PSF is fitted without its pixel and the box is
        applied to the galaxy model, exactly for any number of components.
    psf_maxiter, psf_tol : optional
        Limits of the PSF fit (None: its defaults).
    psf_gmix : GMix or sequence of GMix, optional
        A PSF mixture (one per exposure) to use instead of fitting the PSF images; like
        a fitted one, it is taken to include the pixel response (an LM fit made with
        ``box=True`` does not: use its image through ``psf_method`` instead, or add
        :func:`~pqrshear.gmix.pixel.box_covariance` to its covariances).
    pixel_integration : {0, 2, 3, "box"}
        0 (the paper): models are evaluated at pixel centres and the PSF fit stands in
        for the pixel.  ``"box"``: every convolved Gaussian gets the rest of the pixel's
        box from its cumulants (:mod:`pqrshear.gmix.pixel`), which removes the pixel
        approximation's bias at little extra cost.  2 or 3: the box is built into the PSF
        as 4 or 9 copies of each component (the same correction, several times slower;
        ``benchmarks/bench_pixel.py``).
    lm_kw, sampler_kw : dict, optional
        Extra arguments of :func:`~pqrshear.fitting.lm.fit_lm` and of the sampler
        (the importance sampler also gets ``prior``, for its ``target="posterior"``).
    merge_tol : float, optional
        Sample with the model's narrowest Gaussians merged into one where the PSF hides
        them (:func:`~pqrshear.gmix.models.merge_narrow`, with ``size`` the largest ``T``
        considered, :data:`MERGE_T_FACTOR` times the larger of the LM fit's and the
        PSF's, over the PSF's smallest variance): the same flux and ``T``, fewer
        Gaussians in every likelihood evaluation of the sampler.  The LM fit keeps the
        model's own table, so its result and the first proposal are those without the
        merge (later proposals and MCMC steps depend on the likelihood, so they may
        differ slightly).  None or 0 (the default here; ``fit.merge_tol`` of campaigns
        and ``measure`` defaults to 1e-4): no merge.

    Returns
    -------
    GalaxyFit
        Never raises for a bad galaxy: problems become flags (``EMPTY_IMAGE``,
        ``BAD_WEIGHT``, ``NO_PSF``, ``PSF_FIT_FAILED``, ``LM_*``, ``LOW_*``,
        ``SAMPLER_FAILED``, ``EXCEPTION``).  A stamp that is zero on every weighted pixel
        (``EMPTY_IMAGE``) or whose weights give a chi^2 per pixel above
        :data:`MAX_CHI2_PER_PIXEL` against a blank model (``BAD_WEIGHT``) is not fitted
        at all: ``error`` says why, and the galaxy has no samples.  Programming errors (an
        unknown sampler name, a missing ``rng``) do raise.
    """
    if sampler not in SAMPLERS:
        raise PqrshearValueError(f"sampler must be one of {SAMPLERS}, got {sampler!r}",
                                 value=sampler)
    if pixel_integration not in PIXEL_INTEGRATIONS:
        raise PqrshearValueError(f"pixel_integration must be one of {PIXEL_INTEGRATIONS}, "
                         f"got {pixel_integration!r}")
    if sampler != "none" and rng is None:
        raise PqrshearValueError("fit_galaxy needs rng=numpy.random.Generator for sampling",
                                 value=rng)
    if "prior" in (sampler_kw or {}):
        raise PqrshearValueError("sampler_kw must not hold 'prior': the samplers get "
                                 "fit_galaxy's prior", value=sorted(sampler_kw))
    if sampler == "isample":  # checked here: errors inside the fit become flags
        check_target((sampler_kw or {}).get("target", "likelihood"), prior)
    multi = isinstance(obs, ObservationList)
    exposures = list(obs) if multi else [obs]
    if isinstance(psf_gmix, (list, tuple, np.ndarray)):
        if len(psf_gmix) != len(exposures):
            raise PqrshearValueError(f"{len(psf_gmix)} PSF mixtures for {len(exposures)} "
                                     "exposures", value=len(psf_gmix))
        given = list(psf_gmix)
    else:
        given = [psf_gmix] * len(exposures)
    lm_kw = dict(lm_kw or {})
    sampler_kw = dict(sampler_kw or {})
    result = GalaxyFit(flags=0, model=model,
                       epoch_flags=np.zeros(len(exposures), dtype=np.int64))
    t0 = time.perf_counter()
    psf_kw = dict(ngauss=psf_ngauss, method=psf_method, maxiter=psf_maxiter, tol=psf_tol,
                  box=psf_method != "em" and pixel_integration == "box")
    try:
        used, psfs, box = [], [], False
        for i, (exposure, gm) in enumerate(zip(exposures, given, strict=True)):
            if multi:  # an exception in one exposure's PSF fit drops that exposure
                try:
                    epoch = _prepare_epoch(exposure, gm, pixel_integration, psf_kw)
                except _CAUGHT as err:
                    epoch = _Epoch(flags=F.EXCEPTION, error=f"{type(err).__name__}: {err}")
            else:
                epoch = _prepare_epoch(exposure, gm, pixel_integration, psf_kw)
            result.epoch_flags[i] = epoch.flags
            result.psfs.append(epoch.psf)
            if multi:
                if epoch.flags == 0:
                    used.append(i)
                    psfs.append(epoch.gmix)
                    box = epoch.box
                elif not result.error:
                    result.error = f"exposure {i}: {epoch.error or flags_to_string(epoch.flags)}"
            else:  # one stamp: fit what a flagged PSF fit still gives, as always
                result.flags |= epoch.flags
                result.error = epoch.error
                if epoch.gmix is not None:
                    used, psfs, box = [exposure], [epoch.gmix], epoch.box
        result.psf = next((p for p, f in zip(result.psfs, result.epoch_flags, strict=False)
                           if p is not None and (f == 0 or not multi)), None)
        if multi:
            if not used:
                result.flags |= int(np.bitwise_or.reduce(result.epoch_flags))
            elif len(used) < len(exposures):
                result.flags |= F.EPOCHS_DROPPED
        result.n_epochs = len(used)
        t1 = time.perf_counter()
        result.seconds["psf"] = t1 - t0
        if not used:
            return result
        fit_obs = used[0] if not multi else obs.subset(used)
        if multi:
            result.bands = fit_obs.band_names
        fit_psf_gmix = psfs[0] if not multi else psfs
        # maximum likelihood
        fit_model = model
        if model == BDF:
            result.bulge_fraction, result.lm = _fit_bulge_fraction(
                fit_obs, fit_psf_gmix, prior, box, lm_kw)
            fit_model = bulge_disk_name(result.bulge_fraction)
        else:
            result.lm = fit_lm(fit_obs, fit_psf_gmix, model=model, prior=prior, rng=rng,
                               box=box, **lm_kw)
        result.flags |= result.lm.flags
        t2 = time.perf_counter()
        result.seconds["lm"] = t2 - t1
        if sampler == "none" or not np.all(np.isfinite(result.lm.pars)):
            return result
        # sampling
        table = sampler_table(fit_model, result.lm.pars[4], psfs, merge_tol)
        result.model_ngauss = table.shape[1]
        logpost = LogPosterior(Likelihood(fit_model, fit_obs, fit_psf_gmix, box=box,
                                          table=table), prior)
        if sampler == "emcee":
            result.samples = sample_emcee(logpost, result.lm.pars, result.lm.cov, rng,
                                          **sampler_kw)
        elif sampler == "ensemble":
            result.samples = sample_ensemble(logpost, result.lm.pars, result.lm.cov, rng,
                                             **sampler_kw)
        else:
            result.samples = sample_importance(logpost, result.lm.pars, result.lm.cov, rng,
                                               prior=prior, **sampler_kw)
        result.flags |= result.samples.flags
        result.seconds["sample"] = time.perf_counter() - t2
    except _CAUGHT as err:
        result.flags |= F.EXCEPTION
        result.error = f"{type(err).__name__}: {err}"
    return result


#: the fitted-bulge-fraction model, and how closely its fraction is found
BDF = "bdf"
BULGE_FRACTION_TOL = 2e-3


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


def _fit_bulge_fraction(obs, psf, prior, box, lm_kw):
    """``(F, LMFit)``: the bulge fraction whose LM fit has the least pixel chi^2 (bounded
    Brent search over [0, 1]) and that fit, whose ``nfev`` counts every try."""
    from scipy.optimize import minimize_scalar

    fits = {}

    def chi2(f):
        lm = fit_lm(obs, psf, model=bulge_disk_name(f), prior=prior, box=box, **lm_kw)
        fits[f] = lm
        return lm.chi2 if np.isfinite(lm.chi2) else np.inf

    minimize_scalar(chi2, bounds=(0.0, 1.0), method="bounded",
                    options={"xatol": BULGE_FRACTION_TOL})
    for edge in (0.0, 1.0):  # the bounded search never tries the ends themselves
        chi2(edge)
    f = min(fits, key=lambda k: (fits[k].chi2 if np.isfinite(fits[k].chi2) else np.inf))
    lm = fits[f]
    lm.nfev = int(sum(x.nfev for x in fits.values()))
    return f, lm


@dataclass
class _Epoch:
    flags: int = 0
    error: str = ""
    psf: PSFFit | None = None
    gmix: object = None
    box: bool = False


def _prepare_epoch(obs, psf_gmix, pixel_integration, psf_kw) -> _Epoch:
    """Check one exposure's stamp, fit its PSF image (unless ``psf_gmix`` is given) and
    prepare the mixture for the pixel integration; problems become the epoch's flags."""
    epoch = _Epoch()
    bad = _check_stamp(obs)
    if bad is not None:
        epoch.flags, epoch.error = bad
        return epoch
    if psf_gmix is None:
        if not obs.has_psf:
            epoch.flags = F.NO_PSF
            epoch.error = "the observation has no PSF image to fit"
            return epoch
        epoch.psf = fit_psf(obs.psf, **psf_kw)
        epoch.flags |= epoch.psf.flags
        if epoch.psf.flags:
            epoch.error = epoch.psf.message
        if epoch.psf.gmix is None:
            return epoch
        psf_gmix = epoch.psf.gmix
    try:
        has_pixel = epoch.psf.pixel if epoch.psf is not None else True
        epoch.gmix, epoch.box = prepare_psf(
            psf_gmix, obs.jacobian, pixel_integration,
            psf_jacobian=obs.psf.jacobian if obs.has_psf else None, has_pixel=has_pixel)
    except ModelError as err:
        epoch.flags |= F.PSF_FIT_FAILED
        epoch.error = str(err)
        epoch.gmix = None
    return epoch
