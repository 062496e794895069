"""Capture stress variants of a benchmark pool, built from the real frames.

Each variant is a pure, seeded function of the pool (:class:`StressPool`: the frames that
selectors may pick, in capture order, with their names and cameras) that returns a new
pool; the test views are never touched, so every variant is scored against the clean
originals. What each one stands for, and how exactly it is made, is in docs/benchmarks.md
("Protocol"); in short:

* ``pause``: the operator stops; a few short stretches are held for many frames, each copy
  with fresh sensor-like noise and a JPEG re-encoding, keeping the stretch's cameras.
* ``blur``: a fraction of the frames is smeared by a linear motion kernel along the
  frame's own image motion (:mod:`conmax3d.features.motion`), cameras kept.
* ``exposure``: a fraction of the frames is brightened or darkened by 0.5-1 stop in
  linear light (and clipped, as a sensor saturates), cameras kept.

Blur and exposure work in linear light (sRGB decoded with a 2.2 power law) because motion
blur integrates radiance and exposure scales it.
"""

from __future__ import annotations

import io
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from conmax3d.errors import InputError, check_choice, check_float, check_int

#: ``variant name -> function(pool, seed) -> pool``; "clean" is the identity.
VARIANTS = ("clean", "pause", "blur", "exposure")

_GAMMA = 2.2


@dataclass(frozen=True)
class StressPool:
    """Frames a selector may pick, in capture order.

    Attributes:
        images: ``uint8 (n, H, W, 3)``.
        names: Frame names; a copy made by a variant gets ``<stem>~<variant><j>.png``.
        c2w: ``(n, 4, 4)`` cameras (None: pose-free), copied with their frames.
        K: ``(n, 3, 3)`` intrinsics, or None.
        source: ``(n,)`` index, in the clean pool, of the frame each one was made from.
        changed: ``(n,)`` whether the variant altered (or made) the frame.
    """

    images: np.ndarray
    names: list[str]
    c2w: np.ndarray | None = None
    K: np.ndarray | None = None
    source: np.ndarray | None = None
    changed: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = len(self.images)
        if len(self.names) != n:
            raise ValueError("one name per image")
        for arr in (self.c2w, self.K, self.source, self.changed):
            if arr is not None and len(arr) != n:
                raise ValueError("one camera, source and flag per image")
        if self.source is None:
            object.__setattr__(self, "source", np.arange(n))
        if self.changed is None:
            object.__setattr__(self, "changed", np.zeros(n, dtype=bool))

    def take(self, order: np.ndarray, images: np.ndarray, changed: np.ndarray) -> StressPool:
        """A pool of ``images`` made from frames ``order`` of this one (names, cameras)."""
        sub = None if self.c2w is None else self.c2w[order]
        k = None if self.K is None else self.K[order]
        assert self.source is not None
        return replace(
            self,
            images=images,
            names=[self.names[i] for i in order],
            c2w=sub,
            K=k,
            source=self.source[order],
            changed=changed,
        )


def _to_linear(img: np.ndarray) -> np.ndarray:
    return (np.asarray(img, dtype=np.float64) / 255.0) ** _GAMMA


def _to_srgb(lin: np.ndarray) -> np.ndarray:
    return (np.clip(lin, 0.0, 1.0) ** (1.0 / _GAMMA) * 255.0 + 0.5).astype(np.uint8)


def sensor_noise(
    img: np.ndarray, rng: np.random.Generator, read: float = 2.0, shot: float = 0.06
) -> np.ndarray:
    """Add Poisson-Gaussian-like noise: variance ``read**2 + shot * value`` (in 8-bit DN)."""
    x = np.asarray(img, dtype=np.float64)
    sigma = np.sqrt(read**2 + shot * x)
    return np.clip(x + rng.normal(size=x.shape) * sigma + 0.5, 0, 255).astype(np.uint8)


