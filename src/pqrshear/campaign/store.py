"""The campaign directory: layout, manifest, verified done markers, resume and extension.

Layout::

    DIR/config.yaml            the resolved configuration (human-readable copy)
    DIR/manifest.json          format, science hash, config, plan breaks, done and failed
                               tasks, checksums of every done task's files
    DIR/catalogs/task-K.fits   one FITS catalog per task (written atomically): CATALOG
                               (one row per object), EXPAND (expansion shears), CONFIG
                               (the science configuration as JSON)
    DIR/sums/task-K.json       its partial sums and timing: the task's *done marker*
    DIR/sums.npz               the sums files of finished tasks packed into one file
                               (:mod:`.packed`, :func:`~pqrshear.campaign.pack_campaign`)
    DIR/sealed.npz             instead of the two above in a sealed campaign: the sums of
                               its jackknife groups only (:mod:`.sealed`,
                               :func:`~pqrshear.campaign.seal_campaign`)
    DIR/summary.json           written by :func:`~pqrshear.campaign.summarize`

A task is done when its sums file exists and verifies (:mod:`pqrshear.runtime.workdir`):
it is written after the catalog, so after ``kill -9`` every task either has both files or
is run again; on every start a sums file that does not read back, or a file that does not
match its checksum, is removed, reported and run again.  Catalogs may be deleted: a
campaign copied as its small files alone (manifest, config and ``sums/``) resumes,
summarises and extends without re-running its finished tasks.

A packed task is done as a task with a sums file is, and reads the same: a task's sums
are read from its file if it has one, else from ``sums.npz``.  A resumed or grown packed
campaign writes its new tasks as files (pack it again to fold them in).  On every start
each packed task's sums must rebuild the bytes of its sums file that the manifest
recorded; a pack that does not is a :class:`~pqrshear.errors.PackError` naming it (a pack
is never removed or rewritten by a run).

A sealed campaign reads its tasks' sums together (:meth:`CampaignDir.combined_sums`), never
one task's (:meth:`CampaignDir.read_task` refuses); it cannot be resumed or extended
(:meth:`CampaignDir.prepare` refuses, naming the way out).  A directory with both a seal
and per-task sums (a seal interrupted before it removed them) is refused until
``pqrshear seal`` finishes it.

Rules for an existing directory: the science hash (:meth:`~pqrshear.config.Config.hash`)
must match, else the run is refused naming the keys that differ; a larger ``sim.n_pairs``
extends the campaign only when asked (``extend``: the size was given explicitly),
keeping every finished task (:mod:`pqrshear.campaign.plan`); otherwise the campaign is
resumed at its own size.  A lock keeps two runs out of one directory.  A manifest that
cannot be read is rebuilt from ``config.yaml`` and the sums files when they agree with
the request.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from dataclasses import dataclass

from ..config import EXECUTOR_KEYS, Config, stored_config
from ..config.schema import read_yaml
from ..errors import ConfigError, PackError, PqrshearValueError, RunError, SealError
from ..estimate import BlockSums
from ..io import atomic_write_json, atomic_write_text, write_catalog
from ..io.columns import describe_columns
from ..runtime.workdir import WorkDir, diff_keys, expand_ranges
from .packed import PACK_FILE, PackedSums
from .plan import Task, check_task_count, plan_tasks
from .sealed import SEAL_FILE, UNSEAL_HINT, SealedSums, TaskInfo
from .task import TaskOutput

__all__ = ["CampaignDir", "TaskRecord", "MANIFEST", "FORMAT"]

MANIFEST = "manifest.json"
FORMAT = 1
_TASK_RE = re.compile(r"^task-(\d{6,})\.(json|fits)$")


@dataclass(frozen=True)
class TaskRecord:
    """A finished task's partial sums as read back from its sums file."""

    index: int
    first_pair: int
    n_pairs: int
    sums: BlockSums
    timing: dict
    sums_minus: BlockSums | None = None


_UNREAD = object()


