"""Checks of input values that no reader can take on trust: Jacobians, PSF image sizes.

Each check names what is wrong and raises :class:`~pqrshear.data.sources.ObjectProblem`
(one exposure or object is left out with its flag) or
:class:`~pqrshear.errors.InputFileError` (a file shared by every object):

* :func:`check_stamp_jacobian`: a stamp's Jacobian must be finite, its pixel area
  ``|det|`` between :data:`MIN_PIXEL_AREA` and :data:`MAX_PIXEL_AREA` (sky units squared
  per pixel: degrees, arcseconds and pixels all lie inside), and its centre inside the stamp
  or at most :data:`CENTER_MARGIN` of its side outside it.
* :func:`odd_pixel_areas`: an object's exposures whose pixel area differs from the median
  of its exposures by more than :data:`MAX_AREA_RATIO` (a Jacobian in other units, or
  broken).
* :func:`psf_file_image`: a PSF file's image must be at least
  :data:`~pqrshear.fitting.psf.MIN_PSF_SIDE` pixels a side, and a large one is cropped
  (symmetrically, so its centre stays the image centre) to the box that holds
  :data:`PSF_CROP_FLUX` of its flux, at most :data:`MAX_PSF_SIDE` pixels a side.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import InputFileError
from ..fitting.psf import MIN_PSF_SIDE

__all__ = ["check_stamp_jacobian", "odd_pixel_areas", "psf_file_image", "MIN_PIXEL_AREA",
           "MAX_PIXEL_AREA", "MAX_AREA_RATIO", "CENTER_MARGIN", "MAX_PSF_SIDE",
           "PSF_CROP_FLUX"]

#: the pixel area ``|det J|`` accepted, in any sky unit squared per pixel: a 0.01" pixel in
#: degrees is 8e-12, a 10" pixel in arcseconds 100; 1e-320 or 1e30 is a broken Jacobian
MIN_PIXEL_AREA = 1e-20
MAX_PIXEL_AREA = 1e20
#: exposures of one object whose pixel areas differ by more than this from their median are
#: left out (a factor 1000 in area is 32 in pixel scale: more than between any two imagers)
MAX_AREA_RATIO = 1e3
#: how far outside its stamp (in units of the stamp's side) a centre may lie
CENTER_MARGIN = 0.5
#: a PSF file's image is cropped to the centred box that holds this fraction of its flux
PSF_CROP_FLUX = 0.999
#: ... and to at most this many pixels a side (the fits' cost grows with the pixels: a
#: 401x401 PSF made 20 objects take over 150 s)
MAX_PSF_SIDE = 63


def check_stamp_jacobian(jacobian, shape, problem):
    """Raise ``problem(message)`` when the Jacobian of a stamp of ``shape`` is unusable.

    Parameters
    ----------
    jacobian : Jacobian
    shape : tuple of int
        The stamp's ``(nrow, ncol)``.
    problem : callable
        Builds the exception to raise from a message.
    """
    area = abs(jacobian.det)
    if not MIN_PIXEL_AREA <= area <= MAX_PIXEL_AREA:
        raise problem(f"jacobian: pixel area |det| = {area:.3g} is outside "
                      f"[{MIN_PIXEL_AREA:g}, {MAX_PIXEL_AREA:g}] (a broken Jacobian)")
    for name, centre, side in (("row0", jacobian.row0, shape[0]),
                               ("col0", jacobian.col0, shape[1])):
        lo, hi = -CENTER_MARGIN * side, (side - 1) + CENTER_MARGIN * side
        if not lo <= centre <= hi:
            raise problem(f"jacobian: centre {name} = {centre:.6g} is far outside the "
                          f"{shape[0]}x{shape[1]} stamp (allowed {lo:g} to {hi:g})")


def odd_pixel_areas(areas) -> dict[int, str]:
    """``{position: why}`` for the exposures whose pixel area is far from the others'.

    ``areas`` are the exposures' ``|det J|``.  With three or more, an exposure is named
    when its area differs from their median by more than :data:`MAX_AREA_RATIO`; with
    two that differ by more, both are (neither can be told to be the right one).
    """
    areas = np.asarray(areas, dtype=np.float64)
    if areas.size < 2:
        return {}
    median = float(np.exp(np.median(np.log(areas))))
    if areas.size == 2:
        ratio = float(max(areas) / min(areas))
        if ratio <= MAX_AREA_RATIO:
            return {}
        return {k: (f"jacobian: pixel area {a:.3g} differs from the other exposure's "
                    f"{areas[1 - k]:.3g} by a factor {ratio:.3g} (> {MAX_AREA_RATIO:g}); "
                    "neither can be trusted") for k, a in enumerate(areas)}
    out = {}
    for k, a in enumerate(areas):
        ratio = max(a / median, median / a)
        if ratio > MAX_AREA_RATIO:
            out[k] = (f"jacobian: pixel area {a:.3g} is {ratio:.3g} times off the median "
                      f"{median:.3g} of the object's exposures (> {MAX_AREA_RATIO:g})")
    return out


def psf_file_image(image, where: str) -> tuple[np.ndarray, str]:
    """A PSF file's image checked for size and cropped to its flux; ``(image, note)``.

    Raises
    ------
    InputFileError
        The image is smaller than :data:`~pqrshear.fitting.psf.MIN_PSF_SIDE` a side.
    """
    nrow, ncol = image.shape
    if min(nrow, ncol) < MIN_PSF_SIDE:
        raise InputFileError(f"{where}: the PSF image is too small to hold a PSF: {nrow}x"
                             f"{ncol} pixels (the minimum is {MIN_PSF_SIDE}x{MIN_PSF_SIDE})",
                             value=image.shape)
    if max(nrow, ncol) <= MAX_PSF_SIDE:
        return image, ""
    flux = np.abs(image)
    total = float(flux.sum())
    # the smallest symmetric crop (k pixels off every side, fewer where a side is short)
    # that keeps PSF_CROP_FLUX of the flux: the centre stays the image centre
    best = 0
    for k in range(1, (max(nrow, ncol) - MIN_PSF_SIDE) // 2 + 1):
        kr = min(k, (nrow - MIN_PSF_SIDE) // 2)
        kc = min(k, (ncol - MIN_PSF_SIDE) // 2)
        inner = float(flux[kr:nrow - kr, kc:ncol - kc].sum())
        if inner < PSF_CROP_FLUX * total:
            break
        best = k
    kr = max(min(best, (nrow - MIN_PSF_SIDE) // 2), math.ceil((nrow - MAX_PSF_SIDE) / 2), 0)
    kc = max(min(best, (ncol - MIN_PSF_SIDE) // 2), math.ceil((ncol - MAX_PSF_SIDE) / 2), 0)
    cropped = image[kr:nrow - kr, kc:ncol - kc]
    kept = float(np.abs(cropped).sum()) / total
    note = (f"{where}: the {nrow}x{ncol} PSF image is cropped about its centre to "
            f"{cropped.shape[0]}x{cropped.shape[1]} pixels, which hold {100 * kept:.2f} % "
            f"of its flux (at most {MAX_PSF_SIDE} pixels a side are fitted)")
    return np.ascontiguousarray(cropped), note
