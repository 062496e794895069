"""A posed COLMAP project exported as nerfstudio (``transforms.json``) and LLFF
(``poses_bounds.npy``), written by those sources' own writers.

``transforms.json`` follows nerfstudio's conversion of a COLMAP model (``ns-process-data``'s
``colmap_to_json``): ``transform_matrix`` is camera-to-world in OpenGL axes in a world
turned z-up from COLMAP's by the ``applied_transform`` it records (``[x, z, -y]``, the
value nerfstudio writes and its dataparser reads back); the intrinsics and distortion of
the COLMAP cameras, at the size of the exported image files, are top-level fields when every
frame has the same camera and per-frame fields when they differ; each frame keeps its
``colmap_im_id``; the points of ``sparse/0`` (seen by two picks or more) are
``sparse_pc.ply`` in the same world
(``ply_file_path``; splatfacto starts from them). The frames, ``eval/`` and the
train/val/test lists are those of :func:`conmax3d.sources.nerfstudio.write_transforms`.

``poses_bounds.npy`` follows LLFF's ``imgs2poses``: each pick's pose in LLFF's ``[down,
right, back]`` columns, ``hwf`` its camera's height, width and focal length at the model's
resolution, and near/far the 0.1 and 99.9 percentiles of the depths of the points it
observes (:func:`conmax3d.sources.colmap_model.point_depth_bounds`); rows in sorted-name order,
by :func:`conmax3d.sources.llff.write_poses_bounds`.
"""

from __future__ import annotations

import logging
import struct
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from conmax3d.errors import InputError
from conmax3d.sources.base import FrameSet
from conmax3d.sources.colmap_model import (
    image_c2w,
    model_image_names,
    point_depth_bounds,
    read_model,
)
from conmax3d.sources.llff import opencv_to_llff, write_poses_bounds
from conmax3d.sources.nerfstudio import GL_TO_CV, write_transforms

log = logging.getLogger(__name__)

#: COLMAP camera model -> (nerfstudio ``camera_model``, the transforms.json keys of its
#: parameters in COLMAP's order; ``f`` is both ``fl_x`` and ``fl_y``). Distortion keys a
#: model lacks are written as 0, as nerfstudio does.
NERFSTUDIO_CAMERAS: dict[str, tuple[str, tuple[str, ...]]] = {
    "SIMPLE_PINHOLE": ("OPENCV", ("f", "cx", "cy")),
    "PINHOLE": ("OPENCV", ("fl_x", "fl_y", "cx", "cy")),
    "SIMPLE_RADIAL": ("OPENCV", ("f", "cx", "cy", "k1")),
    "RADIAL": ("OPENCV", ("f", "cx", "cy", "k1", "k2")),
    "OPENCV": ("OPENCV", ("fl_x", "fl_y", "cx", "cy", "k1", "k2", "p1", "p2")),
    "OPENCV_FISHEYE": ("OPENCV_FISHEYE", ("fl_x", "fl_y", "cx", "cy", "k1", "k2", "k3", "k4")),
    "SIMPLE_RADIAL_FISHEYE": ("OPENCV_FISHEYE", ("f", "cx", "cy", "k1")),
    "RADIAL_FISHEYE": ("OPENCV_FISHEYE", ("f", "cx", "cy", "k1", "k2")),
}

_DISTORTION = {"OPENCV": ("k1", "k2", "p1", "p2"), "OPENCV_FISHEYE": ("k1", "k2", "k3", "k4")}

#: nerfstudio's world from COLMAP's (``applied_transform``): ``(x, y, z) -> (x, z, -y)``.
APPLIED_TRANSFORM = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0], [0, -1.0, 0, 0]])

PLY_NAME = "sparse_pc.ply"


def camera_fields(cam: Any) -> dict[str, Any]:
    """A pycolmap camera as nerfstudio's transforms.json fields (``w``, ``h``, ``fl_x``,
    ``fl_y``, ``cx``, ``cy``, distortion, ``camera_model``)."""
    model, keys = NERFSTUDIO_CAMERAS[cam.model.name]
    out: dict[str, Any] = {"w": int(cam.width), "h": int(cam.height)}
    out.update(dict.fromkeys(_DISTORTION[model], 0.0))
    for key, value in zip(keys, cam.params, strict=True):
        for k in ("fl_x", "fl_y") if key == "f" else (key,):
            out[k] = float(value)
    out["camera_model"] = model
    return out


def _posed_images(frames: FrameSet, rec: Any) -> dict[int, Any]:
    """Frame index -> its posed image in ``rec``, for every frame (the exporters are only
    offered when every frame has a pose)."""
    by_name = {im.name: im for im in rec.images.values() if im.has_pose}
    names = model_image_names(frames, range(len(frames)), rec)
    out = {i: by_name[n] for i, n in names.items() if n in by_name}
    if len(out) != len(frames):
        raise InputError(
            f"{frames.colmap_dir} no longer has a pose for every frame: it changed during "
            "the run? Run again"
        )
    return out


