"""Fitting a Gaussian mixture to a PSF image: expectation-maximisation or Levenberg-Marquardt.

Two fitters, both for PSF images that include the pixel (as PSFEx models and GalSim's
``drawImage`` give them), both without any galaxy prior:

``"em"``
    Expectation-maximisation of 1 to 5 free Gaussians (ngmix's ``GMixEM`` habit).  The
    data keep their negative (noise) pixels and no sky level is added
    (:func:`~pqrshear.fitting._kernels.em_fit`): the updates are then linear in the data,
    so pixel noise does not move the fit at first order.  Clipping negative pixels biases
    the size (+0.5 % at PSF pixel noise 1e-6 of the flux, +6.5 % at 1e-5, FACTS.md), and so
    does a sky of the order of the noise (ngmix's habit: -1 to -3 % at 1e-5, measured on
    Moffat and Kolmogorov images).  The mixture reproduces the moments of the pixelised
    image exactly, so it carries the pixel.  EM converges linearly: several hundred
    iterations for 3 Gaussians on a Moffat image.
``"lm"``
    Levenberg-Marquardt of 1 to 5 co-elliptical Gaussians (one centre and shape, their own
    sizes and fluxes: ngmix's ``coellip``) against the weighted pixels, with analytic
    derivatives.  With ``box=True`` the model is the mixture convolved with the pixel's box
    (the same box the galaxy likelihood applies, :mod:`pqrshear.gmix.pixel`), so the
    mixture returned is the PSF *without* its pixel (``PSFFit.pixel`` False) and a
    galaxy fit with ``pixel_integration: box`` is exact whichever number of components.
``"lm_free"``
    Levenberg-Marquardt of 1 to 5 free Gaussians (each its own centre, shape, size and
    flux: ngmix's ``full`` mixture), started from the co-elliptical fit, with or without
    the box like ``"lm"``; it can follow PSFs whose shape changes with radius, at the
    cost of 6 parameters per Gaussian.

Goodness of fit: ``resid = sqrt(sum (model - image)^2 / sum image^2)`` over the weighted
pixels, and ``chi2per`` with the image's weights.  A fit is flagged ``PSF_FIT_FAILED`` only
when it did not converge to a valid mixture or ``resid > RESID_LIMIT``; an image without
positive flux, smaller than :data:`MIN_PSF_SIDE` pixels a side, mostly negative (more than
75 % of its pixels, or negative flux above half the positive), or (when it carries a
weight map) whose flux is below 5 times its noise, is ``PSF_BAD_IMAGE`` too, and so is a
fit that puts less than :data:`MIN_FLUX_INSIDE` of its flux on the image (a flat or
truncated PSF image, which no real PSF gives) or whose size is too large for the image
(:data:`MIN_SIDE_IN_SIGMAS`).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np

from .. import flags as F
from ..errors import PqrshearValueError, check_name
from ..gmix import GMix
from ..gmix.likelihood import pixel_layout
from ..gmix.pixel import box_covariance
from . import _kernels
from .lm import placeholder_args

__all__ = ["PSFFit", "fit_psf", "PSF_METHODS", "MAX_PSF_NGAUSS", "RESID_LIMIT", "MIN_PSF_SIDE",
           "image_moments"]

PSF_METHODS = ("em", "lm", "lm_free")
MAX_PSF_NGAUSS = 5
#: a fit whose relative rms residual exceeds this is flagged PSF_FIT_FAILED: 2 % flags one
#: Gaussian on a Moffat or Kolmogorov PSF (5-10 %, m = -0.135 for LM on a beta = 3.5
#: Moffat) and two by EM (3-5 %, m = -0.024, README psfmodel-em2); a Gaussian PSF image
#: gives 3e-4, 3 LM Gaussians on the Moffats 0.1-0.4 %, and PSF pixel noise of 1e-4 of
#: the flux about 1.4 %
RESID_LIMIT = 0.02
#: flux over noise below which a PSF image counts as noise
MIN_PSF_S2N = 5.0
#: the fraction of a fitted PSF's flux that must fall on its image: a PSF image holds its
#: PSF (a Moffat 2.5 of FWHM 3.3 px has 98.6 % of its flux on 25 x 25 pixels); a flat or
#: badly truncated image gives a mixture far wider than the image
MIN_FLUX_INSIDE = 0.8
#: the smallest side (pixels) of a PSF image: a smaller one cannot hold a PSF, and its fit
#: is of the truncation (a 2x2 image of a T = 4 Moffat fits to T = 0.36 without a flag)
MIN_PSF_SIDE = 5
#: a PSF image's smaller side must be at least this many sigmas (``sqrt(T / 2)``) of its
#: fitted PSF: the image must span the PSF it is fitted to
MIN_SIDE_IN_SIGMAS = 3.0

# concentric starts of decreasing size share the flux (the fit separates them)
_SCALES = {1: [1.0], 2: [0.5, 2.0], 3: [0.3, 1.0, 3.0], 4: [0.2, 0.6, 1.6, 4.0],
           5: [0.15, 0.4, 1.0, 2.5, 6.0]}
_FRACS = {1: [1.0], 2: [0.6, 0.4], 3: [0.3, 0.5, 0.2], 4: [0.2, 0.4, 0.3, 0.1],
          5: [0.15, 0.3, 0.3, 0.17, 0.08]}
# later LM tries start from smaller / larger sizes
_TRY_SCALES = (1.0, 0.7, 1.4)


@dataclass(frozen=True)
class PSFFit:
    """Result of :func:`fit_psf`.

    Attributes
    ----------
    gmix : GMix or None
        The fitted mixture in sky coordinates (None if the fit failed).
    flags : int
        0, or ``PSF_FIT_FAILED`` / ``PSF_BAD_IMAGE`` / ``BAD_INPUT`` bits.
    niter : int
        Iterations used (EM iterations, or LM iterations of the try kept).
    resid : float
        ``sqrt(sum((model - image)^2) / sum(image^2))`` over the weighted pixels.
    T : float
        Second-moment size of the fitted mixture (NaN on failure).
    method : str
        ``"em"``, ``"lm"`` or ``"lm_free"``.
    pixel : bool
        True when the mixture includes the pixel's response (EM, or LM without the box);
        False for the PSF without its pixel (LM with ``box=True``).
    chi2per : float
        ``chi^2 / dof`` with the PSF image's weights.
    message : str
        Why the fit is flagged, or "".
    """

    gmix: GMix | None
    flags: int
    niter: int
    resid: float
    T: float
    method: str = "em"
    pixel: bool = True
    chi2per: float = math.nan
    message: str = ""


def _failed(flags, message, method, pixel, niter=0):
    return PSFFit(None, flags | F.PSF_FIT_FAILED, niter, math.nan, math.nan, method, pixel,
                  math.nan, message)


def image_moments(pix, area):
    """``(flux, v0, u0, T)`` of an image from its positive pixels (unweighted moments: a
    start for a fit, or a rough size; ``T = 2 area`` when they give none)."""
    vals = np.clip(pix.data, 0.0, None)
    total = vals.sum()
    v0 = float(vals @ pix.v / total)
    u0 = float(vals @ pix.u / total)
    T0 = float(vals @ ((pix.v - v0) ** 2 + (pix.u - u0) ** 2) / total)
    if not T0 > 0:
        T0 = 2.0 * area
    return float(pix.data.sum()), v0, u0, T0


def _check_image(psf_obs, method, pixel, max_negative_pixels=0.75, max_negative_flux=0.5):
    """A failed :class:`PSFFit` naming what makes ``psf_obs`` unusable, or None.

    ``PSF_BAD_IMAGE``: no finite weighted pixels (with ``BAD_INPUT``), no positive flux,
    flux below :data:`MIN_PSF_S2N` times the noise of its weight map, or a mostly negative
    image: more than ``max_negative_pixels`` of its weighted pixels negative, or negative
    pixels holding more than ``max_negative_flux`` of the positive flux.  Pixel noise alone
    makes at most about half the pixels negative: on GalSim Moffat (beta 2.5 and 4.5) and
    Kolmogorov images of 25x25 pixels, FWHM 1.5 to 8 pixels, 2000 noise fields each, at
    most 0.47 of the pixels, holding 0.003 of the positive flux, at pixel noise 1e-5 of
    the flux; 0.55 and 0.24 at 1e-3.  More is a sign flip, an over-subtracted background
    or a broken model image.
    """
    if min(psf_obs.shape) < MIN_PSF_SIDE:
        return _failed(F.PSF_BAD_IMAGE, f"PSF image is too small to hold a PSF: "
                       f"{psf_obs.shape[0]}x{psf_obs.shape[1]} pixels (the minimum is "
                       f"{MIN_PSF_SIDE}x{MIN_PSF_SIDE})", method, pixel)
    pix = psf_obs.pixels
    if pix.data.size == 0 or not np.all(np.isfinite(pix.data)):
        return _failed(F.PSF_BAD_IMAGE | F.BAD_INPUT, "PSF image has no finite weighted "
                       "pixels", method, pixel)
    total = float(pix.data.sum())
    if not total > 0:
        return _failed(F.PSF_BAD_IMAGE, f"PSF image has no positive flux (sum {total:.3g})",
                       method, pixel)
    if psf_obs.has_weight:
        noise = math.sqrt(float(np.sum(1.0 / pix.sqrtw ** 2)))
        if total < MIN_PSF_S2N * noise:
            return _failed(F.PSF_BAD_IMAGE, f"PSF image is noise: flux {total:.3g} is "
                           f"{total / noise:.2g} times its noise (< {MIN_PSF_S2N:g})",
                           method, pixel)
    negative = pix.data < 0.0
    frac = float(np.count_nonzero(negative)) / pix.data.size
    if frac > max_negative_pixels:
        return _failed(F.PSF_BAD_IMAGE, f"PSF image is mostly negative: {100 * frac:.0f} % "
                       f"of its pixels are negative (> {100 * max_negative_pixels:.0f} %)",
                       method, pixel)
    neg = -float(np.sum(pix.data[negative]))
    ratio = neg / (total + neg)
    if ratio > max_negative_flux:
        return _failed(F.PSF_BAD_IMAGE, f"PSF image is mostly negative: its negative pixels "
                       f"hold {ratio:.2g} of its positive flux (> {max_negative_flux:g})",
                       method, pixel)
    return None


def fit_psf(psf_obs, ngauss: int = 1, method: str = "em", maxiter: int | None = None,
            tol: float | None = None, box: bool = False) -> PSFFit:
    """Fit ``ngauss`` (1 to 5) Gaussians to a PSF observation (module notes).

    Parameters
    ----------
    psf_obs : Observation
        The PSF image (any normalisation), with the pixel; masked pixels (zero weight) are
        ignored.
    ngauss : int
        Number of Gaussians, 1 to :data:`MAX_PSF_NGAUSS`.
    method : {"em", "lm", "lm_free"}
        Expectation-maximisation of free Gaussians, Levenberg-Marquardt of co-elliptical
        ones, or Levenberg-Marquardt of free ones.
    maxiter, tol : int, float, optional
        EM: at most ``maxiter`` iterations (default 2000) until the objective changes by
        less than ``tol`` (default 1e-8) of the total flux in one iteration.
        LM: iterations per try (default 200) and the relative step / cost tolerance
        (default 1e-8).
    box : bool
        LM only: fit the mixture convolved with the pixel's box, returning the PSF
        without its pixel.

    Returns
    -------
    PSFFit
        With flags set (never raises for a bad image).

    Raises
    ------
    PqrshearValueError
        ``ngauss``, ``method``, ``maxiter`` or ``tol`` out of range, or ``box`` with EM.
    """
    if (isinstance(ngauss, bool) or not isinstance(ngauss, numbers.Integral)
            or ngauss not in range(1, MAX_PSF_NGAUSS + 1)):
        raise PqrshearValueError(f"ngauss must be 1 to {MAX_PSF_NGAUSS}, got {ngauss}",
                                 value=ngauss)
    check_name("PSF fit", method, PSF_METHODS)
    if box and method == "em":
        raise PqrshearValueError("box=True needs the LM PSF fit (EM fits the pixelised "
                                 "moments)", value=method)
    if maxiter is not None and (isinstance(maxiter, bool)
                                or not isinstance(maxiter, numbers.Integral)):
        raise PqrshearValueError(f"maxiter must be an integer, got {maxiter!r}", value=maxiter)
    maxiter = (2000 if method == "em" else 200) if maxiter is None else int(maxiter)
    tol = 1e-8 if tol is None else float(tol)
    if maxiter < 1 or not (0.0 < tol < 1.0):
        raise PqrshearValueError(f"need maxiter >= 1 and 0 < tol < 1; got {maxiter}, {tol}",
                                 value=(maxiter, tol))
    bad = _check_image(psf_obs, method, not box)
    if bad is not None:
        return bad
    if method == "em":
        return _fit_em(psf_obs, ngauss, maxiter, tol)
    fit = _fit_lm(psf_obs, ngauss, maxiter, tol, box)
    if method == "lm_free" and fit.gmix is not None:
        return _fit_lm_free(psf_obs, fit, maxiter, tol, box)
    return fit


def _finish(psf_obs, gm, flags, niter, method, pixel, message=""):
    det = gm[:, 3] * gm[:, 5] - gm[:, 4] ** 2
    if not np.all(np.isfinite(gm)) or np.any(det <= 0) or np.any(gm[:, 0] <= 0):
        return _failed(flags, message or "the fit gave a component without positive flux "
                       "or size", method, pixel, niter)
    gmix = GMix(gm)
    model = gmix.model_at(psf_obs, box=not pixel)
    pix = psf_obs.pixels
    resid = float(np.sqrt(np.sum((model - pix.data) ** 2) / np.sum(pix.data ** 2)))
    chi2 = float(np.sum(((model - pix.data) * pix.sqrtw) ** 2))
    npar = 4 + 2 * gm.shape[0] if method == "lm" else 6 * gm.shape[0]
    chi2per = chi2 / max(pix.data.size - npar, 1)
    if not resid <= RESID_LIMIT:
        flags |= F.PSF_FIT_FAILED
        message = message or f"poor PSF fit: relative rms residual {resid:.3g} > {RESID_LIMIT}"
    inside = _flux_inside(psf_obs, gmix, model, pixel)
    if not inside >= MIN_FLUX_INSIDE:
        flags |= F.PSF_BAD_IMAGE | F.PSF_FIT_FAILED
        message = (f"the PSF image does not hold its PSF: the fitted PSF has only "
                   f"{100 * inside:.0f} % of its flux on the {psf_obs.shape[0]}x"
                   f"{psf_obs.shape[1]} image (a flat or truncated PSF image?)")
    T = gmix.moments()[0]
    side = min(psf_obs.shape) * math.sqrt(psf_obs.jacobian.area)
    if not flags & F.PSF_BAD_IMAGE and not side >= MIN_SIDE_IN_SIGMAS * math.sqrt(
            max(T, 0.0) / 2.0):
        flags |= F.PSF_BAD_IMAGE | F.PSF_FIT_FAILED
        message = (f"the PSF image is too small for its PSF: {psf_obs.shape[0]}x"
                   f"{psf_obs.shape[1]} pixels span {side:.3g}, less than "
                   f"{MIN_SIDE_IN_SIGMAS:g} sigmas of the fitted PSF (T = {T:.3g})")
    return PSFFit(gmix, flags, niter, resid, T, method, pixel, chi2per,
                  message)


def _flux_inside(psf_obs, gmix, model, pixel) -> float:
    """The fraction of the mixture's flux that falls on the PSF image (all its pixels)."""
    if np.any(psf_obs.weight == 0):
        from ..observation import Observation

        full = Observation(np.zeros(psf_obs.shape), jacobian=psf_obs.jacobian)
        model = gmix.model_at(full, box=not pixel)
    return float(model.sum() / gmix.flux)


