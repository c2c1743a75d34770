"""The command line starts fast and says what it does: ``--help`` and ``--version`` load no
numerical stack, usage errors come from the subcommand, and ``measure`` reports objects as
they are done."""

import io
import json
import os
import subprocess
import sys
import time

import pytest

from pqrshear import __version__
from pqrshear.cli import main
from pqrshear.runtime import Progress

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
HEAVY = ("numba", "numpy", "scipy", "astropy", "galsim", "dask", "matplotlib", "emcee")


def _modules_after(argv):
    code = ("import json, sys\n"
            "from pqrshear.cli import main\n"
            f"rc = main({argv!r})\n"
            "print(json.dumps([rc, sorted({m.split('.')[0] for m in sys.modules})]))\n")
    env = dict(os.environ, PYTHONPATH=os.path.join(ROOT, "src"))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env, timeout=120, check=True).stdout
    rc, modules = json.loads(out.strip().splitlines()[-1])
    return rc, set(modules)


@pytest.mark.parametrize("argv", [["--help"], ["--version"], ["measure", "--help"],
                                  ["shear", "--help"], ["run", "--help"],
                                  ["templates", "--help"]])
def test_help_and_version_import_no_numerical_stack(argv):
    rc, modules = _modules_after(argv)
    assert rc == 0
    assert not modules & set(HEAVY), sorted(modules & set(HEAVY))


def test_version_prints_the_package_version(capsys):
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"pqrshear {__version__}"


def test_the_package_still_exports_its_names_lazily():
    import pqrshear

    assert "fit_galaxy" in dir(pqrshear) and callable(pqrshear.fit_galaxy)
    assert pqrshear.sim.SimSpec is not None  # subpackages as attributes, as before
    with pytest.raises(AttributeError, match="no_such_name"):
        pqrshear.no_such_name  # noqa: B018


@pytest.mark.parametrize("argv, usage, hint", [
    (["run", "--set", "sim.n_pairs", "100"], "usage: pqrshear run", "not KEY=VALUE"),
    (["run", "cfg.yaml", "--set", "sim.n_pairs", "100"], "usage: pqrshear run",
     "--set KEY=VALUE"),
    (["config", "--set", "=1"], "usage: pqrshear config", "not KEY=VALUE"),
    (["measure", "in.fits", "--out", "c.fits", "--set", "a=1", "b=2"],
     "usage: pqrshear measure", "--set KEY=VALUE"),
    (["shear", "a.fits", "--set", "a=1"], "usage: pqrshear shear", "takes no --set"),
    (["summarize", "d", "extra"], "usage: pqrshear summarize", "unrecognized arguments"),
    (["--set", "sim.s2n=10", "run"], "usage: pqrshear [", "after the command"),
])
def test_misused_arguments_get_the_subcommands_usage(argv, usage, hint, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert usage in err and hint in err
    if usage != "usage: pqrshear [":
        assert "usage: pqrshear [-h] [--version] COMMAND" not in err


def test_progress_shows_work_inside_running_units():
    log = io.StringIO()
    running = [0]
    bar = Progress(10, "objects", stream=log, interval=3600.0)
    with bar, bar.watch(lambda: running[0], every=0.01):
        time.sleep(0.05)
        assert log.getvalue() == ""          # nothing done yet: nothing to say
        running[0] = 3                       # three objects of a running chunk done
        deadline = time.monotonic() + 10
        while "3/10 objects" not in log.getvalue() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert "first object done after" in log.getvalue()
        assert "3/10 objects (30 %)" in log.getvalue()
        running[0] = 0                       # the chunk finished: its 5 are counted once
        bar.update(5)
        assert bar.line().startswith("5/10 objects (50 %)")
        bar.update(5)                        # the last chunk: a final line
    assert log.getvalue().splitlines()[-1].startswith("pqrshear: 10/10 objects (100 %)")


def test_measure_chunk_reports_each_object(tmp_path):
    from helpers import meds_hdus
    from pqrshear.config import load_measure_config
    from pqrshear.data import open_stamps
    from pqrshear.data.measure import measure_chunk

    path = tmp_path / "m.fits"
    meds_hdus(n=3).writeto(path)
    cfg = load_measure_config(None, ["fit.isample.n_samples=200", "prior.T_mean=null",
                                     "prior.flux_mean=null"])
    seen = []
    with open_stamps(str(path)) as src:
        records = src.records(0, 3, epochs="coadd")
    from pqrshear.data import measure as measure_module

    rows = measure_module.measure_records(cfg, records, on_object=seen.append)
    assert seen == [1, 2] and len(rows) == 3
    progress = tmp_path / ".tmp-progress-000000"
    status, _ = measure_chunk(cfg, 0, records, str(progress))
    assert status == "ok" and progress.read_text() == "2"
    # a worker that cannot write its progress file still measures
    status, _ = measure_chunk(cfg, 0, records, str(tmp_path / "no" / "such" / "dir"))
    assert status == "ok"


def test_measure_says_what_it_runs_and_quiet_silences_it(tmp_path, capsys):
    from helpers import meds_hdus
    from pqrshear.data.cli import main_measure

    meds_hdus(n=2).writeto(tmp_path / "m.fits")
    fast = ["--set", "fit.isample.n_samples=200", "--set", "prior.T_mean=null",
            "--set", "prior.flux_mean=null", "--set", "input.epochs=coadd", "--workers", "1"]
    assert main_measure([str(tmp_path / "m.fits"), "--out", str(tmp_path / "a.fits")]
                        + fast) == 0
    err = capsys.readouterr().err
    assert "measuring 2 objects in 1 chunk on serial" in err and "2/2 objects" in err
    assert main_measure([str(tmp_path / "m.fits"), "--out", str(tmp_path / "b.fits"),
                         "--quiet"] + fast) == 0
    assert capsys.readouterr() == ("", "")
