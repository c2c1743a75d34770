"""method: moments end to end: the registry, the moments section, pqrshear templates, a
campaign (templates built once into its directory, resumed, summarised) and measure.

No shear accuracy is asserted here (docs/moments.md, Validation): only that the numbers
flow, that P, Q, R and the ratios in every row agree, and that misuse is refused by name.
"""

import json
import os

import numpy as np
import pytest
from astropy.io import fits

from pqrshear.campaign import run_campaign, summarize
from pqrshear.campaign.plan import pair_rng
from pqrshear.campaign.task import sim_spec
from pqrshear.campaign.templates import (
    TEMPLATE_FILE,
    campaign_method_context,
    campaign_points,
    population_observations,
    template_rng,
)
from pqrshear.cli import main
from pqrshear.config import config_from_dict, load_config, load_measure_config
from pqrshear.data import write_stamps
from pqrshear.errors import ConfigError, RunError, TemplateError
from pqrshear.io import read_catalog
from pqrshear.methods import METHODS, make_method
from pqrshear.moments import KSigmaWeight, TemplateSet
from pqrshear.moments.method import points_index, templates_at
from pqrshear.sim import simulate_sheared_pairs

pytest.importorskip("galsim")

#: a small GalSim campaign: Moffat PSF, 32-pixel stamps, S/N 30; 300 template galaxies
SIM = {"n_pairs": 20, "s2n": 30.0, "backend": "galsim", "psf": "moffat", "stamp_size": 32}
MOMENTS = {"n_templates": 300, "rotations": 1}


def _campaign(**over):
    data = {"seed": 3, "method": "moments", "sim": dict(SIM), "moments": dict(MOMENTS),
            "run": {"pairs_per_task": 10, "n_workers": 1, "progress": False}}
    for key, value in over.items():
        data.setdefault(key, {}).update(value) if isinstance(value, dict) else \
            data.__setitem__(key, value)
    return config_from_dict(data)


def _check_terms(rows, rtol=1e-10):
    """qp = Q/P and curv = QQ^T/P^2 - R/P wherever a row is usable (``rtol``: measure
    catalogs store the ratios in float32, 6e-8 relative)."""
    use = rows["usable"]
    assert use.any()
    P, Q, R = (np.asarray(rows[k][use], dtype=np.float64) for k in ("P", "Q", "R"))
    assert np.all(P > 0) and np.all(np.isfinite(Q)) and np.all(np.isfinite(R))
    qp = Q / P[..., None]
    np.testing.assert_allclose(rows["qp"][use], qp, rtol=rtol, atol=rtol * np.abs(qp).max())
    curv = qp[..., :, None] * qp[..., None, :] - R / P[..., None, None]
    np.testing.assert_allclose(rows["curv"][use], curv, rtol=rtol,
                               atol=rtol * np.abs(curv).max())


# --------------------------------------------------------------------------- configuration
def test_moments_is_registered_and_hash_neutral_for_the_fit():
    assert "moments" in METHODS
    fit = load_config()
    assert fit.hash() == "f14a39b0cd0aad01"  # the default campaign, as before the section
    assert load_measure_config().hash() == "5200457a2c813a08"
    # with the fit, the moments section changes no row and no hash
    assert fit.replace({"moments.sigma_cut": 4.0}).hash() == fit.hash()
    mom = fit.replace({"method": "moments"})
    assert mom.hash() != fit.hash()
    assert mom.replace({"moments.sigma_cut": 4.0}).hash() != mom.hash()
    assert mom.moments.templates == "auto" and mom.moments.N == 8


@pytest.mark.parametrize("load", [load_measure_config, load_config])
def test_an_unknown_moments_key_is_named(load):
    with pytest.raises(ConfigError, match="did you mean 'moments.sigma_cut'") as info:
        load(overrides=["moments.sigmacut=3"])
    assert info.value.key == "moments.sigmacut"
    with pytest.raises(ConfigError) as info:
        load(overrides=["moments.correction=jackknife"])
    assert info.value.key == "moments.correction"


