"""The default refuses blurred frames: on a pool of every shared scene with half its frames
strongly blurred at random, at most 1 of 10 picks is blurred (uniform takes about half)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import conmax3d
from conmax3d.bench.harness.stress import motion_blur

#: Image folders of the shared scenes (subsampled evenly to at most :data:`POOL` frames).
SCENES = {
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
POOL = 64
LONG_SIDE = 504


def blurred_pool(src: Path, out: Path, seed: int = 0) -> set[int]:
    """Writes ``src``'s frames (at most :data:`POOL`, evenly spaced, long side at most
    :data:`LONG_SIDE`) into ``out``, half of them, chosen at random, smeared by a linear
    motion blur of 3-5 % of the width in a random direction; returns the blurred ones."""
    names = sorted(p for p in src.iterdir() if p.suffix.lower() in (".png", ".jpg", ".jpeg"))
    m = min(POOL, len(names))
    names = [names[int(i * len(names) / m)] for i in range(m)]
    rng = np.random.default_rng(seed)
    blurred = set(rng.choice(len(names), len(names) // 2, replace=False).tolist())
    out.mkdir(parents=True)
    for i, path in enumerate(names):
        with Image.open(path) as im:
            im = im.convert("RGB")
            scale = LONG_SIDE / max(im.size)
            if scale < 1:
                im = im.resize((round(im.width * scale), round(im.height * scale)), Image.LANCZOS)
            img = np.asarray(im)
        if i in blurred:
            img = motion_blur(img, rng.uniform(0.03, 0.05) * img.shape[1], rng.uniform(0, np.pi))
        Image.fromarray(img).save(out / f"{i:04d}.png")
    return blurred


@pytest.mark.slow
@pytest.mark.parametrize("scene", list(SCENES))
def test_at_most_one_blurred_pick_in_ten(scene, shared_data, tmp_path):
    src = shared_data / SCENES[scene]
    if not src.is_dir():
        pytest.skip(f"{src} not found")
    blurred = blurred_pool(src, tmp_path / "pool")
    sel = conmax3d.select(tmp_path / "pool", k=10, cache_dir=tmp_path / "cache")
    taken = sorted(blurred & set(sel.indices))
    assert len(taken) <= 1, f"{scene}: blurred picks {taken} of {sel.indices}"
