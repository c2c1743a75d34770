"""Measuring input objects: the configuration's method, P, Q, R at every expansion point,
catalog rows.

Every object of an input file gets one catalog row (:func:`measure_columns`), in input order,
flagged or not.  It is measured by the method the configuration names (key ``method``,
:mod:`pqrshear.methods`; ``fit``: the model fit) and written through the schema every
catalog shares (:mod:`pqrshear.methods.rows`).  Object ``k`` (its position in the file)
draws its random numbers from ``SeedSequence(seed, spawn_key=(k,))``, so a row depends on
neither the chunking, the executor, nor the order in which chunks run: a resumed
measurement equals an uninterrupted one, byte for byte.

P, Q, R are stored at ``E = 10`` expansion shears, the layout of campaign catalogs
(:func:`pqrshear.estimate.expansion_points`): index 0 is zero, indices 1..9 the 3x3 stencil
``s0 + h (i, j)``, ``i, j in (-1, 0, 1)``, with index 5
(:data:`~pqrshear.estimate.points.CENTER_INDEX`) the expansion shear ``s0`` itself
(``estimate.center``, spacing ``h = estimate.stencil_step``).  Beside
``P (E,)``, ``Q (E, 2)``, ``R (E, 2, 2)`` the rows hold the terms ``qp = Q/P`` and
``curv = QQ^T/P^2 - R/P`` (bias-corrected when ``estimate.correction`` is set, and then not
recomputable from P, Q, R) and ``usable (E,)``.  :mod:`pqrshear.data.catalog_shear` needs
only these.

Multi-epoch objects (MEDS with ``input.epochs`` ``single`` or ``all``, or ``auto`` for an
object with single epochs; column ``epochs_used`` says what was read): the cutouts read
are fitted jointly (:func:`~pqrshear.fitting.fit_galaxy` of an
:class:`~pqrshear.observation.ObservationList`; a list of one is fitted as its one
Observation).  ``n_epochs`` is the number of cutouts the fit used and ``epoch_flags_or``
the OR of the flags of those it did not (not read, or dropped by the fit: an empty or
badly weighted stamp, a PSF that cannot be fitted).  An object with a dropped epoch is
flagged ``EPOCHS_DROPPED`` (informational, no reason to drop it) and its ``message`` names
the cutouts and why; an object none of whose epochs can be used carries the OR of their
flags.
"""

from __future__ import annotations

import re
import traceback
from collections.abc import Callable

import numpy as np

from .. import flags as F
from ..config import MeasureConfig
from ..errors import PqrshearValueError
from ..estimate.points import expand_table
from ..io.columns import Column
from ..methods import make_method
from ..methods.rows import (
    MESSAGE_LEN,
    catalog_columns,
    empty_rows,
    fill_terms,
    message_bytes,
    write_result,
)
from ..methods.rows import catalog_header as common_header
from ..observation import ObservationList
from .sources import StampRecord

__all__ = ["MESSAGE_LEN", "measure_columns", "rows_dtype", "measure_points", "object_rng",
           "measure_records", "measure_chunk", "catalog_header", "expand_table",
           "attach_columns"]


def id_columns() -> list[Column]:
    """A measurement catalog's own columns: the input's id, the position in it, and what
    was read of the object (``epochs_used``: coadd, single or all; with ``input.epochs``
    ``auto`` it is decided per object)."""
    return [Column("id", "i8", doc="object id from the input"),
            Column("index", "i8", doc="position in the input (keys the object's stream)"),
            Column("epochs_used", "S6", doc="cutouts read: coadd (one stamp or cutout), "
                                            "single (MEDS cutouts 1..), all")]


def _config(cfg: MeasureConfig | None) -> MeasureConfig:
    from ..config import load_measure_config

    return load_measure_config() if cfg is None else cfg


def measure_columns(cfg: MeasureConfig | None = None, method=None) -> list[Column]:
    """The columns of a measurement catalog (before any columns carried from the input).

    ``id``, ``index`` (position in the input), then the columns of every catalog
    (:func:`pqrshear.methods.rows.object_columns`: ``flags``, ``message``, the method's
    own, the exposures used, ``expand (2,)`` and the BA14 terms at the ``E = 10``
    expansion points; module notes).  ``cfg`` selects the method (None: the defaults').
    """
    cfg = _config(cfg)
    method = make_method(cfg) if method is None else method
    return catalog_columns(id_columns(), method, len(measure_points(cfg)))


