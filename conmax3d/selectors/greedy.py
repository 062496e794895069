"""The one greedy coverage engine, used by ConMax3D (concept pixels) and PCM (3D points).

An instance is a list of items (frames), each the set of elements it covers, given as
an integer array of element ids in ``[0, n_elements)``, and optional non-negative element
weights. The objective ``f(S) = sum of weights of the union of the items in S`` is monotone
submodular, so the greedy choice is within ``1 - 1/e`` of the optimum.

Both implementations pick, at each step, the item of largest marginal gain, ties going to
the lowest item index, and stop early when no item gains anything: the lazy one
(Minoux's priority queue of stale upper bounds) returns exactly what the naive one does.

Optional ``groups`` (one group id per item) add a partition-matroid constraint: at most
one pick per group. Greedy under a matroid is within 1/2 of the constrained optimum.
"""

from __future__ import annotations

import heapq
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class GreedyStep:
    """One greedy pick: the item, its marginal gain, and the objective after it."""

    item: int
    gain: float
    total: float


def _as_set(a: np.ndarray) -> np.ndarray:
    """``a`` as a sorted array of distinct integer ids, not copied when it already is one.

    int32 and int64 ids are kept as they are (``concept_elements`` gives int32 when the ids
    fit: half the memory, and a copy per item here would double it again); anything else
    becomes int64.
    """
    arr = np.asarray(a)
    if arr.dtype not in (np.int32, np.int64):
        arr = arr.astype(np.int64)
    if arr.ndim != 1:
        arr = arr.reshape(-1)
    # Callers' items are usually sorted and distinct already (``concept_elements`` makes
    # them so); checking is a fraction of what a sort per item costs.
    if arr.size > 1 and not (arr[1:] > arr[:-1]).all():
        arr = np.unique(arr)
    return arr


def _prepare(
    items: Sequence[np.ndarray], n_elements: int, weights: np.ndarray | None
) -> tuple[list[np.ndarray], np.ndarray | None]:
    """The items as sorted id arrays, checked, and the weights as float64 (None: unit
    weights, never materialised: at 5,400 frames that array alone was 143 MB)."""
    arrs = [_as_set(a) for a in items]
    for a in arrs:
        if a.size and (a[0] < 0 or a[-1] >= n_elements):
            raise ValueError(f"element ids must lie in [0, {n_elements})")
    if weights is None:
        return arrs, None
    w = np.asarray(weights, dtype=np.float64)
    if w.shape != (n_elements,) or np.any(w < 0):
        raise ValueError("weights must be a non-negative array of length n_elements")
    return arrs, w


def _gain(a: np.ndarray, covered: np.ndarray, w: np.ndarray | None) -> float:
    """Weight of the elements of ``a`` not yet covered; ``w=None``: unit weights."""
    if w is None:
        # Equal to summing ones (exact below 2**53), without gathering the weights.
        return float(a.size - np.count_nonzero(covered[a]))
    return float(w[a[~covered[a]]].sum())


def _candidates(n: int, candidates: Sequence[int] | None) -> list[int]:
    return list(range(n)) if candidates is None else sorted({int(c) for c in candidates})


def _groups(n: int, groups: Sequence[int] | np.ndarray | None) -> np.ndarray | None:
    if groups is None:
        return None
    g = np.asarray(groups, dtype=np.int64)
    if g.shape != (n,):
        raise ValueError(f"groups must hold one group id per item ({n}), got shape {g.shape}")
    return g


def greedy_naive(
    items: Sequence[np.ndarray],
    n_elements: int,
    k: int,
    *,
    weights: np.ndarray | None = None,
    candidates: Sequence[int] | None = None,
    groups: Sequence[int] | np.ndarray | None = None,
) -> list[GreedyStep]:
    """Reference greedy: recompute every candidate's gain at every step.

    Args:
        items: ``items[i]`` holds the element ids item ``i`` covers.
        n_elements: Size of the element universe.
        k: Maximum number of picks.
        weights: ``(n_elements,)`` element weights (default 1).
        candidates: Items that may be picked (default all).
        groups: ``(len(items),)`` group id of each item; at most one pick per group.

    Returns:
        The picks in order; fewer than ``k`` when every remaining gain is 0 (or every
        group is used).
    """
    arrs, w = _prepare(items, n_elements, weights)
    g = _groups(len(arrs), groups)
    covered = np.zeros(n_elements, dtype=bool)
    remaining = _candidates(len(arrs), candidates)
    steps: list[GreedyStep] = []
    total = 0.0
    while remaining and len(steps) < k:
        gains = [_gain(arrs[i], covered, w) for i in remaining]
        best = int(np.argmax(gains))  # first maximum: the lowest index among ties
        if gains[best] <= 0:
            break
        item = remaining.pop(best)
        if g is not None:
            remaining = [i for i in remaining if g[i] != g[item]]
        covered[arrs[item]] = True
        total += gains[best]
        steps.append(GreedyStep(item, gains[best], total))
    return steps


def greedy_lazy(
    items: Sequence[np.ndarray],
    n_elements: int,
    k: int,
    *,
    weights: np.ndarray | None = None,
    candidates: Sequence[int] | None = None,
    groups: Sequence[int] | np.ndarray | None = None,
) -> list[GreedyStep]:
    """Lazy greedy with the same result as :func:`greedy_naive`, usually far fewer evaluations.

    Gains only shrink as the covered set grows (submodularity), so a stale gain is an upper
    bound. The heap is ordered by (-bound, index); an item whose fresh gain still beats the
    next bound (or equals it with a lower index) is the true argmax.
    """
    arrs, w = _prepare(items, n_elements, weights)
    g = _groups(len(arrs), groups)
    return _lazy_engine(
        arrs,
        w,
        k,
        _candidates(len(arrs), candidates),
        g,
        covered=np.zeros(n_elements, dtype=bool),
        used=set(),
        fresh=True,
    )


def _lazy_engine(
    arrs: list[np.ndarray],
    w: np.ndarray | None,
    k: int,
    cands: list[int],
    g: np.ndarray | None,
    *,
    covered: np.ndarray,
    used: set[int],
    fresh: bool,
) -> list[GreedyStep]:
    """Lazy greedy over prepared items from ``covered`` (updated) and the groups ``used``.

    ``w=None`` means unit weights; ``fresh``: nothing is covered yet, so the first bounds
    are the items' whole weights. Totals count from 0 (the gains of these steps only).
    """
    if fresh:
        if w is None:
            heap = [(-float(arrs[i].size), i) for i in cands]
        else:
            heap = [(-float(w[arrs[i]].sum()), i) for i in cands]
    else:
        heap = [(-_gain(arrs[i], covered, w), i) for i in cands]
    heapq.heapify(heap)
    steps: list[GreedyStep] = []
    total = 0.0
    while heap and len(steps) < k:
        _, item = heapq.heappop(heap)
        if g is not None and int(g[item]) in used:
            continue
        a = arrs[item]
        gain = _gain(a, covered, w)
        if heap and (-gain, item) > heap[0]:
            heapq.heappush(heap, (-gain, item))
            continue
        if gain <= 0:
            break
        if g is not None:
            used.add(int(g[item]))
        covered[a] = True
        total += gain
        steps.append(GreedyStep(item, gain, total))
    return steps


def greedy_after(
    items: Sequence[np.ndarray],
    n_elements: int,
    k: int,
    forced: Sequence[int],
    *,
    weights: np.ndarray | None = None,
    candidates: Sequence[int] | None = None,
    groups: Sequence[int] | np.ndarray | None = None,
) -> list[GreedyStep]:
    """:func:`greedy_lazy` after the picks ``forced``, which are taken first, in order.

    The forced steps carry their marginal gains; the greedy then runs on what they left
    uncovered, over the candidates outside their groups, up to ``k`` picks in all.
    """
    if not forced:
        return greedy_lazy(
            items, n_elements, k, weights=weights, candidates=candidates, groups=groups
        )
    arrs, w = _prepare(items, n_elements, weights)
    g = _groups(len(arrs), groups)
    covered = np.zeros(n_elements, dtype=bool)
    steps: list[GreedyStep] = []
    total = 0.0
    for item in forced[:k]:
        a = arrs[item]
        gain = _gain(a, covered, w)
        covered[a] = True
        total += gain
        steps.append(GreedyStep(int(item), gain, total))
    taken = set(forced)
    used = {int(g[i]) for i in taken} if g is not None else set()
    rest = [
        i
        for i in _candidates(len(arrs), candidates)
        if i not in taken and (g is None or int(g[i]) not in used)
    ]
    # The greedy goes on from the forced coverage; a gain over the items' uncovered
    # elements is the gain the greedy on the residual items would compute, in the same
    # summation order, so steps and ties are as there, without building the residuals.
    more = _lazy_engine(arrs, w, k - len(steps), rest, g, covered=covered, used=used, fresh=False)
    return steps + [GreedyStep(st.item, st.gain, st.total + total) for st in more]


def coverage_total(
    items: Sequence[np.ndarray],
    n_elements: int,
    chosen: Sequence[int],
    weights: np.ndarray | None = None,
) -> float:
    """The objective ``f(S)``: total weight of the union of the chosen items."""
    arrs, w = _prepare([items[i] for i in chosen], n_elements, weights)
    if not arrs:
        return 0.0
    union = np.unique(np.concatenate(arrs))
    return float(union.size) if w is None else float(w[union].sum())


def farthest_fill(
    features: np.ndarray, chosen: Sequence[int], candidates: Sequence[int], n: int
) -> list[int]:
    """Fill rule once the objective is exhausted: farthest-point sampling in feature space.

    Repeatedly adds the candidate whose minimum Euclidean distance to the chosen frames is
    largest (ties: lowest index); with nothing chosen yet, starts from the candidate nearest
    the mean feature.

    Args:
        features: ``(N, D)`` one descriptor per frame.
        chosen: Frames already picked.
        candidates: Frames that may be added.
        n: How many to add (at most the number of remaining candidates).

    Returns:
        The added frame indices, in order.
    """
    feats = np.asarray(features, dtype=np.float64)
    chosen_set = set(chosen)
    rest = [c for c in sorted(set(candidates)) if c not in chosen_set]
    out: list[int] = []
    if not rest or n <= 0:
        return out
    pool = feats[rest]
    taken = np.zeros(len(rest), dtype=bool)
    if chosen:
        # One chosen frame at a time: broadcasting (rest, chosen, D) differences needs
        # gigabytes for a few hundred picks of image-sized features. Same distances.
        dmin = np.full(len(rest), np.inf)
        for c in chosen:
            np.minimum(dmin, np.linalg.norm(pool - feats[c], axis=1), out=dmin)
    else:
        j = int(np.argmin(np.linalg.norm(pool - pool.mean(0), axis=1)))
        out.append(rest[j])
        taken[j] = True
        dmin = np.linalg.norm(pool - pool[j], axis=1)
    while len(out) < n:
        dmin = np.where(taken, -np.inf, dmin)
        j = int(np.argmax(dmin))
        if not np.isfinite(dmin[j]):
            break
        out.append(rest[j])
        taken[j] = True
        dmin = np.minimum(dmin, np.linalg.norm(pool - pool[j], axis=1))
    return out
