"""Running a campaign: plan, verify what is done, run the rest, store tasks as they finish."""

from __future__ import annotations

import errno
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from .._numba import compile_notice
from ..config import Config
from ..errors import RunError
from ..runtime import Progress, drive, make_executor
from .plan import Task
from .store import CampaignDir
from .task import execute_task, sim_spec
from .templates import campaign_method_context, check_given_templates

__all__ = ["RunReport", "run_campaign"]


@dataclass
class RunReport:
    """What one invocation of :func:`run_campaign` did.

    Attributes
    ----------
    path : str
        Campaign directory.
    n_tasks : int
        Tasks in the plan.
    n_pairs : int
        Ring pairs in the plan (the campaign's own size when it was resumed).
    n_skipped : int
        Already done before this run (resumed).
    n_run, n_failed : int
        Tasks run now, and how many of those failed.
    failures : dict of int to str
        Error text of every task failed so far (this run or earlier, not done since).
    notes : list of str
        What the user should hear about (tasks redone after a failed check, a campaign
        resumed at its own size ...).
    executor : str
        Where the tasks ran.
    wall_s : float
    """

    path: str
    n_tasks: int
    n_pairs: int
    n_skipped: int
    n_run: int = 0
    n_failed: int = 0
    failures: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)
    executor: str = ""
    wall_s: float = 0.0

    @property
    def complete(self) -> bool:
        """Every task of the plan is done."""
        return not self.failures and self.n_skipped + self.n_run - self.n_failed == self.n_tasks


def run_campaign(config: Config, out, *, extend: bool = False, executor=None,
                 measure: Callable | None = None, progress: bool | None = None,
                 n_workers: int | None = None, scheduler: str | None = None,
                 stream=None) -> RunReport:
    """Run (or resume, or extend) a campaign in directory ``out``.

    Parameters
    ----------
    config : Config
        Validated configuration; an existing ``out`` must hold the same science hash.
    out : path-like
        Campaign directory (created if needed).
    extend : bool
        Grow an existing campaign to ``config.sim.n_pairs`` (keeping its finished tasks);
        otherwise it is resumed at its own size.
    executor : optional
        An executor from :mod:`pqrshear.runtime.executors`; default from ``run.*``.
    measure : callable, optional
        Measure function injected into every task (default: the built-in
        simulate-and-fit); must be importable by workers (pickled by reference).
    progress : bool, optional
        Show progress (default ``run.progress``): a bar on a terminal, plain lines else.
    n_workers, scheduler : optional
        Override ``run.n_workers`` / ``run.scheduler`` for the default executor.
    stream : file-like, optional
        Where progress goes (default stderr).

    Returns
    -------
    RunReport

    Raises
    ------
    RunError, ConfigError
        ``out`` holds another campaign or is in use (nothing is written then), or a file
        could not be written (finished tasks are kept).
    KeyboardInterrupt
        After Ctrl-C, with the finished tasks stored (run again to resume).
    """
    t0 = time.perf_counter()
    if measure is None:
        sim_spec(config)  # the simulation's own checks, before anything is written
    check_given_templates(config)  # method moments with a template file: its checks
    store = CampaignDir(out)
    config = store.prepare(config, extend=extend)
    try:
        tasks = store.tasks(config)
        done = set(store.done_tasks(config))
        todo: list[Task] = [t for t in tasks if t.index not in done]
        report = RunReport(store.path, len(tasks), config.sim.n_pairs, len(tasks) - len(todo),
                           notes=list(store.notes))
        if not todo:
            report.failures = dict(store.failed)
            report.wall_s = time.perf_counter() - t0
            return report
        chash = config.hash()
        context = _method_context(config, store.path, report, progress, stream)
        ex = executor or make_executor(config.run, n_workers=n_workers, scheduler=scheduler)
        report.executor = ex.description
        bar = _task_progress(config, len(todo), progress, stream)

        def on_result(i, status, payload):
            report.n_run += 1
            if status == "ok":
                try:
                    store.write_task(payload)
                except OSError as exc:
                    raise RunError(_write_error(store.path, exc), value=store.path) from None
            else:
                report.n_failed += 1
                store.record_failure(todo[i], payload)

        with ex, bar:
            drive(ex, execute_task, ((config, t, measure, chash, context) for t in todo),
                  on_result=on_result, progress=bar, checkpoint=store.write_manifest)
        report.failures = dict(store.failed)
        report.wall_s = time.perf_counter() - t0
        return report
    finally:
        store.unlock()


def _method_context(config: Config, path, report: RunReport, progress, stream) -> dict:
    """What the tasks add to the configuration to build the method (the template set of
    method moments, built here for ``templates: auto``; a line on ``stream`` first when
    progress is shown)."""
    show = config.run.progress if progress is None else progress

    def say(text: str) -> None:
        print(f"pqrshear: {text}", file=stream or sys.stderr, flush=True)

    return campaign_method_context(config, path, report.notes, say=say if show else None)


def _task_progress(config: Config, n_tasks: int, progress: bool | None, stream) -> Progress:
    """The tasks' progress bar (``run.progress`` unless ``progress`` says), opening with the
    numba compile notice when there is one."""
    show = config.run.progress if progress is None else progress
    bar = Progress(n_tasks, "tasks", 2 * config.run.pairs_per_task, enabled=show,
                   stream=stream)
    notice = compile_notice()
    if notice and show:
        bar.write(notice)
    return bar


def _write_error(path, exc: OSError) -> str:
    hint = " (the disk is full)" if exc.errno == errno.ENOSPC else ""
    return (f"cannot write the results of a task in {path}: {exc.strerror or exc}{hint}; the "
            "finished tasks are kept, run the same command again to resume")
