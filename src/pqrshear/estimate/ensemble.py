"""The BA14 ensemble shear from per-galaxy terms: additive sums, estimate, iteration.

    C^-1  = sum_i (Q_i Q_i^T / P_i^2 - R_i / P_i)
    shear = s0 + C sum_i Q_i / P_i

Everything the estimate needs is two additive sums, so partial results from separate
tasks combine by addition (:class:`PQRSums`).  Galaxies with ``P_i <= 0`` (or non-finite
terms) cannot enter; with ``pair_ids`` every galaxy sharing an id with a dropped one is
dropped too, so ring pairs stay complete.  The formal covariance ``C`` ignores the ring
cancellation: for errors in ring tests use :mod:`.resample`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..errors import PqrshearValueError
from .pergalaxy import GalaxyPQR, _as_expand

__all__ = [
    "PQRSums",
    "IterationResult",
    "keep_mask",
    "ensemble_sums",
    "shear_from_pqr",
    "iterate_shear",
]


def keep_mask(usable, pair_ids=None):
    """Galaxies that enter the sums: usable ones whose whole pair (group) is usable.

    Parameters
    ----------
    usable : array_like of bool, shape (n,)
    pair_ids : array_like of int, shape (n,), optional
        Galaxies with the same id (a ring pair) are kept or dropped together.

    Returns
    -------
    ndarray of bool, shape (n,)
    """
    usable = np.asarray(usable, dtype=bool)
    if pair_ids is None:
        return usable.copy()
    ids = np.asarray(pair_ids)
    if ids.shape != usable.shape:
        raise PqrshearValueError(
            f"pair_ids must have shape {usable.shape}; got {ids.shape}", value=ids.shape
        )
    if ids.size == 0:
        return usable.copy()
    _, inverse = np.unique(ids, return_inverse=True)
    inverse = inverse.ravel()
    bad_group = np.bincount(inverse, weights=~usable, minlength=inverse.max() + 1) > 0
    return usable & ~bad_group[inverse]


@dataclass
class PQRSums:
    """Additive BA14 sums at one expansion shear.

    Attributes
    ----------
    sum_qp : ndarray, shape (2,)
        ``sum_i Q_i / P_i``.
    sum_curv : ndarray, shape (2, 2)
        ``sum_i (Q_i Q_i^T / P_i^2 - R_i / P_i)``, the inverse covariance.
    n_used, n_dropped : int
        Galaxies that entered, and those dropped (``P <= 0``, non-finite, or pair dropped).
    expand : ndarray, shape (2,)
        The expansion shear; only sums with equal ``expand`` add.
    """

    sum_qp: np.ndarray = field(default_factory=lambda: np.zeros(2))
    sum_curv: np.ndarray = field(default_factory=lambda: np.zeros((2, 2)))
    n_used: int = 0
    n_dropped: int = 0
    expand: np.ndarray = field(default_factory=lambda: np.zeros(2))

    def __post_init__(self):
        self.sum_qp = np.array(self.sum_qp, dtype=np.float64).reshape(2)
        self.sum_curv = np.array(self.sum_curv, dtype=np.float64).reshape(2, 2)
        self.expand = _as_expand(self.expand)
        self.n_used = int(self.n_used)
        self.n_dropped = int(self.n_dropped)

    @classmethod
    def from_terms(cls, qp, curv, usable, expand=(0.0, 0.0), pair_ids=None) -> PQRSums:
        """Sum per-galaxy terms ``qp (n, 2)``, ``curv (n, 2, 2)`` over the kept galaxies."""
        qp = np.asarray(qp, dtype=np.float64)
        curv = np.asarray(curv, dtype=np.float64)
        usable = np.asarray(usable, dtype=bool)
        n = usable.shape[0] if usable.ndim == 1 else -1
        if usable.ndim != 1 or qp.shape != (n, 2) or curv.shape != (n, 2, 2):
            raise PqrshearValueError(
                f"need qp (n, 2), curv (n, 2, 2), usable (n,); got {qp.shape}, "
                f"{curv.shape}, {usable.shape}",
                value=(qp.shape, curv.shape, usable.shape),
            )
        keep = keep_mask(usable, pair_ids)
        n_used = int(keep.sum())
        return cls(
            qp[keep].sum(axis=0), curv[keep].sum(axis=0), n_used, n - n_used, expand
        )

    @classmethod
    def from_galaxies(cls, galaxies: GalaxyPQR, pair_ids=None) -> PQRSums:
        """Sum the (possibly bias-corrected) terms of a :class:`GalaxyPQR`."""
        return cls.from_terms(
            galaxies.qp, galaxies.curv, galaxies.usable, galaxies.expand, pair_ids
        )

    def _check_compatible(self, other):
        if not isinstance(other, PQRSums):
            return False
        if not np.array_equal(self.expand, other.expand):
            raise PqrshearValueError(
                f"cannot combine sums at different expansion shears {self.expand.tolist()} "
                f"and {other.expand.tolist()}",
                value=(self.expand.tolist(), other.expand.tolist()),
            )
        return True

    def __add__(self, other):
        if not self._check_compatible(other):
            return NotImplemented
        return PQRSums(
            self.sum_qp + other.sum_qp,
            self.sum_curv + other.sum_curv,
            self.n_used + other.n_used,
            self.n_dropped + other.n_dropped,
            self.expand,
        )

    def __radd__(self, other):
        # lets sum(list_of_sums) start from 0
        if isinstance(other, int) and other == 0:
            return self
        return NotImplemented

    def __sub__(self, other):
        """Remove a subset's sums (delete-a-group resampling)."""
        if not self._check_compatible(other):
            return NotImplemented
        return PQRSums(
            self.sum_qp - other.sum_qp,
            self.sum_curv - other.sum_curv,
            self.n_used - other.n_used,
            self.n_dropped - other.n_dropped,
            self.expand,
        )

    def shear(self):
        """The estimate ``s0 + C sum Q/P`` and its formal covariance ``C``.

        Returns
        -------
        shear : ndarray, shape (2,)
        cov : ndarray, shape (2, 2)

        Raises
        ------
        PqrshearValueError
            No galaxy was used, or ``sum_curv`` is singular or not finite.
        """
        if self.n_used <= 0:
            raise PqrshearValueError("no usable galaxies in the sums", value=self.n_dropped)
        if not np.all(np.isfinite(self.sum_curv)) or not np.all(np.isfinite(self.sum_qp)):
            raise PqrshearValueError("the sums are not finite", value=self.to_dict())
        try:
            cov = np.linalg.inv(self.sum_curv)
        except np.linalg.LinAlgError:
            raise PqrshearValueError(
                "sum of QQ^T/P^2 - R/P is singular", value=self.sum_curv.tolist()
            ) from None
        return self.expand + cov @ self.sum_qp, cov

    def to_dict(self) -> dict:
        """Plain-Python form for JSON (floats round-trip exactly)."""
        return {
            "sum_qp": self.sum_qp.tolist(),
            "sum_curv": self.sum_curv.tolist(),
            "n_used": self.n_used,
            "n_dropped": self.n_dropped,
            "expand": self.expand.tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict) -> PQRSums:
        """Inverse of :meth:`to_dict`."""
        try:
            return cls(d["sum_qp"], d["sum_curv"], d["n_used"], d["n_dropped"], d["expand"])
        except (KeyError, TypeError, ValueError) as exc:
            raise PqrshearValueError(f"not a PQRSums dict: {exc}", value=d) from None


