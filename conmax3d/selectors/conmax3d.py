"""``conmax3d``, the default: concept coverage plus pose-free viewpoint spread and quality.

Registered as ``conmax3d`` (``conmax3d-view``, its earlier name, is an alias; the
concept term alone is ``conmax3d-concepts``,
:class:`conmax3d.selectors.conmax3d_concepts.ConMax3DConcepts`, which this class extends).

The objective is the weighted sum, through the one greedy engine, of

* ``concepts``: the ConMax3D concept-pixel coverage (normalised to 1 for the pool);
* ``viewpoint``: a facility-location term over a viewpoint distance estimated from the
  images, refined by frame quality (:mod:`conmax3d.coverage.viewpoint`; weight ``view``):
  every pool frame wants a sharp, well-exposed pick near it in viewpoint;

with at most one pick in each of ``k`` equal-motion segments of the capture (``spacing``;
without capture order, near-duplicates are grouped instead so that the greedy takes at most
one frame of each group), and every frame weighted by its share of the motion so that a
pause (consecutive frames with almost no motion between them) adds no weight. Concepts are
clustered with ``min_cluster_size = min(N // 4, concept_cap)``
(:func:`capped_min_cluster_size`), so that a long capture still yields concepts of about
the size a short one does. Each pick records
which term gave it the most (``term`` in selection.json). docs/design.md ("A pose-free
viewpoint term", "Candidates on the pinned build") has the measurements behind the defaults.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from conmax3d.cache import cached
from conmax3d.coverage.objective import Term
from conmax3d.coverage.spread import appearance_descriptors
from conmax3d.coverage.viewpoint import (
    appearance_distances,
    best_of_neighbours,
    blend_with_index,
    duplicate_groups,
    frame_weights,
    motion_distances,
    path_duplicate_groups,
    path_elements,
    path_frame_weights,
    path_neighbours,
    path_steps,
    quality_levels,
    quantile_unit,
    viewpoint_elements,
)
from conmax3d.errors import check_choice, check_float, check_int
from conmax3d.features.frame_quality import (
    measure_frames,
    outshone,
    pool_digest,
    relative_quality,
)
from conmax3d.features.motion import keyframe_motion, step_motion
from conmax3d.registry import SELECTORS
from conmax3d.selectors.base import SelectContext
from conmax3d.selectors.conmax3d_concepts import ConMax3DConcepts, ExtraTerms
from conmax3d.selectors.motion import motion_segments, segment_cores

if TYPE_CHECKING:
    from conmax3d.sources.base import FrameSet

ORDERS = ("auto", "capture", "none")
SPACINGS = ("segments", "free")
MOTIONS = ("keyframe", "steps")

#: A set is in capture order when consecutive frames are this much closer than any two.
ORDER_RATIO = 0.8

#: Frames whose viewpoint neighbours set the reference for relative quality.
QUALITY_NEIGHBOURS = 9

#: A frame within this fraction of the keyframe reset of a recent frame repeats it
#: (:func:`conmax3d.features.motion.keyframe_motion`): 0.005 thumbnail long sides, under a
#: pixel of the 128-pixel thumbnail. A re-encoded noisy copy of a frame is about 1e-4 from
#: it; bonsai's closest consecutive photos 0.007 (docs/design.md, "Candidates on the pinned build").
REVISIT = 0.1

#: Version of the cached motion coordinate (bump when the motion estimate changes).
MOTION_VERSION = 1

#: Above this many frames, :func:`is_ordered` takes its median over the pairs of this many
#: evenly spaced frames (all ``N**2 / 2`` pairs would be 117 MB at 5,400 frames).
ORDER_SAMPLE = 2048


def capped_min_cluster_size(n_frames: int, cap: int) -> int:
    """``max(2, min(n_frames // 4, cap))``: the paper's rule up to ``cap`` frames."""
    return max(2, min(n_frames // 4, cap))


def is_ordered(descriptors: np.ndarray) -> bool:
    """Whether the frames' order follows the camera path: consecutive frames are closer in
    appearance than :data:`ORDER_RATIO` times the median distance between any two frames
    (a shuffled set has a ratio near 1; bonsai's walk-around photos 0.58, 7 degrees apart).
    Above :data:`ORDER_SAMPLE` frames, both medians come from that many evenly spaced
    frames' pairs and every consecutive pair, so memory stays linear in ``N``."""
    n = len(descriptors)
    if n < 3:
        return True
    d = np.asarray(descriptors, dtype=np.float64)
    ncc = np.einsum("ij,ij->i", d[:-1], d[1:])
    consecutive = float(np.median(np.sqrt(np.clip(2.0 - 2.0 * ncc, 0.0, None))))
    sample = d if n <= ORDER_SAMPLE else d[np.linspace(0, n - 1, ORDER_SAMPLE).round().astype(int)]
    dist = appearance_distances(sample)
    return consecutive < ORDER_RATIO * float(np.median(dist[np.triu_indices(len(sample), 1)]))


@SELECTORS.register("conmax3d")
@dataclass
class ConMax3D(ConMax3DConcepts):
    """The default: concept coverage plus pose-free viewpoint spread, frame quality and
    near-duplicate suppression.

    Attributes:
        view: Weight of the ``viewpoint`` term against the concept term (both 1 for the
            whole pool).
        order: ``"capture"``: the input order is the capture path and the viewpoint
            distance is the cumulative image motion; ``"none"``: an unordered set, the
            distance is the appearance distance of grey thumbnails; ``"auto"``: capture
            order when consecutive frames look alike (:func:`is_ordered`).
        quality: Whether frame quality (blur, exposure) refines the viewpoint term.
        duplicate: Frames closer than this fraction of the median step between
            neighbours are near-duplicates (0: none).
        concept_cap: Largest HDBSCAN ``min_cluster_size`` (ignored when
            ``min_cluster_size`` is set).
        thumb_side: Long side of the grey thumbnails the motion is estimated on.
        motion: In capture order, how the motion coordinate is measured: ``"keyframe"``,
            each frame's displacement from a moving reference frame
            (:func:`conmax3d.features.motion.keyframe_motion`; a jittering or cycling pause
            adds nothing); ``"steps"``, the running sum of frame-to-frame steps (the
            variant benchmarked before, which a cycling pause inflates).
        spacing: ``"segments"``: in capture order, at most one pick in each of ``k``
            equal-motion segments (:func:`conmax3d.selectors.motion.motion_segments`; a
            partition matroid, so a still pause, which adds no motion, lies in one segment), the
            objective choosing the frame of each; ``"free"``: the near-duplicate groups
            only. Without capture order both are ``"free"``.
        core: With ``spacing = "segments"`` in capture order, the middle share of each
            segment's motion extent its pick may come from
            (:func:`conmax3d.selectors.motion.segment_cores`; 1: anywhere in it), among
            the segment's frames of its best quality level (with ``quality``; when none of
            them is in the middle, any of them). Below 1 it keeps the gap between
            neighbouring picks between ``1 - core`` and ``1 + core`` segment lengths
            unless the middle holds only worse frames.
        index_share: In capture order, the share of the frame count in the viewpoint
            coordinate (:func:`conmax3d.coverage.viewpoint.blend_with_index`; 0: the image
            motion alone, 1: the count of frames that moved, which is even spacing in
            capture order with pauses left out).
        revisit: With ``motion = "keyframe"``, a frame within this fraction of the
            keyframe reset of one of the 16 frames before its predecessor repeats that
            frame and adds no motion (:func:`conmax3d.features.motion.keyframe_motion`;
            0: off). A held stretch of photos a few degrees apart, cycled through, then
            adds nothing either; before, it added about one step per frame.
    """

    view: float = 1.0
    order: str = "auto"
    quality: bool = True
    duplicate: float = 0.25
    concept_cap: int = 16
    thumb_side: int = 128
    spacing: str = "segments"
    motion: str = "keyframe"
    index_share: float = 0.0
    core: float = 1.0
    revisit: float = REVISIT
    name: str = field(default="conmax3d", init=False)

    #: Parameters whose default changed the picks when they were added, with the value that
    #: keeps the picks of before (bench records made without the parameter were made so).
    BEFORE_ADDED: ClassVar[dict[str, Any]] = {"revisit": 0.0}

    #: The class as bench records name it (``selector.class`` of a run's settings): its
    #: module and name when the records were made, kept so that they still match.
    RECORDED_AS: ClassVar[str] = "conmax3d.selectors.conmax3d_view.ConMax3DView"

    def __post_init__(self) -> None:
        super().__post_init__()
        check_float("view", self.view, low=0.0)
        check_choice("order", self.order, ORDERS)
        check_float("duplicate", self.duplicate, low=0.0)
        check_int("concept_cap", self.concept_cap, low=2)
        check_int("thumb_side", self.thumb_side, low=16)
        check_choice("spacing", self.spacing, SPACINGS)
        check_choice("motion", self.motion, MOTIONS)
        check_float("index_share", self.index_share, low=0.0, high=1.0)
        check_float("core", self.core, low=0.0, high=1.0, low_open=True)
        check_float("revisit", self.revisit, low=0.0, high=1.0)

    def concept_min_cluster_size(self, n_frames: int) -> int | None:
        if self.min_cluster_size is not None:
            return self.min_cluster_size
        return capped_min_cluster_size(n_frames, self.concept_cap)

    def measure_side(self) -> int | None:
        return self.thumb_side

    def extra_terms(self, frames: FrameSet, k: int, ctx: SelectContext) -> ExtraTerms | None:
        t0 = time.perf_counter()
        n = len(frames)
        pool = ctx.pool_indices(n)
        m = measure_frames(
            frames,
            pool,
            thumb_side=self.thumb_side,
            cache=ctx.cache,
            executor=ctx.executor,
            progress=ctx.progress,
        )
        t1 = time.perf_counter()
        key = {
            "v": MOTION_VERSION,
            "motion": self.motion,
            "revisit": self.revisit,
            "size": list(frames.size),
            "thumb_side": self.thumb_side,
            "frames": pool_digest(frames, pool),
        }

        def coordinate_of(thumbs: np.ndarray) -> np.ndarray:
            # The coordinate is sequential (each frame against a reference): the one
            # per-pool step another k would redo, so it is cached with the pool's frames.
            return cached(
                ctx.cache,
                "view_motion",
                key,
                lambda: {"coordinate": motion_coordinate(thumbs, self.motion, self.revisit)},
            )["coordinate"]

        geo = viewpoint_geometry(
            m.thumbs,
            order=self.order,
            duplicate=self.duplicate,
            coordinate_of=coordinate_of,
            index_share=self.index_share,
        )
        quality = None
        levels = np.zeros(len(pool), np.int64)
        keep = None  # pool positions the picks may take (None: all)
        if self.quality and len(pool):
            neighbours = geo.neighbours(QUALITY_NEIGHBOURS)
            quality = relative_quality(m, neighbours)
            levels = quality_levels(quality)
            keep = best_of_neighbours(levels, neighbours) & ~outshone(m.sharpness, neighbours)
        view_items, n_view, w_view = geo.elements(k, levels)
        local_groups = geo.groups
        ordered = geo.ordered
        segmented = ordered and self.spacing == "segments" and len(pool) > 0
        if segmented:
            along = geo.from_first()
            segments, local_groups = eligible_segments(along, k, keep)
            if self.core < 1 or self.quality:
                # Each segment's best frames (and its middle, with core < 1).
                keep = segment_cores(along, segments, self.core, levels if self.quality else None)
        candidates = None if keep is None else [int(i) for i in np.asarray(pool)[keep]]
        timeline = _timeline(n, pool, geo, quality, keep, local_groups, segmented)
        items = [np.zeros(0, np.int64) for _ in range(n)]
        for j, i in enumerate(pool):
            items[i] = view_items[j]
        groups = -1 - np.arange(n)  # frames outside the pool: a group each
        groups[pool] = local_groups
        stats: dict[str, Any] = {
            "viewpoint_distance": _distance_name(ordered, self.motion, self.index_share),
            "n_duplicate_groups": len(np.unique(local_groups)),
        }
        if quality is not None:
            stats["quality_median"] = float(np.median(quality)) if len(quality) else 1.0
            stats["quality_below_half"] = int(np.sum(quality < 0.5))
        return ExtraTerms(
            terms=[Term("viewpoint", items, n_view, w_view * self.view)] if self.view > 0 else [],
            groups=groups
            if self.duplicate > 0 or (ordered and self.spacing == "segments")
            else None,
            candidates=candidates,
            stats=stats,
            timings={"frame quality": t1 - t0, "viewpoint": time.perf_counter() - t1},
            artifacts=timeline,
        )


def _timeline(
    n: int,
    pool: list[int],
    geo: ViewGeometry,
    quality: np.ndarray | None,
    keep: np.ndarray | None,
    segments: np.ndarray,
    segmented: bool,
) -> dict[str, np.ndarray]:
    """The report's capture timeline (:mod:`conmax3d.explain.timeline`), ``(n,)`` each:
    motion coordinate (NaN: unordered or outside the pool), quality (NaN: not measured),
    whether the frame may be picked, and its segment (-1: none)."""
    idx = np.asarray(pool, dtype=np.int64)
    position = np.full(n, np.nan)
    if geo.coordinate is not None:
        position[idx] = geo.coordinate
    q = np.full(n, np.nan)
    if quality is not None:
        q[idx] = quality
    eligible = np.zeros(n, dtype=bool)
    eligible[idx] = True if keep is None else keep
    segment = np.full(n, -1, dtype=np.int32)
    if segmented:
        segment[idx] = segments
    return {
        "view_position": position,
        "view_quality": q,
        "view_eligible": eligible,
        "view_segment": segment,
    }


def eligible_segments(
    coordinate: np.ndarray, k: int, eligible: np.ndarray | None
) -> tuple[list[list[int]], np.ndarray]:
    """The ``k`` equal-motion segments of the frames that may be picked, and every frame's.

    The segments are cut along ``coordinate`` among the ``eligible`` frames alone
    (:func:`conmax3d.selectors.motion.motion_segments`), so that no segment holds only
    frames a better neighbour stands in for (a blurred frame's own motion estimate can open
    a segment of its own); a frame that is not eligible joins the segment of the eligible
    frame before it (the first one's, before any).

    Args:
        coordinate: ``(n,)`` non-decreasing motion coordinate of the pool.
        k: The budget.
        eligible: ``(n,)`` bool, or None: every frame.

    Returns:
        ``(segments, groups)``: consecutive position lists of eligible frames, and the
        ``(n,)`` segment of every position.
    """
    n = len(coordinate)
    pos = np.arange(n) if eligible is None else np.flatnonzero(eligible)
    if len(pos) == 0:
        pos = np.arange(n)
    segments = [[int(pos[j]) for j in seg] for seg in motion_segments(coordinate[pos], k)]
    groups = np.zeros(n, dtype=np.int64)
    for g, seg in enumerate(segments):
        groups[seg] = g
    before = np.searchsorted(pos, np.arange(n), side="right") - 1
    rest = np.setdiff1d(np.arange(n), pos)
    groups[rest] = groups[pos[np.maximum(before[rest], 0)]]
    return segments, groups


def _distance_name(ordered: bool, motion: str, index_share: float) -> str:
    """What the viewpoint distance is, as selection.json and the report name it."""
    if not ordered:
        return "appearance"
    if index_share <= 0:
        return f"{motion} image motion"
    if index_share >= 1:
        return "frames that moved"
    return f"{motion} image motion + frames that moved ({index_share:g})"


# Its earlier name: old configs, bench records and the benchmark tables use it.
SELECTORS.alias("conmax3d-view", "conmax3d")


@dataclass
class ViewGeometry:
    """A pool's pose-free viewpoint geometry (pool positions).

    In capture order the distance is ``|m_i - m_j|`` along the motion coordinate ``m``,
    kept as ``m`` alone (the ``path_*`` functions of :mod:`conmax3d.coverage.viewpoint`, so
    memory grows with ``N``, not ``N**2``); without order it is the dense appearance
    distance matrix.

    Attributes:
        ordered: Whether the distance is the image motion along the capture.
        groups: ``(n,)`` near-duplicate group of each frame.
        weights: ``(n,)`` frame weights of the viewpoint term (sum 1).
        coordinate: ``(n,)`` non-decreasing motion coordinate (ordered), else None.
        appearance: ``(n, n)`` appearance distances (unordered), else None.
    """

    ordered: bool
    groups: np.ndarray
    weights: np.ndarray
    coordinate: np.ndarray | None = None
    appearance: np.ndarray | None = None

    @property
    def dist(self) -> np.ndarray:
        """``(n, n)`` viewpoint distances (built on demand in capture order: tests, plots)."""
        if self.coordinate is not None:
            return motion_distances(self.coordinate)
        assert self.appearance is not None
        return self.appearance

    def neighbours(self, count: int) -> list[np.ndarray]:
        """Each frame's ``count`` nearest frames in viewpoint, itself included."""
        if self.coordinate is not None:
            return path_neighbours(self.coordinate, count)
        return list(np.argsort(self.dist, axis=1, kind="stable")[:, :count])

    def elements(self, k: int, levels: np.ndarray) -> tuple[list[np.ndarray], int, np.ndarray]:
        """The viewpoint term's coverage items (:func:`viewpoint_elements`)."""
        if self.coordinate is not None:
            return path_elements(self.coordinate, k, self.weights, levels)
        unit = quantile_unit(self.dist, k)
        return viewpoint_elements(self.dist, k, self.weights, levels, unit=unit)

    def from_first(self) -> np.ndarray:
        """``(n,)`` distance of every frame from the first (``dist[0]``)."""
        if self.coordinate is not None:
            return np.abs(self.coordinate[0] - self.coordinate)
        return self.dist[0]


def motion_coordinate(
    thumbs: np.ndarray, motion: str = "keyframe", revisit: float = REVISIT
) -> np.ndarray:
    """``(n,)`` motion coordinate of grey thumbnails in capture order (``motion`` and
    ``revisit``: see :class:`ConMax3D`)."""
    if motion == "keyframe":
        return keyframe_motion(thumbs, revisit=revisit)
    return step_motion(thumbs).cumulative


def viewpoint_geometry(
    thumbs: np.ndarray,
    *,
    order: str,
    duplicate: float,
    motion: str = "keyframe",
    coordinate_of: Callable[[np.ndarray], np.ndarray] | None = None,
    index_share: float = 0.0,
) -> ViewGeometry:
    """Distances, order, near-duplicate groups and frame weights of grey thumbnails.

    Args:
        thumbs: ``(n, h, w)`` grey thumbnails in input order.
        order: ``"auto"``, ``"capture"`` or ``"none"`` (see :class:`ConMax3D`).
        duplicate: Near-duplicate threshold, a fraction of the median step (0: none).
        motion: ``"keyframe"`` or ``"steps"`` (see :class:`ConMax3D`).
        coordinate_of: Computes the motion coordinate of ``thumbs`` (default
            :func:`motion_coordinate` with ``motion``; the selector passes a cached one).
        index_share: Share of the frame count in the coordinate (see :class:`ConMax3D`).
    """
    n = len(thumbs)
    desc = appearance_descriptors(np.asarray(thumbs))
    ordered = order == "capture" or (order == "auto" and is_ordered(desc))
    if ordered:
        compute = coordinate_of or (lambda t: motion_coordinate(t, motion))
        c = np.asarray(compute(np.asarray(thumbs)), dtype=np.float64)
        eps = _duplicate_eps(path_steps(c), duplicate)
        if index_share > 0:
            c = blend_with_index(c, eps, index_share)
            eps = _duplicate_eps(path_steps(c), duplicate)
        groups = path_duplicate_groups(c, eps) if duplicate > 0 else np.arange(n)
        return ViewGeometry(True, groups, path_frame_weights(c, groups), coordinate=c)
    dist = appearance_distances(desc)
    steps = (dist + np.diag(np.full(n, np.inf))).min(axis=1) if n > 1 else np.zeros(0)
    eps = _duplicate_eps(steps, duplicate)
    groups = duplicate_groups(dist, eps, False) if duplicate > 0 else np.arange(n)
    return ViewGeometry(False, groups, frame_weights(dist, groups, False), appearance=dist)


def _duplicate_eps(steps: np.ndarray, duplicate: float) -> float:
    """The near-duplicate distance: ``duplicate`` times the median step (0 without steps)."""
    return duplicate * float(np.median(steps)) if len(steps) else 0.0
