"""The expansion points at which every object's P, Q, R are stored.

``E = 10`` expansion shears (:func:`expansion_points`), in campaigns and in measurement
catalogs alike::

    index 0       zero             s0 = (0, 0)
    index 1..9    3x3 stencil      s0 = c + h (i, j),  i, j in (-1, 0, 1), i along g1
                                   (index 5 = the centre c: the true shear of a campaign,
                                   ``estimate.center`` of a measurement)

The expansion about zero is BA14's plain estimate; the centre gives the estimate about a
fixed point (the truth in simulations); the nine stencil points let the iteration of the
expansion point run on stored sums (:mod:`.stencil`).
"""

from __future__ import annotations

import numpy as np

__all__ = ["STENCIL", "POINT_NAMES", "ZERO_INDEX", "CENTER_INDEX", "N_POINTS",
           "expansion_points", "expand_table", "is_stencil"]

#: stencil offsets (i, j) in units of the step, i along g1; the order of points 1..9
STENCIL = tuple((i, j) for i in (-1, 0, 1) for j in (-1, 0, 1))
POINT_NAMES = ("zero",) + tuple(f"stencil({i:+d},{j:+d})" for i, j in STENCIL)
ZERO_INDEX = 0
CENTER_INDEX = 1 + STENCIL.index((0, 0))
N_POINTS = len(POINT_NAMES)


def expansion_points(center, step: float) -> np.ndarray:
    """The expansion shears: zero, then the 3x3 stencil of spacing ``step`` about ``center``.

    Parameters
    ----------
    center : (float, float)
        Stencil centre.
    step : float
        Stencil spacing ``h``.

    Returns
    -------
    ndarray, shape (10, 2)
    """
    c = np.asarray(center, dtype=np.float64).reshape(2)
    offs = np.array(STENCIL, dtype=np.float64) * float(step)
    return np.vstack([np.zeros((1, 2)), c[None, :] + offs])


def expand_table(points) -> np.ndarray:
    """The ``EXPAND`` table: ``index``, ``name``, ``s1``, ``s2`` of every expansion point."""
    points = np.asarray(points, dtype=np.float64)
    t = np.zeros(len(points), dtype=[("index", "i2"), ("name", "S16"), ("s1", "f8"),
                                     ("s2", "f8")])
    t["index"] = np.arange(len(points))
    t["name"] = [n.encode() for n in POINT_NAMES]
    t["s1"], t["s2"] = points[:, 0], points[:, 1]
    return t


def is_stencil(points, center_index: int, step: float, atol: float = 1e-12) -> bool:
    """True when ``points[1:]`` is the 3x3 stencil of ``step`` about ``points[center_index]``."""
    points = np.asarray(points, dtype=np.float64)
    if points.shape != (N_POINTS, 2):
        return False
    expect = points[center_index] + np.array(STENCIL, dtype=np.float64) * float(step)
    return bool(np.allclose(points[1:], expect, rtol=0.0, atol=atol))
