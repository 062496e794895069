"""Per-frame work of ConMax3D: segment every frame, embed every segment, cache both.

Frames are processed one at a time (decode, segment, embed), so memory stays bounded by
one frame's masks; what is kept for the whole set are the segments' embeddings, areas,
boxes and their masks downsampled to the coverage-bitmap resolution, bit-packed (one bit
per cell: the table grows by about a kilobyte per segment for its bitmap instead of eight).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from conmax3d.cache import Cache, cached
from conmax3d.features.embedders.base import Embedder
from conmax3d.features.segmenters.base import Segmenter
from conmax3d.parallel.executors import Executor
from conmax3d.progress import ProgressCallback, no_progress
from conmax3d.sources.base import FrameSet

CACHE_VERSION = 1
#: Progress stage of the per-frame work (each frame is decoded, segmented and embedded in
#: one task, so the three advance together).
STAGE = "frames"


@dataclass
class SegmentTable:
    """All segments of a frame set.

    Attributes:
        frame: ``int32 (S,)`` frame index of each segment.
        area: ``int32 (S,)`` pixels at the working resolution.
        bbox: ``int32 (S, 4)`` x0, y0, x1, y1 (exclusive).
        bits: ``uint8 (S, ceil(h * w / 8))`` masks at the bitmap resolution, each row
            ``np.packbits`` of the flattened ``(h, w)`` mask (:func:`pack_bitmaps`).
        embeddings: ``float32 (S, D)`` unit vectors.
        thumbs: ``uint8 (N, h, w, 3)`` frames at the bitmap resolution.
        hw: Bitmap size ``(h, w)``.
        timings: Seconds spent decoding, segmenting and embedding (cache hits cost ~0).
    """

    frame: np.ndarray
    area: np.ndarray
    bbox: np.ndarray
    bits: np.ndarray
    embeddings: np.ndarray
    thumbs: np.ndarray
    hw: tuple[int, int]
    timings: dict[str, float] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.frame.shape[0])

    @property
    def n_pix(self) -> int:
        """Cells of one bitmap."""
        h, w = self.hw
        return h * w

    def bitmaps(self) -> np.ndarray:
        """``bool (S, h, w)``: the bitmaps unpacked (eight times the table's bytes)."""
        return unpack_bitmaps(self.bits, self.hw)


def pack_bitmaps(bitmaps: np.ndarray) -> np.ndarray:
    """``bool (n, h, w)`` -> ``uint8 (n, ceil(h * w / 8))``, one packed row per mask."""
    n_pix = int(np.prod(bitmaps.shape[1:]))
    return np.packbits(bitmaps.reshape(bitmaps.shape[0], n_pix), axis=1)


def unpack_bitmaps(bits: np.ndarray, hw: tuple[int, int]) -> np.ndarray:
    """The inverse of :func:`pack_bitmaps`."""
    flat = np.unpackbits(bits, axis=1, count=hw[0] * hw[1]).astype(bool)
    return flat.reshape(bits.shape[0], *hw)


def bitmap_size(size: tuple[int, int], scale: int) -> tuple[int, int]:
    """Bitmap ``(h, w)`` for a working size ``(W, H)`` downscaled by ``scale``."""
    w, h = size
    return max(1, h // scale), max(1, w // scale)


def downsample_masks(masks: np.ndarray, hw: tuple[int, int]) -> np.ndarray:
    """Area-downsample boolean masks ``(n, H, W)`` to ``(n, h, w)`` (cell on if >= half covered).

    The working image is cropped to a multiple of the cell size first, so at most
    ``scale - 1`` border rows and columns are ignored.
    """
    n, big_h, big_w = masks.shape
    h, w = hw
    sy, sx = big_h // h, big_w // w
    cropped = masks[:, : h * sy, : w * sx].reshape(n * h, sy, w * sx)
    # Element-wise sums over a cell's rows, then its columns: a reduction over the inner
    # axes of the 5-d view costs ten times more per frame.
    rows: np.ndarray = cropped[:, 0].astype(np.uint8 if sy < 256 else np.int32)
    for r in range(1, sy):
        np.add(rows, cropped[:, r], out=rows)
    cells = rows.reshape(n * h, w, sx)
    count: np.ndarray = cells[:, :, 0].astype(np.int64)
    for c in range(1, sx):
        np.add(count, cells[:, :, c], out=count)
    return (2 * count >= sy * sx).reshape(n, h, w)


def downsample_image(image: np.ndarray, hw: tuple[int, int]) -> np.ndarray:
    """Block-average an ``(H, W, 3)`` image to ``(h, w, 3)`` (same grid as the bitmaps)."""
    big_h, big_w = image.shape[:2]
    h, w = hw
    sy, sx = big_h // h, big_w // w
    blocks = image[: h * sy, : w * sx].reshape(h, sy, w, sx, 3).astype(np.float32)
    return np.round(blocks.mean(axis=(1, 3))).astype(np.uint8)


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
    from conmax3d.features.frame_task import FrameShared, frame_task, warm_up
    from conmax3d.features.table_cache import load_table, store_table, table_key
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
    builder = _TableBuilder(n, hw)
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


def _row_layout(hw: tuple[int, int], dims: int) -> dict[str, tuple[Any, tuple[int, ...]]]:
    """The table's per-segment arrays: dtype and the shape of one row."""
    return {
        "area": (np.int32, ()),
        "bbox": (np.int32, (4,)),
        "bits": (np.uint8, ((hw[0] * hw[1] + 7) // 8,)),
        "embeddings": (np.float32, (dims,)),
    }


class _TableBuilder:
    """The table, appended to frame by frame in frame order as the results arrive.

    Results come in completion order; one that arrives ahead of an unfinished frame waits
    (the executors keep a few frames in flight, so few wait). Each result is copied into
    the table's arrays and dropped at once, so the peak is the table plus a few frames,
    not the table twice (as collecting every result first and concatenating would be).
    The arrays grow in place (``ndarray.resize``: a ``realloc``, which moves large blocks
    without copying them), their capacity projected from the frames so far.
    """

    def __init__(self, n: int, hw: tuple[int, int]) -> None:
        self.n, self.hw = n, hw
        self.next = 0
        self.used = 0
        self.waiting: dict[int, dict[str, Any]] = {}
        self.counts = np.zeros(n, np.int64)
        self.thumbs = np.zeros((n, *hw, 3), np.uint8)
        self.arrays: dict[str, np.ndarray] = {}

    def add(self, i: int, r: dict[str, Any]) -> None:
        self.waiting[i] = r
        while self.next in self.waiting:
            self._append(self.next, self.waiting.pop(self.next))
            self.next += 1

    def _append(self, i: int, r: dict[str, Any]) -> None:
        self.thumbs[i] = r["thumb"]
        m = int(r["area"].shape[0])
        self.counts[i] = m
        if m == 0:
            return
        if not self.arrays:
            layout = _row_layout(self.hw, int(r["embeddings"].shape[1]))
            cap = m * self.n + m  # calloc: pages not written stay unallocated
            self.arrays = {k: np.zeros((cap, *row), dt) for k, (dt, row) in layout.items()}
        end = self.used + m
        cap = self.arrays["area"].shape[0]
        if end > cap:
            projected = end * self.n // (i + 1)
            cap = max(end, projected + projected // 8)
            for a in self.arrays.values():
                a.resize((cap, *a.shape[1:]), refcheck=False)
        for name, a in self.arrays.items():
            a[self.used : end] = r[name]
        self.used = end

    def finish(self) -> SegmentTable:
        """The table (every frame must have been added)."""
        if self.next != self.n:
            raise RuntimeError(f"frames {self.next}..{self.n - 1} are missing")
        arrays = self.arrays
        if not arrays:
            layout = _row_layout(self.hw, 1)
            arrays = {k: np.zeros((0, *row), dt) for k, (dt, row) in layout.items()}
        for a in arrays.values():
            a.resize((self.used, *a.shape[1:]), refcheck=False)
        self.arrays = {}
        return SegmentTable(
            frame=np.repeat(np.arange(self.n, dtype=np.int32), self.counts),
            area=arrays["area"],
            bbox=arrays["bbox"],
            bits=arrays["bits"],
            embeddings=arrays["embeddings"],
            thumbs=self.thumbs,
            hw=self.hw,
        )
