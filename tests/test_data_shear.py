"""Catalog-level shear: the stencil iteration against exact re-expansion, selections, bins,
groups, combining catalogs, and bad catalogs reported by name."""

from __future__ import annotations

import json

import numpy as np
import pytest

from helpers import toy_samples
from pqrshear.data import read_terms, shear_report
from pqrshear.data.catalog_shear import parse_bin, parse_select
from pqrshear.data.cli import main_shear
from pqrshear.data.measure import expand_table, rows_dtype
from pqrshear.errors import InputFileError, PqrshearValueError
from pqrshear.estimate import (
    expansion_points,
    galaxy_pqr,
)
from pqrshear.flags import DEFAULT_DROP_MASK, DROP_FLAGS, LOW_ESS
from pqrshear.io import write_catalog
from pqrshear.priors import BAPrior

PRIOR = BAPrior(0.3)


def toy_rows(g1, g2, w, center=(0.0, 0.0), step=0.02, correction=None):
    points = expansion_points(center, step)
    rows = np.zeros(g1.shape[0], dtype=rows_dtype())
    rows["id"] = rows["index"] = np.arange(g1.shape[0])
    rows["expand"] = center
    for k, p in enumerate(points):
        gal = galaxy_pqr(PRIOR, g1, g2, weights=w, expand=p, correction=correction)
        rows["P"][:, k], rows["Q"][:, k], rows["R"][:, k] = gal.P, gal.Q, gal.R
        rows["qp"][:, k], rows["curv"][:, k], rows["usable"][:, k] = gal.qp, gal.curv, \
            gal.usable
    return rows, points


def write_toy(path, rows, points, step=0.02, sigma=0.3, extra=None, header=None):
    if extra:
        dtype = rows.dtype.descr + [(k, "f8") for k in extra if k not in rows.dtype.names]
        new = np.zeros(len(rows), dtype=dtype)
        for n in rows.dtype.names:
            new[n] = rows[n]
        for k, v in extra.items():
            new[k] = v
        rows = new
    write_catalog(path, rows, {"STEP": step, "EXPCEN": 5, "SHSIGMA": sigma, **(header or {})},
                  {"EXPAND": expand_table(points)})
    return str(path)


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    rng = np.random.default_rng(11)
    g1, g2, w = toy_samples(rng, 1000, (0.03, -0.02))
    rows, points = toy_rows(g1, g2, w)
    path = tmp_path_factory.mktemp("toy") / "toy.fits"
    pair = np.arange(len(rows)) // 2
    s2n = rng.uniform(5, 100, len(rows))
    write_toy(path, rows, points, extra={"pair": pair, "s2n": s2n})
    return {"path": str(path), "g1": g1, "g2": g2, "w": w, "rows": rows, "s2n": s2n}


# ------------------------------------------------------------------------- shear report
def test_report_methods_and_jackknife(toy):
    terms = read_terms([toy["path"]], pair_col="pair")
    rep = shear_report(terms, jackknife=50)
    it = rep["estimates"]["iterate"]
    assert rep["method"] == "iterate" and rep["shear"] == it["shear"]
    assert it["converged"] and it["n_used"] == 2000 and it["n_groups"] == 50
    # the ring cancels shape noise: jackknife errors well below the formal ones
    assert np.all(np.array(it["err"]) < 0.5 * np.array(it["err_formal"]))
    assert np.all(np.abs(np.array(it["shear"]) - (0.03, -0.02)) < 4 * np.array(it["err"]))
    center = rep["estimates"]["center"]
    assert center["expand"] == [0.0, 0.0]
    assert center["shear"] == rep["estimates"]["zero"]["shear"]
    json.dumps(rep)  # JSON-ready


def test_selection_bins_and_flags(toy, tmp_path):
    rows = toy["rows"].copy()
    rows["flags"][:10] = 256          # LOW_ESS
    pair = np.arange(len(rows)) // 2
    path = write_toy(tmp_path / "f.fits", rows, expansion_points((0, 0), 0.02),
                     extra={"pair": pair, "s2n": toy["s2n"]})
    terms = read_terms([path], columns=["s2n"], pair_col="pair")
    # the default drop rule keeps objects whose flags may depend on the shape (LOW_ESS)
    rep = shear_report(terms)
    assert rep["n_flagged"] == 10 and rep["n_rejected"] == 0
    assert rep["estimates"]["iterate"]["n_used"] == 2000
    assert rep["drop_flags"] == list(DROP_FLAGS)
    strict = shear_report(terms, drop_mask=DEFAULT_DROP_MASK | LOW_ESS)
    assert strict["n_rejected"] == 10 and strict["estimates"]["iterate"]["n_used"] == 1990
    nopairs = shear_report(read_terms([path]), drop_mask=LOW_ESS)
    assert nopairs["estimates"]["iterate"]["n_used"] == 1990
    sel = shear_report(terms, selections=[parse_select("s2n:50:")])
    assert sel["n_selected"] == int((toy["s2n"] >= 50).sum())
    binned = shear_report(terms, bins=parse_bin("s2n:0,30,60,inf"))
    counts = [b["n_selected"] for b in binned["bins"]["results"]]
    assert sum(counts) == 2000 and binned["bins"]["edges"][-1] is None
    empty = shear_report(terms, selections=[("s2n", 1e9, np.inf)])
    assert empty["error"] == "no usable objects" and empty["n_selected"] == 0


