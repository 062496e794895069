"""Progress reporting: library code calls a callback; only the CLI draws bars."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from typing import TypeVar

T = TypeVar("T")

#: ``callback(stage, done, total)``: called with done=0 when a stage starts and done=total
#: when it ends. ``stage`` is a short label such as "segment" or "embed".
ProgressCallback = Callable[[str, int, int], None]


def no_progress(stage: str, done: int, total: int) -> None:
    """The default callback: report nothing."""


def track(
    items: Iterable[T], stage: str, total: int, callback: ProgressCallback | None
) -> Iterator[T]:
    """Yield ``items`` while reporting progress of ``stage`` to ``callback``."""
    cb = callback or no_progress
    cb(stage, 0, total)
    done = 0
    for item in items:
        yield item
        done += 1
        cb(stage, done, total)
    if done != total:
        cb(stage, total, total)
