"""Summarise a benchmark results folder: markdown tables and bar charts.

:func:`summarize` reads every ``<scene>/<method>/k<k>/<run>/metrics.json`` under a results
folder (see :mod:`conmax3d.bench.harness.run`) and writes ``summary.md`` with, in the paper's
layout (one row per method and k; PSNR, SSIM, LPIPS columns), one table per scene and one
for the mean over scenes, plus ``summary_<scene>.png`` bar charts. Each cell is the mean
over the repeated runs of that method and k (selection seeds x trainer seeds) with the
spread ``± std`` (population std over runs) and the run count; the mean-over-scenes table
averages the per-scene means of the scenes that have that method and k.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from conmax3d.bench.harness.phases import phase_table
from conmax3d.bench.harness.results import METRICS, RunResult, aggregate, collect
from conmax3d.errors import InputError


def _fmt(cell: tuple[float, float | None, int] | None, fmt: str, show_n: bool) -> str:
    if cell is None:
        return "–"
    mean, std, n = cell
    text = fmt.format(mean)
    if std is not None:
        text += f" ± {fmt.format(std)}"
    if show_n and n > 1:
        text += f" (n={n})"
    return text


def _order(methods: set[str], preferred: list[str]) -> list[str]:
    return [m for m in preferred if m in methods] + sorted(methods - set(preferred))


def _table(
    rows: list[tuple[str, int, dict[str, Any]]], metrics: list[str], show_n: bool = True
) -> list[str]:
    head = "| method | k | " + " | ".join(METRICS[m][0] for m in metrics) + " |"
    sep = "|---|---:|" + "---:|" * len(metrics)
    lines = [head, sep]
    # Best mean per k in bold.
    best: dict[tuple[int, str], float] = {}
    for _, k, cell in rows:
        for m in metrics:
            if m in cell:
                v = cell[m][0]
                hib = METRICS[m][1]
                cur = best.get((k, m))
                if cur is None or (v > cur if hib else v < cur):
                    best[(k, m)] = v
    for method, k, cell in rows:
        cols = []
        for m in metrics:
            text = _fmt(cell.get(m), METRICS[m][2], show_n)
            if m in cell and cell[m][0] == best.get((k, m)):
                text = f"**{text}**"
            cols.append(text)
        lines.append(f"| {method} | {k} | " + " | ".join(cols) + " |")
    return lines


def _settings(runs: list[RunResult]) -> list[str]:
    def values(key: str) -> str:
        vals = sorted({json.dumps(r.config.get(key)) for r in runs})
        return ", ".join(v.strip('"') for v in vals)

    backends = sorted({r.backend for r in runs})
    offsets = sorted(
        {r.phase if r.phase is not None else int(r.config.get("holdout_offset") or 0) for r in runs}
    )
    protocol = values("protocol")
    if protocol in ("holdout", "holdout-phases") and values("holdout_every") != "null":
        protocol += (
            f" (every {values('holdout_every')}th frame by sorted name from position "
            f"{', '.join(map(str, offsets))})"
        )
    return [
        f"- protocol: {protocol}",
        f"- training / evaluation resolution: long side {values('long_side')} px",
        f"- iterations: {values('iterations')}",
        f"- backend: {', '.join(backends)}",
        f"- selection working resolution: long side {values('select_long_side')} px",
        "- cells: mean over repeated runs (selection seeds x trainer seeds) ± population std "
        "(n = number of runs; no ± for a single run); bold: best mean per k",
    ]


def difference_table(
    agg: dict[tuple[str, str, int], dict[str, Any]],
    reference: str,
    *,
    metric: str = "psnr",
    methods_order: list[str] | None = None,
) -> list[str]:
    """Markdown rows: each method's per-scene ``metric`` minus ``reference``'s, same k.

    Columns: every scene, the mean over the scenes both have, and the worst scene (the
    issue-6 target reads "mean at least +0.5 dB, no scene below -0.3 dB"). Empty when the
    reference has no runs.
    """
    scenes = sorted({s for s, _, _ in agg})
    ks = sorted({k for _, _, k in agg})
    methods = _order({m for _, m, _ in agg} - {reference}, methods_order or [])
    if not any(m == reference for _, m, _ in agg):
        return []
    lines = [
        "| method | k | " + " | ".join(scenes) + " | mean | worst |",
        "|---|---:|" + "---:|" * (len(scenes) + 2),
    ]
    for method in methods:
        for k in ks:
            diffs: dict[str, float] = {}
            for scene in scenes:
                a, b = agg.get((scene, method, k), {}), agg.get((scene, reference, k), {})
                if metric in a and metric in b:
                    diffs[scene] = a[metric][0] - b[metric][0]
            if not diffs:
                continue
            cols = [f"{diffs[s]:+.2f}" if s in diffs else "–" for s in scenes]
            vals = list(diffs.values())
            cols += [f"{np.mean(vals):+.2f} (n={len(vals)})", f"{min(vals):+.2f}"]
            lines.append(f"| {method} | {k} | " + " | ".join(cols) + " |")
    return lines


def summarize(
    results_dir: str | os.PathLike[str],
    *,
    charts: bool = True,
    methods_order: list[str] | None = None,
    reference: str = "uniform",
) -> Path:
    """Write ``summary.md`` (and bar charts) for a results folder; return its path.

    Args:
        results_dir: A folder written by :func:`conmax3d.bench.harness.run.run_bench`.
        charts: Also write ``summary_<scene>.png`` bar charts.
        methods_order: Row order of the methods (others follow, sorted).
        reference: Method the PSNR-difference table is relative to.

    Raises:
        InputError: No finished run under ``results_dir``.
    """
    root = Path(results_dir)
    runs = collect(root)
    if not runs:
        raise InputError(f"{root}: no finished benchmark runs (metrics.json) found")
    preferred = methods_order or [
        "conmax3d",
        "conmax3d-concepts",
        "pcm",
        "fvs",
        "random",
        "uniform",
        "thumbnail",
        "sharpness",
        "motion",
    ]
    agg = aggregate(runs)
    metrics = [m for m in METRICS if any(m in r.mean for r in runs)]
    scenes = sorted({r.scene for r in runs})
    methods = _order({r.method for r in runs}, preferred)
    ks = sorted({r.k for r in runs})

    lines = ["# Benchmark summary", "", *_settings(runs), ""]
    # Mean over scenes of the per-scene means.
    mean_rows = []
    for method in methods:
        for k in ks:
            cells = [agg[(s, method, k)] for s in scenes if (s, method, k) in agg]
            if not cells:
                continue
            row: dict[str, Any] = {}
            for m in metrics:
                vals = [c[m][0] for c in cells if m in c]
                stds = [c[m][1] for c in cells if m in c and c[m][1] is not None]
                if vals:
                    # Spread: mean of the per-scene spreads (scenes with repeated runs).
                    spread = float(np.mean(stds)) if stds else None
                    row[m] = (float(np.mean(vals)), spread, len(vals))
            mean_rows.append((method, k, row))
    lines += [
        f"## Mean over scenes ({', '.join(scenes)})",
        "",
        "Mean of the per-scene means of the scenes that have the method and k; "
        "± = mean of the per-scene spreads",
        "",
    ]
    lines += _table(mean_rows, metrics, show_n=False)
    diff = difference_table(agg, reference, methods_order=preferred)
    if diff:
        lines += [
            "",
            f"## PSNR difference to {reference} (dB; same scene and k)",
            "",
            *diff,
        ]
    phases = phase_table(runs, methods)
    if phases:
        lines += [
            "",
            "## Holdout phases (PSNR per test-grid phase; mean ± std over phases)",
            "",
            *phases,
        ]
    for scene in scenes:
        rows = [(m, k, agg[(scene, m, k)]) for m in methods for k in ks if (scene, m, k) in agg]
        lines += ["", f"## {scene}", ""]
        lines += _table(rows, metrics)
        if charts:
            png = _bar_chart(root / f"summary_{scene}.png", scene, rows, metrics)
            lines += ["", f"![{scene}]({png.name})"]
    failed = sorted(root.glob("*/*/k*/*/error.json"))
    if failed:
        lines += ["", "## Failed runs", ""]
        for path in failed:
            try:
                err = json.loads(path.read_text())
                why = f"{err.get('stage')}: {err.get('message')}"
            except (OSError, ValueError):
                why = "unreadable error.json"
            lines.append(f"- `{path.parent.relative_to(root)}`: {why}")
    out = root / "summary.md"
    out.write_text("\n".join(lines) + "\n")
    return out


def _bar_chart(
    path: Path, scene: str, rows: list[tuple[str, int, dict[str, Any]]], metrics: list[str]
) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = list(dict.fromkeys(m for m, _, _ in rows))
    ks = sorted({k for _, k, _ in rows})
    fig, axes = plt.subplots(1, len(metrics), figsize=(3.6 * len(metrics), 3.4), squeeze=False)
    width = 0.8 / max(len(ks), 1)
    x = np.arange(len(methods))
    for ax, m in zip(axes[0], metrics, strict=True):
        for j, k in enumerate(ks):
            means, errs = [], []
            for method in methods:
                cell = next((c for mm, kk, c in rows if mm == method and kk == k), {})
                v = cell.get(m)
                means.append(v[0] if v else np.nan)
                errs.append(v[1] if v and v[1] is not None else 0.0)
            ax.bar(
                x + (j - (len(ks) - 1) / 2) * width,
                means,
                width,
                yerr=errs,
                label=f"k={k}",
                capsize=2,
            )
        ax.set_title(METRICS[m][0])
        ax.set_xticks(x)
        ax.set_xticklabels(methods, rotation=45, ha="right", fontsize=8)
        finite = [c[m][0] for _, _, c in rows if m in c and np.isfinite(c[m][0])]
        if finite and m == "psnr":
            lo, hi = min(finite), max(finite)
            ax.set_ylim(max(0.0, lo - 0.15 * (hi - lo + 1)), hi + 0.15 * (hi - lo + 1))
    axes[0][0].legend(fontsize=7)
    fig.suptitle(scene)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
