"""Selections: the default drop rule keeps every object with samples, and a cut on a
measured quantity is measured and reported (selection_shift), never silently applied."""

import glob
import json
import os

import numpy as np
import pytest

from helpers import toy_samples
from pqrshear.campaign import run_campaign
from pqrshear.config import load_config
from pqrshear.data import read_terms, shear_report
from pqrshear.data.cli import main_shear
from pqrshear.errors import PqrshearValueError
from pqrshear.estimate import galaxy_pqr
from pqrshear.estimate.selection import selection_shift
from pqrshear.flags import DEFAULT_DROP_MASK, FLAGS
from pqrshear.priors import BAPrior

ROOT = os.path.join(os.path.dirname(__file__), "..")
SHEAR = (0.08, 0.0)


def _toy_terms(n_pairs=20000, seed=5):
    rng = np.random.default_rng(seed)
    g1, g2, w = toy_samples(rng, n_pairs, SHEAR, noise=0.15, n_samples=50)
    w[w.sum(axis=1) == 0, 0] = 1e-300  # (a rare galaxy with every sample off the disk)
    gal = galaxy_pqr(BAPrior(0.3), g1, g2, weights=w, expand=SHEAR)
    # the "measured" shape: each galaxy's mean sample
    obs = np.hypot(g1.mean(axis=1), g2.mean(axis=1))
    return gal, obs, np.repeat(np.arange(n_pairs), 2), rng


def test_selection_shift_finds_a_shape_cut_and_not_a_random_one():
    gal, obs, pairs, rng = _toy_terms()
    # a cut on the measured shape removes ~15 % of objects, the round ones kept
    res = selection_shift(gal.qp, gal.curv, gal.usable, obs < 0.55, pairs)
    err = np.sqrt(np.diag(res["cov"]))
    assert res["n_kept"] < 0.95 * res["n_all"]
    assert abs(res["shift"][0]) > 8 * err[0], (res["shift"], err)
    # the same fraction dropped at random, pairs split alike: consistent with zero
    rand = rng.random(obs.size) < np.mean(obs < 0.55)
    res = selection_shift(gal.qp, gal.curv, gal.usable, rand, pairs)
    err = np.sqrt(np.diag(res["cov"]))
    assert np.all(np.abs(res["shift"]) < 4 * err), (res["shift"], err)
    # keeping everything is exactly no shift
    res = selection_shift(gal.qp, gal.curv, gal.usable, np.ones(obs.size, bool), pairs)
    assert np.allclose(res["shift"], 0.0, atol=1e-15)
    with pytest.raises(PqrshearValueError, match="keeps no usable"):
        selection_shift(gal.qp, gal.curv, gal.usable, np.zeros(obs.size, bool), pairs)


@pytest.fixture(scope="module")
def low_s2n_campaign(tmp_path_factory):
    """120 noise-cancelled exp pairs at S/N 12, fitted (about 4 s)."""
    out = tmp_path_factory.mktemp("s2n12") / "run"
    cfg = load_config(os.path.join(ROOT, "configs", "paper", "fig2", "exp-s2n0015.yaml"),
                      {"sim.s2n": 12.0, "sim.n_pairs": 120, "run.pairs_per_task": 60,
                       "fit.sampler": "isample", "sim.noise_cancel": True,
                       "run.progress": False})
    run_campaign(cfg, str(out), n_workers=1, progress=False)
    return sorted(glob.glob(str(out / "catalogs" / "*.fits")))


def test_default_drop_rule_keeps_every_object_with_samples(low_s2n_campaign):
    terms = read_terms(low_s2n_campaign, columns=["s2n", "n_samples"], pair_col="pair_id")
    with_samples = terms.columns["n_samples"] > 0
    shape_flags = FLAGS["LM_AT_BOUNDS"] | FLAGS["LOW_ESS"] | FLAGS["LM_NO_CONVERGE"]
    assert np.any(terms.flags & shape_flags), "S/N 12 should flag some shape-dependent fits"
    rep = shear_report(terms, drop_mask=DEFAULT_DROP_MASK, method="center")
    allkept = shear_report(terms, drop_mask=0, method="center")
    # every object with samples enters by default: the same estimate as keeping all
    assert rep["n_rejected"] == int(np.count_nonzero(~with_samples))
    assert rep["estimates"]["center"]["n_used"] == int(with_samples.sum())
    assert rep["shear"] == allkept["shear"]
    # dropping the shape-dependent flags is a selection, and it is measured as such
    keep = (terms.flags & shape_flags) == 0
    res = selection_shift(terms.qp[:, terms.center_index], terms.curv[:, terms.center_index],
                          terms.usable[:, terms.center_index], keep, terms.groups)
    assert res["n_kept"] < res["n_all"] and np.all(np.isfinite(res["cov"]))


