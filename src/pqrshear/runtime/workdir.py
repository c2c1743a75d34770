"""Resumable work directories: lock, manifest, and a done set that is verified, not trusted.

A campaign directory (:class:`~pqrshear.campaign.store.CampaignDir`) and the ``OUT.parts``
directory of a measurement (:class:`~pqrshear.data.parts.PartsDir`) are both a
:class:`WorkDir`:

* a ``.lock`` file taken with ``flock`` keeps a second run out;
* each unit of work (a task, a chunk) writes its files atomically, its *marker* last; a
  unit whose marker exists is done;
* ``manifest.json``, rewritten atomically from time to time, is a digest: the
  configuration, the done units as ranges, the failed ones with their error text, and a
  SHA-256 of every file of every done unit.

On every start :meth:`WorkDir.verify_done` checks each done unit: its files must match
their checksums (or, for a unit the manifest does not know yet, e.g. after a kill between
the marker and the next manifest write, read back correctly); a unit that does not is
removed, reported and run again.  A manifest that cannot be read is rebuilt from the
files by the owner, which knows what the configuration must be; a directory that holds
no manifest but only the leftovers of a start that never got that far (a lock, empty
folders) is treated as new.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable, Iterable

from .. import __version__
from ..errors import RunError
from ..io import atomic_write_json, remove_stale_temporaries

__all__ = ["WorkDir", "LOCK_NAME", "MANIFEST", "done_ranges", "diff_keys", "file_sha256",
           "expand_ranges"]

LOCK_NAME = ".lock"
MANIFEST = "manifest.json"


def file_sha256(path) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def done_ranges(indices: Iterable[int]) -> list[list[int]]:
    """Sorted indices as inclusive ranges: ``{0, 1, 2, 5}`` -> ``[[0, 2], [5, 5]]``."""
    out = []
    for k in sorted(indices):
        if out and out[-1][1] == k - 1:
            out[-1][1] = k
        else:
            out.append([k, k])
    return out


def expand_ranges(ranges) -> set[int]:
    """Inverse of :func:`done_ranges`."""
    return {k for lo, hi in ranges for k in range(int(lo), int(hi) + 1)}


def diff_keys(a: dict, b: dict, prefix: str = "") -> list[str]:
    """Dotted keys whose values differ between two nested dicts (``cluster`` is a leaf)."""
    keys = []
    for k in sorted(set(a) | set(b)):
        va, vb = a.get(k, "<missing>"), b.get(k, "<missing>")
        if isinstance(va, dict) and isinstance(vb, dict) and k != "cluster":
            keys += diff_keys(va, vb, f"{prefix}{k}.")
        elif va != vb:
            keys.append(f"{prefix}{k}")
    return keys


class WorkDir:
    """A directory of resumable work (see the module notes).

    Parameters
    ----------
    path : path-like
    fmt : int
        The manifest format this code writes and reads.
    what : str
        What the directory holds, for messages (``"campaign"``, ``"measurement"``).
    unit : str
        What a unit of work is called in messages (``"task"``, ``"chunk"``).
    """

    #: keys a manifest must hold (one without them is treated as unreadable)
    required_keys: tuple = ()

    def __init__(self, path, fmt: int, what: str, unit: str = "unit"):
        self.path = os.path.abspath(os.fspath(path))
        self.manifest_path = os.path.join(self.path, MANIFEST)
        self.fmt = int(fmt)
        self.what = what
        self.unit = unit
        self.failed: dict[int, str] = {}
        self.checksums: dict[int, dict[str, str]] = {}
        self.notes: list[str] = []
        self._lock_fd = None

    # ------------------------------------------------------------------ lock
    def lock(self) -> None:
        """Take the exclusive lock (RunError naming the directory if another run has it)."""
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not on POSIX: no locking
            return
        try:
            fd = os.open(os.path.join(self.path, LOCK_NAME), os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise RunError(f"cannot lock {self.path}: {exc.strerror or exc}; is it writable?",
                           value=self.path) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            raise RunError(f"another pqrshear run is using {self.path}", value=self.path) from None
        self._lock_fd = fd

    def unlock(self) -> None:
        """Release the lock."""
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None

    # ------------------------------------------------------------------ state
    def exists(self) -> bool:
        """True when the directory holds a manifest."""
        return os.path.isfile(self.manifest_path)

    def is_fresh(self) -> bool:
        """True when there is nothing here but what an interrupted start leaves (dot files,
        empty folders): the directory may be used as new."""
        if not os.path.isdir(self.path):
            return True
        for _root, _dirs, files in os.walk(self.path):
            if any(not f.startswith(".") for f in files):
                return False
        return True

    def read_manifest(self) -> dict | None:
        """The manifest, None when there is none; RunError when it is unreadable or of
        another format (``.value`` is ``"corrupt"`` for an unreadable one)."""
        try:
            with open(self.manifest_path, encoding="utf-8") as fh:
                man = json.load(fh)
            if not isinstance(man, dict):
                raise ValueError("not a JSON object")
        except FileNotFoundError:
            return None
        except (OSError, ValueError, UnicodeDecodeError) as exc:
            raise RunError(f"{self.manifest_path} is unreadable ({exc})",
                           value="corrupt") from None
        if man.get("format") != self.fmt:
            raise RunError(f"{self.manifest_path}: unknown format {man.get('format')!r} "
                           f"(this pqrshear reads format {self.fmt})", value=man.get("format"))
        missing = [k for k in self.required_keys if k not in man]
        if missing or not isinstance(man.get("config", {}), dict):
            raise RunError(f"{self.manifest_path} is incomplete (it has no "
                           f"{', '.join(missing) or 'valid config'})", value="corrupt")
        self.failed = {int(k): str(v) for k, v in (man.get("failed") or {}).items()}
        self.checksums = {int(k): dict(v) for k, v in (man.get("checksums") or {}).items()}
        return man

    def write_manifest(self, body: dict, n_units: int, present: Iterable[int]) -> dict:
        """Rewrite the manifest atomically: ``body`` plus the progress entries."""
        done = {k for k in present if k < n_units}
        failed = {k: v for k, v in self.failed.items() if k not in done}
        man = {"format": self.fmt, "pqrshear_version": __version__, **body,
               "n_done": len(done), "done": done_ranges(done),
               "failed": {str(k): failed[k] for k in sorted(failed)},
               "checksums": {str(k): self.checksums[k] for k in sorted(self.checksums)
                             if k in done}}
        try:
            atomic_write_json(self.manifest_path, man)
        except OSError as exc:
            raise RunError(f"cannot write {self.manifest_path}: {exc.strerror or exc}",
                           value=self.path) from None
        return man

    def remove_temporaries(self, *folders) -> None:
        """Delete the temporary files of killed writers here and in ``folders``."""
        for folder in (self.path, *folders):
            remove_stale_temporaries(folder)

    # ------------------------------------------------------------------ units
    def record_done(self, index: int, paths: Iterable[str]) -> None:
        """Remember the checksums of a unit's files (written with the next manifest)."""
        self.checksums[int(index)] = {os.path.relpath(p, self.path): file_sha256(p)
                                      for p in paths if os.path.isfile(p)}
        self.failed.pop(int(index), None)

    def verify_done(self, present: Iterable[int], files_of: Callable[[int], list[str]],
                    check: Callable[[int], str | None], remove: Callable[[int], None]) -> set:
        """The units of ``present`` that are really done; the others are removed.

        Parameters
        ----------
        present : iterable of int
            Units whose marker exists.
        files_of : callable
            ``files_of(k)``: the unit's files that exist (marker included).
        check : callable
            ``check(k)``: None if the unit's files read back correctly, else the problem;
            used for units without recorded checksums.
        remove : callable
            ``remove(k)``: delete the unit's files.

        Returns
        -------
        set of int
            The verified units; ``self.notes`` gets a line for each removed one.
        """
        good = set()
        for k in sorted(present):
            problem = None
            sums = self.checksums.get(k)
            files = files_of(k)
            if sums:
                for rel, digest in sums.items():
                    path = os.path.join(self.path, rel)
                    if path in files and file_sha256(path) != digest:
                        problem = f"{rel} does not match its checksum"
                        break
            if problem is None and (not sums or any(
                    os.path.relpath(p, self.path) not in sums for p in files)):
                problem = check(k)
                if problem is None:
                    self.record_done(k, files)
            if problem is None:
                good.add(k)
            else:
                remove(k)
                self.checksums.pop(k, None)
                self.notes.append(f"{self.unit} {k}: {problem}; removed, it will be run again")
        return good
