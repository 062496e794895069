"""The greedy coverage engine: exact cases, lazy == naive, and the (1 - 1/e) floor."""

import itertools

import numpy as np
import pytest

from conmax3d.selectors.greedy import (
    coverage_total,
    farthest_fill,
    greedy_after,
    greedy_lazy,
    greedy_naive,
)


def random_instance(rng, n_items, n_elements, density):
    items = [np.flatnonzero(rng.random(n_elements) < density) for _ in range(n_items)]
    return items


def test_exact_small_case():
    items = [np.array([0, 1, 2]), np.array([2, 3]), np.array([3, 4, 5, 6]), np.array([0])]
    steps = greedy_naive(items, 7, 3)
    assert [s.item for s in steps] == [2, 0]  # then nothing is left to gain
    assert [s.gain for s in steps] == [4, 3]
    assert steps[-1].total == 7


def test_ties_go_to_lowest_index():
    items = [np.array([0, 1]), np.array([2, 3]), np.array([4, 5])]
    for fn in (greedy_naive, greedy_lazy):
        assert [s.item for s in fn(items, 6, 3)] == [0, 1, 2]


def test_candidates_restrict_the_pool():
    items = [np.array([0, 1, 2, 3]), np.array([0]), np.array([1, 2])]
    for fn in (greedy_naive, greedy_lazy):
        assert [s.item for s in fn(items, 4, 3, candidates=[1, 2])] == [2, 1]


def test_weights():
    items = [np.array([0, 1, 2]), np.array([3])]
    w = np.array([1.0, 1.0, 1.0, 10.0])
    for fn in (greedy_naive, greedy_lazy):
        assert [s.item for s in fn(items, 4, 1, weights=w)] == [1]


def test_bad_element_ids_are_rejected():
    with pytest.raises(ValueError, match="element ids"):
        greedy_lazy([np.array([5])], 3, 1)


@pytest.mark.parametrize("seed", range(40))
def test_lazy_equals_naive(seed):
    rng = np.random.default_rng(seed)
    n_items, n_el = int(rng.integers(1, 40)), int(rng.integers(1, 200))
    items = random_instance(rng, n_items, n_el, rng.uniform(0.01, 0.5))
    # Integer gains make exact ties frequent, which is what this test is about.
    k = int(rng.integers(1, n_items + 2))
    weights = None if seed % 2 else rng.integers(0, 3, n_el).astype(float)
    naive = greedy_naive(items, n_el, k, weights=weights)
    lazy = greedy_lazy(items, n_el, k, weights=weights)
    assert [(s.item, s.gain) for s in lazy] == [(s.item, s.gain) for s in naive]


@pytest.mark.parametrize("seed", range(30))
def test_greedy_within_one_minus_one_over_e_of_optimum(seed):
    rng = np.random.default_rng(100 + seed)
    n_items, n_el = int(rng.integers(3, 9)), int(rng.integers(5, 40))
    items = random_instance(rng, n_items, n_el, 0.25)
    k = int(rng.integers(1, 4))
    got = greedy_lazy(items, n_el, k)
    value = got[-1].total if got else 0.0
    best = max(coverage_total(items, n_el, c) for c in itertools.combinations(range(n_items), k))
    assert value >= (1 - 1 / np.e) * best - 1e-9
    assert value == coverage_total(items, n_el, [s.item for s in got])


@pytest.mark.parametrize("seed", range(20))
def test_objective_is_monotone_and_submodular(seed):
    rng = np.random.default_rng(200 + seed)
    items = random_instance(rng, 8, 50, 0.2)
    a = sorted(rng.choice(8, size=3, replace=False).tolist())
    b = sorted(set(a) | set(rng.choice(8, size=2, replace=False).tolist()))
    f = lambda s: coverage_total(items, 50, s)  # noqa: E731
    assert f(b) >= f(a)
    for x in set(range(8)) - set(b):
        assert f([*a, x]) - f(a) >= f([*b, x]) - f(b)


