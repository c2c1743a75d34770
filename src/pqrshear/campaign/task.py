"""One task: measure its ring pairs, compute P, Q, R at every expansion point, sum them.

The science of a task is a *measure function* ``measure(config, pair_id, rng)`` that
simulates one ring pair and measures both members, returning two
:class:`ObjectMeasurement` (member 0, then the member rotated by 90 degrees).
:func:`measure_pair` is the built-in one and the only place that touches
:mod:`pqrshear.sim`: it measures each member with the configuration's measurement method
(:mod:`pqrshear.methods`, key ``method``; ``"fit"``: the model fit).  Any other function
with that signature can be injected from Python (``run_campaign(..., measure=f)``) or the
command line (``--measure module:function``), never from a configuration file, e.g. a
fast fake in tests.

Everything after the measurement is shared with ``pqrshear measure``
(:mod:`pqrshear.methods.rows`): per-object P, Q, R of the BA14 prior at the ten expansion
shears of :mod:`pqrshear.estimate.points`, one catalog row per object (the campaign's
pair and truth columns, then those of every catalog) and one header builder; then the
task's :class:`~pqrshear.estimate.BlockSums`.
No row holds a time or a host name, so equal seeds give equal rows on any executor;
timing travels separately (:attr:`TaskOutput.timing`).
"""

from __future__ import annotations

import importlib
import math
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .. import flags as F
from ..config import Config
from ..errors import ConfigError, RunError
from ..estimate import BlockSums
from ..estimate.points import CENTER_INDEX, N_POINTS, expand_table
from ..io.columns import Column
from ..methods import MethodResult, make_method
from ..methods.fit import fit_values
from ..methods.rows import (
    catalog_columns,
    catalog_header,
    empty_rows,
    fill_terms,
    header_number,
    rejected,
    write_result,
)
from ..runtime.executors import error_text
from .plan import Task, pair_rng

