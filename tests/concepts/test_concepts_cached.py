"""Concepts through the cache: same result as computing them, keyed by what they depend on."""

from __future__ import annotations

import numpy as np

from conmax3d.cache import Cache
from conmax3d.concepts.cached import cached_concepts, embeddings_digest
from conmax3d.concepts.hdbscan import cluster_concepts


def _blobs(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    centres = rng.normal(size=(4, 32)) * 5
    return (centres[rng.integers(0, 4, 200)] + rng.normal(size=(200, 32))).astype(np.float32)


def test_cached_concepts_equal_the_computed_ones_and_hit_the_second_time(tmp_path):
    x = _blobs()
    cache = Cache(tmp_path)
    ref = cluster_concepts(x, n_frames=20, dims=8)
    first = cached_concepts(cache, x, n_frames=20, dims=8)
    again = cached_concepts(cache, x, n_frames=20, dims=8)
    assert (cache.misses, cache.hits) == (1, 1)
    for c in (first, again):
        np.testing.assert_array_equal(c.labels, ref.labels)
        np.testing.assert_array_equal(c.reduced, ref.reduced)
        assert (c.min_cluster_size, c.fallback) == (ref.min_cluster_size, ref.fallback)


def test_another_parameter_or_other_embeddings_miss(tmp_path):
    x = _blobs()
    cache = Cache(tmp_path)
    cached_concepts(cache, x, n_frames=20, dims=8)
    cached_concepts(cache, x, n_frames=20, dims=4)
    cached_concepts(cache, x, n_frames=20, dims=8, min_cluster_size=3)
    y = x.copy()
    y[0, 0] += 1e-3
    cached_concepts(cache, y, n_frames=20, dims=8)
    assert (cache.misses, cache.hits) == (4, 0)
    assert embeddings_digest(x) != embeddings_digest(y)
    assert embeddings_digest(x) == embeddings_digest(x.copy())


def test_a_fallback_survives_the_cache(tmp_path):
    x = np.repeat(np.eye(3, 8, dtype=np.float32), 2, axis=0)  # too few segments to cluster
    cache = Cache(tmp_path)
    ref = cluster_concepts(x, n_frames=3)
    assert cached_concepts(cache, x, n_frames=3).fallback == ref.fallback
    assert cached_concepts(cache, x, n_frames=3).fallback == ref.fallback


def test_without_a_cache_it_only_computes():
    x = _blobs(1)
    np.testing.assert_array_equal(
        cached_concepts(None, x, n_frames=20).labels, cluster_concepts(x, n_frames=20).labels
    )
