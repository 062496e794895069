"""Capture stress variants: exact small cases and properties."""

from __future__ import annotations

import numpy as np
import pytest

from conmax3d.bench.harness.stress import (
    VARIANTS,
    StressPool,
    apply_variant,
    blur,
    expose,
    exposure,
    line_kernel,
    motion_blur,
    motion_directions,
    pause,
)
from conmax3d.errors import InputError, UsageError


def textured_pool(n: int = 10, h: int = 48, w: int = 64, step: float = 2.0) -> StressPool:
    """A camera panning right over a smooth texture (content moves left)."""
    from scipy import ndimage

    tex = ndimage.gaussian_filter(np.random.default_rng(0).random((h, w + 4 * n)), 1.5)
    tex = (255 * (tex - tex.min()) / np.ptp(tex)).astype(np.uint8)
    images = np.stack(
        [np.repeat(tex[:, round(step * i) : round(step * i) + w, None], 3, 2) for i in range(n)]
    )
    c2w = np.tile(np.eye(4), (n, 1, 1))
    c2w[:, 0, 3] = np.arange(n)
    return StressPool(
        images, [f"f{i:02d}.png" for i in range(n)], c2w, np.tile(np.eye(3), (n, 1, 1))
    )


def test_line_kernel_exact() -> None:
    k = line_kernel(4.0, 0.0)
    assert k.sum() == pytest.approx(1.0)
    r = k.shape[0] // 2
    assert np.all(k[np.arange(k.shape[0]) != r] == 0)  # horizontal: the centre row only
    xs = np.arange(k.shape[1]) - r
    assert (k[r] * xs).sum() == pytest.approx(0.0, abs=1e-12)  # centred
    assert k[r] == pytest.approx(k[r, ::-1], abs=1e-12)  # symmetric
    kv = line_kernel(4.0, np.pi / 2)
    assert kv == pytest.approx(k.T, abs=1e-12)  # vertical: the transpose
    assert line_kernel(0.3, 1.0).max() == pytest.approx(line_kernel(1.0, 1.0).max())


def test_motion_blur_keeps_flat_images_and_smears_along_the_direction() -> None:
    flat = np.full((20, 20, 3), 90, np.uint8)
    assert np.array_equal(motion_blur(flat, 5, 0.3), flat)
    dot = np.zeros((21, 21, 3), np.uint8)
    dot[10, 10] = 255
    out = motion_blur(dot, 6, 0.0).astype(int)
    assert out[10, 7:14, 0].min() > 0 and out[:10, :, 0].max() == 0 and out[11:, :, 0].max() == 0


def test_exposure_exact_in_linear_light() -> None:
    img = np.array([[[100, 0, 255]]], np.uint8)
    up = expose(img, 1.0)
    assert up[0, 0, 0] == int(100 * 2 ** (1 / 2.2) + 0.5)  # 137
    assert up[0, 0, 1] == 0 and up[0, 0, 2] == 255  # black stays, white clips
    assert expose(img, -1.0)[0, 0, 2] == int(255 * 2 ** (-1 / 2.2) + 0.5)  # 185
    assert np.array_equal(expose(img, 0.0), img)


def test_blur_and_exposure_change_exactly_the_fraction() -> None:
    pool = textured_pool()
    for fn in (blur, exposure):
        out = fn(pool, 3, fraction=0.3)
        assert out.changed is not None and out.changed.sum() == 3
        same = [np.array_equal(a, b) for a, b in zip(out.images, pool.images, strict=True)]
        assert [not s for s in same] == list(out.changed)
        assert out.names == pool.names and np.array_equal(out.c2w, pool.c2w)
        again = fn(pool, 3, fraction=0.3)
        assert np.array_equal(again.images, out.images)  # seeded
        other = fn(pool, 4, fraction=0.3)
        assert not np.array_equal(other.changed, out.changed) or not np.array_equal(
            other.images, out.images
        )
    assert np.array_equal(pool.images, textured_pool().images)  # the input is not written


def test_blur_follows_the_image_motion() -> None:
    pool = textured_pool(step=3.0)
    ang = motion_directions(pool.images)
    assert np.allclose(np.cos(ang) ** 2, 1.0, atol=1e-3)  # horizontal pan
    out = blur(pool, 0, fraction=1.0, length=(0.05, 0.05))
    g = lambda a, ax: np.abs(np.diff(a[..., 0].astype(float), axis=ax)).mean()  # noqa: E731
    # Horizontal gradients lose much more than vertical ones.
    assert g(out.images, 2) / g(pool.images, 2) < 0.8 * g(out.images, 1) / g(pool.images, 1)


def test_pause_exact_layout() -> None:
    pool = textured_pool(10)
    out = pause(pool, 1, n_pauses=2, stretch=2, hold=0.3)
    assert len(out.images) == 10 + 2 * 3
    assert out.source is not None and out.changed is not None
    originals = [i for i, c in enumerate(out.changed) if not c]
    assert [int(out.source[i]) for i in originals] == list(range(10))
    assert all(np.array_equal(out.images[i], pool.images[out.source[i]]) for i in originals)
    assert len(set(out.names)) == len(out.names)
    copies = np.flatnonzero(out.changed)
    for i in copies:
        src = int(out.source[i])
        assert np.array_equal(out.c2w[i], pool.c2w[src])
        diff = np.abs(out.images[i].astype(int) - pool.images[src]).mean()
        assert 0 < diff < 6  # noisy re-encoded copies of the same view
    # Copies follow their stretch and cycle through it: sources s, s+1, s.
    runs = np.split(copies, np.flatnonzero(np.diff(copies) > 1) + 1)
    for r in runs:
        s = int(out.source[r[0]])
        assert [int(out.source[i]) for i in r] == [s, s + 1, s]
        assert int(out.source[r[0] - 1]) == s + 1  # inserted right after the stretch
    assert np.array_equal(pause(pool, 1, n_pauses=2, stretch=2, hold=0.3).images, out.images)


def test_apply_variant_names() -> None:
    pool = textured_pool(12)
    assert apply_variant("clean", pool, 0) is pool
    for v in VARIANTS[1:]:
        assert len(apply_variant(v, pool, 0).images) >= len(pool.images)
    with pytest.raises(UsageError):
        apply_variant("rain", pool, 0)
    with pytest.raises(InputError, match="too small for the pause variant"):
        apply_variant("pause", textured_pool(8), 0)
