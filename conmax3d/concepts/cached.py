"""Concepts through the cache, keyed by what they depend on.

The concepts of a frame set depend on its segment embeddings and on the clustering
parameters only, not on ``k`` or on any selection parameter; so another ``k`` from a warm
cache skips the PCA and HDBSCAN (seconds) and reads one small entry. The key holds a
digest of the embeddings themselves (milliseconds to compute), so any change upstream
(another segmenter, embedder, frame, working size) misses.
"""

from __future__ import annotations

import hashlib
from typing import Any

import numpy as np

from conmax3d.cache import Cache, cached
from conmax3d.concepts.hdbscan import Concepts, cluster_concepts

NAMESPACE = "concepts"
_VERSION = 2  # 2: tied MST edges in a stable order (conmax3d.determinism)


def embeddings_digest(embeddings: np.ndarray) -> str:
    """SHA-256 of the embeddings' shape, dtype and bytes."""
    x = np.ascontiguousarray(embeddings)
    h = hashlib.sha256(f"{x.shape}{x.dtype}".encode())
    h.update(x.data)
    return h.hexdigest()


def cached_concepts(
    cache: Cache | None,
    embeddings: np.ndarray,
    *,
    n_frames: int,
    min_cluster_size: int | None = None,
    min_samples: int | None = None,
    reduce: str = "pca",
    dims: int = 16,
    seed: int = 0,
) -> Concepts:
    """:func:`~conmax3d.concepts.hdbscan.cluster_concepts`, stored in and read from ``cache``."""
    params: dict[str, Any] = {
        "n_frames": n_frames,
        "min_cluster_size": min_cluster_size,
        "min_samples": min_samples,
        "reduce": reduce,
        "dims": dims,
        "seed": seed,
    }
    if cache is None:
        return cluster_concepts(embeddings, **params)
    key = {"v": _VERSION, "embeddings": embeddings_digest(embeddings), **params}

    def compute() -> dict[str, np.ndarray]:
        c = cluster_concepts(embeddings, **params)
        return {
            "labels": c.labels,
            "reduced": c.reduced,
            "min_cluster_size": np.array(c.min_cluster_size, np.int64),
            "fallback": np.array(c.fallback or ""),
        }

    z = cached(cache, NAMESPACE, key, compute)
    return Concepts(
        labels=z["labels"],
        reduced=z["reduced"],
        min_cluster_size=int(z["min_cluster_size"]),
        fallback=str(z["fallback"]) or None,
    )
