"""An LLFF scene (``poses_bounds.npy`` + ``images*/``) as a frame set with cameras.

``poses_bounds.npy`` is ``(N, 17)``: per image a ``3x5`` matrix ``[R | t | hwf]`` (camera to
world, rotation columns in LLFF's ``[down, right, back]`` order; ``hwf`` = height, width and
focal length of the full-resolution originals), then near and far bounds. Rows follow the
lexicographic order of the image file names, so the frames here are in plain sorted name
order (which is also natural order for the usual zero-padded names).

The image folder is ``images_N`` / ``images_WxH`` / ``images`` as chosen by
:func:`conmax3d.sources.scene.choose_image_dir` (or forced with ``downscale=N``). Cameras are
converted to OpenCV axes; the focal length is scaled from ``hwf`` to the working size and
the principal point is the image centre.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from conmax3d.errors import InputError
from conmax3d.progress import ProgressCallback
from conmax3d.registry import SOURCES
from conmax3d.sources.base import Cameras, Exporter, FrameRecord, FrameSet
from conmax3d.sources.colmap_model import export_sparse
from conmax3d.sources.imageio import read_rgb
from conmax3d.sources.images import check_long_side, scan_images
from conmax3d.sources.scene import (
    check_aspect,
    choose_image_dir,
    has_colmap_images,
    scene_working_size,
    sparse_dir,
)

log = logging.getLogger(__name__)


def llff_to_opencv(poses: np.ndarray) -> np.ndarray:
    """``(N, 3, >=4)`` LLFF ``[down, right, back | t]`` poses -> ``(N, 4, 4)`` OpenCV c2w."""
    poses = np.asarray(poses, dtype=np.float64)
    n = poses.shape[0]
    c2w = np.tile(np.eye(4), (n, 1, 1))
    c2w[:, :3, 0] = poses[:, :, 1]  # x right
    c2w[:, :3, 1] = poses[:, :, 0]  # y down
    c2w[:, :3, 2] = -poses[:, :, 2]  # z forward = -back
    c2w[:, :3, 3] = poses[:, :, 3]
    return c2w


def opencv_to_llff(c2w: np.ndarray, hwf: np.ndarray, near_far: np.ndarray) -> np.ndarray:
    """``(N, 17)`` poses_bounds rows from OpenCV c2w ``(N, 4, 4)``, ``hwf (N, 3)`` and
    ``near_far (N, 2)``: the inverse of :func:`llff_to_opencv` plus ``hwf`` and bounds."""
    c2w = np.asarray(c2w, dtype=np.float64)
    poses = np.zeros((c2w.shape[0], 3, 5))
    poses[:, :, 0] = c2w[:, :3, 1]  # down = y
    poses[:, :, 1] = c2w[:, :3, 0]  # right = x
    poses[:, :, 2] = -c2w[:, :3, 2]  # back = -z
    poses[:, :, 3] = c2w[:, :3, 3]
    poses[:, :, 4] = hwf
    return np.concatenate([poses.reshape(-1, 15), np.asarray(near_far, dtype=np.float64)], 1)


def read_poses_bounds(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(c2w (N,4,4) OpenCV, hwf (N,3), near_far (N,2))`` from a ``poses_bounds.npy``.

    Raises:
        InputError: The file is unreadable, not ``(N, 17)``, or has a non-positive
            height, width or focal length.
    """
    try:
        arr = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise InputError(f"{path} cannot be read: {exc}") from None
    if arr.ndim != 2 or arr.shape[1] != 17 or arr.shape[0] == 0:
        raise InputError(f"{path} has shape {arr.shape}, expected (N, 17)")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{path} contains non-finite values")
    poses = arr[:, :15].reshape(-1, 3, 5)
    bad = np.flatnonzero(np.any(poses[:, :, 4] <= 0, axis=1))
    if bad.size:
        raise InputError(
            f"{path}: row {int(bad[0])} has height, width or focal length <= 0 "
            f"({', '.join(f'{v:g}' for v in poses[bad[0], :, 4])}): fix or regenerate the file"
        )
    return llff_to_opencv(poses), poses[:, :, 4].copy(), arr[:, 15:17].astype(np.float64)


