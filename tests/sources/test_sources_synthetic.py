"""Synthetic scene: deterministic, opens with poses, and the poses match the pixels."""

from __future__ import annotations

import json
import time

import numpy as np

from conmax3d.sources import make_synthetic_scene, open_source
from conmax3d.sources.synthetic import default_demo_dir, open_synthetic


def _chroma(rgb):
    rgb = np.asarray(rgb, dtype=float) + 1e-3
    return rgb / rgb.sum(axis=-1, keepdims=True)


def test_deterministic_by_seed(tmp_path):
    a = make_synthetic_scene(tmp_path / "a", n_frames=3, size=(48, 32), seed=3)
    b = make_synthetic_scene(tmp_path / "b", n_frames=3, size=(48, 32), seed=3)
    c = make_synthetic_scene(tmp_path / "c", n_frames=3, size=(48, 32), seed=4)
    files = sorted(p.name for p in a.iterdir())
    assert files == ["frame_0000.png", "frame_0001.png", "frame_0002.png", "transforms.json"]
    for f in files:
        assert (a / f).read_bytes() == (b / f).read_bytes()
    assert (a / "frame_0001.png").read_bytes() != (c / "frame_0001.png").read_bytes()


def test_opens_with_consistent_poses(synthetic_scene):
    fs = open_source(synthetic_scene)
    assert fs.kind == "synthetic" and len(fs) == 12 and fs.size == (160, 120)
    objects = json.loads((synthetic_scene / "transforms.json").read_text())["conmax3d_synthetic"][
        "objects"
    ]
    colours = _chroma([o["color"] for o in objects])
    w2c = np.linalg.inv(fs.cameras.c2w)
    hits = total = 0
    for i in range(len(fs)):
        img = fs.load(i)
        assert img.std() > 20  # a real image with content, not a flat colour
        for k, obj in enumerate(objects):
            # The centre of a sphere / the middle of a box's top face.
            c = np.asarray(obj["center"], dtype=float)
            point = c if obj["kind"] == "sphere" else c + np.array([0, 0, obj["half"][2]])
            cam = w2c[i, :3, :3] @ point + w2c[i, :3, 3]
            if cam[2] <= 0:
                continue
            u, v, _ = fs.cameras.K[i] @ cam / cam[2]
            if not (2 <= u < fs.width - 2 and 2 <= v < fs.height - 2):
                continue
            pix = _chroma(img[int(v) - 1 : int(v) + 2, int(u) - 1 : int(u) + 2].reshape(-1, 3))
            nearest = np.argmin(np.linalg.norm(pix.mean(0) - colours, axis=1))
            total += 1
            hits += nearest == k
    # Objects can hide each other in a few views; nearly every projection lands on its object.
    assert total > 40 and hits / total > 0.85


def test_objects_are_distinct_regions(synthetic_scene):
    fs = open_source(synthetic_scene)
    img = fs.load(0).astype(float)
    ch = _chroma(img)
    saturated = np.abs(ch - 1 / 3).max(axis=-1) > 0.12
    assert 0.05 < saturated.mean() < 0.6  # coloured objects against a grey ground / sky


def test_demo_dir_is_generated_once_and_fast(tmp_path):
    t = time.perf_counter()
    d = default_demo_dir(tmp_path / "cache")  # 24 frames of 256x192
    # About 8 s on an idle core; generous here because tests share a busy machine.
    assert time.perf_counter() - t < 90
    assert (d / "transforms.json").is_file() and d.is_relative_to(tmp_path / "cache")
    stamp = (d / "frame_0000.png").stat().st_mtime_ns
    assert default_demo_dir(tmp_path / "cache") == d
    assert (d / "frame_0000.png").stat().st_mtime_ns == stamp
    fs = open_synthetic(None, cache_dir=tmp_path / "cache")
    assert fs.kind == "synthetic" and len(fs) == 24 and fs.cameras is not None
