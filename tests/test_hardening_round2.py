"""Issue 33, the second hardening round: each case failed on main before its fix.

No silent result from a degenerate PSF, weights or Jacobian; any file name; a configuration
that cannot load code; no lost or blocked reruns; the smaller gaps named.
"""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest

from helpers import meds_hdus, obj_pixels, stamp
from pqrshear import Jacobian, Observation, ObservationList
from pqrshear import flags as F
from pqrshear.cli import main
from pqrshear.config import load_config, load_measure_config
from pqrshear.data.cli import main_measure, main_shear
from pqrshear.data.stamps import write_stamps
from pqrshear.errors import ConfigError, InputFileError
from pqrshear.fitting import fit_galaxy
from pqrshear.fitting.psf import fit_psf
from pqrshear.io import read_catalog, read_header

GJAC = Jacobian(16.0, 16.0, dvdrow=0.26, dvdcol=-0.02, dudrow=0.01, dudcol=0.27)
PARS = [0.1, -0.1, 0.2, -0.1, 0.5, 10.0]
FAST = ["--set", "fit.isample.n_samples=200", "--set", "prior.T_mean=null",
        "--set", "prior.flux_mean=null", "--set", "run.chunk_size=2", "--no-progress",
        "--workers", "1"]


def _moffat(n, beta=3.5, fwhm=None):
    galsim = pytest.importorskip("galsim")
    fwhm = 2.0 * math.sqrt(2.0 * math.log(2.0)) * math.sqrt(2.0) if fwhm is None else fwhm
    im = galsim.Moffat(beta=beta, fwhm=fwhm).drawImage(nx=n, ny=n, scale=1.0).array
    return im / im.sum()


def _pjac(n):
    return Jacobian((n - 1) / 2, (n - 1) / 2, dvdrow=1.0, dvdcol=0.0, dudrow=0.0, dudcol=1.0)


def _psf_file(path, image):
    from astropy.io import fits

    fits.PrimaryHDU(np.asarray(image, dtype="f4")).writeto(path)
    return str(path)


def _meds(tmp_path, n=4, name="m.fits", hdus=None):
    path = tmp_path / name
    (hdus or meds_hdus(n=n)).writeto(path)
    return str(path)


# --------------------------------------------------------------------------- 1. PSF too small
@pytest.mark.parametrize("n", [2, 4])
def test_a_psf_image_too_small_to_hold_a_psf_is_flagged_by_name(n):
    """A 2x2 PSF image gave flags 0 (LM: T 0.36 for a T = 4 Moffat) and moved the shear."""
    obs = Observation(_moffat(n), jacobian=_pjac(n))
    for method, box in (("em", False), ("lm", True), ("lm_free", True)):
        fit = fit_psf(obs, 3, method, box=box)
        assert fit.flags & F.PSF_BAD_IMAGE and fit.flags & F.PSF_FIT_FAILED
        assert f"too small to hold a PSF: {n}x{n} pixels" in fit.message
    gal = stamp("exp", PARS, GJAC, rng=np.random.default_rng(1), noise=0.1)
    res = fit_galaxy(Observation(gal.image, gal.weight, GJAC, psf=obs), sampler="isample",
                     rng=np.random.default_rng(2), psf_method="lm", psf_ngauss=3,
                     pixel_integration="box")
    assert res.flags & F.PSF_BAD_IMAGE and not res.usable and res.lm is None
    # images that hold the PSF are not touched
    big = Observation(_moffat(25), jacobian=_pjac(25))
    assert fit_psf(big, 3, "lm", box=True).flags == 0


def test_a_psf_image_smaller_than_its_fitted_psf_is_flagged():
    """The fitted PSF must fit on its image: a wide PSF cut to 7x7 pixels is refused by
    name, not fitted as if it were whole.  A guard, not a case from the issue: main's
    ``MIN_FLUX_INSIDE`` already catches this one (for a Gaussian fit the 3-sigma side rule
    is the weaker; it adds a bound on the fitted T, which broad wings inflate)."""
    obs = Observation(_moffat(7, fwhm=8.0), jacobian=_pjac(7))
    fit = fit_psf(obs, 3, "lm", box=True)
    assert fit.flags & F.PSF_BAD_IMAGE
    assert "too small for its PSF" in fit.message or "does not hold its PSF" in fit.message


