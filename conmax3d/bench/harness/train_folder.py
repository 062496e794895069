"""Train from a folder on disk, read back through the COLMAP loader a user would point at it.

The benchmark does not hand the trainer the picks from memory: :func:`write_train_folder`
writes them as a COLMAP project (``images/`` holding the picked files as they are,
``sparse/0`` with one PINHOLE camera and one posed image per pick and the scene's initial
points), and :func:`read_train_folder` opens that folder again with
:func:`conmax3d.sources.open_source` — the COLMAP reader whose conventions the real
nerfstudio parser is checked against (tests/outputs/test_real_parsers.py) — and checks
that every pick comes back with its camera. So a writer or loader that loses, reorders or
moves a camera shows in the benchmark's own numbers instead of only in a user's training.

The model is written from the scene's cameras, not restricted from a COLMAP model: a
stressed pool (a pause's noisy copies, blurred frames) has frames that no model holds, and
SfM scenes, LLFF and nerfstudio scenes all carry their cameras as arrays. Its points have
no tracks: they initialise the Gaussians, nothing else reads them.
"""

from __future__ import annotations

import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from conmax3d.errors import InputError
from conmax3d.sources.base import FrameSet
from conmax3d.sources.imageio import probe_size

if TYPE_CHECKING:
    from conmax3d.bench.harness.scenes import BenchScene

#: Largest camera difference the round trip may leave (pose entries, pixels of K). COLMAP
#: stores a unit quaternion, so a pose whose rotation is not exactly one (a transforms.json
#: printed to a few digits) comes back as the nearest rotation: 2.6e-6 on instant-ngp fox,
#: 1e-15 on LLFF. A reordered or misplaced camera is off by far more.
ROUND_TRIP_TOL = 1e-4


def write_train_folder(
    frames: FrameSet,
    indices: Sequence[int],
    folder: Path,
    points: tuple[np.ndarray, np.ndarray] | None = None,
) -> None:
    """Write the frames ``indices`` of a posed frame set as a COLMAP project in ``folder``.

    Args:
        frames: Frames with cameras (``frames.cameras``, intrinsics at ``frames.size``).
        indices: The frames to write (any order; names must be distinct).
        folder: A new or empty folder.
        points: ``(xyz (P, 3), rgb uint8 (P, 3))`` initial points, or None for none.

    Raises:
        InputError: The frames have no cameras or two picks share a name.
    """
    import pycolmap

    if frames.cameras is None:
        raise InputError(f"{frames.root}: the frames have no cameras to write")
    names = [frames.records[i].name for i in indices]
    if len(set(names)) != len(names):
        raise InputError(f"{frames.root}: two selected frames share a file name")
    images = folder / "images"
    images.mkdir(parents=True)
    rec = pycolmap.Reconstruction()
    for j, i in enumerate(indices):
        src = frames.records[i].path
        shutil.copy2(src, images / names[j])
        w, h = probe_size(src)
        K = np.asarray(frames.cameras.K[i], dtype=np.float64)
        sx, sy = w / frames.width, h / frames.height
        cam = pycolmap.Camera(
            model="PINHOLE",
            width=w,
            height=h,
            params=[K[0, 0] * sx, K[1, 1] * sy, K[0, 2] * sx, K[1, 2] * sy],
            camera_id=j + 1,
        )
        rec.add_camera_with_trivial_rig(cam)
        w2c = np.linalg.inv(np.asarray(frames.cameras.c2w[i], dtype=np.float64))
        image = pycolmap.Image(name=names[j], camera_id=j + 1, image_id=j + 1)
        rec.add_image_with_trivial_frame(image, pycolmap.Rigid3d(w2c[:3, :]))
    if points is not None:
        xyz, rgb = points
        for p, c in zip(np.asarray(xyz, np.float64), np.asarray(rgb, np.uint8), strict=True):
            rec.add_point3D(p, pycolmap.Track(), c)
    model = folder / "sparse" / "0"
    model.mkdir(parents=True)
    rec.write(str(model))


