"""One task: measure its ring pairs, compute P, Q, R at every expansion point, sum them.

The science of a task is a *measure function* ``measure(config, pair_id, rng)`` that
simulates one ring pair and fits both members, returning two :class:`ObjectMeasurement`
(member 0, then the member rotated by 90 degrees).  :func:`measure_pair` is the built-in
one and the only place that touches :mod:`pqrshear.sim` and :mod:`pqrshear.fitting`;
any other function with that signature can be injected (``run_task(..., measure=f)`` or
the config key ``run.measure = "module:function"``), e.g. a fast fake in tests.

Everything after the measurement is shared: per-object P, Q, R of the BA14 prior
(:func:`~pqrshear.estimate.galaxy_pqr`) at the ten expansion shears of
:mod:`.expansion`, one catalog row per object, and the task's :class:`BlockSums`.
No row holds a time or a host name, so equal seeds give equal rows on any executor;
timing travels separately (:attr:`TaskOutput.timing`).
"""

from __future__ import annotations

import importlib
import math
import socket
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from .. import __version__
from ..config import Config
from ..errors import CampaignError, ConfigError
from ..estimate import galaxy_pqr
from ..flags import FLAGS
from ..priors import BAPrior
from .expansion import CENTER_INDEX, ZERO_INDEX, BlockSums, expand_table, expansion_points
from .plan import Task, pair_rng

__all__ = [
    "TRUTH_KEYS",
    "ObjectMeasurement",
    "from_fit_result",
    "truth_of",
    "measure_pair",
    "sim_spec",
    "fit_prior",
    "sampler_kw",
    "resolve_measure",
    "catalog_dtype",
    "TaskOutput",
    "run_task",
    "execute_task",
]

#: truth columns, stored as ``true_<key>``: centre offset (v, u), intrinsic shape (g01,
#: g02), sheared shape (g1, g2), T of the sheared model (what a fit estimates), the
#: population's intrinsic T0, flux, matched S/N of the image and its noise sigma
TRUTH_KEYS = ("v", "u", "g01", "g02", "g1", "g2", "T", "T0", "flux", "s2n", "noise")
N_PARS = 6


@dataclass
class ObjectMeasurement:
    """What a measure function reports for one object.

    Attributes
    ----------
    truth : dict
        Simulation truth, keys from :data:`TRUTH_KEYS` (missing keys are stored as NaN).
    flags : int
        Fit flags (:mod:`pqrshear.flags`); one of ``estimate.drop_flags`` (by default the
        failures: no PSF, sampler failed, exception) drops the object's pair, others are
        recorded only.
    g1, g2 : ndarray, shape (n,)
        Shape samples of the likelihood (times the non-shape priors).
    weights : ndarray, shape (n,) or None
        Non-negative sample weights (importance sampling); None for equal weights.
    pars, pars_err : ndarray, shape (6,)
        Best-fit ``v, u, g1, g2, T, flux`` and errors (NaN if unknown).
    s2n, ess : float
        Measured S/N and effective sample size.
    nlike : int
        Likelihood evaluations.
    """

    truth: dict
    flags: int
    g1: np.ndarray
    g2: np.ndarray
    weights: np.ndarray | None = None
    pars: np.ndarray = field(default_factory=lambda: np.full(N_PARS, np.nan))
    pars_err: np.ndarray = field(default_factory=lambda: np.full(N_PARS, np.nan))
    s2n: float = math.nan
    ess: float = math.nan
    nlike: int = 0