@SOURCES.register("llff")
def open_llff(
    path: str | Path,
    *,
    long_side: int | None = 504,
    downscale: int | None = None,
    progress: ProgressCallback | None = None,
) -> FrameSet:
    """Open an LLFF scene folder.

    Args:
        path: Folder holding ``poses_bounds.npy`` and ``images*/``.
        long_side: Working resolution: long side in pixels (never upscaled); None: native.
        downscale: Read ``images_<downscale>/`` (1: ``images/``) instead of choosing.
        progress: Progress callback for the decoding check (stage ``"scan"``).

    Raises:
        InputError: Missing or malformed ``poses_bounds.npy``, no images, or a count that
            does not match its rows.
    """
    long_side = check_long_side(long_side)
    root = Path(path)
    pb = root / "poses_bounds.npy"
    if not pb.is_file():
        raise InputError(f"{root} is not an LLFF scene (no poses_bounds.npy)")
    c2w, hwf, near_far = read_poses_bounds(pb)
    idir = choose_image_dir(root, long_side=long_side, downscale=downscale)
    # Rows follow the lexicographic order of names (LLFF sorts them), not natural order.
    files = sorted(idir.files, key=lambda p: p.name)
    if len(files) != len(c2w):
        raise InputError(
            f"{root}: {idir.path.name}/ has {len(files)} images but poses_bounds.npy has "
            f"{len(c2w)} rows"
        )
    kept, sizes, skipped = scan_images(files, progress=progress)
    if not kept:
        raise InputError(f"{root}: none of the {len(files)} images in {idir.path.name}/ decode")
    native = idir.size
    if any(s != native for s in sizes):
        log.warning(
            "%s: images in %s/ have different sizes; using %dx%d",
            root,
            idir.path.name,
            native[0],
            native[1],
        )
    size = scene_working_size(native, long_side)
    h_full, w_full = float(hwf[0, 0]), float(hwf[0, 1])
    check_aspect(root, native, (w_full, h_full))

    idx = np.asarray(kept)
    f = hwf[idx, 2]
    K = np.zeros((len(idx), 3, 3))
    K[:, 0, 0] = f * size[0] / hwf[idx, 1]
    K[:, 1, 1] = f * size[1] / hwf[idx, 0]
    K[:, 0, 2] = size[0] / 2.0
    K[:, 1, 2] = size[1] / 2.0
    K[:, 2, 2] = 1.0
    cams = Cameras(c2w=c2w[idx], K=K, near_far=near_far[idx])
    records = [FrameRecord(name=files[i].name, path=files[i], source_path=files[i]) for i in kept]
    meta = {
        "poses_bounds": pb,
        # Row order of poses_bounds.npy, which stays valid when frames are skipped or subset.
        "poses_bounds_names": [f.name for f in files],
        "images_dir": idir.path,
        "downscale": idir.factor if idir.factor is not None else w_full / native[0],
        "skipped": skipped,
        "native_size": native,
    }
    return FrameSet(
        kind="llff",
        root=root,
        records=records,
        size=size,
        loader=read_rgb,
        cameras=cams,
        colmap_dir=sparse_dir(root),
        exporters=llff_exporters(sparse_dir(root)),
        meta=meta,
    )


def llff_exporters(sparse: Path | None) -> dict[str, Exporter]:
    """LLFF's own export, plus COLMAP's when the scene's ``sparse/0`` has poses."""
    out: dict[str, Exporter] = {"llff": export_poses_bounds}
    if has_colmap_images(sparse):
        out["colmap"] = export_sparse
    return out


def export_poses_bounds(frames: FrameSet, indices: Sequence[int], folder: Path) -> None:
    """Write poses_bounds.npy for the selected frames (:func:`write_poses_bounds`): their
    rows of the input's file.

    Raises:
        InputError: A selected frame has no row in the input's poses_bounds.npy.
    """
    meta = frames.meta
    pb = np.load(meta["poses_bounds"])
    # Rows follow the sorted original names; map by name so that skipped or thinned
    # frames keep the right rows.
    row_of = {n: r for r, n in enumerate(meta.get("poses_bounds_names", []))}

    def rows_for(order: list[int]) -> np.ndarray:
        rows = [row_of.get(frames.records[i].source_path.name) for i in order]
        missing = [frames.records[i].name for i, r in zip(order, rows, strict=True) if r is None]
        if missing or any(r is not None and r >= pb.shape[0] for r in rows):
            raise InputError(
                f"{meta['poses_bounds']} has no row for "
                f"{', '.join(missing[:3]) or 'some frames'}: it changed during the run? Run again"
            )
        return np.asarray(pb[rows])

    write_poses_bounds(frames, indices, folder, rows_for)


def write_poses_bounds(
    frames: FrameSet,
    indices: Sequence[int],
    folder: Path,
    rows_for: Callable[[list[int]], np.ndarray],
) -> None:
    """Write ``folder/poses_bounds.npy`` for the picks, its rows in sorted-name order.

    Every LLFF loader (this one included) pairs row ``r`` with the ``r``-th image of the
    sorted folder listing, so the rows follow the sorted names of the exported images,
    not the pick order. ``hwf`` keeps the full-resolution values of the input, so the images
    are also offered under the input's folder name (``images_8`` -> ``images``) for loaders
    that are given the input's factor.

    Args:
        frames: The input frames (``meta["images_dir"]``: the folder they were read from).
        indices: The picks.
        folder: The output folder; its ``images/`` holds the picks.
        rows_for: ``(n, 17)`` LLFF rows of the frames it is given, in that order (the
            picks sorted by name).
    """
    order = sorted(indices, key=lambda i: frames.records[i].name)
    rows = np.asarray(rows_for(order), dtype=np.float64)
    assert rows.shape == (len(order), 17)
    np.save(folder / "poses_bounds.npy", rows)
    images_dir = Path(frames.meta.get("images_dir", "images")).name
    if images_dir != "images" and not (folder / images_dir).exists():
        (folder / images_dir).symlink_to("images", target_is_directory=True)
