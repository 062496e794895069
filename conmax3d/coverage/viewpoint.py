"""Viewpoint spread without poses: every frame should have a pick near it in viewpoint.

PSNR of a view falls with the distance to the nearest training cameras (docs/design.md,
the proximity fit), so the term to maximise is a facility-location (k-median-like) score
over a pose-free viewpoint distance ``d(j, s)``:

    view(S) = sum over frames j of w_j * (1 / (L Q)) * sum over radii r_l, levels q of
              [ some s in S has d(j, s) <= r_l and quality level(s) >= q ]

A weighted coverage function over elements ``(j, l, q)`` (monotone submodular), so it runs
through the one greedy engine beside the concept term. The radii are fractions of
``D / k`` (``D``: the extent of the distances, ``k``: the budget), so the term asks for
``k`` evenly spread picks whatever the scene's scale; for the appearance distance, which
saturates instead of adding up along the path, the unit is the distance within which a
frame has about ``2 / k`` of the others (:func:`quantile_unit`), which is ``D / k`` again on a
path walked at constant speed. The quality levels make a frame of
higher quality (:mod:`conmax3d.features.frame_quality`) cover strictly more: of two frames
at almost the same viewpoint the sharp, well-exposed one gains more.

The distance (:func:`viewpoint_distances`):

* a capture in order (video, consecutive photos): ``|m_i - m_j|`` for the cumulative image
  motion ``m`` (:func:`conmax3d.features.motion.cumulative_motion`), which grows with the
  camera's motion and stays flat across a pause;
* an unordered folder: appearance distance ``sqrt(2 - 2 ncc)`` between zero-mean grey
  thumbnails (:func:`conmax3d.coverage.spread.appearance_descriptors`; ``ncc`` their
  normalised cross-correlation), which also grows as the camera moves away.

The frame weights ``w_j`` (:func:`frame_weights`) are each frame's share of the capture's
motion (half the motion to its two neighbours) in order, and ``1 / size`` of its
near-duplicate group without order, so that a pause of many frames weighs no more than one
frame: a pause does not attract picks. :func:`duplicate_groups` gives the groups the
greedy may take at most one frame from.

Along a capture the distance is ``|m_i - m_j|`` for a non-decreasing coordinate ``m``, so
the ``path_*`` functions work from ``m`` itself: a frame's neighbours within a radius, or
its nearest frames, are a contiguous run of positions found by binary search, and nothing
of size ``N x N`` is built (a 5,400-frame video would need 233 MB per such matrix). They
give exactly what the dense functions give on :func:`motion_distances` (tested).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from conmax3d.errors import check_int

#: Radii of the term, as fractions of (distance extent / k).
RADII = (0.125, 0.25, 0.5, 1.0)
#: Quality thresholds: a frame of quality ``q`` reaches level ``1 + #(q >= t)``.
QUALITY_THRESHOLDS = (0.5, 0.8)


def motion_distances(cumulative: np.ndarray) -> np.ndarray:
    """``(N, N)`` distances ``|m_i - m_j|`` along the cumulative motion coordinate."""
    m = np.asarray(cumulative, dtype=np.float64)
    return np.abs(m[:, None] - m[None, :])


def appearance_distances(descriptors: np.ndarray) -> np.ndarray:
    """``(N, N)`` distances ``sqrt(2 - 2 ncc)`` between unit, zero-mean descriptors."""
    d = np.asarray(descriptors, dtype=np.float64)
    return np.sqrt(np.clip(2.0 - 2.0 * (d @ d.T), 0.0, None))


def duplicate_groups(dist: np.ndarray, eps: float, ordered: bool) -> np.ndarray:
    """``(N,)`` group id of each frame: frames chained by distances ``<= eps``.

    In order, a group is a run of consecutive frames each within ``eps`` of the previous
    one; without order, connected components of the ``<= eps`` graph.
    """
    if ordered:
        return _chained(np.diag(dist, -1), eps)
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import connected_components

    _, labels = connected_components(csr_matrix(dist <= eps), directed=False)
    return labels.astype(np.int64)


def frame_weights(dist: np.ndarray, groups: np.ndarray, ordered: bool) -> np.ndarray:
    """``(N,)`` non-negative weights summing to 1 (see the module docstring)."""
    w = _step_weights(np.diag(dist, 1)) if ordered else None
    return _group_weights(groups) if w is None else w


def _chained(steps: np.ndarray, eps: float) -> np.ndarray:
    """Groups of a sequence whose ``N - 1`` consecutive steps are ``steps``: a run of frames
    each within ``eps`` of the previous one."""
    g = np.arange(len(steps) + 1)
    for i in range(1, len(g)):
        if steps[i - 1] <= eps:
            g[i] = g[i - 1]
    return g


def _step_weights(steps: np.ndarray) -> np.ndarray | None:
    """Each frame's share of the motion (half its two steps), or None without motion."""
    if not len(steps):
        return None
    w = 0.5 * (np.concatenate([[0.0], steps]) + np.concatenate([steps, [0.0]]))
    return w / w.sum() if w.sum() > 0 else None


