"""The package layout keeps its promises: adapters do not import each other, nobody uses
another package's private names, the science core never imports the run layer or Dask;
and no function but a compiled kernel is over 80 lines."""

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


MAX_FUNCTION_LINES = 80

# Functions allowed over MAX_FUNCTION_LINES for now, as "path/to/module.py:qualname".
# Each entry is a debt to pay; the lead empties this list.
LONG_FUNCTION_ALLOWED: set = set()


#: numba's decorators: what they decorate is compiled (a kernel, exempt from the length)
COMPILING = ("njit", "jit", "vectorize", "guvectorize", "cfunc", "intrinsic")


def _is_compiled(node):
    """A function decorated with one of numba's :data:`COMPILING` decorators."""
    for dec in node.decorator_list:
        target = dec.func if isinstance(dec, ast.Call) else dec
        name = target.attr if isinstance(target, ast.Attribute) else getattr(target, "id", "")
        if name in COMPILING:
            return True
    return False


def _functions(tree, prefix=""):
    """(qualified name, node) of every function and method of a module, nested ones too."""
    for node in ast.iter_child_nodes(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            yield prefix + node.name, node
            yield from _functions(node, prefix + node.name + ".")
        elif isinstance(node, ast.ClassDef):
            yield from _functions(node, prefix + node.name + ".")


def _long_functions(modules, limit=MAX_FUNCTION_LINES):
    """``("module.py:qualname", lines)`` of every non-compiled function over ``limit``
    lines, counted from its ``def`` to its last line, docstring included."""
    out = []
    for rel, tree in modules:
        for qualname, node in _functions(tree):
            n = node.end_lineno - node.lineno + 1
            if n > limit and not _is_compiled(node):
                out.append((f"{rel}:{qualname}", n))
    return out


def test_no_long_functions_outside_compiled_kernels():
    long = _long_functions(_modules())
    over = [f"{name} ({n} lines)" for name, n in long if name not in LONG_FUNCTION_ALLOWED]
    assert over == []
    # an allowed entry that is short again (or gone) leaves the list
    stale = LONG_FUNCTION_ALLOWED - {name for name, _ in long}
    assert stale == set()


def test_the_length_rule_can_fail():
    body = "\n".join(f"    x{i} = {i}" for i in range(81))
    long = ast.parse(f"def f():\n{body}\n")
    kernel = ast.parse(f"@njit(cache=True)\ndef f():\n{body}\n")
    assert _long_functions([("m.py", long)]) == [("m.py:f", 82)]
    assert _long_functions([("m.py", kernel)]) == []
