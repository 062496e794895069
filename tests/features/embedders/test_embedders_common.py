"""Every registered embedder: shapes, unit norm, determinism, input checks; the color embedder."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from conmax3d.errors import InputError, UsageError
from conmax3d.features.embedders import ColorEmbedder, Embedder, l2_normalize
from conmax3d.features.masks import check_inputs, mask_boxes
from conmax3d.registry import EMBEDDERS


def tiny_scene() -> tuple[np.ndarray, np.ndarray]:
    """A 64x96 image with a textured left half and two flat blocks, and three masks."""
    rng = np.random.default_rng(0)
    img = np.zeros((64, 96, 3), dtype=np.uint8)
    img[:, :48] = rng.integers(0, 256, (64, 48, 3), dtype=np.uint8)
    img[:32, 48:] = (20, 160, 40)
    img[32:, 48:] = (200, 200, 230)
    masks = np.zeros((3, 64, 96), dtype=bool)
    masks[0, :, :48] = True
    masks[1, :32, 48:] = True
    masks[2, 40:44, 60:63] = True  # 12 px, smaller than one 32 px feature cell
    return img, masks


def _create(spec: str):
    name, _, mode = spec.partition(":")
    return EMBEDDERS.create(name, **({"mode": mode} if mode else {}))


SPECS = ["color", "efficientnet:crop", "efficientnet:pool"]


def test_every_registered_embedder_is_covered():
    assert {s.partition(":")[0] for s in SPECS} == set(EMBEDDERS.names())


@pytest.mark.parametrize("spec", SPECS)
def test_every_embedder_smoke(spec):
    import torch

    torch.set_num_threads(1)
    emb = _create(spec)
    assert isinstance(emb, Embedder)
    img, masks = tiny_scene()
    out = emb.embed(img, masks)
    assert out.dtype == np.float32 and out.shape[0] == 3 and out.ndim == 2
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, atol=1e-5)
    np.testing.assert_array_equal(emb.embed(img, masks), out)
    np.testing.assert_array_equal(_create(spec).embed(img, masks), out)
    # A mask's vector does not depend on the other masks passed with it.
    np.testing.assert_allclose(emb.embed(img, masks[1:2])[0], out[1], atol=1e-5)
    assert emb.embed(img, masks[:0]).shape == (0, out.shape[1])
    params = emb.params()
    assert params["name"] == spec.partition(":")[0]
    json.dumps(params)


def test_check_inputs_rejects_bad_masks():
    img, masks = tiny_scene()
    with pytest.raises(InputError, match="do not match"):
        check_inputs(img, masks[:, :10])
    with pytest.raises(InputError, match="boolean"):
        check_inputs(img, masks.astype(np.uint8))
    empty = masks.copy()
    empty[1] = False
    with pytest.raises(InputError, match="mask 1 is empty"):
        check_inputs(img, empty)


def test_mask_boxes_exact():
    masks = np.zeros((2, 5, 7), dtype=bool)
    masks[0, 1:3, 2:6] = True
    masks[1, 4, 0] = True
    np.testing.assert_array_equal(mask_boxes(masks), [[2, 1, 6, 3], [0, 4, 1, 5]])


def test_l2_normalize_rows():
    out = l2_normalize(np.array([[3.0, 4.0], [0.0, 0.0]]))
    np.testing.assert_allclose(out, [[0.6, 0.8], [0.0, 0.0]])


def test_bad_params_are_usage_errors():
    for name, params in [
        ("efficientnet", {"mode": "grid"}),
        ("efficientnet", {"size": 100}),
        ("efficientnet", {"device": "tpu"}),
        ("efficientnet", {"normalization": "none"}),
        ("color", {"color_bins": 0}),
        ("color", {"texture_weight": -1}),
    ]:
        with pytest.raises(UsageError):
            EMBEDDERS.create(name, **params)


def test_color_flat_image_is_exact():
    img = np.full((20, 30, 3), (20, 160, 40), dtype=np.uint8)
    masks = np.ones((1, 20, 30), dtype=bool)
    emb = ColorEmbedder(texture_weight=0.5)
    v = emb.embed(img, masks)[0]
    n_color = emb.color_bins**3
    expected = np.zeros(emb.dim)
    expected[np.flatnonzero(v[:n_color])] = 1.0  # one colour bin ...
    expected[n_color + emb.orientation_bins] = 0.5  # ... no orientation, all in the flat band
    np.testing.assert_allclose(v, expected / np.sqrt(1.25), atol=1e-6)
    assert np.count_nonzero(v[:n_color]) == 1


def test_color_is_position_invariant():
    rng = np.random.default_rng(3)
    patch = rng.integers(0, 256, (16, 16, 3), dtype=np.uint8)
    img = np.full((64, 64, 3), 128, dtype=np.uint8)
    img[4:20, 4:20] = patch
    img[40:56, 30:46] = patch
    masks = np.zeros((2, 64, 64), dtype=bool)
    masks[0, 6:18, 6:18] = True  # interiors, so the border gradients are the same
    masks[1, 42:54, 32:44] = True
    out = ColorEmbedder().embed(img, masks)
    np.testing.assert_allclose(out[0], out[1], atol=1e-6)


def test_color_separates_different_segments():
    img, masks = tiny_scene()
    out = ColorEmbedder().embed(img, masks[:2])
    assert np.linalg.norm(out[0] - out[1]) > 1.0


def test_color_matches_segments_across_nearby_frames(fern_pairs, nearest_match_rate):
    assert nearest_match_rate(ColorEmbedder(), fern_pairs) >= 0.75


def test_color_is_fast(shared_data):
    from PIL import Image

    from conmax3d.features.segmenters import FelzenszwalbSegmenter

    files = sorted((shared_data / "nerf_llff_data" / "fern" / "images_8").glob("*.png"))[:5]
    images = [np.asarray(Image.open(f).convert("RGB")) for f in files]
    seg = FelzenszwalbSegmenter()
    masks = [seg.segment(im) for im in images]
    emb = ColorEmbedder()
    t0 = time.perf_counter()
    for im, m in zip(images, masks, strict=True):
        emb.embed(im, m)
    # About 30 ms per frame on one idle core; a loose bound for a shared machine.
    assert (time.perf_counter() - t0) / len(images) < 0.5
