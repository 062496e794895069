"""The assembled segment table of a frame set as one cache entry.

A warm run with another ``k`` (or another HDBSCAN or selection parameter) needs the whole
:class:`~conmax3d.features.segment_table.SegmentTable`; reading it from the per-frame entries
means unpacking every frame's full-resolution masks and downsampling them again. This
entry holds the table itself (bitmaps bit-packed), keyed by what it depends on: the
embeddings' key (segmenter, embedder, working size), the bitmap size and the content
hashes of the frames in order. The table keeps its bitmaps packed in memory too, so
they are stored and read as they are. The per-frame entries stay the source of truth: a new
frame, a removed one or another order misses here and is rebuilt from them.
"""

from __future__ import annotations

import hashlib
from typing import Any

from conmax3d.cache import Cache
from conmax3d.features.segment_table import SegmentTable

NAMESPACE = "segment_table"
_VERSION = 1


def table_key(emb_key: dict[str, Any], hw: tuple[int, int], hashes: list[str]) -> dict[str, Any]:
    """The entry's key (the frames' hashes enter as one digest of their sequence)."""
    frames = hashlib.sha256("\n".join(hashes).encode()).hexdigest()
    return {"table": _VERSION, **emb_key, "hw": list(hw), "frames": frames, "n": len(hashes)}


def load_table(cache: Cache | None, key: dict[str, Any]) -> SegmentTable | None:
    """The cached table, or None (no cache, no entry, or an entry of another shape)."""
    if cache is None:
        return None
    z = cache.load(NAMESPACE, key)
    if z is None:
        return None
    hw = (int(key["hw"][0]), int(key["hw"][1]))
    try:
        table = SegmentTable(
            frame=z["frame"],
            area=z["area"],
            bbox=z["bbox"],
            bits=z["bitmaps"],
            embeddings=z["embeddings"],
            thumbs=z["thumbs"],
            hw=hw,
            timings={"decode": 0.0, "segment": 0.0, "embed": 0.0},
        )
    except KeyError:
        return None
    n_seg = len(table)
    if table.bits.shape != (n_seg, (hw[0] * hw[1] + 7) // 8) or table.thumbs.shape[1:3] != hw:
        return None
    cache.hits += 1
    return table


def store_table(cache: Cache | None, key: dict[str, Any], table: SegmentTable) -> None:
    """Write the table (a no-op without a cache)."""
    if cache is None:
        return
    cache.store(
        NAMESPACE,
        key,
        {
            "frame": table.frame,
            "area": table.area,
            "bbox": table.bbox,
            "bitmaps": table.bits,
            "embeddings": table.embeddings,
            "thumbs": table.thumbs,
        },
    )
