"""Helpers shared by the posed scene sources (LLFF, COLMAP, nerfstudio).

Conventions of the cameras they produce (see :class:`~conmax3d.sources.base.Cameras`):

* ``c2w`` is camera-to-world in OpenCV axes (x right, y down, z forward).
* ``K`` is at the working resolution, in the pixel-corner convention shared by COLMAP, LLFF
  and nerfstudio (the image spans ``[0, W] x [0, H]``; a centred principal point is
  ``(W/2, H/2)``). Scaling to another resolution multiplies fx, cx by the width ratio and
  fy, cy by the height ratio. Lens distortion is ignored.
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass
from pathlib import Path

from conmax3d.errors import InputError, check_int
from conmax3d.sources.imageio import probe_size
from conmax3d.sources.images import list_images, target_size

log = logging.getLogger(__name__)

_FACTOR = re.compile(r"^images_(\d+)$")
_WXH = re.compile(r"^images_(\d+)x(\d+)$")


@dataclass(frozen=True)
class ImageDir:
    """One candidate image folder of a scene (``images``, ``images_N`` or ``images_WxH``).

    Attributes:
        path: The folder.
        factor: ``N`` of ``images_N`` (1 for ``images``), None for ``images_WxH``.
        size: ``(width, height)`` of its first image.
        files: Its image files, in natural order.
    """

    path: Path
    factor: int | None
    size: tuple[int, int]
    files: list[Path]


def image_dirs(root: Path) -> list[ImageDir]:
    """The scene's image folders that hold at least one readable image header."""
    found: list[ImageDir] = []
    for sub in sorted(root.iterdir()):
        if not sub.is_dir():
            continue
        factor: int | None
        if sub.name == "images":
            factor = 1
        elif m := _FACTOR.match(sub.name):
            factor = int(m.group(1))
        elif _WXH.match(sub.name):
            factor = None
        else:
            continue
        files = list_images(sub)
        for f in files:
            try:
                size = probe_size(f)
            except (OSError, ValueError, SyntaxError):
                continue
            found.append(ImageDir(sub, factor, size, files))
            break
    return found


def choose_image_dir(root: Path, *, long_side: int | None, downscale: int | None) -> ImageDir:
    """Pick the image folder to read frames from.

    ``downscale=N`` forces ``images_N`` (``images`` for 1). Otherwise the folder with the
    smallest resolution whose long side is at least ``long_side`` (so frames are only ever
    downsampled), or the largest one when all are smaller.

    Raises:
        InputError: No image folder, or the forced one is missing.
    """
    dirs = image_dirs(root)
    if not dirs:
        raise InputError(f"{root} has no images/, images_N/ or images_WxH/ folder with images")
    if downscale is not None:
        downscale = check_int("downscale", downscale, low=1)
        for d in dirs:
            if d.factor == downscale:
                return d
        have = ", ".join(d.path.name for d in dirs)
        name = "images" if downscale == 1 else f"images_{downscale}"
        raise InputError(f"{root} has no {name}/ folder (found: {have})")
    by_size = sorted(dirs, key=lambda d: (max(d.size), d.path.name))
    if long_side is None:
        return by_size[-1]
    for d in by_size:
        if max(d.size) >= long_side:
            return d
    return by_size[-1]


def scene_working_size(size: tuple[int, int], long_side: int | None) -> tuple[int, int]:
    """Working size of a scene whose images are ``size``."""
    return target_size(size[0], size[1], long_side)


def check_aspect(
    where: Path, image_size: tuple[int, int], camera_size: tuple[float, float]
) -> None:
    """Warn when the images' aspect ratio differs from the calibration's."""
    a = image_size[0] / image_size[1]
    b = camera_size[0] / camera_size[1]
    if abs(a / b - 1.0) > 0.01:
        log.warning(
            "%s: images are %dx%d but the cameras are %gx%g (another aspect ratio); "
            "intrinsics are scaled per axis",
            where,
            image_size[0],
            image_size[1],
            camera_size[0],
            camera_size[1],
        )


def sparse_dir(root: Path) -> Path | None:
    """``sparse/0`` (or ``sparse`` holding a model directly), if the scene has one."""
    for cand in (root / "sparse" / "0", root / "sparse"):
        if cand.is_dir() and any((cand / f"cameras.{e}").is_file() for e in ("bin", "txt")):
            return cand
    return None


def has_colmap_images(sparse: Path | None) -> bool:
    """Whether a sparse model folder has an images file (the poses)."""
    return sparse is not None and any((sparse / f"images.{e}").is_file() for e in ("bin", "txt"))
