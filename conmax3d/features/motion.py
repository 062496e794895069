"""Image motion between consecutive frames, estimated from the frames themselves.

The estimate is block phase correlation on small grey thumbnails. For each consecutive
pair ``(a, b)`` a global shift is found first by phase correlation of the whole
(Hann-windowed) thumbnails; then the thumbnail is cut into a ``grid x grid`` array of
cells and each cell of ``b`` is phase-correlated with the cell of ``a`` displaced by the
rounded global shift, which gives a local displacement per cell (so rotation about the
optical axis, zoom and parallax, whose local motions cancel in the global shift, still
count). The peak is refined to sub-pixel precision by a parabola through it and its two
neighbours on each axis. A step's displacement vector is the per-axis median of the cell
vectors and its magnitude the median of the cell magnitudes (robust to a few cells on a
moving object or on flat texture). Displacements are in units of the thumbnail's long side
(0.01: one percent of the frame width), so they do not depend on the thumbnail size.

:func:`cumulative_motion` turns the steps into a coordinate along the capture (0 at the
first frame): the distance ``|m[i] - m[j]|`` is a viewpoint distance that grows with the
camera motion between two frames of a sequence, stays flat across a still pause, and needs
no poses. :func:`keyframe_motion` measures each frame against a reference frame instead
of its predecessor, so that a pause with jitter (or a held stretch played over and over)
does not add up either.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_LUMA = np.array([0.299, 0.587, 0.114], dtype=np.float32)


@dataclass
class ImageMotion:
    """Displacement of each consecutive step of a sequence of frames.

    Attributes:
        vectors: ``(N - 1, 2)`` ``(dx, dy)`` of step ``i -> i + 1``: where the content of
            frame ``i`` moved in frame ``i + 1`` (median cell vector), in thumbnail long
            sides.
        magnitude: ``(N - 1,)`` median length of the cell vectors, in thumbnail long sides.
    """

    vectors: np.ndarray
    magnitude: np.ndarray

    @property
    def cumulative(self) -> np.ndarray:
        """``(N,)`` motion coordinate along the sequence (:func:`cumulative_motion`)."""
        return cumulative_motion(self.magnitude)


def grey_thumbnail(image: np.ndarray, long_side: int = 128) -> np.ndarray:
    """``float32 (h, w)`` luma in ``[0, 1]`` of an RGB or grey ``uint8`` image, long side
    ``long_side`` (box-filtered; never upscaled)."""
    from PIL import Image

    img = np.asarray(image)
    grey = img.astype(np.float32) @ _LUMA if img.ndim == 3 else img.astype(np.float32)
    h, w = grey.shape
    s = min(1.0, long_side / max(h, w))
    size = (max(8, round(w * s)), max(8, round(h * s)))
    if size != (w, h):
        grey = np.asarray(
            Image.fromarray(grey, mode="F").resize(size, Image.Resampling.BOX), dtype=np.float32
        )
    return grey / 255.0


def _peak_offsets(corr: np.ndarray) -> np.ndarray:
    """``(..., 2)`` sub-pixel ``(dy, dx)`` of the peaks of circular correlations ``(..., h, w)``."""
    h, w = corr.shape[-2:]
    flat = corr.reshape(-1, h, w)
    out = np.empty((len(flat), 2))
    for n, c in enumerate(flat):
        y, x = np.unravel_index(int(np.argmax(c)), c.shape)
        sub = []
        for size, pos, lo, hi in (
            (h, y, c[(y - 1) % h, x], c[(y + 1) % h, x]),
            (w, x, c[y, (x - 1) % w], c[y, (x + 1) % w]),
        ):
            denom = lo - 2 * c[y, x] + hi
            frac = 0.5 * (lo - hi) / denom if denom < 0 else 0.0
            p = pos + float(np.clip(frac, -0.5, 0.5))
            sub.append(p - size if p > size / 2 else p)  # wrap to a signed shift
        out[n] = sub
    return out.reshape(*corr.shape[:-2], 2)


def phase_shifts(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(..., 2)`` shift ``(dy, dx)`` with ``b(x) ~ a(x - shift)``, by phase correlation.

    Args:
        a: ``(..., h, w)`` first images (a batch of equally sized patches is fine).
        b: Same shape: the second images.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    h, w = a.shape[-2:]
    win = np.outer(np.hanning(h), np.hanning(w))
    fa = np.fft.rfft2((a - a.mean(axis=(-2, -1), keepdims=True)) * win)
    fb = np.fft.rfft2((b - b.mean(axis=(-2, -1), keepdims=True)) * win)
    cross = fb * np.conj(fa)
    cross /= np.abs(cross) + 1e-12
    return _peak_offsets(np.fft.irfft2(cross, s=(h, w)))


def _local_motion(a: np.ndarray, b: np.ndarray, glob: np.ndarray, grid: int) -> np.ndarray:
    """``(m, 2)`` per-cell ``(dy, dx)`` of ``a -> b`` around the global shift ``glob``."""
    h, w = a.shape
    gy, gx = (round(float(v)) for v in glob)
    ch, cw = h // grid, w // grid
    cells_a, cells_b, base = [], [], []
    if grid > 1:  # one cell: the whole frame, already correlated globally
        for r in range(grid):
            for c in range(grid):
                y0, x0 = r * ch, c * cw
                ya, xa = y0 - gy, x0 - gx  # where this cell's content was in frame a
                if not (0 <= ya <= h - ch and 0 <= xa <= w - cw):
                    continue
                cells_a.append(a[ya : ya + ch, xa : xa + cw])
                cells_b.append(b[y0 : y0 + ch, x0 : x0 + cw])
                base.append((y0 - ya, x0 - xa))
    if not cells_a:  # grid 1, or the global shift moved every cell out of the frame
        return np.asarray(glob, dtype=np.float64)[None]
    return np.asarray(base, dtype=np.float64) + phase_shifts(np.stack(cells_a), np.stack(cells_b))


def step_motion(thumbs: np.ndarray | list[np.ndarray], grid: int = 3) -> ImageMotion:
    """Displacement of every consecutive step of a sequence of grey thumbnails.

    Args:
        thumbs: ``(N, h, w)`` grey thumbnails (:func:`grey_thumbnail`), in capture order.
        grid: Cells per side of the local estimate (1: the global shift only).

    Returns:
        The ``N - 1`` steps (none when ``N < 2``).
    """
    t = _as_thumbs(thumbs)
    n, h, w = t.shape
    if n < 2:
        return ImageMotion(np.zeros((0, 2)), np.zeros(0))
    glob = phase_shifts(t[:-1], t[1:])  # (N-1, 2) dy, dx
    vectors = np.empty((n - 1, 2))
    magnitude = np.empty(n - 1)
    for i in range(n - 1):
        local = _local_motion(t[i], t[i + 1], glob[i], grid)
        vectors[i] = np.median(local[:, ::-1], axis=0)  # (dx, dy)
        magnitude[i] = np.median(np.hypot(local[:, 0], local[:, 1]))
    scale = float(max(h, w))
    return ImageMotion(vectors / scale, magnitude / scale)


def pair_motion(a: np.ndarray, b: np.ndarray, grid: int = 3) -> float:
    """Median cell displacement of ``a -> b`` (two grey thumbnails), in long sides."""
    t = _as_thumbs([a, b])
    local = _local_motion(t[0], t[1], phase_shifts(t[0], t[1]), grid)
    return float(np.median(np.hypot(local[:, 0], local[:, 1]))) / float(max(t.shape[1:]))


#: Frames before the predecessor that :func:`keyframe_motion` compares a frame with for a
#: revisit (a held stretch of a few frames cycled through is well inside it).
REVISIT_WINDOW = 16


def keyframe_motion(
    thumbs: np.ndarray | list[np.ndarray],
    *,
    reset: float = 0.05,
    grid: int = 3,
    revisit: float = 0.0,
    window: int = REVISIT_WINDOW,
) -> np.ndarray:
    """``(N,)`` motion coordinate measured as displacement from a moving reference frame.

    Each frame's displacement is measured from the last reference frame, not from its
    predecessor; the reference moves on once the displacement reaches ``reset``, and the
    coordinate is the reference's coordinate plus that displacement, never decreasing. A
    camera that stops and jitters, or frames that cycle through a held stretch, stay
    within ``reset`` of the reference and add at most that much, where a running sum of
    steps (:func:`cumulative_motion`) adds every back-and-forth step.

    With ``revisit > 0`` a frame that repeats one of the ``window`` frames before its
    predecessor (the most similar of them in appearance, if it is more similar than the
    reference, and within ``revisit * reset`` of it) is a revisit: it keeps the coordinate
    where it is and leaves the reference alone. Without that, a held stretch whose frames
    lie more than ``reset`` apart (photos taken a few degrees apart, cycled through) moves
    the reference on every cycle and adds up like a running sum.

    Args:
        thumbs: ``(N, h, w)`` grey thumbnails in capture order.
        reset: Displacement (thumbnail long sides) after which the reference moves on.
        grid: Cells per side of the local estimate.
        revisit: A revisit is within this fraction of ``reset`` of an earlier frame
            (0: no revisits).
        window: How many frames before the predecessor a revisit may repeat.

    Returns:
        The non-decreasing coordinate, 0 at the first frame.
    """
    t = _as_thumbs(thumbs)
    m = np.zeros(len(t))
    look = _appearance(t) if revisit > 0 else None
    ref, base = 0, 0.0
    for i in range(1, len(t)):
        if look is not None:
            j = _revisited(t, look, i, ref, window, revisit * reset, grid)
            if j is not None:
                m[i] = m[i - 1]
                continue
        d = pair_motion(t[ref], t[i], grid)
        m[i] = max(m[i - 1], base + d)
        if d >= reset:
            ref, base = i, m[i]
    return m


def _revisited(
    t: np.ndarray, look: np.ndarray, i: int, ref: int, window: int, within: float, grid: int
) -> int | None:
    """The earlier frame that frame ``i`` repeats, or None (:func:`keyframe_motion`)."""
    lo = max(0, i - 1 - window)
    if i - 1 <= lo:
        return None
    sims = look[lo : i - 1] @ look[i]
    j = lo + int(np.argmax(sims))
    # One displacement per frame at most: the candidate is the most similar frame, and
    # only if it looks more like frame i than the reference does.
    if j == ref or sims[j - lo] <= float(look[ref] @ look[i]):
        return None
    return j if pair_motion(t[j], t[i], grid) < within else None


def _appearance(t: np.ndarray, cell: int = 8) -> np.ndarray:
    """``(N, D)`` zero-mean, unit-norm block means (``cell`` pixels) of grey thumbnails:
    their dot product ranks which earlier frame a frame looks most like."""
    n, h, w = t.shape
    c = max(1, min(cell, h, w))
    small = t[:, : h // c * c, : w // c * c].reshape(n, h // c, c, w // c, c).mean(axis=(2, 4))
    flat = small.reshape(n, -1)
    flat = flat - flat.mean(axis=1, keepdims=True)
    return flat / np.maximum(np.linalg.norm(flat, axis=1, keepdims=True), 1e-12)


def _as_thumbs(thumbs: np.ndarray | list[np.ndarray]) -> np.ndarray:
    t = np.asarray(thumbs, dtype=np.float64)
    if t.ndim != 3:
        raise ValueError("expected grey thumbnails of shape (N, h, w)")
    return t


def cumulative_motion(magnitude: np.ndarray) -> np.ndarray:
    """``(N,)`` running sum of ``N - 1`` step magnitudes, starting at 0 at the first frame."""
    m = np.asarray(magnitude, dtype=np.float64)
    return np.concatenate([[0.0], np.cumsum(m)])


def frame_motion_vectors(motion: ImageMotion) -> np.ndarray:
    """``(N, 2)`` image motion at each frame: the mean of its incoming and outgoing steps.

    The first and last frames take their one step; a single frame has zero motion.
    """
    v = np.asarray(motion.vectors, dtype=np.float64)
    if len(v) == 0:
        return np.zeros((1, 2))
    padded = np.concatenate([v[:1], v, v[-1:]])
    return 0.5 * (padded[:-1] + padded[1:])
