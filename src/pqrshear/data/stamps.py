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

:func:`write_stamps` writes it (float64, atomically), :class:`StampFile` reads it.

The reader checks the shapes the headers declare before it reads any pixel: the cubes must
agree with each other and with the number of ``OBJECTS`` rows, and no stamp or PSF may be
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
from ..observation import Observation
from .sources import (
    MAX_IMAGE_SIDE,
    StampSource,
    checked_observation,
    declared_shape,
    hdu_data,
    object_ids,
    scalar_columns,
)

__all__ = ["StampFile", "write_stamps", "FORMAT_VERSION", "JACOBIAN_COLUMNS"]

FORMAT_VERSION = 1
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
        number of stamps, ids that are not integers, or an unknown format version.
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
        version = self._hdul[0].header.get("PQRSTAMP", FORMAT_VERSION)
        if version != FORMAT_VERSION:
            raise InputFileError(f"{p}: stamp format version PQRSTAMP = {version!r}; this "
                                 f"pqrshear reads version {FORMAT_VERSION}", value=version)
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
        self._read_table(names, n)
        self._image = self._cube("IMAGE", shapes["IMAGE"])
        self._weight = self._cube("WEIGHT", shapes["WEIGHT"])
        self._psf = self._cube("PSF", shapes["PSF"])
        self.shared_psf = self._psf.shape[0] == 1 and n != 1

    def _read_table(self, names, n):
        p = self.path
        if "OBJECTS" not in names:
            raise InputFileError(f"{p}: stamp file has no 'OBJECTS' HDU (found: "
                                 f"{', '.join(sorted(names))}){self._tail_note}",
                                 value="OBJECTS")
        hdu = self._hdul["OBJECTS"]
        data = None if hdu.is_image else hdu_data(hdu, p, "OBJECTS")
        if data is None or np.asarray(data).dtype.names is None:
            raise InputFileError(f"{p}: HDU 'OBJECTS' must be a non-empty binary table",
                                 value="OBJECTS")
        table = np.asarray(data)
        cols = {c.lower(): c for c in table.dtype.names}
        missing = [c for c in ("id",) + JACOBIAN_COLUMNS if c not in cols]
        if missing:
            raise InputFileError(f"{p}: HDU 'OBJECTS' lacks column(s) {', '.join(missing)}",
                                 value=missing)
        if len(table) != n:
            raise InputFileError(f"{p}: HDU 'OBJECTS' has {len(table)} rows for {n} stamps "
                                 "in 'IMAGE'", value=(len(table), n))
        self._table = table
        self._col = cols
        self.ids = object_ids(table, cols["id"], p, "OBJECTS")

    @property
    def stamp_shape(self) -> tuple[int, int]:
        return tuple(self._image.shape[1:])

    def _value(self, name, index, default):
        col = self._col.get(name)
        return float(self._table[col][index]) if col is not None else float(default)

    def _read(self, index) -> Observation:
        jac = tuple(self._value(c, index, np.nan) for c in JACOBIAN_COLUMNS)
        psf = self._psf[0 if self._psf.shape[0] == 1 else index]
        prow, pcol = (psf.shape[0] - 1) / 2.0, (psf.shape[1] - 1) / 2.0
        pjac = (self._value("psf_row0", index, prow), self._value("psf_col0", index, pcol)) \
            + tuple(self._value("psf_" + c, index, jac[2 + k])
                    for k, c in enumerate(JACOBIAN_COLUMNS[2:]))
        meta = {"id": int(self.ids[index]), "index": int(index)}
        return checked_observation(self._image[index], self._weight[index], jac, psf, pjac,
                                   meta=meta)

    def get_observation(self, index: int) -> Observation:
        """The observation of stamp ``index``; InputFileError naming the object if it is bad."""
        rec = self.read(index)
        if rec.obs is None:
            raise InputFileError(rec.message, value=index)
        return rec.obs

    def extra_columns(self):
        """Scalar numeric ``OBJECTS`` columns other than the id and Jacobians."""
        return scalar_columns(self._table, _STRUCTURAL)

    def close(self) -> None:
        """Close the file."""
        hdul = getattr(self, "_hdul", None)
        if hdul is not None:
            self._image = self._weight = self._psf = None
            hdul.close()
            self._hdul = None

    def __repr__(self):
        return f"StampFile({self.path!r}, n_objects={self.n_objects})"


