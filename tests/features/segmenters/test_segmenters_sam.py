"""The SAM segmenter: checkpoint and install errors, record conversion, and its plumbing.

The plumbing test builds a randomly initialised ViT-B SAM with segment-anything's own
registry, saves its state dict and runs our path-based loading and the automatic mask
generator on a tiny image on the CPU; it skips when segment-anything (or the torchvision
it needs) cannot be imported.
"""

from __future__ import annotations

import importlib

import numpy as np
import pytest

from conmax3d.errors import ConMax3DError, InputError, UsageError
from conmax3d.features.segmenters import SamSegmenter, min_mask_area, records_to_masks


def _segment_anything_importable() -> bool:
    try:
        importlib.import_module("segment_anything")
    except ImportError:
        return False
    return True


def test_missing_checkpoint_is_a_usage_error():
    img = np.zeros((8, 8, 3), dtype=np.uint8)
    with pytest.raises(UsageError, match="sam segmenter needs --sam-checkpoint PATH"):
        SamSegmenter().segment(img)
    with pytest.raises(InputError, match="not found"):
        SamSegmenter(checkpoint="/nonexistent/sam.pth").segment(img)


def test_params_leave_out_runtime_fields(tmp_path):
    seg = SamSegmenter(checkpoint=tmp_path / "sam.pth", points_per_batch=8, device="cpu")
    p = seg.params()
    assert p["name"] == "sam" and p["checkpoint"] == str(tmp_path / "sam.pth")
    assert "device" not in p and "points_per_batch" not in p
    assert p["model"] == "vit_b" and p["pred_iou_thresh"] == 0.8


def test_records_to_masks_sorts_by_area():
    small = np.zeros((4, 5), dtype=bool)
    small[0, :2] = True
    big = np.ones((4, 5), dtype=bool)
    records = [{"segmentation": small, "area": 2}, {"segmentation": big, "area": 20}]
    masks = records_to_masks(records, (4, 5))
    assert masks.dtype == bool and masks.shape == (2, 4, 5)
    np.testing.assert_array_equal(masks[0], big)
    assert records_to_masks([], (4, 5)).shape == (0, 4, 5)
    with pytest.raises(ValueError):
        records_to_masks(records, (5, 4))


@pytest.mark.skipif(_segment_anything_importable(), reason="segment-anything is importable")
def test_unimportable_segment_anything_says_how_to_install(tmp_path):
    ckpt = tmp_path / "sam.pth"
    ckpt.write_bytes(b"not used")
    with pytest.raises(ConMax3DError, match=r"pip install conmax3d\[sam\]"):
        SamSegmenter(checkpoint=ckpt).segment(np.zeros((8, 8, 3), dtype=np.uint8))


@pytest.mark.slow
def test_sam_plumbing_with_random_weights(tmp_path):
    sa = pytest.importorskip("segment_anything")
    import torch

    torch.manual_seed(0)
    ckpt = tmp_path / "sam_vit_b_random.pth"
    torch.save(sa.sam_model_registry["vit_b"](checkpoint=None).state_dict(), ckpt)
    seg = SamSegmenter(
        checkpoint=ckpt,
        model="vit_b",
        points_per_side=2,
        pred_iou_thresh=0.0,
        stability_score_thresh=0.0,
        device="cpu",
    )
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)
    masks = seg.segment(img)
    assert masks.dtype == bool and masks.ndim == 3 and masks.shape[1:] == (48, 64)
    areas = masks.reshape(masks.shape[0], -1).sum(1)
    assert (areas >= min_mask_area(48, 64)).all() and (np.diff(areas) <= 0).all()
    generator = seg._generator
    np.testing.assert_array_equal(seg.segment(img), masks)
    assert seg._generator is generator  # the model is built once per instance

    garbage = tmp_path / "garbage.pth"
    garbage.write_bytes(b"this is not a checkpoint")
    with pytest.raises(InputError, match="cannot load SAM checkpoint"):
        SamSegmenter(checkpoint=garbage, device="cpu").segment(img)
