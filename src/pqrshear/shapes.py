"""Reduced-shear ellipticities: composition with a shear, conversions, rotation.

Shapes are reduced-shear ellipticities ``g = (a-b)/(a+b) exp(2 i theta)``
(the convention of GalSim's ``Shear.g`` and of ngmix); "distortions" are
``e = (a^2-b^2)/(a^2+b^2) exp(2 i theta)``.  Every function states which one it
takes.  All functions are vectorised over numpy arrays and raise
:class:`~pqrshear.errors.ShapeRangeError` for ``|g| >= 1``.
"""

from __future__ import annotations

import numpy as np

from .errors import ShapeRangeError

__all__ = [
    "check_shape",
    "shear_shape",
    "unshear_shape",
    "g_to_e",
    "e_to_g",
    "rotate_shape",
]


def check_shape(g1, g2, name: str = "g", allow_unit: bool = False):
    """Return ``(g1, g2)`` as float arrays, raising if any ``|g| >= 1`` or non-finite.

    Parameters
    ----------
    g1, g2 : array_like
        Shape components.
    name : str
        Name used in the error message.
    allow_unit : bool
        Accept ``|g| == 1`` (never needed for shapes; kept for distortions).
    """
    g1 = np.asarray(g1, dtype=np.float64)
    g2 = np.asarray(g2, dtype=np.float64)
    if g1.shape != g2.shape:
        g1, g2 = np.broadcast_arrays(g1, g2)
    gsq = g1 * g1 + g2 * g2
    bad = ~np.isfinite(gsq) | ((gsq > 1.0) if allow_unit else (gsq >= 1.0))
    if np.any(bad):
        idx = np.flatnonzero(np.atleast_1d(bad))[0]
        val = (float(np.atleast_1d(g1)[idx]), float(np.atleast_1d(g2)[idx]))
        raise ShapeRangeError(
            f"{name} must satisfy |{name}| < 1 and be finite; got "
            f"({val[0]:.6g}, {val[1]:.6g}) with |{name}| = {np.hypot(*val):.6g}",
            value=val,
        )
    return g1, g2


def _as_complex(g1, g2):
    return np.asarray(g1, dtype=np.float64) + 1j * np.asarray(g2, dtype=np.float64)


def shear_shape(g1, g2, s1, s2):
    """Apply shear ``s`` to intrinsic shapes ``g0``: ``g = (g0 + s) / (1 + conj(s) g0)``.

    Parameters
    ----------
    g1, g2 : array_like
        Intrinsic reduced-shear ellipticity ``g0``.
    s1, s2 : array_like
        Reduced shear.

    Returns
    -------
    g1, g2 : ndarray
        Sheared shapes.  Composition is not commutative: the shear acts last.
    """
    g1, g2 = check_shape(g1, g2, "g")
    s1, s2 = check_shape(s1, s2, "shear")
    g0 = _as_complex(g1, g2)
    s = _as_complex(s1, s2)
    g = (g0 + s) / (1.0 + np.conj(s) * g0)
    return g.real, g.imag


def unshear_shape(g1, g2, s1, s2):
    """Invert :func:`shear_shape`: ``g0 = (g - s) / (1 - conj(s) g)``."""
    return shear_shape(g1, g2, -np.asarray(s1, dtype=float), -np.asarray(s2, dtype=float))


def g_to_e(g1, g2):
    """Reduced-shear ellipticity ``g`` to distortion ``e``; ``|e| = 2|g| / (1 + |g|^2)``."""
    g1, g2 = check_shape(g1, g2, "g")
    fac = 2.0 / (1.0 + g1 * g1 + g2 * g2)
    return g1 * fac, g2 * fac


def e_to_g(e1, e2):
    """Distortion ``e`` to reduced-shear ellipticity ``g``; ``|g| = (1 - sqrt(1-|e|^2))/|e|``."""
    e1, e2 = check_shape(e1, e2, "e")
    esq = e1 * e1 + e2 * e2
    # |g|/|e| = 1 / (1 + sqrt(1 - |e|^2)), stable at e -> 0
    fac = 1.0 / (1.0 + np.sqrt(1.0 - esq))
    return e1 * fac, e2 * fac


def rotate_shape(g1, g2, theta):
    """Rotate shapes by ``theta`` radians on the sky: ``g -> g exp(2 i theta)``.

    Works for ``g`` and ``e`` alike (both are spin-2).
    """
    g1, g2 = check_shape(g1, g2, "g")
    c2 = np.cos(2.0 * np.asarray(theta, dtype=float))
    s2 = np.sin(2.0 * np.asarray(theta, dtype=float))
    return g1 * c2 - g2 * s2, g1 * s2 + g2 * c2
