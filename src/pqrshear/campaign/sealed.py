"""The sealed partial sums of a finished campaign: only the jackknife groups' sums.

:func:`~pqrshear.campaign.summarize` merges the blocks of all tasks, in task order, into
at most ``estimate.max_jackknife_groups`` consecutive groups
(:meth:`~pqrshear.estimate.BlockSums.grouped`) and uses nothing finer.  A sealed campaign
(:func:`~pqrshear.campaign.seal_campaign`) keeps those group sums alone, as
``DIR/sealed.npz``, the container of :mod:`.packed` (a NumPy ``.npz``, each member
LZMA-compressed, fixed dates), holding:

==========================  ===============================================================
``format``                  1
``max_groups``              the number of groups it was sealed with
``task``                    (T,) the campaign's tasks, ``0 .. T-1``
``records``                 0-d str, JSON lines: each task's sums file with the value of
                            ``sums`` (and ``sums_minus``) replaced by ``"sealed"`` (task,
                            pairs, seed, configuration hash, timing)
``sums.n_blocks``           the blocks of all tasks before merging
``sums.points``             (E, 2)
``sums.sum_qp`` ...         every :class:`~pqrshear.estimate.BlockSums` field merged into
                            G groups (:meth:`~pqrshear.estimate.BlockSums.merged`):
                            ``sum_qp`` (G, E, 2), ``sum_curv`` (G, E, 2, 2), ``n_used``,
                            ``n_unusable`` (G, E), ``n_objects`` ... ``n_pairs`` (G,)
``sums_minus.*``            the same for the -shear half of a paired campaign
``views``                   V, the parts of the tasks kept besides all of them (0 unless
                            sealed for comparisons, ``compare_with``)
``view.I.task``             the tasks of part I (1 <= I <= V): those the campaign shares
                            with a campaign it is compared with
``view.I.sums.*`` ...       their blocks merged into jackknife groups, as above
==========================  ===============================================================

The group sums are the floats that ``summarize`` computes from the blocks (the same
``np.add.reduceat``), so every estimate from them, with the same ``max_groups``, is the
one from the blocks to the bit.  What is lost: each task's sums (its sums file cannot be
rebuilt, nor checked against the manifest), so a sealed campaign cannot be resumed,
extended or packed, gives no other number of groups (unless it had no more blocks than
groups), and cannot be compared with another campaign on a part of its tasks other than
the parts it was sealed with (each a few hundred kB).
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from ..errors import PqrshearValueError, SealError
from ..estimate import BlockSums
from ..estimate.sums import group_starts
from .packed import HALVES, load_checked, npz_bytes

__all__ = ["SealedSums", "TaskInfo", "seal_bytes", "SEAL_FILE", "SEAL_FORMAT", "UNSEAL_HINT"]

SEAL_FILE = "sealed.npz"
SEAL_FORMAT = 1
_PLACEHOLDER = "sealed"
_FIELDS = ("sum_qp", "sum_curv", "n_used", "n_unusable", "n_objects", "n_flagged",
           "n_rejected", "n_pairs")
_INT_FIELDS = _FIELDS[2:]
#: how a message says to get a sealed campaign's per-task sums back
UNSEAL_HINT = ("restore its per-task sums from version control (git checkout COMMIT~ -- "
               "DIR, COMMIT the change that sealed it: git log -1 -- DIR/sealed.npz), or run "
               "the campaign again in a new directory")


@dataclass(frozen=True)
class TaskInfo:
    """What a finished task's sums file says besides its sums."""

    index: int
    first_pair: int
    n_pairs: int
    timing: dict


