"""The concept-only ConMax3D: pick the frames that together cover the most concept pixels.

Segment every frame, embed every segment, cluster the embeddings into concepts, then
greedily maximise the coverage of (concept, pixel) pairs (see :mod:`.coverage`). Poses
are never used. Registered as ``conmax3d-concepts`` (once the default ``conmax3d``; the
default is now its viewpoint variant, :mod:`conmax3d.selectors.conmax3d`),
with the variants ``conmax3d-paper`` and ``conmax3d-spread``.
"""

from __future__ import annotations

import logging
import time
from dataclasses import MISSING, asdict, dataclass, field, fields
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from conmax3d.concepts.cached import cached_concepts
from conmax3d.concepts.hdbscan import REDUCTIONS
from conmax3d.coverage.artifacts import segment_artifacts
from conmax3d.coverage.coverage import concept_elements, new_concepts
from conmax3d.coverage.objective import Term, combine_terms, concept_terms, term_gains
from conmax3d.coverage.spread import appearance_descriptors
from conmax3d.coverage.views import view_curve
from conmax3d.errors import check_choice, check_float, check_int
from conmax3d.registry import EMBEDDERS, SEGMENTERS, SELECTORS
from conmax3d.selectors.base import Pick, SelectContext, SelectionResult
from conmax3d.selectors.greedy import farthest_fill, greedy_after

if TYPE_CHECKING:
    from conmax3d.features.segment_table import SegmentTable
    from conmax3d.sources.base import FrameSet

log = logging.getLogger(__name__)

OUTLIER_RULES = ("discard", "singleton")


@dataclass
class ExtraTerms:
    """Terms a variant adds to the concept objective, and the picks they allow.

    Attributes:
        terms: The added terms (items indexed by frame, as the concept items).
        groups: ``(N,)`` group of each frame, at most one pick per group (near-duplicates),
            or None.
        candidates: Frames the constrained picks may take (a subset of the pool), or None
            for the whole pool.
        stats: Numbers for ``selection.json``'s stats.
        timings: Seconds per stage.
        artifacts: ``(N,)`` arrays for ``artifacts/conmax3d.npz`` (the report's timeline).
    """

    terms: list[Term]
    groups: np.ndarray | None = None
    candidates: list[int] | None = None
    stats: dict[str, Any] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)
    artifacts: dict[str, np.ndarray] = field(default_factory=dict)


STRATA = ("none", "order")
FIRST_RULES = ("coverage", "ends")


