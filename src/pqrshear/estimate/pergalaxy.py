"""Per-galaxy P_i, Q_i, R_i: averages of the prior's P, Q, R over likelihood samples.

Each galaxy's samples explore its likelihood times the non-shape priors, *without* the
shape prior; then ``P_i = <P(g | s0)>``, ``Q_i = <Q>``, ``R_i = <R>`` over the samples
(weighted means for importance samples).  The ensemble needs the ratios

    qp_i   = Q_i / P_i                                   (2,)
    curv_i = Q_i Q_i^T / P_i^2 - R_i / P_i               (2, 2)

and a ratio of sample means is biased at O(1 / n_samples).  With
``correction="jackknife"`` each galaxy's samples are cut into ``n_groups`` contiguous
blocks and ``qp_i``, ``curv_i`` are replaced by their delete-a-group jackknife
estimates ``K t - (K - 1) mean_k t_(k)``, which removes the O(1/n) term.  The ensemble
sums (:mod:`.ensemble`) always use ``qp`` and ``curv`` from :class:`GalaxyPQR`, so they
pick up the correction.  Blocks must be longer than the sample autocorrelation length
(order MCMC samples by step within each walker, or use independent samples).

Measured bias (``PYTHONPATH=src python benchmarks/bench_sample_bias.py --pairs 30000``,
70 s on 2 cores; shape-only toy: 30,000 ring pairs from the BA prior, shear (0.08, 0),
each galaxy observed with additive Gaussian noise of width 0.3 in g and its likelihood
the Gaussian of width 0.3 around the observed shape; expansion about the true shear).
Bias of m against the number of samples, on common data (see the benchmark), with
jackknife errors over ring pairs::

    n_samples   plain                  jackknife (10 groups)    n * plain
       50       (-1.69 +- 0.08)e-2     (-2.5 +- 0.6)e-3         -0.85
      200       (-5.09 +- 0.39)e-3     (-6.7 +- 3.1)e-4         -1.02
     1000       (-1.15 +- 0.13)e-3     (-0.4 +- 1.0)e-4         -1.15

The plain bias approaches -1.2 / n; the jackknife removes 85-90 % of it at 50 and 200
samples and leaves nothing measurable at 1000.  Delete-one (50 groups at 50 samples)
does no better: -2.7e-3.  At 50 samples the jackknife makes 0.07 % of the galaxies
unusable (all of a galaxy's few samples with ``|g| < 1`` fall in one block, so leaving
it out gives ``P = 0``), against 0.01 % without it; none at 1000 samples.

``correction="delta"`` subtracts the same first-order bias estimated from the samples by
the delta method (``_delta_terms``), for independent samples.  In the same benchmark
(``--pairs 20000``, its third column) it leaves (-6.1 +- 1.0)e-3 at 50 samples,
(-1.3 +- 0.5)e-3 at 200 and (-0.2 +- 0.2)e-3 at 1000, against (-3.1 +- 0.8)e-3,
(-0.7 +- 0.4)e-3 and (-0.1 +- 0.2)e-3 for the jackknife: about twice the jackknife's rest
at 50 and 200 samples (it misses the higher orders the jackknife carries); at 1000
neither rest is resolved.  Its own noise is much smaller: on the importance samples of dev
galaxies at S/N 10 (README, "The per-galaxy ratio-bias corrections") sigma_m^2 is 1.14
times the plain estimate's, against 1.87 with the jackknife.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import PqrshearValueError
from ..priors.full import FullPrior
from ..priors.shape import ShapePrior

__all__ = ["GalaxyPQR", "galaxy_pqr", "pqr_terms", "terms_at_points"]

CORRECTIONS = (None, "jackknife", "delta")


@dataclass(frozen=True)
class GalaxyPQR:
    """Per-galaxy BA14 terms at one expansion shear.

    Attributes
    ----------
    P : ndarray, shape (n,)
        Sample means of ``P(g | s0)`` (un-normalised prior).
    Q : ndarray, shape (n, 2)
    R : ndarray, shape (n, 2, 2)
    qp : ndarray, shape (n, 2)
        ``Q / P`` (bias-corrected if ``correction`` is set); NaN where not ``usable``.
    curv : ndarray, shape (n, 2, 2)
        ``Q Q^T / P^2 - R / P`` (bias-corrected if ``correction`` is set); NaN where not
        ``usable``.
    usable : ndarray of bool, shape (n,)
        ``P > 0`` and the terms are finite (with the jackknife: also in every
        subsample; with the delta method: also after the correction).  Unusable
        galaxies are dropped by the ensemble, and counted.
    expand : ndarray, shape (2,)
        The expansion shear ``s0``.
    correction : str or None
        ``None``, ``"jackknife"`` or ``"delta"``.
    """

    P: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    qp: np.ndarray
    curv: np.ndarray
    usable: np.ndarray
    expand: np.ndarray
    correction: str | None = None

    def __len__(self) -> int:
        return self.P.shape[0]

    @classmethod
    def from_pqr(cls, P, Q, R, expand=(0.0, 0.0)) -> GalaxyPQR:
        """Wrap per-galaxy ``P (n,), Q (n, 2), R (n, 2, 2)`` without correction."""
        P, Q, R = _check_pqr(P, Q, R)
        qp, curv, usable = pqr_terms(P, Q, R)
        return cls(P, Q, R, qp, curv, usable, _as_expand(expand), None)


def _as_expand(expand):
    e = np.asarray(expand, dtype=np.float64)
    if e.shape != (2,) or not np.all(np.isfinite(e)):
        raise PqrshearValueError(f"expand must be a finite pair (s1, s2); got {expand!r}", expand)
    return e


def _check_pqr(P, Q, R):
    P = np.asarray(P, dtype=np.float64)
    Q = np.asarray(Q, dtype=np.float64)
    R = np.asarray(R, dtype=np.float64)
    n = P.shape[0] if P.ndim == 1 else -1
    if P.ndim != 1 or Q.shape != (n, 2) or R.shape != (n, 2, 2):
        raise PqrshearValueError(
            f"need P (n,), Q (n, 2), R (n, 2, 2); got {P.shape}, {Q.shape}, {R.shape}",
            value=(P.shape, Q.shape, R.shape),
        )
    return P, Q, R


def pqr_terms(P, Q, R):
    """The ensemble terms of each galaxy from its P, Q, R.

    Parameters
    ----------
    P : array_like, shape (n,)
    Q : array_like, shape (n, 2)
    R : array_like, shape (n, 2, 2)

    Returns
    -------
    qp : ndarray, shape (n, 2)
        ``Q / P``, NaN where not usable.
    curv : ndarray, shape (n, 2, 2)
        ``Q Q^T / P^2 - R / P``, NaN where not usable.
    usable : ndarray of bool, shape (n,)
        ``P > 0`` and every term finite.
    """
    P, Q, R = _check_pqr(P, Q, R)
    return _terms(P, Q, R)


def _terms(P, Q, R):
    # works for any leading axes: P (..., ), Q (..., 2), R (..., 2, 2)
    pos = P > 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(pos, 1.0 / np.where(pos, P, 1.0), np.nan)
        qp = Q * inv[..., None]
        curv = qp[..., :, None] * qp[..., None, :] - R * inv[..., None, None]
    usable = pos & np.all(np.isfinite(qp), axis=-1) & np.all(np.isfinite(curv), axis=(-2, -1))
    qp = np.where(usable[..., None], qp, np.nan)
    curv = np.where(usable[..., None, None], curv, np.nan)
    return qp, curv, usable


def galaxy_pqr(
    prior: ShapePrior | FullPrior,
    g1,
    g2,
    weights=None,
    expand=(0.0, 0.0),
    correction: str | None = None,
    n_groups: int = 10,
    T=None,
) -> GalaxyPQR:
    """Average the prior's P, Q, R over each galaxy's likelihood samples.

    Parameters
    ----------
    prior : ShapePrior or FullPrior
        The shape prior (e.g. :class:`~pqrshear.priors.BAPrior`), or the full prior of
        shape and size (:class:`~pqrshear.priors.FullPrior`, which needs ``T``).
    g1, g2 : array_like, shape (n_gal, n_samples)
        Shape samples of each galaxy (a 1-D array is one galaxy).  Samples with
        ``|g| >= 1`` have zero prior density and contribute zeros.
    weights : array_like, shape (n_gal, n_samples), optional
        Non-negative importance weights; each galaxy needs a positive total.
    expand : (float, float)
        The expansion shear ``s0``.
    correction : {None, "jackknife", "delta"}
        Finite-sample bias correction of ``Q/P`` and ``QQ^T/P^2 - R/P`` (module notes):
        ``"jackknife"`` by deleting groups of samples; ``"delta"`` by the first-order
        (delta-method) bias of the ratios estimated from the samples themselves, for
        independent samples (importance samples, not MCMC chains).
    n_groups : int
        Number of contiguous sample blocks of the jackknife (2 <= n_groups <= n_samples).
        Blocks differ in size by at most one sample when ``n_samples`` is not a multiple.
        The correction assumes that the blocks are alike: give independent samples in a
        random order (:func:`~pqrshear.fitting.sample_importance` shuffles its samples;
        drawn component by component, its defensive part last, they bias the correction),
        and chains in time order with blocks longer than their autocorrelation.
    T : array_like, shape (n_gal, n_samples), optional
        Samples of the observed size ``T``; needed by a :class:`FullPrior` whose size
        enters P, Q, R.

    Returns
    -------
    GalaxyPQR
        ``P, Q, R`` are always the plain (weighted) means; ``qp, curv`` are corrected when
        ``correction`` is set.

    Raises
    ------
    PqrshearValueError
        Mismatched shapes, bad weights, unknown correction or bad ``n_groups``.
    ShapeRangeError
        ``|expand| >= 1``.
    """
    prior, g1, g2 = _check_samples(prior, g1, g2, correction)
    s0 = _as_expand(expand)
    w = _check_weights(weights, g1.shape)
    p, q, r = _sample_pqr(prior, g1, g2, T, s0)  # (n_gal, n_samp), (..., 2), (..., 2, 2)
    sums_p, sums_q, sums_r, wsum = _weighted_sums(p, q, r, w)
    P = sums_p / wsum
    Q = sums_q / wsum[:, None]
    R = sums_r / wsum[:, None, None]
    qp, curv, usable = _terms(P, Q, R)

    if correction == "jackknife":
        qp, curv, usable = _jackknife_terms(
            p, q, r, w, sums_p, sums_q, sums_r, wsum, qp, curv, usable, n_groups
        )
    elif correction == "delta":
        qp, curv = _delta_terms(p, q, r, w, sums_p, qp, curv, R / np.where(
            P > 0, P, np.nan)[:, None, None])
        usable = usable & np.all(np.isfinite(qp), axis=-1) \
            & np.all(np.isfinite(curv), axis=(-2, -1))
        qp = np.where(usable[:, None], qp, np.nan)
        curv = np.where(usable[:, None, None], curv, np.nan)
    return GalaxyPQR(P, Q, R, qp, curv, usable, s0, correction)


def _check_samples(prior, g1, g2, correction):
    """``(prior, g1, g2)`` checked: the correction's name, the prior's type (a full prior
    whose size is not in P, Q, R becomes its shape prior), samples as (n_gal, n_samples)."""
    if correction not in CORRECTIONS:
        raise PqrshearValueError(
            f"correction must be one of {CORRECTIONS}; got {correction!r}", correction
        )
    if isinstance(prior, FullPrior) and prior.shape_only:
        prior = prior.shape
    if not isinstance(prior, (ShapePrior, FullPrior)):
        raise PqrshearValueError(
            f"prior must be a ShapePrior or FullPrior; got {type(prior).__name__}", prior
        )
    g1 = np.asarray(g1, dtype=np.float64)
    g2 = np.asarray(g2, dtype=np.float64)
    if g1.ndim == 1 and g2.ndim == 1:
        g1, g2 = g1[None, :], g2[None, :]
    if g1.shape != g2.shape or g1.ndim != 2:
        raise PqrshearValueError(
            f"g1 and g2 must both have shape (n_gal, n_samples); got {g1.shape}, {g2.shape}",
            value=(g1.shape, g2.shape),
        )
    if g1.shape[1] == 0:
        raise PqrshearValueError("each galaxy needs at least one sample", value=g1.shape)
    return prior, g1, g2


def _sample_pqr(prior, g1, g2, T, s0):
    """The prior's p, q, r at every sample (with its T sample for a full prior)."""
    if isinstance(prior, FullPrior):
        if T is None:
            raise PqrshearValueError(f"the prior's size ({prior.variable!r}) enters P, Q, R: "
                                     "give the T samples", value=None)
        T = np.asarray(T, dtype=np.float64).reshape(g1.shape)
        return prior.pqr(g1, g2, T, s0[0], s0[1])
    return prior.pqr(g1, g2, s0[0], s0[1])


