"""Naive shear estimators, for comparison with BA14.

For reduced-shear ellipticities the mean of the *true* sheared shapes estimates the shear
without bias (for an isotropic intrinsic population and ``|s| < 1``), so the naive means
are biased only through the measurement: noise that is not additive in g, the ``|g| < 1``
boundary of the fitted shapes and samples, selection.  Errors are standard errors over
units (ring pairs when ``pair_ids`` is given, whose means are taken first).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..errors import PqrshearValueError

__all__ = ["NaiveEstimate", "mean_ml_shape", "mean_sample_means"]


class NaiveEstimate(NamedTuple):
    """A naive mean shape and its standard error, each shape (2,)."""

    shear: np.ndarray
    err: np.ndarray


def _unit_mean(v, pair_ids):
    # v (n, 2) -> mean over units and its standard error
    if pair_ids is None:
        units = v
    else:
        ids = np.asarray(pair_ids)
        if ids.shape != (v.shape[0],):
            raise PqrshearValueError(
                f"pair_ids must have shape ({v.shape[0]},); got {ids.shape}", value=ids.shape
            )
        _, inv = np.unique(ids, return_inverse=True)
        inv = inv.ravel()
        cnt = np.bincount(inv)
        units = np.stack([np.bincount(inv, weights=v[:, k]) / cnt for k in range(2)], axis=1)
    n = units.shape[0]
    if n < 2:
        raise PqrshearValueError(f"need at least 2 units; got {n}", value=n)
    if pair_ids is not None and np.ptp(cnt) != 0:
        # unequal unit sizes: weight units by their size so the mean is the galaxy mean
        w = cnt / cnt.sum()
        mean = w @ units
        err = np.sqrt((w**2) @ ((units - mean) ** 2) * n / (n - 1))
        return NaiveEstimate(mean, err)
    return NaiveEstimate(units.mean(axis=0), units.std(axis=0, ddof=1) / np.sqrt(n))


def mean_ml_shape(g1, g2, pair_ids=None) -> NaiveEstimate:
    """Mean of per-galaxy maximum-likelihood (or any point-estimate) shapes.

    Parameters
    ----------
    g1, g2 : array_like, shape (n,)
        Point estimates; non-finite rows are rejected.
    pair_ids : array_like of int, shape (n,), optional
        Ring-pair ids, for the error.

    Returns
    -------
    NaiveEstimate
    """
    g1 = np.asarray(g1, dtype=np.float64)
    g2 = np.asarray(g2, dtype=np.float64)
    if g1.shape != g2.shape or g1.ndim != 1:
        raise PqrshearValueError(
            f"g1, g2 must be 1-D of equal shape; got {g1.shape}, {g2.shape}",
            value=(g1.shape, g2.shape),
        )
    if not (np.all(np.isfinite(g1)) and np.all(np.isfinite(g2))):
        raise PqrshearValueError("shapes must be finite", value="non-finite")
    return _unit_mean(np.stack([g1, g2], axis=1), pair_ids)


def mean_sample_means(g1, g2, weights=None, pair_ids=None) -> NaiveEstimate:
    """Mean over galaxies of each galaxy's (weighted) likelihood-sample mean shape.

    Parameters
    ----------
    g1, g2 : array_like, shape (n_gal, n_samples)
    weights : array_like, shape (n_gal, n_samples), optional
        Importance weights.
    pair_ids : array_like of int, shape (n_gal,), optional

    Returns
    -------
    NaiveEstimate
    """
    g1 = np.asarray(g1, dtype=np.float64)
    g2 = np.asarray(g2, dtype=np.float64)
    if g1.shape != g2.shape or g1.ndim != 2 or g1.shape[1] == 0:
        raise PqrshearValueError(
            f"g1, g2 must have equal shape (n_gal, n_samples); got {g1.shape}, {g2.shape}",
            value=(g1.shape, g2.shape),
        )
    if weights is None:
        m = np.stack([g1.mean(axis=1), g2.mean(axis=1)], axis=1)
    else:
        w = np.asarray(weights, dtype=np.float64)
        if w.shape != g1.shape or np.any(~np.isfinite(w)) or np.any(w < 0):
            raise PqrshearValueError("weights must match the samples and be >= 0", "weights")
        ws = w.sum(axis=1)
        if np.any(ws <= 0):
            raise PqrshearValueError("every galaxy needs a positive total weight", "weights")
        m = np.stack([(w * g1).sum(1) / ws, (w * g2).sum(1) / ws], axis=1)
    if not np.all(np.isfinite(m)):
        raise PqrshearValueError("sample means must be finite", value="non-finite")
    return mean_ml_shape(m[:, 0], m[:, 1], pair_ids)
