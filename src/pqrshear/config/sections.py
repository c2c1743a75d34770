"""The configuration sections that campaigns and measurements share: ``fit``, ``prior``,
``estimate`` and ``run``.

One definition, one set of names, one set of defaults.  A few values only make sense for
one command and say so in their documentation: the word ``sim`` in ``prior`` (a
campaign's priors are the simulated population's distributions), ``truth`` for
``estimate.center`` (a campaign's stencil is centred on the true shear).  Each command's
configuration (:mod:`pqrshear.config.campaign`, :mod:`pqrshear.config.measure`) adds its
own section (``sim``, ``input``) and its own unit of work to ``run``, and checks such
values.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

from ..estimate.ensemble import METHODS as ESTIMATES
from ..estimate.pergalaxy import CORRECTIONS
from ..fitting.options import NO_SAMPLER, FitOptions
from ..fitting.options import SAMPLERS as FIT_SAMPLERS
from ..fitting.psf import MAX_PSF_NGAUSS, PSF_METHODS
from ..fitting.samplers import TARGETS
from ..fitting.stages import BDF
from ..flags import DROP_FLAGS, FLAGS
from ..gmix.models import MODELS as MODEL_TABLES
from ..gmix.pixel import PIXEL_INTEGRATIONS
from ..methods.registry import DEFAULT_METHOD, method_names
from ..priors.full import SIZE_VARIABLES
from .schema import (
    check_bool,
    check_choice,
    check_float,
    check_fraction,
    check_int,
    check_opt_str,
    check_shear,
    config_field,
    fail,
)

__all__ = ["FitSection", "IsampleSection", "PriorSection", "EstimateSection", "RunSection",
           "MODELS", "SAMPLERS", "EXPANSIONS", "CORRECTIONS", "section", "method_field",
           "check_correction_sampler"]

#: the galaxy models of the mixture tables (:data:`pqrshear.gmix.models.MODELS`)
MODELS = tuple(MODEL_TABLES)
#: the fitted models: the mixtures, the bulge + disk with its bulge fraction fitted
#: (``bdf``), and ``bd:F`` with a fixed one (:func:`pqrshear.gmix.models.model_table`)
FIT_MODELS = (*MODELS, BDF)


def _fit_model(key, value):
    if value is None or value in FIT_MODELS:
        return value
    if isinstance(value, str) and value.startswith("bd:"):
        from ..errors import ModelError
        from ..gmix.models import model_table

        try:
            model_table(value)
        except ModelError as exc:
            fail(key, str(exc), value)
        return value
    fail(key, f"must be one of {', '.join(FIT_MODELS)} or bd:F (a bulge fraction F in "
              "[0, 1])", value)


#: the samplers a configuration may name: those of :mod:`pqrshear.fitting.options` that
#: give samples (P, Q, R need them)
SAMPLERS = tuple(s for s in FIT_SAMPLERS if s != NO_SAMPLER)
#: the estimate reported as the result: about zero, about the stencil centre, iterated
EXPANSIONS = ESTIMATES
#: the value of a ``prior`` key that takes the simulated population's (campaigns)
FROM_SIM = "sim"
#: the value of ``estimate.center`` that takes the true shear (campaigns)
TRUTH = "truth"
#: the largest number of objects a run may hold (the planning and the catalogs must fit)
MAX_OBJECTS = 10**10


def _method(key, v):
    return check_choice(key, v, method_names())


def method_field():
    """The top-level ``method`` key: the measurement method, by registry name."""
    return config_field(
        DEFAULT_METHOD, "measurement method, by its name in pqrshear.methods (fit: the "
        "model fit of sections fit and prior; a method registered in-process with "
        "pqrshear.methods.register_method runs with run.n_workers 1)", _method)


def section(cls, doc):
    """A dataclass field holding a nested section."""
    return field(default_factory=cls, metadata={"doc": doc})


def _int(minimum=None, maximum=None):
    return lambda k, v: check_int(k, v, minimum, maximum)


def _float(**kw):
    return lambda k, v: check_float(k, v, **kw)


def _boundary_width(key, v):
    x = check_float(key, v, positive=True, optional=True)
    if x is not None and x > 1.0:
        fail(key, "must be at most 1 (the unit disk) or null", v)
    return x


def _merge_tol(key, v):
    x = check_float(key, v, minimum=0.0, maximum=1e-2, optional=True)
    return None if x == 0.0 else x


def _choice(choices):
    return lambda k, v: check_choice(k, v, choices)


def _flag_list(key, v):
    if not isinstance(v, (list, tuple)):
        fail(key, "must be a list of flag names", v)
    for i, name in enumerate(v):
        if name not in FLAGS:
            fail(f"{key}[{i}]", f"unknown flag (known: {', '.join(FLAGS)})", name)
    return tuple(v)


def _mapping(key, v):
    if not isinstance(v, dict):
        fail(key, "must be a mapping", v)
    for k in v:
        if not isinstance(k, str):
            fail(f"{key}.{k}", "keys must be strings", k)
    return v


def _cluster(key, v):
    """``run.cluster``: null or {class, kwargs, adapt, scale}, the class from an allowed list."""
    from ..runtime.cluster_kwargs import check_cluster_kwargs
    from ..runtime.executors import check_cluster_class

    if v is None:
        return None
    v = _mapping(key, v)
    known = {"class", "kwargs", "adapt", "scale"}
    for k in v:
        if k not in known:
            fail(f"{key}.{k}", f"unknown key (known: {', '.join(sorted(known))})", v[k])
    if "class" not in v:
        fail(f"{key}.class", "is required (e.g. dask_jobqueue.SLURMCluster)", None)
    cls = v["class"]
    if not isinstance(cls, str):
        fail(f"{key}.class", "must be a class name like dask_jobqueue.SLURMCluster", cls)
    check_cluster_class(cls, f"{key}.class")
    kwargs = check_cluster_kwargs(cls, _mapping(f"{key}.kwargs", v.get("kwargs") or {}),
                                  f"{key}.kwargs")
    out = {"class": cls, "kwargs": copy.deepcopy(kwargs)}
    adapt = v.get("adapt")
    if adapt is not None:
        adapt = _mapping(f"{key}.adapt", adapt)
        for k in adapt:
            if k not in ("minimum", "maximum"):
                fail(f"{key}.adapt.{k}", "unknown key (known: minimum, maximum)", adapt[k])
        lo = check_int(f"{key}.adapt.minimum", adapt.get("minimum", 0), 0)
        hi = check_int(f"{key}.adapt.maximum", adapt.get("maximum", max(lo, 1)), 1, 100000)
        if hi < lo:
            fail(f"{key}.adapt.maximum", "must be >= adapt.minimum", hi)
        adapt = {"minimum": lo, "maximum": hi}
    scale = v.get("scale")
    if scale is not None:
        scale = check_int(f"{key}.scale", scale, 1, 100000)
    if adapt is not None and scale is not None:
        fail(f"{key}.scale", "give adapt or scale, not both", scale)
    out["adapt"] = adapt
    out["scale"] = scale
    return out


#: the range of a prior parameter: the log-normal priors square their mean and width,
#: which overflows above 1.3e154 (T_mean 1e308 made every object EXCEPTION) and
#: underflows below 1e-154 (a width of 0)
MIN_PRIOR_VALUE, MAX_PRIOR_VALUE = 1e-100, 1e100


def _prior_value(positive=True, optional=True):
    """A number, null (no prior) or ``sim`` (campaigns: the population's)."""
    def check(key, v):
        if v == FROM_SIM:
            return v
        x = check_float(key, v, positive=positive, optional=optional,
                        maximum=MAX_PRIOR_VALUE)
        if x is not None and positive and x < MIN_PRIOR_VALUE:
            fail(key, f"must be >= {MIN_PRIOR_VALUE:g} (smaller values underflow)", v)
        return x
    return check


def _center(key, v):
    if v == TRUTH:
        return v
    return check_shear(key, v, "[s1, s2] or 'truth'", "|s|")


def _walkers(key, v):
    n = check_int(key, v, 12, 100000)
    if n % 2:
        fail(key, "must be even (the stretch move updates two halves)", v)
    return n


@dataclass(frozen=True)
class IsampleSection:
    """``fit.isample``: the importance sampler (LM start, Student-t proposal)."""

    n_samples: int = config_field(
        1000, "importance samples per galaxy (m(1000) - m(4000), measured at S/N 15: README, "
        "Validation)", _int(2, 10**7))
    df: float = config_field(4.0, "degrees of freedom of the Student-t proposal",
                             _float(positive=True))
    scale: float = config_field(1.2, "proposal scale matrix = scale^2 x the LM covariance",
                                _float(positive=True))
    defensive: float = config_field(
        0.1, "weight of the proposal's defensive component, uniform in g on the disk (0.5 "
        "when the LM shape is at the boundary)", check_fraction)
    shuffle: bool = config_field(
        True, "return the samples in a random order, so that the jackknife correction's "
        "contiguous groups are alike (false: the order drawn, the defensive part last, "
        "which biases the correction; campaigns before this key)", check_bool)
    boundary_width: float | None = config_field(
        0.3, "shape width of the proposal when the LM shape is at the boundary (|g| > "
        "0.9), isotropic and uncorrelated with the other parameters, before the scale; "
        "null: the LM "
        "covariance, degenerate there (campaigns before this key)", _boundary_width)
    target: str = config_field(
        "posterior", "what the proposals aim at: posterior (times all the priors, the shape "
        "prior too: where P, Q, R get their weight, the default; the LM proposal mixed "
        "with the priors and tried on a pilot where the fit is broad, then one adapted to "
        "the first samples "
        "with the first as cover; converged "
        "terms and a fifth of the variance at dev S/N 10: README, Validation, dev at S/N "
        "10) or likelihood (times the non-shape priors only, the campaigns committed "
        "before this key)", _choice(TARGETS))


@dataclass(frozen=True)
class FitSection:
    """``fit``: the galaxy model, the PSF fit, the pixel and the likelihood sampler."""

    model: str | None = config_field(
        None, "galaxy model fitted: exp, dev, gauss, bdf (bulge + disk, the bulge fraction "
        "fitted) or bd:F (bulge fraction F); null: the simulated model (sim.model) in "
        "campaigns (the paper fits the true family), exp in measurements", _fit_model)
    sampler: str = config_field(
        "isample", "likelihood sampler: isample (importance sampling around the LM fit, "
        "fast), ensemble (the paper's affine-invariant MCMC, compiled) or emcee (the same "
        "with the emcee package, the paper's)", _choice(SAMPLERS))
    nwalkers: int = config_field(80, "ensemble/emcee: walkers (even, >= 12)", _walkers)
    burnin: int = config_field(400, "ensemble/emcee: burn-in steps per walker", _int(0, 10**6))
    nstep: int = config_field(200, "ensemble/emcee: steps per walker kept as samples",
                              _int(1, 10**6))
    a: float = config_field(2.0, "ensemble/emcee: stretch-move scale a", _float(minimum=1.0))
    psf_ngauss: int = config_field(1, "Gaussians fitted to each PSF image, 1 to 5 (1 in "
                                   "the paper)", _int(1, MAX_PSF_NGAUSS))
    psf_fit: str = config_field(
        "em", "how the PSF image is fitted (pqrshear.fitting.psf): em (free Gaussians by "
        "expectation-maximisation, the moments of the pixelised image; the paper's), lm "
        "(co-elliptical Gaussians by Levenberg-Marquardt; with pixel_integration box the PSF "
        "is fitted without its pixel, exact for any number of components) or lm_free (free "
        "Gaussians by Levenberg-Marquardt, the same way)",
        _choice(PSF_METHODS))
    psf_maxiter: int | None = config_field(
        None, "iterations of the PSF fit at most; null: 2000 (em), 200 (lm, lm_free)",
        lambda k, v: None if v is None else check_int(k, v, 1, 10**6))
    psf_tol: float | None = config_field(
        None, "convergence tolerance of the PSF fit; null: 1e-8 of the flux per iteration "
        "in the EM objective (em), 1e-8 relative step (lm)",
        lambda k, v: None if v is None else check_float(k, v, positive=True, maximum=0.1))
    pixel_integration: int | str = config_field(
        "box", "the pixel's box response (pqrshear.gmix.pixel): box (the default: the box's "
        "cumulants applied to every convolved Gaussian, which removes the paper's pixel "
        "approximation at little cost), 2 or 3 (2 x 2 or 3 x 3 copies of each PSF component, "
        "slower), or 0 (the paper's models at pixel centres)", _choice(PIXEL_INTEGRATIONS))
    merge_tol: float | None = config_field(
        1e-4, "the sampler's galaxy model with its narrowest Gaussians merged into one "
        "where the PSF hides them (pqrshear.gmix.models.merge_narrow; the LM fit keeps "
        "the model's own): the bound on the merge's error measure for a T up to 4 times "
        "the larger of the LM fit's and the PSF's (the measure was 1 to 7 times the "
        "noiseless shape error |dg|/|g| in tests/test_merge.py, round Gaussian PSF, T 1/4 "
        "to 3 times the PSF's); the same flux and T, fewer Gaussians (dev: 10 to 5 on the "
        "paper's galaxies); null or 0: the model's own table (campaigns before this key)",
        _merge_tol)
    isample: IsampleSection = section(IsampleSection, "importance-sampler settings")

    def options(self) -> FitOptions:
        """The :class:`~pqrshear.fitting.FitOptions` of this section (``fit_galaxy``'s
        ``options``)."""
        return FitOptions(sampler=self.sampler, sampler_kw=self.sampler_kw(),
                          psf_ngauss=self.psf_ngauss, psf_method=self.psf_fit,
                          psf_maxiter=self.psf_maxiter, psf_tol=self.psf_tol,
                          pixel_integration=self.pixel_integration,
                          merge_tol=self.merge_tol)

    def psf_kw(self) -> dict:
        """Keyword arguments of the PSF fit for :func:`~pqrshear.fitting.fit_galaxy`."""
        return {"psf_ngauss": self.psf_ngauss, "psf_method": self.psf_fit,
                "psf_maxiter": self.psf_maxiter, "psf_tol": self.psf_tol}

    def galaxy_kw(self) -> dict:
        """The galaxy fit's keyword arguments of :func:`~pqrshear.fitting.fit_galaxy`
        besides the sampler's: the PSF fit's, the pixel's and the model's merge."""
        return {**self.psf_kw(), "pixel_integration": self.pixel_integration,
                "merge_tol": self.merge_tol}

    def sampler_kw(self) -> dict:
        """Keyword arguments of the sampler for :func:`~pqrshear.fitting.fit_galaxy`."""
        if self.sampler == "isample":
            s = self.isample
            return {"n_samples": s.n_samples, "df": s.df, "scale": s.scale,
                    "defensive": s.defensive, "shuffle": s.shuffle,
                    "boundary_width": s.boundary_width, "target": s.target}
        return {"nwalkers": self.nwalkers, "burnin": self.burnin, "nstep": self.nstep,
                "a": self.a}


@dataclass(frozen=True)
class PriorSection:
    """``prior``: the non-shape priors of the fit and the BA14 shape prior.

    In the sky units of the stamps' Jacobians (pixels in simulations).  ``null`` removes a
    prior; ``sim`` (campaigns only) takes the simulated population's distribution, the
    paper's choice.
    """

    shape_sigma: float | str = config_field(
        "sim", "sigma of the BA14 shape prior P0(g) used for P, Q, R; sim: sim.shape_sigma",
        _prior_value(optional=False))
    cen_sigma: float | str | None = config_field(
        "sim", "sigma of the Gaussian prior on each centre offset (v, u) from the stamp's "
        "reference pixel; null: none; sim: sim.cen_sigma", _prior_value())
    T_mean: float | str | None = config_field(
        "sim", "mean of the log-normal prior on T = <v^2>+<u^2>; null: no T prior; sim: the "
        "simulated distribution of the fitted T", _prior_value())
    T_sd: float | str = config_field(
        "sim", "standard deviation of the T prior; sim: sim.T_scatter x sim.T_mean",
        _prior_value(optional=False))
    flux_mean: float | str | None = config_field(
        "sim", "mean of the log-normal flux prior; null: none; sim: sim.flux_mean",
        _prior_value())
    flux_sd: float | str = config_field("sim", "standard deviation of the flux prior; sim: "
                                        "sim.flux_sd", _prior_value(optional=False))
    size: str = config_field(
        "sim", "what the T prior describes, which decides how the size enters P, Q, R "
        "(pqrshear.priors.full): T (the observed trace, independent of shape and shear: the "
        "paper's shape-only P, Q, R), area (the intrinsic trace, independent of the "
        "intrinsic shape, under the area-preserving shear of lensing: the full prior) or "
        "det (the determinant size 2 sqrt(det M), which the shear keeps); sim: "
        "sim.size_under_shear; null (measure's default): not stated, area for the built-in "
        "T prior, refused for a T prior set by hand (pqrshear fit-prior writes the size it "
        "finds beside its T prior)", _choice((None, FROM_SIM) + SIZE_VARIABLES))

    def uses_sim(self) -> list[str]:
        """The keys set to ``sim``."""
        return [k for k, v in self.__dict__.items() if v == FROM_SIM]


@dataclass(frozen=True)
class EstimateSection:
    """``estimate``: where P, Q, R are expanded, the per-galaxy correction, which objects
    enter, and the resampling."""

    expand: str = config_field(
        "center", "the estimate reported as the result: zero (expanded about zero), center "
        "(about the stencil centre: the truth in campaigns, the paper's) or iterate (the "
        "expansion point iterated on the stencil); 'truth' is read as center",
        lambda k, v: check_choice(k, "center" if v == "truth" else v, EXPANSIONS))
    center: tuple | str = config_field(
        "truth", "centre of the 3x3 stencil of expansion points stored for every object: "
        "[s1, s2], or truth (campaigns: the true shear)", _center)
    stencil_step: float = config_field(
        0.02, "spacing h of the stencil; the iteration runs on the stencil's sums "
        "(pqrshear.estimate.stencil; < 1e-7 from exact re-expansion within 4 steps)",
        _float(positive=True))
    max_iter: int = config_field(20, "steps of the iteration at most", _int(1, 1000))
    tol: float = config_field(1e-10, "the iteration stops when a step is shorter than tol "
                              "(in shear)", _float(positive=True))
    correction: str | None = config_field(
        "jackknife", "per-galaxy ratio-bias correction of Q/P and QQ^T/P^2 - R/P: jackknife "
        "(default; removes the O(1/n_samples) bias), delta (the same bias estimated from "
        "the samples by the delta method, for independent samples: the importance "
        "sampler's) or null (the paper's plain means)",
        _choice(CORRECTIONS))
    n_groups: int = config_field(10, "contiguous sample groups of the per-galaxy jackknife "
                                 "correction (they must be alike: fit.isample.shuffle)",
                                 _int(2, 10**6))
    drop_flags: tuple = config_field(
        list(DROP_FLAGS), "fit flags that keep an object (and its ring pair) out of the "
        "ensemble; by default those of objects without samples or unusable inputs, never a "
        "flag that depends on the shape (an object without samples is always dropped)",
        _flag_list)
    blocks_per_task: int = config_field(10, "campaigns: jackknife blocks of pairs stored "
                                        "per task", _int(1, 10**6))
    max_jackknife_groups: int = config_field(1000, "blocks are merged into at most this many "
                                             "jackknife groups", _int(2, 10**7))


@dataclass(frozen=True)
class RunSection:
    """``run``: where the work runs (never changes a catalog row)."""

    n_workers: int | None = config_field(
        None, "local worker processes; null: all usable cores; 1: this process",
        lambda k, v: None if v is None else check_int(k, v, 1, 1024))
    scheduler: str | None = config_field(None, "address of a running Dask scheduler, e.g. "
                                         "tcp://host:8786", check_opt_str)
    cluster: dict | None = config_field(
        None, "a Dask cluster as data: {class: dask_jobqueue.SLURMCluster (or another "
        "Dask / dask-jobqueue cluster), kwargs: {...}, adapt: {minimum, maximum} or scale: N}",
        _cluster)
    progress: bool = config_field(True, "show progress: a bar on a terminal, plain lines in "
                                  "logs", check_bool)


def check_correction_sampler(cfg) -> None:
    """``estimate.correction: delta`` assumes independent samples, which MCMC chains are
    not; the jackknife's contiguous groups must be alike, which the two sets of the
    posterior target in the order drawn are not (shared by the campaign and measurement
    configurations)."""
    if cfg.estimate.correction == "delta" and cfg.fit.sampler != "isample":
        fail("estimate.correction", "delta assumes independent samples (fit.sampler: "
             f"isample); the {cfg.fit.sampler} sampler gives chains: use jackknife", "delta")
    s = cfg.fit.isample
    if (cfg.estimate.correction == "jackknife" and cfg.fit.sampler == "isample"
            and s.target == "posterior" and not s.shuffle):
        fail("fit.isample.shuffle", "false with fit.isample.target posterior and the "
             "jackknife correction: its groups would hold the two proposals' sets apart "
             "(README, Validation, dev at S/N 10); set it true, or the correction to delta",
             False)
