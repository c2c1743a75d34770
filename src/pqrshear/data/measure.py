"""Measuring input objects: fit, sample, and P, Q, R at every expansion point; catalog rows.

Every object of an input file gets one catalog row (:func:`measure_columns`), in input order,
flagged or not.  Object ``k`` (its position in the file) draws its random numbers from
``SeedSequence(seed, spawn_key=(k,))``, so a row depends on neither the chunking, the
executor, nor the order in which chunks run: a resumed measurement equals an uninterrupted
one, byte for byte.

P, Q, R are stored at ``E = 10`` expansion shears, the layout of campaign catalogs
(:func:`pqrshear.estimate.expansion_points`): index 0 is zero, indices 1..9 the 3x3 stencil
``s0 + h (i, j)``, ``i, j in (-1, 0, 1)``, with index 5 (:data:`CENTER_INDEX`) the expansion
shear ``s0`` itself (``estimate.center``, spacing ``h = estimate.stencil_step``).  Beside
``P (E,)``, ``Q (E, 2)``, ``R (E, 2, 2)`` the rows hold the terms ``qp = Q/P`` and
``curv = QQ^T/P^2 - R/P`` (bias-corrected when ``estimate.correction`` is set, and then not
recomputable from P, Q, R) and ``usable (E,)``.  :mod:`pqrshear.data.catalog_shear` needs
only these.

Multi-epoch objects (MEDS with ``input.epochs`` ``single`` or ``all``): the cutouts read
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

import numpy as np

from .. import __version__
from .. import flags as F
from ..config import MeasureConfig
from ..errors import PqrshearValueError
from ..estimate.pergalaxy import terms_at_points
from ..estimate.points import CENTER_INDEX, N_POINTS, ZERO_INDEX, expand_table, expansion_points
from ..io.columns import (
    PAR_NAMES,
    Column,
    ba14_columns,
    catalog_dtype,
    epoch_columns,
    fit_columns,
)
from ..observation import ObservationList
from .sources import StampRecord

__all__ = ["MESSAGE_LEN", "measure_columns", "rows_dtype", "measure_points", "object_rng",
           "measure_records", "measure_chunk", "catalog_header", "expand_table",
           "attach_columns"]

MESSAGE_LEN = 320


def measure_columns() -> list[Column]:
    """The columns of a measurement catalog (before any columns carried from the input).

    ``id``, ``index`` (position in the input), ``message`` (why it is flagged, naming
    object and problem), the fit's columns (:func:`pqrshear.io.columns.fit_columns`),
    ``expand (2,)`` (the stencil centre ``s0``) and the BA14 terms at the ``E = 10``
    expansion points (module notes).
    """
    cols = [Column("id", "i8", doc="object id from the input"),
            Column("index", "i8", doc="position in the input (keys the object's stream)")]
    fit = fit_columns()
    # on disk, the messages of the rows that have one go to the MESSAGES table
    cols += fit[:1] + [Column("message", f"S{MESSAGE_LEN}",
                              doc="why the object is flagged (object and problem)",
                              store="hdu:MESSAGES")] + fit[1:]
    cols += epoch_columns()
    cols.append(Column("ess_shape", "f8", store="f4",
                       doc="effective number of samples of the weights "
                       "times the shape prior at zero shear, what P, Q, R rest on (with "
                       "prior.size area or det they carry a size factor too; with "
                       "fit.isample.target posterior, LOW_ESS is set on it; NaN: no "
                       "samples)"))
    cols.append(Column("expand", "f8", (2,), doc="the stencil centre s0 of the expansion "
                                                 "points", store="header:EXPAND1,EXPAND2"))
    return cols + ba14_columns(N_POINTS)


def rows_dtype() -> np.dtype:
    """The numpy dtype of :func:`measure_columns`."""
    return catalog_dtype(measure_columns())


def measure_points(cfg: MeasureConfig) -> np.ndarray:
    """The (10, 2) expansion shears of a configuration: zero, then the stencil about s0."""
    return expansion_points(cfg.stencil_center, cfg.estimate.stencil_step)


def object_rng(seed: int, index: int) -> np.random.Generator:
    """The generator of input object ``index``: ``SeedSequence(seed, spawn_key=(index,))``."""
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(int(index),)))


def _message(text: str) -> bytes:
    b = text.encode("utf-8", "replace")
    return b if len(b) <= MESSAGE_LEN else b[: MESSAGE_LEN - 3] + b"..."


def _empty_rows(records) -> np.ndarray:
    rows = np.zeros(len(records), dtype=rows_dtype())
    for name in rows.dtype.names:
        if rows.dtype[name].base.kind == "f":
            rows[name] = np.nan
    rows["usable"] = False
    return rows


def _fill(row, fit, shape=None):
    """The fit's columns of ``row`` (``ess_shape`` with the shape prior ``shape``); returns
    the samples ``(g1, g2, weights, T)`` or None."""
    lm = fit.lm
    row["flags"] |= int(fit.flags)
    pars, errs = fit.pars, fit.pars_err
    for k, p in enumerate(PAR_NAMES):
        row[p], row[f"{p}_err"] = pars[k], errs[k]
    row["s2n"] = fit.s2n
    if lm is not None and lm.dof > 0:
        row["chi2per"] = lm.chi2 / lm.dof
    if fit.psf is not None:
        row["psf_T"] = fit.psf.T
    row["nlike"] = fit.nlike
    row["bulge_fraction"] = fit.bulge_fraction
    if fit.error:
        row["message"] = _message(fit.error)
    sr = fit.samples
    if not fit.usable or sr is None:
        return None
    row["ess"], row["n_samples"] = sr.ess, sr.samples.shape[0]
    if "ess_posterior" in sr.diagnostics:  # the posterior target computed it
        row["ess_shape"] = sr.diagnostics["ess_posterior"]
    elif shape is not None:
        from ..fitting import effective_sample_size

        row["ess_shape"] = effective_sample_size(
            sr.weights * shape.density(sr.samples[:, 2], sr.samples[:, 3]))
    return sr.samples[:, 2], sr.samples[:, 3], sr.weights, sr.samples[:, 4]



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


def measure_records(cfg: MeasureConfig, records: list[StampRecord]) -> np.ndarray:
    """Fit every record and return its catalog rows (never raises for a bad object).

    Records without an observation keep their reader flags and message.  An object whose
    fit raises an unexpected exception is flagged ``EXCEPTION`` with the message.  A record
    of several epochs (an ObservationList) is fitted jointly; ``n_epochs`` and
    ``epoch_flags_or`` say which epochs were used (module notes).
    """
    from ..fitting import fit_galaxy

    prior = cfg.joint_prior()
    points = measure_points(cfg)
    rows = _empty_rows(records)
    rows["expand"] = cfg.stencil_center
    samples = [(np.zeros(0), np.zeros(0), None, None)] * len(records)
    for i, (row, rec) in enumerate(zip(rows, records, strict=True)):
        row["id"], row["index"] = rec.id, rec.index
        row["flags"] = rec.flags
        row["message"] = _message(rec.message)
        epoch_flags = np.array(rec.epoch_flags, dtype=np.int64)
        row["n_epochs"] = 0
        row["epoch_flags_or"] = _or(epoch_flags)
        if rec.obs is None:
            continue
        multi = isinstance(rec.obs, ObservationList)
        try:
            obs = _fit_input(rec.obs)
            fit = fit_galaxy(obs, model=cfg.fit_model, prior=prior,
                             sampler=cfg.fit.sampler, rng=object_rng(cfg.seed, rec.index),
                             sampler_kw=cfg.fit.sampler_kw(), **cfg.fit.galaxy_kw())
            read = epoch_flags == 0
            fitted = fit.unused_epoch_flags
            epoch_flags[read] = fitted
            row["n_epochs"] = fit.n_epochs
            row["epoch_flags_or"] = _or(epoch_flags)
            got = _fill(row, fit, prior.shape)
            if got is not None:
                samples[i] = got
            if multi:
                used = [int(k) for k in np.asarray(rec.cutouts)[read]]
                error = _name_cutouts(fit.error or "", used, rec.epoch_name)
                note = rec.message
                if fitted.any():
                    note, error = _fit_note(rec, used, fitted, error)
                if note or error:
                    row["message"] = _message("; ".join(t for t in (error, note) if t))
                if epoch_flags.any():
                    if row["n_epochs"] > 0:
                        row["flags"] |= F.EPOCHS_DROPPED
                    else:  # no epoch usable: the object carries what was wrong with each
                        row["flags"] |= row["epoch_flags_or"]
        except Exception as exc:  # noqa: BLE001 - one object must not stop the others
            row["flags"] |= F.EXCEPTION
            row["message"] = _message(f"object {rec.index} (id {rec.id}): "
                                      f"{type(exc).__name__}: {exc}")
        if row["flags"] and not row["message"]:
            row["message"] = _message(F.flags_to_string(int(row["flags"])))
    est = cfg.estimate
    rows["P"], rows["Q"], rows["R"], rows["qp"], rows["curv"], rows["usable"] = \
        terms_at_points(prior.full, samples, points, est.correction, est.n_groups)
    return rows


def measure_chunk(cfg: MeasureConfig, chunk: int, records: list[StampRecord]):
    """Worker entry point: ``("ok", (chunk, rows))`` or ``("error", text)``; never raises."""
    try:
        return "ok", (chunk, measure_records(cfg, records))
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
    """Header keywords of a measurement catalog (provenance; nothing time-dependent).

    ``epochs`` is the resolved ``input.epochs`` (:func:`~pqrshear.data.runner.resolve_epochs`).
    """
    est = cfg.estimate
    return {
        "PQRCAT": ("measure", "pqrshear measurement catalog"),
        "PQRVERS": (__version__, "pqrshear version"),
        "INPUT": (input_name[-60:], "input file (base name)"),
        "INKIND": (source_identity["kind"], "input format"),
        "NOBJ": (source_identity["n_objects"], "objects in the input"),
        "IDSHA": (source_identity["ids_sha256"], "sha256 of the input ids (16 hex)"),
        "CONTSHA": (source_identity.get("content_sha256", ""),
                    "sha256 of the input contents (sampled)"),
        "EPOCHS": (epochs, "MEDS cutouts fitted: coadd, single (1..), all"),
        "CUTOUT": (cfg.input.cutout, "MEDS cutout index fitted with EPOCHS coadd"),
        "SEED": (cfg.seed, "object k: SeedSequence(SEED, spawn_key=(k,))"),
        "CFGHASH": (cfg.hash(), "config science hash, epochs resolved"),
        "MODEL": (cfg.fit_model, "fitted model"),
        "SAMPLER": (cfg.fit.sampler, "likelihood sampler"),
        "SHSIGMA": (cfg.shape_sigma, "sigma of the BA14 shape prior"),
        "SIZEVAR": (cfg.prior.size, "what the T prior describes in P, Q, R"),
        "EXPAND1": (cfg.stencil_center[0], "stencil centre s0, component 1"),
        "EXPAND2": (cfg.stencil_center[1], "stencil centre s0, component 2"),
        "METHOD": (est.expand, "estimate pqrshear shear reports by default"),
        "STEP": (est.stencil_step, "stencil spacing of the expansion points"),
        "EXPZERO": (ZERO_INDEX, "P,Q,R index expanded about zero"),
        "EXPCEN": (CENTER_INDEX, "P,Q,R index expanded about s0"),
        "DROPMASK": (F.flag_mask(est.drop_flags), "flags that keep an object out"),
        "CORRECT": (str(est.correction), "per-galaxy ratio-bias correction"),
    }
