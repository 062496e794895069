"""A COLMAP project (``images*/`` + ``sparse/0``) as a frame set with cameras, via pycolmap.

Frames are the files of the chosen image folder (``images/`` or a downsampled ``images_N/``,
see :func:`conmax3d.sources.scene.choose_image_dir`), in natural order. The model's images
are matched to the files by name (the path relative to the image folder, else the file
name, else the name without its extension, since downsampled copies are often re-encoded).

Cameras (``cam_from_world`` inverted to OpenCV camera-to-world, ``calibration_matrix()``
scaled from the model's camera size to the working size, near/far bounds from the depths of
the points each image observes) are attached only when **every**
frame has a pose: a :class:`~conmax3d.sources.base.Cameras` must cover all frames, and
dropping the unregistered frames would silently hide input from the selector. Otherwise
``cameras`` is None, the frames without a pose are listed in ``meta["unposed"]`` and a
warning says how many. A model without ``images.bin`` (poses) gives frames without cameras.
``colmap_dir`` is always the model folder.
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
from conmax3d.progress import ProgressCallback
from conmax3d.registry import SOURCES
from conmax3d.sources.base import Cameras, Exporter, FrameRecord, FrameSet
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


def _match(files: list[Path], folder: Path, model_names: list[str]) -> dict[int, str]:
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
    ``indices`` that have one (matched as :func:`open_colmap` matches them)."""
    files = [frames.records[i].source_path for i in indices]
    if not files:
        return {}
    idir = Path(frames.meta.get("images_dir", files[0].parent))
    match = _match(files, idir, [im.name for im in rec.images.values()])
    return {int(indices[j]): name for j, name in match.items()}


@SOURCES.register("colmap")
def open_colmap(
    path: str | Path,
    *,
    long_side: int | None = 504,
    downscale: int | None = None,
    progress: ProgressCallback | None = None,
) -> FrameSet:
    """Open a COLMAP project folder (see the module docstring).

    Args:
        path: Folder holding ``images*/`` and ``sparse/0`` (or ``sparse/``).
        long_side: Working resolution: long side in pixels (never upscaled); None: native.
        downscale: Read ``images_<downscale>/`` (1: ``images/``) instead of choosing.
        progress: Progress callback for the decoding check (stage ``"scan"``).

    Raises:
        InputError: No model, no images, or an unreadable model.
    """
    long_side = check_long_side(long_side)
    root = Path(path)
    sparse = sparse_dir(root)
    if sparse is None:
        raise InputError(f"{root} is not a COLMAP project (no sparse/0 with cameras.bin)")
    idir = choose_image_dir(root, long_side=long_side, downscale=downscale)
    files = idir.files
    kept, sizes, skipped = scan_images(files, progress=progress)
    if not kept:
        raise InputError(f"{root}: none of the {len(files)} images in {idir.path.name}/ decode")
    files = [files[i] for i in kept]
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
    records = [FrameRecord(name=f.name, path=f, source_path=f) for f in files]
    meta: dict[str, Any] = {
        "images_dir": idir.path,
        "downscale": idir.factor,
        "skipped": skipped,
        "native_size": native,
        "unposed": [],
    }

    cameras: Cameras | None = None
    # Every frame posed: its cameras can also be written as transforms.json and LLFF.
    exporters: dict[str, Exporter] = {"colmap": export_sparse} if has_colmap_images(sparse) else {}
    if not has_colmap_images(sparse):
        log.warning("%s has no images.bin: frames have no poses", sparse)
        meta["unposed"] = [f.name for f in files]
    else:
        rec = read_model(sparse)
        posed = {im.name: im for im in rec.images.values() if im.has_pose}
        match = _match(files, idir.path, list(posed))
        meta["unposed"] = [f.name for i, f in enumerate(files) if i not in match]
        if meta["unposed"]:
            log.warning(
                "%s: %d of %d frames have no pose in the COLMAP model; no cameras are attached",
                root,
                len(meta["unposed"]),
                len(files),
            )
        else:
            c2w = np.zeros((len(files), 4, 4))
            K = np.zeros((len(files), 3, 3))
            for i in range(len(files)):
                im = posed[match[i]]
                c2w[i] = image_c2w(im)
                cam = rec.cameras[im.camera_id]
                K[i] = cam.calibration_matrix()
                # A truncated cameras.bin reads without error but with garbage or zeros.
                if not (
                    cam.width > 0
                    and cam.height > 0
                    and np.all(np.isfinite(K[i]))
                    and K[i, 0, 0] > 0
                    and K[i, 1, 1] > 0
                ):
                    raise InputError(
                        f"{sparse} is not a readable COLMAP model: camera {im.camera_id} has "
                        f"size {cam.width}x{cam.height} and focal lengths "
                        f"{K[i, 0, 0]:.3g}, {K[i, 1, 1]:.3g}; it may be truncated; export it again"
                    )
                if i == 0:
                    check_aspect(root, native, (cam.width, cam.height))
                K[i, 0, :] *= size[0] / cam.width
                K[i, 1, :] *= size[1] / cam.height
            nf = point_depth_bounds(rec, [posed[match[i]] for i in range(len(files))], c2w)
            cameras = Cameras(c2w=c2w, K=K, near_far=None if np.isnan(nf).any() else nf)
            exporters = posed_exporters(rec, bounds=not np.isnan(nf).all())
    return FrameSet(
        kind="colmap",
        root=root,
        records=records,
        size=size,
        loader=read_rgb,
        cameras=cameras,
        colmap_dir=sparse,
        exporters=exporters,
        meta=meta,
    )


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


def posed_exporters(rec: Any, *, bounds: bool) -> dict[str, Exporter]:
    """The exports of a COLMAP input whose frames all have poses in ``rec``: ``sparse/0``,
    LLFF (when some image observes points: ``bounds``, which poses_bounds.npy needs) and
    (when nerfstudio knows every camera model) transforms.json."""
    from conmax3d.sources.colmap_exports import (
        NERFSTUDIO_CAMERAS,
        export_colmap_poses_bounds,
        export_colmap_transforms,
    )

    out: dict[str, Exporter] = {"colmap": export_sparse}
    if bounds:
        out["llff"] = export_colmap_poses_bounds
    if all(c.model.name in NERFSTUDIO_CAMERAS for c in rec.cameras.values()):
        out["nerfstudio"] = export_colmap_transforms
    return out