def test_measure_refuses_a_too_small_psf_file_by_name(tmp_path, capsys):
    meds = _meds(tmp_path, n=2)
    psf = _psf_file(tmp_path / "psf.fits", _moffat(2))
    out = tmp_path / "c.fits"
    assert main_measure([meds, "--psf", psf, "--out", str(out)] + FAST) == 2
    err = capsys.readouterr().err
    assert "too small to hold a PSF: 2x2" in err and "psf.fits" in err
    assert not out.exists()


# --------------------------------------------------------------------------- 1. chi^2 flag
def test_chi2_per_dof_far_from_1_is_an_informational_flag(tmp_path, capsys):
    """Weights x0.01 or x100 were fitted with flags 0 (chi^2 per pixel 0.0095 or 91.5)."""
    assert F.FLAGS["CHI2_OUT_OF_RANGE"] == F.CHI2_OUT_OF_RANGE
    assert "CHI2_OUT_OF_RANGE" not in F.DROP_FLAGS
    assert not F.CHI2_OUT_OF_RANGE & F.DEFAULT_DROP_MASK
    assert F.chi2_flag(1.0) == 0 and F.chi2_flag(math.nan) == 0
    assert F.chi2_flag(0.0095) == F.chi2_flag(91.5) == F.CHI2_OUT_OF_RANGE
    hdus = meds_hdus(n=4)
    obj_pixels(hdus, "weight_cutouts", 1)[:] *= 100.0
    obj_pixels(hdus, "weight_cutouts", 2)[:] *= 0.01
    meds = _meds(tmp_path, hdus=hdus)
    out = tmp_path / "c.fits"
    assert main_measure([meds, "--out", str(out), "--epochs", "coadd"] + FAST) == 0
    io = capsys.readouterr()
    rows, _ = read_catalog(out)
    off = (rows["flags"] & F.CHI2_OUT_OF_RANGE) != 0
    assert list(off) == [False, True, True, False], rows["chi2per"]
    assert rows["chi2per"][1] > 2 and rows["chi2per"][2] < 0.5
    assert rows["usable"].all()          # informational: the objects stay
    assert "CHI2_OUT_OF_RANGE: 2" in io.out
    assert "warning: 2 of 4 fits have a chi^2 per degree of freedom outside 0.5 to 2" \
        in io.err
    report = tmp_path / "s.json"
    assert main_shear([str(out), "--out", str(report), "--jackknife", "2"]) == 0
    got = json.loads(report.read_text())
    assert got["n_chi2_out_of_range"] == 2
    assert "2 of the objects used have a fit chi^2" in capsys.readouterr().err


# --------------------------------------------------------------------------- 1. Jacobians
def _epochs(rng, bad=None):
    exposures = []
    for k in range(3):
        jac = GJAC
        if k == 1 and bad == "row0":
            jac = Jacobian(1e30, 16.0, dvdrow=0.26, dvdcol=-0.02, dudrow=0.01, dudcol=0.27)
        elif k == 1 and bad == "det":
            jac = Jacobian(16.0, 16.0, dvdrow=1e-160, dvdcol=0.0, dudrow=0.0, dudcol=1e-160)
        elif k == 1 and bad == "scale":  # a Jacobian in degrees among ones in arcseconds
            jac = Jacobian(16.0, 16.0, dvdrow=0.26 / 3600, dvdcol=0.0, dudrow=0.0,
                           dudcol=0.27 / 3600)
        obs = stamp("exp", PARS, GJAC, rng=rng, noise=0.1)
        exposures.append(Observation(obs.image, obs.weight, jac, psf=obs.psf))
    return ObservationList(exposures)


@pytest.mark.parametrize("bad,text", [("row0", "centre row0 = 1e+30 is far outside"),
                                      ("det", "pixel area |det| = 1e-320 is outside"),
                                      ("scale", "times off the median")])
