"""Decoding rules of conmax3d.sources.imageio: orientation, colour modes, bit depth, size."""

from __future__ import annotations

import logging
import os
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from conmax3d.sources.imageio import (
    IMAGE_EXTENSIONS,
    crop_box,
    natural_key,
    probe_size,
    read_rgb,
    remember_verified,
    verify_image,
)
from conmax3d.sources.images import open_image_folder


def test_natural_key_orders_numbers_as_numbers_case_insensitively():
    names = ["IMG_10.jpg", "img_2.jpg", "IMG_1.jpg", "b.png", "A.png", "IMG_002b.jpg"]
    assert sorted(names, key=natural_key) == [
        "A.png",
        "b.png",
        "IMG_1.jpg",
        "img_2.jpg",
        "IMG_002b.jpg",
        "IMG_10.jpg",
    ]


def test_extensions():
    assert {".jpg", ".jpeg", ".png", ".tif", ".tiff", ".webp"} == set(IMAGE_EXTENSIONS)


def _exif_jpeg(path: Path, arr: np.ndarray, orientation: int) -> Path:
    exif = Image.Exif()
    exif[0x0112] = orientation
    Image.fromarray(arr).save(path, quality=95, exif=exif.tobytes())
    return path


def test_exif_orientation_is_applied(tmp_path):
    # Stored landscape 64x32: red left half, blue right half.
    arr = np.zeros((32, 64, 3), np.uint8)
    arr[:, :32] = (255, 0, 0)
    arr[:, 32:] = (0, 0, 255)
    p = _exif_jpeg(tmp_path / "rot.jpg", arr, orientation=6)  # display = rotate 90 cw
    assert probe_size(p) == (32, 64)
    assert verify_image(p) == (32, 64)
    img = read_rgb(p)
    assert img.shape == (64, 32, 3)
    # Rotating clockwise puts the stored left (red) half on top.
    top, bottom = img[:24].reshape(-1, 3).mean(0), img[40:].reshape(-1, 3).mean(0)
    assert top[0] > 200 > top[2]
    assert bottom[2] > 200 > bottom[0]
    small = read_rgb(p, (16, 32))
    assert small.shape == (32, 16, 3)
    assert small[:8].reshape(-1, 3).mean(0)[0] > 200


def test_grayscale_palette_and_alpha_modes(tmp_path):
    gray = np.tile(np.arange(0, 256, 4, dtype=np.uint8), (8, 1))
    Image.fromarray(gray, "L").save(tmp_path / "g.png")
    out = read_rgb(tmp_path / "g.png")
    assert out.shape == (8, 64, 3) and out.dtype == np.uint8
    assert np.array_equal(out[..., 0], gray) and np.array_equal(out[..., 2], gray)

    rgba = np.zeros((4, 4, 4), np.uint8)
    rgba[..., :3] = (200, 100, 50)
    rgba[:, :2, 3] = 255
    rgba[:, 2:, 3] = 0  # transparent half: composited over black
    Image.fromarray(rgba, "RGBA").save(tmp_path / "a.png")
    out = read_rgb(tmp_path / "a.png")
    assert out[:, :2].reshape(-1, 3).tolist() == [[200, 100, 50]] * 8
    assert out[:, 2:].max() == 0

    la = np.stack([np.full((4, 4), 180, np.uint8), np.full((4, 4), 128, np.uint8)], -1)
    Image.fromarray(la, "LA").save(tmp_path / "la.png")
    assert np.all(np.abs(read_rgb(tmp_path / "la.png").astype(int) - 90) <= 1)

    pal = Image.fromarray(np.array([[0, 1], [1, 0]], np.uint8), "P")
    pal.putpalette([10, 20, 30, 240, 230, 220] + [0] * 762)
    pal.save(tmp_path / "p.png")
    out = read_rgb(tmp_path / "p.png")
    assert out[0, 0].tolist() == [10, 20, 30] and out[0, 1].tolist() == [240, 230, 220]
    pal.info["transparency"] = 0
    pal.save(tmp_path / "pt.png", transparency=0)
    out = read_rgb(tmp_path / "pt.png")
    assert out[0, 0].tolist() == [0, 0, 0] and out[0, 1].tolist() == [240, 230, 220]


