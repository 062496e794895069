"""What the report computes from a run's arrays: pure functions over the stored artifacts.

Nothing here reruns a pipeline stage. The difference maps follow the ConMax3D objective:
an element is a (concept, pixel) pair at the bitmap resolution, ``P(i, c)`` is the union of
frame ``i``'s masks of concept ``c`` (outliers, label -1, cover nothing), and a frame newly
covers ``P(i, c)`` minus the union of ``P(j, c)`` over the frames ``j`` chosen before it.
"""

from __future__ import annotations

import colorsys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from conmax3d.coverage.coverage import concept_elements, concept_masks, element_count
from conmax3d.coverage.views import AutoK, auto_k
from conmax3d.explain.rundata import RunData

#: Colour of outlier masks in every figure.
OUTLIER_RGB = (0.55, 0.55, 0.55)

#: A coverage curve: covered fraction after 1, 2, ... picks.
CurveLike = Sequence[float] | np.ndarray

#: What the view-coverage curve measures, in the verdict's words.
VIEW_QUANTITY = "frames' appearance (view coverage: how near every frame is to a selected one)"

#: Coverage levels whose budgets the report names.
LEVELS = (0.90, 0.95, 0.99)

# Distinct, colour-blind-friendlier first colours (Okabe-Ito and Tol's bright set), then
# golden-ratio hues: concept c keeps the same colour in every figure of a report.
_BASE = (
    (0.00, 0.45, 0.70),
    (0.90, 0.62, 0.00),
    (0.00, 0.62, 0.45),
    (0.80, 0.47, 0.65),
    (0.34, 0.71, 0.91),
    (0.84, 0.37, 0.00),
    (0.94, 0.89, 0.26),
    (0.40, 0.80, 0.93),
    (0.67, 0.20, 0.47),
    (0.13, 0.53, 0.20),
    (0.93, 0.40, 0.47),
    (0.27, 0.47, 0.67),
)


def concept_rgb(concept: int) -> tuple[float, float, float]:
    """The display colour of ``concept`` (grey for outliers, label -1)."""
    if concept < 0:
        return OUTLIER_RGB
    if concept < len(_BASE):
        return _BASE[concept]
    hue = (0.13 + 0.618033988749895 * concept) % 1.0
    sat = 0.55 + 0.35 * ((concept * 7) % 3) / 2
    val = 0.95 - 0.25 * ((concept * 5) % 2)
    return colorsys.hsv_to_rgb(hue, sat, val)


def rgb_hex(rgb: Sequence[float]) -> str:
    return "#" + "".join(f"{round(255 * float(v)):02x}" for v in rgb[:3])


# --------------------------------------------------------------------------- coverage curve


def full_curve(curve: CurveLike, n: int) -> np.ndarray:
    """The covered fraction for k = 1..n: the greedy curve, held at its last value after it.

    The stored curve stops when no frame gains anything more, so every larger k covers the
    same (the curve's last value, 1.0 for a complete curve).
    """
    arr = np.asarray(curve, dtype=np.float64)
    if arr.size == 0:
        return np.zeros(max(n, 0))
    if n <= arr.size:
        return arr[: max(n, 0)].copy()
    return np.concatenate([arr, np.full(n - arr.size, arr[-1])])


def k_for_level(curve: CurveLike, level: float) -> int | None:
    """Smallest k whose covered fraction reaches ``level`` (None if it never does)."""
    arr = np.asarray(curve, dtype=np.float64)
    hit = np.nonzero(arr >= level - 1e-12)[0]
    return int(hit[0]) + 1 if hit.size else None


@dataclass(frozen=True)
class BudgetAdvice:
    """The report's verdict on the budget k.

    Attributes:
        verdict: "small", "good" or "wasteful".
        coverage: Covered fraction at the chosen k.
        levels: k needed for each of :data:`LEVELS` (None: not reached).
        text: One paragraph for the user.
    """

    verdict: str
    coverage: float
    levels: dict[float, int | None]
    text: str


def budget_advice(
    curve: CurveLike,
    k: int,
    *,
    n_filled: int = 0,
    quantity: str = "concept-pixels",
    auto: AutoK | None = None,
) -> BudgetAdvice:
    """Judge whether the budget ``k`` is too small, about right, or more than coverage needs.

    The k the text recommends is always the one ``-k auto`` chooses on the same curve
    (:func:`conmax3d.coverage.views.auto_k`), so the report and ``-k auto`` never disagree.

    Args:
        curve: Covered fraction after 1, 2, ... greedy picks over the pool.
        k: Number of frames selected.
        n_filled: Picks made by the fill rule (nothing left to gain).
        quantity: What the curve counts, for the text.
        auto: What ``-k auto`` chooses on ``curve`` (its defaults, or the run's own
            settings); None: the rule with its defaults, bounded by the curve's length.
    """
    arr = np.asarray(curve, dtype=np.float64)
    levels = {lv: k_for_level(arr, lv) for lv in LEVELS}
    cov = float(full_curve(arr, k)[-1]) if k > 0 and arr.size else 0.0
    k90, k95, k99 = (levels[lv] for lv in LEVELS)
    if auto is None:
        auto = auto_k(arr, pool=int(arr.size))
    suggest = f" -k auto chooses k = {auto.k} ({auto.rule})."

    def need(lv: float) -> str:
        kk = levels[lv]
        return f"k = {kk}" if kk is not None else "more frames than the pool has"

    if cov < LEVELS[0]:
        verdict = "small"
        text = (
            f"The budget looks too small: the {k} selected frames cover {cov:.1%} of the "
            f"{quantity} that all frames together cover. Reaching 90% needs {need(0.90)}, "
            f"95% needs {need(0.95)}. Parts of the scene may be seen by no selected frame."
            + suggest
        )
    elif k99 is not None and k > k99:
        verdict = "wasteful"
        text = (
            f"The budget is larger than coverage needs: 99% of the {quantity} are already "
            f"covered at k = {k99} (95% at k = {k95}), so the last {k - k99} frames add "
            f"under 1%. Extra views can still help a reconstruction (more overlap between "
            f"views)." + suggest
        )
    else:
        verdict = "good"
        text = (
            f"The budget is reasonable: the {k} frames cover {cov:.1%} of the {quantity} "
            f"(90% at k = {k90}, 95% at {need(0.95)}, 99% at {need(0.99)}); each further "
            f"frame adds less than the ones before it." + suggest
        )
    if n_filled:
        text += (
            f" {n_filled} pick(s) were made by the fill rule: once every remaining frame "
            f"gained nothing, frames were added for diversity instead."
        )
    return BudgetAdvice(verdict, cov, levels, text)


# --------------------------------------------------------------------------- masks


def concept_map(run: RunData, frame: int) -> np.ndarray:
    """``int (h, w)`` label per bitmap pixel of ``frame``: concept, -1 outlier, -2 no mask.

    Overlapping masks are painted largest first, so small segments stay visible.
    """
    arr = run.conmax3d
    assert arr is not None
    segs = run.frame_segments(frame)
    h, w = run.bitmap_hw
    out = np.full((h, w), -2, dtype=np.int64)
    if segs.size == 0:
        return out
    masks = run.masks(segs)
    labels = np.asarray(arr["seg_label"])[segs]
    for j in np.argsort(-masks.reshape(len(segs), -1).sum(1), kind="stable"):
        out[masks[j]] = int(labels[j])
    return out


def frame_elements(run: RunData, frame: int) -> np.ndarray:
    """The (concept, pixel) elements of ``frame``, as the selector counted them."""
    arr = run.conmax3d
    assert arr is not None
    segs = run.frame_segments(frame)
    labels = np.asarray(arr["seg_label"])[segs]
    items, _ = concept_elements(
        np.zeros(len(segs), np.int64), labels, run.packed_masks(segs), _n_pix(run), 1
    )
    return items[0]