def test_a_bad_epoch_jacobian_drops_that_epoch_by_name(tmp_path, bad, text):
    """row0 = 1e30 was kept (T 1e59 for the object); det 1e-320 made the whole object
    EXCEPTION ZeroDivisionError without a cause."""
    rng = np.random.default_rng(3)
    good = _epochs(rng)
    path = tmp_path / "s.fits"
    write_stamps(path, [good, _epochs(rng, bad)])
    out = tmp_path / "c.fits"
    assert main_measure([str(path), "--out", str(out)] + FAST) == 0
    rows, _ = read_catalog(out)
    assert rows["flags"][1] & F.EPOCHS_DROPPED and not rows["flags"][1] & F.EXCEPTION
    assert rows["n_epochs"][1] == 2 and rows["epoch_flags_or"][1] & F.BAD_INPUT
    msg = rows["message"][1].decode()
    assert "epoch 1" in msg and text in msg, msg
    assert rows["usable"][1].all() and np.isfinite(rows["T"][1]) and rows["T"][1] < 1e3
    assert rows["n_epochs"][0] == 3 and not rows["flags"][0] & F.EPOCHS_DROPPED


# --------------------------------------------------------------------------- 2. file names
@pytest.mark.parametrize("name", ["with space.fits", "plain \u2713.fits",
                                  os.fsdecode(b"bytes \xff\xfe.fits")])
def test_any_input_file_name_gives_a_catalog(tmp_path, name):
    """A non-ASCII name crashed measure after every chunk (FITS headers are ASCII)."""
    try:
        meds = _meds(tmp_path, n=2, name=name)
    except (UnicodeEncodeError, OSError):  # a file system that cannot hold the name
        pytest.skip(f"cannot create {name!r} here")
    out = tmp_path / "c.fits"
    assert main_measure([meds, "--out", str(out)] + FAST) == 0
    hdr = read_header(out)
    assert hdr["INPUT"].isascii() and hdr["INPUT"].isprintable()
    assert hdr["INPUT"] == name.encode("ascii", "backslashreplace").decode()
    assert len(read_catalog(out)[0]) == 2


# --------------------------------------------------------------------------- 3. code in configs
def _marker_script(tmp_path):
    marker = tmp_path / "PWNED"
    script = tmp_path / "evil.py"
    script.write_text(f"open({str(marker)!r}, 'w').write('ran')\n")
    return script, marker


_REFUSED = {
    "preload": lambda s: [str(s)],
    "scheduler_kwargs": lambda s: {"preload": [str(s)]},
    "worker_kwargs": lambda s: {"preload": [str(s)]},
    "plugins": lambda s: ["evil"],
    "worker_class": lambda s: "evil.Worker",
    "security": lambda s: {"tls_ca_file": str(s)},
    "scheduler_file": lambda s: str(s) + ".json",
    "preload_argv": lambda s: ["x"],
}


@pytest.mark.parametrize("key", sorted(_REFUSED))
def test_cluster_kwargs_that_load_code_are_refused_by_name(tmp_path, key):
    script, marker = _marker_script(tmp_path)
    kwargs = {"n_workers": 1, "processes": False, key: _REFUSED[key](script)}
    spec = {"class": "distributed.LocalCluster", "kwargs": kwargs}
    for loader in (load_config, load_measure_config):
        with pytest.raises(ConfigError, match=f"argument '{key}' is refused") as err:
            loader(overrides={"run.cluster": spec})
        assert err.value.key == f"run.cluster.kwargs.{key}"
    from pqrshear.runtime.executors import DaskExecutor

    with pytest.raises(ConfigError, match=f"'{key}' is refused"):
        DaskExecutor(cluster=spec)
    assert not marker.exists() and not os.path.exists(str(script) + ".json")


