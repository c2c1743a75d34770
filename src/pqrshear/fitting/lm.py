"""Maximum-likelihood galaxy fits by Levenberg-Marquardt with non-shape priors."""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from .. import flags as F
from ..errors import PqrshearValueError
from ..gmix import GMix
from ..gmix.likelihood import Likelihood
from ..observation import ObservationList
from ..priors.nonshape import band_table, n_prior_residuals, prior_table
from . import _kernels

__all__ = ["LMFit", "fit_lm", "guess_pars"]

_BAD_RESIDUAL = 1e5  # returned for invalid parameters: LM backs away from them


@dataclass
class LMFit:
    """Result of :func:`fit_lm`.

    Attributes
    ----------
    pars : ndarray (6,)
        Best-fit ``(v, u, g1, g2, T, flux)`` (NaN if the fit failed); with several bands
        ``(v, u, g1, g2, T, flux_0 .. flux_{B-1})``.
    cov : ndarray (6, 6)
        Covariance from the inverse of ``J^T J`` at the best fit (priors included).
    pars_err : ndarray (6,)
        ``sqrt(diag(cov))``.
    chi2 : float
        Pixel chi^2 at the best fit (priors excluded); ``dof = npix - 6``.
    s2n : float
        Matched S/N of the best-fit model.
    nfev : int
        Residual evaluations (all tries).
    ntry : int
        Tries used.
    flags : int
        Bits from :mod:`pqrshear.flags`.
    """

    pars: np.ndarray
    cov: np.ndarray
    pars_err: np.ndarray
    chi2: float
    dof: int
    s2n: float
    nfev: int
    ntry: int
    flags: int
    message: str = ""
    extra: dict = field(default_factory=dict)


class _Problem:
    """Stacked residuals (pixels, then priors) and their analytic Jacobian, for scipy."""

    def __init__(self, like: Likelihood, ptable):
        self.like = like
        self.ptable = ptable
        npix = like.npix
        nres = n_prior_residuals(ptable)
        npar = like.npars
        self._bufs = (np.empty(npix), np.empty((npar, npix)), np.empty(nres),
                      np.empty((nres, npar)))
        self._r = np.empty(npix + nres)
        self._J = np.empty((npix + nres, npar))
        self._x = None
        self.nfev = 0

    def _eval(self, pars):
        pars = np.array(pars, dtype=np.float64)
        if self._x is not None and np.array_equal(pars, self._x):
            return self._ok
        like = self.like
        self.nfev += 1
        self._ok = _kernels._residuals_and_jacobian(
            pars, like.table, like._psf, like.layout, like._gm_obj, like._gm_conv,
            *self._bufs[:2], self.ptable, *self._bufs[2:], self._r, self._J)
        self._x = pars
        return self._ok

    def residuals(self, pars):
        if not self._eval(pars):
            return np.full(self._r.size, _BAD_RESIDUAL)
        return self._r.copy()

    def jacobian(self, pars):
        if not self._eval(pars):
            return np.zeros_like(self._J)
        return self._J.copy()


def guess_pars(obs, psf_T, rng: np.random.Generator | None = None, width=0.0):
    """A starting point from the image moments, optionally perturbed.

    Centre at the sky origin, shape zero, ``T`` from the weighted second moment minus
    the PSF's (at least ``psf_T / 4``), flux from the pixel sum.  For an
    :class:`~pqrshear.observation.ObservationList` (``psf_T`` one per exposure, or one
    for all) ``T`` is the mean over the exposures and each band's flux the mean over its
    exposures.  With ``rng`` and
    ``width > 0`` each entry is perturbed by a fractional ``width``.
    """
    exposures = list(obs) if isinstance(obs, ObservationList) else [obs]
    band = obs.band_index if isinstance(obs, ObservationList) else np.zeros(1, dtype=int)
    nband = int(band.max()) + 1
    psf_Ts = np.broadcast_to(np.asarray(psf_T, dtype=np.float64), (len(exposures),))
    Ts, fluxes = [], []
    for o, pT in zip(exposures, psf_Ts, strict=True):
        pix = o.pixels
        data = pix.data
        pos = np.clip(data, 0, None)
        flux = float(data.sum())
        tot = pos.sum()
        T = float(pos @ (pix.v**2 + pix.u**2) / tot) - pT if tot > 0 else pT
        Ts.append(max(T, 0.25 * pT))
        if not flux > 0:
            flux = float(tot) if tot > 0 else 1.0
        fluxes.append(flux)
    fluxes = np.array(fluxes)
    band_flux = [float(np.mean(fluxes[band == b])) for b in range(nband)]
    guess = np.array([0.0, 0.0, 0.0, 0.0, float(np.mean(Ts))] + band_flux)
    if rng is not None and width > 0:
        scale = exposures[0].jacobian.scale
        guess[0:2] += rng.uniform(-width, width, 2) * scale
        guess[2:4] += rng.uniform(-width, width, 2) * 0.3
        guess[4] *= 1.0 + rng.uniform(-width, width)
        guess[5:] *= 1.0 + (rng.uniform(-width, width) if nband == 1
                            else rng.uniform(-width, width, nband))
    return guess


