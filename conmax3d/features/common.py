"""Helpers shared by the segmenters: input checks, mask ordering and parameter export."""

from __future__ import annotations

import dataclasses
import re
from typing import Any

import numpy as np

from conmax3d.errors import InputError, UsageError


def check_image(image: np.ndarray) -> np.ndarray:
    """``image`` as a contiguous ``uint8 (H, W, 3)`` array, or an :class:`InputError`."""
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise InputError(
            f"expected an RGB image as uint8 (H, W, 3), got {image.dtype} {image.shape}"
        )
    if image.shape[0] < 1 or image.shape[1] < 1:
        raise InputError(f"empty image of shape {image.shape}")
    return np.ascontiguousarray(image)


def sort_by_area(masks: np.ndarray) -> np.ndarray:
    """Masks ``bool (n, H, W)`` ordered by area, largest first (ties keep their order)."""
    if masks.shape[0] < 2:
        return masks
    areas = masks.reshape(masks.shape[0], -1).sum(1)
    return masks[np.argsort(-areas, kind="stable")]


def component_params(component: Any) -> dict[str, Any]:
    """A dataclass component's parameters: its public fields that change the output.

    Fields whose metadata sets ``runtime=True`` (device, batch size) and private fields
    (cached models) are left out, so the cache key does not depend on where it ran.
    """
    out: dict[str, Any] = {"name": component.name}
    for f in dataclasses.fields(component):
        if f.name.startswith("_") or f.metadata.get("runtime", False):
            continue
        value = getattr(component, f.name)
        out[f.name] = list(value) if isinstance(value, tuple) else value
    return out


def check_device(device: str) -> str:
    """Validate a device parameter: ``"auto"``, ``"cpu"``, ``"cuda"`` or ``"cuda:N"``."""
    if not isinstance(device, str) or not (
        device in ("auto", "cpu", "cuda") or re.fullmatch(r"cuda:\d+", device)
    ):
        raise UsageError(f"invalid device={device!r}: expected 'auto', 'cpu', 'cuda' or 'cuda:N'")
    return device


def resolve_device(device: str) -> str:
    """The torch device for a validated ``device`` (``"auto"``: CUDA when available)."""
    if device != "auto":
        return device
    import torch

    return "cuda" if torch.cuda.is_available() else "cpu"
