"""Iterating the BA14 expansion point: Newton's method for ``max_s L(s) = sum_i ln P_i(s)``.

The BA14 iteration ``s <- s + C(s) sum_i Q_i(s)/P_i(s)``, ``C^-1 = sum_i (QQ^T/P^2 - R/P)``,
is Newton's method for the maximum of ``L(s)``: ``Q/P`` is the gradient of ``ln P_i`` and
``QQ^T/P^2 - R/P`` minus its Hessian.  :func:`newton` is the one loop, vectorised over
replicates; what differs is where the gradient and Hessian come from:

* :func:`iterate_shear`: recomputed exactly from the samples at every step (the callable
  ``pqr_at``); the exact answer, for code that holds the samples;
* :func:`pqrshear.estimate.stencil.stencil_fixed_point`: a polynomial fitted to the terms
  stored at the nine points of a stencil (catalogs and campaign partial sums keep no
  samples); equal to the exact answer to < 1e-7 within four stencil steps.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..errors import PqrshearValueError, ShapeRangeError
from .linalg import solve2
from .pergalaxy import GalaxyPQR, _as_expand
from .sums import PQRSums

__all__ = ["newton", "IterationResult", "iterate_shear"]


def newton(grad_hess: Callable, start, tol: float, max_iter: int, max_step: float | None = None):
    """Newton's method for the stationary points of several functions at once.

    Parameters
    ----------
    grad_hess : callable
        ``grad_hess(x, active)`` with ``x`` (k, 2) the current points of the ``active``
        rows (a boolean mask over all rows) returns the gradient (k, 2) and Hessian
        (k, 2, 2) there.
    start : array_like, shape (R, 2)
        Starting points.
    tol : float
        A row stops when its step is shorter than ``tol``.
    max_iter : int
        Steps at most.
    max_step : float, optional
        Steps are shortened to at most this length.

    Returns
    -------
    x : ndarray, shape (R, 2)
        Last points (NaN for a row whose Hessian became singular).
    n_iter : ndarray of int, shape (R,)
    converged : ndarray of bool, shape (R,)
    """
    x = np.array(start, dtype=np.float64, ndmin=2)
    r = x.shape[0]
    n_iter = np.zeros(r, dtype=np.int64)
    done = np.zeros(r, dtype=bool)
    conv = np.zeros(r, dtype=bool)
    for _ in range(max_iter):
        act = ~done
        if not act.any():
            break
        g, h = grad_hess(x[act], act)
        dx = -solve2(h, g)
        norm = np.hypot(dx[:, 0], dx[:, 1])
        bad = ~np.isfinite(norm)
        if max_step is not None:
            with np.errstate(invalid="ignore", divide="ignore"):
                scale = np.where(norm > max_step, max_step / np.where(norm > 0, norm, 1.0), 1.0)
            dx = dx * scale[:, None]
        idx = np.flatnonzero(act)
        x[idx] = np.where(bad[:, None], np.nan, x[idx] + np.where(bad[:, None], 0.0, dx))
        n_iter[idx] += 1
        small = ~bad & (norm < tol)
        conv[idx[small]] = True
        done[idx[small | bad]] = True
    return x, n_iter, conv


@dataclass(frozen=True)
class IterationResult:
    """Outcome of :func:`iterate_shear`.

    Attributes
    ----------
    shear, cov : ndarray
        The last estimate and its formal covariance.
    n_iter : int
        Number of expansion points evaluated (calls of ``pqr_at``).
    converged : bool
        The last step moved less than ``tol``.
    history : ndarray, shape (n_iter + 1, 2)
        Expansion points, starting with ``start`` and ending with ``shear``.
    sums : PQRSums
        Sums at the last expansion point.
    message : str
        Why the iteration stopped.
    """

    shear: np.ndarray
    cov: np.ndarray
    n_iter: int
    converged: bool
    history: np.ndarray
    sums: PQRSums
    message: str


def _as_sums(obj, expand, pair_ids) -> PQRSums:
    if isinstance(obj, PQRSums):
        return obj
    if isinstance(obj, GalaxyPQR):
        return PQRSums.from_galaxies(obj, pair_ids)
    if isinstance(obj, tuple) and len(obj) == 3:
        return PQRSums.from_galaxies(GalaxyPQR.from_pqr(*obj, expand), pair_ids)
    raise PqrshearValueError(
        "expected PQRSums, GalaxyPQR or a (P, Q, R) tuple; got " f"{type(obj).__name__}", obj
    )


def iterate_shear(
    pqr_at: Callable,
    start=(0.0, 0.0),
    tol: float = 1e-6,
    max_iter: int = 10,
    pair_ids=None,
) -> IterationResult:
    """Iterate the expansion shear, ``s0 <- s0 + C sum Q/P``, to a fixed point, exactly.

    Parameters
    ----------
    pqr_at : callable
        ``pqr_at(s0)`` with ``s0`` an ndarray (2,) returns the galaxies' terms at ``s0``: a
        :class:`GalaxyPQR`, a :class:`PQRSums` or a tuple ``(P, Q, R)`` (recomputed from
        the samples, so the expansion is exact at every step).
    start : (float, float)
        First expansion shear.
    tol : float
        Stop when the estimate moves by less than ``tol`` (Euclidean) in one step.  The
        convergence is quadratic (each error is about a quarter of the previous one
        squared, noiseless ring at 0.08: steps 8.1e-2, 9.6e-4, 2.2e-7), so the returned
        estimate, computed at the last expansion point, is good to about ``tol^2``.
    max_iter : int
        Maximum number of calls of ``pqr_at``.
    pair_ids : array_like, optional
        Passed on when ``pqr_at`` returns galaxies rather than sums.

    Returns
    -------
    IterationResult
        ``converged`` is False when ``max_iter`` is reached or the estimate leaves the
        unit disk (then ``shear`` is the last estimate inside it).
    """
    if not callable(pqr_at):
        raise PqrshearValueError("pqr_at must be callable", value=pqr_at)
    if not (isinstance(tol, (int, float)) and math.isfinite(tol) and tol > 0):
        raise PqrshearValueError(f"tol must be finite and > 0; got {tol!r}", value=tol)
    if isinstance(max_iter, bool) or not isinstance(max_iter, int) or max_iter < 1:
        raise PqrshearValueError(f"max_iter must be an integer >= 1; got {max_iter!r}", max_iter)
    s0 = _as_expand(start)
    if not math.hypot(*s0) < 1.0:
        raise ShapeRangeError(f"the starting shear must have |s| < 1; got {s0.tolist()}",
                              value=s0.tolist())
    history = [s0.copy()]
    state = {}

    def grad_hess(x, _active):
        s = x[0]
        if not (np.all(np.isfinite(s)) and math.hypot(*s) < 1.0):
            raise _LeftDisk(s)
        sums = _as_sums(pqr_at(s.copy()), s, pair_ids)
        if not np.allclose(sums.expand, s, rtol=0.0, atol=1e-15):
            raise PqrshearValueError(
                f"pqr_at({s.tolist()}) returned terms expanded about {sums.expand.tolist()}",
                value=sums.expand.tolist(),
            )
        shear, cov = sums.shear()  # raises for unusable sums
        state.update(s=s.copy(), sums=sums, shear=shear, cov=cov)
        history.append(shear)
        return sums.sum_qp[None], -sums.sum_curv[None]

    try:
        _, n_iter, conv = newton(grad_hess, s0[None], tol, max_iter)
    except _LeftDisk:
        return IterationResult(state["s"], state["cov"], len(history) - 1, False,
                               np.array(history[:-1]), state["sums"],
                               f"estimate {history[-1].tolist()} left the unit disk")
    step = math.hypot(*(state["shear"] - state["s"]))
    if conv[0]:
        return IterationResult(state["shear"], state["cov"], int(n_iter[0]), True,
                               np.array(history), state["sums"], f"moved {step:.3g} < tol")
    return IterationResult(
        state["shear"], state["cov"], max_iter, False, np.array(history), state["sums"],
        f"not converged after {max_iter} iterations (last step {step:.3g})",
    )


class _LeftDisk(Exception):
    """The next expansion point lies outside the unit disk."""
