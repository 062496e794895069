"""Initial points for a posed scene that ships none: triangulation with the known cameras.

A nerfstudio ``transforms.json`` (instant-ngp's fox, a Blender-style capture) has poses and
intrinsics but no points, and a Gaussian-splatting trainer started from random points
fits floaters in front of the training cameras (instant-ngp's fox: 10-11 dB for every
selector). This module gives such a scene the points an SfM step would: SIFT
features of every frame (pycolmap, CPU), matched exhaustively up to ``exhaustive_max``
frames and sequentially in name order beyond (as :func:`conmax3d.selectors.sfm.run_sfm`
matches), verified with the known intrinsics, and triangulated with the cameras held fixed
(``pycolmap.triangulate_points``: poses and intrinsics are not refined), so the points are
in the scene's own world frame. Like the COLMAP points of the shipped scenes, they are made
from every frame of the scene, test views included.

The workspace (``images/``, ``database.db``, ``model/`` with ``points3D.bin``,
``done.json``) is keyed by the frames' content hashes, their cameras and the options, and
reused when finished.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from conmax3d.cache import key_digest
from conmax3d.errors import InputError, check_int
from conmax3d.progress import ProgressCallback, no_progress

if TYPE_CHECKING:
    from conmax3d.sources.base import FrameSet

log = logging.getLogger(__name__)

#: Bumped when the workspace layout or the recipe changes, so old workspaces are not reused.
TRIANGULATION_VERSION = 1


@dataclass(frozen=True)
class TriangulationOptions:
    """How the points of a posed scene are made (part of the workspace key).

    Attributes:
        max_side: Long side, in pixels, of the images the features are taken from (frames
            are never upscaled).
        exhaustive_max: Match every pair up to this many frames, sequentially beyond.
        seq_overlap: Neighbours matched per frame by sequential matching.
        seed: Seed of COLMAP's RANSAC.
    """

    max_side: int = 640
    exhaustive_max: int = 100
    seq_overlap: int = 10
    seed: int = 0

    def __post_init__(self) -> None:
        check_int("triangulation max_side", self.max_side, low=16)
        check_int("exhaustive_max", self.exhaustive_max, low=2)
        check_int("seq_overlap", self.seq_overlap, low=1)


def triangulation_key(frames: FrameSet, opts: TriangulationOptions) -> str:
    """Digest of the frames' content hashes, their cameras (at the frames' size) and options.

    Raises:
        InputError: The frames have no cameras.
    """
    cams = _cameras(frames)
    hashes = [frames.content_hash(i) for i in range(len(frames))]
    # Rounded so that a pose read through another float path keys the same workspace.
    cameras = {
        "c2w": np.round(np.asarray(cams.c2w, dtype=np.float64), 9).tolist(),
        "K": np.round(np.asarray(cams.K, dtype=np.float64), 6).tolist(),
        "size": list(frames.size),
    }
    return key_digest(
        {"v": TRIANGULATION_VERSION, "frames": hashes, "cameras": cameras, "opts": asdict(opts)}
    )


def _cameras(frames: FrameSet) -> Any:
    if frames.cameras is None:
        raise InputError(f"{frames.root}: the frames have no cameras; nothing to triangulate")
    return frames.cameras


def triangulate_known_poses(
    frames: FrameSet,
    workspace: Path,
    opts: TriangulationOptions,
    progress: ProgressCallback = no_progress,
) -> dict[str, Any]:
    """Triangulate points of ``frames`` with their own cameras into ``workspace``.

    Args:
        frames: Posed frames (``frames.cameras``: OpenCV camera-to-world, intrinsics at
            ``frames.size``).
        workspace: Folder of the run (reused when ``done.json`` says it finished).
        opts: How to match and triangulate.
        progress: Progress callback (stages "triangulation ...").

    Returns:
        The contents of ``done.json``: ``n_points``, ``mean_reprojection_error`` (pixels
        at the feature images' size), ``mean_track_length``, ``image_size``, ``matcher``,
        ``seconds``; and ``cached`` (True when the workspace was reused). The points are in
        ``workspace / "model" / "points3D.bin"`` (absent when none could be made).
    """
    import pycolmap

    from conmax3d.selectors.sfm import (
        _image_names,
        _write_images,
        match_features,
        reuse_workspace,
    )
    from conmax3d.sources.colmap_model import quiet_colmap

    cams = _cameras(frames)
    cached = reuse_workspace(workspace, TRIANGULATION_VERSION)
    if cached is not None:
        return cached
    t0 = time.perf_counter()
    image_dir, db_path, model = workspace / "images", workspace / "database.db", workspace / "model"
    names = _image_names(len(frames))
    _write_images(frames, image_dir, opts.max_side, progress)
    from PIL import Image

    with Image.open(image_dir / names[0]) as first:
        img_size = first.size
    K = np.asarray(cams.K, dtype=np.float64).copy()
    K[:, 0, :] *= img_size[0] / frames.size[0]
    K[:, 1, :] *= img_size[1] / frames.size[1]
    n = len(frames)
    matcher = "exhaustive" if n <= opts.exhaustive_max else "sequential"
    with quiet_colmap():
        progress("triangulation features", 0, 1)
        reader = pycolmap.ImageReaderOptions()
        reader.camera_model = "PINHOLE"
        pycolmap.extract_features(
            db_path, image_dir, camera_mode=pycolmap.CameraMode.PER_IMAGE, reader_options=reader
        )
        progress("triangulation features", 1, 1)
        # The known intrinsics replace the reader's guess before matching, so that the
        # two-view verification is calibrated.
        db = pycolmap.Database.open(db_path)
        db_images = {im.name: im for im in db.read_all_images()}
        cameras: dict[int, Any] = {}
        for i, name in enumerate(names):
            im = db_images[name]
            fx, fy, cx, cy = K[i, 0, 0], K[i, 1, 1], K[i, 0, 2], K[i, 1, 2]
            cam = pycolmap.Camera(
                model="PINHOLE",
                width=img_size[0],
                height=img_size[1],
                params=[fx, fy, cx, cy],
                camera_id=im.camera_id,
            )
            cam.has_prior_focal_length = True
            db.update_camera(cam)
            cameras[im.camera_id] = cam
        db.close()
        progress("triangulation matching", 0, 1)
        match_features(db_path, matcher, opts.seed, opts.seq_overlap)
        progress("triangulation matching", 1, 1)
        rec = pycolmap.Reconstruction()
        for cam in cameras.values():
            rec.add_camera_with_trivial_rig(cam)
        c2w = np.asarray(cams.c2w, dtype=np.float64)
        for i, name in enumerate(names):
            im = db_images[name]
            w2c = np.linalg.inv(c2w[i])
            image = pycolmap.Image(name=name, camera_id=im.camera_id, image_id=im.image_id)
            rec.add_image_with_trivial_frame(image, pycolmap.Rigid3d(w2c[:3, :]))
        progress("triangulation points", 0, 1)
        options = pycolmap.IncrementalPipelineOptions()
        options.random_seed = opts.seed
        options.triangulation.random_seed = opts.seed
        model.mkdir(parents=True)
        rec = pycolmap.triangulate_points(rec, db_path, image_dir, model, options=options)
        progress("triangulation points", 1, 1)
    n_points = int(rec.num_points3D())
    info = {
        "v": TRIANGULATION_VERSION,
        "n_points": n_points,
        "mean_reprojection_error": float(rec.compute_mean_reprojection_error()),
        "mean_track_length": float(rec.compute_mean_track_length()) if n_points else 0.0,
        "image_size": list(img_size),
        "matcher": matcher,
        "seconds": time.perf_counter() - t0,
    }
    (workspace / "done.json").write_text(json.dumps(info))
    info["cached"] = False
    return info


def model_points_file(frames: FrameSet) -> Path | None:
    """The points file a posed frame set already has: its own triangulated points
    (``meta["points3d"]``), else ``points3D.bin`` of its COLMAP model, if it exists."""
    own = frames.meta.get("points3d")
    if own is not None:
        return Path(own) if Path(own).is_file() else None
    if frames.colmap_dir is not None and (Path(frames.colmap_dir) / "points3D.bin").is_file():
        return Path(frames.colmap_dir) / "points3D.bin"
    return None


def attach_points(
    path: Path,
    frames: FrameSet,
    opts: TriangulationOptions,
    cache_root: Path,
    *,
    source_params: dict[str, Any] | None = None,
    progress: ProgressCallback = no_progress,
) -> tuple[FrameSet, dict[str, Any]]:
    """``frames`` with triangulated points attached, when it has cameras and no points.

    The scene is opened again at ``opts.max_side`` (the features need more pixels than the
    selectors' working size), triangulated with its own cameras (cached under
    ``cache_root / "triangulation" / <key>``), and the points file is recorded in
    ``meta["points3d"]`` (``meta["points_source"] = "triangulated"``), where
    :func:`conmax3d.bench.harness.scenes.build_bench_scene` reads it.

    Args:
        path: The scene.
        frames: ``path`` opened at the benchmark's working resolution, with cameras.
        opts: How to triangulate.
        cache_root: Cache root.
        source_params: The benchmark's ``open_source`` extras.
        progress: Progress callback.

    Returns:
        ``(frames, info)``: ``info`` is :func:`triangulate_known_poses`'s record plus
        ``workspace``, or ``{"skipped": reason}`` when the frames already have points; when
        pycolmap fails or makes fewer than 4 points, the frames come back unchanged and
        ``info["error"]`` says why (training then starts from random points).
    """
    from dataclasses import replace

    from conmax3d.sources import open_source

    if model_points_file(frames) is not None:
        return frames, {"skipped": "the scene has points"}
    feat = open_source(path, long_side=opts.max_side, **(source_params or {}))
    if feat.names != frames.names or feat.cameras is None:
        raise InputError(f"{path}: reopened at long side {opts.max_side}, it gives other frames")
    workspace = cache_root / "triangulation" / triangulation_key(feat, opts)
    log.info("%s: no points; triangulating with the known cameras in %s", path, workspace)
    try:
        info = triangulate_known_poses(feat, workspace, opts, progress)
    except (RuntimeError, ValueError, KeyError) as exc:  # pycolmap's failures
        log.warning("%s: triangulation failed (%s); random initialisation", path, exc)
        return frames, {"error": f"triangulation failed: {exc}", "workspace": str(workspace)}
    info["workspace"] = str(workspace)
    points = workspace / "model" / "points3D.bin"
    if info["n_points"] < 4 or not points.is_file():
        info["error"] = f"triangulation made {info['n_points']} points"
        log.warning("%s: %s; random initialisation", path, info["error"])
        return frames, info
    meta = {**frames.meta, "points3d": points, "points_source": "triangulated"}
    return replace(frames, meta=meta), info
