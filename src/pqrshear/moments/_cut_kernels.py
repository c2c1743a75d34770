"""Compiled selection of the templates within the sigma cut (used by
:class:`pqrshear.moments.method.MomentMethod`)."""

from __future__ import annotations

import numpy as np

from .._numba import njit


@njit
def within_cut(target, cinv, m, cand, cut2, keep):
    """Write to ``keep`` the candidates within ``cut2`` (chi^2) of ``target`` at some point.

    Parameters
    ----------
    target : (4,) even moments of the target
    cinv : (4, 4) inverse noise covariance
    m : (n, E, 6) template moments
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
    for c in range(cand.shape[0]):
        t = cand[c]
        for e in range(m.shape[1]):
            for a in range(4):
                d[a] = target[a] - m[t, e, a]
            chi2 = 0.0
            for a in range(4):
                s = 0.0
                for b in range(4):
                    s += cinv[a, b] * d[b]
                chi2 += s * d[a]
            if chi2 <= cut2:
                keep[n] = t
                n += 1
                break
    return n
