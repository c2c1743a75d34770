"""The pqrshear stamp format: image, weight and PSF cubes plus a table, in one FITS file.

Any pipeline can write it (``docs/stamp_format.md`` is the reference)::

    HDU 0  primary   header PQRSTAMP = 1 (format version; optional for readers)
    IMAGE            image, (n, nrow, ncol): the stamps (a 2-D image: one stamp)
    WEIGHT           image, same shape: inverse variance, >= 0 (0 masks a pixel)
    PSF              image, (n, prow, pcol) one PSF per object, or (prow, pcol) or
                     (1, prow, pcol): one PSF for all
    OBJECTS          binary table, n rows: id, row0, col0, dvdrow, dvdcol, dudrow, dudcol;
                     optional psf_row0, psf_col0 (default the PSF stamp centre) and
                     psf_dvdrow, psf_dvdcol, psf_dudrow, psf_dudcol (default the stamp's);
                     further scalar numeric columns are carried into the catalogs

Several exposures per object (version 2, ``PQRSTAMP = 2``): an ``EPOCHS`` table, one row
per stamp of the cubes, says which object each stamp shows (``object``, the 0-based row of
``OBJECTS``) and holds the stamp's Jacobian and PSF columns (the names above); ``OBJECTS``
then needs only ``id`` (and carries the rest).  An object's stamps are fitted jointly, in
the order of their ``EPOCHS`` rows; each is checked on its own, and one that cannot be read
is left out with its flag (:func:`~pqrshear.data.sources.read_epochs`), as for MEDS
epochs.  Version 1 files (no ``EPOCHS``) read as before.

:func:`write_stamps` writes it (float64, atomically; version 2 when an object is an
:class:`~pqrshear.observation.ObservationList`), :class:`StampFile` reads both versions.

The reader checks the shapes the headers declare before it reads any pixel: the cubes must
agree with each other and with the number of ``OBJECTS`` (version 2: ``EPOCHS``) rows, an
``EPOCHS`` row must name an existing object, and no stamp or PSF may be
larger than :data:`~pqrshear.data.sources.MAX_IMAGE_SIDE` pixels a side (a header declaring
more is refused, not read or decompressed).  A file cut short is refused naming the HDU
that runs past its end; ``id`` must hold integers (a string column is refused).
"""

from __future__ import annotations

import io
import os

import numpy as np

from ..errors import InputFileError, ObservationError, OutputFileError
from ..io import atomic_write_bytes
from ..observation import Observation, ObservationList
from .sources import (
    MAX_IMAGE_SIDE,
    ObjectProblem,
    StampSource,
    checked_observation,
    declared_shape,
    hdu_data,
    object_ids,
    read_epochs,
    scalar_columns,
)

__all__ = ["StampFile", "write_stamps", "FORMAT_VERSION", "EPOCHS_VERSION", "VERSIONS",
           "JACOBIAN_COLUMNS"]

#: the version of files with one stamp per object (written whenever that is all there is)
FORMAT_VERSION = 1
#: the version of files with an ``EPOCHS`` table (several stamps per object)
EPOCHS_VERSION = 2
VERSIONS = (FORMAT_VERSION, EPOCHS_VERSION)
JACOBIAN_COLUMNS = ("row0", "col0", "dvdrow", "dvdcol", "dudrow", "dudcol")
PSF_COLUMNS = ("psf_row0", "psf_col0", "psf_dvdrow", "psf_dvdcol", "psf_dudrow",
               "psf_dudcol")
_STRUCTURAL = {"id", *JACOBIAN_COLUMNS, *PSF_COLUMNS}


