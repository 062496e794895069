"""The benchmark's pose oracles: exact small cases, brute force, and the registered selectors."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

from conmax3d.bench.harness import oracle  # noqa: F401  (registers the oracle references)
from conmax3d.bench.harness.oracle import camera_k_median, held_out_greedy
from conmax3d.bench.harness.proximity import EPS, view_distances
from conmax3d.errors import ConMax3DError
from conmax3d.registry import SELECTORS
from conmax3d.selectors.base import SelectContext
from tests.selectors.test_baselines_simple import make_frames, textured


def line(n: int) -> np.ndarray:
    return np.stack([np.arange(n, dtype=float), np.zeros(n), np.zeros(n)], axis=1)


def test_camera_k_median_spreads_along_a_line() -> None:
    c = line(21)
    picks = camera_k_median(c, list(range(21)), 2)
    assert picks[0] == 10  # the medoid first
    assert sorted(camera_k_median(c, list(range(21)), 3)) == [3, 10, 17]


def test_held_out_greedy_puts_one_pick_beside_each_test_view() -> None:
    c = line(21)
    test = [0, 10, 20]
    pool = [i for i in range(21) if i not in test]
    picks, scores = held_out_greedy(c, pool, test, 3, n_nearest=1)
    # The middle first (it is 1 from one test view and 9 / 11 from the others), ties to 9.
    assert picks[0] == 9
    assert sorted(picks) == [1, 9, 19]
    assert scores == sorted(scores, reverse=True)  # the objective only falls


def test_held_out_greedy_is_near_brute_force() -> None:
    rng = np.random.default_rng(3)
    c = rng.normal(size=(12, 3))
    test, pool = [0, 5, 11], [1, 2, 3, 4, 6, 7, 8, 9, 10]

    def cost(s: tuple[int, ...]) -> float:
        return float(np.log(view_distances(c, list(s), test, 2) + EPS).mean())

    best = min(cost(s) for s in itertools.combinations(pool, 3))
    picks, scores = held_out_greedy(c, pool, test, 3)
    assert scores[-1] == pytest.approx(cost(tuple(picks)))
    assert set(picks) <= set(pool)
    # Mean log distance: greedy within a quarter of a log unit of the optimum here.
    assert scores[-1] <= best + 0.25


def test_oracle_selectors_run_on_a_holdout_pool(tmp_path: Path) -> None:
    fs = make_frames(tmp_path, textured(np.random.default_rng(0), 9, 8), line(9))
    ctx = SelectContext(pool=[1, 2, 3, 5, 6, 7])
    near = SELECTORS.create("oracle-test").select(fs, 2, ctx)
    assert len(near.indices) == 2 and set(near.indices) <= {1, 2, 3, 5, 6, 7}
    assert near.stats["n_test"] == 3  # frames 0, 4 and 8
    spread = SELECTORS.create("oracle-kmedian").select(fs, 2, ctx)
    assert spread.indices == [3, 6]  # the medoid (ties: lowest), then the best second


def test_oracles_refuse_what_they_cannot_use(tmp_path: Path) -> None:
    posed = make_frames(tmp_path, textured(np.random.default_rng(0), 4, 8), line(4))
    with pytest.raises(ConMax3DError, match="needs held-out frames"):
        SELECTORS.create("oracle-test").select(posed, 2, SelectContext())
    (tmp_path / "bare").mkdir()
    bare = make_frames(tmp_path / "bare", textured(np.random.default_rng(0), 4, 8))
    for name in ("oracle-test", "oracle-kmedian"):
        with pytest.raises(ConMax3DError, match=f"^{name} needs camera poses"):
            SELECTORS.create(name).select(bare, 2, SelectContext(pool=[0, 1]))
