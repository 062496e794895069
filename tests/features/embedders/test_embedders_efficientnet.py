"""EfficientNet-Lite0 embedder: real weights, both modes against naive references, quality."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
F = torch.nn.functional

from conmax3d.features.embedders import EfficientNetEmbedder  # noqa: E402
from conmax3d.features.embedders.base import l2_normalize  # noqa: E402
from conmax3d.features.embedders.efficientnet import pool_weights  # noqa: E402


@pytest.fixture(scope="module", autouse=True)
def _one_thread():
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)


@pytest.fixture(scope="module")
def crop() -> EfficientNetEmbedder:
    return EfficientNetEmbedder(mode="crop")


@pytest.fixture(scope="module")
def pool() -> EfficientNetEmbedder:
    return EfficientNetEmbedder(mode="pool")


def _tflite(x):
    return (x - 127.0) / 128.0


def test_weights_are_imagenet_chelsea_is_a_cat(crop):
    skdata = pytest.importorskip("skimage.data")
    img = torch.tensor(skdata.chelsea()).permute(2, 0, 1)[None].float()  # 300 x 451
    h, w = img.shape[2:]
    img = F.interpolate(img, size=(256, round(256 * w / h)), mode="bilinear", antialias=True)
    x0 = (img.shape[3] - 224) // 2
    x = _tflite(img[:, :, 16:240, x0 : x0 + 224])
    model = crop.model()
    with torch.inference_mode():
        logits = model._fc(F.adaptive_avg_pool2d(model.extract_features(x), 1).flatten(1))
    assert 281 <= int(logits.argmax()) <= 285  # tabby, tiger cat, Persian, Siamese, Egyptian
    assert crop.model() is model  # loaded once per instance


def test_device_auto_and_cpu(crop):
    assert str(next(crop.model().parameters()).device) == "cpu"
    auto = EfficientNetEmbedder(device="auto")
    expected = "cuda" if torch.cuda.is_available() else "cpu"
    assert next(auto.model().parameters()).device.type == expected


def test_pool_weights_exact():
    masks = torch.zeros(3, 64, 64)
    masks[0, :32, :32] = 1  # exactly the top-left cell
    masks[1, 10, 40] = 1  # one pixel in the top-right cell
    masks[2, 40:44, 28:36] = 1  # half in bottom-left, half in bottom-right
    w = pool_weights(masks, (2, 2))
    np.testing.assert_allclose(w.numpy(), [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0.5, 0.5]])


def test_pool_matches_naive_reference(pool):
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (64, 96, 3), dtype=np.uint8)  # multiples of 32: no resize
    masks = np.zeros((3, 64, 96), dtype=bool)
    masks[0, 5:50, 10:70] = True
    masks[1, 40:41, 90:91] = True
    masks[2] = rng.random((64, 96)) < 0.3
    out = pool.embed(img, masks)
    x = _tflite(torch.tensor(img).permute(2, 0, 1)[None].float())
    with torch.inference_mode():
        fmap = pool.model().extract_features(x)[0].numpy()  # (1280, 2, 3)
    for j, m in enumerate(masks):
        cover = m.reshape(2, 32, 3, 32).mean(axis=(1, 3))
        ref = (fmap * cover[None]).sum(axis=(1, 2)) / cover.sum()
        np.testing.assert_allclose(out[j], l2_normalize(ref[None])[0], atol=1e-5)


def test_crop_matches_naive_reference(crop):
    rng = np.random.default_rng(1)
    img = rng.integers(0, 256, (300, 400, 3), dtype=np.uint8)
    masks = np.zeros((2, 300, 400), dtype=bool)
    masks[0, 50:274, 100:324] = True  # a 224 x 224 box: the crop is used as it is
    masks[1, 10:20, 30:50] = True
    masks[1, 15, 50] = True
    out = crop.embed(img, masks)
    x = _tflite(torch.tensor(img[50:274, 100:324]).permute(2, 0, 1)[None].float())
    with torch.inference_mode():
        ref = F.adaptive_avg_pool2d(crop.model().extract_features(x), 1).flatten(1).numpy()
    np.testing.assert_allclose(out[0], l2_normalize(ref)[0], atol=1e-5)
    # Crop mode sees only the segment: pixels outside the mask do not matter.
    other = rng.integers(0, 256, img.shape, dtype=np.uint8)
    other[masks.any(0)] = img[masks.any(0)]
    np.testing.assert_allclose(crop.embed(other, masks), out, atol=1e-5)


def test_modes_agree_on_shape_and_differ_in_params(crop, pool):
    rng = np.random.default_rng(2)
    img = rng.integers(0, 256, (70, 90, 3), dtype=np.uint8)  # pool mode resizes to 64 x 96
    masks = np.zeros((2, 70, 90), dtype=bool)
    masks[0, :35] = True
    masks[1, 35:, 45:] = True
    a, b = crop.embed(img, masks), pool.embed(img, masks)
    assert a.shape == b.shape == (2, 1280)
    np.testing.assert_allclose(np.linalg.norm(b, axis=1), 1.0, atol=1e-5)
    assert crop.params() != pool.params()
    assert "device" not in crop.params() and "batch_size" not in crop.params()


def test_pool_matches_segments_across_nearby_frames(pool, fern_pairs, nearest_match_rate):
    assert nearest_match_rate(pool, fern_pairs) >= 0.85


def test_crop_matches_segments_across_nearby_frames(crop, fern_pairs, nearest_match_rate):
    assert nearest_match_rate(crop, fern_pairs[:1]) >= 0.8


def test_same_surface_is_closer_than_a_different_one(pool, fern_pairs):
    # The largest matched segment versus the segment of the other frame that differs most
    # from it in mean colour (e.g. bright ceiling versus dark leaves).
    ia, ma, ib, mb, matches = fern_pairs[0]
    i, j = max(matches, key=lambda ij: ma[ij[0]].sum())
    colour_a = ia[ma[i]].mean(0)
    far = max(range(len(mb)), key=lambda k: np.linalg.norm(ib[mb[k]].mean(0) - colour_a))
    ea, eb = pool.embed(ia, ma[[i]]), pool.embed(ib, mb[[j, far]])
    d_same, d_far = np.linalg.norm(ea - eb, axis=1)
    assert d_same < 0.7 * d_far


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
@pytest.mark.parametrize("mode", ["crop", "pool"])
def test_cuda_matches_cpu(mode):
    img, masks = np.zeros((96, 128, 3), dtype=np.uint8), np.zeros((2, 96, 128), dtype=bool)
    img[:, 64:] = 200
    img[40:60] = np.arange(128, dtype=np.uint8)[None, :, None]
    masks[0, :48] = True
    masks[1, 30:70, 20:110] = True
    cpu = EfficientNetEmbedder(mode=mode, device="cpu").embed(img, masks)
    gpu = EfficientNetEmbedder(mode=mode, device="cuda").embed(img, masks)
    np.testing.assert_allclose(gpu, cpu, atol=2e-3)
