"""The scripts under ``benchmarks/`` still run: each answers ``--help``, and the cheapest
measuring paths touched most often run on a few objects (their numbers are not checked
here; the README quotes the full runs)."""

import glob
import os
import subprocess
import sys

import pytest

ROOT = os.path.join(os.path.dirname(__file__), "..")
BENCHMARKS = sorted(glob.glob(os.path.join(ROOT, "benchmarks", "bench_*.py")))


@pytest.fixture(scope="module")
def benchmarks_on_path():
    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    yield
    sys.path.remove(os.path.join(ROOT, "benchmarks"))


@pytest.mark.parametrize("path", BENCHMARKS, ids=os.path.basename)
def test_benchmark_answers_help(path):
    if os.path.basename(path) in ("bench_psf.py", "bench_merge.py"):
        pytest.importorskip("galsim")  # they render GalSim PSFs (the test extra has it)
    res = subprocess.run([sys.executable, path, "--help"], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stderr
    assert "usage" in res.stdout


def test_campaign_overhead_case_runs(benchmarks_on_path):
    """The machinery-only case passes its fake measurement in (a configuration cannot
    name code; the case used to put it in ``run.measure`` and was refused)."""
    import bench_campaign

    out = bench_campaign.run_case("overhead", pairs=8, workers=(1,))
    assert "error" not in out
    assert out["objects_per_core_second_1"] > 0


def test_fit_lm_methods_runs(benchmarks_on_path, capsys):
    import bench_fit
    import numpy as np

    from pqrshear.priors import JointPrior

    bench_fit.lm_methods(2, np.random.default_rng(1), JointPrior.paper())
    out = capsys.readouterr().out
    assert "compiled / scipy" in out
