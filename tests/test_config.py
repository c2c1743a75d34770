"""Configuration: one schema for campaigns and measurements, paper settings in the paper's
files, validation naming the key, old key names, hashes of committed campaigns, overrides,
serialisation, and configuration files that are data."""

import glob
import json
import math
import os
import pickle
import subprocess
import sys
import warnings

import pytest
import yaml

from pqrshear.config import (
    DEFAULT_CAMPAIGN,
    EXECUTOR_KEYS,
    Config,
    MeasureConfig,
    PqrshearFutureWarning,
    config_from_dict,
    describe_defaults,
    describe_measure_keys,
    load_config,
    load_measure_config,
    parse_override,
    stored_config,
)
from pqrshear.config.schema import MAX_CONFIG_BYTES, MAX_DEPTH, read_yaml
from pqrshear.config.sections import EstimateSection, FitSection, PriorSection, RunSection
from pqrshear.errors import ConfigError

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIGS = os.path.join(ROOT, "configs")
RESULTS = os.path.join(ROOT, "results", "validation")
FIG2_S2N = [10, 15, 23, 35, 53, 81, 123, 187, 285, 433, 658, 1000]
sys.path.insert(0, os.path.join(ROOT, "scripts"))


# --------------------------------------------------------------------------- one schema
def test_shared_sections_are_one_definition():
    c, m = load_config(), load_measure_config()
    for name, cls in (("fit", FitSection), ("prior", PriorSection),
                      ("estimate", EstimateSection)):
        assert type(getattr(c, name)) is cls and type(getattr(m, name)) is cls
    assert isinstance(c.run, RunSection) and isinstance(m.run, RunSection)
    # the same names and the same defaults, but for the few a command sets itself
    ck = {k: v for k, v, _ in describe_defaults()}
    mk = {k: v for k, v, _ in describe_measure_keys()}
    shared = [k for k in ck if k.split(".")[0] in ("fit", "prior", "estimate")]
    assert set(shared) <= set(mk)
    differ = {k for k in shared if ck[k] != mk[k]}
    assert differ == {"prior.shape_sigma", "prior.cen_sigma", "prior.T_mean", "prior.T_sd",
                      "prior.flux_mean", "prior.flux_sd", "prior.size", "estimate.center",
                      "fit.psf_fit", "fit.psf_ngauss", "estimate.expand"}
    assert "sim.s2n" in ck and "sim.s2n" not in mk
    assert "input.cutout" in mk and "input.cutout" not in ck
    assert "run.pairs_per_task" in ck and "run.chunk_size" in mk


def test_keys_listing_shows_each_commands_defaults(capsys):
    from pqrshear.cli import main

    assert main(["config", "--keys", "measure"]) == 0
    out = capsys.readouterr().out
    assert "input.mask_neighbours" in out and "\nsim." not in out
    row = [line for line in out.splitlines() if line.startswith("prior.T_mean ")][0]
    assert " 4.0 " in row
    assert main(["config", "--keys"]) == 0
    out = capsys.readouterr().out
    row = [line for line in out.splitlines() if line.startswith("sim.n_pairs ")][0]
    assert str(DEFAULT_CAMPAIGN["sim"]["n_pairs"]) in row  # what `pqrshear run` really uses
    row = [line for line in out.splitlines() if line.startswith("prior.T_mean ")][0]
    assert '"sim"' in row


def test_sim_defaults_are_the_papers_choices():
    c = config_from_dict({})
    assert (c.sim.model, c.sim.backend) == ("exp", "mixture")
    assert c.sim.T_mean == 4.0 and c.sim.T_scatter == 0.3
    assert (c.sim.flux_mean, c.sim.flux_sd) == (100.0, 30.0)
    assert c.sim.cen_sigma == 0.1 and c.sim.shape_sigma == 0.3
    assert c.sim.psf_T == 4.0 and c.sim.nsub == 16  # T = 2 sigma^2, sigma = sqrt(2) px
    assert c.sim.shear == (0.08, 0.0) and c.fit_model == "exp"
    assert (c.fit.nwalkers, c.fit.burnin, c.fit.nstep, c.fit.a) == (80, 400, 200, 2.0)
    # the package's choices for the fit; the paper's files set the paper's explicitly
    assert c.fit.sampler == "isample" and c.fit.pixel_integration == "box"
    assert c.estimate.expand == "center" and c.estimate.center == "truth"
    assert c.stencil_center == c.sim.shear and c.shape_sigma == 0.3
    assert c.estimate.correction == "jackknife" and c.fit.isample.n_samples == 1000


