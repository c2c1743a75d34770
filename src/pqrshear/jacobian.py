"""The local affine WCS (pixel to sky) of a postage stamp.

Sky coordinates ``(v, u)`` relative to the reference pixel ``(row0, col0)``::

    u = dudrow (row - row0) + dudcol (col - col0)
    v = dvdrow (row - row0) + dvdcol (col - col0)

Rows run along v and columns along u, so a unit Jacobian maps column -> u (GalSim's x)
and row -> v (GalSim's y).  Pixel indices are zero-based and refer to pixel centres.
"""

from __future__ import annotations

import numpy as np

from .errors import JacobianError

__all__ = ["Jacobian"]


class Jacobian:
    """Affine pixel-to-sky map of a stamp.

    Parameters
    ----------
    row0, col0 : float
        Zero-based pixel position of the sky origin ``(v, u) = (0, 0)``.
    dvdrow, dvdcol, dudrow, dudcol : float, keyword-only
        The derivatives of the map.  The determinant must be non-zero and finite.  They
        are keyword-only (as in ngmix): MEDS files list them as ``dudrow, dudcol, dvdrow,
        dvdcol``, and a positional call in another order would silently transpose the WCS.

    Examples
    --------
    >>> Jacobian(15.0, 15.0, dudrow=0.0, dudcol=0.263, dvdrow=0.263, dvdcol=0.0).scale
    0.263
    """

    __slots__ = ("row0", "col0", "dvdrow", "dvdcol", "dudrow", "dudcol")

    def __init__(self, row0=0.0, col0=0.0, *, dvdrow=1.0, dvdcol=0.0, dudrow=0.0,
                 dudcol=1.0):
        values = dict(row0=row0, col0=col0, dvdrow=dvdrow, dvdcol=dvdcol,
                      dudrow=dudrow, dudcol=dudcol)
        for name, val in values.items():
            try:
                fval = float(val)
            except (TypeError, ValueError) as err:
                raise JacobianError(f"Jacobian {name} must be a number, got {val!r}", val) from err
            if not np.isfinite(fval):
                raise JacobianError(f"Jacobian {name} must be finite, got {fval}", fval)
            object.__setattr__(self, name, fval)
        det = self.det
        if det == 0.0 or not np.isfinite(det):
            raise JacobianError(
                f"Jacobian determinant dvdrow*dudcol - dvdcol*dudrow must be non-zero, got {det}",
                det,
            )

    def __setattr__(self, name, value):
        raise AttributeError("Jacobian is immutable; build a new one")

    def __reduce__(self):
        return (Jacobian.from_tuple, (self.astuple(),))

    @classmethod
    def from_tuple(cls, values) -> Jacobian:
        """From ``(row0, col0, dvdrow, dvdcol, dudrow, dudcol)`` (the :meth:`astuple` order)."""
        try:
            row0, col0, dvdrow, dvdcol, dudrow, dudcol = values
        except (TypeError, ValueError):
            raise JacobianError("a Jacobian tuple has 6 entries (row0, col0, dvdrow, dvdcol, "
                                f"dudrow, dudcol); got {values!r}", values) from None
        return cls(row0, col0, dvdrow=dvdrow, dvdcol=dvdcol, dudrow=dudrow, dudcol=dudcol)

    @classmethod
    def from_scale(cls, scale: float = 1.0, row0: float = 0.0, col0: float = 0.0) -> Jacobian:
        """Square pixels of side ``scale`` (sky units per pixel), no rotation."""
        return cls(row0=row0, col0=col0, dvdrow=scale, dvdcol=0.0, dudrow=0.0, dudcol=scale)

    @classmethod
    def centred(cls, shape, scale: float = 1.0) -> Jacobian:
        """Unit-scale (or ``scale``) Jacobian with its origin at the centre of an image."""
        nrow, ncol = shape
        return cls.from_scale(scale, row0=(nrow - 1) / 2.0, col0=(ncol - 1) / 2.0)

    @classmethod
    def from_galsim(cls, wcs, row0: float = 0.0, col0: float = 0.0) -> Jacobian:
        """Build from a GalSim ``JacobianWCS`` (or any local WCS with ``.jacobian()``).

        GalSim's x is our column and y our row: ``dudcol = dudx``, ``dudrow = dudy``,
        ``dvdcol = dvdx``, ``dvdrow = dvdy``.
        """
        jac = wcs.jacobian() if hasattr(wcs, "jacobian") and not hasattr(wcs, "dudx") else wcs
        return cls(row0=row0, col0=col0, dvdrow=jac.dvdy, dvdcol=jac.dvdx,
                   dudrow=jac.dudy, dudcol=jac.dudx)

    def to_galsim(self):
        """The equivalent ``galsim.JacobianWCS`` (the origin is not part of it)."""
        import galsim

        return galsim.JacobianWCS(self.dudcol, self.dudrow, self.dvdcol, self.dvdrow)

    @property
    def det(self) -> float:
        """Determinant ``dvdrow dudcol - dvdcol dudrow`` (signed)."""
        return self.dvdrow * self.dudcol - self.dvdcol * self.dudrow

    @property
    def area(self) -> float:
        """Sky area of one pixel, ``|det|``."""
        return abs(self.det)

    @property
    def scale(self) -> float:
        """Linear pixel scale, ``sqrt(area)``."""
        return float(np.sqrt(self.area))

    def astuple(self):
        """``(row0, col0, dvdrow, dvdcol, dudrow, dudcol)``."""
        return (self.row0, self.col0, self.dvdrow, self.dvdcol, self.dudrow, self.dudcol)

    def asarray(self) -> np.ndarray:
        """The tuple of :meth:`astuple` as a float64 array (the kernels' layout)."""
        return np.array(self.astuple(), dtype=np.float64)

    def with_origin(self, row0: float, col0: float) -> Jacobian:
        """A copy with a new reference pixel."""
        return Jacobian(row0, col0, dvdrow=self.dvdrow, dvdcol=self.dvdcol,
                        dudrow=self.dudrow, dudcol=self.dudcol)

    def pixel_to_sky(self, row, col):
        """Map pixel positions to ``(v, u)``."""
        drow = np.asarray(row, dtype=float) - self.row0
        dcol = np.asarray(col, dtype=float) - self.col0
        return (self.dvdrow * drow + self.dvdcol * dcol,
                self.dudrow * drow + self.dudcol * dcol)

    def sky_to_pixel(self, v, u):
        """Map sky positions ``(v, u)`` to pixel ``(row, col)``."""
        v = np.asarray(v, dtype=float)
        u = np.asarray(u, dtype=float)
        idet = 1.0 / self.det
        drow = (self.dudcol * v - self.dvdcol * u) * idet
        dcol = (-self.dudrow * v + self.dvdrow * u) * idet
        return self.row0 + drow, self.col0 + dcol

    def __eq__(self, other):
        return isinstance(other, Jacobian) and self.astuple() == other.astuple()

    def __hash__(self):
        return hash(self.astuple())

    def __repr__(self):
        return ("Jacobian(row0={}, col0={}, dvdrow={}, dvdcol={}, dudrow={}, dudcol={})"
                .format(*self.astuple()))
