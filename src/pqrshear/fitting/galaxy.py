"""One entry point per galaxy: PSF fit, LM fit, likelihood sampling, with failures as flags."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .. import flags as F
from ..errors import MissingPSFError, ModelError, PqrshearError, PqrshearValueError
from ..gmix.likelihood import Likelihood
from ..gmix.pixel import PIXEL_INTEGRATIONS, prepare_psf
from .lm import LMFit, fit_lm
from .posterior import LogPosterior
from .psf import PSFFit, fit_psf
from .samplers import SampleResult, sample_emcee, sample_ensemble, sample_importance

__all__ = ["GalaxyFit", "fit_galaxy", "SAMPLERS", "MAX_CHI2_PER_PIXEL"]

SAMPLERS = ("isample", "emcee", "ensemble", "none")

#: chi^2 per weighted pixel of a blank model above which the weight map is taken to be no
#: inverse variance (``BAD_WEIGHT``).  An honest weight map gives ``1 + (S/N)^2 / npix``,
#: under 1e8 even for a saturating star; 1e20 would need some 1e22 photons in one stamp.
#: A fit that improves on the blank model has a lower chi^2, so this bounds it too.
MAX_CHI2_PER_PIXEL = 1e20

_NAN6 = np.full(6, np.nan)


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
        The message of an exception turned into the ``EXCEPTION`` flag, if any.
    """

    flags: int
    model: str
    psf: PSFFit | None = None
    lm: LMFit | None = None
    samples: SampleResult | None = None
    seconds: dict = field(default_factory=dict)
    error: str = ""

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
    def usable(self) -> bool:
        """True when there are samples to average P, Q, R over."""
        return self.samples is not None and not (self.flags & (F.SAMPLER_FAILED | F.EXCEPTION))


def fit_galaxy(obs, model: str = "exp", prior=None, sampler: str = "isample",
               rng: np.random.Generator | None = None, psf_ngauss: int = 1,
               psf_gmix=None, pixel_integration: int = 0, lm_kw: dict | None = None,
               sampler_kw: dict | None = None, psf_method: str = "em",
               psf_maxiter: int | None = None, psf_tol: float | None = None) -> GalaxyFit:
    """Measure one galaxy: fit the PSF image, find the maximum likelihood, sample.

    Parameters
    ----------
    obs : Observation
        The galaxy stamp with its PSF observation (``obs.psf``) unless ``psf_gmix`` is
        given.
    model : {"exp", "dev", "gauss"}
    prior : JointPrior, optional
        Non-shape priors used in LM and in sampling (the shape prior is never applied).
    sampler : {"isample", "emcee", "ensemble", "none"}
        ``"isample"``: importance sampling from a Student-t around the LM point (fast);
        ``"emcee"``: the paper's affine-invariant MCMC with emcee; ``"ensemble"``: the
        same MCMC compiled (same moves and settings, several times faster);
        ``"none"``: LM only.
    rng : numpy.random.Generator
        Required for the samplers (the only source of randomness).
    psf_ngauss : int
        Gaussians in the PSF fit, 1 to 5 (1 in the paper).
    psf_method : {"em", "lm"}
        The PSF fit (:func:`~pqrshear.fitting.psf.fit_psf`); with ``"lm"`` and
        ``pixel_integration="box"`` the PSF is fitted without its pixel and the box is
        applied to the galaxy model, exactly for any number of components.
    psf_maxiter, psf_tol : optional
        Limits of the PSF fit (None: its defaults).
    psf_gmix : GMix, optional
        A PSF mixture to use instead of fitting ``obs.psf``; like a fitted one, it is
        taken to include the pixel response.
    pixel_integration : {0, 2, 3, "box"}
        0 (the paper): models are evaluated at pixel centres and the PSF fit stands in
        for the pixel.  ``"box"``: every convolved Gaussian gets the rest of the pixel's
        box from its cumulants (:mod:`pqrshear.gmix.pixel`), which removes the pixel
        approximation's bias at little extra cost.  2 or 3: the box is built into the PSF
        as 4 or 9 copies of each component (the same correction, several times slower;
        ``benchmarks/bench_pixel.py``).
    lm_kw, sampler_kw : dict, optional
        Extra arguments of :func:`~pqrshear.fitting.lm.fit_lm` and of the sampler.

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
    lm_kw = dict(lm_kw or {})
    sampler_kw = dict(sampler_kw or {})
    result = GalaxyFit(flags=0, model=model)
    t0 = time.perf_counter()
    try:
        # the stamp itself
        bad = _check_stamp(obs)
        if bad is not None:
            result.flags |= bad[0]
            result.error = bad[1]
            return result
        # the PSF
        if psf_gmix is None:
            if not obs.has_psf:
                raise MissingPSFError("the observation has no PSF image to fit")
            result.psf = fit_psf(obs.psf, ngauss=psf_ngauss, method=psf_method,
                                 maxiter=psf_maxiter, tol=psf_tol,
                                 box=psf_method == "lm" and pixel_integration == "box")
            result.flags |= result.psf.flags
            if result.psf.gmix is None:
                result.seconds["psf"] = time.perf_counter() - t0
                return result
            psf_gmix = result.psf.gmix
        try:
            has_pixel = result.psf.pixel if result.psf is not None else True
            psf_gmix, box = prepare_psf(psf_gmix, obs.jacobian, pixel_integration,
                                        psf_jacobian=obs.psf.jacobian if obs.has_psf else None,
                                        has_pixel=has_pixel)
        except ModelError as err:
            result.flags |= F.PSF_FIT_FAILED
            result.error = str(err)
            result.seconds["psf"] = time.perf_counter() - t0
            return result
        t1 = time.perf_counter()
        result.seconds["psf"] = t1 - t0
        # maximum likelihood
        result.lm = fit_lm(obs, psf_gmix, model=model, prior=prior, rng=rng, box=box, **lm_kw)
        result.flags |= result.lm.flags
        t2 = time.perf_counter()
        result.seconds["lm"] = t2 - t1
        if sampler == "none" or not np.all(np.isfinite(result.lm.pars)):
            return result
        # sampling
        logpost = LogPosterior(Likelihood(model, obs, psf_gmix, box=box), prior)
        if sampler == "emcee":
            result.samples = sample_emcee(logpost, result.lm.pars, result.lm.cov, rng,
                                          **sampler_kw)
        elif sampler == "ensemble":
            result.samples = sample_ensemble(logpost, result.lm.pars, result.lm.cov, rng,
                                             **sampler_kw)
        else:
            result.samples = sample_importance(logpost, result.lm.pars, result.lm.cov, rng,
                                               **sampler_kw)
        result.flags |= result.samples.flags
        result.seconds["sample"] = time.perf_counter() - t2
    except MissingPSFError as err:
        result.flags |= F.NO_PSF
        result.error = str(err)
    except (PqrshearError, ValueError, RuntimeError, np.linalg.LinAlgError,
            FloatingPointError) as err:
        result.flags |= F.EXCEPTION
        result.error = f"{type(err).__name__}: {err}"
    return result
