"""Segmenters: image -> class-agnostic binary masks (felzenszwalb, slic, sam).

Importing this package registers the built-in segmenters in
:data:`conmax3d.registry.SEGMENTERS`; scikit-image, torch and segment-anything are only
imported when a segmenter runs.
"""

from conmax3d.features.segmenters.base import (
    Segmenter,
    drop_small_masks,
    labels_to_masks,
    min_mask_area,
)
from conmax3d.features.segmenters.classical import (
    FelzenszwalbSegmenter,
    SlicSegmenter,
    masks_from_labels,
)
from conmax3d.features.segmenters.sam import SamSegmenter, records_to_masks

__all__ = [
    "FelzenszwalbSegmenter",
    "SamSegmenter",
    "Segmenter",
    "SlicSegmenter",
    "drop_small_masks",
    "labels_to_masks",
    "masks_from_labels",
    "min_mask_area",
    "records_to_masks",
]
