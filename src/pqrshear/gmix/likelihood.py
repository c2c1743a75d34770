"""The compiled parameters-to-log-likelihood path for one observation."""

from __future__ import annotations

import numpy as np

from ..errors import ModelError
from . import _kernels
from .gmix import GMix
from .models import NPARS, model_table
from .pixel import BOX_SERIES

__all__ = ["Likelihood", "loglike_batch", "pixel_layout"]

# a zero-size PSF: convolution with it is the identity
_DELTA_PSF = GMix([[1.0, 0.0, 0.0, 0.0, 0.0, 0.0]])


class Likelihood:
    """Log-likelihood of model parameters for one observation and PSF mixture.

    Holds the pixel layout, the PSF mixture and work buffers, so that every call is a
    single compiled function with no allocation: fill the model mixture from
    ``(v, u, g1, g2, T, flux)``, convolve it with the PSF, evaluate it at the pixels and
    return ``-chi^2 / 2``.  Invalid parameters (``|g| >= 1``, ``T < 0``, non-finite)
    give ``-inf``.

    Parameters
    ----------
    model : {"gauss", "exp", "dev"}
        Galaxy model.
    obs : Observation
        The galaxy stamp.
    psf : GMix or None
        PSF mixture in sky coordinates (for example from a PSF fit).  Its total flux is
        normalised away and its centroid removed.  ``None`` evaluates the unconvolved
        model (then ``T`` must be positive).
    box : bool
        Convolve every Gaussian with the rest of the pixel's box (:mod:`.pixel`, the
        ``box`` pixel integration); ``psf`` must then carry the box's variance (a PSF
        fitted to a pixelised image does).  Default: the model at the pixel centres.

    Notes
    -----
    Not thread-safe: each thread needs its own instance (the buffers are shared).
    """

    def __init__(self, model: str, obs, psf: GMix | None, box: bool = False):
        if psf is None:
            psf = _DELTA_PSF
        if not isinstance(psf, GMix):
            raise ModelError(f"psf must be a GMix, got {type(psf).__name__}", psf)
        if psf.flux <= 0:
            raise ModelError(f"psf mixture must have positive flux, got {psf.flux}", psf.flux)
        self.model = model
        self.table = model_table(model)
        self.obs = obs
        self.psf = psf
        pixels = obs.pixels
        self._pix = pixels.array
        self._row_start = pixels.row_start
        self._jac = pixels.geometry
        self.box = bool(box)
        self.layout = pixel_layout(pixels, box)
        ncomp = self.table.shape[1]
        self._psf = np.ascontiguousarray(psf.data)
        self._gm_obj = np.empty((ncomp, 6))
        self._gm_conv = np.empty((ncomp * len(psf), 6))
        self._model = np.empty(pixels.npix)
        self._out1 = np.empty(1)

    @property
    def npix(self) -> int:
        return self._pix.shape[1]

    @property
    def ngauss(self) -> int:
        """Gaussians in the convolved model."""
        return self._gm_conv.shape[0]

    def __call__(self, pars) -> float:
        """Log-likelihood of one parameter vector (6,)."""
        pars = np.asarray(pars, dtype=np.float64)
        if pars.shape != (NPARS,):
            raise ModelError(f"pars must have shape (6,), got {pars.shape}", pars.shape)
        return _kernels.loglike_pars(pars, self.table, self._psf, self.layout, self._gm_obj,
                                     self._gm_conv, self._model)

    loglike = __call__

    def batch(self, pars, out=None) -> np.ndarray:
        """Log-likelihoods of many parameter vectors, ``pars`` of shape (n, 6)."""
        pars = np.ascontiguousarray(pars, dtype=np.float64)
        if pars.ndim != 2 or pars.shape[1] != NPARS:
            raise ModelError(f"pars must have shape (n, 6), got {pars.shape}", pars.shape)
        if out is None:
            out = np.empty(pars.shape[0])
        _kernels.loglike_pars_batch(pars, self.table, self._psf, self.layout, self._gm_obj,
                                    self._gm_conv, self._model, out)
        return out

    def residuals(self, pars, out=None) -> np.ndarray:
        """Normalised residuals ``(model - data) sqrt(w)`` at the weighted pixels.

        All NaN for invalid parameters.
        """
        pars = np.asarray(pars, dtype=np.float64)
        if out is None:
            out = np.empty(self.npix)
        _kernels.residuals_pars(pars, self.table, self._psf, self.layout, self._gm_obj,
                                self._gm_conv, self._model, out)
        return out

    def model_pixels(self, pars) -> np.ndarray:
        """Model flux per pixel at the weighted pixels (a new array)."""
        pars = np.asarray(pars, dtype=np.float64)
        model = np.empty(self.npix)
        ok = _kernels.model_pars(pars, self.table, self._psf, self.layout, self._gm_obj,
                                 self._gm_conv, model)
        if not ok:
            model[:] = np.nan
        return model

    def s2n(self, pars) -> float:
        """Matched S/N ``sqrt(sum(model^2 w))`` of the model ``pars``."""
        model = self.model_pixels(pars)
        return float(np.sqrt(np.sum((model * self._pix[3]) ** 2)))


_NO_BOX = np.zeros(0)
_NO_BOX.setflags(write=False)


def pixel_layout(pixels, box: bool = False) -> tuple:
    """The kernels' pixel layout of an observation (``pixels``: :class:`PixelData`):
    ``(pix, row_start, geometry, box)``, ``box`` the constants of the pixel's box
    (:data:`~pqrshear.gmix.pixel.BOX_SERIES`) or empty for models at pixel centres."""
    return (pixels.array, pixels.row_start, pixels.geometry, BOX_SERIES if box else _NO_BOX)


def loglike_batch(model: str, pars, psf: GMix | None, obs) -> np.ndarray:
    """Log-likelihoods of ``pars`` (n, 6) for ``model`` convolved with ``psf`` in ``obs``.

    A convenience over :class:`Likelihood`; build a :class:`Likelihood` once when calling
    repeatedly for the same observation.
    """
    return Likelihood(model, obs, psf).batch(pars)
