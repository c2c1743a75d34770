"""What a selection on measured quantities does to the BA14 shear, measured on the data.

BA14's estimator models the shapes of *all* galaxies.  A cut on a measured quantity
that correlates with the shape or with the shear (S/N, size, flux, fit flags such as
``LM_AT_BOUNDS``) keeps a subset whose P, Q, R no longer average to the shear: the
selection is not in the model, and pqrshear does not correct for it.  It measures it
instead: :func:`selection_shift` is the shear of the kept objects minus the shear of all
of them, expanded about the same point, with a jackknife over groups (ring pairs, or
blocks of objects) shared by both estimates, so that the shape noise common to the two
cancels.  Where the full sample is unbiased, the shift *is* the selection bias.
"""

from __future__ import annotations

import numpy as np

from ..errors import PqrshearValueError
from .linalg import solve2
from .resample import jackknife_cov
from .sums import block_sum, group_starts

__all__ = ["selection_shift", "selection_blocks", "selection_block_of",
           "selection_n_blocks", "shift_from_blocks"]


def selection_shift(qp, curv, usable, keep, groups=None, n_groups: int = 100) -> dict:
    """Shear of the kept objects minus the shear of all usable objects.

    Parameters
    ----------
    qp : array_like, shape (n, 2)
        Per-object ``Q/P`` at one expansion point (the same for all objects).
    curv : array_like, shape (n, 2, 2)
        Per-object ``QQ^T/P^2 - R/P`` at that point.
    usable : array_like of bool, shape (n,)
        Objects with usable terms (the others enter neither estimate).
    keep : array_like of bool, shape (n,)
        The selection.
    groups : array_like of int, shape (n,), optional
        Resampling unit of each object (ring pair, tile ...); each object alone if omitted.
        Units are never split between jackknife groups.
    n_groups : int
        Jackknife groups (contiguous blocks of units; fewer if there are fewer units).

    Returns
    -------
    dict
        ``shift`` (2,), ``cov`` (2, 2) jackknife covariance of the shift, ``n_all``,
        ``n_kept`` (usable objects in each estimate), ``n_groups``.  ``cov`` is NaN
        (``n_groups`` 0) when leaving out some group leaves no kept object: the kept
        objects then lie in too few groups for a jackknife.

    Raises
    ------
    PqrshearValueError
        Mismatched shapes, or no usable object kept.
    """
    qp = np.asarray(qp, dtype=np.float64)
    curv = np.asarray(curv, dtype=np.float64)
    usable = np.asarray(usable, dtype=bool)
    keep = np.asarray(keep, dtype=bool)
    n = qp.shape[0]
    if qp.shape != (n, 2) or curv.shape != (n, 2, 2) or usable.shape != (n,) \
            or keep.shape != (n,):
        raise PqrshearValueError(f"need qp (n, 2), curv (n, 2, 2), usable and keep (n,); got "
                                 f"{qp.shape}, {curv.shape}, {usable.shape}, {keep.shape}",
                                 value=qp.shape)
    kept = usable & keep
    if not kept.any():
        raise PqrshearValueError("the selection keeps no usable object", value=0)
    if groups is None:
        rank = np.arange(n)
    else:
        rank = np.unique(np.asarray(groups), return_inverse=True)[1].reshape(-1)
    n_units = int(rank.max()) + 1
    blocks = selection_blocks(qp, curv, usable, kept, selection_block_of(rank, n_units,
                                                                         n_groups),
                              selection_n_blocks(n_units, n_groups))
    return shift_from_blocks(blocks, int(usable.sum()), int(kept.sum()))


def selection_n_blocks(n_units: int, n_groups: int) -> int:
    """Jackknife blocks of :func:`selection_shift` for ``n_units`` units."""
    return int(group_starts(n_units, min(n_groups, n_units)).size)


def selection_block_of(rank, n_units: int, n_groups: int) -> np.ndarray:
    """The jackknife block of units of rank ``rank`` (of ``n_units``): contiguous blocks
    as :func:`~pqrshear.estimate.sums.group_starts` makes them."""
    starts = group_starts(n_units, min(n_groups, n_units))
    return np.searchsorted(starts, np.asarray(rank, dtype=np.int64), side="right") - 1


def selection_blocks(qp, curv, usable, kept, block, n_blocks: int):
    """Per-block sums of all usable objects and of the kept ones: ``(s_all, c_all, s_kept,
    c_kept)``, shapes (B, 2), (B, 2, 2), (B, 2), (B, 2, 2); additive over parts of the
    objects given the same blocks."""
    qp0 = np.where(usable[:, None], qp, 0.0)
    cv0 = np.where(usable[:, None, None], curv, 0.0)
    return [block_sum(qp0, block, n_blocks), block_sum(cv0, block, n_blocks),
            block_sum(np.where(kept[:, None], qp0, 0.0), block, n_blocks),
            block_sum(np.where(kept[:, None, None], cv0, 0.0), block, n_blocks)]


def shift_from_blocks(blocks, n_all: int, n_kept: int) -> dict:
    """The shift and its jackknife from :func:`selection_blocks` (see
    :func:`selection_shift`)."""
    if n_kept == 0:
        raise PqrshearValueError("the selection keeps no usable object", value=0)
    tot = [b.sum(axis=0) for b in blocks]

    def shift(sa, ca, sk, ck):
        return solve2(ck, sk) - solve2(ca, sa)

    value = shift(*tot)
    reps = shift(*[t[None] - b for t, b in zip(tot, blocks, strict=True)])
    if not np.all(np.isfinite(reps)):
        # a replicate without kept objects (a small selection inside one group): leaving
        # it out, as jackknife_cov does with singular replicates, would understate the
        # error, so there is none
        return {"shift": value, "cov": np.full((2, 2), np.nan), "n_all": int(n_all),
                "n_kept": int(n_kept), "n_groups": 0}
    cov, k = jackknife_cov(reps)
    return {"shift": value, "cov": cov, "n_all": int(n_all), "n_kept": int(n_kept),
            "n_groups": k}
