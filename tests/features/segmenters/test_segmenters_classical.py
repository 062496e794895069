"""Felzenszwalb and SLIC: exact synthetic cases and quality floors on the LLFF scenes."""

from __future__ import annotations

import numpy as np
import pytest

from conmax3d.features.segmenters import FelzenszwalbSegmenter, SlicSegmenter, min_mask_area


def _load(path):
    from PIL import Image

    return np.asarray(Image.open(path).convert("RGB"))


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / (a | b).sum())


def test_felzenszwalb_recovers_flat_blocks():
    h, w = 120, 160
    rng = np.random.default_rng(0)
    img = np.zeros((h, w, 3), dtype=np.float64)
    img[:, : w // 2] = (200, 30, 30)
    img[: h // 2, w // 2 :] = (30, 200, 30)
    img[h // 2 :, w // 2 :] = (30, 30, 200)
    img = np.clip(img + rng.normal(0, 3, img.shape), 0, 255).astype(np.uint8)
    truth = np.zeros((3, h, w), dtype=bool)
    truth[0, :, : w // 2] = True
    truth[1, : h // 2, w // 2 :] = True
    truth[2, h // 2 :, w // 2 :] = True
    masks = FelzenszwalbSegmenter().segment(img)
    assert 3 <= masks.shape[0] <= 5
    for t in truth:
        assert max(_iou(t, m) for m in masks[:3]) > 0.9
    # Anything else is a thin strip along the blurred block boundaries.
    assert masks[3:].sum() < 0.05 * h * w


def test_felzenszwalb_min_size_scales_with_area():
    seg = FelzenszwalbSegmenter(min_size_frac=0.01)
    assert seg.min_size(100, 100) == 100
    assert seg.min_size(200, 200) == 400
    assert FelzenszwalbSegmenter(min_size_frac=0.0).min_size(10, 10) == 1


def test_slic_partitions_the_image():
    yy, xx = np.mgrid[:48, :64]
    img = np.stack([yy * 4, xx * 3, 255 - yy * 2], axis=-1).astype(np.uint8)
    masks = SlicSegmenter(n_segments=12).segment(img)
    assert masks.dtype == bool and masks.shape[1:] == (48, 64)
    assert 4 <= masks.shape[0] <= 24
    assert masks.sum(0).max() == 1
    # Only regions under sqrt(H*W) pixels may be missing.
    assert masks.sum() >= img.shape[0] * img.shape[1] - 12 * min_mask_area(48, 64)


@pytest.fixture(scope="module")
def llff_frames(shared_data):
    root = shared_data / "nerf_llff_data"
    frames = {}
    for scene in ("fern", "flower", "horns"):
        files = sorted((root / scene / "images_8").glob("*.png"))
        frames[scene] = [_load(files[i]) for i in (0, len(files) // 2)]
    return frames


def test_felzenszwalb_defaults_give_object_sized_regions(llff_frames):
    seg = FelzenszwalbSegmenter()
    for scene, images in llff_frames.items():
        for img in images:
            masks = seg.segment(img)
            assert 15 <= masks.shape[0] <= 45, (scene, masks.shape[0])
            assert masks.sum(0).max() == 1
            # Regions are merged up to min_size (> sqrt(H*W) here), so nothing is dropped.
            assert masks.sum() == img.shape[0] * img.shape[1]
            # No single region swallows the frame.
            assert masks[0].mean() < 0.5, scene


def test_felzenszwalb_count_is_stable_across_resolution(llff_frames):
    from PIL import Image

    seg = FelzenszwalbSegmenter()
    img = llff_frames["fern"][0]
    half = np.asarray(
        Image.fromarray(img).resize((img.shape[1] // 2, img.shape[0] // 2), Image.LANCZOS)
    )
    n_full, n_half = seg.segment(img).shape[0], seg.segment(half).shape[0]
    assert 0.6 <= n_half / n_full <= 1.6, (n_full, n_half)


def test_slic_default_count_on_real_frame(llff_frames):
    for scene, images in llff_frames.items():
        masks = SlicSegmenter().segment(images[0])
        assert 15 <= masks.shape[0] <= 45, (scene, masks.shape[0])


def test_upscale_labels_exact():
    from conmax3d.features.segmenters.classical import upscale_labels

    labels = np.array([[0, 1], [2, 3]])
    assert upscale_labels(labels, (4, 4)).tolist() == [
        [0, 0, 1, 1],
        [0, 0, 1, 1],
        [2, 2, 3, 3],
        [2, 2, 3, 3],
    ]
    assert upscale_labels(labels, (2, 2)) is labels
    assert upscale_labels(labels, (3, 5)).shape == (3, 5)


def test_work_side_segments_a_smaller_copy_into_full_size_masks(llff_frames):
    full, half = FelzenszwalbSegmenter(work_side=0), FelzenszwalbSegmenter(work_side=252)
    for scene, images in llff_frames.items():
        for img in images:
            a, b = full.segment(img), half.segment(img)
            assert b.shape[1:] == img.shape[:2]
            assert b.sum(0).max() == 1 and b.sum() == img.shape[0] * img.shape[1]
            # as many regions as at full size, give or take (Felzenszwalb's regions move with
            # the resolution)
            assert 0.6 <= b.shape[0] / a.shape[0] <= 1.6, (scene, a.shape[0], b.shape[0])
    # an image no larger than work_side is segmented as it is
    small = llff_frames["fern"][0][:200, :250]
    assert np.array_equal(FelzenszwalbSegmenter(work_side=252).segment(small), full.segment(small))


def test_work_side_is_keyed_and_full_size_by_default():
    assert FelzenszwalbSegmenter().params()["work_side"] == 0
    assert FelzenszwalbSegmenter(work_side=252).params()["work_side"] == 252
    from conmax3d.errors import UsageError

    with pytest.raises(UsageError, match="work_side"):
        FelzenszwalbSegmenter(work_side=-1)
