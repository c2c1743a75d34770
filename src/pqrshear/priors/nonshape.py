"""Priors on the non-shape parameters: centre, size T and flux.

Each prior works on one parameter (or on the centre pair) and offers the log-density
(scalar and vectorised), sampling with a :class:`numpy.random.Generator`, and the
residual form used by Levenberg-Marquardt, ``r(x)`` with ``-r^2/2 = ln p(x) - ln p_max``
(computed by the compiled kernel that the fitter also uses).
:class:`JointPrior` combines them over ``(v, u, g1, g2, T, flux)`` and compiles the
combination into the table the samplers' kernels read; the shape slot holds a shape
prior (e.g. :class:`~pqrshear.priors.BAPrior`) that samplers do *not* apply, since the
BA14 P, Q and R are averaged over the likelihood without it.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import PriorError
from . import _nonshape_kernels as _k

__all__ = ["GaussianPrior", "CenterPrior", "LogNormalPrior", "FlatPrior", "JointPrior",
           "prior_table", "n_prior_residuals"]


def _kernel_residual(table_row, x):
    """Residual and derivative of a one-parameter prior, through the compiled kernel."""
    x = np.asarray(x, dtype=float)
    table = np.zeros((6, 3))
    table[0] = table_row
    res = np.empty(1)
    dres = np.empty((1, 6))
    pars = np.zeros(6)
    r = np.empty(x.shape)
    dr = np.empty(x.shape)
    for idx, val in np.ndenumerate(x):
        pars[0] = val
        _k.prior_residuals(pars, table, res, dres)
        r[idx] = res[0]
        dr[idx] = dres[0, 0]
    return r, dr


class _OneParameterPrior:
    """LM residual form shared by the one-parameter priors (compiled in the kernel)."""

    def residual(self, x):
        """``r(x)`` with ``-r^2/2 = ln p(x) - ln p_max``, signed; large outside a support."""
        return _kernel_residual(self.table_row, x)[0]

    def dresidual(self, x):
        """``dr/dx``."""
        return _kernel_residual(self.table_row, x)[1]


def _positive(name, value):
    value = float(value)
    if not (math.isfinite(value) and value > 0):
        raise PriorError(f"{name} must be positive and finite, got {value}", value)
    return value


class GaussianPrior(_OneParameterPrior):
    """Normal prior with ``mean`` and ``sigma`` on one parameter."""

    kind = _k.GAUSS

    def __init__(self, mean: float, sigma: float):
        self.mean = float(mean)
        self.sigma = _positive("sigma", sigma)

    @property
    def table_row(self):
        return (self.kind, self.mean, self.sigma)

    def log_density(self, x):
        x = np.asarray(x, dtype=float)
        d = (x - self.mean) / self.sigma
        return -0.5 * d * d - math.log(self.sigma * math.sqrt(2 * math.pi))

    def sample(self, n, rng: np.random.Generator):
        return rng.normal(self.mean, self.sigma, n)

    def __repr__(self):
        return f"{type(self).__name__}(mean={self.mean}, sigma={self.sigma})"


class CenterPrior:
    """Independent normal priors on ``v`` and ``u`` (sky units)."""

    def __init__(self, sigma: float, v0: float = 0.0, u0: float = 0.0):
        self.v = GaussianPrior(v0, sigma)
        self.u = GaussianPrior(u0, sigma)
        self.sigma = self.v.sigma

    def log_density(self, v, u):
        return self.v.log_density(v) + self.u.log_density(u)

    def sample(self, n, rng: np.random.Generator):
        """Array (n, 2) of ``(v, u)``."""
        return np.column_stack([self.v.sample(n, rng), self.u.sample(n, rng)])

    def __repr__(self):
        return f"CenterPrior(sigma={self.sigma}, v0={self.v.mean}, u0={self.u.mean})"


class LogNormalPrior(_OneParameterPrior):
    """Log-normal prior given by its *linear* mean and standard deviation.

    ``ln x`` is normal with ``mu = ln(mean) - ln(1 + sd^2/mean^2)/2`` and
    ``s^2 = ln(1 + sd^2/mean^2)``, so that ``E[x] = mean`` and ``sd(x) = sd``.
    """

    kind = _k.LOGNORMAL

    def __init__(self, mean: float, sigma: float):
        self.mean = _positive("mean", mean)
        self.sigma = _positive("sigma", sigma)
        q = math.log1p((self.sigma / self.mean) ** 2)
        self.logmean = math.log(self.mean) - 0.5 * q
        self.logsigma = math.sqrt(q)
        self.mode = math.exp(self.logmean - q)

    @property
    def table_row(self):
        return (self.kind, self.logmean, self.logsigma)

    def log_density(self, x):
        x = np.asarray(x, dtype=float)
        with np.errstate(divide="ignore", invalid="ignore"):
            lx = np.log(x)
            d = (lx - self.logmean) / self.logsigma
            out = -0.5 * d * d - lx - math.log(self.logsigma * math.sqrt(2 * math.pi))
        return np.where(x > 0, out, -np.inf)

    def sample(self, n, rng: np.random.Generator):
        return np.exp(rng.normal(self.logmean, self.logsigma, n))

    def __repr__(self):
        return f"LogNormalPrior(mean={self.mean}, sigma={self.sigma})"


class FlatPrior(_OneParameterPrior):
    """Uniform prior on ``[lo, hi]``; its LM residual is zero inside, large outside."""

    kind = _k.FLAT

    def __init__(self, lo: float = -np.inf, hi: float = np.inf):
        self.lo = float(lo)
        self.hi = float(hi)
        if not self.lo < self.hi:
            raise PriorError(f"FlatPrior needs lo < hi, got [{lo}, {hi}]", (lo, hi))

    @property
    def table_row(self):
        return (self.kind, self.lo, self.hi)

    def log_density(self, x):
        x = np.asarray(x, dtype=float)
        width = self.hi - self.lo
        val = -math.log(width) if math.isfinite(width) else 0.0
        return np.where((x >= self.lo) & (x <= self.hi), val, -np.inf)

    def sample(self, n, rng: np.random.Generator):
        if not (math.isfinite(self.lo) and math.isfinite(self.hi)):
            raise PriorError("cannot sample an unbounded flat prior", (self.lo, self.hi))
        return rng.uniform(self.lo, self.hi, n)

    def __repr__(self):
        return f"FlatPrior(lo={self.lo}, hi={self.hi})"


class JointPrior:
    """Priors on ``(v, u, g1, g2, T, flux)``: centre, shape slot, T and flux.

    Parameters
    ----------
    center : CenterPrior, optional
        Prior on ``(v, u)``; none if omitted.
    T, flux : GaussianPrior, LogNormalPrior or FlatPrior, optional
        Priors on the size and the flux; none if omitted.
    shape : ShapePrior, optional
        A shape prior carried along (for the estimator); never applied by the
        samplers or by the LM fit.
    size_variable : {"T", "area", "det"}
        What the T prior describes for the estimator (:mod:`pqrshear.priors.full`):
        ``"T"`` (default) the observed trace, the paper's; ``"area"`` the intrinsic trace
        under area-preserving shear; ``"det"`` the determinant size.  The samplers always
        apply the T prior to the fitted (observed) T.

    Notes
    -----
    :meth:`log_density` is the log of the product of the non-shape priors, up to a
    constant.  :meth:`table` is its compiled form.
    """

    def __init__(self, center=None, T=None, flux=None, shape=None, size_variable="T"):
        for name, p in (("T", T), ("flux", flux)):
            if p is not None and not hasattr(p, "table_row"):
                raise PriorError(f"{name} prior must be a one-parameter prior, got {p!r}", p)
        if center is not None and not isinstance(center, CenterPrior):
            raise PriorError(f"center must be a CenterPrior, got {center!r}", center)
        self.center = center
        self.T = T
        self.flux = flux
        self.shape = shape
        self.size_variable = size_variable
        if shape is not None:
            self.full  # noqa: B018 - validates size_variable and the shape prior now
        rows = np.zeros((6, 3))
        if center is not None:
            rows[0] = center.v.table_row
            rows[1] = center.u.table_row
        if T is not None:
            rows[4] = T.table_row
        if flux is not None:
            rows[5] = flux.table_row
        rows.setflags(write=False)
        self._table = rows

    @classmethod
    def from_numbers(cls, cen_sigma=None, T_mean=None, T_sd=None, flux_mean=None,
                     flux_sd=None, shape_sigma=0.3, size_variable="T"):
        """The priors of a configuration's ``prior`` section: a Gaussian centre prior of
        ``cen_sigma``, log-normal T and flux priors (each None: no prior), the BA shape
        prior of ``shape_sigma`` and the size variable (:mod:`pqrshear.priors.full`)."""
        from .shape import BAPrior

        return cls(center=None if cen_sigma is None else CenterPrior(cen_sigma),
                   T=None if T_mean is None else LogNormalPrior(T_mean, T_sd),
                   flux=None if flux_mean is None else LogNormalPrior(flux_mean, flux_sd),
                   shape=BAPrior(shape_sigma), size_variable=size_variable)

    @classmethod
    def paper(cls, T_mean=4.0, T_frac=0.3, flux_mean=100.0, flux_sd=30.0, center_sigma=0.1,
              shape=None):
        """The priors of the paper's simulations (equal to their true distributions)."""
        return cls(center=CenterPrior(center_sigma), T=LogNormalPrior(T_mean, T_frac * T_mean),
                   flux=LogNormalPrior(flux_mean, flux_sd), shape=shape)

    @property
    def full(self):
        """The estimator's :class:`~pqrshear.priors.FullPrior`: shape, T prior, variable."""
        from .full import FullPrior

        if self.shape is None:
            raise PriorError("JointPrior has no shape prior for the estimator", None)
        return FullPrior(self.shape, self.T, self.size_variable)

    @property
    def table(self) -> np.ndarray:
        """The (6, 3) table read by the compiled kernels."""
        return self._table

    def _one_param_priors(self):
        out = []
        if self.center is not None:
            out += [(0, self.center.v), (1, self.center.u)]
        if self.T is not None:
            out.append((4, self.T))
        if self.flux is not None:
            out.append((5, self.flux))
        return out

    def log_density(self, pars):
        """Log-density (up to a constant) of ``pars`` (6,) or (n, 6)."""
        arr = np.asarray(pars, dtype=np.float64)
        single = arr.ndim == 1
        arr2 = np.ascontiguousarray(np.atleast_2d(arr))
        if arr2.shape[1] != 6:
            raise PriorError(f"pars must have 6 columns, got shape {arr.shape}", arr.shape)
        out = np.empty(arr2.shape[0])
        _k.logprior_batch(arr2, self._table, out)
        return float(out[0]) if single else out

    def sample(self, n, rng: np.random.Generator, g_sampler=None):
        """Draw (n, 6) parameter vectors; shapes from ``shape`` (or zero if none).

        Parameters without a prior are zero.
        """
        out = np.zeros((n, 6))
        for i, p in self._one_param_priors():
            out[:, i] = p.sample(n, rng)
        if self.shape is not None:
            out[:, 2], out[:, 3] = self.shape.sample(n, rng)
        return out

    @property
    def n_residuals(self) -> int:
        return len(self._one_param_priors())

    def residuals_and_jacobian(self, pars):
        """LM residuals of the non-shape priors at ``pars`` (6,) and their derivatives
        (n_residuals, 6), in parameter order."""
        res = np.empty(self.n_residuals)
        dres = np.empty((self.n_residuals, 6))
        _k.prior_residuals(np.asarray(pars, dtype=np.float64), self._table, res, dres)
        return res, dres

    def __repr__(self):
        return (f"JointPrior(center={self.center!r}, T={self.T!r}, flux={self.flux!r}, "
                f"shape={self.shape!r}, size_variable={self.size_variable!r})")


_NO_PRIOR_TABLE = np.zeros((6, 3))
_NO_PRIOR_TABLE.setflags(write=False)


def prior_table(prior) -> np.ndarray:
    """The compiled (6, 3) table of a :class:`JointPrior`, or the empty one for None."""
    return _NO_PRIOR_TABLE if prior is None else prior.table


def band_table(table, n_bands: int) -> np.ndarray:
    """``table`` for parameters with ``n_bands`` fluxes: the flux prior on each of them."""
    if n_bands == 1:
        return table
    out = np.vstack([table] + [table[5:6]] * (n_bands - 1))
    out.setflags(write=False)
    return out


def n_prior_residuals(table) -> int:
    """Residuals the LM fit gets from a prior table (one per parameter with a prior)."""
    return int(_k.n_residuals(table))
