"""Streaming shear (pqrshear.data.shear_stream) against the in-memory path: the same report
to rounding, with a selection, bins, groups, flags and several catalogs; bad orders named."""

from __future__ import annotations

import numpy as np
import pytest

from helpers import toy_samples
from pqrshear.data import read_terms, shear_report
from pqrshear.data.shear_stream import stream_report
from pqrshear.errors import PqrshearValueError
from pqrshear.flags import BAD_INPUT, EPOCHS_DROPPED, LOW_ESS
from test_data_shear import toy_rows, write_toy


def _close(a, b, path="", tol=1e-12):
    """Every number of report ``a`` equals ``b``'s to ``tol`` relative (and 1e-300)."""
    if isinstance(a, dict):
        assert set(a) - {"streamed"} == set(b) - {"streamed"}, path
        for k in a:
            if k != "streamed":
                _close(a[k], b[k], f"{path}.{k}", tol)
    elif isinstance(a, list):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _close(x, y, f"{path}[{i}]", tol)
    elif isinstance(a, float) and isinstance(b, float):
        assert abs(a - b) <= tol * max(abs(a), abs(b)) + 1e-300, (path, a, b)
    else:
        assert a == b, (path, a, b)


@pytest.fixture(scope="module")
def cats(tmp_path_factory):
    rng = np.random.default_rng(5)
    folder = tmp_path_factory.mktemp("stream")
    paths = []
    for k, n_pairs in enumerate((700, 313)):
        g1, g2, w = toy_samples(rng, n_pairs, (0.03, -0.01))
        rows, points = toy_rows(g1, g2, w)
        n = len(rows)
        flags = np.zeros(n, dtype=np.int64)
        flags[rng.choice(n, 20, replace=False)] = BAD_INPUT  # drops its pair
        flags[rng.choice(n, 15, replace=False)] |= LOW_ESS  # shape-dependent: enters
        flags[rng.choice(n, 10, replace=False)] |= EPOCHS_DROPPED
        rows["flags"] = flags
        rows["usable"][rng.choice(n, 5, replace=False), 3] = False  # off the stencil
        extra = {"pair": np.arange(n) // 2 + 10 * k, "s2n": rng.uniform(5, 100, n)}
        paths.append(write_toy(folder / f"c{k}.fits", rows, points, extra=extra))
    return paths


@pytest.mark.parametrize("pair_col", [None, "pair"])
def test_stream_equals_in_memory(cats, pair_col):
    sel, bins = [("s2n", 10.0, 90.0)], ("s2n", np.array([0.0, 30.0, 60.0, 120.0]))
    terms = read_terms(cats, columns=["s2n"], pair_col=pair_col)
    want = shear_report(terms, sel, bins, jackknife=37)
    # small chunks and units: groups cut between chunks, ranks carried across units
    got = stream_report(cats, sel, bins, jackknife=37, pair_col=pair_col, method="iterate",
                        chunk_rows=97, unit_rows=401)
    assert got["streamed"]["units"] > 2
    _close(got, want)
    assert got["bins"]["results"][1]["selection_shift"]["n_groups"] > 0
    plain = stream_report(cats, jackknife=20, method="center", pair_col=pair_col,
                          chunk_rows=250)
    _close(plain, shear_report(terms, jackknife=20, method="center"))


@pytest.mark.slow
def test_stream_processes(cats):
    want = stream_report(cats, [("s2n", 20.0, None or np.inf)], jackknife=10,
                         pair_col="pair", chunk_rows=300, unit_rows=500)
    got = stream_report(cats, [("s2n", 20.0, np.inf)], jackknife=10, pair_col="pair",
                        chunk_rows=300, unit_rows=500, workers=2)
    _close(got, want, tol=0.0)


def test_stream_refuses_decreasing_groups(tmp_path):
    rng = np.random.default_rng(1)
    g1, g2, w = toy_samples(rng, 20, (0.0, 0.0))
    rows, points = toy_rows(g1, g2, w)
    path = write_toy(tmp_path / "x.fits", rows, points,
                     extra={"pair": (np.arange(len(rows)) // 2)[::-1].copy()})
    with pytest.raises(PqrshearValueError, match="decrease"):
        stream_report([path], pair_col="pair", chunk_rows=8)


@pytest.mark.slow
def test_stream_dask(cats):
    distributed = pytest.importorskip("distributed")
    want = stream_report(cats, [("s2n", 20.0, np.inf)], jackknife=10, pair_col="pair",
                         chunk_rows=300, unit_rows=500)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                  dashboard_address=None) as cluster:
        got = stream_report(cats, [("s2n", 20.0, np.inf)], jackknife=10, pair_col="pair",
                            chunk_rows=300, unit_rows=500, scheduler=cluster.scheduler_address)
    _close(got, want, tol=0.0)
