"""Robust decoding of one image file at the working resolution, and cheap probing.

Every source decodes frames through :func:`read_rgb`, so all of them agree on these rules:

* EXIF orientation is applied (a portrait phone photo is portrait).
* Colour: grayscale and palette images become RGB; images with alpha (RGBA, LA, PA, or a
  palette with a transparent colour) are **composited over black** (RGB multiplied by alpha),
  so hidden colours under transparent pixels never leak into segmentation.
* High bit depth: 16-bit grayscale (``I;16*`` modes, and ``I``/``F`` images with values
  above 255) is scaled to 8 bits by ``v / 257`` (65535 -> 255); float images (``F``) with
  values in ``[0, 1]`` are multiplied by 255; ``I``/``F`` images holding 8-bit values are kept.
  Pillow itself reduces 16-bit RGB PNGs to 8 bits (high byte).
* Size: when the image's aspect ratio differs from the requested size's by more than 1 %, the
  image is first centre-cropped to the requested aspect (nothing is stretched), then resized
  with Lanczos. JPEGs are decoded with DCT scaling (``Image.draft``) when the image is at least
  twice the requested size, which is much faster and visually equivalent.

Verification (:func:`verify_image`) decodes a whole file to catch truncation and corruption.
Inside :func:`remember_verified` (the pipeline uses it with its cache folder), a file that
decoded is remembered by its path, size, modification time (ns), inode and
:data:`VERIFY_RULES` (with Pillow's version), so the next open of the same folder decodes
nothing; a file that changed is decoded again, and a file that failed is never remembered.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import re
import warnings
from collections.abc import Iterator
from contextvars import ContextVar
from pathlib import Path
from typing import Any

import numpy as np

from conmax3d.cache import key_digest, remove_stale_temporaries, write_atomic

log = logging.getLogger(__name__)

#: Lower-case file suffixes treated as images (matching is case-insensitive).
IMAGE_EXTENSIONS: frozenset[str] = frozenset({".jpg", ".jpeg", ".png", ".tif", ".tiff", ".webp"})

#: Aspect ratios closer than this (relative) are treated as equal: rounding, not content.
ASPECT_TOLERANCE = 0.01

_EXIF_ORIENTATION = 0x0112


class FrameTooLarge(ValueError):
    """An image larger than Pillow's decompression-bomb limit (``2 * MAX_IMAGE_PIXELS``)."""


@contextlib.contextmanager
def _open(path: str | Path) -> Iterator[Any]:
    """``PIL.Image.open`` that turns a decompression bomb into :class:`FrameTooLarge`."""
    from PIL import Image

    try:
        img = Image.open(path)
    except Image.DecompressionBombError as exc:
        raise FrameTooLarge(f"too large to decode safely ({exc})") from None
    with img:
        yield img


_DIGITS = re.compile(r"(\d+)")


def is_image_file(path: Path) -> bool:
    """Whether ``path`` has one of :data:`IMAGE_EXTENSIONS` (any case) and is a file."""
    return path.suffix.lower() in IMAGE_EXTENSIONS and path.is_file()


def natural_key(name: str) -> tuple[tuple[int, int | str], ...]:
    """Sort key putting ``IMG_2`` before ``IMG_10``, case-insensitively.

    Runs of digits compare as numbers, everything else as lower-case text; the tuple tags keep
    numbers and text comparable in Python.
    """
    parts = _DIGITS.split(name)
    key: list[tuple[int, int | str]] = []
    for i, part in enumerate(parts):
        if i % 2:
            key.append((0, int(part)))
        elif part:
            key.append((1, part.lower()))
    # Tie-break on the raw name so that the order is total and deterministic.
    key.append((2, name))
    return tuple(key)


def _orientation(img: object) -> int:
    # Reading a PNG's EXIF decodes the whole image first: callers that need the decode
    # checked call ``load()`` before this, so that the broad except below can only swallow
    # malformed EXIF, never a failed decode.
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            value = int(img.getexif().get(_EXIF_ORIENTATION, 1))  # type: ignore[attr-defined]
        except Exception:  # malformed EXIF must not make an otherwise good image unreadable
            value = 1
    for w in caught:  # Pillow's "Corrupt EXIF data": shown with --verbose/--debug only
        log.debug("%s: %s", getattr(img, "filename", "image"), w.message)
    return value


