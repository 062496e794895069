"""The pose-free viewpoint term: exact cases, engine agreement, pause and quality behaviour."""

import numpy as np
import pytest

from conmax3d.coverage.viewpoint import (
    appearance_distances,
    best_of_neighbours,
    duplicate_groups,
    frame_weights,
    motion_distances,
    quality_levels,
    quantile_unit,
    viewpoint_elements,
)
from conmax3d.selectors.greedy import coverage_total, greedy_lazy, greedy_naive


def test_viewpoint_elements_exact():
    # 3 frames at motion 0, 1, 2; k = 1, extent 2: radii 0.5, 1, 2
    d = motion_distances(np.array([0.0, 1.0, 2.0]))
    w = np.full(3, 1 / 3)
    items, n, ew = viewpoint_elements(
        d, 1, w, np.zeros(3, np.int64), radii=(0.25, 0.5, 1.0), n_quality=1
    )
    assert n == 9
    assert ew.sum() == pytest.approx(1.0)
    # element j * 3 + l: frame 1 is within 1 of frames 0 and 2 (radii 1, 2), 0 of itself
    assert items[1].tolist() == [1, 2, 3, 4, 5, 7, 8]
    assert items[0].tolist() == [0, 1, 2, 4, 5, 8]
    # the middle frame is the 1-median: greedy picks it first
    assert greedy_lazy(items, n, 1, weights=ew)[0].item == 1


def test_quality_levels_make_a_sharp_neighbour_win():
    # frames 0 and 1 at the same viewpoint, frame 0 blurred (quality 0.3), 1 sharp
    d = motion_distances(np.array([0.0, 0.0, 1.0, 2.0]))
    lv = quality_levels(np.array([0.3, 0.95, 1.0, 1.0]))
    assert lv.tolist() == [0, 2, 2, 2]
    w = np.full(4, 0.25)
    items, n, ew = viewpoint_elements(d, 2, w, lv)
    assert coverage_total(items, n, [1], ew) > coverage_total(items, n, [0], ew)
    picks = [s.item for s in greedy_lazy(items, n, 2, weights=ew)]
    assert 0 not in picks


def test_a_pause_weighs_nothing_and_is_one_group():
    # motion 0..5 with a pause of 20 frames at 2
    m = np.concatenate([[0.0, 1.0], np.full(20, 2.0), [3.0, 4.0, 5.0]])
    d = motion_distances(m)
    g = duplicate_groups(d, 1e-9, ordered=True)
    assert len(np.unique(g)) == 6
    w = frame_weights(d, g, ordered=True)
    assert w.sum() == pytest.approx(1.0)
    assert w[2:22].sum() == pytest.approx(w[1])  # the pause counts like one frame
    items, n, ew = viewpoint_elements(d, 3, w, np.zeros(len(m), np.int64))
    picks = [s.item for s in greedy_lazy(items, n, 3, weights=ew, groups=g)]
    assert sum(2 <= p < 22 for p in picks) <= 1


def test_unordered_weights_share_a_duplicate_group():
    rng = np.random.default_rng(0)
    desc = rng.normal(size=(5, 16))
    desc = np.concatenate([desc, desc[:1], desc[:1]])
    desc /= np.linalg.norm(desc, axis=1, keepdims=True)
    d = appearance_distances(desc)
    g = duplicate_groups(d, 1e-6, ordered=False)
    assert g[0] == g[5] == g[6] and len(np.unique(g)) == 5
    w = frame_weights(d, g, ordered=False)
    assert w[[0, 5, 6]].sum() == pytest.approx(w[1])


@pytest.mark.parametrize("seed", range(6))
def test_lazy_matches_naive_on_viewpoint_terms(seed):
    rng = np.random.default_rng(seed)
    m = np.cumsum(rng.exponential(1.0, 30) * (rng.random(30) > 0.3))
    d = motion_distances(m)
    g = duplicate_groups(d, 0.05, ordered=True)
    w = frame_weights(d, g, ordered=True)
    items, n, ew = viewpoint_elements(d, 5, w, quality_levels(rng.random(30)))
    for groups in (None, g):
        naive = greedy_naive(items, n, 8, weights=ew, groups=groups)
        lazy = greedy_lazy(items, n, 8, weights=ew, groups=groups)
        assert [s.item for s in lazy] == [s.item for s in naive]
        assert np.allclose([s.gain for s in lazy], [s.gain for s in naive])


def test_picks_spread_along_the_motion_coordinate():
    # frames dense at the start (slow walk), sparse after: picks follow motion, not count
    m = np.concatenate([np.linspace(0, 1, 60), np.linspace(1.1, 10, 40)])
    d = motion_distances(m)
    g = np.arange(len(m))
    items, n, ew = viewpoint_elements(d, 5, frame_weights(d, g, True), np.zeros(100, np.int64))
    picks = sorted(s.item for s in greedy_lazy(items, n, 5, weights=ew))
    assert sum(p < 60 for p in picks) <= 1


def test_quantile_unit_is_extent_over_k_on_an_even_path():
    d = motion_distances(np.arange(201, dtype=float))
    assert quantile_unit(d, 10) == pytest.approx(200 / 10, rel=0.06)
    assert quantile_unit(d[:1, :1], 10) == 0.0


