"""Reading MEDS files (Multi-Epoch Data Structures, as written by DES and LSST prototypes).

What is required (HDU and column names as in the standard layout; case-insensitive):

``object_data`` (binary table, one row per object)
    ``id``, ``ncutout``, ``box_size``; per cutout (vector columns of length NMAX, or scalars
    when NMAX = 1): ``start_row``, ``cutout_row``, ``cutout_col``, ``dudrow``, ``dudcol``,
    ``dvdrow``, ``dvdcol``; for the PSF (unless a PSF file is given): ``psf_start_row`` and
    either ``psf_box_size`` (per object or per cutout) or ``psf_row_size`` and
    ``psf_col_size``.  Optional: ``psf_cutout_row``, ``psf_cutout_col`` (the PSF centre;
    default the PSF stamp centre), ``number`` (the value of the object in the seg maps;
    default the meds convention, row index + 1).  ``id`` must hold integers: a string
    column is refused (:func:`~pqrshear.data.sources.object_ids`), not carried.
``image_cutouts``, ``weight_cutouts`` (images, flattened)
    Cutout ``k`` of an object is ``box_size^2`` values from ``start_row[k]``, row-major; the
    two HDUs have the same length.
``psf`` (image, flattened; not needed when a PSF file is given)
    PSF ``k`` of an object: ``psf_row_size x psf_col_size`` values from ``psf_start_row[k]``.
    The PSFs are stored back to back, as the meds maker writes them, so the declared size of
    a PSF must fill the pixels up to the next PSF (or the end of the HDU): one that does not
    is flagged ``BAD_INPUT``, naming both sizes, rather than fitted.  When the PSFs start
    where their cutouts do (the layout of the images) gaps are allowed, and only a PSF
    running into the next one is flagged.  A ``psf`` HDU of two or more dimensions stores
    PSFs of the shape of its last two axes, which the declared size must equal.
``seg_cutouts`` (optional, same layout as the images)
    With ``mask_neighbours`` the weight is zeroed where the seg map is neither 0 nor the
    object's ``number``.

A MEDS file without a ``psf`` HDU is valid MEDS (the PSFs may come from elsewhere): give
``psf_file``, a FITS image used as the PSF of every object and cutout
(:func:`~pqrshear.data.psf_file.read_psf_file`: centred on its centre, with each cutout's
Jacobian derivatives).  It replaces the ``psf`` HDU when there is one too, and the PSF
columns are then not needed.  With no PSF anywhere, opening the file fails at once
(:class:`~pqrshear.errors.InputFileError` saying to give a PSF file) rather than flagging
every object ``NO_PSF``.

Before any pixel is read, the size each image HDU declares in its header (``NAXISn``, or
``ZNAXISn`` when tile-compressed) is compared with the pixels the object table addresses:
an HDU declaring more than twice as many plus :data:`UNUSED_PIXELS` is refused
(InputFileError naming file and HDU) instead of being read or decompressed.  A file cut
short is refused naming the HDU that runs past its end.

``image_info`` and ``metadata`` are not needed.  Cutout 0 is the coadd by convention; the
others are single epochs (:meth:`MEDSFile.get_cutouts`).  Positions are zero-based, and the
Jacobian of a cutout is ``Jacobian(row0=cutout_row, col0=cutout_col, dvdrow, dvdcol, dudrow,
dudcol)``; the PSF image uses the same derivatives about its own centre.

Epochs (:data:`EPOCH_MODES`, ``read(i, epochs=...)``, :meth:`MEDSFile.get_epochs`):
``"coadd"`` reads the one cutout ``cutout`` (0, the coadd, by default) as an
:class:`~pqrshear.observation.Observation`; ``"single"`` reads cutouts ``1 .. ncutout - 1``
and ``"all"`` every cutout, as an :class:`~pqrshear.observation.ObservationList` to be
fitted jointly; ``"auto"`` decides per object (:meth:`MEDSFile.object_epochs`): the
single epochs of an object that has them (``ncutout > 1``), the coadd of one that has only
that.  The record says which (:attr:`~pqrshear.data.sources.StampRecord.epochs`).
Each cutout is checked on its own, with its own Jacobian, PSF and
neighbour mask: one that cannot be read (all-zero weight, no PSF, a bad PSF size ...) is
left out, its flag in the record's ``epoch_flags`` and its problem in the message, and the
others are read.  An object with no cutout of the kind asked for (``"single"`` with
``ncutout <= 1``: only the coadd), or none readable, is flagged ``BAD_INPUT`` (or the OR of
its cutouts' flags) with a message saying so: it is never left out silently.  A cutout
beyond the NMAX the table stores (``ncutout > NMAX``) is such an unreadable cutout.
"""

