"""open_source: detection of every input kind, parameter rules, registry, thinning."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from conmax3d.errors import InputError, UsageError
from conmax3d.registry import SOURCES
from conmax3d.sources import detect_kind, open_source


def test_registry_has_every_source():
    assert set(SOURCES.names()) >= {"images", "video", "llff", "colmap", "nerfstudio", "synthetic"}


def test_detects_real_scenes(shared_data):
    d = shared_data
    assert detect_kind(d / "nerf_llff_data" / "fern") == "llff"
    assert detect_kind(d / "dtu" / "scan24") == "llff"
    assert detect_kind(d / "handheld_yhuoyuh" / "beer") == "colmap"  # images.bin wins
    assert detect_kind(d / "instant_ngp" / "fox") == "nerfstudio"
    assert detect_kind(d / "handheld_yhuoyuh" / "beer" / "Beer.mp4") == "video"
    assert detect_kind(d / "nerf_llff_data" / "fern" / "images_8") == "images"
    with pytest.raises(InputError, match="is not a folder of images or a video file"):
        detect_kind(d / "nerf_llff_data" / "fern" / "poses_bounds.npy")
    with pytest.raises(InputError, match="is not a folder of images or a video file"):
        detect_kind(d / "nerf_llff_data" / "fern" / "images_8" / "image000.png")


def test_forced_kind_and_bad_kind(shared_data):
    fern = shared_data / "nerf_llff_data" / "fern"
    fs = open_source(fern / "images_8", kind="images")
    assert fs.kind == "images" and len(fs) == 20 and fs.cameras is None
    with pytest.raises(UsageError, match="kind"):
        open_source(fern, kind="nope")


def test_parameters_that_do_not_apply(tmp_path):
    Image.fromarray(np.zeros((20, 20, 3), np.uint8)).save(tmp_path / "a.png")
    with pytest.raises(UsageError, match="fps only applies to video"):
        open_source(tmp_path, fps=2.0)
    with pytest.raises(UsageError, match="downscale"):
        open_source(tmp_path, downscale=2)
    with pytest.raises(UsageError, match="transforms"):
        open_source(tmp_path, transforms="x.json")
    with pytest.raises(UsageError, match="every"):
        open_source(tmp_path, every=1.5)
    with pytest.raises(UsageError, match="long_side"):
        open_source(tmp_path, long_side="big")


def test_every_and_max_frames_thin_posed_sets(shared_data):
    horns = shared_data / "nerf_llff_data" / "horns"
    full = open_source(horns)
    every = open_source(horns, every=4)
    assert every.names == full.names[::4]
    assert np.allclose(every.cameras.c2w, full.cameras.c2w[::4])
    capped = open_source(horns, every=2, max_frames=5)
    idx = [full.names.index(n) for n in capped.names]
    assert len(idx) == 5 and idx[0] == 0 and idx[-1] == 60
    assert capped.meta["thinned_from"] == 62
    assert np.allclose(capped.cameras.near_far, full.cameras.near_far[idx])


def test_synthetic_through_open_source(tree_digest, synthetic_scene):
    before = tree_digest(synthetic_scene)
    fs = open_source(synthetic_scene, max_frames=4)
    assert fs.kind == "synthetic" and len(fs) == 4
    assert tree_digest(synthetic_scene) == before
