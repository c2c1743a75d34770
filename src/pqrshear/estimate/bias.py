"""Multiplicative and additive shear bias, ``s_est = (1 + m) s_true + c``, per component.

For one true shear, ``m_k = s_est_k / s_true_k - 1`` on components with a non-zero true
shear, and ``c_k = s_est_k - s_true_k`` on the others (m and c cannot be separated with one
shear); the errors come from the covariance given (use a jackknife over ring pairs, not
the formal ``C``).  For several shears, a weighted straight-line fit per component.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import PqrshearValueError

__all__ = ["BiasResult", "m_and_c", "bias_single", "bias_linear", "quadratic_bias"]


@dataclass(frozen=True)
class BiasResult:
    """m and c per shear component, with errors; NaN where not determined.

    Attributes
    ----------
    m, m_err, c, c_err : ndarray, shape (2,)
    n_shears : int
        Number of true shears used.
    """

    m: np.ndarray
    m_err: np.ndarray
    c: np.ndarray
    c_err: np.ndarray
    n_shears: int

    def m_within(self, n_sigma: float = 3.0) -> bool:
        """True if every determined ``|m|`` is within ``n_sigma`` of zero."""
        ok = np.isfinite(self.m)
        return bool(np.all(np.abs(self.m[ok]) <= n_sigma * self.m_err[ok]))


def _pair(x, name):
    a = np.asarray(x, dtype=np.float64)
    if a.shape != (2,) or not np.all(np.isfinite(a)):
        raise PqrshearValueError(f"{name} must be a finite pair; got {x!r}", value=x)
    return a


def m_and_c(shear_est, err, shear_true):
    """``m`` where the true component is non-zero, ``c`` where it is zero, with errors.

    Parameters
    ----------
    shear_est, err, shear_true : array_like, shape (..., 2)
        Estimates, their standard errors and the true shears.

    Returns
    -------
    m, m_err, c, c_err : ndarray, shape (..., 2)
        ``m_k = est_k / true_k - 1`` (error ``err_k / |true_k|``) and NaN ``c_k`` on
        components with a non-zero true shear; ``c_k = est_k - true_k`` (error ``err_k``)
        and NaN ``m_k`` on the others.
    """
    est = np.asarray(shear_est, dtype=np.float64)
    err = np.asarray(err, dtype=np.float64)
    true = np.asarray(shear_true, dtype=np.float64)
    nz = true != 0.0
    safe = np.where(nz, true, 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        m = np.where(nz, est / safe - 1.0, np.nan)
        m_err = np.where(nz, err / np.abs(safe), np.nan)
    c = np.where(nz, np.nan, est - true)
    c_err = np.where(nz, np.nan, err)
    return m, m_err, c, c_err


def bias_single(shear_est, shear_true, cov) -> BiasResult:
    """m and c from one estimated shear.

    Parameters
    ----------
    shear_est, shear_true : array_like, shape (2,)
    cov : array_like, shape (2, 2) or (2,)
        Covariance of ``shear_est`` (or its standard errors, shape (2,)).

    Returns
    -------
    BiasResult
        ``m_k`` where ``shear_true_k != 0`` (error ``sigma_k / |s_true_k|``), else ``c_k``.
    """
    est = _pair(shear_est, "shear_est")
    true = _pair(shear_true, "shear_true")
    cov = np.asarray(cov, dtype=np.float64)
    if cov.shape == (2, 2):
        err = np.sqrt(np.diag(cov))
    elif cov.shape == (2,):
        err = cov.copy()
    else:
        raise PqrshearValueError(f"cov must have shape (2, 2) or (2,); got {cov.shape}", cov)
    if not np.all(np.isfinite(err)) or np.any(err < 0):
        raise PqrshearValueError("errors must be finite and >= 0", value=err.tolist())
    return BiasResult(*m_and_c(est, err, true), 1)


def bias_linear(shears_est, shears_true, errors=None) -> BiasResult:
    """m and c from a straight-line fit ``est = (1 + m) true + c`` per component.

    Parameters
    ----------
    shears_est, shears_true : array_like, shape (n, 2)
        At least two distinct true values per component.
    errors : array_like, shape (n, 2), optional
        Standard errors of ``shears_est`` (weights ``1/err^2``; the parameter errors are the
        formal ones).  Without them the fit is unweighted and the errors are scaled by the
        residual scatter (needs ``n >= 3``).

    Returns
    -------
    BiasResult
        A component whose true values are all equal gets NaN m and c.
    """
    est = np.asarray(shears_est, dtype=np.float64)
    true = np.asarray(shears_true, dtype=np.float64)
    if est.ndim != 2 or est.shape[1] != 2 or true.shape != est.shape:
        raise PqrshearValueError(
            f"shears must have shape (n, 2); got {est.shape} and {true.shape}",
            value=(est.shape, true.shape),
        )
    n = est.shape[0]
    if errors is None:
        if n < 3:
            raise PqrshearValueError("an unweighted fit needs at least 3 shears", value=n)
        err = np.ones_like(est)
    else:
        err = np.asarray(errors, dtype=np.float64)
        if err.shape != est.shape or not np.all(np.isfinite(err)) or np.any(err <= 0):
            raise PqrshearValueError("errors must have shape (n, 2) and be > 0", value="errors")
    if not (np.all(np.isfinite(est)) and np.all(np.isfinite(true))):
        raise PqrshearValueError("shears must be finite", value="shears")
    m = np.full(2, np.nan)
    m_err = np.full(2, np.nan)
    c = np.full(2, np.nan)
    c_err = np.full(2, np.nan)
    for k in range(2):
        x, y, w = true[:, k], est[:, k], 1.0 / err[:, k] ** 2
        if np.ptp(x) == 0.0:
            continue
        A = np.stack([x, np.ones(n)], axis=1)
        F = A.T @ (w[:, None] * A)
        cov = np.linalg.inv(F)
        slope, icpt = cov @ (A.T @ (w * y))
        if errors is None:
            resid = y - (slope * x + icpt)
            cov = cov * (resid @ resid) / (n - 2)
        m[k], c[k] = slope - 1.0, icpt
        m_err[k], c_err[k] = np.sqrt(cov[0, 0]), np.sqrt(cov[1, 1])
    return BiasResult(m, m_err, c, c_err, n)


def quadratic_bias(g, dm, err=None, quartic: bool = False) -> dict:
    """Weighted least-squares fit of ``dm = a g^2`` (and, with ``quartic``, ``+ b g^4``).

    The bias of the expansion about zero shear is quadratic in the shear (BA14; the paper's
    "1.9 g^2"): fit it to ``dm`` (m about zero, or m about zero minus m about the truth).

    Parameters
    ----------
    g : array_like, shape (n,)
        True shears.
    dm : array_like, shape (n,)
    err : array_like, shape (n,), optional
        Standard errors of ``dm`` (weights ``1/err^2``); unweighted without them.
    quartic : bool
        Fit ``a g^2 + b g^4`` instead.

    Returns
    -------
    dict
        ``a``, ``a_err`` (and ``b``, ``b_err``), ``chi2``, ``dof``; non-finite points are
        left out, and NaN is returned when nothing can be fitted.
    """
    g = np.asarray(g, dtype=np.float64)
    dm = np.asarray(dm, dtype=np.float64)
    w = np.ones_like(g) if err is None else 1.0 / np.asarray(err, dtype=np.float64) ** 2
    ok = np.isfinite(g) & np.isfinite(dm) & np.isfinite(w) & (w > 0)
    x, y, w = g[ok] ** 2, dm[ok], w[ok]
    cols = [x, x * x] if quartic else [x]
    design = np.column_stack(cols) * np.sqrt(w)[:, None]
    out = {"a": np.nan, "a_err": np.nan, "chi2": np.nan, "dof": int(x.size - len(cols))}
    if quartic:
        out.update(b=np.nan, b_err=np.nan)
    if x.size < len(cols) or not np.any(design):
        return out
    fisher = design.T @ design
    if abs(np.linalg.det(fisher)) == 0.0:
        return out
    cov = np.linalg.inv(fisher)
    coef = cov @ design.T @ (y * np.sqrt(w))
    resid = y - np.column_stack(cols) @ coef
    out.update(a=float(coef[0]), a_err=float(np.sqrt(cov[0, 0])),
               chi2=float(np.sum(w * resid**2)))
    if quartic:
        out.update(b=float(coef[1]), b_err=float(np.sqrt(cov[1, 1])))
    return out


def opposite_shear_bias(est_plus: dict, est_minus: dict, shear_true) -> dict:
    """m and c from estimates of the same objects under ``+g`` and ``-g``.

    ``m = (s(+g) - s(-g)) / 2g - 1`` on the components where ``g != 0`` and
    ``c = (s(+g) + s(-g)) / 2``, with a jackknife leaving the same block out of both
    (:func:`~pqrshear.estimate.ensemble.combine_estimates`).

    Parameters
    ----------
    est_plus, est_minus : dict
        Estimates (:func:`~pqrshear.estimate.ensemble.estimate`) made on the same blocks.
    shear_true : array_like, shape (2,)
        ``g``, with some component non-zero.

    Returns
    -------
    dict
        ``m``, ``m_err`` (NaN where ``g = 0``), ``c``, ``c_err`` (each (2,)), ``n_groups``,
        and ``m_fn``: the function of the two shears that gives ``m`` (0 where ``g = 0``),
        for further combinations.
    """
    from .ensemble import combine_estimates

    true = _pair(shear_true, "shear_true")
    nz = true != 0.0
    if not nz.any():
        raise PqrshearValueError("opposite shears need a non-zero shear", value=tuple(true))
    safe = np.where(nz, true, 1.0)

    def m_of(sp, sm):  # 0 where g = 0 (NaN would spoil the jackknife's covariance)
        return np.where(nz, (sp - sm) / (2.0 * safe) - 1.0, 0.0)

    mm = combine_estimates([est_plus, est_minus], m_of)
    cc = combine_estimates([est_plus, est_minus], lambda sp, sm: 0.5 * (sp + sm))
    return {"m": np.where(nz, mm["value"], np.nan),
            "m_err": np.where(nz, np.sqrt(np.abs(np.diag(mm["cov"]))), np.nan),
            "c": cc["value"], "c_err": np.sqrt(np.diag(cc["cov"])),
            "n_groups": mm["n_groups"], "m_fn": m_of}
