"""Classical class-agnostic segmenters from scikit-image: graph-based and SLIC superpixels.

They need no weights, so they are the offline default. Both turn a label image into one
mask per region, ordered by area (largest first), and drop regions smaller than
``sqrt(H * W)`` pixels last.

Felzenszwalb's defaults were tuned on the LLFF scenes at 504x378 (fern, flower, horns) to
give object- or part-like regions, about 25-35 per frame. Its ``min_size`` is a fraction of
the image area: with that, the same ``scale`` gives a similar number of regions at other
resolutions (measured on fox and fern at full, 1/2 and 1/4 size: about 23, 22 and 18
regions), while scaling ``scale`` with the area or its square root did not.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from conmax3d.determinism import stable_argsort
from conmax3d.errors import check_choice, check_float, check_int
from conmax3d.features.common import check_image, component_params, sort_by_area
from conmax3d.features.segmenters.base import drop_small_masks, labels_to_masks
from conmax3d.registry import SEGMENTERS


def downscale(image: np.ndarray, long_side: int) -> np.ndarray:
    """``image`` box-filtered down to ``long_side`` (returned as it is when not larger)."""
    from PIL import Image

    from conmax3d.sources.images import target_size

    h, w = image.shape[:2]
    size = target_size(w, h, long_side)
    if size == (w, h):
        return image
    return np.asarray(Image.fromarray(image).resize(size, Image.Resampling.BOX))


def upscale_labels(labels: np.ndarray, hw: tuple[int, int]) -> np.ndarray:
    """A label image scaled to ``hw`` by nearest sampling of the pixel centres."""
    h, w = labels.shape
    if (h, w) == tuple(hw):
        return labels
    rows = np.minimum(((np.arange(hw[0]) + 0.5) * h / hw[0]).astype(np.int64), h - 1)
    cols = np.minimum(((np.arange(hw[1]) + 0.5) * w / hw[1]).astype(np.int64), w - 1)
    return labels[np.ix_(rows, cols)]


def masks_from_labels(labels: np.ndarray) -> np.ndarray:
    """Masks of a label image, largest first, without those under ``sqrt(H * W)`` pixels."""
    return drop_small_masks(sort_by_area(labels_to_masks(labels)))


@SEGMENTERS.register("felzenszwalb")
@dataclass
class FelzenszwalbSegmenter:
    """Felzenszwalb-Huttenlocher graph segmentation (``skimage.segmentation.felzenszwalb``).

    Args:
        scale: Higher means fewer, larger regions (the boundary threshold ``scale / |C|``).
        sigma: Gaussian smoothing (pixels) before building the graph.
        min_size_frac: Regions smaller than this fraction of ``H * W`` are merged into their
            most similar neighbour (skimage's ``min_size``, made resolution-independent).
        work_side: Segment a copy of the image downscaled to this long side and scale the
            labels back up (nearest), so the masks keep the image's size; 0: the image as
            it is. The graph's cost grows with the pixels (378 for a 504-pixel frame is
            about 1.8x cheaper); what it costs in quality: docs/design.md, "Speed
            without changing the picks".
    """

    scale: float = 300.0
    sigma: float = 0.8
    min_size_frac: float = 0.008
    work_side: int = 0

    name: ClassVar[str] = "felzenszwalb"

    def __post_init__(self) -> None:
        self.scale = check_float("scale", self.scale, low=0.0, low_open=True)
        self.sigma = check_float("sigma", self.sigma, low=0.0)
        self.min_size_frac = check_float("min_size_frac", self.min_size_frac, low=0.0, high=0.5)
        self.work_side = check_int("work_side", self.work_side, low=0)

    def min_size(self, height: int, width: int) -> int:
        """skimage's ``min_size`` (pixels) for an image of ``height`` x ``width``."""
        return max(1, round(self.min_size_frac * height * width))

    def segment(self, image: np.ndarray) -> np.ndarray:
        """Masks ``bool (n, H, W)`` of ``image`` (``uint8 (H, W, 3)``), largest first."""
        from skimage.segmentation import felzenszwalb

        image = check_image(image)
        small = downscale(image, self.work_side) if self.work_side else image
        # skimage sorts the graph's edges, and its regions depend on how tied edges are
        # ordered (a straight boundary between two flat colours ties along its length).
        with stable_argsort("skimage.segmentation._felzenszwalb_cy"):
            labels = felzenszwalb(
                small,
                scale=self.scale,
                sigma=self.sigma,
                min_size=self.min_size(*small.shape[:2]),
                channel_axis=-1,
            )
        return masks_from_labels(upscale_labels(labels, image.shape[:2]))

    def params(self) -> dict[str, Any]:
        """Parameters that change the output, with the segmenter's name."""
        # Keys the stable edge order, so that masks cached before it are not reused.
        return {**component_params(self), "ties": "stable"}


@SEGMENTERS.register("slic")
@dataclass
class SlicSegmenter:
    """SLIC superpixels in Lab space (``skimage.segmentation.slic``).

    Args:
        n_segments: Approximate number of superpixels (independent of resolution); the
            default gives about 25-35 regions on the LLFF frames.
        compactness: Colour versus space trade-off; higher gives more regular regions.
        sigma: Gaussian smoothing (pixels) before clustering.
        start_label: First label of the label image (0 or 1); masks do not depend on it.
        enforce_connectivity: Make every superpixel one connected region.
        max_num_iter: k-means iterations.
    """

    n_segments: int = 50
    compactness: float = 10.0
    sigma: float = 1.0
    start_label: int = 1
    enforce_connectivity: bool = True
    max_num_iter: int = 10

    name: ClassVar[str] = "slic"

    def __post_init__(self) -> None:
        self.n_segments = check_int("n_segments", self.n_segments, low=1)
        self.compactness = check_float("compactness", self.compactness, low=0.0, low_open=True)
        self.sigma = check_float("sigma", self.sigma, low=0.0)
        self.start_label = check_choice("start_label", self.start_label, (0, 1))
        self.enforce_connectivity = bool(
            check_choice("enforce_connectivity", self.enforce_connectivity, (True, False))
        )
        self.max_num_iter = check_int("max_num_iter", self.max_num_iter, low=1)

    def segment(self, image: np.ndarray) -> np.ndarray:
        """Masks ``bool (n, H, W)`` of ``image`` (``uint8 (H, W, 3)``), largest first."""
        from skimage.segmentation import slic

        image = check_image(image)
        labels = slic(
            image,
            n_segments=self.n_segments,
            compactness=self.compactness,
            sigma=self.sigma,
            start_label=self.start_label,
            enforce_connectivity=self.enforce_connectivity,
            max_num_iter=self.max_num_iter,
            channel_axis=-1,
        )
        return masks_from_labels(labels)

    def params(self) -> dict[str, Any]:
        """Parameters that change the output, with the segmenter's name."""
        return component_params(self)
