"""The documentation builds with Sphinx with no warning at all (``-W``), every
cross-reference resolved (``-n``, nitpicky), and a broken one fails the build."""

import os
import shutil
import subprocess
import sys

import pytest

pytest.importorskip("sphinx")
pytest.importorskip("myst_parser")
pytest.importorskip("numpydoc")

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DOCS = os.path.join(ROOT, "docs")


def _build(src, out):
    env = dict(os.environ, PYTHONPATH=os.path.join(ROOT, "src"))
    return subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-n", "-q", "-E",
         "-b", "html", str(src), str(out / "html"), "-d", str(out / "doctrees")],
        capture_output=True, text=True, env=env, timeout=600)


def test_the_docs_build_without_a_warning(tmp_path):
    done = _build(DOCS, tmp_path)
    assert done.returncode == 0 and not done.stderr.strip(), done.stderr
    html = tmp_path / "html"
    for page in ("index", "validation", "performance", "tutorials/measure", "tutorials/dask",
                 "api/fitting", "changelog", "stamp_format"):
        assert (html / f"{page}.html").is_file(), page
    api = (html / "api" / "fitting.html").read_text()
    assert "fit_galaxy" in api and "Parameters" in api  # generated from the docstrings


def _small_site(tmp_path, page_text):
    src = tmp_path / "src"
    src.mkdir()
    shutil.copy(os.path.join(DOCS, "conf.py"), src / "conf.py")
    (src / "index.md").write_text("# Test\n\n```{toctree}\npage\n```\n")
    (src / "page.md").write_text(page_text)
    return src


def test_a_broken_reference_fails_the_build(tmp_path):
    src = _small_site(tmp_path, "# Page\n\nSee [the missing page](nowhere.md) and "
                                "{py:func}`pqrshear.no_such_function`.\n")
    done = _build(src, tmp_path / "out")
    assert done.returncode != 0
    assert "nowhere.md" in done.stderr and "no_such_function" in done.stderr
