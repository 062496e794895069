"""nerfstudio / instant-ngp transforms.json source: fox, json choice, field variants."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from conmax3d.errors import InputError
from conmax3d.sources import open_source
from conmax3d.sources.nerfstudio import GL_TO_CV, open_nerfstudio


def _closest_point_to_axes(c2w):
    """Least-squares point nearest to every camera's optical axis."""
    A, b = np.zeros((3, 3)), np.zeros(3)
    for m in c2w:
        d, o = m[:3, 2], m[:3, 3]
        P = np.eye(3) - np.outer(d, d)
        A += P
        b += P @ o
    return np.linalg.solve(A, b)


def test_fox_picks_the_json_whose_files_exist(tree_digest, shared_data):
    scene = shared_data / "instant_ngp" / "fox"
    before = tree_digest(scene)
    fs = open_source(scene)
    assert fs.kind == "nerfstudio" and len(fs) == 67
    assert fs.meta["transforms"] == scene / "transforms_images_2.json"
    assert fs.size == (284, 504)  # 540x960 portrait
    assert fs.names[:3] == ["0001.jpg", "0002.jpg", "0003.jpg"]
    K = fs.cameras.K[0]
    assert K[0, 0] == pytest.approx(687.76 * 284 / 540)
    assert K[1, 2] == pytest.approx(482.634 * 504 / 960)
    # OpenCV c2w: +z looks at the fox, so the point all axes pass near is in front of all.
    c2w = fs.cameras.c2w
    target = _closest_point_to_axes(c2w)
    depth = np.einsum("ni,ni->n", target - c2w[:, :3, 3], c2w[:, :3, 2])
    assert np.all(depth > 0)
    raw = json.loads((scene / "transforms_images_2.json").read_text())["frames"][0]
    assert np.allclose(c2w[0], np.asarray(raw["transform_matrix"]) @ GL_TO_CV)
    with pytest.raises(InputError, match="none of its 67 images can be read"):
        open_nerfstudio(scene, transforms="transforms.json")
    assert tree_digest(scene) == before


def test_json_variants(tmp_path):
    rng = np.random.default_rng(0)
    (tmp_path / "train").mkdir()
    for i in range(3):
        img = rng.integers(0, 255, (40, 80, 3), dtype=np.uint8)
        Image.fromarray(img).save(tmp_path / "train" / f"r_{i}.png")
    eye = np.eye(4)
    frames = [
        {"file_path": "./train/r_2", "transform_matrix": eye.tolist()},  # no suffix
        {"file_path": "train/r_10.png", "transform_matrix": eye.tolist()},  # missing
        {"file_path": "train/r_1.png", "transform_matrix": eye[:3].tolist(), "fl_x": 50.0},
        {"file_path": "train/r_0.png", "transform_matrix": eye.tolist()},
    ]
    data = {"camera_angle_x": 2 * np.arctan(0.5), "frames": frames}
    (tmp_path / "transforms_train.json").write_text(json.dumps(data))
    fs = open_source(tmp_path, long_side=40)
    assert fs.kind == "nerfstudio"
    assert fs.names == ["r_0.png", "r_1.png", "r_2.png"]  # natural order of the paths
    assert fs.meta["skipped"] == ["train/r_10.png"]
    assert fs.size == (40, 20)
    # camera_angle_x with tan(x/2) = 0.5 gives f = w at the json resolution (80 -> 40).
    assert fs.cameras.K[0, 0, 0] == pytest.approx(40.0)
    assert fs.cameras.K[0, 1, 1] == pytest.approx(40.0)  # fl_y = fl_x = 80, times 20 / 40
    assert fs.cameras.K[1, 0, 0] == pytest.approx(25.0)  # per-frame fl_x
    assert fs.cameras.K[0, 0, 2] == pytest.approx(20.0) and fs.cameras.K[0, 1, 2] == 10.0
    assert np.allclose(fs.cameras.c2w[0], np.diag([1.0, -1.0, -1.0, 1.0]))
    # A json file path works too.
    assert open_source(tmp_path / "transforms_train.json").names == fs.names


def test_bad_json(tmp_path):
    (tmp_path / "transforms.json").write_text("{not json")
    with pytest.raises(InputError):
        open_source(tmp_path)
    (tmp_path / "transforms.json").write_text(json.dumps({"frames": [{"file_path": "a.png"}]}))
    with pytest.raises(InputError, match="do not exist"):
        open_source(tmp_path)