def _weighted_sums(p, q, r, w):
    """Each galaxy's (weighted) sums of p, q, r over its samples, and of the weights."""
    if w is None:
        n_gal, n_samp = p.shape
        return p.sum(axis=1), q.sum(axis=1), r.sum(axis=1), np.full(n_gal, float(n_samp))
    return (np.einsum("ij,ij->i", w, p), np.einsum("ij,ijk->ik", w, q),
            np.einsum("ij,ijkl->ikl", w, r), w.sum(axis=1))


def _check_weights(weights, shape):
    if weights is None:
        return None
    w = np.asarray(weights, dtype=np.float64)
    if w.shape != shape:
        raise PqrshearValueError(
            f"weights must have the samples' shape {shape}; got {w.shape}", value=w.shape
        )
    if not np.all(np.isfinite(w)) or np.any(w < 0.0):
        raise PqrshearValueError("weights must be finite and >= 0", value="weights")
    if np.any(w.sum(axis=1) <= 0.0):
        raise PqrshearValueError("every galaxy needs a positive total weight", value="weights")
    return w


def _delta_terms(p, q, r, w, sums_p, qp, curv, rp):
    """``qp`` and ``curv`` less their first-order finite-sample bias, from the samples.

    ``Q/P = sum w q / sum w p`` is a self-normalised mean of ``q/p`` with weights
    ``u = w p``; for independent samples its bias is ``sum u^2 (Q/P - q/p) / (sum u)^2``
    to O(1/n), and its covariance ``sum u^2 (q/p - Q/P)(q/p - Q/P)^T / (sum u)^2``; the
    same for ``R/P``.  ``curv = (Q/P)(Q/P)^T - R/P`` is biased by ``b a^T + a b^T + Cov
    - b_R`` (``a = Q/P``, ``b`` its bias, ``b_R`` that of ``R/P``).  Written with sums of
    ``w^2 p^2``, ``w^2 p q`` and ``w^2 p r``, so samples with ``p = 0`` need no care.
    """
    w = np.ones_like(p) if w is None else w
    with np.errstate(divide="ignore", invalid="ignore"):
        # normalised by sum w p first, so that a small sum cannot underflow when squared
        u = w / sums_p[:, None]
        u2 = u * u
        upp = np.einsum("ij,ij->i", u2, p * p)
        upq = np.einsum("ij,ijk->ik", u2 * p, q)
        upr = np.einsum("ij,ijkl->ikl", u2 * p, r)
        dev = q - p[..., None] * qp[:, None, :]  # q - p Q/P, (n_gal, n_samp, 2)
        cov = np.einsum("ij,ijk,ijl->ikl", u2, dev, dev)
    b = qp * upp[:, None] - upq
    b_r = rp * upp[:, None, None] - upr
    qp_c = qp - b
    curv_c = curv - (b[:, :, None] * qp[:, None, :] + qp[:, :, None] * b[:, None, :]
                     + cov - b_r)
    return qp_c, curv_c


