"""Points for posed scenes without any: the camera conversion, triangulation, the bench wiring."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from conmax3d.bench.harness.posed_points import (
    TriangulationOptions,
    attach_points,
    model_points_file,
    triangulation_key,
)
from conmax3d.bench.harness.scenes import build_bench_scene
from conmax3d.sources import make_synthetic_scene, open_source
from conmax3d.sources.nerfstudio import GL_TO_CV
from conmax3d.sources.points3d import read_points3d_bin
from conmax3d.sources.synthetic import scene_objects

#: fox measured 26.89 dB with these settings (trainer seed 0; 11.57 dB from random points,
#: docs/benchmarks.md "Posed scenes without points"); the floor leaves about 5 dB for the
#: trainer seed and the matching's thread-dependent points.
PSNR_FLOOR_FOX = 22.0


def _project(X: np.ndarray, c2w: np.ndarray, K: np.ndarray) -> np.ndarray:
    w2c = np.linalg.inv(c2w)
    pc = X @ w2c[:3, :3].T + w2c[:3, 3]
    uv = pc @ K.T
    return uv[:, :2] / uv[:, 2:]


def _rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def test_nerfstudio_cameras_project_points_exactly(tmp_path: Path) -> None:
    """OpenCV cameras written the nerfstudio way (OpenGL axes, intrinsics at the json's
    size) come back unchanged, scaled to the working size, and project as they should."""
    rng = np.random.default_rng(3)
    w, h = 80, 40  # images at the json's size / 2: intrinsics are scaled by 0.5
    frames, c2w_cv = [], []
    X = rng.uniform(-1, 1, (50, 3))
    for i in range(3):
        c2w = np.eye(4)
        c2w[:3, :3] = _rotation(rng)
        c2w[:3, 3] = -c2w[:3, 2] * 6.0  # 6 units behind the origin along its own axis
        c2w_cv.append(c2w)
        Image.fromarray(np.zeros((h, w, 3), np.uint8)).save(tmp_path / f"f{i}.png")
        frames.append({"file_path": f"f{i}.png", "transform_matrix": (c2w @ GL_TO_CV).tolist()})
    fl, cx, cy = 120.0, 83.0, 37.5
    doc = {"fl_x": fl, "fl_y": fl + 2, "cx": cx, "cy": cy, "w": 2 * w, "h": 2 * h, "frames": frames}
    (tmp_path / "transforms.json").write_text(json.dumps(doc))
    fs = open_source(tmp_path, long_side=None)
    assert fs.size == (w, h)
    K = np.array([[fl / 2, 0, cx / 2], [0, (fl + 2) / 2, cy / 2], [0, 0, 1]])
    for i in range(3):
        np.testing.assert_allclose(fs.cameras.c2w[i], c2w_cv[i], atol=1e-12)
        np.testing.assert_allclose(fs.cameras.K[i], K, atol=1e-12)
        # A point on camera i's optical axis lands on the principal point.
        on_axis = c2w_cv[i][:3, 3] + 2.5 * c2w_cv[i][:3, 2]
        np.testing.assert_allclose(
            _project(on_axis[None], fs.cameras.c2w[i], fs.cameras.K[i])[0],
            [cx / 2, cy / 2],
            atol=1e-9,
        )
        # OpenCV y is down: a point above the axis (world +y_gl of the camera) is at v < cy.
        up = on_axis - 0.3 * c2w_cv[i][:3, 1]
        assert _project(up[None], fs.cameras.c2w[i], fs.cameras.K[i])[0, 1] < cy / 2
    # The same projections at the working size as at the json's size, halved.
    uv = _project(X, fs.cameras.c2w[0], fs.cameras.K[0])
    K_full = np.array([[fl, 0, cx], [0, fl + 2, cy], [0, 0, 1]])
    np.testing.assert_allclose(uv, _project(X, c2w_cv[0], K_full) / 2, atol=1e-9)


def _write_as_nerfstudio(scene: Path, out: Path, images: str = "images_2") -> Path:
    """``scene``'s COLMAP model (``sparse/0``) as ``out/transforms.json``; images linked."""
    import pycolmap

    rec = pycolmap.Reconstruction(str(scene / "sparse" / "0"))
    (out / images).mkdir(parents=True, exist_ok=True)
    frames = []
    for im in sorted(rec.images.values(), key=lambda im: im.name):
        cam = rec.cameras[im.camera_id]
        w2c = np.eye(4)
        w2c[:3] = im.cam_from_world().matrix()
        f, cx, cy = cam.params[:3]  # SIMPLE_RADIAL / SIMPLE_PINHOLE: f, cx, cy first
        link = out / images / im.name
        if not link.exists():
            link.symlink_to((scene / images / im.name).resolve())
        frames.append(
            {
                "file_path": f"{images}/{im.name}",
                "transform_matrix": (np.linalg.inv(w2c) @ GL_TO_CV).tolist(),
                **{"fl_x": f, "fl_y": f, "cx": cx, "cy": cy, "w": cam.width, "h": cam.height},
            }
        )
    (out / "transforms.json").write_text(json.dumps({"frames": frames}, indent=1))
    return out


