"""A COLMAP model through pycolmap: read safely, its images' poses and depth bounds, its
images matched to files, and written restricted to the picks (``sparse/0``).

The COLMAP source (:mod:`conmax3d.sources.colmap`), its exports
(:mod:`conmax3d.sources.colmap_exports`), an LLFF scene with a model, the SfM of the
selectors and ``--sfm`` all read models here. Model images are matched to files by name
(the path relative to the image folder, else the file name, else the name without its
extension, since downsampled copies are often re-encoded).
"""

from __future__ import annotations

import contextlib
import logging
import struct
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from conmax3d.errors import InputError
from conmax3d.sources.base import FrameSet

log = logging.getLogger(__name__)


#: What pycolmap raises for a truncated or corrupt model (C++ exceptions mapped by pybind:
#: ``std::out_of_range`` is an IndexError, a failed check a ValueError or RuntimeError).
COLMAP_READ_ERRORS: tuple[type[BaseException], ...] = (
    ValueError,
    RuntimeError,
    OSError,
    IndexError,
    KeyError,
    MemoryError,
)


@contextlib.contextmanager
def quiet_colmap() -> Iterator[None]:
    """Keep COLMAP's glog lines off stderr unless conmax3d logs at DEBUG (``--debug``).

    glog writes from C++ straight to the process's stderr, around Python's logging; what
    matters to the user (a failed reconstruction, an unreadable model) is reported by the
    Python code that sees the result, so the raw lines are only useful when debugging.
    """
    import pycolmap

    old = pycolmap.logging.minloglevel
    if not logging.getLogger("conmax3d").isEnabledFor(logging.DEBUG):
        pycolmap.logging.minloglevel = 3  # FATAL only: nothing is printed before a crash
    try:
        yield
    finally:
        pycolmap.logging.minloglevel = old


def _walk_images_bin(data: bytes) -> int:
    """End offset of the records of an ``images.bin`` (raises on a short file)."""
    (n,) = struct.unpack_from("<Q", data, 0)
    at = 8
    for _ in range(n):
        at += 4 + 7 * 8 + 4
        end = data.index(b"\0", at)  # the name; ValueError when cut off
        (n2d,) = struct.unpack_from("<Q", data, end + 1)
        at = end + 1 + 8 + 24 * n2d
        if at > len(data):
            raise ValueError("cut off in a points2D list")
    return at


def _walk_points3d_bin(data: bytes) -> int:
    """End offset of the records of a ``points3D.bin`` (raises on a short file)."""
    (n,) = struct.unpack_from("<Q", data, 0)
    at = 8
    for _ in range(n):
        (track,) = struct.unpack_from("<Q", data, at + 8 + 24 + 3 + 8)
        at += 8 + 24 + 3 + 8 + 8 + 8 * track
        if at > len(data):
            raise ValueError("cut off in a track")
    return at


def check_model_files(sparse: Path) -> None:
    """Walk the record structure of ``images.bin`` and ``points3D.bin`` before pycolmap reads
    them: pycolmap reads past the end of a truncated file as zeros or garbage, which can
    mean a random index error or minutes spent growing a track of garbage length.

    Raises:
        InputError: A file is cut off or has bytes after its last record.
    """
    for name, walk in (("images.bin", _walk_images_bin), ("points3D.bin", _walk_points3d_bin)):
        path = sparse / name
        if not path.is_file():
            continue
        try:
            data = path.read_bytes()
            end = walk(data)
        except (OSError, ValueError, struct.error) as exc:
            raise InputError(
                f"{sparse} is not a readable COLMAP model: {name} is truncated or corrupt "
                f"({exc}); export it again"
            ) from None
        if end != len(data):
            raise InputError(
                f"{sparse} is not a readable COLMAP model: {name} has {len(data) - end} bytes "
                "after its last record; export it again"
            )


def read_model(sparse: Path) -> Any:
    """``pycolmap.Reconstruction`` of a model folder.

    Raises:
        InputError: pycolmap cannot read it (missing, truncated or corrupt files).
    """
    import pycolmap

    check_model_files(sparse)
    try:
        with quiet_colmap():
            return pycolmap.Reconstruction(str(sparse))
    except COLMAP_READ_ERRORS as exc:
        raise InputError(
            f"{sparse} is not a readable COLMAP model ({type(exc).__name__}: {exc}): "
            "it may be truncated; export it again"
        ) from None


def match_image_names(files: list[Path], folder: Path, model_names: list[str]) -> dict[int, str]:
    """Map file index -> model image name (relative path, else file name, else stem)."""
    by_rel = {n.replace("\\", "/"): n for n in model_names}
    by_name: dict[str, str] = {}
    by_stem: dict[str, str] = {}
    for n in model_names:
        base = n.replace("\\", "/").rsplit("/", 1)[-1]
        by_name.setdefault(base, n)
        by_stem.setdefault(base.rsplit(".", 1)[0].lower(), n)
    out: dict[int, str] = {}
    for i, f in enumerate(files):
        rel = f.relative_to(folder).as_posix()
        hit = by_rel.get(rel) or by_name.get(f.name) or by_stem.get(f.stem.lower())
        if hit is not None:
            out[i] = hit
    return out