def test_measure_with_moments_and_no_templates_is_refused_with_the_fix():
    with pytest.raises(ConfigError, match="pqrshear templates DEEP --out FILE") as info:
        load_measure_config(overrides=["method=moments"])
    assert info.value.key == "moments.templates" and "--templates FILE" in str(info.value)
    with pytest.raises(ConfigError, match="campaigns only") as info:
        load_measure_config(overrides=["moments.templates=auto"])
    # outside a campaign directory, 'auto' has no file: the method says so
    with pytest.raises(TemplateError, match="built by pqrshear run"):
        make_method(_campaign())


def test_a_campaign_with_moments_needs_one_exposure():
    with pytest.raises(ConfigError) as info:
        _campaign(sim={"n_epochs": 2})
    assert info.value.key == "sim.n_epochs"


def test_a_set_serves_any_selection_of_its_points():
    rng = np.random.default_rng(0)
    n, E = 3, 4
    points = np.array([[0.0, 0.0], [0.02, 0.0], [-0.02, 0.0], [0.0, 0.02]])
    ts = TemplateSet(KSigmaWeight(sigma=2.5), points, rng.normal(size=(n, E, 6)),
                     rng.normal(size=(n, E, 6, 2)), rng.normal(size=(n, E, 6, 2, 2)),
                     rng.normal(size=(n, E, 2)))
    sub = templates_at(ts, points[[2, 0]])
    np.testing.assert_array_equal(sub.m, ts.m[:, [2, 0]])
    np.testing.assert_array_equal(sub.d2m, ts.d2m[:, [2, 0]])
    assert templates_at(ts, points) is ts
    with pytest.raises(TemplateError, match="other expansion points"):
        points_index(ts, [[0.01, 0.0]])
    paired = _campaign(sim={"paired_shear": True})
    # both stencils and zero, which they share
    assert len(campaign_points(paired)) == 19 and len(campaign_points(_campaign())) == 10


# --------------------------------------------------------------------------- campaigns
def test_campaign_builds_its_templates_once_resumes_and_summarizes(tmp_path):
    cfg = _campaign()
    out = tmp_path / "camp"
    report = run_campaign(cfg, out)
    assert report.complete and report.n_run == 2
    assert any("templates: 300 templates from 300 of 300 stamps" in n for n in report.notes)
    path = out / TEMPLATE_FILE
    stamp = os.stat(path).st_mtime_ns
    with fits.open(path) as hdul:
        assert hdul[0].header["NTEMPL"] == 300 and hdul[0].header["TBNGAL"] == 300
        assert hdul["POINTS"].data.shape == (10, 2)
    rows, hdr = read_catalog(out / "catalogs" / "task-000000.fits")
    assert hdr["MEASMETH"] == "moments" and hdr["MNTEMPL"] == 300
    assert {"moments", "n_templates", "flags", "P", "Q", "R"} <= set(rows.dtype.names)
    assert len(rows) == 20 and np.all(rows["n_templates"][rows["usable"][:, 0]] > 0)
    _check_terms(rows)
    # resumed: nothing redone, the set not rebuilt
    again = run_campaign(cfg, out)
    assert again.n_skipped == 2 and again.n_run == 0
    assert os.stat(path).st_mtime_ns == stamp
    s = summarize(str(out), write=False)
    assert s["method"] == "moments" and s["n_objects"] == 40
    assert main(["summarize", str(out), "--no-write"]) == 0
    # another template configuration is refused by name
    with pytest.raises(RunError, match="moments.n_templates"):
        run_campaign(_campaign(moments={"n_templates": 310}), out)
    # what the tasks receive: the path of the set, not the set
    assert campaign_method_context(cfg, out) == {"templates": str(path)}
    # the same set given as a file measures the same rows
    given = run_campaign(_campaign(moments={"templates": str(path)}), tmp_path / "given")
    assert given.complete and not (tmp_path / "given" / TEMPLATE_FILE).exists()
    other, _ = read_catalog(tmp_path / "given" / "catalogs" / "task-000000.fits")
    for name in ("P", "Q", "R", "n_templates", "moments"):
        np.testing.assert_array_equal(rows[name], other[name])


