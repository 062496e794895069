"""An interrupted selection resumes from its cache: no finished frame or stage is redone."""

from __future__ import annotations

import pytest

import conmax3d
from conmax3d.parallel import LocalExecutor

FAST = {"embedder": "color"}


class Interrupt:
    """A progress callback that interrupts the run (as Ctrl-C would) after ``at`` frames."""

    def __init__(self, at: int) -> None:
        self.at = at

    def __call__(self, stage: str, done: int, total: int) -> None:
        if stage == "frames" and done >= self.at:
            raise KeyboardInterrupt


@pytest.mark.parametrize("workers", [1, 2])
def test_an_interrupted_run_resumes_with_the_frames_it_finished(synthetic_scene, tmp_path, workers):
    cache = tmp_path / "c"
    ex = LocalExecutor(workers=workers)
    with pytest.raises(KeyboardInterrupt):
        conmax3d.select(
            synthetic_scene, 3, params=FAST, cache_dir=cache, executor=ex, progress=Interrupt(5)
        )
    again = conmax3d.select(synthetic_scene, 3, params=FAST, cache_dir=cache, executor=ex)
    n = len(again.frames)
    # At least the 5 reported frames were kept (2 entries each); the concepts were computed
    # once, on the second run, and so were the default's measures (at most one entry per
    # frame and the pool's) and its motion coordinate (stages after the one interrupted).
    assert again.result.stats["cache_hits"] >= 2 * 5
    assert again.result.stats["cache_misses"] <= 2 * (n - 5) + 1 + (n + 1) + 1
    ref = conmax3d.select(synthetic_scene, 3, params=FAST, use_cache=False)
    assert again.indices == ref.indices
    # A third run, another k: every stage comes from the cache.
    third = conmax3d.select(synthetic_scene, 4, params=FAST, cache_dir=cache, executor=ex)
    assert third.result.stats["cache_misses"] == 0
    assert third.result.timings["concepts"] < 0.5
