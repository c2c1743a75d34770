"""The campaign directory: layout, manifest, done markers, resume and extension rules.

Layout::

    DIR/config.yaml            the resolved configuration (human-readable copy)
    DIR/manifest.json          format, science hash, config, done tasks, failed tasks
    DIR/catalogs/task-K.fits   one FITS catalog per task (written atomically): CATALOG
                               (one row per object), EXPAND (expansion shears), CONFIG
                               (the science configuration as JSON)
    DIR/sums/task-K.json       its partial sums and timing: the task's *done marker*
    DIR/summary.json           written by :func:`~pqrshear.campaign.summarize`

A task is done when its sums file exists: it is written (atomically) after the catalog,
so after ``kill -9`` every task either has both files or is run again.  The manifest is
a digest rewritten from time to time; the files are the truth.  Rules for an existing
directory: the science hash (:meth:`~pqrshear.config.Config.hash`) must match, else the
run is refused; ``sim.n_pairs`` may grow (the campaign is extended: new tasks get new
streams, and a short last task is run again in full) but not shrink; executor settings
may change freely.  A lock file keeps two runs out of one directory.
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass

from .. import __version__
from ..config import EXECUTOR_KEYS, Config, config_from_dict
from ..errors import CampaignError, ConfigError
from ..io import (
    atomic_write_json,
    atomic_write_text,
    remove_stale_temporaries,
    write_catalog,
)
from ..io.workdir import (
    has_visible_entries,
    lock_directory,
    progress_fields,
    read_manifest,
    unlock_directory,
)
from .expansion import BlockSums
from .plan import Task, plan_tasks
from .task import TaskOutput

__all__ = ["CampaignDir", "TaskRecord", "MANIFEST", "FORMAT"]

MANIFEST = "manifest.json"
FORMAT = 1
_TASK_RE = re.compile(r"^task-(\d{6,})\.(json|fits)$")


@dataclass(frozen=True)
class TaskRecord:
    """A finished task's partial sums as read back from its sums file."""

    index: int
    n_pairs: int
    sums: BlockSums
    timing: dict


def _diff_keys(a: dict, b: dict, prefix=""):
    keys = []
    for k in sorted(set(a) | set(b)):
        va, vb = a.get(k, "<missing>"), b.get(k, "<missing>")
        if isinstance(va, dict) and isinstance(vb, dict) and k != "cluster":
            keys += _diff_keys(va, vb, f"{prefix}{k}.")
        elif va != vb:
            keys.append(f"{prefix}{k}")
    return keys


