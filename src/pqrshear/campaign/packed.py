"""The packed partial sums of a campaign: every finished task's sums file in one file.

A running campaign writes one small JSON file per task (``sums/task-K.json``, the task's
done marker).  A campaign of thousands of tasks can be kept instead as ``DIR/sums.npz``
(:func:`~pqrshear.campaign.pack_campaign`), a NumPy ``.npz`` archive (a zip of ``.npy``
arrays, LZMA-compressed; ``numpy.load`` reads it) holding:

==========================  ===============================================================
``format``                  1
``task``                    (T,) task indices, increasing
``records``                 0-d str, JSON lines: each task's sums file with the value of
                            ``sums`` (and ``sums_minus``) replaced by ``"packed"``
``sums.n_blocks``           (T,) blocks of each task; then the blocks of every task in
                            task order, one array per :class:`~pqrshear.estimate.BlockSums`
                            field:
``sums.points``             (T, E, 2)
``sums.sum_qp``             (B, E, 2), ``sums.sum_curv`` (B, E, 2, 2)
``sums.n_used`` ...         ``n_used``, ``n_unusable`` (B, E); ``n_objects``,
                            ``n_flagged``, ``n_rejected``, ``n_pairs`` (B,)
``sums_minus.*``            the same for the -shear half of a paired campaign (a task
                            without one has 0 blocks there)
==========================  ===============================================================

Packing is lossless to the byte: the float64 arrays keep every bit, and
:meth:`PackedSums.task_text` rebuilds each task's sums file exactly (Python's JSON of a
float is its shortest round-trip repr), so its SHA-256 is the one the manifest recorded
for ``sums/task-K.json``.  Every member is read whole, which checks its CRC-32: a
truncated or altered file is a :class:`~pqrshear.errors.PackError` naming it.
"""

from __future__ import annotations

import io
import json
import lzma
import os
import zipfile

import numpy as np

from ..errors import PackError, PqrshearValueError
from ..estimate import BlockSums

__all__ = ["PackedSums", "pack_bytes", "PACK_FILE", "PACK_FORMAT", "HALVES"]

PACK_FILE = "sums.npz"
PACK_FORMAT = 1
#: the record keys that hold a :class:`BlockSums` (the second only in paired campaigns)
HALVES = ("sums", "sums_minus")
_PLACEHOLDER = "packed"
_BLOCK_FIELDS = ("sum_qp", "sum_curv", "n_used", "n_unusable", "n_objects", "n_flagged",
                 "n_rejected", "n_pairs")
_INT_FIELDS = ("n_used", "n_unusable", "n_objects", "n_flagged", "n_rejected", "n_pairs")
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)  # fixed, so that the same sums give the same bytes
_FIX_HINT = ("restore it from version control (git checkout -- PATH), or move it away "
             "to run its tasks again")


def _npy(array: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.asarray(array, order="C"), allow_pickle=False)
    return buf.getvalue()


def task_text(record: dict) -> bytes:
    """The bytes of a sums file holding ``record`` (as ``CampaignDir.write_task`` writes)."""
    return (json.dumps(record, separators=(",", ":"), allow_nan=False) + "\n").encode()


