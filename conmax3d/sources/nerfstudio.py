"""A nerfstudio / instant-ngp ``transforms.json`` scene as a frame set with cameras.

* The json: ``transforms=`` names it (relative to the folder, or absolute); by default the
  folder's ``transforms.json`` is used if the files it lists exist, else the first other
  ``transforms*.json`` (sorted by name) whose files exist. A path to a json file also works.
* Frames: ``frames[].file_path`` relative to the json's folder (a path without suffix also
  tries ``.png``, ``.jpg`` and ``.jpeg``, as Blender-style files do), sorted in natural order
  of that path, as nerfstudio does. Names are the file names, or the relative paths with
  ``/`` turned into ``_`` when file names repeat. Missing or unreadable files are skipped
  with a warning (``meta["skipped"]``).
* Cameras: ``transform_matrix`` is camera-to-world in OpenGL axes (x right, y up, z back)
  and is converted to OpenCV. Intrinsics ``fl_x, fl_y, cx, cy, w, h`` come from the frame or
  the top level (``camera_angle_x/y`` when a focal length is missing; ``fl_y = fl_x`` and a
  centred principal point when absent) and are scaled from ``w x h`` to the working size.
  Focal lengths and angles must be positive numbers (angles below pi).
* Rotations must be orthonormal: a uniform scale (a scene scale folded into the matrices)
  is factored out of the 3x4 part with a warning; a shear, uneven scale or mirror is an
  :class:`~conmax3d.errors.InputError` naming the frame. Frames whose ``file_path`` is not
  a string are ignored with a warning; an invalid json says where it fails to parse.
* A json with a ``"conmax3d_synthetic"`` entry (written by
  :func:`conmax3d.sources.synthetic.make_synthetic_scene`) gives kind ``"synthetic"``.
"""

from __future__ import annotations

import json
import logging
import math
import os
import shutil
from collections import Counter
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from conmax3d.errors import InputError
from conmax3d.progress import ProgressCallback
from conmax3d.registry import SOURCES
from conmax3d.sources.base import Cameras, FrameRecord, FrameSet
from conmax3d.sources.imageio import natural_key, read_rgb
from conmax3d.sources.images import check_long_side, common_working_size, scan_images

log = logging.getLogger(__name__)

#: OpenGL camera axes (x right, y up, z back) -> OpenCV (x right, y down, z forward).
GL_TO_CV = np.diag([1.0, -1.0, -1.0, 1.0])

_SUFFIXES = (".png", ".jpg", ".jpeg", ".PNG", ".JPG", ".JPEG")


#: A rotation whose columns are orthonormal to this (relative) tolerance is taken as is.
ROTATION_TOLERANCE = 1e-3


def _read_json(path: Path) -> dict[str, Any]:
    try:
        text = path.read_text()
    except (OSError, ValueError) as exc:
        raise InputError(f"{path} cannot be read: {exc}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(
            f"{path} is not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})"
        ) from None
    except ValueError as exc:
        raise InputError(f"{path} is not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise InputError(
            f"{path} holds a JSON {type(data).__name__}, not an object with a 'frames' list"
        )
    if not isinstance(data.get("frames"), list):
        raise InputError(f"{path} has no 'frames' list")
    return data


def _frame_entries(data: dict[str, Any], where: Path) -> list[dict[str, Any]]:
    """The frames with a usable ``file_path`` (a non-empty string); others are warned about."""
    good = [f for f in data["frames"] if isinstance(f, dict) and _file_path(f) is not None]
    if len(good) != len(data["frames"]):
        log.warning(
            "%s: %d of %d frames have no file_path string; ignored",
            where,
            len(data["frames"]) - len(good),
            len(data["frames"]),
        )
    return good


def _file_path(frame: dict[str, Any]) -> str | None:
    v = frame.get("file_path")
    return v if isinstance(v, str) and v else None


def _resolve(base: Path, file_path: str) -> Path:
    p = base / file_path
    if p.is_file() or p.suffix:
        return p
    for s in _SUFFIXES:
        if (q := p.with_name(p.name + s)).is_file():
            return q
    return p


