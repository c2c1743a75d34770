"""Readers of MEDS and stamp files: the layout they map, and every malformed input reported by
name (file-level problems as InputFileError naming file, HDU and column; object-level ones as
flags and messages naming the object, without stopping the others)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from astropy.io import fits

from helpers import BOX, JAC, NMAX, PBOX, blob, meds_hdus, obj_pixels, write
from pqrshear import Jacobian, Observation
from pqrshear import flags as F
from pqrshear.data import MEDSFile, StampFile, open_stamps, write_stamps
from pqrshear.data.sources import input_kind
from pqrshear.errors import InputFileError, ObservationError, OutputFileError


# ----------------------------------------------------------------------------- good files
def test_meds_maps_columns_to_observations(tmp_path):
    path = write(meds_hdus(), tmp_path / "m.fits")
    assert input_kind(path) == "meds"
    with open_stamps(path) as m:
        assert isinstance(m, MEDSFile) and m.n_objects == 4 and m.nmax == NMAX
        assert list(m.ids) == [100, 101, 102, 103]
        obs = m.get_observation(2)
        assert obs.shape == (BOX, BOX) and obs.psf.shape == (PBOX, PBOX)
        j = obs.jacobian
        assert (j.row0, j.col0) == ((BOX - 1) / 2, (BOX - 1) / 2 - 0.2)
        assert (j.dudrow, j.dudcol, j.dvdrow, j.dvdcol) == tuple(JAC[k] for k in (
            "dudrow", "dudcol", "dvdrow", "dvdcol"))
        assert obs.psf.jacobian.row0 == (PBOX - 1) / 2
        assert obs.psf.jacobian.dudcol == j.dudcol
        assert obs.image.dtype == np.float64 and obs.image.dtype.isnative
        assert obs.meta == {"id": 102, "index": 2, "cutout": 0}
        # multi-epoch: every cutout, with its own Jacobian and PSF
        cuts = m.get_cutouts(1)
        assert len(cuts) == 2
        assert cuts[1].jacobian.dudcol == pytest.approx(1.1 * JAC["dudcol"])
        assert cuts[1].jacobian.row0 == pytest.approx((BOX - 1) / 2 + 0.3)
        assert not np.array_equal(cuts[0].image, cuts[1].image)
        extra = m.extra_columns()
        assert extra.dtype.names == ("number", "ra")


def test_meds_scalar_columns_and_rectangular_psf(tmp_path):
    path = write(meds_hdus(n=3, scalar_columns=True, rect_psf=True, ncutout=[1, 1, 1]),
                 tmp_path / "m.fits")
    with MEDSFile(path) as m:
        assert m.nmax == 1
        obs = m.get_observation(1)
        assert obs.psf.shape == (PBOX, PBOX + 2)
        assert obs.psf.jacobian.col0 == (PBOX + 1) / 2
        rec = m.read(0, cutout=1)
        assert rec.flags == F.BAD_INPUT and "cutout 1 requested" in rec.message


def test_meds_masks_neighbours_from_seg(tmp_path):
    hdus = meds_hdus()
    seg = obj_pixels(hdus, "seg_cutouts", 1).reshape(BOX, BOX)
    seg[:4, :] = 7                         # another object's pixels
    seg[-2:, :] = 0                        # sky
    path = write(hdus, tmp_path / "m.fits")
    with MEDSFile(path) as m:
        w = m.get_observation(1).weight
        assert np.all(w[:4] == 0) and np.all(w[4:] == 100)
    with MEDSFile(path, mask_neighbours=False) as m:
        assert np.all(m.get_observation(1).weight == 100)


def test_nonfinite_pixels_with_zero_weight_are_masked_not_fatal(tmp_path):
    hdus = meds_hdus()
    obj_pixels(hdus, "image_cutouts", 0)[5] = np.nan
    obj_pixels(hdus, "weight_cutouts", 0)[5] = 0.0
    with MEDSFile(write(hdus, tmp_path / "m.fits")) as m:
        rec = m.read(0)
        assert rec.ok and rec.obs.image.ravel()[5] == 0.0


# ------------------------------------------------------------------ malformed: file level
def test_missing_and_unreadable_files(tmp_path):
    with pytest.raises(InputFileError, match="no such file"):
        open_stamps(tmp_path / "nope.fits")
    junk = tmp_path / "junk.fits"
    junk.write_text("not a FITS file\n" * 100)
    with pytest.raises(InputFileError, match="junk.fits.*not a readable FITS"):
        open_stamps(junk)
    other = tmp_path / "other.fits"
    fits.HDUList([fits.PrimaryHDU(), fits.ImageHDU(np.zeros(3), name="FOO")]).writeto(other)
    with pytest.raises(InputFileError, match="neither a MEDS file.*FOO"):
        open_stamps(other)


@pytest.mark.parametrize("hdu", ["object_data", "image_cutouts", "weight_cutouts", "psf"])
def test_meds_missing_hdu_is_named(tmp_path, hdu):
    hdus = meds_hdus()
    del hdus[hdu]
    path = write(hdus, tmp_path / "m.fits")
    with pytest.raises(InputFileError, match=f"m.fits: MEDS file has no '{hdu}' HDU") as e:
        MEDSFile(path)
    assert isinstance(e.value, OSError) and e.value.value == hdu


@pytest.mark.parametrize("col", ["dudrow", "start_row", "cutout_col", "psf_start_row",
                                 "psf_box_size", "box_size"])
def test_meds_missing_column_is_named(tmp_path, col):
    hdus = meds_hdus()
    od = hdus["object_data"]
    keep = [c for c in od.columns if c.name != col]
    hdus["object_data"] = fits.BinTableHDU.from_columns(keep, name="object_data")
    with pytest.raises(InputFileError, match=f"'object_data' lacks column.*{col}"):
        MEDSFile(write(hdus, tmp_path / "m.fits"))


@pytest.mark.parametrize("hdu", ["weight_cutouts", "seg_cutouts"])
def test_meds_cutout_hdus_of_different_lengths(tmp_path, hdu):
    hdus = meds_hdus()
    hdus[hdu] = fits.ImageHDU(hdus[hdu].data[:-10], name=hdu)
    with pytest.raises(InputFileError, match=f"'{hdu}' has .* pixels but 'image_cutouts'"):
        MEDSFile(write(hdus, tmp_path / "m.fits"))


def test_meds_table_where_image_expected(tmp_path):
    hdus = meds_hdus()
    hdus["psf"] = fits.BinTableHDU(np.zeros(3, dtype=[("a", "f8")]), name="psf")
    with pytest.raises(InputFileError, match="HDU 'psf' must be an image"):
        MEDSFile(write(hdus, tmp_path / "m.fits"))


# ---------------------------------------------------------------- malformed: object level
def _corrupt(hdus, case):
    od = hdus["object_data"].data
    if case == "nan_pixel":
        obj_pixels(hdus, "image_cutouts", 1)[20] = np.inf
    elif case == "nan_weight":
        obj_pixels(hdus, "weight_cutouts", 1)[3] = np.nan
    elif case == "zero_weight":
        obj_pixels(hdus, "weight_cutouts", 1)[:] = 0.0
    elif case == "negative_weight":
        obj_pixels(hdus, "weight_cutouts", 1)[7] = -1.0
    elif case == "beyond_end":
        od["start_row"][1, 0] = hdus["image_cutouts"].data.size - 10
    elif case == "no_cutouts":
        od["ncutout"][1] = 0
    elif case == "zero_box":
        od["box_size"][1] = 0
    elif case == "singular_jacobian":
        for c in ("dudrow", "dudcol", "dvdrow", "dvdcol"):
            od[c][1, 0] = 0.0
    elif case == "nan_jacobian":
        od["dvdrow"][1, 0] = np.nan
    elif case == "nan_psf":
        obj_pixels(hdus, "psf", 1, size=PBOX * PBOX)[4] = np.nan
    elif case == "zero_psf":
        obj_pixels(hdus, "psf", 1, size=PBOX * PBOX)[:] = 0.0
    elif case == "psf_beyond_end":
        od["psf_start_row"][1, 0] = hdus["psf"].data.size
    elif case == "no_psf":
        od["psf_start_row"][1, 0] = -9999


OBJECT_CASES = {
    "nan_pixel": (F.BAD_INPUT, "image has 1 non-finite pixel"),
    "nan_weight": (F.BAD_INPUT, "weight has 1 non-finite pixel"),
    "zero_weight": (F.BAD_INPUT, "weight is zero everywhere"),
    "negative_weight": (F.BAD_INPUT, "weight is negative"),
    "beyond_end": (F.BAD_INPUT, "lie outside the .* pixels of its HDU"),
    "no_cutouts": (F.BAD_INPUT, "has no cutouts"),
    "zero_box": (F.BAD_INPUT, "size .* is not positive"),
    "singular_jacobian": (F.BAD_INPUT, "jacobian: .*determinant"),
    "nan_jacobian": (F.BAD_INPUT, "jacobian: .*dvdrow must be finite"),
    "nan_psf": (F.BAD_INPUT, "psf image has 1 non-finite"),
    "zero_psf": (F.BAD_INPUT, "psf image has no positive flux"),
    "psf_beyond_end": (F.BAD_INPUT, "PSF in 'psf' rows .* outside"),
    "no_psf": (F.NO_PSF, "has no PSF"),
}


@pytest.mark.parametrize("case", sorted(OBJECT_CASES))
def test_meds_bad_object_is_flagged_by_name(tmp_path, case):
    hdus = meds_hdus()
    _corrupt(hdus, case)
    flag, pattern = OBJECT_CASES[case]
    with MEDSFile(write(hdus, tmp_path / "m.fits")) as m:
        recs = m.records(0, m.n_objects)
        bad = recs[1]
        assert bad.obs is None and bad.flags == flag
        assert bad.message.startswith("m.fits: object 1 (id 101)")
        import re
        assert re.search(pattern, bad.message), bad.message
        assert all(r.ok and r.flags == 0 and r.message == "" for i, r in enumerate(recs)
                   if i != 1)
        with pytest.raises(InputFileError, match="object 1 \\(id 101\\)"):
            m.get_observation(1)


# ------------------------------------------------------------------------- stamp format
def _observations(n=3, shared=False):
    out = []
    for i in range(n):
        psf_im = blob((PBOX, PBOX), 5, 5, 1.3 + (0 if shared else 0.1 * i), 1.0)
        jac = Jacobian(7.3 + 0.1 * i, 7.6, dvdrow=0.26, dvdcol=0.01, dudrow=-0.02, dudcol=0.27)
        psf = Observation(psf_im, jacobian=jac.with_origin(5.0, 5.0))
        im = blob((BOX, BOX), 7.3, 7.6, 2.0) + 0.01 * i
        out.append(Observation(im, np.full(im.shape, 50.0 + i), jac, psf=psf,
                               meta={"id": 10 + i}))
    return out


@pytest.mark.parametrize("shared", [False, True])
def test_stamp_round_trip(tmp_path, shared):
    obs = _observations(shared=shared)
    path = tmp_path / "s.fits"
    write_stamps(path, obs, columns={"z": [0.1, 0.2, 0.3]})
    with fits.open(path) as h:
        assert h[0].header["PQRSTAMP"] == 1
        assert h["PSF"].data.shape[0] == (1 if shared else 3)
        assert h["IMAGE"].data.dtype.kind == "f" and h["IMAGE"].data.dtype.itemsize == 8
    assert input_kind(path) == "stamps"
    with open_stamps(path) as s:
        assert isinstance(s, StampFile) and s.shared_psf == shared
        assert list(s.ids) == [10, 11, 12]
        for i, o in enumerate(obs):
            b = s.get_observation(i)
            assert np.array_equal(b.image, o.image) and np.array_equal(b.weight, o.weight)
            assert b.jacobian == o.jacobian and b.psf.jacobian == o.psf.jacobian
            assert np.array_equal(b.psf.image, o.psf.image)
        assert s.extra_columns()["z"].tolist() == [0.1, 0.2, 0.3]
    with pytest.raises(OutputFileError):
        write_stamps(path, obs)


def test_write_stamps_refuses_bad_input(tmp_path):
    obs = _observations()
    with pytest.raises(ObservationError, match="at least one"):
        write_stamps(tmp_path / "a.fits", [])
    with pytest.raises(ObservationError, match="observation 1 is not an Observation with a PSF"):
        write_stamps(tmp_path / "a.fits", [obs[0], Observation(np.ones((BOX, BOX)))])
    small = Observation(np.ones((8, 8)), psf=obs[0].psf)
    with pytest.raises(ObservationError, match="observation 1: stamp .* differ"):
        write_stamps(tmp_path / "a.fits", [obs[0], small])
    with pytest.raises(ObservationError, match="reserved"):
        write_stamps(tmp_path / "a.fits", obs, columns={"row0": [1, 2, 3]})


def _stamp_hdus(tmp_path):
    path = tmp_path / "good.fits"
    write_stamps(path, _observations())
    return fits.open(path)


@pytest.mark.parametrize("hdu", ["IMAGE", "WEIGHT", "PSF", "OBJECTS"])
def test_stamps_missing_hdu_is_named(tmp_path, hdu):
    hdus = _stamp_hdus(tmp_path)
    del hdus[hdu]
    hdus.writeto(tmp_path / "s.fits")
    with pytest.raises(InputFileError, match=f"s.fits: stamp file has no '{hdu}' HDU"):
        StampFile(tmp_path / "s.fits")


def _mutated(tmp_path, fn):
    hdus = _stamp_hdus(tmp_path)
    fn(hdus)
    hdus.writeto(tmp_path / "s.fits")
    return tmp_path / "s.fits"


STAMP_FILE_CASES = {
    "weight_shape": (lambda h: h.__setitem__("WEIGHT", fits.ImageHDU(
        h["WEIGHT"].data[:, :-1], name="WEIGHT")), "'WEIGHT' has shape .* but 'IMAGE'"),
    "psf_count": (lambda h: h.__setitem__("PSF", fits.ImageHDU(np.concatenate(
        [h["PSF"].data] * 2)[:2], name="PSF")), "'PSF' holds 2 PSF images for 3 stamps"),
    "rows": (lambda h: h.__setitem__("OBJECTS", fits.BinTableHDU(
        h["OBJECTS"].data[:2], name="OBJECTS")), "'OBJECTS' has 2 rows for 3 stamps"),
    "column": (lambda h: h.__setitem__("OBJECTS", fits.BinTableHDU.from_columns(
        [c for c in h["OBJECTS"].columns if c.name != "dudcol"], name="OBJECTS")),
        "'OBJECTS' lacks column.*dudcol"),
    "version": (lambda h: h[0].header.__setitem__("PQRSTAMP", 7), "PQRSTAMP = 7"),
    "ndim": (lambda h: h.__setitem__("IMAGE", fits.ImageHDU(
        h["IMAGE"].data[None], name="IMAGE")), "'IMAGE' must be 2-D or 3-D"),
    "table_for_image": (lambda h: h.__setitem__("PSF", fits.BinTableHDU(
        np.zeros(2, dtype=[("a", "f8")]), name="PSF")), "'PSF' must be a non-empty image"),
}


@pytest.mark.parametrize("case", sorted(STAMP_FILE_CASES))
def test_stamps_inconsistent_file_is_named(tmp_path, case):
    fn, pattern = STAMP_FILE_CASES[case]
    path = _mutated(tmp_path, fn)
    with pytest.raises(InputFileError, match=pattern):
        StampFile(path)


@pytest.mark.parametrize("case,pattern", [
    ("nan", "object 1 \\(id 11\\): image has 1 non-finite pixel"),
    ("zero_weight", "object 1 \\(id 11\\): weight is zero everywhere"),
    ("jacobian", "object 1 \\(id 11\\): jacobian: .*determinant"),
])
def test_stamps_bad_object_is_flagged_by_name(tmp_path, case, pattern):
    def fn(h):
        if case == "nan":
            h["IMAGE"].data[1, 3, 3] = np.nan
        elif case == "zero_weight":
            h["WEIGHT"].data[1] = 0.0
        else:
            for c in ("dvdrow", "dvdcol", "dudrow", "dudcol"):
                h["OBJECTS"].data[c][1] = 0.0

    with StampFile(_mutated(tmp_path, fn)) as s:
        recs = s.records(0, 3)
    assert recs[0].ok and recs[2].ok and recs[1].flags == F.BAD_INPUT
    import re
    assert re.search(pattern, recs[1].message), recs[1].message


def test_single_2d_stamp_and_one_psf(tmp_path):
    o = _observations(1)[0]
    path = tmp_path / "one.fits"
    write_stamps(path, [o])
    with fits.open(path) as h:
        hdus = fits.HDUList([h[0].copy(), fits.ImageHDU(h["IMAGE"].data[0], name="IMAGE"),
                             fits.ImageHDU(h["WEIGHT"].data[0], name="WEIGHT"),
                             fits.ImageHDU(h["PSF"].data[0], name="PSF"),
                             h["OBJECTS"].copy()])
        hdus.writeto(tmp_path / "two_d.fits")
    with StampFile(tmp_path / "two_d.fits") as s:
        b = s.get_observation(0)
        assert np.array_equal(b.image, o.image) and b.psf.jacobian == o.psf.jacobian


def test_carried_columns_are_renamed_on_a_clash():
    from pqrshear.data.measure import attach_columns, rows_dtype

    rows = np.zeros(2, dtype=rows_dtype())
    rows["flags"] = [0, 8]
    extra = np.zeros(2, dtype=[("flags", "i2"), ("z", "f4"), ("in_flags", "f8")])
    extra["flags"], extra["z"] = [3, 4], [0.5, 0.7]
    out = attach_columns(rows, extra)
    assert out["flags"].tolist() == [0, 8] and out["z"].tolist() == pytest.approx([0.5, 0.7])
    assert out["in_flags"].tolist() == [3, 4] and "in_in_flags" in out.dtype.names
    assert attach_columns(rows, None) is rows


# ------------------------------------------------------------- MEDS: seg numbers, PSF sizes
def _without_columns(hdus, *names):
    od = hdus["object_data"]
    keep = [c for c in od.columns if c.name not in names]
    hdus["object_data"] = fits.BinTableHDU.from_columns(keep, name="object_data")
    return hdus


def test_meds_without_number_column_masks_by_row_index(tmp_path):
    hdus = meds_hdus()
    seg = obj_pixels(hdus, "seg_cutouts", 1).reshape(BOX, BOX)
    assert np.all(seg == 2)                # meds convention: number = row index + 1
    seg[:4, :] = 7                         # a neighbour's pixels
    seg[-2:, :] = 0                        # sky
    path = write(_without_columns(hdus, "number"), tmp_path / "m.fits")
    with MEDSFile(path) as m:
        w = m.get_observation(1).weight
        assert np.all(w[:4] == 0) and np.all(w[4:] == 100)
        assert np.all(m.get_observation(2).weight == 100)   # its own seg value is kept
    with MEDSFile(path, mask_neighbours=False) as m:
        assert np.all(m.get_observation(1).weight == 100)


def _psf_cube(hdus):
    """The 'psf' HDU as a cube (n, PBOX, PBOX): the stored PSF shape is explicit."""
    hdus["psf"] = fits.ImageHDU(hdus["psf"].data.reshape(-1, PBOX, PBOX), name="psf")


@pytest.mark.parametrize("case,pattern", [
    ("larger", "declared PSF size 13 x 13 \\(psf_box_size\\) = 169 pixels, but 121 pixels are "
               "stored from psf_start_row 242 to the next PSF at row 363"),
    ("smaller", "declared PSF size 9 x 9 \\(psf_box_size\\) = 81 pixels, but 121 pixels are "
                "stored from psf_start_row 242"),
    ("cube", "declared PSF size 9 x 9 \\(psf_box_size\\), but the 'psf' HDU stores PSFs of "
             "11 x 11"),
    ("rect", "declared PSF size 11 x 11 \\(psf_row_size x psf_col_size\\) = 121 pixels, but "
             "143 pixels are stored"),
])
def test_meds_declared_psf_size_not_stored_is_flagged(tmp_path, case, pattern):
    import re

    hdus = meds_hdus(rect_psf=case == "rect")
    od = hdus["object_data"].data
    if case == "rect":
        od["psf_col_size"][1] = PBOX       # stored: PBOX x (PBOX + 2)
    else:
        od["psf_box_size"][1] = {"larger": 13, "smaller": 9, "cube": 9}[case]
    if case == "cube":
        _psf_cube(hdus)
    with MEDSFile(write(hdus, tmp_path / "m.fits")) as m:
        recs = m.records(0, m.n_objects)
    bad = recs[1]
    assert bad.obs is None and bad.flags == F.BAD_INPUT
    assert bad.message.startswith("m.fits: object 1 (id 101): cutout 0: declared PSF size")
    assert re.search(pattern, bad.message), bad.message
    assert all(r.ok and r.flags == 0 for i, r in enumerate(recs) if i != 1)


def test_meds_psf_layouts_that_are_well_formed_are_not_flagged(tmp_path):
    hdus = meds_hdus()
    _psf_cube(hdus)                        # PSFs as a cube of their own shape
    with MEDSFile(write(hdus, tmp_path / "cube.fits")) as m:
        assert all(r.ok for r in m.records(0, m.n_objects))
        assert m.get_observation(2).psf.shape == (PBOX, PBOX)
    # PSFs stored where their cutouts start (the layout of the images): gaps are fine
    hdus = meds_hdus()
    od = hdus["object_data"].data
    psf = np.zeros(hdus["image_cutouts"].data.size, "f4")
    for i in range(len(od)):
        for k in range(od["ncutout"][i]):
            old, new = od["psf_start_row"][i, k], od["start_row"][i, k]
            psf[new:new + PBOX * PBOX] = hdus["psf"].data[old:old + PBOX * PBOX]
            od["psf_start_row"][i, k] = new
    hdus["psf"] = fits.ImageHDU(psf, name="psf")
    ref = MEDSFile(write(meds_hdus(), tmp_path / "packed.fits"))
    with MEDSFile(write(hdus, tmp_path / "aligned.fits")) as m, ref:
        assert all(r.ok for r in m.records(0, m.n_objects))
        assert np.array_equal(m.get_observation(1).psf.image, ref.get_observation(1).psf.image)


# ------------------------------------------------------------------ MEDS: PSF from a file
PSF_COLS = ("psf_start_row", "psf_box_size", "psf_cutout_row", "psf_cutout_col")


def _psf_file(path, image=None, name="PSF"):
    image = blob((PBOX + 2, PBOX), PBOX / 2, (PBOX - 1) / 2, 1.5, 1.0) if image is None \
        else image
    fits.HDUList([fits.PrimaryHDU(), fits.ImageHDU(image, name=name)]).writeto(path)
    return str(path)


def test_meds_without_psf_hdu_uses_a_psf_file(tmp_path):
    hdus = meds_hdus()
    del hdus["psf"]
    path = write(_without_columns(hdus, *PSF_COLS), tmp_path / "m.fits")
    psf_path = _psf_file(tmp_path / "psf.fits")
    psf_im = fits.getdata(psf_path)
    for src in (MEDSFile(path, psf_file=psf_path), open_stamps(path, psf_file=psf_path)):
        with src as m:
            assert m.psf_file == psf_path and all(r.ok for r in m.records(0, m.n_objects))
            for obs in m.get_cutouts(3):
                assert np.array_equal(obs.psf.image, psf_im)
                pj, j = obs.psf.jacobian, obs.jacobian
                assert (pj.row0, pj.col0) == ((PBOX + 1) / 2, (PBOX - 1) / 2)
                assert (pj.dudrow, pj.dudcol, pj.dvdrow, pj.dvdcol) == (
                    j.dudrow, j.dudcol, j.dvdrow, j.dvdcol)
    # the file replaces a 'psf' HDU when there is one too
    with MEDSFile(write(meds_hdus(), tmp_path / "both.fits"), psf_file=psf_path) as m:
        assert np.array_equal(m.get_observation(0).psf.image, psf_im)


def test_meds_without_any_psf_fails_at_once_saying_what_to_give(tmp_path):
    hdus = meds_hdus()
    del hdus["psf"]
    path = write(hdus, tmp_path / "m.fits")
    with pytest.raises(InputFileError, match="m.fits: MEDS file has no 'psf' HDU .*give a "
                       "PSF image for every object \\(pqrshear measure --psf FILE") as e:
        MEDSFile(path)
    assert e.value.value == "psf"


@pytest.mark.parametrize("case,pattern", [
    ("missing", "nope.fits: no such file"),
    ("table", "p.fits: the PSF file holds no image"),
    ("cube", "p.fits: HDU 'psf' of the PSF file declares shape \\(2, 11, 11\\)"),
    ("nan", "p.fits: HDU 'psf': the PSF image has 1 non-finite pixel"),
    ("zero", "p.fits: HDU 'psf': the PSF image has no positive flux"),
    ("truncated", "p.fits: the file is truncated: HDU 1 \\('psf'\\)"),
])
def test_unusable_psf_file_is_named(tmp_path, case, pattern):
    path = write(meds_hdus(), tmp_path / "m.fits")
    p = tmp_path / "p.fits"
    im = blob((PBOX, PBOX), 5, 5, 1.5, 1.0)
    if case == "table":
        fits.HDUList([fits.PrimaryHDU(), fits.BinTableHDU(np.zeros(2, dtype=[("a", "f8")]))]
                     ).writeto(p)
    elif case == "cube":
        _psf_file(p, np.stack([im, im]))
    elif case == "nan":
        im[3, 3] = np.nan
        _psf_file(p, im)
    elif case == "zero":
        _psf_file(p, 0 * im)
    elif case == "truncated":
        _psf_file(p, im)
        p.write_bytes(p.read_bytes()[:2880 * 2 + 100])
    psf = tmp_path / "nope.fits" if case == "missing" else p
    with pytest.raises(InputFileError, match=pattern):
        MEDSFile(path, psf_file=psf)


def test_psf_file_is_for_meds_only(tmp_path):
    from pqrshear.errors import PqrshearValueError

    path = tmp_path / "s.fits"
    write_stamps(path, _observations())
    with pytest.raises(PqrshearValueError, match="s.fits: a stamp file carries its PSFs"):
        open_stamps(path, psf_file=_psf_file(tmp_path / "p.fits"))
    open_stamps(path, psf_file=None).close()


# ------------------------------------------------------- huge headers, truncated files, ids
def _replace_header(path, hdu, header):
    """Rewrite the header of HDU ``hdu`` in place (same number of blocks), data untouched."""
    with fits.open(path) as h:
        info = h[hdu].fileinfo()
        start, stop = info["hdrLoc"], info["datLoc"]
    raw = bytearray(Path(path).read_bytes())
    block = header.tostring().encode()
    assert len(block) == stop - start
    raw[start:stop] = block
    Path(path).write_bytes(bytes(raw))


def _huge_image_header(name):
    h = fits.Header()
    for key, value in (("XTENSION", "IMAGE"), ("BITPIX", -32), ("NAXIS", 3),
                       ("NAXIS1", 16000), ("NAXIS2", 16000), ("NAXIS3", 3), ("PCOUNT", 0),
                       ("GCOUNT", 1), ("EXTNAME", name)):
        h[key] = value
    return h


def _declare_huge_compressed(path, name):
    with fits.open(path, mode="update", disable_image_compression=True) as raw:
        h = raw[name].header
        h["ZNAXIS"], h["ZNAXIS1"], h["ZNAXIS2"], h["ZTILE1"] = 3, 16000, 16000, 16000
        h.set("ZNAXIS3", 3, after="ZNAXIS2")
        h.set("ZTILE2", 1, after="ZTILE1")
        h.set("ZTILE3", 1, after="ZTILE2")


def _refused_quickly(opener, pattern):
    import time
    import tracemalloc

    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        with pytest.raises(InputFileError, match=pattern):
            opener()
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert time.perf_counter() - t0 < 5.0 and peak < 50e6, peak


@pytest.mark.parametrize("hdu", ["image_cutouts", "weight_cutouts", "seg_cutouts", "psf"])
def test_meds_hdu_declaring_huge_dimensions_is_refused_from_its_header(tmp_path, hdu):
    hdus = meds_hdus()
    hdus[hdu] = fits.CompImageHDU(hdus[hdu].data, name=hdu)
    path = write(hdus, tmp_path / "m.fits")
    _declare_huge_compressed(path, hdu)
    _refused_quickly(lambda: MEDSFile(path), f"m.fits: HDU '{hdu}' declares 3 x 16000 x "
                     "16000 = 768000000 pixels in its header, but the object table addresses "
                     "only")
    # uncompressed, the file is then shorter than its header says: refused as truncated
    path = write(meds_hdus(), tmp_path / "u.fits")
    _replace_header(path, hdu, _huge_image_header(hdu))
    _refused_quickly(lambda: MEDSFile(path), f"u.fits: the file is truncated: HDU \\d+ "
                     f"\\('{hdu}'\\) declares 3072000000 bytes")


def test_meds_compressed_hdus_of_a_sane_size_are_read(tmp_path):
    hdus = meds_hdus()
    ref = MEDSFile(write(meds_hdus(), tmp_path / "ref.fits"))
    for name in ("seg_cutouts", "psf"):
        hdus[name] = fits.CompImageHDU(hdus[name].data, name=name, compression_type="GZIP_1",
                                       quantize_level=0.0)        # lossless
    with MEDSFile(write(hdus, tmp_path / "m.fits")) as m, ref:
        for i in range(m.n_objects):
            a, b = m.get_observation(i), ref.get_observation(i)
            assert np.array_equal(a.weight, b.weight)
            assert np.array_equal(a.psf.image, b.psf.image)


def test_stamp_file_declaring_huge_stamps_is_refused_from_its_header(tmp_path):
    path = tmp_path / "s.fits"
    write_stamps(path, _observations())
    with fits.open(path) as h:
        hdus = fits.HDUList([h[0].copy(), fits.CompImageHDU(h["IMAGE"].data, name="IMAGE"),
                             h["WEIGHT"].copy(), h["PSF"].copy(), h["OBJECTS"].copy()])
        hdus.writeto(tmp_path / "c.fits")
    _declare_huge_compressed(tmp_path / "c.fits", "IMAGE")
    _refused_quickly(lambda: StampFile(tmp_path / "c.fits"), "c.fits: HDU 'IMAGE' declares "
                     "images of 16000 x 16000 pixels in its header; stamps and PSFs may have "
                     "at most 4096")
    _replace_header(path, "WEIGHT", _huge_image_header("WEIGHT"))
    _refused_quickly(lambda: StampFile(path), "s.fits: the file is truncated: HDU 2 "
                     "\\('weight'\\)")


def _cut(path, at):
    out = str(path).replace(".fits", f"-cut{at}.fits")
    Path(out).write_bytes(Path(path).read_bytes()[:at])
    return out


def _data_middle(path, hdu):
    with fits.open(path) as h:
        info = h[hdu].fileinfo()
        return info["datLoc"] + h[hdu].size // 2, info["hdrLoc"] + 100


@pytest.mark.parametrize("hdu", ["object_data", "image_cutouts", "psf"])
def test_truncated_meds_file_is_named(tmp_path, hdu):
    path = write(meds_hdus(), tmp_path / "m.fits")
    in_data, in_header = _data_middle(path, hdu)
    cut = _cut(path, in_data)
    for fn in (MEDSFile, open_stamps, input_kind):
        with pytest.raises(InputFileError, match=f"m-cut{in_data}.fits: the file is "
                           f"truncated: HDU \\d \\('{hdu}'\\) declares \\d+ bytes of data "
                           "from byte \\d+, but the file ends at byte"):
            fn(cut)
    cut = _cut(path, in_header)           # cut inside the header: the HDU is not found
    with pytest.raises(InputFileError, match=f"MEDS file has no '{hdu}' HDU .*looks "
                       "truncated inside a header"):
        MEDSFile(cut)


@pytest.mark.parametrize("hdu", ["IMAGE", "PSF", "OBJECTS"])
def test_truncated_stamp_file_is_named(tmp_path, hdu):
    path = tmp_path / "s.fits"
    write_stamps(path, _observations())
    in_data, in_header = _data_middle(path, hdu)
    with pytest.raises(InputFileError, match=f"s-cut{in_data}.fits: the file is truncated: "
                       f"HDU \\d \\('{hdu.lower()}'\\)"):
        StampFile(_cut(path, in_data))
    with pytest.raises(InputFileError, match=f"stamp file has no '{hdu}' HDU .*looks "
                       "truncated inside a header"):
        StampFile(_cut(path, in_header))


def test_measure_of_a_truncated_file_exits_2_naming_it(tmp_path, capsys):
    from pqrshear.data.cli import main_measure

    path = write(meds_hdus(), tmp_path / "m.fits")
    cut = _cut(path, _data_middle(path, "psf")[0])
    assert main_measure([cut, "--out", str(tmp_path / "c.fits"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "m-cut" in err and "the file is truncated: HDU 5 ('psf')" in err
    assert "Traceback" not in err


@pytest.mark.parametrize("kind", ["meds", "stamps"])
@pytest.mark.parametrize("ids,pattern", [
    (np.array(["obj-a", "obj-b", "obj-c", "obj-d"]), "holds strings \\(first: 'obj-a'\\); "
                                                      "object ids must be integers"),
    (np.array(["17", "18", "19", "20"]), "holds strings \\(first: '17'\\)"),
    (np.array([1.0, 2.5, 3.0, 4.0]), "holds non-integer ids \\(row 1: 2.5\\)"),
])
def test_non_integer_ids_are_refused_by_name(tmp_path, kind, ids, pattern):
    if kind == "meds":
        hdus, table = meds_hdus(), "object_data"
    else:
        write_stamps(tmp_path / "good.fits", _observations(4))
        with fits.open(tmp_path / "good.fits") as h:
            hdus, table = fits.HDUList([x.copy() for x in h]), "OBJECTS"
    cols = [c for c in hdus[table].columns if c.name != "id"]
    fmt = "D" if ids.dtype.kind == "f" else "8A"
    hdus[table] = fits.BinTableHDU.from_columns([fits.Column("id", fmt, array=ids)] + cols,
                                                name=table)
    path = write(hdus, tmp_path / "x.fits")
    with pytest.raises(InputFileError, match=f"x.fits: HDU '{table}' column 'id' {pattern}"):
        open_stamps(path)


def test_integral_float_ids_are_still_accepted(tmp_path):
    hdus = meds_hdus()
    cols = [c for c in hdus["object_data"].columns if c.name != "id"]
    hdus["object_data"] = fits.BinTableHDU.from_columns(
        [fits.Column("id", "D", array=[100.0, 101.0, 102.0, 103.0])] + cols, name="object_data")
    with MEDSFile(write(hdus, tmp_path / "m.fits")) as m:
        assert m.ids.dtype == np.int64 and list(m.ids) == [100, 101, 102, 103]


def test_measure_takes_a_psf_file(tmp_path, capsys):
    from pqrshear.config import load_measure_config
    from pqrshear.data import measure_file
    from pqrshear.data.cli import main_measure
    from pqrshear.io import read_catalog

    fast = ["--set", "fit.isample.n_samples=200", "--set", "prior.T_mean=null",
            "--set", "prior.flux_mean=null", "--no-progress", "--workers", "1"]
    hdus = meds_hdus(n=3)
    del hdus["psf"]
    path = write(_without_columns(hdus, *PSF_COLS), tmp_path / "m.fits")
    psf = _psf_file(tmp_path / "psf.fits")
    out = tmp_path / "c.fits"
    assert main_measure([path, "--out", str(out)] + fast) == 2
    assert "give a PSF image for every object (pqrshear measure --psf FILE" in \
        capsys.readouterr().err
    assert main_measure([path, "--out", str(out), "--psf", psf] + fast) == 0
    rows, hdr = read_catalog(out)
    assert len(rows) == 3 and not rows["flags"].any()
    cfg = load_measure_config(overrides={"input.psf_file": psf, "fit.isample.n_samples": 200,
                                         "prior.T_mean": None, "prior.flux_mean": None})
    assert hdr["CFGHASH"] == cfg.replace({"input.epochs": hdr["EPOCHS"]}).hash()  # resolved
    stamps = tmp_path / "s.fits"
    write_stamps(stamps, _observations())
    from pqrshear.errors import PqrshearValueError
    with pytest.raises(PqrshearValueError, match="a stamp file carries its PSFs"):
        measure_file(stamps, tmp_path / "s.cat.fits", cfg)


def test_meds_object_without_psf_does_not_flag_its_neighbour(tmp_path):
    """An object whose PSF is left out (psf_start_row < 0) leaves a gap of one whole PSF in
    the 'psf' HDU: the object before it is read, not flagged for a PSF size mismatch."""
    hdus = meds_hdus()
    hdus["object_data"].data["psf_start_row"][2, 0] = -1
    with MEDSFile(write(hdus, tmp_path / "gap.fits")) as m:
        recs = m.records(0, m.n_objects)
    assert recs[2].flags == F.NO_PSF
    assert recs[1].ok and recs[1].flags == 0, recs[1].message


def test_epoch_messages_name_each_cutout_once():
    """A reader's message that already names its cutout (``cutout 1: ...`` or ``cutout 1
    has ...``) is not named again; one that does not gets the name."""
    from pqrshear.data.sources import ObjectProblem, read_epochs

    problems = {1: "cutout 1: declared PSF size 21 x 21 (psf_box_size)",
                2: "cutout 2 has no PSF (psf_start_row = -1)", 3: "weight is zero everywhere"}

    def read_one(k):
        if k in problems:
            raise ObjectProblem(problems[k])
        return Observation(np.ones((5, 5)))

    got = read_epochs(read_one, [1, 2, 3, 4], {})
    assert got.message.count("cutout 1") == 1 and got.message.count("cutout 2") == 1
    assert "cutout 3: weight is zero everywhere" in got.message
    assert list(got.epoch_flags) == [F.BAD_INPUT] * 3 + [0]
