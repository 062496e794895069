"""Sharpness-weighted concept pixels: a blurred view of a concept counts less.

Plain concept coverage counts a (concept, pixel) pair once, whichever frame covers it, so
a motion-blurred frame is worth as much as a sharp one. This term refines every pair into
quality levels: frame ``i`` covers level ``l`` of pair ``(c, p)`` when it covers the pair
and its local sharpness at ``p`` reaches the level's threshold. Covering a pair with a
sharper frame later still gains the upper levels, so the term is
``sum over pairs of max over chosen frames of level(i, p)``: a weighted coverage function,
monotone submodular like the concept term it is added to, and it runs through the same
greedy engine.
"""

from __future__ import annotations

import numpy as np

#: Quantiles of the local sharpness over all frames and pixels used as level thresholds.
SHARPNESS_QUANTILES = (0.25, 0.5, 0.75)


def local_sharpness(thumbs: np.ndarray, window: int = 5) -> np.ndarray:
    """Local sharpness ``(N, h, w)``: mean absolute Laplacian of the grey frame in a window.

    Args:
        thumbs: ``uint8 (N, h, w, 3)`` frames at the coverage-bitmap resolution.
        window: Side of the averaging window (cells).
    """
    from scipy import ndimage

    grey = np.asarray(thumbs, dtype=np.float32).mean(axis=3) / 255.0
    out = np.empty_like(grey)
    for i, g in enumerate(grey):
        out[i] = ndimage.uniform_filter(np.abs(ndimage.laplace(g)), size=window, mode="nearest")
    return out


def sharpness_levels(
    sharp: np.ndarray, quantiles: tuple[float, ...] = SHARPNESS_QUANTILES
) -> np.ndarray:
    """Level ``0..len(quantiles)`` of every cell: how many thresholds its sharpness reaches."""
    s = np.asarray(sharp, dtype=np.float64)
    thresholds = np.quantile(s, quantiles) if s.size else np.zeros(len(quantiles))
    return (s[..., None] >= thresholds).sum(axis=-1).astype(np.int64)


def quality_elements(
    items: list[np.ndarray], n_elements: int, n_pix: int, levels: np.ndarray, n_levels: int
) -> tuple[list[np.ndarray], int]:
    """The quality refinement of concept elements.

    Args:
        items: ``items[i]`` concept element ids ``c * n_pix + p`` of frame ``i``.
        n_elements: Size of the concept element universe.
        n_pix: Cells per bitmap.
        levels: ``(N, h, w)`` level of each frame's cells (:func:`sharpness_levels`).
        n_levels: Number of upper levels (``len(quantiles)``).

    Returns:
        ``(q_items, n_elements)``: frame ``i`` covers ``e * n_levels + l - 1`` for every
        concept element ``e`` it covers and every level ``1 <= l <= level(i, p(e))``.
    """
    flat = levels.reshape(levels.shape[0], -1)
    out = []
    for i, e in enumerate(items):
        e = e.astype(np.int64, copy=False)  # ids times the levels may pass int32
        lv = flat[i][e % max(1, n_pix)] if e.size else np.zeros(0, np.int64)
        parts = [e[lv >= lvl] * n_levels + (lvl - 1) for lvl in range(1, n_levels + 1)]
        out.append(np.sort(np.concatenate(parts)) if parts else np.zeros(0, np.int64))
    return out, max(1, n_elements * n_levels)
