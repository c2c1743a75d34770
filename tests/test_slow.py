"""Slow tier (``pytest --runslow``): whole committed low-S/N validation points measured again.

Every task of ``results/validation/fig2-exp-s0015`` (16,000 noise-cancelled exp ring pairs
at S/N 15, about 4 core-minutes) is run again from the committed configuration into a
fresh directory.  The partial sums must equal the committed ones up to floating-point
differences between CPUs, and the summary's m and its error must equal the committed
summary's to 1e-9: the committed Figure 2 point is what this code measures, not a number
typed once.  The default suite re-derives one task of two other points
(``tests/test_validation_point.py``).
"""

import json
import os

import numpy as np
import pytest

from pqrshear.campaign import CampaignDir, run_campaign, summarize

RESULTS = os.path.join(os.path.dirname(__file__), "..", "results", "validation")


@pytest.mark.slow
@pytest.mark.parametrize("name", ["fig2-exp-s0015"])
def test_committed_low_s2n_point_is_reproduced(name, tmp_path):
    src = CampaignDir(os.path.join(RESULTS, name))
    cfg = src.config()
    report = run_campaign(cfg, tmp_path / name, progress=False)
    assert report.complete
    new = CampaignDir(tmp_path / name)
    for k in src.done_indices():
        a, b = src.read_task(k).sums, new.read_task(k).sums
        np.testing.assert_array_equal(a.n_used, b.n_used)
        np.testing.assert_allclose(b.sum_qp, a.sum_qp, rtol=1e-6,
                                   atol=1e-9 * np.abs(a.sum_qp).max())
        np.testing.assert_allclose(b.sum_curv, a.sum_curv, rtol=1e-6)
    with open(os.path.join(src.path, "summary.json")) as fh:
        old = json.load(fh)
    s = summarize(tmp_path / name, write=False)
    for key in ("m", "m_err"):
        np.testing.assert_allclose(s[key][0], old[key][0], rtol=0, atol=1e-9)
