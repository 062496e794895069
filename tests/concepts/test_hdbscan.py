"""Concept clustering: defaults, real clusters, and the documented fallback rule."""

import logging

import numpy as np
import pytest

from conmax3d.concepts import cluster_concepts, default_min_cluster_size
from conmax3d.errors import UsageError


def blobs(rng, centers, per, spread=0.02, dim=32):
    c = rng.normal(size=(centers, dim))
    x = np.concatenate([c[i] + spread * rng.normal(size=(per, dim)) for i in range(centers)])
    return x / np.linalg.norm(x, axis=1, keepdims=True)


def test_default_min_cluster_size():
    assert default_min_cluster_size(1) == 2
    assert default_min_cluster_size(20) == 5
    assert default_min_cluster_size(62) == 15


def test_finds_separated_clusters():
    rng = np.random.default_rng(0)
    x = blobs(rng, 4, 30)
    c = cluster_concepts(x, n_frames=30, dims=8)
    assert c.n_concepts == 4
    assert c.outlier_fraction < 0.1
    # each blob is one concept
    for i in range(4):
        assert len(set(c.labels[30 * i : 30 * (i + 1)].tolist()) - {-1}) == 1
    assert c.fallback is None


def test_fallback_retry_then_single_concept(caplog):
    rng = np.random.default_rng(1)
    x = blobs(rng, 3, 2)  # three tight pairs: no cluster of size N // 4 = 5
    with caplog.at_level(logging.WARNING):
        c = cluster_concepts(x, n_frames=20)
    assert c.fallback == "min_cluster_size=2" and c.n_concepts >= 2
    assert "fallback" in caplog.text
    single = cluster_concepts(x[:1], n_frames=20)
    assert single.fallback == "single concept" and single.labels.tolist() == [0]


def test_identical_segments():
    x = np.ones((12, 8), np.float32) / np.sqrt(8)
    c = cluster_concepts(x, n_frames=4)
    assert c.n_concepts >= 1 and c.outlier_fraction == 0.0


def test_empty_and_bad_parameters():
    assert cluster_concepts(np.zeros((0, 5)), n_frames=3).n_concepts == 0
    with pytest.raises(UsageError, match="min_cluster_size"):
        cluster_concepts(np.zeros((4, 5)), n_frames=3, min_cluster_size=1)
    with pytest.raises(UsageError, match="reduce"):
        cluster_concepts(np.zeros((4, 5)), n_frames=3, reduce="umap")


def test_concepts_do_not_depend_on_how_the_sort_orders_ties(ties_reversed, monkeypatch):
    from sklearn.cluster import HDBSCAN

    from conmax3d.concepts.hdbscan import _hdbscan

    # Points on a small integer grid: their mutual-reachability distances tie everywhere.
    x = np.random.default_rng(3).integers(0, 6, size=(120, 2)).astype(float)
    raw = HDBSCAN(min_cluster_size=8, copy=True).fit_predict(x)
    ours = _hdbscan(x, 8, None)
    monkeypatch.setattr(np, "argsort", ties_reversed)
    # sklearn as shipped changes with the tie order (what moved picks between an AVX-512
    # and an AVX2 machine) ...
    assert (HDBSCAN(min_cluster_size=8, copy=True).fit_predict(x) != raw).any()
    # ... the concepts do not.
    assert _hdbscan(x, 8, None).tolist() == ours.tolist()
