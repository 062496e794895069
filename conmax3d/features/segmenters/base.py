"""The segmenter role: image -> binary masks.

Every segmenter is a dataclass (its fields are its parameters) with a ``name`` and
``segment(image) -> masks``. Masks are a boolean array ``(n, H, W)``; masks smaller than
``min_mask_area(H, W)`` (sqrt(H*W) pixels, as in the ConMax3D paper) are dropped by
:func:`drop_small_masks`, which every implementation applies last.
"""

from __future__ import annotations

import math
from typing import Any, Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Segmenter(Protocol):
    """Splits an image into class-agnostic regions."""

    name: str

    def segment(self, image: np.ndarray) -> np.ndarray:
        """Masks of ``image`` (``uint8 (H, W, 3)``) as ``bool (n, H, W)``."""
        ...

    def params(self) -> dict[str, Any]:
        """Parameters that change the output (the cache key and selection.json)."""
        ...


def min_mask_area(height: int, width: int) -> int:
    """Smallest kept mask, in pixels: sqrt(H * W)."""
    return math.ceil(math.sqrt(height * width))


def drop_small_masks(masks: np.ndarray) -> np.ndarray:
    """Keep masks of at least :func:`min_mask_area` pixels."""
    if masks.shape[0] == 0:
        return masks
    keep = masks.reshape(masks.shape[0], -1).sum(1) >= min_mask_area(*masks.shape[1:])
    return masks[keep]


def labels_to_masks(labels: np.ndarray) -> np.ndarray:
    """Turn a label image ``(H, W)`` into one boolean mask per label, in label order."""
    ids = np.unique(labels)
    return labels[None] == ids[:, None, None]
