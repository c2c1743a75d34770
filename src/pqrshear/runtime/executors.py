"""Executors: where units of work run.  In this process, a local process pool, or Dask.

An executor is a context manager with three methods used by the driver loop
(:mod:`.driver`)::

    handle = ex.submit(fn, *args)            # queue one unit
    done = ex.wait(handles, timeout)         # [(handle, result)] of finished units
    ex.cancel(handles)                       # drop queued units that have not started
    ex.terminate()                           # stop the workers now (in-flight work lost)

``fn`` never raises (it returns ``("error", text)``); a worker that dies is reported the
same way.  Results come back to the calling process, which alone writes files, so workers
need no shared file system.  Local workers ignore Ctrl-C: the calling process handles it
(the driver cancels the queue, keeps the results of the units that are running, and stops
them at a second Ctrl-C).

Dask is imported only here, and only when a Dask executor is entered: the science core
never imports it.  A cluster comes from configuration *data*; only the classes in
:data:`ALLOWED_CLUSTERS` (Dask's and dask-jobqueue's) can be named there, with only the
keyword arguments of :mod:`.cluster_kwargs` (no ``preload``, ``plugins``, ``worker_class``
...), so a configuration file cannot run arbitrary code.
"""

from __future__ import annotations

import importlib
import os
import signal
import traceback
from collections.abc import Callable

from ..errors import ConfigError, RunError

__all__ = ["SerialExecutor", "ProcessExecutor", "DaskExecutor", "make_executor",
           "default_workers", "ALLOWED_CLUSTERS", "error_text"]

#: cluster classes a configuration may name (``run.cluster.class``)
ALLOWED_CLUSTERS = (
    "distributed.LocalCluster", "dask.distributed.LocalCluster",
    "dask_jobqueue.SLURMCluster", "dask_jobqueue.PBSCluster", "dask_jobqueue.SGECluster",
    "dask_jobqueue.LSFCluster", "dask_jobqueue.HTCondorCluster", "dask_jobqueue.MoabCluster",
    "dask_jobqueue.OARCluster",
)
#: where a LocalCluster's dashboard listens unless ``run.cluster.kwargs`` says otherwise
LOCAL_DASHBOARD = "127.0.0.1:8787"


