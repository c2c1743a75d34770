"""What the two configuration schemas share: value validators and the dataclass plumbing.

:mod:`pqrshear.config` (campaigns) and :mod:`pqrshear.data.config` (``pqrshear measure``)
are both trees of frozen dataclasses whose fields carry a documentation string and a
validator ``check(key, value) -> value`` in their metadata (:func:`config_field`).  The
validators raise :class:`~pqrshear.errors.ConfigError` naming the dotted key; the helpers
below build a tree from nested dicts, flatten it back, hash it and list its keys.  Nothing
here knows either schema; each module keeps its own keys, defaults and cross-checks.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import os
from dataclasses import field
from typing import Any

import yaml

from .errors import ConfigError

__all__ = [
    "fail",
    "check_int",
    "check_float",
    "check_choice",
    "check_bool",
    "check_opt_str",
    "check_shear",
    "config_field",
    "is_section",
    "build",
    "merge",
    "to_plain",
    "canonical_json",
    "describe",
    "read_yaml",
]


# --------------------------------------------------------------------------- validators
def fail(key, msg, value):
    """Raise the :class:`ConfigError` of a bad value: ``config key 'KEY': MSG; got VALUE``."""
    raise ConfigError(f"config key '{key}': {msg}; got {value!r}", value=value, key=key)


def check_int(key, v, minimum=None, maximum=None):
    """An integer (an integral float is converted; a bool is not an integer)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        fail(key, "must be an integer", v)
    if isinstance(v, float):
        if not (math.isfinite(v) and v.is_integer()):
            fail(key, "must be an integer", v)
        v = int(v)
    if minimum is not None and v < minimum:
        fail(key, f"must be >= {minimum}", v)
    if maximum is not None and v > maximum:
        fail(key, f"must be <= {maximum}", v)
    return int(v)


def check_fraction(key, v):
    """A number in ``[0, 1)`` as float (e.g. a mixture weight)."""
    x = check_float(key, v, minimum=0.0)
    if not x < 1.0:
        fail(key, "must be < 1", v)
    return x


def check_float(key, v, minimum=None, positive=False, allow_inf=False, optional=False):
    """A finite number as float (``allow_inf``: also +inf or the string 'inf'; ``optional``:
    also None)."""
    if v is None and optional:
        return None
    if isinstance(v, str) and allow_inf and v.strip().lower() in ("inf", "+inf", "infinity"):
        return math.inf
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        fail(key, "must be a number" + (" or 'inf'" if allow_inf else "")
             + (" or null" if optional else ""), v)
    x = float(v)
    if math.isnan(x) or (math.isinf(x) and not (allow_inf and x > 0)):
        fail(key, "must be finite" + (" or +inf" if allow_inf else ""), v)
    if positive and not x > 0:
        fail(key, "must be > 0", v)
    if minimum is not None and x < minimum:
        fail(key, f"must be >= {minimum}", v)
    return x


def check_choice(key, v, choices):
    """One of ``choices`` (a bool never matches, even where 0 or 1 would)."""
    if isinstance(v, bool) or v not in choices:
        fail(key, f"must be one of {', '.join(map(str, choices))}", v)
    return v


def check_bool(key, v):
    if not isinstance(v, bool):
        fail(key, "must be true or false", v)
    return v


def check_opt_str(key, v):
    if v is not None and not (isinstance(v, str) and v.strip()):
        fail(key, "must be a non-empty string or null", v)
    return v


def check_shear(key, v, components="[g1, g2]", norm="|shear|"):
    """Two finite numbers with modulus below 1, as a tuple (names used in the messages)."""
    if not isinstance(v, (list, tuple)) or len(v) != 2:
        fail(key, f"must be a list of two numbers {components}", v)
    s = tuple(check_float(f"{key}[{i}]", x) for i, x in enumerate(v))
    if math.hypot(*s) >= 1.0:
        fail(key, f"must have {norm} < 1", list(v))
    return s


# --------------------------------------------------------------------------- dataclasses
def config_field(default, doc, check, **kw):
    """A dataclass field carrying its documentation and validator."""
    meta = {"doc": doc, "check": check}
    if isinstance(default, list):
        default = tuple(default)
    if isinstance(default, dict):
        return field(default_factory=lambda: copy.deepcopy(default), metadata=meta, **kw)
    return field(default=default, metadata=meta, **kw)


def _subsection(f):
    sub = f.default_factory if f.default_factory is not dataclasses.MISSING else None
    return sub if sub is not None and dataclasses.is_dataclass(sub) else None


def is_section(f) -> bool:
    """True for a field holding a nested section (a dataclass default factory)."""
    return _subsection(f) is not None


def build(cls, data, prefix):
    """Instantiate ``cls`` from a nested dict, validating every key and value."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        fail(prefix.rstrip(".") or "<top level>", "must be a mapping", data)
    names = {f.name: f for f in dataclasses.fields(cls)}
    for key in data:
        if key not in names:
            raise ConfigError(
                f"unknown config key '{prefix}{key}' (known in "
                f"{prefix.rstrip('.') or 'the top level'}: {', '.join(names)})",
                value=data[key], key=f"{prefix}{key}",
            )
    kwargs = {}
    for name, f in names.items():
        key = prefix + name
        sub = _subsection(f)
        if sub is not None:
            kwargs[name] = build(sub, data.get(name), key + ".")
        elif name in data:
            kwargs[name] = f.metadata["check"](key, data[name])
    return cls(**kwargs)


def merge(into, new, prefix):
    """Lay the nested dict ``new`` over ``into`` (in place; a ``cluster`` is replaced whole)."""
    if not isinstance(new, dict):
        fail(prefix.rstrip(".") or "<top level>", "must be a mapping", new)
    for k, v in new.items():
        if isinstance(v, dict) and isinstance(into.get(k), dict) and k != "cluster":
            merge(into[k], v, f"{prefix}{k}.")
        else:
            into[k] = v
    return into


def to_plain(obj, inf_as_text=False):
    """Nested dicts and lists of a dataclass tree (``inf_as_text``: infinities as 'inf')."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_plain(getattr(obj, f.name), inf_as_text)
                for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [to_plain(x, inf_as_text) for x in obj]
    if isinstance(obj, dict):
        return {k: to_plain(v, inf_as_text) for k, v in obj.items()}
    if inf_as_text and isinstance(obj, float) and math.isinf(obj):
        return "inf" if obj > 0 else "-inf"
    return obj


def canonical_json(d) -> str:
    """The JSON that configuration hashes are taken of (sorted keys, no spaces)."""
    return json.dumps(d, sort_keys=True, separators=(",", ":"), allow_nan=False)


def describe(cls, plain) -> list[tuple[str, Any, str]]:
    """``(dotted key, plain(default), documentation)`` for every key of ``cls``."""
    rows = []

    def walk(cls, prefix):
        inst = cls()
        for f in dataclasses.fields(cls):
            sub = _subsection(f)
            if sub is not None:
                walk(sub, f"{prefix}{f.name}.")
            else:
                rows.append((prefix + f.name, plain(getattr(inst, f.name)),
                             f.metadata.get("doc", "")))

    walk(cls, "")
    return rows


def read_yaml(path):
    """The parsed YAML file (None when empty); ConfigError (``.key`` None) if unreadable."""
    try:
        with open(path, encoding="utf-8") as fh:
            return yaml.safe_load(fh)
    except OSError as exc:
        raise ConfigError(f"cannot read config file {os.fspath(path)!r}: "
                          f"{exc.strerror or exc}", value=os.fspath(path)) from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"config file {os.fspath(path)!r} is not valid YAML: {exc}",
                          value=os.fspath(path)) from None