class StampFile(StampSource):
    """A stamp file opened for reading (layout in the module notes).

    Parameters
    ----------
    path : path-like

    Raises
    ------
    InputFileError
        Missing, unreadable or truncated file, a missing HDU or column, cubes of different
        shapes or of stamps larger than ``MAX_IMAGE_SIDE``, a table whose length is not the
        number of stamps, ids that are not integers, an ``EPOCHS`` row naming no object,
        or an unknown format version (or one that does not match the HDUs).

    Attributes
    ----------
    version : int
        1, or 2 (an ``EPOCHS`` table: several stamps per object).
    has_epochs : bool
        Version 2: :meth:`read` gives an ObservationList of the object's stamps.
    """

    kind = "stamps"

    def __init__(self, path):
        self.path = os.path.abspath(os.fspath(path))
        self._open_fits(str.upper)

    def _cube_shape(self, name, names):
        """The (n, nrow, ncol) shape HDU ``name`` declares in its header (no data read)."""
        p = self.path
        if name not in names:
            raise InputFileError(f"{p}: stamp file has no '{name}' HDU (found: "
                                 f"{', '.join(sorted(names))}){self._tail_note}", value=name)
        hdu = self._hdul[name]
        shape = declared_shape(hdu) if hdu.is_image else ()
        if not shape or 0 in shape:
            raise InputFileError(f"{p}: HDU '{name}' must be a non-empty image", value=name)
        if len(shape) == 2:
            shape = (1,) + shape
        if len(shape) != 3:
            raise InputFileError(f"{p}: HDU '{name}' must be 2-D or 3-D (n, nrow, ncol), "
                                 f"got shape {shape}", value=shape)
        if max(shape[1:]) > MAX_IMAGE_SIDE:
            raise InputFileError(f"{p}: HDU '{name}' declares images of {shape[1]} x "
                                 f"{shape[2]} pixels in its header; stamps and PSFs may have "
                                 f"at most {MAX_IMAGE_SIDE} pixels a side (a damaged "
                                 "header?)", value=shape)
        return shape

    def _cube(self, name, shape):
        data = hdu_data(self._hdul[name], self.path, name)
        return data.reshape(shape)

    def _open(self, names):
        p = self.path
        has_epochs = "EPOCHS" in names
        version = self._hdul[0].header.get(
            "PQRSTAMP", EPOCHS_VERSION if has_epochs else FORMAT_VERSION)
        if version not in VERSIONS:
            raise InputFileError(f"{p}: stamp format version PQRSTAMP = {version!r}; this "
                                 f"pqrshear reads versions {FORMAT_VERSION} and "
                                 f"{EPOCHS_VERSION}", value=version)
        if has_epochs != (version == EPOCHS_VERSION):
            raise InputFileError(
                f"{p}: stamp format version PQRSTAMP = {version}, but the file "
                + ("has an 'EPOCHS' HDU, which is version 2: set PQRSTAMP = 2"
                   if has_epochs else "has no 'EPOCHS' HDU, which version 2 needs"),
                value=version)
        self.version, self.has_epochs = int(version), has_epochs
        unit = self._hdul[0].header.get("SKYUNIT")
        self.sky_unit = str(unit).strip() if unit else None
        shapes = {name: self._cube_shape(name, names) for name in ("IMAGE", "WEIGHT", "PSF")}
        n = shapes["IMAGE"][0]
        if shapes["WEIGHT"] != shapes["IMAGE"]:
            raise InputFileError(f"{p}: HDU 'WEIGHT' has shape {shapes['WEIGHT']} but "
                                 f"'IMAGE' has {shapes['IMAGE']}; they must match",
                                 value=(shapes["WEIGHT"], shapes["IMAGE"]))
        if shapes["PSF"][0] not in (1, n):
            raise InputFileError(f"{p}: HDU 'PSF' holds {shapes['PSF'][0]} PSF images for "
                                 f"{n} stamps; give one per stamp or one for all",
                                 value=shapes["PSF"])
        if has_epochs:
            self._table, self._col = self._table_of("OBJECTS", names, ("id",))
            self._stamps, self._scol = self._table_of("EPOCHS", names,
                                                      ("object",) + JACOBIAN_COLUMNS, n)
            self._epochs_of = self._object_stamps(len(self._table))
        else:
            self._table, self._col = self._table_of("OBJECTS", names,
                                                    ("id",) + JACOBIAN_COLUMNS, n)
            self._stamps, self._scol = self._table, self._col
        self.ids = object_ids(self._table, self._col["id"], p, "OBJECTS")
        self._image = self._cube("IMAGE", shapes["IMAGE"])
        self._weight = self._cube("WEIGHT", shapes["WEIGHT"])
        self._psf = self._cube("PSF", shapes["PSF"])
        self.shared_psf = self._psf.shape[0] == 1 and n != 1

    def _table_of(self, name, names, required, n_stamps=None):
        """A binary table HDU and its columns (lower case), checked; ``n_stamps``: its length."""
        p = self.path
        if name not in names:
            raise InputFileError(f"{p}: stamp file has no '{name}' HDU (found: "
                                 f"{', '.join(sorted(names))}){self._tail_note}", value=name)
        hdu = self._hdul[name]
        data = None if hdu.is_image else hdu_data(hdu, p, name)
        if data is None or np.asarray(data).dtype.names is None:
            raise InputFileError(f"{p}: HDU '{name}' must be a non-empty binary table",
                                 value=name)
        table = np.asarray(data)
        cols = {c.lower(): c for c in table.dtype.names}
        missing = [c for c in required if c not in cols]
        if missing:
            raise InputFileError(f"{p}: HDU '{name}' lacks column(s) {', '.join(missing)}",
                                 value=missing)
        if n_stamps is not None and len(table) != n_stamps:
            raise InputFileError(f"{p}: HDU '{name}' has {len(table)} rows for {n_stamps} "
                                 "stamps in 'IMAGE'", value=(len(table), n_stamps))
        return table, cols

    def _object_stamps(self, n_objects) -> list[np.ndarray]:
        """Per object, its rows of ``EPOCHS`` (= stamps of the cubes), in file order."""
        p = self.path
        values = np.asarray(self._stamps[self._scol["object"]])
        where = f"{p}: HDU 'EPOCHS' column 'object'"
        if values.dtype.kind not in "iuf":
            raise InputFileError(f"{where} has type {values.dtype}; it holds the 0-based row "
                                 "of 'OBJECTS' that each stamp shows", value="object")
        with np.errstate(invalid="ignore"):
            bad = ~np.isfinite(values) | (values != np.round(values)) | (values < 0) \
                | (values >= n_objects)
        if bad.any():
            i = int(np.argmax(bad))
            raise InputFileError(f"{where}: row {i} names object {values[i].item()!r}; "
                                 f"'OBJECTS' has rows 0..{n_objects - 1}", value="object")
        obj = values.astype(np.int64)
        order = np.argsort(obj, kind="stable")
        bounds = np.searchsorted(obj[order], np.arange(n_objects + 1))
        return [order[bounds[i]:bounds[i + 1]] for i in range(n_objects)]

    def ncutouts(self) -> np.ndarray:
        """The number of stamps of every object (1 each in a version 1 file)."""
        if not self.has_epochs:
            return np.ones(self.n_objects, dtype=np.int64)
        return np.array([rows.size for rows in self._epochs_of], dtype=np.int64)

    @property
    def stamp_shape(self) -> tuple[int, int]:
        return tuple(self._image.shape[1:])

    def _value(self, name, stamp, default):
        col = self._scol.get(name)
        return float(self._stamps[col][stamp]) if col is not None else float(default)

    def _stamp(self, stamp, meta) -> Observation:
        """Stamp ``stamp`` of the cubes with its Jacobian and PSF (row of its table)."""
        jac = tuple(self._value(c, stamp, np.nan) for c in JACOBIAN_COLUMNS)
        psf = self._psf[0 if self._psf.shape[0] == 1 else stamp]
        prow, pcol = (psf.shape[0] - 1) / 2.0, (psf.shape[1] - 1) / 2.0
        pjac = (self._value("psf_row0", stamp, prow), self._value("psf_col0", stamp, pcol)) \
            + tuple(self._value("psf_" + c, stamp, jac[2 + k])
                    for k, c in enumerate(JACOBIAN_COLUMNS[2:]))
        return checked_observation(self._image[stamp], self._weight[stamp], jac, psf, pjac,
                                   meta=meta)

    def _read(self, index):
        meta = {"id": int(self.ids[index]), "index": int(index)}
        if not self.has_epochs:
            return self._stamp(index, meta)
        rows = self._epochs_of[index]
        if rows.size == 0:
            raise ObjectProblem("has no stamps (no row of 'EPOCHS' names it)", cutouts=())

        def one(k):
            return self._stamp(int(rows[k]), dict(meta, cutout=k, stamp=int(rows[k])))

        return read_epochs(one, range(rows.size), meta, "epochs",
                           label=lambda k: f"epoch {k} (EPOCHS row {int(rows[k])})",
                           name="epoch")

    def get_epochs(self, index: int) -> ObservationList:
        """The stamps of object ``index`` as an ObservationList (one, in a version 1 file).

        Raises
        ------
        InputFileError
            No stamp of the object can be read (names file, object and problem).
        """
        rec = self.read(index)
        if rec.obs is None:
            raise InputFileError(rec.message, value=index)
        if isinstance(rec.obs, Observation):
            return ObservationList([rec.obs], meta=rec.obs.meta)
        return rec.obs

    def get_observation(self, index: int) -> Observation:
        """The observation of stamp ``index``; InputFileError naming the object if it is bad.

        Raises
        ------
        InputFileError
            The object cannot be read, or (version 2) has several stamps: use
            :meth:`get_epochs`.
        """
        rec = self.read(index)
        if rec.obs is None:
            raise InputFileError(rec.message, value=index)
        if isinstance(rec.obs, ObservationList):
            if len(rec.obs) != 1:
                raise InputFileError(f"{self._where(index)} has {len(rec.obs)} stamps "
                                     "(EPOCHS); get_epochs gives them all", value=index)
            return rec.obs[0]
        return rec.obs

    def extra_columns(self):
        """Scalar numeric ``OBJECTS`` columns other than the id and Jacobians."""
        return scalar_columns(self._table, _STRUCTURAL)

    def close(self) -> None:
        """Close the file."""
        hdul = getattr(self, "_hdul", None)
        if hdul is not None:
            self._image = self._weight = self._psf = self._stamps = self._table = None
            hdul.close()
            self._hdul = None

    def __repr__(self):
        ver = f", version={self.version}" if getattr(self, "version", 1) != 1 else ""
        return f"StampFile({self.path!r}, n_objects={self.n_objects}{ver})"


