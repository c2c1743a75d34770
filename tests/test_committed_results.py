"""Every committed validation summary follows from its committed partial sums.

``pqrshear summarize`` reads only the manifest and the partial sums (``sums/`` or the
packed ``sums.npz``, :mod:`pqrshear.campaign.packed`); on every directory under
``results/validation/`` it must reproduce the committed ``summary.json``: the shear, m and
c with their errors to 1e-12 (the same code on the same sums gives the same floats up to
the CPU's rounding), and every count exactly.
"""

import glob
import json
import os

import numpy as np
import pytest

from pqrshear.campaign import CampaignDir, summarize
from pqrshear.campaign.summary import TIMING_KEYS

RESULTS = os.path.join(os.path.dirname(__file__), "..", "results", "validation")
# a campaign still running here has no summary yet; every committed one has
DIRS = sorted(os.path.dirname(p) for p in glob.glob(os.path.join(RESULTS, "*", "summary.json")))
KEYS = ("shear", "shear_err", "m", "m_err", "c", "c_err")


def _arr(x):
    return np.array([np.nan if v is None else v for v in x], dtype=float)


def _compare(new, old, where):
    for key in KEYS:
        a, b = _arr(new[key]), _arr(old[key])
        assert np.array_equal(np.isnan(a), np.isnan(b)), (where, key)
        np.testing.assert_allclose(a[~np.isnan(a)], b[~np.isnan(b)], rtol=0, atol=1e-12,
                                   err_msg=f"{where} {key}")


def test_there_are_committed_results():
    assert len(DIRS) > 90


@pytest.mark.parametrize("path", DIRS, ids=os.path.basename)
def test_summary_reproduced_from_partial_sums(path):
    with open(os.path.join(path, "summary.json")) as fh:
        old = json.load(fh)
    new = summarize(path, write=False)
    _compare(new, old, "top")
    for name, est in old["by_expand"].items():
        _compare(new["by_expand"][name], est, name)
    for key, value in old.items():
        if key not in TIMING_KEYS and key != "by_expand" and not isinstance(value, float):
            _same(new[key], value, key)


def _same(a, b, where):
    """Equal structure and values, floats to 1e-12 (another CPU rounds differently)."""
    if isinstance(b, dict):
        assert isinstance(a, dict) and a.keys() == b.keys(), where
        for k in b:
            _same(a[k], b[k], f"{where}.{k}")
    elif isinstance(b, list):
        assert isinstance(a, list) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _same(x, y, f"{where}[{i}]")
    elif isinstance(b, float) and not isinstance(a, bool):
        assert abs(a - b) <= 1e-12 * max(1.0, abs(b)), (where, a, b)
    else:
        assert a == b, (where, a, b)


def test_the_check_can_fail(tmp_path):
    import shutil

    src = os.path.join(RESULTS, "fig2-exp-s1000")
    dst = tmp_path / "copy"
    shutil.copytree(src, dst)
    store = CampaignDir(dst)
    k = min(store.done_indices())
    d = json.loads(store.task_text(k))  # packed or not; a sums file takes precedence
    d["sums"]["sum_qp"][0][5][0] += 1e-6  # one partial sum of one block off by 1e-6
    (dst / "sums").mkdir(exist_ok=True)
    (dst / "sums" / f"task-{k:06d}.json").write_text(json.dumps(d))
    with open(os.path.join(src, "summary.json")) as fh:
        old = json.load(fh)
    with pytest.raises(AssertionError):
        _compare(summarize(dst, write=False), old, "top")
    with pytest.raises(AssertionError):
        _same({"a": [1.0, 2.0]}, {"a": [1.0, 2.0 + 1e-9]}, "top")
    with pytest.raises(AssertionError):
        _same({"a": 1}, {"a": 1, "b": 2}, "top")
