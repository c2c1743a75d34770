"""The stages of a galaxy fit, each on its own: the PSF of every exposure, the maximum
likelihood, the likelihood samples.  :func:`~pqrshear.fitting.fit_galaxy` composes them;
P, Q, R are the estimator's (:mod:`pqrshear.estimate`).

Every stage records what went wrong as flags on the :class:`GalaxyFit` it is given and
leaves exceptions to the caller, which turns them into the ``EXCEPTION`` flag.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import flags as F
from ..errors import ModelError, PqrshearError, check_name
from ..flags import flags_to_string
from ..gmix.models import bulge_disk_name
from ..gmix.pixel import prepare_psf
from .lm import fit_lm
from .options import NO_SAMPLER, SAMPLERS, FitOptions
from .psf import PSFFit, fit_psf
from .samplers import SampleResult, sample_emcee, sample_ensemble, sample_importance

__all__ = ["PSFStage", "fit_exposure_psfs", "fit_max_likelihood", "sample_likelihood",
           "SAMPLER_FUNCTIONS", "MAX_CHI2_PER_PIXEL", "MAX_PIXEL_VALUE", "BDF",
           "BULGE_FRACTION_TOL", "check_stamp"]

#: chi^2 per weighted pixel of a blank model above which the weight map is taken to be no
#: inverse variance (``BAD_WEIGHT``).  An honest weight map gives ``1 + (S/N)^2 / npix``,
#: under 1e8 even for a saturating star; 1e20 would need some 1e22 photons in one stamp.
#: A fit that improves on the blank model has a lower chi^2, so this bounds it too.
MAX_CHI2_PER_PIXEL = 1e20
#: a weighted pixel value above which a stamp is not in counts (``BAD_INPUT``, not
#: ``BAD_WEIGHT``: the weight is not to blame); 1e20 counts is beyond any detector
MAX_PIXEL_VALUE = 1e20

#: the fitted-bulge-fraction model, and how closely its fraction is found
BDF = "bdf"
BULGE_FRACTION_TOL = 2e-3

#: exceptions turned into the EXCEPTION flag (of the object, or of one exposure)
CAUGHT = (PqrshearError, ValueError, RuntimeError, np.linalg.LinAlgError,
          FloatingPointError)


# --------------------------------------------------------------------------- PSF
def check_stamp(obs):
    """``(flag, message)`` for a galaxy stamp no fit can use, or None.

    ``EMPTY_IMAGE``: every weighted pixel is zero.  ``BAD_WEIGHT``: the weighted pixels'
    chi^2 per pixel against a blank model exceeds :data:`MAX_CHI2_PER_PIXEL` (or is not
    finite), unless a weighted pixel exceeds :data:`MAX_PIXEL_VALUE`: then ``BAD_INPUT``
    (the image is misscaled, not the weight).  All are decided from the pixels alone,
    before any fit.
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
class _Epoch:
    flags: int = 0
    error: str = ""
    psf: PSFFit | None = None
    gmix: object = None
    box: bool = False


def prepare_epoch(obs, psf_gmix, options: FitOptions) -> _Epoch:
    """Check one exposure's stamp, fit its PSF image (unless ``psf_gmix`` is given) and
    prepare the mixture for the pixel integration; problems become the epoch's flags."""
    epoch = _Epoch()
    bad = check_stamp(obs)
    if bad is not None:
        epoch.flags, epoch.error = bad
        return epoch
    if psf_gmix is None:
        if not obs.has_psf:
            epoch.flags = F.NO_PSF
            epoch.error = "the observation has no PSF image to fit"
            return epoch
        box = options.psf_method != "em" and options.pixel_integration == "box"
        epoch.psf = fit_psf(obs.psf, box=box, **options.psf_kw)
        epoch.flags |= epoch.psf.flags
        if epoch.psf.flags:
            epoch.error = epoch.psf.message
        if epoch.psf.gmix is None:
            return epoch
        psf_gmix = epoch.psf.gmix
    try:
        has_pixel = epoch.psf.pixel if epoch.psf is not None else True
        epoch.gmix, epoch.box = prepare_psf(
            psf_gmix, obs.jacobian, options.pixel_integration,
            psf_jacobian=obs.psf.jacobian if obs.has_psf else None, has_pixel=has_pixel)
    except ModelError as err:
        epoch.flags |= F.PSF_FIT_FAILED
        epoch.error = str(err)
        epoch.gmix = None
    return epoch