from __future__ import annotations

import os

import numpy as np

from .. import flags as F
from ..errors import InputFileError, PqrshearValueError
from ..observation import Observation, ObservationList
from .psf_file import read_psf_file
from .sources import (
    EpochRead,
    ObjectProblem,
    StampSource,
    checked_observation,
    declared_shape,
    hdu_data,
    object_ids,
    read_epochs,
    scalar_columns,
)

__all__ = ["MEDSFile", "REQUIRED_HDUS", "REQUIRED_COLUMNS", "PSF_COLUMNS", "UNUSED_PIXELS",
           "EPOCH_MODES"]

#: which cutouts of an object are read: the one cutout (coadd), cutouts 1.. (single), all,
#: or per object single where it has them, else its coadd (auto)
EPOCH_MODES = ("coadd", "single", "all", "auto")

#: the HDUs a MEDS file needs ('psf' unless a PSF file is given)
REQUIRED_HDUS = ("object_data", "image_cutouts", "weight_cutouts", "psf")
REQUIRED_COLUMNS = ("id", "ncutout", "box_size", "start_row", "cutout_row", "cutout_col",
                    "dudrow", "dudcol", "dvdrow", "dvdcol", "psf_start_row")
#: the required columns that describe the 'psf' HDU (not needed with a PSF file)
PSF_COLUMNS = ("psf_start_row",)
#: pixels an image HDU may declare beyond twice what the object table addresses
UNUSED_PIXELS = 2**24
PER_CUTOUT = ("start_row", "cutout_row", "cutout_col", "dudrow", "dudcol", "dvdrow",
              "dvdcol", "psf_start_row", "psf_cutout_row", "psf_cutout_col")
#: object_data columns that are not carried into output catalogs
_STRUCTURAL = set(REQUIRED_COLUMNS) | set(PER_CUTOUT) | {
    "psf_box_size", "psf_row_size", "psf_col_size", "file_id", "orig_row", "orig_col",
    "orig_start_row", "orig_start_col"}


def _declared_pixels(hdu, name, path, need) -> int:
    """The pixels an image HDU declares, refused when far more than the table addresses."""
    if not hdu.is_image:
        raise InputFileError(f"{path}: HDU '{name}' must be an image, found a table",
                             value=path)
    shape = declared_shape(hdu)
    total = int(np.prod(shape, dtype=np.int64)) if shape else 0
    if total > 2 * need + UNUSED_PIXELS:
        raise InputFileError(f"{path}: HDU '{name}' declares {' x '.join(map(str, shape))} = "
                             f"{total} pixels in its header, but the object table addresses "
                             f"only {need}; refusing to read it (a damaged header, or an "
                             "object table of other cutouts)", value=(name, shape))
    return total


def _flat(hdu, name, path):
    data = hdu_data(hdu, path, name)
    if data is None:
        return np.zeros(0, dtype=np.float32)
    return data.reshape(-1)


def _extent(starts, npix, used) -> int:
    """The end of the pixels that the used cells ``starts[k] : starts[k] + npix[k]`` reach."""
    ok = used & (starts >= 0) & (npix > 0)
    return int((starts[ok] + npix[ok]).max()) if ok.any() else 0


