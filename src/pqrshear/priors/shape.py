"""Priors on the intrinsic shape ``g0`` and their shear derivatives P, Q, R (BA14).

A shape prior ``P0(g0)`` on the unit disk of reduced-shear ellipticities induces, under a
constant shear ``s``, the density of observed shapes::

    P(g | s) = P0(g0) |d g0 / d g|,   g0 = (g - s) / (1 - conj(s) g),
    |d g0 / d g| = (1 - |s|^2)^2 / |1 - conj(s) g|^4,

and BA14's estimator needs ``P = P(g | s0)``, ``Q = grad_s P`` and ``R = Hessian_s P`` at
an expansion shear ``s0``.  :class:`ShapePrior` gives any density these by central finite
differences; :class:`BAPrior` has them in closed form, compiled with numba.

Normalisation: ``density`` and ``log_density`` are *un-normalised* by default (the
normalisation cancels in Q/P and R/P, and ``pqr``'s P at ``s0 = 0`` equals ``density``);
pass ``normalised=True`` for a probability density on the disk, whose integral is 1.
``normalisation()`` returns the disk integral of the un-normalised density.

Shapes with ``|g| >= 1`` have zero density: their P, Q and R are 0, so such likelihood
samples contribute nothing to a galaxy's averages (they still count in the denominator of
the mean, as samples of zero prior density should).
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import PqrshearValueError, PriorError, ShapeRangeError
from ..shapes import check_shape
from ._shape_kernels import ba_log_density, ba_pqr

__all__ = ["ShapePrior", "BAPrior"]

FD_STEP = 1.0e-4


def _as_shapes(g1, g2):
    """Float64 C-contiguous copies of ``g1, g2`` with equal shapes, finite values."""
    g1 = np.asarray(g1, dtype=np.float64, order="C")
    g2 = np.asarray(g2, dtype=np.float64, order="C")
    if g1.shape != g2.shape:
        raise PqrshearValueError(
            f"g1 and g2 must have the same shape; got {g1.shape} and {g2.shape}",
            value=(g1.shape, g2.shape),
        )
    if not (np.all(np.isfinite(g1)) and np.all(np.isfinite(g2))):
        raise PqrshearValueError("g1 and g2 must be finite", value="non-finite")
    return g1, g2


def _as_shear(s1, s2, margin=0.0):
    """The expansion shear as two floats, raising ShapeRangeError unless ``|s| < 1 - margin``."""
    if np.ndim(s1) != 0 or np.ndim(s2) != 0:
        raise PqrshearValueError(
            "the expansion shear s1, s2 must be scalars", value=(np.shape(s1), np.shape(s2))
        )
    s1, s2 = check_shape(float(s1), float(s2), name="shear")
    s1, s2 = float(s1), float(s2)
    if math.hypot(s1, s2) >= 1.0 - margin:
        raise ShapeRangeError(
            f"the expansion shear must satisfy |s| < {1.0 - margin:.6g} for finite "
            f"differences; got ({s1:.6g}, {s2:.6g})",
            value=(s1, s2),
        )
    return s1, s2


def check_fd_step(h) -> float:
    """A finite-difference step in shear, in (0, 0.1)."""
    h = float(h)
    if not (0.0 < h < 0.1):
        raise PqrshearValueError(f"finite-difference step must be in (0, 0.1); got {h}", h)
    return h


def central_pqr(density, s1, s2, h):
    """P, Q, R of ``density(s1, s2)`` by central differences on ``s0 + h {-1, 0, 1}^2``."""
    f = {(i, j): density(s1 + i * h, s2 + j * h) for i in (-1, 0, 1) for j in (-1, 0, 1)}
    P = f[0, 0]
    Q = np.stack([(f[1, 0] - f[-1, 0]) / (2 * h), (f[0, 1] - f[0, -1]) / (2 * h)], axis=-1)
    r11 = (f[1, 0] - 2.0 * P + f[-1, 0]) / (h * h)
    r22 = (f[0, 1] - 2.0 * P + f[0, -1]) / (h * h)
    r12 = (f[1, 1] - f[1, -1] - f[-1, 1] + f[-1, -1]) / (4.0 * h * h)
    R = np.stack([np.stack([r11, r12], -1), np.stack([r12, r22], -1)], axis=-2)
    return P, Q, R


class ShapePrior:
    """Base class of shape priors ``P0(g)`` on the unit disk of reduced-shear shapes.

    Subclasses implement :meth:`log_density` for the un-normalised density (``-inf`` where
    ``|g| >= 1``) and :meth:`sample`; everything else has a generic version, which
    subclasses may replace by faster or exact ones.
    """

    #: central-difference step in shear used by :meth:`pqr_numerical`
    fd_step: float = FD_STEP

    def log_density(self, g1, g2, normalised: bool = False):
        """``ln P0(g)``; ``-inf`` where ``|g| >= 1``.

        Parameters
        ----------
        g1, g2 : array_like
            Shapes (reduced-shear ellipticity), same shape.
        normalised : bool
            Subtract ``ln normalisation()`` so that ``exp`` integrates to 1 over the disk.
        """
        raise NotImplementedError

    def density(self, g1, g2, normalised: bool = False):
        """``P0(g)``, zero where ``|g| >= 1``; un-normalised unless ``normalised``."""
        return np.exp(self.log_density(g1, g2, normalised=normalised))

    def sample(self, n: int, rng: np.random.Generator):
        """Draw ``n`` shapes ``(g1, g2)`` from ``P0``, using ``rng`` only."""
        raise NotImplementedError

    def normalisation(self, n_radial: int = 256, n_angle: int = 256) -> float:
        """Integral of the un-normalised density over the unit disk (numerical).

        Gauss-Legendre in ``|g|`` times the (spectrally accurate) periodic trapezoid rule in
        angle; exact to round-off for densities smooth on the closed disk.
        """
        x, w = np.polynomial.legendre.leggauss(n_radial)
        r = 0.5 * (x + 1.0)
        theta = np.arange(n_angle) * (2.0 * math.pi / n_angle)
        rr, tt = np.meshgrid(r, theta, indexing="ij")
        vals = self.density(rr * np.cos(tt), rr * np.sin(tt))
        return float(np.sum(0.5 * w * r * vals.sum(axis=1)) * (2.0 * math.pi / n_angle))

    def sheared_density(self, g1, g2, s1=0.0, s2=0.0):
        """``P(g | s) = P0(g0) |d g0 / d g|``: the density of shapes after shear ``s``.

        Parameters
        ----------
        g1, g2 : array_like
            Observed shapes, same shape; ``|g| >= 1`` gives 0.
        s1, s2 : float
            Shear, ``|s| < 1``.
        """
        g1, g2 = _as_shapes(g1, g2)
        s1, s2 = _as_shear(s1, s2)
        return self._sheared_density(g1, g2, s1, s2)

    def _sheared_density(self, g1, g2, s1, s2):
        inside = g1 * g1 + g2 * g2 < 1.0
        g = np.where(inside, g1 + 1j * g2, 0.0)
        den = 1.0 - complex(s1, -s2) * g
        g0 = (g - complex(s1, s2)) / den
        absden2 = den.real**2 + den.imag**2
        jac = (1.0 - s1 * s1 - s2 * s2) ** 2 / (absden2 * absden2)
        return np.where(inside, self.density(g0.real, g0.imag) * jac, 0.0)

    def pqr(self, g1, g2, s1=0.0, s2=0.0):
        """P, Q, R of ``P(g | s)`` with respect to the shear at ``s0 = (s1, s2)``.

        The base class uses :meth:`pqr_numerical`; subclasses may override with closed forms.

        Parameters
        ----------
        g1, g2 : array_like
            Shapes, same shape ``(n,)`` (any shape works; outputs append axes).
        s1, s2 : float
            Expansion shear, ``|s0| < 1``.

        Returns
        -------
        P : ndarray, shape (n,)
        Q : ndarray, shape (n, 2)
            ``dP/ds1, dP/ds2``.
        R : ndarray, shape (n, 2, 2)
            Second derivatives, symmetric.

        Raises
        ------
        ShapeRangeError
            If ``|s0| >= 1``.
        PqrshearValueError
            If ``g1`` and ``g2`` differ in shape or are not finite.
        """
        return self.pqr_numerical(g1, g2, s1, s2)

    def pqr_numerical(self, g1, g2, s1=0.0, s2=0.0, h: float | None = None):
        """P, Q, R by central differences of :meth:`sheared_density` in the shear.

        Nine evaluations of ``P(g | s)`` on the grid ``s0 + h {-1, 0, 1}^2``; truncation
        error O(h^2), round-off O(eps / h^2), balanced near ``h = 1e-4``.  Needs
        ``|s0| < 1 - 2h``.  Same returns as :meth:`pqr`.
        """
        h = check_fd_step(self.fd_step if h is None else h)
        g1, g2 = _as_shapes(g1, g2)
        s1, s2 = _as_shear(s1, s2, margin=2.0 * h)
        return central_pqr(lambda a, b: self._sheared_density(g1, g2, a, b), s1, s2, h)


class BAPrior(ShapePrior):
    """The BA14 shape prior ``P0(g) = (1 - |g|^2)^2 exp(-|g|^2 / (2 sigma^2))``, ``|g| < 1``.

    Parameters
    ----------
    sigma : float
        Width parameter, finite and > 0 (0.3 in BA14 and Sheldon 2014).  It is not the
        r.m.s. ellipticity per component, which is smaller because of the ``(1-|g|^2)^2``
        factor.

    Notes
    -----
    The un-normalised disk integral is, with ``a = 1 / (2 sigma^2)``,
    ``pi (1/a - 2/a^2 + 2/a^3 (1 - exp(-a)))`` = 0.398413 for ``sigma = 0.3``.
    :meth:`pqr` is analytic at any expansion shear; see :mod:`._shape_kernels`.

    Examples
    --------
    >>> prior = BAPrior(0.3)
    >>> P, Q, R = prior.pqr([0.1, 0.2], [0.0, -0.1], s1=0.05, s2=-0.03)
    >>> P.shape, Q.shape, R.shape
    ((2,), (2, 2), (2, 2, 2))
    """

    def __init__(self, sigma: float = 0.3):
        try:
            sigma = float(sigma)
        except (TypeError, ValueError):
            raise PriorError(f"sigma must be a number; got {sigma!r}", value=sigma) from None
        if not (math.isfinite(sigma) and sigma > 0.0):
            raise PriorError(f"sigma must be finite and > 0; got {sigma}", value=sigma)
        self.sigma = sigma
        self._norm = None

    def __repr__(self) -> str:
        return f"BAPrior(sigma={self.sigma!r})"

    def __eq__(self, other) -> bool:
        return type(other) is type(self) and other.sigma == self.sigma

    def __hash__(self) -> int:
        return hash((type(self).__name__, self.sigma))

    def __reduce__(self):
        return (type(self), (self.sigma,))

    def log_density(self, g1, g2, normalised: bool = False):
        """``ln P0(g)``, ``-inf`` where ``|g| >= 1``; see :meth:`ShapePrior.log_density`."""
        g1, g2 = _as_shapes(g1, g2)
        out = np.empty(g1.size)
        ba_log_density(g1.ravel(), g2.ravel(), self.sigma, out)
        if normalised:
            out -= math.log(self.normalisation())
        return out.reshape(g1.shape)

    def normalisation(self) -> float:
        """Disk integral of the un-normalised density (closed form; 0.398413 at sigma=0.3)."""
        if self._norm is None:
            a = 0.5 / (self.sigma * self.sigma)
            if a < 1.0:
                # alternating series of int_0^1 (1-x)^2 exp(-a x) dx; avoids cancellation
                term, total, k = 1.0, 0.0, 0
                while True:
                    add = term * 2.0 / ((k + 1) * (k + 2) * (k + 3))
                    total += add
                    if abs(add) < 1e-17 * abs(total):
                        break
                    k += 1
                    term *= -a / k
                radial = total
            else:
                radial = 1.0 / a - 2.0 / a**2 - 2.0 * math.expm1(-a) / a**3
            self._norm = math.pi * radial
        return self._norm

    def sample(self, n: int, rng: np.random.Generator):
        """Draw ``n`` shapes from ``P0``.

        ``x = |g|^2`` has density proportional to ``(1 - x)^2 exp(-a x)`` on [0, 1]
        (``a = 1 / (2 sigma^2)``): proposals from the truncated exponential (inverse CDF)
        are accepted with probability ``(1 - x)^2`` (77 % at sigma = 0.3, >= 1/3 always);
        the position angle is uniform.

        Parameters
        ----------
        n : int
            Number of shapes, >= 0.
        rng : numpy.random.Generator
            The only source of randomness.

        Returns
        -------
        g1, g2 : ndarray, shape (n,)
        """
        n = _check_count(n)
        _check_rng(rng)
        x = self._sample_modulus_sq(n, rng)
        r = np.sqrt(x)
        phi = rng.uniform(0.0, 2.0 * math.pi, size=n)
        return r * np.cos(phi), r * np.sin(phi)

    def _sample_modulus_sq(self, n, rng):
        a = 0.5 / (self.sigma * self.sigma)
        c = -math.expm1(-a)
        out = np.empty(n)
        filled = 0
        while filled < n:
            m = int((n - filled) * 1.4) + 16
            u = rng.random(m)
            x = -np.log1p(-u * c) / a
            keep = x[rng.random(m) < (1.0 - x) ** 2]
            take = min(keep.size, n - filled)
            out[filled:filled + take] = keep[:take]
            filled += take
        return out

    def modulus_quantile(self, q):
        """Quantile function of ``|g|`` under ``P0`` (vectorised bisection to ~1e-15).

        Useful for stratified populations (``q = (k + 0.5) / n``) in ring tests.

        Parameters
        ----------
        q : array_like
            Probabilities in [0, 1].

        Returns
        -------
        ndarray
            ``|g|`` with ``P(|g0| <= |g|) = q``.
        """
        q = np.asarray(q, dtype=np.float64)
        if np.any(~np.isfinite(q)) or np.any((q < 0.0) | (q > 1.0)):
            raise PqrshearValueError("quantile probabilities must be in [0, 1]", value="q")
        a = 0.5 / (self.sigma * self.sigma)
        total = self.normalisation() / math.pi

        def cdf(x):
            # int_0^x (1-t)^2 exp(-a t) dt, via y = 1 - t
            y = 1.0 - x
            ea = np.exp(-a * x)
            return (1.0 / a - 2.0 / a**2 + 2.0 / a**3) - ea * (
                y * y / a - 2.0 * y / a**2 + 2.0 / a**3
            )

        lo = np.zeros_like(q)
        hi = np.ones_like(q)
        target = q * total
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            below = cdf(mid) < target
            lo = np.where(below, mid, lo)
            hi = np.where(below, hi, mid)
        return np.sqrt(0.5 * (lo + hi))

    def pqr(self, g1, g2, s1=0.0, s2=0.0):
        """Analytic P, Q, R of ``P(g | s)`` at expansion shear ``s0 = (s1, s2)``.

        Same contract as :meth:`ShapePrior.pqr`; about 10-20 ns per sample.  Uses the
        un-normalised ``P0`` (normalisation cancels in the estimator); samples with
        ``|g| >= 1`` give ``P = Q = R = 0``.
        """
        g1, g2 = _as_shapes(g1, g2)
        s1, s2 = _as_shear(s1, s2)
        shape = g1.shape
        n = g1.size
        P = np.empty(n)
        Q = np.empty((n, 2))
        R = np.empty((n, 2, 2))
        ba_pqr(g1.ravel(), g2.ravel(), s1, s2, self.sigma, P, Q, R)
        return P.reshape(shape), Q.reshape(shape + (2,)), R.reshape(shape + (2, 2))


def _check_count(n):
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise PqrshearValueError(f"n must be a non-negative integer; got {n!r}", value=n)
    return int(n)


def _check_rng(rng):
    if not isinstance(rng, np.random.Generator):
        raise PqrshearValueError(
            f"rng must be a numpy.random.Generator; got {type(rng).__name__}", value=rng
        )