def _group_weights(groups: np.ndarray) -> np.ndarray:
    """``1 / size`` of each frame's group, normalised."""
    n = len(groups)
    sizes = np.bincount(groups, minlength=int(groups.max()) + 1 if n else 0)
    w = 1.0 / sizes[groups].astype(np.float64)
    return w / w.sum() if n else w


def quantile_unit(dist: np.ndarray, k: int) -> float:
    """The distance within which a frame has ``2 / k - 1 / k**2`` of the other frames.

    That is the share of pairs within ``extent / k`` on a capture walked at constant speed
    with ``d = |m_i - m_j|``, so there the unit is ``extent / k``
    (the default unit of :func:`viewpoint_elements`); for an appearance distance, which
    saturates a few steps away instead of adding up, it keeps the radii at the scale of
    the ``k`` picks' neighbourhoods.
    """
    n = dist.shape[0]
    if n < 2:
        return 0.0
    off = dist[~np.eye(n, dtype=bool)]
    k = max(k, 1)
    return float(np.quantile(off, min(1.0, (2.0 * k - 1.0) / k**2)))


def quality_levels(quality: np.ndarray, thresholds: tuple[float, ...] = QUALITY_THRESHOLDS):
    """``(N,)`` level ``0..len(thresholds)`` of each frame's quality in ``[0, 1]``."""
    q = np.asarray(quality, dtype=np.float64)
    return (q[:, None] >= np.asarray(thresholds)[None, :]).sum(axis=1).astype(np.int64)


def best_of_neighbours(levels: np.ndarray, neighbours: Sequence[np.ndarray]) -> np.ndarray:
    """``(N,)`` bool: whether no viewpoint neighbour of a frame has a better quality level.

    A frame that a better frame beside it sees almost the same as may not be picked, on any
    term: its concept pixels and its viewpoint are its neighbour's too.

    Args:
        levels: ``(N,)`` quality level of each frame (:func:`quality_levels`).
        neighbours: ``neighbours[i]``: the viewpoint neighbours of frame ``i``.
    """
    lv = np.asarray(levels, dtype=np.int64)
    return np.array(
        [lv[i] >= lv[np.asarray(nb, dtype=np.int64)].max() for i, nb in enumerate(neighbours)],
        dtype=bool,
    )


def viewpoint_elements(
    dist: np.ndarray,
    k: int,
    weights: np.ndarray,
    levels: np.ndarray,
    *,
    radii: tuple[float, ...] = RADII,
    n_quality: int = len(QUALITY_THRESHOLDS) + 1,
    unit: float | None = None,
) -> tuple[list[np.ndarray], int, np.ndarray]:
    """Coverage items of the viewpoint term.

    Args:
        dist: ``(N, N)`` viewpoint distances.
        k: The budget (the radii scale with ``extent / k``).
        weights: ``(N,)`` frame weights (sum 1).
        levels: ``(N,)`` quality level of each frame, ``0..n_quality - 1``.
        radii: Radii as fractions of ``extent / k``.
        n_quality: Number of quality levels.
        unit: The distance the radii are fractions of (default ``extent / k``, right for
            a distance that adds up along the path; :func:`quantile_unit` for one that
            saturates).

    Returns:
        ``(items, n_elements, element_weights)``: frame ``s`` covers ``(j * L + l) * Q + q``
        for every frame ``j`` with ``dist[j, s] <= r_l`` and every ``q <= levels[s]``; the
        weights sum to 1 over all elements.
    """
    n = check_int("frames", dist.shape[0], low=1)
    r = _radii(float(dist.max()), k, radii, unit)
    items = []
    for s in range(n):
        j, lvl = np.nonzero(dist[:, s][:, None] <= r[None, :])  # (N, L)
        items.append(_frame_items(j, lvl, int(levels[s]), len(radii), n_quality))
    return items, n * len(radii) * n_quality, _element_weights(weights, len(radii), n_quality)


def _radii(extent: float, k: int, radii: tuple[float, ...], unit: float | None) -> np.ndarray:
    """The radii in distance units: fractions of ``unit`` (default ``extent / k``)."""
    k = check_int("k", k, low=1)
    if extent <= 0:  # no motion at all: only a frame covers itself
        return np.zeros(len(radii))
    return np.asarray(radii, dtype=np.float64) * (extent / k if unit is None else unit)


def _frame_items(j: np.ndarray, lvl: np.ndarray, level: int, n_l: int, n_q: int) -> np.ndarray:
    """A frame's sorted elements ``(j * L + l) * Q + q``: it reaches frames ``j`` within
    radii ``lvl``, at every quality level up to its own."""
    base = (j.astype(np.int64) * n_l + lvl) * n_q
    q = np.arange(level + 1, dtype=np.int64)
    return np.sort((base[:, None] + q[None, :]).reshape(-1))


