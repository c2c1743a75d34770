"""Progress of a run: a ``tqdm`` bar on a terminal, periodic plain lines everywhere else.

On a terminal the bar shows units done, objects per second and an ETA; in a log file, a
pipe or a batch job (no terminal) a plain line is written every ``interval`` seconds and
at the end, so that a job's log tells how far it got.  The ETA comes from finished work
only: the time before the first unit finished (kernel compilation, worker start-up) does
not count, and no ETA is given before two units have finished.

Work still running can be shown as it goes: :meth:`Progress.watch` polls a function that
returns how much of the running units is done (``measure`` counts objects this way, from
files its workers write) and shows it every second; the first line comes as soon as the
first part of the work is done, and says how long that took (kernel compilation and
worker start-up, on a first run).
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable

__all__ = ["Progress", "format_duration"]


def format_duration(seconds: float | None) -> str:
    """``h:mm:ss`` (or ``m:ss``) for a duration; ``?`` when unknown."""
    if seconds is None or not seconds >= 0 or seconds == float("inf"):
        return "?"
    s = int(round(seconds))
    h, rem = divmod(s, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


class Progress:
    """Progress over ``total`` units of work.

    Parameters
    ----------
    total : int
        Units to run in this invocation.
    unit : str
        What a unit is called (``tasks``, ``chunks``).
    objects_per_unit : int
        Objects per unit, to show objects per second (0: units per second).
    enabled : bool
        False shows nothing at all.
    stream : file-like, optional
        Default ``sys.stderr``.
    interval : float
        Seconds between plain lines when the stream is not a terminal.
    """

    def __init__(self, total: int, unit: str = "tasks", objects_per_unit: int = 0,
                 enabled: bool = True, stream=None, interval: float = 30.0):
        self.total = int(total)
        self.unit = unit
        self.per_unit = int(objects_per_unit)
        self.enabled = bool(enabled) and self.total > 0
        self.stream = sys.stderr if stream is None else stream
        isatty = getattr(self.stream, "isatty", None)
        self.tty = bool(callable(isatty) and isatty())
        self.interval = float(interval)
        self.done = 0
        self.failed = 0
        self.partial = 0  # work done inside units still running (see watch)
        self._poll = None
        self._lock = threading.RLock()
        self._t0 = time.monotonic()
        self._first = None  # (time, done) at the first finished unit
        self._last_line = self._t0
        self._bar = None
        if self.enabled and self.tty:
            from tqdm import tqdm

            self._bar = tqdm(total=self.total, unit=unit[:-1] if unit.endswith("s") else unit,
                             file=self.stream, dynamic_ncols=True, leave=True,
                             bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} {postfix}")

    # ------------------------------------------------------------------ numbers
    def rate(self, now: float | None = None) -> float | None:
        """Units per second since the first unit finished (None before two have)."""
        now = time.monotonic() if now is None else now
        shown = self.done + self.partial
        if self._first is None or shown - self._first[1] < 1 or now <= self._first[0]:
            return None
        return (shown - self._first[1]) / (now - self._first[0])

    def eta(self, now: float | None = None) -> float | None:
        r = self.rate(now)
        return None if not r else max(0, self.total - self.done - self.partial) / r

    def line(self, now: float | None = None) -> str:
        """The plain progress line (what a log gets)."""
        now = time.monotonic() if now is None else now
        shown = min(self.total, self.done + self.partial)
        frac = 100.0 * shown / self.total if self.total else 100.0
        parts = [f"{shown}/{self.total} {self.unit} ({frac:.0f} %)"]
        if self.failed:
            parts.append(f"{self.failed} failed")
        r = self.rate(now)
        if r is not None:
            parts.append(f"{r * self.per_unit:.1f} objects/s" if self.per_unit
                         else f"{r:.3g} {self.unit}/s")
        parts.append(f"elapsed {format_duration(now - self._t0)}")
        parts.append(f"ETA {format_duration(self.eta(now))}")
        return ", ".join(parts)

    # ------------------------------------------------------------------ events
    def update(self, n: int = 1, failed: bool = False) -> None:
        """Count ``n`` finished units (``failed``: they failed)."""
        with self._lock:
            self.done += n
            if failed:
                self.failed += n
            self._refresh(final=self.done >= self.total)

    def watch(self, poll: Callable[[], int], every: float = 1.0) -> _Watch:
        """Show the work done inside running units: ``poll()`` returns it (in units).

        Use as ``with bar.watch(poll): ...``; a thread calls ``poll`` every ``every``
        seconds (and :meth:`update` calls it too, so that a finished unit is not counted
        twice).  ``poll`` must not raise.
        """
        self._poll = poll
        return _Watch(self, every)

    def tick(self) -> None:
        """Poll the running units and show what changed (the watch thread calls this)."""
        with self._lock:
            self._refresh()

    def _refresh(self, final: bool = False) -> None:
        now = time.monotonic()
        if self._poll is not None:
            self.partial = max(0, int(self._poll()))
        shown = self.done + self.partial
        first = self._first is None and shown > 0
        if first:
            self._first = (now, shown)
        if not self.enabled:
            return
        if self._bar is not None:
            r = self.rate(now)
            post = [f"{r * self.per_unit:.1f} obj/s" if (r and self.per_unit) else "",
                    f"ETA {format_duration(self.eta(now))}",
                    f"{self.failed} failed" if self.failed else ""]
            self._bar.set_postfix_str(" ".join(p for p in post if p), refresh=False)
            self._bar.update(min(self.total, shown) - self._bar.n)
            if first and self._poll is not None:
                self.write(self._first_note(now))
        elif first or final or now - self._last_line >= self.interval:
            if first and self._poll is not None:
                self._print(self._first_note(now))
            self._last_line = now
            self._print(self.line(now))

    def _first_note(self, now: float) -> str:
        return (f"first {self.unit.rstrip('s') or self.unit} done after "
                f"{format_duration(now - self._t0)} (start-up, and kernel compilation on a "
                "first run); the rate and ETA count from here")

    def write(self, message: str) -> None:
        """A message that does not break the bar (always shown, even when disabled)."""
        with self._lock:
            self._write(message)

    def _write(self, message: str) -> None:
        if self._bar is not None:
            self._bar.write(message, file=self.stream)
        else:
            self._print(message)

    def _print(self, text: str) -> None:
        self.stream.write(f"pqrshear: {text}\n")
        self.stream.flush()

    def close(self) -> None:
        """Finish the bar."""
        with self._lock:
            if self._bar is not None:
                self._bar.close()
                self._bar = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


class _Watch:
    """The thread of :meth:`Progress.watch`: ticks until the ``with`` block ends."""

    def __init__(self, progress: Progress, every: float):
        self.progress, self.every = progress, float(every)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="pqrshear-progress",
                                        daemon=True)

    def _run(self) -> None:
        while not self._stop.wait(self.every):
            try:
                self.progress.tick()
            except Exception:  # noqa: BLE001 - progress must never stop a run
                return

    def __enter__(self):
        self._thread.start()
        return self.progress

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        self.progress._poll = None
        return False