class CampaignDir(WorkDir):
    """A campaign directory (see the module notes for the layout and the rules).

    Parameters
    ----------
    path : path-like
    packed : PackedSums, optional
        Read the packed sums from this instead of ``DIR/sums.npz``, and no sums file: a
        view of a pack being checked before it replaces them (:mod:`.pack`).
    sealed : SealedSums or False, optional
        Read the campaign from this seal alone (a seal being checked before it replaces
        the per-task sums, :mod:`.seal`); False: ignore ``DIR/sealed.npz`` (the per-task
        sums of a campaign being sealed).  Default: ``DIR/sealed.npz`` if there is one.
    """

    required_keys = ("config",)

    def __init__(self, path, packed: PackedSums | None = None,
                 sealed: SealedSums | bool | None = None):
        super().__init__(path, FORMAT, "campaign", unit="task")
        self.catalog_dir = os.path.join(self.path, "catalogs")
        self.sums_dir = os.path.join(self.path, "sums")
        self.pack_path = os.path.join(self.path, PACK_FILE)
        self.breaks: list[int] = []
        self.config_: Config | None = None
        self.seal_path = os.path.join(self.path, SEAL_FILE)
        self._read_files = packed is None and not isinstance(sealed, SealedSums)
        self._packed = _UNREAD if packed is None else packed
        self._sealed = _UNREAD if sealed is None else (sealed or None)

    def is_fresh(self) -> bool:
        """True when the directory holds nothing but what a start that never finished a
        task leaves: dot files, empty folders and its ``config.yaml`` (a start stopped
        before its manifest was written)."""
        if not os.path.isdir(self.path):
            return True
        for root, _dirs, files in os.walk(self.path):
            top = os.path.abspath(root) == os.path.abspath(self.path)
            if any(not f.startswith(".") and not (top and f == "config.yaml") for f in files):
                return False
        return True

    # ------------------------------------------------------------------ reading
    def manifest(self) -> dict:
        """The manifest as a dict; RunError if missing or corrupt."""
        man = self.read_manifest()
        if man is None:
            raise RunError(f"{self.path} is not a pqrshear campaign (no {MANIFEST})",
                           value=self.path)
        self.breaks = [int(b) for b in man.get("breaks", [])]
        return man

    def config(self) -> Config:
        """The campaign's configuration as stored in the manifest."""
        return stored_config(self.manifest()["config"])

    def catalog_path(self, task: Task | int) -> str:
        k = task.index if isinstance(task, Task) else int(task)
        return os.path.join(self.catalog_dir, f"task-{k:06d}.fits")

    def sums_path(self, task: Task | int) -> str:
        k = task.index if isinstance(task, Task) else int(task)
        return os.path.join(self.sums_dir, f"task-{k:06d}.json")

    def _present(self, folder, ext):
        try:
            names = os.listdir(folder)
        except FileNotFoundError:
            return set()
        out = set()
        for name in names:
            m = _TASK_RE.match(name)
            if m and m.group(2) == ext:
                out.add(int(m.group(1)))
        return out

    def packed(self) -> PackedSums | None:
        """The packed sums (``DIR/sums.npz``, read once), None without; PackError if it
        cannot be read."""
        if self._packed is _UNREAD:
            self._packed = PackedSums(self.pack_path) if os.path.isfile(self.pack_path) \
                else None
        return self._packed

    def sealed(self) -> SealedSums | None:
        """The sealed sums (``DIR/sealed.npz``, read once), None for a campaign that is not
        sealed; SealError if it cannot be read, or if per-task sums lie beside it."""
        if self._sealed is _UNREAD:
            self._sealed = SealedSums(self.seal_path) if os.path.isfile(self.seal_path) \
                else None
            if self._sealed is not None and (self._present(self.sums_dir, "json")
                                             or os.path.isfile(self.pack_path)):
                self._sealed = _UNREAD
                raise SealError(f"{self.path} holds both {SEAL_FILE} and per-task sums "
                                f"(sums/ or sums.npz): run `pqrshear seal {self.path}` to "
                                f"finish sealing it, or remove {SEAL_FILE} to read the "
                                "per-task sums", value=self.path)
        return self._sealed

    def _refuse_sealed(self, what: str) -> None:
        """SealError if the campaign is sealed: ``what`` needs its per-task sums."""
        if self._sealed is not None and (self._sealed is not _UNREAD
                                         or os.path.isfile(self.seal_path)):
            raise SealError(f"{self.path} is sealed ({SEAL_FILE} keeps only its jackknife "
                            f"groups' sums): {what}; {UNSEAL_HINT}", value=self.path)

    def task_files(self) -> set[int]:
        """Tasks with a sums file."""
        return self._present(self.sums_dir, "json") if self._read_files else set()

    def done_indices(self) -> set[int]:
        """Tasks with a sums file or packed sums (verified by :meth:`prepare` when a run
        starts)."""
        sealed = self.sealed()
        if sealed is not None:
            return sealed.indices()
        packed = self.packed()
        return self.task_files() | (packed.indices() if packed is not None else set())

    def _packed_only(self, index: int) -> bool:
        """Task ``index`` is read from the pack (it has no sums file)."""
        packed = self.packed()
        return packed is not None and index in packed and not (
            self._read_files and os.path.isfile(self.sums_path(index)))

    def task_text(self, index: int) -> bytes:
        """The bytes of task ``index``'s sums file (rebuilt from the pack for a packed
        task); OSError if it has none, SealError for a sealed campaign."""
        self._refuse_sealed(f"the sums file of task {index} cannot be rebuilt")
        if self._packed_only(index):
            return self.packed().task_text(index)
        with open(self.sums_path(index), "rb") as fh:
            return fh.read()

    def tasks(self, config: Config | None = None) -> list[Task]:
        """The plan of the campaign (from ``config`` or the stored configuration)."""
        cfg = config or self.config()
        return plan_tasks(cfg.sim.n_pairs, cfg.run.pairs_per_task, self.breaks)

    def read_task(self, index: int) -> TaskRecord:
        """The partial sums of one finished task (RunError naming the file if unreadable;
        SealError for a sealed campaign, which keeps no task's sums)."""
        self._refuse_sealed(f"the partial sums of task {index} are not kept")
        if self._packed_only(index):
            return self._record(self.packed().record(index))
        path = self.sums_path(index)
        try:
            with open(path, encoding="utf-8") as fh:
                return self._record(json.load(fh))
        except (OSError, ValueError, KeyError, TypeError, PqrshearValueError) as exc:
            raise RunError(f"{path}: unreadable partial sums ({exc}); run the campaign "
                           "again to redo this task", value=path) from None

    def combined_sums(self, indices, max_groups: int):
        """The partial sums of tasks ``indices`` stacked in that order, for estimates with
        at most ``max_groups`` jackknife groups.

        Returns
        -------
        sums : BlockSums
            The blocks of the tasks (of a sealed campaign: its jackknife groups, which give
            the same estimates with ``max_groups``).
        sums_minus : BlockSums or None
            The same of the -shear halves (None unless every task has one).
        tasks : list of TaskInfo
            What each task's sums file says besides its sums (pairs, timing).

        Raises
        ------
        RunError
            A task's sums cannot be read; SealError for a sealed campaign asked for a part
            of its tasks or another ``max_groups``.
        """
        sealed = self.sealed()
        if sealed is not None:
            return sealed.combined(indices, max_groups, where=self.path)
        records = [self.read_task(k) for k in indices]
        sums = BlockSums.concat([r.sums for r in records])
        minus = (BlockSums.concat([r.sums_minus for r in records])
                 if all(r.sums_minus is not None for r in records) else None)
        return sums, minus, [TaskInfo(r.index, r.first_pair, r.n_pairs, r.timing)
                             for r in records]

    @staticmethod
    def _record(d: dict) -> TaskRecord:
        """A sums file's dict (its sums as dicts or, from a pack, as BlockSums)."""
        def sums(v):
            return v if isinstance(v, BlockSums) else BlockSums.from_dict(v)

        minus = d.get("sums_minus")
        return TaskRecord(int(d["task"]), int(d.get("first_pair", -1)), int(d["n_pairs"]),
                          sums(d["sums"]), dict(d.get("timing", {})),
                          None if minus is None else sums(minus))

    # ------------------------------------------------------------------ preparing
    def prepare(self, config: Config, extend: bool = False) -> Config:
        """Create the directory for ``config``, or check it against an existing campaign.

        Parameters
        ----------
        config : Config
        extend : bool
            Grow the campaign to ``config.sim.n_pairs`` if that is larger (the size was
            given explicitly).  Otherwise an existing campaign is resumed at its own size.

        Returns
        -------
        Config
            The configuration to run (``sim.n_pairs`` may be the campaign's own).

        Raises
        ------
        RunError
            The directory holds another campaign (naming the keys that differ), is not a
            campaign, is not writable, or is locked by another run.
        ConfigError
            ``extend`` with a ``sim.n_pairs`` smaller than the campaign's.
        """
        if os.path.exists(self.path) and not os.path.isdir(self.path):
            raise RunError(f"{self.path} exists and is not a directory", value=self.path)
        if os.path.isfile(self.seal_path):
            self._sealed = _UNREAD
            self._refuse_sealed("it cannot be resumed or extended")
        check_task_count(config.sim.n_pairs, config.run.pairs_per_task)  # before any file
        man = self._manifest_or_rebuild(config)
        if man is not None:
            self._check_compatible(man, config)
            old = int(man["config"]["sim"]["n_pairs"])
            new = config.sim.n_pairs
            if new < old and extend:
                raise ConfigError(f"config key 'sim.n_pairs': the campaign in {self.path} "
                                  f"has {old} pairs and cannot shrink; got {new}",
                                  value=new, key="sim.n_pairs")
            if new != old and not (extend and new > old):
                if new > old:
                    self.notes.append(f"the campaign holds {old} pairs; resuming at that size "
                                      f"(give sim.n_pairs={new} explicitly to extend it)")
                config = config.replace({"sim.n_pairs": old})
            elif new > old and old % config.run.pairs_per_task:
                self.breaks.append(old)  # keep the short last task (see .plan)
            self.lock()
        else:
            if not self.is_fresh():
                raise RunError(f"{self.path} is not empty and holds no {MANIFEST}; choose a "
                               "new directory", value=self.path)
            try:
                os.makedirs(self.path, exist_ok=True)
            except OSError as exc:
                raise RunError(f"cannot create {self.path}: {exc.strerror or exc}",
                               value=self.path) from None
            self.lock()
        try:
            os.makedirs(self.catalog_dir, exist_ok=True)
            os.makedirs(self.sums_dir, exist_ok=True)
            self.remove_temporaries(self.catalog_dir, self.sums_dir)
            self.config_ = config
            self.verify_done(self.done_indices(), self._files_of, self._check_task,
                             self._remove_task)
            self.verify_packed()
            atomic_write_text(os.path.join(self.path, "config.yaml"), config.to_yaml())
            self.write_manifest(config)
        except OSError as exc:
            self.unlock()
            raise RunError(f"cannot write in {self.path}: {exc.strerror or exc}",
                           value=self.path) from None
        except BaseException:
            self.unlock()
            raise
        return config

    def _manifest_or_rebuild(self, config: Config) -> dict | None:
        try:
            man = self.manifest() if self.exists() else None
        except RunError as exc:
            if exc.value != "corrupt":
                raise
            man = self._rebuilt_manifest(config, str(exc))
            if man is None:
                raise RunError(f"{exc}; it cannot be rebuilt from config.yaml and the sums "
                               "files (they are missing or belong to another configuration)",
                               value=self.path) from None
            return man
        if man is None and os.path.isfile(os.path.join(self.path, "config.yaml")) \
                and self.done_indices():
            man = self._rebuilt_manifest(config, f"{self.path} has no {MANIFEST}")
        return man

    def _rebuilt_manifest(self, config: Config, why: str) -> dict | None:
        """A manifest rebuilt from config.yaml and the sums files, if they fit ``config``."""
        try:
            data = read_yaml(os.path.join(self.path, "config.yaml"))
            if not isinstance(data, dict):
                return None
            # keys added since it was written take the value of that time, not today's
            stored = stored_config(data)
        except ConfigError:
            return None
        if stored.hash() != config.hash():
            return None
        firsts = []
        for k in sorted(self.done_indices()):
            try:
                rec = self.read_task(k)
            except RunError:
                continue
            firsts.append((rec.first_pair, rec.n_pairs))
        ppt = stored.run.pairs_per_task
        self.breaks = sorted({fp + n for fp, n in firsts if (fp + n) % ppt
                              and fp + n < stored.sim.n_pairs})
        self.failed, self.checksums = {}, {}
        self.notes.append(f"{why}; rebuilt it from config.yaml and the sums files")
        return {"format": FORMAT, "config_hash": stored.hash(), "config": stored.to_dict(),
                "breaks": self.breaks}

    def _check_compatible(self, man: dict, config: Config) -> None:
        if man.get("config_hash") != config.hash():
            stored = stored_config(man.get("config", {})).to_dict()
            new = config.to_dict()
            keys = [k for k in diff_keys(stored, new) if k not in EXECUTOR_KEYS]
            raise RunError(
                f"{self.path} holds a campaign with a different configuration "
                f"(differs in: {', '.join(keys) or 'pqrshear format'}); use a new directory "
                "or the same configuration", value=keys)

    # ------------------------------------------------------------------ task files
    def _files_of(self, k: int) -> list[str]:
        return [p for p in (self.catalog_path(k), self.sums_path(k)) if os.path.isfile(p)]

    def sums_key(self, k: int) -> str:
        """The manifest's checksum key of task ``k``'s sums file (``sums/task-K.json``)."""
        return os.path.relpath(self.sums_path(k), self.path)

    def record_done(self, index: int, paths) -> None:
        """:meth:`WorkDir.record_done`, with a packed task's sums file checksummed from
        the bytes the pack rebuilds."""
        super().record_done(index, paths)
        if self._packed_only(int(index)):
            text = self.packed().task_text(int(index))
            self.checksums[int(index)][self.sums_key(index)] = _sha256(text)

    def verify_packed(self) -> None:
        """Check every packed task against the checksum of its sums file in the manifest.

        Raises
        ------
        PackError
            A packed task rebuilds other bytes than its sums file had, naming the pack and
            the task.
        """
        packed = self.packed()
        if packed is None:
            return
        for k in sorted(packed.indices()):
            want = self.checksums.get(k, {}).get(self.sums_key(k))
            if want is not None and self._packed_only(k) and \
                    _sha256(packed.task_text(k)) != want:
                raise PackError(f"{packed.path}: the packed sums of task {k} do not match "
                                f"the checksum of {self.sums_key(k)} in the manifest; "
                                "restore the pack from version control (git checkout -- "
                                "PATH), or move it away to run its tasks again", value=k)

    def _check_task(self, k: int) -> str | None:
        problem = self._task_problem(k)
        if problem is not None and self._packed_only(k):
            # a pack is never rewritten by a run: refuse rather than lose its other tasks
            raise PackError(f"{self.pack_path}: packed task {k}: {problem}; restore the pack "
                            "from version control, or move it away to run its tasks again",
                            value=k)
        return problem

    def _task_problem(self, k: int) -> str | None:
        try:
            rec = self.read_task(k)
        except RunError as exc:
            return exc.message
        plan = {t.index: t for t in self.tasks(self.config_)}
        task = plan.get(k)
        if task is None:
            return None  # beyond the plan (a larger campaign once): kept, not counted
        if rec.index != k or rec.n_pairs != task.n_pairs or (
                rec.first_pair >= 0 and rec.first_pair != task.first_pair):
            return (f"its sums file describes pairs {rec.first_pair}+{rec.n_pairs}, the plan "
                    f"{task.first_pair}+{task.n_pairs}")
        return None

    def _remove_task(self, k: int) -> None:
        for path in (self.sums_path(k), self.catalog_path(k)):
            try:
                os.unlink(path)
            except FileNotFoundError:
                pass

    # ------------------------------------------------------------------ writing
    def write_task(self, out: TaskOutput) -> None:
        """Store a finished task: the catalog, then the sums file (the done marker)."""
        ext = {"EXPAND": out.expand_table}
        if out.expand_table_minus is not None:
            ext["EXPANDM"] = out.expand_table_minus
        if out.config_table is not None:
            ext["CONFIG"] = out.config_table
        write_catalog(self.catalog_path(out.task), out.rows, out.header, ext,
                      columns=describe_columns(out.columns or []))
        record = {
            "format": FORMAT,
            "task": out.task.index,
            "first_pair": out.task.first_pair,
            "n_pairs": out.task.n_pairs,
            "config_hash": out.header["CFGHASH"][0],
            "seed": out.header["SEED"][0],
            "sums": out.sums.to_dict(),
            "timing": out.timing,
        }
        if out.sums_minus is not None:
            record["sums_minus"] = out.sums_minus.to_dict()
        atomic_write_json(self.sums_path(out.task), record, indent=None)
        self.record_done(out.task.index, self._files_of(out.task.index))

    def record_failure(self, task: Task, text: str) -> None:
        """Remember a task's error text (stored with the next manifest write)."""
        self.failed[task.index] = text[-8000:]

    def write_manifest(self, config: Config | None = None) -> dict:
        """Rewrite the manifest from the files present (atomically)."""
        cfg = config or self.config_
        tasks = self.tasks(cfg)
        return super().write_manifest(
            {"config_hash": cfg.hash(), "config": cfg.to_dict(), "breaks": self.breaks,
             "n_tasks": len(tasks)}, len(tasks), self.done_indices())

    def done_tasks(self, config: Config | None = None) -> list[int]:
        """Indices of the plan's tasks that are done, in order."""
        n = len(self.tasks(config or self.config_))
        return sorted(k for k in self.done_indices() if k < n)

    def manifest_done(self) -> set[int]:
        """The done set the manifest records (without looking at the files)."""
        return expand_ranges(self.manifest().get("done", []))


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()
