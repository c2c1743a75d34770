"""The configuration machinery: value validators, the dataclass plumbing, safe YAML.

A configuration is a tree of frozen dataclasses whose fields carry a documentation string
and a validator ``check(key, value) -> value`` in their metadata (:func:`config_field`).
The validators raise :class:`~pqrshear.errors.ConfigError` naming the dotted key; the
helpers below build a tree from nested dicts, flatten it back, hash it, list its keys and
apply ``key=value`` overrides.  Nothing here knows a schema (:mod:`.sections`,
:mod:`pqrshear.config.campaign`, :mod:`pqrshear.config.measure`).

A configuration file is data.  :func:`read_yaml` parses YAML with the safe loader (no
``!!python`` tags), refuses aliases (the "billion laughs" expansion), bounds nesting depth
and file size, and turns every problem (unreadable, not UTF-8, not YAML) into a
:class:`~pqrshear.errors.ConfigError` that names the file.
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import hashlib
import json
import math
import os
import re
from dataclasses import field
from typing import Any

import yaml

from ..errors import ConfigError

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
    "parse_override",
    "override_items",
    "set_dotted",
    "MAX_CONFIG_BYTES",
    "MAX_DEPTH",
]

#: largest configuration file read (bytes)
MAX_CONFIG_BYTES = 1 << 20
#: deepest nesting of mappings and lists accepted in a configuration
MAX_DEPTH = 32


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


#: a number in exponent notation that PyYAML (YAML 1.1) leaves a string: without a dot,
#: or with one but no sign in the exponent (1e-6, 1.5e3)
_YAML11_EXPONENT = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)[eE][+-]?[0-9]+")


def check_float(key, v, minimum=None, positive=False, allow_inf=False, optional=False,
                maximum=None):
    """A finite number as float (``allow_inf``: also +inf or the string 'inf'; ``optional``:
    also None), at least ``minimum`` and at most ``maximum`` where given."""
    if v is None and optional:
        return None
    if isinstance(v, str) and _YAML11_EXPONENT.fullmatch(v):
        # YAML 1.1 (PyYAML) reads 1e-6 without a dot as a string
        if math.isinf(float(v)):
            fail(key, "is out of the range of a float", v)
        v = float(v)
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
    if maximum is not None and x > maximum:
        fail(key, f"must be <= {maximum}", v)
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
    unknown = _unknown_keys(cls, data, prefix)
    if unknown:
        parts = []
        for key, section, known in unknown:
            close = difflib.get_close_matches(key.rpartition(".")[2], known, n=1)
            hint = f"did you mean '{section}{close[0]}'?" if close else \
                f"known in {section.rstrip('.') or 'the top level'}: {', '.join(known)}"
            parts.append(f"'{shown_key(key)}' ({hint})")
        first = unknown[0][0]
        raise ConfigError(f"unknown config key{'s' if len(parts) > 1 else ''} "
                          + "; ".join(parts), value=get_dotted(data, first[len(prefix):]),
                          key=first)
    kwargs = {}
    for name, f in names.items():
        key = prefix + name
        sub = _subsection(f)
        if sub is not None:
            kwargs[name] = build(sub, data.get(name), key + ".")
        elif name in data:
            kwargs[name] = f.metadata["check"](key, data[name])
    return cls(**kwargs)


def shown_key(key) -> str:
    """A key as it may be printed: escapes for control characters (ANSI sequences ...)."""
    key = str(key)
    return key if key.isprintable() else ascii(key)[1:-1]


def _unknown_keys(cls, data, prefix) -> list[tuple[str, str, list[str]]]:
    """``(dotted key, section prefix, known names)`` of every unknown key below ``data``."""
    if not isinstance(data, dict):
        return []
    names = {f.name: f for f in dataclasses.fields(cls)}
    out = []
    for key in data:
        if key not in names:
            out.append((f"{prefix}{key}", prefix, list(names)))
        else:
            sub = _subsection(names[key])
            if sub is not None:
                out += _unknown_keys(sub, data[key], f"{prefix}{key}.")
    return out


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


class _DataLoader(yaml.SafeLoader):
    """The safe loader without aliases and with bounded nesting."""

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise yaml.YAMLError(f"aliases (*{event.anchor}) are not allowed in "
                                 f"configuration files{event.start_mark}")
        depth = getattr(self, "_depth", 0) + 1
        if depth > MAX_DEPTH:
            raise yaml.YAMLError(f"nesting deeper than {MAX_DEPTH} levels"
                                 f"{self.peek_event().start_mark}")
        self._depth = depth
        try:
            return super().compose_node(parent, index)
        finally:
            self._depth = depth - 1


    def construct_mapping(self, node, deep=False):
        seen = {}
        for key_node, _value in node.value:
            if isinstance(key_node, yaml.ScalarNode):
                key = self.construct_object(key_node, deep=True)
                try:
                    if key in seen:
                        raise yaml.YAMLError(
                            f"duplicate key {key!r} (lines {seen[key] + 1} and "
                            f"{key_node.start_mark.line + 1}): the last would silently win")
                    seen[key] = key_node.start_mark.line
                except TypeError:  # an unhashable key: the base class says so
                    pass
        return super().construct_mapping(node, deep=deep)


def parse_yaml_text(text: str, where: str = "<text>"):
    """Parse YAML configuration text (see :func:`read_yaml`); ConfigError on any problem."""
    try:
        return yaml.load(text, Loader=_DataLoader)  # noqa: S506 - a safe loader subclass
    except yaml.YAMLError as exc:
        raise ConfigError(f"{where} is not a valid configuration: {exc}", value=where) from None
    except RecursionError:
        raise ConfigError(f"{where}: nesting too deep", value=where) from None


def read_yaml(path):
    """The parsed YAML file (None when empty); ConfigError (``.key`` None) if unusable.

    Unreadable files, files over :data:`MAX_CONFIG_BYTES`, text that is not UTF-8, invalid
    YAML, ``!!python`` tags, aliases and nesting deeper than :data:`MAX_DEPTH` are refused
    with a message naming the file.
    """
    where = repr(os.fspath(path))
    try:
        size = os.path.getsize(path)
        if size > MAX_CONFIG_BYTES:
            raise ConfigError(f"config file {where} is {size} bytes; the limit is "
                              f"{MAX_CONFIG_BYTES}", value=os.fspath(path))
        with open(path, "rb") as fh:
            raw = fh.read(MAX_CONFIG_BYTES + 1)
    except OSError as exc:
        raise ConfigError(f"cannot read config file {where}: {exc.strerror or exc}",
                          value=os.fspath(path)) from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"config file {where} is not UTF-8 text (byte {exc.start}: "
                          f"{raw[exc.start:exc.start + 1]!r})", value=os.fspath(path)) from None
    return parse_yaml_text(text, f"config file {where}")


def parse_override(text: str) -> tuple[str, Any]:
    """Split ``"key=value"``; the value is parsed as a YAML scalar or flow collection.

    ``"sim.s2n=inf"`` gives ``("sim.s2n", "inf")`` (accepted as infinity by ``sim.s2n``),
    ``"sim.shear=[0.02, 0]"`` a list, ``"fit.model=null"`` None.
    """
    if not isinstance(text, str) or "=" not in text:
        raise ConfigError(f"override must look like key=value; got {text!r}", text, None)
    key, _, raw = text.partition("=")
    key = key.strip()
    if not key:
        raise ConfigError(f"override has an empty key: {text!r}", text, None)
    value = parse_yaml_text(raw, f"--set {key}") if raw.strip() else None
    return key, value


def override_items(overrides) -> list[tuple[str, Any]]:
    """``(dotted key, value)`` pairs of a mapping, or of ``key=value`` strings and pairs."""
    if isinstance(overrides, dict):
        return list(overrides.items())
    return [parse_override(o) if isinstance(o, str) else tuple(o) for o in overrides]


def set_dotted(data: dict, key: str, value) -> None:
    """Set ``data[a][b][c] = value`` for ``key = "a.b.c"`` (creating sections)."""
    parts = key.split(".")
    node = data
    for i, part in enumerate(parts[:-1]):
        nxt = node.get(part)
        if nxt is None:
            nxt = node[part] = {}
        elif not isinstance(nxt, dict):
            raise ConfigError(f"config key '{'.'.join(parts[: i + 1])}' is not a section",
                              value=key, key=key)
        node = nxt
    node[parts[-1]] = value


def get_dotted(data: dict, key: str, default=None):
    """``data[a][b][c]`` for ``key = "a.b.c"``, or ``default``."""
    node = data
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            return default
        node = node[part]
    return node


def pop_dotted(data: dict, key: str, default=None):
    """Remove and return ``data[a][b][c]`` (``default`` when absent)."""
    parts = key.split(".")
    node = data
    for part in parts[:-1]:
        node = node.get(part) if isinstance(node, dict) else None
        if not isinstance(node, dict):
            return default
    return node.pop(parts[-1], default) if isinstance(node, dict) else default


class ConfigTree:
    """Behaviour every command's configuration shares (mixed into frozen dataclasses).

    Subclasses set :attr:`COMMAND` (``"campaign"``, ``"measure"``), :attr:`PROFILE` (the
    command's own defaults laid over the schema's) and :attr:`EXECUTOR_KEYS` (keys that
    cannot change a catalog row, left out of the science hash), and implement
    :meth:`_cross_check`.
    """

    COMMAND = ""
    PROFILE: dict = {}
    EXECUTOR_KEYS: tuple = ()

    def get(self, key: str):
        """The value of a dotted key, e.g. ``cfg.get("fit.sampler")``."""
        obj = self
        for part in key.split("."):
            if not dataclasses.is_dataclass(obj) or part not in {
                    f.name for f in dataclasses.fields(obj)}:
                raise ConfigError(f"unknown config key '{key}'", value=key, key=key)
            obj = getattr(obj, part)
        return obj

    def to_dict(self) -> dict:
        """Plain nested dict (lists, not tuples; ``inf`` as the string ``'inf'``)."""
        return to_plain(self, inf_as_text=True)

    def to_yaml(self) -> str:
        """The resolved configuration as YAML (round-trips through the loader)."""
        return yaml.safe_dump(self.to_dict(), sort_keys=False, default_flow_style=False)

    def science_dict(self) -> dict:
        """:meth:`to_dict` without :attr:`EXECUTOR_KEYS` (what every catalog stores)."""
        d = self.to_dict()
        for key in self.EXECUTOR_KEYS:
            pop_dotted(d, key)
        return d

    def science_json(self) -> str:
        """Canonical JSON of :meth:`science_dict` (sorted keys, no spaces)."""
        return canonical_json(self.science_dict())

    def _hash_dict(self, science: bool) -> dict:
        return self.science_dict() if science else self.to_dict()

    def hash(self, science: bool = True) -> str:
        """16 hex digits identifying the configuration.

        Parameters
        ----------
        science : bool
            Leave out :attr:`EXECUTOR_KEYS` (the default): configurations with equal
            science hashes produce identical catalog rows for the work they share.
        """
        return hashlib.sha256(canonical_json(self._hash_dict(science)).encode()).hexdigest()[:16]

    def replace(self, overrides=None, **kw):
        """A new validated config with dotted-key overrides.

        ``cfg.replace({"fit.model": "dev"})``, ``cfg.replace(["fit.model=dev"])`` or
        ``cfg.replace(**{"fit.model": "dev"})``.
        """
        items = override_items(overrides or {}) + list(kw.items())
        data = self.to_dict()
        for key, value in items:
            set_dotted(data, key, value)
        return type(self).from_dict(data, profile=False)

    @classmethod
    def from_dict(cls, data: dict | None, profile: bool = True, overrides=()):
        """Validate a nested dict (e.g. parsed YAML) laid over the defaults.

        Parameters
        ----------
        data : dict or None
            Values to set; missing keys keep their defaults.
        profile : bool
            Lay :attr:`PROFILE` (the command's own defaults) under ``data``.
        overrides : iterable of str or mapping
            ``key=value`` strings or ``{dotted key: value}``, applied last.

        Raises
        ------
        ConfigError
            Unknown key, wrong type or bad value; ``.key`` is the dotted key.
        """
        from .compat import upgrade

        base = copy.deepcopy(cls.PROFILE) if profile else {}
        if data is not None and not isinstance(data, dict):
            fail("<top level>", "must be a mapping", data)
        merged = merge(base, upgrade(data or {}, cls.COMMAND), "")
        over = {}
        for key, value in override_items(overrides):
            set_dotted(over, key, value)
        merged = merge(merged, upgrade(over, cls.COMMAND), "")
        return build(cls, merged, "")._cross_check()

    @classmethod
    def describe(cls) -> list[tuple[str, Any, str]]:
        """``(dotted key, default this command uses, documentation)`` for every key."""
        inst = cls.from_dict({})
        rows = []
        for key, _default, doc in describe(cls, lambda x: to_plain(x, inf_as_text=True)):
            rows.append((key, to_plain(inst.get(key), inf_as_text=True), doc))
        return rows

    def _cross_check(self):  # pragma: no cover - abstract
        return self
