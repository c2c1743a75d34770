"""Compiled log-densities of the non-shape priors, encoded as a (6, 3) table.

Row ``i`` describes parameter ``i`` of ``(v, u, g1, g2, T, flux)`` as
``(kind, a, b)``:

- ``NONE`` (0): no prior;
- ``GAUSS`` (1): normal with mean ``a`` and sigma ``b``;
- ``LOGNORMAL`` (2): log-normal with log-mean ``a`` and log-sigma ``b`` (``x > 0``);
- ``FLAT`` (3): uniform on ``[a, b]``.

Normalisation constants are dropped: the samplers only need differences.
"""

from __future__ import annotations

import math

import numpy as np

from .._numba import njit

NONE, GAUSS, LOGNORMAL, FLAT = 0, 1, 2, 3


@njit
def logprior_one(pars, table):
    """Sum of the log-densities (up to constants); ``-inf`` outside a support."""
    lp = 0.0
    for i in range(table.shape[0]):
        kind = int(table[i, 0])
        a = table[i, 1]
        b = table[i, 2]
        x = pars[i]
        if kind == GAUSS:
            d = (x - a) / b
            lp -= 0.5 * d * d
        elif kind == LOGNORMAL:
            if not x > 0.0:
                return -np.inf
            lx = math.log(x)
            d = (lx - a) / b
            lp -= 0.5 * d * d + lx
        elif kind == FLAT:
            if not (x >= a and x <= b):
                return -np.inf
    return lp


@njit
def logprior_batch(pars, table, out):
    for n in range(pars.shape[0]):
        out[n] = logprior_one(pars[n], table)


@njit
def n_residuals(table):
    n = 0
    for i in range(table.shape[0]):
        if int(table[i, 0]) != NONE:
            n += 1
    return n


@njit
def _lognormal_lp(x, a, b):
    lx = math.log(x)
    d = (lx - a) / b
    return -0.5 * d * d - lx


@njit
def prior_residuals(pars, table, res, dres):
    """LM residuals ``r`` with ``-r^2/2 = ln p - ln p_max`` and ``dr/dpar``.

    ``res`` (nres,) and ``dres`` (nres, 6) are overwritten, rows in parameter order for
    the parameters that have a prior.  Outside a support the residual is large and grows
    linearly, so LM is pushed back inside.
    """
    k = 0
    dres[:, :] = 0.0
    for i in range(table.shape[0]):
        kind = int(table[i, 0])
        if kind == NONE:
            continue
        a = table[i, 1]
        b = table[i, 2]
        x = pars[i]
        if kind == GAUSS:
            res[k] = (x - a) / b
            dres[k, i] = 1.0 / b
        elif kind == LOGNORMAL:
            mode = math.exp(a - b * b)
            if x <= 0.0:
                res[k] = -1e3 * (1.0 + (mode - x) / mode)
                dres[k, i] = 1e3 / mode
            else:
                lmax = _lognormal_lp(mode, a, b)
                r2 = 2.0 * (lmax - _lognormal_lp(x, a, b))
                r = math.sqrt(max(r2, 0.0))
                if x < mode:
                    r = -r
                lpd = -(math.log(x) - a) / (b * b * x) - 1.0 / x
                if abs(r) > 1e-6:
                    dres[k, i] = -lpd / r
                else:
                    # the limit at the mode: sqrt(-d^2 ln p / dx^2)
                    dres[k, i] = 1.0 / (b * mode)
                res[k] = r
        else:  # FLAT
            if x < a:
                res[k] = (x - a) * 1e3
                dres[k, i] = 1e3
            elif x > b:
                res[k] = (x - b) * 1e3
                dres[k, i] = 1e3
            else:
                res[k] = 0.0
        k += 1
