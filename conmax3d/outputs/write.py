"""The output folder's rules and writers: what it may hold, the formats written into it,
the checks that refuse an output that would lose data, and the JSON and npz encoders.

A selection is written with these by :meth:`conmax3d.outputs.selection.Selection.save`;
nothing here needs the selection itself, so the checks also run before any selection work
(the CLI, the pipeline).
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from conmax3d.errors import InputError

if TYPE_CHECKING:
    from conmax3d.sources.base import FrameSet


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
    before any selection work, and
    :meth:`~conmax3d.outputs.selection.Selection.save` again before writing.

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


def umask() -> int:
    """The process's file-mode creation mask (read without changing it)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask
