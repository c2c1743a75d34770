"""The one schema of catalog columns: names, types, shapes, units and descriptions.

Campaign catalogs and measurement catalogs share the columns of a fit and of its BA14
terms (:func:`fit_columns`, :func:`ba14_columns`); each adds its own identification
columns.  :func:`catalog_dtype` builds a numpy dtype from column specs, and
:func:`~pqrshear.io.catalog.write_catalog` writes every known column's unit (``TUNITn``)
and description (``TCOMMn``) into the FITS header.

Storage (layout 2, header ``PQRLAYOU = 2``).  A column's ``store`` is its type on disk
where that differs from its type in memory, and ``sym`` marks a symmetric 2x2 stored as
its three values ``(11, 12, 22)`` (:func:`pack_sym`, :func:`unpack_sym`);
:func:`storage_spec` collects both for :func:`~pqrshear.io.catalog.write_catalog`, and
:func:`~pqrshear.io.catalog.read_catalog` rebuilds the in-memory form.  Catalogs written
before (no ``PQRLAYOU``) are read as they are.  See ``docs/survey_scale.md``.

Units: ``sky`` is the unit of the stamps' Jacobians (pixels in simulations, arcsec for
most real data); shapes are reduced-shear ellipticities (dimensionless).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Column", "PAR_NAMES", "PAR_UNITS", "fit_columns", "epoch_columns", "ba14_columns",
           "catalog_dtype", "describe_columns", "storage_spec", "pack_sym", "unpack_sym",
           "LAYOUT"]

#: the storage layout :func:`~pqrshear.io.catalog.write_catalog` writes with a storage spec
LAYOUT = 2

#: the fitted parameters, in the order of every parameter vector
PAR_NAMES = ("v", "u", "g1", "g2", "T", "flux")
PAR_UNITS = ("sky", "sky", "", "", "sky2", "count")
_PAR_DOCS = ("centre offset along v from the stamp's reference point",
             "centre offset along u from the stamp's reference point",
             "reduced-shear shape g1 (e1 > 0: elongated along u)",
             "reduced-shear shape g2", "size T = <v^2> + <u^2> of the model",
             "total flux of the model")


@dataclass(frozen=True)
class Column:
    """One catalog column: name, numpy type, per-row shape, unit and description."""

    name: str
    dtype: str
    shape: tuple = ()
    unit: str = ""
    doc: str = ""
    store: str = ""
    sym: bool = False

    def numpy(self):
        return (self.name, self.dtype, self.shape) if self.shape else (self.name, self.dtype)


def fit_columns() -> list[Column]:
    """The maximum-likelihood fit: parameters and errors, flags, S/N, sampler counts."""
    cols = [Column("flags", "i4", doc="fit flags, bits of pqrshear.flags (0: clean)")]
    # float32 on disk: 7 digits, far below any fit error (docs/survey_scale.md)
    cols += [Column(p, "f8", unit=u, doc=f"LM fit: {d}", store="f4") for p, u, d in
             zip(PAR_NAMES, PAR_UNITS, _PAR_DOCS, strict=True)]
    cols += [Column(f"{p}_err", "f8", unit=u, doc=f"LM error of {p}", store="f4") for p, u in
             zip(PAR_NAMES, PAR_UNITS, strict=True)]
    cols += [Column("s2n", "f8", doc="matched S/N of the best-fit model", store="f4"),
             Column("chi2per", "f8", doc="pixel chi^2 per degree of freedom at the best fit",
                    store="f4"),
             Column("psf_T", "f8", unit="sky2", doc="T of the fitted PSF mixture (of the first "
                                                          "exposure used, for several)",
                    store="f4"),
             Column("ess", "f8", doc="effective number of likelihood samples", store="f4"),
             Column("nlike", "i8", doc="likelihood evaluations", store="i4"),
             Column("n_samples", "i8", doc="likelihood samples (0: none, the object cannot "
                                         "enter)", store="i4"),
             Column("bulge_fraction", "f8", doc="bulge flux fraction of a bdf fit (NaN for "
                                                "the other models)", store="f4")]
    return cols


def epoch_columns() -> list[Column]:
    """Which exposures an object's fit used (one stamp: 1 and 0)."""
    return [Column("n_epochs", "i4", doc="exposures (cutouts) used by the fit (0: none)",
                   store="i2"),
            Column("epoch_flags_or", "i4", doc="OR of the flags of the exposures not used "
                                               "(0: every exposure asked for was used)")]


def ba14_columns(n_points: int) -> list[Column]:
    """The BA14 terms at ``n_points`` expansion shears (table ``EXPAND``).

    On disk (layout 2) every term is float32 (the estimator sums them in float64; their
    rounding moves m by far less than its error, docs/survey_scale.md), ``R`` and ``curv``
    keep their three distinct values, and ``Q``, ``R`` are left out when there is no
    ratio-bias correction (header ``CORRECT`` ``None``): then ``Q = P qp`` and
    ``R = P (qp qp^T - curv)`` and the reader rebuilds them.
    """
    e = int(n_points)
    return [
        Column("P", "f8", (e,), doc="sample mean of the prior at each expansion shear s: "
                                    "P(g|s), or of shape and size with header SIZEVAR "
                                    "(prior.size area or det)", store="f4"),
        Column("Q", "f8", (e, 2), doc="sample mean of dP/ds", store="f4"),
        Column("R", "f8", (e, 2, 2), doc="sample mean of d2P/ds2 (11, 12, 22)", store="f4",
               sym=True),
        Column("qp", "f8", (e, 2), doc="Q/P, ratio-bias corrected when estimate.correction "
                                       "is set", store="f4"),
        Column("curv", "f8", (e, 2, 2), doc="QQ^T/P^2 - R/P, ratio-bias corrected when "
                                            "estimate.correction is set (11, 12, 22)",
               store="f4", sym=True),
        Column("usable", "?", (e,), doc="the terms at this expansion shear may enter "
                                        "(P > 0, finite)"),
    ]


def catalog_dtype(columns) -> np.dtype:
    """The numpy dtype of a list of :class:`Column`."""
    return np.dtype([c.numpy() for c in columns])


def describe_columns(columns) -> dict[str, tuple[str, str]]:
    """``name -> (unit, description)`` for the FITS header."""
    return {c.name: (c.unit, c.doc) for c in columns}


def storage_spec(columns) -> dict[str, tuple[str, bool]]:
    """``name -> (type on disk, sym)`` of the columns stored otherwise than in memory."""
    return {c.name: (c.store or c.dtype, c.sym) for c in columns if c.store or c.sym}


def pack_sym(a) -> np.ndarray:
    """Symmetric ``(..., 2, 2)`` to its three values ``(..., 3)``: 11, 12, 22."""
    a = np.asarray(a)
    return np.stack([a[..., 0, 0], a[..., 0, 1], a[..., 1, 1]], axis=-1)


def unpack_sym(a) -> np.ndarray:
    """Inverse of :func:`pack_sym`: ``(..., 3)`` to the symmetric ``(..., 2, 2)``."""
    a = np.asarray(a)
    out = np.empty(a.shape[:-1] + (2, 2), dtype=a.dtype)
    out[..., 0, 0], out[..., 1, 1] = a[..., 0], a[..., 2]
    out[..., 0, 1] = out[..., 1, 0] = a[..., 1]
    return out
