"""P, Q, R of a target's moments: the template average of their Gaussian likelihood.

For a target with even moments ``M`` and noise covariance ``C`` (4x4), at expansion shear
``g_e``,

    P(M | g) = 1/n sum_t w_t N(M - m_t(g); C),       N(d; C) = exp(-d^T C^-1 d / 2)
                                                          / ((2 pi)^2 sqrt(det C))

with ``w_t`` template ``t``'s population weight (mean one; 1 for an unweighted draw),
``m_t(g)`` its even moments sheared by ``g`` and centred there (its odd
moments zero), times the centroid condition's density ``D(M) / D_t(g)``,
``D = M_R^2 - M_+^2 - M_x^2`` (four times the determinant of the odd moments' Jacobian
in translation: the target's is constant, the template's changes with shear; see
``docs/moments.md``); Q and R are its gradient and Hessian in ``g`` from the templates'
derivatives.  ``P`` integrates to one over ``M`` (less the mass of the sigma cut, to
order ``1/(S/N)^2``).  Only templates within ``sigma_cut`` of the target, in the metric
of ``C^-1``, at some expansion point enter the sum; a k-d tree over all (template, point)
moments, whitened by a reference covariance, finds them with one query per target.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..errors import TemplateError
from ._kernels import delta_correct, template_sum
from .templates import TemplateSet, block_edges

__all__ = ["TemplateSampler"]


class TemplateSampler:
    """A template set ready for P, Q, R sums (a k-d tree over its whitened moments).

    Parameters
    ----------
    templates : TemplateSet
    ref_cov : ndarray (4, 4)
        Covariance that whitens the tree (the typical target's); any target covariance
        is handled exactly, the query radius grows with its largest eigenvalue relative
        to this one.
    sigma_cut : float
        Templates farther than this (in units of the target's noise, at every expansion
        point) are left out.
    centroid_density : bool
        Weight each template by the density of the centroid condition, ``1 / D_t(g)``
        (default; ``False`` drops it, a diagnostic that biases the shear).
    """

    def __init__(self, templates: TemplateSet, ref_cov, sigma_cut: float = 6.0,
                 centroid_density: bool = True):
        if not sigma_cut > 0:
            raise TemplateError(f"sigma_cut must be positive, got {sigma_cut}", sigma_cut)
        self.templates = templates
        self.sigma_cut = float(sigma_cut)
        ref_cov = np.asarray(ref_cov, dtype=np.float64)
        self._chol = np.linalg.cholesky(ref_cov)
        self._ref_inv = np.linalg.inv(ref_cov)
        # the sum reads the even moments only: compact copies halve its memory traffic
        self._m = np.ascontiguousarray(templates.m[..., :4])
        self._dm = np.ascontiguousarray(templates.dm[..., :4, :])
        self._d2m = np.ascontiguousarray(templates.d2m[..., :4, :, :])
        n, E = self._m.shape[:2]
        self._E = E
        self.centroid_density = bool(centroid_density)
        if self.centroid_density:
            lw, dlw, d2lw = templates.centroid_log_density()
        else:
            lw, dlw, d2lw = np.zeros((n, E)), np.zeros((n, E, 2)), np.zeros((n, E, 2, 2))
        # each template's population weight (mean one) joins its log density
        self._lw = np.ascontiguousarray(lw + templates.log_weight[:, None])
        self._dlw = np.ascontiguousarray(dlw)
        self._d2lw = np.ascontiguousarray(d2lw)
        # one tree node per template: the mean of its whitened moments over the points,
        # the query radius widened by the farthest point of any template from its mean
        white = np.linalg.solve(self._chol, self._m.reshape(-1, 4).T).T
        white = white.reshape(n, E, 4)
        centre = white.mean(axis=1)
        self._spread = float(np.sqrt(((white - centre[:, None]) ** 2).sum(-1)).max()) \
            if n else 0.0
        self._tree = cKDTree(centre)
        self._chol_inv = np.linalg.inv(self._chol)

    def candidates(self, target, cov) -> np.ndarray:
        """Indices of the templates that may lie within the cut of ``target`` at some
        expansion point (a superset: the sum counts those that do)."""
        # chi2_ref <= chi2 * lambda_max(C_ref^-1 C): a radius that misses no template
        lam = float(np.linalg.eigvalsh(self._chol_inv @ cov @ self._chol_inv.T)[-1])
        radius = self.sigma_cut * np.sqrt(max(lam, 1e-300)) + self._spread
        w = self._chol_inv @ np.asarray(target, dtype=np.float64)
        hits = self._tree.query_ball_point(w, radius, return_sorted=False)
        return np.asarray(hits, dtype=np.int64)

    def pqr(self, target, cov, cand=None, correction: str | None = "delta",
            return_raw: bool = False):
        """P (E,), Q (E, 2), R (E, 2, 2) of even moments ``target`` with covariance ``cov``,
        and the number of templates summed.

        With ``correction="delta"`` the returned Q and R are those whose ratios
        ``Q/P`` and ``QQ^T/P^2 - R/P`` are the plain ones less their first-order bias from
        the finite template set (module notes); ``P`` is the plain template average.
        ``return_raw`` also returns the uncorrected ``(P, Q, R)``.
        """
        if correction not in (None, "delta"):
            raise TemplateError(f"correction must be None or 'delta', got {correction!r}",
                                correction)
        target = np.ascontiguousarray(target, dtype=np.float64)
        cov = np.asarray(cov, dtype=np.float64)
        if cand is None:
            cand = self.candidates(target, cov)
        E = self._E
        P, Q, R = np.zeros(E), np.zeros((E, 2)), np.zeros((E, 2, 2))
        S = np.zeros((E, 9))
        n_used = self._raw_sum(target, *self._metric(target, cov), cand, P, Q, R, S)
        if correction is None:
            return (P, Q, R, n_used) + (((P, Q, R),) if return_raw else ())
        Qc, Rc = delta_corrected(P, Q, R, S)
        return (P, Qc, Rc, n_used) + (((P, Q, R),) if return_raw else ())

    def group_of(self, n_groups: int) -> np.ndarray:
        """The group of each template when the set is cut into ``n_groups`` consecutive
        blocks of (nearly) equal size: a set built template-major (each galaxy's turns
        consecutive, as :meth:`TemplateSet.with_rotations` stores them) keeps a galaxy's
        copies in one block when ``n_groups`` divides the number of galaxies."""
        n = len(self.templates)
        if not 2 <= n_groups <= n:
            raise TemplateError(f"n_groups must be in [2, {n}] (the number of templates), "
                                f"got {n_groups}", n_groups)
        edges = block_edges(n, n_groups)
        return np.repeat(np.arange(n_groups, dtype=np.int64), np.diff(edges))

    def pqr_delete_groups(self, target, cov, n_groups: int, cand=None):
        """P, Q, R of the whole set and of the set with each of ``n_groups`` blocks of
        templates (:meth:`group_of`) left out: a delete-one-group jackknife over the
        template sample, whose spread is the shear's error from the finite set.

        Costs one template sum: each block's sums are added once, and a set without block
        ``j`` is the total less that block's, renormalised to its own size (the delta
        correction reads only ratios of the sums, so each set is corrected as if it had
        been summed alone).

        Returns
        -------
        full : tuple
            ``(P, Q, R, n_used)`` as :meth:`pqr` with ``correction="delta"`` returns them
            (equal to rounding).
        deleted : tuple
            ``(P (K, E), Q (K, E, 2), R (K, E, 2, 2))``: the delta-corrected terms without
            each block.
        """
        target = np.ascontiguousarray(target, dtype=np.float64)
        cov = np.asarray(cov, dtype=np.float64)
        if cand is None:
            cand = self.candidates(target, cov)
        cand = np.sort(np.asarray(cand, dtype=np.int64))
        group = self.group_of(n_groups)
        # each block's share of the population weights (its template count when
        # unweighted): a set without block j is renormalised to its own mean weight, as
        # TemplateSet.block and a set built alone would be
        size = np.bincount(group, weights=np.exp(self.templates.log_weight),
                           minlength=n_groups)
        E = self._E
        K = int(n_groups)
        P, Q, R, S = (np.zeros((K, E)), np.zeros((K, E, 2)), np.zeros((K, E, 2, 2)),
                      np.zeros((K, E, 9)))
        edges = np.searchsorted(group[cand], np.arange(K + 1))
        cinv, norm = self._metric(target, cov)
        n_used = 0
        for k in range(K):
            part = cand[edges[k]:edges[k + 1]]
            n_used += self._raw_sum(target, cinv, norm, part, P[k], Q[k], R[k], S[k])
        full_raw = (P.sum(0), Q.sum(0), R.sum(0), S.sum(0))
        Qc, Rc = delta_corrected(*full_raw)
        full = (full_raw[0], Qc, Rc, n_used)
        n = size.sum()
        dP, dQ, dR = np.empty_like(P), np.empty_like(Q), np.empty_like(R)
        for j in range(K):
            f = n / (n - size[j])
            raw = [f * (full_raw[i] - a[j]) for i, a in enumerate((P, Q, R))]
            Sj = f * f * (full_raw[3] - S[j])
            dP[j] = raw[0]
            dQ[j], dR[j] = delta_corrected(raw[0], raw[1], raw[2], Sj)
        return full, (dP, dQ, dR)

    def _metric(self, target, cov):
        """``C^-1`` and the normalisation of the template sum for one target."""
        sign, logdet = np.linalg.slogdet(cov)
        if sign <= 0:
            raise TemplateError("the target's moment covariance is not positive definite",
                                cov)
        norm = np.exp(-0.5 * logdet) / ((2.0 * np.pi) ** 2 * len(self.templates))
        if self.centroid_density:
            # the target's own centroid Jacobian: the same for every template and shear
            norm *= abs(target[1] ** 2 - target[2] ** 2 - target[3] ** 2)
        return np.ascontiguousarray(np.linalg.inv(cov)), norm

    def _raw_sum(self, target, cinv, norm, cand, P, Q, R, S) -> int:
        """The uncorrected sums of :meth:`pqr` over ``cand`` into ``P, Q, R, S``."""
        return template_sum(target, cinv, norm, self._m, self._dm, self._d2m, self._lw,
                            self._dlw, self._d2lw, np.ascontiguousarray(cand, dtype=np.int64),
                            self.sigma_cut ** 2, P, Q, R, S)


def delta_corrected(P, Q, R, S):
    """Q and R whose ratios carry the delta-method correction for finite templates.

    ``Q/P`` is a self-normalised mean over i.i.d. templates (weights ``p_t``); to first
    order in ``1/n`` its bias is ``b = sum p_t^2 (Q/P) / P_s^2 - sum p_t q_t / P_s^2``
    (``P_s = sum p_t``), that of ``R/P`` is ``b_R`` alike, and ``curv = (Q/P)(Q/P)^T - R/P``
    is biased by ``b a^T + a b^T + Cov(Q/P) - b_R`` (as in
    :mod:`pqrshear.estimate.pergalaxy`, ``_delta_terms``).  Returns ``Q' = P qp_c`` and
    ``R' = P (qp_c qp_c^T - curv_c)``, so that the ensemble's ratios are the corrected ones.
    Where ``P = 0`` the plain terms are returned.
    """
    Qc, Rc = np.empty_like(Q), np.empty_like(R)
    delta_correct(P, Q, R, S, Qc, Rc)
    return Qc, Rc
