"""The measurement seam (pqrshear.methods): one schema for campaign and measure catalogs,
a second method through both commands, and a named error for every unknown choice."""

import os

import numpy as np
import pytest
from astropy.io import fits

from pqrshear.campaign import CampaignDir, run_campaign
from pqrshear.campaign.plan import pair_rng
from pqrshear.campaign.task import id_columns as campaign_id_columns
from pqrshear.campaign.task import sim_spec
from pqrshear.cli import main
from pqrshear.config import config_from_dict, load_measure_config
from pqrshear.data import measure_file, write_stamps
from pqrshear.data.measure import id_columns as measure_id_columns
from pqrshear.errors import ConfigError, PqrshearValueError, UnknownChoiceError
from pqrshear.io import read_catalog
from pqrshear.io.columns import Column
from pqrshear.methods import METHODS, MethodResult, make_method, register_method
from pqrshear.methods.rows import catalog_header
from pqrshear.observation import ObservationList
from pqrshear.sim import simulate_sheared_pairs

#: fit settings both commands use here (a fast sampler, the campaign's PSF fit)
FIT = {"psf_fit": "lm", "psf_ngauss": 1, "isample": {"n_samples": 200}}
PRIOR = {"shape_sigma": 0.3, "cen_sigma": 0.1, "T_mean": 4.0, "T_sd": 1.2,
         "flux_mean": 100.0, "flux_sd": 30.0, "size": "T"}


def _campaign_cfg(**over):
    data = {"seed": 5, "sim": {"n_pairs": 1, "s2n": 50.0}, "fit": dict(FIT), "prior": PRIOR,
            "run": {"pairs_per_task": 1, "n_workers": 1, "progress": False}}
    data.update(over)
    return config_from_dict(data)


def _stamps(cfg, path):
    """The campaign's pair 0, as the campaign draws it, written as a stamp file."""
    pair = simulate_sheared_pairs(sim_spec(cfg), pair_rng(cfg.seed, 1, 0),
                                  [tuple(cfg.sim.shear)])[0]
    write_stamps(path, list(pair.obs))
    with fits.open(path, mode="update") as hdul:  # the campaign's stamps are in pixels
        hdul[0].header["SKYUNIT"] = "pix"
    return path


def _columns(path):
    """The columns as read (names and per-row shapes, whatever the storage layout), the
    on-disk descriptions by name, the header and the rows."""
    rows = read_catalog(path)[0]
    with fits.open(path) as hdul:
        hdu = hdul["CATALOG"] if "CATALOG" in hdul else hdul[1]
        # storage layout 2 names the packing of a symmetric 2x2 in the description
        docs = {c.name: hdu.header.get(f"TCOMM{i + 1}", "").removesuffix(" (11, 12, 22)")
                for i, c in enumerate(hdu.columns)}
        cols = [(n, rows.dtype[n].shape) for n in rows.dtype.names]
        return cols, docs, dict(hdu.header), rows


def test_campaign_and_measure_rows_share_columns_header_and_meaning(tmp_path):
    cfg = _campaign_cfg()
    run_campaign(cfg, tmp_path / "camp")
    camp = CampaignDir(str(tmp_path / "camp")).catalog_path(0)
    mcfg = load_measure_config(overrides={"fit": FIT, "prior": PRIOR, "seed": 5,
                                          "estimate.center": list(cfg.sim.shear),
                                          "run.progress": False})
    meas = str(tmp_path / "m.fits")
    measure_file(_stamps(cfg, str(tmp_path / "s.fits")), meas, mcfg, workers=1)
    c_cols, c_docs, c_hdr, c_rows = _columns(camp)
    m_cols, m_docs, m_hdr, m_rows = _columns(meas)
    n_c, n_m = len(campaign_id_columns()), len(measure_id_columns())
    assert c_cols[n_c:] == m_cols[n_m:]  # names and shapes, as read
    own = {c.name for c in campaign_id_columns()} | {c.name for c in measure_id_columns()}
    for name in set(c_docs) & set(m_docs) - own:  # and one description each
        assert c_docs[name] == m_docs[name], name
    assert "ess_shape" in [c[0] for c in c_cols]
    # every key both headers hold has one meaning (its comment) in both
    common = set(c_hdr) & set(m_hdr) - {"XTENSION", "BITPIX", "NAXIS", "NAXIS1", "NAXIS2",
                                        "PCOUNT", "GCOUNT", "TFIELDS", "EXTNAME"}
    common = {k for k in common if not k.startswith(("TTYPE", "TFORM", "TCOMM", "TUNIT",
                                                     "TDIM"))}
    assert {"MEASMETH", "FITMODEL", "SAMPLER", "SEED", "STEP", "EXPCEN", "METHOD"} <= common
    assert "MODEL" not in c_hdr and "MODEL" not in m_hdr
    with fits.open(camp) as a, fits.open(meas) as b:
        ha = a["CATALOG"].header if "CATALOG" in a else a[1].header
        hb = b["CATALOG"].header if "CATALOG" in b else b[1].header
        for key in common:
            assert ha.comments[key] == hb.comments[key], key
    assert c_hdr["MEASMETH"] == m_hdr["MEASMETH"] == "fit"
    # the same objects: the deterministic part of the fit (no random numbers) agrees
    for col in ("flags", "v", "u", "g1", "g2", "T", "flux", "s2n", "chi2per", "psf_T",
                "n_samples", "n_epochs"):
        # measure catalogs store some columns as float32 (storage layout 2)
        np.testing.assert_array_equal(c_rows[col].astype(m_rows[col].dtype), m_rows[col],
                                      err_msg=col)
    assert np.all(np.isfinite(c_rows["ess_shape"])) and np.all(np.isfinite(m_rows["ess_shape"]))
    np.testing.assert_array_equal(c_rows["expand"], m_rows["expand"])


