"""Compiled template sums of the Fourier-moment method (see :mod:`pqrshear.moments.pqr`)."""

from __future__ import annotations

import math

import numpy as np

from .._numba import njit


@njit
def _chi2(target, cinv, m, t, e, d, u):
    """chi^2 of ``target`` against template ``t`` at point ``e``; ``d`` receives the
    residual, ``u`` its product with ``cinv``."""
    for a in range(4):
        d[a] = target[a] - m[t, e, a]
    chi2 = 0.0
    for a in range(4):
        s = 0.0
        for b in range(4):
            s += cinv[a, b] * d[b]
        u[a] = s
        chi2 += s * d[a]
    return chi2


@njit
def within_cut(target, cinv, m, cand, cut2, keep):
    """Write to ``keep`` the candidates within ``cut2`` (chi^2) of ``target`` at some point
    (used by :class:`pqrshear.moments.method.MomentMethod`).

    Parameters
    ----------
    target : (4,) even moments of the target
    cinv : (4, 4) inverse noise covariance
    m : (n, E, >= 4) template moments
    cand : (n_cand,) int64 template indices
    cut2 : float, the squared sigma cut
    keep : (n_cand,) int64 output

    Returns
    -------
    int
        How many of ``keep`` are written (in the order of ``cand``).
    """
    n = 0
    d = np.empty(4)
    u = np.empty(4)
    for c in range(cand.shape[0]):
        t = cand[c]
        for e in range(m.shape[1]):
            if _chi2(target, cinv, m, t, e, d, u) <= cut2:
                keep[n] = t
                n += 1
                break
    return n


@njit
def template_sum(target, cinv, norm, m, dm, d2m, lw, dlw, d2lw, cand, chi2_cut, P, Q, R, S):
    """Add each candidate template's Gaussian likelihood and its shear derivatives.

    Parameters
    ----------
    target : (4,) even moments of the target
    cinv : (4, 4) inverse noise covariance
    norm : float, ``1 / ((2 pi)^2 sqrt(det C) n_templates)``
    m : (n, E, 4) template even moments; dm (n, E, 4, 2); d2m (n, E, 4, 2, 2)
    lw : (n, E) log weight of each template at each point (the centroid density), and its
        gradient dlw (n, E, 2) and Hessian d2lw (n, E, 2, 2) in ``g``
    cand : (n_cand,) int64 template indices
    chi2_cut : float, a template counts as used when its chi^2 is below this at some point
        (every candidate is summed at every point, so that the points agree)
    P (E,), Q (E, 2), R (E, 2, 2) : outputs, zeroed here
    S (E, 9) : output, the second-moment sums of the per-template terms ``p, q, r`` that the
        delta-method correction needs: ``p^2, p q (2), q q^T (00, 01, 11), p r (00, 01, 11)``

    Returns the number of candidates used.

    For ``L = N(M - m(g); C) e^lw``: ``dL = L a``, ``a_i = u.dm_i + dlw_i``, ``d2L = L
    [a_i a_j - dm_i^T C^-1 dm_j + u.d2m_ij + d2lw_ij]`` with ``u = C^-1 (M - m)``.
    """
    E = m.shape[1]
    P[:] = 0.0
    Q[:] = 0.0
    R[:] = 0.0
    S[:] = 0.0
    d = np.empty(4)
    u = np.empty(4)
    cd = np.empty((4, 2))
    n_used = 0
    for c in range(cand.shape[0]):
        t = cand[c]
        used = False
        for e in range(E):
            chi2 = _chi2(target, cinv, m, t, e, d, u)
            if chi2 < chi2_cut:
                used = True
            L = norm * math.exp(-0.5 * chi2 + lw[t, e])
            if L == 0.0:
                continue
            for i in range(2):
                for a in range(4):
                    s = 0.0
                    for b in range(4):
                        s += cinv[a, b] * dm[t, e, b, i]
                    cd[a, i] = s
            a0 = dlw[t, e, 0]
            a1 = dlw[t, e, 1]
            for a in range(4):
                a0 += u[a] * dm[t, e, a, 0]
                a1 += u[a] * dm[t, e, a, 1]
            q0 = L * a0
            q1 = L * a1
            P[e] += L
            Q[e, 0] += q0
            Q[e, 1] += q1
            S[e, 0] += L * L
            S[e, 1] += L * q0
            S[e, 2] += L * q1
            S[e, 3] += q0 * q0
            S[e, 4] += q0 * q1
            S[e, 5] += q1 * q1
            k = 6
            for i in range(2):
                ai = a0 if i == 0 else a1
                for j in range(i, 2):
                    aj = a0 if j == 0 else a1
                    b = 0.0
                    cc = 0.0
                    for a in range(4):
                        b += dm[t, e, a, i] * cd[a, j]
                        cc += u[a] * d2m[t, e, a, i, j]
                    v = L * (ai * aj - b + cc + d2lw[t, e, i, j])
                    R[e, i, j] += v
                    if j != i:
                        R[e, j, i] += v
                    S[e, k] += L * v
                    k += 1
        if used:
            n_used += 1
    return n_used


