"""View coverage (the budget measure that does not collapse with the concepts) and -k auto."""

from __future__ import annotations

import numpy as np
import pytest

from conmax3d.coverage.views import VIEW_SIMILARITY, smallest_k, view_curve
from conmax3d.explain.analysis import budget_advice, k_for_level


def _unit(rows: list[list[float]]) -> np.ndarray:
    x = np.asarray(rows, dtype=np.float64)
    return x / np.linalg.norm(x, axis=1, keepdims=True)


def test_view_curve_exact_small_case():
    # Frames 0-2 alike (a cluster), 3 and 4 alike, 5 alone: three views cover everything.
    d = _unit([[1, 0, 0], [1, 0.1, 0], [1, -0.1, 0], [0, 1, 0], [0, 1, 0.1], [0, 0, 1]])
    order, curve = view_curve(d, range(6), similarity=0.9)
    assert order[0] in (0, 1, 2) and set(order[1:]) in ({3, 5}, {4, 5})
    assert curve == pytest.approx([3 / 6, 5 / 6, 1.0])


def test_view_curve_pool_and_identical_frames():
    d = _unit([[1, 0], [1, 0], [1, 0], [0, 1]])
    order, curve = view_curve(d, [0, 1, 2])
    assert order == [0] and curve == [1.0]
    assert view_curve(d, []) == ([], [])


def test_every_frame_represents_itself():
    rng = np.random.default_rng(0)
    d = _unit(rng.normal(size=(30, 8)).tolist())
    order, curve = view_curve(d, range(30), similarity=1.0)  # nothing alike but itself
    assert sorted(order) == list(range(30))
    assert curve[-1] == 1.0 and np.all(np.diff(curve) > 0)


@pytest.mark.parametrize(
    ("target", "k_min", "k_max", "expected"),
    [
        (0.9, 1, 10, (3, True)),
        (0.9, 5, 10, (5, True)),
        (0.9, 1, 2, (2, False)),
        (0.5, 1, 3, (1, True)),
    ],
)
def test_smallest_k(target, k_min, k_max, expected):
    curve = [0.5, 0.8, 0.95, 1.0]
    assert smallest_k(curve, target, k_min, k_max) == expected


def test_smallest_k_beyond_a_complete_curve_is_k_min():
    assert smallest_k([1.0], 0.95, 3, 24) == (3, True)


def _beer_thumbs(shared_data, **sampling) -> np.ndarray:
    from PIL import Image

    from conmax3d.sources import open_source

    frames = open_source(
        shared_data / "handheld_yhuoyuh" / "beer" / "Beer.mp4", long_side=504, **sampling
    )
    # The bitmap-resolution thumbnails ConMax3D stores (bitmap_scale 4 of 504 x 284).
    return np.stack(
        [np.asarray(Image.fromarray(frames.load(i)).resize((71, 126))) for i in range(len(frames))]
    )


@pytest.mark.slow
def test_beer_advice_agrees_at_both_samplings(shared_data):
    """The concept curve said "k = 4 to 6" on 706 frames, "k = 30" on 300 of the same video."""
    from conmax3d.coverage.spread import appearance_descriptors

    levels = {}
    for name, sampling in (("300", {"max_frames": 300}), ("every", {"every": 1})):
        thumbs = _beer_thumbs(shared_data, **sampling)
        _, curve = view_curve(appearance_descriptors(thumbs), range(len(thumbs)))
        levels[name] = [k_for_level(curve, lv) for lv in (0.90, 0.95, 0.99)]
        adv = budget_advice(curve, 20)
        assert adv.verdict == "good", adv.text  # k = 20 of a 30 s hand-held clip is about right
    # Measured: 300 frames [19, 22, 27], 706 frames [19, 23, 28] (VIEW_SIMILARITY 0.6).
    for a, b in zip(levels["300"], levels["every"], strict=True):
        assert a is not None and b is not None
        assert abs(a - b) <= max(2, 0.15 * a), levels
    assert levels["300"][1] >= 15, f"{levels} (similarity {VIEW_SIMILARITY})"