def pack_bytes(texts: dict[int, bytes]) -> bytes:
    """The packed-sums file of the tasks ``{index: the bytes of its sums file}``.

    Parameters
    ----------
    texts : dict of int to bytes
        Each task's sums file as written by a campaign.

    Returns
    -------
    bytes
        The ``.npz`` archive (see the module notes); the same ``texts`` give the same bytes.

    Raises
    ------
    PackError
        A text that is not a sums file of task ``index``, or tasks with different
        expansion points (naming the task).
    """
    if not texts:
        raise PackError("no partial sums to pack", value=0)
    order = sorted(int(k) for k in texts)
    records, halves = [], {h: [] for h in HALVES}
    for k in order:
        try:
            rec = json.loads(texts[k])
            if not isinstance(rec, dict) or int(rec["task"]) != k:
                raise ValueError(f"it is not the sums of task {k}")
            for h in HALVES:
                if h in rec:
                    halves[h].append((k, BlockSums.from_dict(rec[h])))
                    rec[h] = _PLACEHOLDER
            if "sums" not in rec:
                raise ValueError("it has no 'sums'")
        except (ValueError, KeyError, TypeError, PqrshearValueError) as exc:
            raise PackError(f"task {k}: its sums file does not read back ({exc}); it cannot "
                            "be packed", value=k) from None
        records.append(json.dumps(rec, separators=(",", ":"), allow_nan=False))
    arrays = {"format": np.array(PACK_FORMAT, dtype=np.int64),
              "task": np.array(order, dtype=np.int64),
              "records": np.array("\n".join(records) + "\n")}
    for h, parts in halves.items():
        if not parts:
            continue
        points = parts[0][1].points
        for k, part in parts:
            if part.points.shape != points.shape:
                raise PackError(f"task {k}: {part.points.shape[0]} expansion points, task "
                                f"{parts[0][0]} {points.shape[0]}; one pack holds one "
                                "campaign", value=k)
        by_task = dict(parts)
        arrays[f"{h}.n_blocks"] = np.array(
            [by_task[k].n_blocks if k in by_task else 0 for k in order], dtype=np.int64)
        arrays[f"{h}.points"] = np.array([by_task[k].points if k in by_task else
                                          np.full_like(points, np.nan) for k in order])
        for field in _BLOCK_FIELDS:
            arrays[f"{h}.{field}"] = np.concatenate([getattr(p, field) for _, p in parts])
    return npz_bytes(arrays)