def test_a_campaign_in_template_blocks_reuses_the_set_and_sums_fewer(tmp_path):
    """moments.template_blocks: 3 with the same set (given as the file an auto campaign
    built): the header says so, every target sums at most a block's worth of templates
    (the block size bounds n_templates), the rows differ from the whole set's, and a
    second run gives the same rows (the block is drawn from each pair's stream)."""
    whole = tmp_path / "whole"
    run_campaign(_campaign(), whole)
    path = str(whole / TEMPLATE_FILE)
    rows_all, _ = read_catalog(whole / "catalogs" / "task-000000.fits")
    runs = []
    for name in ("a", "b"):
        cfg = _campaign(moments={"templates": path, "template_blocks": 3,
                                 "min_templates": 100})
        assert run_campaign(cfg, tmp_path / name).complete
        runs.append(read_catalog(tmp_path / name / "catalogs" / "task-000000.fits"))
    (rows, hdr), (again, _) = runs
    assert hdr["MNBLOCK"] == 3 and hdr["MNTEMPL"] == 300
    used = rows["usable"][:, 0]
    assert np.all(rows["n_templates"][used] <= 100)
    assert np.any(rows["n_templates"] < rows_all["n_templates"])
    for name in ("P", "Q", "R", "n_templates"):
        np.testing.assert_array_equal(rows[name], again[name])
    _check_terms(rows)


def test_a_template_file_from_other_settings_is_refused(tmp_path):
    cfg = _campaign()
    (tmp_path / "c").mkdir()
    from pqrshear.moments.build import write_templates

    rng = np.random.default_rng(1)
    n, E = 250, 10
    ts = TemplateSet(KSigmaWeight(sigma=2.5), campaign_points(cfg), rng.normal(size=(n, E, 6)),
                     rng.normal(size=(n, E, 6, 2)), rng.normal(size=(n, E, 6, 2, 2)),
                     rng.normal(size=(n, E, 2)))
    write_templates(ts, tmp_path / "c" / TEMPLATE_FILE, {"settings": "0" * 16})
    with pytest.raises(RunError, match="built from other settings"):
        campaign_method_context(cfg, tmp_path / "c")


def test_the_templates_stream_is_not_a_pairs_stream():
    a = template_rng(3).standard_normal(4)
    assert not np.allclose(a, pair_rng(3, 10, 0).standard_normal(4))
    np.testing.assert_array_equal(a, template_rng(3).standard_normal(4))


@pytest.mark.slow
def test_pool_workers_read_the_templates_file_and_give_the_same_rows(tmp_path):
    one = run_campaign(_campaign(), tmp_path / "one")
    two = run_campaign(_campaign(run={"n_workers": 2}), tmp_path / "two")
    assert one.complete and two.complete
    for k in (0, 1):
        a, _ = read_catalog(tmp_path / "one" / "catalogs" / f"task-00000{k}.fits")
        b, _ = read_catalog(tmp_path / "two" / "catalogs" / f"task-00000{k}.fits")
        for name in ("P", "Q", "R", "n_templates", "moments"):
            np.testing.assert_array_equal(a[name], b[name])


