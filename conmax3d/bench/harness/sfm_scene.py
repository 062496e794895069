"""Posed benchmark scenes from structure-from-motion: a video or a pose-free image folder.

A dense capture (a phone video, a walk-around photo set) comes without cameras. This
module runs the project's pycolmap SfM (:func:`conmax3d.selectors.sfm.run_sfm`: SIFT on
CPU, sequential matching in capture order beyond ``exhaustive_max`` frames, loop closure
when a vocabulary tree is given) once over every frame, at a long side of at most
:attr:`SfMSceneOptions.long_side`, in a workspace keyed by the frames' content hashes, so a
resumed benchmark reuses the model. The registered cameras (SIMPLE_RADIAL; the small
radial term is dropped: the trainer is pinhole) and the model's points are attached to the
registered frames only; unregistered frames leave the scene and are counted in the info.

The poses and points are for training and evaluation only: the selectors see the same
frames, and the pose-free ones never read ``frames.cameras``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from conmax3d.errors import InputError, check_float, check_int
from conmax3d.progress import ProgressCallback, no_progress
from conmax3d.sources.base import Cameras, FrameSet, file_sha256

if TYPE_CHECKING:
    from conmax3d.selectors.sfm import SfMOptions

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SfMSceneOptions:
    """How a pose-free scene is reconstructed for the benchmark.

    Attributes:
        long_side: Long side of the frames SfM sees (frames are never upscaled).
        min_registered: Fewest registered frames, as a fraction of all frames, for the
            scene to be usable.
        seq_overlap: Neighbours matched per frame by sequential matching.
        exhaustive_max: Match every pair up to this many frames.
        vocab_tree: COLMAP vocabulary tree for loop closure ("" : none).
        pins: Folder of pinned models (:mod:`conmax3d.bench.harness.sfm_pin`): a scene
            whose workspace key has a pin there trains on the pin's model, not on a new
            SfM build ("" : always build).
    """

    long_side: int = 640
    min_registered: float = 0.5
    seq_overlap: int = 10
    exhaustive_max: int = 100
    vocab_tree: str = ""
    pins: str = ""

    def __post_init__(self) -> None:
        check_int("sfm long_side", self.long_side, low=16)
        check_float("min_registered", self.min_registered, low=0.0, high=1.0)
        check_int("seq_overlap", self.seq_overlap, low=1)
        check_int("exhaustive_max", self.exhaustive_max, low=2)

    def sfm_options(self) -> SfMOptions:
        """The options of :func:`~conmax3d.selectors.sfm.run_sfm` (one shared camera)."""
        from conmax3d.selectors.sfm import SfMOptions

        return SfMOptions(
            max_side=self.long_side,
            single_camera=True,
            exhaustive_max=self.exhaustive_max,
            seq_overlap=self.seq_overlap,
            vocab_tree=self.vocab_tree,
        )


def sfm_cameras(
    model_dir: Path, n_frames: int, size: tuple[int, int]
) -> tuple[Cameras, np.ndarray]:
    """Cameras of the frames a :func:`run_sfm` model registered, scaled to ``size``.

    Args:
        model_dir: The workspace's ``model/`` folder (images ``frame_00000.png``...).
        n_frames: Number of frames the workspace was made from.
        size: Working size ``(W, H)`` the intrinsics are scaled to.

    Returns:
        ``(cameras, registered)``: cameras of the registered frames in frame order (OpenCV
        camera-to-world), and the ``(n_frames,)`` boolean mask of registered frames.
    """
    import pycolmap

    from conmax3d.selectors.sfm import _image_names
    from conmax3d.sources.colmap_model import image_c2w

    rec = pycolmap.Reconstruction(str(model_dir))
    index = {name: i for i, name in enumerate(_image_names(n_frames))}
    c2w = np.zeros((n_frames, 4, 4))
    K = np.zeros((n_frames, 3, 3))
    registered = np.zeros(n_frames, dtype=bool)
    for image in rec.images.values():
        i = index.get(image.name)
        if i is None or not image.has_pose:
            continue
        c2w[i] = image_c2w(image)
        cam = rec.cameras[image.camera_id]
        k = np.asarray(cam.calibration_matrix(), dtype=np.float64)
        k[0] *= size[0] / cam.width
        k[1] *= size[1] / cam.height
        K[i] = k
        registered[i] = True
    return Cameras(c2w[registered], K[registered]), registered


#: A turn of the viewing direction between consecutive frames of a capture above this
#: (degrees) is a break in the model (see :func:`view_breaks`).
BREAK_DEG = 30.0


def view_breaks(c2w: np.ndarray, deg: float = BREAK_DEG) -> list[int]:
    """Positions ``i`` where the viewing direction turns by more than ``deg`` to ``i + 1``.

    Consecutive frames of a video or a walk-around turn by a few degrees; a model made of
    pieces that are flipped against each other (the two-fold ambiguity of a dominant plane,
    e.g. a tiled floor) shows a turn of tens of degrees at the joint.
    """
    z = np.asarray(c2w)[:, :3, 2]
    turn = np.degrees(np.arccos(np.clip((z[:-1] * z[1:]).sum(1), -1.0, 1.0)))
    return [int(i) for i in np.flatnonzero(turn > deg)]


def attach_sfm(
    frames: FrameSet,
    sfm_frames: FrameSet,
    workspace: Path,
    opts: SfMSceneOptions,
    progress: ProgressCallback = no_progress,
) -> tuple[FrameSet, dict[str, Any]]:
    """The registered frames of ``frames`` with SfM cameras, and what SfM did.

    Args:
        frames: The scene at the benchmark's working resolution.
        sfm_frames: The same frames, in the same order, at the SfM resolution.
        workspace: The SfM workspace (reused when finished).
        opts: How to reconstruct.
        progress: Progress callback (stages "sfm ...").

    Returns:
        ``(posed, info)``: ``posed`` holds the registered frames only, with cameras and
        ``colmap_dir`` set to the model (its points initialise training); ``info`` has
        ``n_frames``, ``n_registered``, ``unregistered`` (frame names), ``view_breaks``
        (names of the registered frames after which the viewing direction jumps, see
        :func:`view_breaks`), ``seconds``, ``cached``, ``matcher``, ``model_sizes``.

    Raises:
        InputError: SfM registered fewer than ``opts.min_registered`` of the frames.
    """
    from conmax3d.selectors.sfm import has_complete_model, run_sfm

    if sfm_frames.names != frames.names:
        raise ValueError("sfm_frames must hold the same frames as frames, in the same order")
    run = run_sfm(sfm_frames, workspace, opts.sfm_options(), progress)
    n = len(frames)
    model = workspace / "model"
    if has_complete_model(model):
        cameras, registered = sfm_cameras(model, n, frames.size)
    else:
        cameras, registered = Cameras(np.zeros((0, 4, 4)), np.zeros((0, 3, 3))), np.zeros(n, bool)
    n_reg = int(registered.sum())
    reg_idx = np.flatnonzero(registered)
    breaks = [frames.names[reg_idx[b]] for b in view_breaks(cameras.c2w)]
    if breaks:
        log.warning(
            "%s: the SfM model's viewing direction jumps after %d frames (%s): the model may "
            "hold pieces flipped against each other",
            frames.root,
            len(breaks),
            ", ".join(breaks[:5]),
        )
    info: dict[str, Any] = {
        "n_frames": n,
        "n_registered": n_reg,
        "unregistered": [frames.names[i] for i in np.flatnonzero(~registered)],
        "view_breaks": breaks,
        **{
            k: run.get(k)
            for k in ("seconds", "cached", "matcher", "model_sizes", "n_models", "pinned")
        },
        "workspace": str(workspace),
    }
    if (model / "points3D.bin").is_file():
        # pycolmap does not build the same model twice: records say which build they used.
        info["model_fingerprint"] = file_sha256(model / "points3D.bin")[:16]
    if n_reg < opts.min_registered * n:
        raise InputError(
            f"{frames.root}: structure-from-motion registered {n_reg} of {n} frames "
            f"(fewer than {opts.min_registered:.0%}); the scene cannot be benchmarked"
        )
    posed = frames.subset(reg_idx.tolist())
    posed = replace(posed, cameras=cameras, colmap_dir=model)
    posed.meta["sfm"] = info
    return posed, info


def sfm_scene(
    path: Path,
    frames: FrameSet,
    opts: SfMSceneOptions,
    cache_root: Path,
    *,
    source_params: dict[str, Any] | None = None,
    progress: ProgressCallback = no_progress,
) -> tuple[FrameSet, dict[str, Any]]:
    """Open ``path`` again at the SfM resolution, reconstruct it (cached), attach cameras.

    Args:
        path: The scene (video or image folder).
        frames: ``path`` opened at the benchmark's working resolution.
        opts: How to reconstruct.
        cache_root: Cache root: extracted video frames and ``sfm/<key>/`` workspaces.
        source_params: The benchmark's ``open_source`` extras (``every``...).
        progress: Progress callback.
    """
    from conmax3d.selectors.sfm import sfm_workspace_key
    from conmax3d.sources import open_source

    sfm_frames = open_source(
        path,
        long_side=opts.long_side,
        cache_dir=cache_root,
        **(source_params or {}),
    )
    key = sfm_workspace_key(sfm_frames, opts.sfm_options())
    log.info("%s: SfM workspace %s", path, key)
    workspace = cache_root / "sfm" / key
    if opts.pins:
        from conmax3d.bench.harness.sfm_pin import find_pin, use_pin
        from conmax3d.selectors.sfm import SFM_VERSION

        pin = find_pin(Path(opts.pins), key)
        if pin is None:
            log.warning("%s: no pinned SfM model for workspace %s in %s", path, key, opts.pins)
        else:
            use_pin(pin, workspace, SFM_VERSION)
    return attach_sfm(frames, sfm_frames, workspace, opts, progress)
