"""Unusable inputs and hostile environments are reported by name.

A mostly negative PSF image is ``PSF_BAD_IMAGE``; absurd weights and an empty stamp are
``BAD_WEIGHT`` / ``EMPTY_IMAGE`` and never reach the shear; a cache folder numba cannot
write names ``PQRSHEAR_NUMBA_CACHE=0``; a full disk is an ``OutputFileError`` naming the
file, with nothing half written; a directory is never taken for an output file.
"""

from __future__ import annotations

import errno
import hashlib
import importlib.util
import json
import math
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from helpers import meds_hdus, obj_pixels, stamp
from pqrshear import Jacobian, Observation, _numba
from pqrshear import flags as F
from pqrshear.config.compat import NEW_FLAGS
from pqrshear.data.catalog_shear import read_terms
from pqrshear.data.cli import main_measure, main_shear
from pqrshear.data.measure import expand_table, rows_dtype
from pqrshear.data.runner import check_output_path
from pqrshear.data.stamps import write_stamps
from pqrshear.errors import OutputFileError, PqrshearValueError
from pqrshear.estimate import expansion_points, galaxy_pqr
from pqrshear.fitting import fit_galaxy
from pqrshear.fitting.galaxy import MAX_CHI2_PER_PIXEL
from pqrshear.fitting.psf import _check_image, fit_psf
from pqrshear.io import atomic, atomic_write_bytes, atomic_write_json, read_catalog, write_catalog
from pqrshear.priors import BAPrior

PJAC = Jacobian(12.0, 12.0, dvdrow=1.0, dvdcol=0.0, dudrow=0.0, dudcol=1.0)
GJAC = Jacobian(16.0, 16.0, dvdrow=0.26, dvdcol=-0.02, dudrow=0.01, dudcol=0.27)
PARS = [0.1, -0.1, 0.2, -0.1, 0.5, 10.0]
FAST = ["--set", "fit.isample.n_samples=200", "--set", "prior.T_mean=null",
        "--set", "prior.flux_mean=null", "--set", "run.chunk_size=2", "--no-progress",
        "--workers", "1"]


def _psf_image(beta=3.5, fwhm=None, n=25):
    """A unit-sum GalSim Moffat (Kolmogorov for ``beta=None``) image with its pixel; the
    default FWHM is that of the T = 4 Gaussian, as in test_psf_fit."""
    galsim = pytest.importorskip("galsim")
    fwhm = 2.0 * math.sqrt(2.0 * math.log(2.0)) * math.sqrt(2.0) if fwhm is None else fwhm
    prof = galsim.Kolmogorov(fwhm=fwhm) if beta is None else galsim.Moffat(beta=beta, fwhm=fwhm)
    im = prof.shear(g1=0.03, g2=-0.02).drawImage(nx=n, ny=n, scale=1.0, method="auto").array
    return im / im.sum()


def _sha(path):
    with open(path, "rb") as fh:
        return hashlib.sha256(fh.read()).hexdigest()


# --------------------------------------------------------------------------- 1. PSF images
def test_mostly_negative_psf_images_are_flagged_by_name():
    im = _psf_image()
    # 89 % of the pixels slightly negative, a positive core: the sum is positive
    pixels = np.where(im < np.quantile(im, 0.89), -1e-5, im)
    frac = np.mean(pixels < 0)
    assert pixels.sum() > 0 and 0.88 < frac < 0.9
    # a dipole: few negative pixels, but they hold 0.56 of the positive flux
    dipole = im - 0.6 * np.roll(im, 6, axis=1)
    assert dipole.sum() > 0 and np.mean(dipole < 0) < 0.75
    for image, text in ((pixels, f"{100 * frac:.0f} % of its pixels are negative"),
                        (dipole, "negative pixels hold 0.56 of its positive flux")):
        for weight in (None, np.full(image.shape, 1e10)):
            for method, box in (("em", False), ("lm", False), ("lm", True)):
                fit = fit_psf(Observation(image, weight, PJAC), 2, method, box=box)
                assert fit.flags & F.PSF_BAD_IMAGE and fit.flags & F.PSF_FIT_FAILED
                assert fit.gmix is None
                assert "PSF image is mostly negative" in fit.message and text in fit.message
    # a galaxy with such a PSF is never fitted, and is dropped by default
    gal = stamp("exp", PARS, GJAC, rng=np.random.default_rng(1), noise=0.1)
    obs = Observation(gal.image, gal.weight, GJAC, psf=Observation(pixels, jacobian=PJAC))
    res = fit_galaxy(obs, sampler="isample", rng=np.random.default_rng(2))
    assert res.flags & F.PSF_BAD_IMAGE and res.lm is None and res.samples is None
    assert not res.usable and res.flags & F.DEFAULT_DROP_MASK
    assert "mostly negative" in res.psf.message


