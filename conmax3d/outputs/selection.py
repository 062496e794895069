"""A finished selection: the frames, the selector's result, its selection.json document and
how to save them.

Everything is written into a temporary folder beside the destination and moved into
place at the end, so an interrupted run leaves no half-written output; the input is
never written to. The folder's rules (what it may hold, which formats, what is refused)
are :mod:`conmax3d.outputs.write`'s.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from conmax3d._version import __version__
from conmax3d.errors import InputError
from conmax3d.outputs.write import (
    check_output_folder,
    export_formats,
    jsonable,
    save_npz,
    umask,
)
from conmax3d.selectors.base import SelectionResult
from conmax3d.sources.base import FrameSet

SCHEMA_VERSION = 1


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
        """Write selection.json, images/, image_list.txt and format extras into ``out``,
        atomically, and return ``out``.

        Args:
            out: Output folder: new, empty, or (with ``overwrite``) a previous conmax3d output.
            link: Symlink the images instead of copying them.
            overwrite: Replace a previous conmax3d output (never anything else).
            finish: Called with the temporary folder once everything is written and before it
                is moved into place (the CLI writes the report there), so that an interruption
                at any point leaves either the old ``out`` or the complete new one.
            export: The format to write (nerfstudio, colmap, llff) or "all"; None: every
                format the input can be exported as (docs/exports.md).
            sfm: Build ``sparse/0`` with the project's SfM on the picks (for an input without
                a COLMAP model); the picks that do not register are added to the warnings.
            cache_dir: Cache root for the SfM workspace (None: a temporary folder).

        Raises:
            InputError: ``out`` is not empty (without ``overwrite``), is not a previous output,
                is, contains or lies inside the input, or cannot be written.
        """
        out = Path(out)
        _check_destination(out, self, overwrite)
        formats = export_formats(self.frames, export, sfm)
        dest = out.resolve()
        try:
            tmp = Path(tempfile.mkdtemp(prefix=f".{dest.name}.", suffix=".tmp", dir=dest.parent))
        except OSError as exc:
            raise InputError(f"cannot write output folder {out}: {exc.strerror or exc}") from None
        try:
            # mkdtemp makes a private (0700) folder; the output follows the umask like mkdir.
            os.chmod(tmp, 0o777 & ~umask())
            images = tmp / "images"
            images.mkdir()
            for i in self.indices:
                src = _export_source(self, i)
                dst = images / self.frames.records[i].name
                if link:
                    dst.symlink_to(src.resolve())
                else:
                    shutil.copy2(src, dst)
            (tmp / "image_list.txt").write_text("".join(n + "\n" for n in self.names))
            if sfm and "colmap" in formats:
                from conmax3d.outputs.model import write_sfm_model

                formats = [f for f in formats if f != "colmap"]
                self.warnings += write_sfm_model(
                    self.frames.subset(self.indices), tmp, cache_dir=cache_dir
                )
            self.frames.export(self.indices, tmp, formats)
            if self.result.artifacts:
                (tmp / "artifacts").mkdir()
                arrays = self.result.artifacts
                path = tmp / "artifacts" / f"{self.result.method}.npz"
                save_npz(path, arrays)
            (tmp / "selection.json").write_text(json.dumps(self.to_dict(), indent=2) + "\n")
            if finish is not None:
                finish(tmp)
            if dest.exists():
                # Checked again: only an empty folder or a previous output is replaced.
                check_output_folder(dest, overwrite=overwrite, source=self.frames.root)
                trash = dest.parent / f".{dest.name}.old-{os.getpid()}"
                os.replace(dest, trash)
                os.replace(tmp, dest)
                shutil.rmtree(trash, ignore_errors=True)
            else:
                os.replace(tmp, dest)
        except OSError as exc:
            shutil.rmtree(tmp, ignore_errors=True)
            raise InputError(f"cannot write output folder {out}: {exc.strerror or exc}") from None
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        return out


def selection_document(sel: Selection) -> dict[str, Any]:
    """The selection.json content (docs/selection-schema.md)."""
    frames = sel.frames
    hashes = [frames.content_hash(i) for i in range(len(frames))]
    records = []
    for i, r in enumerate(frames.records):
        rec: dict[str, Any] = {
            "index": i,
            "name": r.name,
            "source": str(r.source_path),
            "sha256": hashes[i],
        }
        if r.frame_number is not None:
            rec["frame_number"] = r.frame_number
            rec["timestamp"] = r.timestamp
        records.append(rec)
    picks = []
    for rank, p in enumerate(sel.result.picks):
        r = frames.records[p.index]
        picks.append(
            {
                "rank": rank,
                "index": p.index,
                "name": r.name,
                "source": str(r.source_path),
                "frame_number": r.frame_number,
                "timestamp": r.timestamp,
                "gain": p.gain,
                "coverage": p.coverage,
                "new_concepts": list(p.new_concepts),
                "filled": p.filled,
                "score": p.score,
                "term": p.term,
                "term_gains": dict(p.term_gains),
            }
        )
    method = sel.result.method
    return jsonable(
        {
            "schema_version": SCHEMA_VERSION,
            "conmax3d_version": __version__,
            "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "method": method,
            "k_requested": sel.k_requested,
            "k": len(picks),
            "params": sel.result.params,
            "input": {
                "path": str(Path(frames.root).resolve()),
                "kind": frames.kind,
                "n_frames": len(frames),
                "size": list(frames.size),
                "fingerprint": hashlib.sha256("".join(hashes).encode()).hexdigest(),
                "frames": records,
                "skipped": list(frames.meta.get("skipped", [])),
            },
            "pool": sel.pool,
            "picks": picks,
            "stats": sel.result.stats,
            "timings": sel.timings,
            "curve": sel.result.curve,
            "objective_unit": sel.result.unit,
            "view_curve": sel.result.view_curve,
            "k_auto": sel.k_auto,
            "registration": sel.registration,
            "artifacts": {method: f"artifacts/{method}.npz"} if sel.result.artifacts else {},
            "warnings": sel.warnings,
        }
    )


def _check_destination(out: Path, sel: Selection, overwrite: bool) -> None:
    check_output_folder(out, overwrite=overwrite, source=sel.frames.root)
    parent = out.resolve().parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create output folder {out}: {exc.strerror}") from None
    if not os.access(parent, os.W_OK):
        raise InputError(f"output folder {out} is not writable")


def _export_source(sel: Selection, index: int) -> Path:
    r = sel.frames.records[index]
    # Video frames only exist as the extracted files; image inputs are copied as given.
    return r.path if r.frame_number is not None else r.source_path
