"""Paired-shear simulations (``sim.paired_shear``): every pair rendered under +g and -g with
the same galaxies and noise; m from (s(+g) - s(-g)) / 2g - 1 and c from the mean, with a
jackknife that leaves the same block out of both halves."""

import numpy as np
import pytest

from helpers import fake_measure
from pqrshear.campaign import CampaignDir, opposite_shears, run_campaign, summarize
from pqrshear.config import load_config
from pqrshear.errors import RunError
from pqrshear.io import read_catalog
from pqrshear.runtime import SerialExecutor
from pqrshear.sim import SimSpec, simulate_pair, simulate_sheared_pairs


def _cfg(**over):
    base = {"sim.n_pairs": 40, "run.pairs_per_task": 10, "run.progress": False,
            "estimate.blocks_per_task": 5, "sim.paired_shear": True}
    base.update(over)
    return load_config(overrides=base)


def test_sheared_pairs_share_galaxies_and_noise():
    spec = SimSpec(s2n=30, shear=(0.05, -0.02))
    one = simulate_pair(spec, np.random.default_rng(4))
    plus, minus = simulate_sheared_pairs(spec, np.random.default_rng(4))
    np.testing.assert_array_equal(one.obs[0].image, plus.obs[0].image)  # the first is it
    for m in (0, 1):
        np.testing.assert_array_equal(plus.truth[m].noise, minus.truth[m].noise)
        assert plus.truth[m].g0 == minus.truth[m].g0
        assert minus.truth[m].g != plus.truth[m].g
    assert minus.shear == (-0.05, 0.02)


def test_paired_catalog_and_sums(tmp_path):
    run_campaign(_cfg(), tmp_path / "p", measure=fake_measure, executor=SerialExecutor())
    store = CampaignDir(tmp_path / "p")
    rows, hdr = read_catalog(store.catalog_path(1))
    assert len(rows) == 40 and hdr["PAIRED"]
    assert rows["shear_sign"].tolist() == [1, 1, -1, -1] * 10
    np.testing.assert_array_equal(rows["id"][0::4], rows["id"][2::4])  # the same galaxy
    minus, _ = read_catalog(store.catalog_path(1), "EXPANDM")
    plus, _ = read_catalog(store.catalog_path(1), "EXPAND")
    np.testing.assert_allclose(minus["s1"][1:], -plus["s1"][1:][::-1], atol=1e-15)
    rec = store.read_task(1)
    assert rec.sums_minus is not None and rec.sums_minus.n_blocks == rec.sums.n_blocks


def test_noiseless_paired_m_equals_single_m(tmp_path):
    """With every sample at the true shape, both estimators are exact: equal to 1e-10."""
    cfg = _cfg(**{"sim.s2n": "inf", "sim.n_pairs": 300, "run.pairs_per_task": 100})
    run_campaign(cfg, tmp_path / "p", measure=fake_measure, executor=SerialExecutor())
    s = summarize(tmp_path / "p")
    for name in ("truth", "iterate"):
        assert abs(s["by_expand"][name]["m"][0] - s["single_shear"][name]["m"][0]) < 1e-10
        assert abs(s["by_expand"][name]["m"][0]) < 1e-9


def test_paired_shear_cancels_the_noise_of_independent_noise_pairs(tmp_path):
    """Real fits at S/N 23, ring pairs with independent noise: on the same galaxies the
    paired estimate's sigma_m is several times the +g half's; with noise-cancelled pairs
    the +g half has no such noise left to cancel (the scatter that remains is odd in the
    shear), and paired shear gains nothing (README, Validation)."""
    common = {"sim.s2n": 23, "sim.n_pairs": 150, "run.pairs_per_task": 50,
              "fit.isample.n_samples": 300, "estimate.blocks_per_task": 10}
    out = {}
    for nc in (False, True):
        cfg = _cfg(**{**common, "sim.noise_cancel": nc})
        run_campaign(cfg, tmp_path / str(nc), executor=SerialExecutor())
        s = summarize(tmp_path / str(nc))
        out[nc] = (s["by_expand"]["truth"]["m_err"][0],
                   s["single_shear"]["truth"]["m_err"][0], s)
    paired, single, s = out[False]
    assert paired < single / 3, (paired, single)
    # the same m within the errors (the difference is dominated by the single's)
    assert abs(s["by_expand"]["truth"]["m"][0] - s["single_shear"]["truth"]["m"][0]) \
        < 4 * single
    paired_nc, single_nc, _ = out[True]
    assert paired_nc > single_nc / 2


def test_paired_shear_key_is_hash_neutral_when_off():
    cfg = load_config(overrides={"sim.paired_shear": False})
    assert cfg.hash() == load_config().hash()
    assert _cfg().hash() != load_config(overrides={"sim.n_pairs": 40, "run.pairs_per_task": 10,
                                                   "estimate.blocks_per_task": 5}).hash()


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_minus_half_expands_about_its_own_shear(sign, tmp_path):
    cfg = _cfg(**{"sim.shear": [0.05 * sign, 0.02]})
    run_campaign(cfg, tmp_path / "p", measure=fake_measure, executor=SerialExecutor())
    rec = CampaignDir(tmp_path / "p").read_task(0)
    np.testing.assert_allclose(rec.sums.points[5], [0.05 * sign, 0.02])
    np.testing.assert_allclose(rec.sums_minus.points[5], [-0.05 * sign, -0.02])
    np.testing.assert_allclose(rec.sums_minus.points[0], [0.0, 0.0])


def test_opposite_shear_campaigns_equal_the_paired_shear_campaign(tmp_path):
    """Two campaigns under +g and -g (the same seed, so the same galaxies and noise) give
    through ``opposite_shears`` the m and c of one paired-shear campaign, to 1e-12; and a
    twin against itself differs by exactly zero."""
    common = {"sim.s2n": 30, "sim.shear": [0.05, 0.0], "sim.n_pairs": 60}
    run_campaign(_cfg(**common), tmp_path / "paired", measure=fake_measure,
                 executor=SerialExecutor())
    for sign, name in ((1.0, "plus"), (-1.0, "minus")):
        run_campaign(_cfg(**{**common, "sim.paired_shear": False,
                             "sim.shear": [0.05 * sign, 0.0]}),
                     tmp_path / name, measure=fake_measure, executor=SerialExecutor())
    s = summarize(tmp_path / "paired")["by_expand"]["truth"]
    d = opposite_shears(tmp_path / "plus", tmp_path / "minus", tmp_path / "plus",
                        tmp_path / "minus")
    assert abs(d["m"][0] - s["m"][0]) < 1e-12 and abs(d["m_err"][0] - s["m_err"][0]) < 1e-12
    assert abs(d["c"][1] - s["c"][1]) < 1e-12 and abs(d["c_err"][1] - s["c_err"][1]) < 1e-12
    assert abs(d["m"][0]) > 1e-4  # noisy: the comparison above is not between zeros
    assert d["dm"] == 0.0 and d["dm_err"] == 0.0
    alone = opposite_shears(tmp_path / "plus", tmp_path / "minus")
    assert alone["m"][0] == d["m"][0] and "dm" not in alone
    with pytest.raises(RunError, match="expected"):
        opposite_shears(tmp_path / "plus", tmp_path / "plus")
