"""Measuring input objects: fit, sample, and P, Q, R at every expansion point; catalog rows.

Every object of an input file gets one catalog row (:func:`catalog_dtype`), in input order,
flagged or not.  Object ``k`` (its position in the file) draws its random numbers from
``SeedSequence(seed, spawn_key=(k,))``, so a row depends on neither the chunking, the
executor, nor the order in which chunks run: a resumed measurement equals an uninterrupted
one, byte for byte.

P, Q, R are stored at ``E = 10`` expansion shears, the layout of campaign catalogs
(:func:`pqrshear.campaign.expansion_points`): index 0 is zero, indices 1..9 the 3x3 stencil
``s0 + h (i, j)``, ``i, j in (-1, 0, 1)``, with index 5 (:data:`CENTER_INDEX`) the expansion
shear ``s0`` itself (``estimate.expand``, spacing ``h = estimate.stencil_step``).  Beside
``P (E,)``, ``Q (E, 2)``, ``R (E, 2, 2)`` the rows hold the terms ``qp = Q/P`` and
``curv = QQ^T/P^2 - R/P`` (bias-corrected when ``estimate.correction`` is set, and then not
recomputable from P, Q, R) and ``usable (E,)``.  :mod:`pqrshear.data.shear` needs only these.
"""

from __future__ import annotations

import math
import traceback

import numpy as np

from .. import __version__
from .. import flags as F
from ..campaign.expansion import (
    CENTER_INDEX,
    POINT_NAMES,
    ZERO_INDEX,
    expand_table,
    expansion_points,
)
from ..estimate import galaxy_pqr
from .config import MeasureConfig
from .sources import StampRecord

__all__ = ["N_POINTS", "CENTER_INDEX", "ZERO_INDEX", "PAR_NAMES", "MESSAGE_LEN",
           "catalog_dtype", "read_rows", "measure_points", "object_rng", "measure_records",
           "measure_chunk", "catalog_header", "expand_table", "attach_columns"]

N_POINTS = len(POINT_NAMES)
PAR_NAMES = ("v", "u", "g1", "g2", "T", "flux")
MESSAGE_LEN = 160


def catalog_dtype() -> np.dtype:
    """Row layout of a measurement catalog (before any columns carried from the input).

    ``id``, ``index`` (position in the input), ``flags`` (:mod:`pqrshear.flags`),
    ``message`` (why it is flagged, naming object and problem); the LM fit ``v, u, g1, g2,
    T, flux`` and their ``*_err`` (sky units of the Jacobian; ``g`` is the reduced-shear
    shape); ``s2n``, ``chi2per`` (pixel chi^2 per degree of freedom), ``psf_T``, ``ess``,
    ``nlike``, ``n_samples``; ``expand (2,)`` (the stencil centre ``s0``) and the BA14
    terms at the ``E = 10`` expansion points (module notes).
    """
    e = N_POINTS
    fields = [("id", "i8"), ("index", "i8"), ("flags", "i4"), ("message", f"S{MESSAGE_LEN}")]
    fields += [(p, "f8") for p in PAR_NAMES] + [(f"{p}_err", "f8") for p in PAR_NAMES]
    fields += [("s2n", "f8"), ("chi2per", "f8"), ("psf_T", "f8"), ("ess", "f8"),
               ("nlike", "i8"), ("n_samples", "i8"), ("expand", "f8", (2,)),
               ("P", "f8", (e,)), ("Q", "f8", (e, 2)), ("R", "f8", (e, 2, 2)),
               ("qp", "f8", (e, 2)), ("curv", "f8", (e, 2, 2)), ("usable", "?", (e,))]
    return np.dtype(fields)


def measure_points(cfg: MeasureConfig) -> np.ndarray:
    """The (10, 2) expansion shears of a configuration: zero, then the stencil about s0."""
    return expansion_points(cfg.estimate.expand, cfg.estimate.stencil_step)


def object_rng(seed: int, index: int) -> np.random.Generator:
    """The generator of input object ``index``: ``SeedSequence(seed, spawn_key=(index,))``."""
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(int(index),)))


def _message(text: str) -> bytes:
    b = text.encode("utf-8", "replace")
    return b if len(b) <= MESSAGE_LEN else b[: MESSAGE_LEN - 3] + b"..."


def _empty_rows(records) -> np.ndarray:
    rows = np.zeros(len(records), dtype=catalog_dtype())
    for name in rows.dtype.names:
        if rows.dtype[name].base.kind == "f":
            rows[name] = np.nan
    rows["usable"] = False
    return rows


def _fill(row, fit, cfg, points, shape_prior):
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
    if fit.error:
        row["message"] = _message(fit.error)
    sr = fit.samples
    if not fit.usable or sr is None:
        return
    g = np.asarray(sr.samples[:, 2:4], dtype=np.float64)
    ok = np.all(np.isfinite(g), axis=1)
    w = np.where(ok, np.asarray(sr.weights, dtype=np.float64), 0.0)
    g = np.where(ok[:, None], g, 0.0)
    row["ess"], row["n_samples"] = sr.ess, g.shape[0]
    if not w.sum() > 0:
        return
    est = cfg.estimate
    n_groups = min(est.n_groups, g.shape[0])
    if est.correction is not None and n_groups < 2:
        return
    for k in range(points.shape[0]):
        gal = galaxy_pqr(shape_prior, g[None, :, 0], g[None, :, 1], weights=w[None],
                         expand=points[k],
                         correction=est.correction, n_groups=max(n_groups, 2))
        row["P"][k], row["Q"][k], row["R"][k] = gal.P[0], gal.Q[0], gal.R[0]
        row["qp"][k], row["curv"][k], row["usable"][k] = gal.qp[0], gal.curv[0], gal.usable[0]