@pytest.mark.parametrize("beta", [2.5, 3.5, 4.5, None])
@pytest.mark.parametrize("fwhm", [None, 1.5])
def test_noisy_real_psf_images_are_not_flagged(beta, fwhm):
    """GalSim Moffat and Kolmogorov images, 25x25, pixel noise 1e-5 of the flux: none is
    near either limit (at most 0.47 of the pixels negative, for the smallest PSF)."""
    im = _psf_image(beta, fwhm)
    rng = np.random.default_rng(17)
    weight = np.full(im.shape, 1e10)
    for _ in range(20):
        noisy = im + 1e-5 * rng.standard_normal(im.shape)
        assert np.mean(noisy < 0) < 0.6
        assert _check_image(Observation(noisy, weight, PJAC), "em", True) is None
        assert _check_image(Observation(noisy, jacobian=PJAC), "em", True) is None
    for method in ("em", "lm"):   # whether the fit converges is another matter
        fit = fit_psf(Observation(noisy, weight, PJAC), 2, method)
        assert not fit.flags & F.PSF_BAD_IMAGE and "negative" not in fit.message


# --------------------------------------------------------------------------- 2. stamps
def test_new_flags_are_named_dropped_and_hash_neutral():
    assert F.BAD_WEIGHT == 2**15 and F.EMPTY_IMAGE == 2**16
    names = list(F.FLAGS)
    at = names.index("BAD_WEIGHT")
    assert names[at:at + 3] == ["BAD_WEIGHT", "EMPTY_IMAGE", "EPOCHS_DROPPED"]
    assert F.flags_to_string(F.BAD_WEIGHT | F.EMPTY_IMAGE) == "BAD_WEIGHT|EMPTY_IMAGE"
    for name in ("BAD_WEIGHT", "EMPTY_IMAGE"):
        assert name in F.DROP_FLAGS and name in NEW_FLAGS
        assert F.FLAGS[name] & F.DEFAULT_DROP_MASK


def _assert_not_fitted(res, flag, text):
    assert res.flags == flag, F.flags_to_string(res.flags)
    assert text in res.error
    assert res.psf is None and res.lm is None and res.samples is None
    assert not res.usable and np.all(np.isnan(res.pars)) and res.nlike == 0


def test_absurd_weights_are_flagged_and_never_fitted():
    gal = stamp("exp", PARS, GJAC, rng=np.random.default_rng(3), noise=0.1)
    huge = Observation(gal.image, np.full(gal.shape, 1e300), GJAC, psf=gal.psf)
    one = gal.weight.copy()
    one[5, 7] = 1e300
    spike = Observation(gal.image, one, GJAC, psf=gal.psf)
    for obs in (huge, spike):
        for sampler in ("isample", "none"):
            res = fit_galaxy(obs, sampler=sampler, rng=np.random.default_rng(4))
            _assert_not_fitted(res, F.BAD_WEIGHT, "weight map is not an inverse variance")
            assert "chi^2 per pixel" in res.error and "1e+300" in res.error


def test_all_zero_image_is_flagged_and_never_fitted():
    gal = stamp("exp", PARS, GJAC, rng=np.random.default_rng(5), noise=0.1)
    zero = Observation(np.zeros(gal.shape), gal.weight, GJAC, psf=gal.psf)
    res = fit_galaxy(zero, sampler="isample", rng=np.random.default_rng(6))
    _assert_not_fitted(res, F.EMPTY_IMAGE, f"image is zero on all {gal.image.size} weighted "
                       "pixels")
    # only the weighted pixels count: signal under zero weight does not help
    image = np.zeros(gal.shape)
    image[0, 0] = 5.0
    weight = gal.weight.copy()
    weight[0, 0] = 0.0
    masked = Observation(image, weight, GJAC, psf=gal.psf)
    _assert_not_fitted(fit_galaxy(masked, sampler="none"), F.EMPTY_IMAGE,
                       f"zero on all {gal.image.size - 1} weighted pixels")