@contextlib.contextmanager
def _quiet_pillow() -> Iterator[None]:
    """Route Pillow's warnings (corrupt EXIF, large images) to this module's debug log."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        yield
    for w in caught:
        log.debug("%s", w.message)


def probe_size(path: str | Path) -> tuple[int, int]:
    """``(width, height)`` of an image as displayed (after EXIF orientation), without decoding.

    Raises:
        OSError: The file is not a readable image header (``PIL.UnidentifiedImageError`` is an
            ``OSError``).
    """

    with _quiet_pillow(), _open(path) as img:
        w, h = img.size
        # Orientations 5-8 include a 90-degree turn.
        if _orientation(img) in (5, 6, 7, 8):
            return h, w
        return w, h


def verify_image(path: str | Path) -> tuple[int, int]:
    """Fully decode an image (cheaply for JPEG) and return its displayed ``(width, height)``.

    Truncated or corrupt files raise instead of returning a half-grey frame later. Inside
    :func:`remember_verified`, an unchanged file verified before is not decoded again.

    Raises:
        OSError, ValueError, SyntaxError: The file cannot be decoded.
    """
    memo = _VERIFIED.get()
    if memo is None:
        return _verify(path)
    # Stat before decoding: a file rewritten during the decode then no longer matches.
    stamp = memo.stamp(path)
    known = memo.lookup(stamp)
    if known is not None:
        return known
    size = _verify(path)
    memo.remember(stamp, size)
    return size


def _verify(path: str | Path) -> tuple[int, int]:
    with _quiet_pillow(), _open(path) as img:
        w, h = img.size
        if img.format == "JPEG":
            # DCT-scaled decoding still reads every byte of entropy-coded data, so truncation
            # is detected at an eighth of the cost.
            img.draft("RGB", (max(1, w // 8), max(1, h // 8)))
        img.load()
        # Only after load(): a PNG's getexif() would decode the image and hide the error.
        swap = _orientation(img) in (5, 6, 7, 8)
    return (h, w) if swap else (w, h)


#: Bump when :func:`verify_image` accepts or sizes files differently, so that files remembered
#: as verified under older rules are decoded again.
VERIFY_RULES = 1


def _rules() -> str:
    import PIL  # the package only: its version, without loading Pillow's image machinery

    return f"{VERIFY_RULES}/pillow-{PIL.__version__}"


class VerifiedFrames:
    """Files already verified, one JSON file per image folder under ``<cache>/verified/``.

    An entry is ``name -> [size, mtime_ns, inode, width, height]``; it is used only when the
    file's ``os.stat`` still gives the same first three and the rules are the same. Two
    processes scanning one folder each write the whole file atomically: the last one wins,
    and whatever the other remembered is only verified once more.

    Args:
        root: Cache root.
    """

    def __init__(self, root: str | os.PathLike[str]) -> None:
        self.root = Path(root) / "verified"
        self.rules = _rules()
        self._folders: dict[Path, dict[str, list[int]]] = {}
        self._dirty: set[Path] = set()

    def _file(self, folder: Path) -> Path:
        return self.root / f"{key_digest(str(folder))}.json"

    def _entries(self, folder: Path) -> dict[str, list[int]]:
        if folder not in self._folders:
            entries: dict[str, list[int]] = {}
            try:
                data = json.loads(self._file(folder).read_text())
                if data.get("rules") == self.rules and data.get("folder") == str(folder):
                    entries = {
                        str(k): [int(x) for x in v]
                        for k, v in data["files"].items()
                        if isinstance(v, list) and len(v) == 5
                    }
            except (OSError, ValueError, KeyError, TypeError, AttributeError):
                pass  # absent, damaged or from other rules: verify every file again
            self._folders[folder] = entries
        return self._folders[folder]

    @staticmethod
    def stamp(path: str | Path) -> tuple[Path, str, list[int]]:
        """``(folder, name, [size, mtime_ns, inode])`` of ``path`` (links followed).

        Raises:
            OSError: ``path`` cannot be stat-ed (missing, a dangling link).
        """
        p = Path(os.path.abspath(path))
        st = os.stat(p)
        return p.parent, p.name, [st.st_size, st.st_mtime_ns, st.st_ino]

    def lookup(self, stamp: tuple[Path, str, list[int]]) -> tuple[int, int] | None:
        """The displayed size remembered for a file of this stamp, or None (unknown, changed)."""
        folder, name, sig = stamp
        entry = self._entries(folder).get(name)
        if entry is None or entry[:3] != sig:
            return None
        return entry[3], entry[4]

    def remember(self, stamp: tuple[Path, str, list[int]], size: tuple[int, int]) -> None:
        """Remember a file verified with this stamp, taken *before* it was decoded."""
        folder, name, sig = stamp
        self._entries(folder)[name] = [*sig, int(size[0]), int(size[1])]
        self._dirty.add(folder)

    def flush(self) -> None:
        """Write the folders that changed (a failure to write only logs a warning)."""
        for folder in sorted(self._dirty):
            target = self._file(folder)
            blob = {"rules": self.rules, "folder": str(folder), "files": self._folders[folder]}
            data = json.dumps(blob, separators=(",", ":")).encode()
            try:
                remove_stale_temporaries(target.parent)
                write_atomic(target, data)
            except OSError as exc:
                log.warning("could not remember verified frames in %s: %s", target, exc)
        self._dirty.clear()


_VERIFIED: ContextVar[VerifiedFrames | None] = ContextVar("conmax3d_verified", default=None)


@contextlib.contextmanager
def remember_verified(cache_root: str | os.PathLike[str] | None) -> Iterator[None]:
    """Within this block, :func:`verify_image` remembers verified files under ``cache_root``.

    None disables it (``--no-cache``). What was verified is written when the block ends, even
    by an exception, so an interrupted open still saves the decoding it did.
    """
    if cache_root is None:
        yield
        return
    memo = VerifiedFrames(cache_root)
    token = _VERIFIED.set(memo)
    try:
        yield
    finally:
        _VERIFIED.reset(token)
        memo.flush()


def _to_rgb8(img: object) -> np.ndarray:
    """Convert a loaded PIL image of any mode to ``uint8 (H, W, 3)`` RGB."""
    from PIL import Image

    assert isinstance(img, Image.Image)
    mode = img.mode
    if mode in ("RGB",):
        return np.asarray(img, dtype=np.uint8)
    if mode == "P" and "transparency" in img.info:
        img = img.convert("RGBA")
        mode = "RGBA"
    if mode in ("RGBA", "LA", "PA", "RGBa", "La"):
        rgba = np.asarray(img.convert("RGBA"), dtype=np.float32)
        rgb = rgba[..., :3] * (rgba[..., 3:4] / 255.0)
        return np.clip(rgb + 0.5, 0, 255).astype(np.uint8)
    if mode.startswith("I;16") or mode in ("I", "F"):
        arr = np.nan_to_num(np.asarray(img).astype(np.float64), nan=0.0)
        peak = float(arr.max()) if arr.size else 0.0
        if mode == "F" and peak <= 1.0:
            arr = arr * 255.0
        elif mode.startswith("I;16") or peak > 255.0:
            arr = arr / 257.0
        # else: an "I" or "F" image that already holds 8-bit values
        gray = np.clip(arr + 0.5, 0, 255).astype(np.uint8)
        if gray.ndim == 3:  # a multi-channel high-bit-depth mode Pillow may add one day
            return gray[..., :3] if gray.shape[2] >= 3 else np.repeat(gray[..., :1], 3, axis=2)
        return np.repeat(gray[..., None], 3, axis=2)
    return np.asarray(img.convert("RGB"), dtype=np.uint8)


def crop_box(width: int, height: int, aspect: float) -> tuple[int, int, int, int]:
    """Centre box ``(left, top, right, bottom)`` of ``width x height`` with ``aspect`` (w/h).

    Returns the whole image when its aspect is within :data:`ASPECT_TOLERANCE` of ``aspect``.
    """
    own = width / height
    if abs(own / aspect - 1.0) <= ASPECT_TOLERANCE:
        return 0, 0, width, height
    if own > aspect:  # too wide: crop left and right
        cw = max(1, round(height * aspect))
        left = (width - cw) // 2
        return left, 0, left + cw, height
    ch = max(1, round(width / aspect))
    top = (height - ch) // 2
    return 0, top, width, top + ch


def read_rgb(path: str | Path, size: tuple[int, int] | None = None) -> np.ndarray:
    """Decode an image as ``uint8 (H, W, 3)`` RGB, at ``size = (width, height)`` if given.

    See the module docstring for the colour, bit-depth, orientation and cropping rules.

    Raises:
        OSError, ValueError, SyntaxError: The file cannot be decoded.
    """
    from PIL import Image, ImageOps

    with _quiet_pillow(), _open(path) as img:
        if size is not None and img.format == "JPEG":
            w0, h0 = img.size
            tw, th = size
            # JPEG EXIF lives in the header: reading it decodes nothing.
            if _orientation(img) in (5, 6, 7, 8):
                tw, th = th, tw
            left, top, right, bottom = crop_box(w0, h0, tw / th)
            # Ask for a draft at least as large as the crop needs, in stored orientation.
            sx, sy = tw / (right - left), th / (bottom - top)
            if min(sx, sy) <= 0.5:
                img.draft("RGB", (int(np.ceil(w0 * sx)), int(np.ceil(h0 * sy))))
        img.load()
        rgb = _to_rgb8(ImageOps.exif_transpose(img))
    if size is None:
        return rgb
    tw, th = size
    h, w = rgb.shape[:2]
    if (w, h) == (tw, th):
        return rgb
    left, top, right, bottom = crop_box(w, h, tw / th)
    out = Image.fromarray(rgb).resize(
        (tw, th), Image.Resampling.LANCZOS, box=(left, top, right, bottom)
    )
    return np.asarray(out, dtype=np.uint8)
