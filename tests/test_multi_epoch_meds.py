"""Multi-epoch MEDS end to end: a file written here by independent code (GalSim rendering,
astropy writing) with 4 or 5 single epochs per object, each with its own PSF (Moffat or
Gaussian, drawn with its pixel), its own WCS (rotation, scale) and noise, and one broken
epoch in some objects.  The reader gives every epoch its own Observation; ``measure
--epochs single`` fits them jointly, flags the broken epochs while still measuring their
objects, and recovers the input shear."""

from __future__ import annotations

import contextlib
import io
import json
import math

import numpy as np
import pytest
from astropy.io import fits

galsim = pytest.importorskip("galsim")

from helpers import ba_shapes, cutout_hdus, lognormal  # noqa: E402
from pqrshear import flags as F  # noqa: E402
from pqrshear.config import load_measure_config  # noqa: E402
from pqrshear.data import MEDSFile, measure_file, open_stamps  # noqa: E402
from pqrshear.data.cli import main_measure, main_shear  # noqa: E402
from pqrshear.errors import ConfigError, InputFileError, PqrshearValueError  # noqa: E402
from pqrshear.io import read_catalog as read_rows  # noqa: E402
from pqrshear.observation import Observation, ObservationList  # noqa: E402

SHEAR = (0.06, -0.04)
N_PAIRS = 50
S2N_EPOCH = 20.0                   # per epoch, for the mean galaxy; 4-5 epochs: S/N ~ 40-45
BOX, PSF_BOX, NMAX = 24, 25, 6     # NMAX: the coadd slot + at most 5 epochs
SCALE = 0.26                       # arcsec per pixel
T_MEAN = 4.0 * SCALE**2            # arcsec^2
EXP_T_OVER_R50SQ = 2.0912          # exp profile: T = 2.0912 r50^2
SHAPE_SIGMA = 0.3
FLUX = 100.0
#: the kinds of broken epoch, in turn: what the reader refuses (BAD_INPUT), and what the
#: fit refuses (EMPTY_IMAGE: a zero stamp; PSF_BAD_IMAGE: an over-subtracted PSF)
BREAKS = ("zero_weight", "zero_image", "bad_psf")
BREAK_FLAG = {"zero_weight": F.BAD_INPUT, "zero_image": F.EMPTY_IMAGE,
              "bad_psf": F.PSF_BAD_IMAGE}
# the extra objects after the pairs: only a coadd; every single epoch unreadable
ONLY_COADD, ALL_BROKEN = 2 * N_PAIRS, 2 * N_PAIRS + 1

PRIOR_YAML = f"""
prior:
  size: det
  cen_sigma: {0.1 * SCALE}
  T_mean: {T_MEAN}
  T_sd: {0.3 * T_MEAN}
  flux_mean: {FLUX}
  flux_sd: 30.0
  shape_sigma: {SHAPE_SIGMA}
fit:
  isample:
    n_samples: 500
run:
  chunk_size: 25
"""


def epoch_wcs(rng, flip, scale=SCALE):
    """An exposure's local WCS: a rotation, a scale within 3 %, a small skew, maybe a flip."""
    th = rng.uniform(0, 2 * np.pi)
    rot = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    skew = np.array([[1.0, 0.02], [0.01, 1.0]])
    m = scale * rng.uniform(0.97, 1.03) * rot @ skew @ np.diag([1.0, -1.0 if flip else 1.0])
    return galsim.JacobianWCS(m[0, 0], m[0, 1], m[1, 0], m[1, 1])


def epoch_psf(rng, k):
    """An exposure's PSF: Moffat (beta 3.5) or Gaussian, its own size and ellipticity."""
    fwhm = rng.uniform(0.7, 0.95)  # arcsec
    psf = (galsim.Moffat(beta=3.5, fwhm=fwhm) if k % 2 == 0
           else galsim.Gaussian(fwhm=fwhm))
    return psf.shear(g1=rng.uniform(-0.04, 0.04), g2=rng.uniform(-0.04, 0.04))


def noise_sigma(psf, wcs):
    """Pixel noise giving the mean galaxy S/N_EPOCH in this exposure."""
    mean = galsim.Exponential(half_light_radius=math.sqrt(T_MEAN / EXP_T_OVER_R50SQ),
                              flux=FLUX)
    im = galsim.Convolve(mean, psf).drawImage(nx=BOX, ny=BOX, wcs=wcs).array
    return math.sqrt(float(np.sum(im.astype(float) ** 2))) / S2N_EPOCH