def test_default_campaign_and_the_yaml_copies():
    import default_config

    assert default_config.main(["--check"]) == 0
    c = load_config()
    assert c.sim.s2n == 50.0 and c.sim.noise_cancel
    assert c.get("sim.n_pairs") == DEFAULT_CAMPAIGN["sim"]["n_pairs"]
    assert load_config(os.path.join(CONFIGS, "default.yaml")) == c
    assert load_measure_config(os.path.join(CONFIGS, "measure.yaml")) == load_measure_config()


def test_default_yaml_check_detects_a_stale_file(tmp_path, monkeypatch):
    import default_config

    (tmp_path / "configs").mkdir()
    for name in default_config.FILES:
        text = open(os.path.join(CONFIGS, name)).read()
        (tmp_path / "configs" / name).write_text(text.replace("seed: 314159", "seed: 1"))
    monkeypatch.setattr(default_config, "ROOT", str(tmp_path))
    assert default_config.main(["--check"]) == 1


def test_every_key_documented():
    for rows in (describe_defaults(), describe_measure_keys()):
        keys = [k for k, _, _ in rows]
        assert len(keys) == len(set(keys)) and all(doc for _, _, doc in rows)
    keys = [k for k, _, _ in describe_defaults()]
    assert "fit.isample.df" in keys and "run.cluster" in keys


# --------------------------------------------------------------------------- validation
@pytest.mark.parametrize("override,key", [
    ("sim.s2n=-1", "sim.s2n"),
    ("sim.s2n=0", "sim.s2n"),
    ("sim.s2n=.nan", "sim.s2n"),
    ("sim.s2n=-inf", "sim.s2n"),
    ("sim.s2n=loud", "sim.s2n"),
    ("sim.shear=[1, 0]", "sim.shear"),
    ("sim.shear=[0.8, 0.7]", "sim.shear"),
    ("sim.shear=[0.1]", "sim.shear"),
    ("sim.shear=0.1", "sim.shear"),
    ("sim.shear=[0.1, x]", "sim.shear[1]"),
    ("sim.model=sersic", "sim.model"),
    ("sim.backend=fft", "sim.backend"),
    ("sim.n_pairs=0", "sim.n_pairs"),
    ("sim.n_pairs=2.5", "sim.n_pairs"),
    ("sim.n_pairs=100000000000000000000000", "sim.n_pairs"),
    ("sim.nsub=true", "sim.nsub"),
    ("sim.T_mean=-4", "sim.T_mean"),
    ("sim.noise_cancel=3", "sim.noise_cancel"),
    ("fit.sampler=metropolis", "fit.sampler"),
    ("fit.nwalkers=many", "fit.nwalkers"),
    ("fit.nwalkers=81", "fit.nwalkers"),
    ("fit.nwalkers=4", "fit.nwalkers"),
    ("fit.a=0.5", "fit.a"),
    ("fit.model=sersic", "fit.model"),
    ("fit.isample.n_samples=1", "fit.isample.n_samples"),
    ("fit.isample.scale=0", "fit.isample.scale"),
    ("fit.isample.boundary_width=1.5", "fit.isample.boundary_width"),
    ("fit.isample.boundary_width=0", "fit.isample.boundary_width"),
    ("fit.isample.boundary_width=wide", "fit.isample.boundary_width"),
    ("fit.merge_tol=0.5", "fit.merge_tol"),
    ("fit.merge_tol=-1e-6", "fit.merge_tol"),
    ("fit.merge_tol=tight", "fit.merge_tol"),
    ("fit.isample.target=prior", "fit.isample.target"),
    ("fit.psf_tol=0.5", "fit.psf_tol"),
    ("estimate.drop_flags=[EXCEPTION, OOPS]", "estimate.drop_flags[1]"),
    ("estimate.drop_flags=EXCEPTION", "estimate.drop_flags"),
    ("sim.stamp_size=2", "sim.stamp_size"),
    ("estimate.expand=somewhere", "estimate.expand"),
    ("estimate.center=[0.9, 0.9]", "estimate.center"),
    ("estimate.correction=bootstrap", "estimate.correction"),
    ("estimate.stencil_step=0.7", "estimate.stencil_step"),
    ("prior.T_mean=-1", "prior.T_mean"),
    ("prior.shape_sigma=null", "prior.shape_sigma"),
    ("run.pairs_per_task=0", "run.pairs_per_task"),
    ("run.n_workers=0", "run.n_workers"),
    ("run.measure=nocolon", "run.measure"),
    ("run.measure=os:system", "run.measure"),
    ("run.cluster={kwargs: {cores: 4}}", "run.cluster.class"),
    ("run.cluster={class: subprocess.Popen, kwargs: {args: ls}}", "run.cluster.class"),
    ("run.cluster={class: distributed.LocalCluster, adapt: {minimum: 3, maximum: 1}}",
     "run.cluster.adapt.maximum"),
    ("run.cluster={class: distributed.LocalCluster, adapt: {maximum: 2}, scale: 2}",
     "run.cluster.scale"),
    ("run.cluster={class: distributed.LocalCluster, typo: 1}", "run.cluster.typo"),
    ("seed=-1", "seed"),
    ("sim.foo=1", "sim.foo"),
    ("fit.isample.bogus=1", "fit.isample.bogus"),
    ("bogus=1", "bogus"),
])
def test_bad_values_name_the_key(override, key):
    with pytest.raises(ConfigError) as err:
        load_config(overrides=[override])
    assert err.value.key == key
    assert key in str(err.value)
    assert isinstance(err.value, ValueError)
    back = pickle.loads(pickle.dumps(err.value))
    assert back.key == key


