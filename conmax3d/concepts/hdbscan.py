"""Concepts: clusters of segment embeddings (HDBSCAN), the outlier label discarded.

The paper clusters the raw embeddings with HDBSCAN at ``min_cluster_size = N // 4`` for N
frames. Raw 1280-d EfficientNet vectors are too sparse a space for density clustering
(most segments end up outliers), so a reduction step (PCA by default) comes first.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from conmax3d.determinism import stable_argsort
from conmax3d.errors import check_choice, check_int

log = logging.getLogger(__name__)

REDUCTIONS = ("pca", "none")


@dataclass(frozen=True)
class Concepts:
    """The result of clustering segment embeddings.

    Attributes:
        labels: ``int32 (S,)`` concept of each segment, ``-1`` for outliers.
        reduced: ``float32 (S, d)`` the vectors that were clustered.
        min_cluster_size: The value HDBSCAN used.
        fallback: None, or the rule applied when HDBSCAN found no cluster.
    """

    labels: np.ndarray
    reduced: np.ndarray
    min_cluster_size: int
    fallback: str | None = None

    @property
    def n_concepts(self) -> int:
        return int(self.labels.max()) + 1 if self.labels.size else 0

    @property
    def outlier_fraction(self) -> float:
        return float(np.mean(self.labels < 0)) if self.labels.size else 0.0


def default_min_cluster_size(n_frames: int) -> int:
    """The paper's rule: a quarter of the frames, at least 2."""
    return max(2, n_frames // 4)


def reduce_embeddings(
    x: np.ndarray, *, method: str = "pca", dims: int = 16, seed: int = 0
) -> np.ndarray:
    """Reduce ``(S, D)`` embeddings before density clustering.

    ``pca`` keeps ``min(dims, S - 1, D)`` principal components (whitening off, so that
    distances stay proportional to the original ones); ``none`` returns the input.
    """
    check_choice("reduce", method, REDUCTIONS)
    dims = check_int("dims", dims, low=1)
    x = np.asarray(x, dtype=np.float32)
    if method == "none" or x.shape[0] < 3:
        return x
    from sklearn.decomposition import PCA

    d = min(dims, x.shape[0] - 1, x.shape[1])
    return PCA(n_components=d, random_state=seed).fit_transform(x).astype(np.float32)


def cluster_concepts(
    embeddings: np.ndarray,
    *,
    n_frames: int,
    min_cluster_size: int | None = None,
    min_samples: int | None = None,
    reduce: str = "pca",
    dims: int = 16,
    seed: int = 0,
) -> Concepts:
    """Cluster segment embeddings into concepts.

    Args:
        embeddings: ``(S, D)`` one row per segment.
        n_frames: Number of frames the segments come from (sets the default
            ``min_cluster_size``).
        min_cluster_size: HDBSCAN's minimum cluster size (default ``max(2, n_frames // 4)``).
        min_samples: HDBSCAN's ``min_samples`` (default: equal to ``min_cluster_size``).
        reduce: ``"pca"`` or ``"none"``.
        dims: Dimensions kept by the reduction.
        seed: Seed of the reduction.

    Returns:
        The concepts. When HDBSCAN labels every segment an outlier (a handful of
        frames, near-identical segments), the fallback rule applies and is logged: retry
        with ``min_cluster_size=2``; if that finds no cluster either, every segment becomes
        one single concept, so that selection degenerates to maximising segmented-pixel
        coverage instead of failing.
    """
    x = np.asarray(embeddings, dtype=np.float32)
    if x.ndim != 2:
        raise ValueError("embeddings must be a 2-D array")
    n_frames = check_int("n_frames", n_frames, low=1)
    mcs = (
        default_min_cluster_size(n_frames)
        if min_cluster_size is None
        else check_int("min_cluster_size", min_cluster_size, low=2)
    )
    if min_samples is not None:
        min_samples = check_int("min_samples", min_samples, low=1)
    s = x.shape[0]
    if s == 0:
        return Concepts(np.zeros(0, np.int32), x, mcs)
    reduced = reduce_embeddings(x, method=reduce, dims=dims, seed=seed)
    labels = _hdbscan(reduced, mcs, min_samples)
    fallback = None
    if labels.max(initial=-1) < 0 and mcs > 2:
        labels = _hdbscan(reduced, 2, min(min_samples or 2, 2))
        fallback = "min_cluster_size=2"
    if labels.max(initial=-1) < 0:
        labels = np.zeros(s, dtype=np.int32)
        fallback = "single concept"
    if fallback:
        log.warning(
            "HDBSCAN found no concept with min_cluster_size=%d on %d segments; fallback: %s",
            mcs,
            s,
            fallback,
        )
    return Concepts(labels.astype(np.int32), reduced, mcs, fallback)


def _hdbscan(x: np.ndarray, min_cluster_size: int, min_samples: int | None) -> np.ndarray:
    if x.shape[0] < max(2, min_cluster_size):
        return np.full(x.shape[0], -1, dtype=np.int32)
    from sklearn.cluster import HDBSCAN

    ms = None if min_samples is None else min(min_samples, x.shape[0])
    model = HDBSCAN(min_cluster_size=min_cluster_size, min_samples=ms, copy=True)
    # sklearn sorts the spanning tree's edges, and its clusters depend on how tied edges
    # (frequent: an edge's weight is often a core distance) are ordered.
    with stable_argsort("sklearn.cluster._hdbscan.hdbscan"):
        return model.fit_predict(x.astype(np.float64)).astype(np.int32)
