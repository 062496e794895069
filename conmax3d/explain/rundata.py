"""Read one selection run (``selection.json`` and ``artifacts/*.npz``) for the report.

The report never recomputes the pipeline: everything it shows comes from the files a
``conmax3d select`` run wrote (see ``docs/selection-schema.md``). :class:`RunData` holds
them and answers the few questions the figures ask (a frame's masks, its thumbnail).
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from conmax3d.errors import InputError

log = logging.getLogger(__name__)

SCHEMA_VERSION = 1

#: Arrays ``artifacts/conmax3d.npz`` must hold for the concept figures.
CONMAX3D_KEYS = (
    "frame_hw",
    "bitmap_hw",
    "seg_frame",
    "seg_label",
    "seg_area",
    "seg_bbox",
    "seg_bitmap",
    "embeddings",
    "thumbs",
)


@dataclass
class RunData:
    """The files of one run, loaded.

    Attributes:
        run_dir: The run's output folder.
        selection: The parsed ``selection.json``.
        artifacts: Arrays of each ``artifacts/<name>.npz``, by name ("conmax3d", "fvs", ...).
    """

    run_dir: Path
    selection: dict[str, Any]
    artifacts: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    _by_frame: dict[int, np.ndarray] | None = field(default=None, repr=False)

    @property
    def method(self) -> str:
        return str(self.selection.get("method", "?"))

    @property
    def objective_unit(self) -> str | None:
        """What the run's objective counts (``selection.json["objective_unit"]``)."""
        if "objective_unit" in self.selection:
            unit = self.selection["objective_unit"]
            return None if unit is None else str(unit)
        # selection.json written before the field existed: PCM or a ConMax3D run (artifacts).
        if self.method == "pcm":
            return "3D points"
        return "concept-pixels" if self.conmax3d is not None else None

    @property
    def picks(self) -> list[dict[str, Any]]:
        return list(self.selection.get("picks") or [])

    @property
    def terms(self) -> list[str]:
        """The named terms of the objective the picks were chosen by, in first-seen order
        (the picks' ``term_gains``); empty for a single-term objective."""
        return list(dict.fromkeys(t for p in self.picks for t in p.get("term_gains") or {}))

    @property
    def pick_indices(self) -> list[int]:
        return [int(p["index"]) for p in self.picks]

    @property
    def frames(self) -> list[dict[str, Any]]:
        return list((self.selection.get("input") or {}).get("frames") or [])

    @property
    def n_frames(self) -> int:
        inp = self.selection.get("input") or {}
        return int(inp.get("n_frames", len(self.frames)))

    @property
    def pool_size(self) -> int:
        pool = self.selection.get("pool")
        return self.n_frames if pool is None else len(pool)

    @property
    def names(self) -> list[str]:
        """Frame names by index (``frame_<index>`` when the input list is missing)."""
        out = [f"frame_{i}" for i in range(self.n_frames)]
        for f in self.frames:
            i = int(f["index"])
            if 0 <= i < len(out):
                out[i] = str(f.get("name", out[i]))
        return out

    @property
    def curve(self) -> np.ndarray | None:
        """Covered fraction after 1, 2, ... greedy picks over the pool, or None."""
        curve = self.selection.get("curve")
        return None if not curve else np.asarray(curve, dtype=np.float64)

    @property
    def view_curve(self) -> np.ndarray | None:
        """View coverage after 1, 2, ... greedy picks (:mod:`conmax3d.coverage.views`), or None."""
        curve = self.selection.get("view_curve")
        return None if not curve else np.asarray(curve, dtype=np.float64)

    @property
    def conmax3d(self) -> dict[str, np.ndarray] | None:
        """The ConMax3D arrays when the run has all of them, else None."""
        # The method's own file first ("conmax3d-paper" and other variants write theirs).
        for name in (self.method, "conmax3d", *sorted(self.artifacts)):
            arr = self.artifacts.get(name)
            if arr is not None and all(k in arr for k in CONMAX3D_KEYS):
                return arr
        return None

    @property
    def bitmap_hw(self) -> tuple[int, int]:
        arr = self.conmax3d
        if arr is None:
            raise InputError("this run has no ConMax3D artifacts")
        h, w = (int(v) for v in arr["bitmap_hw"])
        return h, w

    def frame_segments(self, index: int) -> np.ndarray:
        """Indices of the segments of frame ``index`` (ConMax3D runs)."""
        if self._by_frame is None:
            arr = self.conmax3d
            if arr is None:
                raise InputError("this run has no ConMax3D artifacts")
            seg_frame = np.asarray(arr["seg_frame"], dtype=np.int64)
            order = np.argsort(seg_frame, kind="stable")
            frames, starts = np.unique(seg_frame[order], return_index=True)
            bounds = [*starts[1:].tolist(), order.size]
            self._by_frame = {
                int(f): order[s:e] for f, s, e in zip(frames, starts, bounds, strict=True)
            }
        return self._by_frame.get(int(index), np.zeros(0, dtype=np.int64))

    def packed_masks(self, segments: np.ndarray) -> np.ndarray:
        """The masks of ``segments`` bit-packed, one row each, as the selector holds them."""
        arr = self.conmax3d
        if arr is None:
            raise InputError("this run has no ConMax3D artifacts")
        return np.asarray(arr["seg_bitmap"])[np.asarray(segments, dtype=np.int64)]

    def masks(self, segments: np.ndarray) -> np.ndarray:
        """Unpacked ``bool (len(segments), h, w)`` masks at the bitmap resolution."""
        h, w = self.bitmap_hw
        bits = np.unpackbits(self.packed_masks(segments), axis=1, count=h * w)
        return bits.astype(bool).reshape(len(segments), h, w)

    def thumb(self, index: int) -> np.ndarray | None:
        """The ``uint8 (h, w, 3)`` thumbnail of frame ``index``, when the run stores one."""
        arr = self.conmax3d
        if arr is None or not 0 <= index < len(arr["thumbs"]):
            return None
        return np.asarray(arr["thumbs"][index])

    def image_path(self, index: int) -> Path | None:
        """The full-resolution copy of frame ``index`` in ``images/``, when it was selected."""
        path = self.run_dir / "images" / self.names[index]
        return path if path.is_file() else None