def _existing_fraction(path: Path) -> float:
    try:
        data = _read_json(path)
    except InputError:
        return 0.0
    frames = [f for f in data["frames"] if isinstance(f, dict) and _file_path(f) is not None]
    if not frames:
        return 0.0
    return sum(_resolve(path.parent, str(f["file_path"])).is_file() for f in frames) / len(frames)


def find_transforms(root: Path, transforms: str | Path | None = None) -> Path:
    """The transforms json to read (see the module docstring).

    Raises:
        InputError: The named json is missing, or no json lists existing files.
    """
    if root.is_file():
        return root
    if transforms is not None:
        p = Path(transforms)
        p = p if p.is_absolute() else root / p
        if not p.is_file():
            raise InputError(f"{p} does not exist")
        return p
    cands = [root / "transforms.json"] if (root / "transforms.json").is_file() else []
    cands += sorted(p for p in root.glob("transforms*.json") if p.name != "transforms.json")
    if not cands:
        raise InputError(f"{root} has no transforms.json")
    scores = [(_existing_fraction(c), -i) for i, c in enumerate(cands)]
    best = max(range(len(cands)), key=lambda i: scores[i])
    if scores[best][0] == 0.0:
        _read_json(cands[0])  # an invalid file says so, rather than "images do not exist"
        names = ", ".join(c.name for c in cands)
        raise InputError(f"{root}: the images listed in {names} do not exist")
    if best != 0:
        log.info(
            "%s: using %s (the files of %s are missing)", root, cands[best].name, cands[0].name
        )
    return cands[best]


def _intrinsics(
    frame: dict[str, Any], top: dict[str, Any], image_size: tuple[int, int]
) -> tuple[np.ndarray, tuple[float, float]]:
    """``(K, (w, h))`` of one frame at the json's resolution."""

    def get(key: str) -> Any:
        return frame.get(key, top.get(key))

    def num(key: str, *, positive: bool = True, high: float = math.inf) -> float | None:
        v = get(key)
        if v is None:
            return None
        ok = isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
        if not ok or (positive and v <= 0) or v >= high:
            want = f"a number in (0, {high:g})" if high < math.inf else "a positive number"
            raise InputError(f"{key}={v!r} is not {want}")
        return float(v)

    w = num("w") or float(image_size[0])
    h = num("h") or float(image_size[1])
    fx, fy = num("fl_x"), num("fl_y")
    if fx is None and (ax := num("camera_angle_x", high=math.pi)) is not None:
        fx = 0.5 * w / math.tan(0.5 * ax)
    if fy is None and (ay := num("camera_angle_y", high=math.pi)) is not None:
        fy = 0.5 * h / math.tan(0.5 * ay)
    if fx is None and fy is None:
        raise InputError("no focal length (fl_x / camera_angle_x)")
    fx = float(fx if fx is not None else fy)  # type: ignore[arg-type]
    fy = float(fy if fy is not None else fx)
    cx = num("cx", positive=False)
    cy = num("cy", positive=False)
    cx = w / 2.0 if cx is None else cx
    cy = h / 2.0 if cy is None else cy
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    return K, (w, h)


def _unscaled(m: np.ndarray, where: str) -> tuple[np.ndarray, float]:
    """``(m with a uniform scale factored out of its 3x4 part, the scale)``.

    A scene scale folded into ``transform_matrix`` makes every rotation column ``s`` long;
    dividing the whole ``[sR | t]`` by ``s`` gives the camera in the unscaled world (its
    translation scaled the same way). A shear, unequal column lengths or a mirrored
    frame cannot be repaired.

    Raises:
        InputError: The rotation is not a uniformly scaled rotation.
    """
    r = m[:3, :3]
    det = float(np.linalg.det(r))
    if not det > 0:
        raise InputError(
            f"{where}: transform_matrix rotation has determinant {det:.3g} (mirrored or "
            "degenerate axes): not a camera pose"
        )
    scale = det ** (1.0 / 3.0)
    gram = (r.T @ r) / scale**2
    if np.abs(gram - np.eye(3)).max() > 10 * ROTATION_TOLERANCE:
        norms = ", ".join(f"{v:.3g}" for v in np.linalg.norm(r, axis=0))
        raise InputError(
            f"{where}: transform_matrix rotation is not orthonormal (column norms {norms}, "
            "sheared or scaled unevenly): fix the poses"
        )
    out = m.copy()
    if abs(scale - 1.0) > ROTATION_TOLERANCE:
        out[:3, :] = m[:3, :] / scale
    return out, scale


