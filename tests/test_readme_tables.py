"""The validation tables and quoted numbers of README.md and docs/ are generated from the
committed summaries, not typed."""

import os
import sys

import pytest

ROOT = os.path.join(os.path.dirname(__file__), "..")
sys.path.insert(0, os.path.join(ROOT, "scripts"))

import validation_table  # noqa: E402

VALIDATION = os.path.join(validation_table.DOCS, "validation.md")


@pytest.fixture(autouse=True)
def _summaries_read_once(monkeypatch, _committed_summaries):
    monkeypatch.setattr(validation_table, "load", lambda: _committed_summaries)


@pytest.fixture(scope="module")
def _committed_summaries():
    return validation_table.load()


def test_validation_tables_and_values_are_current():
    assert validation_table.main(["--check"]) == 0


def test_the_pages_include_the_readme_and_the_docs():
    pages = validation_table.pages()
    assert pages[0] == validation_table.README and VALIDATION in pages
    assert os.path.join(validation_table.DOCS, "tutorials", "measure.md") in pages


def _copy(tmp_path, path, edit=lambda text: text):
    with open(path) as fh:
        text = fh.read()
    out = tmp_path / os.path.basename(path)
    out.write_text(edit(text))
    return out


def test_check_detects_a_stale_table(tmp_path, monkeypatch):
    page = _copy(tmp_path, VALIDATION, lambda t: t.replace("Total:", "Total (edited by hand):"))
    monkeypatch.setattr(validation_table, "pages", lambda: [str(page)])
    assert validation_table.main(["--check"]) == 1
    assert validation_table.main([]) == 0          # regenerated in place
    assert "edited by hand" not in page.read_text()
    assert validation_table.main(["--check"]) == 0


def test_check_detects_a_stale_inline_value(tmp_path, monkeypatch):
    for path in (validation_table.README, VALIDATION):
        with open(path) as fh:
            text = fh.read()
        assert "<!--v:" in text
        stale = _copy(tmp_path, path, lambda t: validation_table._VALUE.sub(
            lambda m: f"<!--v:{m.group(1)}-->typed by hand<!--/v-->", t, count=1))
        others = [p for p in (validation_table.README, VALIDATION) if p != path]
        monkeypatch.setattr(validation_table, "pages", lambda s=stale, o=others: [str(s)] + o)
        assert validation_table.main(["--check"]) == 1
    page = _copy(tmp_path, VALIDATION, lambda t: t + "\n<!--v:no_such_value-->1<!--/v-->\n")
    monkeypatch.setattr(validation_table, "pages", lambda: [str(page)])
    with pytest.raises(KeyError, match="no_such_value"):
        validation_table.main(["--check"])


def test_the_table_block_must_be_in_exactly_one_page(tmp_path, monkeypatch):
    readme = _copy(tmp_path, validation_table.README)
    monkeypatch.setattr(validation_table, "pages", lambda: [str(readme)])
    with pytest.raises(RuntimeError, match="0 files hold"):
        validation_table.main(["--check"])


def test_a_value_whose_run_is_missing_names_itself(monkeypatch):
    monkeypatch.setitem(validation_table.VALUES, "fig1_floor",
                        lambda S: S["no-such-run"]["m"])
    with pytest.raises(RuntimeError, match="fig1_floor.*no-such-run"):
        validation_table.fill_values("<!--v:fig1_floor-->x<!--/v-->", {})
