"""Configuration of ``pqrshear measure``: a validated, hashable description of one measurement.

Six parts, each a frozen dataclass whose defaults are the paper's choices (Sheldon 2014,
section 3) where the paper makes one::

    seed          root seed; object k of the input draws from SeedSequence(seed, spawn_key=(k,))
    fit.*         galaxy model, likelihood sampler and its settings          (FitSection)
    prior.*       centre, size and flux priors, BA14 shape-prior width        (PriorSection)
    estimate.*    expansion shear, stencil spacing, per-galaxy correction     (EstimateSection)
    input.*       which MEDS cutout, neighbour masking                        (InputSection)
    run.*         chunk size, workers, Dask scheduler or cluster, progress    (RunSection)

Not the paper's: the per-galaxy jackknife correction of the ratio bias is on by default, with
1000 importance samples (the campaign defaults; :mod:`pqrshear.estimate.pergalaxy`).

Units.  Every prior is in the units of the stamps' Jacobians (sky units, e.g. arcsec and
arcsec^2 when the Jacobian maps pixels to arcsec).  The defaults are the paper's, for unit
pixel scale (``T_mean = 4``, ``flux_mean = 100``, ``cen_sigma = 0.1``); real data need their
own, set by hand or with ``pqrshear fit-prior`` (whose output is a ``prior:`` section of this
file).  ``T_mean: null`` (or ``flux_mean: null``, ``cen_sigma: null``) removes that prior.

:func:`load_measure_config` reads YAML over the defaults, applies ``key=value`` overrides and
validates everything; a bad key or value raises :class:`~pqrshear.errors.ConfigError` whose
``.key`` is the dotted key.  :meth:`MeasureConfig.hash` leaves out ``run.*``, which cannot
change a catalog row (every object has its own random stream).
"""

from __future__ import annotations

import copy
import hashlib
import math
from dataclasses import dataclass, field
from typing import Any

import yaml

from .._validate import build as _build
from .._validate import (
    canonical_json,
    check_choice,
    check_float,
    check_int,
    check_shear,
    describe,
    read_yaml,
    to_plain,
)
from .._validate import check_bool as _bool
from .._validate import check_fraction as _fraction
from .._validate import check_opt_str as _opt_str
from .._validate import config_field as _f
from .._validate import fail as _fail
from .._validate import merge as _merge
from ..config import override_items
from ..errors import ConfigError
from ..gmix.pixel import PIXEL_POINTS

__all__ = [
    "MeasureConfig",
    "FitSection",
    "PriorSection",
    "EstimateSection",
    "InputSection",
    "RunSection",
    "load_measure_config",
    "measure_config_from_dict",
    "describe_measure_keys",
]

MODELS = ("exp", "dev", "gauss")
SAMPLERS = ("isample", "emcee", "ensemble")
CORRECTIONS = (None, "jackknife")


# --------------------------------------------------------------------------- validators
# The checks are pqrshear._validate's (shared with pqrshear.config); here the keyed ones
# are wrapped as factories of check(key, value).  _fail, _bool, _opt_str, _f: imported.
def _int(minimum=None, maximum=None):
    def check(key, v):
        return check_int(key, v, minimum, maximum)
    return check



def _float(positive=False, minimum=None, optional=False):
    def check(key, v):
        return check_float(key, v, minimum, positive, optional=optional)
    return check


def _choice(choices):
    def check(key, v):
        return check_choice(key, v, choices)
    return check


def _shear(key, v):
    return check_shear(key, v, "[s1, s2]", "|s|")


def _cluster(key, v):
    if v is None:
        return None
    if not isinstance(v, dict):
        _fail(key, "must be a mapping {class, kwargs, adapt or scale} or null", v)
    known = ("class", "kwargs", "adapt", "scale")
    for k in v:
        if k not in known:
            _fail(f"{key}.{k}", f"unknown key (known: {', '.join(known)})", v[k])
    cls = v.get("class")
    if not (isinstance(cls, str) and "." in cls.strip(". ")):
        _fail(f"{key}.class", "must be a dotted import path like dask_jobqueue.SLURMCluster",
              cls)
    for k in ("kwargs", "adapt"):
        if v.get(k) is not None and not isinstance(v[k], dict):
            _fail(f"{key}.{k}", "must be a mapping", v[k])
    if v.get("adapt") is not None and v.get("scale") is not None:
        _fail(f"{key}.scale", "give adapt or scale, not both", v["scale"])
    if v.get("scale") is not None:
        _int(1)(f"{key}.scale", v["scale"])
    return {"class": cls, "kwargs": copy.deepcopy(v.get("kwargs") or {}),
            "adapt": copy.deepcopy(v.get("adapt")), "scale": v.get("scale")}


def _section(cls, doc):
    return field(default_factory=cls, metadata={"doc": doc})


