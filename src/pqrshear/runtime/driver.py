"""The one driver loop of ``pqrshear run`` and ``pqrshear measure``.

Units are submitted to an executor a window at a time (at most ``2 x workers`` in flight,
so memory stays bounded and an interruption loses little); each result is handed to the
caller, in the calling process, as it arrives; a checkpoint (the manifest) is written at
least every ``checkpoint_interval`` seconds and after every failure.

Ctrl-C: the first one cancels every queued unit at once and lets the running ones finish
(their results are kept); a second one stops the workers.  Either way the checkpoint is
written and :class:`KeyboardInterrupt` is raised to the caller, whose message says to run
the same command again to resume.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable

__all__ = ["drive"]


def drive(executor, fn: Callable, args: Iterable[tuple], *, on_result: Callable,
          progress=None, checkpoint: Callable | None = None,
          checkpoint_interval: float = 5.0, window: int | None = None) -> int:
    """Run ``fn(*a)`` for every ``a`` of ``args`` on ``executor``.

    Parameters
    ----------
    executor : entered executor (:mod:`.executors`)
    fn : callable
        Returns ``("ok", payload)`` or ``("error", text)``; never raises.
    args : iterable of tuple
        Consumed lazily (only the units in flight are in memory).
    on_result : callable
        ``on_result(i, status, payload)`` for unit ``i`` (position in ``args``).
    progress : Progress, optional
        Updated per unit; gets the interruption messages.
    checkpoint : callable, optional
        Called periodically, after failures and at the end (also on interruption).
    checkpoint_interval : float
        Seconds between periodic checkpoints.
    window : int, optional
        Units in flight at most (default ``2 * executor.n_workers``, at least 2).

    Returns
    -------
    int
        Units that finished (successfully or not).

    Raises
    ------
    KeyboardInterrupt
        After Ctrl-C, once the running units finished (or, at a second Ctrl-C, were
        stopped) and the checkpoint was written.
    """
    window = window or max(2, 2 * int(getattr(executor, "n_workers", None) or 1))
    it = iter(enumerate(args))
    pending: dict = {}
    exhausted = False
    interrupted = 0
    finished = 0
    last = time.monotonic()

    def say(msg):
        if progress is not None:
            progress.write(msg)

    try:
        while True:
            try:
                while not exhausted and not interrupted and len(pending) < window:
                    try:
                        i, a = next(it)
                    except StopIteration:
                        exhausted = True
                        break
                    pending[executor.submit(fn, *a)] = i
                if not pending:
                    break
                for handle, result in executor.wait(list(pending), timeout=1.0):
                    i = pending.pop(handle)
                    status, payload = result
                    on_result(i, status, payload)
                    finished += 1
                    if progress is not None:
                        progress.update(failed=status != "ok")
                    if status != "ok" and checkpoint is not None:
                        checkpoint()
                        last = time.monotonic()
                now = time.monotonic()
                if checkpoint is not None and now - last > checkpoint_interval:
                    checkpoint()
                    last = now
            except KeyboardInterrupt:
                interrupted += 1
                if interrupted == 1:
                    cancelled = executor.cancel(list(pending))
                    for h in cancelled:
                        pending.pop(h, None)
                    if pending:
                        say(f"interrupted: no new unit will start ({len(cancelled)} submitted "
                            f"unit(s) cancelled); waiting for the {len(pending)} running to "
                            "finish and keeping their results (Ctrl-C again to stop them "
                            "now); run the same command again to resume")
                else:
                    say("stopping the running units now")
                    executor.terminate()
                    pending.clear()
                    break
    finally:
        if checkpoint is not None:
            checkpoint()
    if interrupted:
        raise KeyboardInterrupt
    return finished