def jpeg_roundtrip(img: np.ndarray, quality: int = 90) -> np.ndarray:
    """Encode as JPEG at ``quality`` (Pillow, 4:2:0) and decode again."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.asarray(img, dtype=np.uint8)).save(buf, format="JPEG", quality=quality)
    buf.seek(0)
    return np.asarray(Image.open(buf).convert("RGB"))


def pause(
    pool: StressPool,
    seed: int,
    *,
    n_pauses: int = 3,
    stretch: int = 3,
    hold: float = 0.1,
    jpeg_quality: int = 90,
) -> StressPool:
    """The operator stops ``n_pauses`` times: each time a stretch is held for many frames.

    ``n_pauses`` non-overlapping stretches of ``stretch`` consecutive frames are drawn
    (seeded). After each stretch, ``max(1, round(hold * n))`` copies are inserted, cycling
    through the stretch's frames; every copy gets :func:`sensor_noise` and a
    :func:`jpeg_roundtrip`, and the camera of the frame it copies.
    """
    n = len(pool.images)
    check_int("n_pauses", n_pauses, low=1)
    check_int("stretch", stretch, low=1)
    check_float("hold", hold, low=0.0, low_open=True)
    if n < n_pauses * stretch:
        raise InputError(
            f"a pool of {n} frames is too small for the pause variant "
            f"({n_pauses} stretches of {stretch} frames); use a larger scene"
        )
    rng = np.random.default_rng(seed)
    # Non-overlapping stretches: draw n_pauses starts among n - n_pauses*(stretch-1) slots.
    slots = n - n_pauses * (stretch - 1)
    starts = np.sort(rng.choice(slots, n_pauses, replace=False)) + np.arange(n_pauses) * (
        stretch - 1
    )
    copies = max(1, round(hold * n))
    order: list[int] = []
    images: list[np.ndarray] = []
    changed: list[bool] = []
    names: list[str] = []
    ends = {int(s) + stretch - 1: int(s) for s in starts}
    for i in range(n):
        order.append(i)
        images.append(pool.images[i])
        changed.append(bool(pool.changed[i]) if pool.changed is not None else False)
        names.append(pool.names[i])
        if i in ends:
            s = ends[i]
            for j in range(copies):
                src = s + j % stretch
                order.append(src)
                images.append(jpeg_roundtrip(sensor_noise(pool.images[src], rng), jpeg_quality))
                changed.append(True)
                stem = pool.names[src].rsplit(".", 1)[0]
                names.append(f"{stem}~pause{j:03d}.png")
    out = pool.take(np.asarray(order), np.stack(images), np.asarray(changed))
    return replace(out, names=names)


def line_kernel(length: float, angle: float) -> np.ndarray:
    """Normalised linear motion kernel: a segment of ``length`` pixels at ``angle`` (radians,
    image axes: 0 along +x, pi/2 along +y), anti-aliased by bilinear splatting of dense
    samples; odd square shape, centred."""
    length = max(1.0, float(length))
    r = int(np.ceil(length / 2)) + 1
    k = np.zeros((2 * r + 1, 2 * r + 1))
    ts = np.linspace(-length / 2, length / 2, max(2, int(np.ceil(length * 8))))
    xs, ys = r + ts * np.cos(angle), r + ts * np.sin(angle)
    x0, y0 = np.floor(xs).astype(int), np.floor(ys).astype(int)
    fx, fy = xs - x0, ys - y0
    for dy, dx, wgt in (
        (0, 0, (1 - fx) * (1 - fy)),
        (0, 1, fx * (1 - fy)),
        (1, 0, (1 - fx) * fy),
        (1, 1, fx * fy),
    ):
        np.add.at(k, (y0 + dy, x0 + dx), wgt)
    return k / k.sum()


def motion_directions(images: np.ndarray) -> np.ndarray:
    """``(n,)`` angle of each frame's image motion (:mod:`conmax3d.features.motion`);
    frames that do not move get 0 (horizontal)."""
    from conmax3d.features.motion import frame_motion_vectors, grey_thumbnail, step_motion

    if len(images) < 2:
        return np.zeros(len(images))
    v = frame_motion_vectors(step_motion(np.stack([grey_thumbnail(im) for im in images])))
    still = np.hypot(v[:, 0], v[:, 1]) < 1e-9
    return np.where(still, 0.0, np.arctan2(v[:, 1], v[:, 0]))


def motion_blur(img: np.ndarray, length: float, angle: float) -> np.ndarray:
    """Blur ``img`` in linear light by :func:`line_kernel` (edges reflected)."""
    from scipy import ndimage

    lin = _to_linear(img)
    k = line_kernel(length, angle)
    out = np.stack([ndimage.convolve(lin[..., c], k, mode="reflect") for c in range(3)], -1)
    return _to_srgb(out)


def _chosen(n: int, fraction: float, rng: np.random.Generator) -> np.ndarray:
    m = round(fraction * n)
    return np.sort(rng.choice(n, m, replace=False)) if m else np.zeros(0, dtype=int)


def _alter(
    pool: StressPool, chosen: np.ndarray, make: Callable[[int, np.ndarray], np.ndarray]
) -> StressPool:
    """The pool with frame ``chosen[j]`` replaced by ``make(j, frame)``, flagged as changed."""
    images = pool.images.copy()
    changed = np.array(pool.changed, dtype=bool, copy=True)
    for j, i in enumerate(chosen):
        images[i] = make(j, pool.images[i])
        changed[i] = True
    return pool.take(np.arange(len(images)), images, changed)


def blur(
    pool: StressPool,
    seed: int,
    *,
    fraction: float = 0.3,
    length: tuple[float, float] = (0.01, 0.03),
) -> StressPool:
    """Blur ``round(fraction * n)`` frames (seeded) along their own image motion.

    Each chosen frame gets a :func:`line_kernel` of length ``U(length) * W`` pixels
    (uniform, seeded), along the direction of its image motion in the clean pool
    (:func:`motion_directions`).
    """
    check_float("fraction", fraction, low=0.0, high=1.0)
    n, _, w = pool.images.shape[:3]
    rng = np.random.default_rng(seed)
    chosen = _chosen(n, fraction, rng)
    lengths = rng.uniform(*length, size=len(chosen)) * w
    angles = motion_directions(pool.images)
    return _alter(pool, chosen, lambda j, img: motion_blur(img, lengths[j], angles[chosen[j]]))


def expose(img: np.ndarray, stops: float) -> np.ndarray:
    """Scale ``img``'s linear light by ``2 ** stops`` and clip."""
    return _to_srgb(_to_linear(img) * 2.0**stops)


