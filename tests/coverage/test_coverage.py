"""U(S, i) on hand-built bitmaps, and select_by_coverage against a naive reference."""

import numpy as np
import pytest

from conmax3d.coverage.coverage import concept_elements, new_concepts, utility
from conmax3d.features.segments import SegmentTable, downsample_masks
from conmax3d.selectors.conmax3d import select_by_coverage


def table(frames, bitmaps, n_frames):
    s = len(frames)
    bm = np.asarray(bitmaps, dtype=bool)
    return SegmentTable(
        frame=np.asarray(frames, np.int32),
        area=bm.reshape(s, -1).sum(1).astype(np.int32),
        bbox=np.zeros((s, 4), np.int32),
        bitmaps=bm,
        embeddings=np.eye(s, 4, dtype=np.float32),
        thumbs=np.zeros((n_frames, *bm.shape[1:], 3), np.uint8),
    )


def grid(cells, hw=(2, 3)):
    m = np.zeros(hw, bool)
    for r, c in cells:
        m[r, c] = True
    return m


def test_utility_exact():
    # frame 0: concept 0 on the left column, concept 1 on the middle column.
    # frame 1: concept 0 on the left two columns.  frame 2: concept 1 on the middle column.
    frames = [0, 0, 1, 2]
    labels = np.array([0, 1, 0, 1])
    bms = [
        grid([(0, 0), (1, 0)]),
        grid([(0, 1), (1, 1)]),
        grid([(0, 0), (1, 0), (0, 1), (1, 1)]),
        grid([(0, 1), (1, 1)]),
    ]
    items, n_el = concept_elements(np.array(frames), labels, np.array(bms), 3)
    assert n_el == 2 * 6
    assert utility(items, n_el, [], 0) == 4
    assert utility(items, n_el, [], 1) == 4
    assert utility(items, n_el, [0], 1) == 2  # the middle column is new for concept 0 only
    assert utility(items, n_el, [0], 2) == 0  # concept 1's middle column is already covered
    assert utility(items, n_el, [1], 2) == 2
    assert new_concepts(items, 6, [1, 2, 0]) == [[0], [1], []]


def test_outliers_are_ignored():
    items, _ = concept_elements(
        np.array([0, 1]), np.array([-1, 0]), np.array([grid([(0, 0)]), grid([(0, 0)])]), 2
    )
    assert items[0].size == 0 and items[1].size == 1


def test_select_by_coverage_picks_and_fill():
    frames = [0, 0, 1, 2]
    labels = np.array([0, 1, 0, 1])
    bms = [
        grid([(0, 0), (1, 0)]),
        grid([(0, 1), (1, 1)]),
        grid([(0, 0), (1, 0), (0, 1), (1, 1)]),
        grid([(0, 1), (1, 1)]),
    ]
    t = table(frames, bms, 4)  # frame 3 has no segment at all
    res, order = select_by_coverage(t, labels, frames_n=4, k=4, pool=[0, 1, 2, 3])
    assert order == [0, 1]  # tie 4 vs 4 goes to frame 0; then frame 1 adds 2; then nothing
    assert [p.index for p in res.picks][:2] == [0, 1]
    assert [p.gain for p in res.picks][:2] == [4, 2]
    assert res.picks[1].coverage == 1.0
    assert [p.filled for p in res.picks] == [False, False, True, True]
    assert sorted(p.index for p in res.picks) == [0, 1, 2, 3]
    assert res.curve == [4 / 6, 1.0]


@pytest.mark.parametrize("seed", range(10))
def test_select_by_coverage_matches_brute_force_greedy(seed):
    rng = np.random.default_rng(seed)
    n, s, hw = 6, 18, (3, 4)
    frames = rng.integers(0, n, s)
    labels = rng.integers(-1, 3, s)
    bms = rng.random((s, *hw)) < 0.3
    t = table(frames, bms, n)
    k = 3
    res, _ = select_by_coverage(t, labels, frames_n=n, k=k, pool=list(range(n)))
    items, n_el = concept_elements(frames, labels, bms, n)
    chosen: list[int] = []
    for _ in range(k):
        gains = [(utility(items, n_el, chosen, i), -i) for i in range(n) if i not in chosen]
        g, neg_i = max(gains)
        if g == 0:
            break
        chosen.append(-neg_i)
    assert [p.index for p in res.picks if not p.filled] == chosen
    assert len({p.index for p in res.picks}) == len(res.picks) == k


def test_downsample_masks_majority():
    m = np.zeros((1, 8, 8), bool)
    m[0, :4, :4] = True
    m[0, 4, 4] = True
    out = downsample_masks(m, (2, 2))
    assert out[0].tolist() == [[True, False], [False, False]]
