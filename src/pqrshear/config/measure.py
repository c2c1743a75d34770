"""Measurement configuration (``pqrshear measure``): the shared sections plus the input.

::

    seed          root seed; object k draws from SeedSequence(seed, spawn_key=(k,))
    fit.*         galaxy model, PSF fit, pixel, sampler         (pqrshear.config.sections)
    prior.*       centre, size and flux priors, BA14 width      (pqrshear.config.sections)
    estimate.*    stencil centre and step, correction           (pqrshear.config.sections)
    input.*       which MEDS cutouts (coadd, epochs), neighbour masking, PSF file
                  (InputSection, measure only)
    run.*         chunk size, workers, Dask scheduler or cluster (MeasureRun)

Defaults a measurement needs of its own (:data:`MEASURE_PROFILE`, shown by
``pqrshear config --keys measure``): the stencil is centred on zero shear, and the priors
are the paper's numbers for unit pixel scale (``T_mean = 4``, ``flux_mean = 100``,
``cen_sigma = 0.1``), since there is no simulated population to take them from.  Real
data need their own, set by hand or with ``pqrshear fit-prior`` (whose output is a
``prior:`` section of this file).  Every prior is in the units of the stamps' Jacobians
(sky units, e.g. arcsec).  ``T_mean: null`` (or ``flux_mean: null``, ``cen_sigma: null``)
removes that prior.

:func:`load_measure_config` reads YAML over the defaults, applies ``key=value`` overrides
and validates everything.  :meth:`MeasureConfig.hash` leaves out ``run.*``, which cannot
change a catalog row (every object has its own random stream).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from ..methods.registry import DEFAULT_METHOD
from .moments import MOMENTS_METHOD, MomentsSection
from .schema import (
    ConfigTree,
    check_bool,
    check_choice,
    check_int,
    check_opt_str,
    config_field,
    fail,
    read_yaml,
)
from .sections import (
    FROM_SIM,
    TRUTH,
    EstimateSection,
    FitSection,
    PriorSection,
    RunSection,
    check_correction_sampler,
    method_field,
    section,
)

__all__ = ["MeasureConfig", "InputSection", "MeasureRun", "MEASURE_PROFILE", "EPOCHS",
           "load_measure_config", "measure_config_from_dict", "describe_measure_keys"]

#: the values of ``input.epochs`` (``auto`` is resolved per file and object:
#: :func:`pqrshear.data.runner.resolve_epochs`)
EPOCHS = ("auto", "coadd", "single", "all")

#: a measurement's own defaults, laid over the shared schema's
MEASURE_PROFILE: dict[str, Any] = {
    "prior": {"shape_sigma": 0.3, "cen_sigma": 0.1, "T_mean": 4.0, "T_sd": 1.2,
              "flux_mean": 100.0, "flux_sd": 30.0, "size": None},
    # real data: the estimate reported is the one iterated from the stencil centre [0, 0]
    # (the expansion about zero is biased by about 1.9 |s|^2)
    "estimate": {"center": [0.0, 0.0], "expand": "iterate"},
    # from the measured table of PSF models (README, Validation: psfmodel-*): unbiased on
    # PSFs with wings, 0.4 ms per PSF fit (benchmarks/bench_psf.py)
    "fit": {"psf_fit": "lm", "psf_ngauss": 3},
}


@dataclass(frozen=True)
class InputSection:
    """``input``: how stamps are read (measure only)."""

    epochs: str = config_field(
        "auto", "MEDS: which cutouts of an object are fitted: coadd (the one cutout "
        "input.cutout, 0: the coadd), single (the single epochs, cutouts 1..ncutout-1, "
        "jointly), all (every cutout jointly: counts the photons twice where the coadd is "
        "made of the exposures); auto (input.cutout 0): per object, its single epochs "
        "where it has them (ncutout > 1), else its coadd (catalog column epochs_used)",
        lambda k, v: check_choice(k, v, EPOCHS))
    cutout: int = config_field(0, "MEDS cutout index fitted with input.epochs coadd (0: the "
                               "coadd)", lambda k, v: check_int(k, v, 0, 10**6))
    mask_neighbours: bool = config_field(
        True, "MEDS: zero weight where the seg map belongs to another object (seg not 0 and "
        "not the object's number)", check_bool)
    psf_file: str | None = config_field(
        None, "MEDS: a FITS image used as the PSF of every object and cutout (replaces the "
        "file's 'psf' HDU; needed when it has none); null: the file's own PSFs",
        check_opt_str)


@dataclass(frozen=True)
class MeasureRun(RunSection):
    """``run``: how a measurement is split into chunks and where they run."""

    chunk_size: int = config_field(100, "objects per chunk (one resumable unit of work)",
                                   lambda k, v: check_int(k, v, 1, 10**7))


@dataclass(frozen=True)
class MeasureConfig(ConfigTree):
    """A complete, validated measurement configuration (:func:`load_measure_config`)."""

    COMMAND = "measure"
    PROFILE = MEASURE_PROFILE
    EXECUTOR_KEYS = ("run",)

    def _hash_dict(self, science: bool) -> dict:
        d = super()._hash_dict(science)
        # the cutout-0 fit of every measurement before input.epochs existed: hash-neutral
        if d.get("input", {}).get("epochs") == "coadd":
            d["input"].pop("epochs")
        if d.get("method") == DEFAULT_METHOD:  # measurements before the key: the model fit
            d.pop("method")
        if d.get("method") != MOMENTS_METHOD:  # the section changes nothing then
            d.pop("moments", None)
        # the size not stated (null) is area: the same science as before null existed
        d["prior"]["size"] = self.size_variable
        return d

    seed: int = config_field(314159, "root seed; object k uses SeedSequence(seed, "
                             "spawn_key=(k,))", lambda k, v: check_int(k, v, 0, 2**63 - 1))
    method: str = method_field()
    fit: FitSection = section(FitSection, "fitting")
    prior: PriorSection = section(PriorSection, "priors")
    estimate: EstimateSection = section(EstimateSection, "P, Q, R expansion")
    input: InputSection = section(InputSection, "reading stamps")
    moments: MomentsSection = section(MomentsSection, "Fourier moments with templates "
                                      "(method moments)")
    run: MeasureRun = section(MeasureRun, "execution")

    @property
    def fit_model(self) -> str:
        """The model fitted (``fit.model``; null: exp)."""
        return self.fit.model or "exp"

    @property
    def stencil_center(self) -> tuple:
        return tuple(self.estimate.center)

    def expansion_points(self):
        """The (10, 2) expansion points: zero, then the stencil about
        :attr:`stencil_center` (``estimate.stencil_step``)."""
        from ..estimate.points import expansion_points

        return expansion_points(self.stencil_center, self.estimate.stencil_step)

    @property
    def shape_sigma(self) -> float:
        return float(self.prior.shape_sigma)

    @property
    def size_variable(self) -> str:
        """What the T prior describes (``prior.size``; not stated: ``area``, which only the
        built-in T prior or none may leave to the default, :meth:`_cross_check`)."""
        return self.prior.size or "area"

    @property
    def builtin_T_prior(self) -> bool:
        """True when ``prior.T_mean`` and ``prior.T_sd`` are the built-in unit-pixel values."""
        d = MEASURE_PROFILE["prior"]
        return self.prior.T_mean == d["T_mean"] and self.prior.T_sd == d["T_sd"]

    def joint_prior(self):
        """The :class:`~pqrshear.priors.JointPrior` of the fits (shape slot: the BA prior)."""
        from ..priors import JointPrior

        p = self.prior
        return JointPrior.from_numbers(p.cen_sigma, p.T_mean, p.T_sd, p.flux_mean, p.flux_sd,
                                       p.shape_sigma, self.size_variable)

    def _cross_check(self) -> MeasureConfig:
        check_correction_sampler(self)
        for key in self.prior.uses_sim():
            fail(f"prior.{key}", "'sim' (the simulated population's) exists in campaigns "
                 "only; give a number", FROM_SIM)
        p = self.prior
        if p.size is None and p.T_mean is not None and not self.builtin_T_prior:
            fail("prior.size", f"a T prior set by hand (prior.T_mean {p.T_mean:g}, prior.T_sd "
                 f"{p.T_sd:g}) must say what it describes: add prior.size: det or area (the "
                 "one pqrshear fit-prior found: it writes it beside its T prior)", None)
        if self.estimate.center == TRUTH:
            fail("estimate.center", "'truth' exists in campaigns only; give [s1, s2]", TRUTH)
        est = self.estimate
        if math.hypot(*est.center) + math.sqrt(2.0) * est.stencil_step >= 1.0:
            fail("estimate.stencil_step", "the stencil around estimate.center leaves |s| < 1",
                 est.stencil_step)
        if self.input.epochs in ("single", "all") and self.input.cutout != 0:
            fail("input.cutout", f"selects one cutout, which input.epochs: coadd fits; "
                 f"input.epochs is {self.input.epochs!r} (set input.cutout: 0, or "
                 "input.epochs: coadd)", self.input.cutout)
        if self.run.scheduler is not None and self.run.cluster is not None:
            fail("run.cluster", "give run.scheduler or run.cluster, not both", "both set")
        if self.method == MOMENTS_METHOD and self.input.epochs in ("single", "all"):
            fail("input.epochs", "method moments measures one exposure per object (the "
                 "coadd, input.cutout); set input.epochs: coadd or auto", self.input.epochs)
        if self.method == MOMENTS_METHOD:
            self.moments.selection()  # flux_min < flux_max
        if self.method == MOMENTS_METHOD and self.moments.templates is None:
            fail("moments.templates", "method moments needs a template set: build one from "
                 "a deep MEDS or stamp file with `pqrshear templates DEEP --out FILE` and "
                 "measure with --templates FILE (or moments.templates: FILE)", None)
        return self


def measure_config_from_dict(data: dict | None) -> MeasureConfig:
    """Validate a nested dict (e.g. parsed YAML) laid over the defaults.

    Raises
    ------
    ConfigError
        Unknown key, wrong type or bad value; ``.key`` is the dotted key.
    """
    return MeasureConfig.from_dict(data)


def load_measure_config(path=None, overrides=()) -> MeasureConfig:
    """Read a YAML measurement configuration (or the defaults) and apply overrides.

    Parameters
    ----------
    path : path-like, optional
        YAML file laid over the defaults (a ``prior:`` snippet from ``fit-prior`` is one).
    overrides : iterable of str or mapping
        ``key=value`` strings (``--set``) or ``{dotted key: value}``.

    Raises
    ------
    ConfigError
        Unusable file (``.key`` None), or a bad key or value.
    """
    data = read_yaml(path) if path is not None else {}
    return MeasureConfig.from_dict(data or {}, overrides=overrides)


def describe_measure_keys() -> list[tuple[str, Any, str]]:
    """``(dotted key, default of pqrshear measure, documentation)`` for every key."""
    return MeasureConfig.describe()
