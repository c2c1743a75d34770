"""Reading MEDS files (Multi-Epoch Data Structures, as written by DES and LSST prototypes).

What is required (HDU and column names as in the standard layout; case-insensitive):

``object_data`` (binary table, one row per object)
    ``id``, ``ncutout``, ``box_size``; per cutout (vector columns of length NMAX, or scalars
    when NMAX = 1): ``start_row``, ``cutout_row``, ``cutout_col``, ``dudrow``, ``dudcol``,
    ``dvdrow``, ``dvdcol``; for the PSF: ``psf_start_row`` and either ``psf_box_size`` (per
    object or per cutout) or ``psf_row_size`` and ``psf_col_size``.  Optional:
    ``psf_cutout_row``, ``psf_cutout_col`` (the PSF centre; default the PSF stamp centre),
    ``number`` (the value of the object in the seg maps).
``image_cutouts``, ``weight_cutouts`` (images, flattened)
    Cutout ``k`` of an object is ``box_size^2`` values from ``start_row[k]``, row-major; the
    two HDUs have the same length.
``psf`` (image, flattened)
    PSF ``k`` of an object: ``psf_row_size x psf_col_size`` values from ``psf_start_row[k]``.
``seg_cutouts`` (optional, same layout as the images)
    With ``mask_neighbours`` the weight is zeroed where the seg map is neither 0 nor the
    object's ``number``.

``image_info`` and ``metadata`` are not needed.  Cutout 0 is the coadd by convention; the
others are single epochs (:meth:`MEDSFile.get_cutouts`).  Positions are zero-based, and the
Jacobian of a cutout is ``Jacobian(row0=cutout_row, col0=cutout_col, dvdrow, dvdcol, dudrow,
dudcol)``; the PSF image uses the same derivatives about its own centre.
"""

from __future__ import annotations

import os

import numpy as np

from .. import flags as F
from ..errors import InputFileError
from ..observation import Observation
from .sources import ObjectProblem, StampSource, checked_observation, scalar_columns

__all__ = ["MEDSFile", "REQUIRED_HDUS", "REQUIRED_COLUMNS"]

REQUIRED_HDUS = ("object_data", "image_cutouts", "weight_cutouts", "psf")
REQUIRED_COLUMNS = ("id", "ncutout", "box_size", "start_row", "cutout_row", "cutout_col",
                    "dudrow", "dudcol", "dvdrow", "dvdcol", "psf_start_row")
PER_CUTOUT = ("start_row", "cutout_row", "cutout_col", "dudrow", "dudcol", "dvdrow",
              "dvdcol", "psf_start_row", "psf_cutout_row", "psf_cutout_col")
#: object_data columns that are not carried into output catalogs
_STRUCTURAL = set(REQUIRED_COLUMNS) | set(PER_CUTOUT) | {
    "psf_box_size", "psf_row_size", "psf_col_size", "file_id", "orig_row", "orig_col",
    "orig_start_row", "orig_start_col"}


def _flat(hdu, path):
    if not hdu.is_image:
        raise InputFileError(f"{path}: HDU '{hdu.name.lower()}' must be an image, "
                             "found a table", value=path)
    data = hdu.data
    if data is None:
        return np.zeros(0, dtype=np.float32)
    return data.reshape(-1)