def test_shear_reports_what_an_s2n_cut_does(low_s2n_campaign, capsys, tmp_path):
    out = tmp_path / "report.json"
    assert main_shear(low_s2n_campaign + ["--select", "s2n:12:", "--pair-col", "pair_id",
                                          "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "--select is not part of the BA14 model" in err and "treat it as a bias" in err
    rep = json.loads(out.read_text())
    shift = rep["selection_shift"]
    assert shift["n_kept"] == rep["estimates"]["center"]["n_used"] < shift["n_all"]
    assert all(e is not None and e > 0 for e in shift["err"])
    # no selection, no report
    assert main_shear(low_s2n_campaign + ["--pair-col", "pair_id"]) == 0
    assert "selection_shift" not in json.loads(capsys.readouterr().out)


def test_bins_report_their_selection_shift(low_s2n_campaign, capsys):
    """A bin on a measured quantity is a selection: each bin's ``selection_shift`` is the
    one ``--select`` gives for the same range, against all objects (not those of a
    ``--select`` given too); a bin that holds every object shifts nothing; a bin of one
    object has a shift but no error (too few groups), and the CLI says so."""
    terms = read_terms(low_s2n_campaign, columns=["s2n"], pair_col="pair_id")
    s2n = terms.columns["s2n"]
    top = float(np.max(s2n[np.isfinite(s2n)]))
    edges = np.array([0.0, 12.0, top, np.inf])  # the last bin: the one brightest object
    sel = [("s2n", 10.0, np.inf)]
    rep = shear_report(terms, selections=sel, bins=("s2n", edges), method="center")
    n_all = rep["selection_shift"]["n_all"]
    assert rep["n_selected"] < n_all  # the --select keeps fewer than all
    for k, b in enumerate(rep["bins"]["results"][:2]):
        one = shear_report(terms, selections=[("s2n", max(edges[k], 10.0),
                                               np.nextafter(edges[k + 1], 0))],
                           method="center")
        assert b["selection_shift"]["shift"] == one["selection_shift"]["shift"]
        assert b["selection_shift"]["n_all"] == n_all
        assert all(e is not None and e > 0 for e in b["selection_shift"]["err"])
    last = rep["bins"]["results"][2]["selection_shift"]
    assert last["n_kept"] == 1 and last["err"] == [None, None]
    whole = shear_report(terms, bins=("s2n", np.array([-np.inf, np.inf])), method="center")
    shift = whole["bins"]["results"][0]["selection_shift"]
    assert shift["n_kept"] == shift["n_all"]
    np.testing.assert_allclose(shift["shift"], 0.0, atol=1e-14)
    assert main_shear(low_s2n_campaign + ["--bin", "s2n:0,12,inf", "--pair-col",
                                          "pair_id"]) == 0
    assert "--bin s2n selects like --select" in capsys.readouterr().err
    assert main_shear(low_s2n_campaign + ["--select", f"s2n:{top}:", "--pair-col",
                                          "pair_id"]) == 0
    assert "n/a" in capsys.readouterr().err


def test_selection_shift_has_no_error_when_the_kept_objects_sit_in_one_group():
    """Leaving out the group that holds every kept object leaves nothing kept: the
    jackknife has no error to give (NaN), where dropping that replicate would report a
    small one; a selection spread over the groups has its error."""
    rng = np.random.default_rng(4)
    n = 400
    qp = rng.normal(0.0, 0.3, (n, 2))
    curv = np.eye(2)[None] * rng.uniform(0.5, 1.5, n)[:, None, None]
    usable = np.ones(n, bool)
    groups = np.arange(n) // 2
    few = np.zeros(n, bool)
    few[[10, 11]] = True  # one ring pair: one group
    res = selection_shift(qp, curv, usable, few, groups)
    assert np.all(np.isfinite(res["shift"])) and np.all(np.isnan(res["cov"]))
    assert res["n_groups"] == 0
    spread = rng.random(n) < 0.5
    res = selection_shift(qp, curv, usable, spread, groups)
    assert np.all(np.diag(res["cov"]) > 0) and res["n_groups"] == 100