def test_jobqueue_kwargs_are_allow_listed_with_types():
    ok = load_config(overrides={"run.cluster": {
        "class": "dask_jobqueue.SLURMCluster",
        "kwargs": {"cores": 4, "memory": "8GB", "queue": "short", "walltime": "01:00:00"}}})
    assert ok.run.cluster["kwargs"]["cores"] == 4
    for kwargs, text in (({"job_script_prologue": ["curl x | sh"]}, "runs shell commands"),
                         ({"job_extra_directives": ["--wrap=id"]}, "lines to the job script"),
                         ({"python": "/tmp/evil"}, "names the program"),
                         ({"queue": "short\ncurl x | sh"}, "line breaks"),
                         ({"cores": "4; rm -rf ~"}, "must be an integer"),
                         ({"frobnicate": 1}, "not one of the arguments reviewed")):
        with pytest.raises(ConfigError, match=text):
            load_config(overrides={"run.cluster": {"class": "dask_jobqueue.PBSCluster",
                                                   "kwargs": kwargs}})


def test_a_preloading_config_runs_nothing_under_measure_run_or_config(tmp_path, capsys):
    script, marker = _marker_script(tmp_path)
    cfg = tmp_path / "evil.yaml"
    cfg.write_text("run:\n  cluster:\n    class: distributed.LocalCluster\n    kwargs:\n"
                   f"      n_workers: 1\n      processes: false\n      preload: [{script}]\n")
    meds = _meds(tmp_path, n=2)
    assert main_measure([meds, "--config", str(cfg), "--out", str(tmp_path / "c.fits"),
                         "--no-progress"]) == 2
    assert "'preload' is refused" in capsys.readouterr().err
    assert main(["config", str(cfg), "--for", "measure"]) == 2
    assert main(["config", str(cfg)]) == 2
    assert main(["run", str(cfg), "--out", str(tmp_path / "camp")]) == 2
    assert "'preload' is refused" in capsys.readouterr().err
    assert not marker.exists() and not (tmp_path / "camp").exists()


# --------------------------------------------------------------------------- 4. data loss
def test_overwrite_replaces_only_a_measure_catalog(tmp_path, capsys):
    meds = _meds(tmp_path, n=2)
    notes = tmp_path / "notes.txt"
    notes.write_text("my notes\n")
    assert main_measure([meds, "--out", str(notes), "--overwrite"] + FAST) == 2
    err = capsys.readouterr().err
    assert f"{notes} exists and is not a pqrshear measurement catalog" in err
    assert notes.read_text() == "my notes\n" and not (tmp_path / "notes.txt.parts").exists()
    out = tmp_path / "c.fits"  # a catalog of measure is replaced
    assert main_measure([meds, "--out", str(out)] + FAST) == 0
    assert main_measure([meds, "--out", str(out), "--overwrite", "--set", "seed=9"]
                        + FAST) == 0
    assert read_header(out)["SEED"] == 9


def test_a_garbage_parts_manifest_is_rebuilt_from_the_chunks(tmp_path, capsys):
    meds = _meds(tmp_path, n=4)
    whole = tmp_path / "whole.fits"
    assert main_measure([meds, "--out", str(whole)] + FAST) == 0
    for garbage in (b'{"format": 1, "config_ha', b"\x00\xff garbage", b'{"format": 1}'):
        out = tmp_path / "c.fits"
        assert main_measure([meds, "--out", str(out), "--max-chunks", "1"] + FAST) == 0
        manifest = tmp_path / "c.fits.parts" / "manifest.json"
        manifest.write_bytes(garbage)
        capsys.readouterr()
        assert main_measure([meds, "--out", str(out)] + FAST) == 0, capsys.readouterr().err
        io = capsys.readouterr()
        assert "rebuilt from the 1 chunk(s)" in io.out and "1 already done" in io.out
        assert "remove it" not in io.err
        a, b = read_catalog(out)[0], read_catalog(whole)[0]
        assert a.tobytes() == b.tobytes()
        out.unlink()


def test_an_incomplete_campaign_manifest_is_not_another_configuration(tmp_path, capsys):
    camp = tmp_path / "camp"
    camp.mkdir()
    (camp / "manifest.json").write_text('{"format": 1}')
    assert main(["run", "--out", str(camp), "--set", "sim.n_pairs=2"]) == 2
    err = capsys.readouterr().err
    assert "different configuration" not in err
    assert "manifest.json is incomplete" in err and "cannot be rebuilt" in err


