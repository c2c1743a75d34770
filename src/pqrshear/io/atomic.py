"""Atomic file writes: a temporary file in the same folder, fsync, then ``os.replace``.

A reader (or a campaign resumed after ``kill -9``) sees either the old file or the complete
new one, never a partial file.  Temporary files are named ``.NAME.tmp-PID-N`` and
:func:`remove_stale_temporaries` clears those a killed writer left behind.  A full disk (or
quota) is reported as :class:`~pqrshear.errors.OutputFileError` naming the destination; the
temporary file is removed and the destination left as it was.
"""

from __future__ import annotations

import errno
import itertools
import json
import os

from ..errors import OutputFileError

__all__ = ["atomic_write_bytes", "atomic_write_text", "atomic_write_json",
           "remove_stale_temporaries", "TMP_MARK"]

TMP_MARK = ".tmp-"
_counter = itertools.count()

# errno -> what to tell the user
_NO_SPACE = {errno.ENOSPC: "no space left on device, the disk is full"}
if hasattr(errno, "EDQUOT"):
    _NO_SPACE[errno.EDQUOT] = "disk quota exceeded, no space left for this user"


def _no_space_error(path: str, exc: OSError) -> OutputFileError:
    """The :class:`OutputFileError` for a write to ``path`` that ran out of space.

    It keeps the ``errno`` and ``strerror`` of ``exc``, so callers that wrap an
    ``OSError`` in their own message (``exc.strerror``) or test ``exc.errno`` still can.
    """
    err = OutputFileError(f"cannot write {path}: {_NO_SPACE[exc.errno]}; nothing was written "
                          f"({path} is unchanged, no partial file is left); free some space "
                          "or write elsewhere", value=path)
    err.errno, err.strerror = exc.errno, os.strerror(exc.errno)
    return err


def atomic_write_bytes(path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (same-folder temporary file, fsync, replace).

    Parameters
    ----------
    path : path-like
        Destination; its folder must exist.
    data : bytes

    Raises
    ------
    OutputFileError
        The disk (or the quota) is full: naming ``path``; nothing was written.
    OSError
        Any other failure to write (the temporary file is removed either way).
    """
    path = os.fspath(path)
    folder, name = os.path.split(os.path.abspath(path))
    tmp = os.path.join(folder, f".{name}{TMP_MARK}{os.getpid()}-{next(_counter)}")
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(exc, OSError) and exc.errno in _NO_SPACE:
            raise _no_space_error(path, exc) from None
        raise
    try:  # make the rename itself durable; not possible on every platform
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write_text(path, text: str) -> None:
    """:func:`atomic_write_bytes` for UTF-8 text."""
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path, obj, indent: int | None = 1) -> None:
    """Write ``obj`` as JSON, atomically (NaN and inf are refused; ``indent=None``: compact)."""
    seps = (",", ":") if indent is None else None
    atomic_write_text(path, json.dumps(obj, indent=indent, separators=seps,
                                       allow_nan=False) + "\n")


def remove_stale_temporaries(folder) -> int:
    """Delete temporary files left in ``folder`` by killed writers; return how many."""
    n = 0
    try:
        names = os.listdir(folder)
    except FileNotFoundError:
        return 0
    for name in names:
        if name.startswith(".") and TMP_MARK in name:
            try:
                os.unlink(os.path.join(folder, name))
                n += 1
            except OSError:
                pass
    return n
