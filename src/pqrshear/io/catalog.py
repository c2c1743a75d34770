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

__all__ = ["write_catalog", "read_catalog", "read_header", "catalog_bytes"]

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


def catalog_bytes(rows: np.ndarray, header: dict | None = None,
                  extensions: dict | None = None, columns: dict | None = None) -> bytes:
    """The FITS file for ``rows`` as bytes (see :func:`write_catalog`)."""
    from astropy.io import fits

    if not isinstance(rows, np.ndarray) or rows.dtype.names is None:
        raise PqrshearValueError("rows must be a numpy structured array", value=type(rows))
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
                  extensions: dict | None = None, columns: dict | None = None) -> None:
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
    """
    atomic_write_bytes(path, catalog_bytes(rows, header, extensions, columns))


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
