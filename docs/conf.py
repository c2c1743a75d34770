"""Sphinx configuration of the pqrshear documentation (``docs/``).

Build: ``python -m sphinx -W --keep-going -n -b html docs docs/_build/html`` (``-W``: every
warning is an error; ``-n``: nitpicky, every cross-reference must resolve).  The pages are
Markdown (MyST); the API reference is generated from the numpydoc docstrings (autodoc).
``tests/test_docs_build.py`` runs this build.
"""

import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "src"))

import pqrshear  # noqa: E402

project = "pqrshear"
author = "pqrshear developers"
copyright = "pqrshear developers, BSD-3-Clause"
version = release = pqrshear.__version__

extensions = ["myst_parser", "sphinx.ext.autodoc", "numpydoc"]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build"]
html_theme = "alabaster"
html_static_path = []

myst_enable_extensions = ["dollarmath"]
myst_heading_anchors = 3

autodoc_member_order = "bysource"
autodoc_default_options = {"members": True}
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_validation_checks = set()

nitpicky = True
# names in docstrings that are not part of this documentation (no network: no intersphinx)
nitpick_ignore_regex = [
    (r"py:.*", r"(.*\.)?_\w+(\..*)?"),  # private names: not in the reference
    (r"py:.*", r"(numpy|np|scipy|astropy|galsim|dask|distributed|emcee|numba|matplotlib)"
               r"(\..*)?"),
    (r"py:.*", r"(collections|concurrent|multiprocessing|os|pathlib|typing|io)(\..*)?"),
]

def _lookup(name: str):
    """The object a dotted name ``package.module.Class.attr`` names, or raise LookupError."""
    import importlib

    parts = name.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        for attr in parts[i:]:
            fields = getattr(obj, "__dataclass_fields__", {})
            notes = getattr(obj, "__annotations__", {})
            if hasattr(obj, attr):
                obj = getattr(obj, attr)
            elif attr in fields or attr in notes:  # a field without a class-level value
                obj = None
            else:
                raise LookupError(name)
        return obj
    raise LookupError(name)


def _exists(target: str, module: str | None, cls: str | None) -> bool:
    """Whether the code has what a reference names (as Python would find it from the
    docstring's module and class), documented in this reference or not."""
    names = ([f"{module}.{cls}.{target}"] if module and cls else []) + (
        [f"{module}.{target}"] if module else []) + [target]
    for name in names:
        try:
            _lookup(name)
            return True
        except LookupError:
            pass
    return False


def _canonical(target: str, module: str | None):
    """The documented name of ``target`` seen from ``module``: a re-export such as
    ``pqrshear.fitting.fit_galaxy`` is documented as ``pqrshear.fitting.galaxy.fit_galaxy``.
    """
    import inspect

    for base in ([module] if module else []) + [None]:
        try:
            obj = _lookup(f"{base}.{target}" if base else target)
        except LookupError:
            continue
        if inspect.ismodule(obj):
            return obj.__name__
        owner = getattr(obj, "__module__", None)
        qual = getattr(obj, "__qualname__", None)
        if owner and qual and owner.startswith("pqrshear"):
            return f"{owner}.{qual}"
    return None


def _resolve_reexports(app, env, node, contnode):
    """Resolve a reference to a re-exported name, or a short name documented once."""
    if node.get("refdomain") != "py":
        return None
    domain = env.get_domain("py")
    target, typ = node["reftarget"], node["reftype"]
    canonical = _canonical(target, node.get("py:module"))
    if canonical is None or canonical == target:
        last = "." + target.split(".")[-1]
        found = {name for name, *_ in domain.get_objects() if name.endswith(last)}
        canonical = found.pop() if len(found) == 1 else None
    ref = None if canonical is None else domain.resolve_xref(
        env, node["refdoc"], app.builder, typ, canonical, node, contnode)
    if ref is None and _exists(target, node.get("py:module"), node.get("py:class")):
        return contnode  # real, but not in the reference (e.g. a constant outside __all__)
    return ref


def setup(app):
    # index.md's toctree depends on which optional pages exist: read it on every build
    app.connect("env-get-outdated", lambda app, env, added, changed, removed: ["index"])
    app.connect("missing-reference", _resolve_reexports)
