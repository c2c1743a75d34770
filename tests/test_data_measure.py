"""End to end on real-data inputs: a MEDS file written here by independent code (GalSim
rendering, astropy writing) is measured, and the recovered shear agrees with the input; the
same stamps in the pqrshear stamp format give identical rows; resuming equals one run."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from astropy.io import fits

galsim = pytest.importorskip("galsim")

from helpers import ba_shapes, cutout_hdus, lognormal  # noqa: E402
from pqrshear.data import StampFile, open_stamps, read_terms, shear_report, write_stamps  # noqa: E402
from pqrshear.data.cli import main_measure, main_shear  # noqa: E402
from pqrshear.io import read_catalog as read_rows  # noqa: E402

SHEAR = (0.05, -0.03)
N_PAIRS = 100
S2N = 50.0
BOX, PSF_BOX, NMAX = 24, 25, 2
SCALE = 0.26                      # arcsec per pixel
PSF_SIGMA = math.sqrt(2.0) * SCALE
T_MEAN = 4.0 * SCALE**2           # arcsec^2: the paper's T = 4 px^2
EXP_T_OVER_R50SQ = 2.0912         # exp profile: T = 2.0912 r50^2 (Hogg & Lang)
SHAPE_SIGMA = 0.3


def pair_wcs(rng, k):
    """A different non-trivial local WCS per pair: rotation, skew, scale, half of them flipped."""
    th = rng.uniform(0, 2 * np.pi)
    rot = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    skew = np.array([[1.03, 0.02], [0.02, 0.97]])
    flip = np.diag([1.0, -1.0 if k % 2 else 1.0])
    m = SCALE * rng.uniform(0.97, 1.03) * rot @ skew @ flip
    return galsim.JacobianWCS(m[0, 0], m[0, 1], m[1, 0], m[1, 1])


def write_meds(path, rng, n_pairs=N_PAIRS, shear=SHEAR):
    """Sheared exp galaxies in ring pairs with a Gaussian PSF, as a MEDS file (astropy only)."""
    n = 2 * n_pairs
    psf = galsim.Gaussian(sigma=PSF_SIGMA)
    mean = galsim.Convolve(galsim.Exponential(
        half_light_radius=math.sqrt(T_MEAN / EXP_T_OVER_R50SQ), flux=100.0), psf)
    mean_im = mean.drawImage(nx=BOX, ny=BOX, wcs=galsim.JacobianWCS(SCALE, 0, 0, SCALE)).array
    noise = math.sqrt(np.sum(mean_im.astype(float) ** 2)) / S2N
    g0 = ba_shapes(rng, n_pairs)
    T = lognormal(rng, T_MEAN, 0.3 * T_MEAN, n)
    flux = lognormal(rng, 100.0, 30.0, n)
    cols = {k: np.zeros((n, NMAX)) for k in ("cutout_row", "cutout_col", "dudrow", "dudcol",
                                            "dvdrow", "dvdcol", "orig_row", "orig_col",
                                            "psf_cutout_row", "psf_cutout_col")}
    icols = {k: np.full((n, NMAX), -9999, dtype=np.int64)
             for k in ("start_row", "psf_start_row", "file_id", "orig_start_row",
                       "orig_start_col")}
    images, weights, segs, psfs = [], [], [], []
    for i in range(n):
        k, member = divmod(i, 2)
        if member == 0:
            wcs = pair_wcs(rng, k)
        g = g0[k] * (1 if member == 0 else -1)      # the pair's second member: rotated 90 deg
        gal = galsim.Exponential(half_light_radius=math.sqrt(T[i] / EXP_T_OVER_R50SQ),
                                 flux=flux[i]).shear(g1=g[0], g2=g[1])
        gal = gal.shear(g1=shear[0], g2=shear[1]).shift(*rng.normal(0, 0.1 * SCALE, 2))
        dx, dy = rng.uniform(-0.5, 0.5, 2)
        im = galsim.Convolve(gal, psf).drawImage(nx=BOX, ny=BOX, wcs=wcs, offset=(dx, dy))
        images.append(im.array + rng.normal(0, noise, (BOX, BOX)))
        weights.append(np.full((BOX, BOX), 1 / noise**2))
        segs.append(np.full((BOX, BOX), i + 1))
        psfs.append(psf.drawImage(nx=PSF_BOX, ny=PSF_BOX, wcs=wcs).array)
        cols["cutout_row"][i, 0] = (BOX - 1) / 2 + dy
        cols["cutout_col"][i, 0] = (BOX - 1) / 2 + dx
        cols["dudcol"][i, 0], cols["dudrow"][i, 0] = wcs.dudx, wcs.dudy
        cols["dvdcol"][i, 0], cols["dvdrow"][i, 0] = wcs.dvdx, wcs.dvdy
        cols["psf_cutout_row"][i, 0] = cols["psf_cutout_col"][i, 0] = (PSF_BOX - 1) / 2
        icols["start_row"][i, 0] = i * BOX * BOX
        icols["psf_start_row"][i, 0] = i * PSF_BOX * PSF_BOX
        icols["file_id"][i, 0] = 0
    table = [fits.Column("id", "K", array=1000 + np.arange(n)),
             fits.Column("number", "J", array=np.arange(1, n + 1)),
             fits.Column("ncutout", "J", array=np.ones(n)),
             fits.Column("box_size", "J", array=np.full(n, BOX)),
             fits.Column("psf_box_size", "J", array=np.full(n, PSF_BOX)),
             fits.Column("pair", "K", array=np.arange(n) // 2)]
    table += [fits.Column(k, f"{NMAX}D", array=v) for k, v in cols.items()]
    table += [fits.Column(k, f"{NMAX}K", array=v) for k, v in icols.items()]
    info = np.zeros(1, dtype=[("image_path", "S20"), ("scale", "f8")])
    info["image_path"] = b"coadd.fits"
    hdus = fits.HDUList([
        fits.PrimaryHDU(),
        fits.BinTableHDU.from_columns(table, name="object_data"),
        fits.BinTableHDU(info, name="image_info"),
        fits.BinTableHDU(np.zeros(1, dtype=[("medsconf", "S8")]), name="metadata"),
        *cutout_hdus(images, weights, segs, psfs),
    ])
    hdus.writeto(path)
    return noise


# GalSim shears a round profile into its intrinsic shape, keeping the area: the sizes drawn
# are determinant sizes, independent of the shape (prior.size: det; fit-prior finds it,
# test_fit_prior_finds_the_populations_size_variable)
PRIOR_YAML = f"""
prior:
  size: det
  cen_sigma: {0.1 * SCALE}
  T_mean: {T_MEAN}
  T_sd: {0.3 * T_MEAN}
  flux_mean: 100.0
  flux_sd: 30.0
  shape_sigma: {SHAPE_SIGMA}
