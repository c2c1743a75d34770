"""Derive and check the closed-form P, Q, R of the BA14 prior under shear (sympy).

Run:  PYTHONPATH=src python scripts/derive_pqr.py

It checks, symbolically, the identities used by ``pqrshear.priors._shape_kernels``:

1. ``1 - |g0|^2 = (1 - |g|^2)(1 - |s|^2) / D`` with ``D = |1 - conj(s) g|^2``
   ``= 1 - 2 s.g + |s|^2 |g|^2``, so ``P(g|s) = (1-G)^2 (1-S)^4 D^-4 exp(-|g0|^2/(2 sigma^2))``;
2. ``|g0|^2 = |g - s|^2 / D``;
3. at ``s = 0``: ``Q = g P0 (1 - G + 8 sigma^2) / sigma^2`` and
   ``R(g = 0) = -(1 + 8 sigma^2) / sigma^2 I`` (the closed forms quoted in FACTS.md);

and then compares the compiled kernel with sympy's derivatives of the *definition*
``P0(g0) (1-|s|^2)^2 / |1 - conj(s) g|^4`` at random points (50-digit arithmetic).

4. The full prior (``pqrshear.priors.full``, size variable ``area``): the size factor
   ``W = p_T(T0) (dT0/dT) / p_T(T)`` with ``T0 = T f(|g0|^2) / f(|g|^2)``,
   ``f(x) = (1 + x)/(1 - x)`` and a log-normal ``p_T``, written from the definition
   (``2 sqrt(det M)`` kept by the shear), times the BA density: the compiled P, Q, R of
   :class:`~pqrshear.priors.FullPrior` against sympy's derivatives at random points.

Exits non-zero on any failure.
"""

from __future__ import annotations

import sys

import numpy as np
import sympy as sp

from pqrshear.priors import BAPrior, FullPrior, LogNormalPrior


