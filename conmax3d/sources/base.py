"""The one frame-set abstraction every source produces and every stage consumes.

A :class:`FrameSet` is an ordered list of frames with names, lazy decoding at a working
resolution, content hashes, and optionally cameras (intrinsics and poses) and a COLMAP
model. Sources (image folder, video, LLFF, COLMAP, nerfstudio, synthetic) only differ in
how they fill it in.

Conventions:
    * Images are ``uint8`` arrays of shape ``(H, W, 3)``, RGB, at the working resolution.
    * Camera-to-world matrices are 4x4 in the OpenCV convention (x right, y down, z forward),
      whatever convention the file used; intrinsics are scaled to the working resolution.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from conmax3d.errors import InputError


@dataclass(frozen=True)
class Cameras:
    """Per-frame pinhole cameras, aligned with the frames of a :class:`FrameSet`.

    Attributes:
        c2w: ``(N, 4, 4)`` camera-to-world, OpenCV axes.
        K: ``(N, 3, 3)`` intrinsics at the working resolution.
        near_far: ``(N, 2)`` scene bounds along the optical axis, when the format has them.
    """

    c2w: np.ndarray
    K: np.ndarray
    near_far: np.ndarray | None = None

    @property
    def centers(self) -> np.ndarray:
        """``(N, 3)`` camera centres in world coordinates."""
        return self.c2w[:, :3, 3]

    def subset(self, indices: Sequence[int]) -> Cameras:
        idx = np.asarray(indices, dtype=int)
        nf = None if self.near_far is None else self.near_far[idx]
        return Cameras(self.c2w[idx], self.K[idx], nf)


@dataclass(frozen=True)
class FrameRecord:
    """What is known about one frame without decoding it.

    Attributes:
        name: File name used in outputs (``image000.png``, ``frame_000123.png``).
        path: The file the frame is decoded from (for video: the extracted frame file).
        source_path: The user's original file, or the video, never written to.
        frame_number: Index of the frame in the video stream, for video sources.
        timestamp: Presentation time in seconds, for video sources.
    """

    name: str
    path: Path
    source_path: Path
    frame_number: int | None = None
    timestamp: float | None = None


#: ``loader(path, (width, height)) -> uint8 (H, W, 3)``: decodes one frame file at the
#: working size. Sources pass :func:`conmax3d.sources.imageio.read_rgb` unless they need
#: something else.
Loader = Callable[[Path, tuple[int, int]], np.ndarray]

#: ``exporter(frames, indices, folder)`` writes a source's own files for the selected
#: frames into an output folder whose ``images/`` already holds them under their record
#: names (an LLFF poses_bounds.npy subset, a transforms.json, a COLMAP ``sparse/0``).
Exporter = Callable[["FrameSet", Sequence[int], Path], None]

#: The export formats (``--export``): what each tool reads from the output folder.
EXPORT_FORMATS = ("nerfstudio", "colmap", "llff")


@dataclass
class FrameSet:
    """An ordered, lazily decoded set of frames.

    Attributes:
        kind: Source kind ("images", "video", "llff", "colmap", "nerfstudio", "synthetic").
        root: The input path the user gave (folder or video file).
        records: One :class:`FrameRecord` per frame, in input order.
        size: Working resolution ``(width, height)``; every decoded frame has this size.
        loader: Decoding function for one frame file.
        cameras: Cameras when the source carries poses (ConMax3D never uses them).
        colmap_dir: A COLMAP sparse model (``sparse/0``) describing these frames, if any;
            its image names are the records' source file names.
        exporters: The formats this input can be exported as (a name of
            :data:`EXPORT_FORMATS` -> :data:`Exporter`); empty when it has none.
        meta: Source-specific extras (``"poses_bounds"``: path of an LLFF poses_bounds.npy;
            ``"transforms"``: path of a nerfstudio transforms.json; ``"skipped"``: frames
            that could not be read; ``"fps"``: video frame rate; ``"downscale"``).
    """

    kind: str
    root: Path
    records: list[FrameRecord]
    size: tuple[int, int]
    loader: Loader
    cameras: Cameras | None = None
    colmap_dir: Path | None = None
    exporters: dict[str, Exporter] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)
    _hashes: dict[int, str] = field(default_factory=dict, repr=False)

    def __len__(self) -> int:
        return len(self.records)

    @property
    def names(self) -> list[str]:
        return [r.name for r in self.records]

    @property
    def width(self) -> int:
        return self.size[0]

    @property
    def height(self) -> int:
        return self.size[1]

    def load(self, index: int) -> np.ndarray:
        """Decode frame ``index`` as ``uint8 (H, W, 3)`` at the working resolution.

        Raises:
            InputError: The frame no longer decodes (sources check every frame when they
                open, so the file changed or vanished during the run).
        """
        path = self.records[index].path
        try:
            return self.loader(path, self.size)
        except (OSError, ValueError, SyntaxError, EOFError) as exc:
            raise InputError(
                f"frame {self.records[index].name} ({path}) no longer decodes ({exc}); "
                "was it changed during the run? Run again"
            ) from None

    def content_hash(self, index: int) -> str:
        """SHA-256 (hex) of the frame file's bytes: the frame's identity for the cache."""
        if index not in self._hashes:
            self._hashes[index] = file_sha256(self.records[index].path)
        return self._hashes[index]

    def export(
        self, indices: Sequence[int], folder: Path, formats: Sequence[str] | None = None
    ) -> None:
        """Write the files of ``formats`` (default: every format the source has) for the
        frames ``indices`` into ``folder``.

        Raises:
            InputError: A format the source cannot write.
        """
        for name in self.exporters if formats is None else formats:
            if name not in self.exporters:
                raise InputError(
                    f"this {self.kind} input cannot be exported as {name}: it can be exported "
                    f"as {', '.join(self.exporters) or 'images only'}"
                )
            self.exporters[name](self, indices, folder)

    def subset(self, indices: Sequence[int]) -> FrameSet:
        """A frame set of the given frames, in the given order (a view: nothing is copied)."""
        idx = [int(i) for i in indices]
        cams = None if self.cameras is None else self.cameras.subset(idx)
        hashes = {j: self._hashes[i] for j, i in enumerate(idx) if i in self._hashes}
        return replace(
            self,
            records=[self.records[i] for i in idx],
            cameras=cams,
            _hashes=hashes,
            meta=dict(self.meta),
        )


def file_sha256(path: Path, chunk: int = 1 << 20) -> str:
    """SHA-256 of a file's bytes, read in chunks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()


def working_size(width: int, height: int, long_side: int | None) -> tuple[int, int]:
    """Scale ``(width, height)`` so that its long side is ``long_side`` (None: unchanged)."""
    if long_side is None or max(width, height) == long_side:
        return width, height
    s = long_side / max(width, height)
    return max(1, round(width * s)), max(1, round(height * s))