def exposure(
    pool: StressPool,
    seed: int,
    *,
    fraction: float = 0.3,
    stops: tuple[float, float] = (0.5, 1.0),
) -> StressPool:
    """Brighten or darken ``round(fraction * n)`` frames (seeded) by ``U(stops)`` stops, the
    sign drawn with equal odds."""
    check_float("fraction", fraction, low=0.0, high=1.0)
    n = len(pool.images)
    rng = np.random.default_rng(seed)
    chosen = _chosen(n, fraction, rng)
    amount = rng.uniform(*stops, size=len(chosen)) * rng.choice([-1.0, 1.0], size=len(chosen))
    return _alter(pool, chosen, lambda j, img: expose(img, amount[j]))


def _clean(pool: StressPool, seed: int) -> StressPool:
    return pool


_FUNCTIONS: dict[str, Callable[[StressPool, int], StressPool]] = {
    "clean": _clean,
    "pause": pause,
    "blur": blur,
    "exposure": exposure,
}


def apply_variant(variant: str, pool: StressPool, seed: int) -> StressPool:
    """The pool under ``variant`` (one of :data:`VARIANTS`), with its default settings."""
    check_choice("variant", variant, VARIANTS)
    return _FUNCTIONS[variant](pool, seed)


#: The shared scenes' image folders (relative to the shared data) that
#: :func:`write_blurred_pool` makes half-blurred pools of.
BLUR_SCENES = {
    "fern": "nerf_llff_data/fern/images_8",
    "flower": "nerf_llff_data/flower/images_8",
    "horns": "nerf_llff_data/horns/images_8",
    "fox": "instant_ngp/fox/images_2",
    "dtu24": "dtu/scan24/images_504x378",
    "beer": "handheld_yhuoyuh/beer/images_2",
    "bonsai": "mipnerf360/bonsai/images",
    "redkitchen": "7scenes/redkitchen/images",
    "room": "handheld_stam21/room/images",
}


def write_blurred_pool(
    src: Path, out: Path, seed: int = 0, *, pool: int = 64, long_side: int = 504
) -> set[int]:
    """Write ``src``'s images (at most ``pool``, evenly spaced, long side at most
    ``long_side``) into ``out`` as PNGs, half of them, chosen at random (seeded), smeared by
    a linear motion blur of 3-5 % of the width in a random direction: the half-blurred pools
    the default must refuse (tests/selectors/test_conmax3d_blur.py, scripts/blur_picks.py).

    Returns:
        The positions of the blurred frames.
    """
    from PIL import Image

    names = sorted(p for p in src.iterdir() if p.suffix.lower() in (".png", ".jpg", ".jpeg"))
    m = min(pool, len(names))
    names = [names[int(i * len(names) / m)] for i in range(m)]
    rng = np.random.default_rng(seed)
    blurred = set(rng.choice(len(names), len(names) // 2, replace=False).tolist())
    out.mkdir(parents=True)
    for i, path in enumerate(names):
        with Image.open(path) as opened:
            rgb = opened.convert("RGB")
        scale = long_side / max(rgb.size)
        if scale < 1:
            size = (round(rgb.width * scale), round(rgb.height * scale))
            rgb = rgb.resize(size, Image.Resampling.LANCZOS)
        img = np.asarray(rgb)
        if i in blurred:
            img = motion_blur(img, rng.uniform(0.03, 0.05) * img.shape[1], rng.uniform(0, np.pi))
        Image.fromarray(img).save(out / f"{i:04d}.png")
    return blurred