# --------------------------------------------------------------------------- measure
@pytest.fixture(scope="module")
def stamp_files(tmp_path_factory):
    """A deep (noiseless) stamp file of 250 galaxies of the campaign's population and a
    target file of 10 noisy ring pairs (20 stamps), in pixels."""
    d = tmp_path_factory.mktemp("moments_measure")
    cfg = _campaign()
    deep = str(d / "deep.fits")
    write_stamps(deep, list(population_observations(cfg, 250, np.random.default_rng(1))))
    obs = []
    for p in range(10):
        pair = simulate_sheared_pairs(sim_spec(cfg), pair_rng(cfg.seed, 10, p),
                                      [tuple(cfg.sim.shear)])[0]
        obs += list(pair.obs)
    targets = str(d / "targets.fits")
    write_stamps(targets, obs)
    return d, deep, targets


def test_templates_command_and_measure_with_moments(stamp_files, capsys):
    d, deep, targets = stamp_files
    t = str(d / "t.fits")
    assert main(["templates", deep, "--out", t, "--set", "moments.sigma=2.5",
                 "--rotations", "2"]) == 0
    assert "500 templates from 250 of 250 stamps (2 per stamp)" in capsys.readouterr().out
    assert main(["templates", deep, "--out", t, "--set", "moments.sigma=2.5"]) == 2
    assert "exists" in capsys.readouterr().err
    assert main(["templates", deep, "--out", deep, "--set", "moments.sigma=2.5"]) == 2
    assert "is an input" in capsys.readouterr().err
    cat = str(d / "m.fits")
    assert main(["measure", targets, "--out", cat, "--method", "moments", "--templates", t,
                 "--workers", "1", "--quiet"]) == 0
    rows, hdr = read_catalog(cat)
    assert hdr["MEASMETH"] == "moments" and hdr["MNTEMPL"] == 500 and hdr["MWSIGMA"] == 2.5
    assert len(rows) == 20 and {"n_templates", "moments", "flags"} <= set(rows.dtype.names)
    assert np.all(np.isfinite(rows["moments"][rows["usable"][:, 0]]))
    _check_terms(rows, rtol=1e-5)
    # a row does not depend on the chunking (which target a method instance saw first)
    cat7 = str(d / "m7.fits")
    assert main(["measure", targets, "--out", cat7, "--method", "moments", "--templates", t,
                 "--workers", "1", "--quiet", "--set", "run.chunk_size=7"]) == 0
    rows7, _ = read_catalog(cat7)
    for name in ("P", "Q", "R", "n_templates", "flags"):
        np.testing.assert_array_equal(rows[name], rows7[name], err_msg=name)
    # a flux-moment cut through the configuration: every target above it is dropped
    # inside the likelihood (NOT_SELECTED, the terms of 1 - P_sel) and stays in the sums
    from pqrshear import flags

    top = float(np.nanmax(rows["moments"][:, 0]))
    cut = str(d / "mcut.fits")
    assert main(["measure", targets, "--out", cut, "--method", "moments", "--templates", t,
                 "--workers", "1", "--quiet", "--set", f"moments.flux_min={2 * top}"]) == 0
    rows_cut, hdr_cut = read_catalog(cut)
    assert hdr_cut["SELFMIN"] == 2 * top
    assert np.all(rows_cut["flags"] & flags.NOT_SELECTED)
    _check_terms(rows_cut, rtol=1e-5)
    out = str(d / "shear.json")
    assert main(["shear", cat, "--out", out]) == 0
    with open(out) as fh:
        result = json.load(fh)
    assert result["n_selected"] == 20 and np.all(np.isfinite(result["shear"]))


