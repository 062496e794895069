"""Progress as tqdm bars on a terminal: the CLI's progress callback.

Library code reports progress through a callback (:mod:`conmax3d.progress`); the CLI
passes a :class:`ProgressBars`, which draws one bar per stage with the time left, or
plain lines (:mod:`conmax3d.progress_lines`) when stderr is not a terminal.
"""

from __future__ import annotations

import sys
from typing import Any

#: What a stage's bar counts (every other stage counts frames).
UNITS = {"train": "it", "bench": "run", "report": "step"}


class ProgressBars:
    """Turns progress callbacks into tqdm bars, one per stage (each with the time left);
    plain lines when stderr is not a terminal (:mod:`conmax3d.progress_lines`).

    Args:
        enabled: False reports nothing (``--quiet``).
    """

    def __init__(self, enabled: bool) -> None:
        from conmax3d.progress_lines import ProgressLines

        self.enabled = enabled
        self.bars: dict[str, Any] = {}
        self.lines = None if sys.stderr.isatty() else ProgressLines(sys.stderr)

    def __call__(self, stage: str, done: int, total: int) -> None:
        if not self.enabled:
            return
        if self.lines is not None:
            self.lines(stage, done, total)
            return
        from tqdm import tqdm

        bar = self.bars.get(stage)
        if bar is None:
            bar = self.bars[stage] = tqdm(
                total=total,
                desc=f"{stage:>8}",
                unit=UNITS.get(stage, "frame"),
                leave=True,
                dynamic_ncols=True,
                file=sys.stderr,
            )
        bar.update(done - bar.n)
        if done >= total:
            bar.close()
            self.bars.pop(stage, None)