@SELECTORS.register("conmax3d-concepts")
@dataclass
class ConMax3DConcepts:
    """Concept coverage alone, pose-free (once the default, then named ``conmax3d``).

    Attributes:
        segmenter: Registered segmenter name.
        segmenter_params: Its keyword parameters.
        embedder: Registered embedder name.
        embedder_params: Its keyword parameters.
        reduce: Reduction before HDBSCAN (``"pca"`` or ``"none"``).
        dims: Dimensions kept by the reduction.
        min_cluster_size: HDBSCAN minimum cluster size (default ``max(2, N // 4)``;
            ``conmax3d`` caps it at ``concept_cap``).
        min_samples: HDBSCAN ``min_samples``. Default 3, not scikit-learn's
            ``min_cluster_size``, which made far more segments outliers
            (docs/design.md, "Concept extraction", has the measurements).
        bitmap_scale: P(i, c) bitmaps are the frame downscaled by this factor.
        spread: Weight of the pose-free appearance-representation term
            (:mod:`conmax3d.coverage.spread`); 0, the default, is the paper's objective.
        sharpness: Weight of the sharpness refinement of concept pixels
            (:mod:`conmax3d.coverage.quality`); 0 is the paper's objective.
        outliers: What happens to HDBSCAN's outlier segments: ``"discard"`` (the paper)
            or ``"singleton"`` (each becomes a concept of its own).
        strata: ``"none"`` (the paper) or ``"order"``: at most one pick in each of ``k``
            consecutive windows of the pool in input (capture) order, a partition-matroid
            constraint on the same objective. It uses the order of the frames, not poses.
        first: ``"coverage"`` (the paper: the greedy's own first pick, the frame with the
            most concept pixels) or ``"ends"``: the first and the last pool frames in input
            order are picked first, then the greedy goes on from them, so that the two ends
            of the capture path are always in (docs/design.md, "Levers tried on the concept
            objective").
    """

    segmenter: str = "felzenszwalb"
    segmenter_params: dict[str, Any] = field(default_factory=dict)
    embedder: str = "efficientnet"
    embedder_params: dict[str, Any] = field(default_factory=dict)
    reduce: str = "pca"
    dims: int = 16
    min_cluster_size: int | None = None
    min_samples: int | None = 3
    bitmap_scale: int = 4
    spread: float = 0.0
    sharpness: float = 0.0
    outliers: str = "discard"
    strata: str = "none"
    first: str = "coverage"
    name: str = field(default="conmax3d-concepts", init=False)

    #: The class as bench records name it (``selector.class`` of a run's settings): its
    #: module and name when the records were made, kept so that they still match.
    RECORDED_AS: ClassVar[str] = "conmax3d.selectors.conmax3d.ConMax3D"

    def __post_init__(self) -> None:
        self._drop_foreign_component_defaults()
        check_choice("reduce", self.reduce, REDUCTIONS)
        check_int("dims", self.dims, low=1)
        check_int("bitmap_scale", self.bitmap_scale, low=1)
        check_float("spread", self.spread, low=0.0)
        check_float("sharpness", self.sharpness, low=0.0)
        check_choice("outliers", self.outliers, OUTLIER_RULES)
        check_choice("strata", self.strata, STRATA)
        check_choice("first", self.first, FIRST_RULES)
        if self.min_cluster_size is not None:
            check_int("min_cluster_size", self.min_cluster_size, low=2)
        if self.min_samples is not None:
            check_int("min_samples", self.min_samples, low=1)
        # Fail on an unknown component now, not after minutes of work.
        SEGMENTERS.get(self.segmenter)
        EMBEDDERS.get(self.embedder)

    def _drop_foreign_component_defaults(self) -> None:
        # A variant's default parameters are meant for its default component: with
        # `conmax3d-paper --embedder color`, the crop mode would otherwise reach the color
        # embedder and fail. Parameters the caller gave are kept (and checked by the
        # component).
        by_name = {f.name: f for f in fields(self)}
        for role in ("segmenter", "embedder"):
            own = by_name[f"{role}_params"]
            defaults = own.default_factory() if own.default_factory is not MISSING else {}
            if (
                defaults
                and getattr(self, role) != by_name[role].default
                and getattr(self, f"{role}_params") == defaults
            ):
                setattr(self, f"{role}_params", {})

    def params(self) -> dict[str, Any]:
        p = asdict(self)
        p.pop("name")
        return p

    def concept_min_cluster_size(self, n_frames: int) -> int | None:
        """HDBSCAN's ``min_cluster_size`` for ``n_frames`` (None: the paper's ``N // 4``)."""
        return self.min_cluster_size

    def extra_terms(self, frames: FrameSet, k: int, ctx: SelectContext) -> ExtraTerms | None:
        """Objective terms beyond the concept ones (none here; variants add them)."""
        return None

    def measure_side(self) -> int | None:
        """Thumbnail side of the frame measures :meth:`extra_terms` reads (None: none), so
        that the segmenting pass stores them while it has each frame decoded."""
        return None

    def select(self, frames: FrameSet, k: int, ctx: SelectContext) -> SelectionResult:
        from conmax3d.features.segments import compute_segments

        k = check_int("k", k, low=1)
        segmenter = SEGMENTERS.create(self.segmenter, **self.segmenter_params)
        embedder = EMBEDDERS.create(self.embedder, **self.embedder_params)
        table = compute_segments(
            frames,
            segmenter,
            embedder,
            bitmap_scale=self.bitmap_scale,
            cache=ctx.cache,
            progress=ctx.progress,
            executor=ctx.executor,
            measure_side=self.measure_side(),
        )
        timings = dict(table.timings)
        t0 = time.perf_counter()
        ctx.progress("concepts", 0, 1)
        concepts = cached_concepts(
            ctx.cache,
            table.embeddings,
            n_frames=len(frames),
            min_cluster_size=self.concept_min_cluster_size(len(frames)),
            min_samples=self.min_samples,
            reduce=self.reduce,
            dims=self.dims,
            seed=ctx.seed,
        )
        ctx.progress("concepts", 1, 1)
        timings["concepts"] = time.perf_counter() - t0
        labels = concepts.labels
        if self.outliers == "singleton":
            labels = singleton_outliers(labels)
        t0 = time.perf_counter()
        extra = self.extra_terms(frames, k, ctx)
        if extra is not None:
            timings.update(extra.timings)
        result, order = select_by_coverage(
            table,
            labels,
            frames_n=len(frames),
            k=k,
            pool=ctx.pool_indices(len(frames)),
            spread=self.spread,
            sharpness=self.sharpness,
            strata=k if self.strata == "order" else 0,
            first=self.first,
            extra=extra,
        )
        timings["select"] = time.perf_counter() - t0
        result.method = self.name
        result.params = self.params()
        result.timings = timings
        result.stats.update(
            n_segments=len(table),
            segments_per_frame=len(table) / max(1, len(frames)),
            n_concepts=concepts.n_concepts,
            outlier_fraction=concepts.outlier_fraction,
            min_cluster_size=concepts.min_cluster_size,
            concept_fallback=concepts.fallback,
        )
        if extra is not None:
            result.stats.update(extra.stats)
        if concepts.fallback:
            result.warnings.append(f"HDBSCAN found no concept; fallback: {concepts.fallback}")
        result.artifacts = segment_artifacts(table, labels, concepts.reduced, frames)
        result.artifacts["curve_order"] = np.asarray(order, np.int32)
        result.artifacts["curve"] = np.asarray(result.curve or [], np.float64)
        if extra is not None:
            result.artifacts.update(extra.artifacts)
        t0 = time.perf_counter()
        desc = appearance_descriptors(result.artifacts["thumbs"])
        result.view_curve = view_curve(desc, ctx.pool_indices(len(frames)))[1]
        result.timings["view curve"] = time.perf_counter() - t0
        return result


