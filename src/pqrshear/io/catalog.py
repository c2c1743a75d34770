"""FITS catalogs: one binary-table row per object, written atomically and read back native.

A catalog file holds an empty primary HDU, the ``CATALOG`` table (header keywords carry
the provenance: seed, task, configuration hash ...) and optional further tables (for
campaigns, ``EXPAND``: the expansion shears of the P, Q, R columns).  Nothing
time-dependent is written, so equal inputs give byte-identical files.
"""

from __future__ import annotations

import functools
import io
import os

import numpy as np

from ..errors import InputFileError, PqrshearValueError
from .atomic import atomic_write_bytes
from .columns import LAYOUT, pack_sym, unpack_sym

__all__ = ["write_catalog", "read_catalog", "read_header", "catalog_bytes", "CatalogFile"]

CATALOG_EXT = "CATALOG"


def _to_native(arr: np.ndarray) -> np.ndarray:
    native = arr.dtype.newbyteorder("=")
    return np.ascontiguousarray(arr.astype(native, copy=False))


def _table_rows(data) -> np.ndarray:
    """A FITS table as a native-order structured array, logical columns as ``bool``.

    ``np.asarray`` of an astropy ``FITS_rec`` keeps logical columns as their raw bytes
    (``b"T"`` = 84, ``b"F"`` = 70), which ``astype(bool)`` would read as all True;
    logical columns are taken through ``FITS_rec.field``, which decodes them (strings
    stay bytes).
    """
    raw = np.asarray(data)
    logical = {c.name for c in data.columns if str(c.format).endswith("L")}
    fields = []
    columns = {}
    for name in raw.dtype.names:
        col = np.asarray(data.field(name) if name in logical else raw[name])
        col = col.astype(col.dtype.newbyteorder("="), copy=False)
        columns[name] = col
        fields.append((name, col.dtype, col.shape[1:]))
    rows = np.empty(len(raw), dtype=fields)
    for name, col in columns.items():
        rows[name] = col
    return rows


#: how the units of the Jacobian (not FITS units: arcsec or pixels, as the input's WCS
#: has them) are named in a column's description
_SKY_WORDS = {"sky": "sky units of the Jacobian: arcsec for a WCS in arcsec, else pixels",
              "sky2": "sky units of the Jacobian, squared"}


@functools.cache
def _fits_unit(unit: str) -> bool:
    import astropy.units as u

    try:
        u.Unit(unit, format="fits")
    except ValueError:
        return False
    return True


def ascii_card_value(value):
    """A header value (or ``(value, comment)``) with its strings made printable ASCII.

    FITS headers hold printable ASCII only; a file name may hold anything (spaces are
    fine, ``✓`` or bytes that are not UTF-8 are not): such characters are written as
    Python escapes (``\\u2713``, ``\\udcff`` for an undecodable byte), and a long value
    goes on ``CONTINUE`` cards.
    """
    if isinstance(value, tuple):
        return tuple(ascii_card_value(v) for v in value)
    if isinstance(value, str) and not (value.isascii() and value.isprintable()):
        return value.encode("ascii", "backslashreplace").decode("ascii").translate(
            {c: f"\\x{c:02x}" for c in [*range(32), 127]})
    return value


def printable_name(name: str) -> str:
    """A file name as text that any UTF-8 stream can hold: undecodable bytes (surrogates)
    and control characters as Python escapes, other characters kept."""
    if name.isprintable() and not any("\ud800" <= c <= "\udfff" for c in name):
        return name
    return "".join(c if c.isprintable() and not "\ud800" <= c <= "\udfff"
                   else c.encode("ascii", "backslashreplace").decode("ascii")
                   if ord(c) > 127 else f"\\x{ord(c):02x}" for c in name)


def _value(v):
    return v[0] if isinstance(v, tuple) else v


def _derivable_qr(rows, header) -> bool:
    """Q and R follow from P, qp, curv: no ratio-bias correction was applied."""
    names = set(rows.dtype.names)
    return {"P", "Q", "R", "qp", "curv"} <= names and \
        str(_value(header.get("CORRECT", ""))) == "None"