def read_train_folder(
    folder: Path, frames: FrameSet, indices: Sequence[int]
) -> tuple[FrameSet, list[int]]:
    """Open a folder :func:`write_train_folder` wrote, and check it against what was written.

    Args:
        folder: The training folder.
        frames: The frame set the picks came from.
        indices: The picks, in the order the trainer takes them.

    Returns:
        ``(opened, order)``: the folder as the COLMAP source opens it (native size, files in
        sorted order, as every loader reads them) and, for each pick, its position there.

    Raises:
        InputError: A pick is missing from the folder or comes back with another camera.
    """
    from conmax3d.sources import open_source

    opened = open_source(folder, long_side=None)
    by_name = {n: j for j, n in enumerate(opened.names)}
    missing = [frames.records[i].name for i in indices if frames.records[i].name not in by_name]
    if missing or opened.cameras is None:
        raise InputError(
            f"{folder}: the training folder lost picks ({', '.join(missing[:5]) or 'cameras'})"
        )
    order = [by_name[frames.records[i].name] for i in indices]
    assert frames.cameras is not None
    c2w_err = float(np.abs(opened.cameras.c2w[order] - frames.cameras.c2w[list(indices)]).max())
    K_back = np.array(opened.cameras.K[order], dtype=np.float64)
    K_back[:, 0, :] *= frames.width / opened.width
    K_back[:, 1, :] *= frames.height / opened.height
    K_err = float(np.abs(K_back - frames.cameras.K[list(indices)]).max())
    if max(c2w_err, K_err) > ROUND_TRIP_TOL:
        raise InputError(
            f"{folder}: the training folder's cameras differ from the scene's "
            f"(pose {c2w_err:.3g}, intrinsics {K_err:.3g} px): the writer or the loader is wrong"
        )
    opened.meta["round_trip_error"] = {"c2w": c2w_err, "K": K_err}
    return opened, order


def scene_points(
    frames: FrameSet, path: Path | None = None
) -> tuple[np.ndarray, np.ndarray] | None:
    """The initial points a posed frame set has (COLMAP or triangulated), or None.

    Args:
        frames: The posed frame set.
        path: Its points file when the caller has looked it up already.
    """
    from conmax3d.bench.harness.posed_points import model_points_file
    from conmax3d.sources.points3d import read_points3d_bin

    if path is None:
        path = model_points_file(frames)
    if path is None:
        return None
    xyz, rgb, _ = read_points3d_bin(path)
    return xyz, rgb


def build_from_folder(
    frames: FrameSet,
    train: Sequence[int],
    test: Sequence[int],
    work_dir: Path,
    *,
    long_side: int | None,
    points: str,
    max_points: int | None,
) -> BenchScene:
    """:func:`~conmax3d.bench.harness.scenes.build_bench_scene` with the training half read
    from a folder written into ``work_dir`` (a temporary folder, removed afterwards).

    ``info["train_from"]`` records the folder's layout and the cameras' round-trip error.
    """
    import tempfile

    from conmax3d.bench.harness.posed_points import model_points_file
    from conmax3d.bench.harness.scenes import build_bench_scene

    points_file = None if points == "random" else model_points_file(frames)
    pts = None if points_file is None else scene_points(frames, points_file)
    with tempfile.TemporaryDirectory(prefix=".train-", dir=work_dir) as tmp:
        folder = Path(tmp) / "data"
        write_train_folder(frames, train, folder, pts)
        opened, order = read_train_folder(folder, frames, train)
        scene = build_bench_scene(
            frames,
            train,
            test,
            long_side=long_side,
            points=points,
            max_points=max_points,
            train_source=(opened, order),
        )
    if pts is not None and "points_file" in scene.info:
        scene.info["points_file"] = str(points_file)  # not the removed copy
    scene.info["train_from"] = {
        "layout": "colmap (images/, sparse/0)",
        "round_trip_error": opened.meta["round_trip_error"],
    }
    return scene
