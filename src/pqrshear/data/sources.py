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
PSF image with non-finite pixels or without positive flux make the object ``BAD_INPUT``, and
so do a Jacobian with an absurd pixel area or a centre far outside its stamp, and (among
an object's exposures) a pixel area far from the others' (:mod:`.validate_input`).

File rules, checked from the headers before any data are read (:func:`scan_fits`,
:func:`declared_shape`): an HDU whose declared data run past the end of the file (a file cut
short) is an :class:`~pqrshear.errors.InputFileError` naming file and HDU, as is data that
cannot be read (:func:`hdu_data`), and object ids that are not integers
(:func:`object_ids`: a string ``id`` column is refused, not carried).  The readers compare
the image sizes a header declares with what their table needs before reading them.
"""

from __future__ import annotations

import hashlib
import os
import warnings
from dataclasses import dataclass

import numpy as np

from .. import flags as F
from ..errors import InputFileError, JacobianError, ObservationError, PqrshearValueError
from ..jacobian import Jacobian
from ..observation import Observation, ObservationList
from .validate_input import check_stamp_jacobian, odd_pixel_areas

__all__ = ["StampRecord", "StampSource", "ObjectProblem", "EpochRead", "checked_observation",
           "open_stamps", "input_kind", "read_epochs", "scalar_columns", "scan_fits",
           "declared_shape", "hdu_data", "object_ids", "MAX_IMAGE_SIDE"]

#: the largest side (pixels) of a stamp or PSF image whose size no table declares (stamp
#: files, PSF files): a header declaring more is refused before its data are read
MAX_IMAGE_SIDE = 4096
#: what astropy raises for a damaged FITS file or HDU
_FITS_ERRORS = (OSError, ValueError, TypeError, IndexError, KeyError, MemoryError)


class ObjectProblem(Exception):
    """Raised inside readers for a problem of one object; becomes a flagged record.

    ``cutouts`` and ``epoch_flags`` (multi-epoch reads) say which cutouts were tried and
    why each failed (an empty ``cutouts``: the object has none to try); they go into the
    record.  None: the one cutout asked for.
    """

    def __init__(self, message: str, flag: int = F.BAD_INPUT, cutouts=None, epoch_flags=()):
        super().__init__(message)
        self.message = message
        self.flag = flag
        self.cutouts = None if cutouts is None else tuple(int(k) for k in cutouts)
        self.epoch_flags = np.asarray(epoch_flags, dtype=np.int64).reshape(-1)


@dataclass
class EpochRead:
    """What a reader returns for the cutouts of one object read as epochs.

    Attributes
    ----------
    obs : ObservationList
        The cutouts that could be read, in the order of ``cutouts``.
    cutouts : tuple of int
        Every cutout asked for.
    epoch_flags : ndarray of int64
        Per entry of ``cutouts``: 0 read (it is in ``obs``), else why it could not be
        (``BAD_INPUT``, ``NO_PSF``).
    message : str
        What went wrong with the cutouts not read (empty when all were read).
    name : str
        What one exposure is called in messages (``"cutout"``, ``"epoch"``).
    """

    obs: object
    cutouts: tuple
    epoch_flags: np.ndarray
    message: str = ""
    name: str = "cutout"


@dataclass
class StampRecord:
    """One input object as read.

    Attributes
    ----------
    index : int
        Position in the input file (0-based); it keys the object's random stream.
    id : int
        The object's id from the file.
    obs : Observation, ObservationList or None
        The stamp with its PSF (an :class:`~pqrshear.observation.ObservationList` of the
        cutouts read, for MEDS ``epochs="single"`` or ``"all"``); None when the object
        could not be read.
    flags : int
        0, or ``BAD_INPUT`` / ``NO_PSF`` (when nothing could be read: the OR of the
        cutouts' flags).
    message : str
        Why the object is flagged, or which of its epochs could not be read (names the
        object and the problem); empty when fine.
    cutouts : tuple of int
        The cutouts asked for (MEDS; ``(0,)`` for a stamp file's one stamp; empty for an
        object without any cutout of the kind asked for).
    epoch_flags : ndarray of int64
        Per entry of ``cutouts``: 0 when read (it is in ``obs``), else its reader flag.
    epoch_name : str
        What one entry of ``cutouts`` is called in messages (``"cutout"``; ``"epoch"`` in
        stamp files).
    epochs : str
        What was read of the object: ``"coadd"`` (one stamp, or one MEDS cutout),
        ``"single"`` (MEDS cutouts 1..) or ``"all"`` (every cutout or epoch).
    """

    index: int
    id: int
    obs: Observation | ObservationList | None
    flags: int = 0
    message: str = ""
    cutouts: tuple = (0,)
    epoch_flags: np.ndarray | None = None
    epoch_name: str = "cutout"
    epochs: str = "coadd"

    def __post_init__(self):
        if self.epoch_flags is None:
            self.epoch_flags = np.array([0 if self.obs is not None else int(self.flags)]
                                        * len(self.cutouts), dtype=np.int64)
        else:
            self.epoch_flags = np.asarray(self.epoch_flags, dtype=np.int64).reshape(-1)
        if self.epoch_flags.size != len(self.cutouts):
            raise PqrshearValueError(f"{self.epoch_flags.size} epoch flags for "
                                     f"{len(self.cutouts)} cutouts", value=self.cutouts)

    @property
    def ok(self) -> bool:
        return self.obs is not None


#: what reading one stamp may raise besides ObjectProblem (a damaged HDU ...)
_READ_ERRORS = (OSError, ValueError, TypeError, IndexError, KeyError)


def read_epochs(read_one, cutouts, meta: dict, what: str = "cutouts",
                label=lambda k: f"cutout {k}", name: str = "cutout") -> EpochRead:
    """Read the exposures ``cutouts`` of one object, each on its own.

    Parameters
    ----------
    read_one : callable
        ``read_one(k)`` returns the Observation of exposure ``k`` or raises
        :class:`ObjectProblem` (or an error of a damaged file) for that exposure only.
    cutouts : sequence of int
        The exposures to read (not empty).
    meta : dict
        The ObservationList's metadata; ``"cutouts"`` (those read) is added.
    what : str
        What the exposures are called in messages (``"single-epoch cutouts"``).
    label : callable
        ``label(k)``: how exposure ``k`` is named in messages.
    name : str
        What one exposure is called (:attr:`EpochRead.name`).

    Returns
    -------
    EpochRead
        The exposures read, and the flag and problem of each one that was not.

    Raises
    ------
    ObjectProblem
        No exposure can be read; its flag is the OR of theirs, and it carries each one's.
    """
    cutouts = list(cutouts)
    obs, flags, notes = [], [], []
    for k in cutouts:
        try:
            obs.append(read_one(k))
            flags.append(0)
        except ObjectProblem as exc:
            flags.append(int(exc.flag))
            text = exc.message
            # the reader's own messages may already start with the cutout's name
            named = text.startswith((f"{label(k)} ", f"{label(k)}:"))
            notes.append(text if named else f"{label(k)}: {text}")
        except _READ_ERRORS as exc:  # a damaged HDU: this exposure is lost, not the rest
            flags.append(F.BAD_INPUT)
            notes.append(f"{label(k)}: cannot be read ({type(exc).__name__}: {exc})")
    read = [i for i, f in enumerate(flags) if f == 0]
    odd = odd_pixel_areas([o.jacobian.area for o in obs])
    for j in sorted(odd):  # an exposure whose Jacobian is far from the others' is left out
        i = read[j]
        flags[i] = F.BAD_INPUT
        notes.append(f"{label(cutouts[i])}: {odd[j]}")
    obs = [o for j, o in enumerate(obs) if j not in odd]
    if not obs:
        flag = int(np.bitwise_or.reduce(flags, initial=0))
        raise ObjectProblem(f"none of its {len(cutouts)} {what} can be read: "
                            + "; ".join(notes), flag=flag, cutouts=cutouts, epoch_flags=flags)
    meta = dict(meta, cutouts=[k for k, f in zip(cutouts, flags, strict=True) if f == 0])
    message = (f"{len(notes)} of {len(cutouts)} {what} not read: " + "; ".join(notes)
               if notes else "")
    return EpochRead(ObservationList(obs, meta=meta), tuple(cutouts),
                     np.asarray(flags, dtype=np.int64), message, name)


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
    check_stamp_jacobian(jac, image.shape, ObjectProblem)
    check_stamp_jacobian(pjac, psf.shape, lambda m: ObjectProblem(f"psf {m}"))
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
        cutouts = (int(kw.get("cutout", 0)),)
        epochs = kw.get("epochs") or ("all" if getattr(self, "has_epochs", False)
                                      else "coadd")
        try:
            obs = self._read(index, **kw)
        except ObjectProblem as exc:
            if exc.cutouts is not None:
                return StampRecord(index, oid, None, exc.flag, f"{self._where(index)}: "
                                   f"{exc.message}", exc.cutouts, exc.epoch_flags,
                                   epochs=epochs)
            return StampRecord(index, oid, None, exc.flag, f"{self._where(index)}: "
                               f"{exc.message}", cutouts, epochs=epochs)
        except (OSError, ValueError, TypeError, IndexError, KeyError) as exc:
            # e.g. a damaged compressed HDU: this object is lost, the others are not
            return StampRecord(index, oid, None, F.BAD_INPUT, f"{self._where(index)}: cannot "
                               f"be read ({type(exc).__name__}: {exc})", cutouts,
                               epochs=epochs)
        if isinstance(obs, EpochRead):
            note = f"{self._where(index)}: {obs.message}" if obs.message else ""
            return StampRecord(index, oid, obs.obs, 0, note, obs.cutouts, obs.epoch_flags,
                               obs.name, epochs)
        return StampRecord(index, oid, obs, cutouts=cutouts, epochs=epochs)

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
        A file cut short is refused first (:func:`scan_fits`); ``self._tail_note`` is the
        note to append to a missing-HDU message when the file ends in an incomplete HDU.
        """
        from astropy.io import fits

        _, self._tail_note = scan_fits(self.path)
        try:
            self._hdul = fits.open(self.path, memmap=True)
            names = {hdu_name(h.name) for h in self._hdul}
        except _FITS_ERRORS as exc:
            raise InputFileError(f"{self.path}: not a readable FITS file ({exc})",
                                 value=self.path) from None
        try:
            self._open(names)
        except BaseException:
            self._hdul.close()
            raise

    #: the unit of the Jacobians' sky coordinates as a FITS unit string (``arcsec``), or
    #: None when the input does not say; catalogs then name the unit in words
    sky_unit: str | None = None

    def extra_columns(self):
        """Scalar numeric columns of the input table to carry into catalogs (or None)."""
        return None

    def identity(self) -> dict:
        """What identifies the input for resuming: kind, object count, hash of the ids,
        and a hash of the file's contents (:func:`content_digest`)."""
        ids = np.ascontiguousarray(self.ids, dtype="<i8")
        files = [getattr(self, "path", None), getattr(self, "psf_file", None)]
        digest = "".join(content_digest(f) for f in files if f)
        if len(digest) > 16:  # the stamps and a separate PSF file
            digest = hashlib.sha256(digest.encode()).hexdigest()[:16]
        return {"kind": self.kind, "n_objects": self.n_objects,
                "ids_sha256": hashlib.sha256(ids.tobytes()).hexdigest()[:16],
                "content_sha256": digest, "sky_unit": self.sky_unit}

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


#: bytes read by :func:`content_digest`: the whole file up to 2 * this, else this many
#: in 64 evenly spaced blocks
DIGEST_BYTES = 4 * 2**20


def content_digest(path) -> str:
    """16 hex digits of sha256 over a file's size and contents: all of a file up to
    8 MiB, else 64 evenly spaced blocks of 64 KiB (4 MiB, under 0.1 s) including the first
    and last, so that a file replaced by another of the same layout (other pixels, other
    PSFs, more epochs) is not taken for the same input."""
    size = os.path.getsize(path)
    h = hashlib.sha256(str(size).encode())
    with open(path, "rb") as fh:
        if size <= 2 * DIGEST_BYTES:
            h.update(fh.read())
        else:
            block = DIGEST_BYTES // 64
            for k in range(64):
                fh.seek((size - block) * k // 63)
                h.update(fh.read(block))
    return h.hexdigest()[:16]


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


# --------------------------------------------------------------------------- file checks
def scan_fits(path) -> tuple[list[str], str]:
    """The HDU names of a FITS file, after checking from its headers that it is complete.

    Reads the headers only (compressed HDUs as the tables they are on disk), never data.

    Parameters
    ----------
    path : path-like

    Returns
    -------
    names : list of str
        The HDU names, as in the file.
    tail_note : str
        Empty, or a note (starting ``"; "``) that the file ends in bytes that are no complete
        HDU, e.g. a file cut inside a header: for messages about a missing HDU.

    Raises
    ------
    InputFileError
        No such file, not FITS, or an HDU whose declared data run past the end of the file
        (a truncated file); the message names the file and the HDU.
    """
    from astropy.io import fits
    from astropy.utils.exceptions import AstropyWarning

    path = os.fspath(path)
    if not os.path.exists(path):
        raise InputFileError(f"{path}: no such file", value=path)
    file_size = os.path.getsize(path)
    try:
        with warnings.catch_warnings():
            # astropy's own truncation warnings: what they say is said below, by name
            warnings.simplefilter("ignore", AstropyWarning)
            names, end = _check_extents(fits.open(path, memmap=True,
                                                  disable_image_compression=True),
                                        path, file_size)
    except InputFileError:
        raise
    except _FITS_ERRORS as exc:
        raise InputFileError(f"{path}: not a readable FITS file ({exc})", value=path) from None
    return names, _tail_note(path, end, file_size)


def _check_extents(hdul, path, file_size):
    """HDU names and the end of the last HDU; refuses an HDU whose data run past the end."""
    names, end = [], 0
    with hdul:
        for k, hdu in enumerate(hdul):
            info = hdu.fileinfo()
            start, size = int(info["datLoc"]), int(hdu.size)
            names.append(hdu.name)
            if start + size > file_size:
                raise InputFileError(
                    f"{path}: the file is truncated: HDU {k} ('{hdu.name.lower()}') declares "
                    f"{size} bytes of data from byte {start}, but the file ends at byte "
                    f"{file_size}", value=hdu.name.lower())
            end = max(end, start + int(info["datSpan"]))
    return names, end


def _tail_note(path, end, file_size) -> str:
    """A note when the bytes after the last complete HDU are not padding."""
    if file_size <= end:
        return ""
    with open(path, "rb") as fh:
        fh.seek(end)
        tail = fh.read(min(file_size - end, 4 * 2880))
    if not tail.strip(b"\0 "):
        return ""
    return (f"; the file ends with {file_size - end} bytes after its last complete HDU: it "
            "looks truncated inside a header")


def declared_shape(hdu) -> tuple[int, ...]:
    """The data shape an image HDU's header declares (NAXISn; ZNAXISn when compressed).

    Reads no data: the size of an HDU can be checked before anything is allocated.
    """
    return tuple(int(n) for n in hdu.shape)


def hdu_data(hdu, path, name: str):
    """``hdu.data``, or :class:`~pqrshear.errors.InputFileError` naming file and HDU.

    Parameters
    ----------
    hdu : astropy HDU
    path : str
        The file (for the message).
    name : str
        The HDU's name as the reader spells it (for the message).
    """
    try:
        return hdu.data
    except _FITS_ERRORS as exc:
        raise InputFileError(f"{path}: cannot read the data of HDU '{name}' "
                             f"({type(exc).__name__}: {exc})", value=name) from None


def object_ids(table, column: str, path, hdu: str) -> np.ndarray:
    """The object ids of a table column as int64, refusing anything that is no integer id.

    Integers, and floats with integral values, are accepted; a string column (e.g. object
    names) is refused rather than carried, since the ids key resumes and fill the
    catalog's int64 ``id`` column.

    Raises
    ------
    InputFileError
        A string, boolean or other non-numeric column, a vector column, non-integral or
        non-finite values, values outside the int64 range, or an id given twice; names
        file, HDU and column.
    """
    values = np.asarray(table[column])
    where = f"{path}: HDU '{hdu}' column '{column}'"
    n = len(table)
    if values.shape != (n,):
        raise InputFileError(f"{where} must hold one value per row, has shape "
                             f"{values.shape}", value=values.shape)
    kind = values.dtype.kind
    if kind in "SUO":
        first = values[0] if n else ""
        if isinstance(first, bytes):
            first = first.decode("utf-8", "replace")
        raise InputFileError(f"{where} holds strings (first: {str(first).strip()!r}); "
                             "object ids must be integers (they key resumes and the int64 "
                             "'id' column of the catalogs): write integer ids, e.g. the row "
                             "number, and keep the names in a table of your own",
                             value=column)
    if kind not in "iuf":
        raise InputFileError(f"{where} has type {values.dtype}; object ids must be "
                             "integers", value=column)
    if kind == "f":
        bad = ~np.isfinite(values) | (values != np.round(values))
        if bad.any():
            i = int(np.argmax(bad))
            raise InputFileError(f"{where} holds non-integer ids (row {i}: {values[i].item()!r}); "
                                 "object ids must be integers", value=column)
    lo, hi = np.iinfo(np.int64).min, np.iinfo(np.int64).max
    if n and (values.max() > hi or values.min() < lo):
        raise InputFileError(f"{where} holds ids outside the int64 range", value=column)
    ids = values.astype(np.int64)
    uniq, counts = np.unique(ids, return_counts=True)
    if uniq.size != ids.size:
        dup = int(uniq[np.argmax(counts > 1)])
        rows = np.flatnonzero(ids == dup)
        raise InputFileError(f"{where} holds duplicate ids: {int(np.sum(counts > 1))} id(s) "
                             f"occur more than once (first: id {dup} in rows "
                             f"{', '.join(map(str, rows[:5]))}); each object needs its own "
                             "id (they key resumes and the catalog rows)", value=dup)
    return ids


def input_kind(path) -> str:
    """``"meds"`` (an ``object_data`` table) or ``"stamps"`` (``OBJECTS`` and ``IMAGE``)."""
    path = os.fspath(path)
    names, tail = scan_fits(path)
    names = {n.upper() for n in names}
    if "OBJECT_DATA" in names:
        return "meds"
    if "OBJECTS" in names or "IMAGE" in names:
        return "stamps"
    raise InputFileError(f"{path}: neither a MEDS file (no 'object_data' HDU) nor a pqrshear "
                         f"stamp file (no 'OBJECTS' and 'IMAGE' HDUs); HDUs: "
                         f"{', '.join(sorted(names))}{tail}", value=path)


def open_stamps(path, kind: str | None = None, **options) -> StampSource:
    """Open a MEDS or stamp file (``kind`` None: detected from its HDUs).

    Parameters
    ----------
    path : path-like
    kind : {"meds", "stamps"}, optional
    **options
        Passed to the reader (MEDS: ``mask_neighbours``, ``psf_file``).  ``psf_file``
        (a PSF image for every object) is for MEDS input only; None is accepted for both.

    Raises
    ------
    InputFileError
        Missing, unreadable or malformed file (names file, HDU, column).
    PqrshearValueError
        An unknown ``kind``, or a ``psf_file`` for a stamp file (it carries its PSFs).
    """
    from .meds import MEDSFile
    from .stamps import StampFile

    kind = kind or input_kind(path)
    if kind == "meds":
        return MEDSFile(path, **options)
    if kind == "stamps":
        psf_file = options.pop("psf_file", None)
        if psf_file is not None:
            raise PqrshearValueError(f"{os.fspath(path)}: a stamp file carries its PSFs in "
                                     f"its 'PSF' HDU; a separate PSF file ({psf_file}) is for "
                                     "MEDS input only", value=psf_file)
        return StampFile(path)
    raise PqrshearValueError(f"kind must be 'meds' or 'stamps', got {kind!r}", value=kind)