@pytest.mark.parametrize("noise", [1e-8, 1e-3, 0.1, 10.0])
@pytest.mark.parametrize("noisy", [False, True])
def test_normal_stamps_are_unaffected(noise, noisy):
    """From noise-free stamps with S/N ~1e10 weights to noise-dominated ones: no new flag,
    samples as before (the blank model's chi^2 per pixel stays far below the limit)."""
    rng = np.random.default_rng(7) if noisy else None
    gal = stamp("exp", PARS, GJAC, rng=rng, noise=noise)
    assert np.mean(gal.image**2 * gal.weight) < 1e-3 * MAX_CHI2_PER_PIXEL
    res = fit_galaxy(gal, sampler="isample", rng=np.random.default_rng(8))
    assert not res.flags & (F.BAD_WEIGHT | F.EMPTY_IMAGE)
    assert "weight map" not in res.error and "image is zero" not in res.error
    assert res.lm is not None and res.samples is not None


def test_measure_keeps_bad_stamps_out_of_the_shear(tmp_path, capsys):
    hdus = meds_hdus(n=4)
    obj_pixels(hdus, "image_cutouts", 1)[:] = 0.0
    obj_pixels(hdus, "weight_cutouts", 2)[:] = 1e30        # float32 weights
    path = tmp_path / "m.fits"
    hdus.writeto(path)
    out = tmp_path / "c.fits"
    # the coadd (cutout 0) is the stamp broken here; meds_hdus files also have an epoch
    assert main_measure([str(path), "--out", str(out), "--epochs", "coadd"] + FAST) == 0
    rows, _ = read_catalog(out)
    assert rows["flags"][1] == F.EMPTY_IMAGE and rows["flags"][2] == F.BAD_WEIGHT
    assert b"image is zero on all" in rows["message"][1]
    assert b"weight map is not an inverse variance" in rows["message"][2]
    assert not rows["usable"][[1, 2]].any() and np.all(rows["n_samples"][[1, 2]] == 0)
    assert rows["usable"][[0, 3]].all() and np.all(rows["flags"][[0, 3]] == 0)
    io = capsys.readouterr()
    assert "EMPTY_IMAGE: 1" in io.out and "BAD_WEIGHT: 1" in io.out


# --------------------------------------------------------------------------- 3. numba cache
# Root writes through mode bits, so there the read-only folder is emulated the way a
# read-only mount answers: creating files or folders in it fails with EROFS.
_READ_ONLY = """
import errno, os, tempfile
RO = os.path.realpath(os.environ["NUMBA_CACHE_DIR"])
if os.access(RO, os.W_OK):
    _makedirs, _tmpfile = os.makedirs, tempfile.TemporaryFile
    def _inside(p):
        return os.path.realpath(p).startswith(RO)
    def makedirs(p, *a, **k):
        if _inside(p) and not os.path.isdir(p):
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), p)
        return _makedirs(p, *a, **k)
    def TemporaryFile(*a, dir=None, **k):
        if dir is not None and _inside(dir):
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), dir)
        return _tmpfile(*a, dir=dir, **k)
    os.makedirs, tempfile.TemporaryFile = makedirs, TemporaryFile
"""


def _run_with_read_only_cache(tmp_path, code, **env):
    cache = tmp_path / "numba-cache"
    cache.mkdir()
    cache.chmod(0o555)
    full = dict(os.environ, NUMBA_CACHE_DIR=str(cache), PQRSHEAR_NUMBA_CACHE="1", **env)
    try:
        return subprocess.run([sys.executable, "-c", _READ_ONLY + textwrap.dedent(code)],
                              env=full, capture_output=True, text=True, timeout=300,
                              cwd=tmp_path), cache
    finally:
        cache.chmod(0o755)


def test_read_only_numba_cache_dir_names_the_switch(tmp_path):
    proc, cache = _run_with_read_only_cache(tmp_path, """
        import pqrshear.fitting
        print("imported")
    """)
    assert proc.returncode == 0, proc.stderr
    assert "imported" in proc.stdout
    assert "NumbaCacheWarning" in proc.stderr and "PQRSHEAR_NUMBA_CACHE=0" in proc.stderr
    assert f"NUMBA_CACHE_DIR={cache} is not writable" in proc.stderr


