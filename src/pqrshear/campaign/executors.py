"""Executors: where tasks run.  Serial, a local process pool, or Dask.

Every executor has one method, ``imap_unordered(fn, args_list)``, yielding
``(i, result)`` as tasks finish (``i`` indexes ``args_list``), and is a context manager.
``fn`` is :func:`~pqrshear.campaign.task.execute_task`, which never raises (it returns
``("error", text)``); a worker that dies is reported the same way.  Results come back to
the calling process, which alone writes files, so workers need no shared file system.

Dask is imported only here, and only when a Dask executor is entered: the science core
never imports it.
"""

from __future__ import annotations

import importlib
import os
import traceback
from collections.abc import Callable, Iterator, Sequence

from ..config import Config
from ..errors import CampaignError

__all__ = ["SerialExecutor", "ProcessExecutor", "DaskExecutor", "make_executor",
           "default_workers"]


def default_workers() -> int:
    """Usable local cores (the CPU affinity mask where the platform has one)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - macOS, Windows
        return max(1, os.cpu_count() or 1)


def _error_text(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}\n" + "".join(
        traceback.format_exception(type(exc), exc, exc.__traceback__, limit=20))


class SerialExecutor:
    """Run tasks one after another in this process (``run.n_workers = 1``)."""

    n_workers = 1
    description = "serial (this process)"

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def imap_unordered(self, fn: Callable, args_list: Sequence[tuple]) -> Iterator:
        for i, args in enumerate(args_list):
            try:
                yield i, fn(*args)
            except Exception as exc:  # noqa: BLE001
                yield i, ("error", _error_text(exc))


class ProcessExecutor:
    """A local pool of ``n_workers`` processes (``spawn`` start method: no inherited state).

    At most ``2 * n_workers`` tasks are in flight, so an interruption loses little work
    and memory stays bounded.
    """

    def __init__(self, n_workers: int | None = None, start_method: str = "spawn"):
        self.n_workers = int(n_workers or default_workers())
        self.start_method = start_method
        self.description = f"{self.n_workers} local processes"
        self._pool = None

    def __enter__(self):
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        ctx = multiprocessing.get_context(self.start_method)
        self._pool = ProcessPoolExecutor(max_workers=self.n_workers, mp_context=ctx)
        return self

    def __exit__(self, exc_type, *exc):
        if self._pool is not None:
            self._pool.shutdown(wait=exc_type is None, cancel_futures=True)
            self._pool = None
        return False

    MAX_RESTARTS = 3

    def _restart(self):
        self.__exit__(None)
        self.__enter__()

    def imap_unordered(self, fn: Callable, args_list: Sequence[tuple]) -> Iterator:
        """Yield ``(i, result)`` as tasks finish.

        A worker that dies breaks the pool: its in-flight tasks come back as errors, and
        the pool is restarted (at most ``MAX_RESTARTS`` times; after that every remaining
        task is an error) so that the rest of the campaign goes on.
        """
        from concurrent.futures import FIRST_COMPLETED, wait
        from concurrent.futures.process import BrokenProcessPool

        window = 2 * self.n_workers
        pending = {}
        it = iter(enumerate(args_list))
        exhausted = False
        restarts = 0
        while True:
            while not exhausted and len(pending) < window:
                try:
                    i, args = next(it)
                except StopIteration:
                    exhausted = True
                    break
                try:
                    pending[self._pool.submit(fn, *args)] = i
                except BrokenProcessPool as exc:
                    if restarts >= self.MAX_RESTARTS:
                        yield i, ("error", _error_text(exc))
                        continue
                    restarts += 1
                    self._restart()
                    pending[self._pool.submit(fn, *args)] = i
            if not pending:
                return
            finished, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in finished:
                i = pending.pop(fut)
                try:
                    yield i, fut.result()
                except Exception as exc:  # noqa: BLE001 - e.g. a worker killed
                    yield i, ("error", _error_text(exc))


def _import_object(path: str):
    module, _, name = path.rpartition(".")
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError, ValueError) as exc:
        raise CampaignError(f"cannot import {path!r}: {exc}", value=path) from None


class DaskExecutor:
    """Run tasks on Dask: an existing scheduler, or a cluster described as data.

    Parameters
    ----------
    scheduler : str, optional
        Address of a running scheduler (``tcp://host:port``).
    cluster : dict, optional
        ``run.cluster``: ``{"class": "dask_jobqueue.SLURMCluster", "kwargs": {...},
        "adapt": {"minimum": 0, "maximum": 20}}`` or ``"scale": N`` instead of ``adapt``.
    max_in_flight : int
        Tasks submitted at most at once (more are submitted as these finish).
    """

    def __init__(self, scheduler: str | None = None, cluster: dict | None = None,
                 max_in_flight: int = 4096):
        if (scheduler is None) == (cluster is None):
            raise CampaignError("DaskExecutor needs a scheduler address or a cluster spec",
                                value=(scheduler, cluster))
        self.scheduler = scheduler
        self.cluster_spec = cluster
        self.max_in_flight = int(max_in_flight)
        self.description = f"Dask scheduler {scheduler}" if scheduler else (
            f"Dask cluster {cluster['class']}")
        self._client = None
        self._cluster = None
        self.n_workers = None

    def __enter__(self):
        try:
            import distributed
        except ImportError as exc:
            raise CampaignError(f"Dask execution needs dask[distributed] ({exc})",
                                value=self.scheduler) from None
        try:
            if self.scheduler is not None:
                self._client = distributed.Client(self.scheduler, timeout="30s")
            else:
                spec = self.cluster_spec
                cls = _import_object(spec["class"])
                self._cluster = cls(**spec.get("kwargs", {}))
                if spec.get("adapt"):
                    self._cluster.adapt(**spec["adapt"])
                elif spec.get("scale"):
                    self._cluster.scale(spec["scale"])
                self._client = distributed.Client(self._cluster)
        except CampaignError:
            raise
        except Exception as exc:  # noqa: BLE001 - connection and cluster start-up errors
            self.__exit__(None)
            raise CampaignError(f"cannot start Dask ({self.description}): {exc}",
                                value=self.scheduler) from None
        self.n_workers = len(self._client.scheduler_info().get("workers", {})) or None
        return self

    def __exit__(self, *exc):
        if self._client is not None:
            self._client.close()
            self._client = None
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None
        return False

    def imap_unordered(self, fn: Callable, args_list: Sequence[tuple]) -> Iterator:
        import distributed

        it = iter(enumerate(args_list))
        index_of = {}
        ac = distributed.as_completed()

        def submit_next():
            try:
                i, args = next(it)
            except StopIteration:
                return False
            fut = self._client.submit(fn, *args, pure=False)
            index_of[fut.key] = i
            ac.add(fut)
            return True

        for _ in range(self.max_in_flight):
            if not submit_next():
                break
        for fut in ac:
            i = index_of.pop(fut.key)
            try:
                result = fut.result()
            except Exception as exc:  # noqa: BLE001 - worker lost, deserialisation ...
                result = ("error", _error_text(exc))
            fut.release()
            yield i, result
            submit_next()


def make_executor(config: Config, n_workers: int | None = None,
                  scheduler: str | None = None):
    """The executor for a configuration (arguments override ``run.*``).

    Dask when a scheduler or ``run.cluster`` is given; else in-process when one worker is
    asked for; else a local process pool of ``n_workers`` (default: all usable cores).
    """
    run = config.run
    scheduler = scheduler or run.scheduler
    if scheduler is not None:
        return DaskExecutor(scheduler=scheduler)
    if run.cluster is not None:
        return DaskExecutor(cluster=run.cluster)
    n = n_workers or run.n_workers or default_workers()
    if n == 1:
        return SerialExecutor()
    return ProcessExecutor(n)
