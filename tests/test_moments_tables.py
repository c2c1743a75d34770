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