def load_run(run_dir: str | Path) -> RunData:
    """Load ``selection.json`` and every artifact it lists.

    Args:
        run_dir: Output folder of a ``conmax3d select`` run.

    Returns:
        The loaded run.

    Raises:
        InputError: The folder has no readable ``selection.json`` of a known schema.
    """
    run = Path(run_dir)
    path = run / "selection.json"
    if not path.is_file():
        raise InputError(f"no selection.json in {run}: is this a conmax3d select output folder?")
    try:
        selection = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot read {path}: {exc}") from exc
    if not isinstance(selection, dict):
        raise InputError(f"{path} does not hold a JSON object")
    version = selection.get("schema_version")
    if version != SCHEMA_VERSION:
        raise InputError(
            f"{path} has schema_version {version!r}; this report reads version {SCHEMA_VERSION}"
        )
    listed = dict(selection.get("artifacts") or {})
    for npz in sorted((run / "artifacts").glob("*.npz")):
        listed.setdefault(npz.stem, str(npz.relative_to(run)))
    artifacts: dict[str, dict[str, np.ndarray]] = {}
    for name, rel in listed.items():
        file = run / str(rel)
        if file.suffix != ".npz" or not file.is_file():
            log.warning("artifact %s (%s) is missing; the report leaves it out", name, file)
            continue
        try:
            with np.load(file, allow_pickle=False) as z:
                artifacts[str(name)] = {k: z[k] for k in z.files}
        except (OSError, ValueError) as exc:
            log.warning("cannot read artifact %s: %s", file, exc)
    return RunData(run, selection, artifacts)