def _fit_em(psf_obs, ngauss, maxiter, tol):
    pix = psf_obs.pixels
    area = psf_obs.jacobian.area
    total, v0, u0, T0 = image_moments(pix, area)
    gm = np.empty((ngauss, 6))
    for k in range(ngauss):
        Tk = T0 * _SCALES[ngauss][k]
        gm[k] = (total * _FRACS[ngauss][k], v0, u0, Tk / 2, 0.0, Tk / 2)
    # no sky level: the EM updates are then linear in the data, negative pixels included,
    # so noise does not move the fixed point at first order (a sky of the order of the
    # noise, ngmix's habit, down-weights the wings: -1 to -3 % in T at PSF noise 1e-5)
    sky = 0.0
    info = np.zeros(4)
    _kernels.em_fit(np.ascontiguousarray(pix.data), np.ascontiguousarray(pix.v),
                    np.ascontiguousarray(pix.u), gm, maxiter, tol, sky, area, info)
    niter = int(info[0])
    flags, message = 0, ""
    if info[2] != 1.0:
        flags |= F.PSF_FIT_FAILED
        message = (f"EM did not converge in {niter} iterations (last change {info[1]:.2g}, "
                   f"tol {tol:g})")
    return _finish(psf_obs, gm, flags, niter, "em", True, message)


