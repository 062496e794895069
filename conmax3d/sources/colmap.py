"""A COLMAP project (``images*/`` + ``sparse/0``) as a frame set with cameras, via pycolmap.

Frames are the files of the chosen image folder (``images/`` or a downsampled ``images_N/``,
see :func:`conmax3d.sources.scene.choose_image_dir`), in natural order. The model's images
are matched to the files by name (the path relative to the image folder, else the file
name, else the name without its extension, since downsampled copies are often re-encoded;
:mod:`conmax3d.sources.colmap_model` reads the model).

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

import logging
from pathlib import Path
from typing import Any

import numpy as np

from conmax3d.errors import InputError
from conmax3d.progress import ProgressCallback
from conmax3d.registry import SOURCES
from conmax3d.sources.base import Cameras, Exporter, FrameRecord, FrameSet
from conmax3d.sources.colmap_model import (
    export_sparse,
    image_c2w,
    match_image_names,
    point_depth_bounds,
    read_model,
)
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
        match = match_image_names(files, idir.path, list(posed))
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


def posed_exporters(rec: Any, *, bounds: bool) -> dict[str, Exporter]:
    """The exports of a COLMAP input whose frames all have poses in ``rec``: ``sparse/0``,
    LLFF (when some image observes points: ``bounds``, which poses_bounds.npy needs) and
    (when nerfstudio knows every camera model) transforms.json."""
    # Imported here, not above: the exports bring the LLFF and nerfstudio sources, which
    # would then register before this one.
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
