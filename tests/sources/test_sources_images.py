"""Image-folder source: order, bad files, mixed resolutions, never writing the input."""

from __future__ import annotations

import logging

import numpy as np
import pytest
from PIL import Image

from conmax3d.errors import InputError, UsageError
from conmax3d.sources import open_source
from conmax3d.sources.images import open_image_folder


def _save(path, w=64, h=48, seed=0, **kw):
    rng = np.random.default_rng(seed)
    Image.fromarray(rng.integers(0, 255, (h, w, 3), dtype=np.uint8)).save(path, **kw)
    return path


def test_natural_order_non_recursive_and_filters(tmp_path):
    for name in ["IMG_10.JPG", "IMG_2.jpg", "img_1.png", "IMG_3.TIFF", "z.webp"]:
        _save(tmp_path / name)
    (tmp_path / "notes.txt").write_text("x")
    (tmp_path / ".hidden.jpg").write_bytes(b"")
    (tmp_path / "sub").mkdir()
    _save(tmp_path / "sub" / "IMG_0.jpg")
    fs = open_source(tmp_path)
    assert fs.kind == "images"
    assert fs.names == ["img_1.png", "IMG_2.jpg", "IMG_3.TIFF", "IMG_10.JPG", "z.webp"]
    assert fs.size == (64, 48)
    assert fs.meta["skipped"] == []
    assert all(r.source_path == r.path for r in fs.records)
    img = fs.load(1)
    assert img.shape == (48, 64, 3) and img.dtype == np.uint8


def test_empty_folder_and_not_a_folder(tmp_path):
    with pytest.raises(InputError, match="no image files"):
        open_source(tmp_path)
    (tmp_path / "a.txt").write_text("hello")
    with pytest.raises(InputError, match="is not a folder of images or a video file"):
        open_source(tmp_path / "a.txt")
    with pytest.raises(InputError, match="does not exist"):
        open_source(tmp_path / "missing")
    with pytest.raises(InputError, match="not a folder"):
        open_image_folder(tmp_path / "a.txt")


def test_truncated_images_are_skipped_with_one_warning(tmp_path, caplog):
    for i in range(4):
        _save(tmp_path / f"f{i}.jpg", seed=i)
    data = (tmp_path / "f2.jpg").read_bytes()
    (tmp_path / "f2.jpg").write_bytes(data[: len(data) // 2])
    (tmp_path / "f3.jpg").write_bytes(b"\xff\xd8garbage")
    with caplog.at_level(logging.WARNING):
        fs = open_source(tmp_path)
    assert fs.names == ["f0.jpg", "f1.jpg"]
    assert fs.meta["skipped"] == ["f2.jpg", "f3.jpg"]
    warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1
    assert "f2.jpg" in warnings[0].message and "f3.jpg" in warnings[0].message


def test_all_unreadable_is_an_input_error(tmp_path):
    (tmp_path / "a.jpg").write_bytes(b"nope")
    (tmp_path / "b.png").write_bytes(b"\x89PNG\r\n\x1a\n")
    with pytest.raises(InputError, match="none of the 2 image files can be decoded"):
        open_source(tmp_path)


def test_mixed_resolutions_use_the_most_common_size(tmp_path, caplog):
    _save(tmp_path / "a0.png", 80, 60)
    _save(tmp_path / "a1.png", 160, 120)  # same aspect, other resolution: resized
    _save(tmp_path / "a2.png", 80, 60)
    portrait = np.zeros((80, 40, 3), np.uint8)
    portrait[20:60] = 200  # the centre band survives the crop to 4:3
    Image.fromarray(portrait).save(tmp_path / "a3.png")
    with caplog.at_level(logging.WARNING):
        fs = open_source(tmp_path)
    assert fs.size == (80, 60)
    assert any(
        "2 of 4 frames are not 80x60" in r.message and "1 centre-cropped" in r.message
        for r in caplog.records
    )
    for i in range(4):
        assert fs.load(i).shape == (60, 80, 3)
    centre = fs.load(3)
    assert centre[10:50].min() > 150  # cropped to the bright centre, not stretched


def test_long_side_scales_down_never_up(tmp_path):
    _save(tmp_path / "a.png", 1000, 500)
    assert open_source(tmp_path, long_side=504).size == (504, 252)
    assert open_source(tmp_path, long_side=2000).size == (1000, 500)
    assert open_source(tmp_path, long_side=None).size == (1000, 500)
    assert open_source(tmp_path, long_side=100).load(0).shape == (50, 100, 3)
    with pytest.raises(UsageError, match="long_side"):
        open_source(tmp_path, long_side=8)


def test_exif_rotated_photos_in_a_folder(tmp_path):
    exif = Image.Exif()
    exif[0x0112] = 8
    _save(tmp_path / "p0.jpg", 60, 40, exif=exif.tobytes())
    _save(tmp_path / "p1.jpg", 60, 40, seed=2, exif=exif.tobytes())
    fs = open_source(tmp_path)
    assert fs.size == (40, 60)
    assert fs.load(0).shape == (60, 40, 3)


def test_input_folder_is_untouched(tree_digest, tmp_path):
    for i in range(3):
        _save(tmp_path / f"{i}.png", seed=i)
    before = tree_digest(tmp_path)
    fs = open_source(tmp_path, long_side=32)
    for i in range(len(fs)):
        fs.load(i)
        fs.content_hash(i)
    assert tree_digest(tmp_path) == before