def point_depth_bounds(rec: Any, images: list[Any], c2w: np.ndarray) -> np.ndarray:
    """``(n, 2)`` depth bounds of the points each image observes: the 0.1 and 99.9
    percentiles of their depths along its optical axis, each point counted once, as LLFF's
    ``imgs2poses`` computes them (``c2w``: the images' OpenCV camera-to-world); a row is
    NaN when the image observes no point in front of it."""
    xyz = {pid: pt.xyz for pid, pt in rec.points3D.items()}
    out = np.full((len(images), 2), np.nan)
    for i, im in enumerate(images):
        ids = {q.point3D_id for q in im.points2D if q.has_point3D()} & xyz.keys()
        if not ids:
            continue
        depth = (np.asarray([xyz[q] for q in ids]) - c2w[i, :3, 3]) @ c2w[i, :3, 2]
        depth = depth[depth > 0]
        if depth.size:
            out[i] = np.percentile(depth, [0.1, 99.9])
    return out


def image_w2c(im: Any) -> np.ndarray:
    """A pycolmap image's ``(3, 4)`` world-to-camera, OpenCV axes, as the model stores it."""
    pose = im.cam_from_world  # a method in pycolmap >= 3.12, a property before
    return np.asarray((pose() if callable(pose) else pose).matrix())


def image_c2w(im: Any) -> np.ndarray:
    """A pycolmap image's ``(4, 4)`` camera-to-world, OpenCV axes."""
    w2c = np.eye(4)
    w2c[:3, :] = image_w2c(im)
    return np.asarray(np.linalg.inv(w2c))


def model_image_names(frames: FrameSet, indices: Sequence[int], rec: Any) -> dict[int, str]:
    """Frame index -> the name of its image in the model ``rec``, for the frames of
    ``indices`` that have one (matched as the COLMAP source matches them:
    :func:`match_image_names`)."""
    files = [frames.records[i].source_path for i in indices]
    if not files:
        return {}
    idir = Path(frames.meta.get("images_dir", files[0].parent))
    match = match_image_names(files, idir, [im.name for im in rec.images.values()])
    return {int(indices[j]): name for j, name in match.items()}


def restrict_model(rec: Any, keep: dict[str, str], size: tuple[int, int]) -> list[str]:
    """Restrict a ``pycolmap.Reconstruction`` in place to the images ``keep`` names.

    ``keep`` maps model image names to the names the images get; the other images are
    deregistered and dropped with the cameras only they used and the points that lose
    their track (COLMAP's own ``tear_down``). Cameras (and the 2D points) are rescaled
    from the model's image size to ``size``, the size of the exported image files.

    Returns:
        The new names of ``keep`` that have no pose in the model.
    """
    posed = {im.name for im in rec.images.values() if im.has_pose}
    for fid, frame in list(rec.frames.items()):
        names = [rec.images[d.id].name for d in frame.image_ids if d.id in rec.images]
        if frame.has_pose and not any(n in keep for n in names):
            rec.deregister_frame(fid)
    rec.tear_down()
    for cam in rec.cameras.values():
        if (cam.width, cam.height) != size:
            sx, sy = size[0] / cam.width, size[1] / cam.height
            cam.rescale(size[0], size[1])
            for im in rec.images.values():
                if im.camera_id == cam.camera_id:
                    for p in im.points2D:
                        p.xy = p.xy * np.array([sx, sy])
    for im in rec.images.values():
        im.name = keep.get(im.name, im.name)
    return [new for old, new in keep.items() if old not in posed]


def export_sparse(frames: FrameSet, indices: Sequence[int], folder: Path) -> None:
    """Write ``sparse/0``: the input's COLMAP model restricted to the selected frames
    (their cameras, images and the points they observe), image names those of ``images/``.

    Raises:
        InputError: The model cannot be read.
    """
    sparse = frames.colmap_dir
    assert sparse is not None  # only sources with a model offer this exporter
    rec = read_model(sparse)
    names = model_image_names(frames, indices, rec)
    keep = {names[i]: frames.records[i].name for i in indices if i in names}
    unposed = [frames.records[i].name for i in indices if i not in names]
    size = tuple(frames.meta.get("native_size", frames.size))
    unposed += restrict_model(rec, keep, (int(size[0]), int(size[1])))
    if unposed:
        log.warning(
            "%s: %d of %d selected frames have no pose in the COLMAP model and are not in "
            "sparse/0: %s",
            sparse,
            len(unposed),
            len(indices),
            ", ".join(unposed[:10]),
        )
    out = folder / "sparse" / "0"
    out.mkdir(parents=True)
    rec.write(str(out))