def _fit_lm(psf_obs, ngauss, maxiter, tol, box):
    """LM of ``ngauss`` co-elliptical Gaussians; where the components are degenerate (a
    PSF that fewer Gaussians describe, e.g. a Gaussian, gives components of one size
    whose fluxes trade off, some negative), the fit with one Gaussian fewer is used."""
    pix = psf_obs.pixels
    area = psf_obs.jacobian.area
    total, v0, u0, T0 = image_moments(pix, area)
    add = np.zeros(3)
    if box:
        add = box_covariance(psf_obs.jacobian)
        T0 = max(T0 - (add[0] + add[2]), 0.25 * T0)
    layout = pixel_layout(pix, box=box)
    npix = pix.data.size
    note = ""
    for n in range(ngauss, 0, -1):
        out, info = _lm_tries(layout, add, npix, n, v0, u0, T0, total, maxiter, tol)
        gm = _coellip_gmix(out, n)
        det = gm[:, 3] * gm[:, 5] - gm[:, 4] ** 2
        if np.all(np.isfinite(gm)) and np.all(gm[:, 0] > 0) and np.all(det > 0):
            break
        note = f"{ngauss} Gaussians were degenerate; {n - 1} used. "
    status = int(info[0])
    message = note + ({0: f"LM stopped at {maxiter} iterations", -1: "invalid LM start",
                       -2: "LM found no improving step"}.get(status, "") if status <= 0
                      else "")
    # a fit is flagged only when it is bad (_finish: invalid mixture or large residual)
    return _finish(psf_obs, gm, 0, int(info[1]), "lm", not box, message.strip())


