"""scripts/ratio_bias.py: the same galaxies and terms as a campaign, and its estimator."""

from __future__ import annotations

import json
import os
import sys

import numpy as np
import pytest

from pqrshear.campaign.plan import Task
from pqrshear.campaign.task import run_task
from pqrshear.estimate import PQRSums
from pqrshear.estimate.points import CENTER_INDEX
from pqrshear.flags import flag_mask

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "scripts"))

import ratio_bias  # noqa: E402


def test_pool_sums_are_the_campaigns_on_the_same_pairs():
    """The whole pool's sums are those of a campaign task of the same configuration: the
    same galaxies, noise, fits and per-galaxy terms at the truth."""
    pool, n = 200, 3
    cfg = ratio_bias.config_for("fig2box-exp-s0015", pool)
    out = ratio_bias._chunk((cfg, 4, 0, n))
    rows = run_task(cfg, Task(0, 0, n)).rows
    rejected = (rows["flags"] & flag_mask(cfg.estimate.drop_flags)) != 0
    campaign = PQRSums.from_terms(rows["qp"][:, CENTER_INDEX], rows["curv"][:, CENTER_INDEX],
                                  rows["usable"][:, CENTER_INDEX] & ~rejected,
                                  pair_ids=rows["pair_id"])
    whole = PQRSums.from_dict(out["jackknife"][0])
    assert whole.n_used == campaign.n_used == 2 * n
    np.testing.assert_allclose(whole.sum_qp, campaign.sum_qp, rtol=1e-12)
    np.testing.assert_allclose(whole.sum_curv, campaign.sum_curv, rtol=1e-12)
    # the order of the samples changes the corrected terms
    shuffled = PQRSums.from_dict(out["jackknife_shuffled"][0])
    assert not np.allclose(shuffled.sum_qp, whole.sum_qp)
    # the subsets are other sums: the estimator has something to measure
    sub = PQRSums.from_dict(out["jackknife"][1])
    assert not np.allclose(sub.sum_qp, whole.sum_qp)


def _write(tmp_path, chunk_ms, g=0.08):
    """Chunks whose pool and subsets give m values ``chunk_ms[i] = (m_pool, m_1 .. m_K)``
    (one galaxy's worth of curvature each)."""
    with open(tmp_path / ratio_bias.CONFIG_NAME, "w") as fh:
        json.dump({"shear": [g, 0.0], "pool": 4, "split": len(chunk_ms[0]) - 1}, fh)
    for i, ms in enumerate(chunk_ms):
        sums = [PQRSums(np.array([g * (1 + m), 0.0]), np.eye(2), 1, 0).to_dict() for m in ms]
        with open(tmp_path / f"chunk-{i:05d}.json", "w") as fh:
            json.dump({"first_pair": i, "n_pairs": 1, "nlike": 10,
                       **{c: sums for c in ratio_bias.VARIANTS}}, fh)


def test_report_is_mean_of_subsets_minus_pool(tmp_path):
    _write(tmp_path, [(0.01, 0.012, 0.014)] * 3)
    r = ratio_bias.report(str(tmp_path))
    for corr in ratio_bias.VARIANTS:
        assert r[corr]["b"] == pytest.approx(0.003, abs=1e-12)
        assert r[corr]["b_err"] == pytest.approx(0.0, abs=1e-12)   # identical chunks
    assert r["n_pairs"] == 3 and r["nlike"] == 30
    assert r["plain-jackknife"]["subsets"] == pytest.approx(0.0, abs=1e-12)


def test_report_error_follows_the_scatter_of_chunks(tmp_path):
    """Chunks with b = 0.001 and 0.003 alternately: b = 0.002, and the delete-one error of a
    mean of n equal-weight chunks is the standard error, 0.001 / sqrt(n - 1)."""
    n = 10
    _write(tmp_path, [(0.0, 0.001 if i % 2 else 0.003, 0.001 if i % 2 else 0.003)
                      for i in range(n)])
    r = ratio_bias.report(str(tmp_path))["plain"]
    assert r["b"] == pytest.approx(0.002, abs=1e-12)
    assert r["b_err"] == pytest.approx(0.001 / np.sqrt(n - 1), rel=1e-9)


