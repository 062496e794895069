"""A folder of images as a :class:`~conmax3d.sources.base.FrameSet` (kind ``"images"``).

Rules shared with the posed sources (LLFF, COLMAP, nerfstudio), which reuse the helpers here:

* Files: the folder's image files (:data:`~conmax3d.sources.imageio.IMAGE_EXTENSIONS`, any
  case), not recursive, hidden files ignored, in natural order (``IMG_2`` before ``IMG_10``).
* Unreadable files: every file is decoded once when the set is opened (cheaply for JPEG); a
  truncated or corrupt file is skipped with one warning that names them all, and is listed in
  ``meta["skipped"]``. No usable image at all is an :class:`~conmax3d.errors.InputError`.
* Mixed resolutions: the most common displayed resolution (after EXIF orientation; ties go
  to the first frame's) is the reference. The working size is the reference scaled so that
  its long side is at most ``long_side`` (never upscaled). A frame of another resolution is
  centre-cropped to the reference aspect ratio, when it differs, and resized to the working
  size, so nothing is stretched. One warning gives the number of such frames.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Sequence
from pathlib import Path

from conmax3d.errors import InputError, check_int
from conmax3d.progress import ProgressCallback, track
from conmax3d.registry import SOURCES
from conmax3d.sources.base import FrameRecord, FrameSet, working_size
from conmax3d.sources.imageio import (
    ASPECT_TOLERANCE,
    IMAGE_EXTENSIONS,
    FrameTooLarge,
    is_image_file,
    natural_key,
    read_rgb,
    verify_image,
)

log = logging.getLogger(__name__)

#: Exceptions Pillow raises for unreadable, truncated or corrupt files (and
#: :class:`~conmax3d.sources.imageio.FrameTooLarge`, a ``ValueError``, for bombs).
DECODE_ERRORS: tuple[type[BaseException], ...] = (OSError, ValueError, SyntaxError, EOFError)


def check_long_side(long_side: int | None) -> int | None:
    """Validate the working-resolution parameter (None keeps the native size)."""
    return None if long_side is None else check_int("long_side", long_side, low=16)


def target_size(width: int, height: int, long_side: int | None) -> tuple[int, int]:
    """Working size for frames of ``width x height``: long side at most ``long_side``."""
    if long_side is None or max(width, height) <= long_side:
        return width, height
    return working_size(width, height, long_side)


def list_images(folder: Path) -> list[Path]:
    """Image files directly in ``folder`` (not hidden), in natural order."""
    # A dangling symlink is listed too, so that the scan skips it with a warning.
    files = [
        p
        for p in folder.iterdir()
        if not p.name.startswith(".")
        and (is_image_file(p) or (p.is_symlink() and p.suffix.lower() in IMAGE_EXTENSIONS))
    ]
    return sorted(files, key=lambda p: natural_key(p.name))


def scan_images(
    paths: Sequence[Path], *, progress: ProgressCallback | None = None
) -> tuple[list[int], list[tuple[int, int]], list[str]]:
    """Decode each file once to find the usable ones.

    Returns:
        ``(kept, sizes, skipped)``: indices into ``paths`` of decodable files, their displayed
        ``(width, height)``, and the names of the files that could not be decoded.
    """
    kept: list[int] = []
    sizes: list[tuple[int, int]] = []
    skipped: list[str] = []
    for i, p in enumerate(track(paths, "scan", len(paths), progress)):
        try:
            size = verify_image(p)
        except DECODE_ERRORS as exc:
            log.debug("cannot decode %s: %s", p, exc)
            skipped.append(p.name)
            if isinstance(exc, FileNotFoundError) and p.is_symlink():
                log.warning("%s is a dangling symbolic link; skipped", p)
            elif isinstance(exc, FrameTooLarge):
                log.warning("%s: %s; skipped", p.name, exc)
            continue
        kept.append(i)
        sizes.append(size)
    if skipped:
        log.warning("skipped %d unreadable image(s): %s", len(skipped), ", ".join(skipped))
    return kept, sizes, skipped


def reference_size(sizes: Sequence[tuple[int, int]]) -> tuple[tuple[int, int], int, int]:
    """The most common size (ties: the earliest), and how many frames differ in size / aspect."""
    counts = Counter(sizes)
    best = max(counts.values())
    ref = next(s for s in sizes if counts[s] == best)
    aspect = ref[0] / ref[1]
    differ = sum(1 for s in sizes if s != ref)
    cropped = sum(1 for s in sizes if abs((s[0] / s[1]) / aspect - 1.0) > ASPECT_TOLERANCE)
    return ref, differ, cropped


def common_working_size(
    sizes: Sequence[tuple[int, int]], long_side: int | None, where: Path
) -> tuple[tuple[int, int], tuple[int, int]]:
    """``(reference size, working size)`` for frames of ``sizes``, warning about mixed sizes."""
    ref, differ, cropped = reference_size(sizes)
    if differ:
        log.warning(
            "%s: %d of %d frames are not %dx%d; they are resized to the working size%s",
            where,
            differ,
            len(sizes),
            ref[0],
            ref[1],
            f" ({cropped} centre-cropped to its aspect ratio first)" if cropped else "",
        )
    return ref, target_size(ref[0], ref[1], long_side)


@SOURCES.register("images")
def open_image_folder(
    path: str | Path,
    *,
    long_side: int | None = 504,
    progress: ProgressCallback | None = None,
) -> FrameSet:
    """Open a folder of images (see the module docstring for the rules).

    Args:
        path: The folder.
        long_side: Working resolution: the long side in pixels (frames are never upscaled);
            None keeps the native size.
        progress: Progress callback for the decoding check (stage ``"scan"``).

    Raises:
        InputError: The folder does not exist or holds no readable image.
    """
    long_side = check_long_side(long_side)
    root = Path(path)
    if not root.is_dir():
        raise InputError(f"{root} is not a folder of images")
    files = list_images(root)
    if not files:
        exts = ", ".join(sorted(e.lstrip(".") for e in IMAGE_EXTENSIONS))
        hint = [d.name for d in sorted(root.iterdir()) if d.is_dir() and list_images(d)]
        more = f"; its subfolders {', '.join(hint[:3])} do" if hint else ""
        raise InputError(f"{root} contains no image files ({exts}){more}")
    kept, sizes, skipped = scan_images(files, progress=progress)
    if not kept:
        raise InputError(f"{root}: none of the {len(files)} image files can be decoded")
    ref, size = common_working_size(sizes, long_side, root)
    records = [FrameRecord(name=files[i].name, path=files[i], source_path=files[i]) for i in kept]
    meta = {"skipped": skipped, "native_size": ref}
    return FrameSet(
        kind="images", root=root, records=records, size=size, loader=read_rgb, meta=meta
    )
