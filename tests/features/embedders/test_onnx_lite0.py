"""The efficientnet embedder on ONNX Runtime against the torch path it replaces on the CPU."""

from __future__ import annotations

import multiprocessing as mp
import subprocess
import sys

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("onnxruntime")
F = torch.nn.functional

from conmax3d.errors import ConMax3DError, UsageError  # noqa: E402
from conmax3d.features.embedders import EfficientNetEmbedder, onnx_lite0  # noqa: E402
from conmax3d.features.embedders.efficientnet import pool_weights  # noqa: E402


@pytest.mark.parametrize(
    ("n_in", "n_out"), [(378, 384), (504, 512), (1080, 512), (33, 224), (7, 3)]
)
def test_resize_matches_torch_bilinear(n_in, n_out):
    rng = np.random.default_rng(n_in)
    x = rng.uniform(0, 255, (3, n_in, 17)).astype(np.float32)
    ours = onnx_lite0.resize_chw(x, (n_out, 17))
    # The torch path's rule: antialias when shrinking, plain bilinear when enlarging.
    ref = F.interpolate(
        torch.tensor(x)[None],
        size=(n_out, 17),
        mode="bilinear",
        align_corners=False,
        antialias=n_out < n_in,
    )[0].numpy()
    np.testing.assert_allclose(ours, ref, atol=2e-3)
    assert np.allclose(onnx_lite0.resize_taps(n_in, n_out)[1].sum(1), 1.0)


def test_pool_weights_match_torch_adaptive_pooling():
    rng = np.random.default_rng(0)
    masks = rng.random((5, 45, 70)) < 0.2  # 45 / 4 and 70 / 3 are not whole: bins overlap
    masks[0] = False
    masks[0, 44, 69] = True  # one pixel in the last cell
    ours = onnx_lite0.pool_weights_np(masks, (4, 3))
    ref = pool_weights(torch.tensor(masks).float(), (4, 3)).numpy()
    np.testing.assert_allclose(ours, ref, atol=1e-6)
    np.testing.assert_allclose(ours.sum(1), 1.0, rtol=1e-6)


@pytest.mark.parametrize("mode", ["pool", "crop"])
def test_onnx_features_equal_torch_on_a_real_frame(mode, fern_pairs):
    image, masks = fern_pairs[0][0], fern_pairs[0][1]
    a = EfficientNetEmbedder(mode=mode, runtime="onnx").embed(image, masks)
    b = EfficientNetEmbedder(mode=mode, runtime="torch").embed(image, masks)
    assert a.shape == b.shape == (masks.shape[0], 1280) and a.dtype == np.float32
    np.testing.assert_allclose(a, b, atol=2e-5)


def test_auto_takes_onnx_on_the_cpu_and_torch_elsewhere():
    assert EfficientNetEmbedder().onnx_net() is not None
    assert EfficientNetEmbedder(runtime="torch").onnx_net() is None
    # Where it runs does not change the cache key (as for the device).
    assert EfficientNetEmbedder(runtime="torch").params() == EfficientNetEmbedder().params()
    with pytest.raises(UsageError, match="runtime='onnx' with device='cuda'"):
        EfficientNetEmbedder(runtime="onnx", device="cuda")
    with pytest.raises(UsageError, match="runtime"):
        EfficientNetEmbedder(runtime="tflite")


def test_auto_falls_back_to_torch_when_the_model_cannot_be_exported(monkeypatch, caplog):
    def fail() -> None:
        raise ConMax3DError("cannot export EfficientNet-Lite0 to ONNX (no onnx)")

    monkeypatch.setattr(onnx_lite0, "onnx_model_path", fail)
    emb = EfficientNetEmbedder()
    with caplog.at_level("WARNING"):
        assert emb.onnx_net() is None
    assert "running the network on torch instead" in caplog.text
    image = np.full((64, 64, 3), 90, np.uint8)
    assert emb.embed(image, np.ones((1, 64, 64), bool)).shape == (1, 1280)
    with pytest.raises(ConMax3DError, match="cannot export"):
        EfficientNetEmbedder(runtime="onnx").onnx_net()


def test_the_model_is_exported_once_into_the_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("CONMAX3D_CACHE", str(tmp_path))
    path = onnx_lite0.onnx_model_path()
    assert path.parent == tmp_path / "models" and path.suffix == ".onnx"
    stamp = path.stat().st_mtime_ns
    assert onnx_lite0.onnx_model_path() == path and path.stat().st_mtime_ns == stamp
    assert [p.name for p in path.parent.iterdir()] == [path.name]  # no temporary left


def _embed_in_child(emb, image, masks, queue):
    queue.put(emb.embed(image, masks))


def test_a_forked_worker_makes_its_own_session_and_gets_the_same_features(fern_pairs):
    image, masks = fern_pairs[1][0], fern_pairs[1][1][:4]
    emb = EfficientNetEmbedder()
    parent = emb.embed(image, masks)  # the session exists before the fork, as after warm-up
    ctx = mp.get_context("fork")
    queue = ctx.Queue()
    proc = ctx.Process(target=_embed_in_child, args=(emb, image, masks, queue))
    proc.start()
    child = queue.get(timeout=120)
    proc.join(timeout=60)
    assert proc.exitcode == 0
    np.testing.assert_array_equal(child, parent)


def test_a_cpu_run_never_imports_torch_once_the_model_is_exported():
    onnx_lite0.onnx_model_path()  # exported into this session's cache
    code = (
        "import sys, numpy as np\n"
        "from conmax3d.features.embedders import EfficientNetEmbedder\n"
        "m = np.zeros((2, 70, 90), bool); m[0, :35] = True; m[1, 35:] = True\n"
        "out = EfficientNetEmbedder().embed(np.full((70, 90, 3), 80, np.uint8), m)\n"
        "assert out.shape == (2, 1280), out.shape\n"
        "assert 'torch' not in sys.modules, 'torch was imported'\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr[-2000:]


def test_the_embedder_pickles_without_its_session(fern_pairs):
    import pickle

    image, masks = fern_pairs[1][0], fern_pairs[1][1][:3]
    emb = EfficientNetEmbedder()
    before = emb.embed(image, masks)
    copy = pickle.loads(pickle.dumps(emb))  # as a spawned or Ray worker receives it
    np.testing.assert_array_equal(copy.embed(image, masks), before)


def test_a_damaged_model_file_is_named_and_torch_takes_over(tmp_path, monkeypatch, caplog):
    monkeypatch.setenv("CONMAX3D_CACHE", str(tmp_path))
    path = onnx_lite0.onnx_model_path()
    path.write_bytes(path.read_bytes()[:1000])  # a truncated copy, as after a full disk
    with caplog.at_level("WARNING"):
        assert EfficientNetEmbedder().onnx_net() is None
    assert f"cannot load {path}" in caplog.text and "delete it" in caplog.text
    with pytest.raises(ConMax3DError, match="delete it to export it again"):
        EfficientNetEmbedder(runtime="onnx").onnx_net()
    path.unlink()
    assert EfficientNetEmbedder(runtime="onnx").onnx_net() is not None  # exported again