def test_no_writable_cache_anywhere_compiles_in_memory(tmp_path):
    """Only the read-only folder allowed (numba's NUMBA_CACHE_LOCATOR_CLASSES): numba's
    "cannot cache function" error becomes a warning naming the switch, and kernels run."""
    proc, _ = _run_with_read_only_cache(tmp_path, """
        import numpy as np
        from pqrshear import _numba
        from pqrshear.priors._nonshape_kernels import n_residuals
        print("result", n_residuals(np.zeros((6, 4))), _numba.compile_notice())
    """, NUMBA_CACHE_LOCATOR_CLASSES="UserProvidedCacheLocator")
    assert proc.returncode == 0, proc.stderr
    assert "result 0" in proc.stdout and "PQRSHEAR_NUMBA_CACHE=0" in proc.stdout
    assert "PQRSHEAR_NUMBA_CACHE=0" in proc.stderr and "compiled in memory" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_unwritable_cache_file_is_a_warning(tmp_path, monkeypatch):
    src = tmp_path / "pqr_cache_probe.py"
    src.write_text("from pqrshear._numba import njit\n\n\n@njit(cache=True)\n"
                   "def plus_one(x):\n    return x + 1.0\n")
    spec = importlib.util.spec_from_file_location("pqr_cache_probe", src)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    cache_file = getattr(getattr(module.plus_one, "_cache", None), "_cache_file", None)
    if cache_file is None:
        pytest.skip("numba found no cache folder at all here")

    def denied(*args):
        raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), "index.nbi")

    monkeypatch.setattr(cache_file, "save", denied)
    monkeypatch.setattr(_numba, "_warned", set(), raising=False)
    with pytest.warns(_numba.NumbaCacheWarning, match="PQRSHEAR_NUMBA_CACHE=0"):
        assert module.plus_one(1.0) == 2.0
    assert module.plus_one(2.0) == 3.0


