"""Re-derive one committed validation point and check it against its committed summary.

The point is ``results/validation/fig2-exp-s1000`` (exp, S/N 1000, shear 0.08, the fast
sampler, noise-cancelled pairs).  Its first task (250 ring pairs) is measured again from
its committed configuration: the partial sums must equal the committed ones up to
floating-point differences between CPUs (same code, same seeds), and the m of that task
must agree with the whole point's committed m within the error of a subset (nested
samples: sigma^2 = sigma_task^2 - sigma_all^2).
"""

import json
import os

import numpy as np
import pytest

from pqrshear.campaign import CampaignDir, run_task
from pqrshear.campaign.expansion import CENTER_INDEX, estimate_at_point

POINT = os.path.join(os.path.dirname(__file__), "..", "results", "validation",
                     "fig2-exp-s1000")


@pytest.fixture(scope="module")
def rederived():
    store = CampaignDir(POINT)
    cfg = store.config()
    task = store.tasks(cfg)[0]
    return store, run_task(cfg, task)


def test_partial_sums_reproduced(rederived):
    store, out = rederived
    committed = store.read_task(0).sums
    np.testing.assert_array_equal(out.sums.n_used, committed.n_used)
    np.testing.assert_array_equal(out.sums.n_objects, committed.n_objects)
    scale = np.abs(committed.sum_qp).max()
    np.testing.assert_allclose(out.sums.sum_qp, committed.sum_qp, rtol=1e-6,
                               atol=1e-9 * scale)
    np.testing.assert_allclose(out.sums.sum_curv, committed.sum_curv, rtol=1e-6)


def test_m_agrees_with_committed_summary(rederived):
    _, out = rederived
    with open(os.path.join(POINT, "summary.json")) as fh:
        summary = json.load(fh)
    truth = summary["by_expand"]["truth"]
    g_true = summary["shear_true"][0]
    est = estimate_at_point(out.sums, CENTER_INDEX)
    m_task = est["shear"][0] / g_true - 1
    err_task = np.sqrt(est["cov"][0][0]) / g_true
    m_all, err_all = truth["m"][0], truth["m_err"][0]
    sigma = np.sqrt(max(err_task**2 - err_all**2, 0.25 * err_task**2))
    assert abs(m_task - m_all) < 4 * sigma
    # the check can fail: a 1 % error in m is tens of sigma here
    assert abs(m_task + 0.01 - m_all) > 4 * sigma