def test_farthest_fill():
    feats = np.array([[0.0], [1.0], [2.0], [10.0]])
    assert farthest_fill(feats, [0], [0, 1, 2, 3], 2) == [3, 2]
    # nearest the mean (3.25) first, then the farthest from it
    assert farthest_fill(feats, [], [0, 1, 2, 3], 2) == [2, 3]
    assert farthest_fill(feats, [0, 1, 2, 3], [0, 1, 2, 3], 2) == []


def test_groups_allow_one_pick_per_group():
    items = [np.array([0, 1, 2]), np.array([0, 1, 3]), np.array([4]), np.array([5, 6])]
    groups = [0, 0, 1, 1]
    for fn in (greedy_naive, greedy_lazy):
        steps = fn(items, 7, 4, groups=groups)
        # item 1 would add element 3 but shares group 0 with item 0; item 2 loses to 3
        assert [s.item for s in steps] == [0, 3]
        assert [s.gain for s in steps] == [3, 2]


def test_groups_must_match_items():
    with pytest.raises(ValueError, match="one group id per item"):
        greedy_lazy([np.array([0])], 1, 1, groups=[0, 1])


@pytest.mark.parametrize("seed", range(30))
def test_lazy_equals_naive_under_groups(seed):
    rng = np.random.default_rng(seed)
    items = random_instance(rng, 14, 40, 0.15)
    groups = rng.integers(0, 5, 14)
    w = rng.random(40) if seed % 2 else None
    naive = greedy_naive(items, 40, 6, weights=w, groups=groups)
    lazy = greedy_lazy(items, 40, 6, weights=w, groups=groups)
    assert [(s.item, s.gain) for s in naive] == [(s.item, s.gain) for s in lazy]
    assert len({int(groups[s.item]) for s in lazy}) == len(lazy)


@pytest.mark.parametrize("seed", range(20))
def test_grouped_greedy_is_half_of_the_constrained_optimum(seed):
    # Greedy under a partition matroid is a 1/2-approximation.
    rng = np.random.default_rng(100 + seed)
    items = random_instance(rng, 8, 20, 0.25)
    groups = np.repeat(np.arange(4), 2)
    got = coverage_total(items, 20, [s.item for s in greedy_lazy(items, 20, 4, groups=groups)])
    feasible = itertools.product(*np.split(np.arange(8), 4))
    best = max(coverage_total(items, 20, list(c)) for c in feasible)
    assert got >= 0.5 * best


def test_greedy_after_exact_small_case():
    items = [np.array([0, 1, 2]), np.array([2, 3]), np.array([3, 4, 5, 6]), np.array([0])]
    steps = greedy_after(items, 7, 3, [1])
    # Forced 1 (gain 2), then 2 gains {4, 5, 6} and 0 gains {0, 1}.
    assert [(s.item, s.gain, s.total) for s in steps] == [(1, 2, 2), (2, 3, 5), (0, 2, 7)]
    assert greedy_after(items, 7, 3, []) == greedy_lazy(items, 7, 3)
    assert [s.item for s in greedy_after(items, 7, 1, [3, 1])] == [3]  # k caps the forced


@pytest.mark.parametrize("seed", range(20))
def test_greedy_after_is_the_naive_greedy_on_the_residual(seed):
    rng = np.random.default_rng(200 + seed)
    items = random_instance(rng, 12, 40, 0.2)
    w = rng.random(40)
    groups = rng.integers(0, 6, 12) if seed % 2 else None
    forced = [int(i) for i in rng.choice(12, 2, replace=False)]
    steps = greedy_after(items, 40, 5, forced, weights=w, groups=groups)
    assert [s.item for s in steps[:2]] == forced
    covered = np.zeros(40, dtype=bool)
    for f in forced:
        covered[items[f]] = True
    used = set() if groups is None else {int(groups[f]) for f in forced}
    cands = [i for i in range(12) if i not in forced and (groups is None or groups[i] not in used)]
    residual = [a[~covered[a]] for a in items]
    ref = greedy_naive(residual, 40, 3, weights=w, candidates=cands, groups=groups)
    assert [s.item for s in steps[2:]] == [s.item for s in ref]
    assert [s.gain for s in steps[2:]] == pytest.approx([s.gain for s in ref])
    assert steps[-1].total == pytest.approx(coverage_total(items, 40, [s.item for s in steps], w))


