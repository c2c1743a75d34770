"""A one-line progress bar with rate and ETA that degrades to nothing.

It draws only when enabled *and* its stream is a terminal, so logs, pipes, CI and tests
see no control characters.
"""

from __future__ import annotations

import sys
import time

__all__ = ["ProgressBar", "format_duration"]


def format_duration(seconds: float) -> str:
    """``h:mm:ss`` (or ``m:ss``) for a duration; ``?`` when unknown."""
    if seconds is None or not seconds >= 0 or seconds == float("inf"):
        return "?"
    s = int(round(seconds))
    h, rem = divmod(s, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


class ProgressBar:
    """Progress over ``total`` tasks.

    Parameters
    ----------
    total : int
        Tasks to run in this invocation.
    enabled : bool
        False draws nothing.
    stream : file-like, optional
        Default ``sys.stderr``; nothing is drawn unless ``stream.isatty()``.
    unit_per_task : int
        Objects per task, to show objects per second.
    width : int
        Characters of the bar.
    """

    def __init__(self, total: int, enabled: bool = True, stream=None, unit_per_task: int = 0,
                 width: int = 28, min_interval: float = 0.2):
        self.total = int(total)
        self.stream = sys.stderr if stream is None else stream
        isatty = getattr(self.stream, "isatty", None)
        self.active = bool(enabled and self.total > 0 and callable(isatty) and isatty())
        self.unit_per_task = int(unit_per_task)
        self.width = int(width)
        self.min_interval = float(min_interval)
        self.done = 0
        self.failed = 0
        self._t0 = time.monotonic()
        self._last = 0.0

    def update(self, n: int = 1, failed: bool = False) -> None:
        """Count ``n`` finished tasks (``failed``: they failed)."""
        self.done += n
        if failed:
            self.failed += n
        if self.active:
            now = time.monotonic()
            if now - self._last >= self.min_interval or self.done >= self.total:
                self._last = now
                self._draw(now)

    def line(self, now: float | None = None) -> str:
        """The text of the bar (without the carriage return)."""
        now = time.monotonic() if now is None else now
        elapsed = max(now - self._t0, 1e-9)
        frac = self.done / self.total if self.total else 1.0
        fill = int(round(frac * self.width))
        rate = self.done / elapsed
        eta = (self.total - self.done) / rate if rate > 0 else None
        parts = [f"[{'#' * fill}{'.' * (self.width - fill)}]", f"{self.done}/{self.total} tasks"]
        if self.unit_per_task:
            parts.append(f"{rate * self.unit_per_task:.1f} obj/s")
        else:
            parts.append(f"{rate:.2f} tasks/s")
        parts.append(f"elapsed {format_duration(elapsed)}")
        parts.append(f"ETA {format_duration(eta)}")
        if self.failed:
            parts.append(f"{self.failed} failed")
        return " ".join(parts)

    def _draw(self, now):
        self.stream.write("\r" + self.line(now) + "\x1b[K")
        self.stream.flush()

    def close(self) -> None:
        """Finish the line."""
        if self.active:
            self._draw(time.monotonic())
            self.stream.write("\n")
            self.stream.flush()
            self.active = False

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
