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
import re
import shutil
import tempfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from conmax3d._version import __version__
from conmax3d.errors import InputError

if TYPE_CHECKING:
    from conmax3d.outputs.selection import Selection
    from conmax3d.sources.base import FrameSet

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


#: What a conmax3d output folder may hold; ``--overwrite`` replaces only such a folder.
OUTPUT_ENTRIES: frozenset[str] = frozenset(
    {
        "selection.json",
        "images",
        "image_list.txt",
        "poses_bounds.npy",
        "transforms.json",
        "sparse_pc.ply",
        "sparse",
        "eval",
        "artifacts",
        "report.html",
        "report",
    }
)


def is_output_entry(name: str) -> bool:
    """Whether a conmax3d output may hold ``name``: :data:`OUTPUT_ENTRIES`, or the
    ``images_N`` alias of ``images/`` an LLFF export adds."""
    return name in OUTPUT_ENTRIES or re.fullmatch(r"images_\d+", name) is not None


def export_formats(frames: FrameSet, export: str | None, sfm: bool) -> list[str]:
    """The formats to write: ``export`` (one of EXPORT_FORMATS or "all") resolved against
    what the input ``frames`` can be exported as; None and "all": every one it can.

    It depends only on the opened input, so :func:`conmax3d.pipeline.select` calls it
    before any selection work, and :func:`write_selection` again before writing.

    Raises:
        InputError: A format the input cannot be exported as.
    """
    from conmax3d.sources.base import EXPORT_FORMATS

    have = [f for f in EXPORT_FORMATS if f in frames.exporters or (f == "colmap" and sfm)]
    if sfm and export not in (None, "all", "colmap"):
        raise InputError(f"--sfm writes sparse/0, which --export {export} leaves out")
    if export is None or export == "all":
        return have
    if export not in EXPORT_FORMATS:
        raise InputError(f"--export {export}: choose {', '.join(EXPORT_FORMATS)} or all")
    if export not in have:
        hint = " (add --sfm to build a COLMAP model of the picks)" if export == "colmap" else ""
        raise InputError(
            f"this {frames.kind} input cannot be exported as {export}{hint}; it can be "
            f"exported as {', '.join(have) or 'images and image_list.txt only'}"
        )
    return [export]


def input_extent(source: str | os.PathLike[str]) -> Path:
    """The path the input occupies: the file for a video, else the folder it lives in.

    A nerfstudio ``transforms*.json`` refers to images beside it, so its folder is the input.
    """
    p = Path(source).resolve()
    if p.is_file() and p.suffix.lower() == ".json":
        return p.parent
    return p


def _is_previous_output(dest: Path) -> bool:
    return (dest / "selection.json").is_file()


def check_output_folder(
    out: Path,
    *,
    overwrite: bool = False,
    source: str | os.PathLike[str] | None = None,
) -> None:
    """Refuse an output that would lose data, before any work and again just before writing.

    Refused: a file; an output that is, contains or lies inside the input (``source``);
    the current folder or one above it; a non-empty folder without ``overwrite``; and, with
    ``overwrite``, a folder that is not a previous conmax3d output (no selection.json, or an
    entry conmax3d does not write): ``--overwrite`` never deletes anything else.

    Raises:
        InputError: The output would overwrite or delete something it must not.
    """
    dest = out.resolve()
    if out.exists() and not out.is_dir():
        raise InputError(f"output {out} exists and is not a folder: choose another --out")
    if source is not None:
        inp = input_extent(source)
        if dest == inp or inp in dest.parents:
            raise InputError(
                f"output folder {out} lies inside the input {inp}: "
                "choose another --out (the input is never written to)"
            )
        if dest in inp.parents:
            raise InputError(
                f"output folder {out} contains the input {inp}: "
                "choose another --out (the input is never written to or deleted)"
            )
    if not out.is_dir():
        return
    cwd = Path.cwd().resolve()
    if dest == cwd or dest in cwd.parents:
        # Replacing it would leave the shell in a deleted folder.
        raise InputError(
            f"output folder {out} is or contains the current folder: give a new folder as --out"
        )
    if not any(out.iterdir()):
        return
    if not overwrite:
        raise InputError(f"output folder {out} exists and is not empty (use --overwrite)")
    if not _is_previous_output(dest):
        raise InputError(
            f"output folder {out} is not a previous conmax3d output (no selection.json): "
            "--overwrite only replaces those; choose another --out"
        )
    foreign = sorted(p.name for p in dest.iterdir() if not is_output_entry(p.name))
    if foreign:
        raise InputError(
            f"output folder {out} holds files conmax3d did not write ({', '.join(foreign[:3])}"
            f"{', ...' if len(foreign) > 3 else ''}): --overwrite would delete them; "
            "move them or choose another --out"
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


#: zlib level of ``artifacts/*.npz``: level 1 writes the artifacts of a 50-frame run in
#: 0.30 CPU s instead of numpy's 0.75 s (level 6), for a 5% larger file.
NPZ_LEVEL = 1


def save_npz(path: Path, arrays: Mapping[str, np.ndarray], level: int = NPZ_LEVEL) -> None:
    """``np.savez_compressed`` at zlib ``level`` (numpy's is fixed); ``np.load`` reads it."""
    import zipfile

    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED, compresslevel=level) as zf:
        for name, arr in arrays.items():
            with zf.open(f"{name}.npy", "w", force_zip64=True) as f:
                np.lib.format.write_array(f, np.asanyarray(arr), allow_pickle=False)


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def write_selection(
    sel: Selection,
    out: Path,
    *,
    link: bool = False,
    overwrite: bool = False,
    finish: Callable[[Path], object] | None = None,
    export: str | None = None,
    sfm: bool = False,
    cache_dir: str | os.PathLike[str] | None = None,
) -> Path:
    """Write the selection into ``out`` atomically and return ``out``.

    Args:
        sel: The selection.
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
    _check_destination(out, sel, overwrite)
    formats = export_formats(sel.frames, export, sfm)
    dest = out.resolve()
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{dest.name}.", suffix=".tmp", dir=dest.parent))
    except OSError as exc:
        raise InputError(f"cannot write output folder {out}: {exc.strerror or exc}") from None
    try:
        # mkdtemp makes a private (0700) folder; the output follows the umask like mkdir.
        os.chmod(tmp, 0o777 & ~_umask())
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
        if sfm and "colmap" in formats:
            from conmax3d.outputs.model import write_sfm_model

            formats = [f for f in formats if f != "colmap"]
            write_sfm_model(sel, tmp, cache_dir=cache_dir)
        sel.frames.export(sel.indices, tmp, formats)
        if sel.result.artifacts:
            (tmp / "artifacts").mkdir()
            arrays = sel.result.artifacts
            path = tmp / "artifacts" / f"{sel.result.method}.npz"
            save_npz(path, arrays)
        (tmp / "selection.json").write_text(json.dumps(sel.to_dict(), indent=2) + "\n")
        if finish is not None:
            finish(tmp)
        if dest.exists():
            # Checked again: only an empty folder or a previous output is replaced.
            check_output_folder(dest, overwrite=overwrite, source=sel.frames.root)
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
