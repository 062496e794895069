"""Per-frame quality relative to viewpoint neighbours: blur and exposure count less."""

import numpy as np

from conmax3d.features.frame_quality import (
    FrameMeasures,
    exposure_stats,
    laplacian_variance,
    outshone,
    relative_quality,
)


def _measures(images):
    s = np.array([laplacian_variance(im) for im in images])
    stats = np.array([exposure_stats(im) for im in images])
    return FrameMeasures(np.zeros((len(images), 8, 8)), s, stats[:, 0], stats[:, 1])


def test_blurred_and_badly_exposed_frames_score_lower():
    from scipy import ndimage

    rng = np.random.default_rng(0)
    base = ndimage.gaussian_filter(rng.random((48, 64)) * 200 + 20, 1.0)
    img = np.repeat(base[..., None], 3, axis=2)
    blurred = ndimage.gaussian_filter(img, (2.5, 2.5, 0))
    bright = np.clip(((img / 255) ** 2.2 * 2.0) ** (1 / 2.2) * 255, 0, 255)  # +1 stop
    frames = [img, img + 0.0, img + 0.0, blurred, bright]
    frames = [f.astype(np.uint8) for f in frames]
    q = relative_quality(_measures(frames), [np.arange(5)] * 5)
    assert q[:3] == pytest_approx(1.0)
    assert q[3] < 0.5  # blurred: far below its neighbours' sharpness
    assert q[4] < 0.6  # a stop brighter: 2**-1 at most, less the extra clipping
    assert (q >= 0).all() and (q <= 1).all()


def test_exposure_stats_exact():
    black = np.zeros((4, 4, 3), np.uint8)
    white = np.full((4, 4, 3), 255, np.uint8)
    assert exposure_stats(black) == (0.0, 1.0)
    assert exposure_stats(white)[1] == 1.0
    mid = np.full((4, 4, 3), 128, np.uint8)
    b, c = exposure_stats(mid)
    assert c == 0.0 and abs(b - (128 / 255) ** 2.2) < 1e-3


def pytest_approx(v):
    import pytest

    return pytest.approx(v, abs=1e-9)


def _frame_set(synthetic_scene):
    from conmax3d.sources import open_source

    return open_source(synthetic_scene)


def test_measures_are_cached_per_frame_and_a_warm_call_decodes_nothing(
    synthetic_scene, tmp_path, monkeypatch
):
    from conmax3d.cache import Cache
    from conmax3d.features.frame_quality import (
        NAMESPACE,
        POOL_NAMESPACE,
        measure_frames,
        measure_image,
    )

    frames = _frame_set(synthetic_scene)
    cache = Cache(tmp_path / "c")
    first = measure_frames(frames, [0, 3, 5], cache=cache, executor="local")
    assert (cache.hits, cache.misses) == (0, 3 + 1)  # the frames, and the pool's entry
    assert len(list((tmp_path / "c" / NAMESPACE).glob("*.npz"))) == 3
    assert len(list((tmp_path / "c" / POOL_NAMESPACE).glob("*.npz"))) == 1
    # The reference: each frame decoded and measured directly, in pool order.
    for j, i in enumerate([0, 3, 5]):
        ref = measure_image(frames.load(i))
        assert np.array_equal(first.thumbs[j], ref["thumb"])
        assert first.sharpness[j] == float(ref["sharpness"])
        assert first.brightness[j] == float(ref["brightness"])

    def no_decode(self, index):
        raise AssertionError(f"frame {index} was decoded again")

    monkeypatch.setattr(type(frames), "load", no_decode)
    again = measure_frames(frames, [5, 0], cache=cache)
    assert cache.hits == 2  # another pool: its frames' entries
    assert np.array_equal(again.thumbs, first.thumbs[[2, 0]])
    assert np.array_equal(again.clipped, first.clipped[[2, 0]])
    # The same pool again: one entry, even with the frames' entries gone.
    for p in (tmp_path / "c" / NAMESPACE).glob("*.npz"):
        p.unlink()
    hits = cache.hits
    third = measure_frames(frames, [5, 0], cache=cache)
    assert cache.hits == hits + 1
    for name in ("thumbs", "sharpness", "brightness", "clipped"):
        a, b = getattr(third, name), getattr(again, name)
        assert a.dtype == b.dtype and np.array_equal(a, b), name


def test_measures_on_two_workers_equal_one_process(synthetic_scene):
    from conmax3d.features.frame_quality import measure_frames
    from conmax3d.parallel import LocalExecutor

    frames = _frame_set(synthetic_scene)
    pool = list(range(len(frames)))
    one = measure_frames(frames, pool, executor=LocalExecutor(workers=1))
    two = measure_frames(frames, pool, executor=LocalExecutor(workers=2))
    for name in ("thumbs", "sharpness", "brightness", "clipped"):
        assert np.array_equal(getattr(one, name), getattr(two, name)), name
    empty = measure_frames(frames, [])
    assert empty.thumbs.shape[0] == 0 and empty.sharpness.shape == (0,)


def _sharpness_only(sharpness):
    n = len(sharpness)
    return FrameMeasures(
        np.zeros((n, 8, 8)), np.asarray(sharpness, float), np.full(n, 0.2), np.zeros(n)
    )


def test_half_the_neighbours_blurred_still_scores_the_blurred_low():
    # Five sharp frames (100) and four blurred (3) around each: the median reference would
    # be a sharp value here, but with five blurred and four sharp it would be a blurred one.
    s = np.array([100.0] * 4 + [3.0] * 5)
    q = relative_quality(_sharpness_only(s), [np.arange(9)] * 9)
    np.testing.assert_allclose(q[:4], 1.0)
    np.testing.assert_allclose(q[4:], 0.03)


def test_outshone_exact():
    s = np.array([10.0, 4.0, 5.0, 30.0])
    nb = [np.array([0, 1]), np.array([1, 0]), np.array([2, 0, 1]), np.array([3, 2])]
    # Frame 1 has a neighbour 2.5x sharper; frame 2's best is exactly 2x; frame 3 is the best.
    assert outshone(s, nb).tolist() == [False, True, True, False]
    assert outshone(s, nb, ratio=3.0).tolist() == [False, False, False, False]
