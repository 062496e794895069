"""U(S, i) on hand-built bitmaps, and select_by_coverage against a naive reference."""

import numpy as np
import pytest

from conmax3d.coverage.coverage import concept_elements, new_concepts, utility
from conmax3d.features.segment_table import (
    SegmentTable,
    downsample_masks,
    pack_bitmaps,
    unpack_bitmaps,
)
from conmax3d.selectors.conmax3d_concepts import select_by_coverage
from conmax3d.selectors.greedy import greedy_naive


def table(frames, bitmaps, n_frames):
    s = len(frames)
    bm = np.asarray(bitmaps, dtype=bool)
    return SegmentTable(
        frame=np.asarray(frames, np.int32),
        area=bm.reshape(s, -1).sum(1).astype(np.int32),
        bbox=np.zeros((s, 4), np.int32),
        bits=pack_bitmaps(bm),
        embeddings=np.eye(s, 4, dtype=np.float32),
        thumbs=np.zeros((n_frames, *bm.shape[1:], 3), np.uint8),
        hw=(int(bm.shape[1]), int(bm.shape[2])),
    )


def elements(frames, labels, bitmaps, n_frames):
    """concept_elements on dense boolean bitmaps (packs them, as the table holds them)."""
    bm = np.asarray(bitmaps, dtype=bool)
    return concept_elements(
        np.asarray(frames), np.asarray(labels), pack_bitmaps(bm), bm[0].size, n_frames
    )


def dense_elements(frames, labels, bitmaps, n_frames):
    """Reference: the element ids straight from dense bitmaps, in int64 (the former layout)."""
    bm = np.asarray(bitmaps, dtype=bool)
    n_pix = bm[0].size
    per = [[] for _ in range(n_frames)]
    for f, c, m in zip(frames, labels, bm, strict=True):
        if c >= 0:
            per[int(f)].append(int(c) * n_pix + np.flatnonzero(m).astype(np.int64))
    items = [np.unique(np.concatenate(p)) if p else np.zeros(0, np.int64) for p in per]
    return items, max(1, (int(np.max(labels)) + 1) * n_pix)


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
    items, n_el = elements(frames, labels, bms, 3)
    assert n_el == 2 * 6
    assert utility(items, n_el, [], 0) == 4
    assert utility(items, n_el, [], 1) == 4
    assert utility(items, n_el, [0], 1) == 2  # the middle column is new for concept 0 only
    assert utility(items, n_el, [0], 2) == 0  # concept 1's middle column is already covered
    assert utility(items, n_el, [1], 2) == 2
    assert new_concepts(items, 6, [1, 2, 0]) == [[0], [1], []]


def test_outliers_are_ignored():
    items, _ = elements([0, 1], [-1, 0], [grid([(0, 0)]), grid([(0, 0)])], 2)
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
    items, n_el = elements(frames, labels, bms, n)
    chosen: list[int] = []
    for _ in range(k):
        gains = [(utility(items, n_el, chosen, i), -i) for i in range(n) if i not in chosen]
        g, neg_i = max(gains)
        if g == 0:
            break
        chosen.append(-neg_i)
    assert [p.index for p in res.picks if not p.filled] == chosen
    assert len({p.index for p in res.picks}) == len(res.picks) == k


@pytest.mark.parametrize("hw", [(1, 1), (3, 5), (4, 8), (7, 9)])
def test_pack_bitmaps_round_trip(hw):
    bm = np.random.default_rng(hw[0] * 10 + hw[1]).random((5, *hw)) < 0.4
    bits = pack_bitmaps(bm)
    assert bits.dtype == np.uint8 and bits.shape == (5, (hw[0] * hw[1] + 7) // 8)
    assert np.array_equal(unpack_bitmaps(bits, hw), bm)


@pytest.mark.parametrize("seed", range(12))
def test_packed_bitmaps_give_the_dense_gains_and_picks(seed):
    # Bitmap sizes that are not a multiple of 8 cells, empty masks, outliers, frames
    # without segments: the packed table gives the dense reference's elements, gains, picks.
    rng = np.random.default_rng(100 + seed)
    n, s = 9, 30
    hw = [(3, 5), (5, 7), (4, 4), (1, 11)][seed % 4]
    frames = np.sort(rng.integers(0, n - 1, s))  # the last frame has no segment
    labels = rng.integers(-1, 4, s)
    bms = rng.random((s, *hw)) < rng.uniform(0.05, 0.6)
    bms[rng.integers(0, s)] = False
    items, n_el = elements(frames, labels, bms, n)
    ref, n_ref = dense_elements(frames, labels, bms, n)
    assert n_el == n_ref
    for a, b in zip(items, ref, strict=True):
        assert a.dtype == np.int32 and np.array_equal(a, b)
    res, order = select_by_coverage(
        table(frames, bms, n), labels, frames_n=n, k=n, pool=list(range(n))
    )
    steps = greedy_naive(ref, n_ref, n)
    assert order == [st.item for st in steps]
    assert [p.gain for p in res.picks if not p.filled] == [st.gain for st in steps]
    for i in range(n):
        assert utility(items, n_el, order[:2], i) == utility(ref, n_ref, order[:2], i)


def test_element_ids_widen_when_int32_would_overflow():
    # 2**31 / n_pix concepts do not fit int32 ids: the ids become int64, same values.
    n_pix = 1 << 16
    labels = np.array([0, (1 << 15) + 3])
    bm = np.zeros((2, 1, n_pix), bool)
    bm[:, 0, [0, n_pix - 1]] = True
    items, n_el = concept_elements(np.array([0, 1]), labels, pack_bitmaps(bm), n_pix, 2)
    assert n_el == ((1 << 15) + 4) * n_pix > np.iinfo(np.int32).max
    assert items[1].dtype == np.int64
    assert items[1].tolist() == [int(labels[1]) * n_pix, int(labels[1]) * n_pix + n_pix - 1]


def test_downsample_masks_majority():
    m = np.zeros((1, 8, 8), bool)
    m[0, :4, :4] = True
    m[0, 4, 4] = True
    out = downsample_masks(m, (2, 2))
    assert out[0].tolist() == [[True, False], [False, False]]