__all__ = [
    "ObjectMeasurement",
    "from_fit_result",
    "measure_pair",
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


@dataclass
class ObjectMeasurement:
    """What a measure function reports for one object: its truth and its method's result.

    Attributes
    ----------
    truth : dict
        Simulation truth, keys from :data:`TRUTH_KEYS` (missing keys are stored as NaN).
    result : MethodResult
        What the method measured (:mod:`pqrshear.methods`): flags (one of
        ``estimate.drop_flags``, by default the failures, drops the object's pair), its
        columns, and its samples or terms.
    """

    truth: dict
    result: MethodResult

    @property
    def flags(self) -> int:
        return self.result.flags

    @flags.setter
    def flags(self, value: int) -> None:
        self.result.flags = int(value)

    def _sample(self, k):
        s = self.result.samples
        return np.zeros(0) if s is None and k < 2 else (None if s is None else s[k])

    g1 = property(lambda self: self._sample(0), doc="shape samples g1 (empty: none)")
    g2 = property(lambda self: self._sample(1), doc="shape samples g2 (empty: none)")
    weights = property(lambda self: self._sample(2), doc="sample weights (None: equal)")
    T = property(lambda self: self._sample(3), doc="size samples (None: none)")
    n_epochs = property(lambda self: self.result.n_epochs)

    @property
    def epoch_flags_or(self) -> int:
        ef = self.result.epoch_flags
        return 0 if ef is None else int(np.bitwise_or.reduce(np.asarray(ef, np.int64),
                                                              initial=0))

    def __getattr__(self, name):  # the method's own values: nlike, ess, s2n ...
        values = self.__dict__.get("result")
        if values is not None and name in values.values:
            return values.values[name]
        raise AttributeError(name)


def from_fit_result(truth: dict, result) -> ObjectMeasurement:
    """The measurement of a :class:`~pqrshear.fitting.GalaxyFit` (what the model-fit
    method reports, :func:`pqrshear.methods.fit.fit_values`), with its truth columns.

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
    from types import SimpleNamespace

    samples = getattr(result, "samples", None)
    if samples is not None and not hasattr(samples, "samples"):  # a bare array
        samples = SimpleNamespace(samples=np.asarray(samples, dtype=np.float64),
                                  weights=getattr(result, "weights", None),
                                  ess=getattr(result, "ess", math.nan), diagnostics={})
    nan6 = np.full(6, np.nan)
    fit = SimpleNamespace(
        flags=int(result.flags), samples=samples, lm=getattr(result, "lm", None),
        psf=getattr(result, "psf", None), error=getattr(result, "error", ""),
        pars=np.asarray(getattr(result, "pars", nan6), np.float64),
        pars_err=np.asarray(getattr(result, "pars_err", nan6), np.float64),
        s2n=getattr(result, "s2n", math.nan), nlike=getattr(result, "nlike", 0),
        bulge_fraction=getattr(result, "bulge_fraction", math.nan))
    x = None if samples is None else np.asarray(samples.samples, dtype=np.float64)
    w = None if samples is None or samples.weights is None else \
        np.asarray(samples.weights, dtype=np.float64)
    values = fit_values(fit)
    return ObjectMeasurement(dict(truth), MethodResult(
        flags=int(result.flags) | F.chi2_flag(values["chi2per"]), message=fit.error or "",
        values=values,
        samples=None if x is None else (x[:, 2].copy(), x[:, 3].copy(), w, x[:, 4].copy()),
        n_epochs=int(getattr(result, "n_epochs", 1)),
        epoch_flags=getattr(result, "unused_epoch_flags", None)))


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
    distribution (:meth:`pqrshear.config.Config.joint_prior`)."""
    return config.joint_prior()


def half_points(config: Config, sign: float = 1.0) -> np.ndarray:
    """The expansion points of the ``+shear`` half (``sign`` 1) or the ``-shear`` half
    (:meth:`pqrshear.config.Config.half_points`)."""
    return config.half_points(sign)


def measure_pair(config: Config, pair_id: int, rng: np.random.Generator, method=None):
    """Simulate one ring pair and measure both members: the adapter to ``sim`` and the
    measurement method.

    The only code that calls :func:`pqrshear.sim.simulate_sheared_pairs`: the pair of
    :func:`sim_spec`, each member measured by the configuration's method
    (:func:`pqrshear.methods.make_method`; ``"fit"``: ``fit.model`` fitted with the priors
    of :func:`population_prior` and the settings of ``fit``) at its half's expansion
    points.  Failures of a measurement are flags; an exception fails the task.

    With ``sim.paired_shear`` the pair is rendered under ``+shear`` and ``-shear``
    (:func:`pqrshear.sim.simulate_sheared_pairs`: the same galaxies and noise) and the
    second half is measured with the same random numbers as the first, so that the
    sampling noise is common to both halves too; the first half is exactly what a
    campaign without ``paired_shear`` measures.

    Parameters
    ----------
    config : Config
    pair_id : int
        Global pair id (unused: the stream carries the identity).
    rng : numpy.random.Generator
        The pair's stream; the simulation and then both measurements draw from it in order.
    method : MeasurementMethod, optional
        Default: the configuration's.

    Returns
    -------
    list of ObjectMeasurement
        Two (member 0, member 1), or four with ``paired_shear`` (``+shear``, then
        ``-shear``).
    """
    from ..sim import simulate_sheared_pairs

    method = make_method(config) if method is None else method
    spec = sim_spec(config)
    shears = [tuple(config.sim.shear)]
    if config.sim.paired_shear:
        shears.append((-config.sim.shear[0], -config.sim.shear[1]))
    pairs = simulate_sheared_pairs(spec, rng, shears)
    state = rng.bit_generator.state
    out = []
    for sign, pair in zip((1.0, -1.0), pairs, strict=False):
        rng.bit_generator.state = state  # the same measurement draws for both halves
        points = half_points(config, sign)
        for obs, truth in zip(pair.obs, pair.truth, strict=True):
            out.append(ObjectMeasurement(truth_of(truth), method.measure(obs, points, rng)))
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


def id_columns() -> list[Column]:
    """A campaign catalog's own columns: which pair, member and task, and the truth."""
    cols = [Column("id", "i8", doc="object id: 2 pair_id + member"),
            Column("pair_id", "i8", doc="global ring-pair id"),
            Column("member", "i2", doc="0: the drawn galaxy, 1: rotated by 90 degrees"),
            Column("shear_sign", "i2", doc="+1: sheared by sim.shear; -1: by -sim.shear "
                                           "(paired_shear)"),
            Column("task", "i4", doc="task that measured the object")]
    return cols + [Column(f"true_{k}", "f8", unit=_TRUTH_UNITS.get(k, ""), doc=_TRUTH_DOCS[k])
                   for k in TRUTH_KEYS]


def task_columns(method, n_points: int = N_POINTS) -> list[Column]:
    """The columns of a campaign catalog of ``method`` (``E = n_points`` expansion shears):
    :func:`id_columns`, then those of every catalog (:mod:`pqrshear.methods.rows`)."""
    return catalog_columns(id_columns(), method, n_points)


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
    columns : list of Column
        The catalog's columns (:func:`task_columns`: units and descriptions).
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
    columns: list | None = None


def run_task(config: Config, task: Task, measure: Callable | None = None,
             config_hash: str | None = None, context: dict | None = None) -> TaskOutput:
    """Measure a task's pairs and build its catalog rows and partial sums.

    Parameters
    ----------
    config : Config
    task : Task
    measure : callable, optional
        ``measure(config, pair_id, rng) -> [ObjectMeasurement, ObjectMeasurement]``;
        default :func:`measure_pair` with the configuration's method.
    config_hash : str, optional
        Science hash for the header (computed if not given).
    context : dict, optional
        What the campaign adds to the configuration to build its method
        (:func:`pqrshear.methods.make_method`), e.g. ``templates``: the path of the template
        set of ``method: moments`` (:func:`pqrshear.campaign.templates.campaign_method_context`).

    Returns
    -------
    TaskOutput

    Raises
    ------
    RunError
        The measure function failed or returned something else than two measurements.
    """
    t_cpu, t_wall = time.thread_time(), time.perf_counter()
    method = make_method(config, **(context or {}))
    if measure is None:
        def measure(c, pid, rng):
            return measure_pair(c, pid, rng, method)
    if not callable(measure):
        raise RunError("measure must be callable", value=measure)
    objs = _measure_task(config, task, measure)
    halves = 2 if config.sim.paired_shear else 1
    rows = _task_rows(config, task, method, objs, halves)
    results = [o.result for o in objs]
    est = config.estimate
    out = rejected(rows, results, est.drop_flags)
    sums, tables = [], []
    for h_sign in (1.0, -1.0)[:halves]:
        sel = np.flatnonzero(rows["shear_sign"] == h_sign)
        points = half_points(config, h_sign)
        sub = rows[sel]
        fill_terms(sub, [results[i] for i in sel], config.joint_prior().full, points,
                   est.correction, est.n_groups)
        rows[sel] = sub
        sums.append(BlockSums.from_terms(points, sub["qp"], sub["curv"], sub["usable"],
                                         sub["flags"], sub["pair_id"] - task.first_pair,
                                         est.blocks_per_task, out[sel]))
        tables.append(expand_table(points))
    header = task_header(config, task, method, config_hash or config.hash())
    timing = {"cpu_s": time.thread_time() - t_cpu, "wall_s": time.perf_counter() - t_wall,
              "host": socket.gethostname()}
    text = config.science_json().encode()
    cfg_table = np.array([(text,)], dtype=[("json", f"S{len(text)}")])
    return TaskOutput(task, rows, sums[0], header, tables[0], timing, cfg_table,
                      sums[1] if halves == 2 else None, tables[1] if halves == 2 else None,
                      task_columns(method, N_POINTS))


def _measure_task(config: Config, task: Task, measure: Callable) -> list:
    per_pair = 4 if config.sim.paired_shear else 2
    ppt = config.run.pairs_per_task
    objs: list[ObjectMeasurement] = []
    for pid in task.pair_ids:
        got = measure(config, int(pid), pair_rng(config.seed, ppt, int(pid)))
        if len(got) != per_pair or not all(isinstance(o, ObjectMeasurement) for o in got):
            raise RunError(f"measure function returned {type(got).__name__} for pair "
                           f"{pid}; expected {per_pair} ObjectMeasurement", value=int(pid))
        objs.extend(got)
    return objs


def _task_rows(config: Config, task: Task, method, objs, halves: int) -> np.ndarray:
    """The rows of a task's objects: identification, truth and the method's results."""
    per_pair = 2 * halves
    rows = empty_rows(task_columns(method, N_POINTS), len(objs))
    pair_ids = np.repeat(task.pair_ids, per_pair)
    member = np.tile(np.array([0, 1], dtype=np.int16), task.n_pairs * halves)
    sign = np.tile(np.repeat(np.array([1, -1][:halves], dtype=np.int16), 2), task.n_pairs)
    rows["id"], rows["pair_id"], rows["member"] = 2 * pair_ids + member, pair_ids, member
    rows["shear_sign"], rows["task"] = sign, task.index
    for key in TRUTH_KEYS:
        rows[f"true_{key}"] = [float(o.truth.get(key, math.nan)) for o in objs]
    for row, o in zip(rows, objs, strict=True):
        write_result(row, o.result, method.name)
    return rows


def task_header(config: Config, task: Task, method, config_hash: str) -> dict:
    """A campaign catalog's header: the keys of every catalog
    (:func:`pqrshear.methods.rows.catalog_header`) and the campaign's own."""
    own = {
        "SKYUNIT": ("pix", "unit of the Jacobians' sky coordinates"),
        "TASK": (task.index, "task number"),
        "PPT": (config.run.pairs_per_task, "pair p: spawn_key (p // PPT, p % PPT)"),
        "PAIR0": (task.first_pair, "first global pair id"),
        "NPAIRS": (task.n_pairs, "ring pairs in this task"),
        "SIMMODEL": (config.sim.model, "simulated galaxy profile"),
        "S2N": (header_number(config.sim.s2n), "matched S/N of the mean galaxy"),
        "SHEAR1": (config.sim.shear[0], "true shear g1"),
        "SHEAR2": (config.sim.shear[1], "true shear g2"),
        "EXPTRUTH": (CENTER_INDEX, "P,Q,R index expanded about the stencil centre"),
        "PAIRED": (bool(config.sim.paired_shear), "pairs rendered under +shear and -shear"),
    }
    return catalog_header("campaign", config, method, config_hash, own)


def execute_task(config: Config, task: Task, measure: Callable | None = None,
                 config_hash: str | None = None, context: dict | None = None):
    """Run a task in a worker, turning any exception into text (errors must cross processes).

    Returns
    -------
    ("ok", TaskOutput) or ("error", str)
        The error text holds the exception's type, message and traceback.
    """
    try:
        return "ok", run_task(config, task, measure, config_hash, context)
    except Exception as exc:  # noqa: BLE001 - a failing task is recorded, the rest go on
        return "error", error_text(exc)

