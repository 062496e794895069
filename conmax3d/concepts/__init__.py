"""Concepts: clustering segment embeddings into shared scene parts."""

from conmax3d.concepts.hdbscan import Concepts, cluster_concepts, default_min_cluster_size

__all__ = ["Concepts", "cluster_concepts", "default_min_cluster_size"]
