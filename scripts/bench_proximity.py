"""How much of the benchmark's test PSNR is explained by camera proximity (issue 6 study).

Usage::

    python scripts/bench_proximity.py benchmarks/results/llff_splatcpu_126 [--n-nearest 2]

For every scene of the results folder it fits ``psnr(view) = a(view) + b * log(d)``, where
``d`` is the mean distance from the test camera to its ``n`` nearest training cameras
(:mod:`conmax3d.bench.harness.proximity`), and prints the within-view correlation, the variance
explained, the measured and predicted mean PSNR of every (method, k), and what the model
predicts for two pose-aware references: uniform sampling and an oracle k-median on the true
camera centres. Poses come from the scenes themselves; the selectors never saw them.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from conmax3d.bench.harness.oracle import camera_k_median  # noqa: E402
from conmax3d.bench.harness.proximity import (  # noqa: E402
    ProximityModel,
    fit_proximity_model,
    view_distances,
)
from conmax3d.selectors.windows import evenly_spaced  # noqa: E402
from conmax3d.sources import open_source  # noqa: E402


def load_runs(root: Path) -> list[dict]:
    runs = []
    for mpath in sorted(root.glob("*/*/k*/*/metrics.json")):
        metrics = json.loads(mpath.read_text())
        sel = json.loads((mpath.parent / "selection.json").read_text())
        runs.append(
            {
                "scene": metrics["run"]["scene"],
                "method": metrics["run"]["method"],
                "k": int(metrics["run"]["k"]),
                "picks": [int(p["index"]) for p in sel["picks"]],
                "test": [int(t) for t in sel["test_indices"]],
                "pool": [int(p) for p in sel.get("pool") or []],
                "path": sel["input"]["path"],
                "views": [(int(v["index"]), float(v["psnr"])) for v in metrics["per_view"]],
                "psnr": float(metrics["mean"]["psnr"]),
            }
        )
    return runs


def load_centers(runs: list[dict]) -> dict[str, np.ndarray]:
    """Camera centres of every scene path the runs use."""
    centers: dict[str, np.ndarray] = {}
    for r in runs:
        if r["path"] not in centers:
            fs = open_source(r["path"])
            if fs.cameras is None:
                raise SystemExit(f"{r['path']}: no poses")
            centers[r["path"]] = fs.cameras.centers
    return centers


def scene_models(
    runs: list[dict], centers: dict[str, np.ndarray], n_nearest: int
) -> tuple[dict[str, ProximityModel], list[np.ndarray]]:
    """The fitted model of every scene, and each run's per-view distances (run order)."""
    dists = [
        view_distances(centers[r["path"]], r["picks"], [v for v, _ in r["views"]], n_nearest)
        for r in runs
    ]
    rows: dict[str, list[tuple[int, float, float]]] = defaultdict(list)
    for r, d in zip(runs, dists, strict=True):
        rows[r["scene"]] += [(v, di, p) for (v, p), di in zip(r["views"], d, strict=True)]
    return {scene: fit_proximity_model(rs) for scene, rs in rows.items()}, dists


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("results", type=Path)
    ap.add_argument("--n-nearest", type=int, default=2)
    args = ap.parse_args(argv)
    runs = load_runs(args.results)
    if not runs:
        print(f"no finished runs under {args.results}", file=sys.stderr)
        return 1
    centers = load_centers(runs)
    models, dists = scene_models(runs, centers, args.n_nearest)
    by_scene: dict[str, list[dict]] = defaultdict(list)
    for r in runs:
        by_scene[r["scene"]].append(r)
    print(f"Proximity model, n_nearest = {args.n_nearest}\n")
    print("| scene | runs | within-view corr(PSNR, log d) | R² | slope dB/log-unit |")
    print("|---|---:|---:|---:|---:|")
    for scene, rs in sorted(by_scene.items()):
        m = models[scene]
        print(f"| {scene} | {len(rs)} | {m.corr:.2f} | {m.r2:.2f} | {m.slope:.2f} |")
    print("\n| scene | method | k | measured PSNR | predicted | mean d |")
    print("|---|---|---:|---:|---:|---:|")
    cells: dict[tuple[str, str, int], list[tuple[float, float, float]]] = defaultdict(list)
    for r, d in zip(runs, dists, strict=True):
        views = [v for v, _ in r["views"]]
        pred = float(models[r["scene"]].predict(views, d).mean())
        cells[(r["scene"], r["method"], r["k"])].append((r["psnr"], pred, float(d.mean())))
    for (scene, method, k), vals in sorted(cells.items()):
        a = np.array(vals)
        print(
            f"| {scene} | {method} | {k} | {a[:, 0].mean():.2f} | {a[:, 1].mean():.2f} "
            f"| {a[:, 2].mean():.3f} |"
        )
    print("\nPose-aware references under the same model (predicted mean PSNR):\n")
    print("| scene | k | uniform | oracle k-median on camera centres |")
    print("|---|---:|---:|---:|")
    for scene, rs in sorted(by_scene.items()):
        r0 = rs[0]
        c = centers[r0["path"]]
        test = r0["test"]
        pool = r0["pool"] or [i for i in range(len(c)) if i not in set(test)]
        for k in sorted({r["k"] for r in rs}):
            out = []
            for picks in (
                [pool[p] for p in evenly_spaced(len(pool), k)],
                camera_k_median(c, pool, k),
            ):
                d = view_distances(c, picks, test, args.n_nearest)
                out.append(float(models[scene].predict(test, d).mean()))
            print(f"| {scene} | {k} | {out[0]:.2f} | {out[1]:.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