def _jackknife_terms(p, q, r, w, sums_p, sums_q, sums_r, wsum, qp, curv, usable, n_groups):
    n_gal, n_samp = p.shape
    if isinstance(n_groups, bool) or not isinstance(n_groups, (int, np.integer)):
        raise PqrshearValueError(f"n_groups must be an integer; got {n_groups!r}", n_groups)
    if not 2 <= n_groups <= n_samp:
        raise PqrshearValueError(
            f"n_groups must be in [2, n_samples={n_samp}]; got {n_groups}", value=n_groups
        )
    starts = np.linspace(0, n_samp, n_groups + 1).astype(np.int64)[:-1]
    if w is None:
        gp = np.add.reduceat(p, starts, axis=1)  # (n_gal, K)
        gq = np.add.reduceat(q, starts, axis=1)
        gr = np.add.reduceat(r, starts, axis=1)
        gw = np.add.reduceat(np.ones(n_samp), starts)[None, :]
    else:
        gp = np.add.reduceat(w * p, starts, axis=1)
        gq = np.add.reduceat(w[..., None] * q, starts, axis=1)
        gr = np.add.reduceat(w[..., None, None] * r, starts, axis=1)
        gw = np.add.reduceat(w, starts, axis=1)
    # leave-one-group-out means, shape (n_gal, K, ...)
    with np.errstate(divide="ignore", invalid="ignore"):
        lw = wsum[:, None] - gw
        lp = (sums_p[:, None] - gp) / lw
        lq = (sums_q[:, None, :] - gq) / lw[..., None]
        lr = (sums_r[:, None, :, :] - gr) / lw[..., None, None]
    lqp, lcurv, lusable = _terms(lp, lq, lr)
    ok = usable & np.all(lusable, axis=1)
    k = float(n_groups)
    qp_c = k * qp - (k - 1.0) * lqp.mean(axis=1)
    curv_c = k * curv - (k - 1.0) * lcurv.mean(axis=1)
    qp_c = np.where(ok[:, None], qp_c, np.nan)
    curv_c = np.where(ok[:, None, None], curv_c, np.nan)
    return qp_c, curv_c, ok