def _png16_rgb(arr: np.ndarray) -> bytes:
    """A 16-bit RGB PNG (Pillow cannot write one)."""
    h, w, _ = arr.shape
    raw = b"".join(b"\x00" + arr[y].astype(">u2").tobytes() for y in range(h))

    def chunk(tag: bytes, data: bytes) -> bytes:
        crc = zlib.crc32(tag + data) & 0xFFFFFFFF
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", crc)

    ihdr = struct.pack(">IIBBBBB", w, h, 16, 2, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", ihdr)
        + chunk(b"IDAT", zlib.compress(raw))
        + chunk(b"IEND", b"")
    )


def test_sixteen_bit_images_are_scaled_not_clipped(tmp_path):
    levels = np.array([[0, 257 * 64, 257 * 128, 65535]], np.uint16)
    Image.fromarray(levels).save(tmp_path / "g16.png")
    assert Image.open(tmp_path / "g16.png").mode.startswith("I")
    out = read_rgb(tmp_path / "g16.png")
    assert out[0, :, 0].tolist() == [0, 64, 128, 255]

    rgb16 = np.zeros((2, 3, 3), np.uint16)
    rgb16[0, 0] = (65535, 0, 32896)
    (tmp_path / "c16.png").write_bytes(_png16_rgb(rgb16))
    out = read_rgb(tmp_path / "c16.png")
    assert out.shape == (2, 3, 3)
    assert out[0, 0].tolist() == [255, 0, 128]

    f = np.array([[0.0, 0.5, 1.0]], np.float32)
    Image.fromarray(f, "F").save(tmp_path / "f.tif")
    assert read_rgb(tmp_path / "f.tif")[0, :, 1].tolist() == [0, 128, 255]


def test_resize_and_aspect_crop(tmp_path):
    arr = np.zeros((100, 200, 3), np.uint8)
    arr[:, :50] = (255, 0, 0)  # the outer quarters are cropped when asking for 1:1
    arr[:, 150:] = (255, 0, 0)
    arr[:, 50:150] = (0, 255, 0)
    Image.fromarray(arr).save(tmp_path / "wide.png")
    out = read_rgb(tmp_path / "wide.png", (40, 40))
    assert out.shape == (40, 40, 3)
    assert out[:, 2:-2, 1].min() > 240 and out[:, 2:-2, 0].max() < 15
    same = read_rgb(tmp_path / "wide.png", (100, 50))
    assert same.shape == (50, 100, 3)
    assert same[:, :20, 0].min() > 240
    assert crop_box(200, 100, 2.0) == (0, 0, 200, 100)
    assert crop_box(200, 100, 1.0) == (50, 0, 150, 100)
    assert crop_box(100, 200, 1.0) == (0, 50, 100, 150)
    assert crop_box(201, 100, 2.0) == (0, 0, 201, 100)  # rounding is not cropped


def test_jpeg_draft_decoding_matches_full_decoding(tmp_path):
    rng = np.random.default_rng(0)
    base = rng.integers(0, 255, (24, 32, 3), dtype=np.uint8)
    big = np.asarray(Image.fromarray(base).resize((640, 480), Image.Resampling.BICUBIC))
    Image.fromarray(big).save(tmp_path / "big.jpg", quality=95)
    fast = read_rgb(tmp_path / "big.jpg", (80, 60)).astype(float)
    full = np.asarray(
        Image.fromarray(read_rgb(tmp_path / "big.jpg")).resize((80, 60), Image.Resampling.LANCZOS)
    ).astype(float)
    assert np.abs(fast - full).mean() < 3.0


