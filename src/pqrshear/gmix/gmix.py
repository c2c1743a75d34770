"""Gaussian mixtures: construction from models, moments, convolution, rendering."""

from __future__ import annotations

import numpy as np

from ..errors import ModelError, ObservationError, ShapeRangeError
from ..jacobian import Jacobian
from ..shapes import e_to_g
from . import _kernels
from .models import NPARS, model_table

__all__ = ["GMix", "check_pars"]


def check_pars(pars, name: str = "pars") -> np.ndarray:
    """Validate a parameter vector ``(v, u, g1, g2, T, flux)``; returns it as float64.

    Raises :class:`ModelError` (wrong size, non-finite, ``T < 0``) or
    :class:`ShapeRangeError` (``|g| >= 1``).
    """
    arr = np.asarray(pars, dtype=np.float64)
    if arr.shape != (NPARS,):
        raise ModelError(f"{name} must have shape (6,) = (v, u, g1, g2, T, flux), "
                         f"got {arr.shape}", arr.shape)
    if not np.all(np.isfinite(arr)):
        raise ModelError(f"{name} must be finite, got {arr.tolist()}", arr.tolist())
    g = float(np.hypot(arr[2], arr[3]))
    if g >= 1.0:
        raise ShapeRangeError(f"{name}: |g| must be < 1, got {g:.6g}", (arr[2], arr[3]))
    if arr[4] < 0:
        raise ModelError(f"{name}: T must be >= 0, got {arr[4]}", arr[4])
    return arr


