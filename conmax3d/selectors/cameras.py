"""Camera centres of a posed frame set, for the selectors that need poses (fvs, the oracles)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from conmax3d.errors import InputError

if TYPE_CHECKING:
    from conmax3d.sources.base import FrameSet


def no_poses_message(name: str) -> str:
    """The one message shown when a pose-free input reaches a selector that needs poses."""
    return (
        f"{name} needs camera poses: use an LLFF scene (poses_bounds.npy), a COLMAP project "
        "(sparse/0) or a nerfstudio folder (transforms.json)"
    )


def camera_centers(frames: FrameSet, name: str) -> np.ndarray:
    """``(N, 3)`` camera centres of ``frames``; an :class:`InputError` naming ``name`` if none."""
    if frames.cameras is None:
        raise InputError(no_poses_message(name))
    return np.asarray(frames.cameras.centers, dtype=np.float64)