def test_a_config_cannot_name_code(tmp_path):
    marker = tmp_path / "ran"
    for text in (f"run:\n  cluster:\n    class: subprocess.Popen\n    kwargs:\n      args: "
                 f"touch {marker}\n      shell: true\n",
                 "run:\n  measure: os:system\n"):
        f = tmp_path / "c.yaml"
        f.write_text(text)
        with pytest.raises(ConfigError):
            load_config(f)
        with pytest.raises(ConfigError):
            load_measure_config(f)
    assert not marker.exists()
    assert load_config(overrides={"run.measure": None}) == load_config()  # old files: null


def test_scheduler_and_cluster_exclusive():
    with pytest.raises(ConfigError) as err:
        load_config(overrides={"run.scheduler": "tcp://x:1",
                               "run.cluster": {"class": "distributed.LocalCluster"}})
    assert err.value.key == "run.cluster"


def test_cluster_spec_normalised():
    c = load_config(overrides=["run.cluster={class: dask_jobqueue.SLURMCluster, "
                               "kwargs: {cores: 4, memory: 8GB}, adapt: {maximum: 10}}"])
    assert c.run.cluster == {"class": "dask_jobqueue.SLURMCluster",
                             "kwargs": {"cores": 4, "memory": "8GB"},
                             "adapt": {"minimum": 0, "maximum": 10}, "scale": None}
    c2 = c.replace(["run.cluster.kwargs.cores=8"])
    assert c2.run.cluster["kwargs"] == {"cores": 8, "memory": "8GB"}
    assert c.hash() == c2.hash()  # executor settings are not science


# --------------------------------------------------------------------------- files are data
def test_yaml_file_errors(tmp_path):
    with pytest.raises(ConfigError) as err:
        load_config(tmp_path / "missing.yaml")
    assert "missing.yaml" in str(err.value) and err.value.key is None
    bad = tmp_path / "bad.yaml"
    bad.write_text("sim: [unclosed\n")
    with pytest.raises(ConfigError, match="bad.yaml.*not a valid configuration"):
        load_config(bad)
    listy = tmp_path / "list.yaml"
    listy.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError):
        load_config(listy)
    unknown = tmp_path / "unknown.yaml"
    unknown.write_text("sim:\n  model: exp\n  s2m: 10\n")
    with pytest.raises(ConfigError) as err:
        load_config(unknown)
    assert err.value.key == "sim.s2m"
    section = tmp_path / "section.yaml"
    section.write_text("sim: 3\n")
    with pytest.raises(ConfigError) as err:
        load_config(section)
    assert err.value.key == "sim"


