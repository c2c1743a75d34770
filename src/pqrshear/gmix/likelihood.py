"""The compiled parameters-to-log-likelihood path for one observation."""

from __future__ import annotations

import numpy as np

from ..errors import ModelError
from ..observation import ObservationList
from . import _kernels
from .gmix import GMix
from .models import model_table
from .pixel import BOX_SERIES

__all__ = ["Likelihood", "epoch_layout", "loglike_batch", "pixel_layout"]

# a zero-size PSF: convolution with it is the identity
_DELTA_PSF = GMix([[1.0, 0.0, 0.0, 0.0, 0.0, 0.0]])


class Likelihood:
    """Log-likelihood of model parameters for one object in one or more exposures.

    Holds the pixel layout, the PSF mixtures and work buffers, so that every call is a
    single compiled function with no allocation: fill the model mixture from
    ``(v, u, g1, g2, T, flux)``, convolve it with each exposure's PSF, evaluate it at
    each exposure's pixels and return ``-chi^2 / 2`` summed over them.  Invalid
    parameters (``|g| >= 1``, ``T < 0``, non-finite) give ``-inf``.

    Parameters
    ----------
    model : {"gauss", "exp", "dev"}
        Galaxy model.
    obs : Observation or ObservationList
        The galaxy stamp, or its exposures (fitted jointly: shared centre, shape, size
        and flux in sky coordinates).
    psf : GMix, sequence of GMix, or None
        PSF mixture in sky coordinates (for example from a PSF fit), or one per exposure
        of an :class:`~pqrshear.observation.ObservationList`.  Each is normalised to unit
        flux and its centroid removed.  ``None`` evaluates the unconvolved model (then
        ``T`` must be positive).
    box : bool
        Convolve every Gaussian with the rest of the pixel's box (:mod:`.pixel`, the
        ``box`` pixel integration); ``psf`` must then carry the box's variance (a PSF
        fitted to a pixelised image does).  Default: the model at the pixel centres.
    table : array (2, ncomp), optional
        The model's mixture table instead of ``model``'s own, for example with its
        narrowest components merged (:func:`~pqrshear.gmix.models.merge_narrow`).

    Notes
    -----
    Not thread-safe: each thread needs its own instance (the buffers are shared).
    """

    def __init__(self, model: str, obs, psf, box: bool = False, table=None):
        exposures = list(obs) if isinstance(obs, ObservationList) else [obs]
        psfs = list(psf) if isinstance(psf, (list, tuple)) else [psf] * len(exposures)
        if len(psfs) != len(exposures):
            raise ModelError(f"{len(psfs)} PSF mixtures for {len(exposures)} exposures",
                             len(psfs))
        if len(psfs) > 1 and any(p is None for p in psfs) and not all(p is None for p in psfs):
            raise ModelError("psf: None (no PSF) for some exposures and a mixture for "
                             "others", psfs)
        psfs = [_DELTA_PSF if p is None else p for p in psfs]
        for p in psfs:
            if not isinstance(p, GMix):
                raise ModelError(f"psf must be a GMix, got {type(p).__name__}", p)
            if p.flux <= 0:
                raise ModelError(f"psf mixture must have positive flux, got {p.flux}",
                                 p.flux)
        self.model = model
        self.table = (model_table(model) if table is None
                      else np.ascontiguousarray(table, dtype=np.float64))
        if self.table.ndim != 2 or self.table.shape[0] != 2 or self.table.shape[1] < 1:
            raise ModelError(f"table must have shape (2, ncomp), got {self.table.shape}",
                             self.table.shape)
        self.obs = obs
        self.psf = psfs[0] if len(psfs) == 1 else psfs
        self.n_exposures = len(exposures)
        self.box = bool(box)
        band = obs.band_index if isinstance(obs, ObservationList) else None
        self.n_bands = 1 if band is None else int(band.max()) + 1
        self.npars = 5 + self.n_bands
        self.layout = epoch_layout([o.pixels for o in exposures],
                                   [len(p) for p in psfs], box, band)
        self._pix = self.layout[0]
        ncomp = self.table.shape[1] * self.n_bands
        self._psf = (np.ascontiguousarray(psfs[0].data) if len(psfs) == 1
                     else np.ascontiguousarray(np.concatenate([p.data for p in psfs])))
        self._gm_obj = np.empty((ncomp, 6))
        self._gm_conv = np.empty((self.table.shape[1] * self._psf.shape[0], 6))
        self._model = np.empty(self._pix.shape[1])
        self._out1 = np.empty(1)

    @property
    def npix(self) -> int:
        return self._pix.shape[1]

    @property
    def ngauss(self) -> int:
        """Gaussians in the convolved model."""
        return self._gm_conv.shape[0]

    def __call__(self, pars) -> float:
        """Log-likelihood of one parameter vector (``npars``,)."""
        pars = np.asarray(pars, dtype=np.float64)
        if pars.shape != (self.npars,):
            raise ModelError(f"pars must have shape ({self.npars},), got {pars.shape}",
                             pars.shape)
        return _kernels.loglike_pars(pars, self.table, self._psf, self.layout, self._gm_obj,
                                     self._gm_conv, self._model)

    loglike = __call__

    def batch(self, pars, out=None) -> np.ndarray:
        """Log-likelihoods of many parameter vectors, ``pars`` of shape (n, ``npars``)."""
        pars = np.ascontiguousarray(pars, dtype=np.float64)
        if pars.ndim != 2 or pars.shape[1] != self.npars:
            raise ModelError(f"pars must have shape (n, {self.npars}), got {pars.shape}",
                             pars.shape)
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
        """Matched S/N ``sqrt(sum(model^2 w))`` of the model ``pars`` (all exposures)."""
        model = self.model_pixels(pars)
        return float(np.sqrt(np.sum((model * self._pix[3]) ** 2)))


