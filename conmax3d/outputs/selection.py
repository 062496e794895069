"""A finished selection: the frames, the selector's result, and how to save them."""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from conmax3d.selectors.base import SelectionResult
from conmax3d.sources.base import FrameSet


@dataclass
class Selection:
    """A finished selection: the frames it was made from and the selector's result.

    Attributes:
        frames: The frame set (all input frames).
        result: What the selector returned.
        k_requested: The budget as asked (``len(result.picks)`` may be smaller).
        seed: The seed used.
        pool: Candidate indices, or None for all.
        timings: Seconds per stage, including opening the source, and ``total``.
        warnings: Messages for the user (source and selector).
        k_auto: How ``-k auto`` chose k (rule, curve, chosen k), or None.
        registration: What ``--check-registration`` / ``--ensure-registrable`` found, or None.
    """

    frames: FrameSet
    result: SelectionResult
    k_requested: int
    seed: int = 0
    pool: list[int] | None = None
    timings: dict[str, float] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    k_auto: dict[str, Any] | None = None
    registration: dict[str, Any] | None = None

    @property
    def indices(self) -> list[int]:
        """Selected frame indices in pick order."""
        return self.result.indices

    @property
    def names(self) -> list[str]:
        """Selected frame names in pick order."""
        return [self.frames.records[i].name for i in self.indices]

    def to_dict(self) -> dict[str, Any]:
        """The selection.json document (docs/selection-schema.md)."""
        from conmax3d.outputs.write import selection_document

        return selection_document(self)

    def save(
        self,
        out: str | os.PathLike[str],
        *,
        link: bool = False,
        overwrite: bool = False,
        finish: Callable[[Path], object] | None = None,
        export: str | None = None,
        sfm: bool = False,
        cache_dir: str | os.PathLike[str] | None = None,
    ) -> Path:
        """Write selection.json, images/, image_list.txt and format extras into ``out``.

        See :func:`conmax3d.outputs.write.write_selection`.
        """
        from conmax3d.outputs.write import write_selection

        return write_selection(
            self,
            Path(out),
            link=link,
            overwrite=overwrite,
            finish=finish,
            export=export,
            sfm=sfm,
            cache_dir=cache_dir,
        )