def _lm_tries(layout, add, npix, n, v0, u0, T0, total, maxiter, tol):
    npar = 4 + 2 * n
    args = (n, layout, add, np.empty(npix), np.empty((npar, npix)), np.empty((6, npix)))
    best = None
    for scale in _TRY_SCALES:
        x0 = np.zeros(npar)
        x0[0], x0[1] = v0, u0
        x0[4:4 + n] = T0 * scale * np.array(_SCALES[n])
        x0[4 + n:] = total * np.array(_FRACS[n])
        out = np.empty(npar)
        info = np.empty(5)
        try:
            _kernels.lm_minimize(_kernels.LM_COELLIP, placeholder_args()[0], args, x0, npix,
                                 maxiter, tol, tol, out, info)
        except np.linalg.LinAlgError:  # a singular step: this try failed
            out[:] = np.nan
            info[:] = (-2.0, 0.0, 0.0, np.inf, np.nan)
        if info[0] > 0 and np.all(np.isfinite(out)):
            return out, info
        if best is None or (np.all(np.isfinite(out)) and info[3] < best[1][3]):
            best = (out, info)
    return best


def _fit_lm_free(psf_obs, start, maxiter, tol, box):
    """LM of free Gaussians from the co-elliptical fit ``start`` (which it only improves:
    where it fails or ends worse, the co-elliptical mixture is kept, relabelled)."""
    pix = psf_obs.pixels
    add = box_covariance(psf_obs.jacobian) if box else np.zeros(3)
    gm0 = start.gmix.data
    n = gm0.shape[0]
    x0 = np.empty(6 * n)
    for k in range(n):
        irr, irc, icc = gm0[k, 3], gm0[k, 4], gm0[k, 5]
        T = irr + icc
        e1, e2 = (icc - irr) / T, 2.0 * irc / T
        e = math.hypot(e1, e2)
        fac = math.tanh(0.5 * math.atanh(e)) / e if e > 0 else 0.5  # g = e / (1 + sqrt(1-e^2))
        x0[6 * k:6 * k + 6] = (gm0[k, 1], gm0[k, 2], e1 * fac, e2 * fac, T, gm0[k, 0])
    npix = pix.data.size
    args = (n, pixel_layout(pix, box=box), add, np.empty(npix), np.empty((6 * n, npix)),
            np.empty((6, npix)))
    out = np.empty(6 * n)
    info = np.empty(5)
    try:
        _kernels.lm_minimize(_kernels.LM_FREE, placeholder_args()[0], args, x0, npix, maxiter,
                             tol, tol, out, info)
    except np.linalg.LinAlgError:
        out[:] = np.nan
        info[:] = (-2.0, 0.0, 0.0, np.inf, np.nan)
    gm = _free_gmix(out, n)
    det = gm[:, 3] * gm[:, 5] - gm[:, 4] ** 2
    if not (np.all(np.isfinite(gm)) and np.all(gm[:, 0] > 0) and np.all(det > 0)):
        gm, message = np.array(gm0), "free LM gave an invalid mixture; co-elliptical kept"
    else:
        message = {0: f"LM stopped at {maxiter} iterations", -1: "invalid LM start",
                   -2: "LM found no improving step"}.get(int(info[0]), "") \
            if int(info[0]) <= 0 else ""
    # the co-elliptical start's own verdict (its residual) does not describe this fit
    return _finish(psf_obs, gm, 0, start.niter + int(info[1]), "lm_free", not box, message)


def _free_gmix(x, n):
    """The mixture of free-Gaussian parameters ``x``."""
    gm = np.empty((n, 6))
    for k in range(n):
        v, u, g1, g2, T, flux = x[6 * k:6 * k + 6]
        fac = 2.0 / (1.0 + g1 * g1 + g2 * g2)
        e1, e2 = g1 * fac, g2 * fac
        gm[k] = (flux, v, u, 0.5 * T * (1 - e1), 0.5 * T * e2, 0.5 * T * (1 + e1))
    return gm


def _coellip_gmix(x, n):
    g1, g2 = x[2], x[3]
    fac = 2.0 / (1.0 + g1 * g1 + g2 * g2)
    e1, e2 = g1 * fac, g2 * fac
    gm = np.empty((n, 6))
    for k in range(n):
        T = x[4 + k]
        gm[k] = (x[4 + n + k], x[0], x[1], 0.5 * T * (1 - e1), 0.5 * T * e2, 0.5 * T * (1 + e1))
    return gm
