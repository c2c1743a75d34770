"""The README's validation tables are generated from the committed summaries, not typed."""

import os
import sys

ROOT = os.path.join(os.path.dirname(__file__), "..")
sys.path.insert(0, os.path.join(ROOT, "scripts"))

import validation_table  # noqa: E402


def test_readme_validation_tables_are_current():
    assert validation_table.main(["--check"]) == 0


def test_check_detects_a_stale_table(tmp_path, monkeypatch):
    readme = tmp_path / "README.md"
    with open(validation_table.README) as fh:
        text = fh.read()
    readme.write_text(text.replace("Total:", "Total (edited by hand):"))
    monkeypatch.setattr(validation_table, "README", str(readme))
    assert validation_table.main(["--check"]) == 1


def test_check_detects_a_stale_inline_value(tmp_path, monkeypatch):
    readme = tmp_path / "README.md"
    with open(validation_table.README) as fh:
        text = fh.read()
    assert "<!--v:fig1_floor-->" in text
    stale = validation_table._VALUE.sub(
        lambda m: f"<!--v:{m.group(1)}-->typed by hand<!--/v-->", text, count=1)
    readme.write_text(stale)
    monkeypatch.setattr(validation_table, "README", str(readme))
    assert validation_table.main(["--check"]) == 1
    readme.write_text(text + "\n<!--v:no_such_value-->1<!--/v-->\n")
    import pytest

    with pytest.raises(KeyError, match="no_such_value"):
        validation_table.main(["--check"])


def test_a_value_whose_run_is_missing_names_itself(monkeypatch):
    import pytest

    monkeypatch.setitem(validation_table.VALUES, "fig1_floor",
                        lambda S: S["no-such-run"]["m"])
    with pytest.raises(RuntimeError, match="fig1_floor.*no-such-run"):
        validation_table.fill_values("<!--v:fig1_floor-->x<!--/v-->", {})
