"""The full BA14 prior: every parameter the shear changes, the shape and the size.

BA14's P, Q and R are derivatives in the shear of the prior of *all* the parameters that
the shear changes.  A shear ``s`` maps the intrinsic shape ``g0`` to the observed ``g``
(:mod:`.shape`) and the second-moment matrix ``M0`` to ``A M0 A^T`` with ``det A = 1``:
lensing keeps the area, so the determinant size ``T_det = 2 sqrt(det M)`` is the same
before and after, while the trace ``T = <v^2> + <u^2>`` (the fitted size) is::

    T = T_det f(|g|^2),    f(x) = (1 + x) / (1 - x).

What the size prior describes decides how the size enters P, Q, R:

``"T"``
    The observed trace is independent of the shape and of the shear (the paper's
    simulations: the drawn T is the trace of the *sheared* galaxy).  Nothing of the size
    depends on ``s``: the paper's shape-only P, Q, R.
``"area"``
    The intrinsic trace ``T0 = T_det f(|g0|^2)`` is independent of the intrinsic shape
    and the shear keeps the area, as lensing does.  Given the observed ``(g, T)`` the
    intrinsic size ``T0 = T f(|g0|^2) / f(|g|^2)`` changes with ``s`` through
    ``|g0|^2``: the joint prior is ``P(g | s) p_T(T0) dT0/dT``, whose shear derivatives
    gain size terms at first order.
``"det"``
    The determinant size is independent of the shape.  The shear keeps it, so the size
    factor ``p_T(T / f(|g|^2)) / f(|g|^2)`` does not depend on ``s``: the factorisation
    is the simplest, P, Q, R are the shape prior's times a per-sample weight.  This is
    the population GalSim makes when it shears a round profile into its intrinsic shape
    (``GSObject.shear`` keeps the area).

The likelihood samples are drawn with the size prior applied to the *observed* ``T``
(the fit's ``T`` prior), so each sample's weight is the ratio of the full prior to that
sampling prior, ``W = p(size variable) |d variable / dT| / p_T(T)``: 1 for ``"T"``, and
at ``s = 0`` also 1 for ``"area"`` (then ``T0 = T``).  The flux is not changed by a shear
(no magnification in a reduced-shear model), so its prior never enters P, Q, R.

The closed forms are in :mod:`._full_kernels`; :meth:`FullPrior.pqr_numerical` gives
the same by finite differences of :meth:`FullPrior.sheared_density`.
"""

from __future__ import annotations

import numpy as np

from ..errors import PqrshearValueError, PriorError
from . import _full_kernels as _k
from .nonshape import FlatPrior, GaussianPrior, LogNormalPrior
from .shape import FD_STEP, ShapePrior, _as_shapes, _as_shear, central_pqr, check_fd_step

__all__ = ["FullPrior", "SIZE_VARIABLES", "size_ratio"]

#: what the size prior describes (module notes)
SIZE_VARIABLES = ("T", "area", "det")
_CODES = {"T": _k.SIZE_T, "area": _k.SIZE_AREA, "det": _k.SIZE_DET}


def size_ratio(G):
    """``f(|g|^2) = (1 + |g|^2) / (1 - |g|^2)``: trace over determinant size of shape g."""
    G = np.asarray(G, dtype=np.float64)
    return (1.0 + G) / (1.0 - G)


