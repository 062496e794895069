"""conmax3d: pick the best k frames for 3D reconstruction, and explain why.

Quick start::

    import conmax3d
    sel = conmax3d.select("path/to/video.mp4", k=20)
    sel.save("runs/video")

Importing this package is fast: heavy dependencies (torch, scikit-image, scikit-learn,
PyAV, pycolmap) load only when a component runs.
"""

from conmax3d._version import __version__
from conmax3d.cache import Cache, default_cache_dir
from conmax3d.errors import ConMax3DError, InputError, UsageError
from conmax3d.pipeline import Selection, select
from conmax3d.registry import EMBEDDERS, SEGMENTERS, SELECTORS, SOURCES
from conmax3d.selectors.base import Pick, SelectContext, SelectionResult
from conmax3d.selectors.greedy import greedy_lazy, greedy_naive
from conmax3d.sources.base import Cameras, FrameRecord, FrameSet


def open_source(path, **kwargs):  # type: ignore[no-untyped-def]
    """Open a video, image folder or scene as a :class:`FrameSet` (see ``conmax3d.sources``)."""
    from conmax3d.sources import open_source as _open

    return _open(path, **kwargs)


__all__ = [
    "EMBEDDERS",
    "SEGMENTERS",
    "SELECTORS",
    "SOURCES",
    "Cache",
    "Cameras",
    "ConMax3DError",
    "FrameRecord",
    "FrameSet",
    "InputError",
    "Pick",
    "SelectContext",
    "Selection",
    "SelectionResult",
    "UsageError",
    "__version__",
    "default_cache_dir",
    "greedy_lazy",
    "greedy_naive",
    "open_source",
    "select",
]
