"""The local executor: same results as one process, worker deaths retried or named."""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
import pytest
from dying_segmenter import DyingSegmenter

from conmax3d.cache import Cache
from conmax3d.errors import ConMax3DError
from conmax3d.features.embedders.color import ColorEmbedder
from conmax3d.features.segmenters.classical import FelzenszwalbSegmenter
from conmax3d.features.segments import compute_segments
from conmax3d.parallel import LocalExecutor, WorkerError, make_executor
from conmax3d.registry import EXECUTORS
from conmax3d.sources import open_source


def _square(shared: int, item: int) -> int:
    return shared * item * item


def _fail_on_three(shared: int, item: int) -> int:
    if item == 3:
        raise ConMax3DError("item 3 is bad")
    return item


@pytest.mark.parametrize("workers", [1, 2])
def test_map_returns_every_result_once(workers):
    got: dict[int, int] = {}
    LocalExecutor(workers=workers).map(
        _square, 2, list(range(9)), on_result=lambda p, r: got.__setitem__(p, r)
    )
    assert got == {i: 2 * i * i for i in range(9)}


def test_an_error_raised_by_the_task_propagates_unchanged():
    with pytest.raises(ConMax3DError, match="item 3 is bad"):
        LocalExecutor(workers=2).map(_fail_on_three, None, list(range(6)), on_result=print)


def test_registry_and_defaults():
    assert {"local", "ray"} <= set(EXECUTORS.names())
    ex = make_executor(None)
    assert ex.name == "local" and ex.n_workers >= 1
    with pytest.raises(ConMax3DError, match="workers"):
        LocalExecutor(workers=-1)


def _tables(frames, segmenter, cache, workers):
    return compute_segments(
        frames, segmenter, ColorEmbedder(), cache=cache, executor=LocalExecutor(workers=workers)
    )


def _same(a, b):
    for name in ("frame", "area", "bbox", "bits", "embeddings", "thumbs"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def _all_entries_load(root: Path) -> int:
    n = 0
    for p in root.rglob("*.npz"):
        with np.load(p) as z:  # raises on a half-written entry
            _ = [z[k] for k in z.files]
        n += 1
    return n


@pytest.fixture
def frames(synthetic_scene):
    return open_source(synthetic_scene, long_side=96)


def test_two_workers_give_the_table_of_one_process(frames, tmp_path):
    seg = FelzenszwalbSegmenter()
    one = _tables(frames, seg, None, 1)
    two = _tables(frames, seg, Cache(tmp_path / "c"), 2)
    _same(one, two)
    assert _all_entries_load(tmp_path / "c") == 2 * len(frames) + 1  # masks, embeddings, table


def test_a_killed_worker_is_replaced_and_its_frame_done_again(frames, tmp_path):
    (tmp_path / "deaths").mkdir()
    target = int(frames.load(5).astype(np.int64).sum())
    seg = DyingSegmenter(die_on=target, marker_dir=str(tmp_path / "deaths"), times=1)
    cache = Cache(tmp_path / "c")
    got = _tables(frames, seg, cache, 2)
    assert len(list((tmp_path / "deaths").iterdir())) == 1  # a worker did die
    _same(got, _tables(frames, FelzenszwalbSegmenter(), None, 1))
    # Every entry read or computed once. A frame that was in flight beside the dying one
    # may have stored its entries before its result was lost; its rerun then hits them.
    assert cache.misses + cache.hits == 2 * len(frames) and cache.hits <= 2
    assert _all_entries_load(tmp_path / "c") == 2 * len(frames) + 1
    assert not list((tmp_path / "c").rglob("*.tmp.npz"))


def test_a_frame_that_always_kills_its_worker_fails_naming_it(frames, tmp_path):
    (tmp_path / "deaths").mkdir()
    target = int(frames.load(4).astype(np.int64).sum())
    seg = DyingSegmenter(die_on=target, marker_dir=str(tmp_path / "deaths"), times=99)
    with pytest.raises(WorkerError) as exc:
        _tables(frames, seg, Cache(tmp_path / "c"), 2)
    msg = str(exc.value)
    assert frames.records[4].name in msg and "died" in msg and "\n" not in msg
    _all_entries_load(tmp_path / "c")  # the other frames' entries are whole


def test_resume_after_a_failed_stage_recomputes_only_what_is_missing(frames, tmp_path):
    (tmp_path / "deaths").mkdir()
    target = int(frames.load(7).astype(np.int64).sum())
    seg = DyingSegmenter(die_on=target, marker_dir=str(tmp_path / "deaths"), times=99)
    with pytest.raises(WorkerError):
        _tables(frames, seg, Cache(tmp_path / "c"), 2)
    cache = Cache(tmp_path / "c")
    _tables(frames, FelzenszwalbSegmenter(), cache, 2)
    # Every frame but the failed one was done and kept: only its two entries are computed.
    assert cache.misses == 2 and cache.hits == 2 * (len(frames) - 1)


def test_cache_entries_are_zip_files_written_whole(frames, tmp_path):
    _tables(frames, FelzenszwalbSegmenter(), Cache(tmp_path / "c"), 2)
    for p in (tmp_path / "c").rglob("*.npz"):
        assert zipfile.is_zipfile(p)


def _blas_threads(shared: int, item: int) -> int:
    from threadpoolctl import threadpool_info

    np.ones((64, 64)) @ np.ones((64, 64))  # BLAS loaded in the parent before the fork
    return max(p["num_threads"] for p in threadpool_info())


def test_each_worker_runs_its_native_pools_on_one_thread():
    # numpy's BLAS, loaded with a thread per core in the parent, would run two threads in
    # each worker (and spin when idle): 35 against 28 CPU s on 120 Beer frames.
    out: dict[int, int] = {}
    LocalExecutor(workers=2).map(
        _blas_threads, 0, [0, 1, 2, 3], on_result=lambda pos, r: out.__setitem__(pos, r)
    )
    assert out == {0: 1, 1: 1, 2: 1, 3: 1}