# --------------------------------------------------------------------------- 4. full disk
class _FullDisk:
    """A file that takes half of what is written, then reports ENOSPC."""

    def __init__(self, fh):
        self._fh = fh

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self._fh.close()

    def write(self, data):
        self._fh.write(data[: len(data) // 2])
        self._fh.flush()
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    def __getattr__(self, name):
        return getattr(self._fh, name)


@pytest.fixture
def full_disk(monkeypatch):
    real = open
    monkeypatch.setattr(atomic, "open", lambda path, mode="r", *a, **k:
                        _FullDisk(real(path, mode, *a, **k)), raising=False)


def test_disk_full_is_a_named_error_and_leaves_nothing(tmp_path, full_disk):
    old = tmp_path / "old.json"
    old.write_text('{"kept": true}\n')
    new = tmp_path / "new.json"
    for path, write in ((old, lambda p: atomic_write_bytes(p, b"x" * 10000)),
                        (new, lambda p: atomic_write_json(p, {"a": 1}))):
        with pytest.raises(OutputFileError) as info:
            write(path)
        msg = str(info.value)
        assert f"cannot write {path}" in msg
        assert "no space left on device" in msg and "disk is full" in msg
        assert info.value.errno == errno.ENOSPC and isinstance(info.value, OSError)
        assert info.value.strerror == os.strerror(errno.ENOSPC)
    assert old.read_text() == '{"kept": true}\n' and not new.exists()
    assert sorted(os.listdir(tmp_path)) == ["old.json"]


def test_disk_full_in_commands(tmp_path, monkeypatch, capsys):
    g = np.full((4, 20), 0.1)
    points = expansion_points((0.0, 0.0), 0.02)
    rows = np.zeros(4, dtype=rows_dtype())
    for k, p in enumerate(points):
        gal = galaxy_pqr(BAPrior(0.3), g, -g, weights=np.ones_like(g), expand=p)
        rows["P"][:, k], rows["Q"][:, k], rows["R"][:, k] = gal.P, gal.Q, gal.R
        rows["qp"][:, k], rows["curv"][:, k], rows["usable"][:, k] = gal.qp, gal.curv, \
            gal.usable
    cat = tmp_path / "cat.fits"
    write_catalog(cat, rows, {"STEP": 0.02, "EXPCEN": 5, "SHSIGMA": 0.3},
                  {"EXPAND": expand_table(points)})
    stamps = tmp_path / "stamps.fits"
    gal = stamp("exp", PARS, GJAC)
    write_stamps(stamps, [gal, gal])
    before = {p: _sha(p) for p in (cat, stamps)}
    real = open
    monkeypatch.setattr(atomic, "open", lambda path, mode="r", *a, **k:
                        _FullDisk(real(path, mode, *a, **k)), raising=False)
    out = tmp_path / "shear.json"
    assert main_shear([str(cat), "--out", str(out), "--jackknife", "2"]) == 2
    err = capsys.readouterr().err
    assert f"cannot write {out}" in err and "No space left on device" in err
    with pytest.raises(OutputFileError, match="no space left on device, the disk is full"):
        write_stamps(stamps, [gal], overwrite=True)
    assert {p: _sha(p) for p in (cat, stamps)} == before
    assert sorted(os.listdir(tmp_path)) == ["cat.fits", "stamps.fits"]
    monkeypatch.undo()
    assert main_shear([str(cat), "--out", str(out), "--jackknife", "2"]) == 0
    assert "shear" in json.loads(out.read_text())


# --------------------------------------------------------------------------- 5. directories
def test_an_existing_directory_is_never_an_output(tmp_path, capsys):
    folder = tmp_path / "results"
    folder.mkdir()
    (folder / "keep.txt").write_text("mine")
    link = tmp_path / "link"
    link.symlink_to(folder, target_is_directory=True)
    for out in (folder, f"{folder}{os.sep}", link):
        for overwrite in (False, True):
            with pytest.raises(OutputFileError, match="is a directory; give a file name"):
                check_output_path(out, [], overwrite)
    hdus = meds_hdus(n=2)
    meds = tmp_path / "m.fits"
    hdus.writeto(meds)
    assert main_measure([str(meds), "--out", str(folder), "--overwrite"] + FAST) == 2
    assert "is a directory" in capsys.readouterr().err
    assert main_shear([str(meds), "--out", str(folder), "--overwrite"]) == 2
    assert "is a directory" in capsys.readouterr().err
    assert folder.is_dir() and os.listdir(folder) == ["keep.txt"]
    assert (folder / "keep.txt").read_text() == "mine"
    assert not (tmp_path / "results.parts").exists()


def test_outputs_that_name_a_directory_or_sit_below_a_file(tmp_path, capsys):
    afile = tmp_path / "c.fits"
    afile.write_bytes(b"not a folder")
    for out in (afile / "x.fits", afile / "sub" / "x.fits"):
        with pytest.raises(OutputFileError, match=f"{afile} is a file, not a folder"):
            check_output_path(out, [], True)
    with pytest.raises(OutputFileError, match="names a directory"):
        check_output_path(f"{tmp_path / 'new'}{os.sep}", [], True)
    hdus = meds_hdus(n=2)
    meds = tmp_path / "m.fits"
    hdus.writeto(meds)
    assert main_measure([str(meds), "--out", str(afile / "x.fits"), "--overwrite"]
                        + FAST) == 2
    assert "is a file, not a folder" in capsys.readouterr().err
    assert main_shear([str(meds), "--out", f"{tmp_path / 'new'}{os.sep}"]) == 2
    assert "names a directory" in capsys.readouterr().err
    assert afile.read_bytes() == b"not a folder" and not (tmp_path / "new").exists()


# --------------------------------------------------------------------------- second review
def test_a_flat_psf_image_is_flagged():
    """A constant PSF image passes the image checks (positive, not noise) but holds no
    PSF: the fit is far wider than the image and flagged, never used (it ruined joint
    fits that still entered the shear); real PSFs keep all but a few % on the image."""
    flat = Observation(np.full((25, 25), 1 / 625), jacobian=PJAC)
    for method, box in (("lm", True), ("lm_free", True), ("em", False)):
        fit = fit_psf(flat, 3, method, box=box)
        assert fit.flags & F.PSF_FIT_FAILED, (method, fit.message)
    fit = fit_psf(flat, 3, "lm", box=True)
    assert fit.flags & F.PSF_BAD_IMAGE and "does not hold its PSF" in fit.message
    for beta in (2.5, 4.5, None):
        assert fit_psf(Observation(_psf_image(beta), jacobian=PJAC), 3, "lm",
                       box=True).flags == 0


def test_measure_refuses_to_write_over_its_psf_or_config_file(tmp_path, capsys):
    path = tmp_path / "m.fits"
    meds_hdus(n=2).writeto(path)
    cfg = tmp_path / "c.yaml"
    cfg.write_text("seed: 3\n")
    before = cfg.read_bytes()
    assert main_measure([str(path), "--config", str(cfg), "--out", str(cfg), "--overwrite"]
                        + FAST) == 2
    assert "is an input of this command" in capsys.readouterr().err
    assert cfg.read_bytes() == before
    psf = tmp_path / "psf.fits"
    from astropy.io import fits

    fits.PrimaryHDU(_psf_image(3.5).astype("f4")).writeto(psf)
    before = psf.read_bytes()
    assert main_measure([str(path), "--psf", str(psf), "--out", str(psf), "--overwrite"]
                        + FAST) == 2
    assert "is an input of this command" in capsys.readouterr().err
    assert psf.read_bytes() == before


def test_resume_checks_the_input_contents(tmp_path, capsys):
    """A file replaced by another with the same ids (other pixels) is not resumed or
    taken as done: its chunks would be mixed with the old file's."""
    path, out = tmp_path / "m.fits", tmp_path / "c.fits"
    hdus = meds_hdus(n=4)
    hdus.writeto(path)
    assert main_measure([str(path), "--out", str(out), "--max-chunks", "1"] + FAST) == 0
    obj_pixels(hdus, "image_cutouts", 3)[:] *= 2.0
    hdus.writeto(path, overwrite=True)
    assert main_measure([str(path), "--out", str(out)] + FAST) == 2
    assert "input content_sha256" in capsys.readouterr().err
    assert main_measure([str(path), "--out", str(out), "--overwrite"] + FAST) == 0


def test_auto_epochs_hash_as_what_they_resolve_to(tmp_path):
    """``input.epochs: auto`` and the mode it resolves to are one configuration: a run
    started with one resumes with the other."""
    path, out = tmp_path / "m.fits", tmp_path / "c.fits"
    meds_hdus(n=4, ncutout=[1, 1, 1, 1]).writeto(path)
    assert main_measure([str(path), "--out", str(out), "--epochs", "coadd",
                         "--max-chunks", "1"] + FAST) == 0
    assert main_measure([str(path), "--out", str(out)] + FAST) == 0
    rows, hdr = read_catalog(out)
    assert hdr["EPOCHS"] == "coadd" and len(rows) == 4


def test_shear_refuses_a_catalog_given_twice(tmp_path, capsys):
    path, out = tmp_path / "m.fits", tmp_path / "c.fits"
    meds_hdus(n=4).writeto(path)
    assert main_measure([str(path), "--out", str(out)] + FAST) == 0
    assert main_shear([str(out), str(out)]) == 2
    assert "given twice" in capsys.readouterr().err
    copy = tmp_path / "copy.fits"
    copy.write_bytes(out.read_bytes())
    with pytest.warns(UserWarning, match="same input objects"):  # the API warns
        read_terms([str(out), str(copy)])
    capsys.readouterr()
    main_shear([str(out), str(copy)])  # the command says it in its own voice
    err = capsys.readouterr().err
    assert "pqrshear shear: warning:" in err and "same input objects" in err
    assert "UserWarning" not in err


@pytest.mark.parametrize("groups", ["0", "1", "-3", "x"])
def test_shear_refuses_too_few_jackknife_groups(tmp_path, capsys, groups):
    from pqrshear.data.catalog_shear import shear_report

    path, out = tmp_path / "m.fits", tmp_path / "c.fits"
    meds_hdus(n=4).writeto(path)
    assert main_measure([str(path), "--out", str(out)] + FAST) == 0
    assert main_shear([str(out), "--jackknife", groups]) == 2
    assert "--jackknife" in capsys.readouterr().err
    if groups != "x":
        with pytest.raises(PqrshearValueError, match="jackknife must be an integer >= 2"):
            shear_report(read_terms([str(out)]), jackknife=int(groups))


def test_write_stamps_refuses_several_bands(tmp_path):
    from pqrshear import ObservationList
    from pqrshear.errors import ObservationError

    obs = [stamp("exp", PARS, GJAC) for _ in range(2)]
    with pytest.raises(ObservationError, match="2 bands"):
        write_stamps(tmp_path / "s.fits", [ObservationList(obs, bands=["r", "i"])])


def test_measure_with_the_bdf_model_reports_the_bulge_fraction(tmp_path):
    """``fit.model: bdf`` through ``measure``: every fitted row has a bulge fraction in
    [0, 1]; exp rows have NaN there."""
    path = tmp_path / "m.fits"
    meds_hdus(n=4).writeto(path)
    got = {}
    for model in ("bdf", "exp"):
        out = tmp_path / f"{model}.fits"
        assert main_measure([str(path), "--out", str(out), "--set", f"fit.model={model}"]
                            + FAST) == 0
        got[model] = read_catalog(out)[0]
    fitted = got["bdf"]["n_samples"] > 0
    assert fitted.any()
    fb = got["bdf"]["bulge_fraction"][fitted]
    assert np.all((fb >= 0) & (fb <= 1))
    assert np.all(np.isnan(got["exp"]["bulge_fraction"]))
