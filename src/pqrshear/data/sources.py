"""What every stamp reader shares: per-object records, checked observations, auto-detection.

A reader (:class:`~pqrshear.data.meds.MEDSFile`, :class:`~pqrshear.data.stamps.StampFile`)
checks the file's structure when it opens (a missing HDU or column, cutout HDUs of different
lengths: :class:`~pqrshear.errors.InputFileError` naming file, HDU and column) and each
object when it is read: :meth:`StampSource.read` never raises for one bad object, it
returns a :class:`StampRecord` without an observation, flagged ``BAD_INPUT`` (or ``NO_PSF``)
with a message naming the object and the problem, so that one bad object cannot stop the
others.

Pixel rules (:func:`checked_observation`): image pixels that are not finite but have zero
weight are set to zero (they are masked anyway); a non-finite pixel with positive weight, a
non-finite or negative weight, an all-zero weight map, a singular or non-finite Jacobian, a
PSF image with non-finite pixels or without positive flux make the object ``BAD_INPUT``.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass

import numpy as np

from .. import flags as F
from ..errors import InputFileError, JacobianError, ObservationError, PqrshearValueError
from ..jacobian import Jacobian
from ..observation import Observation

__all__ = ["StampRecord", "StampSource", "ObjectProblem", "checked_observation",
           "open_stamps", "input_kind", "scalar_columns"]


class ObjectProblem(Exception):
    """Raised inside readers for a problem of one object; becomes a flagged record."""

    def __init__(self, message: str, flag: int = F.BAD_INPUT):
        super().__init__(message)
        self.message = message
        self.flag = flag


@dataclass
class StampRecord:
    """One input object as read.

    Attributes
    ----------
    index : int
        Position in the input file (0-based); it keys the object's random stream.
    id : int
        The object's id from the file.
    obs : Observation or None
        The stamp with its PSF; None when the object could not be read.
    flags : int
        0, or ``BAD_INPUT`` / ``NO_PSF``.
    message : str
        Why the object is flagged (names the object and the problem); empty when fine.
    """

    index: int
    id: int
    obs: Observation | None
    flags: int = 0
    message: str = ""

    @property
    def ok(self) -> bool:
        return self.obs is not None


def _pixel_problem(name, arr):
    bad = ~np.isfinite(arr)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        return f"{name} has {int(bad.sum())} non-finite pixel(s), first at (row={r}, col={c})"
    return ""


def checked_observation(image, weight, jacobian: tuple, psf_image, psf_jacobian: tuple,
                        seg_mask=None, meta=None) -> Observation:
    """Build the observation of one stamp, or raise :class:`ObjectProblem` naming the problem.

    Parameters
    ----------
    image, weight : ndarray, 2-D
        Pixels and inverse variances (any real dtype and byte order).
    jacobian, psf_jacobian : tuple
        ``(row0, col0, dvdrow, dvdcol, dudrow, dudcol)`` of the stamp and of the PSF image.
    psf_image : ndarray, 2-D
    seg_mask : ndarray of bool, optional
        Pixels to mask (zero weight), e.g. those of neighbours.
    meta : dict, optional
    """
    image = np.array(image, dtype=np.float64)
    weight = np.array(weight, dtype=np.float64)
    if image.ndim != 2 or weight.shape != image.shape:
        raise ObjectProblem(f"image shape {image.shape} and weight shape {weight.shape} "
                            "differ or are not 2-D")
    msg = _pixel_problem("weight", weight)
    if msg:
        raise ObjectProblem(msg)
    if np.any(weight < 0):
        r, c = np.argwhere(weight < 0)[0]
        raise ObjectProblem(f"weight is negative ({weight[r, c]:g}) at (row={r}, col={c})")
    if seg_mask is not None:
        weight[seg_mask] = 0.0
    masked_bad = ~np.isfinite(image) & (weight == 0)
    image[masked_bad] = 0.0
    bad = ~np.isfinite(image)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise ObjectProblem(f"image has {int(bad.sum())} non-finite pixel(s) with positive "
                            f"weight, first at (row={r}, col={c})")
    if not np.any(weight > 0):
        raise ObjectProblem("weight is zero everywhere (nothing to fit)")
    psf = np.array(psf_image, dtype=np.float64)
    if psf.ndim != 2:
        raise ObjectProblem(f"psf image must be 2-D, got shape {psf.shape}")
    msg = _pixel_problem("psf image", psf)
    if msg:
        raise ObjectProblem(msg)
    if not psf.sum() > 0:
        raise ObjectProblem("psf image has no positive flux")
    try:
        jac = Jacobian.from_tuple(jacobian)
    except JacobianError as exc:
        raise ObjectProblem(f"jacobian: {exc}") from None
    try:
        pjac = Jacobian.from_tuple(psf_jacobian)
    except JacobianError as exc:
        raise ObjectProblem(f"psf jacobian: {exc}") from None
    try:
        psf_obs = Observation(psf, jacobian=pjac)
        return Observation(image, weight, jac, psf=psf_obs, meta=meta)
    except ObservationError as exc:  # pragma: no cover - the checks above come first
        raise ObjectProblem(str(exc)) from None


class StampSource:
    """Base class of the readers: ``n_objects``, ``ids``, ``read(i)``, ``extra_columns()``.

    Subclasses set ``path``, ``kind``, ``ids`` and implement :meth:`_read`.
    """

    kind = "?"
    path = ""
    ids: np.ndarray = np.zeros(0, dtype=np.int64)

    @property
    def n_objects(self) -> int:
        return int(self.ids.size)

    def __len__(self) -> int:
        return self.n_objects

    def _where(self, index) -> str:
        return (f"{os.path.basename(self.path)}: object {index} "
                f"(id {int(self.ids[index])})")

    def read(self, index: int, **kw) -> StampRecord:
        """The record of object ``index``; never raises for a problem of that object."""
        index = int(index)
        if not 0 <= index < self.n_objects:
            raise PqrshearValueError(f"object index {index} outside 0..{self.n_objects - 1}",
                                     value=index)
        oid = int(self.ids[index])
        try:
            obs = self._read(index, **kw)
        except ObjectProblem as exc:
            return StampRecord(index, oid, None, exc.flag, f"{self._where(index)}: "
                               f"{exc.message}")
        except (OSError, ValueError, TypeError, IndexError, KeyError) as exc:
            # e.g. a damaged compressed HDU: this object is lost, the others are not
            return StampRecord(index, oid, None, F.BAD_INPUT, f"{self._where(index)}: cannot "
                               f"be read ({type(exc).__name__}: {exc})")
        return StampRecord(index, oid, obs)

    def records(self, start: int, stop: int, **kw) -> list[StampRecord]:
        """Records of objects ``start .. stop - 1``."""
        return [self.read(i, **kw) for i in range(start, stop)]

    def _read(self, index, **kw) -> Observation:  # pragma: no cover - abstract
        raise NotImplementedError

    def _open_fits(self, hdu_name) -> None:
        """Open ``self.path`` (memory-mapped) into ``self._hdul`` and check its structure.

        ``hdu_name`` maps an HDU's name to the spelling the reader's :meth:`_open` expects
        (``str.lower`` or ``str.upper``); ``_open(names)`` gets the set of names and raises
        :class:`~pqrshear.errors.InputFileError`, in which case the file is closed again.
        """
        from astropy.io import fits

        if not os.path.exists(self.path):
            raise InputFileError(f"{self.path}: no such file", value=self.path)
        try:
            self._hdul = fits.open(self.path, memmap=True)
            names = {hdu_name(h.name) for h in self._hdul}
        except (OSError, ValueError) as exc:
            raise InputFileError(f"{self.path}: not a readable FITS file ({exc})",
                                 value=self.path) from None
        try:
            self._open(names)
        except BaseException:
            self._hdul.close()
            raise

    def extra_columns(self):
        """Scalar numeric columns of the input table to carry into catalogs (or None)."""
        return None

    def identity(self) -> dict:
        """What identifies the input for resuming: kind, object count, hash of the ids."""
        ids = np.ascontiguousarray(self.ids, dtype="<i8")
        return {"kind": self.kind, "n_objects": self.n_objects,
                "ids_sha256": hashlib.sha256(ids.tobytes()).hexdigest()[:16]}

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def scalar_columns(table, skip) -> np.ndarray | None:
    """The scalar numeric (or boolean) columns of a FITS table not in ``skip``, native order."""
    if table is None or table.dtype.names is None:
        return None
    keep = [n for n in table.dtype.names
            if n.lower() not in skip and table.dtype[n].shape == ()
            and table.dtype[n].kind in "biuf"]
    if not keep:
        return None
    out = np.zeros(len(table), dtype=[(n, table.dtype[n].newbyteorder("=")) for n in keep])
    for n in keep:
        out[n] = table[n]
    return out


def input_kind(path) -> str:
    """``"meds"`` (an ``object_data`` table) or ``"stamps"`` (``OBJECTS`` and ``IMAGE``)."""
    from astropy.io import fits

    path = os.fspath(path)
    if not os.path.exists(path):
        raise InputFileError(f"{path}: no such file", value=path)
    try:
        with fits.open(path, memmap=True) as hdul:
            names = {h.name.upper() for h in hdul}
    except (OSError, ValueError) as exc:
        raise InputFileError(f"{path}: not a readable FITS file ({exc})", value=path) from None
    if "OBJECT_DATA" in names:
        return "meds"
    if "OBJECTS" in names or "IMAGE" in names:
        return "stamps"
    raise InputFileError(f"{path}: neither a MEDS file (no 'object_data' HDU) nor a pqrshear "
                         f"stamp file (no 'OBJECTS' and 'IMAGE' HDUs); HDUs: "
                         f"{', '.join(sorted(names))}", value=path)


def open_stamps(path, kind: str | None = None, **options) -> StampSource:
    """Open a MEDS or stamp file (``kind`` None: detected from its HDUs).

    Parameters
    ----------
    path : path-like
    kind : {"meds", "stamps"}, optional
    **options
        Passed to the reader (MEDS: ``mask_neighbours``).

    Raises
    ------
    InputFileError
        Missing, unreadable or malformed file (names file, HDU, column).
    """
    from .meds import MEDSFile
    from .stamps import StampFile

    kind = kind or input_kind(path)
    if kind == "meds":
        return MEDSFile(path, **options)
    if kind == "stamps":
        return StampFile(path)
    raise PqrshearValueError(f"kind must be 'meds' or 'stamps', got {kind!r}", value=kind)
