"""The README is short, its quickstart is examples/quickstart.py, and its links resolve."""

import os
import re

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
README = os.path.join(ROOT, "README.md")


def _readme():
    with open(README) as fh:
        return fh.read()


def test_the_readme_stays_short():
    # issue 32: a newcomer reads it in ten minutes; the rest belongs in docs/
    assert len(_readme().splitlines()) <= 250


def test_the_readme_quickstart_is_the_example_file():
    text = _readme()
    marker = "<!-- quickstart: examples/quickstart.py -->\n```python\n"
    assert marker in text
    block = text.split(marker, 1)[1].split("\n```\n", 1)[0] + "\n"
    with open(os.path.join(ROOT, "examples", "quickstart.py")) as fh:
        assert block == fh.read()
    assert "print(" in block       # it says what it found


def test_the_readme_links_to_files_that_exist():
    links = re.findall(r"\]\(([^)#]+)\)", _readme())
    assert links, "the README links to its docs"
    missing = [p for p in links if not p.startswith("http")
               and not os.path.exists(os.path.join(ROOT, p))]
    assert not missing, missing


def test_the_main_commands_are_the_documented_ones():
    text = _readme()
    assert "python -m pip install -e . && pqrshear run" in text
    assert 'python -m pip install -e ".[test]" && python -m pytest -q' in text
    with open(os.path.join(ROOT, ".ci", "run")) as fh:
        assert 'python -m pip install -q -e ".[test]" && python -m pytest -q' in fh.read()
