"""Additive BA14 sums: the keep rule, blocks of pairs, and sums at one or many expansion points.

    C^-1  = sum_i (Q_i Q_i^T / P_i^2 - R_i / P_i)
    shear = s0 + C sum_i Q_i / P_i

Everything an estimate needs is two additive sums, so partial results from separate tasks,
chunks or catalogs combine by addition.  Which objects enter is decided once, here
(:func:`keep_mask`): an object with unusable terms (``P <= 0``, non-finite) or rejected
for its inputs cannot enter, and with group ids (ring pairs) its whole group is dropped,
so that ring pairs stay complete.

* :class:`PQRSums`: the sums at one expansion shear (the public API's ensemble);
* :class:`BlockSums`: the sums at every expansion point of :mod:`.stencil`, per block of
  consecutive groups, the unit of the jackknife (campaign partial sums, catalogs).

Why blocks, not pairs or tasks: per-pair sums (60 floats per pair) would make the
partial-sum files as large as the catalogs; per-task sums give too few groups for small
campaigns.  Blocks of pairs are exchangeable units, so the delete-a-group jackknife is
valid; with ``G`` groups the error on the error is about ``1/sqrt(2(G-1))``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import PqrshearValueError
from ._kernels import block_sum_rows
from .linalg import inv2, solve2
from .pergalaxy import GalaxyPQR, _as_expand
from .points import ZERO_INDEX

__all__ = ["keep_mask", "group_starts", "block_of", "block_sum", "PQRSums", "BlockSums",
           "ensemble_sums"]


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
        cov = inv2(self.sum_curv)
        if not np.all(np.isfinite(cov)):
            raise PqrshearValueError(
                "sum of QQ^T/P^2 - R/P is singular", value=self.sum_curv.tolist()
            )
        return self.expand + solve2(self.sum_curv, self.sum_qp), cov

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


def group_starts(n_units: int, n_groups: int) -> np.ndarray:
    """Start indices merging ``n_units`` consecutive units into at most ``n_groups`` groups.

    The groups are as equal as possible (sizes differ by at most one); every group is
    non-empty.
    """
    g = max(1, min(int(n_units), int(n_groups)))
    return np.unique(np.linspace(0, n_units, g + 1).astype(np.int64)[:-1])


def block_of(rank, n_ranks: int, n_blocks: int) -> np.ndarray:
    """Block ``rank * n_blocks // n_ranks`` of each group rank ``0 .. n_ranks - 1``."""
    return np.asarray(rank, dtype=np.int64) * int(n_blocks) // max(int(n_ranks), 1)


def block_sum(values, block, n_blocks: int) -> np.ndarray:
    """``out[b] = sum of values[i]`` over the rows with ``block[i] == b``, shape
    ``(n_blocks,) + values.shape[1:]``.

    Rows are added in order, from zero, as ``np.add.at`` adds them (so the sums are the
    same to the bit), by a compiled loop (:func:`._kernels.block_sum_rows`).
    """
    values = np.asarray(values, dtype=np.float64)
    block = np.ascontiguousarray(block, dtype=np.int64)
    nb = int(n_blocks)
    flat = np.ascontiguousarray(values.reshape(values.shape[0], -1))
    out = np.zeros((nb, flat.shape[1]))
    if block.size:
        if block.min() < 0 or block.max() >= nb:
            raise PqrshearValueError(f"block indices must be in 0..{nb - 1}", value=nb)
        block_sum_rows(flat, block, out)
    return out.reshape((nb,) + values.shape[1:])


