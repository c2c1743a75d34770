"""JSON helpers: finite floats or None (JSON has no NaN or infinity)."""

from __future__ import annotations

import math

__all__ = ["finite", "finite_list"]


def finite(x) -> float | None:
    """A float, or None when not finite."""
    x = float(x)
    return x if math.isfinite(x) else None


def finite_list(a) -> list:
    """A flat list of :func:`finite` values of an array-like."""
    import numpy as np

    return [finite(v) for v in np.asarray(a, dtype=np.float64).ravel()]