def to_storage(rows: np.ndarray, header: dict, extensions: dict, storage: dict):
    """Rows, header and extensions in storage layout 2 (:mod:`pqrshear.io.columns`).

    ``storage`` maps names to ``(type on disk, sym)``; a type ``hdu:NAME`` moves the
    non-empty values to table ``NAME`` (columns ``row``, the column), ``header:K1,K2``
    leaves out a column whose every row equals those header keywords.
    """
    header, extensions = dict(header), dict(extensions)
    fields, values, packed, derived = [], {}, [], []
    for name in rows.dtype.names:
        col = rows[name]
        kind, sym = storage.get(name, ("", False))
        if kind.startswith("hdu:"):
            text = col.astype(bytes)
            has = np.flatnonzero(np.char.str_len(text) > 0)
            width = max(1, int(np.char.str_len(text[has]).max()) if has.size else 1)
            table = np.zeros(has.size, dtype=[("row", "i8"), (name, f"S{width}")])
            table["row"], table[name] = has, text[has]
            extensions[kind[4:]] = table
            derived.append(name)
            continue
        if kind.startswith("header:"):
            keys = kind[7:].split(",")
            if all(k in header for k in keys):
                want = np.array([float(_value(header[k])) for k in keys])
                if np.array_equal(col.reshape(len(col), -1),
                                  np.broadcast_to(want, (len(col), want.size))):
                    derived.append(name)
                    continue
            kind = ""
        if name in ("Q", "R") and _derivable_qr(rows, header):
            derived.append(name)
            continue
        if sym:
            col = pack_sym(col)
            packed.append(name)
        if kind:
            stored = col.astype(kind)
            if stored.dtype.kind == "f" and col.dtype.kind == "f" and \
                    np.any(np.isfinite(col) & ~np.isfinite(stored)):
                stored = col  # out of float32's range: this file keeps the column whole
            col = stored
        fields.append((name, col.dtype, col.shape[1:]))
        values[name] = col
    out = np.zeros(len(rows), dtype=fields)
    for name, col in values.items():
        out[name] = col
    header["PQRLAYOU"] = (LAYOUT, "storage layout (docs/survey_scale.md)")
    if packed:
        header["PQRSYM"] = (",".join(packed), "symmetric 2x2 columns stored as 11,12,22")
    if derived:
        header["PQRDERIV"] = (",".join(derived), "columns rebuilt by the reader")
    return out, header, extensions


def from_storage(rows: np.ndarray, header, hdul) -> np.ndarray:
    """The in-memory rows of a table in storage layout 2 (inverse of :func:`to_storage`;
    float32 columns stay float32)."""
    packed = [n for n in str(header.get("PQRSYM", "")).split(",") if n]
    derived = [n for n in str(header.get("PQRDERIV", "")).split(",") if n]
    cols = {n: rows[n] for n in rows.dtype.names}
    for n in packed:
        cols[n] = unpack_sym(cols[n])
    n = len(rows)
    for name in derived:
        if name in ("Q", "R"):
            P = cols["P"].astype(np.float64)
            qp = cols["qp"].astype(np.float64)
            if name == "Q":
                cols[name] = (P[..., None] * qp).astype(cols["qp"].dtype)
            else:
                cv = unpack_sym(cols["curv"]) if cols["curv"].shape[-1] == 3 \
                    else cols["curv"]
                cols[name] = (P[..., None, None] * (qp[..., :, None] * qp[..., None, :]
                                                     - cv)).astype(cols["qp"].dtype)
        elif name == "expand":
            cols[name] = np.broadcast_to(
                np.array([float(header["EXPAND1"]), float(header["EXPAND2"])]), (n, 2))
        elif name == "message":
            cols[name] = np.zeros(n, dtype=f"S{MESSAGE_WIDTH}")
            if "MESSAGES" in hdul:
                table = _table_rows(hdul["MESSAGES"].data)
                cols[name][table["row"]] = table[name]
    order = list(rows.dtype.names)
    for name, before, after in _REBUILT_AT:
        if name in derived:
            if after in order:
                order.insert(order.index(after) + 1, name)
            elif before in order:
                order.insert(order.index(before), name)
            else:
                order.append(name)
    out = np.empty(n, dtype=[(nm, cols[nm].dtype, cols[nm].shape[1:]) for nm in order])
    for nm in order:
        out[nm] = cols[nm]
    return out


#: the width of ``message`` in memory (:data:`pqrshear.methods.rows.MESSAGE_LEN`; not
#: imported, since :mod:`pqrshear.methods` imports this package)
MESSAGE_WIDTH = 320
#: where rebuilt columns go back: (name, before, after), in this order
_REBUILT_AT = (("message", None, "flags"), ("expand", "P", None), ("Q", None, "P"),
               ("R", None, "Q"))


