"""Compiled size factor of the full BA14 prior (:class:`pqrshear.priors.FullPrior`).

Each likelihood sample ``(g, T)`` carries the size factor

    W(s) = exp(l(t(s)) - l(ln T)),

where ``l`` is the log-density of the *logarithm* of the size variable under the size
prior (``l(t) = ln p_T(e^t) + t``, which includes the Jacobian of ``T -> ln T``),
``ln T`` is the sample's observed size (the sampling prior was the same ``p_T`` applied to
the observed ``T``) and ``t(s)`` is the log of the size variable the prior describes:

- ``T`` (0): ``t = ln T``; ``W = 1``, the paper's shape-only P, Q, R;
- ``area`` (1): the intrinsic trace, kept area by the shear:
  ``t = ln T - ln f(|g|^2) + ln f(u)``, ``f(x) = (1 + x) / (1 - x)``, ``u = |g0|^2``;
- ``det`` (2): the determinant size ``2 sqrt(det M) = T / f(|g|^2)``, which no shear
  changes: ``t = ln T - ln f(|g|^2)``, independent of ``s``.

Only ``u`` depends on the shear, so with ``w = ln W``

    w_k  = l'(t) t_u u_k,     t_u = 2 / (1 - u^2),   t_uu = 4 u / (1 - u^2)^2
    w_kl = l''(t) t_u^2 u_k u_l + l'(t) (t_uu u_k u_l + t_u u_kl)

and the shape prior's ``P, Q, R`` become ``W P``, ``W (Q + P w)`` and
``W (R + Q w^T + w Q^T + P (w w^T + w_kl))``.  Checked against finite differences of the
definition in ``tests/test_full_prior.py`` and symbolically by ``scripts/derive_pqr.py``.
"""

from __future__ import annotations

import math

from .._numba import njit
from ._nonshape_kernels import FLAT, GAUSS, LOGNORMAL
from ._shape_kernels import moebius_modulus, zero_terms

SIZE_T, SIZE_AREA, SIZE_DET = 0, 1, 2


@njit
def log_size_terms(kind, a, b, t):
    """``l(t)``, ``l'(t)``, ``l''(t)`` of the density of ``t = ln T`` (up to a constant)."""
    if kind == LOGNORMAL:
        d = (t - a) / b
        return -0.5 * d * d, -d / b, -1.0 / (b * b)
    if kind == GAUSS:
        x = math.exp(t)
        r = (x - a) / b
        return -0.5 * r * r + t, 1.0 - r * x / b, -x * (2.0 * x - a) / (b * b)
    if kind == FLAT:
        x = math.exp(t)
        if x < a or x > b:
            return -math.inf, 0.0, 0.0
        return t, 1.0, 0.0
    # NONE: flat in T without bounds (improper): only the Jacobian of T -> ln T
    return t, 1.0, 0.0


@njit
def apply_size_factor(g1, g2, T, s1, s2, variable, kind, a, b, P, Q, R):
    """Multiply the shape prior's ``P, Q, R`` (filled on entry) by the size factor.

    Samples with ``|g| >= 1`` keep their zeros; ``T <= 0`` or a size outside the prior's
    support give zeros.  No validation: the caller checks ``|s| < 1`` and shapes.
    """
    for i in range(g1.shape[0]):
        x = g1[i]
        y = g2[i]
        G = x * x + y * y
        if G >= 1.0 or variable == SIZE_T:
            continue
        Ti = T[i]
        if not Ti > 0.0:
            zero_terms(P, Q, R, i)
            continue
        lt = math.log(Ti)
        l_obs = log_size_terms(kind, a, b, lt)[0]
        t_det = lt - (math.log1p(G) - math.log1p(-G))
        w1 = 0.0
        w2 = 0.0
        w11 = 0.0
        w12 = 0.0
        w22 = 0.0
        if variable == SIZE_DET:
            lv = log_size_terms(kind, a, b, t_det)[0]
        else:
            u, u1, u2, u11, u12, u22, _, _, _, _ = moebius_modulus(x, y, s1, s2)
            t = t_det + math.log1p(u) - math.log1p(-u)
            lv, d1, d2 = log_size_terms(kind, a, b, t)
            om = 1.0 - u * u
            tu = 2.0 / om
            tuu = 4.0 * u / (om * om)
            w1 = d1 * tu * u1
            w2 = d1 * tu * u2
            c = d2 * tu * tu + d1 * tuu
            w11 = c * u1 * u1 + d1 * tu * u11
            w12 = c * u1 * u2 + d1 * tu * u12
            w22 = c * u2 * u2 + d1 * tu * u22
        p = P[i]
        q1 = Q[i, 0]
        q2 = Q[i, 1]
        if p == 0.0 and q1 == 0.0 and q2 == 0.0:
            continue  # no shape density here: keep the zeros (and no inf * 0)
        if lv == -math.inf or l_obs == -math.inf:
            W = 0.0
        else:
            W = math.exp(min(lv - l_obs, 700.0))
        r11 = R[i, 0, 0]
        r12 = R[i, 0, 1]
        r22 = R[i, 1, 1]
        P[i] = W * p
        Q[i, 0] = W * (q1 + p * w1)
        Q[i, 1] = W * (q2 + p * w2)
        R[i, 0, 0] = W * (r11 + 2.0 * q1 * w1 + p * (w1 * w1 + w11))
        x12 = W * (r12 + q1 * w2 + w1 * q2 + p * (w1 * w2 + w12))
        R[i, 0, 1] = x12
        R[i, 1, 0] = x12
        R[i, 1, 1] = W * (r22 + 2.0 * q2 * w2 + p * (w2 * w2 + w22))
