"""One catalog schema and one header builder for every method and every command.

A catalog row is the command's identification columns (a campaign's pair and truth, a
measurement's input id and index), then the columns every object has, whatever measured
it (:func:`object_columns`): ``flags``, ``message``, the method's own columns, the
exposures used (``n_epochs``, ``epoch_flags_or``), the stencil centre ``expand`` and the
BA14 terms at the ``E`` expansion points (:func:`pqrshear.io.columns.ba14_columns`).
:func:`write_result` puts a :class:`~.base.MethodResult` into its row and
:func:`fill_terms` turns the results' samples (or terms) into P, Q, R, ``qp``, ``curv``
and ``usable`` with the shared estimator.  :func:`catalog_header` writes the keys every
catalog has (provenance, the method's own, the estimator's) beside the command's own;
each key has one meaning in every catalog.
"""

from __future__ import annotations

import math

import numpy as np

from .. import __version__
from ..errors import PqrshearValueError
from ..estimate.pergalaxy import pqr_terms, terms_at_points
from ..estimate.points import CENTER_INDEX, ZERO_INDEX
from ..flags import flag_mask
from ..io.columns import Column, ba14_columns, catalog_dtype, epoch_columns

__all__ = ["MESSAGE_LEN", "object_columns", "catalog_columns", "empty_rows", "write_result",
           "fill_terms", "rejected", "catalog_header", "message_bytes", "header_number"]

#: bytes of the ``message`` column
MESSAGE_LEN = 320

_NO_SAMPLES = (np.zeros(0), np.zeros(0), None, None)


def object_columns(method, n_points: int) -> list[Column]:
    """The columns every object's row has after the command's identification columns."""
    return ([Column("flags", "i4", doc="flags, bits of pqrshear.flags (0: clean)"),
             # on disk (storage layout 2), the messages of the rows that have one go to
             # the MESSAGES table
             Column("message", f"S{MESSAGE_LEN}",
                    doc="why the object is flagged (object and problem)",
                    store="hdu:MESSAGES")]
            + list(method.columns()) + epoch_columns()
            + [Column("expand", "f8", (2,), doc="the stencil centre s0 of the expansion "
                                                "points", store="header:EXPAND1,EXPAND2")]
            + ba14_columns(n_points))


def catalog_columns(id_columns, method, n_points: int) -> list[Column]:
    """A command's identification columns, then :func:`object_columns`.

    Raises
    ------
    PqrshearValueError
        Two columns share a name (a method column clashing with a common one).
    """
    cols = list(id_columns) + object_columns(method, n_points)
    names = [c.name.lower() for c in cols]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise PqrshearValueError(f"method {method.name!r}: catalog columns {dup} are "
                                 "defined twice", value=dup)
    return cols


def empty_rows(columns, n: int) -> np.ndarray:
    """``n`` rows of ``columns``: floats NaN, integers 0, ``usable`` False."""
    rows = np.zeros(n, dtype=catalog_dtype(columns))
    for name in rows.dtype.names:
        if rows.dtype[name].base.kind == "f":
            rows[name] = np.nan
    return rows


def message_bytes(text: str) -> bytes:
    """``text`` as the ``message`` column holds it (UTF-8, cut to :data:`MESSAGE_LEN`)."""
    b = text.encode("utf-8", "replace")
    return b if len(b) <= MESSAGE_LEN else b[: MESSAGE_LEN - 3] + b"..."


def write_result(row, result, name: str = "") -> None:
    """Put a method's result into its catalog ``row`` (flags are OR-ed in).

    Raises
    ------
    PqrshearValueError
        A value names no column of the row (``name``: the method, for the message).
    """
    row["flags"] |= int(result.flags)
    if result.message:
        row["message"] = message_bytes(result.message)
    names = row.dtype.names
    for key, value in result.values.items():
        if key not in names:
            raise PqrshearValueError(f"method {name!r} returned value {key!r}, which is not "
                                     "one of its columns", value=key)
        row[key] = value
    row["n_epochs"] = int(result.n_epochs)
    if result.epoch_flags is not None:
        row["epoch_flags_or"] = int(np.bitwise_or.reduce(
            np.asarray(result.epoch_flags, dtype=np.int64).reshape(-1), initial=0))


