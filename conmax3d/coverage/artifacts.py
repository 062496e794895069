"""The artifact layout the report reads: artifacts/conmax3d.npz (docs/selection-schema.md)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from conmax3d.features.segment_table import SegmentTable
    from conmax3d.sources.base import FrameSet


def segment_artifacts(
    table: SegmentTable, labels: np.ndarray, reduced: np.ndarray, frames: FrameSet
) -> dict[str, np.ndarray]:
    """The arrays the report reads (docs/selection-schema.md, artifacts/conmax3d.npz)."""
    return {
        "frame_hw": np.array([frames.height, frames.width], np.int32),
        "bitmap_hw": np.array(table.hw, np.int32),
        "seg_frame": table.frame.astype(np.int32),
        "seg_label": labels.astype(np.int32),
        "seg_area": table.area.astype(np.int32),
        "seg_bbox": table.bbox.astype(np.int32),
        "seg_bitmap": table.bits,
        "embeddings": table.embeddings.astype(np.float16),
        "reduced": reduced.astype(np.float32),
        "thumbs": table.thumbs,
    }
