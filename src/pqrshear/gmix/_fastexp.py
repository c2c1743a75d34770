"""A fast, unbiased exp for the likelihood kernel, written so that LLVM vectorises it.

``exp(x) = 2^n exp(r)``: ``n`` is the nearest integer to ``x log2(e)`` found by a
truncating float-to-int conversion (``math.floor`` would stop the vectorisation),
``r = (x log2(e) - n) ln 2`` lies in ``[-ln2/2, ln2/2]``, ``exp(r)`` is a degree-8
Taylor polynomial (truncation error below 4e-10 relative, so no visible step where
``n`` changes), and ``2^n`` is built directly as the float64 bit pattern
``(1023 + n) << 52``.  Valid for ``-700 < x <= 0``; callers clamp.
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from .._numba import njit

LOG2E = 1.4426950408889634
LN2 = 0.6931471805599453

# far-tail cut-off in chi^2 = -2 ln(value/peak): 1 below CHI2_TAPER_START, a C^1
# smoothstep down to exactly 0 at CHI2_MAX (6.3 sigma).  exp(-16) = 1.1e-7 of the
# component's peak is where the model starts to differ from a Gaussian; at S/N 1000 the
# pixel noise is about 1e-2 of the peak.
CHI2_TAPER_START = 32.0
CHI2_MAX = 40.0
_INV_TAPER = 1.0 / (CHI2_MAX - CHI2_TAPER_START)


@intrinsic
def _int64_bits_as_float64(typingctx, x):
    sig = types.float64(types.int64)

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())

    return sig, codegen


@njit(inline="always", fastmath={"contract"})
def exp_neg(x):
    """exp(x) for ``-700 < x <= 0`` (branch-free; relative error < 4e-10)."""
    y = x * LOG2E
    n = np.int64(y - 0.5)  # truncation toward zero of a negative number: nearest integer
    r = (y - n) * LN2
    p = 1.0 + r * (1.0 + r * (0.5 + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (
        1.0 / 120.0 + r * (1.0 / 720.0 + r * (1.0 / 5040.0 + r * (1.0 / 40320.0))))))))
    return p * _int64_bits_as_float64((n + 1023) << 52)


@njit(inline="always", fastmath={"contract"})
def gauss_kernel(chi2):
    """``exp(-chi2/2)`` with the smooth far-tail cut-off; exactly 0 for ``chi2 >= CHI2_MAX``."""
    c = min(chi2, CHI2_MAX)
    t = min((CHI2_MAX - c) * _INV_TAPER, 1.0)  # >= 0 since c <= CHI2_MAX
    taper = t * t * (3.0 - 2.0 * t)
    return exp_neg(-0.5 * c) * taper


@njit
def _exp_neg_array(x, out):
    for i in range(x.size):
        out[i] = exp_neg(x[i])


@njit
def _gauss_kernel_array(chi2, out):
    for i in range(chi2.size):
        out[i] = gauss_kernel(chi2[i])


def fast_exp(x):
    """Vectorised :func:`exp_neg` over an array (for tests and users); needs ``-700 < x <= 0``."""
    x = np.ascontiguousarray(x, dtype=np.float64).ravel()
    out = np.empty_like(x)
    _exp_neg_array(x, out)
    return out


def tapered_gauss(chi2):
    """Vectorised :func:`gauss_kernel` over an array of chi^2 values."""
    chi2 = np.ascontiguousarray(chi2, dtype=np.float64).ravel()
    out = np.empty_like(chi2)
    _gauss_kernel_array(chi2, out)
    return out
