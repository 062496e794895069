"""ConMax3D's per-frame work over a frame set: segment every frame, embed every segment,
cache both, and assemble the segment table.

Frames are processed one at a time (decode, segment, embed: :mod:`.frame_task`), so memory
stays bounded by one frame's masks; what is kept for the whole set is the
:class:`~conmax3d.features.segment_table.SegmentTable`: the segments' embeddings, areas,
boxes and their masks downsampled to the coverage-bitmap resolution, bit-packed (one bit
per cell: the table grows by about a kilobyte per segment for its bitmap instead of eight).
"""

from __future__ import annotations

from typing import Any

from conmax3d.cache import Cache
from conmax3d.features.embedders.base import Embedder
from conmax3d.features.frame_task import FrameShared, frame_task, warm_up
from conmax3d.features.segment_table import SegmentTable, TableBuilder, bitmap_size
from conmax3d.features.segmenters.base import Segmenter
from conmax3d.features.table_cache import load_table, store_table, table_key
from conmax3d.parallel.executors import Executor
from conmax3d.progress import ProgressCallback, no_progress
from conmax3d.sources.base import FrameSet

CACHE_VERSION = 1
#: Progress stage of the per-frame work (each frame is decoded, segmented and embedded in
#: one task, so the three advance together).
STAGE = "frames"


def compute_segments(
    frames: FrameSet,
    segmenter: Segmenter,
    embedder: Embedder,
    *,
    bitmap_scale: int = 4,
    cache: Cache | None = None,
    progress: ProgressCallback = no_progress,
    executor: Executor | None = None,
    measure_side: int | None = None,
) -> SegmentTable:
    """Segment and embed every frame, reusing cached masks and embeddings.

    The masks' cache key is the frame's content hash, the working size and the
    segmenter's parameters; the embeddings' key adds the embedder's parameters. So a
    new ``k``, ``min_cluster_size`` or bitmap scale recomputes neither. The assembled
    table is cached too (:mod:`conmax3d.features.table_cache`), so that a warm run reads
    one entry instead of every frame's masks.

    Frames are processed by ``executor`` (default: the ``local`` executor, one process
    per core); the result does not depend on which executor or how many workers.

    With ``measure_side`` and a cache, a frame decoded here also gets its
    :mod:`~conmax3d.features.frame_quality` measures stored (thumbnails of that long side),
    so that a selector that needs them next does not decode it again.
    """
    from conmax3d.parallel import make_executor

    hw = bitmap_size(frames.size, bitmap_scale)
    seg_key: dict[str, Any] = {
        "v": CACHE_VERSION,
        "size": list(frames.size),
        "segmenter": segmenter.params(),
    }
    emb_key = {**seg_key, "embedder": embedder.params()}
    t = {"decode": 0.0, "segment": 0.0, "embed": 0.0}
    n = len(frames)
    hashes = [frames.content_hash(i) for i in range(n)]
    tkey = table_key(emb_key, hw, hashes)
    found = load_table(cache, tkey)
    if found is not None:
        progress(STAGE, n, n)
        return found
    builder = TableBuilder(n, hw)
    done = 0

    def collect(i: int, r: dict[str, Any]) -> None:
        nonlocal done
        for name, sec in r["timings"].items():
            t[name] = t.get(name, 0.0) + sec
        if cache is not None:
            cache.hits += r["hits"]
            cache.misses += r["misses"]
        builder.add(i, r)
        done += 1
        progress(STAGE, done, n)

    progress(STAGE, 0, n)
    shared = FrameShared(frames, segmenter, embedder, hw, seg_key, emb_key, cache, measure_side)
    make_executor(executor).map(
        frame_task,
        shared,
        list(range(n)),
        on_result=collect,
        label=lambda i: f"frame {frames.records[i].name}",
        prepare=warm_up,
    )
    table = builder.finish()
    table.timings = t
    store_table(cache, tkey, table)
    return table