def seal_bytes(texts: dict[int, bytes], max_groups: int, parts=()) -> bytes:
    """The sealed-sums file of a campaign's tasks ``{index: the bytes of its sums file}``.

    Parameters
    ----------
    texts : dict of int to bytes
        Every task's sums file, tasks ``0 .. T-1``.
    max_groups : int
        Jackknife groups at most (the campaign's ``estimate.max_jackknife_groups``).
    parts : sequence of sequences of int
        Parts of the tasks whose groups are kept too (the tasks shared with a campaign it
        is compared with).

    Returns
    -------
    bytes
        The ``.npz`` archive (see the module notes); the same ``texts`` give the same bytes.

    Raises
    ------
    SealError
        A text that is not the sums of its task, tasks missing, or tasks with different
        expansion points.
    """
    order = sorted(int(k) for k in texts)
    if not order or order != list(range(len(order))):
        raise SealError(f"tasks {order[:3]}...: a seal holds every task 0 .. T-1", value=order)
    records, halves = [], {h: {} for h in HALVES}
    for k in order:
        try:
            rec = json.loads(texts[k])
            if not isinstance(rec, dict) or int(rec["task"]) != k or "sums" not in rec:
                raise ValueError(f"it is not the sums of task {k}")
            for h in HALVES:
                if h in rec:
                    halves[h][k] = BlockSums.from_dict(rec[h])
                    rec[h] = _PLACEHOLDER
        except (ValueError, KeyError, TypeError, PqrshearValueError) as exc:
            raise SealError(f"task {k}: its sums do not read back ({exc}); nothing was sealed",
                            value=k) from None
        records.append(json.dumps(rec, separators=(",", ":"), allow_nan=False))
    arrays = {"format": np.array(SEAL_FORMAT, dtype=np.int64),
              "max_groups": np.array(int(max_groups), dtype=np.int64),
              "task": np.array(order, dtype=np.int64),
              "records": np.array("\n".join(records) + "\n")}
    views = [order] + [sorted({int(k) for k in part}) for part in parts]
    for v, tasks in enumerate(views):
        if not tasks or not set(tasks) <= set(order):
            raise SealError(f"a part of tasks {tasks[:3]}... that are not the campaign's",
                            value=tasks)
        prefix = "" if v == 0 else f"view.{v}."
        if v:
            arrays[f"{prefix}task"] = np.array(tasks, dtype=np.int64)
        for h, by_task in halves.items():
            if not by_task:
                continue
            if len(by_task) != len(order):
                raise SealError(f"only {len(by_task)} of {len(order)} tasks have '{h}'",
                                value=h)
            try:
                whole = BlockSums.concat([by_task[k] for k in tasks])
            except PqrshearValueError as exc:
                raise SealError(f"{exc}; one seal holds one campaign", value=h) from None
            merged = whole.merged(max_groups)
            arrays[f"{prefix}{h}.n_blocks"] = np.array(whole.n_blocks, dtype=np.int64)
            arrays[f"{prefix}{h}.points"] = whole.points
            for field in _FIELDS:
                arrays[f"{prefix}{h}.{field}"] = getattr(merged, field)
    arrays["views"] = np.array(len(views) - 1, dtype=np.int64)
    return npz_bytes(arrays)


