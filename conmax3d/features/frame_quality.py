"""Per-frame quality measured from the pixels: sharpness and exposure, relative to neighbours.

A frame's absolute sharpness (variance of the Laplacian of its luma, the measure of the
``sharpness`` baseline and of sharp-frame extractors) depends on what it shows as much as
on blur, and its brightness depends on the scene. What matters to a frame selector is the
comparison with the frames that see almost the same thing: a frame blurred by a shake, or
pushed a stop by auto-exposure, next to neighbours that are not. So both measures are made
relative to each frame's viewpoint neighbours (:func:`relative_quality`):

* blur: ``min(1, sharpness / the neighbours' upper quartile``) (:data:`SHARP_REFERENCE`);
  the median would be a blurred frame's own value wherever half the neighbours are
  blurred, and a frame 35 times less sharp than the sharp half scored 1;
* exposure: ``2 ** -|log2(mean linear luma / neighbour median)|`` (one stop off: 0.5),
  times the share of pixels that are not clipped (at most 2/255 from black or white)
  beyond what the neighbours clip.

The quality of a frame is the product, in ``[0, 1]`` (1: as good as its neighbours).

:func:`measure_frames` caches each frame's measures by its content, and the pool's
together, so that another ``k`` decodes nothing and reads one entry, and measures the
missing frames on every core.
"""

from __future__ import annotations

import dataclasses
import hashlib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from conmax3d.cache import Cache
from conmax3d.features.motion import grey_thumbnail
from conmax3d.progress import ProgressCallback, no_progress

if TYPE_CHECKING:
    from conmax3d.parallel import Executor
    from conmax3d.sources.base import FrameSet

_LUMA = np.array([0.299, 0.587, 0.114])

#: Percentile of the neighbours' sharpness that a frame's is compared with: the upper
#: quartile stays a sharp frame's value while up to about 3 in 4 neighbours are blurred
#: (with half of horns' frames strongly blurred at random, the median scored 4 of the 31
#: blurred frames above 0.8, the upper quartile none; on the clean frames both give the
#: same quality levels).
SHARP_REFERENCE = 75.0

#: A frame with a viewpoint neighbour this many times sharper is outshone
#: (:func:`outshone`): on clean pools of the shared scenes (at most 64 evenly spaced frames
#: each) no frame of the LLFF scenes is, 1-7 of 64 of fox, DTU, beer and bonsai, 23 of the
#: red kitchen's and 31 of the phone room's.
OUTSHONE = 2.0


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


#: Version of the ``frame_measures`` cache entries (bump when a measure changes).
MEASURES_VERSION = 1
#: Cache namespace of the per-frame measures.
NAMESPACE = "frame_measures"
#: Cache namespace of a whole pool's measures in one entry: a warm call reads one file
#: instead of one per frame (50 horns frames: 0.2 s; 5,400 frames would be about 20 s).
POOL_NAMESPACE = "frame_measures_pool"
STAGE = "frame quality"


def measure_image(image: np.ndarray, thumb_side: int = 128) -> dict[str, np.ndarray]:
    """One decoded frame's measures, as the arrays of its cache entry."""
    b, c = exposure_stats(image)
    return {
        "thumb": grey_thumbnail(image, thumb_side),
        "sharpness": np.array(laplacian_variance(image)),
        "brightness": np.array(b),
        "clipped": np.array(c),
    }


@dataclass
class MeasureShared:
    """What every frame's measuring task needs (sent to each worker once)."""

    frames: FrameSet
    thumb_side: int
    cache: Cache | None


def measures_key(frames: FrameSet, i: int, thumb_side: int) -> dict[str, Any]:
    """Cache key of frame ``i``'s measures: its content, the working size, the thumbnail."""
    return {
        "v": MEASURES_VERSION,
        "frame": frames.content_hash(i),
        "size": list(frames.size),
        "thumb_side": thumb_side,
    }


def pool_digest(frames: FrameSet, indices: Sequence[int]) -> str:
    """Digest of the frames' contents in pool order (the key of what a whole pool gives)."""
    return hashlib.sha256("".join(frames.content_hash(i) for i in indices).encode()).hexdigest()


def pool_key(frames: FrameSet, indices: Sequence[int], thumb_side: int) -> dict[str, Any]:
    """Cache key of a whole pool's measures: the frames' contents in pool order."""
    return {
        "v": MEASURES_VERSION,
        "frames": pool_digest(frames, indices),
        "size": list(frames.size),
        "thumb_side": thumb_side,
    }


def measure_task(shared: MeasureShared, i: int) -> dict[str, np.ndarray]:
    """Decode and measure frame ``i`` and store its entry (runs in a worker).

    Only frames the caller found missing come here, so the cache's counters are left to
    the caller (in this process they are the same object, and would count twice).
    """
    return store_measures(shared.cache, shared.frames, i, shared.frames.load(i), shared.thumb_side)


