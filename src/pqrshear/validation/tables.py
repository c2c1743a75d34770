"""The statistics of the validation tables, from committed campaign summaries.

A summary is the dict :func:`pqrshear.campaign.summarize` writes (``summary.json``); its
``by_expand[EXPAND]`` holds m and c per component with their jackknife errors.  The fits
across runs are :mod:`pqrshear.estimate`'s: the quadratic bias of the expansion about zero
(:func:`~pqrshear.estimate.quadratic_bias`) and m and c from two shears
(:func:`~pqrshear.estimate.bias_linear`); what is left here is the inverse-variance mean
of several runs' m and the chi^2 of points against zero.  ``scripts/validation_table.py``
writes the tables and the quoted numbers of the docs with them.
"""

from __future__ import annotations

import numpy as np

from ..estimate import bias_linear, quadratic_bias

__all__ = ["m_about", "c2_about", "core_hours", "sigmas", "weighted_mean", "chi2_zero",
           "quadratic_coefficient", "two_shears", "pairs_ratio"]


def m_about(summary: dict, expand: str = "truth") -> tuple[float, float]:
    """``(m1, m1_err)`` of a run, expanded about ``expand`` (zero, truth, iterate ...)."""
    e = summary["by_expand"][expand]
    return e["m"][0], e["m_err"][0]


def c2_about(summary: dict, expand: str = "truth") -> tuple[float, float]:
    """``(c2, c2_err)`` of a run (a shear along g1 leaves c2 free)."""
    e = summary["by_expand"][expand]
    return e["c"][1], e["c_err"][1]


def core_hours(summary: dict) -> float:
    """The run's core-hours."""
    return summary["cpu_seconds"] / 3600.0


def sigmas(summary: dict) -> str:
    """m about the truth in units of its error, as text (one decimal)."""
    m, e = m_about(summary)
    return f"{m / e:.1f}"


def weighted_mean(values) -> tuple[float, float, float, int]:
    """Inverse-variance mean of ``(m, err)`` pairs: mean, error, chi^2, degrees of freedom."""
    m, e = np.array(values).T
    w = 1 / e**2
    mean = np.sum(w * m) / np.sum(w)
    return mean, 1 / np.sqrt(np.sum(w)), float(np.sum(w * (m - mean) ** 2)), len(m) - 1


def chi2_zero(values) -> float:
    """chi^2 of ``(m, err)`` pairs against zero."""
    return float(sum((m / e) ** 2 for m, e in values))


def quadratic_coefficient(runs):
    """Fit ``m_zero - m_truth = a g^2`` over the Figure 1 runs (weights from the error of
    ``m_zero``), and ``a4 g^2 + b4 g^4``.

    Returns
    -------
    tuple
        ``a, a_err, chi2, dof, (a4, a4_err, b4, b4_err, chi2_4)``.
    """
    g, d, e = [], [], []
    for s in runs:
        mz, ez = m_about(s, "zero")
        mt, _ = m_about(s, "truth")
        g.append(s["shear_true"][0])
        d.append(mz - mt)
        e.append(ez)
    fit = quadratic_bias(g, d, e)
    fit4 = quadratic_bias(g, d, e, quartic=True)
    quartic = (fit4["a"], fit4["a_err"], fit4["b"], fit4["b_err"], fit4["chi2"])
    return fit["a"], fit["a_err"], fit["chi2"], fit["dof"], quartic


def two_shears(summaries: dict, stem: str):
    """m and c1 from the g1 rows at shears 0.02 and 0.08 (``STEM-g002``, ``STEM-g008``):
    a single shear along g1 cannot tell c1 from m, two can (the straight line through
    both, :func:`~pqrshear.estimate.bias_linear`).  The errors are combined as if
    independent; the two rows share their first pairs' galaxies (one seed), so they are
    approximate.

    Returns
    -------
    tuple
        ``(m1, m1_err), (c1, c1_err)``.
    """
    rows = [summaries[f"{stem}-{g}"] for g in ("g002", "g008")]
    true = np.array([[s["shear_true"][0], 0.0] for s in rows])
    est, err = [], []
    for s, (g, _) in zip(rows, true, strict=True):
        m, m_err = m_about(s)
        est.append([g * (1.0 + m), 0.0])  # the measured g1
        err.append([g * m_err, 1.0])      # the g2 column is not fitted (one true value)
    fit = bias_linear(np.array(est), true, np.array(err))
    return (fit.m[0], fit.m_err[0]), (fit.c[0], fit.c_err[0])


def pairs_ratio(summaries: dict, a: str, b: str, count: str = "n_pairs") -> float:
    """sigma_m^2 x ``count`` (pairs or objects) of run ``a`` over run ``b``'s: how many
    times the pairs ``a`` needs for ``b``'s sigma_m."""
    ea, eb = m_about(summaries[a])[1], m_about(summaries[b])[1]
    return (ea**2 * summaries[a][count]) / (eb**2 * summaries[b][count])