# --------------------------------------------------------------------------- a toy method
N_TOY = 64


class ToyMoments:
    """Unweighted moments of the stamp as a shape, spread into samples: a second method
    in a few lines (not a shear estimator anyone should use)."""

    name = "toy"

    def __init__(self, config):
        self.spread = 0.05

    def columns(self):
        return [Column("toy_T", "f8", unit="sky2", doc="unweighted moment size of the stamp")]

    def header(self):
        return {"TOYSPRD": (self.spread, "spread of the toy samples")}

    def measure(self, obs, points, rng):
        o = obs[0] if isinstance(obs, ObservationList) else obs
        img = np.where(o.weight > 0, o.image, 0.0)
        rows, cols = np.indices(img.shape)
        f = img.sum()
        r0, c0 = (img * rows).sum() / f, (img * cols).sum() / f
        irr = (img * (rows - r0) ** 2).sum() / f
        icc = (img * (cols - c0) ** 2).sum() / f
        irc = (img * (rows - r0) * (cols - c0)).sum() / f
        T = irr + icc
        e = np.array([(icc - irr) / T, 2 * irc / T])
        g = e / (1 + np.sqrt(max(1 - e @ e, 0.0)))
        s = np.clip(g[:, None] + self.spread * rng.standard_normal((2, N_TOY)), -0.6, 0.6)
        return MethodResult(flags=0, values={"toy_T": T},
                            samples=(s[0], s[1], None, np.full(N_TOY, T)))


@pytest.fixture
def toy():
    register_method("toy", ToyMoments, replace=True)
    yield
    METHODS.pop("toy", None)


def test_a_second_method_runs_through_run_and_measure(tmp_path, toy):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("method: toy\nseed: 3\nsim: {n_pairs: 4, s2n: 100}\n"
                   "run: {pairs_per_task: 2, n_workers: 1, progress: false}\n")
    out = tmp_path / "camp"
    assert main(["run", str(cfg), "--out", str(out), "--quiet"]) == 0
    cols, _, hdr, rows = _columns(CampaignDir(str(out)).catalog_path(1))
    assert hdr["MEASMETH"] == "toy" and hdr["TOYSPRD"] == 0.05
    names = [c[0] for c in cols]
    assert "toy_T" in names and "s2n" not in names  # the method's own columns only
    assert rows["usable"].all() and np.all(rows["toy_T"] > 0)
    assert os.path.exists(out / "summary.json")
    stamps = _stamps(_campaign_cfg(), str(tmp_path / "s.fits"))
    cat = tmp_path / "m.fits"
    assert main(["measure", stamps, "--out", str(cat), "--set", "method=toy",
                 "--workers", "1", "--no-progress", "--quiet"]) == 0
    cols, _, hdr, rows = _columns(str(cat))
    assert hdr["MEASMETH"] == "toy" and "toy_T" in [c[0] for c in cols]
    assert rows["usable"].all() and len(rows) == 2


def test_direct_terms_and_bad_results_are_checked(toy):
    cfg = _campaign_cfg(method="toy")
    method = make_method(cfg)
    from pqrshear.methods.rows import catalog_columns, empty_rows, fill_terms, write_result

    rows = empty_rows(catalog_columns(campaign_id_columns(), method, 10), 2)
    e = 10
    P = np.full(e, 2.0)
    Q = np.tile([0.2, -0.1], (e, 1))
    R = np.tile(np.eye(2), (e, 1, 1))
    results = [MethodResult(0, terms=(P, Q, R)), None]
    fill_terms(rows, results, cfg.joint_prior().full, np.zeros((e, 2)))
    np.testing.assert_allclose(rows["qp"][0], Q / 2)
    np.testing.assert_allclose(rows["curv"][0], Q[:, :, None] * Q[:, None, :] / 4 - R / 2)
    assert rows["usable"][0].all() and not rows["usable"][1].any()
    with pytest.raises(PqrshearValueError, match="not one of its columns"):
        write_result(rows[0], MethodResult(0, values={"nope": 1.0}), "toy")
    with pytest.raises(PqrshearValueError, match="samples or terms"):
        MethodResult(0, samples=(P, P, None, None), terms=(P, Q, R))
    with pytest.raises(PqrshearValueError, match="taken"):
        catalog_header("campaign", cfg, method, "0" * 16, {"SEED": (1, "again")})
    with pytest.raises(PqrshearValueError, match="registered already"):
        register_method("toy", ToyMoments)


# --------------------------------------------------------------------------- registries
def test_unknown_method_is_a_named_error():
    with pytest.raises(UnknownChoiceError, match="measurement method 'nope'") as err:
        make_method(_campaign_cfg(), "nope")
    assert "fit" in err.value.known
    for bad in ({"method": "nope"},):
        with pytest.raises(ConfigError) as cerr:
            config_from_dict(bad)
        assert cerr.value.key == "method"
        with pytest.raises(ConfigError):
            load_measure_config(overrides=bad)


def test_the_catalog_reader_rebuilds_messages_at_the_schemas_width():
    from pqrshear.io.catalog import MESSAGE_WIDTH
    from pqrshear.methods.rows import MESSAGE_LEN

    assert MESSAGE_WIDTH == MESSAGE_LEN
