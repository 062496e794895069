"""Per-frame quality measured from the pixels: sharpness and exposure, relative to neighbours.

A frame's absolute sharpness (variance of the Laplacian of its luma, the measure of the
``sharpness`` baseline and of sharp-frame extractors) depends on what it shows as much as
on blur, and its brightness depends on the scene. What matters to a frame selector is the
comparison with the frames that see almost the same thing: a frame blurred by a shake, or
pushed a stop by auto-exposure, next to neighbours that are not. So both measures are made
relative to the median over each frame's viewpoint neighbours (:func:`relative_quality`):

* blur: ``min(1, sharpness / neighbour median)``;
* exposure: ``2 ** -|log2(mean linear luma / neighbour median)|`` (one stop off: 0.5),
  times the share of pixels that are not clipped (at most 2/255 from black or white)
  beyond what the neighbours clip.

The quality of a frame is the product, in ``[0, 1]`` (1: as good as its neighbours).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from conmax3d.features.motion import grey_thumbnail
from conmax3d.progress import ProgressCallback, no_progress, track

if TYPE_CHECKING:
    from conmax3d.sources.base import FrameSet

_LUMA = np.array([0.299, 0.587, 0.114])


def laplacian_variance(image: np.ndarray) -> float:
    """Variance of the Laplacian of an image's luma (intensities in ``[0, 255]``).

    Args:
        image: ``(H, W, 3)`` RGB or ``(H, W)`` grayscale.
    """
    from scipy import ndimage

    img = np.asarray(image, dtype=np.float64)
    gray = img @ _LUMA if img.ndim == 3 else img
    return float(ndimage.laplace(gray, mode="reflect").var())


def exposure_stats(image: np.ndarray) -> tuple[float, float]:
    """``(mean linear luma, clipped fraction)`` of an ``uint8`` image.

    Linear light is sRGB decoded with a 2.2 power (as the benchmark's exposure variant
    makes it); a pixel is clipped when its luma is within 2/255 of black or white.
    """
    img = np.asarray(image, dtype=np.float64)
    luma = (img @ _LUMA if img.ndim == 3 else img) / 255.0
    clipped = float(np.mean((luma <= 2 / 255) | (luma >= 253 / 255)))
    return float(np.mean(luma**2.2)), clipped


@dataclass
class FrameMeasures:
    """What one pass over the frames gives (pool order).

    Attributes:
        thumbs: ``float32 (n, h, w)`` grey thumbnails (:func:`grey_thumbnail`).
        sharpness: ``(n,)`` variance of the Laplacian at the working resolution.
        brightness: ``(n,)`` mean linear luma.
        clipped: ``(n,)`` fraction of clipped pixels.
    """

    thumbs: np.ndarray
    sharpness: np.ndarray
    brightness: np.ndarray
    clipped: np.ndarray


def measure_frames(
    frames: FrameSet,
    indices: Sequence[int],
    *,
    thumb_side: int = 128,
    progress: ProgressCallback = no_progress,
) -> FrameMeasures:
    """Decode each frame of ``indices`` once and measure it."""
    thumbs, sharp, bright, clip = [], [], [], []
    for i in track(list(indices), "frame quality", len(indices), progress):
        img = frames.load(i)
        thumbs.append(grey_thumbnail(img, thumb_side))
        sharp.append(laplacian_variance(img))
        b, c = exposure_stats(img)
        bright.append(b)
        clip.append(c)
    h, w = thumbs[0].shape if thumbs else (8, 8)
    return FrameMeasures(
        thumbs=np.stack(thumbs) if thumbs else np.zeros((0, h, w), np.float32),
        sharpness=np.asarray(sharp, dtype=np.float64),
        brightness=np.asarray(bright, dtype=np.float64),
        clipped=np.asarray(clip, dtype=np.float64),
    )


def relative_quality(measures: FrameMeasures, neighbours: Sequence[np.ndarray]) -> np.ndarray:
    """``(n,)`` quality in ``[0, 1]`` of each frame against its neighbours (module docstring).

    Args:
        measures: The frames' measures.
        neighbours: ``neighbours[i]`` indices (into the measures) of frame ``i``'s
            viewpoint neighbours, itself included.
    """
    s, b, c = measures.sharpness, measures.brightness, measures.clipped
    q = np.ones(len(s))
    for i, nb in enumerate(neighbours):
        nb = np.asarray(nb, dtype=np.int64)
        ref_s = float(np.median(s[nb]))
        blur = min(1.0, s[i] / ref_s) if ref_s > 0 else 1.0
        ref_b = float(np.median(b[nb]))
        stops = abs(np.log2(max(b[i], 1e-6) / max(ref_b, 1e-6)))
        extra_clip = max(0.0, c[i] - float(np.median(c[nb])))
        q[i] = blur * 2.0**-stops * (1.0 - extra_clip)
    return np.clip(q, 0.0, 1.0)
