"""The ConMax3D levers: capture-order strata, sharpness levels, singleton outliers."""

import numpy as np
import pytest

from conmax3d.coverage.coverage import concept_elements
from conmax3d.coverage.quality import local_sharpness, quality_elements, sharpness_levels
from conmax3d.errors import UsageError
from conmax3d.selectors.conmax3d_concepts import (
    ConMax3DConcepts,
    select_by_coverage,
    singleton_outliers,
)
from conmax3d.selectors.greedy import coverage_total, greedy_lazy, greedy_naive
from conmax3d.selectors.windows import even_windows
from tests.coverage.test_coverage import table


def test_singleton_outliers_exact():
    assert singleton_outliers(np.array([0, -1, 1, -1])).tolist() == [0, 2, 1, 3]
    assert singleton_outliers(np.array([-1, -1])).tolist() == [0, 1]
    assert singleton_outliers(np.array([], dtype=int)).tolist() == []


def test_quality_elements_exact():
    # one concept, 2 cells; frame 0 sharp on cell 0 (level 2), frame 1 sharp on cell 1
    items = [np.array([0, 1]), np.array([0, 1])]
    levels = np.array([[[2, 0]], [[1, 2]]])
    q, n_q = quality_elements(items, 2, 2, levels, 2)
    assert n_q == 4
    assert q[0].tolist() == [0, 1]  # cell 0 at levels 1 and 2
    assert q[1].tolist() == [0, 2, 3]  # cell 0 at level 1, cell 1 at levels 1 and 2
    # frame 1 still gains cell 1's levels after frame 0: sharpness is rewarded
    assert coverage_total(q, n_q, [0, 1]) - coverage_total(q, n_q, [0]) == 2


def test_local_sharpness_is_lower_on_a_blurred_frame():
    from scipy import ndimage

    rng = np.random.default_rng(0)
    sharp = (rng.random((24, 32, 3)) * 255).astype(np.uint8)
    blurred = ndimage.gaussian_filter(sharp.astype(float), (2, 2, 0)).astype(np.uint8)
    s = local_sharpness(np.stack([sharp, blurred]))
    assert s.shape == (2, 24, 32)
    assert s[0].mean() > 3 * s[1].mean()
    lv = sharpness_levels(s)
    assert lv[0].mean() > lv[1].mean()
    assert lv.min() >= 0 and lv.max() <= 3


def random_table(rng, n, s=40, hw=(6, 8), thumbs=True):
    frames = np.sort(rng.integers(0, n, s))
    labels = rng.integers(-1, 4, s)
    bms = rng.random((s, *hw)) < 0.3
    t = table(frames, bms, n)
    if thumbs:
        t.thumbs = (rng.random((n, *hw, 3)) * 255).astype(np.uint8)
    return t, labels


@pytest.mark.parametrize("seed", range(8))
def test_strata_give_one_pick_per_window(seed):
    rng = np.random.default_rng(seed)
    n, k = 16, 4
    t, labels = random_table(rng, n)
    pool = [i for i in range(n) if i % 5]
    res, order = select_by_coverage(t, labels, frames_n=n, k=k, pool=pool, strata=k)
    windows = even_windows(pool, k)
    picked = [p.index for p in res.picks if not p.filled]
    hit = [sum(i in w for i in picked) for w in windows]
    assert max(hit) <= 1
    # the curve goes on past k and ends with everything the pool covers
    assert res.curve is not None and res.curve[-1] == pytest.approx(1.0)
    assert order[: len(picked)] == picked
    # the same picks as the reference partition-matroid greedy
    items, n_el = concept_elements(t.frame, labels, t.bits, t.n_pix, n)
    groups = -1 - np.arange(n)
    for g, w in enumerate(windows):
        groups[w] = g
    ref = [s.item for s in greedy_naive(items, n_el, k, candidates=pool, groups=groups)]
    assert picked == ref


@pytest.mark.parametrize("seed", range(6))
def test_sharpness_objective_is_greedy_on_the_combined_coverage(seed):
    rng = np.random.default_rng(50 + seed)
    n, k = 10, 3
    t, labels = random_table(rng, n)
    res, _ = select_by_coverage(t, labels, frames_n=n, k=k, pool=list(range(n)), sharpness=1.0)
    items, n_el = concept_elements(t.frame, labels, t.bits, t.n_pix, n)
    pool_total = np.unique(np.concatenate(items)).size
    levels = sharpness_levels(local_sharpness(t.thumbs))
    q, n_q = quality_elements(items, n_el, t.n_pix, levels, 3)
    comb = [np.concatenate([a, b + n_el]) for a, b in zip(items, q, strict=True)]
    w = np.concatenate([np.full(n_el, 1 / pool_total), np.full(n_q, 1 / (3 * pool_total))])
    ref = [s.item for s in greedy_naive(comb, n_el + n_q, k, weights=w)]
    assert [p.index for p in res.picks if not p.filled] == ref
    assert ref == [s.item for s in greedy_lazy(comb, n_el + n_q, k, weights=w)]


@pytest.mark.parametrize("seed", range(6))
def test_first_ends_forces_both_ends_then_greedy_on_the_rest(seed):
    rng = np.random.default_rng(70 + seed)
    n, k = 14, 5
    t, labels = random_table(rng, n)
    pool = [i for i in range(n) if i % 4]  # 1 .. 13
    res, order = select_by_coverage(t, labels, frames_n=n, k=k, pool=pool, first="ends")
    picked = [p.index for p in res.picks if not p.filled]
    assert picked[:2] == [1, 13]
    # Reference: the naive greedy with the two ends' elements already covered.
    items, n_el = concept_elements(t.frame, labels, t.bits, t.n_pix, n)
    covered = np.zeros(n_el, dtype=bool)
    covered[np.concatenate([items[1], items[13]])] = True
    rest = [a[~covered[a]] for a in items]
    ref = [s.item for s in greedy_naive(rest, n_el, k - 2, candidates=pool[1:-1])]
    assert picked[2:] == ref
    # Gains are marginal concept pixels: they add up to the covered total.
    union = np.unique(np.concatenate([items[i] for i in picked])).size
    assert sum(p.gain for p in res.picks) == union
    assert order[: len(picked)] == picked
    # k = 1 takes the first end only; strata keep one pick per window with the ends in.
    one, _ = select_by_coverage(t, labels, frames_n=n, k=1, pool=pool, first="ends")
    assert one.indices == [1]
    st, _ = select_by_coverage(t, labels, frames_n=n, k=3, pool=pool, first="ends", strata=3)
    hit = [sum(i in w for i in st.indices) for w in even_windows(pool, 3)]
    assert st.indices[:2] == [1, 13] and hit == [1, 1, 1]


def test_lever_parameters_are_validated():
    with pytest.raises(UsageError, match="strata"):
        ConMax3DConcepts(strata="time")
    with pytest.raises(UsageError, match="first"):
        ConMax3DConcepts(first="seed")
    with pytest.raises(UsageError, match="outliers"):
        ConMax3DConcepts(outliers="keep")
    with pytest.raises(UsageError, match="sharpness"):
        ConMax3DConcepts(sharpness=-1.0)
