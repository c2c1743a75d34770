"""Integrating a model over the pixel: the box response from its cumulants, or as copies.

A CCD pixel records the integral of the (PSF-convolved) profile over its square, i.e. the
profile convolved with a unit box and sampled at the pixel centre.  The paper's scheme
(``0`` here) lets the fitted PSF absorb the box: the PSF image is already
pixel-convolved, EM matches its second moments, and models are evaluated at pixel
centres.  A Gaussian cannot have the box's flat top (its fourth cumulant, -1/120 per
axis), and that mismatch biases the zero-noise shear by about -8.6e-4 in the paper's
set-up (README, Validation).

Two ways of putting the rest of the box back, exact in the box's variance and fourth
cumulant along each pixel axis:

- ``"box"`` (the default): every convolved Gaussian ``G`` (which carries the box's
  variance through the fitted PSF) is corrected by the box's fourth and sixth cumulants,
  ``box * G ~ G (1 + c4 D^4 + c6 D^6) ~ G exp(c4 He4(z) + c6 He6(z))`` per pixel axis
  ``e`` (``c4 = kappa4/4! = -1/2880``, ``c6 = kappa6/6! = 1/181440``, ``D`` the derivative
  along ``e``, ``z = e . C^-1 y``, ``He_n`` the Hermite polynomials of variance
  ``A = e . C^-1 e``).  In the exponent the correction is a cubic in ``z^2`` per axis: 13
  operations per pixel and Gaussian on top of the Gaussian's own, where the copies below
  take three more Gaussians.  It is exact in the sixth cumulant too (the 2 x 2 copies are
  off by 8 % there) and leaves terms of order ``c4^2 A^4``, ``c8 A^4``: below 1e-6 of
  the peak for Gaussians at least a pixel wide (``A <= 1``).  Narrower Gaussians (a narrow
  PSF component) are evaluated as the 2 x 2 copies instead (:data:`BOX_SERIES`).
- ``points=2`` or ``3``: the PSF mixture carries the box.  Per axis the box is
  approximated by a few points convolved with a narrow Gaussian whose cumulants match the
  box's up to a given order:

- ``points=2``: ``{-b, +b}`` (weights 1/2) and a Gaussian of variance ``a``, with
  ``b^4 = 1/240`` and ``a = 1/12 - b^2``: exact variance and fourth cumulant
  (2 x 2 = 4 copies of each PSF component);
- ``points=3``: ``{-c, 0, +c}`` (weights ``(1-w0)/2, w0, (1-w0)/2``) and a Gaussian of
  variance ``a``, also exact in the sixth cumulant (3 x 3 = 9 copies).

The two axes are independent, as they are for the box.  The pixel offsets go to the sky
through the Jacobian ``M = [[dvdrow, dvdcol], [dudrow, dudcol]]``: a point ``(dr, dc)``
becomes ``M (dr, dc)`` and a pixel-frame covariance ``s I`` becomes ``s M M^T``.

The PSF mixture fitted to a pixelised PSF image already contains one box (its moments
are the PSF's plus ``M M^T / 12``), so each component first loses the box variance
``M_psf M_psf^T / 12``, then gains ``a M M^T`` and is split into the offset copies; the
total second moments stay those of the fitted PSF.  For one fitted Gaussian (EM then
matches the image moments exactly) this removes the box exactly; for several it is the
moment-preserving approximation.

Because the copies are just PSF components with offsets (convolution keeps offsets
between PSF components), every path that takes a PSF mixture (likelihood, LM with its
analytic derivatives, the samplers) integrates over the pixel with no change; the cost
is ``points^2`` times the Gaussians.

For ``"box"``, a PSF image on another pixel grid than the galaxy's first trades its
pixel's variance for the galaxy's (``M M^T / 12 - M_psf M_psf^T / 12`` per component).
"""

from __future__ import annotations

import numpy as np

from ..errors import ModelError
from ..jacobian import Jacobian
from .gmix import GMix

__all__ = ["PIXEL_POINTS", "PIXEL_INTEGRATIONS", "BOX_SERIES", "box_table", "pixel_integrated",
           "prepare_psf", "box_covariance"]