def catalog_bytes(rows: np.ndarray, header: dict | None = None,
                  extensions: dict | None = None, columns: dict | None = None,
                  storage: dict | None = None) -> bytes:
    """The FITS file for ``rows`` as bytes (see :func:`write_catalog`)."""
    from astropy.io import fits

    if not isinstance(rows, np.ndarray) or rows.dtype.names is None:
        raise PqrshearValueError("rows must be a numpy structured array", value=type(rows))
    if storage is not None:
        rows, header, extensions = to_storage(rows, header or {}, extensions or {}, storage)
    hdus = [fits.PrimaryHDU()]
    table = fits.BinTableHDU(data=rows, name=CATALOG_EXT)
    sky = (header or {}).get("SKYUNIT")
    sky = sky[0] if isinstance(sky, tuple) else sky
    sky_units = {"sky": sky, "sky2": f"{sky}2"} if sky and _fits_unit(f"{sky}2") else {}
    for k, name in enumerate(rows.dtype.names, start=1):
        unit, doc = (columns or {}).get(name, ("", ""))
        unit = sky_units.get(unit, unit)
        if unit and not _fits_unit(unit):  # e.g. "sky": said in the description instead
            doc, unit = f"{doc} [{_SKY_WORDS.get(unit, unit)}]".strip(), ""
        if unit:
            table.header[f"TUNIT{k}"] = unit
        if doc:  # astropy writes a long one with CONTINUE cards
            table.header[f"TCOMM{k}"] = doc
    for key, value in (header or {}).items():
        table.header[key] = ascii_card_value(value)
    hdus.append(table)
    for name, data in (extensions or {}).items():
        hdus.append(fits.BinTableHDU(data=data, name=name))
    buf = io.BytesIO()
    fits.HDUList(hdus).writeto(buf, output_verify="exception")
    return buf.getvalue()


def write_catalog(path, rows: np.ndarray, header: dict | None = None,
                  extensions: dict | None = None, columns: dict | None = None,
                  storage: dict | None = None) -> None:
    """Write a catalog atomically (temporary file, then ``os.replace``).

    Parameters
    ----------
    path : path-like
    rows : numpy structured array
        One row per object; sub-array fields become multi-dimensional columns (TDIM).
    header : dict, optional
        Keywords (at most 8 characters) for the ``CATALOG`` header; a value may be a
        ``(value, comment)`` tuple.  ``SKYUNIT`` (a FITS unit such as ``arcsec`` or
        ``pix``) is the unit of the sky coordinates: the columns in sky units then get it
        (and its square) as ``TUNITn``; without it their unit is named in the description.
    extensions : dict of str to structured array, optional
        Further tables, by EXTNAME.
    columns : dict of str to (unit, description), optional
        Written as ``TUNITn`` and ``TCOMMn`` (:func:`pqrshear.io.columns.describe_columns`).
    storage : dict, optional
        :func:`pqrshear.io.columns.storage_spec`: write storage layout 2 (compact types,
        symmetric terms packed, derivable columns left out, messages in their own table);
        :func:`read_catalog` rebuilds the rows.  Without it the rows are written as they
        are.
    """
    atomic_write_bytes(path, catalog_bytes(rows, header, extensions, columns, storage))


def read_catalog(path, ext: str = CATALOG_EXT):
    """Read one table of a catalog.

    Parameters
    ----------
    path : path-like
    ext : str
        EXTNAME of the table (default ``CATALOG``).

    Returns
    -------
    rows : numpy structured array
        In native byte order (FITS is big-endian), ready for compiled code.
    header : dict
        The table's header keywords (structural FITS keywords left out).

    Raises
    ------
    InputFileError
        Missing or unreadable file, or no such table; the message names file and HDU.
    """
    from astropy.io import fits

    path = os.fspath(path)
    try:
        with fits.open(path, memmap=False) as hdul:
            if ext not in hdul:
                raise InputFileError(f"{path}: no HDU named {ext!r}", value=path)
            hdu = hdul[ext]
            rows = _table_rows(hdu.data)
            if int(hdu.header.get("PQRLAYOU", 1)) >= 2:
                rows = from_storage(rows, hdu.header, hdul)
            header = {k: v for k, v in hdu.header.items() if not _structural(k)}
    except InputFileError:
        raise
    except (OSError, ValueError, TypeError, KeyError) as exc:
        raise InputFileError(f"{path}: cannot read FITS catalog ({exc})", value=path) from None
    return rows, header


def read_header(path, ext: str = CATALOG_EXT) -> dict:
    """The non-structural header keywords of one table of a catalog."""
    from astropy.io import fits

    path = os.fspath(path)
    try:
        hdr = fits.getheader(path, ext)
    except (OSError, KeyError, ValueError) as exc:
        raise InputFileError(f"{path}: cannot read header of {ext!r} ({exc})", path) from None
    return {k: v for k, v in hdr.items() if not _structural(k)}


