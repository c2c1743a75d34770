"""Compiled sub-pixel renderer of Gaussian mixtures for the simulations.

It computes the same ``nsub x nsub`` midpoint sum as :meth:`pqrshear.GMix.render`, without
that kernel's far-tail cut-off, about 20 times faster at ``nsub = 16``: most of the
``exp`` calls are replaced by exact multiplicative recurrences.

For one Gaussian with pixel-space inverse covariance ``M`` (``M = J^T C^-1 J``) and centre
``(r_k, c_k)``, the ``nsub`` sub-columns ``x_b = x_0 + b h`` (``h = 1/nsub``) of a pixel
column, on a fine row ``y``, have

    chi2(b) = chi2(0) + 2 b h (M_rc dy + M_cc dx_0) + M_cc (b h)^2,

so ``exp(-chi2(b)/2) = G_0 E^b K_b`` with ``G_0 = exp(-chi2(0)/2)``,
``E = exp(-h (M_rc dy + M_cc dx_0))`` and ``K_b = exp(-M_cc (b h)^2 / 2)``.  ``E``
factorises again into a fine-row part and a pixel-column part.  Per fine row and pixel
column this costs one ``exp`` (the inline, vectorisable :func:`exp_neg` below, accurate
to about 2 ulp) and ``2 nsub`` multiplications,
vectorised over the fine rows.  The recurrences run over at most ``nsub`` steps, so their
round-off stays below ``1e-14`` relative; ``chi2`` is clamped at 1400, so values below
``exp(-700)`` of a component's peak come out as about ``exp(-700)`` (harmless).
"""

from __future__ import annotations

import math

import numpy as np

from .._numba import njit

# the bit cast only (no arithmetic): this exp is otherwise independent of the fitter's
from ..gmix._fastexp import int64_bits_as_float64 as _bits_to_float64

TWO_PI = 2.0 * math.pi
CHI2_CLAMP = 1400.0  # exp_neg needs -700 < x
LOG2E = 1.4426950408889634
# Cody-Waite split of ln 2: LN2_HI has 32 significant bits, so n * LN2_HI is exact
LN2_HI = 0.6931471803691238
LN2_LO = 1.9082149292705877e-10
_INV_FACT = tuple(1.0 / math.factorial(k) for k in range(14))


@njit(inline="always", fastmath={"contract"})
def exp_neg(x):
    """``exp(x)`` for ``-700 < x <= 0`` to about 2 ulp, branch-free (vectorises).

    ``x = n ln2 + r`` with ``n`` the nearest integer to ``x log2(e)`` (truncating
    conversion), ``r`` by the Cody-Waite two-part ``ln 2`` (``|r| <= ln2/2``), ``exp(r)``
    by its degree-13 Taylor polynomial (truncation below 5e-18) and ``2^n`` as the bit
    pattern ``(1023 + n) << 52``.  Independent of the likelihood's fast exp on purpose:
    the simulated truth must not share the fitter's approximation errors.
    """
    n = np.int64(x * LOG2E - 0.5)
    r = (x - n * LN2_HI) - n * LN2_LO
    c = _INV_FACT
    p = c[13]
    for k in range(12, -1, -1):  # Horner; LLVM unrolls the constant trip count
        p = c[k] + r * p
    return p * _bits_to_float64((n + 1023) << 52)


@njit(fastmath={"contract"})
def render_subpixel(gm, jac, nsub, image):
    """Add the mixture ``gm`` (ngauss, 6) to ``image`` as flux per pixel.

    Each pixel receives the mean of the profile over an ``nsub x nsub`` grid of sub-pixel
    centres times the pixel area (the midpoint rule for the pixel integral), exactly as
    :func:`pqrshear.gmix._kernels.render`.  Every component must be positive definite.

    Parameters
    ----------
    gm : ndarray, shape (ngauss, 6)
        Rows ``(p, v, u, irr, irc, icc)``.
    jac : ndarray, shape (6,)
        ``row0, col0, dvdrow, dvdcol, dudrow, dudcol``.
    nsub : int
        Sub-pixels per side, >= 1.
    image : ndarray, shape (nrow, ncol)
        Output, added to.
    """
    nrow, ncol = image.shape
    row0, col0 = jac[0], jac[1]
    dvdrow, dvdcol, dudrow, dudcol = jac[2], jac[3], jac[4], jac[5]
    detj = dvdrow * dudcol - dvdcol * dudrow
    area = abs(detj)
    h = 1.0 / nsub
    off0 = -0.5 + 0.5 * h
    nfine = nrow * nsub
    dy = np.empty(nfine)
    arow = np.empty(nfine)
    g = np.empty(nfine)
    e = np.empty(nfine)
    s = np.empty(nfine)
    kb = np.empty(nsub)
    for k in range(gm.shape[0]):
        p, vk, uk = gm[k, 0], gm[k, 1], gm[k, 2]
        irr, irc, icc = gm[k, 3], gm[k, 4], gm[k, 5]
        detc = irr * icc - irc * irc
        ivv = icc / detc
        ivu = -irc / detc
        iuu = irr / detc
        # pixel-space quadratic form: d(v, u)/drow = (dvdrow, dudrow), d/dcol = (dvdcol, dudcol)
        mrr = ivv * dvdrow * dvdrow + 2.0 * ivu * dvdrow * dudrow + iuu * dudrow * dudrow
        mcc = ivv * dvdcol * dvdcol + 2.0 * ivu * dvdcol * dudcol + iuu * dudcol * dudcol
        mrc = (ivv * dvdrow * dvdcol + ivu * (dvdrow * dudcol + dudrow * dvdcol)
               + iuu * dudrow * dudcol)
        rk = row0 + (dudcol * vk - dvdcol * uk) / detj
        ck = col0 + (-dudrow * vk + dvdrow * uk) / detj
        norm = p * area / (nsub * nsub * TWO_PI * math.sqrt(detc))
        for b in range(nsub):
            kb[b] = math.exp(-0.5 * mcc * (b * h) * (b * h))
        for i in range(nfine):
            dy[i] = off0 + i * h - rk
            arow[i] = math.exp(-h * mrc * dy[i])
        for c in range(ncol):
            dx0 = c + off0 - ck
            ecol = math.exp(-h * mcc * dx0)
            for i in range(nfine):
                d = dy[i]
                chi2 = mrr * d * d + 2.0 * mrc * d * dx0 + mcc * dx0 * dx0
                g[i] = exp_neg(-0.5 * min(chi2, CHI2_CLAMP))
                e[i] = arow[i] * ecol
                s[i] = 0.0
            for b in range(nsub):
                kbb = kb[b]
                for i in range(nfine):
                    s[i] += g[i] * kbb
                    g[i] *= e[i]
            for r in range(nrow):
                acc = 0.0
                for a in range(r * nsub, (r + 1) * nsub):
                    acc += s[a]
                image[r, c] += norm * acc
