"""How close the training views are to each test view, with the poses the benchmark has.

In the sparse-view regime of the benchmark (k = 10 or 20 frames), the PSNR of a held-out
view falls quickly with the distance from that view to the nearest training cameras
(docs/design.md). :func:`view_distances` measures that distance with the poses the benchmark
already has (never the selectors); the reference selections that use poses (camera
k-median, picks beside the test views) live in :mod:`conmax3d.bench.harness.oracle`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from conmax3d.errors import check_int

#: Added to distances before the logarithm (a test view never coincides with a pick).
EPS = 1e-3


def camera_extent(centers: np.ndarray) -> float:
    """Diagonal of the bounding box of the camera centres (at least a tiny positive value)."""
    c = np.asarray(centers, dtype=np.float64)
    return max(float(np.linalg.norm(c.max(axis=0) - c.min(axis=0))), 1e-12)


def view_distances(
    centers: np.ndarray, picks: Sequence[int], test: Sequence[int], n_nearest: int = 2
) -> np.ndarray:
    """Mean distance from each test camera to its ``n_nearest`` nearest picked cameras.

    Args:
        centers: ``(N, 3)`` camera centres of every frame.
        picks: Selected (training) frames.
        test: Test frames.
        n_nearest: How many nearest picks are averaged (clipped to ``len(picks)``).

    Returns:
        ``(len(test),)`` distances divided by :func:`camera_extent`.
    """
    check_int("n_nearest", n_nearest, low=1)
    c = np.asarray(centers, dtype=np.float64)
    if not len(picks):
        raise ValueError("view_distances needs at least one pick")
    d = np.linalg.norm(c[list(test)][:, None] - c[list(picks)][None], axis=2)
    m = min(n_nearest, d.shape[1])
    return np.sort(d, axis=1)[:, :m].mean(axis=1) / camera_extent(c)
