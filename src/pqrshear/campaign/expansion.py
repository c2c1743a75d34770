"""Expansion points, per-block partial sums, and the shear with jackknife errors from them.

Design
------
Every object's P, Q, R are evaluated at a fixed set of ``E = 10`` expansion shears
(:func:`expansion_points`)::

    index 0       zero             s0 = (0, 0)
    index 1..9    3x3 stencil      s0 = c + h (i, j),  i, j in (-1, 0, 1), i along g1
                                   (index 5 = the centre c, the true shear of the sims)

With the per-object terms ``qp = Q/P`` and ``curv = QQ^T/P^2 - R/P`` (after any per-galaxy
bias correction) each task sums them over the kept objects of each *block* of its pairs
(:class:`BlockSums`: ``blocks_per_task`` blocks, about 6 E floats each), separately at
every expansion point.  A ring pair is kept at a point when neither member is rejected
(a fit flag in ``estimate.drop_flags``, or no samples) and both have usable terms there
(``P > 0``, finite), so dropping stays pairwise; on the stencil a pair is kept only when
usable at all nine points, so the nine sums describe one ensemble.  Everything downstream
needs only these sums:

* ``expand="zero"`` / ``"truth"``: the BA14 estimate ``s0 + C sum qp`` at point 0 / 5.
* ``expand="iterate"``: the summed terms are smooth in ``s0``; their biquadratic
  (tensor-product 3-point Lagrange) interpolant over the stencil is iterated,
  ``s <- s + C(s) sum qp(s)``, from the centre to the fixed point ``sum qp(s) = 0``.
  The interpolant is exact for terms quadratic in each component; at a point a distance
  ``d`` from the centre its error is about ``|f'''| h^2 d / 6``, so the fixed point moves by
  about ``(f'''/f') h^2 d / 6``: for h = 0.01 and the BA14 prior (``f'''/f' ~ 1/sigma^2``)
  that is ``~2e-4 d``, e.g. ``< 1e-6`` in shear for ``d < 5e-3`` (measured against exact
  re-expansion in ``tests/test_campaign.py``).  A fixed point outside the stencil is
  extrapolated and reported (``extrapolated``).
* Errors: a delete-a-group jackknife over blocks of ring pairs, recomputing ``C`` (and, for
  ``iterate``, the whole iteration) in every subsample, as BA14 ring tests need.  Blocks
  are merged in order into at most ``max_groups`` groups.

Why blocks, not pairs or tasks: per-pair sums (60 floats per pair) would make the
partial-sum files as large as the catalogs; per-task sums give too few groups for small
campaigns.  Blocks of pairs are exchangeable units, so the delete-a-group jackknife is
valid; with ``G`` groups the error on the error is about ``1/sqrt(2(G-1))``.  The
catalogs keep every object's terms for finer resampling.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import PqrshearValueError
from ..estimate import keep_mask

__all__ = [
    "STENCIL",
    "POINT_NAMES",
    "ZERO_INDEX",
    "CENTER_INDEX",
    "expansion_points",
    "expand_table",
    "BlockSums",
    "group_blocks",
    "estimate_at_point",
    "estimate_iterate",
    "biquadratic_weights",
]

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
        Stencil centre (the true shear in simulations).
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
    t = np.zeros(len(points), dtype=[("index", "i2"), ("name", "S16"), ("s1", "f8"),
                                     ("s2", "f8")])
    t["index"] = np.arange(len(points))
    t["name"] = [n.encode() for n in POINT_NAMES]
    t["s1"], t["s2"] = points[:, 0], points[:, 1]
    return t


@dataclass
class BlockSums:
    """BA14 partial sums per block of ring pairs, at every expansion point.

    Attributes
    ----------
    points : ndarray, shape (E, 2)
        Expansion shears.
    sum_qp : ndarray, shape (B, E, 2)
    sum_curv : ndarray, shape (B, E, 2, 2)
    n_used : ndarray of int, shape (B, E)
        Objects entering the sums at each point.
    n_unusable : ndarray of int, shape (B, E)
        Objects not rejected whose own terms are unusable (``P <= 0``, non-finite).
    n_objects, n_flagged, n_rejected, n_pairs : ndarray of int, shape (B,)
        Objects, objects with any fit flag, objects rejected (by a dropping flag or
        without samples), ring pairs in each block.
    """

    points: np.ndarray
    sum_qp: np.ndarray
    sum_curv: np.ndarray
    n_used: np.ndarray
    n_unusable: np.ndarray
    n_objects: np.ndarray
    n_flagged: np.ndarray
    n_rejected: np.ndarray
    n_pairs: np.ndarray

    @property
    def n_blocks(self) -> int:
        return int(self.sum_qp.shape[0])

    @classmethod
    def from_terms(cls, points, qp, curv, usable, flags, pair_index, n_blocks,
                   rejected=None) -> BlockSums:
        """Sum per-object terms into blocks of consecutive pairs.

        Parameters
        ----------
        points : array_like, shape (E, 2)
        qp : array_like, shape (n, E, 2)
        curv : array_like, shape (n, E, 2, 2)
        usable : array_like of bool, shape (n, E)
        flags : array_like of int, shape (n,)
            Fit flags (counted in ``n_flagged``).
        pair_index : array_like of int, shape (n,)
            Pair of each object, ``0 .. n_pairs-1`` within the task (pairs are consecutive).
        n_blocks : int
            Requested number of blocks (at most the number of pairs).
        rejected : array_like of bool, shape (n,), optional
            Objects that drop their pair at every point; default ``flags != 0``.
        """
        points = np.asarray(points, dtype=np.float64)
        qp = np.asarray(qp, dtype=np.float64)
        curv = np.asarray(curv, dtype=np.float64)
        usable = np.asarray(usable, dtype=bool)
        flags = np.asarray(flags)
        pair = np.asarray(pair_index, dtype=np.int64)
        n, e = usable.shape
        if qp.shape != (n, e, 2) or curv.shape != (n, e, 2, 2) or points.shape != (e, 2):
            raise PqrshearValueError("inconsistent term shapes", value=(qp.shape, curv.shape))
        n_pairs = int(pair.max()) + 1 if n else 0
        nb = max(1, min(int(n_blocks), n_pairs))
        block = pair * nb // max(n_pairs, 1)
        ok_fit = ~(flags != 0 if rejected is None else np.asarray(rejected, dtype=bool))
        out_qp = np.zeros((nb, e, 2))
        out_curv = np.zeros((nb, e, 2, 2))
        n_used = np.zeros((nb, e), dtype=np.int64)
        n_unusable = np.zeros((nb, e), dtype=np.int64)
        # the stencil points share one kept set, so that the interpolant sees one ensemble
        on_stencil = np.all(usable[:, 1:], axis=1) if e > 1 else usable[:, 0]
        for k in range(e):
            ok = usable[:, k] if k == ZERO_INDEX else on_stencil
            keep = keep_mask(ok_fit & ok, pair)
            kb = block[keep]
            np.add.at(out_qp[:, k], kb, qp[keep, k])
            np.add.at(out_curv[:, k], kb, curv[keep, k])
            n_used[:, k] = np.bincount(kb, minlength=nb)
            n_unusable[:, k] = np.bincount(block[ok_fit & ~ok], minlength=nb)
        return cls(
            points, out_qp, out_curv, n_used, n_unusable,
            np.bincount(block, minlength=nb), np.bincount(block[flags != 0], minlength=nb),
            np.bincount(block[~ok_fit], minlength=nb),
            np.bincount(np.unique(pair) * nb // max(n_pairs, 1), minlength=nb),
        )

    @classmethod
    def concat(cls, parts) -> BlockSums:
        """Stack the blocks of several tasks (in the order given)."""
        parts = list(parts)
        if not parts:
            raise PqrshearValueError("no partial sums to combine", value=0)
        pts = parts[0].points
        for p in parts[1:]:
            if not np.array_equal(p.points, pts):
                raise PqrshearValueError("partial sums at different expansion points",
                                         value=(pts.tolist(), p.points.tolist()))
        return cls(pts, *(np.concatenate([getattr(p, a) for p in parts]) for a in (
            "sum_qp", "sum_curv", "n_used", "n_unusable", "n_objects", "n_flagged",
            "n_rejected", "n_pairs")))

    def to_dict(self) -> dict:
        """Plain lists for JSON (floats round-trip exactly)."""
        return {
            "points": self.points.tolist(),
            "sum_qp": self.sum_qp.tolist(),
            "sum_curv": self.sum_curv.tolist(),
            "n_used": self.n_used.tolist(),
            "n_unusable": self.n_unusable.tolist(),
            "n_objects": self.n_objects.tolist(),
            "n_flagged": self.n_flagged.tolist(),
            "n_rejected": self.n_rejected.tolist(),
            "n_pairs": self.n_pairs.tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict) -> BlockSums:
        """Inverse of :meth:`to_dict`."""
        try:
            pts = np.asarray(d["points"], dtype=np.float64).reshape(-1, 2)
            e = pts.shape[0]
            return cls(
                pts,
                np.asarray(d["sum_qp"], dtype=np.float64).reshape(-1, e, 2),
                np.asarray(d["sum_curv"], dtype=np.float64).reshape(-1, e, 2, 2),
                np.asarray(d["n_used"], dtype=np.int64).reshape(-1, e),
                np.asarray(d["n_unusable"], dtype=np.int64).reshape(-1, e),
                np.asarray(d["n_objects"], dtype=np.int64).reshape(-1),
                np.asarray(d["n_flagged"], dtype=np.int64).reshape(-1),
                np.asarray(d["n_rejected"], dtype=np.int64).reshape(-1),
                np.asarray(d["n_pairs"], dtype=np.int64).reshape(-1),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise PqrshearValueError(f"not a BlockSums dict: {exc}", value=None) from None


def group_blocks(n_blocks: int, max_groups: int) -> np.ndarray:
    """Start indices merging ``n_blocks`` consecutive blocks into at most ``max_groups``."""
    g = max(1, min(int(n_blocks), int(max_groups)))
    return np.unique(np.linspace(0, n_blocks, g + 1).astype(np.int64)[:-1])


def _solve(sqp, scurv):
    # sqp (..., 2), scurv (..., 2, 2) -> scurv^-1 sqp (NaN where singular); also used by
    # .compare and pqrshear.data.shear
    a, b = scurv[..., 0, 0], scurv[..., 0, 1]
    c, d = scurv[..., 1, 0], scurv[..., 1, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        det = a * d - b * c
        x = (d * sqp[..., 0] - b * sqp[..., 1]) / det
        y = (-c * sqp[..., 0] + a * sqp[..., 1]) / det
    return np.stack([x, y], axis=-1)


def _inv(m):
    a, b, c, d = m[0, 0], m[0, 1], m[1, 0], m[1, 1]
    det = a * d - b * c
    if not (np.isfinite(det) and det != 0.0):
        return np.full((2, 2), np.nan)
    return np.array([[d, -b], [-c, a]]) / det


def _jackknife(reps):
    # delete-a-group jackknife covariance of the finite replicates (R, 2), and R; also used
    # by .compare and pqrshear.data.shear
    reps = reps[np.all(np.isfinite(reps), axis=1)]
    k = reps.shape[0]
    if k < 2:
        return np.full((2, 2), np.nan), k
    dev = reps - reps.mean(axis=0)
    return (k - 1.0) / k * (dev.T @ dev), k


def _grouped(blocks: BlockSums, max_groups):
    starts = group_blocks(blocks.n_blocks, max_groups)
    return (np.add.reduceat(blocks.sum_qp, starts, axis=0),
            np.add.reduceat(blocks.sum_curv, starts, axis=0))


def estimate_at_point(blocks: BlockSums, index: int, max_groups: int = 1000) -> dict:
    """BA14 shear expanded about one fixed point, with its jackknife covariance.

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
        ``n_groups``, ``n_used``, ``n_iter`` (1), ``converged`` (True).
    """
    s0 = blocks.points[index]
    gqp, gcurv = _grouped(blocks, max_groups)
    gqp, gcurv = gqp[:, index], gcurv[:, index]
    tqp, tcurv = gqp.sum(axis=0), gcurv.sum(axis=0)
    n_used = int(blocks.n_used[:, index].sum())
    if n_used == 0:
        raise PqrshearValueError("no usable objects at this expansion point", value=index)
    shear = s0 + _solve(tqp, tcurv)
    reps = s0 + _solve(tqp[None] - gqp, tcurv[None] - gcurv)
    cov, k = _jackknife(reps)
    return {"shear": shear, "cov": cov, "cov_formal": _inv(tcurv), "expand": s0,
            "n_groups": k, "n_used": n_used, "n_iter": 1, "converged": True,
            "extrapolated": False}


def biquadratic_weights(t) -> np.ndarray:
    """Weights of the 9 stencil values for the biquadratic interpolant at ``t``.

    Parameters
    ----------
    t : array_like, shape (..., 2)
        Position in stencil units, ``(s - c) / h``.

    Returns
    -------
    ndarray, shape (..., 9)
        In :data:`STENCIL` order; they sum to 1 and reproduce any biquadratic exactly.
    """
    t = np.asarray(t, dtype=np.float64)

    def lag(x):
        return np.stack([0.5 * x * (x - 1.0), 1.0 - x * x, 0.5 * x * (x + 1.0)], axis=-1)

    lx, ly = lag(t[..., 0]), lag(t[..., 1])
    return (lx[..., :, None] * ly[..., None, :]).reshape(t.shape[:-1] + (9,))


def _iterate(center, step, sqp, scurv, tol, max_iter):
    # sqp (R, 9, 2), scurv (R, 9, 2, 2): stencil sums of R samples; iterate each
    r = sqp.shape[0]
    s = np.repeat(center[None, :], r, axis=0)
    done = np.zeros(r, dtype=bool)
    n_iter = np.zeros(r, dtype=np.int64)
    for _ in range(max_iter):
        act = ~done
        if not act.any():
            break
        w = biquadratic_weights((s[act] - center) / step)
        qp = np.einsum("rk,rkd->rd", w, sqp[act])
        curv = np.einsum("rk,rkde->rde", w, scurv[act])
        ds = _solve(qp, curv)
        s[act] = s[act] + ds
        n_iter[act] += 1
        small = ~np.all(np.isfinite(ds), axis=1) | (np.hypot(ds[:, 0], ds[:, 1]) < tol)
        idx = np.flatnonzero(act)
        done[idx[small]] = True
    return s, n_iter, done


def estimate_iterate(blocks: BlockSums, step: float, tol: float = 1e-10, max_iter: int = 20,
                     max_groups: int = 1000) -> dict:
    """BA14 shear iterated to its fixed point on the stencil interpolant, with jackknife.

    Parameters
    ----------
    blocks : BlockSums
        Sums whose points 1..9 are the stencil of spacing ``step``.
    step : float
        Stencil spacing ``h`` (``estimate.stencil_step``).
    tol, max_iter :
        Stop when a step is shorter than ``tol``, or after ``max_iter`` steps.
    max_groups : int
        Jackknife groups at most; every subsample is iterated on its own.

    Returns
    -------
    dict
        As :func:`estimate_at_point`, with ``expand`` the final expansion point (the fixed
        point), ``n_iter`` the steps taken, ``converged``, and ``extrapolated`` (the fixed
        point lies more than 1.5 steps from the centre in a component).
    """
    center = blocks.points[CENTER_INDEX]
    if not np.allclose(blocks.points[1:], expansion_points(center, step)[1:], atol=1e-15,
                       rtol=0.0):
        raise PqrshearValueError("the partial sums' stencil does not match stencil_step",
                                 value=step)
    gqp, gcurv = _grouped(blocks, max_groups)
    gqp, gcurv = gqp[:, 1:], gcurv[:, 1:]
    tqp, tcurv = gqp.sum(axis=0), gcurv.sum(axis=0)
    n_used = int(blocks.n_used[:, CENTER_INDEX].sum())
    if n_used == 0:
        raise PqrshearValueError("no usable objects on the stencil", value=CENTER_INDEX)
    allqp = np.concatenate([tqp[None], tqp[None] - gqp])
    allcurv = np.concatenate([tcurv[None], tcurv[None] - gcurv])
    s, n_iter, done = _iterate(center, float(step), allqp, allcurv, tol, max_iter)
    shear = s[0]
    cov, k = _jackknife(s[1:])
    t = np.abs((shear - center) / step)
    w = biquadratic_weights((shear - center) / step)
    curv_at = np.einsum("k,kde->de", w, tcurv)
    return {"shear": shear, "cov": cov, "cov_formal": _inv(curv_at), "expand": shear.copy(),
            "n_groups": k, "n_used": n_used, "n_iter": int(n_iter[0]),
            "converged": bool(done[0] and np.all(np.isfinite(shear))),
            "extrapolated": bool(np.any(t > 1.5)) if np.all(np.isfinite(t)) else True,
            "replicates_converged": int(done[1:].sum())}

