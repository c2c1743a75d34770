"""Campaign configuration: a validated, nested, hashable description of one simulation run.

A configuration has five parts, each a frozen dataclass whose field defaults are the
choices of the paper (Sheldon 2014, section 3; see ``../shared/FACTS.md``)::

    seed                 root seed of every random stream
    sim.*                galaxy population, PSF, noise, shear           (SimConfig)
    fit.*                galaxy model and likelihood sampler            (FitConfig)
    estimate.*           BA14 expansion point, per-galaxy corrections   (EstimateConfig)
    run.*                task size, workers, Dask scheduler or cluster  (RunConfig)

:func:`load_config` reads YAML onto these defaults, applies ``key=value`` overrides and
validates everything: an unknown key, a value of the wrong type or a bad value raises
:class:`~pqrshear.errors.ConfigError` whose ``.key`` is the dotted key.  Without a file
:func:`load_config` gives the built-in *default campaign*: the defaults plus
:data:`DEFAULT_CAMPAIGN` (the fast sampler, a few thousand pairs), which finishes in about
a minute on two cores; ``configs/default.yaml`` lists it in full.

Two hashes identify a configuration (:meth:`Config.hash`): the *science hash* leaves out
the keys that cannot change any catalog row (``sim.n_pairs``, which a campaign may grow,
and the executor settings ``run.n_workers``, ``run.scheduler``, ``run.cluster``,
``run.progress``); a campaign directory accepts a configuration only with its science hash.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import math
import os
from dataclasses import dataclass, field
from typing import Any

import yaml

from ._validate import build as _build
from ._validate import canonical_json as _canonical
from ._validate import check_bool as _bool
from ._validate import check_choice as _choice
from ._validate import check_float as _float
from ._validate import check_fraction as _fraction
from ._validate import check_int as _int
from ._validate import check_opt_str as _opt_str
from ._validate import check_shear, describe, read_yaml, to_plain
from ._validate import config_field as _f
from ._validate import fail as _fail
from ._validate import merge as _merge
from .errors import ConfigError
from .gmix.pixel import PIXEL_POINTS

__all__ = [
    "Config",
    "SimConfig",
    "FitConfig",
    "IsampleConfig",
    "EstimateConfig",
    "RunConfig",
    "DEFAULT_CAMPAIGN",
    "EXECUTOR_KEYS",
    "load_config",
    "config_from_dict",
    "parse_override",
    "apply_overrides",
    "describe_defaults",
]

MODELS = ("exp", "dev", "gauss")
BACKENDS = ("mixture", "galsim")
SAMPLERS = ("emcee", "ensemble", "isample")
EXPANSIONS = ("zero", "truth", "iterate")
CORRECTIONS = (None, "jackknife")
#: fit flags that make an object unusable by default (as ``GalaxyFit.usable``): no samples
DROP_FLAGS = ("BAD_INPUT", "NO_PSF", "PSF_FIT_FAILED", "SAMPLER_FAILED", "EXCEPTION")

#: keys that cannot change a catalog row; left out of the science hash
EXECUTOR_KEYS = ("sim.n_pairs", "run.n_workers", "run.scheduler", "run.cluster", "run.progress")

#: keys added after campaigns were committed, with the value that reproduces those
#: campaigns: at that value a key is left out of :meth:`Config.hash`, so committed runs
#: keep their hash and can still be resumed and extended
HASH_NEUTRAL: dict[str, Any] = {"fit.pixel_integration": 0}

#: overrides of the defaults that make the built-in default campaign (``pqrshear run``)
DEFAULT_CAMPAIGN: dict[str, Any] = {
    "sim": {"n_pairs": 4000, "s2n": 50.0, "noise_cancel": True},
    "fit": {"sampler": "isample"},
    "run": {"pairs_per_task": 50},
}


# --------------------------------------------------------------------------- validators
# _fail, _int, _float, _choice, _bool, _opt_str and _f are pqrshear._validate's (shared
# with pqrshear.data.config)

def _shear(key, v):
    return check_shear(key, v, "[g1, g2]", "|shear|")


def _flag_list(key, v):
    from .flags import FLAGS

    if not isinstance(v, (list, tuple)):
        _fail(key, "must be a list of flag names", v)
    for i, name in enumerate(v):
        if name not in FLAGS:
            _fail(f"{key}[{i}]", f"unknown flag (known: {', '.join(FLAGS)})", name)
    return tuple(v)


def _mapping(key, v):
    if not isinstance(v, dict):
        _fail(key, "must be a mapping", v)
    for k in v:
        if not isinstance(k, str):
            _fail(f"{key}.{k}", "keys must be strings", k)
    return v


def _cluster(key, v):
    """``run.cluster``: null or {class, kwargs, adapt, scale} (a dask-jobqueue cluster)."""
    if v is None:
        return None
    v = _mapping(key, v)
    known = {"class", "kwargs", "adapt", "scale"}
    for k in v:
        if k not in known:
            _fail(f"{key}.{k}", f"unknown key (known: {', '.join(sorted(known))})", v[k])
    if "class" not in v:
        _fail(f"{key}.class", "is required (e.g. dask_jobqueue.SLURMCluster)", None)
    cls = v["class"]
    if not (isinstance(cls, str) and "." in cls.strip(". ")):
        _fail(f"{key}.class", "must be a dotted import path like dask_jobqueue.SLURMCluster", cls)
    out = {"class": cls, "kwargs": copy.deepcopy(_mapping(f"{key}.kwargs", v.get("kwargs", {})))}
    adapt = v.get("adapt")
    if adapt is not None:
        adapt = _mapping(f"{key}.adapt", adapt)
        for k in adapt:
            if k not in ("minimum", "maximum"):
                _fail(f"{key}.adapt.{k}", "unknown key (known: minimum, maximum)", adapt[k])
        lo = _int(f"{key}.adapt.minimum", adapt.get("minimum", 0), 0)
        hi = _int(f"{key}.adapt.maximum", adapt.get("maximum", max(lo, 1)), 1)
        if hi < lo:
            _fail(f"{key}.adapt.maximum", "must be >= adapt.minimum", hi)
        adapt = {"minimum": lo, "maximum": hi}
    scale = v.get("scale")
    if scale is not None:
        scale = _int(f"{key}.scale", scale, 1)
    if adapt is not None and scale is not None:
        _fail(f"{key}.scale", "give adapt or scale, not both", scale)
    out["adapt"] = adapt
    out["scale"] = scale
    return out


# --------------------------------------------------------------------------- sections
@dataclass(frozen=True)
class SimConfig:
    """``sim``: the simulated ring-pair population (paper section 3)."""

    model: str = _f("exp", "galaxy profile: exp (Sersic n=1), dev (n=4) or gauss",
                    lambda k, v: _choice(k, v, MODELS))
    backend: str = _f("mixture", "renderer: mixture (Gaussian mixtures, nsub x nsub "
                      "sub-pixels; the paper's) or galsim (true Sersic, exact pixel)",
                      lambda k, v: _choice(k, v, BACKENDS))
    n_pairs: int = _f(10000, "number of ring pairs (2 objects each); may grow for an "
                      "existing campaign, which extends it", lambda k, v: _int(k, v, 1))
    s2n: float = _f(50.0, "matched S/N of the mean, round galaxy; 'inf' for no noise "
                    "(the paper's grid is 10 ... 1000)",
                    lambda k, v: _float(k, v, positive=True, allow_inf=True))
    shear: tuple = _f((0.08, 0.0), "constant reduced shear [g1, g2] applied to both "
                      "members", _shear)
    T_mean: float = _f(4.0, "mean of the log-normal T = <x^2>+<y^2> (pixels^2); 4 gives "
                       "post-PSF FWHM about 1.2 x PSF FWHM",
                       lambda k, v: _float(k, v, positive=True))
    T_scatter: float = _f(0.3, "fractional scatter (sd/mean) of T",
                          lambda k, v: _float(k, v, minimum=0.0))
    flux_mean: float = _f(100.0, "mean of the log-normal flux",
                          lambda k, v: _float(k, v, positive=True))
    flux_sd: float = _f(30.0, "standard deviation of the log-normal flux",
                        lambda k, v: _float(k, v, minimum=0.0))
    cen_sigma: float = _f(0.1, "sigma of the Gaussian centre offsets (pixels), each axis",
                          lambda k, v: _float(k, v, minimum=0.0))
    shape_sigma: float = _f(0.3, "sigma of the BA14 shape prior P0 (truth and estimator)",
                            lambda k, v: _float(k, v, positive=True))
    psf_T: float = _f(4.0, "T = 2 sigma^2 of the round Gaussian PSF (pixels^2); 4 is "
                      "sigma = sqrt(2) px", lambda k, v: _float(k, v, positive=True))
    nsub: int = _f(16, "sub-pixels per axis of the mixture renderer",
                   lambda k, v: _int(k, v, 1))
    stamp_nsigma: float = _f(5.0, "stamp half-size in sigma of the mean convolved galaxy",
                             lambda k, v: _float(k, v, positive=True))
    stamp_size: int | None = _f(None, "stamp side in pixels; null = from stamp_nsigma",
                                lambda k, v: None if v is None else _int(k, v, 3))
    noise_cancel: bool = _f(False, "second member's noise = first member's rotated by 90 "
                            "degrees (cancels the pair's noise-driven scatter)", _bool)
    size_under_shear: str = _f("T", "T: the drawn T is the sheared galaxy's trace, the "
                               "fitted parameter (the paper's); area: the shear keeps the "
                               "area (then the T prior mismatches at low S/N)",
                               lambda k, v: _choice(k, v, ("T", "area")))


@dataclass(frozen=True)
class IsampleConfig:
    """``fit.isample``: the importance sampler (LM start, Student-t proposal)."""

    n_samples: int = _f(1000, "importance samples per galaxy (with the jackknife correction "
                        "the ratio bias at 1000 is below 1e-4, docs: estimate.correction)",
                        lambda k, v: _int(k, v, 2))
    df: float = _f(4.0, "degrees of freedom of the Student-t proposal",
                   lambda k, v: _float(k, v, positive=True))
    scale: float = _f(1.2, "proposal scale matrix = scale^2 x the LM covariance",
                      lambda k, v: _float(k, v, positive=True))
    defensive: float = _f(0.1, "weight of the proposal's defensive component, uniform in g "
                          "on the disk (0.5 when the LM shape is at the boundary)",
                          lambda k, v: _fraction(k, v))


@dataclass(frozen=True)
class FitConfig:
    """``fit``: the galaxy model fitted and the likelihood sampler (paper section 4)."""

    model: str | None = _f(None, "model fitted; null = sim.model (the paper fits the true "
                           "family)", lambda k, v: None if v is None else _choice(k, v, MODELS))
    sampler: str = _f("emcee", "likelihood sampler: emcee (the paper's), ensemble (the same "
                      "MCMC compiled) or isample (fast importance sampling)",
                      lambda k, v: _choice(k, v, SAMPLERS))
    nwalkers: int = _f(80, "emcee walkers", lambda k, v: _int(k, v, 2))
    burnin: int = _f(400, "emcee burn-in steps per walker", lambda k, v: _int(k, v, 0))
    nstep: int = _f(200, "emcee steps per walker kept as samples", lambda k, v: _int(k, v, 1))
    a: float = _f(2.0, "emcee stretch-move scale a", lambda k, v: _float(k, v, minimum=1.0))
    psf_ngauss: int = _f(1, "Gaussians of the PSF fit (1 in the paper)",
                         lambda k, v: _int(k, v, 1))
    pixel_integration: int = _f(0, "points per axis approximating the pixel's box response "
                                "in the PSF (pqrshear.gmix.pixel): 0 = the paper's "
                                "pixel-centre models, 2 or 3 (4 or 9 PSF copies, about 3 or "
                                "6.5 times the time per galaxy)",
                                lambda k, v: _choice(k, v, PIXEL_POINTS))
    isample: IsampleConfig = field(default_factory=IsampleConfig,
                                   metadata={"doc": "importance-sampler settings"})


@dataclass(frozen=True)
class EstimateConfig:
    """``estimate``: the BA14 ensemble estimate (paper sections 2 and 4)."""

    expand: str = _f("truth", "expansion shear: zero, truth (the paper's) or iterate",
                     lambda k, v: _choice(k, v, EXPANSIONS))
    stencil_step: float = _f(0.01, "spacing of the 3x3 stencil of expansion points around "
                             "the true shear (used by expand=iterate)",
                             lambda k, v: _float(k, v, positive=True))
    max_iter: int = _f(20, "iterations of expand=iterate at most", lambda k, v: _int(k, v, 1))
    tol: float = _f(1e-10, "expand=iterate stops when a step is shorter than tol",
                    lambda k, v: _float(k, v, positive=True))
    correction: str | None = _f("jackknife", "per-galaxy ratio-bias correction of Q/P: "
                                "jackknife (default; removes the O(1/n_samples) bias) or "
                                "null (the paper's plain means)",
                                lambda k, v: _choice(k, v, CORRECTIONS))
    n_groups: int = _f(10, "sample groups of the per-galaxy jackknife correction",
                       lambda k, v: _int(k, v, 2))
    drop_flags: tuple = _f(list(DROP_FLAGS), "fit flags that drop an object's ring pair (an "
                          "object without samples is always dropped)", _flag_list)
    blocks_per_task: int = _f(10, "jackknife blocks of pairs stored per task",
                              lambda k, v: _int(k, v, 1))
    max_jackknife_groups: int = _f(1000, "blocks are merged into at most this many "
                                   "jackknife groups", lambda k, v: _int(k, v, 2))


@dataclass(frozen=True)
class RunConfig:
    """``run``: how the work is split and where it runs (never changes a catalog row)."""

    pairs_per_task: int = _f(100, "ring pairs per task (one FITS catalog each)",
                             lambda k, v: _int(k, v, 1))
    n_workers: int | None = _f(None, "local worker processes; null = all usable cores; "
                               "1 = run in this process",
                               lambda k, v: None if v is None else _int(k, v, 1))
    scheduler: str | None = _f(None, "address of a running Dask scheduler, e.g. "
                               "tcp://host:8786", _opt_str)
    cluster: dict | None = _f(None, "a Dask cluster as data: {class: dask_jobqueue.SLURMCluster,"
                              " kwargs: {...}, adapt: {minimum, maximum} or scale: N}",
                              _cluster)
    progress: bool = _f(True, "show a progress bar (only on a terminal)", _bool)
    measure: str | None = _f(None, "'module:function' measuring one ring pair; null = the "
                             "built-in simulate-and-fit (pqrshear.campaign.task.measure_pair)",
                             _opt_str)


@dataclass(frozen=True)
class Config:
    """A complete, validated campaign configuration.

    Build with :func:`load_config` or :func:`config_from_dict`; never mutate (use
    :meth:`replace` or :func:`apply_overrides`).
    """

    seed: int = _f(314159, "root seed; task k uses SeedSequence(seed, spawn_key=(k,))",
                   lambda k, v: _int(k, v, 0))
    sim: SimConfig = field(default_factory=SimConfig, metadata={"doc": "simulation"})
    fit: FitConfig = field(default_factory=FitConfig, metadata={"doc": "fitting"})
    estimate: EstimateConfig = field(default_factory=EstimateConfig,
                                     metadata={"doc": "shear estimate"})
    run: RunConfig = field(default_factory=RunConfig, metadata={"doc": "execution"})

    @property
    def fit_model(self) -> str:
        """The model fitted (``fit.model``, or ``sim.model`` when that is null)."""
        return self.fit.model or self.sim.model

    def get(self, key: str):
        """The value of a dotted key, e.g. ``cfg.get("sim.s2n")``."""
        obj = self
        for part in key.split("."):
            if not dataclasses.is_dataclass(obj) or part not in _field_names(type(obj)):
                raise ConfigError(f"unknown config key '{key}'", value=key, key=key)
            obj = getattr(obj, part)
        return obj

    def to_dict(self) -> dict:
        """Plain nested dict (lists, not tuples; ``inf`` as the string ``'inf'``)."""
        return _to_plain(self)

    def to_yaml(self) -> str:
        """The resolved configuration as YAML (round-trips through :func:`config_from_dict`)."""
        return yaml.safe_dump(self.to_dict(), sort_keys=False, default_flow_style=False)

    def hash(self, science: bool = True) -> str:
        """A stable 16-hex-digit hash of the configuration.

        Parameters
        ----------
        science : bool
            Leave out :data:`EXECUTOR_KEYS` (the default): configurations with equal science
            hashes produce identical catalog rows for the tasks they share.
        """
        d = self.science_dict() if science else self.to_dict()
        for key, neutral in HASH_NEUTRAL.items():
            sec, name = key.split(".")
            if d[sec].get(name) == neutral:
                d[sec].pop(name)
        return hashlib.sha256(_canonical(d).encode()).hexdigest()[:16]

    def science_dict(self) -> dict:
        """:meth:`to_dict` without :data:`EXECUTOR_KEYS` (what every catalog stores)."""
        d = self.to_dict()
        for key in EXECUTOR_KEYS:
            sec, name = key.split(".")
            d[sec].pop(name)
        return d

    def science_json(self) -> str:
        """Canonical JSON of :meth:`science_dict` (sorted keys, no spaces); its hash is
        :meth:`hash`."""
        return _canonical(self.science_dict())

    def replace(self, **overrides) -> Config:
        """A new validated config with dotted-key overrides: ``cfg.replace(**{"sim.s2n": 10})``."""
        return apply_overrides(self, overrides)


def _field_names(cls):
    return [f.name for f in dataclasses.fields(cls)]


def _to_plain(obj):
    return to_plain(obj, inf_as_text=True)


# --------------------------------------------------------------------------- building
# _build and _merge are pqrshear._validate's
def _cross_check(cfg: Config) -> Config:
    reach = math.hypot(*cfg.sim.shear) + math.sqrt(2.0) * cfg.estimate.stencil_step
    if reach >= 1.0:
        _fail("estimate.stencil_step", "the stencil around sim.shear leaves |s| < 1",
              cfg.estimate.stencil_step)
    if cfg.run.scheduler is not None and cfg.run.cluster is not None:
        _fail("run.cluster", "give run.scheduler or run.cluster, not both", "both set")
    if cfg.run.measure is not None and ":" not in cfg.run.measure:
        _fail("run.measure", "must look like 'package.module:function'", cfg.run.measure)
    return cfg


def config_from_dict(data: dict | None, base: dict | None = None) -> Config:
    """Validate a nested dict (e.g. parsed YAML) laid over ``base`` (default: the defaults).

    Parameters
    ----------
    data : dict or None
        Values to set; missing keys keep their defaults.
    base : dict, optional
        A nested dict applied before ``data`` (e.g. :data:`DEFAULT_CAMPAIGN`).

    Returns
    -------
    Config

    Raises
    ------
    ConfigError
        Unknown key, wrong type or bad value; ``.key`` is the dotted key.
    """
    merged = _merge(copy.deepcopy(base or {}), copy.deepcopy(data or {}), "")
    return _cross_check(_build(Config, merged, ""))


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
    try:
        value = yaml.safe_load(raw) if raw.strip() else None
    except yaml.YAMLError as exc:
        raise ConfigError(f"config key '{key}': cannot parse {raw!r}: {exc}", raw, key) from None
    return key, value


def override_items(overrides) -> list[tuple[str, Any]]:
    """``(dotted key, value)`` pairs of a mapping, or of ``key=value`` strings and pairs."""
    if isinstance(overrides, dict):
        return list(overrides.items())
    return [parse_override(o) if isinstance(o, str) else tuple(o) for o in overrides]


def _set_dotted(data: dict, key: str, value):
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


def apply_overrides(cfg: Config, overrides) -> Config:
    """A new config with overrides applied and validated.

    Parameters
    ----------
    cfg : Config
    overrides : mapping or iterable
        ``{"sim.s2n": 10}`` or ``["sim.s2n=10", ...]`` (strings parsed by
        :func:`parse_override`).
    """
    data = cfg.to_dict()
    for key, value in override_items(overrides):
        _set_dotted(data, key, value)
    return config_from_dict(data)


def load_config(path: str | os.PathLike | None = None, overrides=()) -> Config:
    """Read a YAML configuration (or the default campaign) and apply overrides.

    Parameters
    ----------
    path : path-like or None
        YAML file laid over the defaults; None gives the built-in default campaign
        (defaults plus :data:`DEFAULT_CAMPAIGN`).
    overrides : iterable of str or mapping
        ``key=value`` strings (``--set``) or a ``{dotted key: value}`` mapping.

    Returns
    -------
    Config

    Raises
    ------
    ConfigError
        The file is missing or not YAML (``.key`` is None) or a key or value is bad.
    """
    if path is None:
        cfg = config_from_dict({}, base=DEFAULT_CAMPAIGN)
    else:
        cfg = config_from_dict(read_yaml(path))
    if overrides:
        cfg = apply_overrides(cfg, overrides)
    return cfg


def describe_defaults() -> list[tuple[str, Any, str]]:
    """``(dotted key, default, documentation)`` for every key, in schema order."""
    return describe(Config, _to_plain)
