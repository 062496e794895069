"""Exact small cases for the mask helpers, and a smoke run of every registered segmenter."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from conmax3d.errors import InputError, UsageError
from conmax3d.features.common import check_device, check_image, sort_by_area
from conmax3d.features.segmenters import (
    Segmenter,
    drop_small_masks,
    labels_to_masks,
    masks_from_labels,
    min_mask_area,
)
from conmax3d.registry import SEGMENTERS


def blocks_image(h: int = 60, w: int = 80) -> np.ndarray:
    """Three flat colour blocks: left half red, top-right green, bottom-right blue."""
    img = np.zeros((h, w, 3), dtype=np.uint8)
    img[:, : w // 2] = (200, 30, 30)
    img[: h // 2, w // 2 :] = (30, 200, 30)
    img[h // 2 :, w // 2 :] = (30, 30, 200)
    return img


def test_min_mask_area_is_ceil_sqrt():
    assert min_mask_area(4, 9) == 6
    assert min_mask_area(3, 4) == 4  # sqrt(12) = 3.46
    assert min_mask_area(378, 504) == 437  # sqrt(190512) = 436.48


def test_drop_small_masks_threshold_is_exactly_sqrt_hw():
    masks = np.zeros((3, 4, 9), dtype=bool)  # threshold sqrt(36) = 6 pixels
    masks[0].flat[:5] = True
    masks[1].flat[:6] = True
    masks[2].flat[:7] = True
    kept = drop_small_masks(masks)
    assert kept.shape == (2, 4, 9)
    assert kept.reshape(2, -1).sum(1).tolist() == [6, 7]
    assert drop_small_masks(np.zeros((0, 4, 9), dtype=bool)).shape == (0, 4, 9)


def test_labels_to_masks_one_mask_per_label_in_order():
    labels = np.array([[3, 3, 1], [1, 7, 7]])
    masks = labels_to_masks(labels)
    assert masks.dtype == bool and masks.shape == (3, 2, 3)
    np.testing.assert_array_equal(masks[0], labels == 1)
    np.testing.assert_array_equal(masks[1], labels == 3)
    np.testing.assert_array_equal(masks[2], labels == 7)


def test_sort_by_area_largest_first_and_stable():
    masks = np.zeros((4, 3, 3), dtype=bool)
    masks[0].flat[:2] = True
    masks[1].flat[:5] = True
    masks[2].flat[:2] = True
    masks[3].flat[:9] = True
    order = [int(m.sum()) for m in sort_by_area(masks)]
    assert order == [9, 5, 2, 2]
    np.testing.assert_array_equal(sort_by_area(masks)[2], masks[0])  # ties keep their order


def test_masks_from_labels_sorts_and_drops():
    labels = np.zeros((4, 9), dtype=int)  # threshold 6
    labels[0, :5] = 1  # 5 px: dropped
    labels[1:, :3] = 2  # 9 px
    masks = masks_from_labels(labels)
    assert [int(m.sum()) for m in masks] == [36 - 14, 9]


def test_check_image_rejects_wrong_inputs():
    with pytest.raises(InputError):
        check_image(np.zeros((4, 4), dtype=np.uint8))
    with pytest.raises(InputError):
        check_image(np.zeros((4, 4, 3), dtype=np.float32))
    with pytest.raises(InputError):
        check_image(np.zeros((4, 4, 4), dtype=np.uint8))


def test_check_device():
    for ok in ("auto", "cpu", "cuda", "cuda:1"):
        assert check_device(ok) == ok
    for bad in ("gpu", "cuda:x", 0):
        with pytest.raises(UsageError):
            check_device(bad)


def test_registry_lists_the_builtins_and_rejects_bad_params():
    assert SEGMENTERS.names()[:3] == ["felzenszwalb", "slic", "sam"]
    with pytest.raises(UsageError):
        SEGMENTERS.create("felzenszwalb", nonsense=1)
    with pytest.raises(UsageError):
        SEGMENTERS.create("felzenszwalb", scale=0)
    with pytest.raises(UsageError):
        SEGMENTERS.create("slic", n_segments=0)
    with pytest.raises(UsageError):
        SEGMENTERS.create("sam", model="vit_x")


@pytest.mark.parametrize("name", [n for n in SEGMENTERS.names() if n != "sam"])
def test_every_segmenter_smoke(name):
    seg = SEGMENTERS.create(name)
    assert isinstance(seg, Segmenter)
    img = blocks_image()
    masks = seg.segment(img)
    assert masks.dtype == bool and masks.ndim == 3 and masks.shape[1:] == img.shape[:2]
    assert masks.shape[0] >= 1
    areas = masks.reshape(masks.shape[0], -1).sum(1)
    assert (areas >= min_mask_area(*img.shape[:2])).all()
    assert (np.diff(areas) <= 0).all()
    assert masks.sum(0).max() <= 1  # label-image segmenters give disjoint masks
    np.testing.assert_array_equal(seg.segment(img), masks)
    params = seg.params()
    assert params["name"] == name
    json.dumps(params)


def test_import_does_not_load_heavy_dependencies():
    code = (
        "import sys, conmax3d.features.segmenters, conmax3d.features.embedders\n"
        "from conmax3d.registry import SEGMENTERS, EMBEDDERS\n"
        "SEGMENTERS.create('felzenszwalb'); SEGMENTERS.create('sam')\n"
        "EMBEDDERS.create('efficientnet', device='auto'); EMBEDDERS.create('color')\n"
        "heavy = [m for m in ('torch', 'skimage', 'sklearn', 'segment_anything') "
        "if m in sys.modules]\n"
        "assert not heavy, heavy\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