def _path_with_ties(seed: int, n: int = 80) -> np.ndarray:
    """A motion coordinate with exact ties (pauses) and uneven steps."""
    rng = np.random.default_rng(seed)
    steps = rng.exponential(1.0, n - 1) * (rng.random(n - 1) > 0.35)
    return np.concatenate([[0.0], np.cumsum(steps)])


@pytest.mark.parametrize("seed", range(5))
def test_path_functions_equal_the_dense_ones(seed):
    from conmax3d.coverage.viewpoint import (
        path_duplicate_groups,
        path_elements,
        path_frame_weights,
        path_neighbours,
        path_steps,
    )

    m = _path_with_ties(seed)
    d = motion_distances(m)
    assert np.array_equal(path_steps(m), np.diag(d, 1))
    eps = 0.25 * float(np.median(np.diag(d, 1)))
    g = duplicate_groups(d, eps, ordered=True)
    assert np.array_equal(path_duplicate_groups(m, eps), g)
    w = frame_weights(d, g, ordered=True)
    assert np.array_equal(path_frame_weights(m, g), w)
    for count in (1, 9, 40, 200):
        dense = np.argsort(d, axis=1, kind="stable")[:, :count]
        assert np.array_equal(np.stack(path_neighbours(m, count)), dense), count
    levels = quality_levels(np.random.default_rng(seed).random(len(m)))
    for k in (1, 5, 20):
        items, n, ew = path_elements(m, k, w, levels)
        ref_items, ref_n, ref_w = viewpoint_elements(d, k, w, levels)
        assert n == ref_n and np.array_equal(ew, ref_w)
        assert all(np.array_equal(a, b) for a, b in zip(items, ref_items, strict=True))


def test_path_functions_on_a_still_capture_and_one_frame():
    from conmax3d.coverage.viewpoint import path_elements, path_frame_weights, path_neighbours

    m = np.zeros(12)  # no motion at all: every frame ties with every other
    d = motion_distances(m)
    assert np.array_equal(
        np.stack(path_neighbours(m, 9)), np.argsort(d, axis=1, kind="stable")[:, :9]
    )
    g = np.arange(12)
    assert np.array_equal(path_frame_weights(m, g), frame_weights(d, g, ordered=True))
    levels = np.zeros(12, np.int64)
    items, _, _ = path_elements(m, 3, path_frame_weights(m, g), levels)
    ref, _, _ = viewpoint_elements(d, 3, frame_weights(d, g, True), levels)
    assert all(np.array_equal(a, b) for a, b in zip(items, ref, strict=True))
    assert [a.tolist() for a in path_neighbours(np.zeros(1), 9)] == [[0]]


def test_path_functions_refuse_a_coordinate_that_goes_back():
    from conmax3d.coverage.viewpoint import path_neighbours

    with pytest.raises(ValueError, match="non-decreasing"):
        path_neighbours(np.array([0.0, 2.0, 1.0]), 2)


def test_blend_with_index_exact():
    from conmax3d.coverage.viewpoint import blend_with_index

    m = np.array([0.0, 1.0, 1.0, 1.0, 3.0])  # a pause at frames 1-3
    assert np.array_equal(blend_with_index(m, 0.1, 0.0), m)
    # steps 1, 0, 0, 2: three frames moved... of which two steps exceed eps
    assert np.allclose(blend_with_index(m, 0.1, 1.0), [0.0, 1.5, 1.5, 1.5, 3.0])
    assert np.allclose(blend_with_index(m, 0.1, 0.5), [0.0, 1.25, 1.25, 1.25, 3.0])
    # no motion at all: the frames that moved (none) cannot spread anything
    assert np.array_equal(blend_with_index(np.zeros(4), 0.0, 1.0), np.zeros(4))


def test_blend_with_index_keeps_a_pause_flat_and_spaces_photos_evenly():
    from conmax3d.coverage.viewpoint import blend_with_index, path_steps

    rng = np.random.default_rng(0)
    steps = rng.uniform(0.2, 2.0, 40)  # even photo steps whose image motion varies
    steps[10:20] = 0.0  # and a pause
    m = np.concatenate([[0.0], np.cumsum(steps)])
    for share in (0.25, 0.5, 1.0):
        b = blend_with_index(m, 0.05, share)
        assert np.all(np.diff(b) >= 0) and b[0] == m[0] and np.isclose(b[-1], m[-1])
        assert np.all(path_steps(b)[10:20] == 0.0)
    moving = path_steps(blend_with_index(m, 0.05, 1.0))
    moving = moving[moving > 0]
    assert np.allclose(moving, moving[0])  # index spacing: every photo step is equal


def test_best_of_neighbours_exact():
    levels = np.array([2, 0, 1, 1, 2])
    nb = [
        np.array([0, 1]),
        np.array([1, 0, 2]),
        np.array([2, 1, 3]),
        np.array([3, 4]),
        np.array([4]),
    ]
    assert best_of_neighbours(levels, nb).tolist() == [True, False, True, False, True]
