"""The ensemble shear and its jackknife errors, from per-galaxy terms or from block sums.

From per-galaxy ``P, Q, R`` (the public API): :func:`shear_from_pqr`.  From
:class:`~pqrshear.estimate.sums.BlockSums` (campaign partial sums, measurement catalogs):

* :func:`estimate_at_point`: expanded about one stored point (zero, or the stencil centre),
  ``s0 + C sum qp``;
* :func:`estimate_iterate`: the fixed point of the BA14 iteration, on the stencil sums
  (:func:`~pqrshear.estimate.stencil.stencil_fixed_point`);
* :func:`combine_estimates`: any function of several estimates made on the same blocks
  (a paired difference of two runs on the same galaxies, the ``(s(+g) - s(-g)) / 2``
  of paired-shear simulations), with a jackknife that leaves the same block out of all
  of them.

Errors: a delete-a-group jackknife over blocks of ring pairs (merged in order into at most
``max_groups`` groups), recomputing ``C`` (and, for the iteration, the whole iteration) in
every replicate, as BA14 ring tests need.  The formal covariance ``C`` ignores the ring
cancellation and is reported beside it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from ..errors import PqrshearValueError
from .linalg import inv2, solve2
from .points import CENTER_INDEX, is_stencil
from .resample import jackknife_cov
from .stencil import TESTED_REACH, stencil_fixed_point
from .sums import BlockSums, ensemble_sums

__all__ = ["shear_from_pqr", "estimate_at_point", "estimate_iterate", "estimate",
           "combine_estimates", "METHODS"]

#: the estimates from block sums: about zero, about the stencil centre, iterated
METHODS = ("zero", "center", "iterate")


def shear_from_pqr(P, Q, R, expand=(0.0, 0.0), pair_ids=None, return_sums: bool = False):
    """BA14 shear from per-galaxy P, Q, R expanded about ``expand``.

    Parameters
    ----------
    P : array_like, shape (n,)
    Q : array_like, shape (n, 2)
    R : array_like, shape (n, 2, 2)
    expand : (float, float)
        Expansion shear ``s0``; the estimate is ``s0 + C sum Q/P``.
    pair_ids : array_like of int, shape (n,), optional
        Drop ring pairs together when a member has ``P <= 0``.
    return_sums : bool
        Also return the :class:`PQRSums` (with the counts ``n_used``, ``n_dropped``).

    Returns
    -------
    shear : ndarray, shape (2,)
    cov : ndarray, shape (2, 2)
        Formal covariance ``C`` (too large for ring tests; see :mod:`.resample`).
    sums : PQRSums
        Only with ``return_sums=True``.
    """
    sums = ensemble_sums(P, Q, R, expand, pair_ids)
    shear, cov = sums.shear()
    return (shear, cov, sums) if return_sums else (shear, cov)


def estimate_at_point(blocks: BlockSums, index: int, max_groups: int = 1000) -> dict:
    """BA14 shear expanded about one stored point, with its jackknife covariance.

    Parameters
    ----------
    blocks : BlockSums
    index : int
        Expansion point (0 = zero, 5 = the stencil centre).
    max_groups : int
        Jackknife groups at most.

    Returns
    -------
    dict
        ``shear`` (2,), ``cov`` (2, 2, jackknife), ``cov_formal`` (2, 2), ``expand`` (2,),
        ``replicates`` (G, 2), ``n_groups``, ``n_used``, ``n_iter`` (1), ``converged``
        (True), ``extrapolated`` (False), ``reach`` (0).

    Raises
    ------
    PqrshearValueError
        No object entered the sums at that point.
    """
    s0 = blocks.points[index]
    gqp, gcurv = blocks.grouped(max_groups)
    gqp, gcurv = gqp[:, index], gcurv[:, index]
    tqp, tcurv = gqp.sum(axis=0), gcurv.sum(axis=0)
    n_used = int(blocks.n_used[:, index].sum())
    if n_used == 0:
        raise PqrshearValueError("no usable objects at this expansion point", value=index)
    shear = s0 + solve2(tcurv, tqp)
    reps = s0 + solve2(tcurv[None] - gcurv, tqp[None] - gqp)
    cov, k = jackknife_cov(reps)
    return {"shear": shear, "cov": cov, "cov_formal": inv2(tcurv), "expand": s0,
            "replicates": reps, "n_groups": k, "n_used": n_used, "n_iter": 1,
            "converged": True, "extrapolated": False, "reach": 0.0}


def estimate_iterate(blocks: BlockSums, step: float, tol: float = 1e-12, max_iter: int = 50,
                     max_groups: int = 1000, center_index: int = CENTER_INDEX) -> dict:
    """BA14 shear iterated to its fixed point on the stencil sums, with jackknife.

    Parameters
    ----------
    blocks : BlockSums
        Sums whose points 1..9 are the stencil of spacing ``step``.
    step : float
        Stencil spacing ``h``.
    tol, max_iter :
        Stop when a step is shorter than ``tol`` (in shear), or after ``max_iter`` steps.
    max_groups : int
        Jackknife groups at most; every replicate is iterated on its own.
    center_index : int
        The stencil centre's point.

    Returns
    -------
    dict
        As :func:`estimate_at_point`, with ``expand`` the fixed point, ``n_iter`` the
        steps taken, ``converged``, ``reach`` (distance from the centre in steps),
        ``extrapolated`` (``reach`` beyond the tested
        :data:`~pqrshear.estimate.stencil.TESTED_REACH`) and ``replicates_converged``.

    Raises
    ------
    PqrshearValueError
        The points are not a stencil of ``step``, or no object entered the stencil sums.
    """
    if not is_stencil(blocks.points, center_index, step, atol=1e-15):
        raise PqrshearValueError("the partial sums' stencil does not match stencil_step",
                                 value=step)
    center = blocks.points[center_index]
    gqp, gcurv = blocks.grouped(max_groups)
    gqp, gcurv = gqp[:, 1:], gcurv[:, 1:]
    tqp, tcurv = gqp.sum(axis=0), gcurv.sum(axis=0)
    n_used = int(blocks.n_used[:, center_index].sum())
    if n_used == 0:
        raise PqrshearValueError("no usable objects on the stencil", value=center_index)
    allqp = np.concatenate([tqp[None], tqp[None] - gqp])
    allcurv = np.concatenate([tcurv[None], tcurv[None] - gcurv])
    res = stencil_fixed_point(center, step, allqp, allcurv, tol=tol / step, max_iter=max_iter)
    shear = res["shear"][0]
    reps = res["shear"][1:]
    cov, k = jackknife_cov(reps)
    reach = float(res["reach"][0])
    return {"shear": shear, "cov": cov, "cov_formal": res["cov_formal"][0],
            "expand": shear.copy(), "replicates": reps, "n_groups": k, "n_used": n_used,
            "n_iter": int(res["n_iter"][0]),
            "converged": bool(res["converged"][0] and np.all(np.isfinite(shear))),
            "extrapolated": not (reach <= TESTED_REACH), "reach": reach,
            "replicates_converged": int(res["converged"][1:].sum())}


def estimate(blocks: BlockSums, method: str, step: float | None = None,
             max_groups: int = 1000, tol: float = 1e-12, max_iter: int = 50,
             center_index: int = CENTER_INDEX) -> dict:
    """One of :data:`METHODS` (``zero``, ``center``, ``iterate``) from block sums."""
    if method == "zero":
        return estimate_at_point(blocks, 0, max_groups)
    if method == "center":
        return estimate_at_point(blocks, center_index, max_groups)
    if method == "iterate":
        if step is None:
            raise PqrshearValueError("the iterated estimate needs the stencil step", step)
        return estimate_iterate(blocks, step, tol, max_iter, max_groups, center_index)
    raise PqrshearValueError(f"method must be one of {METHODS}; got {method!r}", method)


def combine_estimates(estimates: Sequence[dict], fn: Callable) -> dict:
    """A function of several estimates on the same blocks, with a shared jackknife.

    Parameters
    ----------
    estimates : sequence of dict
        Results of :func:`estimate_at_point` / :func:`estimate_iterate` made with the same
        block layout and ``max_groups`` (each replicate leaves out the same block).
    fn : callable
        ``fn(*shears) -> (2,)``, applied to the full estimates and to every replicate.

    Returns
    -------
    dict
        ``value`` (2,), ``cov`` (2, 2) jackknife, ``n_groups``.
    """
    reps = [np.asarray(e["replicates"], dtype=np.float64) for e in estimates]
    if len({r.shape for r in reps}) != 1:
        raise PqrshearValueError("the estimates were made on different blocks",
                                 value=[r.shape for r in reps])
    value = np.asarray(fn(*[np.asarray(e["shear"], float) for e in estimates]), float)
    combined = np.stack([np.asarray(fn(*[r[k] for r in reps]), float)
                         for k in range(reps[0].shape[0])]) if reps[0].size else \
        np.zeros((0, 2))
    cov, k = jackknife_cov(combined)
    return {"value": value, "cov": cov, "n_groups": k}
