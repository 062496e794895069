"""The capture timeline: where along the capture each pick lies, and why it won.

The default selector stores, per frame (``artifacts/conmax3d.npz``, docs/selection-schema.md):
its position on the pose-free motion coordinate (capture order only), its quality against
its viewpoint neighbours, whether it may be picked (no better neighbour stands in for it)
and its equal-motion segment. The figure draws the coordinate along the frames, each frame
coloured by its quality, the segment boundaries, and the picks coloured by the term that won
each (``term`` in selection.json). That is where a capture's ends left out, or a blurred
frame picked, show.
"""

from __future__ import annotations

from collections import Counter
from itertools import pairwise
from typing import TYPE_CHECKING

import numpy as np

from conmax3d.coverage.viewpoint import QUALITY_THRESHOLDS, quality_levels
from conmax3d.explain.htmlparts import esc
from conmax3d.explain.svgplot import SvgPlot

if TYPE_CHECKING:
    from pathlib import Path

    from conmax3d.explain.page import Page

#: Artifact keys of the timeline (all ``(N,)``, input order).
TIMELINE_KEYS = ("view_position", "view_quality", "view_eligible", "view_segment")

#: Marker colour of each quality level (:func:`conmax3d.coverage.viewpoint.quality_levels`),
#: the worst first.
LEVEL_COLOURS = ("#d95f02", "#e6ab02", "#1b9e77")
assert len(LEVEL_COLOURS) == len(QUALITY_THRESHOLDS) + 1

#: Pick colour per winning term.
TERM_COLOURS = {"concepts": "#1f4e79", "viewpoint": "#7b3294"}
OTHER_TERM = "#c00000"


def timeline_svg(
    out: Path,
    arrays: dict[str, np.ndarray],
    picks: list[tuple[int, str]],
) -> None:
    """Write the timeline figure.

    Args:
        out: SVG to write.
        arrays: The run's :data:`TIMELINE_KEYS` arrays (``view_position`` may be all NaN:
            an unordered set, drawn by quality alone).
        picks: ``(frame index, winning term)`` in pick order.
    """
    pos = np.asarray(arrays["view_position"], np.float64)
    quality = np.asarray(arrays["view_quality"], np.float64)
    eligible = np.asarray(arrays["view_eligible"], bool)
    segment = np.asarray(arrays["view_segment"], np.int64)
    n = len(pos)
    ordered = bool(np.isfinite(pos).any())
    if ordered:
        lo, hi = float(np.nanmin(pos)), float(np.nanmax(pos))
        y = (pos - lo) / (hi - lo) if hi > lo else np.zeros(n)
        ylabel = "motion along the capture (fraction of the whole)"
    else:
        y = np.where(np.isfinite(quality), quality, 0.0)
        ylabel = "frame quality against its viewpoint neighbours"
    plot = SvgPlot(
        (-0.5, n - 0.5),
        (-0.04, 1.06),
        height=380,
        title="Capture timeline: frames in input order (rings: outshone), picks by winning term",
        xlabel="frame (input order)",
        ylabel=ylabel,
        integer_x=True,
        legend_at="upper left" if ordered else "lower right",
    )
    bounds = np.flatnonzero((segment[1:] != segment[:-1]) & (segment[1:] >= 0)) + 1
    for b in bounds:
        plot.vline(float(b) - 0.5, color="#bbbbbb", width=0.8, dash="3,3")
    idx = np.arange(n)
    if ordered:
        plot.line(idx, y, color="#888888", width=1.0)
    size = 2.5 if n <= 300 else 1.5
    finite = np.isfinite(quality)
    levels = quality_levels(np.where(finite, quality, 0.0))
    labels = _level_labels()
    for level in reversed(range(len(LEVEL_COLOURS))):  # the legend lists the best first
        colour, label = LEVEL_COLOURS[level], labels[level]
        band = finite & (levels == level)
        fill = band & eligible
        plot.markers(
            idx[fill], y[fill], color=colour, size=size, label=label if band.any() else None
        )
        hollow = band & ~eligible  # outshone: a ring of its band's colour
        plot.markers(idx[hollow], y[hollow], color="#ffffff", edge=colour, size=size)
    if (~finite).any():
        plot.markers(idx[~finite], y[~finite], color="#aaaaaa", size=size, label="no quality")
    for term in sorted({t for _, t in picks}):
        sel = [i for i, t in picks if t == term]
        plot.markers(
            sel,
            y[sel],
            color=TERM_COLOURS.get(term, OTHER_TERM),
            size=5.0,
            square=True,
            label=f"pick won by {term}",
        )
    plot.save(out)


def _level_labels() -> list[str]:
    """Legend text of each quality level, the worst first."""
    t = QUALITY_THRESHOLDS
    between = [f"quality {lo:g}-{hi:g}" for lo, hi in pairwise(t)]
    return [f"quality < {t[0]:g}", *between, f"quality >= {t[-1]:g}"]


def timeline_section(page: Page) -> None:
    """The report's timeline section (nothing for a run without the timeline arrays)."""
    arrays = page.run.conmax3d
    if arrays is None or any(key not in arrays for key in TIMELINE_KEYS):
        return
    run = page.run
    picks = [(int(p["index"]), str(p.get("term") or "concepts")) for p in run.picks]
    timeline_svg(page.fig_dir / "timeline.svg", arrays, picks)
    quality = np.asarray(arrays["view_quality"], np.float64)
    eligible = np.asarray(arrays["view_eligible"], bool)
    wins = Counter(term for _, term in picks)
    won = ", ".join(f"{n} by {term}" for term, n in sorted(wins.items()))
    low = int(np.sum(np.isfinite(quality) & (quality < QUALITY_THRESHOLDS[0])))
    page.parts.append(
        "<h2 id='timeline'>Capture timeline</h2><figure class='fig'>"
        f"<img src='{page.rel('timeline.svg')}' alt='capture timeline'><figcaption>"
        + esc(
            f"Every frame in input order, on the pose-free motion coordinate when the "
            f"frames follow the capture path (else by quality alone), coloured by its "
            f"quality against its viewpoint neighbours; a hollow marker is a frame a sharper "
            f"or better-exposed neighbour stands in for, which no term may pick. Dashed "
            f"lines: the equal-motion segments, at most one pick each. Squares: the "
            f"{len(picks)} picks ({won}). {low} of {len(quality)} frames are below half "
            f"quality, {int(np.sum(~eligible))} are outshone."
        )
        + "</figcaption></figure>"
    )
