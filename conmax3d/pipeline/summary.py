"""The few lines the ``select`` command prints after a run: what was picked, the coverages,
the times per stage.

Two coverages can appear, and each is named for what it measures: the concept coverage
(``stats["coverage"]`` of the ConMax3D selectors: the share of the concept pixels all frames
cover that the picks cover) and the view coverage that ``-k auto`` stops at
(:mod:`conmax3d.coverage.views`).
"""

from __future__ import annotations

from pathlib import Path

from conmax3d.features.frame_task import FRAME_TIMINGS
from conmax3d.outputs.selection import Selection


def summary(sel: Selection, out: Path) -> str:
    """The summary of ``sel``, saved in ``out``, as printed by ``conmax3d select``."""
    st = sel.result.stats
    lines = [
        f"selected {len(sel.indices)} of {len(sel.frames)} frames ({sel.result.method}) -> {out}"
    ]
    if "coverage" in st:
        lines.append(
            f"  concept coverage: {100 * st['coverage']:.1f}% of the concept pixels all "
            "frames cover"
        )
    if "n_concepts" in st:
        lines.append(
            f"  concepts: {st['n_concepts']}, outlier segments: "
            f"{100 * st['outlier_fraction']:.0f}% of {st['n_segments']}"
        )
    if sel.k_auto:
        lines.append(f"  k = {sel.k_auto['k']}: {sel.k_auto['rule']}{_reached(sel.k_auto)}")
    if sel.registration:
        chk = sel.registration["checks"]
        lines.append(
            "  registered (sparse SfM on the picks): "
            + " -> ".join(f"{100 * c['registered_fraction']:.0f}%" for c in chk)
        )
    lines += _times(sel.timings)
    lines.append("  frames: " + " ".join(sel.names))
    return "\n".join(lines)


def _reached(k_auto: dict) -> str:
    """`` (view coverage at k: 0.97)``: the curve's value at the k chosen (the curve stops
    once everything is covered, so past its end the value is its last)."""
    values = k_auto.get("values") or []
    if not values:
        return ""
    value = values[min(k_auto["k"], len(values)) - 1]
    return f" ({k_auto['curve']} coverage at k = {k_auto['k']}: {value:.3f})"


def _times(timings: dict[str, float]) -> list[str]:
    """The wall time of each stage, then the per-frame work as worker time (summed over the
    frames, so more than the wall time it took with several workers)."""
    wall = {k: v for k, v in timings.items() if k not in FRAME_TIMINGS}
    frame = {k: v for k, v in timings.items() if k in FRAME_TIMINGS}
    lines = ["  time: " + ", ".join(f"{k} {v:.1f}s" for k, v in wall.items())]
    if frame:
        lines.append(
            "  per-frame work (worker time, summed over the frames): "
            + ", ".join(f"{k} {v:.1f}s" for k, v in frame.items())
        )
    return lines
