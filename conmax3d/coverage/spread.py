"""A pose-free "spread" term: how well the chosen frames represent every frame of the set.

Concept coverage counts pixels in image coordinates, so it does not value the two ends of
a camera path (issue: ConMax3D left out the frames nearest the end test views on fern).
This term adds a facility-location objective over frame appearance,
``rep(S) = mean over frames j of max over s in S of sim(j, s)``, discretised into levels so
that it is a coverage function too and runs through the same greedy engine: frame ``s``
covers element ``(j, level)`` when ``sim(j, s)`` reaches that level's threshold. The sum
of two monotone submodular objectives is monotone submodular, so the (1 - 1/e) guarantee
of the greedy holds for the combination.
"""

from __future__ import annotations

import numpy as np

from conmax3d.errors import check_int

#: Quantiles of the off-diagonal similarities used as level thresholds.
LEVEL_QUANTILES = (0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 0.98, 0.99)


def appearance_descriptors(thumbs: np.ndarray, size: tuple[int, int] = (32, 24)) -> np.ndarray:
    """Zero-mean, unit-norm grey thumbnails ``(N, w*h)`` of frames ``(N, H, W, 3)``.

    Their dot product is the normalised cross-correlation of two frames, which falls off
    as the camera moves: a viewpoint proxy that needs no poses. Frames are converted a
    block at a time (each frame's numbers do not depend on the others), so the float64
    copy of the thumbnails, 24 times their bytes, is never made for the whole set. Grey
    frames ``(N, H, W)`` give exactly what their three-channel copies give.
    """
    n, big_h, big_w = thumbs.shape[:3]
    w, h = min(size[0], big_w), min(size[1], big_h)
    sy, sx = big_h // h, big_w // w
    out = np.empty((n, w * h), np.float64)
    for a in range(0, n, _BLOCK):
        b = min(n, a + _BLOCK)
        block = thumbs[a:b, : h * sy, : w * sx].astype(np.float64)
        # x * 3 / 3 rounds exactly as the mean of three equal channels, (x + x + x) / 3.
        grey = block.mean(axis=3) if block.ndim == 4 else block * 3.0 / 3.0
        small = grey.reshape(b - a, h, sy, w, sx).mean(axis=(2, 4)).reshape(b - a, -1)
        small -= small.mean(axis=1, keepdims=True)
        out[a:b] = small / np.maximum(np.linalg.norm(small, axis=1, keepdims=True), 1e-12)
    return out


#: Frames per block of :func:`appearance_descriptors`.
_BLOCK = 64


def representation_elements(
    descriptors: np.ndarray, quantiles: tuple[float, ...] = LEVEL_QUANTILES
) -> tuple[list[np.ndarray], int]:
    """Coverage items of the discretised facility-location term.

    Args:
        descriptors: ``(N, D)`` unit vectors, one per frame.
        quantiles: Similarity quantiles (over distinct pairs) used as level thresholds.

    Returns:
        ``(items, n_elements)``: ``items[s]`` holds ``j * L + l`` for every frame ``j`` and
        level ``l`` whose threshold ``sim(j, s)`` reaches (a frame always covers itself at
        every level).
    """
    d = np.asarray(descriptors, dtype=np.float64)
    n = check_int("frames", d.shape[0], low=1)
    n_levels = len(quantiles)
    sim = d @ d.T
    np.fill_diagonal(sim, np.inf)
    off = sim[~np.eye(n, dtype=bool)]
    thresholds = np.quantile(off, quantiles) if off.size else np.zeros(n_levels)
    items = []
    for s in range(n):
        hit = sim[:, s][:, None] >= thresholds[None, :]  # (N, L)
        j, lvl = np.nonzero(hit)
        items.append(np.sort(j.astype(np.int64) * n_levels + lvl))
    return items, n * n_levels