def _alias_bomb(depth, width=10):
    lines = ["a0: &a0 [x]"]
    for d in range(1, depth + 1):
        lines.append(f"a{d}: &a{d} [" + ", ".join([f"*a{d - 1}"] * width) + "]")
    return "run:\n  cluster:\n    class: distributed.LocalCluster\n    kwargs:\n" + "".join(
        f"      {line}\n" for line in lines)


def test_yaml_bombs_and_non_text_are_refused_fast(tmp_path):
    import time

    cases = {"bomb.yaml": _alias_bomb(7).encode(),
             "deep.yaml": ("x: " + "[" * 500 + "]" * 500 + "\n").encode(),
             "tag.yaml": b"seed: !!python/object/apply:os.system ['true']\n",
             "latin1.yaml": "sim:\n  model: exp  # caf\xe9\n".encode("latin-1"),
             "huge.yaml": b"#" * (MAX_CONFIG_BYTES + 1)}
    messages = {"bomb.yaml": "aliases", "deep.yaml": f"deeper than {MAX_DEPTH}",
                "tag.yaml": "python/object", "latin1.yaml": "not UTF-8",
                "huge.yaml": "the limit"}
    for name, data in cases.items():
        path = tmp_path / name
        path.write_bytes(data)
        t0 = time.perf_counter()
        with pytest.raises(ConfigError, match=messages[name]) as err:
            read_yaml(path)
        assert time.perf_counter() - t0 < 5.0 and name in str(err.value)
    # the same through the command line: exit status 2 and the message
    from pqrshear.cli import main

    assert main(["run", str(tmp_path / "bomb.yaml"), "--out", str(tmp_path / "o")]) == 2
    assert not (tmp_path / "o").exists()


def test_file_then_overrides(tmp_path):
    f = tmp_path / "c.yaml"
    f.write_text("seed: 7\nsim:\n  s2n: .inf\n  shear: [0.02, 0]\nfit: {sampler: emcee}\n")
    c = load_config(f, ["sim.s2n=inf", "sim.n_pairs=300", "fit.model=dev"])
    assert c.seed == 7 and math.isinf(c.sim.s2n) and c.sim.shear == (0.02, 0.0)
    assert c.sim.n_pairs == 300 and c.fit_model == "dev" and c.sim.model == "exp"
    assert c.fit.nwalkers == 80 and c.fit.sampler == "emcee"  # defaults kept
    assert load_config(f).sim.n_pairs == 10000  # a file is laid over the schema defaults


def test_parse_override():
    assert parse_override("sim.shear=[0.02, 0]") == ("sim.shear", [0.02, 0])
    assert parse_override("fit.model=null") == ("fit.model", None)
    assert parse_override("sim.s2n=1e3") == ("sim.s2n", "1e3")  # YAML 1.1: a string
    assert parse_override("run.scheduler=tcp://h:1") == ("run.scheduler", "tcp://h:1")
    for bad in ("sim.s2n", "=3", "sim.shear=[0.1,"):
        with pytest.raises(ConfigError):
            parse_override(bad)


# --------------------------------------------------------------------------- old keys
def test_old_measure_keys_still_work_with_a_warning():
    new = load_measure_config(overrides={"fit.isample.n_samples": 300,
                                         "estimate.center": [0.01, 0.0]})
    with pytest.warns(PqrshearFutureWarning, match="fit.isample.n_samples"):
        old = load_measure_config(overrides={"fit.n_samples": 300,
                                             "estimate.center": [0.01, 0.0]})
    assert old == new
    with pytest.warns(PqrshearFutureWarning, match="estimate.center"):
        old = load_measure_config(overrides={"fit.isample.n_samples": 300,
                                             "estimate.expand": [0.01, 0.0]})
    assert old == new
    with pytest.raises(ConfigError, match="both given"):
        load_measure_config(overrides={"fit.n_samples": 3, "fit.isample.n_samples": 4})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert load_config(overrides={"estimate.expand": "truth"}).estimate.expand == "center"


