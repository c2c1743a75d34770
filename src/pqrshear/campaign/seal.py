"""Sealing a finished campaign: its per-task sums replaced by its jackknife groups' sums.

:func:`seal_campaign` writes ``DIR/sealed.npz`` (:mod:`.sealed`) and only when it has
checked it removes the per-task sums (``sums/task-K.json`` and ``sums.npz``):

1. the campaign must be finished (every task of its plan done, none beyond it) and have a
   ``summary.json``; every sums file and packed task must match the checksum the manifest
   recorded for it (as :func:`~pqrshear.campaign.pack_campaign` checks);
2. the summary from the seal alone must equal the one from the per-task sums (every
   float, to the bit, timings included) and reproduce ``summary.json`` to 1e-12 (the
   shear, m, c and their errors; every count exactly);
3. with ``compare_with``, the seal also keeps the groups of the tasks the campaign shares
   with each campaign named (a comparison's part, :func:`~pqrshear.campaign.shared_tasks`),
   and :func:`~pqrshear.campaign.compare_campaigns` of the two from the seal must equal
   the one from the per-task sums (every float);
4. then the seal is written atomically, read back from the disk, and the per-task sums
   are removed.

A failure at any step leaves the directory as it was.  The campaign's lock is held
throughout.  Sealing a sealed campaign checks its seal against ``summary.json`` again and
changes nothing; one interrupted before it removed the per-task sums is finished (the
same sums give the same seal, byte for byte).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass

from ..errors import SealError
from ..io import atomic_write_bytes
from .pack import _gather, _summary_or_error, summary_differences
from .paired import compare_campaigns, shared_tasks
from .sealed import SealedSums, seal_bytes
from .store import CampaignDir
from .summary import SUMMARY_FILE

__all__ = ["seal_campaign", "SealReport"]


@dataclass(frozen=True)
class SealReport:
    """What :func:`seal_campaign` did.

    Attributes
    ----------
    path : str
        The campaign directory.
    n_tasks : int
        Tasks sealed.
    n_blocks : int
        Their blocks (of the +shear half).
    n_groups : int
        The jackknife groups kept (of all the tasks).
    n_parts : int
        Parts of the tasks kept besides, for comparisons.
    n_files : int
        Per-task sums files removed (``sums/task-K.json`` and ``sums.npz``; would be, for
        ``dry_run``).
    removed_bytes : int
        Their size.
    seal_bytes : int
        The seal's size.
    written : bool
        The seal was written (or finished) and the per-task sums removed (False for
        ``dry_run`` or an already sealed campaign).
    """

    path: str
    n_tasks: int
    n_blocks: int
    n_groups: int
    n_parts: int
    n_files: int
    removed_bytes: int
    seal_bytes: int
    written: bool


def _committed_summary(store: CampaignDir) -> dict:
    path = os.path.join(store.path, SUMMARY_FILE)
    try:
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    except FileNotFoundError:
        raise SealError(f"{store.path} has no {SUMMARY_FILE} to check a seal against; run "
                        f"`pqrshear summarize {store.path}`, then seal", value=path) from None
    except (OSError, ValueError) as exc:
        raise SealError(f"{path} is unreadable ({exc}); nothing was sealed",
                        value=path) from None


def _check_reproduces(store: CampaignDir, seal: SealedSums, committed: dict) -> dict:
    """The summary from ``seal`` alone; SealError unless it reproduces ``committed``."""
    summary = _summary_or_error(CampaignDir(store.path, sealed=seal))
    diff = (["the seal gives no summary: " + summary] if isinstance(summary, str)
            else summary_differences(summary, committed))
    if diff:
        raise SealError(f"{os.path.join(store.path, SUMMARY_FILE)} is not reproduced by "
                        f"{seal.path} ({'; '.join(diff[:3])}); nothing was removed",
                        value=diff)
    return summary


def seal_campaign(path, dry_run: bool = False, compare_with=()) -> SealReport:
    """Seal a finished campaign: keep only its jackknife groups' sums, checked.

    Parameters
    ----------
    path : path-like
        Campaign directory (finished, with its ``summary.json``; packed or not).
    dry_run : bool
        Check everything but write and remove nothing.
    compare_with : sequence of path-like
        Campaigns it is compared with on a part of its tasks: the groups of the tasks it
        shares with each are kept too (checked by comparing the two).

    Returns
    -------
    SealReport

    Raises
    ------
    SealError
        Not finished, no ``summary.json``, or the seal would not reproduce it (naming
        what); a sums file missing or altered (a PackError); the directory is left as it
        was.
    RunError
        Not a campaign, or another run holds its lock.
    """
    store = CampaignDir(path, sealed=False)  # the per-task sums, whatever lies beside
    store.manifest()
    store.lock()
    try:
        committed = _committed_summary(store)
        cfg = store.config()
        n_tasks = len(store.tasks(cfg))
        max_groups = int(cfg.estimate.max_jackknife_groups)
        old = SealedSums(store.seal_path) if os.path.isfile(store.seal_path) else None
        files = sorted(store.task_files())
        packed = os.path.isfile(store.pack_path)
        if old is not None and not files and not packed:  # sealed already: check it
            return _recheck(store, old, committed, compare_with, max_groups)
        texts, _ = _gather(store)
        _require_finished(store, texts, n_tasks)
        parts = _shared_parts(store, compare_with, n_tasks)
        data = seal_bytes(texts, max_groups, parts)
        new = SealedSums(data, name=f"the new {store.seal_path}")
        _verify(store, new, committed, compare_with, max_groups)
        if old is not None and open(store.seal_path, "rb").read() != data:
            raise SealError(f"{store.seal_path} differs from the seal of the per-task sums "
                            "beside it; remove the one that is wrong", value=store.seal_path)
        removed = [store.sums_path(k) for k in files] + ([store.pack_path] if packed else [])
        removed_bytes = sum(os.path.getsize(p) for p in removed)
        report = SealReport(store.path, n_tasks, new.n_blocks["sums"], new.n_groups,
                            len(parts), len(removed), removed_bytes, len(data), not dry_run)
        if not dry_run:
            _write(store, data, write=old is None, removed=removed)
        return report
    finally:
        store.unlock()


def _recheck(store, old, committed, compare_with, max_groups) -> SealReport:
    """A sealed campaign sealed again: check it, change nothing."""
    _check_reproduces(store, old, committed)
    for other in compare_with:  # a part it does not keep: SealError
        compare_campaigns(CampaignDir(store.path, sealed=old), other, max_groups=max_groups)
    return SealReport(store.path, len(old.tasks), old.n_blocks["sums"], old.n_groups,
                      len(old.parts()), 0, 0, os.path.getsize(store.seal_path), False)


def _require_finished(store, texts, n_tasks) -> None:
    beyond = sorted(k for k in texts if k >= n_tasks)
    missing = sorted(set(range(n_tasks)) - set(texts))
    if missing or beyond:
        why = (f"{n_tasks - len(missing)} of its {n_tasks} tasks are done" if missing
               else f"it holds tasks beyond its plan ({beyond[:3]})")
        raise SealError(f"{store.path} is not finished ({why}); only a finished "
                        "campaign can be sealed: run it to the end, then seal",
                        value=missing or beyond)


def _shared_parts(store, compare_with, n_tasks) -> list:
    """The task lists shared with each campaign it is compared with (other than all)."""
    parts = []
    for other in compare_with:
        part = shared_tasks(store, other)
        if not part:
            raise SealError(f"{store.path} shares no finished task with {other}; "
                            "nothing was sealed", value=other)
        if part != list(range(n_tasks)) and part not in parts:
            parts.append(part)
    return parts


def _verify(store, new, committed, compare_with, max_groups) -> None:
    """The seal gives the committed summary, the per-task sums' summary exactly, and the
    same comparisons; else SealError (nothing written)."""
    before = _summary_or_error(store)
    after = _check_reproduces(store, new, committed)
    if json.dumps(before) != json.dumps(after):  # NaN-safe, exact
        raise SealError(f"{store.path}: the summary from the seal differs from the one "
                        "from the per-task sums; nothing was written", value=store.path)
    sealed_view = CampaignDir(store.path, sealed=new)
    for other in compare_with:
        a = compare_campaigns(store, other, max_groups=max_groups)
        b = compare_campaigns(sealed_view, other, max_groups=max_groups)
        if json.dumps(a) != json.dumps(b):
            raise SealError(f"{store.path}: its comparison with {other} from the seal "
                            f"differs from the one from the per-task sums ({b} != {a}); "
                            "nothing was written", value=other)


def _write(store, data, write: bool, removed) -> None:
    """Write the seal (unless it is there already), read it back, then remove the sums."""
    if write:
        atomic_write_bytes(store.seal_path, data)
    with open(store.seal_path, "rb") as fh:
        if fh.read() != data:
            os.unlink(store.seal_path)
            raise SealError(f"{store.seal_path} did not read back as written (removed); "
                            "the per-task sums are kept", value=store.seal_path)
    for p in removed:
        os.unlink(p)
    try:
        os.rmdir(store.sums_dir)
    except OSError:
        pass