def main() -> int:
    g1, g2, s1, s2 = sp.symbols("g1 g2 s1 s2", real=True)
    sigma = sp.symbols("sigma", positive=True)
    g = g1 + sp.I * g2
    s = s1 + sp.I * s2
    den = 1 - sp.conjugate(s) * g
    g0 = (g - s) / den
    absden2 = sp.expand(den * sp.conjugate(den))
    num2 = sp.expand((g - s) * sp.conjugate(g - s))
    G = g1**2 + g2**2
    S = s1**2 + s2**2
    D = 1 - 2 * (s1 * g1 + s2 * g2) + S * G

    ok = True

    def check(name, expr):
        nonlocal ok
        res = sp.simplify(sp.expand(expr))
        good = res == 0
        ok &= good
        print(f"{'ok ' if good else 'FAIL'} {name}: residual {res}")

    check("D = |1 - conj(s) g|^2", absden2 - D)
    check("|g - s|^2 = N", num2 - ((g1 - s1) ** 2 + (g2 - s2) ** 2))
    check("|g0|^2 D = N", sp.cancel(g0 * sp.conjugate(g0) * absden2) - num2)
    # 1 - |g0|^2 = (D - N) / D; the identity is D - N = (1 - G)(1 - S)
    check("D - N = (1 - G)(1 - S)", D - ((g1 - s1) ** 2 + (g2 - s2) ** 2) - (1 - G) * (1 - S))

    # the definition, written with real quantities
    u = ((g1 - s1) ** 2 + (g2 - s2) ** 2) / D
    p_def = (1 - u) ** 2 * sp.exp(-u / (2 * sigma**2)) * (1 - S) ** 2 / D**2
    p_closed = (1 - G) ** 2 * (1 - S) ** 4 / D**4 * sp.exp(-u / (2 * sigma**2))
    check("definition = closed form", sp.simplify(p_def / p_closed) - 1)

    # s = 0 closed forms from FACTS.md
    p0 = (1 - G) ** 2 * sp.exp(-G / (2 * sigma**2))
    at0 = {s1: 0, s2: 0}
    q1 = sp.diff(p_def, s1).subs(at0)
    check("Q1(s=0) = g1 P0 (1 - G + 8 sigma^2)/sigma^2",
          q1 - g1 * p0 * (1 - G + 8 * sigma**2) / sigma**2)
    r11 = sp.diff(p_def, s1, 2).subs(at0).subs({g1: 0, g2: 0})
    r12 = sp.diff(p_def, s1, s2).subs(at0).subs({g1: 0, g2: 0})
    check("R11(g=0, s=0) = -(1 + 8 sigma^2)/sigma^2", r11 + (1 + 8 * sigma**2) / sigma**2)
    check("R12(g=0, s=0) = 0", r12)

    # numerical comparison of the kernel with sympy's derivatives of the definition
    names = (g1, g2, s1, s2, sigma)
    derivs = [p_def, sp.diff(p_def, s1), sp.diff(p_def, s2), sp.diff(p_def, s1, 2),
              sp.diff(p_def, s1, s2), sp.diff(p_def, s2, 2)]
    funcs = [sp.lambdify(names, d, modules="mpmath") for d in derivs]
    import mpmath

    mpmath.mp.dps = 50
    rng = np.random.default_rng(20140101)
    worst = 0.0
    for _ in range(200):
        r = 0.95 * np.sqrt(rng.random())
        phi = rng.uniform(0, 2 * np.pi)
        x, y = r * np.cos(phi), r * np.sin(phi)
        a, b = rng.uniform(-0.3, 0.3, 2)
        sig = rng.uniform(0.1, 0.6)
        P, Q, R = BAPrior(sig).pqr([x], [y], a, b)
        ref = [float(f(x, y, a, b, sig)) for f in funcs]
        got = [P[0], Q[0, 0], Q[0, 1], R[0, 0, 0], R[0, 0, 1], R[0, 1, 1]]
        # each derivative compared on the scale of its own order (P, |Q|, |R|)
        qs = np.hypot(ref[1], ref[2])
        scales = [abs(ref[0]), qs, qs] + [max(map(abs, ref[3:]))] * 3
        for gv, rv, sc in zip(got, ref, scales, strict=True):
            if sc > 0:
                worst = max(worst, abs(gv - rv) / sc)
    good = worst < 1e-12
    ok &= good
    print(f"{'ok ' if good else 'FAIL'} kernel vs sympy at 200 random points: "
          f"worst scaled error {worst:.2e}")

    # 4. the full prior with an area-preserving size: T0 from the determinant size
    T, mu, ls = sp.symbols("T mu ls", positive=True)
    f_of = lambda x: (1 + x) / (1 - x)  # noqa: E731 - trace / determinant size
    T_det = T / f_of(G)
    T0 = T_det * f_of(u)

    def lognormal(x):
        return sp.exp(-(sp.log(x) - mu) ** 2 / (2 * ls**2)) / x

    w_def = lognormal(T0) * sp.diff(T0, T) / lognormal(T)
    full = p_def * w_def
    names = (g1, g2, s1, s2, sigma, T, mu, ls)
    derivs = [full, sp.diff(full, s1), sp.diff(full, s2), sp.diff(full, s1, 2),
              sp.diff(full, s1, s2), sp.diff(full, s2, 2)]
    funcs = [sp.lambdify(names, d, modules="mpmath") for d in derivs]
    worst = 0.0
    for _ in range(100):
        r = 0.9 * np.sqrt(rng.random())
        phi = rng.uniform(0, 2 * np.pi)
        x, y = r * np.cos(phi), r * np.sin(phi)
        a, b = rng.uniform(-0.2, 0.2, 2)
        sig = rng.uniform(0.15, 0.5)
        t_mean, t_sd, t = rng.uniform(2.0, 8.0), rng.uniform(0.3, 3.0), rng.uniform(0.5, 12)
        size = LogNormalPrior(t_mean, t_sd)
        P, Q, R = FullPrior(BAPrior(sig), size, "area").pqr([x], [y], [t], a, b)
        ref = [float(fn(x, y, a, b, sig, t, size.logmean, size.logsigma)) for fn in funcs]
        got = [P[0], Q[0, 0], Q[0, 1], R[0, 0, 0], R[0, 0, 1], R[0, 1, 1]]
        qs = np.hypot(ref[1], ref[2])
        scales = [abs(ref[0]), qs, qs] + [max(map(abs, ref[3:]))] * 3
        for gv, rv, sc in zip(got, ref, scales, strict=True):
            if sc > 0:
                worst = max(worst, abs(gv - rv) / sc)
    good = worst < 1e-11
    ok &= good
    print(f"{'ok ' if good else 'FAIL'} full prior (area size) kernel vs sympy at 100 "
          f"random points: worst scaled error {worst:.2e}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
