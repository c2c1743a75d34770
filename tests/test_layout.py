"""The package layout keeps its promises: adapters do not import each other, nobody uses
another package's private names, the science core never imports the run layer or Dask."""

import ast
import os

SRC = os.path.join(os.path.dirname(__file__), "..", "src", "pqrshear")


def _modules():
    for root, _dirs, files in os.walk(SRC):
        for name in files:
            if name.endswith(".py"):
                path = os.path.join(root, name)
                rel = os.path.relpath(path, SRC)
                yield rel, ast.parse(open(path, encoding="utf-8").read())


def _package(rel):
    parts = rel.split(os.sep)
    return parts[0] if len(parts) > 1 else ""


def _imports(rel, tree):
    """(absolute module, imported names) of every import in a module."""
    pkg = ["pqrshear"] + rel.split(os.sep)[:-1]
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg[: len(pkg) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            yield mod, [a.name for a in node.names]
        elif isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, []


def _violations(rule):
    out = []
    for rel, tree in _modules():
        for mod, names in _imports(rel, tree):
            msg = rule(rel, mod, names)
            if msg:
                out.append(f"{rel}: {msg}")
    return out


def _adapters(rel, mod, names):
    own = _package(rel)
    other = {"data": "pqrshear.campaign", "campaign": "pqrshear.data"}.get(own)
    if other and (mod == other or mod.startswith(other + ".")):
        return f"imports {mod}"
    return None


def _private(rel, mod, names):
    own = _package(rel)
    target = mod.split(".")[1] if mod.startswith("pqrshear.") and mod.count(".") >= 1 else ""
    if target and target != own:
        bad = [n for n in names if n.startswith("_") and n != "__version__"]
        if bad:
            return f"imports private {', '.join(bad)} from {mod}"
    return None


SCIENCE = ("gmix", "priors", "fitting", "estimate", "sim")


def _science_core(rel, mod, names):
    if _package(rel) in SCIENCE:
        if mod.startswith(("pqrshear.runtime", "pqrshear.campaign", "pqrshear.data",
                           "dask", "distributed")):
            return f"imports {mod}"
    return None


def test_campaign_and_data_do_not_import_each_other():
    assert _violations(_adapters) == []


def test_no_private_names_across_packages():
    assert _violations(_private) == []


def test_science_core_does_not_import_the_run_layer():
    assert _violations(_science_core) == []


def test_the_rules_can_fail():
    # the rules see a violation where there is one
    assert _adapters(os.path.join("data", "x.py"), "pqrshear.campaign.store", ["CampaignDir"])
    assert _private(os.path.join("data", "x.py"), "pqrshear.estimate.sums", ["_solve"])
    assert not _private(os.path.join("estimate", "x.py"), "pqrshear.estimate.sums", ["_x"])
    assert _science_core(os.path.join("fitting", "x.py"), "distributed", [])
