"""Fitting a Gaussian mixture to a PSF image."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import flags as F
from ..errors import PqrshearValueError
from ..gmix import GMix
from . import _kernels

__all__ = ["PSFFit", "fit_psf"]


@dataclass(frozen=True)
class PSFFit:
    """Result of :func:`fit_psf`.

    Attributes
    ----------
    gmix : GMix or None
        The fitted mixture in sky coordinates (None if the fit failed).
    flags : int
        0, or ``PSF_FIT_FAILED`` / ``BAD_INPUT`` bits.
    niter : int
        EM iterations used.
    resid : float
        Goodness of fit: ``sqrt(sum((model - image)^2) / sum(image^2))`` over the
        weighted pixels (0 is a perfect fit).
    T : float
        Second-moment size of the fitted mixture (NaN on failure).
    """

    gmix: GMix | None
    flags: int
    niter: int
    resid: float
    T: float


def _initial_mixture(ngauss, T0, flux, v0, u0):
    # concentric components of decreasing size share the flux (EM separates them)
    scales = {1: [1.0], 2: [0.5, 2.0], 3: [0.3, 1.0, 3.0]}[ngauss]
    fracs = {1: [1.0], 2: [0.6, 0.4], 3: [0.3, 0.5, 0.2]}[ngauss]
    gm = np.empty((ngauss, 6))
    for k in range(ngauss):
        Tk = T0 * scales[k]
        gm[k] = (flux * fracs[k], v0, u0, Tk / 2, 0.0, Tk / 2)
    return gm


def fit_psf(psf_obs, ngauss: int = 1, maxiter: int = 2000, tol: float = 1e-8) -> PSFFit:
    """Fit ``ngauss`` (1 to 3) Gaussians to a PSF observation by expectation-maximisation.

    EM reproduces the moments of the pixelised image, so the fitted PSF includes the
    pixel response; the galaxy models are then evaluated at pixel centres.  Negative
    pixels (noise) are clipped to zero for EM; masked pixels (zero weight) are ignored.
    No galaxy prior is involved.

    Parameters
    ----------
    psf_obs : Observation
        The PSF image (any normalisation).
    ngauss : int
        Number of Gaussians, 1 to 3.
    maxiter, tol : int, float
        EM stops when the fractional change of T is below ``tol`` or after ``maxiter``.

    Returns
    -------
    PSFFit
        With flags set (never raises for a bad image).
    """
    if ngauss not in (1, 2, 3):
        raise PqrshearValueError(f"ngauss must be 1, 2 or 3, got {ngauss}", value=ngauss)
    pix = psf_obs.pixels
    vals = np.clip(pix.data, 0.0, None)
    total = vals.sum()
    if not total > 0:
        return PSFFit(None, F.PSF_FIT_FAILED | F.BAD_INPUT, 0, np.nan, np.nan)
    v0 = float(vals @ pix.v / total)
    u0 = float(vals @ pix.u / total)
    T0 = float(vals @ ((pix.v - v0) ** 2 + (pix.u - u0) ** 2) / total)
    if not T0 > 0:
        T0 = 2.0 * psf_obs.jacobian.area
    gm = _initial_mixture(ngauss, T0, total, v0, u0)
    info = np.zeros(3)
    _kernels.em_fit(np.ascontiguousarray(vals), np.ascontiguousarray(pix.v),
                    np.ascontiguousarray(pix.u), gm, maxiter, tol, info)
    niter = int(info[0])
    flags = 0
    if info[2] != 1.0 or not np.all(np.isfinite(gm)):
        flags |= F.PSF_FIT_FAILED
    det = gm[:, 3] * gm[:, 5] - gm[:, 4] ** 2
    if np.any(det <= 0) or np.any(gm[:, 0] <= 0):
        return PSFFit(None, flags | F.PSF_FIT_FAILED, niter, np.nan, np.nan)
    gmix = GMix(gm)
    model = gmix.model_at(psf_obs)
    resid = float(np.sqrt(np.sum((model - pix.data) ** 2) / np.sum(pix.data**2)))
    return PSFFit(gmix, flags, niter, resid, gmix.moments()[0])
