"""Errors of the ensemble shear by resampling ring pairs: jackknife and bootstrap.

The formal covariance ``C`` of the BA14 estimate treats galaxies as independent and so
misses the cancellation of shape noise between the members of a ring pair.  Here the
resampling unit is the pair (any group sharing a ``pair_ids`` value; each galaxy alone
without ids), and ``C`` is recomputed in every subsample from the per-unit sums, so each
replicate costs O(1) after one pass over the galaxies.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import PqrshearValueError
from .linalg import solve2
from .pergalaxy import GalaxyPQR
from .sums import PQRSums, group_starts, keep_mask

__all__ = ["ResampleResult", "jackknife_cov", "unit_sums", "jackknife_shear", "bootstrap_shear",
           "jackknife_sums"]


def jackknife_cov(replicates):
    """Delete-a-group jackknife covariance ``(K-1)/K sum_k (t_k - t)(t_k - t)^T``.

    Parameters
    ----------
    replicates : array_like, shape (K, d)
        Estimates (a shear: ``d = 2``) with one group left out each; non-finite rows (a
        replicate whose sums were singular) are left out.

    Returns
    -------
    cov : ndarray, shape (d, d)
        NaN when fewer than two replicates are finite.
    k : int
        Replicates used.
    """
    reps = np.asarray(replicates, dtype=np.float64)
    reps = reps[np.all(np.isfinite(reps), axis=1)]
    k = reps.shape[0]
    if k < 2:
        return np.full((reps.shape[1],) * 2, np.nan), k
    dev = reps - reps.mean(axis=0)
    return (k - 1.0) / k * (dev.T @ dev), k


@dataclass(frozen=True)
class ResampleResult:
    """A shear estimate with a resampling covariance.

    Attributes
    ----------
    shear : ndarray, shape (2,)
        Estimate from all kept galaxies.
    cov : ndarray, shape (2, 2)
        Jackknife ``(K-1)/K sum_k (t_k - t_mean)(t_k - t_mean)^T`` or bootstrap covariance.
    replicates : ndarray, shape (n_replicates, 2)
        Estimates of the subsamples.
    method : str
        ``"jackknife"`` or ``"bootstrap"``.
    n_units : int
        Number of resampling units (pairs) kept.
    n_used, n_dropped : int
        Galaxies kept and dropped.
    """

    shear: np.ndarray
    cov: np.ndarray
    replicates: np.ndarray
    method: str
    n_units: int
    n_used: int
    n_dropped: int

    @property
    def err(self) -> np.ndarray:
        """Standard errors ``sqrt(diag(cov))``, shape (2,)."""
        return np.sqrt(np.diag(self.cov))


def _terms_of(pqr, expand):
    if isinstance(pqr, GalaxyPQR):
        if expand is not None and not np.array_equal(np.asarray(expand, float), pqr.expand):
            raise PqrshearValueError("expand differs from the GalaxyPQR's", value=expand)
        return pqr.qp, pqr.curv, pqr.usable, pqr.expand
    if isinstance(pqr, tuple) and len(pqr) == 3:
        gal = GalaxyPQR.from_pqr(*pqr, expand=(0.0, 0.0) if expand is None else expand)
        return gal.qp, gal.curv, gal.usable, gal.expand
    raise PqrshearValueError(
        f"expected a GalaxyPQR or a (P, Q, R) tuple; got {type(pqr).__name__}", value=pqr
    )


def unit_sums(pqr, pair_ids=None, expand=None):
    """Per-unit (pair) sums of the kept galaxies' terms.

    Parameters
    ----------
    pqr : GalaxyPQR or tuple (P, Q, R)
    pair_ids : array_like of int, shape (n,), optional
        Unit of each galaxy; units with an unusable member are dropped whole.
    expand : (float, float), optional
        Expansion shear of a ``(P, Q, R)`` tuple (default 0).

    Returns
    -------
    sqp : ndarray, shape (n_units, 2)
    scurv : ndarray, shape (n_units, 2, 2)
    expand : ndarray, shape (2,)
    n_used, n_dropped : int
    """
    qp, curv, usable, s0 = _terms_of(pqr, expand)
    keep = keep_mask(usable, pair_ids)
    n = usable.shape[0]
    if pair_ids is None:
        sqp, scurv = qp[keep], curv[keep]
    else:
        _, unit = np.unique(np.asarray(pair_ids)[keep], return_inverse=True)
        unit = unit.ravel()
        n_units = int(unit.max()) + 1 if unit.size else 0
        flat = np.concatenate([qp[keep], curv[keep].reshape(-1, 4)], axis=1)
        out = np.zeros((n_units, 6))
        np.add.at(out, unit, flat)
        sqp, scurv = out[:, :2], out[:, 2:].reshape(-1, 2, 2)
    n_used = int(keep.sum())
    return sqp, scurv, s0, n_used, n - n_used


def _group_blocks(n_units, n_groups):
    if n_groups is None:
        return None
    if isinstance(n_groups, bool) or not isinstance(n_groups, (int, np.integer)):
        raise PqrshearValueError(f"n_groups must be an integer; got {n_groups!r}", n_groups)
    if not 2 <= n_groups <= n_units:
        raise PqrshearValueError(
            f"n_groups must be in [2, n_units={n_units}]; got {n_groups}", value=n_groups
        )
    return group_starts(n_units, n_groups)


def jackknife_shear(pqr, pair_ids=None, n_groups: int | None = None, expand=None):
    """Delete-a-group jackknife of the ensemble shear over ring pairs.

    Parameters
    ----------
    pqr : GalaxyPQR or tuple (P, Q, R)
        Per-galaxy terms (a :class:`GalaxyPQR` carries any per-galaxy bias correction).
    pair_ids : array_like of int, shape (n,), optional
        Resampling unit of each galaxy (ring pair id); each galaxy alone if omitted.
    n_groups : int, optional
        Number of jackknife groups, formed as contiguous blocks of units in order of
        increasing id; default: delete one unit at a time.
    expand : (float, float), optional
        Expansion shear of a ``(P, Q, R)`` tuple.

    Returns
    -------
    ResampleResult
    """
    sqp, scurv, s0, n_used, n_dropped = unit_sums(pqr, pair_ids, expand)
    n_units = sqp.shape[0]
    if n_units < 2:
        raise PqrshearValueError(f"need at least 2 units to jackknife; got {n_units}", n_units)
    starts = _group_blocks(n_units, n_groups)
    if starts is not None:
        sqp = np.add.reduceat(sqp, starts, axis=0)
        scurv = np.add.reduceat(scurv, starts, axis=0)
    tqp, tcurv = sqp.sum(axis=0), scurv.sum(axis=0)
    full = PQRSums(tqp, tcurv, n_used, n_dropped, s0).shear()[0]
    reps = s0 + solve2(tcurv[None] - scurv, tqp[None] - sqp)
    cov, _ = jackknife_cov(reps)
    return ResampleResult(full, cov, reps, "jackknife", n_units, n_used, n_dropped)


def bootstrap_shear(
    pqr, rng: np.random.Generator, pair_ids=None, n_boot: int = 200, expand=None
):
    """Bootstrap of the ensemble shear, resampling ring pairs with replacement.

    Parameters
    ----------
    pqr : GalaxyPQR or tuple (P, Q, R)
    rng : numpy.random.Generator
        The only source of randomness.
    pair_ids : array_like of int, shape (n,), optional
        Resampling unit of each galaxy.
    n_boot : int
        Number of bootstrap replicates (>= 2).
    expand : (float, float), optional
        Expansion shear of a ``(P, Q, R)`` tuple.

    Returns
    -------
    ResampleResult
        ``cov`` is the sample covariance of the replicates.
    """
    if not isinstance(rng, np.random.Generator):
        raise PqrshearValueError(
            f"rng must be a numpy.random.Generator; got {type(rng).__name__}", value=rng
        )
    if isinstance(n_boot, bool) or not isinstance(n_boot, (int, np.integer)) or n_boot < 2:
        raise PqrshearValueError(f"n_boot must be an integer >= 2; got {n_boot!r}", n_boot)
    sqp, scurv, s0, n_used, n_dropped = unit_sums(pqr, pair_ids, expand)
    n_units = sqp.shape[0]
    if n_units < 2:
        raise PqrshearValueError(f"need at least 2 units to bootstrap; got {n_units}", n_units)
    full = PQRSums(sqp.sum(0), scurv.sum(0), n_used, n_dropped, s0).shear()[0]
    flat = np.concatenate([sqp, scurv.reshape(-1, 4)], axis=1)
    tot = np.empty((n_boot, 6))
    for b in range(n_boot):
        counts = np.bincount(rng.integers(0, n_units, n_units), minlength=n_units)
        tot[b] = counts @ flat
    reps = s0 + solve2(tot[:, 2:].reshape(-1, 2, 2), tot[:, :2])
    cov = np.cov(reps, rowvar=False)
    return ResampleResult(full, cov, reps, "bootstrap", n_units, n_used, n_dropped)


def jackknife_sums(parts: Sequence[PQRSums]):
    """Delete-one jackknife over partial sums (e.g. one :class:`PQRSums` per task).

    Parameters
    ----------
    parts : sequence of PQRSums
        At least two, all at the same expansion shear.

    Returns
    -------
    ResampleResult
        ``n_units`` is the number of parts.
    """
    parts = list(parts)
    if len(parts) < 2 or not all(isinstance(p, PQRSums) for p in parts):
        raise PqrshearValueError("need a sequence of at least two PQRSums", value=len(parts))
    total = sum(parts)
    sqp = np.stack([p.sum_qp for p in parts])
    scurv = np.stack([p.sum_curv for p in parts])
    reps = total.expand + solve2(total.sum_curv[None] - scurv, total.sum_qp[None] - sqp)
    cov, _ = jackknife_cov(reps)
    return ResampleResult(
        total.shear()[0], cov, reps, "jackknife", len(parts), total.n_used, total.n_dropped
    )