def from_fit_result(truth: dict, result) -> ObjectMeasurement:
    """Convert a fit result to a measurement.

    Parameters
    ----------
    truth : dict
        Truth columns (:data:`TRUTH_KEYS`).
    result : GalaxyFit or similar
        ``.flags``, ``.pars``, ``.pars_err``, ``.s2n``, ``.nlike`` and ``.samples``: either a
        :class:`~pqrshear.fitting.SampleResult` (``.samples (n, 6)``, ``.weights``,
        ``.ess``), an array ``(n, 6)`` (then ``result.weights``, ``result.ess``), or None
        (no samples: the object is rejected).  Samples are ordered ``v, u, g1, g2, T, flux``.
    """
    samples = getattr(result, "samples", None)
    holder = result
    if samples is not None and hasattr(samples, "samples"):  # a SampleResult
        holder, samples = samples, samples.samples
    if samples is None:
        g1 = g2 = np.zeros(0)
        weights = None
    else:
        samples = np.asarray(samples, dtype=np.float64)
        g1, g2 = samples[:, 2].copy(), samples[:, 3].copy()
        weights = getattr(holder, "weights", None)
    return ObjectMeasurement(
        truth=dict(truth), flags=int(result.flags), g1=g1, g2=g2,
        weights=None if weights is None else np.asarray(weights, dtype=np.float64),
        pars=np.asarray(getattr(result, "pars", np.full(N_PARS, np.nan)), dtype=np.float64),
        pars_err=np.asarray(getattr(result, "pars_err", np.full(N_PARS, np.nan)), np.float64),
        s2n=float(getattr(result, "s2n", math.nan)),
        ess=float(getattr(holder, "ess", math.nan)) if samples is not None else math.nan,
        nlike=int(getattr(result, "nlike", 0)),
    )


def truth_of(truth) -> dict:
    """Truth columns of a :class:`pqrshear.sim.GalaxyTruth`."""
    return {"v": truth.cen[0], "u": truth.cen[1], "g01": truth.g0[0], "g02": truth.g0[1],
            "g1": truth.g[0], "g2": truth.g[1], "T": truth.T_sheared, "T0": truth.T,
            "flux": truth.flux, "s2n": truth.s2n_true, "noise": truth.noise_sigma}


# --------------------------------------------------------------------------- the adapter
def sim_spec(config: Config):
    """The :class:`pqrshear.sim.SimSpec` of a configuration (``sim.*`` minus ``n_pairs``).

    Raises
    ------
    ConfigError
        The simulation refuses a setting (e.g. ``sim.backend = galsim`` without GalSim);
        ``.key`` is the dotted config key.
    """
    from ..sim import SimSpec

    return _sim_spec(SimSpec, config)


def fit_prior(config: Config):
    """The fit's non-shape priors: the true distributions of the simulation (the paper)."""
    from ..priors import JointPrior

    s = config.sim
    return JointPrior.paper(T_mean=s.T_mean, T_frac=s.T_scatter, flux_mean=s.flux_mean,
                            flux_sd=s.flux_sd, center_sigma=s.cen_sigma,
                            shape=BAPrior(s.shape_sigma))


def sampler_kw(config: Config) -> dict:
    """Keyword arguments of the configured sampler for ``fit_galaxy(sampler_kw=...)``."""
    f = config.fit
    if f.sampler == "isample":
        return {"n_samples": f.isample.n_samples, "df": f.isample.df, "scale": f.isample.scale,
                "defensive": f.isample.defensive}
    return {"nwalkers": f.nwalkers, "burnin": f.burnin, "nstep": f.nstep, "a": f.a}


