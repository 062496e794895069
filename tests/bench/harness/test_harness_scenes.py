"""Building a ReconScene from a posed FrameSet: resizing, intrinsics, COLMAP points."""

from __future__ import annotations

import os
import struct
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from conmax3d.bench.harness.scenes import (
    build_bench_scene,
    points_in_view,
    points_seen_by_any,
    read_points3d_bin,
)
from conmax3d.errors import InputError
from conmax3d.sources.base import Cameras, FrameSet


def _data_dir() -> Path:
    env = os.environ.get("CONMAX3D_DATA")
    return Path(env) if env else Path(__file__).resolve().parents[3].parent / "shared" / "data"


def _scene(rel: str) -> Path:
    path = _data_dir() / rel
    if not path.is_dir():
        pytest.skip(f"real data not found: {path}")
    return path


def _write_points(path: Path, pts: np.ndarray, rgb: np.ndarray, tracks: list[int]) -> None:
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", len(pts)))
        for i, (p, c, t) in enumerate(zip(pts, rgb, tracks, strict=True)):
            f.write(struct.pack("<Q3d3BdQ", i + 1, *p, *c, 0.5, t))
            for j in range(t):
                f.write(struct.pack("<ii", j, 7 * j))


def test_points3d_reader_exact(tmp_path: Path) -> None:
    pts = np.array([[0.0, 1.0, 2.0], [-3.5, 4.25, 1e3], [7.0, 8.0, 9.0]])
    rgb = np.array([[255, 0, 7], [1, 2, 3], [9, 9, 9]], np.uint8)
    _write_points(tmp_path / "points3D.bin", pts, rgb, [2, 0, 5])
    xyz, col, err = read_points3d_bin(tmp_path / "points3D.bin")
    np.testing.assert_array_equal(xyz, pts)
    np.testing.assert_array_equal(col, rgb)
    np.testing.assert_array_equal(err, [0.5, 0.5, 0.5])
    # A truncated file is an input error, not a crash.
    data = (tmp_path / "points3D.bin").read_bytes()
    (tmp_path / "bad.bin").write_bytes(data[:-3])
    with pytest.raises(InputError, match=r"truncated|trailing"):
        read_points3d_bin(tmp_path / "bad.bin")


def test_points3d_reader_matches_pycolmap() -> None:
    pycolmap = pytest.importorskip("pycolmap")
    sparse = _scene("handheld_yhuoyuh/beer") / "sparse" / "0"
    xyz, rgb, _ = read_points3d_bin(sparse / "points3D.bin")
    rec = pycolmap.Reconstruction(str(sparse))
    ref = np.array([p.xyz for p in rec.points3D.values()])
    ref_rgb = np.array([p.color for p in rec.points3D.values()])
    assert len(ref) == len(xyz) == 4414
    # Some points share coordinates: sort by position and colour together.
    order = np.lexsort(np.c_[xyz, rgb].T)
    ref_order = np.lexsort(np.c_[ref, ref_rgb].T)
    np.testing.assert_array_equal(xyz[order], ref[ref_order])
    np.testing.assert_array_equal(rgb[order], ref_rgb[ref_order])


def test_points_in_view_exact() -> None:
    K = np.array([[[10.0, 0, 5], [0, 10.0, 5], [0, 0, 1]]])
    c2w = np.eye(4)[None]
    pts = np.array([[0, 0, 1.0], [0, 0, -1.0], [10, 0, 1.0], [0.2, 0.2, 2.0]])
    assert points_in_view(pts, c2w, K, (10, 10))[0] == pytest.approx(0.5)


def _look_at_origin(angle: float) -> np.ndarray:
    """OpenCV camera-to-world on a unit-radius ring, looking at the origin."""
    c = np.array([np.cos(angle), np.sin(angle), 0.0])
    z = -c
    x = np.cross([0.0, 0.0, 1.0], z)
    y = np.cross(z, x)
    m = np.eye(4)
    m[:3, :3] = np.c_[x, y, z]
    m[:3, 3] = c
    return m