def _element_weights(weights: np.ndarray, n_l: int, n_q: int) -> np.ndarray:
    """Each frame's weight shared evenly by its ``L * Q`` elements."""
    return np.repeat(np.asarray(weights, dtype=np.float64), n_l * n_q) / (n_l * n_q)


def _check_path(coordinate: np.ndarray) -> np.ndarray:
    m = np.asarray(coordinate, dtype=np.float64)
    if m.ndim != 1 or (len(m) > 1 and bool(np.any(np.diff(m) < 0))):
        raise ValueError("expected a non-decreasing motion coordinate of shape (N,)")
    return m


def _pad(m: np.ndarray, radius: float) -> float:
    """A margin above the rounding of ``m[i] +- radius``, so that a binary search never
    leaves out a frame that the exact test ``|m_j - m_i| <= radius`` keeps."""
    scale = float(np.abs(m).max()) + radius if len(m) else 0.0
    return 8 * float(np.finfo(np.float64).eps) * scale


def path_steps(coordinate: np.ndarray) -> np.ndarray:
    """``(N - 1,)`` distances between consecutive frames (``diag(dist, 1)``)."""
    m = _check_path(coordinate)
    return np.abs(m[:-1] - m[1:])


def blend_with_index(coordinate: np.ndarray, eps: float, share: float) -> np.ndarray:
    """``(N,)`` motion coordinate mixed with the count of frames that moved.

    ``(1 - share) * m / m_end + share * g / g_end``, in the units of ``m`` (times
    ``m_end``), where ``g`` counts the steps longer than ``eps``: a pause (steps within
    ``eps``) adds to neither part, and on a capture photographed at even viewpoint steps,
    where the image motion between photos varies with the scene's depth, ``g`` is the
    photo index. ``share = 0`` returns ``coordinate`` unchanged.
    """
    m = _check_path(coordinate)
    if share <= 0 or len(m) < 2:
        return m
    moved = np.concatenate([[0.0], np.cumsum(path_steps(m) > eps)])
    extent, count = float(m[-1] - m[0]), float(moved[-1])
    if count == 0:  # no step beyond eps (so no extent beyond a few eps): nothing to spread
        return m
    return m[0] + (1.0 - share) * (m - m[0]) + share * extent * moved / count


def path_duplicate_groups(coordinate: np.ndarray, eps: float) -> np.ndarray:
    """:func:`duplicate_groups` of ``motion_distances(coordinate)`` in capture order."""
    return _chained(path_steps(coordinate), eps)


def path_frame_weights(coordinate: np.ndarray, groups: np.ndarray) -> np.ndarray:
    """:func:`frame_weights` of ``motion_distances(coordinate)`` in capture order."""
    w = _step_weights(path_steps(coordinate))
    return _group_weights(groups) if w is None else w


def path_neighbours(coordinate: np.ndarray, count: int) -> list[np.ndarray]:
    """Each frame's ``count`` nearest frames along the path, itself included.

    The same frames as ``np.argsort(motion_distances(m), axis=1, kind="stable")[:, :count]``
    (ties to the lower index), in that order, from a window of positions: the values of
    the ``count`` smallest distances lie within ``count`` positions on either side, and
    every frame at most that far away lies in one contiguous run.
    """
    m = _check_path(coordinate)
    n = len(m)
    count = min(check_int("count", count, low=1), n)
    pad = _pad(m, 0.0)
    out = []
    for i in range(n):
        near = np.abs(m[max(0, i - count) : i + count + 1] - m[i])
        cut = float(np.partition(near, count - 1)[count - 1]) + pad
        lo = int(np.searchsorted(m, m[i] - cut, "left"))
        hi = int(np.searchsorted(m, m[i] + cut, "right"))
        d = np.abs(m[lo:hi] - m[i])
        out.append(lo + np.argsort(d, kind="stable")[:count])
    return out


def path_elements(
    coordinate: np.ndarray,
    k: int,
    weights: np.ndarray,
    levels: np.ndarray,
    *,
    radii: tuple[float, ...] = RADII,
    n_quality: int = len(QUALITY_THRESHOLDS) + 1,
) -> tuple[list[np.ndarray], int, np.ndarray]:
    """:func:`viewpoint_elements` of ``motion_distances(coordinate)`` (default unit)."""
    m = _check_path(coordinate)
    n = check_int("frames", len(m), low=1)
    r = _radii(float(np.abs(m[0] - m[-1])), k, radii, None)
    reach = float(r[-1]) + _pad(m, float(r[-1]))
    items = []
    for s in range(n):
        lo = int(np.searchsorted(m, m[s] - reach, "left"))
        hi = int(np.searchsorted(m, m[s] + reach, "right"))
        # the dense function's test, exactly, on the run that can pass it
        j, lvl = np.nonzero(np.abs(m[lo:hi] - m[s])[:, None] <= r[None, :])
        items.append(_frame_items(lo + j, lvl, int(levels[s]), len(radii), n_quality))
    return items, n * len(radii) * n_quality, _element_weights(weights, len(radii), n_quality)