def terms_at_points(prior: ShapePrior | FullPrior, samples, points,
                    correction: str | None = None, n_groups: int = 10):
    """Every object's BA14 terms at every expansion point.

    Parameters
    ----------
    prior : ShapePrior or FullPrior
    samples : sequence of (g1, g2, weights) or (g1, g2, weights, T)
        Each object's shape samples (arrays of one length; ``weights`` may be None for
        equal weights), and its size samples where the prior's size enters P, Q, R.
        Samples that are not finite get zero weight; an object with no sample, no
        positive weight, or (with a correction) fewer than 2 samples has unusable terms
        everywhere.
    points : array_like, shape (E, 2)
        Expansion shears.
    correction, n_groups :
        As for :func:`galaxy_pqr` (``n_groups`` is capped at each object's sample count).

    Returns
    -------
    P (n, E), Q (n, E, 2), R (n, E, 2, 2), qp (n, E, 2), curv (n, E, 2, 2), usable (n, E)
        NaN (and ``usable`` False) where an object has no usable terms.
    """
    points = np.asarray(points, dtype=np.float64)
    n, e = len(samples), points.shape[0]
    P = np.full((n, e), np.nan)
    Q = np.full((n, e, 2), np.nan)
    R = np.full((n, e, 2, 2), np.nan)
    qp = np.full((n, e, 2), np.nan)
    curv = np.full((n, e, 2, 2), np.nan)
    usable = np.zeros((n, e), dtype=bool)
    need_T = isinstance(prior, FullPrior) and not prior.shape_only
    groups: dict[int, list] = {}
    for i, entry in enumerate(samples):
        g1, g2, w = entry[:3]
        g1 = np.asarray(g1, dtype=np.float64).ravel()
        g2 = np.asarray(g2, dtype=np.float64).ravel()
        ns = g1.size
        if ns == 0 or g2.shape != g1.shape or (correction is not None and ns < 2):
            continue
        if need_T and (len(entry) < 4 or entry[3] is None):
            raise PqrshearValueError(f"object {i} has no T samples, which the prior's size "
                                     f"({prior.variable!r}) needs", value=i)
        T = np.asarray(entry[3], dtype=np.float64).ravel() if need_T else np.ones(ns)
        w = np.ones(ns) if w is None else np.asarray(w, dtype=np.float64).ravel()
        if w.shape != g1.shape or T.shape != g1.shape:
            continue
        ok = np.isfinite(g1) & np.isfinite(g2) & np.isfinite(w) & (w >= 0) & np.isfinite(T)
        w = np.where(ok, w, 0.0)
        if not w.sum() > 0:
            continue
        groups.setdefault(ns, []).append((i, np.where(ok, g1, 0.0), np.where(ok, g2, 0.0), w,
                                          np.where(ok, T, 1.0)))
    for ns, members in groups.items():
        idx = [m[0] for m in members]
        g1, g2, w, T = (np.stack([m[k] for m in members]) for k in (1, 2, 3, 4))
        for k in range(e):
            gal = galaxy_pqr(prior, g1, g2, weights=w, expand=points[k], correction=correction,
                             n_groups=min(n_groups, ns), T=T if need_T else None)
            P[idx, k], Q[idx, k], R[idx, k] = gal.P, gal.Q, gal.R
            qp[idx, k], curv[idx, k], usable[idx, k] = gal.qp, gal.curv, gal.usable
    return P, Q, R, qp, curv, usable