def export_colmap_transforms(frames: FrameSet, indices: Sequence[int], folder: Path) -> None:
    """Write transforms.json (and sparse_pc.ply) for the picks of a posed COLMAP input
    (see the module docstring).

    Raises:
        InputError: The model cannot be read or lost a frame's pose.
    """
    assert frames.colmap_dir is not None  # only posed COLMAP inputs offer this exporter
    rec = read_model(frames.colmap_dir)
    size = frames.meta.get("native_size", frames.size)
    for cam in rec.cameras.values():  # the cameras of the exported files
        if (cam.width, cam.height) != tuple(size):
            cam.rescale(int(size[0]), int(size[1]))
    images = _posed_images(frames, rec)
    fields = {i: camera_fields(rec.cameras[im.camera_id]) for i, im in images.items()}
    shared = all(f == fields[0] for f in fields.values())
    models = {f["camera_model"] for f in fields.values()}
    doc: dict[str, Any] = dict(fields[0]) if shared else {}
    if len(models) == 1:  # nerfstudio's dataparser reads the camera model at the top only
        doc["camera_model"] = models.pop()
    doc["applied_transform"] = APPLIED_TRANSFORM.tolist()
    to_ns = np.vstack([APPLIED_TRANSFORM, [0.0, 0.0, 0.0, 1.0]])
    if _write_ply(folder / PLY_NAME, rec, {images[i].image_id for i in indices}):
        doc["ply_file_path"] = PLY_NAME

    def entry(i: int) -> dict[str, Any]:
        im = images[i]
        out: dict[str, Any] = {
            "transform_matrix": (to_ns @ image_c2w(im) @ GL_TO_CV).tolist(),
            "colmap_im_id": int(im.image_id),
        }
        if not shared:
            out.update(fields[i])
        return out

    write_transforms(frames, indices, folder, doc, entry)


def _write_ply(path: Path, rec: Any, image_ids: set[int]) -> int:
    """Write the points that two or more of ``image_ids`` observe (those ``sparse/0``
    keeps) in nerfstudio's world, with their colours, as a binary PLY; returns how many
    (none: no file)."""
    pts = [
        pt
        for pt in rec.points3D.values()
        if sum(e.image_id in image_ids for e in pt.track.elements) >= 2
    ]
    if not pts:
        return 0
    xyz = np.asarray([pt.xyz for pt in pts]) @ APPLIED_TRANSFORM[:, :3].T
    rgb = np.asarray([pt.color for pt in pts], dtype=np.uint8)
    head = (
        "ply\nformat binary_little_endian 1.0\n"
        f"element vertex {len(pts)}\n"
        "property float x\nproperty float y\nproperty float z\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
    )
    row = struct.Struct("<3f3B")
    with open(path, "wb") as f:
        f.write(head.encode("ascii"))
        for p, c in zip(xyz, rgb, strict=True):
            f.write(row.pack(*p.tolist(), *c.tolist()))
    return len(pts)


def export_colmap_poses_bounds(frames: FrameSet, indices: Sequence[int], folder: Path) -> None:
    """Write poses_bounds.npy for the picks of a posed COLMAP input (see the module
    docstring). A pick that observes no point gets the nearest near and farthest far of
    the frames that do, with a warning (the exporter is only offered when some do).

    Raises:
        InputError: The model cannot be read or lost a frame's pose.
    """
    assert frames.colmap_dir is not None
    rec = read_model(frames.colmap_dir)
    images = _posed_images(frames, rec)

    def bounds_of(order: Sequence[int]) -> np.ndarray:
        ims = [images[i] for i in order]
        return point_depth_bounds(rec, ims, np.stack([image_c2w(im) for im in ims]))

    def rows_for(order: list[int]) -> np.ndarray:
        ims = [images[i] for i in order]
        bounds = bounds_of(order)
        empty = np.isnan(bounds).any(axis=1)
        if empty.any():
            every = bounds_of(range(len(frames)))
            if np.isnan(every).all():
                raise InputError(
                    f"{frames.colmap_dir}: no image observes a 3D point, so poses_bounds.npy "
                    "has no depth bounds: use --export colmap or nerfstudio"
                )
            bounds[empty] = [np.nanmin(every[:, 0]), np.nanmax(every[:, 1])]
            log.warning(
                "%s: %s observe no 3D point; poses_bounds.npy gives them the bounds of "
                "all the frames",
                frames.colmap_dir,
                ", ".join(frames.records[i].name for i, e in zip(order, empty, strict=True) if e),
            )
        hwf = np.asarray(
            [
                [c.height, c.width, c.calibration_matrix()[0, 0]]
                for c in (rec.cameras[im.camera_id] for im in ims)
            ],
            dtype=np.float64,
        )
        c2w = np.stack([image_c2w(im) for im in ims])
        return opencv_to_llff(c2w, hwf, bounds)

    write_poses_bounds(frames, indices, folder, rows_for)