def npz_bytes(arrays: dict) -> bytes:
    """A ``.npz`` archive of ``{name: array}``, each member LZMA-compressed, with fixed
    dates (the same arrays give the same bytes)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for name, array in arrays.items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_TIME)
            info.compress_type = zipfile.ZIP_LZMA
            info.external_attr = 0o644 << 16
            zf.writestr(info, _npy(array))
    return buf.getvalue()


def read_npz(source, path: str, what: str, error=PackError) -> dict:
    """Every member of a ``.npz`` archive (a path or its bytes), read whole (so that its
    CRC-32 is checked); ``error`` naming ``path`` (``what``: the kind of file) when it is
    missing, truncated or altered."""
    data = isinstance(source, bytes | bytearray)
    try:
        with zipfile.ZipFile(io.BytesIO(source) if data else source) as zf:
            arrays = {}
            for info in zf.infolist():
                if not info.filename.endswith(".npy"):
                    raise ValueError(f"unexpected member {info.filename!r}")
                raw = zf.read(info)  # a whole member: its CRC-32 is checked
                arrays[info.filename[:-4]] = np.lib.format.read_array(
                    io.BytesIO(raw), allow_pickle=False)
    except FileNotFoundError:
        raise error(f"{path}: no such file ({what})", value=path) from None
    except (OSError, EOFError, ValueError, zipfile.BadZipFile, lzma.LZMAError,
            NotImplementedError) as exc:
        raise error(f"{path}: unreadable {what} ({exc}); {_FIX_HINT}", value=path) from None
    return arrays


def load_checked(obj, source, name, kind: str, error) -> None:
    """Read ``source`` (a path or bytes) whole into ``obj._load``, setting ``obj.path``;
    an unreadable or inconsistent file is ``error`` naming it, what is wrong and the fix.
    ``kind`` names the file (``"packed sums"``)."""
    data = isinstance(source, bytes | bytearray)
    obj.path = name or (f"<{kind}>" if data else os.fspath(source))
    arrays = read_npz(source, obj.path, f"{kind.split()[0]} partial sums", error=error)
    try:
        obj._load(arrays)
    except (KeyError, ValueError, TypeError, IndexError) as exc:
        what = f"no member {exc}" if isinstance(exc, KeyError) else str(exc)
        raise error(f"{obj.path}: not a consistent {kind.replace(' ', '-')} file ({what}); "
                    f"{_FIX_HINT}", value=obj.path) from None


class PackedSums:
    """The tasks of a packed-sums file, read and checked whole on construction.

    Parameters
    ----------
    source : path-like or bytes
        The file, or its bytes (a pack being checked before it is written).
    name : str, optional
        What messages call it (default the path).

    Raises
    ------
    PackError
        The file cannot be read (truncated, altered: a CRC mismatch) or is inconsistent,
        naming it and what is wrong.
    """

    def __init__(self, source, name: str | None = None):
        load_checked(self, source, name, "packed sums", PackError)

    def _load(self, arrays: dict) -> None:
        if int(arrays["format"]) != PACK_FORMAT:
            raise ValueError(f"format {int(arrays['format'])}, this pqrshear reads "
                             f"{PACK_FORMAT}")
        tasks = np.asarray(arrays["task"])
        if tasks.ndim != 1 or tasks.dtype.kind != "i" or np.any(np.diff(tasks) <= 0):
            raise ValueError("'task' is not an increasing list of task indices")
        self._tasks = [int(k) for k in tasks]
        self._pos = {k: i for i, k in enumerate(self._tasks)}
        lines = str(arrays["records"][()]).splitlines()
        if len(lines) != len(tasks):
            raise ValueError(f"{len(lines)} records for {len(tasks)} tasks")
        self._records = []
        for k, line in zip(self._tasks, lines, strict=True):
            rec = json.loads(line)
            if not isinstance(rec, dict) or rec.get("task") != k:
                raise ValueError(f"the record of task {k} is not its own")
            self._records.append(rec)
        self._halves = {}
        for h in HALVES:
            if f"{h}.n_blocks" not in arrays:
                continue
            n_blocks = np.asarray(arrays[f"{h}.n_blocks"], dtype=np.int64)
            points = np.asarray(arrays[f"{h}.points"], dtype=np.float64)
            fields = {f: np.asarray(arrays[f"{h}.{f}"]) for f in _BLOCK_FIELDS}
            n_b = int(n_blocks.sum())
            e = points.shape[1] if points.ndim == 3 else -1
            shapes = {"sum_qp": (n_b, e, 2), "sum_curv": (n_b, e, 2, 2),
                      "n_used": (n_b, e), "n_unusable": (n_b, e)}
            if n_blocks.shape != tasks.shape or points.shape != (len(tasks), e, 2) \
                    or np.any(n_blocks < 0):
                raise ValueError(f"'{h}' arrays of the wrong shape")
            for f, a in fields.items():
                if a.shape != shapes.get(f, (n_b,)) or a.dtype.kind != (
                        "i" if f in _INT_FIELDS else "f"):
                    raise ValueError(f"'{h}.{f}' has shape {a.shape} (dtype {a.dtype})")
            starts = np.concatenate([[0], np.cumsum(n_blocks)])
            self._halves[h] = (starts, points, fields)
        for k, rec in zip(self._tasks, self._records, strict=True):
            for h in HALVES:
                marked = rec.get(h) == _PLACEHOLDER
                has = h in self._halves and self._blocks(h, k) > 0
                if marked != has:
                    raise ValueError(f"task {k}: its record and the '{h}' arrays disagree")

    def _blocks(self, half: str, k: int) -> int:
        starts = self._halves[half][0]
        i = self._pos[k]
        return int(starts[i + 1] - starts[i])

    # ------------------------------------------------------------------ reading
    def indices(self) -> set[int]:
        """The packed tasks."""
        return set(self._tasks)

    def __contains__(self, k) -> bool:
        return int(k) in self._pos

    def __len__(self) -> int:
        return len(self._tasks)

    def block_sums(self, k: int, half: str = "sums") -> BlockSums | None:
        """Task ``k``'s partial sums (``half="sums_minus"``: of its -shear half, None if
        it has none)."""
        if half not in self._halves or self._blocks(half, k) == 0:
            return None
        starts, points, fields = self._halves[half]
        i = self._pos[int(k)]
        lo, hi = int(starts[i]), int(starts[i + 1])
        return BlockSums(points[i].copy(), *(fields[f][lo:hi].copy() for f in _BLOCK_FIELDS))

    def record(self, k: int) -> dict:
        """Task ``k``'s sums file as a dict, its ``sums`` (and ``sums_minus``) as
        :class:`~pqrshear.estimate.BlockSums`; KeyError if it is not packed."""
        rec = dict(self._records[self._pos[int(k)]])
        for h in HALVES:
            if h in rec:
                rec[h] = self.block_sums(k, h)
        return rec

    def task_text(self, k: int) -> bytes:
        """The exact bytes of task ``k``'s sums file."""
        rec = self.record(k)
        for h in HALVES:
            if h in rec:
                rec[h] = rec[h].to_dict()
        return task_text(rec)
