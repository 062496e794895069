"""Per-frame quality relative to viewpoint neighbours: blur and exposure count less."""

import numpy as np

from conmax3d.features.frame_quality import (
    FrameMeasures,
    exposure_stats,
    laplacian_variance,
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