run:
  chunk_size: 50
"""


@pytest.fixture(scope="module")
def measured(tmp_path_factory):
    d = tmp_path_factory.mktemp("meds")
    meds = d / "sim.meds.fits"
    write_meds(meds, np.random.default_rng(2024))
    cfg = d / "config.yaml"
    cfg.write_text(PRIOR_YAML)
    out = d / "sim.cat.fits"
    rc = main_measure([str(meds), "--out", str(out), "--config", str(cfg), "--workers", "2",
                       "--no-progress", "--quiet"])
    assert rc == 0
    return {"dir": d, "meds": meds, "config": cfg, "catalog": out}


def test_meds_end_to_end_recovers_shear(measured, capsys):
    rows, hdr = read_rows(measured["catalog"])
    assert len(rows) == 2 * N_PAIRS
    assert np.array_equal(rows["id"], 1000 + np.arange(2 * N_PAIRS))
    assert np.array_equal(rows["index"], np.arange(2 * N_PAIRS))
    assert np.count_nonzero(rows["flags"]) <= 6, rows["message"][rows["flags"] != 0]
    assert hdr["INKIND"] == "meds" and hdr["EXPCEN"] == 5 and hdr["SHSIGMA"] == SHAPE_SIGMA
    assert np.all(rows["expand"] == 0.0)
    assert "pair" in rows.dtype.names and "number" in rows.dtype.names  # carried columns
    # S/N about 50; sizes in arcsec^2 (the Jacobian's units)
    assert 40 < np.median(rows["s2n"]) < 60
    # the effective samples behind P, Q, R (weights times the shape prior): positive and
    # at most the samples drawn where there are samples, NaN where there are none
    got = rows["n_samples"] > 0
    assert np.all((rows["ess_shape"][got] > 0) & (rows["ess_shape"][got] <= rows["n_samples"][got]))
    assert np.all(np.isnan(rows["ess_shape"][~got]))
    assert 0.6 * T_MEAN < np.median(rows["T"]) < 1.4 * T_MEAN
    out = measured["dir"] / "shear.json"
    rc = main_shear([str(measured["catalog"]), "--pair-col", "pair", "--out", str(out),
                     "--jackknife", "50"])
    assert rc == 0
    res = json.loads(out.read_text())
    est = res["estimates"]["iterate"]
    assert est["converged"] and est["within_tested"]
    g, err = np.array(est["shear"]), np.array(est["err"])
    print("recovered", g, "+-", err, "input", SHEAR, "formal", est["err_formal"])
    assert np.all(np.abs(g - SHEAR) < 3 * err), (g, err)
    assert np.all(err < 0.01)
    # a negative control: the measured shear is far from zero and from the swapped sign
    assert np.all(np.abs(g) > 3 * err)
    # the estimate expanded about zero agrees with the iterated one to its expected bias
    zero = np.array(res["estimates"]["zero"]["shear"])
    assert np.all(np.abs(zero - g) < 3e-3)


def test_fit_prior_finds_the_populations_size_variable(tmp_path):
    """A deep field of write_meds's population (zero shear, no noise): fit-prior finds the
    determinant size independent of the shape, and the prior the test measures with."""
    from pqrshear.data import fit_prior_catalogs
    from pqrshear.io import write_catalog

    rng = np.random.default_rng(9)
    n = 4000
    g0 = ba_shapes(rng, n // 2)
    g0 = np.concatenate([g0, -g0])
    T = lognormal(rng, T_MEAN, 0.3 * T_MEAN, n)
    G = np.sum(g0 * g0, axis=1)
    rows = np.zeros(n, dtype=[("flags", "i4"), ("g1", "f8"), ("g2", "f8"), ("T", "f8"),
                              ("flux", "f8")])
    rows["g1"], rows["g2"] = g0[:, 0], g0[:, 1]
    rows["T"] = T * (1 + G) / (1 - G)  # the trace of the sheared round profile
    rows["flux"] = lognormal(rng, 100.0, 30.0, n)
    write_catalog(tmp_path / "deep.fits", rows)
    fit = fit_prior_catalogs([tmp_path / "deep.fits"])
    assert fit.size == "det"
    assert fit.T_mean == pytest.approx(T_MEAN, abs=4 * fit.T_err[0])


def test_stamp_format_round_trip_gives_identical_rows(measured, tmp_path):
    n = 40
    with open_stamps(measured["meds"]) as src:
        recs = src.records(0, n)
        pair = src.extra_columns()["pair"][:n]
    assert all(r.ok for r in recs)
    stamps = tmp_path / "stamps.fits"
    write_stamps(stamps, [r.obs for r in recs], ids=[r.id for r in recs],
                 columns={"pair": pair})
    with StampFile(stamps) as sf:
        for r in recs[:3]:
            back = sf.get_observation(r.index)
            assert np.array_equal(back.image, r.obs.image)
            assert np.array_equal(back.weight, r.obs.weight)
            assert back.jacobian == r.obs.jacobian
            assert np.array_equal(back.psf.image, r.obs.psf.image)
            assert back.psf.jacobian == r.obs.psf.jacobian
    out = tmp_path / "stamps.cat.fits"
    # chunks of 10, interrupted after two chunks, then resumed: must equal one run of the MEDS
    args = [str(stamps), "--out", str(out), "--config", str(measured["config"]),
            "--set", "run.chunk_size=10", "--workers", "1", "--quiet"]
    assert main_measure(args + ["--max-chunks", "2"]) == 0
    assert not out.exists()
    assert len(list((tmp_path / "stamps.cat.fits.parts").glob("chunk-*.fits"))) == 2
    assert main_measure(args) == 0
    assert not (tmp_path / "stamps.cat.fits.parts").exists()
    mine, hdr = read_rows(out)
    ref, _ = read_rows(measured["catalog"])
    assert hdr["INKIND"] == "stamps"
    for name in mine.dtype.names:
        a, b = mine[name], ref[name][:n]
        if a.dtype.kind == "f":
            assert np.array_equal(a, b, equal_nan=True), name
        else:
            assert np.array_equal(a, b), name
    # running again is a no-op; the report says so
    assert main_measure(args) == 0


def test_catalogs_combine_exactly(measured, tmp_path):
    rows, hdr = read_rows(measured["catalog"])
    with fits.open(measured["catalog"]) as h:
        expand = np.asarray(h["EXPAND"].data)
    from pqrshear.io import write_catalog

    half = len(rows) // 2
    a, b = tmp_path / "a.fits", tmp_path / "b.fits"
    write_catalog(a, rows[:half], hdr, {"EXPAND": expand})
    write_catalog(b, rows[half:], hdr, {"EXPAND": expand})
    whole = shear_report(read_terms([measured["catalog"]]))
    split = shear_report(read_terms([a, b]))
    for m in ("iterate", "center", "zero"):
        np.testing.assert_allclose(split["estimates"][m]["shear"],
                                   whole["estimates"][m]["shear"], rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(split["estimates"][m]["cov_formal"],
                                   whole["estimates"][m]["cov_formal"], rtol=1e-12)
    assert split["n_rows"] == [half, len(rows) - half]


def test_a_prior_far_from_the_fitted_sizes_is_reported():
    from pqrshear.config import load_measure_config
    from pqrshear.data.runner import prior_warnings

    rows = np.zeros(50, dtype=[("n_samples", "i8"), ("T", "f8"), ("flux", "f8")])
    rows["n_samples"] = 1000
    rows["T"] = np.linspace(0.2, 0.4, 50)       # arcsec^2, while the default prior is 4
    rows["flux"] = 100.0
    warn = prior_warnings(load_measure_config(), rows)
    assert len(warn) == 1 and "prior.T_mean = 4" in warn[0] and "fit-prior" in warn[0]
    rows["T"] = np.linspace(3.0, 5.0, 50)
    assert prior_warnings(load_measure_config(), rows) == []