# --------------------------------------------------------------------------- sections
@dataclass(frozen=True)
class FitSection:
    """``fit``: the galaxy model fitted and the likelihood sampler."""

    model: str = _f("exp", "galaxy model fitted: exp, dev or gauss", _choice(MODELS))
    sampler: str = _f("isample", "likelihood sampler: isample (importance sampling around "
                      "the LM fit, fast), ensemble (the paper's affine-invariant MCMC, "
                      "compiled) or emcee (the same with the emcee package)",
                      _choice(SAMPLERS))
    psf_ngauss: int = _f(1, "Gaussians fitted to each PSF image (1 in the paper)",
                         _int(1, 3))
    pixel_integration: int = _f(2, "points per axis approximating the pixel's box response "
                                "in the PSF (pqrshear.gmix.pixel): 2 (default; removes the "
                                "paper's pixel approximation, -7e-4 in m, at about 3 times "
                                "the time per galaxy), 3, or 0 = the paper's pixel-centre "
                                "models",
                                _choice(PIXEL_POINTS))
    n_samples: int = _f(1000, "isample: importance samples per galaxy (with the jackknife "
                        "correction the ratio bias at 1000 is below 1e-4)", _int(2))
    df: float = _f(4.0, "isample: degrees of freedom of the Student-t proposal",
                   _float(positive=True))
    scale: float = _f(1.2, "isample: proposal scale relative to the LM covariance",
                      _float(positive=True))
    defensive: float = _f(0.1, "isample: weight of the proposal's defensive component, "
                          "uniform in g on the disk (0.5 when the LM shape is at the "
                          "boundary)", _fraction)
    nwalkers: int = _f(80, "ensemble/emcee: walkers", _int(4))
    burnin: int = _f(400, "ensemble/emcee: burn-in steps per walker", _int(0))
    nstep: int = _f(200, "ensemble/emcee: steps per walker kept as samples", _int(1))
    a: float = _f(2.0, "ensemble/emcee: stretch-move scale", _float(minimum=1.0))

    def sampler_kw(self) -> dict:
        """Keyword arguments of the sampler for :func:`~pqrshear.fitting.fit_galaxy`."""
        if self.sampler == "isample":
            return {"n_samples": self.n_samples, "df": self.df, "scale": self.scale,
                    "defensive": self.defensive}
        return {"nwalkers": self.nwalkers, "burnin": self.burnin, "nstep": self.nstep,
                "a": self.a}


@dataclass(frozen=True)
class PriorSection:
    """``prior``: non-shape priors (sky units of the Jacobians) and the shape prior."""

    cen_sigma: float | None = _f(0.1, "sigma of the Gaussian prior on each centre offset "
                                 "(v, u) from the stamp's reference pixel; null: none",
                                 _float(positive=True, optional=True))
    T_mean: float | None = _f(4.0, "mean of the log-normal prior on T = <x^2>+<y^2>; "
                              "null: no T prior", _float(positive=True, optional=True))
    T_sd: float = _f(1.2, "standard deviation of the T prior", _float(positive=True))
    flux_mean: float | None = _f(100.0, "mean of the log-normal flux prior; null: none",
                                 _float(positive=True, optional=True))
    flux_sd: float = _f(30.0, "standard deviation of the flux prior", _float(positive=True))
    shape_sigma: float = _f(0.3, "sigma of the BA14 shape prior P0(g) used for P, Q, R",
                            _float(positive=True))

    def joint_prior(self):
        """The :class:`~pqrshear.priors.JointPrior` of the fits (shape slot: the BA prior)."""
        from ..priors import BAPrior, CenterPrior, JointPrior, LogNormalPrior

        return JointPrior(
            center=None if self.cen_sigma is None else CenterPrior(self.cen_sigma),
            T=None if self.T_mean is None else LogNormalPrior(self.T_mean, self.T_sd),
            flux=None if self.flux_mean is None else LogNormalPrior(self.flux_mean,
                                                                    self.flux_sd),
            shape=BAPrior(self.shape_sigma))


@dataclass(frozen=True)
class EstimateSection:
    """``estimate``: where P, Q, R are expanded."""

    expand: tuple = _f((0.0, 0.0), "expansion shear s0 [s1, s2]: centre of the 3x3 stencil "
                       "of expansion points stored for every object", _shear)
    stencil_step: float = _f(0.02, "spacing h of the stencil; pqrshear shear iterates the "
                             "expansion point on it (docs: pqrshear.data.stencil)",
                             _float(positive=True))
    correction: str | None = _f("jackknife", "per-galaxy ratio-bias correction of Q/P and "
                                "QQ^T/P^2 - R/P: jackknife (default; removes the "
                                "O(1/n_samples) bias) or null (the paper's plain means)",
                                _choice(CORRECTIONS))
    n_groups: int = _f(10, "sample groups of the jackknife correction", _int(2))


