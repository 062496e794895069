"""Build a :class:`ReconScene` (training frames + test cameras) from a posed FrameSet.

The frames are decoded at the training resolution (long side ``long_side``), the
intrinsics are scaled to it, and the initial points come from the COLMAP sparse model
next to the frames (``frames.colmap_dir/points3D.bin``), or from the points triangulated
with the scene's own cameras (``frames.meta["points3d"]``, see
:mod:`conmax3d.bench.harness.posed_points`), when they agree with the cameras: the points
are projected into the training cameras and used only when most land inside the image in
front of some camera (LLFF's poses are written from the same COLMAP model, so they share
its world frame; a source that recentred the poses would not). Otherwise the backend
initialises randomly inside the frustums between ``near_far``.

``points3D.bin`` is read with a small reader of COLMAP's documented binary format because
the LLFF scenes ship it without ``images.bin``, which ``pycolmap.Reconstruction`` needs.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from conmax3d.bench.harness.posed_points import model_points_file
from conmax3d.bench.splat.base import ReconScene
from conmax3d.errors import InputError, check_choice, check_float, check_int
from conmax3d.sources.base import FrameSet, working_size
from conmax3d.sources.points3d import read_points3d_bin

log = logging.getLogger(__name__)

#: Ways to initialise the points: "auto" (the scene's points, COLMAP or triangulated, if
#: they agree with the cameras, else random), "colmap" (required), "random" (always random).
POINT_MODES = ("auto", "colmap", "random")


@dataclass
class BenchScene:
    """A reconstruction scene plus what evaluation needs.

    Attributes:
        recon: The backend's input.
        test_images: ``uint8 (m, H, W, 3)`` ground truth at the training resolution.
        train_indices: Frame indices of the training frames (order of ``recon``).
        test_indices: Frame indices of the test views.
        test_names: Names of the test frames.
        info: How the scene was built (``size``, ``points`` source, ``points_in_view``).
    """

    recon: ReconScene
    test_images: np.ndarray
    train_indices: list[int]
    test_indices: list[int]
    test_names: list[str]
    info: dict[str, Any] = field(default_factory=dict)


def points_in_view(
    points: np.ndarray, c2w: np.ndarray, K: np.ndarray, size: tuple[int, int]
) -> np.ndarray:
    """Fraction of ``points`` that each camera sees (positive depth, inside the image).

    Args:
        points: ``(P, 3)`` world points.
        c2w: ``(n, 4, 4)`` OpenCV camera-to-world.
        K: ``(n, 3, 3)`` intrinsics at ``size``.
        size: ``(W, H)``.

    Returns:
        ``(n,)`` fractions in ``[0, 1]``.
    """
    return np.array([seen.sum() / max(len(points), 1) for seen in _seen(points, c2w, K, size)])


def points_seen_by_any(
    points: np.ndarray, c2w: np.ndarray, K: np.ndarray, size: tuple[int, int]
) -> float:
    """Fraction of ``points`` that at least one of the cameras sees.

    Args:
        points: ``(P, 3)`` world points.
        c2w: ``(n, 4, 4)`` OpenCV camera-to-world.
        K: ``(n, 3, 3)`` intrinsics at ``size``.
        size: ``(W, H)``.

    Returns:
        The fraction in ``[0, 1]`` (0 for no points).
    """
    union = np.zeros(len(points), dtype=bool)
    for seen in _seen(points, c2w, K, size):
        union |= seen
    return float(union.sum() / max(len(points), 1))


def _seen(
    points: np.ndarray, c2w: np.ndarray, K: np.ndarray, size: tuple[int, int]
) -> Iterator[np.ndarray]:
    """Per camera, the ``(P,)`` mask of the points it sees."""
    w, h = size
    for i in range(len(c2w)):
        w2c = np.linalg.inv(c2w[i])
        cam = points @ w2c[:3, :3].T + w2c[:3, 3]
        z = cam[:, 2]
        seen = np.zeros(len(points), dtype=bool)
        front = np.flatnonzero(z > 1e-9)
        uv = cam[front] @ K[i].T
        uv = uv[:, :2] / uv[:, 2:3]
        inside = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
        seen[front[inside]] = True
        yield seen


def _load_resized(frames: FrameSet, indices: Sequence[int], size: tuple[int, int]) -> np.ndarray:
    imgs = [frames.loader(frames.records[i].path, size) for i in indices]
    arr = np.stack(imgs) if imgs else np.zeros((0, size[1], size[0], 3), dtype=np.uint8)
    if arr.shape[1:] != (size[1], size[0], 3):
        raise InputError(f"frame loader returned {arr.shape[1:]}, expected {(size[1], size[0], 3)}")
    return arr.astype(np.uint8, copy=False)


def _scaled_K(K: np.ndarray, src: tuple[int, int], dst: tuple[int, int]) -> np.ndarray:
    out = np.array(K, dtype=np.float64, copy=True)
    sx, sy = dst[0] / src[0], dst[1] / src[1]
    out[..., 0, :] *= sx
    out[..., 1, :] *= sy
    return out


def build_bench_scene(
    frames: FrameSet,
    train: Sequence[int],
    test: Sequence[int],
    *,
    long_side: int | None = 126,
    points: str = "auto",
    min_in_view: float = 0.5,
    max_points: int | None = None,
    seed: int = 0,
    train_source: tuple[FrameSet, Sequence[int]] | None = None,
) -> BenchScene:
    """Assemble the training and test data of one benchmark run.

    Args:
        frames: A frame set with cameras (``frames.cameras``).
        train: Indices of the training frames (the selection).
        test: Indices of the test views.
        long_side: Training resolution's long side (None: the frames' working size).
        points: One of :data:`POINT_MODES`.
        min_in_view: "auto" uses the COLMAP points when at least this fraction of them is
            seen by some training camera (a walk-around's median camera sees only its side
            of the scene; points in another world frame are seen by none).
        max_points: Keep at most this many points (a seeded random subset); None: all.
        seed: Seed of that subset.
        train_source: ``(frames, positions)``: take the training frames, their cameras and
            the initial points from this frame set instead (the picks written to disk and
            read back, :mod:`conmax3d.bench.harness.train_folder`), ``positions`` giving
            each pick of ``train`` there; the size, the bounds and the test views stay
            ``frames``'.

    Returns:
        The scene; ``info["points"]`` says "colmap", "triangulated" or "random" and why.

    Raises:
        InputError: The frames have no cameras, or ``points="colmap"`` cannot be honoured.
    """
    check_choice("points", points, POINT_MODES)
    check_float("min_in_view", min_in_view, low=0.0, high=1.0)
    if long_side is not None:
        check_int("long_side", long_side, low=16)
    if max_points is not None:
        check_int("max_points", max_points, low=1)
    if frames.cameras is None:
        raise InputError(f"{frames.root}: the frames have no camera poses; cannot benchmark")
    n = len(frames)
    train_idx, test_idx = [int(i) for i in train], [int(i) for i in test]
    for i in (*train_idx, *test_idx):
        if not 0 <= i < n:
            raise ValueError(f"frame index {i} outside [0, {n})")
    if not train_idx:
        raise ValueError("no training frames")
    size = working_size(frames.width, frames.height, long_side)
    cams = frames.cameras
    K = _scaled_K(cams.K, frames.size, size)
    c2w = np.asarray(cams.c2w, dtype=np.float64)
    src, src_train = (frames, train_idx) if train_source is None else train_source
    src_train = [int(i) for i in src_train]
    if src.cameras is None or len(src_train) != len(train_idx):
        raise ValueError("train_source must give a camera for every training frame")
    train_c2w = np.asarray(src.cameras.c2w, dtype=np.float64)[src_train]
    train_K = (K if src is frames else _scaled_K(src.cameras.K, src.size, size))[src_train]
    info: dict[str, Any] = {"size": list(size), "points": "random"}

    pts = cols = None
    if points != "random":
        pts, cols, why = _colmap_points(src, train_c2w, train_K, size, min_in_view)
        info.update(why)
        if pts is None and points == "colmap":
            raise InputError(f"{frames.root}: cannot use COLMAP points: {why['points_reason']}")
        if pts is not None:
            info["points"] = str(frames.meta.get("points_source", "colmap"))
            if max_points is not None and len(pts) > max_points and cols is not None:
                keep = np.sort(
                    np.random.default_rng(seed).choice(len(pts), max_points, replace=False)
                )
                pts, cols = pts[keep], cols[keep]
            info["n_points"] = len(pts)

    near_far = None
    if cams.near_far is not None:
        nf = np.asarray(cams.near_far, dtype=np.float64)
        near_far = np.array([nf[:, 0].min(), nf[:, 1].max()])
    elif pts is not None:
        depths = np.concatenate([(pts - c[:3, 3]) @ c[:3, 2] for c in train_c2w])
        depths = depths[depths > 0]
        if depths.size:
            near_far = np.array([np.percentile(depths, 1), np.percentile(depths, 99)])
    if near_far is None:
        near_far = _near_far_from_axes(train_c2w)
        if near_far is not None:
            info["near_far_source"] = "optical axes (heuristic)"
    if near_far is not None:
        info["near_far"] = [float(v) for v in near_far]

    recon = ReconScene(
        train_images=_load_resized(src, src_train, size),
        train_c2w=train_c2w,
        train_K=train_K,
        test_c2w=c2w[test_idx],
        test_K=K[test_idx],
        points=pts,
        colors=cols,
        near_far=near_far,
    )
    return BenchScene(
        recon=recon,
        test_images=_load_resized(frames, test_idx, size),
        train_indices=train_idx,
        test_indices=test_idx,
        test_names=[frames.records[i].name for i in test_idx],
        info=info,
    )


def _near_far_from_axes(c2w: np.ndarray) -> np.ndarray | None:
    """Bounds around the point the optical axes converge to (inward-facing captures).

    The least-squares closest point to every axis is the looked-at centre; with distance
    ``d`` from the cameras to it, the bounds are ``[0.1 d, 3 d]``. None when the axes are
    (nearly) parallel, as in forward-facing captures, or the point lies behind the cameras.
    """
    if len(c2w) < 2:
        return None
    centers, dirs = c2w[:, :3, 3], c2w[:, :3, 2]
    A = np.zeros((3, 3))
    b = np.zeros(3)
    for c, d in zip(centers, dirs, strict=True):
        P = np.eye(3) - np.outer(d, d)
        A += P
        b += P @ c
    if np.linalg.cond(A) > 1e6:
        return None
    target = np.linalg.solve(A, b)
    depth = np.einsum("ij,ij->i", target - centers, dirs)
    if np.median(depth) <= 0:
        return None
    d = float(np.median(depth))
    return np.array([0.1 * d, 3.0 * d])


def _colmap_points(
    frames: FrameSet, c2w: np.ndarray, K: np.ndarray, size: tuple[int, int], min_in_view: float
) -> tuple[np.ndarray | None, np.ndarray | None, dict[str, Any]]:
    path = model_points_file(frames)
    if path is None:
        if frames.colmap_dir is None:
            return None, None, {"points_reason": "no COLMAP model"}
        return None, None, {"points_reason": f"no points3D.bin in {frames.colmap_dir}"}
    xyz, rgb, _ = read_points3d_bin(path)
    if len(xyz) == 0:
        return None, None, {"points_reason": "points3D.bin holds no points"}
    frac = points_seen_by_any(xyz, c2w, K, size)
    why: dict[str, Any] = {
        "points_in_view": frac,
        "points_in_median_view": float(np.median(points_in_view(xyz, c2w, K, size))),
        "points_file": str(path),
    }
    if frac < min_in_view:
        why["points_reason"] = (
            f"only {frac:.0%} of the COLMAP points project into any training camera "
            "(different world frame?)"
        )
        log.warning("%s: %s; using random initialisation", frames.root, why["points_reason"])
        return None, None, why
    return xyz, rgb.astype(np.float64) / 255.0, why