def measure_pair(config: Config, pair_id: int, rng: np.random.Generator):
    """Simulate one ring pair and fit both members: the adapter to ``sim`` and ``fitting``.

    The only code that calls :func:`pqrshear.sim.simulate_pair` and
    :func:`pqrshear.fitting.fit_galaxy`: the pair of :func:`sim_spec`, each member fitted
    with ``fit.model`` (default ``sim.model``), the priors of :func:`fit_prior` (the true
    distributions), ``fit.sampler`` with :func:`sampler_kw`, ``fit.psf_ngauss``
    Gaussians for the PSF image and ``fit.pixel_integration`` for the pixel response.
    Failures of a fit are flags (``fit_galaxy`` never raises for a bad galaxy); an
    exception fails the task.

    Parameters
    ----------
    config : Config
    pair_id : int
        Global pair id (unused: the stream carries the identity).
    rng : numpy.random.Generator
        The pair's stream; the simulation and then both fits draw from it in order.

    Returns
    -------
    list of two ObjectMeasurement
    """
    from ..fitting import fit_galaxy
    from ..sim import simulate_pair

    spec = sim_spec(config)
    prior = fit_prior(config)
    kw = sampler_kw(config)
    pair = simulate_pair(spec, rng)
    out = []
    for obs, truth in zip(pair.obs, pair.truth, strict=True):
        result = fit_galaxy(obs, model=config.fit_model, prior=prior,
                            sampler=config.fit.sampler, rng=rng,
                            psf_ngauss=config.fit.psf_ngauss,
                            pixel_integration=config.fit.pixel_integration, sampler_kw=kw)
        out.append(from_fit_result(truth_of(truth), result))
    return out


def _sim_spec(spec_cls, config: Config):
    import dataclasses

    values = dict(config.to_dict()["sim"])
    values["s2n"] = config.sim.s2n
    values["shear"] = tuple(config.sim.shear)
    values.pop("n_pairs", None)
    if dataclasses.is_dataclass(spec_cls):
        names = {f.name for f in dataclasses.fields(spec_cls)}
        values = {k: v for k, v in values.items() if k in names}
    try:
        return spec_cls(**values)
    except ConfigError as exc:
        key = f"sim.{exc.key}" if exc.key else "sim"
        raise ConfigError(f"config key '{key}': {exc.message}", value=exc.value,
                          key=key) from None


def resolve_measure(config: Config, measure: Callable | None = None) -> Callable:
    """The measure function: ``measure`` if given, else ``run.measure``, else the built-in."""
    if measure is not None:
        if not callable(measure):
            raise CampaignError("measure must be callable", value=measure)
        return measure
    path = config.run.measure
    if path is None:
        return measure_pair
    module, _, name = path.partition(":")
    try:
        fn = getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as exc:
        raise CampaignError(f"run.measure {path!r} cannot be imported: {exc}", path) from None
    if not callable(fn):
        raise CampaignError(f"run.measure {path!r} is not callable", value=path)
    return fn


# --------------------------------------------------------------------------- rows
def catalog_dtype(n_points: int, corrected: bool) -> np.dtype:
    """Row layout of a campaign catalog (``E = n_points`` expansion shears).

    ``P (E,)``, ``Q (E, 2)``, ``R (E, 2, 2)`` are the per-object sample means at each
    expansion shear (table ``EXPAND``); ``usable (E,)`` marks terms that may enter; with a
    per-galaxy correction the corrected ``qp = Q/P (E, 2)`` and ``curv (E, 2, 2)`` are
    stored as well (they cannot be rebuilt from P, Q, R).
    """
    e = int(n_points)
    fields = [("id", "i8"), ("pair_id", "i8"), ("member", "i2"), ("task", "i4")]
    fields += [(f"true_{k}", "f8") for k in TRUTH_KEYS]
    fields += [("flags", "i4"), ("pars", "f8", (N_PARS,)), ("pars_err", "f8", (N_PARS,)),
               ("s2n", "f8"), ("ess", "f8"), ("nlike", "i8"), ("n_samples", "i8"),
               ("P", "f8", (e,)), ("Q", "f8", (e, 2)), ("R", "f8", (e, 2, 2)),
               ("usable", "?", (e,))]
    if corrected:
        fields += [("qp", "f8", (e, 2)), ("curv", "f8", (e, 2, 2))]
    return np.dtype(fields)