def test_beer_as_nerfstudio_projects_the_colmap_points(shared_data: Path, tmp_path: Path) -> None:
    """beer's COLMAP model written as a transforms.json: the cameras our reader returns are
    the COLMAP reader's, and put COLMAP's points where its 2D observations are (within the
    dropped radial term: about 0.4 px median at 360x640)."""
    import pycolmap

    root = shared_data / "handheld_yhuoyuh" / "beer"
    _write_as_nerfstudio(root, tmp_path)
    rec = pycolmap.Reconstruction(str(root / "sparse" / "0"))
    ns = open_source(tmp_path, long_side=None)
    co = open_source(root, long_side=None)
    assert ns.kind == "nerfstudio" and ns.names == co.names and ns.size == (360, 640)
    np.testing.assert_allclose(ns.cameras.c2w, co.cameras.c2w, atol=1e-9)
    np.testing.assert_allclose(ns.cameras.K, co.cameras.K, atol=1e-9)
    by_name = {im.name: im for im in rec.images.values()}
    errors = []
    for i, name in enumerate(ns.names):
        obs = [p for p in by_name[name].points2D if p.has_point3D()]
        X = np.array([rec.points3D[p.point3D_id].xyz for p in obs])
        uv_obs = np.array([p.xy for p in obs]) * ns.size[0] / rec.cameras[1].width
        errors.append(
            np.linalg.norm(_project(X, ns.cameras.c2w[i], ns.cameras.K[i]) - uv_obs, axis=1)
        )
    e = np.concatenate(errors)
    assert len(e) > 30_000
    assert np.median(e) < 0.6 and np.percentile(e, 90) < 1.5


def _surface_distance(p: np.ndarray, seed: int) -> np.ndarray:
    """Distance of each point to the nearest surface of the synthetic scene."""
    d = np.abs(p[:, 2])  # the ground plane z = 0
    for obj in scene_objects(seed):
        c = np.asarray(obj.center)
        if obj.kind == "sphere":
            d = np.minimum(d, np.abs(np.linalg.norm(p - c, axis=1) - obj.radius))
        else:
            ca, sa = np.cos(-obj.yaw), np.sin(-obj.yaw)
            rz = np.array([[ca, -sa, 0.0], [sa, ca, 0.0], [0.0, 0.0, 1.0]])
            q = np.abs((p - c) @ rz.T) - np.asarray(obj.half)
            outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
            inside = np.minimum(q.max(1), 0.0)
            d = np.minimum(d, np.abs(outside + inside))
    return d


