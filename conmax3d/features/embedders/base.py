"""The embedder role: (image, masks) -> one vector per mask.

Every embedder is a dataclass with a ``name``, ``embed(image, masks)`` and ``params()``;
vectors are ``float32``, one row per mask, L2-normalised (so that Euclidean distances
between them are comparable across embedders).
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Embedder(Protocol):
    """Describes image segments by feature vectors."""

    name: str

    def embed(self, image: np.ndarray, masks: np.ndarray) -> np.ndarray:
        """``float32 (n, D)`` unit vectors for ``masks`` (``bool (n, H, W)``) of ``image``."""
        ...

    def params(self) -> dict[str, Any]:
        """Parameters that change the output (the cache key and selection.json)."""
        ...


def l2_normalize(x: np.ndarray, eps: float = 1e-12) -> np.ndarray:
    """Rows of ``x`` scaled to unit length (zero rows stay zero)."""
    x = np.asarray(x, dtype=np.float32)
    return x / np.maximum(np.linalg.norm(x, axis=1, keepdims=True), eps)
