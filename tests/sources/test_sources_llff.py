"""LLFF source on the real fern / horns / DTU scenes: counts, sizes, pose conversion."""

from __future__ import annotations

import numpy as np
import pytest

from conmax3d.errors import InputError
from conmax3d.sources import open_source
from conmax3d.sources.llff import llff_to_opencv, open_llff
from conmax3d.sources.points3d import read_points3d_bin


def _depths_and_pixels(frames, pts):
    """Depth (z in camera) and pixel coordinates of world points in every camera."""
    w2c = np.linalg.inv(frames.cameras.c2w)
    cam = np.einsum("nij,mj->nmi", w2c[:, :3, :3], pts) + w2c[:, None, :3, 3]
    uv = np.einsum("nij,nmj->nmi", frames.cameras.K, cam)
    return cam[..., 2], uv[..., :2] / uv[..., 2:3]


def test_axis_conversion_exact():
    down, right, back = np.array([0.0, 0, -1]), np.array([1.0, 0, 0]), np.array([0.0, -1, 0])
    pose = np.stack([down, right, back, [1.0, 2, 3], [10, 20, 30]], axis=1)[None]
    c2w = llff_to_opencv(pose)[0]
    assert np.allclose(c2w[:3, 0], right) and np.allclose(c2w[:3, 1], down)
    assert np.allclose(c2w[:3, 2], -back) and np.allclose(c2w[:3, 3], [1, 2, 3])
    assert np.isclose(np.linalg.det(c2w[:3, :3]), 1.0)


def test_fern(tree_digest, shared_data):
    scene = shared_data / "nerf_llff_data" / "fern"
    before = tree_digest(scene)
    fs = open_source(scene)
    assert fs.kind == "llff" and len(fs) == 20 and fs.size == (504, 378)
    assert fs.names[0] == "image000.png" and fs.names[-1] == "image019.png"
    assert fs.meta["poses_bounds"] == scene / "poses_bounds.npy" and fs.meta["downscale"] == 8
    assert fs.colmap_dir == scene / "sparse" / "0"
    assert fs.meta["poses_bounds_names"] == fs.names
    cams = fs.cameras
    assert cams.c2w.shape == (20, 4, 4) and cams.near_far.shape == (20, 2)
    assert np.all(cams.near_far[:, 0] < cams.near_far[:, 1])
    # hwf focal is for 4032 wide; 504 wide is an eighth of it; principal point centred.
    f_full = np.load(scene / "poses_bounds.npy")[0, 14]
    assert cams.K[0, 0, 0] == pytest.approx(f_full / 8) == pytest.approx(cams.K[0, 1, 1])
    assert cams.K[0, 0, 2] == 252 and cams.K[0, 1, 2] == 189
    assert np.allclose(np.linalg.det(cams.c2w[:, :3, :3]), 1.0)

    # Forward-facing capture: optical axes nearly parallel, centres roughly on a plane.
    fwd = cams.c2w[:, :3, 2]
    assert np.all(fwd @ fwd.mean(0) / np.linalg.norm(fwd.mean(0)) > 0.9)
    c = cams.centers - cams.centers.mean(0)
    sv = np.linalg.svd(c, compute_uv=False)
    assert sv[2] < 0.35 * sv[1]

    # The sparse points are in front of every camera and mostly project inside the images.
    pts, _, _ = read_points3d_bin(scene / "sparse" / "0" / "points3D.bin")
    depth, uv = _depths_and_pixels(fs, pts)
    med_depth, _ = _depths_and_pixels(fs, np.median(pts, axis=0)[None])
    assert np.all(med_depth > 0)
    assert np.mean(depth > 0) > 0.95
    inside = (uv[..., 0] >= 0) & (uv[..., 0] < 504) & (uv[..., 1] >= 0) & (uv[..., 1] < 378)
    assert np.mean(inside & (depth > 0)) > 0.6
    # Points lie between near and far (LLFF computes the bounds from them).
    assert np.median(depth) > cams.near_far[:, 0].min()
    assert tree_digest(scene) == before


