"""Pinned SfM models: one benchmark scene's reconstruction, stored once and reused everywhere.

pycolmap's multi-threaded matching and mapping do not build the same model twice, and the
SfM cache does not outlive a machine, so every fresh machine used to train on a slightly
different scene (beer 11,118 / 11,110 / 11,109 / 11,083 points over four builds). A *pin*
freezes one build: the cameras, the registered images' poses, the points with their
colours and tracks, in one compressed ``.npz`` named after the SfM workspace key
(``<label>-<key>.npz``), small enough for the repository (``benchmarks/sfm/``). When
:func:`conmax3d.bench.harness.sfm_scene.sfm_scene` finds a pin for its workspace key it
writes the pin's model into the workspace instead of running SfM; a workspace whose frames
or options differ has another key and finds no pin.

What a pin leaves out: the features no point uses, the database and the SfM-size images;
2D observations are stored as float32 (sub-millipixel at a 640 px long side). Poses and
point positions are float64 and survive the round trip exactly.
"""

from __future__ import annotations

import json
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from conmax3d.errors import InputError

#: Bumped when the pin's arrays change meaning.
PIN_VERSION = 1


def find_pin(pins: Path, key: str) -> Path | None:
    """The pin for workspace ``key`` in folder ``pins`` (``*<key>.npz``), or None."""
    hits = sorted(Path(pins).glob(f"*{key}.npz"))
    if len(hits) > 1:
        raise InputError(f"{pins}: {len(hits)} pinned SfM models for workspace {key}")
    return hits[0] if hits else None