def test_truncated_and_garbage_files_raise(tmp_path):
    rng = np.random.default_rng(1)
    Image.fromarray(rng.integers(0, 255, (64, 64, 3), dtype=np.uint8)).save(tmp_path / "ok.jpg")
    data = (tmp_path / "ok.jpg").read_bytes()
    (tmp_path / "cut.jpg").write_bytes(data[: len(data) // 2])
    (tmp_path / "junk.png").write_bytes(b"not an image at all")
    assert verify_image(tmp_path / "ok.jpg") == (64, 64)
    with pytest.raises(OSError):
        verify_image(tmp_path / "cut.jpg")
    with pytest.raises(OSError):
        probe_size(tmp_path / "junk.png")


# --- remembering verified files ---------------------------------------------------------


def _count_decodes(monkeypatch) -> list[str]:
    """Record every real decode done by verify_image."""
    from conmax3d.sources import imageio

    seen: list[str] = []
    real = imageio._verify

    def counting(path):
        seen.append(Path(path).name)
        return real(path)

    monkeypatch.setattr(imageio, "_verify", counting)
    return seen


def _png(path: Path, seed: int, w: int = 40, h: int = 30) -> Path:
    rng = np.random.default_rng(seed)
    Image.fromarray(rng.integers(0, 255, (h, w, 3), dtype=np.uint8)).save(path)
    return path


def test_a_warm_open_decodes_nothing(monkeypatch, tmp_path):
    folder = tmp_path / "imgs"
    folder.mkdir()
    for i in range(4):
        _png(folder / f"f{i}.png", i)
    seen = _count_decodes(monkeypatch)
    with remember_verified(tmp_path / "cache"):
        cold = open_image_folder(folder)
    assert sorted(seen) == ["f0.png", "f1.png", "f2.png", "f3.png"]
    seen.clear()
    with remember_verified(tmp_path / "cache"):
        warm = open_image_folder(folder)
    assert seen == []
    assert warm.names == cold.names and warm.size == cold.size
    # Without the memo (--no-cache) every file is decoded, as before.
    open_image_folder(folder)
    assert len(seen) == 4


def test_a_file_changed_after_verification_is_verified_again(monkeypatch, tmp_path, caplog):
    folder = tmp_path / "imgs"
    folder.mkdir()
    for i in range(3):
        _png(folder / f"f{i}.png", i)
    cache = tmp_path / "cache"
    with remember_verified(cache):
        open_image_folder(folder)
    # Same size, same mtime, corrupt content: a new inode (written elsewhere, renamed over).
    good = (folder / "f1.png").read_bytes()
    st = os.stat(folder / "f1.png")
    bad = tmp_path / "bad.png"
    bad.write_bytes(good[: len(good) // 2] + b"\0" * (len(good) - len(good) // 2))
    os.utime(bad, ns=(st.st_atime_ns, st.st_mtime_ns))
    os.replace(bad, folder / "f1.png")
    # Rewritten in place with another size: a new size and mtime.
    _png(folder / "f2.png", 7, w=30, h=40)
    seen = _count_decodes(monkeypatch)
    with caplog.at_level(logging.WARNING), remember_verified(cache):
        fs = open_image_folder(folder)
    assert sorted(seen) == ["f1.png", "f2.png"]
    assert fs.meta["skipped"] == ["f1.png"]
    assert any("f1.png" in r.message for r in caplog.records if r.levelno == logging.WARNING)
    # A corrupt file is never remembered: the next open decodes it again and warns again.
    seen.clear()
    caplog.clear()
    with caplog.at_level(logging.WARNING), remember_verified(cache):
        fs = open_image_folder(folder)
    assert seen == ["f1.png"] and fs.meta["skipped"] == ["f1.png"]
    assert any("f1.png" in r.message for r in caplog.records if r.levelno == logging.WARNING)


def test_other_rules_or_a_damaged_memo_verify_again(monkeypatch, tmp_path):
    from conmax3d.sources import imageio

    folder = tmp_path / "imgs"
    folder.mkdir()
    for i in range(2):
        _png(folder / f"f{i}.png", i)
    cache = tmp_path / "cache"
    with imageio.remember_verified(cache):
        open_image_folder(folder)
    seen = _count_decodes(monkeypatch)
    monkeypatch.setattr(imageio, "VERIFY_RULES", imageio.VERIFY_RULES + 1)
    with imageio.remember_verified(cache):
        open_image_folder(folder)
    assert len(seen) == 2
    for f in (cache / "verified").glob("*.json"):
        f.write_text("{not json")
    seen.clear()
    with imageio.remember_verified(cache):
        open_image_folder(folder)
    assert len(seen) == 2
    assert not list((cache / "verified").glob("*.tmp"))


def test_select_remembers_verified_frames_in_its_cache(monkeypatch, tmp_path):
    import conmax3d

    folder = tmp_path / "imgs"
    folder.mkdir()
    for i in range(5):
        _png(folder / f"f{i}.png", i)
    cache = tmp_path / "cache"
    conmax3d.select(folder, 2, method="uniform", cache_dir=cache)
    seen = _count_decodes(monkeypatch)
    conmax3d.select(folder, 3, method="uniform", cache_dir=cache)
    assert seen == []
    conmax3d.select(folder, 3, method="uniform", cache_dir=cache, use_cache=False)
    assert len(seen) == 5
