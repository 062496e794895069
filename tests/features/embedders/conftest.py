"""Fixtures for the embedder tests: pairs of nearby fern frames with matched segments."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

Pair = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[tuple[int, int]]]


@pytest.fixture(scope="session")
def fern_pairs(shared_data) -> list[Pair]:
    """Nearby fern frames, their felzenszwalb masks, and segments matched by IoU > 0.6.

    The camera barely moves between consecutive LLFF frames, so a segment that overlaps
    one in the next frame this much is the same surface seen again.
    """
    from PIL import Image

    from conmax3d.features.segmenters import FelzenszwalbSegmenter

    files = sorted((shared_data / "nerf_llff_data" / "fern" / "images_8").glob("*.png"))
    seg = FelzenszwalbSegmenter()
    pairs = []
    for a, b in ((0, 1), (5, 6)):
        ia, ib = (np.asarray(Image.open(files[i]).convert("RGB")) for i in (a, b))
        ma, mb = seg.segment(ia), seg.segment(ib)
        fa = ma.reshape(len(ma), -1).astype(np.float32)
        fb = mb.reshape(len(mb), -1).astype(np.float32)
        inter = fa @ fb.T
        iou = inter / (fa.sum(1)[:, None] + fb.sum(1)[None] - inter)
        matches = [(i, int(iou[i].argmax())) for i in range(len(ma)) if iou[i].max() > 0.6]
        pairs.append((ia, ma, ib, mb, matches))
    assert sum(len(p[4]) for p in pairs) >= 10
    return pairs


@pytest.fixture(scope="session")
def nearest_match_rate() -> Callable[[Any, list[Pair]], float]:
    """``rate(embedder, pairs)``: how often a segment's nearest neighbour in the other
    frame (by embedding distance) is its IoU match."""

    def rate(embedder: Any, pairs: list[Pair]) -> float:
        hits = []
        for ia, ma, ib, mb, matches in pairs:
            ea, eb = embedder.embed(ia, ma), embedder.embed(ib, mb)
            d = np.linalg.norm(ea[:, None] - eb[None], axis=2)
            hits += [int(d[i].argmin()) == j for i, j in matches]
        return float(np.mean(hits))

    return rate
