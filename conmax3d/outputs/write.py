"""Writing a selection to disk: selection.json, images/, image_list.txt and format extras.

Everything is written into a temporary folder beside the destination and moved into
place at the end, so an interrupted run leaves no half-written output; the input is
never written to.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from conmax3d._version import __version__
from conmax3d.errors import InputError

if TYPE_CHECKING:
    from conmax3d.outputs.selection import Selection

SCHEMA_VERSION = 1


def jsonable(x: Any) -> Any:
    """``x`` with numpy scalars and arrays, paths and tuples turned into JSON types."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [jsonable(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, Path):
        return str(x)
    return x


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
            "artifacts": {method: f"artifacts/{method}.npz"} if sel.result.artifacts else {},
            "warnings": sel.warnings,
        }
    )


def check_output_folder(out: Path, *, overwrite: bool = False) -> None:
    """Refuse an output that is a file, or a non-empty folder without ``overwrite``.

    Cheap, so callers run it before minutes of work as well as just before writing.
    """
    if out.exists() and not out.is_dir():
        raise InputError(f"output {out} exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise InputError(f"output folder {out} exists and is not empty (use --overwrite)")


def _check_destination(out: Path, sel: Selection, overwrite: bool) -> None:
    root = Path(sel.frames.root).resolve()
    root_dir = root if root.is_dir() else root.parent
    dest = out.resolve()
    if dest == root_dir or root_dir in dest.parents:
        raise InputError(
            f"output folder {out} lies inside the input {root_dir}: "
            "choose another --out (the input is never written to)"
        )
    check_output_folder(out, overwrite=overwrite)
    parent = dest.parent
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


def write_selection(
    sel: Selection, out: Path, *, link: bool = False, overwrite: bool = False
) -> Path:
    """Write the selection into ``out`` atomically and return ``out``.

    Raises:
        InputError: ``out`` is not empty (without ``overwrite``), is inside the input,
            or cannot be written.
    """
    _check_destination(out, sel, overwrite)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.resolve().parent))
    try:
        images = tmp / "images"
        images.mkdir()
        for i in sel.indices:
            src = _export_source(sel, i)
            dst = images / sel.frames.records[i].name
            if link:
                dst.symlink_to(src.resolve())
            else:
                shutil.copy2(src, dst)
        (tmp / "image_list.txt").write_text("".join(n + "\n" for n in sel.names))
        sel.frames.export(sel.indices, tmp)
        if sel.result.artifacts:
            (tmp / "artifacts").mkdir()
            arrays = sel.result.artifacts
            path = tmp / "artifacts" / f"{sel.result.method}.npz"
            np.savez_compressed(path, **arrays)  # type: ignore[arg-type]
        (tmp / "selection.json").write_text(json.dumps(sel.to_dict(), indent=2) + "\n")
        if out.exists():
            trash = out.resolve().parent / f".{out.name}.old-{os.getpid()}"
            os.replace(out, trash)
            os.replace(tmp, out)
            shutil.rmtree(trash, ignore_errors=True)
        else:
            os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out