@njit
def shifted_moments(ku, kv, Ire, Iim, filt, c, s0, s1, out):
    """The six moments about origin ``(s0, s1)``: ``c Re sum filt I exp(i k.s)`` (even) and
    ``-c sum filt Im(I exp(i k.s))`` (odd)."""
    for a in range(6):
        out[a] = 0.0
    for n in range(ku.shape[0]):
        ph = ku[n] * s0 + kv[n] * s1
        cp = math.cos(ph)
        sp = math.sin(ph)
        re = Ire[n] * cp - Iim[n] * sp
        im = Ire[n] * sp + Iim[n] * cp
        for a in range(4):
            out[a] += filt[a, n] * re
        out[4] -= filt[4, n] * im
        out[5] -= filt[5, n] * im
    for a in range(6):
        out[a] *= c


@njit
def newton_centre(ku, kv, Ire, Iim, filt, c, start, max_iter, tol, max_shift, shift, m):
    """Newton steps on the origin until the odd moments vanish; returns 1 when converged
    with a positive-definite ``-d(M_X, M_Y)/d(shift)`` inside ``max_shift``, else 0.
    ``shift`` and ``m`` (6,) receive the last origin and the moments there."""
    s0 = start[0]
    s1 = start[1]
    for _ in range(max_iter):
        shifted_moments(ku, kv, Ire, Iim, filt, c, s0, s1, m)
        # J = -1/2 [[R + P, X], [X, R - P]]
        j00 = -0.5 * (m[1] + m[2])
        j01 = -0.5 * m[3]
        j11 = -0.5 * (m[1] - m[2])
        det = j00 * j11 - j01 * j01
        if not (det > 0.0 and j00 < 0.0):
            shift[0] = s0
            shift[1] = s1
            return 0
        d0 = (j11 * m[4] - j01 * m[5]) / det
        d1 = (-j01 * m[4] + j00 * m[5]) / det
        s0 -= d0
        s1 -= d1
        if not (math.isfinite(s0) and math.isfinite(s1)) or math.hypot(s0, s1) > max_shift:
            shift[0] = s0
            shift[1] = s1
            return 0
        if math.hypot(d0, d1) < tol:
            shift[0] = s0
            shift[1] = s1
            shifted_moments(ku, kv, Ire, Iim, filt, c, s0, s1, m)
            return 1
    shift[0] = s0
    shift[1] = s1
    shifted_moments(ku, kv, Ire, Iim, filt, c, s0, s1, m)
    return 0


@njit
def delta_correct(P, Q, R, S, Qc, Rc):
    """The delta-method correction of :func:`pqrshear.moments.pqr.delta_corrected`, point
    by point (``Qc``, ``Rc`` are outputs; where ``P <= 0`` the plain terms are copied)."""
    E = P.shape[0]
    qp_c = np.empty(2)
    for e in range(E):
        ps = P[e]
        if not ps > 0.0:
            Qc[e] = Q[e]
            Rc[e] = R[e]
            continue
        p2 = ps * ps
        qp0, qp1 = Q[e, 0] / ps, Q[e, 1] / ps
        upp = S[e, 0] / p2
        upq0, upq1 = S[e, 1] / p2, S[e, 2] / p2
        uqq = ((S[e, 3] / p2, S[e, 4] / p2), (S[e, 4] / p2, S[e, 5] / p2))
        upr = ((S[e, 6] / p2, S[e, 7] / p2), (S[e, 7] / p2, S[e, 8] / p2))
        qp = (qp0, qp1)
        upq = (upq0, upq1)
        b = (qp0 * upp - upq0, qp1 * upp - upq1)
        qp_c[0] = qp0 - b[0]
        qp_c[1] = qp1 - b[1]
        for i in range(2):
            Qc[e, i] = ps * qp_c[i]
        for i in range(2):
            for j in range(2):
                rp = R[e, i, j] / ps
                b_r = rp * upp - upr[i][j]
                cov = uqq[i][j] - qp[i] * upq[j] - upq[i] * qp[j] + qp[i] * qp[j] * upp
                curv = qp[i] * qp[j] - rp
                curv_c = curv - (b[i] * qp[j] + qp[i] * b[j] + cov - b_r)
                Rc[e, i, j] = ps * (qp_c[i] * qp_c[j] - curv_c)
