"""The segment table of a frame set: every segment's frame, area, box, embedding and
coverage bitmap (bit-packed), and the frames' thumbnails at the bitmap resolution.

Besides the table: the bitmap helpers (packing, downsampling masks and frames to the bitmap
grid) and :class:`TableBuilder`, which assembles the table from the per-frame results
(:func:`conmax3d.features.frame_task.frame_task`) as they arrive.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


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


def _row_layout(hw: tuple[int, int], dims: int) -> dict[str, tuple[Any, tuple[int, ...]]]:
    """The table's per-segment arrays: dtype and the shape of one row."""
    return {
        "area": (np.int32, ()),
        "bbox": (np.int32, (4,)),
        "bits": (np.uint8, ((hw[0] * hw[1] + 7) // 8,)),
        "embeddings": (np.float32, (dims,)),
    }


class TableBuilder:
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
