"""One task: measure its ring pairs, compute P, Q, R at every expansion point, sum them.

The science of a task is a *measure function* ``measure(config, pair_id, rng)`` that
simulates one ring pair and fits both members, returning two :class:`ObjectMeasurement`
(member 0, then the member rotated by 90 degrees).  :func:`measure_pair` is the built-in
one and the only place that touches :mod:`pqrshear.sim` and :mod:`pqrshear.fitting`;
any other function with that signature can be injected from Python
(``run_campaign(..., measure=f)``) or the command line (``--measure module:function``),
never from a configuration file, e.g. a fast fake in tests.

Everything after the measurement is shared: per-object P, Q, R of the BA14 prior at the
ten expansion shears of :mod:`pqrshear.estimate.points`
(:func:`~pqrshear.estimate.pergalaxy.terms_at_points`), one catalog row per object (the
columns of :mod:`pqrshear.io.columns`), and the task's
:class:`~pqrshear.estimate.BlockSums`.
No row holds a time or a host name, so equal seeds give equal rows on any executor;
timing travels separately (:attr:`TaskOutput.timing`).
"""

from __future__ import annotations

import importlib
import math
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .. import __version__
from ..config import Config
from ..config.sections import FROM_SIM
from ..errors import ConfigError, RunError
from ..estimate import BlockSums
from ..estimate.pergalaxy import terms_at_points
from ..estimate.points import CENTER_INDEX, N_POINTS, ZERO_INDEX, expand_table, expansion_points
from ..flags import flag_mask
from ..io.columns import (
    PAR_NAMES,
    Column,
    ba14_columns,
    catalog_dtype,
    epoch_columns,
    fit_columns,
)
from ..runtime.executors import error_text
from .plan import Task, pair_rng

