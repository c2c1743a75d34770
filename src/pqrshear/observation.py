"""An observed postage stamp: image, weight map, Jacobian and optional PSF."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .errors import JacobianError, MissingPSFError, ObservationError
from .jacobian import Jacobian

__all__ = ["Observation", "ObservationList", "PixelData"]


@dataclass(frozen=True)
class PixelData:
    """Pixels of an observation laid out for the compiled kernels.

    Only pixels with non-zero weight are kept, in row-major order.  ``array`` has shape
    (4, npix) with rows ``v, u, data, sqrt(weight)``; each row is contiguous, so loops
    over it vectorise.

    Attributes
    ----------
    array : ndarray, shape (4, npix)
        Sky coordinates of the pixel centres, pixel values, square root of the weight.
    row_start : ndarray of int64, shape (nrow + 1,)
        ``row_start[r]`` is the index of the first kept pixel with row ``>= r``;
        pixels of rows ``r0..r1`` are ``row_start[r0]:row_start[r1 + 1]``.
    rows, cols : ndarray of int64
        Image indices of the kept pixels.
    geometry : ndarray, shape (8,)
        The Jacobian's ``row0, col0, dvdrow, dvdcol, dudrow, dudcol`` followed by the
        image's ``ncol, nrow``: what the pixel kernels need to find a pixel from its row
        and column.
    """

    array: np.ndarray
    row_start: np.ndarray
    rows: np.ndarray
    cols: np.ndarray
    geometry: np.ndarray

    @property
    def v(self) -> np.ndarray:
        return self.array[0]

    @property
    def u(self) -> np.ndarray:
        return self.array[1]

    @property
    def data(self) -> np.ndarray:
        return self.array[2]

    @property
    def sqrtw(self) -> np.ndarray:
        return self.array[3]

    @property
    def npix(self) -> int:
        return self.array.shape[1]


def _as_image(arr, name: str) -> np.ndarray:
    if arr is None:
        raise ObservationError(f"{name} is required", None)
    a = np.asarray(arr)
    if a.dtype.kind not in "fiu":
        raise ObservationError(
            f"{name} must be a real numeric array, got dtype {a.dtype}", str(a.dtype)
        )
    if a.ndim != 2:
        raise ObservationError(f"{name} must be 2-D, got shape {a.shape}", a.shape)
    if a.shape[0] < 1 or a.shape[1] < 1:
        raise ObservationError(f"{name} is empty, shape {a.shape}", a.shape)
    # native-endian float64 (FITS data arrive big-endian), owned, read-only
    out = np.array(a, dtype=np.float64, order="C", copy=True)
    out.setflags(write=False)
    return out


class Observation:
    """An image with its weight map, pixel-to-sky Jacobian and optional PSF.

    All checks are made once, here; kernels downstream trust the data.

    Parameters
    ----------
    image : array_like, 2-D
        Pixel values (any real dtype or byte order; stored as native float64).
    weight : array_like, 2-D, optional
        Inverse variance per pixel, same shape, ``>= 0`` and not all zero.  Zero
        weight masks a pixel.  Default: ones.
    jacobian : Jacobian, optional
        Pixel-to-sky map.  Default: unit scale with its origin at the stamp centre.
    psf : Observation, optional
        The PSF image as an observation of its own (needed for galaxy fits).
    meta : dict, optional
        Free-form metadata (ids, truth ...).

    Raises
    ------
    ObservationError
        Non-2-D or mismatched arrays, non-finite pixels or weights, negative
        weights, all-zero weight, or a PSF that is not an Observation.
    JacobianError
        A jacobian that is not a :class:`Jacobian`.
    """

    def __init__(self, image, weight=None, jacobian=None, psf=None, meta=None):
        image = _as_image(image, "image")
        self._has_weight = weight is not None
        if weight is None:
            weight = np.ones_like(image)
        weight = _as_image(weight, "weight")
        if weight.shape != image.shape:
            raise ObservationError(
                f"weight shape {weight.shape} does not match image shape {image.shape}",
                (weight.shape, image.shape),
            )
        nbad = int(np.count_nonzero(~np.isfinite(image)))
        if nbad:
            r, c = np.argwhere(~np.isfinite(image))[0]
            raise ObservationError(
                f"image has {nbad} non-finite pixel(s), first at (row={r}, col={c}); "
                "mask them with zero weight and set them to zero",
                (int(r), int(c)),
            )
        nbad = int(np.count_nonzero(~np.isfinite(weight)))
        if nbad:
            r, c = np.argwhere(~np.isfinite(weight))[0]
            raise ObservationError(
                f"weight has {nbad} non-finite pixel(s), first at (row={r}, col={c})",
                (int(r), int(c)),
            )
        if np.any(weight < 0):
            r, c = np.argwhere(weight < 0)[0]
            raise ObservationError(
                f"weight must be >= 0; found {weight[r, c]} at (row={r}, col={c})",
                float(weight[r, c]),
            )
        if not np.any(weight > 0):
            raise ObservationError("weight is zero everywhere: nothing to fit", 0.0)
        if jacobian is None:
            jacobian = Jacobian.centred(image.shape)
        if not isinstance(jacobian, Jacobian):
            raise JacobianError(
                f"jacobian must be a pqrshear.Jacobian, got {type(jacobian).__name__}",
                jacobian,
            )
        if psf is not None and not isinstance(psf, Observation):
            raise ObservationError(
                f"psf must be an Observation of the PSF image, got {type(psf).__name__}", psf
            )
        self._image = image
        self._weight = weight
        self._jacobian = jacobian
        self._psf = psf
        self.meta = dict(meta) if meta else {}
        self._pixels = None

    # read-only views ---------------------------------------------------------
    @property
    def image(self) -> np.ndarray:
        return self._image

    @property
    def weight(self) -> np.ndarray:
        return self._weight

    @property
    def jacobian(self) -> Jacobian:
        return self._jacobian

    @property
    def psf(self) -> Observation | None:
        return self._psf

    @property
    def has_weight(self) -> bool:
        """True when a weight map was given (not the default ones)."""
        return self._has_weight

    @property
    def has_psf(self) -> bool:
        return self._psf is not None

    @property
    def shape(self) -> tuple[int, int]:
        return self._image.shape

    def require_psf(self) -> Observation:
        """The PSF observation, or :class:`MissingPSFError`."""
        if self._psf is None:
            raise MissingPSFError("this observation has no PSF; pass psf=Observation(...)")
        return self._psf

    @property
    def pixels(self) -> PixelData:
        """Kernel layout of the weighted pixels (computed once, then cached)."""
        if self._pixels is None:
            self._pixels = self._make_pixels()
        return self._pixels

    def _make_pixels(self) -> PixelData:
        nrow, ncol = self.shape
        rows, cols = np.mgrid[0:nrow, 0:ncol]
        keep = self._weight > 0
        v, u = self._jacobian.pixel_to_sky(rows[keep], cols[keep])
        counts = np.bincount(rows[keep], minlength=nrow)
        row_start = np.zeros(nrow + 1, dtype=np.int64)
        np.cumsum(counts, out=row_start[1:])
        array = np.empty((4, int(keep.sum())))
        array[0], array[1] = v, u
        array[2] = self._image[keep]
        array[3] = np.sqrt(self._weight[keep])
        array.setflags(write=False)
        row_start.setflags(write=False)
        geometry = np.concatenate([self._jacobian.asarray(), [ncol, nrow]])
        geometry.setflags(write=False)
        return PixelData(array, row_start, rows[keep].astype(np.int64),
                         cols[keep].astype(np.int64), geometry)

    def with_image(self, image) -> Observation:
        """A copy with a new image (same weight, Jacobian and PSF)."""
        return Observation(image, self._weight if self._has_weight else None, self._jacobian,
                           self._psf, self.meta)

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_pixels"] = None
        return state

    def __setstate__(self, state):
        state.setdefault("_has_weight", True)
        self.__dict__.update(state)
        for a in (self._image, self._weight):
            a.setflags(write=False)

    def __repr__(self):
        psf = "yes" if self._psf is not None else "no"
        return f"Observation(shape={self.shape}, jacobian={self._jacobian!r}, psf={psf})"


class ObservationList(Sequence):
    """The exposures of one object, fitted jointly (ngmix's ``ObsList``).

    Each exposure is an :class:`Observation` with its own image, weight map, Jacobian
    and PSF.  The galaxy model is shared: its centre ``(v, u)``, shape, size and flux are
    in sky coordinates about the object's position, which each exposure's Jacobian puts
    at ``(v, u) = (0, 0)``; images must share one flux calibration.

    With several bands (``bands``), the shape, size and centre are shared and each band
    has its own flux: the parameters are ``(v, u, g1, g2, T, flux_0 .. flux_{B-1})``, in
    the order of :attr:`band_names` (the bands' first appearance).

    Parameters
    ----------
    observations : iterable of Observation
        At least one.
    bands : sequence of hashable, optional
        The band of each observation (for example ``["r", "i", "r", "z"]``); default: one
        band for all.
    meta : dict, optional

    Raises
    ------
    ObservationError
        An empty list, an element that is not an :class:`Observation`, or ``bands`` of
        the wrong length.
    """

    def __init__(self, observations, bands=None, meta=None):
        obs = tuple(observations)
        if not obs:
            raise ObservationError("an ObservationList needs at least one observation", 0)
        for i, o in enumerate(obs):
            if not isinstance(o, Observation):
                raise ObservationError(
                    f"element {i} of the ObservationList is a {type(o).__name__}, not an "
                    "Observation", type(o).__name__)
        labels = [0] * len(obs) if bands is None else list(bands)
        if len(labels) != len(obs):
            raise ObservationError(f"{len(labels)} bands for {len(obs)} observations",
                                   len(labels))
        try:
            names = list(dict.fromkeys(labels))
        except TypeError:
            raise ObservationError(f"bands must be hashable labels (str or int), got "
                                   f"{labels!r}", labels) from None
        self._obs = obs
        self._labels = tuple(labels)
        self._band_names = tuple(names)
        self._band = np.array([names.index(b) for b in labels], dtype=np.int64)
        self._band.setflags(write=False)
        self.meta = dict(meta) if meta else {}

    @property
    def bands(self) -> tuple:
        """The band of each observation, as given."""
        return self._labels

    @property
    def band_names(self) -> tuple:
        """The distinct bands, in the order of their fluxes in the parameters."""
        return self._band_names

    @property
    def band_index(self) -> np.ndarray:
        """Each observation's index into :attr:`band_names` (int64, read-only)."""
        return self._band

    @property
    def n_bands(self) -> int:
        return len(self._band_names)

    def __len__(self) -> int:
        return len(self._obs)

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._band.setflags(write=False)

    def __getitem__(self, index):
        if isinstance(index, slice):
            return ObservationList(self._obs[index], self._labels[index], self.meta)
        return self._obs[index]

    def subset(self, indices) -> ObservationList:
        """The observations at ``indices``, with their bands."""
        indices = list(indices)
        return ObservationList([self._obs[i] for i in indices],
                               [self._labels[i] for i in indices], self.meta)

    def __repr__(self):
        return f"ObservationList({len(self)} observations)"