@dataclass(frozen=True)
class InputSection:
    """``input``: how stamps are read."""

    cutout: int = _f(0, "MEDS cutout index fitted (0: the coadd)", _int(0))
    mask_neighbours: bool = _f(True, "MEDS: zero weight where the seg map belongs to another "
                               "object (seg not 0 and not the object's number)", _bool)


@dataclass(frozen=True)
class RunSection:
    """``run``: how the work is split and where it runs (never changes a catalog row)."""

    chunk_size: int = _f(100, "objects per chunk (one resumable unit of work)", _int(1))
    n_workers: int | None = _f(None, "local worker processes; null: all usable cores; "
                               "1: this process", lambda k, v: None if v is None
                               else _int(1)(k, v))
    scheduler: str | None = _f(None, "address of a running Dask scheduler", _opt_str)
    cluster: dict | None = _f(None, "a Dask cluster as data {class, kwargs, adapt | scale}",
                              _cluster)
    progress: bool = _f(True, "draw a progress bar (only on a terminal)", _bool)


@dataclass(frozen=True)
class MeasureConfig:
    """A complete, validated measurement configuration (build with :func:`load_measure_config`)."""

    seed: int = _f(314159, "root seed; object k uses SeedSequence(seed, spawn_key=(k,))",
                   _int(0))
    fit: FitSection = _section(FitSection, "fitting")
    prior: PriorSection = _section(PriorSection, "priors")
    estimate: EstimateSection = _section(EstimateSection, "P, Q, R expansion")
    input: InputSection = _section(InputSection, "reading stamps")
    run: RunSection = _section(RunSection, "execution")

    def to_dict(self) -> dict:
        """Plain nested dict (lists, not tuples)."""
        return _plain(self)

    def to_yaml(self) -> str:
        """The resolved configuration as YAML (round-trips through the loader)."""
        return yaml.safe_dump(self.to_dict(), sort_keys=False, default_flow_style=False)

    def hash(self, science: bool = True) -> str:
        """16 hex digits identifying the configuration (``science``: without ``run.*``)."""
        d = self.to_dict()
        if science:
            d.pop("run")
        return hashlib.sha256(canonical_json(d).encode()).hexdigest()[:16]

    def replace(self, overrides) -> MeasureConfig:
        """A new validated config with overrides (``{"fit.model": "dev"}`` or ``["k=v"]``)."""
        return _apply(self.to_dict(), overrides)


def _plain(obj):
    return to_plain(obj)


# _build and _merge are pqrshear._validate's


def _cross_check(cfg: MeasureConfig) -> MeasureConfig:
    est = cfg.estimate
    if math.hypot(*est.expand) + math.sqrt(2.0) * est.stencil_step >= 1.0:
        _fail("estimate.stencil_step", "the stencil around estimate.expand leaves |s| < 1",
              est.stencil_step)
    if cfg.run.scheduler is not None and cfg.run.cluster is not None:
        _fail("run.cluster", "give run.scheduler or run.cluster, not both", "both set")
    return cfg


def measure_config_from_dict(data: dict | None) -> MeasureConfig:
    """Validate a nested dict (e.g. parsed YAML) laid over the defaults.

    Raises
    ------
    ConfigError
        Unknown key, wrong type or bad value; ``.key`` is the dotted key.
    """
    merged = _merge({}, copy.deepcopy(data or {}), "")
    return _cross_check(_build(MeasureConfig, merged, ""))


def _apply(base: dict, overrides) -> MeasureConfig:
    data = copy.deepcopy(base)
    for key, value in override_items(overrides):
        parts = key.split(".")
        node = data
        for i, part in enumerate(parts[:-1]):
            nxt = node.setdefault(part, {})
            if not isinstance(nxt, dict):
                sub = ".".join(parts[: i + 1])
                raise ConfigError(f"config key '{sub}' is not a section", value=key, key=key)
            node = nxt
        node[parts[-1]] = value
    return measure_config_from_dict(data)


def load_measure_config(path=None, overrides=()) -> MeasureConfig:
    """Read a YAML measurement configuration (or the defaults) and apply overrides.

    Parameters
    ----------
    path : path-like, optional
        YAML file laid over the defaults (a ``prior:`` snippet from ``fit-prior`` is one).
    overrides : iterable of str or mapping
        ``key=value`` strings (``--set``) or ``{dotted key: value}``.

    Returns
    -------
    MeasureConfig

    Raises
    ------
    ConfigError
        Unreadable file, invalid YAML (``.key`` None), or a bad key or value.
    """
    data: Any = {}
    if path is not None:
        data = read_yaml(path) or {}
    cfg = measure_config_from_dict(data)
    return cfg.replace(overrides) if overrides else cfg


def describe_measure_keys() -> list[tuple[str, Any, str]]:
    """``(dotted key, default, documentation)`` for every key, in schema order."""
    return describe(MeasureConfig, _plain)
