"""How much a method's benchmark standing depends on the phase of the test grid (issue 6).

Usage::

    python scripts/bench_phase.py benchmarks/results/llff_splatcpu_126 [--data ../shared/data]
        [--methods uniform fvs conmax3d conmax3d@strata] [--every 8]

The holdout protocol tests on every 8th frame from position 0. Uniform sampling at k close
to N / 8 puts its picks next to those test views by construction; with the grid in another
phase it may not. For every phase (0 .. every-1) this script re-runs the selectors on that
phase's pool (selection only, no training) and measures the mean log distance from each
test camera to its two nearest picks; the slope fitted on the results folder
(:mod:`conmax3d.bench.harness.proximity`) turns the difference to uniform into predicted dB. It
prints the phase-0 prediction (the benchmark's protocol) next to the mean over phases.
Variants ``name@label`` take their parameters from the results folder's runs.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from conmax3d.bench.harness import oracle  # noqa: E402, F401  (registers the oracle references)
from conmax3d.bench.harness.config import BenchConfig, holdout_split, selector_name  # noqa: E402
from conmax3d.bench.harness.proximity import EPS, view_distances  # noqa: E402
from conmax3d.pipeline.select import select  # noqa: E402
from conmax3d.sources import open_source  # noqa: E402

sys.path.insert(0, str(REPO / "scripts"))
from bench_proximity import load_runs, scene_models  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("results", type=Path)
    ap.add_argument("--methods", nargs="+", default=["uniform", "fvs", "conmax3d"])
    ap.add_argument("--every", type=int, default=8)
    ap.add_argument("--scenes", nargs="*", default=None, help="scene names (default: all)")
    ap.add_argument(
        "--configs", nargs="*", default=[], type=Path, help="bench configs with method_params"
    )
    args = ap.parse_args(argv)
    args.methods = ["uniform", *[m for m in args.methods if m != "uniform"]]
    # The selectors' per-run warnings (fill rule, fallbacks) would drown the table.
    logging.disable(logging.WARNING)
    try:
        return _run(args)
    finally:
        logging.disable(logging.NOTSET)


def _run(args: argparse.Namespace) -> int:
    runs = load_runs(args.results)
    params: dict[str, dict] = {}
    for cfg in args.results.glob("*/*/k*/*/config.json"):
        c = json.loads(cfg.read_text())
        params.setdefault(c["method"], c.get("method_params") or {})
    for path in args.configs:
        params.update(BenchConfig.load(path).method_params)
    by_scene: dict[str, list[dict]] = defaultdict(list)
    for r in runs:
        by_scene[r["scene"]].append(r)
    names = args.scenes or sorted(by_scene)
    header = " | ".join(args.methods)
    print(f"Predicted PSNR difference to uniform (dB), phase 0 / mean over {args.every} phases\n")
    print(f"| scene | k | {header} |")
    print("|---|---:|" + "---:|" * len(args.methods))
    for scene in names:
        rs = by_scene[scene]
        fs = open_source(rs[0]["path"], long_side=504)
        if fs.cameras is None:
            continue
        c = fs.cameras.centers
        slope = scene_models(rs, {r["path"]: c for r in rs}, 2)[0][scene].slope
        for k in sorted({r["k"] for r in rs}):
            logd = np.zeros((args.every, len(args.methods)))
            for phase in range(args.every):
                pool, test = holdout_split(fs.names, args.every, phase)
                if len(pool) < k:
                    continue
                for j, m in enumerate(args.methods):
                    sel = select(fs, k, method=selector_name(m), params=params.get(m), pool=pool)
                    logd[phase, j] = np.log(view_distances(c, sel.indices, test, 2) + EPS).mean()
            diff = slope * (logd - logd[:, [0]]) + 0.0  # + 0.0: no "-0.00"
            cells = [f"{diff[0, j]:+.2f} / {diff[:, j].mean():+.2f}" for j in range(diff.shape[1])]
            print(f"| {scene} | {k} | " + " | ".join(cells) + " |")
            sys.stdout.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
