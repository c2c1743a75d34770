"""Readers of MEDS and stamp files: the layout they map, and every malformed input reported by
name (file-level problems as InputFileError naming file, HDU and column; object-level ones as
flags and messages naming the object, without stopping the others)."""

from __future__ import annotations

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