__all__ = [
    "TRUTH_KEYS",
    "ObjectMeasurement",
    "from_fit_result",
    "truth_of",
    "measure_pair",
    "sim_spec",
    "population_prior",
    "import_measure",
    "task_columns",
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
    T : ndarray, shape (n,) or None
        Samples of the fitted size; needed when the size enters P, Q, R
        (``prior.size`` area or det).
    pars, pars_err : ndarray, shape (6,)
        Best-fit ``v, u, g1, g2, T, flux`` and errors (NaN if unknown).
    s2n, ess : float
        Measured S/N and effective sample size.
    nlike : int
        Likelihood evaluations.
    chi2per, psf_T : float
        Pixel chi^2 per degree of freedom of the fit, T of the fitted PSF (NaN if unknown).
    n_epochs, epoch_flags_or : int
        Exposures the fit used, and the OR of the flags of those it left out.
    bulge_fraction : float
        The fitted bulge fraction of a ``bdf`` fit (NaN otherwise).
    """

    truth: dict
    flags: int
    g1: np.ndarray
    g2: np.ndarray
    weights: np.ndarray | None = None
    T: np.ndarray | None = None
    pars: np.ndarray = field(default_factory=lambda: np.full(N_PARS, np.nan))
    pars_err: np.ndarray = field(default_factory=lambda: np.full(N_PARS, np.nan))
    s2n: float = math.nan
    ess: float = math.nan
    nlike: int = 0
    chi2per: float = math.nan
    psf_T: float = math.nan
    n_epochs: int = 1
    epoch_flags_or: int = 0
    bulge_fraction: float = math.nan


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
        g1 = g2 = T = np.zeros(0)
        weights = None
    else:
        samples = np.asarray(samples, dtype=np.float64)
        g1, g2, T = samples[:, 2].copy(), samples[:, 3].copy(), samples[:, 4].copy()
        weights = getattr(holder, "weights", None)
    lm = getattr(result, "lm", None)
    psf = getattr(result, "psf", None)
    return ObjectMeasurement(
        truth=dict(truth), flags=int(result.flags), g1=g1, g2=g2, T=T,
        weights=None if weights is None else np.asarray(weights, dtype=np.float64),
        pars=np.asarray(getattr(result, "pars", np.full(N_PARS, np.nan)), dtype=np.float64),
        pars_err=np.asarray(getattr(result, "pars_err", np.full(N_PARS, np.nan)), np.float64),
        s2n=float(getattr(result, "s2n", math.nan)),
        ess=float(getattr(holder, "ess", math.nan)) if samples is not None else math.nan,
        nlike=int(getattr(result, "nlike", 0)),
        chi2per=(lm.chi2 / lm.dof if lm is not None and lm.dof > 0 else math.nan),
        psf_T=(float(psf.T) if psf is not None else math.nan),
        n_epochs=int(getattr(result, "n_epochs", 1)),
        epoch_flags_or=int(np.bitwise_or.reduce(getattr(result, "unused_epoch_flags", [0]),
                                                initial=0)),
        bulge_fraction=float(getattr(result, "bulge_fraction", math.nan)),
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


def population_prior(config: Config):
    """The fit's priors: ``prior.*``, where ``sim`` takes the simulated population's
    distribution (the paper: the priors equal the true distributions)."""
    from ..priors import JointPrior

    s, p = config.sim, config.prior

    def value(key, sim_value):
        v = getattr(p, key)
        return sim_value if v == FROM_SIM else v

    return JointPrior.from_numbers(
        value("cen_sigma", s.cen_sigma), value("T_mean", s.T_mean),
        value("T_sd", s.T_scatter * s.T_mean), value("flux_mean", s.flux_mean),
        value("flux_sd", s.flux_sd), config.shape_sigma, config.size_variable)


def measure_pair(config: Config, pair_id: int, rng: np.random.Generator):
    """Simulate one ring pair and fit both members: the adapter to ``sim`` and ``fitting``.

    The only code that calls :func:`pqrshear.sim.simulate_pair` and
    :func:`pqrshear.fitting.fit_galaxy`: the pair of :func:`sim_spec`, each member fitted
    with ``fit.model`` (default ``sim.model``), the priors of :func:`population_prior`,
    ``fit.sampler`` with its settings, ``fit.psf_ngauss``
    Gaussians for the PSF image and ``fit.pixel_integration`` for the pixel response.
    Failures of a fit are flags (``fit_galaxy`` never raises for a bad galaxy); an
    exception fails the task.

    With ``sim.paired_shear`` the pair is rendered under ``+shear`` and ``-shear``
    (:func:`pqrshear.sim.simulate_sheared_pairs`: the same galaxies and noise) and the
    second half is fitted with the same random numbers as the first, so that the
    sampling noise is common to both halves too; the first half is exactly what a
    campaign without ``paired_shear`` measures.

    Parameters
    ----------
    config : Config
    pair_id : int
        Global pair id (unused: the stream carries the identity).
    rng : numpy.random.Generator
        The pair's stream; the simulation and then both fits draw from it in order.

    Returns
    -------
    list of ObjectMeasurement
        Two (member 0, member 1), or four with ``paired_shear`` (``+shear``, then
        ``-shear``).
    """
    from ..fitting import fit_galaxy
    from ..sim import simulate_sheared_pairs

    spec = sim_spec(config)
    prior = population_prior(config)
    kw = config.fit.sampler_kw()
    shears = [tuple(config.sim.shear)]
    if config.sim.paired_shear:
        shears.append((-config.sim.shear[0], -config.sim.shear[1]))
    pairs = simulate_sheared_pairs(spec, rng, shears)
    state = rng.bit_generator.state
    out = []
    for pair in pairs:
        rng.bit_generator.state = state  # the same fit draws for both halves
        for obs, truth in zip(pair.obs, pair.truth, strict=True):
            result = fit_galaxy(obs, model=config.fit_model, prior=prior,
                                sampler=config.fit.sampler, rng=rng,
                                sampler_kw=kw, **config.fit.galaxy_kw())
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


def import_measure(path: str) -> Callable:
    """The measure function named ``"package.module:function"`` (the ``--measure`` flag).

    Raises
    ------
    RunError
        Not of that form, not importable, or not callable.
    """
    module, sep, name = str(path).partition(":")
    if not sep or not module or not name:
        raise RunError(f"--measure must look like package.module:function; got {path!r}",
                       value=path)
    try:
        fn = getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as exc:
        raise RunError(f"measure function {path!r} cannot be imported: {exc}", path) from None
    if not callable(fn):
        raise RunError(f"measure function {path!r} is not callable", value=path)
    return fn


# --------------------------------------------------------------------------- rows
_TRUTH_DOCS = {"v": "true centre offset v", "u": "true centre offset u",
               "g01": "true intrinsic shape g1 (before the shear)",
               "g02": "true intrinsic shape g2 (before the shear)",
               "g1": "true sheared shape g1", "g2": "true sheared shape g2",
               "T": "true T of the sheared model (what the fit estimates)",
               "T0": "the population's draw of T", "flux": "true total flux",
               "s2n": "matched S/N of the noise-free image",
               "noise": "standard deviation of the pixel noise"}
_TRUTH_UNITS = {"v": "sky", "u": "sky", "T": "sky2", "T0": "sky2", "flux": "count",
                "noise": "count"}


def task_columns(n_points: int) -> list[Column]:
    """The columns of a campaign catalog (``E = n_points`` expansion shears)."""
    cols = [Column("id", "i8", doc="object id: 2 pair_id + member"),
            Column("pair_id", "i8", doc="global ring-pair id"),
            Column("member", "i2", doc="0: the drawn galaxy, 1: rotated by 90 degrees"),
            Column("shear_sign", "i2", doc="+1: sheared by sim.shear; -1: by -sim.shear "
                                           "(paired_shear)"),
            Column("task", "i4", doc="task that measured the object")]
    cols += [Column(f"true_{k}", "f8", unit=_TRUTH_UNITS.get(k, ""), doc=_TRUTH_DOCS[k])
             for k in TRUTH_KEYS]
    return cols + fit_columns() + epoch_columns() + ba14_columns(n_points)


@dataclass
class TaskOutput:
    """Everything one task produces.

    Attributes
    ----------
    task : Task
    rows : numpy structured array
        One row per object (:func:`catalog_dtype`), pairs in order, member 0 first.
    sums : BlockSums
        The task's partial sums (of the ``+shear`` half with ``sim.paired_shear``).
    sums_minus : BlockSums or None
        With ``sim.paired_shear``, the partial sums of the ``-shear`` half, in the same
        blocks, at its own expansion points (the stencil about ``-shear``).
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
    sums_minus: BlockSums | None = None
    expand_table_minus: np.ndarray | None = None


def run_task(config: Config, task: Task, measure: Callable | None = None,
             config_hash: str | None = None) -> TaskOutput:
    """Measure a task's pairs and build its catalog rows and partial sums.

    Parameters
    ----------
    config : Config
    task : Task
    measure : callable, optional
        ``measure(config, pair_id, rng) -> [ObjectMeasurement, ObjectMeasurement]``;
        default :func:`measure_pair`.
    config_hash : str, optional
        Science hash for the header (computed if not given).

    Returns
    -------
    TaskOutput

    Raises
    ------
    RunError
        The measure function failed or returned something else than two measurements.
    """
    t_cpu, t_wall = time.thread_time(), time.perf_counter()
    fn = measure_pair if measure is None else measure
    if not callable(fn):
        raise RunError("measure must be callable", value=fn)
    ppt = config.run.pairs_per_task
    halves = 2 if config.sim.paired_shear else 1
    per_pair = 2 * halves
    objs: list[ObjectMeasurement] = []
    for pid in task.pair_ids:
        got = fn(config, int(pid), pair_rng(config.seed, ppt, int(pid)))
        if len(got) != per_pair or not all(isinstance(o, ObjectMeasurement) for o in got):
            raise RunError(f"measure function returned {type(got).__name__} for pair "
                           f"{pid}; expected {per_pair} ObjectMeasurement", value=int(pid))
        objs.extend(got)
    est = config.estimate
    center = np.asarray(config.stencil_center, dtype=np.float64)
    prior = population_prior(config).full
    n = len(objs)
    rows = np.zeros(n, dtype=catalog_dtype(task_columns(N_POINTS)))
    pair_ids = np.repeat(task.pair_ids, per_pair)
    member = np.tile(np.array([0, 1], dtype=np.int16), task.n_pairs * halves)
    sign = np.tile(np.repeat(np.array([1, -1][:halves], dtype=np.int16), 2), task.n_pairs)
    rows["id"], rows["pair_id"], rows["member"] = 2 * pair_ids + member, pair_ids, member
    rows["shear_sign"], rows["task"] = sign, task.index
    for key in TRUTH_KEYS:
        rows[f"true_{key}"] = [float(o.truth.get(key, math.nan)) for o in objs]
    rows["flags"] = [int(o.flags) for o in objs]
    for name, attr in (("", "pars"), ("_err", "pars_err")):
        values = np.stack([np.broadcast_to(np.asarray(getattr(o, attr), np.float64),
                                           (N_PARS,)) for o in objs])
        for k, p in enumerate(PAR_NAMES):
            rows[p + name] = values[:, k]
    for key in ("s2n", "ess", "nlike", "chi2per", "psf_T", "n_epochs", "epoch_flags_or",
                "bulge_fraction"):
        rows[key] = [getattr(o, key) for o in objs]
    rows["n_samples"] = [np.size(o.g1) for o in objs]
    rejected = ((rows["flags"] & flag_mask(est.drop_flags)) != 0) | (rows["n_samples"] == 0)
    sums, tables = [], []
    for h_sign in (1.0, -1.0)[:halves]:
        sel = np.flatnonzero(sign == h_sign)
        points = expansion_points(h_sign * center, est.stencil_step)
        P, Q, R, qp, curv, usable = terms_at_points(
            prior, [(objs[i].g1, objs[i].g2, objs[i].weights, objs[i].T) for i in sel], points,
            est.correction, est.n_groups)
        rows["P"][sel], rows["Q"][sel], rows["R"][sel] = P, Q, R
        rows["qp"][sel], rows["curv"][sel], rows["usable"][sel] = qp, curv, usable
        sums.append(BlockSums.from_terms(points, qp, curv, usable, rows["flags"][sel],
                                         pair_ids[sel] - task.first_pair, est.blocks_per_task,
                                         rejected[sel]))
        tables.append(expand_table(points))
    header = {
        "SEED": (config.seed, "root seed"),
        "SKYUNIT": ("pix", "unit of the simulated stamps' sky coordinates"),
        "TASK": (task.index, "task number"),
        "PPT": (ppt, "pair p: spawn_key (p // PPT, p % PPT)"),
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
        "EXPTRUTH": (CENTER_INDEX, "P,Q,R index expanded about the stencil centre"),
        "EXPCEN": (CENTER_INDEX, "P,Q,R index expanded about the stencil centre"),
        "SHSIGMA": (config.shape_sigma, "sigma of the BA14 shape prior"),
        "SIZEVAR": (config.size_variable, "what the T prior describes in P, Q, R"),
        "PAIRED": (bool(config.sim.paired_shear), "pairs rendered under +shear and -shear"),
        "STEP": (est.stencil_step, "stencil spacing of the expansion points"),
        "CORRECT": (str(est.correction), "per-galaxy ratio-bias correction"),
        "PQRVERS": (__version__, "pqrshear version"),
    }
    timing = {"cpu_s": time.thread_time() - t_cpu, "wall_s": time.perf_counter() - t_wall,
              "host": socket.gethostname()}
    text = config.science_json().encode()
    cfg_table = np.array([(text,)], dtype=[("json", f"S{len(text)}")])
    return TaskOutput(task, rows, sums[0], header, tables[0], timing, cfg_table,
                      sums[1] if halves == 2 else None, tables[1] if halves == 2 else None)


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
        return "error", error_text(exc)