def unsorted_instance(rng, n_items, n_elements):
    """Items as callers may pass them: any order, repeats, some empty."""
    return [rng.integers(0, n_elements, int(rng.integers(0, 30))) for _ in range(n_items)]


@pytest.mark.parametrize("seed", range(60))
def test_lazy_and_after_equal_naive_exactly_on_unsorted_items(seed):
    rng = np.random.default_rng(300 + seed)
    n_items, n_el = int(rng.integers(1, 30)), int(rng.integers(1, 120))
    items = unsorted_instance(rng, n_items, n_el)
    weights = [None, rng.integers(0, 3, n_el).astype(float), rng.random(n_el)][seed % 3]
    cands = None if seed % 4 else sorted(set(rng.integers(0, n_items, n_items).tolist()))
    groups = rng.integers(0, max(1, n_items // 2), n_items) if seed % 5 == 0 else None
    k = int(rng.integers(1, n_items + 2))
    kw = {"weights": weights, "candidates": cands, "groups": groups}
    naive = greedy_naive(items, n_el, k, **kw)
    key = lambda steps: [(s.item, s.gain, s.total) for s in steps]  # noqa: E731
    assert key(greedy_lazy(items, n_el, k, **kw)) == key(naive)
    # After forced picks: the naive greedy on the residual items, gains and totals exact.
    forced = [int(i) for i in rng.choice(n_items, min(2, n_items), replace=False)]
    steps = greedy_after(items, n_el, k, forced, **kw)
    covered = np.zeros(n_el, dtype=bool)
    total = 0.0
    for s, f in zip(steps, forced[:k], strict=False):
        a = np.unique(items[f])
        w = np.ones(n_el) if weights is None else weights
        assert (s.item, s.gain) == (f, float(w[a[~covered[a]]].sum()))
        covered[a] = True
        total += s.gain
    used = set() if groups is None else {int(groups[f]) for f in forced}
    pool = range(n_items) if cands is None else cands
    rest = [i for i in pool if i not in forced and (groups is None or groups[i] not in used)]
    residual = [np.unique(a)[~covered[np.unique(a)]] for a in items]
    ref = greedy_naive(
        residual, n_el, k - len(forced[:k]), weights=weights, candidates=rest, groups=groups
    )
    assert [(s.item, s.gain, s.total) for s in steps[len(forced[:k]) :]] == [
        (s.item, s.gain, s.total + total) for s in ref
    ]


def farthest_fill_reference(feats, chosen, candidates, n):
    """The fill rule written directly: all distances at once, the farthest rest each time."""
    rest = [c for c in sorted(set(candidates)) if c not in set(chosen)]
    out = []
    while rest and len(out) < n:
        picked = list(chosen) + out
        if not picked:
            d = -np.linalg.norm(feats[rest] - feats[rest].mean(0), axis=1)
        else:
            d = np.linalg.norm(feats[rest][:, None] - feats[picked][None], axis=2).min(1)
        out.append(rest.pop(int(np.argmax(d))))
    return out


@pytest.mark.parametrize("seed", range(40))
def test_farthest_fill_equals_reference(seed):
    rng = np.random.default_rng(400 + seed)
    n = int(rng.integers(1, 25))
    feats = rng.normal(size=(n, int(rng.integers(1, 12))))
    if seed % 3 == 0:
        feats = np.round(feats)  # equal distances: ties go to the lowest index
    chosen = [] if seed % 4 == 0 else rng.choice(n, int(rng.integers(1, n + 1)), replace=False)
    chosen = [int(c) for c in chosen]
    cands = sorted(set(rng.integers(0, n, n).tolist())) if seed % 2 else range(n)
    m = int(rng.integers(0, n + 2))
    assert farthest_fill(feats, chosen, cands, m) == farthest_fill_reference(
        feats, chosen, cands, m
    )