def measure_records(cfg: MeasureConfig, records: list[StampRecord]) -> np.ndarray:
    """Fit every record and return its catalog rows (never raises for a bad object).

    Records without an observation keep their reader flags and message.  An object whose
    fit raises an unexpected exception is flagged ``EXCEPTION`` with the message.
    """
    from ..fitting import fit_galaxy

    prior = cfg.prior.joint_prior()
    shape_prior = prior.shape
    points = measure_points(cfg)
    rows = _empty_rows(records)
    rows["expand"] = cfg.estimate.expand
    for row, rec in zip(rows, records, strict=True):
        row["id"], row["index"] = rec.id, rec.index
        row["flags"] = rec.flags
        row["message"] = _message(rec.message)
        if rec.obs is None:
            continue
        try:
            fit = fit_galaxy(rec.obs, model=cfg.fit.model, prior=prior,
                             sampler=cfg.fit.sampler, rng=object_rng(cfg.seed, rec.index),
                             psf_ngauss=cfg.fit.psf_ngauss,
                             pixel_integration=cfg.fit.pixel_integration,
                             sampler_kw=cfg.fit.sampler_kw())
            _fill(row, fit, cfg, points, shape_prior)
        except Exception as exc:  # noqa: BLE001 - one object must not stop the others
            row["flags"] |= F.EXCEPTION
            row["message"] = _message(f"object {rec.index} (id {rec.id}): "
                                      f"{type(exc).__name__}: {exc}")
        if row["flags"] and not row["message"]:
            row["message"] = _message(F.flags_to_string(int(row["flags"])))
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
        raise ValueError(f"{len(extra)} carried rows for {len(rows)} catalog rows")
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


def catalog_header(cfg: MeasureConfig, source_identity: dict, input_name: str) -> dict:
    """Header keywords of a measurement catalog (provenance; nothing time-dependent)."""
    est = cfg.estimate
    return {
        "PQRCAT": ("measure", "pqrshear measurement catalog"),
        "PQRVERS": (__version__, "pqrshear version"),
        "INPUT": (input_name[-60:], "input file (base name)"),
        "INKIND": (source_identity["kind"], "input format"),
        "NOBJ": (source_identity["n_objects"], "objects in the input"),
        "IDSHA": (source_identity["ids_sha256"], "sha256 of the input ids (16 hex)"),
        "CUTOUT": (cfg.input.cutout, "MEDS cutout index fitted"),
        "SEED": (cfg.seed, "object k: SeedSequence(SEED, spawn_key=(k,))"),
        "CFGHASH": (cfg.hash(), "science hash of the configuration"),
        "MODEL": (cfg.fit.model, "fitted model"),
        "SAMPLER": (cfg.fit.sampler, "likelihood sampler"),
        "SHSIGMA": (cfg.prior.shape_sigma, "sigma of the BA14 shape prior"),
        "EXPAND1": (est.expand[0], "expansion shear s0, component 1"),
        "EXPAND2": (est.expand[1], "expansion shear s0, component 2"),
        "STEP": (est.stencil_step, "stencil spacing of the expansion points"),
        "EXPZERO": (ZERO_INDEX, "P,Q,R index expanded about zero"),
        "EXPCEN": (CENTER_INDEX, "P,Q,R index expanded about s0"),
        "CORRECT": (str(est.correction), "per-galaxy ratio-bias correction"),
    }


def read_rows(path, ext: str = "CATALOG"):
    """Read a catalog table as a native structured array and its header keywords.

    Unlike a plain ``numpy.asarray`` of the FITS records, logical columns come back as
    booleans (FITS stores them as the bytes ``T``/``F``); strings stay bytes.

    Raises
    ------
    InputFileError
        Missing or unreadable file or table (names file and HDU).
    """
    from astropy.io import fits

    from ..errors import InputFileError

    try:
        with fits.open(path, memmap=False) as hdul:
            if ext not in hdul:
                raise InputFileError(f"{path}: no HDU named {ext!r}", value=ext)
            hdu = hdul[ext]
            cols = {n: np.asarray(hdu.data[n]) for n in hdu.data.dtype.names}
            for n, v in cols.items():
                if v.dtype.kind == "U":  # astropy decodes strings; keep them bytes
                    cols[n] = np.char.encode(v, "utf-8").astype(f"S{max(1, v.dtype.itemsize // 4)}")
            header = {k: v for k, v in hdu.header.items()
                      if not k.startswith(("NAXIS", "TTYPE", "TFORM", "TDIM", "TNULL"))
                      and k not in ("XTENSION", "BITPIX", "PCOUNT", "GCOUNT", "TFIELDS",
                                    "EXTNAME")}
    except InputFileError:
        raise
    except (OSError, ValueError, TypeError) as exc:
        raise InputFileError(f"{path}: cannot read FITS catalog ({exc})", value=path) from None
    n = len(next(iter(cols.values()))) if cols else 0
    rows = np.zeros(n, dtype=[(k, v.dtype.newbyteorder("="), v.shape[1:])
                              for k, v in cols.items()])
    for k, v in cols.items():
        rows[k] = v
    return rows, header


def finite(x) -> float | None:
    """A float, or None when not finite (for JSON)."""
    x = float(x)
    return x if math.isfinite(x) else None
