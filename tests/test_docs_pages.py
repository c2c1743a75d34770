"""The API reference lists every public module (without building it: no Sphinx needed)."""

import glob
import os
import re

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_every_public_module_is_in_the_api_reference():
    src = os.path.join(ROOT, "src")
    modules = set()
    for path in glob.glob(os.path.join(src, "pqrshear", "**", "*.py"), recursive=True):
        name = os.path.relpath(path, src)[:-3].replace(os.sep, ".")
        name = name.removesuffix(".__init__")
        if name != "pqrshear" and not any(p.startswith("_") for p in name.split(".")):
            modules.add(name)
    listed = set()
    for page in glob.glob(os.path.join(ROOT, "docs", "api", "*.rst")):
        with open(page) as fh:
            listed |= set(re.findall(r"^\.\. automodule:: (\S+)", fh.read(), re.M))
    missing = sorted(modules - listed)
    assert not missing, f"add these to a page of docs/api/: {missing}"
    assert not listed - modules - {"pqrshear"}, "docs/api/ names a module that is gone"
