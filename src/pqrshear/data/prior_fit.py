"""Priors from data: log-normal T and flux priors and the BA14 shape-prior width, from a deep
catalog's maximum-likelihood fits (BA14 intends the priors to come from deep fields).

Shape width.  With ``G = |g|^2``, the BA14 prior ``P0(g) = (1 - G)^2 exp(-G / 2 sigma^2)`` is
a density on the unit disk of reduced-shear shapes, normalised by
``Z(sigma) = pi (1/a - 2/a^2 + 2/a^3 (1 - e^-a))``, ``a = 1 / (2 sigma^2)``
(:meth:`~pqrshear.priors.BAPrior.normalisation`).  The log-likelihood of the shapes is,
up to terms without ``sigma``, ``l(sigma) = -sum_i G_i / (2 sigma^2) - n ln Z(sigma)``;
:func:`fit_shape_sigma` maximises it (bounded, in ``ln sigma``) and gives the error from
its curvature.  The measured shapes include measurement noise, which widens the
distribution: use high-S/N objects.  Measured for ``sigma = 0.3`` and Gaussian shape errors
``e`` per component (200,000 shapes): the fitted width is too large by 0.0012 at
``e = 0.02``, 0.010 at ``e = 0.05`` and 0.043 at ``e = 0.1``, about ``e^2 / sigma``.

Size and flux.  A log-normal fitted by maximum likelihood: ``mu``, ``s`` are the mean and
standard deviation of ``ln x``; the prior's linear mean and standard deviation (the
parameters of :class:`~pqrshear.priors.LogNormalPrior`) are ``exp(mu + s^2/2)`` and
``mean sqrt(exp(s^2) - 1)``.  Only positive, finite values enter.

The result is a ``prior:`` section that ``pqrshear measure --config`` reads.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import numpy as np
import yaml

from ..errors import InputFileError, PqrshearValueError
from ..priors import BAPrior

__all__ = ["PriorFit", "fit_shape_sigma", "fit_lognormal", "fit_prior_catalogs",
           "SIGMA_BOUNDS"]

SIGMA_BOUNDS = (0.02, 5.0)


def _loglike(sigma, sum_G, n):
    return -sum_G / (2.0 * sigma * sigma) - n * math.log(BAPrior(sigma).normalisation())


def fit_shape_sigma(g1, g2) -> tuple[float, float, int]:
    """Maximum-likelihood ``sigma`` of the BA14 prior from shapes ``g`` (reduced shear).

    Parameters
    ----------
    g1, g2 : array_like
        Shapes; entries with ``|g| >= 1`` or non-finite are left out.

    Returns
    -------
    sigma, sigma_err : float
        The estimate and its error from the curvature of the log-likelihood.
    n : int
        Shapes used.

    Raises
    ------
    PqrshearValueError
        Fewer than 2 usable shapes, or the maximum at a bound of :data:`SIGMA_BOUNDS`.
    """
    from scipy.optimize import minimize_scalar

    g1 = np.asarray(g1, dtype=np.float64).ravel()
    g2 = np.asarray(g2, dtype=np.float64).ravel()
    G = g1 * g1 + g2 * g2
    ok = np.isfinite(G) & (G < 1.0)
    n = int(ok.sum())
    if n < 2:
        raise PqrshearValueError(f"need at least 2 shapes with |g| < 1, got {n}", value=n)
    sum_G = float(G[ok].sum())
    lo, hi = (math.log(b) for b in SIGMA_BOUNDS)
    res = minimize_scalar(lambda x: -_loglike(math.exp(x), sum_G, n), bounds=(lo, hi),
                          method="bounded", options={"xatol": 1e-10})
    sigma = math.exp(res.x)
    if min(abs(res.x - lo), abs(res.x - hi)) < 1e-6:
        raise PqrshearValueError(f"the shape-prior width sits at the bound {sigma:.3g}: the "
                                 "shapes do not follow the BA14 form", value=sigma)
    h = 1e-4 * sigma
    curv = (_loglike(sigma + h, sum_G, n) - 2 * _loglike(sigma, sum_G, n)
            + _loglike(sigma - h, sum_G, n)) / (h * h)
    err = 1.0 / math.sqrt(-curv) if curv < 0 else math.nan
    return sigma, err, n


def fit_lognormal(x) -> tuple[float, float, int]:
    """Maximum-likelihood log-normal: linear ``mean``, ``sd`` and the count of values used."""
    x = np.asarray(x, dtype=np.float64).ravel()
    x = x[np.isfinite(x) & (x > 0)]
    if x.size < 2:
        raise PqrshearValueError(f"need at least 2 positive values, got {x.size}", x.size)
    lx = np.log(x)
    mu, s = float(lx.mean()), float(lx.std())
    if not s > 0:
        raise PqrshearValueError("all values are equal: no width to fit", value=float(x[0]))
    mean = math.exp(mu + 0.5 * s * s)
    return mean, mean * math.sqrt(math.expm1(s * s)), int(x.size)


@dataclass
class PriorFit:
    """Priors fitted to a deep catalog (see the module notes).

    Attributes
    ----------
    T_mean, T_sd, flux_mean, flux_sd, shape_sigma, shape_sigma_err : float
    n_total, n_used : int
        Rows read, and rows passing the cuts (flags, S/N, selections).
    n_shape, n_T, n_flux : int
        Values entering each fit.
    sources : list of str
    cuts : list of str
    """

    T_mean: float
    T_sd: float
    flux_mean: float
    flux_sd: float
    shape_sigma: float
    shape_sigma_err: float
    n_total: int
    n_used: int
    n_shape: int
    n_T: int
    n_flux: int
    sources: list = field(default_factory=list)
    cuts: list = field(default_factory=list)

    def to_dict(self) -> dict:
        """The ``prior`` section: ``{T_mean, T_sd, flux_mean, flux_sd, shape_sigma}``."""
        return {"T_mean": float(self.T_mean), "T_sd": float(self.T_sd),
                "flux_mean": float(self.flux_mean), "flux_sd": float(self.flux_sd),
                "shape_sigma": float(self.shape_sigma)}

    def to_yaml(self) -> str:
        """A YAML snippet for ``pqrshear measure --config`` (provenance as comments)."""
        head = [
            "# pqrshear fit-prior: priors from deep-field maximum-likelihood fits",
            f"# catalogs: {', '.join(os.path.basename(s) for s in self.sources)}",
            f"# rows: {self.n_total} read, {self.n_used} after cuts "
            f"({'; '.join(self.cuts) or 'none'})",
            f"# shape_sigma = {self.shape_sigma:.5f} +- {self.shape_sigma_err:.5f} from "
            f"{self.n_shape} shapes (noisy shapes widen it)",
            f"# T from {self.n_T} values, flux from {self.n_flux}; cen_sigma is not fitted",
        ]
        body = yaml.safe_dump({"prior": self.to_dict()}, sort_keys=False)
        return "\n".join(head) + "\n" + body


def fit_prior_catalogs(paths, selections=(), min_s2n: float | None = None,
                       allow_flags: int = 0, ext: str = "CATALOG", g_cols=("g1", "g2"),
                       T_col: str = "T", flux_col: str = "flux", flags_col: str = "flags",
                       s2n_col: str = "s2n") -> PriorFit:
    """Fit the priors to the objects of one or more FITS catalogs.

    Parameters
    ----------
    paths : sequence of path-like
        Catalogs with maximum-likelihood shapes, sizes and fluxes (``pqrshear measure``
        catalogs by default column names).
    selections : sequence of (col, lo, hi)
        Keep ``lo <= col <= hi``.
    min_s2n : float, optional
        Keep ``s2n_col >= min_s2n``.
    allow_flags : int
        Flag bits that do not exclude an object (a missing ``flags_col`` excludes none).
    ext : str
        Table HDU (falls back to the first table when absent).
    g_cols, T_col, flux_col, flags_col, s2n_col : str
        Column names.

    Raises
    ------
    InputFileError
        Unreadable catalog or missing column (names file and column).
    PqrshearValueError
        Too few objects, or shapes that do not follow the BA14 form.
    """
    from astropy.io import fits

    need = list(g_cols) + [T_col, flux_col] + [c for c, _, _ in selections]
    if min_s2n is not None:
        need.append(s2n_col)
    need = list(dict.fromkeys(need))
    data = {c: [] for c in need}
    flags = []
    sources = []
    for path in paths:
        path = os.fspath(path)
        sources.append(path)
        try:
            with fits.open(path, memmap=True) as hdul:
                names = [h.name.upper() for h in hdul]
                tables = [h for h in hdul if not h.is_image]
                if not tables:
                    raise InputFileError(f"{path}: no table HDU", value=path)
                hdu = hdul[ext] if ext.upper() in names else tables[0]
                have = {n.lower(): n for n in hdu.columns.names}
                missing = [c for c in need if c.lower() not in have]
                if missing:
                    raise InputFileError(f"{path}: HDU '{hdu.name}' has no column(s) "
                                         f"{', '.join(missing)}", value=missing)
                for c in need:
                    data[c].append(np.asarray(hdu.data[have[c.lower()]], dtype=np.float64))
                n = len(hdu.data)
                flags.append(np.asarray(hdu.data[have[flags_col.lower()]], dtype=np.int64)
                             if flags_col.lower() in have else np.zeros(n, np.int64))
        except InputFileError:
            raise
        except (OSError, ValueError, KeyError) as exc:
            raise InputFileError(f"{path}: cannot read catalog ({exc})", value=path) from None
    cols = {c: np.concatenate(v) for c, v in data.items()}
    flags = np.concatenate(flags)
    keep = (flags & ~np.int64(allow_flags)) == 0
    cuts = [f"flags & ~{allow_flags} == 0"]
    if min_s2n is not None:
        keep &= cols[s2n_col] >= min_s2n
        cuts.append(f"{s2n_col} >= {min_s2n:g}")
    for c, lo, hi in selections:
        keep &= (cols[c] >= lo) & (cols[c] <= hi)
        cuts.append(f"{lo:g} <= {c} <= {hi:g}")
    if keep.sum() < 2:
        raise PqrshearValueError(f"only {int(keep.sum())} objects pass the cuts "
                                 f"({'; '.join(cuts)})", value=int(keep.sum()))
    sigma, sigma_err, n_shape = fit_shape_sigma(cols[g_cols[0]][keep], cols[g_cols[1]][keep])
    T_mean, T_sd, n_T = fit_lognormal(cols[T_col][keep])
    f_mean, f_sd, n_f = fit_lognormal(cols[flux_col][keep])
    return PriorFit(T_mean, T_sd, f_mean, f_sd, sigma, sigma_err, int(flags.size),
                    int(keep.sum()), n_shape, n_T, n_f, sources, cuts)