# --------------------------------------------------------------------------- hashes
def test_serialisation_round_trip_and_hashes():
    c = load_config(overrides={"sim.s2n": "inf", "sim.shear": [0.05, -0.01]})
    d = c.to_dict()
    assert d["sim"]["s2n"] == "inf" and d["sim"]["shear"] == [0.05, -0.01]
    assert config_from_dict(d) == c
    assert config_from_dict(yaml.safe_load(c.to_yaml())) == c
    assert pickle.loads(pickle.dumps(c)) == c
    h = c.hash()
    assert len(h) == 16 and int(h, 16) >= 0
    for key in EXECUTOR_KEYS:
        value = {"sim.n_pairs": 77, "run.n_workers": 3, "run.scheduler": "tcp://a:1",
                 "run.cluster": None, "run.progress": False}[key]
        assert c.replace(**{key: value}).hash() == h
    assert c.replace(**{"sim.n_pairs": 77}).hash(science=False) != c.hash(science=False)
    for key, value in (("seed", 1), ("sim.s2n", 20), ("fit.nstep", 100),
                       ("estimate.expand", "zero"), ("run.pairs_per_task", 7),
                       ("prior.T_mean", 3.0), ("estimate.center", [0.0, 0.0]),
                       ("fit.pixel_integration", 0)):
        assert c.replace(**{key: value}).hash() != h, key
    m = load_measure_config()
    assert m.replace(["run.n_workers=4", "run.chunk_size=7"]).hash() == m.hash()


def test_every_committed_campaign_keeps_its_hash():
    """The hash of every committed campaign's stored configuration, read by this version,
    is the one in its manifest; and its files in configs/paper/ (with the overrides of
    scripts/validate.py) resolve to it, so that it can be resumed and extended."""
    import validate

    dirs = sorted(glob.glob(os.path.join(RESULTS, "*", "manifest.json")))
    assert len(dirs) > 90
    for path in dirs:
        with open(path) as fh:
            man = json.load(fh)
        assert stored_config(man["config"]).hash() == man["config_hash"], path
    plan = {r["name"]: r for r in validate.plan()}
    for path in dirs:
        name = os.path.basename(os.path.dirname(path))
        r = plan[name]
        with open(path) as fh:
            stored = json.load(fh)["config_hash"]
        assert load_config(r["path"], {**r["set"], "run.progress": False}).hash() == stored


def test_a_changed_neutral_key_changes_the_hash():
    with open(os.path.join(RESULTS, "fig2-exp-s1000", "manifest.json")) as fh:
        man = json.load(fh)
    cfg = stored_config(man["config"])
    assert cfg.fit.pixel_integration == 0  # absent from the old file: its value then
    assert cfg.replace(**{"fit.pixel_integration": 2}).hash() != man["config_hash"]
    assert cfg.replace(**{"prior.T_mean": 4.0}).hash() != man["config_hash"]
    # the importance samples in the order drawn, as every campaign before the key
    assert cfg.fit.isample.shuffle is False and load_config().fit.isample.shuffle is True
    assert cfg.replace(**{"fit.isample.shuffle": True}).hash() != man["config_hash"]
    # and the LM covariance at the boundary
    assert cfg.fit.isample.boundary_width is None
    assert load_config().fit.isample.boundary_width == 0.3
    assert cfg.replace(**{"fit.isample.boundary_width": 0.3}).hash() != man["config_hash"]
    # and the model's own table in the sampler
    assert cfg.fit.merge_tol is None and load_config().fit.merge_tol == 1e-4
    assert cfg.replace(**{"fit.merge_tol": 1e-4}).hash() != man["config_hash"]
    # and the proposals aimed at the likelihood
    assert cfg.fit.isample.target == "likelihood"
    assert load_config().fit.isample.target == "posterior"  # today's default
    shuffled = cfg.replace(**{"fit.isample.shuffle": True})  # as the posterior target needs
    assert (shuffled.replace(**{"fit.isample.target": "posterior"}).hash()
            != shuffled.hash())


def test_numbers_in_exponent_notation():
    """PyYAML reads 1e-6 (no dot) as a string; the numeric keys take it as the number,
    and 0 for the merge is no merge (null)."""
    cfg = load_config(overrides=["fit.psf_tol=1e-6", "fit.merge_tol=2E-6"])
    assert cfg.fit.psf_tol == 1e-6 and cfg.fit.merge_tol == 2e-6
    assert load_config(overrides=["fit.merge_tol=0"]).fit.merge_tol is None
    assert (load_config(overrides=["fit.merge_tol=0"]).hash()
            == load_config(overrides=["fit.merge_tol=null"]).hash())
    assert load_config(overrides=["estimate.correction=delta"]).estimate.correction == "delta"
    with pytest.raises(ConfigError, match="independent samples"):
        load_config(overrides=["estimate.correction=delta", "fit.sampler=emcee"])
    from pqrshear.config.measure import load_measure_config
    assert load_measure_config(overrides=["estimate.correction=delta"]).estimate.correction \
        == "delta"
    with pytest.raises(ConfigError, match="independent samples"):
        load_measure_config(overrides=["estimate.correction=delta", "fit.sampler=ensemble"])
    assert load_config(overrides=["sim.s2n=1.5e3"]).sim.s2n == 1500.0
    with pytest.raises(ConfigError, match="range.*'1e999'"):
        load_config(overrides=["sim.s2n=1e999"])
    with pytest.raises(ConfigError, match="integer"):
        load_config(overrides=["sim.n_pairs=1e3"])