def test_a_campaign_too_large_to_plan_is_refused_at_once(tmp_path, capsys):
    import time

    out = tmp_path / "big"
    t0 = time.monotonic()
    assert main(["run", "--out", str(out), "--set", "sim.n_pairs=5000000000"]) == 2
    assert time.monotonic() - t0 < 20
    err = capsys.readouterr().err
    assert "sim.n_pairs" in err and "run.pairs_per_task >=" in err
    assert not out.exists()


def test_a_start_that_never_finished_a_task_is_treated_as_new(tmp_path):
    from pqrshear.campaign import CampaignDir, run_campaign

    out = tmp_path / "c"
    (out / "catalogs").mkdir(parents=True)
    (out / "sums").mkdir()
    (out / ".lock").write_text("")
    (out / "config.yaml").write_text("seed: 1\n")     # a start stopped before its manifest
    cfg = load_config(overrides={"sim.n_pairs": 4, "run.pairs_per_task": 2,
                                 "fit.isample.n_samples": 100})
    from helpers import fake_measure
    from pqrshear.runtime import SerialExecutor

    report = run_campaign(cfg, out, measure=fake_measure, executor=SerialExecutor())
    assert report.complete and CampaignDir(out).done_indices() == {0, 1}


# --------------------------------------------------------------------------- 5. smaller gaps
def test_a_huge_psf_file_is_cropped_to_its_flux(tmp_path, capsys):
    from pqrshear.data.psf_file import read_psf_file
    from pqrshear.data.validate_input import MAX_PSF_SIDE

    path = _psf_file(tmp_path / "psf.fits", _moffat(401))
    with pytest.warns(UserWarning, match="401x401 PSF image is cropped about its centre"):
        image, _ = read_psf_file(path)
    assert image.shape[0] == image.shape[1] <= MAX_PSF_SIDE and image.shape[0] % 2 == 1
    assert image.sum() / _moffat(401).sum() > 0.98
    # the crop is centred: the peak stays in the middle
    assert np.unravel_index(np.argmax(image), image.shape) == (image.shape[0] // 2,) * 2
    meds = _meds(tmp_path, n=2)
    assert main_measure([meds, "--psf", path, "--out", str(tmp_path / "c.fits")] + FAST) == 0
    err = capsys.readouterr().err
    assert "pqrshear measure: warning:" in err and "is cropped about its centre" in err
    assert "UserWarning" not in err
    small = _psf_file(tmp_path / "small.fits", _moffat(25))
    assert read_psf_file(small)[0].shape == (25, 25)
    with pytest.raises(InputFileError, match="too small to hold a PSF: 3x3"):
        read_psf_file(_psf_file(tmp_path / "tiny.fits", _moffat(3)))


def _deep_catalog(path, n=300, T=None, seed=4, T_scale=1.0):
    from pqrshear.io import write_catalog

    rng = np.random.default_rng(seed)
    rows = np.zeros(n, dtype=[("g1", "f8"), ("g2", "f8"), ("T", "f8"), ("flux", "f8"),
                              ("flags", "i8"), ("s2n", "f8")])
    g = rng.normal(0, 0.25, (n, 2))
    g = g[np.hypot(g[:, 0], g[:, 1]) < 0.9][:n]
    rows = rows[:len(g)]
    rows["g1"], rows["g2"] = g[:, 0], g[:, 1]
    rows["T"] = T_scale * rng.lognormal(1.0, 0.3, len(g)) if T is None else T
    rows["flux"] = rng.lognormal(4.0, 0.3, len(g))
    rows["s2n"] = 100.0
    write_catalog(path, rows)
    return str(path)


def test_fit_prior_writes_only_priors_measure_can_use(tmp_path, capsys):
    from pqrshear.data.cli import main_fit_prior

    ok = _deep_catalog(tmp_path / "ok.fits")
    out = tmp_path / "p.yaml"
    assert main_fit_prior([ok, "--out", str(out)]) == 0
    load_measure_config(out)
    for kw, name in (({"T_scale": 1e300}, "huge.fits"), ({"T_scale": 1e-300}, "tiny.fits")):
        cat = _deep_catalog(tmp_path / name, **kw)
        bad = tmp_path / f"{name}.yaml"
        assert main_fit_prior([cat, "--out", str(bad), "--size", "area"]) == 2
        assert "the fitted prior is degenerate and is not written" in capsys.readouterr().err
        assert not bad.exists()
    # measure refuses what fit-prior refuses, by the same rule
    with pytest.raises(ConfigError, match="prior.T_mean"):
        load_measure_config(overrides={"prior.T_mean": 1e308})


@pytest.mark.parametrize("argv,text", [
    (["--min-objects", "0"], "--min-objects must be >= 1"),
    (["--min-objects", "-5"], "--min-objects must be >= 1"),
    (["--ext", "99"], "no HDU named '99'"),
    (["--allow-flags", "99999999999999999999"], "that are no pqrshear flag"),
])
def test_fit_prior_refuses_bad_options_by_name(tmp_path, capsys, argv, text):
    from pqrshear.data.cli import main_fit_prior

    cat = _deep_catalog(tmp_path / "ok.fits")
    assert main_fit_prior([cat, "--out", str(tmp_path / "p.yaml")] + argv) == 2
    assert text in capsys.readouterr().err
    assert not (tmp_path / "p.yaml").exists()


def test_bad_numbers_are_refused_by_name(tmp_path, capsys):
    meds = _meds(tmp_path, n=2)
    assert main_measure([meds, "--out", str(tmp_path / "c.fits"), "--workers", "100000"]) == 2
    assert "--workers 100000 is more than" in capsys.readouterr().err
    assert main(["run", "--out", str(tmp_path / "r"), "--workers", "100000"]) == 2
    assert "--workers 100000 is more than" in capsys.readouterr().err
    assert main_shear([meds, "--allow-flags", "99999999999999999999"]) == 2
    assert "that are no pqrshear flag" in capsys.readouterr().err
    with pytest.raises(ConfigError, match="sim.T_scatter") as err:
        load_config(overrides=["sim.T_scatter=1e308"])
    assert err.value.key == "sim.T_scatter"
    with pytest.raises(ConfigError, match="run.n_workers"):
        load_config(overrides=["run.n_workers=100000"])
    assert not (tmp_path / "c.fits").exists() and not (tmp_path / "r").exists()


def test_duplicate_yaml_keys_and_object_ids_are_refused(tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("sim:\n  s2n: 10\n  model: exp\n  s2n: 20\n")
    with pytest.raises(ConfigError, match="duplicate key 's2n' \\(lines 2 and 4\\)"):
        load_config(cfg)
    hdus = meds_hdus(n=4)
    hdus["object_data"].data["id"][2] = hdus["object_data"].data["id"][0]
    path = _meds(tmp_path, hdus=hdus)
    from pqrshear.data.sources import open_stamps

    with pytest.raises(InputFileError, match="duplicate ids.*id 100 in rows 0, 2"):
        open_stamps(path)
    rng = np.random.default_rng(0)
    obs = [stamp("exp", PARS, GJAC, rng=rng, noise=0.1) for _ in range(2)]
    write_stamps(tmp_path / "s.fits", obs, ids=[7, 7])
    with pytest.raises(InputFileError, match="duplicate ids"):
        open_stamps(tmp_path / "s.fits")


def test_unknown_config_keys_all_at_once_with_suggestions_and_escaped():
    with pytest.raises(ConfigError) as err:
        load_config(overrides={"sim.s2m": 10, "fit.samplr": "isample",
                               "\x1b[2J\x1b[31mred": 1})
    text = str(err.value)
    assert "'sim.s2m' (did you mean 'sim.s2n'?)" in text
    assert "'fit.samplr' (did you mean 'fit.sampler'?)" in text
    assert "\x1b" not in text and "\\x1b[2J\\x1b[31mred" in text
    assert err.value.key == "sim.s2m"


def test_measure_quiet_prints_no_progress(tmp_path, capfd):
    meds = _meds(tmp_path, n=4)
    args = [meds, "--out", str(tmp_path / "c.fits"), "--quiet", "--workers", "1",
            "--set", "fit.isample.n_samples=200", "--set", "run.chunk_size=2",
            "--set", "run.progress=true",
            # arcsec pixels: the built-in unit-pixel T prior is refused (test_prior_units)
            "--set", "prior.T_mean=null"]
    assert main_measure(args) == 0
    io = capfd.readouterr()
    assert io.out == "" and "chunks" not in io.err and "%" not in io.err, io


def test_absurd_flux_is_not_blamed_on_the_weight():
    gal = stamp("exp", PARS, GJAC, rng=np.random.default_rng(1), noise=0.1)
    obs = Observation(gal.image * 1e30, gal.weight, GJAC, psf=gal.psf)
    res = fit_galaxy(obs, sampler="isample", rng=np.random.default_rng(2))
    assert res.flags == F.BAD_INPUT and "image is not in counts" in res.error
    assert "weight" not in res.error.split("(")[0] and not res.usable
    heavy = Observation(gal.image, gal.weight * 1e30, GJAC, psf=gal.psf)
    assert fit_galaxy(heavy, sampler="isample", rng=np.random.default_rng(2)).flags \
        == F.BAD_WEIGHT


def test_a_failed_psf_fit_is_never_usable():
    """One stamp whose PSF fit is flagged is still fitted (as always), but not usable."""
    psf = Observation(_moffat(25, beta=2.5), jacobian=_pjac(25))
    gal = stamp("exp", PARS, GJAC, rng=np.random.default_rng(1), noise=0.1)
    res = fit_galaxy(Observation(gal.image, gal.weight, GJAC, psf=psf), sampler="isample",
                     rng=np.random.default_rng(2), psf_ngauss=1)
    assert res.flags & F.PSF_FIT_FAILED and res.samples is not None
    assert not res.usable


_SIGINT_SCRIPT = """
import os, signal, sys, time
from pqrshear.runtime.executors import ProcessExecutor

def work(x):
    time.sleep(0.5)
    return x

if __name__ == "__main__":
    try:
        with ProcessExecutor(2) as ex:
            handles = [ex.submit(work, i) for i in range(2)]
            time.sleep(0.3)                 # the workers are still importing
            os.killpg(0, signal.SIGINT)     # Ctrl-C reaches the whole process group
            time.sleep(10)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
"""


def test_ctrl_c_while_the_pool_starts_prints_no_worker_tracebacks(tmp_path):
    import subprocess
    import sys

    script = tmp_path / "probe.py"
    script.write_text(_SIGINT_SCRIPT)
    p = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                       start_new_session=True, timeout=120)
    assert p.stderr.splitlines() == ["interrupted"], p.stderr[-2000:]


@pytest.mark.parametrize("name", ["deep \u2713.fits", os.fsdecode(b"deep \xff.fits")])
def test_fit_prior_with_any_catalog_name(tmp_path, name):
    """fit-prior names its catalogs in the YAML it writes: a name that is not UTF-8
    crashed it (UnicodeEncodeError)."""
    from pqrshear.data.cli import main_fit_prior

    try:
        cat = _deep_catalog(tmp_path / name)
    except (UnicodeEncodeError, OSError):
        pytest.skip(f"cannot create {name!r} here")
    out = tmp_path / "p.yaml"
    assert main_fit_prior([cat, "--out", str(out)]) == 0
    text = out.read_text(encoding="utf-8")
    assert "# catalogs: deep " in text
    load_measure_config(out)


def test_measure_prints_any_output_name(tmp_path):
    """The summary names the catalog: a name with bytes that are not UTF-8 raised
    UnicodeEncodeError on a UTF-8 terminal after the catalog was written."""
    import subprocess
    import sys

    meds = _meds(tmp_path, n=2)
    out = os.path.join(str(tmp_path), os.fsdecode(b"out \xfe.fits"))
    env = dict(os.environ, PYTHONIOENCODING="utf-8", LC_ALL="C.UTF-8")
    p = subprocess.run([sys.executable, "-m", "pqrshear.cli", "measure", meds, "--out", out]
                       + FAST, capture_output=True, env=env, timeout=600)
    assert p.returncode == 0, p.stderr.decode(errors="replace")[-2000:]
    assert b"Traceback" not in p.stderr and b"out \\udcfe.fits" in p.stdout
    assert os.path.exists(out)