def rows_dtype(cfg: MeasureConfig | None = None) -> np.dtype:
    """The numpy dtype of :func:`measure_columns`."""
    from ..io.columns import catalog_dtype

    return catalog_dtype(measure_columns(cfg))


def measure_points(cfg: MeasureConfig) -> np.ndarray:
    """The (10, 2) expansion shears of a configuration: zero, then the stencil about s0
    (:meth:`pqrshear.config.MeasureConfig.expansion_points`)."""
    return cfg.expansion_points()


def object_rng(seed: int, index: int) -> np.random.Generator:
    """The generator of input object ``index``: ``SeedSequence(seed, spawn_key=(index,))``."""
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(int(index),)))


def _fit_input(obs):
    """What ``fit_galaxy`` is given: a list of one epoch is fitted as that Observation."""
    if isinstance(obs, ObservationList) and len(obs) == 1:
        return obs[0]
    return obs


_EXPOSURE = re.compile(r"\bexposure (\d+)\b")


def _name_cutouts(error: str, cutouts, name: str = "cutout") -> str:
    """The fit's ``exposure i`` (position in the list fitted) as ``cutout k`` of the file."""
    def cutout(m):
        i = int(m.group(1))
        return f"{name} {cutouts[i]}" if i < len(cutouts) else m.group(0)

    return _EXPOSURE.sub(cutout, error)


def _fit_note(rec, fitted_cutouts, fitted, error) -> tuple[str, str]:
    """The message of a joint fit that dropped epochs, and what is left of ``error``.

    Each epoch the fit dropped is named with its flags; the fit's error, when it is about
    one of them, becomes that epoch's detail instead of a message of its own.
    """
    notes, rest = [], error
    for k, f in zip(fitted_cutouts, fitted, strict=True):
        if not f:
            continue
        text = F.flags_to_string(int(f))
        label = f"{rec.epoch_name} {k}: "
        if rest.startswith(label):
            text = f"{rest[len(label):]} ({text})"
            rest = ""
        notes.append(f"{label}{text}")
    note = "dropped by the fit: " + "; ".join(notes)
    note = f"{rec.message}; {note}" if rec.message else \
        f"object {rec.index} (id {rec.id}): {note}"
    return note, rest


def _or(flags) -> int:
    return int(np.bitwise_or.reduce(np.asarray(flags, dtype=np.int64).reshape(-1),
                                    initial=0))


def measure_records(cfg: MeasureConfig, records: list[StampRecord],
                    on_object: Callable[[int], None] | None = None) -> np.ndarray:
    """Measure every record with the configuration's method and return its catalog rows
    (never raises for a bad object).

    ``on_object(n)``, when given, is called with the number of records done so far before
    each record after the first (progress; it must not raise).

    Records without an observation keep their reader flags and message.  An object whose
    measurement raises an unexpected exception is flagged ``EXCEPTION`` with the message.
    A record of several epochs (an ObservationList) is measured jointly; ``n_epochs`` and
    ``epoch_flags_or`` say which epochs were used (module notes).
    """
    method = make_method(cfg)
    points = measure_points(cfg)
    rows = empty_rows(measure_columns(cfg, method), len(records))
    results = []
    for i, (row, rec) in enumerate(zip(rows, records, strict=True)):
        if on_object is not None and i:
            on_object(i)
        results.append(_measure_record(row, rec, method, cfg, points))
    est = cfg.estimate
    fill_terms(rows, results, cfg.joint_prior().full, points, est.correction, est.n_groups)
    return rows


def _measure_record(row, rec: StampRecord, method, cfg: MeasureConfig, points):
    """Fill one record's row; its method's result (None: not measured)."""
    row["id"], row["index"] = rec.id, rec.index
    row["epochs_used"] = rec.epochs.encode()
    row["flags"] = rec.flags
    row["message"] = message_bytes(rec.message)
    epoch_flags = np.array(rec.epoch_flags, dtype=np.int64)
    row["n_epochs"] = 0
    row["epoch_flags_or"] = _or(epoch_flags)
    result = None
    if rec.obs is not None:
        try:
            result = method.measure(_fit_input(rec.obs), points,
                                    object_rng(cfg.seed, rec.index))
            write_result(row, result, method.name)
            _merge_epochs(row, rec, result, epoch_flags)
        except Exception as exc:  # noqa: BLE001 - one object must not stop the others
            result = None
            row["flags"] |= F.EXCEPTION
            row["message"] = message_bytes(f"object {rec.index} (id {rec.id}): "
                                           f"{type(exc).__name__}: {exc}")
    if row["flags"] and not row["message"]:
        row["message"] = message_bytes(F.flags_to_string(int(row["flags"])))
    return result