def _as_sums(obj, expand, pair_ids) -> PQRSums:
    if isinstance(obj, PQRSums):
        return obj
    if isinstance(obj, GalaxyPQR):
        return PQRSums.from_galaxies(obj, pair_ids)
    if isinstance(obj, tuple) and len(obj) == 3:
        return ensemble_sums(*obj, expand=expand, pair_ids=pair_ids)
    raise PqrshearValueError(
        "expected PQRSums, GalaxyPQR or a (P, Q, R) tuple; got " f"{type(obj).__name__}", obj
    )


def ensemble_sums(P, Q, R, expand=(0.0, 0.0), pair_ids=None) -> PQRSums:
    """The additive sums of per-galaxy ``P (n,), Q (n, 2), R (n, 2, 2)``.

    Parameters
    ----------
    P, Q, R : array_like
        Per-galaxy averages at the expansion shear ``expand``.
    expand : (float, float)
        Expansion shear ``s0``.
    pair_ids : array_like of int, shape (n,), optional
        Ring-pair (or any group) ids: a group with an unusable member is dropped whole.

    Returns
    -------
    PQRSums
    """
    return PQRSums.from_galaxies(GalaxyPQR.from_pqr(P, Q, R, expand), pair_ids)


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


def iterate_shear(
    pqr_at: Callable,
    start=(0.0, 0.0),
    tol: float = 1e-6,
    max_iter: int = 10,
    pair_ids=None,
) -> IterationResult:
    """Iterate the expansion shear, ``s0 <- s0 + C sum Q/P``, to a fixed point.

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
    history = [s0.copy()]
    for it in range(1, max_iter + 1):
        sums = _as_sums(pqr_at(s0.copy()), s0, pair_ids)
        if not np.allclose(sums.expand, s0, rtol=0.0, atol=1e-15):
            raise PqrshearValueError(
                f"pqr_at({s0.tolist()}) returned terms expanded about {sums.expand.tolist()}",
                value=sums.expand.tolist(),
            )
        shear, cov = sums.shear()
        if not (np.all(np.isfinite(shear)) and math.hypot(*shear) < 1.0):
            return IterationResult(
                s0, cov, it, False, np.array(history), sums,
                f"estimate {shear.tolist()} left the unit disk",
            )
        history.append(shear)
        step = math.hypot(*(shear - s0))
        if step < tol:
            return IterationResult(
                shear, cov, it, True, np.array(history), sums, f"moved {step:.3g} < tol"
            )
        s0 = shear
    return IterationResult(
        shear, cov, max_iter, False, np.array(history), sums,
        f"not converged after {max_iter} iterations (last step {step:.3g})",
    )