def _quat_wxyz(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of rotation matrix ``R`` (Shepperd's method)."""
    t = np.trace(R)
    m = np.array([t, R[0, 0], R[1, 1], R[2, 2]])
    i = int(np.argmax(m))
    if i == 0:
        s = 2.0 * np.sqrt(1.0 + t)
        q = [s / 4, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    else:
        a, b, c = [(0, 1, 2), (1, 2, 0), (2, 0, 1)][i - 1]
        s = 2.0 * np.sqrt(1.0 + R[a, a] - R[b, b] - R[c, c])
        q = [0.0] * 4
        q[0] = (R[c, b] - R[b, c]) / s
        q[1 + a] = s / 4
        q[1 + b] = (R[a, b] + R[b, a]) / s
        q[1 + c] = (R[a, c] + R[c, a]) / s
    out = np.asarray(q)
    return out / np.linalg.norm(out) * (1.0 if out[0] >= 0 else -1.0)


def model_arrays(model_dir: Path) -> dict[str, np.ndarray]:
    """The arrays of a pin, read from a COLMAP model folder (registered images only)."""
    from conmax3d.sources.colmap_model import image_w2c, read_model

    rec = read_model(model_dir)
    cam_ids = sorted(rec.cameras)
    cam_index = {c: i for i, c in enumerate(cam_ids)}
    n_par = max(len(rec.cameras[c].params) for c in cam_ids)
    cam_params = np.full((len(cam_ids), n_par), np.nan)
    for i, c in enumerate(cam_ids):
        cam_params[i, : len(rec.cameras[c].params)] = rec.cameras[c].params
    images = sorted((im for im in rec.images.values() if im.has_pose), key=lambda im: im.name)
    point_ids = sorted(rec.points3D)
    point_index = {pid: p for p, pid in enumerate(point_ids)}
    obs_point: list[int] = []
    obs_image: list[int] = []
    obs_xy: list[np.ndarray] = []
    for i, im in enumerate(images):
        for pt in im.get_observation_points2D():
            obs_point.append(point_index[pt.point3D_id])
            obs_image.append(i)
            obs_xy.append(np.asarray(pt.xy))
    by_point = np.argsort(np.asarray(obs_point, dtype=np.int64), kind="stable")
    pts = [rec.points3D[p] for p in point_ids]
    return {
        "version": np.array(PIN_VERSION),
        "cam_model": np.array([rec.cameras[c].model.name for c in cam_ids]),
        "cam_size": np.array([[rec.cameras[c].width, rec.cameras[c].height] for c in cam_ids]),
        "cam_params": cam_params,
        "image_names": np.array([im.name for im in images]),
        "image_camera": np.array([cam_index[im.camera_id] for im in images], dtype=np.int32),
        "image_w2c": np.array([image_w2c(im) for im in images]).reshape(-1, 3, 4),
        "points_xyz": np.array([p.xyz for p in pts], dtype=np.float64).reshape(-1, 3),
        "points_rgb": np.array([p.color for p in pts], dtype=np.uint8).reshape(-1, 3),
        "points_error": np.array([p.error for p in pts], dtype=np.float64),
        "obs_point": np.array(obs_point, dtype=np.int32)[by_point],
        "obs_image": np.array(obs_image, dtype=np.int32)[by_point],
        "obs_xy": np.array(obs_xy, dtype=np.float32).reshape(-1, 2)[by_point],
    }


def write_pin(model_dir: Path, key: str, sfm_info: dict[str, Any], pins: Path, label: str) -> Path:
    """Store the model in ``model_dir`` as ``pins/<label>-<key>.npz`` and return its path.

    Args:
        model_dir: The workspace's ``model/`` folder.
        key: The workspace key (:func:`~conmax3d.selectors.sfm.sfm_workspace_key`).
        sfm_info: The workspace's ``done.json`` (SfM time, model sizes, matcher).
        pins: Folder of pins (created).
        label: A readable name for the scene (file-name safe).
    """
    if not label.replace("-", "").replace("_", "").isalnum():
        raise InputError(f"pin label {label!r}: use letters, digits, '-' and '_'")
    arrays = model_arrays(model_dir)
    info = {k: v for k, v in sfm_info.items() if k not in ("cached", "pinned")}
    pins.mkdir(parents=True, exist_ok=True)
    dest = pins / f"{label}-{key}.npz"
    payload: dict[str, Any] = {
        "key": np.array(key),
        "sfm_info": np.array(json.dumps(info)),
        **arrays,
    }
    np.savez_compressed(dest, **payload)
    return dest


def _write_text_model(arrays: dict[str, np.ndarray], out: Path) -> None:
    """The pin's model as COLMAP text files (legacy layout, one trivial rig per camera)."""
    with open(out / "cameras.txt", "w") as f:
        for i, (model, (w, h)) in enumerate(
            zip(arrays["cam_model"], arrays["cam_size"], strict=True)
        ):
            params = [repr(float(v)) for v in arrays["cam_params"][i] if not np.isnan(v)]
            f.write(f"{i + 1} {model} {int(w)} {int(h)} {' '.join(params)}\n")
    n_img = len(arrays["image_names"])
    obs_point, obs_image, obs_xy = arrays["obs_point"], arrays["obs_image"], arrays["obs_xy"]
    # Each image's observations in point order; a track names (image, index in that list).
    order = np.lexsort((obs_point, obs_image))
    starts = np.searchsorted(obs_image[order], np.arange(n_img + 1))
    idx2d = np.empty(len(order), dtype=np.int64)
    idx2d[order] = np.arange(len(order)) - starts[obs_image[order]]
    with open(out / "images.txt", "w") as f:
        for i, name in enumerate(arrays["image_names"]):
            w2c = arrays["image_w2c"][i]
            q = " ".join(repr(float(v)) for v in _quat_wxyz(w2c[:, :3]))
            t = " ".join(repr(float(v)) for v in w2c[:, 3])
            f.write(f"{i + 1} {q} {t} {int(arrays['image_camera'][i]) + 1} {name}\n")
            sel = order[starts[i] : starts[i + 1]]
            f.write(
                " ".join(
                    f"{float(obs_xy[o, 0])!r} {float(obs_xy[o, 1])!r} {int(obs_point[o]) + 1}"
                    for o in sel
                )
                + "\n"
            )
    track_starts = np.searchsorted(obs_point, np.arange(len(arrays["points_xyz"]) + 1))
    with open(out / "points3D.txt", "w") as f:
        for p, (xyz, rgb, err) in enumerate(
            zip(arrays["points_xyz"], arrays["points_rgb"], arrays["points_error"], strict=True)
        ):
            track = " ".join(
                f"{int(obs_image[o]) + 1} {int(idx2d[o])}"
                for o in range(track_starts[p], track_starts[p + 1])
            )
            f.write(
                f"{p + 1} {' '.join(repr(float(v)) for v in xyz)} "
                f"{' '.join(str(int(v)) for v in rgb)} {float(err)!r} {track}\n"
            )


def load_pin(pin: Path) -> tuple[str, dict[str, Any], dict[str, np.ndarray]]:
    """``(key, sfm_info, arrays)`` of a pin file; a one-line error when it is not one."""
    try:
        with np.load(pin, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        key = str(arrays.pop("key"))
        info = json.loads(str(arrays.pop("sfm_info")))
    except (OSError, ValueError, KeyError) as exc:
        raise InputError(f"{pin}: not a pinned SfM model ({exc})") from None
    if int(arrays["version"]) != PIN_VERSION:
        raise InputError(
            f"{pin}: pinned SfM model version {int(arrays['version'])}, not {PIN_VERSION}"
        )
    # An observation list sorted by point is what the text writer assumes.
    if np.any(np.diff(arrays["obs_point"]) < 0):
        raise InputError(f"{pin}: observations are not sorted by point")
    return key, info, arrays


def materialize_pin(pin: Path, workspace: Path, version: int) -> dict[str, Any]:
    """Replace ``workspace`` by the pin's model (``model/`` in COLMAP binary) and ``done.json``.

    Returns:
        The new ``done.json`` contents, with ``pinned`` (the pin's file name).
    """
    import pycolmap

    key, info, arrays = load_pin(pin)
    if key != workspace.name:
        raise InputError(f"{pin}: pinned for workspace {key}, not {workspace.name}")
    workspace.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=workspace.parent, prefix=".pin-"))
    try:
        text = tmp / "text"
        text.mkdir()
        _write_text_model(arrays, text)
        rec = pycolmap.Reconstruction()
        rec.read_text(str(text))
        (tmp / "model").mkdir()
        rec.write_binary(str(tmp / "model"))
        shutil.rmtree(text)
        done = {**info, "v": version, "pinned": pin.name}
        (tmp / "done.json").write_text(json.dumps(done))
        if workspace.exists():
            shutil.rmtree(workspace)
        tmp.rename(workspace)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)
    return done


def use_pin(pin: Path, workspace: Path, version: int) -> dict[str, Any]:
    """The workspace's ``done.json`` once it holds the pin's model (written when it does not)."""
    from conmax3d.selectors.sfm import reuse_workspace

    info = reuse_workspace(workspace, version)
    if info is not None and info.get("pinned") == pin.name:
        return info
    return materialize_pin(pin, workspace, version)