@dataclass
class PSFStage:
    """What the PSF stage leaves for the galaxy fit.

    Attributes
    ----------
    used : list
        The exposures fitted (positions for several; the one Observation for one).
    gmix : list of GMix
        Their prepared PSF mixtures.
    box : bool
        The likelihood applies the pixel's box to each convolved Gaussian.
    """

    used: list = field(default_factory=list)
    gmix: list = field(default_factory=list)
    box: bool = False


def _one_epoch(exposure, gm, options, multi) -> _Epoch:
    if not multi:
        return prepare_epoch(exposure, gm, options)
    try:  # an exception in one exposure's PSF fit drops that exposure
        return prepare_epoch(exposure, gm, options)
    except CAUGHT as err:
        return _Epoch(flags=F.EXCEPTION, error=f"{type(err).__name__}: {err}")


def fit_exposure_psfs(result, exposures, given, options: FitOptions, multi: bool) -> PSFStage:
    """Check every exposure and fit its PSF: the stage's flags, errors and PSF fits go
    into ``result`` (a :class:`~pqrshear.fitting.GalaxyFit`).

    With several exposures (``multi``) a flagged one is left out and the object flagged
    ``EPOCHS_DROPPED`` (or, none left, given their flags); a single stamp is fitted with
    what a flagged PSF fit still gives.
    """
    stage = PSFStage()
    for i, (exposure, gm) in enumerate(zip(exposures, given, strict=True)):
        epoch = _one_epoch(exposure, gm, options, multi)
        result.epoch_flags[i] = epoch.flags
        result.psfs.append(epoch.psf)
        if multi:
            if epoch.flags == 0:
                stage.used.append(i)
                stage.gmix.append(epoch.gmix)
                stage.box = epoch.box
            elif not result.error:
                result.error = f"exposure {i}: {epoch.error or flags_to_string(epoch.flags)}"
        else:
            result.flags |= epoch.flags
            result.error = epoch.error
            if epoch.gmix is not None:
                stage.used, stage.gmix, stage.box = [exposure], [epoch.gmix], epoch.box
    result.psf = next((p for p, f in zip(result.psfs, result.epoch_flags, strict=False)
                       if p is not None and (f == 0 or not multi)), None)
    if multi:
        if not stage.used:
            result.flags |= int(np.bitwise_or.reduce(result.epoch_flags))
        elif len(stage.used) < len(exposures):
            result.flags |= F.EPOCHS_DROPPED
    result.n_epochs = len(stage.used)
    return stage


# --------------------------------------------------------------------------- LM
def fit_max_likelihood(obs, psf_gmix, model: str, prior, rng, box: bool, lm_kw: dict):
    """The maximum-likelihood fit: ``(bulge_fraction, LMFit, model of the samples)``.

    For :data:`BDF` the bulge fraction whose LM fit has the least pixel chi^2 (then fixed
    as ``bd:F``); for any other model NaN, the LM fit of ``model``, and ``model``.
    """
    if model == BDF:
        fraction, lm = _fit_bulge_fraction(obs, psf_gmix, prior, box, lm_kw)
        return fraction, lm, bulge_disk_name(fraction)
    lm = fit_lm(obs, psf_gmix, model=model, prior=prior, rng=rng, box=box, **lm_kw)
    return float("nan"), lm, model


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


# --------------------------------------------------------------------------- sampling
def _isample(logpost, lm, rng, prior, kw):
    return sample_importance(logpost, lm.pars, lm.cov, rng, prior=prior, **kw)


def _emcee(logpost, lm, rng, prior, kw):
    return sample_emcee(logpost, lm.pars, lm.cov, rng, **kw)


def _ensemble(logpost, lm, rng, prior, kw):
    return sample_ensemble(logpost, lm.pars, lm.cov, rng, **kw)


#: sampler name -> ``f(logpost, lm, rng, prior, sampler_kw) -> SampleResult``
SAMPLER_FUNCTIONS = {"isample": _isample, "emcee": _emcee, "ensemble": _ensemble}
if set(SAMPLER_FUNCTIONS) | {NO_SAMPLER} != set(SAMPLERS):  # pragma: no cover - a typo
    raise ImportError("fitting.stages: SAMPLER_FUNCTIONS and options.SAMPLERS differ")


def sample_likelihood(sampler: str, logpost, lm, rng, prior=None,
                      sampler_kw: dict | None = None) -> SampleResult:
    """Samples of ``logpost`` started from the LM fit ``lm`` with the named sampler.

    Raises
    ------
    UnknownChoiceError
        ``sampler`` is not one of :data:`SAMPLER_FUNCTIONS`.
    """
    check_name("sampler", sampler, tuple(SAMPLER_FUNCTIONS))
    return SAMPLER_FUNCTIONS[sampler](logpost, lm, rng, prior, dict(sampler_kw or {}))
