"""The measure / fit-prior / shear subcommands: registration, bad inputs reported by name,
resume rules, failed chunks, executors (serial, Dask)."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

from helpers import meds_hdus, obj_pixels
from pqrshear import flags as F
from pqrshear.config import load_measure_config
from pqrshear.data import measure_file
from pqrshear.data.cli import add_data_commands, cmd_fit_prior, cmd_measure, cmd_shear, main_measure
from pqrshear.data.measure import measure_chunk
from pqrshear.io import read_catalog as read_rows
from pqrshear.runtime import SerialExecutor

# input.epochs=coadd: these files have epochs (ncutout 2), and the tests are of the coadd
FAST = ["--set", "fit.isample.n_samples=200", "--set", "prior.T_mean=null",
        "--set", "prior.flux_mean=null", "--set", "run.chunk_size=2",
        "--set", "input.epochs=coadd", "--no-progress"]


@pytest.fixture
def meds(tmp_path):
    hdus = meds_hdus(n=6)
    obj_pixels(hdus, "weight_cutouts", 1)[:] = 0.0
    obj_pixels(hdus, "image_cutouts", 4)[9] = np.nan
    path = tmp_path / "m.fits"
    hdus.writeto(path)
    return path


def test_commands_register_on_a_parser():
    p = argparse.ArgumentParser(prog="pqrshear")
    sub = p.add_subparsers(dest="command", required=True)
    assert add_data_commands(sub) is None
    for argv, handler in ((["measure", "in.fits", "--out", "c.fits"], cmd_measure),
                          (["fit-prior", "deep.fits"], cmd_fit_prior),
                          (["shear", "a.fits", "b.fits", "--bin", "s2n:1,2"], cmd_shear)):
        args = p.parse_args(argv)
        assert args.command == argv[0] and args.handler is handler
    assert main_measure(["--help"]) == 0
    assert main_measure(["in.fits"]) == 2          # --out is required


def test_bad_objects_are_flagged_and_the_rest_measured(meds, tmp_path, capsys):
    out = tmp_path / "c.fits"
    assert main_measure([str(meds), "--out", str(out), "--workers", "1"] + FAST) == 0
    rows, hdr = read_rows(out)
    assert len(rows) == 6 and list(rows["id"]) == [100, 101, 102, 103, 104, 105]
    assert rows["flags"][1] == F.BAD_INPUT and rows["flags"][4] == F.BAD_INPUT
    assert b"object 1 (id 101): weight is zero everywhere" in rows["message"][1]
    assert b"object 4 (id 104): image has 1 non-finite pixel" in rows["message"][4]
    good = np.setdiff1d(np.arange(6), [1, 4])
    assert np.all(np.isfinite(rows["g1"][good])) and np.all(rows["n_samples"][good] == 200)
    assert np.all(rows["usable"][good]) and not rows["usable"][[1, 4]].any()
    assert rows["ra"].tolist() == pytest.approx(np.linspace(10, 11, 6).tolist())
    io = capsys.readouterr()
    assert "BAD_INPUT: 2" in io.out and "object 1 (id 101)" in io.err
    # a complete catalog: the same command is a no-op, another configuration is refused
    assert main_measure([str(meds), "--out", str(out)] + FAST) == 0
    assert "already complete" in capsys.readouterr().out
    assert main_measure([str(meds), "--out", str(out), "--set", "seed=1"] + FAST) == 2
    assert "is not the catalog of this input and configuration" in capsys.readouterr().err
    assert main_measure([str(meds), "--out", str(out), "--set", "seed=1", "--overwrite",
                         "--workers", "1"] + FAST) == 0


def test_malformed_input_and_config_exit_2_with_names(tmp_path, capsys):
    hdus = meds_hdus(n=2)
    del hdus["psf"]
    hdus.writeto(tmp_path / "nopsf.fits")
    assert main_measure([str(tmp_path / "nopsf.fits"), "--out", str(tmp_path / "c.fits")]) == 2
    assert "nopsf.fits: MEDS file has no 'psf' HDU" in capsys.readouterr().err
    assert not (tmp_path / "c.fits.parts").exists()
    assert main_measure([str(tmp_path / "x.fits"), "--out", "c.fits", "--set",
                         "fit.model=sersic"]) == 2
    assert "config key 'fit.model'" in capsys.readouterr().err
    assert main_measure(["x.fits", "--out", "c.fits", "--print-config", "--set",
                         "prior.T_mean=0.3", "--set", "prior.size=det"]) == 0
    assert "T_mean: 0.3" in capsys.readouterr().out


def test_resume_refuses_another_configuration(meds, tmp_path, capsys):
    out = tmp_path / "c.fits"
    base = [str(meds), "--out", str(out), "--workers", "1"] + FAST
    assert main_measure(base + ["--max-chunks", "1"]) == 0
    assert "incomplete" in capsys.readouterr().out
    assert main_measure(base + ["--set", "prior.shape_sigma=0.25"]) == 2
    err = capsys.readouterr().err
    assert "differs in: config prior.shape_sigma" in err
    # a new chunk size does not change the plan of a started measurement
    assert main_measure(base + ["--set", "run.chunk_size=4"]) == 0
    assert "resuming with the chunk size 2" in capsys.readouterr().out
    rows, _ = read_rows(out)
    assert len(rows) == 6


class FailingOnce(SerialExecutor):
    """An executor that fails chunk 1 (as a lost worker would) and runs the rest here."""

    description = "test executor"

    def submit(self, fn, *args):
        if args[1] == 1:
            return super().submit(lambda *a: ("error", "RuntimeError: worker lost"), *args)
        return super().submit(fn, *args)


def test_failed_chunk_is_recorded_and_retried(meds, tmp_path):
    cfg = load_measure_config(overrides=FAST[1::2][:4] + ["run.chunk_size=2",
                                                          "input.epochs=coadd"])
    out = tmp_path / "c.fits"
    rep = measure_file(meds, out, cfg, executor=FailingOnce(), progress=False)
    assert not rep.complete and rep.n_failed == 1 and "worker lost" in rep.failures[1]
    assert not out.exists()
    rep = measure_file(meds, out, cfg, workers=1, progress=False)
    assert rep.complete and rep.n_skipped == 2 and rep.n_run == 1 and not rep.failures
    assert rep.n_flagged == 2


def test_measure_chunk_never_raises():
    cfg = load_measure_config()
    status, text = measure_chunk(cfg, 0, [object()])
    assert status == "error" and "AttributeError" in text


def test_dask_scheduler(meds, tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        out = tmp_path / "c.fits"
        assert main_measure([str(meds), "--out", str(out), "--scheduler",
                             cluster.scheduler_address] + FAST) == 0
    ref = tmp_path / "ref.fits"
    assert main_measure([str(meds), "--out", str(ref), "--workers", "1"] + FAST) == 0
    a, _ = read_rows(out)
    b, _ = read_rows(ref)
    for name in a.dtype.names:
        assert np.array_equal(a[name], b[name], equal_nan=a[name].dtype.kind == "f"), name


class TTY:
    def __init__(self):
        self.text = ""

    def isatty(self):
        return True

    def write(self, s):
        self.text += s

    def flush(self):
        pass


def test_progress_bar_on_a_terminal_only(meds, tmp_path):
    cfg = load_measure_config(overrides=FAST[1::2][:4] + ["run.chunk_size=2",
                                                          "input.epochs=coadd"])
    tty = TTY()
    measure_file(meds, tmp_path / "a.fits", cfg, workers=1, stream=tty)
    # counted in objects (6 in 3 chunks), each object as it is done
    assert "6/6" in tty.text and "obj/s" in tty.text and "first object done after" in tty.text
    tty = TTY()
    measure_file(meds, tmp_path / "b.fits", cfg, workers=1, stream=tty, progress=False)
    assert tty.text == ""


@pytest.mark.parametrize("extra", [
    ["--set", "fit.sampler=ensemble", "--set", "fit.nwalkers=12", "--set", "fit.burnin=4",
     "--set", "fit.nstep=10"],
    ["--set", "estimate.correction=null", "--set", "estimate.center=[0.02, -0.01]"],
    ["--set", "input.mask_neighbours=false", "--set", "fit.model=gauss"],
])
def test_other_settings_run(meds, tmp_path, extra):
    out = tmp_path / "c.fits"
    assert main_measure([str(meds), "--out", str(out), "--workers", "1", "--quiet"]
                        + FAST + extra) == 0
    rows, hdr = read_rows(out)
    good = rows["flags"] == 0
    assert good.sum() >= 3 and np.all(rows["usable"][good])
    cfg = load_measure_config(overrides=FAST[1::2] + extra[1::2])
    assert hdr["CFGHASH"] == cfg.hash() and hdr["SAMPLER"] == cfg.fit.sampler
    assert np.all(rows["expand"] == cfg.stencil_center)
