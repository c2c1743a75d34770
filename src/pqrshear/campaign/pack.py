"""Packing a campaign's sums files into one file (``DIR/sums.npz``, :mod:`.packed`).

:func:`pack_campaign` folds every sums file (``sums/task-K.json``) and the tasks of an
earlier pack into a new pack, and only when it has checked it removes the files:

1. every done task of the manifest must have its sums (a file or in the earlier pack), and
   every file and packed task must match the checksum the manifest recorded for its sums
   file (or, without one, read back as the sums of its task of the plan); else it
   refuses, naming the file;
2. the new pack, read back, rebuilds every task's sums file byte for byte;
3. the summary from the new pack alone equals the one from the files it replaces, and
   reproduces the committed ``summary.json`` (when there is one) to 1e-12;
4. then the pack is written atomically, read back from the disk, and the files it holds
   are removed.

A failure at any step leaves the directory as it was.  The campaign's lock is held
throughout, so a running campaign is never packed.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass

import numpy as np

from ..errors import PackError, RunError, SealError
from ..io import atomic_write_bytes
from ..runtime.workdir import expand_ranges
from .packed import PackedSums, pack_bytes
from .sealed import SEAL_FILE, UNSEAL_HINT
from .store import CampaignDir
from .summary import SUMMARY_FILE, TIMING_KEYS, summarize

__all__ = ["pack_campaign", "PackReport", "summary_differences"]

#: the keys of a summary (and of each of its ``by_expand`` entries) compared to 1e-12
RESULT_KEYS = ("shear", "shear_err", "m", "m_err", "c", "c_err")


@dataclass(frozen=True)
class PackReport:
    """What :func:`pack_campaign` did.

    Attributes
    ----------
    path : str
        The campaign directory.
    n_tasks : int
        Tasks in the pack.
    n_files : int
        Sums files folded in (removed unless ``dry_run``).
    file_bytes : int
        Their size.
    pack_bytes : int
        The pack's size.
    summary_checked : bool
        The committed ``summary.json`` was reproduced (False: the directory has none).
    written : bool
        The pack was written and the files removed (False for ``dry_run`` or nothing to do).
    """

    path: str
    n_tasks: int
    n_files: int
    file_bytes: int
    pack_bytes: int
    summary_checked: bool
    written: bool


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _gather(store: CampaignDir) -> tuple[dict[int, bytes], list[int]]:
    """Every task's sums file bytes (files and the earlier pack) and the tasks with a file;
    PackError naming a missing, altered or unreadable one."""
    man = store.manifest()
    old = store.packed()
    files = sorted(store.task_files())
    texts = {}
    if old is not None:
        store.verify_packed()  # against the manifest's checksums of the sums files
        texts = {k: old.task_text(k) for k in sorted(old.indices())}
    plan = {t.index: t for t in store.tasks()}
    for k in files:
        path = store.sums_path(k)
        with open(path, "rb") as fh:
            text = fh.read()
        want = store.checksums.get(k, {}).get(store.sums_key(k))
        if want is not None and _sha256(text) != want:
            raise PackError(f"{path} does not match its checksum in the manifest; run the "
                            "campaign again (it redoes that task), then pack", value=path)
        if want is None:
            try:
                rec = store.read_task(k)
            except RunError as exc:
                raise PackError(f"{exc}; nothing was packed", value=path) from None
            task = plan.get(k)
            if task is not None and (rec.index != k or rec.n_pairs != task.n_pairs):
                raise PackError(f"{path} holds pairs {rec.first_pair}+{rec.n_pairs}, its task "
                                f"of the plan {task.first_pair}+{task.n_pairs}; run the "
                                "campaign again, then pack", value=path)
        if k in texts and texts[k] != text:
            raise PackError(f"{path} differs from task {k} in {store.pack_path}; remove the "
                            "one that is wrong (run the campaign again to check the file)",
                            value=path)
        texts[k] = text
    missing = sorted(expand_ranges(man.get("done", [])) - set(texts))
    if missing:
        names = ", ".join(os.path.relpath(store.sums_path(k), store.path) for k in missing[:5])
        raise PackError(f"{store.path}: the manifest has {len(missing)} done task(s) without "
                        f"partial sums ({names}{' ...' if len(missing) > 5 else ''}); run the "
                        "campaign again (it redoes them), then pack", value=missing)
    return texts, files


def summary_differences(new: dict, old: dict, tol: float = 1e-12) -> list[str]:
    """Where summary ``new`` does not reproduce ``old``.

    The shear, m and c with their errors (at the top and for every expansion of
    ``old["by_expand"]``) to ``tol`` absolute, every other key of ``old`` (timings and
    ``by_expand`` aside) equal, its floats to ``tol`` relative.

    Returns
    -------
    list of str
        One line per difference (empty: reproduced).
    """
    out = []

    def floats(x):
        return np.array([np.nan if v is None else v for v in x], dtype=float)

    def results(a, b, where):
        for key in RESULT_KEYS:
            x, y = floats(a.get(key, [])), floats(b[key])
            if x.shape != y.shape or not np.array_equal(np.isnan(x), np.isnan(y)) \
                    or np.any(np.abs(x - y)[~np.isnan(y)] > tol):
                out.append(f"{where}{key}: {a.get(key)} != {b[key]}")

    def same(a, b, where):
        if isinstance(b, dict):
            if not isinstance(a, dict) or a.keys() != b.keys():
                out.append(f"{where}: keys differ")
                return
            for k in b:
                same(a[k], b[k], f"{where}.{k}")
        elif isinstance(b, list):
            if not isinstance(a, list) or len(a) != len(b):
                out.append(f"{where}: lengths differ")
                return
            for i, (x, y) in enumerate(zip(a, b, strict=True)):
                same(x, y, f"{where}[{i}]")
        elif isinstance(b, float) and not isinstance(a, bool) and isinstance(a, int | float):
            if not abs(a - b) <= tol * max(1.0, abs(b)):
                out.append(f"{where}: {a} != {b}")
        elif a != b:
            out.append(f"{where}: {a!r} != {b!r}")

    results(new, old, "")
    for name, est in old.get("by_expand", {}).items():
        results(new.get("by_expand", {}).get(name, {}), est, f"by_expand.{name}.")
    for key, value in old.items():
        if key in TIMING_KEYS or key == "by_expand" or isinstance(value, float):
            continue
        if key not in new:
            out.append(f"{key}: missing")
        else:
            same(new[key], value, key)
    return out


def _summary_or_error(store: CampaignDir) -> dict | str:
    try:
        return summarize(store, write=False)
    except RunError as exc:
        return f"error: {exc.message.replace(store.path, 'DIR')}"


def pack_campaign(path, dry_run: bool = False) -> PackReport:
    """Pack the sums files of a campaign into ``DIR/sums.npz``, checked, then remove them.

    Parameters
    ----------
    path : path-like
        Campaign directory (packed or not; a packed one grown since is packed again).
    dry_run : bool
        Check everything but write and remove nothing.

    Returns
    -------
    PackReport

    Raises
    ------
    PackError
        A sums file is missing, altered or unreadable, or the pack would not reproduce the
        files or the summary (naming what); the directory is left as it was.
    SealError
        The campaign is sealed (:mod:`.seal`): it has no per-task sums.
    RunError
        Not a campaign, or another run holds its lock.
    """
    store = CampaignDir(path)
    store.manifest()
    if store.sealed() is not None:
        raise SealError(f"{store.path} is sealed ({SEAL_FILE} keeps only its jackknife "
                        f"groups' sums): there are no per-task sums to pack; {UNSEAL_HINT}",
                        value=store.path)
    store.lock()
    try:
        texts, files = _gather(store)
        file_bytes = sum(os.path.getsize(store.sums_path(k)) for k in files)
        old_size = os.path.getsize(store.pack_path) if store.packed() is not None else 0
        summary_path = os.path.join(store.path, SUMMARY_FILE)
        checked = os.path.isfile(summary_path)
        if not files:
            return PackReport(store.path, len(texts), 0, 0, old_size, False, False)
        data = pack_bytes(texts)
        new = PackedSums(data, name=f"the new {store.pack_path}")
        for k, text in texts.items():
            if new.task_text(k) != text:
                raise PackError(f"{store.pack_path}: task {k} does not round-trip through the "
                                "pack; nothing was written", value=k)
        before = _summary_or_error(store)
        after = _summary_or_error(CampaignDir(store.path, packed=new))
        if json.dumps(before) != json.dumps(after):  # NaN-safe, exact
            raise PackError(f"{store.path}: the summary from the pack differs from the one "
                            "from the files; nothing was written", value=store.path)
        if checked:
            with open(summary_path, encoding="utf-8") as fh:
                committed = json.load(fh)
            diff = (["the sums give no summary: " + after] if isinstance(after, str)
                    else summary_differences(after, committed))
            if diff:
                raise PackError(f"{summary_path} is not reproduced by the partial sums "
                                f"({'; '.join(diff[:3])}); run `pqrshear summarize "
                                f"{store.path}` if the campaign grew since, then pack; "
                                "nothing was written", value=diff)
        if dry_run:
            return PackReport(store.path, len(texts), len(files), file_bytes, len(data),
                              checked, False)
        atomic_write_bytes(store.pack_path, data)
        with open(store.pack_path, "rb") as fh:
            if fh.read() != data:
                raise PackError(f"{store.pack_path} does not read back as written; the sums "
                                "files are kept", value=store.pack_path)
        PackedSums(store.pack_path)
        for k in files:
            os.unlink(store.sums_path(k))
        try:
            os.rmdir(store.sums_dir)
        except OSError:
            pass
        return PackReport(store.path, len(texts), len(files), file_bytes, len(data),
                          checked, True)
    finally:
        store.unlock()
