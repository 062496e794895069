"""Training from a folder on disk: the picks written as a COLMAP project and read back."""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from conmax3d.bench.harness.scenes import build_bench_scene
from conmax3d.bench.harness.train_folder import (
    build_from_folder,
    read_train_folder,
    scene_points,
    write_train_folder,
)
from conmax3d.errors import InputError
from conmax3d.sources import open_source
from conmax3d.sources.base import Cameras, FrameSet
from conmax3d.sources.imageio import probe_size


def _scene(rel: str) -> Path:
    env = os.environ.get("CONMAX3D_DATA")
    base = Path(env) if env else Path(__file__).resolve().parents[3].parent / "shared" / "data"
    if not (base / rel).exists():
        pytest.skip(f"real data not found: {base / rel}")
    return base / rel


@pytest.fixture(scope="module")
def fern() -> FrameSet:
    return open_source(_scene("nerf_llff_data/fern"), long_side=504)


def _same_scene(a, b) -> None:  # type: ignore[no-untyped-def]
    np.testing.assert_array_equal(a.recon.train_images, b.recon.train_images)
    np.testing.assert_allclose(a.recon.train_c2w, b.recon.train_c2w, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.recon.train_K, b.recon.train_K, rtol=1e-14)
    np.testing.assert_array_equal(a.recon.points, b.recon.points)
    np.testing.assert_array_equal(a.recon.colors, b.recon.colors)
    np.testing.assert_array_equal(a.recon.near_far, b.recon.near_far)
    np.testing.assert_array_equal(a.recon.test_c2w, b.recon.test_c2w)
    np.testing.assert_array_equal(a.test_images, b.test_images)


def test_llff_picks_train_as_from_memory(fern: FrameSet, tmp_path: Path) -> None:
    # Picks out of name order: the folder's sorted order must not reorder the trainer's.
    train, test = [9, 3, 14, 1], [0, 8]
    mem = build_bench_scene(fern, train, test, long_side=126)
    disk = build_from_folder(
        fern, train, test, tmp_path, long_side=126, points="auto", max_points=None
    )
    _same_scene(mem, disk)
    assert disk.info["points"] == mem.info["points"] == "colmap"
    assert disk.info["points_file"] == mem.info["points_file"]
    err = disk.info["train_from"]["round_trip_error"]
    assert err["c2w"] < 1e-12 and err["K"] < 1e-9
    assert list(tmp_path.iterdir()) == []  # the folder is temporary


def test_folder_is_what_a_colmap_loader_reads(fern: FrameSet, tmp_path: Path) -> None:
    import pycolmap

    pts = scene_points(fern)
    assert pts is not None
    write_train_folder(fern, [5, 2], tmp_path / "d", pts)
    assert sorted(p.name for p in (tmp_path / "d" / "images").iterdir()) == [
        "image002.png",
        "image005.png",
    ]
    rec = pycolmap.Reconstruction(str(tmp_path / "d" / "sparse" / "0"))
    assert rec.num_reg_images() == 2 and rec.num_points3D() == len(pts[0])
    cams = {im.name: rec.cameras[im.camera_id] for im in rec.images.values()}
    w, h = cams["image005.png"].width, cams["image005.png"].height
    # The copied file's own size (LLFF reads the images_N folder nearest the working size).
    assert (w, h) == probe_size(fern.records[5].path)
    fx = fern.cameras.K[5, 0, 0] * w / fern.width
    np.testing.assert_allclose(cams["image005.png"].params[0], fx)


def test_random_points_write_none(fern: FrameSet, tmp_path: Path) -> None:
    s = build_from_folder(
        fern, [1, 2], [0], tmp_path, long_side=64, points="random", max_points=None
    )
    assert s.recon.points is None and s.info["points"] == "random"


def test_synthetic_scene_without_points(tmp_path: Path) -> None:
    from conmax3d.sources import make_synthetic_scene

    frames = open_source(make_synthetic_scene(tmp_path / "syn", n_frames=6, size=(48, 36)))
    mem = build_bench_scene(frames, [4, 1, 2], [0, 3], long_side=32)
    disk = build_from_folder(
        frames, [4, 1, 2], [0, 3], tmp_path, long_side=32, points="auto", max_points=None
    )
    np.testing.assert_array_equal(mem.recon.train_images, disk.recon.train_images)
    np.testing.assert_allclose(mem.recon.train_c2w, disk.recon.train_c2w, atol=1e-12)
    assert disk.recon.points is None and mem.recon.near_far is not None
    np.testing.assert_allclose(disk.recon.near_far, mem.recon.near_far)


def test_a_moved_camera_or_a_lost_pick_is_an_error(fern: FrameSet, tmp_path: Path) -> None:
    write_train_folder(fern, [1, 2, 3], tmp_path / "d")
    c2w = fern.cameras.c2w.copy()
    c2w[2, :3, 3] += 1e-3
    moved = replace(fern, cameras=Cameras(c2w, fern.cameras.K, fern.cameras.near_far))
    with pytest.raises(InputError, match="cameras differ"):
        read_train_folder(tmp_path / "d", moved, [1, 2, 3])
    K = fern.cameras.K.copy()
    K[3, 0, 0] *= 1.01
    wider = replace(fern, cameras=Cameras(fern.cameras.c2w, K, fern.cameras.near_far))
    with pytest.raises(InputError, match="intrinsics"):
        read_train_folder(tmp_path / "d", wider, [1, 2, 3])
    (tmp_path / "d" / "images" / "image002.png").unlink()
    with pytest.raises(InputError, match="lost picks"):
        read_train_folder(tmp_path / "d", fern, [1, 2, 3])


def test_unposed_frames_and_name_clashes_are_refused(fern: FrameSet, tmp_path: Path) -> None:
    with pytest.raises(InputError, match="no cameras"):
        write_train_folder(replace(fern, cameras=None), [1], tmp_path / "a")
    records = list(fern.records)
    records[2] = replace(records[2], name=records[1].name)
    clash = replace(fern, records=records)
    with pytest.raises(InputError, match="share a file name"):
        write_train_folder(clash, [1, 2], tmp_path / "b")