def fill_terms(rows, results, prior, points, correction=None, n_groups: int = 10) -> None:
    """P, Q, R, ``qp``, ``curv`` and ``usable`` of every row from its method's result.

    Samples go through :func:`~pqrshear.estimate.pergalaxy.terms_at_points` (with the
    ratio-bias ``correction``), in one batch; terms given directly through
    :func:`~pqrshear.estimate.pergalaxy.pqr_terms` (no correction: there are no samples).
    A row without either keeps NaN terms and ``usable`` False.
    """
    points = np.asarray(points, dtype=np.float64)
    rows["expand"] = points[CENTER_INDEX] if len(points) > CENTER_INDEX else np.nan
    samples = [r.samples if r is not None and r.samples is not None else _NO_SAMPLES
               for r in results]
    P, Q, R, qp, curv, usable = terms_at_points(prior, samples, points, correction, n_groups)
    rows["P"], rows["Q"], rows["R"] = P, Q, R
    rows["qp"], rows["curv"], rows["usable"] = qp, curv, usable
    e = points.shape[0]
    for i, r in enumerate(results):
        if r is None or r.terms is None:
            continue
        p, q, rr = (np.asarray(t, dtype=np.float64) for t in r.terms)
        if p.shape != (e,) or q.shape != (e, 2) or rr.shape != (e, 2, 2):
            raise PqrshearValueError(f"object {i}: terms must be P ({e},), Q ({e}, 2), "
                                     f"R ({e}, 2, 2); got {p.shape}, {q.shape}, {rr.shape}",
                                     value=i)
        rows["P"][i], rows["Q"][i], rows["R"][i] = p, q, rr
        rows["qp"][i], rows["curv"][i], rows["usable"][i] = pqr_terms(p, q, rr)


def rejected(rows, results, drop_flags) -> np.ndarray:
    """Objects that stay out of the ensemble: a flag of ``drop_flags``, or nothing
    measured (no samples, no terms)."""
    measured = np.array([r is not None and r.measured for r in results], dtype=bool)
    return ((rows["flags"] & flag_mask(drop_flags)) != 0) | ~measured


def catalog_header(kind: str, config, method, config_hash: str, own: dict) -> dict:
    """The header of a catalog: the keys every catalog has, then the command's ``own``.

    Parameters
    ----------
    kind : str
        ``"campaign"`` or ``"measure"`` (key ``PQRCAT``).
    config : Config or MeasureConfig
    method : MeasurementMethod
        Its name (``MEASMETH``) and its own keys
        (:meth:`~pqrshear.methods.base.MeasurementMethod.header`).
    config_hash : str
        The science hash (``CFGHASH``).
    own : dict
        The command's keys; a key may not be one of the common ones.

    Raises
    ------
    PqrshearValueError
        A method or command key is also a common key (it would take two meanings).
    """
    est = config.estimate
    center = tuple(config.stencil_center)
    common = {
        "PQRCAT": (kind, "pqrshear catalog of: campaign, measure"),
        "PQRVERS": (__version__, "pqrshear version"),
        "SEED": (config.seed, "root seed of every random stream"),
        "CFGHASH": (config_hash, "science hash of the configuration"),
        "MEASMETH": (method.name, "measurement method (pqrshear.methods registry)"),
        "SHSIGMA": (config.shape_sigma, "sigma of the BA14 shape prior"),
        "SIZEVAR": (config.size_variable, "what the T prior describes in P, Q, R"),
        "EXPAND1": (center[0], "stencil centre s0, component 1"),
        "EXPAND2": (center[1], "stencil centre s0, component 2"),
        "STEP": (est.stencil_step, "stencil spacing of the expansion points"),
        "EXPZERO": (ZERO_INDEX, "P,Q,R index expanded about zero"),
        "EXPCEN": (CENTER_INDEX, "P,Q,R index expanded about s0 (EXPAND1,2)"),
        "METHOD": (est.expand, "estimate pqrshear shear reports by default"),
        "DROPMASK": (flag_mask(est.drop_flags), "flags that keep an object out"),
        "CORRECT": (str(est.correction), "per-galaxy ratio-bias correction"),
    }
    out = dict(common)
    for source, keys in ((f"method {method.name!r}", method.header()), (kind, own)):
        clash = sorted(set(keys) & set(out))
        if clash:
            raise PqrshearValueError(f"{source}: header keys {clash} are taken", clash)
        out.update(keys)
    return out


def header_number(x: float):
    """A float for a FITS header (infinity as the string 'inf')."""
    return str(x) if math.isinf(x) else x
