"""Input checks and mask geometry shared by the embedders."""

from __future__ import annotations

import numpy as np

from conmax3d.errors import InputError
from conmax3d.features.common import check_image


def check_inputs(image: np.ndarray, masks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Validate ``image`` (``uint8 (H, W, 3)``) and ``masks`` (``bool (n, H, W)``, non-empty)."""
    image = check_image(image)
    masks = np.asarray(masks)
    if masks.ndim != 3 or masks.shape[1:] != image.shape[:2]:
        raise InputError(f"masks of shape {masks.shape} do not match an image of {image.shape}")
    if masks.dtype != bool:
        raise InputError(f"masks must be boolean, got {masks.dtype}")
    empty = np.flatnonzero(~masks.any(axis=(1, 2)))
    if empty.size:
        raise InputError(f"mask {int(empty[0])} is empty")
    return image, np.ascontiguousarray(masks)


def mask_boxes(masks: np.ndarray) -> np.ndarray:
    """``int64 (n, 4)`` bounding boxes ``x0, y0, x1, y1`` (exclusive) of non-empty masks."""
    rows: np.ndarray = np.any(masks, axis=2)
    cols: np.ndarray = np.any(masks, axis=1)
    y0 = rows.argmax(1)
    y1 = masks.shape[1] - rows[:, ::-1].argmax(1)
    x0 = cols.argmax(1)
    x1 = masks.shape[2] - cols[:, ::-1].argmax(1)
    return np.stack([x0, y0, x1, y1], axis=1).astype(np.int64)