def _object_terms(objs: Sequence[ObjectMeasurement], points, prior, correction, n_groups):
    n, e = len(objs), points.shape[0]
    P, Q, R = np.full((n, e), np.nan), np.full((n, e, 2), np.nan), np.full((n, e, 2, 2), np.nan)
    qp, curv = np.full((n, e, 2), np.nan), np.full((n, e, 2, 2), np.nan)
    usable = np.zeros((n, e), dtype=bool)
    groups: dict[tuple, list[int]] = {}
    for i, o in enumerate(objs):
        g1 = np.asarray(o.g1, dtype=np.float64)
        g2 = np.asarray(o.g2, dtype=np.float64)
        ns = g1.size
        if ns == 0 or g2.shape != g1.shape or not (np.all(np.isfinite(g1))
                                                   and np.all(np.isfinite(g2))):
            continue
        w = o.weights
        if w is not None:
            w = np.asarray(w, dtype=np.float64)
            if w.shape != g1.shape or not np.all(np.isfinite(w)) or np.any(w < 0) or w.sum() <= 0:
                continue
        if correction is not None and ns < 2:
            continue
        groups.setdefault((ns, w is not None), []).append(i)
    for (ns, weighted), idx in groups.items():
        g1 = np.stack([np.asarray(objs[i].g1, dtype=np.float64) for i in idx])
        g2 = np.stack([np.asarray(objs[i].g2, dtype=np.float64) for i in idx])
        w = np.stack([np.asarray(objs[i].weights, dtype=np.float64) for i in idx]) \
            if weighted else None
        for k in range(e):
            gal = galaxy_pqr(prior, g1, g2, weights=w, expand=points[k], correction=correction,
                             n_groups=min(n_groups, ns))
            P[idx, k], Q[idx, k], R[idx, k] = gal.P, gal.Q, gal.R
            qp[idx, k], curv[idx, k], usable[idx, k] = gal.qp, gal.curv, gal.usable
    return P, Q, R, qp, curv, usable


@dataclass
class TaskOutput:
    """Everything one task produces.

    Attributes
    ----------
    task : Task
    rows : numpy structured array
        One row per object (:func:`catalog_dtype`), pairs in order, member 0 first.
    sums : BlockSums
        The task's partial sums.
    header : dict
        Catalog header keywords (provenance; no times).
    expand_table : numpy structured array
        Name and shear of every expansion point.
    timing : dict
        ``cpu_s`` (thread CPU seconds), ``wall_s``, ``host``: kept out of the catalog.
    config_table : numpy structured array
        One row, column ``json``: the science configuration (:meth:`Config.science_json`,
        whose hash is the header's ``CFGHASH``), stored as the catalog's ``CONFIG`` table.
    """

    task: Task
    rows: np.ndarray
    sums: BlockSums
    header: dict
    expand_table: np.ndarray
    timing: dict
    config_table: np.ndarray | None = None


