"""One frame's work (decode, segment, embed, cache) as a task any executor can run.

:func:`frame_task` runs in a worker (a local process, a Ray task or this process) and
returns only what the selector keeps for the whole set: the segments' areas, boxes,
bit-packed bitmaps and embeddings and the frame's thumbnail. The full-resolution masks never leave
the worker, so what crosses process boundaries, and what the caller holds, is small.
The cache entries it writes are the same, whichever executor runs it.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from conmax3d.cache import Cache, cached
from conmax3d.features.embedders.base import Embedder
from conmax3d.features.masks import mask_boxes
from conmax3d.features.segment_table import (
    downsample_image,
    downsample_masks,
    pack_bitmaps,
    unpack_bitmaps,
)
from conmax3d.features.segmenters.base import Segmenter
from conmax3d.sources.base import FrameSet

log = logging.getLogger(__name__)

#: The timings of one frame's work (``measure`` only where the frame measures were stored
#: too); each is that frame's seconds in its worker, so their sums over the frames are
#: worker time, more than the wall time with several workers.
FRAME_TIMINGS = ("decode", "segment", "embed", "measure")


@dataclass
class FrameShared:
    """What every frame task needs; sent to each worker once.

    Attributes:
        frames: The frame set (content hashes already computed, so workers read no file
            twice).
        segmenter: The segmenter (its model loads lazily, once per worker).
        embedder: The embedder (same).
        hw: Bitmap size ``(h, w)``.
        seg_key: Cache key of the masks, without the frame.
        emb_key: Cache key of the embeddings, without the frame.
        cache: The cache, or None.
        measure_side: Also store the frame measures of each decoded frame, with
            thumbnails of this long side (None: not).
    """

    frames: FrameSet
    segmenter: Segmenter
    embedder: Embedder
    hw: tuple[int, int]
    seg_key: dict[str, Any]
    emb_key: dict[str, Any]
    cache: Cache | None
    measure_side: int | None = None


class LazyFrame:
    """Decodes frame ``i`` on first use only, so that cache hits decode nothing."""

    def __init__(self, frames: FrameSet, index: int, timings: dict[str, float]) -> None:
        self.frames, self.index, self.timings = frames, index, timings
        self._image: np.ndarray | None = None

    @property
    def decoded(self) -> bool:
        """Whether the frame was decoded (some cache entry was missing)."""
        return self._image is not None

    def get(self) -> np.ndarray:
        if self._image is None:
            t0 = time.perf_counter()
            self._image = self.frames.load(self.index)
            self.timings["decode"] += time.perf_counter() - t0
        return self._image


def frame_segments(
    frames: FrameSet,
    i: int,
    segmenter: Segmenter,
    embedder: Embedder,
    hw: tuple[int, int],
    seg_key: dict[str, Any],
    emb_key: dict[str, Any],
    cache: Cache | None,
    t: dict[str, float],
    image: LazyFrame | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Masks ``(n, H, W)``, thumbnail and embeddings of frame ``i``, through the cache.

    ``image`` is the frame, decoded on first use (default: a new one).
    """
    h = frames.content_hash(i)
    image = LazyFrame(frames, i, t) if image is None else image

    def run_segment() -> dict[str, np.ndarray]:
        img = image.get()
        t0 = time.perf_counter()
        masks = segmenter.segment(img)
        t["segment"] += time.perf_counter() - t0
        return {
            "packed": pack_bitmaps(masks),
            "shape": np.array(masks.shape, dtype=np.int64),
            "thumb": downsample_image(img, hw),
        }

    seg = cached(cache, "masks", {**seg_key, "frame": h}, run_segment)
    shape = tuple(int(v) for v in seg["shape"])
    masks = unpack_bitmaps(seg["packed"], (shape[1], shape[2]))
    thumb = seg["thumb"] if seg["thumb"].shape[:2] == hw else downsample_image(image.get(), hw)

    def run_embed() -> dict[str, np.ndarray]:
        img = image.get()
        t0 = time.perf_counter()
        emb = embedder.embed(img, masks) if masks.shape[0] else np.zeros((0, 1), np.float32)
        t["embed"] += time.perf_counter() - t0
        return {"embeddings": np.asarray(emb, dtype=np.float32)}

    emb = cached(cache, "embeddings", {**emb_key, "frame": h}, run_embed)["embeddings"]
    return masks, thumb, emb


def frame_task(shared: FrameShared, i: int) -> dict[str, Any]:
    """Decode, segment and embed frame ``i`` through the cache; its compact arrays.

    Returns:
        ``area``, ``bbox``, ``bits`` (bit-packed bitmaps), ``embeddings`` (one row per
        segment), ``thumb``, ``timings`` (seconds decoding, segmenting, embedding) and the
        cache ``hits`` and ``misses`` of this frame.
    """
    from conmax3d.features.frame_quality import has_measures, store_measures

    t = {"decode": 0.0, "segment": 0.0, "embed": 0.0}
    cache = shared.cache
    hits0, misses0 = (cache.hits, cache.misses) if cache is not None else (0, 0)
    image = LazyFrame(shared.frames, i, t)
    masks, thumb, emb = frame_segments(
        shared.frames,
        i,
        shared.segmenter,
        shared.embedder,
        shared.hw,
        shared.seg_key,
        shared.emb_key,
        cache,
        t,
        image,
    )
    side = shared.measure_side
    if (
        side is not None
        and cache is not None
        and image.decoded
        and not has_measures(cache, shared.frames, i, side)
    ):
        t0 = time.perf_counter()
        store_measures(cache, shared.frames, i, image.get(), side)
        t["measure"] = time.perf_counter() - t0
    hits, misses = 0, 0
    if cache is not None:
        # The caller adds these to its own counters (the same object, in one process).
        hits, misses = cache.hits - hits0, cache.misses - misses0
        cache.hits, cache.misses = hits0, misses0
    n = masks.shape[0]
    return {
        "area": masks.reshape(n, -1).sum(1).astype(np.int32),
        "bbox": mask_boxes(masks).astype(np.int32),
        "bits": pack_bitmaps(downsample_masks(masks, shared.hw)),
        "embeddings": np.asarray(emb, np.float32),
        "thumb": thumb,
        "timings": t,
        "hits": hits,
        "misses": misses,
    }


def warm_up(shared: FrameShared) -> None:
    """Load the segmenter's and the embedder's libraries and weights in this process.

    Run once on a tiny image before workers are forked (``prepare`` of
    :meth:`conmax3d.parallel.Executor.map`), so that they inherit them.
    """
    image = np.zeros((64, 64, 3), np.uint8)
    image[:, 32:] = 255
    masks = np.zeros((1, 64, 64), bool)
    masks[0, :, :32] = True
    try:
        shared.segmenter.segment(image)
        shared.embedder.embed(image, masks)
    except Exception as exc:  # only a head start: the workers load what is missing
        log.debug("warm-up before forking the workers failed: %s", exc)