def _jac_row(jac):
    return [jac.row0, jac.col0, jac.dvdrow, jac.dvdcol, jac.dudrow, jac.dudcol]


def write_stamps(path, observations, ids=None, columns=None, shared_psf: bool | None = None,
                 overwrite: bool = False) -> None:
    """Write observations (each with its PSF) in the stamp format, atomically, as float64.

    Parameters
    ----------
    path : path-like
    observations : sequence of Observation
        Stamps of one shape, each with a PSF observation; PSFs of one shape.
    ids : array_like of int, optional
        Object ids (default ``0 .. n-1``, or ``obs.meta["id"]`` when every stamp has one).
    columns : dict of str to array_like, optional
        Further per-object scalar columns for the ``OBJECTS`` table.
    shared_psf : bool, optional
        Store one PSF for all; default: when every PSF image and PSF Jacobian are equal.
    overwrite : bool
        Replace an existing file.

    Raises
    ------
    ObservationError
        No observations, a stamp without PSF, or stamps (PSFs) of different shapes.
    FileExistsError
        ``path`` exists and ``overwrite`` is False.
    """
    from astropy.io import fits

    obs = list(observations)
    if not obs:
        raise ObservationError("write_stamps needs at least one observation", value=0)
    for k, o in enumerate(obs):
        if not isinstance(o, Observation) or not o.has_psf:
            raise ObservationError(f"observation {k} is not an Observation with a PSF", k)
        if o.shape != obs[0].shape or o.psf.shape != obs[0].psf.shape:
            raise ObservationError(f"observation {k}: stamp {o.shape} / PSF {o.psf.shape} "
                                   f"differ from the first ({obs[0].shape} / "
                                   f"{obs[0].psf.shape}); pad with zero weight", k)
    path = os.fspath(path)
    if os.path.exists(path) and not overwrite:
        raise OutputFileError(f"{path} exists; pass overwrite=True to replace it", value=path)
    n = len(obs)
    if ids is None:
        metas = [o.meta.get("id") for o in obs]
        ids = metas if all(m is not None for m in metas) else np.arange(n)
    ids = np.asarray(ids, dtype=np.int64).reshape(-1)
    if ids.size != n:
        raise ObservationError(f"ids has {ids.size} entries for {n} observations", ids.size)
    if shared_psf is None:
        p0 = obs[0].psf
        shared_psf = all(np.array_equal(o.psf.image, p0.image)
                         and o.psf.jacobian == p0.jacobian for o in obs)
    psf_list = [obs[0].psf] if shared_psf else [o.psf for o in obs]
    table = {"id": ids}
    jac = np.array([_jac_row(o.jacobian) for o in obs])
    pjac = np.array([_jac_row((psf_list[0] if shared_psf else o.psf).jacobian) for o in obs])
    for k, name in enumerate(JACOBIAN_COLUMNS):
        table[name] = jac[:, k]
    for k, name in enumerate(PSF_COLUMNS):
        table[name] = pjac[:, k]
    for name, values in (columns or {}).items():
        if name.lower() in _STRUCTURAL:
            raise ObservationError(f"column {name!r} is reserved by the stamp format", name)
        table[name] = np.asarray(values).reshape(n)
    rec = np.zeros(n, dtype=[(k, v.dtype) for k, v in table.items()])
    for k, v in table.items():
        rec[k] = v
    primary = fits.PrimaryHDU()
    primary.header["PQRSTAMP"] = (FORMAT_VERSION, "pqrshear stamp format version")
    hdus = fits.HDUList([
        primary,
        fits.ImageHDU(np.stack([o.image for o in obs]), name="IMAGE"),
        fits.ImageHDU(np.stack([o.weight for o in obs]), name="WEIGHT"),
        fits.ImageHDU(np.stack([p.image for p in psf_list]), name="PSF"),
        fits.BinTableHDU(rec, name="OBJECTS"),
    ])
    buf = io.BytesIO()
    hdus.writeto(buf, output_verify="exception")
    atomic_write_bytes(path, buf.getvalue())
