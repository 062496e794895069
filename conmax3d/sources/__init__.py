"""Frame sources: video, image folder, LLFF, COLMAP, nerfstudio and synthetic scenes.

Every source returns a :class:`FrameSet`; :func:`open_source` detects which one to use.
Importing this package registers each source in :data:`conmax3d.registry.SOURCES`; heavy
dependencies (PyAV, pycolmap) are only imported when a source opens something.
"""

from conmax3d.sources import colmap, images, llff, nerfstudio, synthetic, video
from conmax3d.sources.base import Cameras, FrameRecord, FrameSet
from conmax3d.sources.open import detect_kind, open_source
from conmax3d.sources.synthetic import default_demo_dir, make_synthetic_scene

__all__ = [
    "Cameras",
    "FrameRecord",
    "FrameSet",
    "colmap",
    "default_demo_dir",
    "detect_kind",
    "images",
    "llff",
    "make_synthetic_scene",
    "nerfstudio",
    "open_source",
    "synthetic",
    "video",
]