@pytest.mark.parametrize("split", [1, 4])
def test_cuts_partition_the_pool_in_draw_order_and_shuffled(split):
    n = 1003
    drawn, shuffled = ratio_bias.cuts(n, split, np.random.default_rng(1))
    assert len(drawn) == len(shuffled) == split + 1
    np.testing.assert_array_equal(drawn[0], np.arange(n))
    # the subsets partition the pool, each in the order drawn
    np.testing.assert_array_equal(np.sort(np.concatenate(drawn[1:])), np.arange(n))
    assert all(np.all(np.diff(d) > 0) for d in drawn)
    for d, s in zip(drawn, shuffled, strict=True):
        np.testing.assert_array_equal(np.sort(s), d)  # the same samples ...
        assert not np.array_equal(s, d)                # ... in another order
    # deterministic for a given generator
    again = ratio_bias.cuts(n, split, np.random.default_rng(1))
    assert all(np.array_equal(a, b) for a, b in zip(shuffled, again[1], strict=True))


def test_bad_arguments_are_named(tmp_path):
    for argv, words in (
            (["--model", "exp", "--row", "fig2box-exp-s0015"], "not both"),
            (["--row", "no-such-row", "--out", str(tmp_path / "a")], "no plan row"),
            (["--model", "exp", "--set", "sim.s2n=20"], "--set needs --out"),
            (["--model", "exp", "--pairs", "150", "--chunk", "100"], "multiple of --chunk"),
            (["--model", "exp", "--pool", "5", "--split", "4"], "2 samples per subset"),
            (["--report", "--out", str(tmp_path)], "not a ratio_bias run"),
            (["--row", "fig2box-exp-s0015", "--set", "fit.sampler=emcee", "--out",
              str(tmp_path / "b")], "importance sampler"),
            (["--row", "fig2box-exp-s0015", "--set", "sim.s2n=abc", "--out",
              str(tmp_path / "c")], "--set: ")):
        with pytest.raises(SystemExit, match=words):
            ratio_bias.main(argv)


def test_correction_split_reproduces_the_campaigns(tmp_path):
    """scripts/correction_split.py on a campaign's catalogs: its corrected m is the
    campaign's m about the truth, and its plain m that of the same campaign run without
    the correction (the same galaxies and samples)."""
    import correction_split

    from pqrshear.campaign import run_campaign, summarize
    from pqrshear.config import load_config
    from pqrshear.runtime import SerialExecutor

    base = {"sim.n_pairs": 40, "sim.s2n": 20, "run.pairs_per_task": 10,
            "run.progress": False, "estimate.blocks_per_task": 5,
            "fit.isample.n_samples": 200}
    ms = {}
    for corr in ("jackknife", None):
        out = str(tmp_path / f"run-{corr}")
        run_campaign(load_config(overrides={**base, "estimate.correction": corr}), out,
                     executor=SerialExecutor())
        ms[corr] = summarize(out)["by_expand"]["truth"]["m"][0]
        if corr == "jackknife":
            r = correction_split.split(out)
    assert r["n_objects"] == 80 and r["n_tasks"] == 4
    assert r["corrected"][0] == pytest.approx(ms["jackknife"], abs=1e-10)
    assert r["plain"][0] == pytest.approx(ms[None], abs=1e-10)
    assert r["difference"][0] == pytest.approx(ms["jackknife"] - ms[None], abs=1e-10)
    assert r["corrected"][0] != pytest.approx(r["plain"][0], abs=1e-8)
    with pytest.raises(SystemExit, match="no catalogs"):
        correction_split.split(str(tmp_path))
