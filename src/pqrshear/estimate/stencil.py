"""The BA14 fixed point from terms stored on the 3x3 stencil of :mod:`.points`.

The sums over objects of ``Q/P`` and ``QQ^T/P^2 - R/P`` at the nine stencil points are the
*exact* gradient and Hessian of ``L(s) = sum_i ln P_i(s)`` there: 45 numbers.  They are
fitted by least squares with a polynomial of degree 6 in ``t = (s - c)/h`` (27
coefficients, no constant), whose maximum is then found by Newton's method from ``t = 0``
(:func:`pqrshear.estimate.iterate.newton`, the loop the exact iteration uses).  Every
jackknife replicate is fitted and maximised the same way (the fit is linear: one
pseudo-inverse serves all replicates).

Accuracy (shape-only toy: 8,000 objects, intrinsic shapes from the BA prior in ring pairs,
noise 0.1 in g, 200 likelihood samples each; the error is the distance between the stencil
estimate and the exact fixed point of :func:`~pqrshear.estimate.iterate_shear`; stencil
about zero; ``tests/test_stencil.py`` checks the 0.03 and 0.08 cases)::

    |s|     zero-point BA14   degree 6, h=0.01   h=0.02     h=0.03
    0.01    1.6e-6            6e-15              1.3e-13    3.1e-12
    0.02    1.1e-5            5e-13              6.5e-13    7.5e-12
    0.03    3.4e-5            1.2e-11            4.7e-13    1.0e-11
    0.05    1.6e-4            7.1e-10            4.0e-10    7.9e-11
    0.08    5.8e-4            1.5e-8             1.2e-8     7.9e-9

(the "zero-point" column is the single expansion about zero, whose relative bias is about
``1.85 |s|^2``).  With the default ``h = 0.02`` the stencil estimate equals exact
re-expansion to better than 1e-7 in shear for ``|s - c| <= 0.08``, i.e. out to four steps;
the result reports the distance ``reach`` in steps, and beyond :data:`TESTED_REACH` steps
it is flagged ``extrapolated``.  With the per-galaxy jackknife correction the stored terms
are not exact derivatives of one function any more; the same measurement with the
correction on gives the same table to within 10 %.
"""

from __future__ import annotations

import numpy as np

from .iterate import newton
from .linalg import inv2
from .points import STENCIL

__all__ = ["DEGREE", "TESTED_REACH", "monomials", "design_matrix", "fit_coefficients",
           "grad_hess", "stencil_fixed_point"]

DEGREE = 6
#: reach (steps from the centre) within which the fixed point's accuracy was measured
TESTED_REACH = 4.0


def monomials(degree: int = DEGREE) -> list[tuple[int, int]]:
    """Exponents ``(a, b)`` of ``t1^a t2^b`` with ``1 <= a + b <= degree``."""
    return [(a, d - a) for d in range(1, degree + 1) for a in range(d, -1, -1)]


def _pw(x, p):
    x = np.asarray(x, dtype=np.float64)
    return np.where(p >= 0, x ** np.maximum(p, 0), 0.0)


def _basis(t, monos):
    """Gradient (..., 2, m) and Hessian (..., 3, m) of each monomial at ``t`` (..., 2)."""
    t = np.asarray(t, dtype=np.float64)
    a = np.array([m[0] for m in monos], dtype=np.float64)
    b = np.array([m[1] for m in monos], dtype=np.float64)
    t1, t2 = t[..., 0, None], t[..., 1, None]
    g1 = a * _pw(t1, a - 1) * _pw(t2, b)
    g2 = b * _pw(t1, a) * _pw(t2, b - 1)
    h11 = a * (a - 1) * _pw(t1, a - 2) * _pw(t2, b)
    h12 = a * b * _pw(t1, a - 1) * _pw(t2, b - 1)
    h22 = b * (b - 1) * _pw(t1, a) * _pw(t2, b - 2)
    return np.stack([g1, g2], axis=-2), np.stack([h11, h12, h22], axis=-2)


