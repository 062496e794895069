"""The summary printed after a run: the stage times of a video run, the two coverages named
apart."""

from __future__ import annotations

import json

import pytest

from conmax3d.cli import main
from tests.sources.test_sources_video import write_video


@pytest.mark.parametrize("k", ["auto", "3"])
def test_a_video_run_records_its_stage_times(tmp_path, capsys, k):
    # -k auto selects twice, the second time from the cached features: the times of the
    # per-frame stages include the first pass's, not only the cache hits' zeros.
    clip = write_video(tmp_path / "clip.mkv", n=12, size=(96, 64))
    out = tmp_path / "out"
    args = ["-q", "select", str(clip), "-k", k, "--k-min", "2", "--no-report"]
    assert main([*args, "--embedder", "color", "--cache", str(tmp_path / "c"), "-o", str(out)]) == 0
    timings = json.loads((out / "selection.json").read_text())["timings"]
    assert timings["segment"] > 0 and timings["embed"] > 0 and timings["decode"] > 0
    text = capsys.readouterr().out
    frame = next(line for line in text.splitlines() if line.startswith("  per-frame work"))
    assert "worker time" in frame and f"segment {timings['segment']:.1f}s" in frame
    time = next(line for line in text.splitlines() if line.startswith("  time: "))
    assert "segment" not in time and "total" in time
    # the concept coverage and -k auto's view coverage, each by its name
    assert "  concept coverage: " in text and "% of the concept pixels all frames cover" in text
    if k == "auto":
        assert "view coverage reaches 0.95" in text and "(view coverage at k = " in text
    assert "coverage reached" not in text
