"""Configuration: paper defaults, the default campaign, validation naming the key,
overrides, serialisation and hashes, and the shipped YAML files."""

import glob
import math
import os
import pickle
import subprocess
import sys

import pytest
import yaml

from pqrshear.config import (
    DEFAULT_CAMPAIGN,
    EXECUTOR_KEYS,
    Config,
    apply_overrides,
    config_from_dict,
    describe_defaults,
    load_config,
    parse_override,
)
from pqrshear.errors import ConfigError

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIGS = os.path.join(ROOT, "configs")
FIG2_S2N = [10, 15, 23, 35, 53, 81, 123, 187, 285, 433, 658, 1000]


def test_defaults_are_the_papers_choices():
    c = config_from_dict({})
    assert (c.sim.model, c.sim.backend) == ("exp", "mixture")
    assert c.sim.T_mean == 4.0 and c.sim.T_scatter == 0.3
    assert (c.sim.flux_mean, c.sim.flux_sd) == (100.0, 30.0)
    assert c.sim.cen_sigma == 0.1 and c.sim.shape_sigma == 0.3
    assert c.sim.psf_T == 4.0 and c.sim.nsub == 16  # T = 2 sigma^2, sigma = sqrt(2) px
    assert c.sim.shear == (0.08, 0.0)
    assert c.fit.sampler == "emcee" and c.fit_model == "exp"
    assert (c.fit.nwalkers, c.fit.burnin, c.fit.nstep, c.fit.a) == (80, 400, 200, 2.0)
    assert c.estimate.expand == "truth"
    # not a paper setting: the per-galaxy ratio-bias correction is on by default
    assert c.estimate.correction == "jackknife"
    assert c.fit.psf_ngauss == 1 and c.fit.isample.n_samples == 1000


def test_required_keys_exist():
    c = load_config()
    for key in ("seed", "sim.model", "sim.backend", "sim.n_pairs", "sim.s2n", "sim.shear",
                "fit.sampler", "fit.nwalkers", "fit.burnin", "fit.nstep", "estimate.expand",
                "run.pairs_per_task", "fit.a", "fit.isample.n_samples", "fit.isample.df",
                "run.n_workers", "run.scheduler", "run.cluster"):
        c.get(key)
    with pytest.raises(ConfigError) as err:
        c.get("sim.nope")
    assert err.value.key == "sim.nope"


def test_default_campaign_and_its_yaml_copy():
    c = load_config()
    assert c.fit.sampler == "isample" and c.sim.s2n == 50.0 and c.sim.model == "exp"
    assert 1000 <= c.sim.n_pairs <= 10000
    assert c.get("sim.n_pairs") == DEFAULT_CAMPAIGN["sim"]["n_pairs"]
    assert load_config(os.path.join(CONFIGS, "default.yaml")) == c


def test_every_key_documented():
    rows = describe_defaults()
    keys = [k for k, _, _ in rows]
    assert len(keys) == len(set(keys)) and all(doc for _, _, doc in rows)
    assert "fit.isample.df" in keys and "run.cluster" in keys
    with open(os.path.join(CONFIGS, "default.yaml")) as fh:
        text = fh.read()
    for key in keys:
        assert f"{key.split('.')[-1]}:" in text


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
    ("sim.nsub=true", "sim.nsub"),
    ("sim.T_mean=-4", "sim.T_mean"),
    ("sim.noise_cancel=3", "sim.noise_cancel"),
    ("fit.sampler=metropolis", "fit.sampler"),
    ("fit.nwalkers=many", "fit.nwalkers"),
    ("fit.a=0.5", "fit.a"),
    ("fit.model=sersic", "fit.model"),
    ("fit.isample.n_samples=1", "fit.isample.n_samples"),
    ("fit.isample.scale=0", "fit.isample.scale"),
    ("estimate.drop_flags=[EXCEPTION, OOPS]", "estimate.drop_flags[1]"),
    ("estimate.drop_flags=EXCEPTION", "estimate.drop_flags"),
    ("sim.stamp_size=2", "sim.stamp_size"),
    ("estimate.expand=somewhere", "estimate.expand"),
    ("estimate.correction=bootstrap", "estimate.correction"),
    ("estimate.stencil_step=0.7", "estimate.stencil_step"),
    ("run.pairs_per_task=0", "run.pairs_per_task"),
    ("run.n_workers=0", "run.n_workers"),
    ("run.measure=nocolon", "run.measure"),
    ("run.cluster={kwargs: {cores: 4}}", "run.cluster.class"),
    ("run.cluster={class: a.B, adapt: {minimum: 3, maximum: 1}}", "run.cluster.adapt.maximum"),
    ("run.cluster={class: a.B, adapt: {maximum: 2}, scale: 2}", "run.cluster.scale"),
    ("run.cluster={class: a.B, typo: 1}", "run.cluster.typo"),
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