def test_walk_around_points_are_seen_by_some_camera() -> None:
    # Six inward-looking cameras on a unit ring inside a ring of background points (the
    # room around a walk-around's object): each camera sees only the far side, about a
    # third, yet every point is seen by some camera; shifted far overhead, by none.
    angles = np.linspace(0, 2 * np.pi, 6, endpoint=False)
    c2w = np.stack([_look_at_origin(a) for a in angles])
    K = np.repeat(np.array([[[5.0, 0, 5], [0, 5.0, 5], [0, 0, 1]]]), 6, axis=0)
    t = np.linspace(0, 2 * np.pi, 72, endpoint=False)
    ring = np.c_[np.cos(t), np.sin(t), np.zeros_like(t)] * 5.0
    per_camera = points_in_view(ring, c2w, K, (10, 10))
    assert np.all(per_camera < 0.5)
    assert points_seen_by_any(ring, c2w, K, (10, 10)) == pytest.approx(1.0)
    assert points_seen_by_any(ring + np.array([0.0, 0.0, 1e4]), c2w, K, (10, 10)) == 0.0
    assert points_seen_by_any(np.zeros((0, 3)), c2w, K, (10, 10)) == 0.0


@pytest.fixture(scope="module")
def fern() -> FrameSet:
    from conmax3d.sources import open_source

    return open_source(_scene("nerf_llff_data/fern"), long_side=504)


def test_fern_scene(fern: FrameSet) -> None:
    train, test = [1, 3, 5, 9], [0, 8]
    s = build_bench_scene(fern, train, test, long_side=126)
    r = s.recon
    assert r.train_images.shape == (4, 94, 126, 3) and r.train_images.dtype == np.uint8
    assert s.test_images.shape == (2, 94, 126, 3)
    assert r.size == (126, 94)
    np.testing.assert_allclose(r.train_K[0, 0], fern.cameras.K[1, 0] * 126 / 504)
    np.testing.assert_allclose(r.train_K[0, 1], fern.cameras.K[1, 1] * 94 / 378)
    np.testing.assert_array_equal(r.test_c2w, fern.cameras.c2w[test])
    assert s.test_names == ["image000.png", "image008.png"]
    # LLFF poses and the COLMAP points share a world frame: nearly all points are seen.
    assert s.info["points"] == "colmap" and s.info["points_in_view"] > 0.9
    assert r.points.shape == (10091, 3) and r.colors.shape == (10091, 3)
    assert 0.0 <= r.colors.min() and r.colors.max() <= 1.0
    nf = fern.cameras.near_far
    np.testing.assert_allclose(r.near_far, [nf[:, 0].min(), nf[:, 1].max()])
    # Resizing matches a direct decode at the training size.
    direct = fern.loader(fern.records[1].path, (126, 94))
    np.testing.assert_array_equal(r.train_images[0], direct)


def test_points_modes_and_subset(fern: FrameSet) -> None:
    s = build_bench_scene(fern, [1, 2], [0], long_side=64, points="random")
    assert s.recon.points is None and s.info["points"] == "random"
    s = build_bench_scene(fern, [1, 2], [0], long_side=64, max_points=500, seed=3)
    assert s.recon.points.shape == (500, 3)
    s2 = build_bench_scene(fern, [1, 2], [0], long_side=64, max_points=500, seed=3)
    np.testing.assert_array_equal(s.recon.points, s2.recon.points)


def test_points_in_another_frame_are_rejected(fern: FrameSet) -> None:
    # Poses recentred away from the COLMAP frame: the points no longer project.
    c2w = fern.cameras.c2w.copy()
    c2w[:, :3, 3] += 1e4
    moved = replace(fern, cameras=Cameras(c2w, fern.cameras.K, fern.cameras.near_far))
    s = build_bench_scene(moved, [1, 2, 3], [0], long_side=64)
    assert s.info["points"] == "random" and s.recon.points is None
    assert s.info["points_in_view"] < 0.5
    with pytest.raises(InputError, match="COLMAP points"):
        build_bench_scene(moved, [1, 2, 3], [0], long_side=64, points="colmap")


def test_no_cameras_and_bad_indices(fern: FrameSet) -> None:
    with pytest.raises(InputError, match="no camera"):
        build_bench_scene(replace(fern, cameras=None), [1], [0])
    with pytest.raises(ValueError, match="outside"):
        build_bench_scene(fern, [1, 99], [0])
    with pytest.raises(ValueError, match="no training"):
        build_bench_scene(fern, [], [0])


def test_synthetic_scene_gets_heuristic_bounds(tmp_path: Path) -> None:
    from conmax3d.sources import make_synthetic_scene, open_source

    frames = open_source(make_synthetic_scene(tmp_path / "syn", n_frames=6, size=(48, 36)))
    s = build_bench_scene(frames, [1, 2, 4], [0, 3], long_side=32)
    assert s.recon.points is None and s.recon.train_images.shape == (3, 24, 32, 3)
    near, far = s.recon.near_far
    dist = np.linalg.norm(frames.cameras.centers, axis=1).mean()
    # The arc's cameras look at the objects near the origin.
    assert near < 0.5 * dist < dist < far