@SOURCES.register("nerfstudio")
def open_nerfstudio(
    path: str | Path,
    *,
    long_side: int | None = 504,
    transforms: str | Path | None = None,
    progress: ProgressCallback | None = None,
) -> FrameSet:
    """Open a folder with a ``transforms.json`` (nerfstudio / instant-ngp format).

    Args:
        path: The folder, or the json file itself.
        long_side: Working resolution: long side in pixels (never upscaled); None: native.
        transforms: Which json to read, relative to the folder or absolute.
        progress: Progress callback for the decoding check (stage ``"scan"``).

    Raises:
        InputError: No usable json, or none of its images can be read.
    """
    long_side = check_long_side(long_side)
    root = Path(path)
    jpath = find_transforms(root, transforms)
    data = _read_json(jpath)
    base = jpath.parent
    frames = _frame_entries(data, jpath)
    frames.sort(key=lambda f: natural_key(os.path.normpath(str(f["file_path"]))))
    paths = [_resolve(base, str(f["file_path"])) for f in frames]
    missing = [str(f["file_path"]) for f, p in zip(frames, paths, strict=True) if not p.is_file()]
    present = [i for i, p in enumerate(paths) if p.is_file()]
    if missing:
        log.warning(
            "%s: %d listed image(s) do not exist: %s",
            jpath,
            len(missing),
            ", ".join(missing[:10]) + (" ..." if len(missing) > 10 else ""),
        )
    kept_local, sizes, skipped = scan_images([paths[i] for i in present], progress=progress)
    kept = [present[i] for i in kept_local]
    if not kept:
        raise InputError(f"{jpath}: none of its {len(frames)} images can be read")
    ref, size = common_working_size(sizes, long_side, jpath)

    c2w = np.zeros((len(kept), 4, 4))
    K = np.zeros((len(kept), 3, 3))
    scales = np.ones(len(kept))
    for j, i in enumerate(kept):
        try:
            m = np.asarray(frames[i]["transform_matrix"], dtype=np.float64)
        except (KeyError, ValueError, TypeError):
            raise InputError(
                f"{jpath}: frame {frames[i]['file_path']} has no valid transform_matrix"
            ) from None
        if m.shape == (3, 4):
            m = np.vstack([m, [0.0, 0.0, 0.0, 1.0]])
        if m.shape != (4, 4) or not np.all(np.isfinite(m)):
            raise InputError(f"{jpath}: frame {frames[i]['file_path']} has a bad transform_matrix")
        m, scales[j] = _unscaled(m, f"{jpath}: frame {frames[i]['file_path']}")
        c2w[j] = m @ GL_TO_CV
        try:
            k, (w, h) = _intrinsics(frames[i], data, sizes[kept_local[j]])
        except InputError as exc:
            raise InputError(f"{jpath}: frame {frames[i]['file_path']}: {exc}") from None
        K[j] = k
        K[j, 0, :] *= size[0] / w
        K[j, 1, :] *= size[1] / h

    if np.any(np.abs(scales - 1.0) > ROTATION_TOLERANCE):
        log.warning(
            "%s: transform_matrix rotations are scaled by %.3g to %.3g (a scene scale folded "
            "into the poses); the scale is factored out of rotation and translation",
            jpath,
            scales.min(),
            scales.max(),
        )
    names = [paths[i].name for i in kept]
    if len(set(names)) != len(names):
        names = [Path(os.path.relpath(paths[i], base)).as_posix().replace("/", "_") for i in kept]
        dup = [n for n, c in Counter(names).items() if c > 1]
        if dup:
            raise InputError(f"{jpath} lists the same image more than once: {dup[0]}")
    records = [
        FrameRecord(name=n, path=paths[i], source_path=paths[i])
        for n, i in zip(names, kept, strict=True)
    ]
    kind = "synthetic" if "conmax3d_synthetic" in data else "nerfstudio"
    meta = {"transforms": jpath, "skipped": [*missing, *skipped], "native_size": ref}
    return FrameSet(
        kind=kind,
        root=root,
        records=records,
        size=size,
        loader=read_rgb,
        cameras=Cameras(c2w=c2w, K=K),
        exporters={"nerfstudio": export_transforms},
        meta=meta,
    )