PIXEL_POINTS = (0, 2, 3)
#: the values of ``fit.pixel_integration``: pixel centres, 2 x 2 or 3 x 3 PSF copies, the
#: box from its cumulants
PIXEL_INTEGRATIONS = (0, 2, 3, "box")

_BOX_VAR = 1.0 / 12.0
# points=2: b^4 = 1/240 (fourth cumulant -2 b^4 = -1/120), a = 1/12 - b^2
_B2 = (1.0 / 240.0) ** 0.25
# points=3: q = 1 - w0 and x = c^2 solve q x^2 (1 - 3q) = -1/120 and
# q x^3 (1 - 15 q + 30 q^2) = 1/252 (the box's fourth and sixth cumulants);
# a = 1/12 - q x.  Checked in tests/test_pixel.py.
_W0_3 = 0.3621940525068168
_C3 = 0.34583199868922376

#: the kernels' constants of ``"box"``: c4 = kappa4/4!, c6 = kappa6/6! of the unit box, the
#: largest ``A = e . C^-1 e`` (inverse width^2 along a pixel axis, in pixels^-2) evaluated by
#: the series, and b^2 of the 2 x 2 copies used beyond it
BOX_SERIES = np.array([-1.0 / 2880.0, 1.0 / 181440.0, 1.0, _B2 * _B2])
BOX_SERIES.setflags(write=False)


def box_table(points: int):
    """Offsets, weights and Gaussian variance that approximate a unit box on one axis.

    Parameters
    ----------
    points : {2, 3}

    Returns
    -------
    offsets, weights : ndarray
        The points (in pixels) and their weights (summing to one).
    var : float
        Variance of the Gaussian every point is convolved with.
    """
    if points == 2:
        off = np.array([-_B2, _B2])
        w = np.array([0.5, 0.5])
    elif points == 3:
        off = np.array([-_C3, 0.0, _C3])
        w = np.array([(1.0 - _W0_3) / 2.0, _W0_3, (1.0 - _W0_3) / 2.0])
    else:
        raise ModelError(f"box_table points must be 2 or 3, got {points!r}", value=points)
    var = _BOX_VAR - float(w @ off**2)
    return off, w, var


def _matrix(jac: Jacobian) -> np.ndarray:
    return np.array([[jac.dvdrow, jac.dvdcol], [jac.dudrow, jac.dudcol]])


def box_covariance(jacobian: Jacobian) -> np.ndarray:
    """``(irr, irc, icc)`` of the pixel's box in sky units: ``M M^T / 12``."""
    m = _matrix(jacobian)
    c = _BOX_VAR * (m @ m.T)
    return np.array([c[0, 0], c[0, 1], c[1, 1]])


def pixel_integrated(psf: GMix, jacobian: Jacobian, points: int = 2,
                     psf_jacobian: Jacobian | None = None) -> GMix:
    """The PSF mixture with the pixel's box response built in.

    Parameters
    ----------
    psf : GMix
        A PSF mixture fitted to a pixelised PSF image (it contains one box of the PSF
        image's pixels, which is removed first).
    jacobian : Jacobian
        The galaxy image's pixel-to-sky map (the box that is added).
    points : {0, 2, 3}
        Points per axis of the box approximation; 0 returns ``psf`` unchanged (the
        paper's pixel-centre evaluation).
    psf_jacobian : Jacobian, optional
        The PSF image's map, if it differs from ``jacobian``.

    Returns
    -------
    GMix
        ``len(psf) * points**2`` components with the flux and centroid of ``psf``.

    Raises
    ------
    ModelError
        If a PSF component is too small to remove the box from (it was not fitted to a
        pixelised image, or it is narrower than about a quarter pixel).
    """
    if points not in PIXEL_POINTS:
        raise ModelError(f"pixel integration points must be one of {PIXEL_POINTS}, "
                         f"got {points!r}")
    if points == 0:
        return psf
    offsets, weights, var = box_table(points)
    m = _matrix(jacobian)
    mp = m if psf_jacobian is None else _matrix(psf_jacobian)
    shrink = _BOX_VAR * (mp @ mp.T) - var * (m @ m.T)
    data = psf.data
    out = np.empty((len(psf) * points * points, 6))
    k = 0
    for comp in data:
        cov = np.array([[comp[3], comp[4]], [comp[4], comp[5]]]) - shrink
        if not (cov[0, 0] > 0 and np.linalg.det(cov) > 0):
            raise ModelError(
                "a PSF component is too small to remove the pixel's box response from "
                f"(covariance {comp[3]:.4g}, {comp[4]:.4g}, {comp[5]:.4g}); use "
                "pixel_integration 0 for PSF mixtures not fitted to pixelised images",
                comp[3:].tolist())
        for i, dr in enumerate(offsets):
            for j, dc in enumerate(offsets):
                dv, du = m @ (dr, dc)
                out[k] = (comp[0] * weights[i] * weights[j], comp[1] + dv, comp[2] + du,
                          cov[0, 0], cov[0, 1], cov[1, 1])
                k += 1
    return GMix(out)


def _pixel_variance(psf: GMix, jacobian: Jacobian, psf_jacobian: Jacobian | None) -> GMix:
    """``psf`` with its PSF image's pixel variance traded for the galaxy image's."""
    if psf_jacobian is None or psf_jacobian == jacobian.with_origin(
            psf_jacobian.row0, psf_jacobian.col0):
        return psf
    m, mp = _matrix(jacobian), _matrix(psf_jacobian)
    delta = _BOX_VAR * (m @ m.T - mp @ mp.T)
    data = np.array(psf.data)
    data[:, 3] += delta[0, 0]
    data[:, 4] += delta[0, 1]
    data[:, 5] += delta[1, 1]
    det = data[:, 3] * data[:, 5] - data[:, 4] ** 2
    if np.any(data[:, 3] <= 0) or np.any(det <= 0):
        raise ModelError("a PSF component is too small for the galaxy image's larger pixel "
                         "(the PSF image has finer pixels than the galaxy image)",
                         data[:, 3:].tolist())
    return GMix(data)


def prepare_psf(psf: GMix, jacobian: Jacobian, mode=0,
                psf_jacobian: Jacobian | None = None,
                has_pixel: bool = True) -> tuple[GMix, bool]:
    """The PSF mixture to convolve galaxy models with, and whether to filter the model.

    Parameters
    ----------
    psf : GMix
        A mixture fitted to a pixelised PSF image.
    jacobian : Jacobian
        The galaxy image's map.
    mode : {0, 2, 3, "box"}
        ``fit.pixel_integration`` (module notes).
    psf_jacobian : Jacobian, optional
        The PSF image's map, if it differs from ``jacobian``.
    has_pixel : bool
        False for a PSF without its pixel (the LM PSF fit with the box): it gains the
        galaxy pixel's box variance first, exactly, whatever its number of components.

    Returns
    -------
    psf : GMix
    box : bool
        Correct the model for the rest of the box (``Likelihood(..., box=True)``).

    Raises
    ------
    ModelError
        A component too small for the chosen integration (see :func:`pixel_integrated`).
    """
    if mode not in PIXEL_INTEGRATIONS:
        raise ModelError(f"pixel integration must be one of {PIXEL_INTEGRATIONS}, "
                         f"got {mode!r}", mode)
    if not has_pixel:
        data = np.array(psf.data)
        data[:, 3:] += box_covariance(jacobian)
        psf, psf_jacobian = GMix(data), None
    if mode == "box":
        psf = _pixel_variance(psf, jacobian, psf_jacobian)
        m = _matrix(jacobian)
        copy = psf.data[:, 3:] - _B2 * _B2 * (m @ m.T)[[0, 0, 1], [0, 1, 1]]
        if np.any(copy[:, 0] <= 0) or np.any(copy[:, 0] * copy[:, 2] - copy[:, 1] ** 2 <= 0):
            raise ModelError("a PSF component is narrower than the pixel's box (it was not "
                             "fitted to a pixelised image, or it is narrower than about a "
                             "quarter pixel); use pixel_integration 0", psf.data[:, 3:].tolist())
        return psf, True
    return pixel_integrated(psf, jacobian, mode, psf_jacobian=psf_jacobian), False
