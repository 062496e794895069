"""random, uniform, fvs, thumbnail, sharpness, motion: exact small cases, properties, smoke."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from conmax3d.errors import ConMax3DError, UsageError
from conmax3d.registry import SELECTORS
from conmax3d.selectors.base import SelectContext, Selector
from conmax3d.selectors.fvs import NO_POSES_MESSAGE, farthest_view_sampling
from conmax3d.selectors.sharpness import laplacian_variance
from conmax3d.selectors.thumbnail import most_typical, rgb_histogram
from conmax3d.selectors.windows import even_windows, evenly_spaced
from conmax3d.sources.base import Cameras, FrameRecord, FrameSet
from conmax3d.sources.imageio import read_rgb

BASELINES = ["random", "uniform", "fvs", "thumbnail", "sharpness", "motion"]


def make_frames(
    tmp_path: Path, images: list[np.ndarray], centers: np.ndarray | None = None
) -> FrameSet:
    """A FrameSet of PNGs written to ``tmp_path`` (poses from ``centers`` when given)."""
    records = []
    for i, img in enumerate(images):
        p = tmp_path / f"img{i:03d}.png"
        Image.fromarray(img).save(p)
        records.append(FrameRecord(p.name, p, p))
    h, w = images[0].shape[:2]
    cams = None
    if centers is not None:
        c2w = np.tile(np.eye(4), (len(images), 1, 1))
        c2w[:, :3, 3] = centers
        cams = Cameras(c2w, np.tile(np.eye(3), (len(images), 1, 1)))
    return FrameSet("images", tmp_path, records, (w, h), read_rgb, cameras=cams)


def textured(rng: np.random.Generator, n: int, size: int = 32) -> list[np.ndarray]:
    return [rng.integers(0, 256, (size, size, 3), dtype=np.uint8) for _ in range(n)]


@pytest.fixture
def posed(tmp_path: Path) -> FrameSet:
    rng = np.random.default_rng(1)
    centers = rng.normal(size=(12, 3))
    return make_frames(tmp_path, textured(rng, 12, 16), centers)


# ---------------------------------------------------------------- every selector


@pytest.mark.parametrize("name", BASELINES)
def test_smoke_every_baseline(name: str, posed: FrameSet) -> None:
    sel = SELECTORS.create(name)
    assert isinstance(sel, Selector) and sel.name == name
    res = sel.select(posed, 5, SelectContext(seed=3))
    assert res.method == name
    assert len(res.indices) == 5 == len(set(res.indices))
    assert all(0 <= i < len(posed) for i in res.indices)
    assert "select" in res.timings


@pytest.mark.parametrize("name", BASELINES)
def test_pool_and_budget(name: str, posed: FrameSet) -> None:
    sel = SELECTORS.create(name)
    pool = [1, 4, 5, 9]
    res = sel.select(posed, 10, SelectContext(seed=0, pool=pool))
    assert sorted(res.indices) == pool  # k larger than the pool: the whole pool
    res = sel.select(posed, 2, SelectContext(seed=0, pool=pool))
    assert len(set(res.indices)) == 2 and set(res.indices) <= set(pool)
    for bad in (0, -1, 2.5):
        with pytest.raises(UsageError, match="invalid k="):
            sel.select(posed, bad, SelectContext())


@pytest.mark.parametrize("name", ["random", "fvs"])
def test_seeded_selectors_are_deterministic(name: str, posed: FrameSet) -> None:
    sel = SELECTORS.create(name)
    a = sel.select(posed, 6, SelectContext(seed=7)).indices
    assert a == sel.select(posed, 6, SelectContext(seed=7)).indices
    others = {tuple(sel.select(posed, 6, SelectContext(seed=s)).indices) for s in range(8)}
    assert len(others) > 1  # the seed matters


# ---------------------------------------------------------------- random


def test_random_is_uniform_over_the_pool(posed: FrameSet) -> None:
    sel = SELECTORS.create("random")
    counts = np.zeros(len(posed))
    for s in range(600):
        counts[sel.select(posed, 3, SelectContext(seed=s, pool=range(1, 11))).indices] += 1
    assert counts[0] == counts[11] == 0
    # 600 draws of 3 out of 10: 180 expected per frame, sd about 12.
    assert np.all(np.abs(counts[1:11] - 180) < 60)


# ---------------------------------------------------------------- uniform


def test_evenly_spaced_exact() -> None:
    assert evenly_spaced(10, 2) == [0, 9]
    assert evenly_spaced(10, 4) == [0, 3, 6, 9]
    assert evenly_spaced(5, 5) == [0, 1, 2, 3, 4]
    assert evenly_spaced(5, 9) == [0, 1, 2, 3, 4]
    assert evenly_spaced(7, 1) == [3]
    assert evenly_spaced(0, 3) == []
    for n in range(1, 40):
        for m in range(1, n + 1):
            p = evenly_spaced(n, m)
            assert len(set(p)) == m and p == sorted(p) and 0 <= p[0] and p[-1] < n


def test_even_windows_exact() -> None:
    assert even_windows([3, 4, 5, 6, 7], 2) == [[3, 4, 5], [6, 7]]
    assert even_windows([1, 2], 5) == [[1], [2]]
    w = even_windows(list(range(23)), 4)
    assert [len(x) for x in w] == [6, 6, 6, 5] and [i for x in w for i in x] == list(range(23))


def test_uniform_follows_pool_order(posed: FrameSet) -> None:
    res = SELECTORS.create("uniform").select(posed, 3, SelectContext(pool=[2, 3, 5, 8, 11]))
    assert res.indices == [2, 5, 11]
    res = SELECTORS.create("uniform", anchor="centres").select(
        posed, 2, SelectContext(pool=[2, 3, 5, 8, 11])
    )
    assert res.indices == [3, 8]
    with pytest.raises(UsageError, match="anchor"):
        SELECTORS.create("uniform", anchor="middle")


def test_centred_spacing_takes_the_middles_of_equal_parts() -> None:
    from conmax3d.selectors.windows import centred_spaced

    assert centred_spaced(10, 3) == [1, 5, 8]
    assert centred_spaced(10, 10) == list(range(10))
    assert centred_spaced(3, 5) == [0, 1, 2] and centred_spaced(5, 1) == [2]
    assert centred_spaced(4, 0) == []
    for n, m in [(220, 20), (617, 40), (7, 6)]:
        pos = centred_spaced(n, m)
        gaps = np.diff(pos)
        assert len(set(pos)) == m and gaps.min() >= np.floor(n / m) and gaps.max() <= np.ceil(n / m)


# ---------------------------------------------------------------- fvs


def test_fvs_collinear_ends_first() -> None:
    centers = np.array([[0.0, 0, 0], [2, 0, 0], [3, 0, 0], [7, 0, 0]])
    order, dists = farthest_view_sampling(centers, 4, first=2)
    assert order[:3] == [2, 3, 0] and dists[:3] == [0.0, 4.0, 3.0]
    assert order == [2, 3, 0, 1]


def test_fvs_ties_go_to_lowest_index() -> None:
    centers = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]])
    assert farthest_view_sampling(centers, 3, first=1)[0] == [1, 3, 0]


def test_fvs_centroid_start(tmp_path: Path) -> None:
    centers = np.array([[0.0, 0, 0], [10, 0, 0], [4.9, 0, 0], [6, 0, 0], [-1, 0, 0]])
    fs = make_frames(tmp_path, textured(np.random.default_rng(0), 5, 8), centers)
    res = SELECTORS.create("fvs", first="centroid").select(fs, 3, SelectContext(seed=0))
    assert res.indices == [2, 4, 1]  # centroid 3.98 -> 4.9; then -1 (5.9 away); then 10
    assert [p.score for p in res.picks] == pytest.approx([0.0, 5.9, 5.1])
    # Seed-independent.
    assert (
        res.indices
        == SELECTORS.create("fvs", first="centroid").select(fs, 3, SelectContext(seed=99)).indices
    )


def test_fvs_seed_start_is_a_pool_frame(posed: FrameSet) -> None:
    firsts = {
        SELECTORS.create("fvs").select(posed, 1, SelectContext(seed=s, pool=[3, 7])).indices[0]
        for s in range(20)
    }
    assert firsts == {3, 7}


def test_fvs_without_poses_says_which_inputs_have_them(tmp_path: Path) -> None:
    fs = make_frames(tmp_path, textured(np.random.default_rng(0), 3, 8))
    with pytest.raises(ConMax3DError) as err:
        SELECTORS.create("fvs").select(fs, 2, SelectContext())
    assert str(err.value) == NO_POSES_MESSAGE
    for hint in ("poses_bounds.npy", "sparse/0", "transforms.json"):
        assert hint in str(err.value)


def test_fvs_bad_param() -> None:
    with pytest.raises(UsageError, match="first"):
        SELECTORS.create("fvs", first="middle")


# ---------------------------------------------------------------- thumbnail


def test_histogram_counts() -> None:
    img = np.zeros((2, 3, 3), np.uint8)
    img[0, 0] = (255, 1, 2)
    h = rgb_histogram(img)
    assert h.shape == (3, 256) and h.sum() == 18
    assert h[0, 255] == 1 and h[0, 0] == 5 and h[1, 1] == 1 and h[2, 2] == 1


def test_most_typical_hand_built() -> None:
    hists = np.array([[10, 0, 0], [6, 4, 0], [0, 10, 0], [5, 5, 0]], float)
    # mean (5.25, 4.75, 0): squared distances 45.125, 1.125, 55.125, 0.125.
    j, d = most_typical(hists)
    assert j == 3 and d == pytest.approx([45.125, 1.125, 55.125, 0.125])


def test_thumbnail_picks_the_typical_frame_per_window(tmp_path: Path) -> None:
    black, white = np.zeros((8, 8, 3), np.uint8), np.full((8, 8, 3), 255, np.uint8)
    half = black.copy()
    half[:, 4:] = 255
    # Window 1 (frames 0-3): the mean histogram is 5/8 black, 3/8 white; the half-and-half
    # frame is nearest it although black is the most common frame. Window 2 (frames 4-6):
    # 2/3 white, so a white frame (the first: 4) is nearest.
    fs = make_frames(tmp_path, [black, white, half, black, white, white, black])
    res = SELECTORS.create("thumbnail").select(fs, 2, SelectContext())
    assert res.indices == [2, 4]
    # Squared distance of ``half`` to the mean: 3 channels x 2 bins x (64/8)^2.
    assert res.picks[0].score == pytest.approx(3 * 2 * 8.0**2)


# ---------------------------------------------------------------- sharpness


def test_laplacian_variance_exact() -> None:
    flat = np.full((9, 9), 50.0)
    assert laplacian_variance(flat) == 0.0
    img = np.zeros((5, 5))
    img[2, 2] = 1.0
    # 4-neighbour Laplacian of a delta: -4 at the centre, 1 at four neighbours, 0 elsewhere.
    lap = np.zeros((5, 5))
    lap[2, 2] = -4
    lap[1, 2] = lap[3, 2] = lap[2, 1] = lap[2, 3] = 1
    assert laplacian_variance(img) == pytest.approx(lap.var())


def test_sharpness_never_picks_a_blurred_copy(tmp_path: Path) -> None:
    from scipy import ndimage

    rng = np.random.default_rng(5)
    sharp = textured(rng, 6, 32)
    images: list[np.ndarray] = []
    for i, img in enumerate(sharp):
        blurred = ndimage.gaussian_filter(img.astype(float), sigma=(1.5, 1.5, 0))
        pair = (
            [blurred.round().astype(np.uint8), img]
            if i % 2
            else [img, blurred.round().astype(np.uint8)]
        )
        images += pair
    fs = make_frames(tmp_path, images)
    res = SELECTORS.create("sharpness").select(fs, 6, SelectContext())
    # Windows are the (sharp, blurred) pairs; the sharp one is 2i or 2i+1.
    assert res.indices == [2 * i + (i % 2) for i in range(6)]
    assert all(p.score is not None and p.score > 0 for p in res.picks)
