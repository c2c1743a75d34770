"""The Fourier-moment validation tables in the docs are those of the committed chunks."""

import os
import shutil
import sys

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "scripts"))

import moments_table  # noqa: E402


def test_moment_tables_match_the_committed_chunks():
    assert moments_table.main(["--check"]) == 0


def test_a_stale_table_is_caught(tmp_path, monkeypatch):
    page = tmp_path / "selection.md"
    shutil.copy(moments_table.PAGES[1], page)
    text = page.read_text()
    start = text.index("<!--table:exp-s0015-sel12-->\n") + len("<!--table:exp-s0015-sel12-->\n")
    page.write_text(text[:start] + "| an old row |\n" + text[start:])
    monkeypatch.setattr(moments_table, "PAGES", [str(page)])
    assert moments_table.main(["--check"]) == 1
    assert moments_table.main([]) == 0
    assert "an old row" not in page.read_text()


def test_block_runs_group_by_block_and_resume(tmp_path, capsys):
    """moments_campaign.py --template-blocks K: each chunk holds K groups (one per block,
    pair i in block i mod K), a second call resumes without measuring, and the run's
    directory refuses other settings."""
    import json

    import numpy as np
    import pytest
    import validate_moments
    from moments_campaign import group_sums
    from moments_campaign import main as campaign

    from pqrshear.moments import KSigmaWeight

    weight = KSigmaWeight(sigma=2.5, N=8)
    points = np.array([[0.0, 0.0], [validate_moments.SHEAR, 0.0],
                       [-validate_moments.SHEAR, 0.0]])
    ts = validate_moments.build_templates(50, weight, points, np.random.default_rng(3),
                                          n_rot=4)
    path = tmp_path / "t.fits"
    ts.write(path)
    out = tmp_path / "run"
    args = [str(out), "--snr", "20", "--chunks", "1", "--chunk-pairs", "6",
            "--template-file", str(path), "--template-blocks", "2"]
    assert campaign(args) == 0
    first = json.loads((out / "summary.json").read_text())
    data = [np.load(out / "chunk_0000.npz")]
    assert group_sums(data, "main_qp").shape[0] == 2
    assert list(data[0]["main_kept"]) == [3, 3]
    assert np.isfinite(first["main"]["m"]) and first["main"]["m_err"] > 0
    capsys.readouterr()
    assert campaign(args) == 0
    assert "chunk 0" not in capsys.readouterr().out
    assert json.loads((out / "summary.json").read_text())["main"] == first["main"]
    with pytest.raises(SystemExit, match="other settings"):
        campaign(args[:-1] + ["1"])
