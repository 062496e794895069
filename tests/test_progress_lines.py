"""Plain progress lines (stderr not a terminal): throttled, with the time left."""

from __future__ import annotations

import io

from conmax3d.progress_lines import ProgressLines, eta_seconds, format_seconds


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_format_and_eta():
    assert format_seconds(65) == "1:05" and format_seconds(3723) == "1:02:03"
    assert eta_seconds(10.0, 2, 10) == 40.0 and eta_seconds(5.0, 0, 10) is None


def test_lines_every_interval_with_time_left_and_a_last_line():
    out, clock = io.StringIO(), Clock()
    p = ProgressLines(out, interval=10, clock=clock)
    p("frames", 0, 100)
    for i in range(1, 101):
        clock.t = i * 0.5  # 0.5 s per frame
        p("frames", i, 100)
    lines = out.getvalue().splitlines()
    assert lines[0] == "frames: 20/100 (20%), 0:10 elapsed, about 0:40 left"
    assert len(lines) == 5 and lines[-1] == "frames: 100/100 (100%), 0:50 elapsed, done"


def test_a_short_stage_prints_nothing():
    out, clock = io.StringIO(), Clock()
    p = ProgressLines(out, interval=10, clock=clock)
    p("concepts", 0, 3)
    clock.t = 2
    p("concepts", 3, 3)
    assert out.getvalue() == ""