def test_synthetic_scene_is_triangulated_on_its_surfaces(tmp_path: Path) -> None:
    """Triangulating the synthetic scene with its exact cameras puts the points on the
    analytic surfaces; the cameras stay as given; the workspace is reused."""
    import pycolmap

    scene = make_synthetic_scene(tmp_path / "syn", n_frames=12, seed=0)
    frames = open_source(scene, long_side=160)
    assert model_points_file(frames) is None
    opts = TriangulationOptions()
    posed, info = attach_points(scene, frames, opts, tmp_path / "cache")
    assert not info["cached"] and info["matcher"] == "exhaustive"
    assert info["n_points"] >= 50 and info["mean_reprojection_error"] < 1.0
    points = model_points_file(posed)
    assert points is not None and posed.meta["points_source"] == "triangulated"
    assert points.parent.parent.name == triangulation_key(frames, opts)
    rec = pycolmap.Reconstruction(str(points.parent))
    xyz = np.array([p.xyz for p in rec.points3D.values()])
    np.testing.assert_array_equal(np.sort(read_points3d_bin(points)[0], 0), np.sort(xyz, 0))
    # Points seen by 3 or more views (2-view ones include wrong matches between checker
    # cells of the ground); 1 px at 4.5 m is 3 cm (f = 154 px). Measured: median 2.7 cm,
    # 75th percentile 5.1 cm.
    multi = np.array([p.track.length() >= 3 for p in rec.points3D.values()])
    dist = _surface_distance(xyz[multi], seed=0)
    assert multi.sum() >= 30
    assert np.median(dist) < 0.05 and np.percentile(dist, 75) < 0.1
    for im in rec.images.values():
        i = int(im.name.split("_")[1].split(".")[0])
        w2c = np.eye(4)
        w2c[:3] = im.cam_from_world().matrix()
        np.testing.assert_allclose(np.linalg.inv(w2c), frames.cameras.c2w[i], atol=1e-6)
    again, info2 = attach_points(scene, frames, opts, tmp_path / "cache")
    assert info2["cached"] and info2["n_points"] == info["n_points"]
    assert attach_points(scene, again, opts, tmp_path / "cache")[1] == {
        "skipped": "the scene has points"
    }
    bs = build_bench_scene(posed, [0, 2, 4, 6, 8, 10], [1, 5], long_side=80)
    assert bs.info["points"] == "triangulated" and bs.info["points_file"] == str(points)
    assert bs.recon.points is not None and len(bs.recon.points) == info["n_points"]
    near, far = bs.recon.near_far
    assert 2.0 < near < 4.5 < far < 20.0  # the cameras are about 5 m from the objects
    assert build_bench_scene(posed, [0, 2], [1], points="random").info["points"] == "random"


def test_bench_triangulates_a_posed_scene_without_points(tmp_path: Path) -> None:
    from conmax3d.bench.harness.run import run_bench
    from tests.bench.harness.test_harness_run import MeanImageBackend, toy_config

    (folder,) = run_bench(
        toy_config(tmp_path, points="auto"), tmp_path / "r", backend=MeanImageBackend()
    )
    info = json.loads((folder / "config.json").read_text())["scene_info"]
    assert info["points"] == "triangulated" and info["triangulation"]["n_points"] > 50
    assert Path(info["triangulation"]["workspace"]).parent == tmp_path / "cache" / "triangulation"
    assert not info["triangulation"]["cached"]
    # points = "random" never triangulates.
    cfg = toy_config(tmp_path, points="random")
    (folder,) = run_bench(cfg, tmp_path / "r2", backend=MeanImageBackend())
    info = json.loads((folder / "config.json").read_text())["scene_info"]
    assert info["points"] == "random" and "triangulation" not in info


@pytest.mark.slow  # triangulation of 67 frames (about 30 s) and a short training
def test_fox_reconstructs_from_triangulated_points(shared_data: Path, tmp_path: Path) -> None:
    """instant-ngp fox (nerfstudio, no points) through the bench's scene path: uniform 20
    picks, holdout every 8th, 500 iterations at long side 126.

    The points come from cheaper options than the bench's default (sequential matching of
    features at 320 px instead of every pair at 640 px). On the 2-core machine under load,
    the test took 670 s with the default; these triangulate in 30 s (3,490 points, 0.40 px
    reprojection error) and the training still reaches 26.1 dB (measured once).
    """
    from conmax3d.bench.harness.config import holdout_split
    from conmax3d.bench.metrics.image import evaluate
    from conmax3d.bench.splat.backends import SplatCPU
    from conmax3d.bench.splat.base import TrainContext
    from conmax3d.pipeline.select import select

    scene = shared_data / "instant_ngp" / "fox"
    opts = TriangulationOptions(max_side=320, exhaustive_max=2)
    frames, info = attach_points(scene, open_source(scene), opts, tmp_path)
    assert info["n_points"] > 3000 and info["mean_reprojection_error"] < 1.0
    pool, test = holdout_split(frames.names, 8, 0)
    picks = select(frames, 20, method="uniform", pool=pool).indices
    bs = build_bench_scene(frames, picks, test, long_side=126)
    assert bs.info["points"] == "triangulated"
    rec = SplatCPU(iterations=500).fit_render(bs.recon, TrainContext(seed=0))
    psnr = evaluate(np.asarray(rec.renders), bs.test_images, lpips_nets=())["mean"]["psnr"]
    assert psnr > PSNR_FLOOR_FOX
