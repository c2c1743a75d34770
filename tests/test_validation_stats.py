"""The validation package: its plan is one list of uniquely named runs, and the tables'
statistics recover known m, c and quadratic coefficients (exact data: to rounding)."""

import math
import os

import pytest

from pqrshear.validation import plan, tables
from pqrshear.validation import runs as validation_runs

ROOT = os.path.join(os.path.dirname(__file__), "..")


def _summary(g, m, m_err, m_zero=None, err_zero=None):
    by = {"truth": {"m": [m, None], "m_err": [m_err, None]},
          "zero": {"m": [m if m_zero is None else m_zero, None],
                   "m_err": [m_err if err_zero is None else err_zero, None]}}
    return {"shear_true": [g, 0.0], "by_expand": by, "n_pairs": 100}


def test_two_shears_separate_m_from_c1():
    m, c = 2e-3, 3e-5
    S = {}
    for tag, g, err in (("g002", 0.02, 4e-3), ("g008", 0.08, 1e-3)):
        # the estimate of g1 is (1 + m) g + c: one shear reads it as m + c / g
        S[f"run-{tag}"] = _summary(g, m + c / g, err)
    (m_fit, m_err), (c_fit, c_err) = tables.two_shears(S, "run")
    assert m_fit == pytest.approx(m, abs=1e-12) and c_fit == pytest.approx(c, abs=1e-14)
    # errors of the line through two independent points
    assert m_err == pytest.approx(math.hypot(0.08 * 1e-3, 0.02 * 4e-3) / 0.06, rel=1e-9)
    assert c_err == pytest.approx(math.hypot(0.08 * 0.02 * 4e-3, 0.02 * 0.08 * 1e-3) / 0.06,
                                  rel=1e-9)


def test_quadratic_coefficient_recovers_a_g2():
    a = 1.9
    runs = [_summary(g, 1e-4, 1e-3, m_zero=1e-4 + a * g * g, err_zero=1e-3 * (1 + g))
            for g in (0.01, 0.04, 0.1, 0.2)]
    fit, err, chi2, dof, (a4, _, b4, _, chi2_4) = tables.quadratic_coefficient(runs)
    assert fit == pytest.approx(a, rel=1e-10) and chi2 == pytest.approx(0.0, abs=1e-12)
    assert dof == 3 and a4 == pytest.approx(a, rel=1e-8) and abs(b4) < 1e-6
    assert err > 0 and chi2_4 == pytest.approx(0.0, abs=1e-12)


def test_weighted_mean_and_chi2():
    mean, err, chi2, dof = tables.weighted_mean([(1.0, 1.0), (3.0, 1.0)])
    assert (mean, err, chi2, dof) == (2.0, pytest.approx(1 / math.sqrt(2)), 2.0, 1)
    assert tables.chi2_zero([(1.0, 0.5), (-3.0, 3.0)]) == pytest.approx(5.0)


def test_the_plan_names_every_run_once():
    runs = plan.plan_runs(os.path.join(ROOT, "configs", "paper"),
                          os.path.join(ROOT, "results", "validation"))
    names = [r["name"] for r in runs]
    assert len(names) == len(set(names)) > 250
    assert all(os.path.exists(r["path"]) for r in runs)
    # the sampler's keys added later: old values on the rows run before them only
    rows = {r["name"]: r for r in runs}
    assert rows["fig2-exp-s0010"]["set"]["fit.isample.shuffle"] is False
    assert "fit.isample.shuffle" not in rows["boundary-iso-dev-s0010"]["set"]
    # sigma_m of 1 needs one pair (the fewest a run has)
    assert validation_runs.pairs_for_sigma(os.path.join(ROOT, "results", "validation",
                                             "fig2-exp-s1000"), 1.0) == 1
