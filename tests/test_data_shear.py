"""Catalog-level shear: the stencil iteration against exact re-expansion, selections, bins,
groups, combining catalogs, and bad catalogs reported by name."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pqrshear.campaign.expansion import expansion_points
from pqrshear.data import read_terms, shear_report, stencil_fixed_point
from pqrshear.data.cli import main_shear
from pqrshear.data.measure import catalog_dtype, expand_table
from pqrshear.data.shear import parse_bin, parse_select
from pqrshear.data.stencil import design_matrix, fit_coefficients, monomials
from pqrshear.errors import InputFileError, PqrshearValueError
from pqrshear.estimate import PQRSums, galaxy_pqr, iterate_shear
from pqrshear.io import write_catalog
from pqrshear.priors import BAPrior

PRIOR = BAPrior(0.3)


def toy_samples(rng, n_pairs, shear, noise=0.1, n_samples=100):
    """Shape-only toy: ring pairs from the BA prior, sheared, observed with Gaussian noise;
    each galaxy's likelihood samples are Gaussian around its observed shape."""
    g1, g2 = PRIOR.sample(n_pairs, rng)
    g0 = np.concatenate([np.stack([g1 + 1j * g2, -(g1 + 1j * g2)], axis=1).ravel()])
    s = complex(*shear)
    g = (g0 + s) / (1 + np.conj(s) * g0)
    obs = g + noise * (rng.normal(size=g.shape) + 1j * rng.normal(size=g.shape))
    samp = obs[:, None] + noise * (rng.normal(size=(g.size, n_samples))
                                   + 1j * rng.normal(size=(g.size, n_samples)))
    w = (np.abs(samp) < 1).astype(float)
    samp = np.where(w > 0, samp, 0.0)
    return samp.real, samp.imag, w


def toy_rows(g1, g2, w, center=(0.0, 0.0), step=0.02, correction=None):
    points = expansion_points(center, step)
    rows = np.zeros(g1.shape[0], dtype=catalog_dtype())
    rows["id"] = rows["index"] = np.arange(g1.shape[0])
    rows["expand"] = center
    for k, p in enumerate(points):
        gal = galaxy_pqr(PRIOR, g1, g2, weights=w, expand=p, correction=correction)
        rows["P"][:, k], rows["Q"][:, k], rows["R"][:, k] = gal.P, gal.Q, gal.R
        rows["qp"][:, k], rows["curv"][:, k], rows["usable"][:, k] = gal.qp, gal.curv, \
            gal.usable
    return rows, points


def write_toy(path, rows, points, step=0.02, sigma=0.3, extra=None):
    if extra:
        dtype = rows.dtype.descr + [(k, "f8") for k in extra if k not in rows.dtype.names]
        new = np.zeros(len(rows), dtype=dtype)
        for n in rows.dtype.names:
            new[n] = rows[n]
        for k, v in extra.items():
            new[k] = v
        rows = new
    write_catalog(path, rows, {"STEP": step, "EXPCEN": 5, "SHSIGMA": sigma},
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


# ------------------------------------------------------------------------------ stencil
def test_polynomial_fit_is_exact_for_degree_six():
    rng = np.random.default_rng(1)
    monos = monomials(6)
    assert len(monos) == 27 and np.linalg.matrix_rank(design_matrix(6)) == 27
    c = rng.normal(size=(1, 27))
    # gradient and Hessian of this polynomial at the stencil nodes, in shear units
    from pqrshear.campaign.expansion import STENCIL
    from pqrshear.data.stencil import grad_hess

    step = 0.02
    nodes = np.array(STENCIL, float)
    g, h = grad_hess(np.repeat(c, 9, axis=0), nodes)
    qp = (g / step)[None]
    curv = (-h / step**2)[None]
    np.testing.assert_allclose(fit_coefficients(qp, curv, step), c, rtol=1e-9, atol=1e-9)


def test_quadratic_likelihood_maximum_is_found_far_out():
    # L(s) = -(s - m)^T A (s - m) / 2: gradient A (m - s), curvature A
    a = np.array([[900.0, 120.0], [120.0, 700.0]])
    m = np.array([0.11, -0.07])
    pts = expansion_points((0.0, 0.0), 0.02)[1:]
    qp = ((m - pts) @ a)[None]
    curv = np.repeat(a[None], 9, axis=0)[None]
    res = stencil_fixed_point((0.0, 0.0), 0.02, qp, curv)
    np.testing.assert_allclose(res["shear"][0], m, atol=1e-12)
    np.testing.assert_allclose(res["cov_formal"][0], np.linalg.inv(a), rtol=1e-9)
    assert res["converged"][0] and res["reach"][0] == pytest.approx(5.5)


@pytest.mark.parametrize("shear,correction", [((0.03, -0.02), None), ((0.08, 0.0), None),
                                              ((0.05, 0.03), "jackknife")])
def test_stencil_iteration_equals_exact_reexpansion(shear, correction):
    rng = np.random.default_rng(3)
    g1, g2, w = toy_samples(rng, 1000, shear)
    exact = iterate_shear(lambda s0: galaxy_pqr(PRIOR, g1, g2, weights=w, expand=s0,
                                                correction=correction),
                          (0.0, 0.0), tol=1e-13, max_iter=30)
    rows, points = toy_rows(g1, g2, w, correction=correction)
    sqp = rows["qp"][:, 1:].sum(axis=0)[None]
    scurv = rows["curv"][:, 1:].sum(axis=0)[None]
    res = stencil_fixed_point((0.0, 0.0), 0.02, sqp, scurv)
    assert np.hypot(*(res["shear"][0] - exact.shear)) < 1e-7
    # against the single expansion about zero, which is off by ~|s|^3
    zero = PQRSums.from_galaxies(galaxy_pqr(PRIOR, g1, g2, weights=w)).shear()[0]
    assert np.hypot(*(zero - exact.shear)) > 1e-5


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
    fixed = rep["estimates"]["fixed"]
    assert fixed["expand"] == [0.0, 0.0] and fixed["shear"] == rep["estimates"]["zero"]["shear"]
    json.dumps(rep)  # JSON-ready


def test_selection_bins_and_flags(toy, tmp_path):
    rows = toy["rows"].copy()
    rows["flags"][:10] = 256          # LOW_ESS
    pair = np.arange(len(rows)) // 2
    path = write_toy(tmp_path / "f.fits", rows, expansion_points((0, 0), 0.02),
                     extra={"pair": pair, "s2n": toy["s2n"]})
    terms = read_terms([path], columns=["s2n"], pair_col="pair")
    rep = shear_report(terms)
    assert rep["n_flagged"] == 10 and rep["estimates"]["iterate"]["n_used"] == 1990
    allowed = shear_report(terms, allow_flags=256)
    assert allowed["estimates"]["iterate"]["n_used"] == 2000
    nopairs = shear_report(read_terms([path]))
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
    assert rep["method"] == "fixed" and len(rep["bins"]["results"]) == 2
    assert main_shear([toy["path"], "--allow-flags", "LOW_ESS,LM_AT_BOUNDS"]) == 0
    assert json.loads(capsys.readouterr().out)["allow_flags"] == 256 + 32
    assert main_shear([toy["path"], "--select", "nosuch:0:1"]) == 2
    assert "no column(s) nosuch" in capsys.readouterr().err
    assert main_shear([toy["path"], "--allow-flags", "BOGUS"]) == 2
    assert "unknown flag 'BOGUS'" in capsys.readouterr().err