def _covariance(jac):
    jtj = jac.T @ jac
    try:
        cov = np.linalg.inv(jtj)
    except np.linalg.LinAlgError:
        return None
    if not np.all(np.isfinite(cov)) or np.any(np.diag(cov) <= 0):
        return None
    return 0.5 * (cov + cov.T)


def fit_lm(obs, psf, model: str = "exp", prior=None, guess=None,
           rng: np.random.Generator | None = None, ntry: int = 3, xtol: float = 1e-6,
           ftol: float = 1e-8, maxiter: int = 200, method: str = "compiled",
           box: bool = False, table=None) -> LMFit:
    """Levenberg-Marquardt maximum-likelihood fit of a galaxy model convolved with ``psf``.

    The residual vector is the normalised pixel residuals followed by the residuals of the
    non-shape priors, so the optimum is the maximum of likelihood times priors; the
    Jacobian is analytic.  When a try fails (no convergence, singular covariance, at a
    bound) a new try starts from a perturbed guess drawn with ``rng``; the best try is
    kept.

    Parameters
    ----------
    obs : Observation or ObservationList
        The stamp, or the exposures of one object (fitted jointly).
    psf : GMix or sequence of GMix
        The fitted PSF mixture (one per exposure of an ``ObservationList``).
    model : {"exp", "dev", "gauss"}
    prior : JointPrior, optional
        Non-shape priors added as residuals; its shape slot is ignored.
    guess : array_like (6,), optional
        Starting point; default :func:`guess_pars`.
    rng : numpy.random.Generator, optional
        For the perturbed guesses of later tries (default: a fixed seed, so the fit is
        deterministic).
    ntry : int
        Maximum number of tries.
    method : {"compiled", "scipy"}
        ``"compiled"``: the whole LM loop in numba (fast, the default); ``"scipy"``:
        :func:`scipy.optimize.least_squares` with ``method="lm"`` (MINPACK) on the same
        residuals and Jacobian, kept as a reference.
    box : bool
        Apply the pixel's box to the model as a filter (:mod:`pqrshear.gmix.pixel`).
    table : array (2, ncomp), optional
        The model's mixture table instead of ``model``'s own (:class:`Likelihood`).

    Returns
    -------
    LMFit
        Never raises for a failed fit: failures are flags.
    """
    if method not in ("compiled", "scipy"):
        raise PqrshearValueError(f"method must be 'compiled' or 'scipy', got {method!r}",
                                 value=method)
    like = Likelihood(model, obs, psf, box=box, table=table)
    ptable = band_table(prior_table(prior), like.n_bands)
    npar = like.npars
    problem = _Problem(like, ptable)
    psf_T = ([p.moments()[0] for p in psf] if isinstance(psf, (list, tuple))
             else psf.moments()[0])
    if rng is None:
        rng = np.random.default_rng(20140101)
    best = None
    tries = 0
    nfev = 0
    for itry in range(max(ntry, 1)):
        tries = itry + 1
        if guess is not None and itry == 0:
            x0 = np.array(guess, dtype=np.float64)
        else:
            x0 = guess_pars(obs, psf_T, rng if itry > 0 else None, width=0.2 if itry else 0.0)
        if method == "compiled":
            result = _one_try_compiled(like, ptable, x0, xtol, ftol, maxiter, npar)
        else:
            result = _one_try_scipy(problem, x0, xtol, ftol, maxiter)
        nfev += result["nfev"]
        if result["pars"] is not None and np.all(np.isfinite(result["pars"])):
            result["cov"] = _covariance(problem.jacobian(result["pars"]))
            if result["cov"] is None:
                result["flags"] |= F.LM_SINGULAR_COV
        if best is None or _better(result, best):
            best = result
        if result["flags"] == 0:
            break
    return _lm_fit(like, best, nfev, tries)