def break_of(i):
    """Which epoch of object ``i`` is broken and how (None: none)."""
    k, member = divmod(i, 2)
    if i >= 2 * N_PAIRS or member or k % 4 != 1:
        return None
    return 1 + (k // 4) % 4, BREAKS[(k // 4) % 3]     # an epoch (cutout 1..4), a kind


def write_meds(path, rng, n_pairs=N_PAIRS, shear=SHEAR, scale=SCALE):
    """Ring pairs of sheared exp galaxies seen in 4-5 exposures each, as a MEDS file.

    Cutout 0 is one more exposure (the 'coadd' slot); the pair's members share their
    exposures (WCS, PSF, noise level); ``scale``: arcsec per pixel.  Returns the
    per-object truth the tests check.
    """
    n = 2 * n_pairs + 2
    g0 = ba_shapes(rng, n_pairs)
    T = lognormal(rng, T_MEAN, 0.3 * T_MEAN, n)
    flux = lognormal(rng, FLUX, 30.0, n)
    ncut = np.zeros(n, dtype=np.int64)
    cols = {k: np.zeros((n, NMAX)) for k in ("cutout_row", "cutout_col", "dudrow", "dudcol",
                                            "dvdrow", "dvdcol", "psf_cutout_row",
                                            "psf_cutout_col")}
    icols = {k: np.full((n, NMAX), -9999, dtype=np.int64) for k in ("start_row",
                                                                   "psf_start_row")}
    images, weights, segs, psfs = [], [], [], []
    pos = ppos = 0
    truth = {"wcs": {}, "psf": {}, "masked": {}}
    exposures = None
    for i in range(n):
        k, member = divmod(i, 2)
        if i == ONLY_COADD:
            ncut[i] = 1
        elif member == 0 or i == ALL_BROKEN:
            ncut[i] = 1 + rng.integers(4, 6)           # the coadd slot + 4 or 5 epochs
        if member == 0 or i >= 2 * n_pairs:
            exposures = []
            for e in range(ncut[i]):
                wcs = epoch_wcs(rng, flip=(k + e) % 3 == 0, scale=scale)
                psf = epoch_psf(rng, e + k)
                exposures.append((wcs, psf, noise_sigma(psf, wcs)))
        else:
            ncut[i] = ncut[i - 1]
        g = g0[k % n_pairs] * (1 if member == 0 else -1)   # the second member: rotated 90 deg
        gal = galsim.Exponential(half_light_radius=math.sqrt(T[i] / EXP_T_OVER_R50SQ),
                                 flux=flux[i]).shear(g1=g[0], g2=g[1])
        gal = gal.shear(g1=shear[0], g2=shear[1]).shift(*rng.normal(0, 0.1 * SCALE, 2))
        broken = break_of(i)
        for e, (wcs, psf, noise) in enumerate(exposures):
            dx, dy = rng.uniform(-0.5, 0.5, 2)
            im = galsim.Convolve(gal, psf).drawImage(nx=BOX, ny=BOX, wcs=wcs, offset=(dx, dy))
            image = im.array + rng.normal(0, noise, (BOX, BOX))
            weight = np.full((BOX, BOX), 1 / noise**2)
            seg = np.full((BOX, BOX), i + 1, dtype=np.int32)
            if e == 2 and i % 5 == 0:                # a neighbour in one exposure's corner
                seg[:4, :4] = n + 7
                truth["masked"][i] = e
            pim = psf.drawImage(nx=PSF_BOX, ny=PSF_BOX, wcs=wcs).array.astype(float)
            if broken is not None and broken[0] == e:
                if broken[1] == "zero_weight":
                    weight[:] = 0.0
                elif broken[1] == "zero_image":
                    image[:] = 0.0
                else:                    # mostly negative, with positive flux: no PSF
                    pim = -pim
                    pim[0, 0] = -2.0 * pim.sum()
            if i == ALL_BROKEN and e > 0:
                weight[:] = 0.0
            images.append(image)
            weights.append(weight)
            segs.append(seg)
            psfs.append(pim)
            cols["cutout_row"][i, e] = (BOX - 1) / 2 + dy
            cols["cutout_col"][i, e] = (BOX - 1) / 2 + dx
            cols["dudcol"][i, e], cols["dudrow"][i, e] = wcs.dudx, wcs.dudy
            cols["dvdcol"][i, e], cols["dvdrow"][i, e] = wcs.dvdx, wcs.dvdy
            cols["psf_cutout_row"][i, e] = cols["psf_cutout_col"][i, e] = (PSF_BOX - 1) / 2
            icols["start_row"][i, e], icols["psf_start_row"][i, e] = pos, ppos
            pos += BOX * BOX
            ppos += PSF_BOX * PSF_BOX
            truth["wcs"][i, e] = wcs
            truth["psf"][i, e] = pim
    pair = np.arange(n) // 2
    pair[2 * n_pairs:] = n_pairs + np.arange(2)
    table = [fits.Column("id", "K", array=5000 + np.arange(n)),
             fits.Column("number", "J", array=np.arange(1, n + 1)),
             fits.Column("ncutout", "J", array=ncut),
             fits.Column("box_size", "J", array=np.full(n, BOX)),
             fits.Column("psf_box_size", "J", array=np.full(n, PSF_BOX)),
             fits.Column("pair", "K", array=pair)]
    table += [fits.Column(k, f"{NMAX}D", array=v) for k, v in cols.items()]
    table += [fits.Column(k, f"{NMAX}K", array=v) for k, v in icols.items()]
    fits.HDUList([
        fits.PrimaryHDU(),
        fits.BinTableHDU.from_columns(table, name="object_data"),
        *cutout_hdus(images, weights, segs, psfs),
    ]).writeto(path)
    truth["ncutout"] = ncut
    return truth


@pytest.fixture(scope="module")
def meds(tmp_path_factory):
    d = tmp_path_factory.mktemp("epochs")
    path = d / "epochs.meds.fits"
    truth = write_meds(path, np.random.default_rng(77))
    cfg = d / "config.yaml"
    cfg.write_text(PRIOR_YAML)
    return {"dir": d, "path": path, "truth": truth, "config": cfg}


# --------------------------------------------------------------------------- reading
def test_every_epoch_is_read_with_its_own_jacobian_psf_and_mask(meds):
    truth = meds["truth"]
    with MEDSFile(meds["path"]) as m:
        assert m.nmax == NMAX and np.array_equal(m.ncutouts(), truth["ncutout"])
        for i in (0, 1, 10, 15):
            ncut = truth["ncutout"][i]
            assert m.epoch_cutouts(i, "single") == tuple(range(1, ncut))
            assert m.epoch_cutouts(i, "all") == tuple(range(ncut))
            rec = m.read(i, epochs="single")
            assert rec.ok and rec.flags == 0 and rec.message == ""
            assert isinstance(rec.obs, ObservationList) and len(rec.obs) == ncut - 1
            assert rec.cutouts == tuple(range(1, ncut)) and not rec.epoch_flags.any()
            assert rec.obs.meta["cutouts"] == list(range(1, ncut))
            assert len(m.get_epochs(i, "all")) == ncut
            for e, obs in zip(rec.cutouts, rec.obs, strict=True):
                assert obs.meta["cutout"] == e
                wcs = truth["wcs"][i, e]
                # the Jacobian is the exposure's WCS about the object (GalSim x = column)
                j = obs.jacobian
                drow, dcol = 3.0, -2.0
                v, u = j.pixel_to_sky(j.row0 + drow, j.col0 + dcol)
                world = wcs.toWorld(galsim.PositionD(dcol, drow))
                assert (u, v) == pytest.approx((world.x, world.y), abs=1e-9)
                assert obs.psf.jacobian.dudcol == j.dudcol and obs.psf.jacobian.dvdrow == j.dvdrow
                np.testing.assert_allclose(obs.psf.image, truth["psf"][i, e], rtol=1e-6,
                                           atol=1e-9)
                # the neighbour in one exposure's seg map is masked in that exposure only
                corner = obs.weight[:4, :4]
                if truth["masked"].get(i) == e:
                    assert not corner.any() and obs.weight[10, 10] > 0
                else:
                    assert np.all(corner > 0)
        # the coadd as before: one Observation
        assert isinstance(m.read(0).obs, Observation) and m.read(0).cutouts == (0,)


def test_broken_epochs_are_left_out_with_their_flag_and_never_silently(meds):
    with MEDSFile(meds["path"]) as m:
        seen = set()
        for i in range(2 * N_PAIRS):
            broken = break_of(i)
            if broken is None:
                continue
            e, kind = broken
            seen.add(kind)
            rec = m.read(i, epochs="single")
            assert rec.ok, rec.message
            ncut = m.ncutout(i)
            if kind == "zero_weight":        # the reader refuses it
                assert len(rec.obs) == ncut - 2
                assert rec.epoch_flags.tolist() == [F.BAD_INPUT if k == e else 0
                                                    for k in range(1, ncut)]
                assert f"cutout {e}: weight is zero everywhere" in rec.message
                assert f"object {i} (id {5000 + i})" in rec.message
            else:                            # the fit refuses it (EMPTY_IMAGE, PSF_BAD_IMAGE)
                assert len(rec.obs) == ncut - 1 and not rec.epoch_flags.any()
        assert seen == set(BREAKS)
        only = m.read(ONLY_COADD, epochs="single")
        assert only.obs is None and only.flags == F.BAD_INPUT and only.cutouts == ()
        assert "has no single-epoch cutout (ncutout = 1: only the coadd)" in only.message
        assert m.read(ONLY_COADD, epochs="all").ok          # its coadd is there
        gone = m.read(ALL_BROKEN, epochs="single")
        assert gone.obs is None and gone.flags == F.BAD_INPUT
        assert gone.epoch_flags.tolist() == [F.BAD_INPUT] * (m.ncutout(ALL_BROKEN) - 1)
        assert "none of its" in gone.message and "single-epoch cutouts can be read" in \
            gone.message
        with pytest.raises(InputFileError, match="none of its"):
            m.get_epochs(ALL_BROKEN)
        with pytest.raises(PqrshearValueError, match="epochs must be one of"):
            m.read(0, epochs="every")
        with pytest.raises(PqrshearValueError, match="selects one cutout"):
            m.read(0, cutout=2, epochs="single")


def test_epochs_configuration_is_checked_and_resolved(meds, tmp_path):
    from pqrshear.data import write_stamps
    from pqrshear.data.runner import resolve_epochs

    with pytest.raises(ConfigError, match="input.epochs"):
        load_measure_config(overrides={"input.epochs": "every"})
    with pytest.raises(ConfigError, match="input.cutout"):
        load_measure_config(overrides={"input.epochs": "single", "input.cutout": 2})
    auto = load_measure_config()
    assert auto.input.epochs == "auto"
    with open_stamps(meds["path"]) as src:
        # one object has only a coadd: auto decides per object (test_auto_epochs_...)
        assert resolve_epochs(auto, src) == "auto"
        assert resolve_epochs(auto.replace({"input.epochs": "single"}), src) == "single"
        assert resolve_epochs(auto.replace({"input.cutout": 3}), src) == "coadd"
        assert resolve_epochs(auto.replace({"input.epochs": "all"}), src) == "all"
        obs = [src.read(i).obs for i in range(2)]
    stamps = tmp_path / "s.fits"
    write_stamps(stamps, obs)
    with open_stamps(stamps) as src:
        assert resolve_epochs(auto, src) == "coadd"
        with pytest.raises(PqrshearValueError, match="one stamp per object"):
            resolve_epochs(auto.replace({"input.epochs": "single"}), src)


# --------------------------------------------------------------------------- measuring
def _have_multi_epoch_fits() -> bool:
    from pqrshear.fitting.galaxy import GalaxyFit

    return "n_epochs" in GalaxyFit.__dataclass_fields__


needs_core = pytest.mark.skipif(not _have_multi_epoch_fits(),
                                reason="fit_galaxy does not fit ObservationLists yet")


@pytest.fixture(scope="module")
def measured(meds):
    if not _have_multi_epoch_fits():
        pytest.skip("fit_galaxy does not fit ObservationLists yet")
    out = meds["dir"] / "epochs.cat.fits"
    said = io.StringIO()
    with contextlib.redirect_stdout(said):
        rc = main_measure([str(meds["path"]), "--out", str(out), "--config",
                           str(meds["config"]), "--epochs", "single", "--workers", "2",
                           "--no-progress"])
    assert rc == 0, said.getvalue()
    return {"catalog": out, "stdout": said.getvalue()}


@needs_core
def test_single_epochs_are_fitted_jointly_and_broken_ones_flagged(meds, measured):
    rows, hdr = read_rows(measured["catalog"])
    n = 2 * N_PAIRS + 2
    ncut = meds["truth"]["ncutout"]
    assert len(rows) == n and hdr["EPOCHS"] == "single"
    assert np.array_equal(rows["id"], 5000 + np.arange(n))
    assert set(rows["epochs_used"].tolist()) == {b"single"}
    broken = np.array([break_of(i) is not None for i in range(n)])
    pairs = np.arange(2 * N_PAIRS)
    clean = pairs[~broken[pairs]]
    # clean objects: every single epoch used, nothing flagged that drops them
    assert np.array_equal(rows["n_epochs"][clean], ncut[clean] - 1)
    assert not rows["epoch_flags_or"][clean].any()
    assert not (rows["flags"][clean] & (F.DEFAULT_DROP_MASK | F.EPOCHS_DROPPED)).any()
    # objects with a broken epoch: that epoch dropped with its own flag, the object measured
    for i in pairs[broken[pairs]]:
        e, kind = break_of(i)
        assert rows["n_epochs"][i] == ncut[i] - 2, (i, kind, rows["message"][i])
        assert rows["epoch_flags_or"][i] & BREAK_FLAG[kind], (i, kind)
        assert rows["flags"][i] & F.EPOCHS_DROPPED
        assert not rows["flags"][i] & F.DEFAULT_DROP_MASK, rows["message"][i]
        assert rows["n_samples"][i] > 0 and rows["usable"][i].all()
        assert f"cutout {e}".encode() in rows["message"][i]
    # never silently dropped: the object without epochs and the one without readable epochs
    for i in (ONLY_COADD, ALL_BROKEN):
        assert rows["flags"][i] & F.BAD_INPUT and rows["n_epochs"][i] == 0
        assert rows["n_samples"][i] == 0 and not rows["usable"][i].any()
    assert b"no single-epoch cutout" in rows["message"][ONLY_COADD]
    assert rows["epoch_flags_or"][ALL_BROKEN] == F.BAD_INPUT
    out = measured["stdout"]
    n_dropped = int(broken.sum())
    assert "epochs: single" in out and "1 object(s) have no single-epoch cutout" in out
    assert f"{n_dropped} object(s) measured with epochs dropped" in out
    assert f"EPOCHS_DROPPED: {n_dropped}" in out
    # the combined S/N: about sqrt(4..5) x the single-epoch S/N
    assert 1.6 * S2N_EPOCH < np.median(rows["s2n"][clean]) < 2.6 * S2N_EPOCH
    assert 0.6 * T_MEAN < np.median(rows["T"][clean]) < 1.4 * T_MEAN


@needs_core
def test_joint_fits_recover_the_shear(meds, measured):
    out = meds["dir"] / "shear.json"
    rc = main_shear([str(measured["catalog"]), "--pair-col", "pair", "--out", str(out),
                     "--jackknife", "50"])
    assert rc == 0
    res = json.loads(out.read_text())
    assert res["n_epochs_dropped"] == sum(break_of(i) is not None
                                          for i in range(2 * N_PAIRS))
    est = res["estimates"]["iterate"]
    assert est["converged"]
    g, err = np.array(est["shear"]), np.array(est["err"])
    print("recovered", g, "+-", err, "input", SHEAR)
    assert np.all(np.abs(g - SHEAR) < 3 * err), (g, err)
    assert np.all(err < 0.012)
    assert np.all(np.abs(g) > 3 * err)          # a negative control: far from zero


@needs_core
def test_all_and_coadd_choose_other_cutouts(meds, tmp_path):
    """``all`` adds cutout 0 to the joint fit, ``coadd`` fits it alone (a few objects)."""
    from pqrshear.data.measure import measure_records

    cfg = load_measure_config(meds["config"])
    ncut = meds["truth"]["ncutout"]
    some = [0, 1, 2 * 1, 2 * 5]          # clean pairs, and the first member of a broken one
    with MEDSFile(meds["path"]) as m:
        every = measure_records(cfg, [m.read(i, epochs="all") for i in some])
        coadd = measure_records(cfg, [m.read(i) for i in some + [ALL_BROKEN]])
    broken = np.array([break_of(i) is not None for i in some])
    assert np.array_equal(every["n_epochs"], ncut[some] - broken)
    assert np.array_equal(coadd["n_epochs"], [1] * len(some) + [1])
    assert not coadd["epoch_flags_or"].any() and not (coadd["flags"] & F.EPOCHS_DROPPED).any()
    # the joint fit of more exposures has the higher S/N
    assert np.all(every["s2n"][:2] > 1.5 * coadd["s2n"][:2])
    # measure_file with --epochs coadd writes it in the header
    rep = measure_file(meds["path"], tmp_path / "c.fits",
                       cfg.replace({"input.epochs": "coadd", "run.chunk_size": 202}),
                       progress=False, workers=1, max_chunks=0)
    assert rep.epochs == "coadd" and rep.n_without_epochs == 0 and not rep.complete


# --------------------------------------------------------------------------- stamp files
#: objects of the small mixed file that keep only their coadd (ncutout set to 1)
COADD_ONLY = (2, 3, 8)


@pytest.fixture(scope="module")
def mixed(tmp_path_factory):
    """10 objects (4 pairs and 2 more), three of which have only a coadd, as in a tile
    where most objects lack single epochs."""
    d = tmp_path_factory.mktemp("mixed")
    path = d / "mixed.meds.fits"
    truth = write_meds(path, np.random.default_rng(5), n_pairs=4)
    with fits.open(path, mode="update") as h:
        h["object_data"].data["ncutout"][list(COADD_ONLY)] = 1
    ncut = truth["ncutout"].copy()
    ncut[list(COADD_ONLY)] = 1
    return {"path": path, "ncut": ncut, "dir": d}


@needs_core
def test_auto_epochs_are_decided_per_object(meds, mixed):
    """``auto`` on a file where some objects have only a coadd: every object is measured,
    on its single epochs where it has them, else its coadd, and ``epochs_used`` says
    which; each row is the row ``single`` or ``coadd`` gives that object."""
    from pqrshear.data.measure import measure_records
    from pqrshear.data.runner import resolve_epochs

    ncut, n = mixed["ncut"], len(mixed["ncut"])
    coadd_only = np.isin(np.arange(n), COADD_ONLY)
    out = mixed["dir"] / "auto.cat.fits"
    said = io.StringIO()
    with contextlib.redirect_stdout(said):
        rc = main_measure([str(mixed["path"]), "--out", str(out), "--config",
                           str(meds["config"]), "--workers", "1", "--no-progress"])
    assert rc == 0, said.getvalue()
    assert "epochs: auto" in said.getvalue()
    assert "3 object(s) without single epochs measured on their coadd" in said.getvalue()
    rows, hdr = read_rows(out)
    assert hdr["EPOCHS"] == "auto" and len(rows) == n
    good = ncut > 0      # the last object of write_meds has no cutout at all
    assert good.sum() == n - 1 and "1 object(s) have no cutouts" in said.getvalue()
    assert np.array_equal(rows["epochs_used"][good],
                          np.where(coadd_only, b"coadd", b"single")[good])
    # every good object measured: none is flagged out of the shear
    assert not (rows["flags"][good] & F.DEFAULT_DROP_MASK).any(), rows["message"]
    assert np.all(rows["n_samples"][good] > 0) and rows["usable"][good].all()
    assert rows["flags"][~good].tolist() == [F.BAD_INPUT]
    assert b"has no cutouts" in rows["message"][~good][0]
    # the coadd alone, or every single epoch but those dropped (named, EPOCHS_DROPPED)
    dropped = (rows["flags"] & F.EPOCHS_DROPPED) != 0
    assert not dropped[coadd_only].any() and dropped.sum() < 3
    expect = np.where(coadd_only, 1, ncut - 1)
    assert np.array_equal(rows["n_epochs"][good & ~dropped], expect[good & ~dropped])
    assert np.all((rows["n_epochs"] < expect)[dropped])
    # single and coadd as before: single flags a coadd-only object, coadd reads cutout 0
    cfg = load_measure_config(meds["config"])
    with MEDSFile(mixed["path"]) as m:
        assert resolve_epochs(cfg, m) == "auto"
        assert resolve_epochs(cfg.replace({"input.epochs": "single"}), m) == "single"
        assert resolve_epochs(cfg.replace({"input.epochs": "coadd"}), m) == "coadd"
        assert [m.object_epochs(i) for i in (0, 2)] == ["single", "coadd"]
        assert m.read(2, epochs="auto").cutouts == (0,)
        single = m.read(2, epochs="single")
        assert single.flags == F.BAD_INPUT and "no single-epoch cutout" in single.message
        auto = measure_records(cfg, [m.read(i, epochs="auto") for i in (0, 2)])
        each = measure_records(cfg, [m.read(0, epochs="single"), m.read(2)])
        assert measure_records(cfg, [single])["epochs_used"].tolist() == [b"single"]
    assert auto["epochs_used"].tolist() == [b"single", b"coadd"]
    assert each["epochs_used"].tolist() == [b"single", b"coadd"]
    for col in ("flags", "n_epochs", "T", "s2n", "P", "Q", "R"):
        np.testing.assert_array_equal(auto[col], each[col], err_msg=col)


#: the tile of mostly coadd-only objects: these keep their single epochs
WITH_EPOCHS = (0, 1, 4)


def test_a_tile_of_mostly_coadd_only_objects_uses_every_good_object(tmp_path, capsys):
    """A GalSim MEDS tile on 0.263 arcsec pixels where 10 of the 13 objects with cutouts
    have only a coadd: without a prior file ``measure`` refuses in one line naming the fix;
    with the priors as the only setting (epochs at the default, auto) every good object is
    measured (its single epochs where it has them, else its coadd) and ``shear`` uses
    every one of them."""
    path = tmp_path / "tile.meds.fits"
    truth = write_meds(path, np.random.default_rng(11), n_pairs=6, scale=0.263)
    n = len(truth["ncutout"])
    with fits.open(path, mode="update") as h:
        ncut = h["object_data"].data["ncutout"]
        coadd_only = (ncut > 0) & ~np.isin(np.arange(n), WITH_EPOCHS)
        ncut[coadd_only] = 1
    good = truth["ncutout"] > 0
    assert n == 14 and good.sum() == 13 and coadd_only.sum() == 10
    with MEDSFile(path) as m:
        assert 0.25 < m.read(0, epochs="single").obs[0].jacobian.scale < 0.28
    out = tmp_path / "tile.cat.fits"
    assert main_measure([str(path), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "for unit pixels" in err and "fit-prior" in err
    cfg = tmp_path / "prior.yaml"
    cfg.write_text(PRIOR_YAML.split("fit:")[0])  # the prior section only
    assert main_measure([str(path), "--out", str(out), "--config", str(cfg),
                         "--no-progress"]) == 0
    said = capsys.readouterr().out
    assert "epochs: auto" in said and "10 object(s) without single epochs" in said
    rows, hdr = read_rows(out)
    assert hdr["EPOCHS"] == "auto" and len(rows) == n
    assert np.array_equal(rows["epochs_used"][good],
                          np.where(coadd_only, b"coadd", b"single")[good])
    assert not (rows["flags"][good] & F.DEFAULT_DROP_MASK).any(), rows["message"][good]
    assert rows["usable"][good].all() and np.all(rows["n_samples"][good] > 0)
    assert rows["flags"][~good].tolist() == [F.BAD_INPUT]
    res = tmp_path / "shear.json"
    assert main_shear([str(out), "--out", str(res), "--jackknife", "13"]) == 0
    est = json.loads(res.read_text())["estimates"]["iterate"]
    assert est["n_used"] == good.sum(), est


def _epoch_records(meds, n=12):
    with MEDSFile(meds["path"]) as m:
        return m.records(0, n, epochs="single")


def test_stamp_files_hold_several_exposures_per_object(meds, tmp_path):
    from pqrshear.data import StampFile, write_stamps

    recs = _epoch_records(meds)
    path = tmp_path / "epochs.stamps.fits"
    write_stamps(path, [r.obs for r in recs], columns={"pair": np.arange(12) // 2})
    with fits.open(path) as h:
        assert h[0].header["PQRSTAMP"] == 2 and len(h["OBJECTS"].data) == 12
        assert len(h["EPOCHS"].data) == len(h["IMAGE"].data) == sum(len(r.obs) for r in recs)
    with StampFile(path) as sf:
        assert sf.version == 2 and sf.has_epochs
        assert list(sf.ids) == [r.id for r in recs]
        assert sf.ncutouts().tolist() == [len(r.obs) for r in recs]
        for r in recs:
            back = sf.read(r.index)
            assert isinstance(back.obs, ObservationList) and back.cutouts == tuple(
                range(len(r.obs)))
            for a, b in zip(back.obs, r.obs, strict=True):
                assert np.array_equal(a.image, b.image) and np.array_equal(a.weight, b.weight)
                assert a.jacobian == b.jacobian and a.psf.jacobian == b.psf.jacobian
                assert np.array_equal(a.psf.image, b.psf.image)
        assert sf.extra_columns()["pair"].tolist() == (np.arange(12) // 2).tolist()
        with pytest.raises(InputFileError, match="get_epochs gives them all"):
            sf.get_observation(0)
        assert len(sf.get_epochs(0)) == len(recs[0].obs)
    # one stamp per object: version 1, as before
    write_stamps(tmp_path / "v1.fits", [recs[0].obs[0], recs[1].obs[0]])
    with StampFile(tmp_path / "v1.fits") as sf:
        assert sf.version == 1 and not sf.has_epochs
        assert isinstance(sf.read(1).obs, Observation)


def _epochs_file(tmp_path, edit=None, header=None):
    """A small version 2 file (3 objects, 2 + 1 + 2 stamps), edited by ``edit(hdus)``."""
    from pqrshear.data import write_stamps

    obs = [Observation(np.full((8, 8), 1.0), np.full((8, 8), 4.0),
                       psf=Observation(np.ones((5, 5)))) for _ in range(5)]
    path = tmp_path / "e.fits"
    write_stamps(path, [ObservationList(obs[:2]), obs[2], ObservationList(obs[3:])],
                 ids=[7, 8, 9], overwrite=True)
    if edit is not None or header is not None:
        with fits.open(path) as h:
            hdus = fits.HDUList([hdu.copy() for hdu in h])
        if edit is not None:
            edit(hdus)
        if header is not None:
            hdus[0].header["PQRSTAMP"] = header
        path = tmp_path / "e2.fits"
        hdus.writeto(path, overwrite=True)
    return path


def test_stamp_epochs_are_checked_and_bad_ones_flagged(tmp_path):
    from pqrshear.data import StampFile

    def zero_weight(h):
        h["WEIGHT"].data[3] = 0.0

    with StampFile(_epochs_file(tmp_path, zero_weight)) as sf:
        rec = sf.read(2)
        assert rec.ok and len(rec.obs) == 1 and rec.epoch_flags.tolist() == [F.BAD_INPUT, 0]
        assert "object 2 (id 9): 1 of 2 epochs not read: epoch 0 (EPOCHS row 3): weight " \
               "is zero everywhere" in rec.message

    def orphan(h):
        h["EPOCHS"].data["object"][2] = 0          # object 1 loses its one stamp

    with StampFile(_epochs_file(tmp_path, orphan)) as sf:
        rec = sf.read(1)
        assert rec.obs is None and rec.flags == F.BAD_INPUT and rec.cutouts == ()
        assert "has no stamps (no row of 'EPOCHS' names it)" in rec.message
        assert sf.ncutouts().tolist() == [3, 0, 2]

    def stray(h):
        h["EPOCHS"].data["object"][4] = 3

    with pytest.raises(InputFileError, match="row 4 names object 3; 'OBJECTS' has rows 0..2"):
        StampFile(_epochs_file(tmp_path, stray))
    with pytest.raises(InputFileError, match="has an 'EPOCHS' HDU, which is version 2"):
        StampFile(_epochs_file(tmp_path, header=1))

    def no_epochs(h):
        del h["EPOCHS"]

    with pytest.raises(InputFileError, match="has no 'EPOCHS' HDU, which version 2 needs"):
        StampFile(_epochs_file(tmp_path, no_epochs, header=2))

    def short(h):
        h["EPOCHS"] = fits.BinTableHDU(h["EPOCHS"].data[:4], name="EPOCHS")

    with pytest.raises(InputFileError, match="'EPOCHS' has 4 rows for 5 stamps"):
        StampFile(_epochs_file(tmp_path, short))
    with open_stamps(_epochs_file(tmp_path)) as src:
        from pqrshear.data.runner import resolve_epochs

        cfg = load_measure_config()
        assert resolve_epochs(cfg, src) == "all"
        with pytest.raises(PqrshearValueError, match="does not say which is a coadd"):
            resolve_epochs(cfg.replace({"input.epochs": "coadd"}), src)


@needs_core
def test_stamp_file_of_epochs_measures_as_the_meds_file(meds, tmp_path):
    from pqrshear.data import write_stamps
    from pqrshear.data.measure import measure_records

    recs = _epoch_records(meds)
    path = tmp_path / "epochs.stamps.fits"
    write_stamps(path, [r.obs for r in recs])
    out = tmp_path / "stamps.cat.fits"
    assert main_measure([str(path), "--out", str(out), "--config", str(meds["config"]),
                         "--set", "run.chunk_size=6", "--workers", "1", "--quiet"]) == 0
    rows, hdr = read_rows(out)
    assert hdr["EPOCHS"] == "all" and hdr["INKIND"] == "stamps"
    ref = measure_records(load_measure_config(meds["config"]), recs)
    read_dropped = np.array([r.epoch_flags.any() for r in recs])
    assert read_dropped.any()       # an epoch the MEDS reader left out is not in the stamps
    for name in rows.dtype.names:
        a, b = rows[name], ref[name]
        if name == "message":
            continue
        if name == "epochs_used":       # every stamp of the file; cutouts 1.. of the MEDS
            assert set(a.tolist()) == {b"all"} and set(b.tolist()) == {b"single"}
            continue
        if name == "epoch_flags_or":
            a, b = a[~read_dropped], b[~read_dropped]
        if name == "flags":             # EPOCHS_DROPPED: only what the reader dropped
            a, b = a, b & ~np.where(read_dropped, F.EPOCHS_DROPPED, 0)
        if a.dtype != b.dtype:  # stored as float32 in the catalog (storage layout 2)
            scale = float(np.nanmax(np.abs(b), initial=0.0))
            assert np.allclose(a, b, rtol=1e-6, atol=1e-6 * scale, equal_nan=True), name
            continue
        assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), name