def test_which_templates_are_summed_does_not_depend_on_the_first_target(stamp_files):
    """The k-d tree is whitened by the first target's covariance; the templates summed
    (those within the cut in the target's own metric) and so P, Q, R must not depend on
    it: a method primed with a covariance of another shape gives the same terms."""
    from pqrshear.data import open_stamps
    from pqrshear.data.measure import measure_points

    d, deep, targets = stamp_files
    t = str(d / "t_cut.fits")
    assert main(["templates", deep, "--out", t, "--set", "moments.sigma=2.5", "--quiet"]) == 0
    cfg = load_measure_config(overrides={"method": "moments", "moments.templates": t})
    points = measure_points(cfg)
    with open_stamps(targets) as src:
        obs = src.read(3).obs
    plain, primed = make_method(cfg), make_method(cfg)
    ref = plain.measure(obs, points)
    cov = np.diag(np.diag(ref.values["moments_cov"])) * np.array([1.0, 30.0, 1.0, 1.0])
    sampler = primed._sampler_at(points, cov)           # a tree whitened by another shape
    got = primed.measure(obs, points)
    even = ref.values["moments"][:4]
    raw = sampler.candidates(even, ref.values["moments_cov"])
    own = plain._sampler_at(points, None).candidates(even, ref.values["moments_cov"])
    assert len(raw) != len(own)  # the trees' candidates differ ...
    assert got.values["n_templates"] == ref.values["n_templates"]  # ... the sums do not
    for a, b in zip(got.terms, ref.terms, strict=True):
        np.testing.assert_array_equal(a, b)


def test_too_few_templates_are_refused_with_the_number(stamp_files, capsys):
    d, deep, _ = stamp_files
    assert main(["templates", deep, "--out", str(d / "few.fits"), "--set",
                 "moments.sigma=2.5", "--set", "moments.min_templates=1000"]) == 2
    err = capsys.readouterr().err
    assert "250 templates from 250 of 250 stamps" in err
    assert "at least 1000 templates are needed" in err and "1000 usable stamps" in err
    assert not os.path.exists(d / "few.fits")


def test_measure_refuses_templates_of_another_weight_or_points(stamp_files, tmp_path, capsys):
    d, deep, targets = stamp_files
    t = str(tmp_path / "t.fits")
    assert main(["templates", deep, "--out", t, "--set", "moments.sigma=2.5", "--quiet"]) == 0
    cat = str(tmp_path / "m.fits")
    base = ["measure", targets, "--out", cat, "--method", "moments", "--templates", t,
            "--workers", "1", "--quiet"]
    assert main(base + ["--set", "moments.sigma=3"]) == 2
    assert "moments.sigma is 3 but the templates" in capsys.readouterr().err
    assert main(base + ["--set", "estimate.center=[0.01, 0]"]) == 2
    assert "other expansion points" in capsys.readouterr().err
    assert not os.path.exists(cat + ".parts")  # refused before anything was written
    assert main(["measure", targets, "--out", cat, "--templates", t, "--quiet"]) == 2
    assert "add --method moments" in capsys.readouterr().err
    # a campaign given this set (built about zero shear, not about its truth) is refused
    # before its directory exists
    with pytest.raises(TemplateError, match="other expansion points"):
        run_campaign(_campaign(moments={"templates": t}), tmp_path / "camp")
    assert not (tmp_path / "camp").exists()


def test_templates_from_a_meds_file_count_what_is_left_out(tmp_path, capsys):
    """MEDS input through measure's reader (the coadd cutout): 12 blobs in arcsec; a
    weight too narrow for the pixels leaves every stamp out, counted by reason."""
    from helpers import meds_hdus, write

    meds = write(meds_hdus(n=12), tmp_path / "deep.meds.fits")
    out = str(tmp_path / "t.fits")
    base = ["templates", meds, "--out", out, "--set", "moments.min_templates=10"]
    assert main(base + ["--set", "moments.sigma=2.0"]) == 0
    assert "12 templates from 12 of 12 stamps" in capsys.readouterr().out
    assert TemplateSet.read(out).points.shape == (10, 2)
    assert main(base + ["--set", "moments.sigma=0.1", "--overwrite"]) == 2
    err = capsys.readouterr().err
    assert "0 templates from 0 of 12 stamps" in err and "left out: 12 BAD_INPUT" in err
    assert TemplateSet.read(out).weight.sigma == 2.0  # the refused build replaced nothing