class FullPrior:
    """The prior of the shape and the size, with shear derivatives P, Q, R.

    Parameters
    ----------
    shape : ShapePrior
        The intrinsic-shape prior ``P0(g0)`` (e.g. :class:`~pqrshear.priors.BAPrior`).
    size : LogNormalPrior, GaussianPrior, FlatPrior or None
        The distribution of the size variable, which is also the fit's prior on the
        observed ``T`` (the sampling prior).  None: no size prior (flat in ``T``).
    variable : {"T", "area", "det"}
        What ``size`` describes (module notes).  ``"T"`` gives the shape prior's P, Q, R.

    Examples
    --------
    >>> from pqrshear.priors import BAPrior, LogNormalPrior
    >>> prior = FullPrior(BAPrior(0.3), LogNormalPrior(4.0, 1.2), "area")
    >>> P, Q, R = prior.pqr([0.1, 0.3], [0.0, -0.2], [3.0, 5.0], s1=0.02)
    >>> P.shape, Q.shape, R.shape
    ((2,), (2, 2), (2, 2, 2))
    """

    fd_step: float = FD_STEP

    def __init__(self, shape: ShapePrior, size=None, variable: str = "area"):
        if not isinstance(shape, ShapePrior):
            raise PriorError(f"shape must be a ShapePrior; got {type(shape).__name__}", shape)
        if size is not None and not isinstance(size, (LogNormalPrior, GaussianPrior,
                                                      FlatPrior)):
            raise PriorError(f"size must be a LogNormalPrior, GaussianPrior, FlatPrior or "
                             f"None; got {size!r}", size)
        if variable not in SIZE_VARIABLES:
            raise PriorError(f"size variable must be one of {SIZE_VARIABLES}; got "
                             f"{variable!r}", variable)
        self.shape = shape
        self.size = size
        self.variable = variable
        row = (0.0, 0.0, 0.0) if size is None else size.table_row
        self._row = (int(row[0]), float(row[1]), float(row[2]))

    def __repr__(self) -> str:
        return f"FullPrior(shape={self.shape!r}, size={self.size!r}, variable={self.variable!r})"

    @property
    def shape_only(self) -> bool:
        """True when P, Q, R are the shape prior's (``variable == "T"``)."""
        return self.variable == "T"

    def pqr(self, g1, g2, T, s1=0.0, s2=0.0):
        """P, Q, R of the full prior, relative to the sampling prior, at ``s0 = (s1, s2)``.

        Parameters
        ----------
        g1, g2, T : array_like, same shape
            Samples of the shape and the observed trace ``T``.
        s1, s2 : float
            Expansion shear, ``|s0| < 1``.

        Returns
        -------
        P (n,), Q (n, 2), R (n, 2, 2)
            As :meth:`ShapePrior.pqr`; samples with ``|g| >= 1``, ``T <= 0`` or a size
            outside the prior's support give zeros.
        """
        g1, g2 = _as_shapes(g1, g2)
        T = self._as_sizes(T, g1.shape)
        P, Q, R = self.shape.pqr(g1, g2, s1, s2)
        if self.shape_only:
            return P, Q, R
        s1, s2 = _as_shear(s1, s2)
        shape = P.shape
        P = np.ascontiguousarray(P, dtype=np.float64).reshape(-1).copy()
        Q = np.ascontiguousarray(Q, dtype=np.float64).reshape(-1, 2).copy()
        R = np.ascontiguousarray(R, dtype=np.float64).reshape(-1, 2, 2).copy()
        _k.apply_size_factor(g1.reshape(-1), g2.reshape(-1), T.reshape(-1), s1, s2,
                             _CODES[self.variable], *self._row, P, Q, R)
        return P.reshape(shape), Q.reshape(shape + (2,)), R.reshape(shape + (2, 2))

    def _as_sizes(self, T, shape):
        T = np.asarray(T, dtype=np.float64, order="C")
        if T.shape != shape:
            raise PqrshearValueError(f"T must have the shapes' shape {shape}; got {T.shape}",
                                     value=T.shape)
        if not np.all(np.isfinite(T)):
            raise PqrshearValueError("T must be finite", value="non-finite")
        return T

    def size_factor(self, g1, g2, T, s1=0.0, s2=0.0):
        """``W``: the full prior's size factor over the sampling prior (numpy, for checks).

        Written from the definition (module notes), independently of the compiled kernel.
        """
        g1, g2 = _as_shapes(g1, g2)
        T = self._as_sizes(T, g1.shape)
        s1, s2 = _as_shear(s1, s2)
        if self.shape_only:
            return np.ones_like(T)
        G = np.minimum(g1 * g1 + g2 * g2, 1.0 - 1e-300)
        T_det = T / size_ratio(G)
        if self.variable == "det":
            T_var = T_det
        else:
            g = g1 + 1j * g2
            g0 = (g - complex(s1, s2)) / (1.0 - complex(s1, -s2) * g)
            T_var = T_det * size_ratio(np.abs(g0) ** 2)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            log_w = (self._log_density(T_var) + np.log(T_var)) \
                - (self._log_density(T) + np.log(T))
            out = np.exp(log_w)
        return np.where((T > 0) & (g1 * g1 + g2 * g2 < 1.0) & np.isfinite(log_w), out, 0.0)

    def _log_density(self, T):
        if self.size is None:
            return np.zeros_like(T)
        return self.size.log_density(T)

    def sheared_density(self, g1, g2, T, s1=0.0, s2=0.0):
        """``P(g, T | s)`` over the sampling prior: the shape prior's sheared density
        times :meth:`size_factor`."""
        return self.shape.sheared_density(g1, g2, s1, s2) * self.size_factor(g1, g2, T,
                                                                               s1, s2)

    def pqr_numerical(self, g1, g2, T, s1=0.0, s2=0.0, h: float | None = None):
        """P, Q, R by central differences of :meth:`sheared_density` (nine points)."""
        h = check_fd_step(self.fd_step if h is None else h)
        s1, s2 = _as_shear(s1, s2, margin=2.0 * h)
        return central_pqr(lambda a, b: self.sheared_density(g1, g2, T, a, b), s1, s2, h)