def design_matrix(degree: int = DEGREE) -> np.ndarray:
    """Rows ``dL/dt1, dL/dt2, d2L/dt1^2, d2L/dt1dt2, d2L/dt2^2`` at each stencil node (45, m)."""
    monos = monomials(degree)
    nodes = np.array(STENCIL, dtype=np.float64)
    g, h = _basis(nodes, monos)
    return np.concatenate([g, h], axis=1).reshape(-1, len(monos))


def _targets(sum_qp, sum_curv, step):
    # sum_qp (R, 9, 2), sum_curv (R, 9, 2, 2) -> (R, 45) in t units
    off = 0.5 * (sum_curv[..., 0, 1] + sum_curv[..., 1, 0])
    y = np.stack([step * sum_qp[..., 0], step * sum_qp[..., 1],
                  -step**2 * sum_curv[..., 0, 0], -step**2 * off,
                  -step**2 * sum_curv[..., 1, 1]], axis=-1)
    return y.reshape(y.shape[0], -1)


def fit_coefficients(sum_qp, sum_curv, step: float, degree: int = DEGREE) -> np.ndarray:
    """Least-squares polynomial coefficients (R, m) of ``L(t)`` for R sets of stencil sums.

    Parameters
    ----------
    sum_qp : array_like, shape (R, 9, 2)
        ``sum Q/P`` at the stencil points (in :data:`STENCIL` order).
    sum_curv : array_like, shape (R, 9, 2, 2)
        ``sum QQ^T/P^2 - R/P`` at the same points.
    step : float
        The stencil spacing ``h``.
    """
    sum_qp = np.asarray(sum_qp, dtype=np.float64)
    sum_curv = np.asarray(sum_curv, dtype=np.float64)
    pinv = np.linalg.pinv(design_matrix(degree))
    return _targets(sum_qp, sum_curv, float(step)) @ pinv.T


def grad_hess(coef, t, degree: int = DEGREE):
    """Gradient (R, 2) and Hessian (R, 2, 2) of the polynomials ``coef`` (R, m) at ``t`` (R, 2)."""
    g, h = _basis(t, monomials(degree))
    grad = np.einsum("rkm,rm->rk", g, coef)
    hh = np.einsum("rkm,rm->rk", h, coef)
    hess = np.stack([hh[:, 0], hh[:, 1], hh[:, 1], hh[:, 2]], axis=-1).reshape(-1, 2, 2)
    return grad, hess


def stencil_fixed_point(center, step: float, sum_qp, sum_curv, degree: int = DEGREE,
                        tol: float = 1e-12, max_iter: int = 50, max_step: float = 2.0) -> dict:
    """The BA14 fixed point from stencil sums, for the full sample and its replicates.

    Parameters
    ----------
    center : (float, float)
        Stencil centre ``c``.
    step : float
        Stencil spacing ``h``.
    sum_qp, sum_curv : array_like, shape (R, 9, 2) and (R, 9, 2, 2)
        Stencil sums; row 0 is the full sample, rows 1.. jackknife replicates (or any other
        resamples).
    tol, max_iter, max_step :
        Newton's method in stencil units: stop below a step of ``tol``; at most
        ``max_iter`` steps, each at most ``max_step`` long.

    Returns
    -------
    dict
        ``shear`` (R, 2), ``cov_formal`` (R, 2, 2) (``-`` the inverse Hessian of the fitted
        ``L`` in shear units), ``n_iter``, ``converged`` (R,), ``reach`` (R,): the distance
        of the fixed point from ``c`` in steps (max over components).
    """
    center = np.asarray(center, dtype=np.float64).reshape(2)
    coef = fit_coefficients(sum_qp, sum_curv, step, degree)

    def gh(t, active):
        return grad_hess(coef[active], t, degree)

    t, n_iter, conv = newton(gh, np.zeros((coef.shape[0], 2)), tol, max_iter, max_step)
    _, hess = grad_hess(coef, np.nan_to_num(t), degree)
    shear = center + t * step
    return {"shear": shear, "cov_formal": -inv2(hess / step**2), "n_iter": n_iter,
            "converged": conv & np.all(np.isfinite(t), axis=1),
            "reach": np.max(np.abs(t), axis=1)}