def singleton_outliers(labels: np.ndarray) -> np.ndarray:
    """Labels with every outlier (``-1``) turned into a concept of its own."""
    out = np.asarray(labels).copy()
    bad = np.flatnonzero(out < 0)
    start = max(int(out.max()) + 1, 0) if out.size else 0
    out[bad] = start + np.arange(bad.size)
    return out


def frame_features(table: SegmentTable, n_frames: int) -> np.ndarray:
    """One descriptor per frame: the area-weighted mean of its segment embeddings."""
    feats = np.zeros((n_frames, table.embeddings.shape[1]), dtype=np.float64)
    np.add.at(feats, table.frame, table.embeddings * table.area[:, None])
    norms = np.linalg.norm(feats, axis=1, keepdims=True)
    return feats / np.maximum(norms, 1e-12)


def _union_size(items: list[np.ndarray], n_el: int, chosen: list[int]) -> int:
    """Elements in the union of ``items[chosen]`` (a mask, not a sort of their concatenation:
    one byte per element instead of the pool's elements twice)."""
    mask = np.zeros(n_el, dtype=bool)
    for i in chosen:
        mask[items[i]] = True
    return int(np.count_nonzero(mask))


def select_by_coverage(
    table: SegmentTable,
    labels: np.ndarray,
    *,
    frames_n: int,
    k: int,
    pool: list[int],
    spread: float = 0.0,
    sharpness: float = 0.0,
    strata: int = 0,
    first: str = "coverage",
    extra: ExtraTerms | None = None,
) -> tuple[SelectionResult, list[int]]:
    """Greedy concept-pixel coverage over ``pool``, then the fill rule if needed.

    The greedy runs to exhaustion once (its first ``k`` picks are what a run with budget
    ``k`` returns), which also gives the coverage curve for every budget. When the
    objective is exhausted before ``k`` frames, the remaining picks are made by
    farthest-point sampling of the frames' mean embeddings (:func:`farthest_fill`) and
    marked ``filled``.

    Args:
        spread: Weight of the appearance-representation term (:mod:`.spread`) against
            concept coverage, both normalised to 1 for the whole set; 0 is the paper's
            objective. ``Pick.gain`` stays U(S, i) in concept-pixels either way, and
            ``Pick.score`` holds the combined objective's gain.
        sharpness: Weight of the sharpness refinement (:mod:`.quality`), normalised the
            same way.
        strata: When > 0, at most one pick in each of ``strata`` consecutive windows of
            the pool (partition-matroid greedy); 0: unconstrained.
        first: ``"coverage"`` or ``"ends"`` (see :class:`ConMax3DConcepts`).
        extra: Further weighted terms and near-duplicate groups (a variant's); each
            pick then records its gain in every term (``Pick.term_gains``) and the term
            of the largest (``Pick.term``).

    Returns:
        The result and the full greedy order (until nothing is left to gain).
    """
    items, n_el = concept_elements(table.frame, labels, table.bits, table.n_pix, frames_n)
    pool_total = float(_union_size(items, n_el, pool))
    added = extra.terms if extra is not None else []
    weighted = spread > 0 or sharpness > 0 or bool(added)
    groups = None
    if strata > 0 and pool:
        from conmax3d.selectors.windows import even_windows

        groups = -1 - np.arange(frames_n)  # frames outside the pool: a group each
        for g, window in enumerate(even_windows(pool, strata)):
            groups[window] = g
    elif extra is not None and extra.groups is not None:
        groups = extra.groups
    terms: list[Term] = []
    objective, n_obj, weights = items, n_el, None
    if weighted and pool:
        terms = concept_terms(table, items, n_el, pool_total, spread=spread, sharpness=sharpness)
        objective, n_obj, weights = combine_terms([*terms, *added])
        terms = [*terms, *added]
    # With a budget of 1, only the first end is forced; the greedy order goes on from it.
    seeds = list(dict.fromkeys([pool[0], pool[-1]]))[:k] if first == "ends" and pool else []
    allowed = extra.candidates if extra is not None and extra.candidates is not None else pool
    steps = greedy_after(
        objective, n_obj, len(pool), seeds, weights=weights, candidates=allowed, groups=groups
    )
    if groups is not None and len(steps) >= min(strata if strata > 0 else k, len(pool)):
        # Past the k constrained picks (strata, or a variant's groups: one pick per motion
        # segment), the curve goes on with the unconstrained concept greedy on what is left,
        # so the report's coverage-versus-budget curve covers every k.
        taken = [st.item for st in steps]
        steps += greedy_after(items, n_el, len(pool), taken, candidates=pool)[len(taken) :]
    order = [s.item for s in steps]
    # Concept-pixel gains along the order (the steps' gains when no extra term is weighted).
    covered = np.zeros(n_el, dtype=bool)
    gains: list[int] = []
    totals: list[int] = []
    for i in order:
        gains.append(int(np.count_nonzero(~covered[items[i]])))
        covered[items[i]] = True
        totals.append((totals[-1] if totals else 0) + gains[-1])
    curve = [t / pool_total for t in totals] if pool_total > 0 else []
    news = new_concepts(items, table.n_pix, order[:k])
    per_term = term_gains(terms, order[:k]) if added else [{} for _ in order[:k]]
    picks = [
        Pick(
            index=i,
            gain=g,
            coverage=c,
            new_concepts=nc,
            score=st.gain if weighted else None,
            term=max(tg, key=tg.__getitem__) if tg and max(tg.values()) > 0 else None,
            term_gains=tg,
        )
        for i, g, c, nc, st, tg in zip(order[:k], gains, curve, news, steps, per_term, strict=False)
    ]
    warnings = []
    if len(picks) < min(k, len(pool)):
        extra_picks = farthest_fill(
            frame_features(table, frames_n), order[:k], pool, min(k, len(pool)) - len(picks)
        )
        cov = picks[-1].coverage if picks else 0.0
        picks += [Pick(index=i, gain=0.0, coverage=cov, filled=True) for i in extra_picks]
        msg = (
            f"concept coverage was exhausted after {len(order)} frames; "
            f"{len(extra_picks)} more chosen by farthest-point sampling of frame embeddings"
        )
        warnings.append(msg)  # logged once, by the pipeline, as a warning
    result = SelectionResult(
        method="conmax3d",
        picks=picks,
        curve=curve,
        unit="concept-pixels",
        warnings=warnings,
        stats={"coverage": picks[-1].coverage if picks else 0.0},
    )
    return result, order


@SELECTORS.register("conmax3d-paper")
@dataclass
class ConMax3DPaper(ConMax3DConcepts):
    """ConMax3D exactly as the paper describes it: masked-crop embeddings, HDBSCAN on the
    raw vectors, outliers discarded. Kept unchanged so every variant is measured against it.
    """

    embedder_params: dict[str, Any] = field(default_factory=lambda: {"mode": "crop"})
    reduce: str = "none"
    min_samples: int | None = None
    name: str = field(default="conmax3d-paper", init=False)
    RECORDED_AS: ClassVar[str] = "conmax3d.selectors.conmax3d.ConMax3DPaper"


@SELECTORS.register("conmax3d-spread")
@dataclass
class ConMax3DSpread(ConMax3DConcepts):
    """Experimental: ConMax3D plus the appearance-representation term (weight 1), so that
    frames far along the camera path count (docs/design.md, "Levers tried on the concept
    objective").
    """

    spread: float = 1.0
    name: str = field(default="conmax3d-spread", init=False)
    RECORDED_AS: ClassVar[str] = "conmax3d.selectors.conmax3d.ConMax3DSpread"
