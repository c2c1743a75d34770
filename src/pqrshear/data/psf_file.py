"""The PSF file of ``measure --psf``: one PSF image for every object of an input, read and
checked like the stamps' own images (:mod:`pqrshear.data.sources`)."""

from __future__ import annotations

import os
import warnings

import numpy as np

from ..errors import InputFileError
from .sources import (
    _FITS_ERRORS,
    MAX_IMAGE_SIDE,
    _pixel_problem,
    declared_shape,
    hdu_data,
    scan_fits,
)
from .validate_input import psf_file_image

__all__ = ["read_psf_file"]


def read_psf_file(path) -> tuple[np.ndarray, str]:
    """The PSF image of a PSF file: one image for every object of an input.

    The image is the HDU named ``PSF`` if there is one, else the first image HDU with
    data; it is 2-D ``(prow, pcol)`` (or ``(1, prow, pcol)``), at most
    :data:`MAX_IMAGE_SIDE` pixels a side, finite, with positive flux.  Its centre is the
    image centre, its pixels those of the stamps it is used for (their Jacobian's
    derivatives).

    Parameters
    ----------
    path : path-like

    Returns
    -------
    image : ndarray of float64, 2-D
    hdu : str
        The name of the HDU read.

    Raises
    ------
    InputFileError
        Missing, unreadable or truncated file, no image, a declared shape that is not one
        2-D image or too large (checked from the header), bad pixels; names file and HDU.
    """
    from astropy.io import fits

    path = os.path.abspath(os.fspath(path))
    _, tail = scan_fits(path)
    try:
        with fits.open(path, memmap=True) as hdul:
            hdu = _psf_hdu(hdul, path, tail)
            name = hdu.name.lower() or "primary"
            shape = declared_shape(hdu)
            if len(shape) == 3 and shape[0] == 1:
                shape = shape[1:]
            if len(shape) != 2 or max(shape) > MAX_IMAGE_SIDE:
                raise InputFileError(f"{path}: HDU '{name}' of the PSF file declares shape "
                                     f"{declared_shape(hdu)}; a PSF file holds one 2-D image "
                                     f"of at most {MAX_IMAGE_SIDE} pixels a side",
                                     value=declared_shape(hdu))
            image = np.array(hdu_data(hdu, path, name), dtype=np.float64).reshape(shape)
    except InputFileError:
        raise
    except _FITS_ERRORS as exc:
        raise InputFileError(f"{path}: not a readable FITS file ({exc})", value=path) from None
    problem = _pixel_problem("the PSF image", image)
    if not problem and not image.sum() > 0:
        problem = "the PSF image has no positive flux"
    if problem:
        raise InputFileError(f"{path}: HDU '{name}': {problem}", value=name)
    image, note = psf_file_image(image, f"{path}: HDU '{name}'")
    if note:
        warnings.warn(note, UserWarning, stacklevel=2)
    return image, name


def _psf_hdu(hdul, path, tail):
    """The HDU named PSF, else the first image HDU with data."""
    for hdu in hdul:
        if hdu.name.upper() == "PSF":
            if not hdu.is_image:
                raise InputFileError(f"{path}: HDU 'psf' of the PSF file must be an image, "
                                     "found a table", value="psf")
            return hdu
    for hdu in hdul:
        if hdu.is_image and declared_shape(hdu):
            return hdu
    raise InputFileError(f"{path}: the PSF file holds no image (HDUs: "
                         f"{', '.join(h.name.lower() for h in hdul)}){tail}", value=path)
