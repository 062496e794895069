"""Pure functions of the report: coverage levels, budget verdicts, masks, distances."""

from __future__ import annotations

import numpy as np
import pytest

from conmax3d.coverage.views import auto_k
from conmax3d.explain import analysis as an
from conmax3d.explain.rundata import load_run


def test_k_for_level_exact():
    curve = [0.5, 0.9, 0.95, 0.989, 1.0]
    assert an.k_for_level(curve, 0.90) == 2
    assert an.k_for_level(curve, 0.95) == 3
    assert an.k_for_level(curve, 0.99) == 5
    assert an.k_for_level([0.2, 0.4], 0.9) is None


def test_full_curve_monotone_and_complete(tmp_path, synthetic_run):
    run = load_run(synthetic_run(tmp_path / "r", n_frames=20, k=4))
    curve = run.curve
    assert curve is not None
    full = an.full_curve(curve, run.n_frames)
    assert full.shape == (run.n_frames,)
    assert np.all(np.diff(full) >= 0)
    assert full[-1] == pytest.approx(1.0)
    assert an.full_curve([0.5, 1.0], 1).tolist() == [0.5]
    assert an.full_curve([0.5, 1.0], 4).tolist() == [0.5, 1.0, 1.0, 1.0]


@pytest.mark.parametrize(("k", "verdict"), [(1, "small"), (3, "good"), (5, "wasteful")])
def test_budget_verdicts(k, verdict):
    curve = [0.6, 0.85, 0.96, 0.995, 1.0]
    adv = an.budget_advice(curve, k)
    assert adv.verdict == verdict
    assert adv.coverage == curve[k - 1]
    assert adv.levels == {0.90: 3, 0.95: 3, 0.99: 4}
    assert f"{curve[k - 1]:.1%}" in adv.text or verdict == "wasteful"


def test_budget_beyond_curve_is_wasteful():
    adv = an.budget_advice([0.7, 1.0], 6, n_filled=4)
    assert adv.verdict == "wasteful" and adv.coverage == 1.0
    assert "4 pick(s) were made by the fill rule" in adv.text


def test_concept_map_and_difference_map(tmp_path, synthetic_run):
    run = load_run(synthetic_run(tmp_path / "r", n_frames=10, k=3))
    idx = run.pick_indices[1]
    labels = an.concept_map(run, idx)
    arr = run.conmax3d
    segs = run.frame_segments(idx)
    assert set(np.unique(labels).tolist()) - {-2} <= set(arr["seg_label"][segs].tolist())
    concepts = an.frame_concepts(run, idx)
    for c, m in concepts.items():
        assert np.all(labels[m] >= -1)
        assert c >= 0
    new = an.pick_differences(run)[1]
    dm = an.difference_map(new, run.bitmap_hw)
    assert int((dm > -2).sum()) <= sum(int(m.sum()) for m in new.values())
    for c, m in new.items():
        assert np.all(dm[m] <= c)  # overlapping new pixels show the smallest concept


def test_examples_come_from_different_frames(tmp_path, synthetic_run):
    run = load_run(synthetic_run(tmp_path / "r", n_frames=30, k=3))
    arr = run.conmax3d
    for st in an.concept_stats(run)[:4]:
        ex = an.examples(run, st.concept, 6)
        frames = arr["seg_frame"][ex]
        assert len(set(frames.tolist())) == len(ex) == min(6, st.n_frames)
        assert np.all(arr["seg_label"][ex] == st.concept)
        crop = an.segment_crop(run, ex[0])
        assert crop.dtype == np.uint8 and crop.ndim == 3 and crop.shape[2] == 3
    out = an.examples(run, -1, 5)
    areas = arr["seg_area"][out]
    assert np.all(np.diff(areas) <= 0)


def test_pairwise_distances_against_naive():
    rng = np.random.default_rng(1)
    emb = rng.normal(size=(40, 8))
    emb /= np.linalg.norm(emb, axis=1, keepdims=True)
    labels = rng.integers(-1, 3, 40)
    dist, same, other = an.pairwise_distances(emb, labels)
    naive_all, naive_same, naive_other = [], [], []
    for i in range(40):
        for j in range(i + 1, 40):
            d = float(np.linalg.norm(emb[i] - emb[j]))
            naive_all.append(d)
            if labels[i] >= 0 and labels[j] >= 0:
                (naive_same if labels[i] == labels[j] else naive_other).append(d)
    np.testing.assert_allclose(dist, naive_all, atol=1e-5)
    np.testing.assert_allclose(same, naive_same, atol=1e-5)
    np.testing.assert_allclose(other, naive_other, atol=1e-5)
    sub, _, _ = an.pairwise_distances(emb, labels, max_segments=10, seed=3)
    assert sub.size == 45


def test_concept_colours_distinct():
    cols = {an.rgb_hex(an.concept_rgb(c)) for c in range(60)}
    assert len(cols) == 60
    assert an.rgb_hex(an.concept_rgb(-1)) not in cols


@pytest.mark.parametrize("k", [1, 3, 5])
def test_budget_advice_recommends_what_k_auto_chooses(k):
    curve = [0.6, 0.85, 0.96, 0.995, 1.0]
    assert auto_k(curve, k_max=5).k == 3
    assert "-k auto chooses k = 3 (smallest k whose view coverage reaches 0.95" in (
        an.budget_advice(curve, k).text
    )
    # The run's own -k auto settings, when it used them.
    own = auto_k(curve, target=0.99, k_min=2, k_max=5)
    assert own.k == 4
    assert "-k auto chooses k = 4 " in an.budget_advice(curve, k, auto=own).text
