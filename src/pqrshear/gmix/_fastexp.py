"""A fast, unbiased exp for the likelihood kernel, written so that LLVM vectorises it.

``exp(x) = 2^n exp(r)``: ``n`` is the nearest integer to ``x log2(e)``, found by adding
``1.5 * 2^52`` (the float addition rounds, and the integer sits in the sum's low mantissa
bits) rather than by a float-to-int conversion, which AVX2 has no vector instruction for
(``math.floor`` or a truncating conversion would leave the loop scalar there: 2.21 against
0.88 ns per exp on an AVX2 machine, ``benchmarks/bench_loglike.py``);
``r = (x log2(e) - n) ln 2`` lies in ``[-ln2/2, ln2/2]``, ``exp(r)`` is the degree-6
polynomial interpolating exp at the Chebyshev nodes of that interval (near-minimax:
relative error below 2.6e-9, oscillating about zero, so unbiased; the step where ``n``
changes is the difference of the errors at the two ends, 3.9e-9; the coefficients are
made by :func:`_chebyshev_coefficients`), and ``2^n`` is built directly as the float64
bit pattern ``(1023 + n) << 52`` from the sum's bits, with integer operations that do
vectorise.  Valid for ``-700 < x <= 0``; callers clamp.
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from .._numba import njit

LOG2E = 1.4426950408889634
LN2 = 0.6931471805599453
# 1.5 * 2^52: adding it to |y| < 2^51 rounds y to an integer in the low mantissa bits
_ROUND = 6755399441055744.0


def _chebyshev_coefficients(degree: int = 6) -> np.ndarray:
    """Power-series coefficients of the Chebyshev interpolant of exp on [-ln2/2, ln2/2]."""
    from numpy.polynomial import chebyshev, polynomial

    half = LN2 / 2
    cheb = chebyshev.Chebyshev.interpolate(np.exp, degree, domain=[-half, half])
    return cheb.convert(kind=polynomial.Polynomial, domain=[-half, half],
                        window=[-half, half]).coef


# _chebyshev_coefficients(6), written out so that numba sees constants
_C0, _C1, _C2, _C3, _C4, _C5, _C6 = (
    1.0,
    1.0000000377162153,
    0.5000000047117972,
    0.16666415514649002,
    0.041666352896198126,
    0.008375126398416404,
    0.001394110846934711)

# far-tail cut-off in chi^2 = -2 ln(value/peak): 1 below CHI2_TAPER_START, a C^1
# smoothstep down to exactly 0 at CHI2_MAX (6.3 sigma).  exp(-16) = 1.1e-7 of the
# component's peak is where the model starts to differ from a Gaussian; at S/N 1000 the
# pixel noise is about 1e-2 of the peak.
CHI2_TAPER_START = 32.0
CHI2_MAX = 40.0
_INV_TAPER = 1.0 / (CHI2_MAX - CHI2_TAPER_START)


@intrinsic
def int64_bits_as_float64(typingctx, x):
    """The float64 whose bits are those of the int64 ``x`` (a cast, no arithmetic)."""
    sig = types.float64(types.int64)

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())

    return sig, codegen


@intrinsic
def _float64_bits_as_int64(typingctx, x):
    sig = types.int64(types.float64)

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.IntType(64))

    return sig, codegen


@njit(inline="always", fastmath={"contract"})
def exp_neg(x):
    """exp(x) for ``-700 < x <= 0`` (branch-free; relative error < 2.6e-9).

    Inlined at numba's IR level, it is compiled with its caller's fastmath flags: a caller
    must not allow ``reassoc`` (or ``fast``), which may fold ``(y + _ROUND) - _ROUND`` to
    ``y`` and so return 2^n without its polynomial.  ``contract`` is safe.
    """
    y = x * LOG2E
    t = y + _ROUND  # rounds y to the nearest integer n, held in t's low mantissa bits
    r = (y - (t - _ROUND)) * LN2
    p = _C0 + r * (_C1 + r * (_C2 + r * (_C3 + r * (_C4 + r * (_C5 + r * _C6)))))
    # t's bits are those of _ROUND plus n; shifted by 52 only n + 1023 survives
    return p * int64_bits_as_float64((_float64_bits_as_int64(t) + 1023) << 52)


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
