"""Catalog columns carry FITS units (TUNITn) where the input says its sky unit."""

import io

import numpy as np
from astropy.io import fits

from pqrshear.io.catalog import catalog_bytes
from pqrshear.io.columns import describe_columns, fit_columns


def _units(header):
    rows = np.zeros(2, dtype=[("T", "f8"), ("v", "f8"), ("flux", "f8"), ("s2n", "f8")])
    data = catalog_bytes(rows, header, columns=describe_columns(fit_columns()))
    with fits.open(io.BytesIO(data)) as hdul:
        h = hdul["CATALOG"].header
        return ({h[f"TTYPE{k}"]: h.get(f"TUNIT{k}") for k in range(1, 5)},
                {h[f"TTYPE{k}"]: h.get(f"TCOMM{k}", "") for k in range(1, 5)})


def test_sky_columns_get_the_inputs_unit():
    units, _ = _units({"SKYUNIT": ("arcsec", "unit of the Jacobians' sky coordinates")})
    assert units == {"T": "arcsec2", "v": "arcsec", "flux": "count", "s2n": None}
    units, _ = _units({"SKYUNIT": "pix"})
    assert units["T"] == "pix2" and units["v"] == "pix"


def test_without_a_sky_unit_the_unit_is_named_in_words():
    units, docs = _units({})
    assert units["T"] is None and "sky units of the Jacobian, squared" in docs["T"]
    units, docs = _units({"SKYUNIT": "not-a-unit"})   # not a FITS unit: words, no TUNIT
    assert units["T"] is None and "squared" in docs["T"]


def test_a_meds_catalog_is_in_arcsec(tmp_path):
    from helpers import meds_hdus
    from pqrshear.config import load_measure_config
    from pqrshear.data import measure_file

    meds_hdus(n=2).writeto(tmp_path / "m.fits")
    cfg = load_measure_config(None, ["fit.isample.n_samples=200", "prior.T_mean=null",
                                     "prior.flux_mean=null", "input.epochs=coadd"])
    measure_file(tmp_path / "m.fits", tmp_path / "c.fits", cfg, workers=1, progress=False)
    with fits.open(tmp_path / "c.fits") as hdul:
        h = hdul["CATALOG"].header
        units = {h[f"TTYPE{k}"]: h.get(f"TUNIT{k}") for k in range(1, h["TFIELDS"] + 1)}
        assert h["SKYUNIT"] == "arcsec"
    assert units["T"] == "arcsec2" and units["T_err"] == "arcsec2" and units["u"] == "arcsec"
    assert units["psf_T"] == "arcsec2" and units["g1"] is None
