"""Embedders: (image, masks) -> one unit vector per mask (efficientnet, color).

Importing this package registers the built-in embedders in
:data:`conmax3d.registry.EMBEDDERS`; torch and scikit-image are only imported when an
embedder runs.
"""

from conmax3d.features.embedders.base import Embedder, l2_normalize
from conmax3d.features.embedders.color import ColorEmbedder
from conmax3d.features.embedders.efficientnet import EfficientNetEmbedder
from conmax3d.features.embedders.lite0_weights import load_efficientnet_lite0

__all__ = [
    "ColorEmbedder",
    "EfficientNetEmbedder",
    "Embedder",
    "l2_normalize",
    "load_efficientnet_lite0",
]