#: At most this many frames that were not picked are exported for the val and test splits.
EVAL_FRAMES = 8


def eval_indices(n: int, picked: Sequence[int], count: int = EVAL_FRAMES) -> list[int]:
    """Up to ``count`` frames that were not picked, evenly spaced over the input order."""
    rest = [i for i in range(n) if i not in set(picked)]
    if len(rest) <= count:
        return rest
    return [rest[round(j * (len(rest) - 1) / (count - 1))] for j in range(count)]


def _absolute_paths(entry: dict[str, Any], base: Path) -> dict[str, Any]:
    """``entry`` with its other relative ``*_path`` fields (masks, depths, a ply) made
    absolute, since the files they name stay in the input."""
    out = dict(entry)
    for key, value in entry.items():
        if key != "file_path" and key.endswith("_path") and isinstance(value, str) and value:
            if not Path(value).is_absolute():
                out[key] = str((base / value).resolve())
    return out


def export_transforms(frames: FrameSet, indices: Sequence[int], folder: Path) -> None:
    """Write a transforms.json that loads from the output folder (:func:`write_transforms`),
    keeping every field of the input json and of its frames."""
    path = Path(frames.meta["transforms"])
    doc = json.loads(path.read_text())
    by_file: dict[Path, dict[str, Any]] = {}
    for f in doc.get("frames", []):
        if isinstance(f, dict) and _file_path(f) is not None:
            by_file.setdefault(_resolve(path.parent, str(f["file_path"])).resolve(), f)

    def entry(i: int) -> dict[str, Any]:
        src = by_file.get(frames.records[i].source_path.resolve(), {})
        return _absolute_paths(src, path.parent)

    write_transforms(frames, indices, folder, _absolute_paths(doc, path.parent), entry)


def write_transforms(
    frames: FrameSet,
    indices: Sequence[int],
    folder: Path,
    doc: dict[str, Any],
    entry: Callable[[int], dict[str, Any]],
) -> None:
    """Write ``folder/transforms.json``: the fields of ``doc``, and ``frames`` holding the
    picks (``file_path`` ``images/<name>``) and up to :data:`EVAL_FRAMES` frames that were
    not picked, copied (or linked, as the picks are) into ``eval/``; ``train_filenames``
    lists the picks and ``val_filenames`` / ``test_filenames`` the eval frames (the picks
    when every frame was picked), as nerfstudio's dataparser reads them.

    Args:
        frames: The input frames.
        indices: The picks.
        folder: The output folder; its ``images/`` holds the picks.
        doc: The top-level fields (camera, ``applied_transform``, ...); ``frames`` and the
            split lists are replaced.
        entry: A frame's own fields (``transform_matrix``, per-frame intrinsics, ...) by
            frame index; ``file_path`` is set here.
    """
    held_out = eval_indices(len(frames), indices)
    linked = any((folder / "images" / frames.records[i].name).is_symlink() for i in indices)
    if held_out:
        (folder / "eval").mkdir()
    out_frames: list[dict[str, Any]] = []
    train: list[str] = []
    val: list[str] = []
    for sub, idx, names in (("images", indices, train), ("eval", held_out, val)):
        for i in idx:
            rec = frames.records[i]
            fields = dict(entry(i))
            fields["file_path"] = f"{sub}/{rec.name}"
            if sub == "eval":
                dst = folder / "eval" / rec.name
                if linked:
                    dst.symlink_to(rec.source_path.resolve())
                else:
                    shutil.copy2(rec.source_path, dst)
            out_frames.append(fields)
            names.append(fields["file_path"])
    doc = dict(doc)
    doc["frames"] = out_frames
    doc["train_filenames"] = train
    doc["val_filenames"] = val or list(train)
    doc["test_filenames"] = val or list(train)
    (folder / "transforms.json").write_text(json.dumps(doc, indent=2) + "\n")