@dataclass
class BlockSums:
    """BA14 partial sums per block of groups (ring pairs), at every expansion point.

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
        without samples), groups in each block.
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
        """Sum per-object terms into blocks of consecutive groups.

        An object enters at point 0 when it is not rejected and usable there, and on the
        stencil (points 1..9) when usable at all nine points, so that the nine sums
        describe one ensemble; its whole group is dropped otherwise (:func:`keep_mask`).

        Parameters
        ----------
        points : array_like, shape (E, 2)
        qp : array_like, shape (n, E, 2)
        curv : array_like, shape (n, E, 2, 2)
        usable : array_like of bool, shape (n, E)
        flags : array_like of int, shape (n,)
            Fit flags (counted in ``n_flagged``).
        pair_index : array_like of int, shape (n,)
            Group rank of each object, ``0 .. n_groups-1`` (groups are consecutive).
        n_blocks : int
            Requested number of blocks (at most the number of groups).
        rejected : array_like of bool, shape (n,), optional
            Objects that drop their group at every point; default ``flags != 0``.
        """
        pair = np.asarray(pair_index, dtype=np.int64)
        n_pairs = int(pair.max()) + 1 if pair.size else 0
        nb = max(1, min(int(n_blocks), n_pairs))
        return cls.accumulate(points, qp, curv, usable, flags, pair,
                              block_of(pair, n_pairs, nb), nb, rejected)

    @classmethod
    def accumulate(cls, points, qp, curv, usable, flags, pair_index, block, n_blocks,
                   rejected=None) -> BlockSums:
        """Sum per-object terms into given blocks: the core of :meth:`from_terms`.

        Parts of one ensemble cut at group boundaries (chunks of a catalog, catalogs) sum
        with ``+`` to the sums of the whole when every part is given the blocks the whole
        would give its objects.

        Parameters
        ----------
        points, qp, curv, usable, flags, rejected :
            As :meth:`from_terms`.
        pair_index : array_like of int, shape (n,)
            Group of each object (any integer key; a group is kept or dropped whole).
        block : array_like of int, shape (n,)
            Block of each object, ``0 .. n_blocks-1`` (a group lies in one block).
        n_blocks : int
        """
        points = np.asarray(points, dtype=np.float64)
        qp = np.asarray(qp, dtype=np.float64)
        curv = np.asarray(curv, dtype=np.float64)
        usable = np.asarray(usable, dtype=bool)
        flags = np.asarray(flags)
        pair = np.asarray(pair_index, dtype=np.int64)
        block = np.asarray(block, dtype=np.int64)
        n, e = usable.shape
        if qp.shape != (n, e, 2) or curv.shape != (n, e, 2, 2) or points.shape != (e, 2):
            raise PqrshearValueError("inconsistent term shapes", value=(qp.shape, curv.shape))
        nb = int(n_blocks)
        ok_fit = ~(flags != 0 if rejected is None else np.asarray(rejected, dtype=bool))
        out_qp = np.zeros((nb, e, 2))
        out_curv = np.zeros((nb, e, 2, 2))
        n_used = np.zeros((nb, e), dtype=np.int64)
        n_unusable = np.zeros((nb, e), dtype=np.int64)
        # the stencil points share one kept set, so that the fit sees one ensemble
        on_stencil = np.all(usable[:, 1:], axis=1) if e > 1 else usable[:, 0]
        for ks, ok in ((slice(ZERO_INDEX, ZERO_INDEX + 1), usable[:, ZERO_INDEX]),
                       (slice(1, e), on_stencil)):
            if ks.start >= ks.stop:
                continue
            keep = keep_mask(ok_fit & ok, pair)
            kb = block[keep]
            out_qp[:, ks] = block_sum(qp[keep, ks], kb, nb)
            out_curv[:, ks] = block_sum(curv[keep, ks], kb, nb)
            n_used[:, ks] = np.bincount(kb, minlength=nb)[:, None]
            n_unusable[:, ks] = np.bincount(block[ok_fit & ~ok], minlength=nb)[:, None]
        first = np.ones(n, dtype=bool)
        if n:  # one count per group (a group lies in one block)
            order = np.argsort(pair, kind="stable")
            first[order[1:]] = pair[order[1:]] != pair[order[:-1]]
        return cls(
            points, out_qp, out_curv, n_used, n_unusable,
            np.bincount(block, minlength=nb), np.bincount(block[flags != 0], minlength=nb),
            np.bincount(block[~ok_fit], minlength=nb),
            np.bincount(block[first], minlength=nb),
        )

    def __add__(self, other):
        """Sums of two parts of one ensemble in the same blocks (see :meth:`accumulate`)."""
        if not isinstance(other, BlockSums):
            return NotImplemented
        if not np.array_equal(self.points, other.points) or self.n_blocks != other.n_blocks:
            raise PqrshearValueError("cannot add partial sums at different expansion points "
                                     "or in different blocks",
                                     value=(self.n_blocks, other.n_blocks))
        return BlockSums(self.points, *(getattr(self, a) + getattr(other, a) for a in (
            "sum_qp", "sum_curv", "n_used", "n_unusable", "n_objects", "n_flagged",
            "n_rejected", "n_pairs")))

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

    def grouped(self, max_groups: int):
        """The block sums merged into at most ``max_groups`` jackknife groups, in order:
        ``sum_qp`` (G, E, 2) and ``sum_curv`` (G, E, 2, 2)."""
        starts = group_starts(self.n_blocks, max_groups)
        return (np.add.reduceat(self.sum_qp, starts, axis=0),
                np.add.reduceat(self.sum_curv, starts, axis=0))

    def merged(self, max_groups: int) -> BlockSums:
        """The blocks merged into at most ``max_groups`` jackknife groups, every field
        summed over each group as :meth:`grouped` sums ``sum_qp`` and ``sum_curv`` (the
        same floats, to the bit): estimates from the merged sums with ``max_groups``
        equal those from these."""
        starts = group_starts(self.n_blocks, max_groups)
        return BlockSums(self.points, *(np.add.reduceat(getattr(self, a), starts, axis=0)
                                        for a in ("sum_qp", "sum_curv", "n_used",
                                                  "n_unusable", "n_objects", "n_flagged",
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
        """Inverse of :meth:`to_dict`; PqrshearValueError naming what is wrong."""
        try:
            pts = np.asarray(d["points"], dtype=np.float64).reshape(-1, 2)
            e = pts.shape[0]
            out = cls(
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
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise PqrshearValueError(f"not a BlockSums dict: {exc}", value=None) from None
        b = out.sum_qp.shape[0]
        if not (out.sum_curv.shape[0] == b == out.n_used.shape[0] == out.n_objects.size
                == out.n_pairs.size):
            raise PqrshearValueError("not a BlockSums dict: its arrays have different "
                                     "numbers of blocks", value=None)
        return out
