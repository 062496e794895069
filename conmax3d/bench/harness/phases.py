"""The "holdout-phases" summary: each method's mean over test-grid phases, and its spread.

Under the ``holdout-phases`` protocol every (scene, method, k) is run at several offsets of
the every-``n``-th test grid (``RunSpec.phase``). Within a phase every method is scored on
the same test views; across phases the views differ, so a method is summarised by the mean
over phases of its per-phase mean (over selection and trainer seeds), with the population
standard deviation over phases as the spread.
"""

from __future__ import annotations

from collections import defaultdict
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from conmax3d.bench.harness.results import RunResult


def phase_means(
    runs: list[RunResult], metric: str = "psnr"
) -> dict[tuple[str, str, int], dict[int, float]]:
    """Per (scene, method, k): ``{phase: mean of metric over that phase's runs}``."""
    groups: dict[tuple[str, str, int, int], list[float]] = defaultdict(list)
    for r in runs:
        if r.phase is not None and metric in r.mean:
            groups[(r.scene, r.method, r.k, r.phase)].append(float(r.mean[metric]))
    out: dict[tuple[str, str, int], dict[int, float]] = defaultdict(dict)
    for (scene, method, k, phase), vals in groups.items():
        out[(scene, method, k)][phase] = float(np.mean(vals))
    return dict(out)


def phase_table(runs: list[RunResult], methods: list[str], metric: str = "psnr") -> list[str]:
    """Markdown rows per scene, method and k: ``metric`` per phase, mean ± std over phases.

    Args:
        runs: Finished runs (those without a phase are ignored).
        methods: Row order of the methods.
        metric: The metric tabulated.

    Returns:
        The table's lines; empty when no run has a phase.
    """
    means = phase_means(runs, metric)
    if not means:
        return []
    phases = sorted({p for cell in means.values() for p in cell})
    lines = [
        "| scene | method | k | " + " | ".join(f"phase {p}" for p in phases) + " | mean ± std |",
        "|---|---|---:|" + "---:|" * (len(phases) + 1),
    ]
    for scene in sorted({s for s, _, _ in means}):
        for method in methods:
            for k in sorted({k for s, m, k in means if s == scene and m == method}):
                cell = means[(scene, method, k)]
                vals = np.array([cell[p] for p in phases if p in cell])
                cols = [f"{cell[p]:.2f}" if p in cell else "–" for p in phases]
                spread = f" ± {vals.std():.2f}" if len(vals) > 1 else ""
                note = "" if len(vals) == len(phases) else f" ({len(vals)} phases)"
                cols.append(f"{vals.mean():.2f}{spread}{note}")
                lines.append(f"| {scene} | {method} | {k} | " + " | ".join(cols) + " |")
    return lines