class GMix:
    """A mixture of elliptical Gaussians in sky coordinates.

    Each component has a flux ``p``, a centre ``(v, u)`` and a covariance
    ``[[irr, irc], [irc, icc]]`` (rows v, columns u).

    Parameters
    ----------
    components : array_like, shape (ngauss, 6)
        Rows ``(p, v, u, irr, irc, icc)``.  Every covariance must be positive
        semi-definite; a mixture that is rendered or convolved into a likelihood
        needs positive definite components (after convolution).

    See Also
    --------
    GMix.from_model : mixtures of the named galaxy models.
    """

    __slots__ = ("_data",)

    def __init__(self, components):
        data = np.array(components, dtype=np.float64, order="C", copy=True, ndmin=2)
        if data.ndim != 2 or data.shape[1] != 6 or data.shape[0] < 1:
            raise ModelError(
                f"components must have shape (ngauss, 6) = (p, v, u, irr, irc, icc), "
                f"got {np.shape(components)}", np.shape(components))
        if not np.all(np.isfinite(data)):
            raise ModelError("mixture components must be finite", data.tolist())
        det = data[:, 3] * data[:, 5] - data[:, 4] ** 2
        if np.any(data[:, 3] < 0) or np.any(data[:, 5] < 0) or np.any(det < -1e-300):
            raise ModelError("each component covariance must be positive semi-definite",
                             data[:, 3:].tolist())
        data.setflags(write=False)
        self._data = data

    # construction ------------------------------------------------------------
    @classmethod
    def from_model(cls, model: str, pars) -> GMix:
        """The mixture of a named model with ``pars = (v, u, g1, g2, T, flux)``.

        Parameters
        ----------
        model : {"gauss", "exp", "dev"}
            Single Gaussian, or the 6- and 10-component approximations to Sersic
            n = 1 and n = 4 (Hogg & Lang 2013).
        pars : array_like, shape (6,)
            Centre ``(v, u)`` in sky units, shape ``(g1, g2)`` (reduced shear),
            size ``T = <v^2> + <u^2>`` and total flux.
        """
        table = model_table(model)
        arr = check_pars(pars)
        data = np.empty((table.shape[1], 6))
        _kernels.fill_from_pars(arr, table, data)
        return cls(data)

    @classmethod
    def gaussian(cls, T: float, flux: float = 1.0, g1=0.0, g2=0.0, v=0.0, u=0.0) -> GMix:
        """A single Gaussian (shorthand for ``from_model("gauss", ...)``)."""
        return cls.from_model("gauss", (v, u, g1, g2, T, flux))

    # data --------------------------------------------------------------------
    @property
    def data(self) -> np.ndarray:
        """Read-only (ngauss, 6) array ``(p, v, u, irr, irc, icc)``."""
        return self._data

    def __len__(self) -> int:
        return self._data.shape[0]

    def __reduce__(self):
        return (GMix, (np.array(self._data),))

    def copy(self) -> GMix:
        return GMix(self._data)

    # moments -----------------------------------------------------------------
    @property
    def flux(self) -> float:
        """Total flux."""
        return float(self._data[:, 0].sum())

    @property
    def centroid(self) -> tuple[float, float]:
        """Flux-weighted centre ``(v, u)``."""
        p = self._data[:, 0]
        return (float(p @ self._data[:, 1] / p.sum()), float(p @ self._data[:, 2] / p.sum()))

    def covariance(self) -> np.ndarray:
        """Total second-moment matrix about the centroid, (2, 2) in (v, u)."""
        p, v, u, irr, irc, icc = self._data.T
        psum = p.sum()
        vc, uc = self.centroid
        dv, du = v - vc, u - uc
        crr = (p @ (irr + dv * dv)) / psum
        crc = (p @ (irc + dv * du)) / psum
        ccc = (p @ (icc + du * du)) / psum
        return np.array([[crr, crc], [crc, ccc]])

    def moments(self) -> tuple[float, float, float]:
        """``(T, g1, g2)`` of the whole mixture: ``T = Irr + Icc`` and the reduced shear
        ``g`` of the total covariance (``e1 = (Icc - Irr)/T``, ``e2 = 2 Irc / T``)."""
        c = self.covariance()
        T = c[0, 0] + c[1, 1]
        e1 = (c[1, 1] - c[0, 0]) / T
        e2 = 2.0 * c[0, 1] / T
        g1, g2 = e_to_g(e1, e2)
        return float(T), float(g1), float(g2)

    # operations --------------------------------------------------------------
    def convolve(self, psf: GMix) -> GMix:
        """Analytic convolution with a PSF mixture.

        Weights multiply (the PSF is normalised to unit flux), covariances add and
        centres add after removing the PSF mixture's own centroid, so the result keeps
        this mixture's centre and flux.
        """
        if not isinstance(psf, GMix):
            raise ModelError(f"psf must be a GMix, got {type(psf).__name__}", psf)
        if psf.flux <= 0:
            raise ModelError(f"psf mixture must have positive flux, got {psf.flux}", psf.flux)
        out = np.empty((len(self) * len(psf), 6))
        _kernels.convolve_fill(self._data, psf._data, out)
        return GMix(out)

    def _require_positive_definite(self):
        det = self._data[:, 3] * self._data[:, 5] - self._data[:, 4] ** 2
        if np.any(det <= 0):
            raise ModelError(
                "a component has zero size; convolve with a PSF before rendering "
                "or evaluating a likelihood", det.tolist())

    def render(self, shape, jacobian: Jacobian | None = None, nsub: int = 1) -> np.ndarray:
        """Image of the mixture, as flux per pixel.

        Parameters
        ----------
        shape : (int, int)
            ``(nrow, ncol)`` of the image.
        jacobian : Jacobian, optional
            Pixel-to-sky map; default unit scale with its origin at the image centre
            ``((nrow-1)/2, (ncol-1)/2)``.
        nsub : int
            Sub-pixels per side; ``nsub > 1`` integrates the profile over each pixel
            on an ``nsub x nsub`` grid (1: the value at the pixel centre times the area).
        """
        nrow, ncol = (int(s) for s in shape)
        if nrow < 1 or ncol < 1:
            raise ObservationError(f"image shape must be positive, got {shape}", shape)
        nsub = int(nsub)
        if nsub < 1:
            raise ModelError(f"nsub must be >= 1, got {nsub}", nsub)
        if jacobian is None:
            jacobian = Jacobian.centred((nrow, ncol))
        self._require_positive_definite()
        image = np.zeros((nrow, ncol))
        _kernels.render(self._data, jacobian.asarray(), nsub, image)
        return image

    def model_at(self, obs, box: bool = False) -> np.ndarray:
        """Flux per pixel at the weighted pixels of ``obs`` (kernel layout).

        At the pixel centres, or with ``box`` integrated over the pixel's box: the mixture
        is then the profile without the pixel (:mod:`.pixel`).
        """
        self._require_positive_definite()
        pixels = obs.pixels
        model = np.zeros(pixels.npix)
        if box:
            from .pixel import BOX_SERIES, box_covariance

            data = np.array(self._data)
            data[:, 3:] += box_covariance(obs.jacobian)
            _kernels.add_gaussians_box(data, pixels.array, pixels.row_start, pixels.geometry,
                                       BOX_SERIES, model)
        else:
            _kernels.add_gaussians(self._data, pixels.array, pixels.row_start,
                                   pixels.geometry, model)
        return model

    def loglike(self, obs) -> float:
        """Gaussian log-likelihood ``-chi^2/2`` of ``obs`` given this (convolved) mixture.

        The mixture is evaluated at pixel centres; it must already include the PSF.
        """
        self._require_positive_definite()
        pixels = obs.pixels
        model = np.empty(pixels.npix)
        return float(_kernels.loglike_gmix(self._data, pixels.array, pixels.row_start,
                                           pixels.geometry, model))

    def s2n(self, obs) -> float:
        """Matched signal-to-noise ratio ``sqrt(sum(model^2 w))`` of this model in ``obs``."""
        model = self.model_at(obs)
        return float(np.sqrt(np.sum(model**2 * obs.pixels.sqrtw**2)))

    def __repr__(self):
        return f"GMix(ngauss={len(self)}, flux={self.flux:.6g}, centroid={self.centroid})"
