"""Positions and windows over the pool's input order, shared by the order-based selectors.

``evenly_spaced`` gives the ``uniform`` baseline its picks and the fill rule of ``pcm``;
``even_windows`` gives ``thumbnail`` and ``sharpness`` their windows and ConMax3D its
capture-order strata.
"""

from __future__ import annotations

import numpy as np


def evenly_spaced(n: int, m: int) -> list[int]:
    """``m`` distinct positions in ``[0, n)``, evenly spaced, both ends included when ``m >= 2``.

    Args:
        n: Number of positions to choose from.
        m: How many to choose (clipped to ``n``).

    Returns:
        Increasing positions; ``[round((n - 1) / 2)]`` when ``m == 1``.
    """
    m = min(m, n)
    if m <= 0:
        return []
    if m == 1:
        return [int(np.floor((n - 1) / 2 + 0.5))]
    # Spacing (n-1)/(m-1) >= 1 and floor(x + 0.5) is monotone, so the positions are distinct.
    return [int(p) for p in np.floor(np.linspace(0, n - 1, m) + 0.5)]


def centred_spaced(n: int, m: int) -> list[int]:
    """``m`` distinct positions in ``[0, n)``: the middles of ``m`` equal parts of it.

    ``floor((i + 0.5) * n / m)`` for ``i < m`` (``m`` clipped to ``n``): the same spacing as
    :func:`evenly_spaced` up to ``n / m`` against ``(n - 1) / (m - 1)``, but half a step in
    from each end instead of on them.
    """
    m = min(m, n)
    if m <= 0:
        return []
    # Spacing n / m >= 1, so the positions are distinct.
    return [int(p) for p in np.floor((np.arange(m) + 0.5) * n / m)]


def even_windows(pool: list[int], m: int) -> list[list[int]]:
    """Split ``pool`` (in order) into ``min(m, len(pool))`` consecutive windows.

    Window sizes differ by at most one; the larger windows come first (``np.array_split``).
    """
    m = min(m, len(pool))
    if m <= 0:
        return []
    return [[int(i) for i in w] for w in np.array_split(np.asarray(pool, dtype=int), m)]