def default_workers() -> int:
    """Usable local cores (the CPU affinity mask where the platform has one)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - macOS, Windows
        return max(1, os.cpu_count() or 1)


def error_text(exc: BaseException) -> str:
    """``Type: message`` and the traceback, the form in which errors cross processes."""
    return f"{type(exc).__name__}: {exc}\n" + "".join(
        traceback.format_exception(type(exc), exc, exc.__traceback__, limit=20))


class SerialExecutor:
    """Run units one after another in this process (``run.n_workers = 1``)."""

    n_workers = 1
    description = "serial (this process)"

    def __init__(self):
        self._queue = {}
        self._next = 0

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self._queue.clear()
        return False

    def submit(self, fn: Callable, *args):
        handle = self._next
        self._next += 1
        self._queue[handle] = (fn, args)
        return handle

    def wait(self, handles, timeout=None):
        for h in handles:  # one unit per call, in submission order
            if h not in self._queue:  # it was running when Ctrl-C stopped it
                return [(h, ("error", "interrupted by the user while running"))]
            fn, args = self._queue.pop(h)
            try:
                return [(h, fn(*args))]
            except Exception as exc:  # noqa: BLE001
                return [(h, ("error", error_text(exc)))]
        return []

    def cancel(self, handles):
        return [h for h in handles if self._queue.pop(h, None) is not None]

    def terminate(self):
        self._queue.clear()


def _ignore_sigint():  # pragma: no cover - runs in the workers
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class _children_ignore_sigint:
    """Ignore SIGINT while the pool starts workers (it does so in ``submit``), so that
    they inherit it ignored: an ignored signal survives ``exec``, a handler does not, and
    a Ctrl-C while a worker is still importing (before its initializer runs) would
    otherwise print a traceback per worker (about 116 lines).  The calling process
    handles Ctrl-C as soon as ``submit`` returns (a few milliseconds)."""

    def __enter__(self):
        try:
            self.old = signal.signal(signal.SIGINT, signal.SIG_IGN)
        except ValueError:  # not the main thread: signals are not ours to change
            self.old = None
        return self

    def __exit__(self, *exc):
        if self.old is not None:
            signal.signal(signal.SIGINT, self.old)
        return False


class ProcessExecutor:
    """A local pool of ``n_workers`` processes (``spawn``: no inherited state).

    A worker that dies breaks the pool: its in-flight units come back as errors and the
    pool is restarted (at most :attr:`MAX_RESTARTS` times; after that every unit
    submitted is an error), so that the rest of the run goes on.
    """

    MAX_RESTARTS = 3

    def __init__(self, n_workers: int | None = None, start_method: str = "spawn"):
        self.n_workers = int(n_workers or default_workers())
        self.start_method = start_method
        self.description = f"{self.n_workers} local processes"
        self._pool = None
        self._restarts = 0
        self._failed = {}

    def __enter__(self):
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        ctx = multiprocessing.get_context(self.start_method)
        self._pool = ProcessPoolExecutor(max_workers=self.n_workers, mp_context=ctx,
                                         initializer=_ignore_sigint)
        return self

    def __exit__(self, exc_type, *exc):
        if self._pool is not None:
            self._pool.shutdown(wait=exc_type is None, cancel_futures=True)
            self._pool = None
        return False

    def _restart(self):
        self.terminate()
        self.__enter__()

    def submit(self, fn: Callable, *args):
        from concurrent.futures.process import BrokenProcessPool

        for _ in range(2):
            try:
                with _children_ignore_sigint():
                    return self._pool.submit(fn, *args)
            except BrokenProcessPool as exc:
                if self._restarts >= self.MAX_RESTARTS:
                    key = object()
                    self._failed[key] = ("error", error_text(exc))
                    return key
                self._restarts += 1
                self._restart()
        raise RunError("the process pool could not be restarted", value=self.n_workers)

    def wait(self, handles, timeout=None):
        from concurrent.futures import FIRST_COMPLETED
        from concurrent.futures import wait as fwait

        handles = list(handles)
        out = [(h, self._failed.pop(h)) for h in handles if h in self._failed]
        if out:
            return out
        done, _ = fwait(handles, timeout=timeout, return_when=FIRST_COMPLETED)
        for fut in done:
            try:
                out.append((fut, fut.result()))
            except Exception as exc:  # noqa: BLE001 - e.g. a worker killed
                out.append((fut, ("error", error_text(exc))))
        return out

    def cancel(self, handles):
        return [h for h in handles if h not in self._failed and h.cancel()]

    def terminate(self):
        """Stop the workers now; in-flight units are lost."""
        pool = self._pool
        if pool is None:
            return
        for proc in list(getattr(pool, "_processes", {}).values()):
            try:
                proc.terminate()
            except Exception:  # noqa: BLE001 - already gone
                pass
        pool.shutdown(wait=False, cancel_futures=True)
        self._pool = None


def check_cluster_class(name: str, key: str = "run.cluster.class") -> str:
    """``name`` if it is in :data:`ALLOWED_CLUSTERS`, else a ConfigError naming the key."""
    if name not in ALLOWED_CLUSTERS:
        raise ConfigError(f"config key '{key}': {name!r} is not an allowed cluster class; a "
                          "configuration file is data and can only name one of "
                          f"{', '.join(ALLOWED_CLUSTERS)} (other clusters: pass an executor "
                          "through the Python API)", value=name, key=key)
    return name


def _import_cluster(path: str):
    check_cluster_class(path)
    module, _, name = path.rpartition(".")
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as exc:
        raise RunError(f"cannot import the cluster class {path!r}: {exc}", value=path) from None


class DaskExecutor:
    """Run units on Dask: an existing scheduler, or a cluster described as data.

    Parameters
    ----------
    scheduler : str, optional
        Address of a running scheduler (``tcp://host:port``).
    cluster : dict, optional
        ``run.cluster``: ``{"class": "dask_jobqueue.SLURMCluster", "kwargs": {...},
        "adapt": {"minimum": 0, "maximum": 20}}`` or ``"scale": N`` instead of ``adapt``.
        The class must be in :data:`ALLOWED_CLUSTERS`; a ``LocalCluster``'s dashboard
        listens on :data:`LOCAL_DASHBOARD` (loopback) unless ``kwargs`` sets
        ``dashboard_address``.
    """

    def __init__(self, scheduler: str | None = None, cluster: dict | None = None):
        if (scheduler is None) == (cluster is None):
            raise RunError("DaskExecutor needs a scheduler address or a cluster spec",
                           value=(scheduler, cluster))
        if cluster is not None:
            from .cluster_kwargs import check_cluster_kwargs

            check_cluster_class(cluster.get("class"))
            check_cluster_kwargs(cluster["class"], cluster.get("kwargs"))
        self.scheduler = scheduler
        self.cluster_spec = cluster
        self.description = f"Dask scheduler {scheduler}" if scheduler else (
            f"Dask cluster {cluster['class']}")
        self._client = None
        self._cluster = None
        self.n_workers = None

    def __enter__(self):
        try:
            import distributed
        except ImportError as exc:
            raise RunError(f"Dask execution needs dask[distributed] ({exc})",
                           value=self.scheduler) from None
        try:
            if self.scheduler is not None:
                self._client = distributed.Client(self.scheduler, timeout="30s")
            else:
                spec = self.cluster_spec
                cls = _import_cluster(spec["class"])
                kwargs = dict(spec.get("kwargs") or {})
                if spec["class"].endswith("LocalCluster"):
                    kwargs.setdefault("dashboard_address", LOCAL_DASHBOARD)
                self._cluster = cls(**kwargs)
                if spec.get("adapt"):
                    self._cluster.adapt(**spec["adapt"])
                elif spec.get("scale"):
                    self._cluster.scale(spec["scale"])
                self._client = distributed.Client(self._cluster)
        except (RunError, ConfigError):
            raise
        except Exception as exc:  # noqa: BLE001 - connection and cluster start-up errors
            self.__exit__(None)
            raise RunError(f"cannot start Dask ({self.description}): {exc}",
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

    def submit(self, fn: Callable, *args):
        return self._client.submit(fn, *args, pure=False)

    def wait(self, handles, timeout=None):
        import distributed

        handles = list(handles)
        try:
            done, _ = distributed.wait(handles, timeout=timeout, return_when="FIRST_COMPLETED")
        except distributed.TimeoutError:
            return []
        out = []
        for fut in done:
            try:
                result = fut.result()
            except Exception as exc:  # noqa: BLE001 - worker lost, deserialisation ...
                result = ("error", error_text(exc))
            fut.release()
            out.append((fut, result))
        return out

    def cancel(self, handles):
        handles = [h for h in handles if h.status == "pending"]
        if handles and self._client is not None:
            self._client.cancel(handles)
        return handles

    def terminate(self):
        self.__exit__(None)


def make_executor(run, n_workers: int | None = None, scheduler: str | None = None):
    """The executor for a ``run`` section (arguments override ``run.*``).

    Dask when a scheduler or ``run.cluster`` is given; else in-process when one worker is
    asked for; else a local process pool of ``n_workers`` (default: all usable cores).
    """
    scheduler = scheduler or run.scheduler
    if scheduler is not None:
        return DaskExecutor(scheduler=scheduler)
    if run.cluster is not None:
        return DaskExecutor(cluster=run.cluster)
    n = n_workers or run.n_workers or default_workers()
    if n == 1:
        return SerialExecutor()
    return ProcessExecutor(n)