class CampaignDir:
    """A campaign directory (see the module notes for the layout and the rules).

    Parameters
    ----------
    path : path-like
    """

    def __init__(self, path):
        self.path = os.path.abspath(os.fspath(path))
        self.catalog_dir = os.path.join(self.path, "catalogs")
        self.sums_dir = os.path.join(self.path, "sums")
        self.manifest_path = os.path.join(self.path, MANIFEST)
        self._lock_fd = None
        self.failed: dict[int, str] = {}

    # ------------------------------------------------------------------ reading
    def exists(self) -> bool:
        """True when the directory holds a manifest."""
        return os.path.isfile(self.manifest_path)

    def read_manifest(self) -> dict:
        """The manifest as a dict; CampaignError if missing or corrupt."""
        man = read_manifest(self.manifest_path, FORMAT,
                            lambda exc: f"{self.manifest_path} is unreadable: {exc}")
        if man is None:
            raise CampaignError(f"{self.path} is not a pqrshear campaign (no {MANIFEST})",
                                value=self.path)
        return man

    def config(self) -> Config:
        """The campaign's configuration as stored in the manifest."""
        return config_from_dict(self.read_manifest()["config"])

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

    def done_indices(self) -> set[int]:
        """Tasks whose sums file exists.

        The sums file is written (atomically) after the task's catalog, so it marks a
        finished task.  Catalogs may be deleted or left behind: a campaign copied as its
        small files alone (manifest, config and ``sums/``) resumes and extends without
        re-running its finished tasks.
        """
        return self._present(self.sums_dir, "json")

    def tasks(self, config: Config | None = None) -> list[Task]:
        """The plan of the campaign (from ``config`` or the stored configuration)."""
        cfg = config or self.config()
        return plan_tasks(cfg.sim.n_pairs, cfg.run.pairs_per_task)

    def read_task(self, index: int) -> TaskRecord:
        """The partial sums of one finished task."""
        path = self.sums_path(index)
        try:
            with open(path, encoding="utf-8") as fh:
                d = json.load(fh)
            return TaskRecord(int(d["task"]), int(d["n_pairs"]),
                              BlockSums.from_dict(d["sums"]), dict(d.get("timing", {})))
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise CampaignError(f"{path}: unreadable partial sums ({exc})", value=path) from None

    # ------------------------------------------------------------------ writing
    def lock(self) -> None:
        """Take the directory's lock (refuse a second concurrent run)."""
        fd = lock_directory(self.path, f"another pqrshear run is using {self.path}")
        if fd is not None:
            self._lock_fd = fd

    def unlock(self) -> None:
        """Release the lock taken by :meth:`lock`."""
        unlock_directory(self._lock_fd)
        self._lock_fd = None

    def prepare(self, config: Config) -> None:
        """Create the directory for ``config``, or check it against an existing campaign.

        Raises
        ------
        CampaignError
            The directory holds another campaign (different science hash, naming the keys
            that differ), is not a campaign, or is locked by another run.
        ConfigError
            ``sim.n_pairs`` is smaller than the campaign's.
        """
        if os.path.exists(self.path) and not os.path.isdir(self.path):
            raise CampaignError(f"{self.path} exists and is not a directory", value=self.path)
        if self.exists():
            man = self.read_manifest()
            self._check_compatible(man, config)
            self.lock()
            self.failed = {int(k): v for k, v in man.get("failed", {}).items()}
            old = int(man["config"]["sim"]["n_pairs"])
            if config.sim.n_pairs > old:
                self._extend(old, config)
        else:
            if has_visible_entries(self.path):
                raise CampaignError(f"{self.path} is not empty and holds no {MANIFEST}; "
                                    "choose a new directory", value=self.path)
            os.makedirs(self.path, exist_ok=True)
            self.lock()
        os.makedirs(self.catalog_dir, exist_ok=True)
        os.makedirs(self.sums_dir, exist_ok=True)
        remove_stale_temporaries(self.catalog_dir)
        remove_stale_temporaries(self.sums_dir)
        remove_stale_temporaries(self.path)
        self.config_ = config
        atomic_write_text(os.path.join(self.path, "config.yaml"), config.to_yaml())
        self.write_manifest(config)

    def _check_compatible(self, man: dict, config: Config) -> None:
        if man.get("config_hash") != config.hash():
            stored = man.get("config", {})
            new = config.to_dict()
            keys = [k for k in _diff_keys(stored, new) if k not in EXECUTOR_KEYS]
            raise CampaignError(
                f"{self.path} holds a campaign with a different configuration "
                f"(differs in: {', '.join(keys) or 'pqrshear format'}); use a new directory "
                "or the same configuration (only sim.n_pairs may grow)", value=keys)
        old = int(man["config"]["sim"]["n_pairs"])
        if config.sim.n_pairs < old:
            raise ConfigError(f"config key 'sim.n_pairs': the campaign in {self.path} has "
                              f"{old} pairs and cannot shrink; got {config.sim.n_pairs}",
                              value=config.sim.n_pairs, key="sim.n_pairs")

    def _extend(self, old_n_pairs: int, config: Config) -> None:
        ppt = config.run.pairs_per_task
        last = plan_tasks(old_n_pairs, ppt)[-1]
        if last.n_pairs < ppt:  # the short last task grows: run it again in full
            for path in (self.sums_path(last), self.catalog_path(last)):
                try:
                    os.unlink(path)
                except FileNotFoundError:
                    pass

    def write_task(self, out: TaskOutput) -> None:
        """Store a finished task: the catalog, then the sums file (the done marker)."""
        ext = {"EXPAND": out.expand_table}
        if out.config_table is not None:
            ext["CONFIG"] = out.config_table
        write_catalog(self.catalog_path(out.task), out.rows, out.header, ext)
        atomic_write_json(self.sums_path(out.task), {
            "format": FORMAT,
            "task": out.task.index,
            "first_pair": out.task.first_pair,
            "n_pairs": out.task.n_pairs,
            "config_hash": out.header["CFGHASH"][0],
            "seed": out.header["SEED"][0],
            "spawn_key": [out.task.index],
            "sums": out.sums.to_dict(),
            "timing": out.timing,
        }, indent=None)
        self.failed.pop(out.task.index, None)

    def record_failure(self, task: Task, text: str) -> None:
        """Remember a task's error text (stored with the next manifest write)."""
        self.failed[task.index] = text[-8000:]

    def write_manifest(self, config: Config | None = None) -> dict:
        """Rewrite the manifest from the files present (atomically)."""
        cfg = config or self.config_
        tasks = self.tasks(cfg)
        man = {
            "format": FORMAT,
            "pqrshear_version": __version__,
            "config_hash": cfg.hash(),
            "config": cfg.to_dict(),
            "n_tasks": len(tasks),
            **progress_fields(self.done_indices(), self.failed, len(tasks)),
        }
        atomic_write_json(self.manifest_path, man)
        return man