_NO_BOX = np.zeros(0)
_NO_BOX.setflags(write=False)


def pixel_layout(pixels, box: bool = False) -> tuple:
    """The kernels' pixel layout of one image (``pixels``: :class:`PixelData`):
    ``(pix, row_start, geometry, box)``, ``box`` the constants of the pixel's box
    (:data:`~pqrshear.gmix.pixel.BOX_SERIES`) or empty for models at pixel centres."""
    return (pixels.array, pixels.row_start, pixels.geometry, BOX_SERIES if box else _NO_BOX)


def epoch_layout(pixels, psf_ngauss, box: bool = False, band=None) -> tuple:
    """The kernels' galaxy layout of one or more exposures (:mod:`._kernels` notes).

    Parameters
    ----------
    pixels : sequence of PixelData
        The exposures' pixels.
    psf_ngauss : sequence of int
        Gaussians in each exposure's PSF mixture.
    box : bool
        The pixel's box (as :func:`pixel_layout`).
    band : array of int, optional
        Each exposure's band index (default: all 0, one flux).

    Returns
    -------
    tuple
        ``(pix, row_start, geom, box, row_ptr, psf_ptr, band)``.
    """
    if len(pixels) == 1:  # no copies
        p = pixels[0]
        pix, row_start = p.array, p.row_start
    else:
        pix = np.ascontiguousarray(np.concatenate([p.array for p in pixels], axis=1))
        offsets = np.cumsum([0] + [p.npix for p in pixels[:-1]])
        row_start = np.concatenate([p.row_start + o for p, o in zip(pixels, offsets, strict=False)])
    geom = np.ascontiguousarray(np.stack([p.geometry for p in pixels]))
    row_ptr = np.cumsum([0] + [p.row_start.size for p in pixels]).astype(np.int64)
    psf_ptr = np.cumsum([0] + list(psf_ngauss)).astype(np.int64)
    band = (np.zeros(len(pixels), dtype=np.int64) if band is None
            else np.array(band, dtype=np.int64))
    for a in (pix, row_start, geom, row_ptr, psf_ptr, band):
        a.setflags(write=False)
    return (pix, row_start, geom, BOX_SERIES if box else _NO_BOX, row_ptr, psf_ptr, band)


def loglike_batch(model: str, pars, psf: GMix | None, obs) -> np.ndarray:
    """Log-likelihoods of ``pars`` (n, 6) for ``model`` convolved with ``psf`` in ``obs``.

    A convenience over :class:`Likelihood`; build a :class:`Likelihood` once when calling
    repeatedly for the same observation.
    """
    return Likelihood(model, obs, psf).batch(pars)
