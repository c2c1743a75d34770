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

Which size.  The size prior enters BA14's P, Q, R through the variable that is independent
of the shape (:mod:`pqrshear.priors.full`): the trace ``T`` (``prior.size: area``; at the
deep field's zero mean shear the intrinsic trace is the observed one) or the determinant
size ``T_det = T (1 - |g|^2) / (1 + |g|^2)`` (``prior.size: det``).  The fit measures the
correlation coefficient of ``ln T`` and of ``ln T_det`` with ``|g|^2`` (error
``1 / sqrt(n - 3)`` from Fisher's z), chooses the variable whose correlation is smaller in
magnitude, and fits the log-normal to it.  Neither model describes a population that
correlates with the shape in both: the fit reports both coefficients for that reason.

Errors.  The log-normal's ``mu`` and ``s`` have errors ``s / sqrt(n)`` and
``s / sqrt(2 n)``, propagated to the linear mean and standard deviation.  A fit needs
:data:`MIN_OBJECTS` objects at least: fewer leave the prior widths uncertain by more than
5 % (``1 / sqrt(2 n)``), and the BA14 shear is only as good as its prior.

The result is a ``prior:`` section that ``pqrshear measure --config`` reads.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import numpy as np
import yaml

from ..errors import InputFileError, PqrshearValueError
from ..io.catalog import printable_name
from ..priors import BAPrior

__all__ = ["PriorFit", "fit_shape_sigma", "fit_lognormal", "fit_lognormal_errors",
           "size_correlations", "fit_prior_catalogs", "SIGMA_BOUNDS", "MIN_OBJECTS"]

SIGMA_BOUNDS = (0.02, 5.0)
#: objects a prior fit needs at least: the widths' relative error 1/sqrt(2n) <= 5 %
MIN_OBJECTS = 200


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


def fit_lognormal_errors(x) -> tuple[float, float]:
    """Errors of :func:`fit_lognormal`'s linear ``mean`` and ``sd`` (delta method)."""
    x = np.asarray(x, dtype=np.float64).ravel()
    x = x[np.isfinite(x) & (x > 0)]
    n = x.size
    lx = np.log(x)
    mu, s = float(lx.mean()), float(lx.std())
    e_mu, e_s = s / math.sqrt(n), s / math.sqrt(2.0 * n)
    mean = math.exp(mu + 0.5 * s * s)
    q = math.expm1(s * s)
    # d mean = mean (d mu + s d s); sd = mean sqrt(q): d sd / d s = mean (s sqrt(q)
    # + s (q + 1) / sqrt(q)); mu and s of a normal sample are independent
    e_mean = mean * math.hypot(e_mu, s * e_s)
    dsd_dmu = mean * math.sqrt(q)
    dsd_ds = mean * (s * math.sqrt(q) + s * (q + 1.0) / math.sqrt(q))
    return e_mean, math.hypot(dsd_dmu * e_mu, dsd_ds * e_s)


def size_correlations(g1, g2, T) -> dict:
    """Correlation of ``ln T`` and of ``ln T_det`` with ``|g|^2``, with errors.

    Returns
    -------
    dict
        ``r_T``, ``r_det``, ``r_err`` (``1 / sqrt(n - 3)``), ``n``, ``size``: ``"area"``
        when the trace is the less correlated, else ``"det"``, and ``independent``: the
        less correlated one is within 4 ``r_err`` of zero (else neither size is
        independent of the shape in these data: measurement noise or a population that
        neither model describes).
    """
    G = np.asarray(g1, np.float64) ** 2 + np.asarray(g2, np.float64) ** 2
    T = np.asarray(T, dtype=np.float64)
    ok = np.isfinite(G) & (G < 1.0) & np.isfinite(T) & (T > 0)
    n = int(ok.sum())
    if n < 4:
        raise PqrshearValueError(f"need at least 4 objects with |g| < 1 and T > 0, got {n}",
                                 value=n)
    G, lT = G[ok], np.log(T[ok])
    lT_det = lT - np.log1p(G) + np.log1p(-G)
    r_T = float(np.corrcoef(lT, G)[0, 1])
    r_det = float(np.corrcoef(lT_det, G)[0, 1])
    r_err = 1.0 / math.sqrt(n - 3)
    return {"r_T": r_T, "r_det": r_det, "r_err": r_err, "n": n,
            "size": "area" if abs(r_T) <= abs(r_det) else "det",
            "independent": min(abs(r_T), abs(r_det)) < 4.0 * r_err}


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
    size : {"area", "det"}
        The size variable the T prior describes (module notes).
    T_err, flux_err : (float, float)
        Errors of ``(T_mean, T_sd)`` and ``(flux_mean, flux_sd)``.
    size_corr : dict
        :func:`size_correlations`.
    warnings : list of str
        What the user should know about the fit (also written into the YAML).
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
    size: str = "area"
    T_err: tuple = (math.nan, math.nan)
    flux_err: tuple = (math.nan, math.nan)
    size_corr: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)

    def to_dict(self) -> dict:
        """The ``prior`` section: ``{T_mean, T_sd, flux_mean, flux_sd, shape_sigma, size}``."""
        return {"T_mean": float(self.T_mean), "T_sd": float(self.T_sd),
                "flux_mean": float(self.flux_mean), "flux_sd": float(self.flux_sd),
                "shape_sigma": float(self.shape_sigma), "size": self.size}

    def uncertainties(self) -> dict:
        """The errors of the fitted numbers, by key of :meth:`to_dict`."""
        return {"T_mean": self.T_err[0], "T_sd": self.T_err[1], "flux_mean": self.flux_err[0],
                "flux_sd": self.flux_err[1], "shape_sigma": self.shape_sigma_err}

    def check_usable(self) -> None:
        """Raise :class:`~pqrshear.errors.PqrshearValueError` when ``measure`` would refuse
        this prior (the same validation:
        :meth:`pqrshear.config.MeasureConfig.from_dict`) or could not evaluate it (a zero
        width, an overflowing mean)."""
        from ..config import MeasureConfig
        from ..errors import ConfigError

        try:
            cfg = MeasureConfig.from_dict({"prior": self.to_dict()})
            cfg.joint_prior()
        except (ConfigError, PqrshearValueError, ArithmeticError) as exc:
            raise PqrshearValueError(f"the fitted prior is degenerate and is not written: "
                                     f"{exc} (the objects kept have no spread in that "
                                     "quantity, or absurd values: check the cuts)",
                                     value=self.to_dict()) from None

    def to_yaml(self) -> str:
        """A YAML snippet for ``pqrshear measure --config`` (provenance as comments)."""
        head = [
            "# pqrshear fit-prior: priors from deep-field maximum-likelihood fits",
            "# catalogs: " + ", ".join(printable_name(os.path.basename(s))
                                       for s in self.sources),
            f"# rows: {self.n_total} read, {self.n_used} after cuts "
            f"({'; '.join(self.cuts) or 'none'})",
            f"# shape_sigma = {self.shape_sigma:.5f} +- {self.shape_sigma_err:.5f} from "
            f"{self.n_shape} shapes (noisy shapes widen it)",
            f"# T_mean = {self.T_mean:.5g} +- {self.T_err[0]:.2g}, T_sd = {self.T_sd:.5g} +- "
            f"{self.T_err[1]:.2g} from {self.n_T} values (of the size variable below)",
            f"# flux_mean = {self.flux_mean:.5g} +- {self.flux_err[0]:.2g}, flux_sd = "
            f"{self.flux_sd:.5g} +- {self.flux_err[1]:.2g} from {self.n_flux} values",
        ]
        c = self.size_corr
        if c:
            head.append(f"# size: {self.size}: corr(ln T, |g|^2) = {c['r_T']:+.3f}, "
                        f"corr(ln T_det, |g|^2) = {c['r_det']:+.3f} (+- {c['r_err']:.3f}); "
                        "the less correlated one is independent of the shape")
        head += [f"# {w}" for w in self.warnings]
        head.append("# cen_sigma is not fitted")
        body = yaml.safe_dump({"prior": self.to_dict()}, sort_keys=False)
        return "\n".join(head) + "\n" + body


def fit_prior_catalogs(paths, selections=(), min_s2n: float | None = None,
                       allow_flags: int = 0, ext: str | None = None, g_cols=("g1", "g2"),
                       T_col: str = "T", flux_col: str = "flux", flags_col: str = "flags",
                       s2n_col: str = "s2n", size: str | None = None,
                       min_objects: int = MIN_OBJECTS) -> PriorFit:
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
    ext : str, optional
        Table HDU; it must exist and be a table.  Default: ``CATALOG``, else the first
        table.
    g_cols, T_col, flux_col, flags_col, s2n_col : str
        Column names.
    size : {"area", "det"}, optional
        The size variable of the T prior; default: the one less correlated with the
        shape in the data (module notes).
    min_objects : int
        Objects needed after the cuts (default :data:`MIN_OBJECTS`).

    Raises
    ------
    InputFileError
        Unreadable catalog or missing column (names file and column).
    PqrshearValueError
        No catalogs, too few objects, or shapes that do not follow the BA14 form.
    """
    if isinstance(min_objects, bool) or not isinstance(min_objects, (int, np.integer)) \
            or min_objects < 1:
        raise PqrshearValueError(f"min_objects (--min-objects) must be an integer >= 1; got "
                                 f"{min_objects!r}", value=min_objects)
    paths = list(paths)
    if not paths:
        raise PqrshearValueError("no catalogs to fit a prior to", value=paths)
    need = list(g_cols) + [T_col, flux_col] + [c for c, _, _ in selections]
    if min_s2n is not None:
        need.append(s2n_col)
    need = list(dict.fromkeys(need))
    data = {c: [] for c in need}
    flags = []
    sources = [os.fspath(path) for path in paths]
    for path in sources:
        columns, path_flags = _read_catalog(path, need, ext, flags_col)
        for c in need:
            data[c].append(columns[c])
        flags.append(path_flags)
    cols = {c: np.concatenate(v) for c, v in data.items()}
    flags = np.concatenate(flags)
    keep, cuts = _cuts(cols, flags, allow_flags, min_s2n, s2n_col, selections)
    n_keep = int(keep.sum())
    if n_keep < min_objects:
        raise PqrshearValueError(
            f"{n_keep} objects pass the cuts ({'; '.join(cuts)}); a prior fit needs at least "
            f"{min_objects}: fewer leave the fitted widths uncertain by more than "
            f"{100 / math.sqrt(2 * max(min_objects, 1)):.0f} % (1/sqrt(2n)), and the BA14 "
            "shear is only as good as its prior", value=n_keep)
    if size not in (None, "area", "det"):
        raise PqrshearValueError(f"size must be area or det; got {size!r}", value=size)
    g1, g2, T = cols[g_cols[0]][keep], cols[g_cols[1]][keep], cols[T_col][keep]
    size, T, corr, warnings = _size_variable(g1, g2, T, size)
    sigma, sigma_err, n_shape = fit_shape_sigma(g1, g2)
    T_mean, T_sd, n_T = fit_lognormal(T)
    f_mean, f_sd, n_f = fit_lognormal(cols[flux_col][keep])
    return PriorFit(T_mean, T_sd, f_mean, f_sd, sigma, sigma_err, int(flags.size),
                    n_keep, n_shape, n_T, n_f, sources, cuts, size=size,
                    T_err=fit_lognormal_errors(T),
                    flux_err=fit_lognormal_errors(cols[flux_col][keep]), size_corr=corr,
                    warnings=warnings)


def _cuts(cols: dict, flags, allow_flags: int, min_s2n, s2n_col: str, selections):
    """``(keep, cuts)``: the objects that pass the flag, S/N and column cuts, and the cuts
    in words."""
    keep = (flags & ~np.int64(allow_flags)) == 0
    cuts = [f"flags & ~{allow_flags} == 0"]
    if min_s2n is not None:
        keep &= cols[s2n_col] >= min_s2n
        cuts.append(f"{s2n_col} >= {min_s2n:g}")
    for c, lo, hi in selections:
        keep &= (cols[c] >= lo) & (cols[c] <= hi)
        cuts.append(f"{lo:g} <= {c} <= {hi:g}")
    return keep, cuts


def _read_catalog(path: str, need: list, ext: str | None, flags_col: str):
    """``({column: float64 values}, flags)`` of one catalog's table HDU (``ext``, else
    ``CATALOG``, else the first table); no flags column: all zero."""
    from astropy.io import fits

    try:
        with fits.open(path, memmap=True) as hdul:
            names = [h.name.upper() for h in hdul]
            tables = [h for h in hdul if not h.is_image]
            if not tables:
                raise InputFileError(f"{path}: no table HDU", value=path)
            if ext is None:
                hdu = hdul["CATALOG"] if "CATALOG" in names else tables[0]
            elif ext.upper() not in names:
                raise InputFileError(f"{path}: no HDU named {ext!r} (--ext; HDUs: "
                                     f"{', '.join(names)})", value=ext)
            else:
                hdu = hdul[ext]
                if hdu.is_image:
                    raise InputFileError(f"{path}: HDU {ext!r} (--ext) is an image, "
                                         "not a table", value=ext)
            have = {n.lower(): n for n in hdu.columns.names}
            missing = [c for c in need if c.lower() not in have]
            if missing:
                raise InputFileError(f"{path}: HDU '{hdu.name}' has no column(s) "
                                     f"{', '.join(missing)}", value=missing)
            columns = {c: np.asarray(hdu.data[have[c.lower()]], dtype=np.float64)
                       for c in need}
            n = len(hdu.data)
            flags = (np.asarray(hdu.data[have[flags_col.lower()]], dtype=np.int64)
                     if flags_col.lower() in have else np.zeros(n, np.int64))
    except InputFileError:
        raise
    except (OSError, ValueError, KeyError) as exc:
        raise InputFileError(f"{path}: cannot read catalog ({exc})", value=path) from None
    return columns, flags


def _size_variable(g1, g2, T, size: str | None):
    """``(size, T, corr, warnings)``: the size variable (``size``, else the one less
    correlated with the shape), T in it, the correlations, and a warning when neither
    size is independent of the shape."""
    corr = size_correlations(g1, g2, T)
    warnings = []
    if size is None and not corr["independent"]:
        warnings.append(
            f"WARNING: neither size is independent of the shape here (corr(ln T, |g|^2) = "
            f"{corr['r_T']:+.3f}, corr(ln T_det, |g|^2) = {corr['r_det']:+.3f}, error "
            f"{corr['r_err']:.3f}): measurement noise correlates the fitted sizes and shapes "
            "(use higher S/N, --min-s2n) or the population follows neither model; the size "
            "chosen is the less correlated, not an independent one")
    size = size or corr["size"]
    if size == "det":
        G = np.minimum(g1 * g1 + g2 * g2, 1.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            T = T * (1.0 - G) / (1.0 + G)
    return size, T, corr, warnings
