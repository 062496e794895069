"""A small synthetic multi-view scene, ray-cast with numpy, saved as a nerfstudio folder.

The scene has three textured boxes and three banded spheres of distinct colours, resting on a
checkered ground plane (z up, 0.5 m cells of varying brightness) under a sky gradient, lit by
one directional light with hard shadows. Cameras move on an arc around the objects, looking
at them. Every intersection is analytic (planes, axis-aligned slabs, spheres) and each pixel
is the mean of 2x2 sub-pixel rays, so a 24-frame 160x120 scene renders in about a second.

The output folder holds ``frame_0000.png ...`` and a ``transforms.json`` (OpenGL
camera-to-world, pinhole intrinsics, plus a ``"conmax3d_synthetic"`` entry describing the
objects), so :func:`conmax3d.sources.open_source` opens it with poses. Everything depends only
on the arguments: the same seed gives byte-identical files.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from conmax3d.cache import default_cache_dir
from conmax3d.errors import check_int
from conmax3d.progress import ProgressCallback
from conmax3d.registry import SOURCES
from conmax3d.sources.base import FrameSet

log = logging.getLogger(__name__)

#: Bump when the renderer changes, so that an old demo folder is regenerated.
SYNTHETIC_VERSION = 1

_PALETTE = np.array(
    [
        [0.85, 0.15, 0.12],
        [0.12, 0.45, 0.85],
        [0.95, 0.75, 0.10],
        [0.15, 0.70, 0.25],
        [0.65, 0.20, 0.75],
        [0.95, 0.45, 0.10],
        [0.10, 0.75, 0.75],
        [0.90, 0.35, 0.60],
    ]
)
_LIGHT = np.array([0.45, -0.55, 1.0]) / np.linalg.norm([0.45, -0.55, 1.0])
_EPS = 1e-4


@dataclass(frozen=True)
class SceneObject:
    """One object: ``kind`` "box" (axis half-sizes, yaw about z) or "sphere" (radius)."""

    kind: str
    center: tuple[float, float, float]
    color: tuple[float, float, float]
    half: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw: float = 0.0
    radius: float = 0.0


def scene_objects(seed: int) -> list[SceneObject]:
    """The seeded layout: three boxes and three spheres that do not overlap."""
    rng = np.random.default_rng(seed)
    colors = _PALETTE[rng.permutation(len(_PALETTE))[:6]]
    objs: list[SceneObject] = []
    placed: list[tuple[float, float, float]] = []  # (x, y, footprint radius)
    for i in range(6):
        kind = "box" if i % 2 == 0 else "sphere"
        if kind == "box":
            half = (
                float(rng.uniform(0.2, 0.4)),
                float(rng.uniform(0.2, 0.4)),
                float(rng.uniform(0.2, 0.55)),
            )
            foot = float(np.hypot(half[0], half[1]))
        else:
            radius = float(rng.uniform(0.25, 0.42))
            foot = radius
        for _ in range(1000):
            x, y = (float(v) for v in rng.uniform(-1.6, 1.6, size=2))
            if all(np.hypot(x - px, y - py) > foot + pr + 0.15 for px, py, pr in placed):
                break
        placed.append((x, y, foot))
        color = (float(colors[i, 0]), float(colors[i, 1]), float(colors[i, 2]))
        if kind == "box":
            objs.append(
                SceneObject(
                    "box", (x, y, half[2]), color, half=half, yaw=float(rng.uniform(0, np.pi / 2))
                )
            )
        else:
            objs.append(SceneObject("sphere", (x, y, radius), color, radius=radius))
    return objs


def _rot_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _hit_sphere(o: np.ndarray, d: np.ndarray, obj: SceneObject) -> np.ndarray:
    oc = o - np.asarray(obj.center)
    b = np.einsum("ij,ij->i", oc, d)
    c = np.einsum("ij,ij->i", oc, oc) - obj.radius**2
    disc = b * b - c
    sq = np.sqrt(np.maximum(disc, 0.0))
    t = -b - sq
    t = np.where(t > _EPS, t, -b + sq)
    return np.where((disc >= 0) & (t > _EPS), t, np.inf)


def _hit_box(o: np.ndarray, d: np.ndarray, obj: SceneObject) -> tuple[np.ndarray, np.ndarray]:
    """Hit distance and the local axis index (0..2) of the face hit."""
    t_out = np.full(len(o), np.inf)
    ax_out = np.zeros(len(o), dtype=int)
    # Only rays that meet the bounding sphere can meet the box (most rays miss it).
    bound = SceneObject("sphere", obj.center, obj.color, radius=float(np.linalg.norm(obj.half)))
    cand = np.flatnonzero(
        np.isfinite(_hit_sphere(o, d, bound))
        | (np.linalg.norm(o - np.asarray(obj.center), axis=1) <= bound.radius)
    )
    if cand.size == 0:
        return t_out, ax_out
    t_out[cand], ax_out[cand] = _slab(o[cand], d[cand], obj)
    return t_out, ax_out


def _slab(o: np.ndarray, d: np.ndarray, obj: SceneObject) -> tuple[np.ndarray, np.ndarray]:
    rinv = _rot_z(-obj.yaw)
    ol = (o - np.asarray(obj.center)) @ rinv.T
    dl = d @ rinv.T
    dl = np.where(np.abs(dl) < 1e-12, 1e-12, dl)
    h = np.asarray(obj.half)
    t1, t2 = (-h - ol) / dl, (h - ol) / dl
    tlo, thi = np.minimum(t1, t2), np.maximum(t1, t2)
    tmin, tmax = tlo.max(axis=1), thi.min(axis=1)
    t = np.where(tmin > _EPS, tmin, tmax)
    ok = (tmax >= tmin) & (t > _EPS)
    return np.where(ok, t, np.inf), tlo.argmax(axis=1)


def _occluded(o: np.ndarray, d: np.ndarray, objs: list[SceneObject]) -> np.ndarray:
    hit = np.zeros(len(o), dtype=bool)
    for obj in objs:
        t = _hit_sphere(o, d, obj) if obj.kind == "sphere" else _hit_box(o, d, obj)[0]
        hit |= np.isfinite(t)
    return hit


def _shade(
    o: np.ndarray,
    d: np.ndarray,
    objs: list[SceneObject],
    cell_gain: np.ndarray,
) -> np.ndarray:
    """RGB in [0, 1] for rays ``o + t d`` (d unit)."""
    n_rays = len(o)
    best = np.full(n_rays, np.inf)
    which = np.full(n_rays, -1)
    face = np.zeros(n_rays, dtype=int)
    for k, obj in enumerate(objs):
        if obj.kind == "sphere":
            t = _hit_sphere(o, d, obj)
            ax = np.zeros(n_rays, dtype=int)
        else:
            t, ax = _hit_box(o, d, obj)
        closer = t < best
        best = np.where(closer, t, best)
        which = np.where(closer, k, which)
        face = np.where(closer, ax, face)
    t_ground = np.where(
        d[:, 2] < -1e-9, -o[:, 2] / np.where(d[:, 2] < -1e-9, d[:, 2], -1.0), np.inf
    )
    ground = (t_ground < best) & np.isfinite(t_ground)
    which = np.where(ground, -2, which)
    best = np.where(ground, t_ground, best)

    # Sky: light near the horizon, deeper blue upwards.
    up = np.clip(d[:, 2], 0.0, 1.0)[:, None]
    rgb = (1 - up) * np.array([0.80, 0.87, 0.95]) + up * np.array([0.30, 0.50, 0.85])
    p = o + np.where(np.isfinite(best), best, 0.0)[:, None] * d
    albedo = np.zeros((n_rays, 3))
    normal = np.zeros((n_rays, 3))

    g = which == -2
    if g.any():
        ix = np.floor(p[g, 0] / 0.5).astype(int)
        iy = np.floor(p[g, 1] / 0.5).astype(int)
        base = np.where((ix + iy) % 2 == 0, 0.78, 0.50)
        gain = cell_gain[ix % cell_gain.shape[0], iy % cell_gain.shape[1]]
        albedo[g] = (base * gain)[:, None] * np.array([1.0, 0.97, 0.92])
        normal[g] = (0.0, 0.0, 1.0)
    for k, obj in enumerate(objs):
        m = which == k
        if not m.any():
            continue
        c = np.asarray(obj.center)
        col = np.asarray(obj.color)
        if obj.kind == "sphere":
            nrm = (p[m] - c) / obj.radius
            band = np.floor((nrm[:, 2] + 1.0) * 3.0).astype(int) % 2
            albedo[m] = col * np.where(band == 0, 1.0, 0.6)[:, None]
        else:
            rot = _rot_z(obj.yaw)
            pl = (p[m] - c) @ rot  # world -> local (rot is orthonormal)
            ax = face[m]
            nl = np.zeros_like(pl)
            nl[np.arange(len(pl)), ax] = np.sign(pl[np.arange(len(pl)), ax])
            nrm = nl @ rot.T
            cells = np.floor(pl / 0.12).astype(int).sum(axis=1) % 2
            albedo[m] = col * np.where(cells == 0, 1.0, 0.7)[:, None]
        normal[m] = nrm
    hit = which != -1
    if hit.any():
        ph = p[hit] + normal[hit] * 1e-3
        lit = ~_occluded(ph, np.broadcast_to(_LIGHT, ph.shape).copy(), objs)
        lam = np.clip(normal[hit] @ _LIGHT, 0.0, 1.0) * lit
        shaded = albedo[hit] * (0.35 + 0.65 * lam)[:, None]
        # Fade distant ground into the horizon colour to avoid checker aliasing.
        fade = np.clip((best[hit] - 8.0) / 6.0, 0.0, 1.0)[:, None]
        rgb[hit] = (1 - fade) * shaded + fade * rgb[hit]
    return rgb


def look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """OpenCV camera-to-world (z forward, y down) at ``eye`` looking at ``target``, z up."""
    f = target - eye
    f = f / np.linalg.norm(f)
    r = np.cross(f, [0.0, 0.0, 1.0])
    r = r / np.linalg.norm(r)
    dn = np.cross(f, r)
    c2w = np.eye(4)
    c2w[:3, 0], c2w[:3, 1], c2w[:3, 2], c2w[:3, 3] = r, dn, f, eye
    return c2w


def arc_cameras(n_frames: int) -> np.ndarray:
    """``(n, 4, 4)`` OpenCV c2w on a 140-degree arc, 4.5 m out, looking at the objects."""
    az = np.radians(np.linspace(-70.0, 70.0, n_frames))
    height = 2.0 + 0.4 * np.sin(np.linspace(0.0, np.pi, n_frames))
    target = np.array([0.0, 0.0, 0.3])
    return np.stack(
        [
            look_at(np.array([4.5 * np.sin(a), -4.5 * np.cos(a), z]), target)
            for a, z in zip(az, height, strict=True)
        ]
    )


def render(
    c2w: np.ndarray,
    K: np.ndarray,
    size: tuple[int, int],
    objs: list[SceneObject],
    cell_gain: np.ndarray,
    supersample: int = 2,
) -> np.ndarray:
    """``uint8 (H, W, 3)`` image of the scene from an OpenCV camera (pixel-corner K)."""
    w, h = size
    s = supersample
    sub = (np.arange(s) + 0.5) / s
    us = (np.arange(w)[:, None] + sub[None, :]).reshape(-1)
    vs = (np.arange(h)[:, None] + sub[None, :]).reshape(-1)
    uu, vv = np.meshgrid(us, vs)  # (h*s, w*s)
    pix = np.stack([uu.ravel(), vv.ravel(), np.ones(uu.size)], axis=1)
    d_cam = pix @ np.linalg.inv(K).T
    d = d_cam @ c2w[:3, :3].T
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    o = np.broadcast_to(c2w[:3, 3], d.shape).copy()
    rgb = _shade(o, d, objs, cell_gain).reshape(h, s, w, s, 3).mean(axis=(1, 3))
    return np.clip(rgb * 255.0 + 0.5, 0, 255).astype(np.uint8)


def make_synthetic_scene(
    out_dir: str | Path,
    *,
    n_frames: int = 24,
    size: tuple[int, int] = (160, 120),
    seed: int = 0,
) -> Path:
    """Render the synthetic scene into ``out_dir`` (created) and return ``out_dir``.

    Args:
        out_dir: Output folder; existing ``frame_*.png`` and ``transforms.json`` are replaced.
        n_frames: Number of views (>= 2).
        size: Image size ``(width, height)``, each at least 16.
        seed: Layout and texture seed.

    Returns:
        The folder, ready for :func:`conmax3d.sources.open_source`.
    """
    from PIL import Image

    n_frames = check_int("n_frames", n_frames, low=2)
    w = check_int("size[0]", size[0], low=16)
    h = check_int("size[1]", size[1], low=16)
    seed = check_int("seed", seed)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    objs = scene_objects(seed)
    cell_gain = np.random.default_rng(seed + 1).uniform(0.8, 1.15, size=(37, 41))
    fx = 0.5 * w / np.tan(np.radians(55.0) / 2)  # 55-degree horizontal field of view
    K = np.array([[fx, 0.0, w / 2], [0.0, fx, h / 2], [0.0, 0.0, 1.0]])
    cams = arc_cameras(n_frames)
    gl_from_cv = np.diag([1.0, -1.0, -1.0, 1.0])
    frames = []
    for i, c2w in enumerate(cams):
        name = f"frame_{i:04d}.png"
        Image.fromarray(render(c2w, K, (w, h), objs, cell_gain)).save(out / name)
        frames.append({"file_path": name, "transform_matrix": (c2w @ gl_from_cv).tolist()})
    meta = {
        "camera_model": "PINHOLE",
        "fl_x": fx,
        "fl_y": fx,
        "cx": w / 2,
        "cy": h / 2,
        "w": w,
        "h": h,
        "conmax3d_synthetic": {
            "version": SYNTHETIC_VERSION,
            "seed": seed,
            "n_frames": n_frames,
            "objects": [asdict(o) for o in objs],
        },
        "frames": frames,
    }
    (out / "transforms.json").write_text(json.dumps(meta, indent=1))
    return out


#: The README's demo scene: big enough for readable figures, small enough to render in
#: seconds.
DEMO_SIZE = (256, 192)
DEMO_FRAMES = 24


def default_demo_dir(cache_dir: str | Path | None = None) -> Path:
    """The default demo scene under the cache folder, generated on first use."""
    root = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    target = root / "demo" / f"synthetic-v{SYNTHETIC_VERSION}-{DEMO_SIZE[0]}x{DEMO_SIZE[1]}"
    if (target / "transforms.json").is_file():
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=target.parent, prefix=".synthetic-"))
    try:
        make_synthetic_scene(tmp, n_frames=DEMO_FRAMES, size=DEMO_SIZE)
        os.rename(tmp, target)
    except OSError:
        shutil.rmtree(tmp, ignore_errors=True)
        if not (target / "transforms.json").is_file():
            raise
    log.info("generated the demo scene in %s", target)
    return target


@SOURCES.register("synthetic")
def open_synthetic(
    path: str | Path | None = None,
    *,
    long_side: int | None = 504,
    transforms: str | Path | None = None,
    cache_dir: str | Path | None = None,
    progress: ProgressCallback | None = None,
) -> FrameSet:
    """Open a synthetic scene folder, or the default demo scene when ``path`` is None.

    Args:
        path: A folder written by :func:`make_synthetic_scene`; None: :func:`default_demo_dir`.
        long_side: Working resolution (see :func:`conmax3d.sources.nerfstudio.open_nerfstudio`).
        transforms: Which json to read.
        cache_dir: Cache root holding the demo scene.
        progress: Progress callback.
    """
    from conmax3d.sources.nerfstudio import open_nerfstudio

    folder = default_demo_dir(cache_dir) if path is None else Path(path)
    return open_nerfstudio(folder, long_side=long_side, transforms=transforms, progress=progress)