def _n_pix(run: RunData) -> int:
    h, w = run.bitmap_hw
    return h * w


def frame_concepts(run: RunData, frame: int) -> dict[int, np.ndarray]:
    """``P(frame, c)`` for each concept ``c`` of the frame: the union of its masks."""
    return concept_masks(frame_elements(run, frame), _n_pix(run), run.bitmap_hw)


def covered_by(run: RunData, frames: Iterable[int]) -> dict[int, np.ndarray]:
    """The union of ``P(j, c)`` over ``frames``, per concept."""
    parts = [frame_elements(run, int(j)) for j in frames]
    union = np.unique(np.concatenate(parts)) if parts else np.zeros(0, np.int64)
    return concept_masks(union, _n_pix(run), run.bitmap_hw)


def new_pixels(
    concepts: dict[int, np.ndarray], covered: dict[int, np.ndarray]
) -> dict[int, np.ndarray]:
    """Per concept, the pixels of ``concepts`` not yet in ``covered`` (empty ones dropped)."""
    out = {}
    for c, m in concepts.items():
        new = m & ~covered[c] if c in covered else m
        if new.any():
            out[c] = new
    return out


def pick_differences(run: RunData, limit: int | None = None) -> list[dict[int, np.ndarray]]:
    """The difference map of each pick against the picks before it, in pick order.

    Args:
        run: A ConMax3D run.
        limit: Only the first ``limit`` picks (None: all).
    """
    arr = run.conmax3d
    assert arr is not None
    # One flag per element instead of a sorted union grown pick by pick (np.union1d and
    # np.setdiff1d sort every time); items are sorted and distinct, so are the new ones.
    covered = np.zeros(element_count(np.asarray(arr["seg_label"]), _n_pix(run)), bool)
    out = []
    for idx in run.pick_indices[:limit]:
        items = frame_elements(run, idx)
        out.append(concept_masks(items[~covered[items]], _n_pix(run), run.bitmap_hw))
        covered[items] = True
    return out


def difference_map(new: dict[int, np.ndarray], hw: tuple[int, int]) -> np.ndarray:
    """``int (h, w)``: the concept a pixel is newly covered for, -2 where nothing is new.

    A pixel newly covered for several concepts (overlapping masks) shows the smallest id.
    """
    out = np.full(hw, -2, dtype=np.int64)
    for c in sorted(new, reverse=True):
        out[new[c]] = c
    return out


# --------------------------------------------------------------------------- gallery


@dataclass(frozen=True)
class ConceptStats:
    """One concept's size: segments, frames it appears in, total pixels (working res)."""

    concept: int
    n_segments: int
    n_frames: int
    area: int


def concept_stats(run: RunData) -> list[ConceptStats]:
    """Every concept (not outliers), most frames first, then largest area."""
    arr = run.conmax3d
    assert arr is not None
    labels = np.asarray(arr["seg_label"], dtype=np.int64)
    frames = np.asarray(arr["seg_frame"], dtype=np.int64)
    area = np.asarray(arr["seg_area"], dtype=np.int64)
    out = []
    for c in np.unique(labels[labels >= 0]).tolist():
        sel = labels == c
        out.append(
            ConceptStats(
                int(c), int(sel.sum()), int(np.unique(frames[sel]).size), int(area[sel].sum())
            )
        )
    out.sort(key=lambda s: (-s.n_frames, -s.area, s.concept))
    return out


