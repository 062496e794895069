"""How much of a reconstruction's test PSNR is explained by how close the training views are.

In the sparse-view regime of the benchmark (k = 10 or 20 frames), the PSNR of a held-out
view falls quickly with the distance from that view to the nearest training cameras. This
module measures that with the poses the benchmark already has (never the selectors):

* :func:`view_distances`: for each test view, the mean distance from its camera centre to
  the ``n`` nearest selected centres, in units of the scene's camera extent;
* :func:`fit_proximity_model`: per scene, ``psnr(view) = a(view) + b * log(d + eps)``, one
  offset per test view (views differ in difficulty) and one slope, by least squares over
  every run; it gives the correlation and the fraction of variance explained;
* the reference selections that use poses (camera k-median, picks beside the test
  views) live in :mod:`conmax3d.bench.harness.oracle`.

``scripts/bench_proximity.py`` applies these to a results folder.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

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


@dataclass
class ProximityModel:
    """``psnr = offset[view] + slope * log(distance + EPS)`` for one scene.

    Attributes:
        offsets: Per test view (frame index) offset.
        slope: dB per unit of log distance (negative: farther is worse).
        r2: Fraction of the per-view PSNR variance explained.
        corr: Pearson correlation of PSNR and log distance, within views, pooled.
        n: Number of (run, view) observations.
    """

    offsets: dict[int, float] = field(default_factory=dict)
    slope: float = 0.0
    r2: float = 0.0
    corr: float = 0.0
    n: int = 0

    def predict(self, views: Sequence[int], distances: np.ndarray) -> np.ndarray:
        """Predicted PSNR of ``views`` at the given distances (views must be known)."""
        d = np.log(np.asarray(distances, dtype=np.float64) + EPS)
        return np.array([self.offsets[int(v)] for v in views]) + self.slope * d


def fit_proximity_model(rows: Iterable[tuple[int, float, float]]) -> ProximityModel:
    """Least-squares fit over ``(view, distance, psnr)`` observations of one scene."""
    data = [(int(v), float(d), float(p)) for v, d, p in rows]
    if len(data) < 3:
        raise ValueError("fit_proximity_model needs at least 3 observations")
    views = sorted({v for v, _, _ in data})
    col = {v: j for j, v in enumerate(views)}
    x = np.zeros((len(data), len(views) + 1))
    y = np.array([p for _, _, p in data])
    logd = np.log(np.array([d for _, d, _ in data]) + EPS)
    for n, (v, _, _) in enumerate(data):
        x[n, col[v]] = 1.0
    x[:, -1] = logd
    coef, *_ = np.linalg.lstsq(x, y, rcond=None)
    pred = x @ coef
    ss = float(((y - y.mean()) ** 2).sum())
    r2 = 1.0 - float(((y - pred) ** 2).sum()) / ss if ss > 0 else 0.0
    # Within-view correlation: remove each view's mean from both sides.
    by_view: dict[int, list[int]] = defaultdict(list)
    for n, (v, _, _) in enumerate(data):
        by_view[v].append(n)
    yc, dc = y.copy(), logd.copy()
    for idx in by_view.values():
        yc[idx] -= yc[idx].mean()
        dc[idx] -= dc[idx].mean()
    denom = float(np.linalg.norm(yc) * np.linalg.norm(dc))
    corr = float(yc @ dc) / denom if denom > 0 else 0.0
    return ProximityModel(
        offsets={v: float(coef[col[v]]) for v in views},
        slope=float(coef[-1]),
        r2=r2,
        corr=corr,
        n=len(data),
    )