def test_campaign_manifest_rebuilt_from_an_old_config_yaml(tmp_path):
    """A campaign directory without its manifest is rebuilt from config.yaml and the sums;
    keys added since the yaml was written take their value of that time (the hash-neutral
    one), not today's default, so the rebuilt hash is the campaign's."""
    import shutil

    from pqrshear.campaign.store import CampaignDir

    src = os.path.join(RESULTS, "boundary-iso-dev-s0010")
    with open(os.path.join(src, "manifest.json")) as fh:
        man = json.load(fh)
    dst = tmp_path / "run"
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("manifest.json", "summary.json"))
    text = (dst / "config.yaml").read_text()
    assert "merge_tol" not in text  # written before the key
    cfg = stored_config(man["config"])
    store = CampaignDir(str(dst))
    store.prepare(cfg)
    store.unlock()
    with open(dst / "manifest.json") as fh:
        assert json.load(fh)["config_hash"] == man["config_hash"]


def test_hash_stable_across_processes():
    code = ("from pqrshear.config import load_config; "
            "print(load_config(overrides=['sim.s2n=inf']).hash())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, env=dict(os.environ, PYTHONHASHSEED="123"))
    assert out.stdout.strip() == load_config(overrides=["sim.s2n=inf"]).hash()


def test_config_is_frozen():
    c = Config()
    with pytest.raises(AttributeError):
        c.seed = 3
    with pytest.raises(AttributeError):
        MeasureConfig().seed = 3


def test_paper_configs():
    fig1 = sorted(glob.glob(os.path.join(CONFIGS, "paper", "fig1", "*.yaml")))
    fig2 = sorted(glob.glob(os.path.join(CONFIGS, "paper", "fig2", "*.yaml")))
    c1 = [load_config(f) for f in fig1]
    assert all(math.isinf(c.sim.s2n) for c in c1)
    shears = sorted(c.sim.shear[0] for c in c1)
    assert shears[0] == 0.01 and shears[-1] == 0.2 and len(shears) >= 8
    assert {c.estimate.expand for c in c1} <= {"zero", "center"}
    c2 = [load_config(f) for f in fig2]
    for model in ("exp", "dev"):
        pts = sorted(c.sim.s2n for c in c2 if c.sim.model == model)
        assert pts == FIG2_S2N
    assert all(c.sim.shear == (0.08, 0.0) and c.fit.sampler == "emcee" for c in c2)
    # the paper's fit: one Gaussian for the PSF, models at pixel centres
    assert all(c.fit.pixel_integration == 0 and c.fit.psf_ngauss == 1 for c in c1 + c2)
    assert all(c.estimate.expand in ("center", "iterate") for c in c2)
    assert all(c.fit_model == c.sim.model for c in c1 + c2)
    seeds = [c.seed for c in c1 + c2]
    assert len(set(seeds)) == len(seeds)


def test_fit_model_names():
    """fit.model: the mixtures, bdf, and bd:F with F in [0, 1]; anything else is refused
    with the choices named."""
    from pqrshear.config import load_config
    from pqrshear.errors import ConfigError

    for name in ("exp", "bdf", "bd:0.3", "bd:1"):
        assert load_config(overrides={"fit.model": name}).fit_model == name
    for bad, text in (("bd:1.5", "in \\[0, 1\\]"), ("bd:x", "followed by the bulge"),
                      ("sersic", "bdf or bd:F")):
        with pytest.raises(ConfigError, match=text):
            load_config(overrides={"fit.model": bad})


def test_a_deep_prior_follows_its_deep_run(tmp_path):
    """scripts/validate.py's deep prior: none before the deep run is complete, a named
    refusal when its catalogs give no prior, the file's prior once fitted, and a refusal
    when the deep run has grown since the fit."""
    import validate

    run = tmp_path / "deep"
    run.mkdir()
    assert validate.deep_prior(str(run)) is None
    (run / "summary.json").write_text(json.dumps({"complete": True, "n_pairs": 10}))
    with pytest.raises(SystemExit, match="no prior from its catalogs"):  # no catalogs
        validate.deep_prior(str(run))
    prior = {"T_mean": 3.5, "T_sd": 0.9, "flux_mean": 98.0, "flux_sd": 29.0,
             "shape_sigma": 0.28, "size": "area"}
    (run / "prior.yaml").write_text(yaml.safe_dump({"prior": prior,
                                                    "deep_run": {"n_pairs": 10}}))
    assert validate.deep_prior(str(run), fit_missing=False) == prior
    (run / "summary.json").write_text(json.dumps({"complete": True, "n_pairs": 20}))
    with pytest.raises(SystemExit, match="fitted to 10 pairs"):
        validate.deep_prior(str(run))


def test_target_sigma_scales_and_never_shrinks_a_plan(tmp_path, monkeypatch):
    """scripts/validate.py's --target-sigma: sigma_m scales as 1/sqrt(n_pairs) from the
    committed summary, nothing for an unsheared run, and a run is never asked for fewer
    pairs than it already plans, with or without a target (the estimate moves as the run
    grows and a campaign cannot shrink: the dev S/N 10 extension was refused so)."""
    import validate

    run = tmp_path / "point"
    run.mkdir()
    assert validate.pairs_for_sigma(str(run), 1e-3) is None
    assert validate.planned_pairs(str(run)) == 0
    summary = {"n_pairs": 1000, "by_expand": {"truth": {"m_err": [2e-3, 2e-3]}}}
    (run / "summary.json").write_text(json.dumps(summary))
    assert validate.pairs_for_sigma(str(run), 1e-3) == 4000
    (run / "manifest.json").write_text(json.dumps({"format": 1,
                                                   "config": {"sim": {"n_pairs": 5000}}}))
    assert validate.planned_pairs(str(run)) == 5000
    summary["by_expand"]["truth"]["m_err"] = [None, None]
    (run / "summary.json").write_text(json.dumps(summary))
    assert validate.pairs_for_sigma(str(run), 1e-3) is None
    # the plan given to the campaign: the larger of the estimate and the run's own size
    summary["by_expand"]["truth"]["m_err"] = [2e-3, 2e-3]
    (run / "summary.json").write_text(json.dumps(summary))
    asked = []

    def fake_run(cfg, out, **kw):
        asked.append(cfg.sim.n_pairs)
        raise KeyboardInterrupt

    monkeypatch.setattr(validate, "OUT", str(tmp_path))
    monkeypatch.setattr(validate, "run_campaign", fake_run)
    monkeypatch.setattr(validate, "plan", lambda: [dict(
        name="point", path=None, set={"sim.n_pairs": 100, "run.pairs_per_task": 50})])
    assert validate.main(["--target-sigma", "1e-3"]) == 130
    assert validate.main(["--target-sigma", "5e-4"]) == 130
    # without a target, and scaled, a run grown past its plan resumes at its own size
    assert validate.main([]) == 130
    assert validate.main(["--scale", "80"]) == 130
    assert asked == [5000, 16000, 5000, 8000]
    (run / "manifest.json").write_text("{not json")
    assert validate.planned_pairs(str(run)) == 0


def test_posterior_target_needs_alike_jackknife_groups():
    """The posterior target's two sets in the order drawn would make the jackknife's groups
    unlike: refused, by name, in campaigns and measurements; fine shuffled, with the delta
    correction, or with the likelihood target."""
    from pqrshear.config.measure import load_measure_config

    post = "fit.isample.target=posterior"
    for load in (load_config, load_measure_config):
        with pytest.raises(ConfigError, match="fit.isample.shuffle"):
            load(overrides=["fit.isample.shuffle=false", post])
        for ok in (["estimate.correction=delta", post], ["fit.isample.target=likelihood"],
                   ["estimate.correction=null", post]):
            assert load(overrides=["fit.isample.shuffle=false", *ok]).fit.isample.shuffle \
                is False