class MEDSFile(StampSource):
    """A MEDS file opened for reading (see the module notes for what it must contain).

    Parameters
    ----------
    path : path-like
    mask_neighbours : bool
        Zero the weight of pixels that the seg map gives to other objects.

    Raises
    ------
    InputFileError
        Missing or unreadable file, a required HDU or column missing, cutout HDUs of
        different lengths; the message names the file, HDU and column.

    Examples
    --------
    >>> with MEDSFile("tile.fits") as m:                           # doctest: +SKIP
    ...     obs = m.get_observation(17)          # the coadd cutout, with its PSF
    ...     epochs = m.get_cutouts(17)           # every cutout, coadd first
    """

    kind = "meds"

    def __init__(self, path, mask_neighbours: bool = True):
        self.path = os.path.abspath(os.fspath(path))
        self.mask_neighbours = bool(mask_neighbours)
        self._open_fits(str.lower)

    def _open(self, names):
        p = self.path
        for hdu in REQUIRED_HDUS:
            if hdu not in names:
                raise InputFileError(f"{p}: MEDS file has no '{hdu}' HDU (found: "
                                     f"{', '.join(sorted(names))})", value=hdu)
        od = self._hdul["object_data"]
        if od.is_image:
            raise InputFileError(f"{p}: HDU 'object_data' must be a binary table", value=p)
        cat = np.asarray(od.data) if od.data is not None else None
        if cat is None or cat.dtype.names is None:
            raise InputFileError(f"{p}: HDU 'object_data' is empty", value=p)
        cols = {n.lower(): n for n in cat.dtype.names}
        missing = [c for c in REQUIRED_COLUMNS if c not in cols]
        if "psf_box_size" not in cols and not {"psf_row_size", "psf_col_size"} <= set(cols):
            missing.append("psf_box_size (or psf_row_size and psf_col_size)")
        if missing:
            raise InputFileError(f"{p}: HDU 'object_data' lacks column(s) "
                                 f"{', '.join(missing)}", value=missing)
        n = len(cat)
        self._cat = cat
        self._col = cols
        self.ids = np.asarray(cat[cols["id"]]).astype(np.int64).reshape(n)
        self._image = _flat(self._hdul["image_cutouts"], p)
        self._weight = _flat(self._hdul["weight_cutouts"], p)
        self._psf = _flat(self._hdul["psf"], p)
        if self._weight.size != self._image.size:
            raise InputFileError(f"{p}: 'weight_cutouts' has {self._weight.size} pixels but "
                                 f"'image_cutouts' has {self._image.size}; they must match",
                                 value=(self._weight.size, self._image.size))
        self._seg = None
        if "seg_cutouts" in names:
            self._seg = _flat(self._hdul["seg_cutouts"], p)
            if self._seg.size != self._image.size:
                raise InputFileError(f"{p}: 'seg_cutouts' has {self._seg.size} pixels but "
                                     f"'image_cutouts' has {self._image.size}; they must "
                                     "match", value=(self._seg.size, self._image.size))
        self.nmax = max(1, self._vec("start_row").shape[1]) if n else 1

    # ------------------------------------------------------------------ columns
    def _has(self, name):
        return name in self._col

    def _vec(self, name):
        """A per-cutout column as (n, NMAX)."""
        a = np.asarray(self._cat[self._col[name]])
        return a.reshape(len(self._cat), -1)

    def _cell(self, name, iobj, icut):
        a = self._cat[self._col[name]][iobj]
        a = np.asarray(a).reshape(-1)
        return a[icut] if a.size > 1 else a[0]

    def ncutout(self, iobj: int) -> int:
        """Number of cutouts of object ``iobj`` (coadd included)."""
        return int(self._cat[self._col["ncutout"]][iobj])

    def _psf_shape(self, iobj, icut):
        if self._has("psf_row_size") and self._has("psf_col_size"):
            return (int(self._cell("psf_row_size", iobj, icut)),
                    int(self._cell("psf_col_size", iobj, icut)))
        b = int(self._cell("psf_box_size", iobj, icut))
        return b, b

    # ------------------------------------------------------------------ reading
    def _slice(self, arr, start, shape, what):
        npix = shape[0] * shape[1]
        if shape[0] <= 0 or shape[1] <= 0:
            raise ObjectProblem(f"{what} size {shape} is not positive")
        if start < 0 or start + npix > arr.size:
            raise ObjectProblem(f"{what} rows {start}:{start + npix} lie outside the "
                                f"{arr.size} pixels of its HDU")
        return np.asarray(arr[start:start + npix]).reshape(shape)

    def _observation(self, iobj, icut) -> Observation:
        ncut = self.ncutout(iobj)
        if ncut <= 0:
            raise ObjectProblem("has no cutouts (ncutout = 0)")
        if not 0 <= icut < min(ncut, self.nmax):
            raise ObjectProblem(f"has {ncut} cutout(s); cutout {icut} requested")
        box = int(self._cat[self._col["box_size"]][iobj])
        start = int(self._cell("start_row", iobj, icut))
        shape = (box, box)
        image = self._slice(self._image, start, shape, f"cutout {icut} in 'image_cutouts'")
        weight = self._slice(self._weight, start, shape, f"cutout {icut} in 'weight_cutouts'")
        seg_mask = None
        if self.mask_neighbours and self._seg is not None and self._has("number"):
            seg = self._slice(self._seg, start, shape, f"cutout {icut} in 'seg_cutouts'")
            number = int(self._cat[self._col["number"]][iobj])
            seg_mask = (seg != 0) & (seg != number)
        pstart = int(self._cell("psf_start_row", iobj, icut))
        if pstart < 0:
            raise ObjectProblem(f"cutout {icut} has no PSF (psf_start_row = {pstart})",
                                flag=F.NO_PSF)
        pshape = self._psf_shape(iobj, icut)
        psf = self._slice(self._psf, pstart, pshape, f"cutout {icut} PSF in 'psf'")
        jac = tuple(float(self._cell(c, iobj, icut)) for c in (
            "cutout_row", "cutout_col", "dvdrow", "dvdcol", "dudrow", "dudcol"))
        prow = (float(self._cell("psf_cutout_row", iobj, icut))
                if self._has("psf_cutout_row") else (pshape[0] - 1) / 2.0)
        pcol = (float(self._cell("psf_cutout_col", iobj, icut))
                if self._has("psf_cutout_col") else (pshape[1] - 1) / 2.0)
        meta = {"id": int(self.ids[iobj]), "index": int(iobj), "cutout": int(icut)}
        return checked_observation(image, weight, jac, psf, (prow, pcol) + jac[2:],
                                   seg_mask=seg_mask, meta=meta)

    def _read(self, index, cutout: int = 0) -> Observation:
        try:
            return self._observation(index, int(cutout))
        except ObjectProblem as exc:
            if cutout:
                exc.message = f"cutout {cutout}: {exc.message}"
            raise

    def get_observation(self, iobj: int, icutout: int = 0) -> Observation:
        """The observation (with PSF) of one cutout of one object.

        Raises
        ------
        InputFileError
            The object or cutout cannot be read; the message names file, object and problem.
        """
        rec = self.read(iobj, cutout=icutout)
        if rec.obs is None:
            raise InputFileError(rec.message, value=(iobj, icutout))
        return rec.obs

    def get_cutouts(self, iobj: int) -> list[Observation]:
        """Every cutout of object ``iobj`` (coadd first, then the epochs), as observations.

        Raises
        ------
        InputFileError
            A cutout cannot be read (names file, object, cutout and problem).
        """
        n = self.ncutout(iobj)
        return [self.get_observation(iobj, k) for k in range(min(n, self.nmax))]

    def extra_columns(self):
        """Scalar numeric ``object_data`` columns other than the MEDS structure (``id`` too)."""
        return scalar_columns(self._cat, _STRUCTURAL)

    def close(self) -> None:
        """Close the file."""
        hdul = getattr(self, "_hdul", None)
        if hdul is not None:
            self._image = self._weight = self._psf = self._seg = None
            hdul.close()
            self._hdul = None

    def __repr__(self):
        return f"MEDSFile({self.path!r}, n_objects={self.n_objects}, nmax={self.nmax})"
