"""Running a campaign: plan, skip what is done, execute the rest, store as tasks finish."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

from ..config import Config
from .executors import make_executor
from .plan import Task
from .progress import ProgressBar
from .store import CampaignDir
from .task import execute_task, sim_spec

__all__ = ["RunReport", "run_campaign"]

MANIFEST_INTERVAL = 5.0  # seconds between manifest rewrites while running


@dataclass
class RunReport:
    """What one invocation of :func:`run_campaign` did.

    Attributes
    ----------
    path : str
        Campaign directory.
    n_tasks : int
        Tasks in the plan.
    n_skipped : int
        Already done before this run (resumed).
    n_run, n_failed : int
        Tasks run now, and how many of those failed.
    failures : dict of int to str
        Error text of every task failed so far (this run or earlier, not done since).
    executor : str
        Where the tasks ran.
    wall_s : float
    """

    path: str
    n_tasks: int
    n_skipped: int
    n_run: int = 0
    n_failed: int = 0
    failures: dict = field(default_factory=dict)
    executor: str = ""
    wall_s: float = 0.0

    @property
    def complete(self) -> bool:
        """Every task of the plan is done."""
        return not self.failures and self.n_skipped + self.n_run - self.n_failed == self.n_tasks


def run_campaign(config: Config, out, *, executor=None, measure: Callable | None = None,
                 progress: bool | None = None, n_workers: int | None = None,
                 scheduler: str | None = None, stream=None) -> RunReport:
    """Run (or resume, or extend) a campaign in directory ``out``.

    Parameters
    ----------
    config : Config
        Validated configuration; an existing ``out`` must hold the same science hash.
    out : path-like
        Campaign directory (created if needed).
    executor : optional
        An executor from :mod:`.executors`; default from :func:`~.executors.make_executor`.
    measure : callable, optional
        Measure function injected into every task (default: ``run.measure`` or the
        built-in simulate-and-fit); must be importable by workers (pickled by reference).
    progress : bool, optional
        Draw a progress bar on a terminal (default ``run.progress``).
    n_workers, scheduler : optional
        Override ``run.n_workers`` / ``run.scheduler`` for the default executor.
    stream : file-like, optional
        Where the progress bar goes (default stderr).

    Returns
    -------
    RunReport

    Raises
    ------
    CampaignError, ConfigError
        ``out`` holds another campaign, shrinks it, or is in use; nothing is written then.
    """
    t0 = time.perf_counter()
    if measure is None and config.run.measure is None:
        sim_spec(config)  # the simulation's own checks, before anything is written
    store = CampaignDir(out)
    store.prepare(config)
    try:
        tasks = store.tasks(config)
        done = store.done_indices()
        todo: list[Task] = [t for t in tasks if t.index not in done]
        report = RunReport(store.path, len(tasks), len(tasks) - len(todo))
        if not todo:
            report.failures = dict(store.failed)
            report.wall_s = time.perf_counter() - t0
            return report
        chash = config.hash()
        ex = executor or make_executor(config, n_workers=n_workers, scheduler=scheduler)
        report.executor = ex.description
        show = config.run.progress if progress is None else progress
        bar = ProgressBar(len(todo), enabled=show, stream=stream,
                          unit_per_task=2 * config.run.pairs_per_task)
        last_manifest = time.monotonic()
        args = [(config, t, measure, chash) for t in todo]
        try:
            with ex, bar:
                for i, (status, payload) in ex.imap_unordered(execute_task, args):
                    report.n_run += 1
                    if status == "ok":
                        store.write_task(payload)
                    else:
                        report.n_failed += 1
                        store.record_failure(todo[i], payload)
                    bar.update(failed=status != "ok")
                    now = time.monotonic()
                    if status != "ok" or now - last_manifest > MANIFEST_INTERVAL:
                        store.write_manifest(config)
                        last_manifest = now
        finally:  # also on KeyboardInterrupt: the manifest reflects what is done
            store.write_manifest(config)
        report.failures = dict(store.failed)
        report.wall_s = time.perf_counter() - t0
        return report
    finally:
        store.unlock()
