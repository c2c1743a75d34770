"""Storage layout 2 (compact catalogs read back, old and new alike), the shear summary line
and ``pqrshear shear --paired``."""

from __future__ import annotations

import json

import numpy as np

from helpers import toy_samples
from pqrshear.data import read_terms, shear_report
from pqrshear.data.cli import main_shear
from pqrshear.data.measure import expand_table, measure_columns
from pqrshear.data.shear_stream import stream_report
from pqrshear.estimate import estimate
from pqrshear.estimate.bias import opposite_shear_bias
from pqrshear.flags import BAD_INPUT
from pqrshear.io import read_catalog, write_catalog
from pqrshear.io.columns import describe_columns, storage_spec
from test_data_shear import toy_rows, write_toy

HEADER = {"STEP": 0.02, "EXPCEN": 5, "SHSIGMA": 0.3, "CORRECT": "None", "EXPAND1": 0.0,
          "EXPAND2": 0.0}


def _compact(path, rows, points, correct="None"):
    cols = measure_columns()
    write_catalog(path, rows, dict(HEADER, CORRECT=correct), {"EXPAND": expand_table(points)},
                  columns=describe_columns(cols), storage=storage_spec(cols))
    return str(path)


def test_layout2_round_trip_and_size(tmp_path):
    rng = np.random.default_rng(3)
    g1, g2, w = toy_samples(rng, 300, (0.02, 0.01))
    rows, points = toy_rows(g1, g2, w)
    rows["s2n"] = rng.uniform(5, 50, len(rows))
    rows["flags"][[3, 10]] = BAD_INPUT
    rows["message"][[3, 10]] = [b"object 3: no PSF", b"object 10: empty stamp"]
    old = write_toy(tmp_path / "old.fits", rows, points)
    new = _compact(tmp_path / "new.fits", rows, points)
    from astropy.io import fits

    w_old, w_new = (fits.getheader(p, "CATALOG")["NAXIS1"] for p in (old, new))
    # the baseline: 1,574 bytes per row before layout 2 (1,580 since epochs_used)
    assert w_old in (1574, 1580) and w_new <= 1574 // 2
    back, hdr = read_catalog(new)
    assert back.dtype.names == rows.dtype.names and hdr["PQRLAYOU"] == 2
    assert back["message"][3] == b"object 3: no PSF" and back["message"][0] == b""
    assert np.array_equal(back["expand"], rows["expand"])
    assert np.array_equal(back["usable"], rows["usable"])
    ok = rows["usable"]
    for name in ("P", "Q", "R", "qp", "curv", "s2n"):  # float32 storage, Q and R rebuilt
        np.testing.assert_allclose(back[name][ok] if name != "s2n" else back[name],
                                   rows[name][ok] if name != "s2n" else rows[name],
                                   rtol=2e-5, atol=1e-5 * np.nanmax(np.abs(rows[name])))
    # a correction keeps Q and R (not derivable then)
    corr = _compact(tmp_path / "corr.fits", rows, points, "jackknife")
    assert fits.getheader(corr, "CATALOG")["NAXIS1"] == w_new + 200
    # both layouts give the same shear to float32 rounding, streamed or not
    sel = [("s2n", 10.0, 40.0)]
    a = shear_report(read_terms([old], ["s2n"]), sel, jackknife=20)
    b = stream_report([new], sel, jackknife=20, method="iterate")
    assert a["estimates"]["iterate"]["n_used"] == b["estimates"]["iterate"]["n_used"]
    assert abs(a["shear"][0] - b["shear"][0]) < 1e-3 * a["err"][0]
    c = shear_report(read_terms([new], ["s2n"]), sel, jackknife=20)
    assert abs(c["shear"][0] - b["shear"][0]) <= 1e-12 * abs(c["shear"][0])


def test_summary_line_and_paired(tmp_path, capsys):
    paths, blocks = [], []
    for sign in (1, -1):
        rng = np.random.default_rng(8)  # the same galaxies and noise under +g and -g
        g1, g2, w = toy_samples(rng, 1500, (sign * 0.02, 0.0))
        rows, points = toy_rows(g1, g2, w)
        paths.append(write_toy(tmp_path / f"{sign}.fits", rows, points,
                               extra={"pair": np.arange(len(rows)) // 2}))
    assert main_shear([paths[0], "--jackknife", "20"]) == 0
    out = capsys.readouterr()
    rep = json.loads(out.out)
    line = out.err.strip().splitlines()[-1]
    assert line.startswith("pqrshear shear: g1 = ") and f"{rep['shear'][0]:+.6f}" in line
    assert f"{rep['estimates']['iterate']['n_used']} objects used" in line
    # with --out the line is printed too
    assert main_shear([paths[0], "--out", str(tmp_path / "r.json")]) == 0
    assert "pqrshear shear: g1 = " in capsys.readouterr().err
    rc = main_shear(["--paired", paths[0], paths[1], "--true-shear", "0.02",
                     "--pair-col", "pair", "--jackknife", "30"])
    assert rc == 0
    out = capsys.readouterr()
    res = json.loads(out.out)
    assert "pqrshear shear --paired: m1 = " in out.err and "c2 = " in out.err
    # the same as opposite_shear_bias on the in-memory estimates
    ests = []
    for p in paths:
        t = read_terms([p], pair_col="pair")
        from pqrshear.data.catalog_shear import _blocks

        blocks, _ = _blocks(t, np.ones(t.n, bool), 0, 30)
        ests.append(estimate(blocks, "iterate", 0.02, max_groups=30))
    want = opposite_shear_bias(ests[0], ests[1], (0.02, 0.0))
    assert abs(res["m"][0] - want["m"][0]) < 1e-10 and res["m"][1] is None
    assert abs(res["m_err"][0] - want["m_err"][0]) < 1e-10
    # ring pairs and opposite shears: m is zero within its (small) error
    assert abs(res["m"][0]) < 4 * res["m_err"][0] + 1e-3
    assert main_shear(["--paired", paths[0], "--true-shear", "0.02"]) == 2
    assert "two catalogs" in capsys.readouterr().err
