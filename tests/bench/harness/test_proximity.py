"""The camera-proximity distances the pose oracles use, exact."""

from __future__ import annotations

import numpy as np
import pytest

from conmax3d.bench.harness.proximity import camera_extent, view_distances


def line(n):
    return np.stack([np.arange(n, dtype=float), np.zeros(n), np.zeros(n)], axis=1)


def test_view_distances_exact():
    c = line(11)  # extent 10
    assert camera_extent(c) == 10.0
    d = view_distances(c, [0, 4, 10], [2, 9], n_nearest=2)
    # view 2: picks 0 and 4 at distance 2 each; view 9: picks 10 (1) and 4 (5)
    np.testing.assert_allclose(d, [0.2, 0.3])
    np.testing.assert_allclose(view_distances(c, [0, 4, 10], [2, 9], n_nearest=1), [0.2, 0.1])
    with pytest.raises(ValueError, match="at least one pick"):
        view_distances(c, [], [2])
