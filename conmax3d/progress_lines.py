"""Progress as plain text lines with the time left, for a stderr that is not a terminal.

Bars redraw with carriage returns, which turn a log file or a CI console into noise; so
when stderr is not a terminal the CLI prints one line per stage every ``interval``
seconds instead (and a last one when a stage that printed ends). A stage shorter than
``interval`` prints nothing.
"""

from __future__ import annotations

import time
from typing import TextIO


def format_seconds(s: float) -> str:
    """``1:05`` for 65 s, ``1:02:03`` past an hour."""
    s = max(0, round(s))
    h, rest = divmod(s, 3600)
    m, sec = divmod(rest, 60)
    return f"{h}:{m:02d}:{sec:02d}" if h else f"{m}:{sec:02d}"


def eta_seconds(elapsed: float, done: int, total: int) -> float | None:
    """Time left at the stage's mean rate so far (None before the first item)."""
    if done <= 0 or total <= 0:
        return None
    return elapsed / done * max(0, total - done)


class ProgressLines:
    """A progress callback writing ``stage done/total (pct), elapsed, about T left`` lines.

    Args:
        stream: Where the lines go.
        interval: Seconds between two lines of one stage.
        clock: Time source (seconds), for tests.
    """

    def __init__(self, stream: TextIO, interval: float = 10.0, clock=time.monotonic) -> None:  # type: ignore[no-untyped-def]
        self.stream = stream
        self.interval = interval
        self.clock = clock
        self._start: dict[str, float] = {}
        self._last: dict[str, float] = {}

    def __call__(self, stage: str, done: int, total: int) -> None:
        now = self.clock()
        start = self._start.setdefault(stage, now)
        last = self._last.get(stage)
        finished = done >= total
        if finished:
            self._start.pop(stage, None)
            self._last.pop(stage, None)
            if last is None:
                return  # a short stage: nothing was printed, nothing to close
        elif now - (last if last is not None else start) < self.interval:
            return
        else:
            self._last[stage] = now
        elapsed = now - start
        pct = 100.0 * done / total if total else 100.0
        line = f"{stage}: {done}/{total} ({pct:.0f}%), {format_seconds(elapsed)} elapsed"
        eta = eta_seconds(elapsed, done, total)
        if finished:
            line += ", done"
        elif eta is not None:
            line += f", about {format_seconds(eta)} left"
        print(line, file=self.stream, flush=True)
