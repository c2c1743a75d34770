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
    loop = _Loop(executor, fn, args, on_result, progress, checkpoint, checkpoint_interval,
                 window)
    try:
        while True:
            try:
                loop.submit()
                if not loop.pending:
                    break
                loop.collect()
            except KeyboardInterrupt:
                if loop.interrupt():
                    break
    finally:
        if checkpoint is not None:
            checkpoint()
    if loop.interrupted:
        raise KeyboardInterrupt
    return loop.finished


class _Loop:
    """The state of one :func:`drive` call: the units in flight, the interruptions, the
    checkpoint clock."""

    def __init__(self, executor, fn, args, on_result, progress, checkpoint,
                 checkpoint_interval, window):
        self.executor, self.fn, self.on_result = executor, fn, on_result
        self.progress, self.checkpoint = progress, checkpoint
        self.checkpoint_interval, self.window = checkpoint_interval, window
        self.units = iter(enumerate(args))
        self.pending: dict = {}
        self.exhausted = False
        self.interrupted = 0
        self.finished = 0
        self.last = time.monotonic()

    def say(self, msg: str) -> None:
        if self.progress is not None:
            self.progress.write(msg)

    def submit(self) -> None:
        """Fill the window with new units (none after an interruption)."""
        while not self.exhausted and not self.interrupted and len(self.pending) < self.window:
            try:
                i, a = next(self.units)
            except StopIteration:
                self.exhausted = True
                break
            self.pending[self.executor.submit(self.fn, *a)] = i

    def collect(self) -> None:
        """Hand over the units finished within a second; checkpoint after a failure and
        every ``checkpoint_interval`` seconds."""
        for handle, result in self.executor.wait(list(self.pending), timeout=1.0):
            i = self.pending.pop(handle)
            status, payload = result
            self.on_result(i, status, payload)
            self.finished += 1
            if self.progress is not None:
                self.progress.update(failed=status != "ok")
            if status != "ok" and self.checkpoint is not None:
                self.checkpoint()
                self.last = time.monotonic()
        now = time.monotonic()
        if self.checkpoint is not None and now - self.last > self.checkpoint_interval:
            self.checkpoint()
            self.last = now

    def interrupt(self) -> bool:
        """After a Ctrl-C: the first cancels the queued units and lets the running ones
        finish, the second stops them.  True when the loop must stop now."""
        self.interrupted += 1
        if self.interrupted == 1:
            cancelled = self.executor.cancel(list(self.pending))
            for h in cancelled:
                self.pending.pop(h, None)
            if self.pending:
                self.say(f"interrupted: no new unit will start ({len(cancelled)} submitted "
                         f"unit(s) cancelled); waiting for the {len(self.pending)} running "
                         "to finish and keeping their results (Ctrl-C again to stop them "
                         "now); run the same command again to resume")
            return False
        self.say("stopping the running units now")
        self.executor.terminate()
        self.pending.clear()
        return True
