"""Compiled kernels of the BA14 shape prior: P, Q and R of ``P(g | s)`` at any shear.

Derivation (checked symbolically by ``scripts/derive_pqr.py``)
-------------------------------------------------------------
With ``g0 = (g - s) / (1 - conj(s) g)`` the Moebius identity

    1 - |g0|^2 = (1 - |g|^2)(1 - |s|^2) / D,      D = |1 - conj(s) g|^2 = 1 - 2 s.g + |s|^2 |g|^2

turns ``P(g | s) = P0(g0) (1 - |s|^2)^2 / D^2`` into

    P(g | s) = (1 - G)^2 (1 - S)^4 D^-4 exp(-u / (2 sigma^2)),    u = |g0|^2 = N / D,

with ``G = |g|^2``, ``S = |s|^2``, ``N = |g - s|^2``.  Derivatives are taken of
``L = ln P = const(g) + 4 ln(1 - S) - 4 ln D - u / (2 sigma^2)`` (``k, l`` index s1, s2):

    D_k  = -2 g_k + 2 G s_k,            D_kl = 2 G delta_kl
    N_k  = -2 (g_k - s_k),              N_kl = 2 delta_kl
    u_k  = (N_k - u D_k) / D
    u_kl = (N_kl - u_k D_l - u_l D_k - u D_kl) / D
    L_k  = -8 s_k / (1 - S) - 4 D_k / D - u_k / (2 sigma^2)
    L_kl = -8 delta_kl / (1 - S) - 16 s_k s_l / (1 - S)^2 - 4 (D_kl / D - D_k D_l / D^2)
           - u_kl / (2 sigma^2)

and ``Q_k = P L_k``, ``R_kl = P (L_k L_l + L_kl)``.  At ``s = 0`` this gives
``Q = g P0 (1 - G + 8 sigma^2) / sigma^2`` and ``R(g = 0) = -(1 + 8 sigma^2)/sigma^2 I``.

For ``|g| < 1`` and ``|s| < 1``, ``D > 0``: the loop body has a single branch, the one that
sends samples with ``|g| >= 1`` to zero.
"""

from __future__ import annotations

import math

from .._numba import njit


@njit
def moebius_modulus(x, y, s1, s2):
    """``u = |g0|^2`` of ``g0 = (g - s) / (1 - conj(s) g)`` and its shear derivatives.

    Returns ``u, u_1, u_2, u_11, u_12, u_22`` (indices: s1, s2) and the pieces of
    ``D = |1 - conj(s) g|^2`` the BA prior's derivatives reuse: ``D_1, D_2, D_kk, 1/D``
    (module notes).  Needs ``D > 0`` (true for ``|g| < 1``, ``|s| < 1``).
    """
    G = x * x + y * y
    D = 1.0 - 2.0 * (s1 * x + s2 * y) + (s1 * s1 + s2 * s2) * G
    invD = 1.0 / D
    dx = x - s1
    dy = y - s2
    u = (dx * dx + dy * dy) * invD
    D1 = -2.0 * x + 2.0 * G * s1
    D2 = -2.0 * y + 2.0 * G * s2
    Dkk = 2.0 * G
    u1 = (-2.0 * dx - u * D1) * invD
    u2 = (-2.0 * dy - u * D2) * invD
    u11 = (2.0 - 2.0 * u1 * D1 - u * Dkk) * invD
    u22 = (2.0 - 2.0 * u2 * D2 - u * Dkk) * invD
    u12 = (-u1 * D2 - u2 * D1) * invD
    return u, u1, u2, u11, u12, u22, D1, D2, Dkk, invD


@njit(inline="always")
def zero_terms(P, Q, R, i):
    """Set sample ``i``'s P, Q, R to zero (no prior density there)."""
    P[i] = 0.0
    Q[i, 0] = 0.0
    Q[i, 1] = 0.0
    R[i, 0, 0] = 0.0
    R[i, 0, 1] = 0.0
    R[i, 1, 0] = 0.0
    R[i, 1, 1] = 0.0


@njit
def ba_pqr(g1, g2, s1, s2, sigma, P, Q, R):
    """Fill ``P`` (n,), ``Q`` (n, 2), ``R`` (n, 2, 2) for shapes ``g1, g2`` (n,) at shear s.

    No validation: ``|s| < 1`` and ``sigma > 0`` are the caller's job.  Samples with
    ``|g| >= 1`` get zeros; NaN inputs give NaN.
    """
    S = s1 * s1 + s2 * s2
    om = 1.0 - S
    om4 = om * om * om * om
    inv2s2 = 0.5 / (sigma * sigma)
    # shear-only parts of L_k and L_kl
    a1 = -8.0 * s1 / om
    a2 = -8.0 * s2 / om
    b11 = -8.0 / om - 16.0 * s1 * s1 / (om * om)
    b12 = -16.0 * s1 * s2 / (om * om)
    b22 = -8.0 / om - 16.0 * s2 * s2 / (om * om)
    for i in range(g1.shape[0]):
        x = g1[i]
        y = g2[i]
        G = x * x + y * y
        if G >= 1.0:
            zero_terms(P, Q, R, i)
            continue
        u, u1, u2, u11, u12, u22, D1, D2, Dkk, invD = moebius_modulus(x, y, s1, s2)
        omg = 1.0 - G
        d2 = invD * invD
        p = omg * omg * om4 * d2 * d2 * math.exp(-u * inv2s2)

        L1 = a1 - 4.0 * D1 * invD - u1 * inv2s2
        L2 = a2 - 4.0 * D2 * invD - u2 * inv2s2
        L11 = b11 - 4.0 * (Dkk * invD - D1 * D1 * d2) - u11 * inv2s2
        L22 = b22 - 4.0 * (Dkk * invD - D2 * D2 * d2) - u22 * inv2s2
        L12 = b12 + 4.0 * D1 * D2 * d2 - u12 * inv2s2

        P[i] = p
        Q[i, 0] = p * L1
        Q[i, 1] = p * L2
        r12 = p * (L1 * L2 + L12)
        R[i, 0, 0] = p * (L1 * L1 + L11)
        R[i, 0, 1] = r12
        R[i, 1, 0] = r12
        R[i, 1, 1] = p * (L2 * L2 + L22)


@njit
def ba_log_density(g1, g2, sigma, out):
    """Fill ``out`` with ``ln P0(g)`` (un-normalised); ``-inf`` where ``|g| >= 1``."""
    inv2s2 = 0.5 / (sigma * sigma)
    for i in range(g1.shape[0]):
        G = g1[i] * g1[i] + g2[i] * g2[i]
        if G >= 1.0:
            out[i] = -math.inf
        else:
            out[i] = 2.0 * math.log1p(-G) - G * inv2s2
