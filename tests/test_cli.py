"""The command line, through ``main(argv) -> int`` (and once as ``python -m``)."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from pqrshear.cli import main

TESTS = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(TESTS)
FAKE = ["--measure", "helpers:fake_measure", "--workers", "1", "--no-progress"]


def small(out, *extra):
    return ["run", "--out", str(out), "--set", "sim.n_pairs=20", "--set", "run.pairs_per_task=10",
            *FAKE, *extra]


def snapshot(path):
    snap = {}
    for folder, _, files in os.walk(path):
        for n in files:
            if n != ".lock":
                with open(os.path.join(folder, n), "rb") as fh:
                    snap[os.path.join(folder, n)] = fh.read()
    return snap


def test_run_then_summarize(tmp_path, capsys):
    out = tmp_path / "r"
    assert main(small(out)) == 0
    text = capsys.readouterr().out
    assert "2 tasks (20 ring pairs), 0 already done, 2 run" in text
    assert "expand truth" in text and "m1" in text
    assert main(["summarize", str(out)]) == 0
    assert "expand iterate" in capsys.readouterr().out
    assert main(["summarize", str(out), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["n_objects"] == 40 and s["sampler"] == "isample" and s["s2n"] == 50.0
    assert main(small(out)) == 0  # resume: nothing to do
    assert "2 already done, 0 run" in capsys.readouterr().out


def test_run_warns_of_a_psf_fit_that_cannot_work(tmp_path, capsys):
    """A PSF with wings and one Gaussian: said before the run, which still runs."""
    moffat = ["--set", "sim.backend=galsim", "--set", "sim.psf=moffat"]
    assert main(small(tmp_path / "a", *moffat)) == 0
    err = capsys.readouterr().err
    assert "warning: sim.psf moffat with fit.psf_ngauss 1" in err and "psf_ngauss 3" in err
    assert main(small(tmp_path / "b", *moffat, "--set", "fit.psf_ngauss=3",
                      "--set", "fit.psf_fit=lm")) == 0
    assert main(small(tmp_path / "c")) == 0
    assert "warning" not in capsys.readouterr().err


@pytest.mark.parametrize("override,key", [
    ("sim.s2n=-5", "sim.s2n"),
    ("sim.shear=[1.2, 0]", "sim.shear"),
    ("sim.bogus=1", "sim.bogus"),
    ("sim.model=sersic", "sim.model"),
])
def test_bad_config_exits_nonzero_naming_key(tmp_path, capsys, override, key):
    out = tmp_path / "new"
    assert main(small(out, "--set", override)) == 2
    assert key in capsys.readouterr().err
    assert not out.exists()  # nothing written


def test_bad_config_file_and_existing_campaign_untouched(tmp_path, capsys):
    out = tmp_path / "r"
    assert main(small(out)) == 0
    capsys.readouterr()
    before = snapshot(out)
    bad = tmp_path / "bad.yaml"
    bad.write_text("sim:\n  s2n: -3\n")
    assert main(["run", str(bad), "--out", str(out), *FAKE]) == 2
    assert "sim.s2n" in capsys.readouterr().err
    unknown = tmp_path / "unknown.yaml"
    unknown.write_text("fit:\n  walkers: 3\n")
    assert main(["run", str(unknown), "--out", str(out), *FAKE]) == 2
    assert "fit.walkers" in capsys.readouterr().err
    assert main(["run", str(tmp_path / "nope.yaml"), "--out", str(out)]) == 2
    assert "nope.yaml" in capsys.readouterr().err
    assert main(small(out, "--set", "sim.s2n=20")) == 2  # another campaign's directory
    err = capsys.readouterr().err
    assert "sim.s2n" in err and "different configuration" in err
    assert snapshot(out) == before


def test_failed_tasks_exit_one(tmp_path, capsys):
    out = tmp_path / "f"
    args = ["run", "--out", str(out), "--set", "sim.n_pairs=30", "--set", "run.pairs_per_task=10",
            "--measure", "helpers:failing_measure", "--workers", "1",
            "--no-progress"]
    assert main(args) == 1
    err = capsys.readouterr().err
    assert "task 2 failed: RuntimeError: boom in pair 20" in err and "1 task(s) failed" in err


def test_config_command(capsys):
    assert main(["config"]) == 0
    out = capsys.readouterr().out
    assert "sampler: isample" in out and "science hash" in out
    assert main(["config", "--set", "sim.s2n=inf"]) == 0
    assert "s2n: inf" in capsys.readouterr().out
    assert main(["config", "--keys"]) == 0
    assert "sim.s2n" in capsys.readouterr().out
    assert main(["config", "--set", "fit.sampler=gibbs"]) == 2
    assert "fit.sampler" in capsys.readouterr().err


def test_usage_errors(capsys):
    assert main([]) == 2
    assert main(["run", "--workers", "x"]) == 2
    assert main(["--help"]) == 0
    capsys.readouterr()
    assert main(["summarize", "/nonexistent/dir"]) == 2
    assert "not a pqrshear campaign" in capsys.readouterr().err


def test_plot_figures(tmp_path, capsys):
    fig1 = []
    for g in ("0.02", "0.08", "0.16"):
        d = tmp_path / f"g{g}"
        assert main(small(d, "--set", "sim.s2n=inf", "--set", f"sim.shear=[{g}, 0]",
                          "--set", "estimate.expand=zero")) == 0
        fig1.append(str(d))
    assert main(["plot", *fig1, "--out", str(tmp_path / "figs" / "fig1.png")]) == 0
    fig2 = []
    for model in ("exp", "dev"):
        for sn in ("10", "100"):
            d = tmp_path / f"{model}{sn}"
            assert main(small(d, "--set", f"sim.s2n={sn}", "--set", f"sim.model={model}")) == 0
            fig2.append(str(d))
    assert main(["plot", *fig2, "--out", str(tmp_path / "fig2"), "--expand",
                 "truth,iterate"]) == 0
    assert main(["plot", *fig2, "--out", str(tmp_path / "x.png"), "--expand", "sideways"]) == 2
    capsys.readouterr()
    for stem in ("figs/fig1", "fig2"):
        for ext in (".png", ".pdf"):
            p = tmp_path / (stem + ext)
            assert p.stat().st_size > 1000
    with open(tmp_path / "fig2.png", "rb") as fh:
        assert fh.read(8) == b"\x89PNG\r\n\x1a\n"
    # quadratic fit of Figure 1 recovers the coefficient from the zero-expansion points
    from pqrshear.plots import load_summaries, quadratic_coefficient

    ss = load_summaries(fig1)
    a, _ = quadratic_coefficient([s["shear_true"][0] for s in ss],
                                 [s["by_expand"]["zero"]["m"][0] for s in ss])
    assert 1.6 < a < 2.1


def test_python_dash_m(tmp_path):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([TESTS, os.environ.get("PYTHONPATH", "")]))
    args = [a for a in small(tmp_path / "m") if a != "--no-progress"]
    r = subprocess.run([sys.executable, "-m", "pqrshear.cli", *args], env=env,
                       cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "\r" not in r.stderr  # no progress bar off a terminal


def _fake_summary(g, m, pixel=None, model="exp", s2n="inf"):
    e = {"m": [m, None], "m_err": [1e-4, None]}
    s = {"shear_true": [g, 0.0], "s2n": s2n, "model": model, "expand": "truth",
         "by_expand": {"zero": {"m": [1.9 * g * g, None], "m_err": [1e-4, None]},
                       "truth": e, "iterate": e}}
    if pixel is not None:
        s["pixel_integration"] = pixel
    return s


def test_figures_separate_pixel_integration_series():
    import matplotlib

    matplotlib.use("Agg", force=True)
    from pqrshear.plots import figure1, figure2

    # an old summary without the key counts as the paper's fit (0)
    runs = [_fake_summary(g, -7e-4) for g in (0.02, 0.1)]
    runs += [_fake_summary(g, 0.0, pixel=2) for g in (0.02, 0.1)]
    fig = figure1(runs)
    top, zoom = fig.axes
    labels = top.get_legend_handles_labels()[1]
    assert "about the true shear" in labels and "about zero" in labels
    assert any("pixel box as 2 x 2 PSF copies" in lab for lab in labels)
    assert len(zoom.containers) == 2  # the two truth series, in units of 1e-3
    assert np.allclose(zoom.containers[0].lines[0].get_ydata(), -0.7)
    fig2 = figure2([_fake_summary(0.08, -7e-4, s2n=1000.0),
                    _fake_summary(0.08, 0.0, pixel=2, s2n=1000.0)])
    labels = fig2.axes[0].get_legend_handles_labels()[1]
    assert labels.count("exp") == 1 and "exp, pixel box as 2 x 2 PSF copies" in labels


def test_figure2_tells_set_ups_apart(tmp_path):
    """Runs that differ in renderer, PSF or exposures get their own series and label, and
    a narrow S/N range a readable linear axis."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    from pqrshear.plots import _setup, figure2

    d = tmp_path / "r"
    d.mkdir()
    (d / "config.yaml").write_text("sim:\n  psf: moffat\n  psf_beta: 3.5\n  n_epochs: 2\n"
                                   "  mask_fraction: 0.05\nfit:\n  psf_ngauss: 3\n"
                                   "  isample:\n    target: posterior\n")
    real = _fake_summary(0.08, 0.0, s2n=50.0)
    real["backend"] = "galsim"
    real["_setup"] = _setup(d, real)
    assert real["_setup"] == ("galsim, moffat 3.5, 3 PSF Gaussians, 2 exposures, masks, "
                              "proposals at the posterior")
    paper = _fake_summary(0.08, 0.0, s2n=52.0)
    paper["_setup"] = _setup(tmp_path / "missing", paper)
    assert paper["_setup"] == ""
    ax = figure2([real, paper]).axes[0]
    labels = ax.get_legend_handles_labels()[1]
    assert "exp" in labels and f"exp, {real['_setup']}" in labels
    assert ax.get_xscale() == "linear"


def test_output_piped_into_head_ends_quietly():
    r = subprocess.run("pqrshear config --keys | head -1", shell=True, cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.stdout.startswith("# every key") and "Traceback" not in r.stderr, r.stderr


def test_quiet_run_prints_nothing(tmp_path):
    """``--quiet`` prints only errors: no progress line either."""
    out = subprocess.run([sys.executable, "-m", "pqrshear.cli", "run", "--out",
                          str(tmp_path / "c"), "--set", "sim.n_pairs=4", "--quiet"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout == "" and out.stderr == ""