def _jac_row(jac):
    return [jac.row0, jac.col0, jac.dvdrow, jac.dvdcol, jac.dudrow, jac.dudcol]


def write_stamps(path, observations, ids=None, columns=None, shared_psf: bool | None = None,
                 overwrite: bool = False) -> None:
    """Write observations (each with its PSF) in the stamp format, atomically, as float64.

    Parameters
    ----------
    path : path-like
    observations : sequence of Observation or ObservationList
        One entry per object: its stamp, or its exposures (an
        :class:`~pqrshear.observation.ObservationList`, written as version 2 with an
        ``EPOCHS`` table; a bare Observation is then an object of one exposure).  Every
        stamp has a PSF observation; stamps of one shape, PSFs of one shape.
    ids : array_like of int, optional
        Object ids (default ``0 .. n-1``, or the entries' ``meta["id"]`` when every one
        has one).
    columns : dict of str to array_like, optional
        Further per-object scalar columns for the ``OBJECTS`` table.
    shared_psf : bool, optional
        Store one PSF for all; default: when every PSF image and PSF Jacobian are equal.
    overwrite : bool
        Replace an existing file.

    Raises
    ------
    ObservationError
        No observations, a stamp without PSF, stamps (PSFs) of different shapes, or an
        ObservationList of several bands (the format holds one band).
    OutputFileError
        ``path`` exists and ``overwrite`` is False.
    """
    from astropy.io import fits

    entries = list(observations)
    obs, owner, epochs = _exposures(entries)
    path = os.fspath(path)
    if os.path.exists(path) and not overwrite:
        raise OutputFileError(f"{path} exists; pass overwrite=True to replace it", value=path)
    n = len(entries)
    ids = _object_ids(entries, ids)
    if shared_psf is None:
        p0 = obs[0].psf
        shared_psf = all(np.array_equal(o.psf.image, p0.image)
                         and o.psf.jacobian == p0.jacobian for o in obs)
    psf_list = [obs[0].psf] if shared_psf else [o.psf for o in obs]
    jac = np.array([_jac_row(o.jacobian) for o in obs])
    pjac = np.array([_jac_row((psf_list[0] if shared_psf else o.psf).jacobian) for o in obs])
    stamps = {"object": np.asarray(owner, dtype=np.int64)} if epochs else {"id": ids}
    for k, name in enumerate(JACOBIAN_COLUMNS):
        stamps[name] = jac[:, k]
    for k, name in enumerate(PSF_COLUMNS):
        stamps[name] = pjac[:, k]
    table = {"id": ids} if epochs else stamps
    for name, values in (columns or {}).items():
        if name.lower() in _STRUCTURAL:
            raise ObservationError(f"column {name!r} is reserved by the stamp format", name)
        table[name] = np.asarray(values).reshape(n)
    primary = fits.PrimaryHDU()
    primary.header["PQRSTAMP"] = (EPOCHS_VERSION if epochs else FORMAT_VERSION,
                                  "pqrshear stamp format version")
    hdus = fits.HDUList([
        primary,
        fits.ImageHDU(np.stack([o.image for o in obs]), name="IMAGE"),
        fits.ImageHDU(np.stack([o.weight for o in obs]), name="WEIGHT"),
        fits.ImageHDU(np.stack([p.image for p in psf_list]), name="PSF"),
        fits.BinTableHDU(_records(table), name="OBJECTS"),
    ])
    if epochs:
        hdus.append(fits.BinTableHDU(_records(stamps), name="EPOCHS"))
    buf = io.BytesIO()
    hdus.writeto(buf, output_verify="exception")
    atomic_write_bytes(path, buf.getvalue())