def has_measures(cache: Cache, frames: FrameSet, i: int, thumb_side: int) -> bool:
    """Whether frame ``i``'s measures are cached already (not counted as a hit or miss)."""
    return cache.path(NAMESPACE, measures_key(frames, i, thumb_side)).is_file()


def store_measures(
    cache: Cache | None, frames: FrameSet, i: int, image: np.ndarray, thumb_side: int
) -> dict[str, np.ndarray]:
    """Measure frame ``i`` from its decoded ``image`` and store the entry (not counted).

    Also called by the segmenting frame task, which has the image decoded already, so
    that a cold run decodes each frame once.
    """
    arrays = measure_image(image, thumb_side)
    if cache is not None:
        cache.store(NAMESPACE, measures_key(frames, i, thumb_side), arrays)
    return arrays


def measure_frames(
    frames: FrameSet,
    indices: Sequence[int],
    *,
    thumb_side: int = 128,
    cache: Cache | None = None,
    executor: Executor | str | None = None,
    progress: ProgressCallback = no_progress,
) -> FrameMeasures:
    """Measure each frame of ``indices``, through the cache.

    Cached frames are read here; the others are decoded and measured by ``executor``
    (default: ``local``, one process per core), each frame once. The result does not
    depend on the executor or on what was cached.
    """
    from conmax3d.parallel import make_executor

    idx = [int(i) for i in indices]
    pkey = pool_key(frames, idx, thumb_side)
    if cache is not None and idx:
        found = cache.load(POOL_NAMESPACE, pkey)
        cache.hits += found is not None
        cache.misses += found is None
        if found is not None:
            progress(STAGE, len(idx), len(idx))
            return FrameMeasures(**found)
    rows: dict[int, dict[str, np.ndarray]] = {}
    todo = []
    progress(STAGE, 0, len(idx))
    for i in idx:
        found = None
        if cache is not None:
            found = cache.load(NAMESPACE, measures_key(frames, i, thumb_side))
            cache.hits += found is not None
            cache.misses += found is None
        if found is None:
            todo.append(i)
        else:
            rows[i] = found

    def collect(pos: int, r: dict[str, np.ndarray]) -> None:
        rows[todo[pos]] = r
        progress(STAGE, len(rows), len(idx))

    if todo:
        make_executor(executor).map(
            measure_task,
            MeasureShared(frames, thumb_side, cache),
            todo,
            on_result=collect,
            label=lambda i: f"frame {frames.records[i].name}",
        )
    progress(STAGE, len(idx), len(idx))
    if not idx:
        return FrameMeasures(
            thumbs=np.zeros((0, 8, 8), np.float32),
            sharpness=np.zeros(0),
            brightness=np.zeros(0),
            clipped=np.zeros(0),
        )
    thumbs = np.stack([rows[i]["thumb"] for i in idx]).astype(np.float32, copy=False)
    out = FrameMeasures(
        thumbs=thumbs,
        **{
            name: np.array([float(rows[i][name]) for i in idx], dtype=np.float64)
            for name in ("sharpness", "brightness", "clipped")
        },
    )
    if cache is not None:
        cache.store(POOL_NAMESPACE, pkey, dataclasses.asdict(out))
    return out


def outshone(
    sharpness: np.ndarray, neighbours: Sequence[np.ndarray], ratio: float = OUTSHONE
) -> np.ndarray:
    """``(n,)`` bool: whether a viewpoint neighbour of a frame is ``ratio`` times sharper.

    The pairwise test catches what a reference over the neighbours cannot: a blurred frame
    among blurred neighbours, next to one sharp frame that sees almost the same.

    Args:
        sharpness: ``(n,)`` sharpness of each frame.
        neighbours: ``neighbours[i]``: indices of frame ``i``'s viewpoint neighbours.
        ratio: How much sharper a neighbour must be.
    """
    s = np.asarray(sharpness, dtype=np.float64)
    return np.array(
        [
            s[np.asarray(nb, dtype=np.int64)].max() >= ratio * s[i]
            for i, nb in enumerate(neighbours)
        ],
        dtype=bool,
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
        ref_s = float(np.percentile(s[nb], SHARP_REFERENCE))
        blur = min(1.0, s[i] / ref_s) if ref_s > 0 else 1.0
        ref_b = float(np.median(b[nb]))
        stops = abs(np.log2(max(b[i], 1e-6) / max(ref_b, 1e-6)))
        extra_clip = max(0.0, c[i] - float(np.median(c[nb])))
        q[i] = blur * 2.0**-stops * (1.0 - extra_clip)
    return np.clip(q, 0.0, 1.0)
