"""A cheap, weight-free embedder: colour histogram and gradient statistics per segment.

A segment's vector has three blocks, each a histogram of the segment's pixels:

* colour: a joint CIE-Lab histogram with ``color_bins`` bins per channel;
* gradient orientation: ``orientation_bins`` bins over [0, pi), weighted by gradient
  magnitude (the texture's direction);
* gradient magnitude: the fraction of pixels in a few log-spaced magnitude bands (how
  textured the segment is; the mean gradient, but robust to outliers).

Each histogram is square-rooted (so Euclidean distances are Hellinger distances), which
makes each block unit length; the texture blocks are scaled by ``texture_weight`` and the
whole vector is L2-normalised. Nothing depends on the segment's position or size, so the
same object seen in another frame gets a similar vector.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from conmax3d.errors import check_float, check_int
from conmax3d.features.common import component_params
from conmax3d.features.embedders.base import l2_normalize
from conmax3d.features.masks import check_inputs
from conmax3d.registry import EMBEDDERS

# Lab ranges that hold nearly all real colours; values outside fall in the edge bins.
_LAB_RANGES = ((0.0, 100.0), (-60.0, 60.0), (-60.0, 60.0))
# Band edges of the Sobel magnitude of L (0..100 scale): flat, smooth, edge, strong edge.
_MAGNITUDE_EDGES = (1.0, 3.0, 9.0, 27.0)


def _bin(values: np.ndarray, low: float, high: float, bins: int) -> np.ndarray:
    idx = np.floor((values - low) * (bins / (high - low))).astype(np.int64)
    return np.clip(idx, 0, bins - 1)


def pixel_codes(
    image: np.ndarray, color_bins: int, orientation_bins: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per-pixel histogram codes of an RGB image, flattened.

    Returns:
        ``(color, orientation, magnitude_band, magnitude)``: the joint Lab bin, the
        orientation bin, the magnitude band (all ``int64 (H*W,)``) and the gradient
        magnitude (``float64 (H*W,)``).
    """
    from scipy import ndimage
    from skimage.color import rgb2lab

    lab = rgb2lab(image)
    color = np.zeros(image.shape[:2], dtype=np.int64)
    for c, (low, high) in enumerate(_LAB_RANGES):
        color = color * color_bins + _bin(lab[..., c], low, high, color_bins)
    lightness = lab[..., 0]
    gy = ndimage.sobel(lightness, axis=0, mode="nearest") / 8.0
    gx = ndimage.sobel(lightness, axis=1, mode="nearest") / 8.0
    magnitude = np.hypot(gx, gy)
    orientation = np.mod(np.arctan2(gy, gx), np.pi)
    o_bin = _bin(orientation, 0.0, np.pi, orientation_bins)
    band = np.searchsorted(np.asarray(_MAGNITUDE_EDGES), magnitude, side="right")
    return color.ravel(), o_bin.ravel(), band.ravel(), magnitude.ravel()


@EMBEDDERS.register("color")
@dataclass
class ColorEmbedder:
    """Colour and gradient histograms of image segments (no torch, no weights).

    Args:
        color_bins: Bins per Lab channel of the joint colour histogram.
        orientation_bins: Bins of the gradient-orientation histogram.
        texture_weight: Weight of the two gradient blocks relative to colour.
    """

    color_bins: int = 5
    orientation_bins: int = 8
    texture_weight: float = 0.5

    name: ClassVar[str] = "color"

    def __post_init__(self) -> None:
        self.color_bins = check_int("color_bins", self.color_bins, low=1, high=16)
        self.orientation_bins = check_int("orientation_bins", self.orientation_bins, low=1)
        self.texture_weight = check_float("texture_weight", self.texture_weight, low=0.0)

    @property
    def dim(self) -> int:
        """Length of a vector."""
        return self.color_bins**3 + self.orientation_bins + len(_MAGNITUDE_EDGES) + 1

    def embed(self, image: np.ndarray, masks: np.ndarray) -> np.ndarray:
        """``float32 (n, D)`` unit vectors for ``masks`` (``bool (n, H, W)``) of ``image``."""
        image, masks = check_inputs(image, masks)
        n_color = self.color_bins**3
        n_band = len(_MAGNITUDE_EDGES) + 1
        out = np.zeros((masks.shape[0], self.dim), dtype=np.float64)
        if masks.shape[0] == 0:
            return out.astype(np.float32)
        color, o_bin, band, magnitude = pixel_codes(image, self.color_bins, self.orientation_bins)
        flat = masks.reshape(masks.shape[0], -1)
        for j in range(masks.shape[0]):
            idx = np.flatnonzero(flat[j])
            c_hist = np.bincount(color[idx], minlength=n_color)
            o_hist = np.bincount(
                o_bin[idx], weights=magnitude[idx], minlength=self.orientation_bins
            )
            b_hist = np.bincount(band[idx], minlength=n_band)
            o_total = o_hist.sum()
            out[j, :n_color] = np.sqrt(c_hist / idx.size)
            if o_total > 0:
                o_part = np.sqrt(o_hist / o_total)
                out[j, n_color : n_color + self.orientation_bins] = self.texture_weight * o_part
            out[j, n_color + self.orientation_bins :] = self.texture_weight * np.sqrt(
                b_hist / idx.size
            )
        return l2_normalize(out)

    def params(self) -> dict[str, Any]:
        """Parameters that change the output, with the embedder's name."""
        return component_params(self)
