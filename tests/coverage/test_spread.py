"""The appearance-representation term and its combination with concept coverage."""

import numpy as np

from conmax3d.coverage.spread import appearance_descriptors, representation_elements
from conmax3d.selectors.greedy import coverage_total, greedy_lazy, greedy_naive


def path_descriptors(n, dim=64, seed=0):
    # Frames along a path: each is a smooth drift of the previous one.
    rng = np.random.default_rng(seed)
    steps = rng.normal(size=(n, dim)) * 0.3
    x = np.cumsum(steps, axis=0) + rng.normal(size=dim) * 3
    x -= x.mean(axis=1, keepdims=True)
    return x / np.linalg.norm(x, axis=1, keepdims=True)


def test_every_frame_covers_itself_at_every_level():
    d = path_descriptors(12)
    items, n_el = representation_elements(d, quantiles=(0.5, 0.9))
    assert n_el == 24
    for s, it in enumerate(items):
        assert {2 * s, 2 * s + 1} <= set(it.tolist())
    # all frames together cover everything
    assert coverage_total(items, n_el, list(range(12))) == n_el


def test_representation_spreads_picks_along_the_path():
    d = path_descriptors(40)
    items, n_el = representation_elements(d)
    picks = [s.item for s in greedy_lazy(items, n_el, 4)]
    assert [s.item for s in greedy_naive(items, n_el, 4)] == picks
    # four picks on a 40-frame path: no two within 4 frames of each other
    gaps = np.diff(sorted(picks))
    assert gaps.min() >= 4, picks


def test_appearance_descriptors_are_unit_and_shift_sensitive():
    rng = np.random.default_rng(0)
    base = (rng.random((1, 96, 128, 3)) * 255).astype(np.uint8)
    shifted = np.roll(base, 16, axis=2)
    d = appearance_descriptors(np.concatenate([base, base, shifted]))
    assert np.allclose(np.linalg.norm(d, axis=1), 1)
    assert d[0] @ d[1] > 0.999 and d[0] @ d[2] < 0.9


def test_descriptors_by_blocks_equal_the_whole_set_at_once():
    # The blocks change where the float64 copy lives, not a single number.
    rng = np.random.default_rng(3)
    thumbs = (rng.random((150, 71, 126, 3)) * 255).astype(np.uint8)
    grey = thumbs[:, :69, :126].astype(np.float64).mean(axis=3)
    small = grey.reshape(150, 23, 3, 42, 3).mean(axis=(2, 4)).reshape(150, -1)
    small -= small.mean(axis=1, keepdims=True)
    ref = small / np.maximum(np.linalg.norm(small, axis=1, keepdims=True), 1e-12)
    out = appearance_descriptors(thumbs, size=(42, 23))
    assert out.shape == (150, 42 * 23)
    assert np.array_equal(out, ref)