class MEDSFile(StampSource):
    """A MEDS file opened for reading (see the module notes for what it must contain).

    Its Jacobians are in arcsec per pixel (the MEDS convention), so catalogs of it carry
    ``TUNIT = 'arcsec'`` on the centre and ``'arcsec2'`` on T.

    Parameters
    ----------
    path : path-like
    mask_neighbours : bool
        Zero the weight of pixels that the seg map gives to other objects.
    psf_file : path-like, optional
        A FITS image used as the PSF of every object and cutout, instead of the ``psf``
        HDU (which the file then need not have; module notes).

    Raises
    ------
    InputFileError
        Missing, unreadable or truncated file, a required HDU or column missing (the
        ``psf`` HDU without ``psf_file``), cutout HDUs of different lengths or declaring
        far more pixels than the table addresses, ids that are not integers, an unusable
        PSF file; the message names the file, HDU and column.

    Examples
    --------
    >>> with MEDSFile("tile.fits") as m:                           # doctest: +SKIP
    ...     obs = m.get_observation(17)          # the coadd cutout, with its PSF
    ...     epochs = m.get_cutouts(17)           # every cutout, coadd first
    ...     obs_list = m.get_epochs(17)          # the single epochs, to fit jointly
    ...     rec = m.read(17, epochs="single")    # the same, as a record: flags, message
    """

    sky_unit = "arcsec"

    kind = "meds"

    def __init__(self, path, mask_neighbours: bool = True, psf_file=None):
        self.path = os.path.abspath(os.fspath(path))
        self.mask_neighbours = bool(mask_neighbours)
        self.psf_file = None if psf_file is None else os.path.abspath(os.fspath(psf_file))
        self._open_fits(str.lower)

    def _open(self, names):
        p = self.path
        for hdu in REQUIRED_HDUS:
            if hdu not in names and not (hdu == "psf" and self.psf_file is not None):
                hint = ("; a MEDS file may leave the PSFs out: then give a PSF image for "
                        "every object (pqrshear measure --psf FILE, "
                        "input.psf_file, or psf_file=FILE)") if hdu == "psf" else ""
                raise InputFileError(f"{p}: MEDS file has no '{hdu}' HDU (found: "
                                     f"{', '.join(sorted(names))}){hint}{self._tail_note}",
                                     value=hdu)
        self._read_table()
        used, starts = self._used_cells(), self._vec_int("start_row")
        box = self._box_sizes()
        need = _extent(starts, np.broadcast_to(box[:, None] ** 2, starts.shape), used)
        sizes = {name: _declared_pixels(self._hdul[name], name, p, need)
                 for name in ("image_cutouts", "weight_cutouts", "seg_cutouts")
                 if name in names}
        for name in ("weight_cutouts", "seg_cutouts"):
            if name in sizes and sizes[name] != sizes["image_cutouts"]:
                raise InputFileError(f"{p}: '{name}' has {sizes[name]} pixels but "
                                     f"'image_cutouts' has {sizes['image_cutouts']}; they "
                                     "must match", value=(sizes[name], sizes["image_cutouts"]))
        self._psf = self._psf_image = None
        if self.psf_file is not None:
            self._psf_image, _ = read_psf_file(self.psf_file)
        else:
            self._open_psf_hdu(used, starts)
        self._image = _flat(self._hdul["image_cutouts"], "image_cutouts", p)
        self._weight = _flat(self._hdul["weight_cutouts"], "weight_cutouts", p)
        self._seg = (_flat(self._hdul["seg_cutouts"], "seg_cutouts", p)
                     if "seg_cutouts" in names else None)

    def _read_table(self):
        p = self.path
        od = self._hdul["object_data"]
        if od.is_image:
            raise InputFileError(f"{p}: HDU 'object_data' must be a binary table", value=p)
        data = hdu_data(od, p, "object_data")
        cat = np.asarray(data) if data is not None else None
        if cat is None or cat.dtype.names is None:
            raise InputFileError(f"{p}: HDU 'object_data' is empty", value=p)
        cols = {n.lower(): n for n in cat.dtype.names}
        with_hdu = self.psf_file is None
        missing = [c for c in REQUIRED_COLUMNS
                   if c not in cols and (with_hdu or c not in PSF_COLUMNS)]
        if with_hdu and "psf_box_size" not in cols and not {
                "psf_row_size", "psf_col_size"} <= set(cols):
            missing.append("psf_box_size (or psf_row_size and psf_col_size)")
        if missing:
            raise InputFileError(f"{p}: HDU 'object_data' lacks column(s) "
                                 f"{', '.join(missing)}", value=missing)
        self._cat = cat
        self._col = cols
        self.ids = object_ids(cat, cols["id"], p, "object_data")
        self.nmax = max(1, self._vec("start_row").shape[1]) if len(cat) else 1

    def _open_psf_hdu(self, used, starts):
        """Check the 'psf' HDU's declared size, read it, and note where each PSF starts."""
        p = self.path
        hdu = self._hdul["psf"]
        pstarts = self._vec_int("psf_start_row")
        rows, cols = self._psf_sizes()
        need = _extent(pstarts, rows * cols, used)
        _declared_pixels(hdu, "psf", p, need)
        shape = declared_shape(hdu)
        self._psf_stored_shape = tuple(shape[-2:]) if len(shape) >= 2 else None
        ok = used & (pstarts >= 0)
        self._psf_starts = np.unique(pstarts[ok])
        # PSFs laid out like the cutouts (starting where they do) may leave gaps
        self._psf_packed = not np.array_equal(pstarts[ok], starts[ok])
        self._psf = _flat(hdu, "psf", p)

    # ------------------------------------------------------------------ columns
    def _has(self, name):
        return name in self._col

    def _vec(self, name):
        """A per-cutout column as (n, NMAX)."""
        a = np.asarray(self._cat[self._col[name]])
        return a.reshape(len(a), int(np.prod(a.shape[1:], dtype=np.int64)))

    def _cell(self, name, iobj, icut):
        a = self._cat[self._col[name]][iobj]
        a = np.asarray(a).reshape(-1)
        return a[icut] if a.size > 1 else a[0]

    def _vec_int(self, name):
        """A per-cutout column as int64 (n, NMAX); values that are no integer become -1."""
        a = self._vec(name)
        with np.errstate(invalid="ignore"):
            out = np.where(np.isfinite(a), a, -1).astype(np.int64) if a.dtype.kind == "f" \
                else a.astype(np.int64)
        return out

    def _per_object_int(self, name):
        a = self._vec(name)[:, 0]
        with np.errstate(invalid="ignore"):
            return np.where(np.isfinite(a), a, 0).astype(np.int64) if a.dtype.kind == "f" \
                else a.astype(np.int64)

    def _box_sizes(self):
        return np.clip(self._per_object_int("box_size"), 0, None)

    def _used_cells(self):
        """(n, NMAX) bool: the cutouts the objects have (``k < ncutout``)."""
        ncut = self._per_object_int("ncutout")
        return np.arange(self.nmax)[None, :] < ncut[:, None]

    def _psf_sizes(self):
        """Declared PSF rows and columns per cell, as (n, NMAX) int64 (negative: 0)."""
        if self._has("psf_row_size") and self._has("psf_col_size"):
            names = ("psf_row_size", "psf_col_size")
        else:
            names = ("psf_box_size", "psf_box_size")
        out = []
        for name in names:
            a = self._vec_int(name)
            if a.shape[1] != self.nmax:
                a = np.broadcast_to(a[:, :1], (len(self._cat), self.nmax))
            out.append(np.clip(a, 0, None))
        return out[0], out[1]

    def ncutout(self, iobj: int) -> int:
        """Number of cutouts of object ``iobj`` (coadd included)."""
        return int(self._cat[self._col["ncutout"]][iobj])

    def ncutouts(self) -> np.ndarray:
        """``ncutout`` of every object, as int64 (a non-finite value: 0)."""
        return self._per_object_int("ncutout")

    def epoch_cutouts(self, iobj: int, epochs: str = "single") -> tuple[int, ...]:
        """The cutouts of object ``iobj`` that ``epochs`` reads (:data:`EPOCH_MODES`).

        ``"single"``: ``1 .. ncutout - 1``; ``"all"``: ``0 .. ncutout - 1``; ``"coadd"``:
        ``(0,)``; ``"auto"``: those of :meth:`object_epochs`.  Empty when the object has
        none of that kind.
        """
        epochs = self.object_epochs(iobj, epochs)
        if epochs == "coadd":
            return (0,)
        ncut = int(self.ncutouts()[iobj])
        return tuple(range(1 if epochs == "single" else 0, max(ncut, 0)))

    def object_epochs(self, iobj: int, epochs: str = "auto") -> str:
        """What ``epochs`` reads of object ``iobj``: ``"auto"`` is ``"single"`` for an
        object with single-epoch cutouts (``ncutout > 1``), else ``"coadd"``; the other
        modes are themselves."""
        _check_epochs(epochs)
        if epochs != "auto":
            return epochs
        return "single" if int(self.ncutouts()[iobj]) > 1 else "coadd"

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
        if self.mask_neighbours and self._seg is not None:
            seg = self._slice(self._seg, start, shape, f"cutout {icut} in 'seg_cutouts'")
            number = self._number(iobj)
            seg_mask = (seg != 0) & (seg != number)
        jac = tuple(float(self._cell(c, iobj, icut)) for c in (
            "cutout_row", "cutout_col", "dvdrow", "dvdcol", "dudrow", "dudcol"))
        psf, pcen = self._psf_of(iobj, icut)
        meta = {"id": int(self.ids[iobj]), "index": int(iobj), "cutout": int(icut)}
        return checked_observation(image, weight, jac, psf, pcen + jac[2:],
                                   seg_mask=seg_mask, meta=meta)

    def _number(self, iobj) -> int:
        """The object's value in the seg maps: ``number``, else the row index + 1 (meds)."""
        if self._has("number"):
            return int(self._cat[self._col["number"]][iobj])
        return int(iobj) + 1

    def _psf_of(self, iobj, icut):
        """The PSF image of a cutout and its centre ``(row, col)``."""
        if self._psf_image is not None:
            pshape = self._psf_image.shape
            return self._psf_image, ((pshape[0] - 1) / 2.0, (pshape[1] - 1) / 2.0)
        pstart = int(self._cell("psf_start_row", iobj, icut))
        if pstart < 0:
            raise ObjectProblem(f"cutout {icut} has no PSF (psf_start_row = {pstart})",
                                flag=F.NO_PSF)
        pshape = self._psf_shape(iobj, icut)
        psf = self._slice(self._psf, pstart, pshape, f"cutout {icut} PSF in 'psf'")
        self._check_psf_size(icut, pstart, pshape)
        prow = (float(self._cell("psf_cutout_row", iobj, icut))
                if self._has("psf_cutout_row") else (pshape[0] - 1) / 2.0)
        pcol = (float(self._cell("psf_cutout_col", iobj, icut))
                if self._has("psf_cutout_col") else (pshape[1] - 1) / 2.0)
        return psf, (prow, pcol)

    def _declared(self, pshape) -> str:
        how = ("psf_row_size x psf_col_size" if self._has("psf_row_size")
               and self._has("psf_col_size") else "psf_box_size")
        return f"declared PSF size {pshape[0]} x {pshape[1]} ({how})"

    def _check_psf_size(self, icut, pstart, pshape) -> None:
        """Flag a PSF whose declared size is not that of the pixels stored for it."""
        stored = self._psf_stored_shape
        if stored is not None:
            if tuple(pshape) != stored:
                raise ObjectProblem(f"cutout {icut}: {self._declared(pshape)}, but the 'psf' "
                                    f"HDU stores PSFs of {stored[0]} x {stored[1]}")
            return
        i = int(np.searchsorted(self._psf_starts, pstart, side="right"))
        nxt = int(self._psf_starts[i]) if i < self._psf_starts.size else None
        span = (nxt if nxt is not None else self._psf.size) - pstart
        npix = pshape[0] * pshape[1]
        # a span of whole PSFs is the space of PSFs left out (psf_start_row < 0): allowed
        gap_of_whole_psfs = span % npix == 0
        if npix > span or (npix < span and self._psf_packed and not gap_of_whole_psfs):
            where = (f"the next PSF at row {nxt}" if nxt is not None
                     else "the end of the 'psf' HDU")
            raise ObjectProblem(f"cutout {icut}: {self._declared(pshape)} = {npix} pixels, "
                                f"but {span} pixels are stored from psf_start_row {pstart} "
                                f"to {where}")

    def read(self, index: int, cutout: int = 0, epochs: str = "coadd"):
        """The record of object ``index``; never raises for a problem of that object.

        Parameters
        ----------
        index : int
        cutout : int
            The cutout read with ``epochs="coadd"`` (0: the coadd).
        epochs : {"coadd", "single", "all", "auto"}
            One cutout (an Observation), or the single epochs / every cutout (an
            ObservationList); ``"auto"``: per object (module notes).

        Returns
        -------
        StampRecord
            Its ``epochs`` says what was read (``"auto"`` resolved for this object).

        Raises
        ------
        PqrshearValueError
            An unknown ``epochs``, a ``cutout`` other than 0 with epochs, or an index
            outside the file.
        """
        _check_epochs(epochs)
        if epochs != "coadd" and int(cutout) != 0:
            raise PqrshearValueError(f"cutout {cutout} selects one cutout (epochs='coadd'); "
                                     f"epochs={epochs!r} reads "
                                     f"{'cutouts 1..' if epochs == 'single' else 'every '}"
                                     "cutout", value=cutout)
        if epochs == "auto" and 0 <= int(index) < self.n_objects:
            epochs = self.object_epochs(int(index), epochs)
        return super().read(index, cutout=int(cutout), epochs=epochs)

    def _read(self, index, cutout: int = 0, epochs: str = "coadd"):
        if epochs != "coadd":
            return self._read_epochs(index, epochs)
        try:
            return self._observation(index, int(cutout))
        except ObjectProblem as exc:
            if cutout:
                exc.message = f"cutout {cutout}: {exc.message}"
            raise

    def _read_epochs(self, iobj, epochs) -> EpochRead:
        """The cutouts ``epochs`` asks for, each checked on its own (module notes)."""
        cutouts = self.epoch_cutouts(iobj, epochs)
        ncut = self.ncutout(iobj)
        if not cutouts:
            if epochs == "single":
                what = "only the coadd" if ncut == 1 else "no cutouts"
                raise ObjectProblem(f"has no single-epoch cutout (ncutout = {ncut}: {what}); "
                                    "epochs 'single' fits cutouts 1..ncutout-1 (measure it "
                                    "with --epochs coadd or all)", cutouts=())
            raise ObjectProblem(f"has no cutouts (ncutout = {ncut})", cutouts=())

        def one(k):
            if k >= self.nmax:
                raise ObjectProblem(f"ncutout = {ncut}, but the table stores at most "
                                    f"{self.nmax} cutouts per object (NMAX)")
            return self._observation(iobj, k)

        meta = {"id": int(self.ids[iobj]), "index": int(iobj)}
        return read_epochs(one, cutouts, meta,
                           "single-epoch cutouts" if epochs == "single" else "cutouts")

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

    def get_epochs(self, iobj: int, epochs: str = "single") -> ObservationList:
        """The cutouts of object ``iobj`` that ``epochs`` reads, as an ObservationList.

        Cutouts that cannot be read are left out (as in ``read(iobj, epochs=epochs)``).

        Parameters
        ----------
        iobj : int
        epochs : {"single", "all", "coadd"}

        Raises
        ------
        InputFileError
            No cutout can be read (names file, object, cutouts and problems).
        """
        rec = self.read(iobj, epochs=epochs)
        if rec.obs is None:
            raise InputFileError(rec.message, value=(iobj, epochs))
        if isinstance(rec.obs, Observation):
            return ObservationList([rec.obs], meta=rec.obs.meta)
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
            self._image = self._weight = self._psf = self._seg = self._psf_image = None
            hdul.close()
            self._hdul = None

    def __repr__(self):
        psf = f", psf_file={self.psf_file!r}" if self.psf_file else ""
        return f"MEDSFile({self.path!r}, n_objects={self.n_objects}, nmax={self.nmax}{psf})"


def _check_epochs(epochs) -> None:
    if epochs not in EPOCH_MODES:
        raise PqrshearValueError(f"epochs must be one of {', '.join(EPOCH_MODES)}; got "
                                 f"{epochs!r}", value=epochs)