def examples(run: RunData, concept: int, n: int) -> list[int]:
    """Up to ``n`` segments of ``concept``, each from a different frame, spread over the input.

    The largest segment of each frame stands for it; the frames are taken evenly spaced in
    input order, so the row shows the concept across the whole capture. For outliers
    (``concept=-1``) the largest outlier segments are taken instead, one per frame.
    """
    arr = run.conmax3d
    assert arr is not None
    labels = np.asarray(arr["seg_label"], dtype=np.int64)
    frames = np.asarray(arr["seg_frame"], dtype=np.int64)
    area = np.asarray(arr["seg_area"], dtype=np.int64)
    segs = np.nonzero(labels == concept)[0]
    if segs.size == 0 or n <= 0:
        return []
    segs = segs[np.lexsort((-area[segs], frames[segs]))]
    _, first = np.unique(frames[segs], return_index=True)
    best = segs[first]  # largest per frame, ordered by frame
    if concept < 0:
        return [int(s) for s in best[np.argsort(-area[best], kind="stable")][:n]]
    if best.size <= n:
        return [int(s) for s in best]
    pos = np.round(np.linspace(0, best.size - 1, n)).astype(int)
    return [int(s) for s in best[np.unique(pos)]]


def segment_crop(run: RunData, seg: int, *, context: float = 0.2) -> np.ndarray:
    """``uint8 (h', w', 3)``: the thumbnail inside the segment's box, times its mask.

    Pixels outside the mask are kept at ``context`` brightness, so the mask's outline reads
    against its surroundings.
    """
    arr = run.conmax3d
    assert arr is not None
    frame = int(arr["seg_frame"][seg])
    thumb = run.thumb(frame)
    h, w = run.bitmap_hw
    if thumb is None or thumb.shape[:2] != (h, w):
        thumb = np.full((h, w, 3), 128, dtype=np.uint8)
    mask = run.masks(np.array([seg]))[0]
    fh, fw = (int(v) for v in arr["frame_hw"])
    x0, y0, x1, y1 = (int(v) for v in arr["seg_bbox"][seg])
    sx, sy = w / max(fw, 1), h / max(fh, 1)
    bx0, by0 = max(int(np.floor(x0 * sx)) - 1, 0), max(int(np.floor(y0 * sy)) - 1, 0)
    bx1, by1 = min(int(np.ceil(x1 * sx)) + 1, w), min(int(np.ceil(y1 * sy)) + 1, h)
    if bx1 <= bx0 or by1 <= by0:  # a box that does not match the mask: use the mask's own
        ys, xs = np.nonzero(mask)
        if ys.size == 0:
            return np.zeros((1, 1, 3), dtype=np.uint8)
        bx0, by0, bx1, by1 = xs.min(), ys.min(), xs.max() + 1, ys.max() + 1
    img = thumb[by0:by1, bx0:bx1].astype(np.float32)
    m = mask[by0:by1, bx0:bx1, None]
    return np.clip(np.where(m, img, img * context), 0, 255).astype(np.uint8)


# --------------------------------------------------------------------------- embeddings


def pairwise_distances(
    embeddings: np.ndarray, labels: np.ndarray, *, max_segments: int = 1500, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Euclidean distances between segment embeddings, on a seeded subsample.

    Args:
        embeddings: ``(S, D)`` segment embeddings.
        labels: ``(S,)`` concepts (-1: outlier).
        max_segments: Segments kept (pairs grow quadratically).
        seed: Seed of the subsample.

    Returns:
        ``(all, same, different)``: distances of every sampled pair, of pairs in the same
        concept, and of pairs in two different concepts (outliers in neither).
    """
    emb = np.asarray(embeddings, dtype=np.float32)
    lab = np.asarray(labels, dtype=np.int64)
    if emb.shape[0] > max_segments:
        keep = np.sort(
            np.random.default_rng(seed).choice(emb.shape[0], max_segments, replace=False)
        )
        emb, lab = emb[keep], lab[keep]
    if emb.shape[0] < 2:
        empty = np.zeros(0)
        return empty, empty, empty
    sq = (emb * emb).sum(1)
    d2 = np.maximum(sq[:, None] + sq[None, :] - 2.0 * emb @ emb.T, 0.0)
    iu = np.triu_indices(emb.shape[0], k=1)
    dist = np.sqrt(d2[iu]).astype(np.float64)
    la, lb = lab[iu[0]], lab[iu[1]]
    both = (la >= 0) & (lb >= 0)
    return dist, dist[both & (la == lb)], dist[both & (la != lb)]