def _lm_fit(like, best: dict, nfev: int, tries: int) -> LMFit:
    """The :class:`LMFit` of the best try: its chi^2 and S/N where its parameters are
    finite, a NaN covariance where it has none."""
    npar = like.npars
    pars, cov, flags = best["pars"], best.get("cov"), best["flags"]
    if cov is None:
        cov = np.full((npar, npar), np.nan)
    if np.all(np.isfinite(pars)):
        res = like.residuals(pars)
        chi2 = float(np.sum(res**2))
        s2n = like.s2n(pars)
    else:
        chi2 = s2n = np.nan
    return LMFit(pars=pars, cov=cov, pars_err=np.sqrt(np.abs(np.diag(cov))), chi2=chi2,
                 dof=like.npix - npar, s2n=s2n, nfev=nfev, ntry=tries, flags=flags,
                 message=best["message"])


def _better(a, b):
    if (a["flags"] == 0) != (b["flags"] == 0):
        return a["flags"] == 0
    return a["cost"] < b["cost"]


def _check_bounds(pars, flags):
    if np.hypot(pars[2], pars[3]) > 0.99 or pars[4] <= 0 or np.any(pars[5:] <= 0):
        flags |= F.LM_AT_BOUNDS
    return flags


@functools.cache
def placeholder_args():
    """Placeholder ``(galaxy_args, psf_args)`` of :func:`~._kernels.lm_minimize`, typed like
    the real ones (one-pixel observation), for the problem not being solved."""
    from ..gmix.likelihood import pixel_layout
    from ..observation import Observation

    layout = pixel_layout(Observation(np.ones((1, 1))).pixels, box=False)
    gal = Likelihood("gauss", Observation(np.ones((1, 1))), GMix.gaussian(1.0))
    galaxy_args, _ = _kernels.galaxy_lm_args(gal.table, gal._psf, gal.layout,
                                             prior_table(None))
    psf_args = (1, layout, np.zeros(3), np.zeros(1), np.zeros((6, 1)), np.zeros((6, 1)))
    return galaxy_args, psf_args


def _one_try_compiled(like, ptable, x0, xtol, ftol, maxiter, npar):
    out = np.empty(npar)
    info = np.empty(5)
    args, m = _kernels.galaxy_lm_args(like.table, like._psf, like.layout, ptable)
    _kernels.lm_minimize(_kernels.LM_GALAXY, args, placeholder_args()[1], x0, m, maxiter, xtol,
                         ftol, out, info)
    status = int(info[0])
    nfev = int(info[2])
    if status == -1:
        return dict(pars=np.full(npar, np.nan), flags=F.LM_NO_CONVERGE | F.NONFINITE,
                    cost=np.inf, nfev=nfev, message="invalid starting point")
    flags = 0
    if status <= 0:
        flags |= F.LM_NO_CONVERGE
    if not np.all(np.isfinite(out)):
        return dict(pars=np.full(npar, np.nan), flags=flags | F.NONFINITE, cost=np.inf,
                    nfev=nfev, message="non-finite result")
    if int(info[1]) <= 1 and np.array_equal(out, x0):
        flags |= F.LM_AT_START
    message = {1: "converged (step)", 2: "converged (cost)", 0: "maximum iterations",
               -2: "no improving step"}[status]
    return dict(pars=out, flags=_check_bounds(out, flags), cost=float(info[3]), nfev=nfev,
                message=message)


def _one_try_scipy(problem, x0, xtol, ftol, maxiter):
    nfev0 = problem.nfev
    npar = problem.like.npars
    try:
        sol = least_squares(problem.residuals, x0, jac=problem.jacobian, method="lm",
                            xtol=xtol, ftol=ftol, max_nfev=maxiter * 10, x_scale="jac")
    except (ValueError, np.linalg.LinAlgError) as err:
        return dict(pars=np.full(npar, np.nan), flags=F.LM_NO_CONVERGE | F.NONFINITE,
                    cost=np.inf, nfev=problem.nfev - nfev0, message=str(err))
    flags = 0 if (sol.success and sol.status > 0) else F.LM_NO_CONVERGE
    pars = sol.x
    if not np.all(np.isfinite(pars)) or not np.isfinite(sol.cost):
        return dict(pars=np.full(npar, np.nan), flags=flags | F.NONFINITE, cost=np.inf,
                    nfev=problem.nfev - nfev0, message=sol.message)
    if np.all(sol.fun == _BAD_RESIDUAL):
        flags |= F.LM_NO_CONVERGE
    if np.array_equal(pars, x0):
        flags |= F.LM_AT_START
    return dict(pars=pars, flags=_check_bounds(pars, flags), cost=float(sol.cost),
                nfev=problem.nfev - nfev0, message=sol.message)
