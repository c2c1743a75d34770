"""The one schema of catalog columns: names, types, shapes, units and descriptions.

Campaign catalogs and measurement catalogs share the columns of a fit and of its BA14
terms (:func:`fit_columns`, :func:`ba14_columns`); each adds its own identification
columns.  :func:`catalog_dtype` builds a numpy dtype from column specs, and
:func:`~pqrshear.io.catalog.write_catalog` writes every known column's unit (``TUNITn``)
and description (``TCOMMn``) into the FITS header.

Units: ``sky`` is the unit of the stamps' Jacobians (pixels in simulations, arcsec for
most real data); shapes are reduced-shear ellipticities (dimensionless).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Column", "PAR_NAMES", "PAR_UNITS", "fit_columns", "epoch_columns", "ba14_columns",
           "catalog_dtype", "describe_columns"]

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

    def numpy(self):
        return (self.name, self.dtype, self.shape) if self.shape else (self.name, self.dtype)


def fit_columns() -> list[Column]:
    """The maximum-likelihood fit: parameters and errors, flags, S/N, sampler counts."""
    cols = [Column("flags", "i4", doc="fit flags, bits of pqrshear.flags (0: clean)")]
    cols += [Column(p, "f8", unit=u, doc=f"LM fit: {d}") for p, u, d in
             zip(PAR_NAMES, PAR_UNITS, _PAR_DOCS, strict=True)]
    cols += [Column(f"{p}_err", "f8", unit=u, doc=f"LM error of {p}") for p, u in
             zip(PAR_NAMES, PAR_UNITS, strict=True)]
    cols += [Column("s2n", "f8", doc="matched S/N of the best-fit model"),
             Column("chi2per", "f8", doc="pixel chi^2 per degree of freedom at the best fit"),
             Column("psf_T", "f8", unit="sky2", doc="T of the fitted PSF mixture (of the first "
                                                          "exposure used, for several)"),
             Column("ess", "f8", doc="effective number of likelihood samples"),
             Column("nlike", "i8", doc="likelihood evaluations"),
             Column("n_samples", "i8", doc="likelihood samples (0: none, the object cannot "
                                         "enter)"),
             Column("bulge_fraction", "f8", doc="bulge flux fraction of a bdf fit (NaN for "
                                                "the other models)")]
    return cols


def epoch_columns() -> list[Column]:
    """Which exposures an object's fit used (one stamp: 1 and 0)."""
    return [Column("n_epochs", "i4", doc="exposures (cutouts) used by the fit (0: none)"),
            Column("epoch_flags_or", "i4", doc="OR of the flags of the exposures not used "
                                               "(0: every exposure asked for was used)")]


def ba14_columns(n_points: int) -> list[Column]:
    """The BA14 terms at ``n_points`` expansion shears (table ``EXPAND``)."""
    e = int(n_points)
    return [
        Column("P", "f8", (e,), doc="sample mean of the prior at each expansion shear s: "
                                    "P(g|s), or of shape and size with header SIZEVAR "
                                    "(prior.size area or det)"),
        Column("Q", "f8", (e, 2), doc="sample mean of dP/ds"),
        Column("R", "f8", (e, 2, 2), doc="sample mean of d2P/ds2"),
        Column("qp", "f8", (e, 2), doc="Q/P, ratio-bias corrected when estimate.correction "
                                       "is set"),
        Column("curv", "f8", (e, 2, 2), doc="QQ^T/P^2 - R/P, ratio-bias corrected when "
                                            "estimate.correction is set"),
        Column("usable", "?", (e,), doc="the terms at this expansion shear may enter "
                                        "(P > 0, finite)"),
    ]


def catalog_dtype(columns) -> np.dtype:
    """The numpy dtype of a list of :class:`Column`."""
    return np.dtype([c.numpy() for c in columns])


def describe_columns(columns) -> dict[str, tuple[str, str]]:
    """``name -> (unit, description)`` for the FITS header."""
    return {c.name: (c.unit, c.doc) for c in columns}