def _merge_epochs(row, rec: StampRecord, result, epoch_flags) -> None:
    """The reader's epoch flags with those the method left out; for several epochs, the
    message names the cutouts of the file and the object is flagged (module notes)."""
    read = epoch_flags == 0
    fitted = (np.zeros(int(read.sum()), dtype=np.int64) if result.epoch_flags is None
              else np.asarray(result.epoch_flags, dtype=np.int64))
    epoch_flags[read] = fitted
    row["epoch_flags_or"] = _or(epoch_flags)
    if not isinstance(rec.obs, ObservationList):
        return
    used = [int(k) for k in np.asarray(rec.cutouts)[read]]
    error = _name_cutouts(result.message or "", used, rec.epoch_name)
    note = rec.message
    if fitted.any():
        note, error = _fit_note(rec, used, fitted, error)
    if note or error:
        row["message"] = message_bytes("; ".join(t for t in (error, note) if t))
    if epoch_flags.any():
        if row["n_epochs"] > 0:
            row["flags"] |= F.EPOCHS_DROPPED
        else:  # no epoch usable: the object carries what was wrong with each
            row["flags"] |= row["epoch_flags_or"]


def measure_chunk(cfg: MeasureConfig, chunk: int, records: list[StampRecord],
                  progress_file: str | None = None):
    """Worker entry point: ``("ok", (chunk, rows))`` or ``("error", text)``; never raises.

    ``progress_file``: a path where the number of objects done so far is written after
    each object, for the calling process to show (best effort: a path this worker cannot
    write, e.g. on a Dask worker without the shared disk, is ignored).
    """
    def report(n):
        nonlocal progress_file
        if progress_file is None:
            return
        try:
            with open(progress_file, "w") as fh:
                fh.write(str(n))
        except OSError:
            progress_file = None

    try:
        return "ok", (chunk, measure_records(
            cfg, records, on_object=report if progress_file else None))
    except Exception as exc:  # noqa: BLE001 - errors must cross processes as text
        return "error", f"{type(exc).__name__}: {exc}\n" + traceback.format_exc(limit=20)


def attach_columns(rows: np.ndarray, extra: np.ndarray | None) -> np.ndarray:
    """``rows`` with the input's carried columns appended (``in_`` prefix on a name clash)."""
    if extra is None or not extra.dtype.names:
        return rows
    if len(extra) != len(rows):
        raise PqrshearValueError(f"{len(extra)} carried rows for {len(rows)} catalog rows",
                                 value=len(extra))
    taken = {n.lower() for n in rows.dtype.names}
    names = []
    for n in extra.dtype.names:
        new = n if n.lower() not in taken else f"in_{n}"
        taken.add(new.lower())
        names.append(new)
    pairs = list(zip(names, extra.dtype.names, strict=True))
    out = np.zeros(len(rows), dtype=rows.dtype.descr + [(new, extra.dtype[n]) for new, n in pairs])
    for n in rows.dtype.names:
        out[n] = rows[n]
    for new, n in pairs:
        out[new] = extra[n]
    return out


def catalog_header(cfg: MeasureConfig, source_identity: dict, input_name: str,
                   epochs: str = "coadd") -> dict:
    """Header keywords of a measurement catalog (provenance; nothing time-dependent): the
    keys of every catalog (:func:`pqrshear.methods.rows.catalog_header`) and the input's.

    ``epochs`` is the resolved ``input.epochs`` (:func:`~pqrshear.data.runner.resolve_epochs`).
    """
    own = {
        "INPUT": (input_name[-60:], "input file (base name)"),
        "INKIND": (source_identity["kind"], "input format"),
        **({"SKYUNIT": (source_identity["sky_unit"], "unit of the Jacobians' sky coordinates")}
           if source_identity.get("sky_unit") else {}),
        "NOBJ": (source_identity["n_objects"], "objects in the input"),
        "IDSHA": (source_identity["ids_sha256"], "sha256 of the input ids (16 hex)"),
        "CONTSHA": (source_identity.get("content_sha256", ""),
                    "sha256 of the input contents (sampled)"),
        "EPOCHS": (epochs, "MEDS cutouts fitted: coadd, single, all, auto"),
        "CUTOUT": (cfg.input.cutout, "MEDS cutout index fitted with EPOCHS coadd"),
        "STREAMS": ("object k: SeedSequence(SEED, spawn_key=(k,))", "random streams"),
    }
    return common_header("measure", cfg, make_method(cfg), cfg.hash(), own)