class SealedSums:
    """A sealed campaign's group sums, read and checked whole on construction.

    Parameters
    ----------
    source : path-like or bytes
        The file, or its bytes (a seal being checked before it is written).
    name : str, optional
        What messages call it (default the path).

    Raises
    ------
    SealError
        The file cannot be read (truncated, altered: a CRC mismatch) or is inconsistent,
        naming it and what is wrong.
    """

    def __init__(self, source, name: str | None = None):
        load_checked(self, source, name, "sealed sums", SealError)

    def _load(self, arrays: dict) -> None:
        if int(arrays["format"]) != SEAL_FORMAT:
            raise ValueError(f"format {int(arrays['format'])}, this pqrshear reads "
                             f"{SEAL_FORMAT}")
        self.max_groups = int(arrays["max_groups"])
        tasks = np.asarray(arrays["task"])
        if tasks.ndim != 1 or tasks.dtype.kind != "i" or \
                not np.array_equal(tasks, np.arange(tasks.size)) or self.max_groups < 1:
            raise ValueError("'task' is not the tasks 0 .. T-1")
        self.tasks = [int(k) for k in tasks]
        lines = str(arrays["records"][()]).splitlines()
        if len(lines) != len(self.tasks):
            raise ValueError(f"{len(lines)} records for {len(self.tasks)} tasks")
        self.infos = []
        marks = {h: [] for h in HALVES}
        for k, line in zip(self.tasks, lines, strict=True):
            rec = json.loads(line)
            if not isinstance(rec, dict) or rec.get("task") != k:
                raise ValueError(f"the record of task {k} is not its own")
            for h in HALVES:
                marks[h].append(rec.get(h) == _PLACEHOLDER)
            self.infos.append(TaskInfo(k, int(rec.get("first_pair", -1)), int(rec["n_pairs"]),
                                       dict(rec.get("timing", {}))))
        #: {tasks: ({half: BlockSums of its groups}, {half: blocks before merging})}
        self._views = {}
        for v in range(int(arrays["views"]) + 1):
            prefix = "" if v == 0 else f"view.{v}."
            tasks = self.tasks if v == 0 else [int(k) for k in arrays[f"{prefix}task"]]
            if not tasks or tasks != sorted(set(tasks)) or not set(tasks) <= set(self.tasks):
                raise ValueError(f"'{prefix}task' is not a part of the tasks")
            halves, n_blocks = {}, {}
            for h in HALVES:
                has = f"{prefix}{h}.n_blocks" in arrays
                if marks[h] != [has] * len(self.tasks):
                    raise ValueError(f"the records and the '{prefix}{h}' arrays disagree")
                if has:
                    halves[h], n_blocks[h] = self._half(arrays, f"{prefix}{h}")
            if "sums" not in halves:
                raise ValueError(f"no '{prefix}sums' arrays")
            self._views[tuple(tasks)] = (halves, n_blocks)
        self.n_blocks = self._views[tuple(self.tasks)][1]

    def _half(self, arrays: dict, name: str) -> tuple[BlockSums, int]:
        """One half's group sums (members ``NAME.*``) and its blocks before merging."""
        n_blocks = int(arrays[f"{name}.n_blocks"])
        n_g = len(group_starts(n_blocks, self.max_groups))
        points = np.asarray(arrays[f"{name}.points"])
        e = points.shape[0] if points.ndim == 2 else -1
        if points.shape != (e, 2) or points.dtype.kind != "f":
            raise ValueError(f"'{name}.points' has shape {points.shape}")
        shapes = {"sum_qp": (n_g, e, 2), "sum_curv": (n_g, e, 2, 2),
                  "n_used": (n_g, e), "n_unusable": (n_g, e)}
        fields = {}
        for f in _FIELDS:
            a = np.asarray(arrays[f"{name}.{f}"])
            if a.shape != shapes.get(f, (n_g,)) or a.dtype.kind != (
                    "i" if f in _INT_FIELDS else "f"):
                raise ValueError(f"'{name}.{f}' has shape {a.shape} (dtype {a.dtype}) for "
                                 f"{n_g} groups")
            fields[f] = a
        return BlockSums(points, *(fields[f] for f in _FIELDS)), n_blocks

    # ------------------------------------------------------------------ reading
    def indices(self) -> set[int]:
        """The campaign's tasks (all of them)."""
        return set(self.tasks)

    @property
    def n_groups(self) -> int:
        """The jackknife groups kept (of all the tasks)."""
        return self._views[tuple(self.tasks)][0]["sums"].n_blocks

    def parts(self) -> list[list[int]]:
        """The parts of the tasks kept besides all of them."""
        return [list(t) for t in self._views if list(t) != self.tasks]

    def combined(self, indices, max_groups: int, where: str = ""):
        """The group sums of tasks ``indices`` (all of them, or a part it was sealed
        with) for estimates with ``max_groups`` groups: ``(sums, sums_minus or None,
        [TaskInfo])``.

        Raises
        ------
        SealError
            ``indices`` is not every task nor a kept part, or ``max_groups`` is not the
            number sealed with (where the seal merged blocks), naming ``where`` and the
            way out.
        """
        where = where or self.path
        indices = [int(k) for k in indices]
        view = self._views.get(tuple(indices))
        if view is None:
            kept = f" and {len(self._views) - 1} part(s) kept for comparisons" \
                if len(self._views) > 1 else ""
            raise SealError(f"{where} is sealed: it keeps the sums of all its "
                            f"{len(self.tasks)} tasks{kept} merged into jackknife groups, "
                            f"not of these {len(indices)}; to use them, {UNSEAL_HINT}",
                            value=where)
        halves, n_blocks = view
        merged = halves["sums"].n_blocks < n_blocks["sums"]
        if merged and int(max_groups) != self.max_groups:
            raise SealError(f"{where} is sealed with {self.max_groups} jackknife groups and "
                            f"gives no other number (asked for {max_groups}); for another, "
                            f"{UNSEAL_HINT}", value=max_groups)
        info = {t.index: t for t in self.infos}
        return halves["sums"], halves.get("sums_minus"), [info[k] for k in indices]
