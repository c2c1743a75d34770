"""Priors from deep catalogs (fit-prior) and the measure configuration they feed."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from pqrshear.config import describe_measure_keys, load_measure_config
from pqrshear.data import fit_lognormal, fit_prior_catalogs, fit_shape_sigma
from pqrshear.data.cli import main_fit_prior
from pqrshear.data.prior_fit import fit_lognormal_errors
from pqrshear.errors import ConfigError, InputFileError, PqrshearValueError
from pqrshear.io import write_catalog
from pqrshear.priors import BAPrior, JointPrior, LogNormalPrior


@pytest.mark.parametrize("sigma", [0.2, 0.3, 0.45])
def test_shape_sigma_maximum_likelihood(sigma):
    rng = np.random.default_rng(int(sigma * 100))
    est = []
    for _ in range(8):
        g1, g2 = BAPrior(sigma).sample(4000, rng)
        s, err, n = fit_shape_sigma(g1, g2)
        assert n == 4000
        est.append((s, err))
    est = np.array(est)
    # unbiased within the spread, and the curvature error matches the spread
    assert abs(est[:, 0].mean() - sigma) < 3 * est[:, 1].mean() / math.sqrt(8)
    assert 0.5 < est[:, 0].std(ddof=1) / est[:, 1].mean() < 1.6


def test_shape_sigma_refuses_what_it_cannot_fit():
    rng = np.random.default_rng(0)
    with pytest.raises(PqrshearValueError, match="at least 2"):
        fit_shape_sigma([0.1, 2.0], [0.0, 0.0])
    # shapes piled up near |g| = 1 are not of the BA14 form: the width runs to its bound
    r = np.sqrt(rng.uniform(0.9, 0.99, 1000))
    with pytest.raises(PqrshearValueError, match="bound"):
        fit_shape_sigma(r, 0 * r)


def test_lognormal_maximum_likelihood():
    rng = np.random.default_rng(2)
    x = LogNormalPrior(0.28, 0.085).sample(50000, rng)
    mean, sd, n = fit_lognormal(np.concatenate([x, [-1.0, np.nan, 0.0]]))
    assert n == 50000
    assert mean == pytest.approx(0.28, rel=0.01) and sd == pytest.approx(0.085, rel=0.02)
    with pytest.raises(PqrshearValueError, match="equal"):
        fit_lognormal([2.0, 2.0, 2.0])


def _deep_catalog(path, rng, n=6000):
    g1, g2 = BAPrior(0.26).sample(n, rng)
    rows = np.zeros(n, dtype=[("id", "i8"), ("flags", "i4"), ("g1", "f8"), ("g2", "f8"),
                              ("T", "f8"), ("flux", "f8"), ("s2n", "f8")])
    rows["g1"], rows["g2"] = g1, g2
    rows["T"] = LogNormalPrior(0.3, 0.1).sample(n, rng)
    rows["flux"] = LogNormalPrior(250.0, 90.0).sample(n, rng)
    rows["s2n"] = rng.uniform(20, 400, n)
    rows["flags"][:50] = 8          # flagged: dropped
    rows["g1"][:50] = 0.99          # (and would distort the fit)
    write_catalog(path, rows)
    return rows


def test_fit_prior_cli_writes_a_usable_config(tmp_path, capsys):
    rows = _deep_catalog(tmp_path / "deep.fits", np.random.default_rng(4))
    out = tmp_path / "prior.yaml"
    assert main_fit_prior([str(tmp_path / "deep.fits"), "--min-s2n", "50",
                           "--out", str(out)]) == 0
    text = out.read_text()
    assert text.startswith("# pqrshear fit-prior")
    pri = yaml.safe_load(text)["prior"]
    assert pri["shape_sigma"] == pytest.approx(0.26, abs=0.01)
    assert pri["T_mean"] == pytest.approx(0.3, rel=0.03)
    assert pri["flux_sd"] == pytest.approx(90.0, rel=0.06)
    cfg = load_measure_config(out)
    jp = cfg.joint_prior()
    assert isinstance(jp, JointPrior) and jp.shape == BAPrior(pri["shape_sigma"])
    assert jp.T.mean == pri["T_mean"] and jp.flux.sigma == pri["flux_sd"]
    n_used = int(((rows["flags"] == 0) & (rows["s2n"] >= 50)).sum())
    assert f"{n_used} after cuts" in text
    # printing, selections, other column names, errors naming file and column
    assert main_fit_prior([str(tmp_path / "deep.fits"), "--select", "T:0:0.5"]) == 0
    assert "prior:" in capsys.readouterr().out
    assert main_fit_prior([str(tmp_path / "deep.fits"), "--T-col", "size"]) == 2
    assert "deep.fits: HDU 'CATALOG' has no column(s) size" in capsys.readouterr().err
    assert main_fit_prior([str(tmp_path / "deep.fits"), "--min-s2n", "1e6"]) == 2
    assert "0 objects pass the cuts" in capsys.readouterr().err
    with pytest.raises(InputFileError, match="cannot read catalog"):
        fit_prior_catalogs([tmp_path / "missing.fits"])
    with pytest.raises(PqrshearValueError, match="no catalogs"):  # not numpy's concatenate
        fit_prior_catalogs([])


def test_fit_prior_refuses_two_objects_and_names_the_minimum(tmp_path, capsys):
    rows = _deep_catalog(tmp_path / "deep.fits", np.random.default_rng(5), n=52)
    assert int((rows["flags"] == 0).sum()) == 2
    assert main_fit_prior([str(tmp_path / "deep.fits")]) == 2
    err = capsys.readouterr().err
    assert "2 objects pass the cuts" in err and "needs at least 200" in err
    assert "1/sqrt(2n)" in err
    # the minimum can be lowered on purpose
    _deep_catalog(tmp_path / "small.fits", np.random.default_rng(5), n=150)
    assert main_fit_prior([str(tmp_path / "small.fits"), "--min-objects", "50"]) == 0


def _det_population(rng, n):
    """Determinant sizes independent of the shape (GalSim's round-then-sheared galaxies)."""
    g1, g2 = BAPrior(0.3).sample(n, rng)
    G = g1 * g1 + g2 * g2
    T_det = LogNormalPrior(4.0, 1.2).sample(n, rng)
    return g1, g2, T_det * (1 + G) / (1 - G), T_det


def test_fit_prior_finds_the_size_variable_and_its_errors(tmp_path):
    rng = np.random.default_rng(8)
    n = 20000
    g1, g2, T, T_det = _det_population(rng, n)
    rows = np.zeros(n, dtype=[("flags", "i4"), ("g1", "f8"), ("g2", "f8"), ("T", "f8"),
                              ("flux", "f8")])
    rows["g1"], rows["g2"], rows["T"] = g1, g2, T
    rows["flux"] = LogNormalPrior(100.0, 30.0).sample(n, rng)
    write_catalog(tmp_path / "det.fits", rows)
    fit = fit_prior_catalogs([tmp_path / "det.fits"])
    c = fit.size_corr
    # ln T correlates with |g|^2 (through (1 + G)/(1 - G)), ln T_det does not
    assert fit.size == "det" and abs(c["r_det"]) < 4 * c["r_err"] < abs(c["r_T"])
    assert fit.T_mean == pytest.approx(4.0, abs=4 * fit.T_err[0])
    assert fit.T_sd == pytest.approx(1.2, abs=4 * fit.T_err[1])
    # the errors are those of the estimates: 30 repeats of 2000 objects
    reps = []
    for _ in range(30):
        x = LogNormalPrior(4.0, 1.2).sample(2000, rng)
        reps.append((fit_lognormal(x)[:2], fit_lognormal_errors(x)))
    est = np.array([r[0] for r in reps])
    errs = np.array([r[1] for r in reps]).mean(axis=0)
    assert np.all(0.6 < est.std(axis=0, ddof=1) / errs) and np.all(est.std(axis=0) / errs
                                                                   < 1.5)
    # forcing the other variable fits the trace; the YAML says which and why
    forced = fit_prior_catalogs([tmp_path / "det.fits"], size="area")
    assert forced.size == "area" and forced.T_mean > fit.T_mean
    text = fit.to_yaml()
    assert "size: det" in text and "corr(ln T_det, |g|^2)" in text
    assert yaml.safe_load(text)["prior"]["size"] == "det"
    assert load_measure_config().size_variable == "area"  # the built-in T prior


# ----------------------------------------------------------------------------- config
def test_defaults_are_the_papers_priors():
    cfg = load_measure_config()
    jp = cfg.joint_prior()
    ref = JointPrior.paper(shape=BAPrior(0.3))
    assert np.array_equal(jp.table, ref.table) and jp.shape == ref.shape
    assert cfg.fit_model == "exp" and cfg.fit.sampler == "isample"
    assert cfg.estimate.center == (0.0, 0.0) and cfg.estimate.stencil_step == 0.02
    # not paper settings: the project's defaults (ratio-bias correction, 1000 samples)
    assert cfg.estimate.correction == "jackknife" and cfg.fit.isample.n_samples == 1000
    keys = [k for k, _, _ in describe_measure_keys()]
    assert "prior.T_mean" in keys and "run.chunk_size" in keys


def test_config_errors_name_the_key(tmp_path):
    with pytest.raises(ConfigError, match="unknown config key 'prior.T_men'") as e:
        load_measure_config(overrides=["prior.T_men=3"])
    assert e.value.key == "prior.T_men"
    for override, key in (("fit.sampler=mcmc", "fit.sampler"), ("prior.T_sd=-1", "prior.T_sd"),
                          ("estimate.center=[0.9, 0.9]", "estimate.center"),
                          ("estimate.center=[0.69, 0.69]", "estimate.stencil_step"),
                          ("estimate.center=truth", "estimate.center"),
                          ("prior.T_mean=sim", "prior.T_mean"),
                          ("run.chunk_size=0", "run.chunk_size"),
                          ("fit.psf_ngauss=6", "fit.psf_ngauss"),
                          ("input.mask_neighbours=3", "input.mask_neighbours"),
                          ("estimate.stencil_step=0.9", "estimate.stencil_step"),
                          ("run.cluster={kwargs: {}}", "run.cluster.class")):
        with pytest.raises(ConfigError) as e:
            load_measure_config(overrides=[override])
        assert e.value.key == key, override
    bad = tmp_path / "bad.yaml"
    bad.write_text("prior: [1, 2\n")
    with pytest.raises(ConfigError, match="not a valid configuration"):
        load_measure_config(bad)
    with pytest.raises(ConfigError, match="cannot read config file"):
        load_measure_config(tmp_path / "missing.yaml")
    with pytest.raises(ConfigError, match="unknown config key 'sim'"):
        load_measure_config(overrides={"sim.s2n": 10})


def test_config_hash_and_null_priors():
    a = load_measure_config()
    b = a.replace(["run.n_workers=4", "run.chunk_size=7"])
    assert a.hash() == b.hash() and a.hash(science=False) != b.hash(science=False)
    assert a.hash() != a.replace({"prior.T_mean": 5.0, "prior.size": "area"}).hash()
    c = a.replace(["prior.T_mean=null", "prior.cen_sigma=null"])
    jp = c.joint_prior()
    assert jp.T is None and jp.center is None and jp.flux is not None
    assert load_measure_config(overrides=[]).to_dict() == a.to_dict()
    back = yaml.safe_load(a.to_yaml())
    assert load_measure_config(overrides={"seed": back["seed"]}).hash() == a.hash()


def test_fit_prior_warns_when_neither_size_is_independent(tmp_path, capsys):
    rng = np.random.default_rng(21)
    n = 3000
    g1, g2 = BAPrior(0.3).sample(n, rng)
    G = g1 * g1 + g2 * g2
    # sizes that grow with the shape faster than either model allows
    T = LogNormalPrior(4.0, 1.2).sample(n, rng) * np.exp(3.0 * G)
    rows = np.zeros(n, dtype=[("flags", "i4"), ("g1", "f8"), ("g2", "f8"), ("T", "f8"),
                              ("flux", "f8")])
    rows["g1"], rows["g2"], rows["T"] = g1, g2, T
    rows["flux"] = LogNormalPrior(100.0, 30.0).sample(n, rng)
    write_catalog(tmp_path / "c.fits", rows)
    assert main_fit_prior([str(tmp_path / "c.fits"), "--out", str(tmp_path / "p.yaml")]) == 0
    assert "neither size is independent of the shape" in capsys.readouterr().err
    assert "WARNING: neither size" in (tmp_path / "p.yaml").read_text()
    # an independent population gives no warning (test above: the det population)
    fit = fit_prior_catalogs([tmp_path / "c.fits"], size="area")
    assert fit.warnings == []