_STRUCT = ("XTENSION", "BITPIX", "NAXIS", "PCOUNT", "GCOUNT", "TFIELDS", "EXTNAME")


def _structural(key: str) -> bool:
    return key in _STRUCT or key.startswith(("NAXIS", "TTYPE", "TFORM", "TDIM", "TNULL",
                                             "TUNIT", "TCOMM"))


class CatalogFile:
    """Row ranges of a FITS binary table read straight from the file, in bounded memory.

    Opening reads the headers only (astropy); :meth:`read` seeks to a row range and reads
    those rows with one ``numpy.fromfile``, so memory follows the range asked for, never
    the file (a memory map would count every page touched as resident).

    Parameters
    ----------
    path : path-like
    ext : str
        EXTNAME of the table (default ``CATALOG``).

    Attributes
    ----------
    path : str
    n_rows : int
    header : astropy Header of the table
    columns : dict of str to (numpy dtype, shape)
        The table's columns as :meth:`read` returns them (logical columns as ``bool``).
    hdul : HDUList
        The open file (headers; other tables can be read through it); closed by
        :meth:`close` or on leaving a ``with`` block.
    """

    def __init__(self, path, ext: str = CATALOG_EXT):
        from astropy.io import fits

        self.path = os.fspath(path)
        try:
            self.hdul = fits.open(self.path, memmap=True)
        except (OSError, ValueError) as exc:
            raise InputFileError(f"{self.path}: cannot read FITS catalog ({exc})",
                                 value=self.path) from None
        try:
            if ext not in self.hdul:
                raise InputFileError(f"{self.path}: no '{ext}' HDU; not a pqrshear catalog",
                                     value=ext)
            hdu = self.hdul[ext]
            self.header = hdu.header
            self.n_rows = int(hdu.header["NAXIS2"])
            self._offset = int(hdu.fileinfo()["datLoc"])
            # from the header only: touching hdu.data would make astropy copy the whole
            # table out of its memory map when the file is closed
            self._logical = {c.name for c in hdu.columns if str(c.format).endswith("L")}
            self._raw = np.dtype([(name, hdu.columns.dtype[name].base.newbyteorder(">"),
                                   hdu.columns.dtype[name].shape)
                                  for name in hdu.columns.dtype.names])
            if self._raw.itemsize != int(hdu.header["NAXIS1"]):
                raise InputFileError(f"{self.path}: table {ext!r} has columns this reader "
                                     "does not know (variable-length?)", value=self.path)
            self._scaled = {c.name: (c.bscale if c.bscale is not None else 1,
                                     c.bzero if c.bzero is not None else 0)
                            for c in hdu.columns
                            if c.bscale not in (None, 1) or c.bzero not in (None, 0)}
        except InputFileError:
            self.close()
            raise
        except (OSError, ValueError, TypeError, KeyError) as exc:
            self.close()
            raise InputFileError(f"{self.path}: cannot read FITS catalog ({exc})",
                                 value=self.path) from None
        self.columns = {}
        for name in self._raw.names:
            dt, shape = self._raw[name].base, self._raw[name].shape
            self.columns[name] = (np.dtype(bool) if name in self._logical
                                  else dt.newbyteorder("="), shape)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def close(self) -> None:
        self.hdul.close()

    def read(self, start: int, stop: int, names=None) -> dict:
        """Columns ``names`` (default all) of rows ``start .. stop-1``, native order.

        Returns
        -------
        dict of str to ndarray
            Logical columns decoded to ``bool`` (FITS stores ``T``/``F`` bytes).
        """
        start, stop = max(0, int(start)), min(int(stop), self.n_rows)
        count = max(0, stop - start)
        with open(self.path, "rb") as f:
            f.seek(self._offset + start * self._raw.itemsize)
            raw = np.fromfile(f, dtype=self._raw, count=count)
        if raw.shape[0] != count:
            raise InputFileError(f"{self.path}: truncated table ({raw.shape[0]} of {count} "
                                 f"rows from row {start})", value=self.path)
        out = {}
        for name in self._raw.names if names is None else names:
            col = raw[name]
            if name in self._logical:
                out[name] = col == ord("T")
            elif name in self._scaled:  # TSCAL / TZERO (unsigned integers, mostly)
                scale, zero = self._scaled[name]
                out[name] = col * scale + zero
            else:
                out[name] = col.astype(col.dtype.newbyteorder("="))
        return out