def _exposures(entries) -> tuple[list, list, bool]:
    """``(observations, owner, epochs)``: every exposure of ``entries`` in order, the
    entry each belongs to, and whether any entry is an ObservationList; refuses several
    bands, a stamp without PSF and stamps (PSFs) of different shapes."""
    if not entries:
        raise ObservationError("write_stamps needs at least one observation", value=0)
    epochs = any(isinstance(e, ObservationList) for e in entries)
    for i, e in enumerate(entries):
        if isinstance(e, ObservationList) and e.n_bands > 1:
            raise ObservationError(f"object {i} has exposures in {e.n_bands} bands "
                                   f"{e.band_names}; the stamp format holds one band (write "
                                   "one file per band)", value=e.band_names)
    obs, owner = [], []
    for i, e in enumerate(entries):
        group = list(e) if isinstance(e, ObservationList) else [e]
        obs += group
        owner += [i] * len(group)
    for k, o in enumerate(obs):
        what = f"observation {k}" if not epochs else \
            f"object {owner[k]}, exposure {k - owner.index(owner[k])}"
        if not isinstance(o, Observation) or not o.has_psf:
            raise ObservationError(f"{what} is not an Observation with a PSF", k)
        if o.shape != obs[0].shape or o.psf.shape != obs[0].psf.shape:
            raise ObservationError(f"{what}: stamp {o.shape} / PSF {o.psf.shape} "
                                   f"differ from the first ({obs[0].shape} / "
                                   f"{obs[0].psf.shape}); pad with zero weight", k)
    return obs, owner, epochs


def _object_ids(entries, ids) -> np.ndarray:
    """The objects' ids: ``ids``, else every entry's ``meta["id"]``, else ``0 .. n-1``."""
    n = len(entries)
    if ids is None:
        metas = [e.meta.get("id") for e in entries]
        ids = metas if all(m is not None for m in metas) else np.arange(n)
    ids = np.asarray(ids, dtype=np.int64).reshape(-1)
    if ids.size != n:
        raise ObservationError(f"ids has {ids.size} entries for {n} observations", ids.size)
    return ids


def _records(table: dict) -> np.ndarray:
    rec = np.zeros(len(next(iter(table.values()))),
                   dtype=[(k, np.asarray(v).dtype) for k, v in table.items()])
    for k, v in table.items():
        rec[k] = v
    return rec