def test_scheduler_and_cluster_exclusive():
    with pytest.raises(ConfigError) as err:
        load_config(overrides={"run.scheduler": "tcp://x:1", "run.cluster": {"class": "a.B"}})
    assert err.value.key == "run.cluster"


def test_cluster_spec_normalised():
    c = load_config(overrides=["run.cluster={class: dask_jobqueue.SLURMCluster, "
                               "kwargs: {cores: 4, memory: 8GB}, adapt: {maximum: 10}}"])
    assert c.run.cluster == {"class": "dask_jobqueue.SLURMCluster",
                             "kwargs": {"cores": 4, "memory": "8GB"},
                             "adapt": {"minimum": 0, "maximum": 10}, "scale": None}
    c2 = apply_overrides(c, ["run.cluster.kwargs.cores=8"])
    assert c2.run.cluster["kwargs"] == {"cores": 8, "memory": "8GB"}
    assert c.hash() == c2.hash()  # executor settings are not science


def test_yaml_file_errors(tmp_path):
    with pytest.raises(ConfigError) as err:
        load_config(tmp_path / "missing.yaml")
    assert "missing.yaml" in str(err.value) and err.value.key is None
    bad = tmp_path / "bad.yaml"
    bad.write_text("sim: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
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


def test_file_then_overrides(tmp_path):
    f = tmp_path / "c.yaml"
    f.write_text("seed: 7\nsim:\n  s2n: .inf\n  shear: [0.02, 0]\nfit: {sampler: isample}\n")
    c = load_config(f, ["sim.s2n=inf", "sim.n_pairs=300", "fit.model=dev"])
    assert c.seed == 7 and math.isinf(c.sim.s2n) and c.sim.shear == (0.02, 0.0)
    assert c.sim.n_pairs == 300 and c.fit_model == "dev" and c.sim.model == "exp"
    assert c.fit.nwalkers == 80  # defaults kept
    assert load_config(f).sim.n_pairs == 10000  # a file is laid over the paper defaults


def test_parse_override():
    assert parse_override("sim.shear=[0.02, 0]") == ("sim.shear", [0.02, 0])
    assert parse_override("fit.model=null") == ("fit.model", None)
    assert parse_override("sim.s2n=1e3") == ("sim.s2n", "1e3")  # YAML 1.1: a string
    assert parse_override("run.scheduler=tcp://h:1") == ("run.scheduler", "tcp://h:1")
    for bad in ("sim.s2n", "=3"):
        with pytest.raises(ConfigError):
            parse_override(bad)
    with pytest.raises(ConfigError) as err:
        parse_override("sim.shear=[0.1,")
    assert err.value.key == "sim.shear"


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
                       ("run.measure", "a:b")):
        assert c.replace(**{key: value}).hash() != h, key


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


def test_paper_configs():
    fig1 = sorted(glob.glob(os.path.join(CONFIGS, "paper", "fig1", "*.yaml")))
    fig2 = sorted(glob.glob(os.path.join(CONFIGS, "paper", "fig2", "*.yaml")))
    c1 = [load_config(f) for f in fig1]
    assert all(math.isinf(c.sim.s2n) for c in c1)
    shears = sorted(c.sim.shear[0] for c in c1)
    assert shears[0] == 0.01 and shears[-1] == 0.2 and len(shears) >= 8
    assert {c.estimate.expand for c in c1} <= {"zero", "truth"}
    c2 = [load_config(f) for f in fig2]
    for model in ("exp", "dev"):
        pts = sorted(c.sim.s2n for c in c2 if c.sim.model == model)
        assert pts == FIG2_S2N
    assert all(c.sim.shear == (0.08, 0.0) and c.fit.sampler == "emcee" for c in c2)
    assert all(c.estimate.expand in ("truth", "iterate") for c in c2)
    assert all(c.fit_model == c.sim.model for c in c1 + c2)
    seeds = [c.seed for c in c1 + c2]
    assert len(set(seeds)) == len(seeds)