def test_horns_and_dtu(shared_data):
    horns = open_source(shared_data / "nerf_llff_data" / "horns")
    assert horns.kind == "llff" and len(horns) == 62 and horns.size == (504, 378)
    assert horns.names == sorted(horns.names)
    dtu = open_source(shared_data / "dtu" / "scan24")
    assert dtu.kind == "llff" and len(dtu) == 49 and dtu.size == (504, 378)
    assert dtu.meta["images_dir"].name == "images_504x378"
    # 1600x1200 calibration scaled by 504 / 1600.
    f_full = np.load(shared_data / "dtu" / "scan24" / "poses_bounds.npy")[0, 14]
    assert dtu.cameras.K[0, 0, 0] == pytest.approx(f_full * 504 / 1600)


def test_llff_matches_colmap_on_beer(shared_data):
    beer = shared_data / "handheld_yhuoyuh" / "beer"
    llff = open_llff(beer)
    colmap = open_source(beer)
    assert colmap.kind == "colmap"
    assert llff.names == colmap.names
    assert np.allclose(llff.cameras.c2w, colmap.cameras.c2w, atol=1e-6)
    # LLFF keeps one focal length (its first camera's); COLMAP has one per image here.
    assert np.allclose(llff.cameras.K[0], colmap.cameras.K[0])
    assert np.allclose(llff.cameras.K[:, :2, 2], colmap.cameras.K[:, :2, 2])
    assert np.allclose(llff.cameras.K, colmap.cameras.K, rtol=0.1, atol=1e-9)
    # Both bound the depths of the points each image sees (LLFF's 0.1 / 99.9 percentiles,
    # each point once): beer's poses_bounds.npy is LLFF's imgs2poses of its sparse/0.
    assert np.allclose(llff.cameras.near_far, colmap.cameras.near_far, rtol=0, atol=1e-9)


def test_downscale_and_bad_scenes(shared_data, tmp_path):
    fern = shared_data / "nerf_llff_data" / "fern"
    assert open_source(fern, downscale=8).size == (504, 378)
    assert open_source(fern, long_side=100).size == (100, 75)
    with pytest.raises(InputError, match="no images_4"):
        open_source(fern, downscale=4)
    # Fewer images than pose rows.
    bad = tmp_path / "bad"
    (bad / "images_8").mkdir(parents=True)
    (bad / "poses_bounds.npy").symlink_to(fern / "poses_bounds.npy")
    for name in ("image000.png", "image001.png"):
        (bad / "images_8" / name).symlink_to(fern / "images_8" / name)
    with pytest.raises(InputError, match=r"has 2 images but poses_bounds\.npy has 20 rows"):
        open_source(bad)
    np.save(tmp_path / "pb.npy", np.zeros((2, 15)))
    (bad / "poses_bounds.npy").unlink()
    (bad / "poses_bounds.npy").symlink_to(tmp_path / "pb.npy")
    with pytest.raises(InputError, match=r"expected \(N, 17\)"):
        open_source(bad)


def test_unreadable_image_drops_its_pose_row(shared_data, tmp_path):
    fern = shared_data / "nerf_llff_data" / "fern"
    scene = tmp_path / "fern"
    (scene / "images_8").mkdir(parents=True)
    (scene / "poses_bounds.npy").symlink_to(fern / "poses_bounds.npy")
    for src in sorted((fern / "images_8").iterdir()):
        (scene / "images_8" / src.name).symlink_to(src)
    (scene / "images_8" / "image005.png").unlink()
    (scene / "images_8" / "image005.png").write_bytes(b"\x89PNG\r\n\x1a\nbroken")
    full = open_source(fern)
    fs = open_source(scene)
    assert len(fs) == 19 and "image005.png" not in fs.names
    assert fs.meta["skipped"] == ["image005.png"]
    keep = [i for i in range(20) if i != 5]
    assert np.allclose(fs.cameras.c2w, full.cameras.c2w[keep])
    assert fs.meta["poses_bounds_names"][5] == "image005.png"
    assert fs.colmap_dir is None