def test_pqr_only_catalogs_give_the_same_terms(toy, tmp_path):
    # campaign catalogs without per-galaxy corrections carry only P, Q, R
    rows = toy["rows"]
    names = [n for n in rows.dtype.names if n not in ("qp", "curv")]
    slim = np.zeros(len(rows), dtype=[(n, rows.dtype[n]) for n in names])
    for n in names:
        slim[n] = rows[n]
    path = write_toy(tmp_path / "slim.fits", slim, expansion_points((0, 0), 0.02))
    a = shear_report(read_terms([path]))["estimates"]["iterate"]["shear"]
    b = shear_report(read_terms([toy["path"]]))["estimates"]["iterate"]["shear"]
    np.testing.assert_allclose(a, b, rtol=1e-12)


def test_incompatible_and_bad_catalogs_are_named(toy, tmp_path):
    other = write_toy(tmp_path / "other.fits", toy["rows"], expansion_points((0, 0), 0.02),
                      step=0.03)
    with pytest.raises(PqrshearValueError, match="toy.fits and .*other.fits differ in "
                       "stencil step"):
        read_terms([toy["path"], other])
    wide = write_toy(tmp_path / "wide.fits", toy["rows"], expansion_points((0, 0), 0.02),
                     sigma=0.25)
    with pytest.raises(PqrshearValueError, match="differ in shape-prior sigma"):
        read_terms([toy["path"], wide])
    # catalogs measured with different flux-moment cuts, or one with a cut and one
    # without, cannot be combined; the same cut can
    cut = write_toy(tmp_path / "cut.fits", toy["rows"], expansion_points((0, 0), 0.02),
                    header={"SELFMIN": 0.5, "SELFMAX": "inf"})
    cut2 = write_toy(tmp_path / "cut2.fits", toy["rows"], expansion_points((0, 0), 0.02),
                     header={"SELFMIN": 0.5, "SELFMAX": "inf"})
    other_cut = write_toy(tmp_path / "cut3.fits", toy["rows"], expansion_points((0, 0), 0.02),
                          header={"SELFMIN": 0.6})
    for a, b in ((toy["path"], cut), (cut, other_cut)):
        with pytest.raises(PqrshearValueError, match="differ in selection"):
            read_terms([a, b])
    assert read_terms([cut, cut2]) is not None
    with pytest.raises(InputFileError, match="no column.*nosuch"):
        read_terms([toy["path"]], columns=["nosuch"])
    with pytest.raises(InputFileError, match="cannot read FITS"):
        read_terms([tmp_path / "missing.fits"])
    with pytest.raises(PqrshearValueError, match="only scalar"):
        read_terms([toy["path"]], columns=["Q"])
    for bad in ("s2n", "s2n:1", "s2n:a:2", "s2n:5:1"):
        with pytest.raises(PqrshearValueError):
            parse_select(bad)
    for bad in ("s2n", "s2n:1", "s2n:3,2", "s2n:x,1"):
        with pytest.raises(PqrshearValueError):
            parse_bin(bad)


def test_shear_cli(toy, tmp_path, capsys):
    out = tmp_path / "r.json"
    assert main_shear([toy["path"], "--select", "s2n:10:", "--bin", "s2n:10,50,100",
                       "--pair-col", "pair", "--method", "fixed", "--out", str(out)]) == 0
    rep = json.loads(out.read_text())
    assert rep["method"] == "center" and len(rep["bins"]["results"]) == 2
    assert main_shear([toy["path"], "--drop-flags", "LOW_ESS,LM_AT_BOUNDS"]) == 0
    assert json.loads(capsys.readouterr().out)["drop_flags"] == ["LM_AT_BOUNDS", "LOW_ESS"]
    assert main_shear([toy["path"], "--allow-flags", "PSF_FIT_FAILED"]) == 0
    assert "PSF_FIT_FAILED" not in json.loads(capsys.readouterr().out)["drop_flags"]
    # an existing --out is replaced only with --overwrite, never the input catalog
    assert main_shear([toy["path"], "--out", str(out)]) == 2
    assert "--overwrite" in capsys.readouterr().err
    before = open(toy["path"], "rb").read()
    assert main_shear([toy["path"], "--out", toy["path"], "--overwrite"]) == 2
    assert "is an input" in capsys.readouterr().err
    assert open(toy["path"], "rb").read() == before
    assert main_shear([toy["path"], "--select", "nosuch:0:1"]) == 2
    assert "no column(s) nosuch" in capsys.readouterr().err
    assert main_shear([toy["path"], "--allow-flags", "BOGUS"]) == 2
    assert "unknown flag 'BOGUS'" in capsys.readouterr().err


def test_shear_warns_when_the_summed_curvature_is_not_positive_definite(toy, tmp_path, capsys):
    """A prior that does not describe the galaxies can make sum(QQ^T/P^2 - R/P) indefinite;
    the estimate then means nothing, and shear says so (its jackknife error would not)."""
    rows = toy["rows"].copy()
    rows["curv"] = -rows["curv"]
    path = write_toy(tmp_path / "bad.fits", rows, expansion_points((0, 0), 0.02))
    assert main_shear([path]) == 0
    err = capsys.readouterr().err
    assert "not positive definite" in err and "fit-prior" in err
    rep = shear_report(read_terms([toy["path"]]))
    assert rep["warnings"] == []
