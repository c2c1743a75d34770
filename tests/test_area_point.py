"""Area-preserving shear: one committed full-prior point re-derived, with its negative control.

The first four tasks (1000 noise-cancelled exp ring pairs at S/N 23, about 20 core-seconds)
of ``results/validation/area-exp-s0023`` are measured again from the committed
configuration: the partial sums must equal the committed ones up to floating-point
differences between CPUs.  The same likelihood samples then go through the paper's
shape-only P, Q, R (``prior.size: T``): on the same galaxies its m is higher by about
+0.026 (the committed 4000-pair ``size-area-exp-s0023`` against ``size-T-exp-s0023``),
which the paired error at 1000 pairs (measured 5.7e-3: the two priors weigh each
galaxy's samples differently) resolves at about four sigma.
"""

import functools
import json
import os

import numpy as np

from helpers import assert_sums_rerun
from pqrshear.campaign import CampaignDir, run_task
from pqrshear.campaign.task import measure_pair
from pqrshear.estimate import CENTER_INDEX, combine_estimates, estimate_at_point
from pqrshear.estimate.sums import BlockSums

RESULTS = os.path.join(os.path.dirname(__file__), "..", "results", "validation")
NAME = "area-exp-s0023"


@functools.cache
def _rederive():
    store = CampaignDir(os.path.join(RESULTS, NAME))
    cfg = store.config()
    assert cfg.size_variable == "area" and cfg.sim.size_under_shear == "area"
    cache = {}

    def recording(config, pair_id, rng):
        cache[pair_id] = measure_pair(config, pair_id, rng)
        return cache[pair_id]

    tasks = store.tasks(cfg)[:4]
    full = [run_task(cfg, t, measure=recording) for t in tasks]
    shape_cfg = cfg.replace(**{"prior.size": "T"})
    shape_only = [run_task(shape_cfg, t, measure=lambda c, pid, rng: cache[pid])
                  for t in tasks]
    return store, full, shape_only


def _m(sums, g_true):
    est = estimate_at_point(sums, CENTER_INDEX)
    return est, est["shear"][0] / g_true - 1, np.sqrt(est["cov"][0][0]) / g_true


def test_committed_area_sums_reproduced():
    store, full, _ = _rederive()
    for k, out in enumerate(full):
        committed = store.read_task(k).sums
        assert_sums_rerun(out.sums, committed, min_same=0.25)  # S/N 23: see helpers


def test_full_prior_unbiased_and_shape_only_prior_biased_on_the_same_galaxies():
    store, full, shape_only = _rederive()
    with open(os.path.join(store.path, "summary.json")) as fh:
        summary = json.load(fh)
    g = summary["shear_true"][0]
    a = BlockSums.concat([o.sums for o in full])
    b = BlockSums.concat([o.sums for o in shape_only])
    est_a, m_a, err_a = _m(a, g)
    est_b, m_b, _ = _m(b, g)
    # the full prior: consistent with zero (and with the whole committed point)
    assert abs(m_a) < 4 * err_a, (m_a, err_a)
    # the shape-only prior on the same samples: higher by ~0.026 (paired error ~6e-3)
    diff = combine_estimates([est_b, est_a], lambda x, y: (x - y) / g)
    d, d_err = diff["value"][0], np.sqrt(diff["cov"][0, 0])
    assert d_err < 8e-3
    assert d > 3 * d_err and d > 0.01, (d, d_err)
