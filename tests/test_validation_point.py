"""Re-derive committed validation points and check them against their committed summaries.

The points are ``results/validation/fig2-exp-s1000`` (exp, S/N 1000, shear 0.08, the fast
sampler, noise-cancelled pairs), ``fig1pix-exp-g010`` (zero noise, shear 0.1, the
pixel's box in the PSF), ``epochs-n4-exp-s0015`` (4 exposures per galaxy) and the GalSim
rows ``wcs-moffat35-exp-g008`` and ``mask-moffat35-exp-g008`` (a sheared WCS per pair,
and masks): the random streams of every simulated exposure are guarded too.  The first
task of each is measured again from its committed configuration (of the 4-exposure point, the
first half of it: its first 5 of 10 blocks, which every pair's own random stream and the
blocks of consecutive pairs make a task of their own): the partial sums must equal the
committed ones up to floating-point differences between CPUs (same code, same seeds;
``helpers.assert_sums_rerun``).  For the first two, whose tasks are precise enough,
the m of that task must agree with the whole point's committed m within the error of a
subset (nested samples: sigma^2 = sigma_task^2 - sigma_all^2).
"""

import dataclasses
import functools
import json
import os

import numpy as np
import pytest

from helpers import assert_sums_rerun
from pqrshear.campaign import CampaignDir, run_task
from pqrshear.campaign.plan import Task
from pqrshear.estimate import CENTER_INDEX, estimate_at_point

RESULTS = os.path.join(os.path.dirname(__file__), "..", "results", "validation")
POINTS = ("fig2-exp-s1000", "fig1pix-exp-g010", "epochs-n4-exp-s0015", "wcs-moffat35-exp-g008",
          "mask-moffat35-exp-g008")
#: points measured again on their first blocks only (4 exposures a galaxy: the costliest)
PART_BLOCKS = {"epochs-n4-exp-s0015": 5}


def _first_blocks(cfg, task, blocks):
    """Task 0's first ``blocks`` blocks as a task of their own, and its configuration."""
    # block b of a task holds its pairs b n / B .. (b + 1) n / B - 1: its first blocks
    # are a task of their own with that many blocks, and every pair has its own stream
    per_block, rest = divmod(task.n_pairs, cfg.estimate.blocks_per_task)
    assert rest == 0 and blocks < cfg.estimate.blocks_per_task
    return (cfg.replace(**{"estimate.blocks_per_task": blocks}),
            Task(task.index, task.first_pair, per_block * blocks))


@functools.cache
def _rederive(name):
    store = CampaignDir(os.path.join(RESULTS, name))
    cfg = store.config()
    task = store.tasks(cfg)[0]
    blocks = PART_BLOCKS.get(name)
    if blocks is not None:
        cfg, task = _first_blocks(cfg, task, blocks)
    return store, run_task(cfg, task)


def _committed(store, n_blocks):
    """The committed sums of task 0, its first ``n_blocks`` blocks."""
    sums = store.read_task(0).sums
    return dataclasses.replace(sums, **{f.name: getattr(sums, f.name)[:n_blocks]
                                        for f in dataclasses.fields(sums) if f.name != "points"})


@pytest.fixture(scope="module", params=POINTS)
def rederived(request):
    return _rederive(request.param)


def test_partial_sums_reproduced(rederived):
    store, out = rederived
    committed = _committed(store, out.sums.n_blocks)
    assert out.sums.n_blocks == PART_BLOCKS.get(os.path.basename(store.path), 10)
    np.testing.assert_array_equal(out.sums.n_objects, committed.n_objects)
    assert_sums_rerun(out.sums, committed)


def test_a_change_of_the_science_is_caught():
    """The rerun check fails when the science changes: the importance samples shuffled
    (a different random stream after each fit) move every block (here the first 2 of 10:
    unchanged, they pass)."""
    store = CampaignDir(os.path.join(RESULTS, "fig2-exp-s1000"))
    committed = _committed(store, 2)
    for shuffle in (False, True):  # the same blocks pass unchanged
        cfg = store.config()
        cfg, task = _first_blocks(cfg.replace(**{"fit.isample.shuffle": shuffle}),
                                  store.tasks(cfg)[0], 2)
        out = run_task(cfg, task)
        assert out.sums.n_blocks == 2
        if not shuffle:
            assert_sums_rerun(out.sums, committed)
    with pytest.raises(AssertionError):
        assert_sums_rerun(out.sums, committed)


def _task_m(out, summary):
    g_true = summary["shear_true"][0]
    est = estimate_at_point(out.sums, CENTER_INDEX)
    return est["shear"][0] / g_true - 1, np.sqrt(est["cov"][0][0]) / g_true


@pytest.mark.parametrize("name", POINTS[:2])  # precise enough for the 1 % control
def test_m_agrees_with_committed_summary(name):
    store, out = _rederive(name)
    with open(os.path.join(store.path, "summary.json")) as fh:
        summary = json.load(fh)
    truth = summary["by_expand"]["truth"]
    m_task, err_task = _task_m(out, summary)
    m_all, err_all = truth["m"][0], truth["m_err"][0]
    sigma = np.sqrt(max(err_task**2 - err_all**2, 0.25 * err_task**2))
    assert abs(m_task - m_all) < 4 * sigma
    # the check can fail: a 1 % error in m is tens of sigma here
    assert abs(m_task + 0.01 - m_all) > 4 * sigma


def test_pixel_box_removes_the_zero_noise_bias():
    store, out = _rederive("fig1pix-exp-g010")
    with open(os.path.join(store.path, "summary.json")) as fh:
        summary = json.load(fh)
    m_task, err_task = _task_m(out, summary)
    assert abs(m_task) < 4 * err_task
    # the paper's fit on the same shear sits at about -8.5e-4, many task sigmas away
    with open(os.path.join(RESULTS, "fig1-exp-g010", "summary.json")) as fh:
        paper = json.load(fh)["by_expand"]["truth"]["m"][0]
    assert abs(paper) > 8 * err_task
