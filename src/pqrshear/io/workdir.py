"""Resumable work directories: the lock, the manifest and its done and failed entries.

A campaign directory (:class:`~pqrshear.campaign.store.CampaignDir`) and the ``OUT.parts``
directory of a measurement (:class:`~pqrshear.data.runner.PartsDir`) work alike: a
``.lock`` file taken with ``flock`` keeps a second run out, and a ``manifest.json`` digest
(rewritten atomically from the files present) lists the finished units of work as ranges
and the failed ones with their error text.  What each manifest holds besides, and what
the messages say, stays with its owner.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterable

from ..errors import CampaignError

__all__ = ["lock_directory", "unlock_directory", "has_visible_entries", "read_manifest",
           "done_ranges", "progress_fields", "LOCK_NAME"]

LOCK_NAME = ".lock"


def lock_directory(path, busy_message: str) -> int | None:
    """Take the exclusive lock of the directory ``path``; return its file descriptor.

    None where there is no ``fcntl`` (not POSIX: no locking).  Raises
    :class:`~pqrshear.errors.CampaignError` with ``busy_message`` (``.value`` the path)
    when another process holds it.
    """
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not on POSIX: no locking
        return None
    fd = os.open(os.path.join(path, LOCK_NAME), os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        raise CampaignError(busy_message, value=path) from None
    return fd


def unlock_directory(fd: int | None) -> None:
    """Release a lock taken by :func:`lock_directory` (None: nothing to do)."""
    if fd is not None:
        os.close(fd)


def has_visible_entries(path) -> bool:
    """True when ``path`` is a directory holding anything but dot files."""
    return bool(os.path.isdir(path) and [n for n in os.listdir(path) if not n.startswith(".")])


def read_manifest(path, fmt: int, unreadable: Callable[[Exception], str]) -> dict | None:
    """The manifest at ``path`` as a dict, or None when there is none.

    Raises :class:`~pqrshear.errors.CampaignError`: with ``unreadable(exc)`` as message
    when the file cannot be read or parsed, and when its ``format`` is not ``fmt``.
    """
    try:
        with open(path, encoding="utf-8") as fh:
            man = json.load(fh)
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as exc:
        raise CampaignError(unreadable(exc), value=os.path.dirname(path)) from None
    if man.get("format") != fmt:
        raise CampaignError(f"{path}: unknown format {man.get('format')!r}",
                            value=man.get("format"))
    return man


def done_ranges(indices: Iterable[int]) -> list[list[int]]:
    """Sorted indices as inclusive ranges: ``{0, 1, 2, 5}`` -> ``[[0, 2], [5, 5]]``."""
    out = []
    for k in sorted(indices):
        if out and out[-1][1] == k - 1:
            out[-1][1] = k
        else:
            out.append([k, k])
    return out


def progress_fields(present: Iterable[int], failed: dict, n: int) -> dict:
    """The manifest's ``n_done``, ``done`` and ``failed`` entries (in that order).

    ``present``: indices whose output exists (those ``>= n`` are ignored); ``failed``:
    index -> error text, left out for indices that are done.
    """
    done = {k for k in present if k < n}
    failed = {k: v for k, v in failed.items() if k not in done}
    return {"n_done": len(done), "done": done_ranges(done),
            "failed": {str(k): failed[k] for k in sorted(failed)}}