def run_task(config: Config, task: Task, measure: Callable | None = None,
             config_hash: str | None = None) -> TaskOutput:
    """Measure a task's pairs and build its catalog rows and partial sums.

    Parameters
    ----------
    config : Config
    task : Task
    measure : callable, optional
        ``measure(config, pair_id, rng) -> [ObjectMeasurement, ObjectMeasurement]``;
        default from :func:`resolve_measure`.
    config_hash : str, optional
        Science hash for the header (computed if not given).

    Returns
    -------
    TaskOutput

    Raises
    ------
    CampaignError
        The measure function failed or returned something else than two measurements.
    """
    t_cpu, t_wall = time.thread_time(), time.perf_counter()
    fn = resolve_measure(config, measure)
    objs: list[ObjectMeasurement] = []
    for j, pid in enumerate(task.pair_ids):
        got = fn(config, int(pid), pair_rng(config.seed, task.index, j))
        if len(got) != 2 or not all(isinstance(o, ObjectMeasurement) for o in got):
            raise CampaignError(f"measure function returned {type(got).__name__} for pair "
                                f"{pid}; expected two ObjectMeasurement", value=int(pid))
        objs.extend(got)
    est = config.estimate
    points = expansion_points(config.sim.shear, est.stencil_step)
    P, Q, R, qp, curv, usable = _object_terms(objs, points, BAPrior(config.sim.shape_sigma),
                                              est.correction, est.n_groups)
    corrected = est.correction is not None
    rows = np.zeros(len(objs), dtype=catalog_dtype(len(points), corrected))
    member = np.tile(np.array([0, 1], dtype=np.int16), task.n_pairs)
    pair_ids = np.repeat(task.pair_ids, 2)
    rows["id"], rows["pair_id"], rows["member"] = 2 * pair_ids + member, pair_ids, member
    rows["task"] = task.index
    for key in TRUTH_KEYS:
        rows[f"true_{key}"] = [float(o.truth.get(key, math.nan)) for o in objs]
    rows["flags"] = [int(o.flags) for o in objs]
    for name in ("pars", "pars_err"):
        rows[name] = np.stack([np.broadcast_to(np.asarray(getattr(o, name), np.float64),
                                               (N_PARS,)) for o in objs])
    rows["s2n"] = [o.s2n for o in objs]
    rows["ess"] = [o.ess for o in objs]
    rows["nlike"] = [o.nlike for o in objs]
    rows["n_samples"] = [np.size(o.g1) for o in objs]
    rows["P"], rows["Q"], rows["R"], rows["usable"] = P, Q, R, usable
    if corrected:
        rows["qp"], rows["curv"] = qp, curv
    drop = 0
    for name in est.drop_flags:
        drop |= FLAGS[name]
    rejected = ((rows["flags"] & drop) != 0) | (rows["n_samples"] == 0)
    sums = BlockSums.from_terms(points, qp, curv, usable, rows["flags"],
                                pair_ids - task.first_pair, est.blocks_per_task, rejected)
    header = {
        "SEED": (config.seed, "root seed"),
        "TASK": (task.index, "stream SeedSequence(SEED, spawn_key=(TASK,))"),
        "PAIR0": (task.first_pair, "first global pair id"),
        "NPAIRS": (task.n_pairs, "ring pairs in this task"),
        "CFGHASH": (config_hash or config.hash(), "science hash of the configuration"),
        "MODEL": (config.sim.model, "simulated profile"),
        "FITMODEL": (config.fit_model, "fitted model"),
        "SAMPLER": (config.fit.sampler, "likelihood sampler"),
        "S2N": (str(config.sim.s2n) if math.isinf(config.sim.s2n) else config.sim.s2n,
                "matched S/N of the mean galaxy"),
        "SHEAR1": (config.sim.shear[0], "true shear g1"),
        "SHEAR2": (config.sim.shear[1], "true shear g2"),
        "EXPZERO": (ZERO_INDEX, "P,Q,R index expanded about zero"),
        "EXPTRUTH": (CENTER_INDEX, "P,Q,R index expanded about the truth"),
        "STEP": (est.stencil_step, "stencil spacing of the expansion points"),
        "CORRECT": (str(est.correction), "per-galaxy ratio-bias correction"),
        "PQRVERS": (__version__, "pqrshear version"),
    }
    timing = {"cpu_s": time.thread_time() - t_cpu, "wall_s": time.perf_counter() - t_wall,
              "host": socket.gethostname()}
    text = config.science_json().encode()
    cfg_table = np.array([(text,)], dtype=[("json", f"S{len(text)}")])
    return TaskOutput(task, rows, sums, header, expand_table(points), timing, cfg_table)


def execute_task(config: Config, task: Task, measure: Callable | None = None,
                 config_hash: str | None = None):
    """Run a task in a worker, turning any exception into text (errors must cross processes).

    Returns
    -------
    ("ok", TaskOutput) or ("error", str)
        The error text holds the exception's type, message and traceback.
    """
    try:
        return "ok", run_task(config, task, measure, config_hash)
    except Exception as exc:  # noqa: BLE001 - a failing task is recorded, the rest go on
        text = f"{type(exc).__name__}: {exc}\n" + "".join(traceback.format_exc(limit=20))
        return "error", text

