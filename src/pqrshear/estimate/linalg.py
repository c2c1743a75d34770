"""The 2x2 linear algebra of the BA14 estimator, vectorised over leading axes.

Every shear estimate solves ``C^-1 delta = sum Q/P`` with a 2x2 ``C^-1``, once for the
full sample and once per resampling replicate; these helpers do it for any number of
matrices at once with the explicit inverse, and give NaN (never an exception) where a
matrix is singular or not finite, so that one bad replicate cannot stop the others.
"""

from __future__ import annotations

import numpy as np

__all__ = ["det2", "solve2", "inv2"]


def det2(m) -> np.ndarray:
    """Determinants of ``m`` (..., 2, 2)."""
    m = np.asarray(m, dtype=np.float64)
    return m[..., 0, 0] * m[..., 1, 1] - m[..., 0, 1] * m[..., 1, 0]


def solve2(m, b) -> np.ndarray:
    """``m^-1 b`` for ``m`` (..., 2, 2) and ``b`` (..., 2); NaN where ``m`` is singular."""
    m = np.asarray(m, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    a, c01 = m[..., 0, 0], m[..., 0, 1]
    c10, d = m[..., 1, 0], m[..., 1, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        det = a * d - c01 * c10
        x = (d * b[..., 0] - c01 * b[..., 1]) / det
        y = (-c10 * b[..., 0] + a * b[..., 1]) / det
    out = np.stack([x, y], axis=-1)
    bad = ~(np.isfinite(det) & (det != 0.0))
    if np.any(bad):
        out = np.where(bad[..., None], np.nan, out)
    return out


def inv2(m) -> np.ndarray:
    """Inverses of ``m`` (..., 2, 2); NaN where singular or not finite."""
    m = np.asarray(m, dtype=np.float64)
    det = det2(m)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.stack([np.stack([m[..., 1, 1], -m[..., 0, 1]], axis=-1),
                        np.stack([-m[..., 1, 0], m[..., 0, 0]], axis=-1)], axis=-2) \
            / det[..., None, None]
    bad = ~(np.isfinite(det) & (det != 0.0))
    if np.any(bad):
        out = np.where(bad[..., None, None], np.nan, out)
    return out
