#!/usr/bin/env python
"""Speed benchmark: seconds per pipeline stage, and the greedy engine's scaling.

Part 1 times ``conmax3d.select(...)`` (each stage as reported in ``Selection.timings``)
on LLFF fern and horns and on the beer video, with the cache off so every stage really
runs. Part 2 times ``greedy_lazy`` against ``greedy_naive`` on synthetic coverage instances
shaped like ConMax3D's (elements are concept-pixels ``concept * bitmap_pixels + pixel``
at a 32x24 bitmap; each frame covers a few concepts, each over a random block of pixels),
with peak Python memory from :mod:`tracemalloc`. Output is markdown tables on stdout.

Usage::

    python scripts/bench_speed.py                 # both parts (needs ../shared/data)
    python scripts/bench_speed.py --quick         # tiny inputs (the test suite runs this)
    python scripts/bench_speed.py --no-pipeline --sizes 100 1000 10000
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import tracemalloc
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

BITMAP_W, BITMAP_H = 32, 24


def synthetic_instance(
    n_frames: int,
    n_concepts: int = 1000,
    *,
    concepts_per_frame: tuple[int, int] = (3, 8),
    seed: int = 0,
) -> tuple[list[np.ndarray], int]:
    """A coverage instance like ConMax3D's: ``(items, n_elements)``.

    Frame ``i`` sees a few concepts; a "scene walk" makes neighbouring frames share
    concepts (frame ``i`` draws from a window of concepts around ``i * n_concepts / n``).
    For each concept seen, it covers a random axis-aligned block of the 32x24 bitmap.
    """
    rng = np.random.default_rng(seed)
    pix = BITMAP_W * BITMAP_H
    grid = np.arange(pix).reshape(BITMAP_H, BITMAP_W)
    window = max(10, n_concepts // 20)
    items = []
    for i in range(n_frames):
        centre = int(i * n_concepts / max(n_frames, 1))
        m = int(rng.integers(concepts_per_frame[0], concepts_per_frame[1] + 1))
        concepts = np.unique((centre + rng.integers(-window, window + 1, m)) % n_concepts)
        parts = []
        for c in concepts:
            bw, bh = int(rng.integers(4, 17)), int(rng.integers(3, 13))
            x0, y0 = (
                int(rng.integers(0, BITMAP_W - bw + 1)),
                int(rng.integers(0, BITMAP_H - bh + 1)),
            )
            parts.append(c * pix + grid[y0 : y0 + bh, x0 : x0 + bw].ravel())
        items.append(np.concatenate(parts).astype(np.int64))
    return items, n_concepts * pix


def _measure(fn: Callable[[], Any]) -> tuple[Any, float, float]:
    """``(result, seconds, peak MiB)`` of one call (tracemalloc on for the timing too)."""
    tracemalloc.start()
    t0 = time.perf_counter()
    out = fn()
    dt = time.perf_counter() - t0
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return out, dt, peak / 2**20


def greedy_scaling(sizes: Sequence[int], *, n_concepts: int, k: int, naive_max: int) -> list[str]:
    """Markdown rows comparing the two greedy implementations."""
    from conmax3d.selectors.greedy import greedy_lazy, greedy_naive

    rows = [
        f"### Greedy engine (k={k}, {n_concepts} concepts, {BITMAP_W}x{BITMAP_H} bitmap)",
        "",
        "| N frames | elements covered | lazy s | lazy peak MiB | naive s | naive peak MiB "
        "| speed-up | same picks |",
        "|---:|---:|---:|---:|---:|---:|---:|:---:|",
    ]
    for n in sizes:
        items, n_el = synthetic_instance(n, n_concepts)
        covered = int(np.unique(np.concatenate(items)).size)
        lazy, t_lazy, m_lazy = _measure(lambda: greedy_lazy(items, n_el, k))  # noqa: B023
        if n <= naive_max:
            naive, t_naive, m_naive = _measure(lambda: greedy_naive(items, n_el, k))  # noqa: B023
            same = "yes" if [s.item for s in naive] == [s.item for s in lazy] else "NO"
            naive_cols = f"{t_naive:.3f} | {m_naive:.1f} | {t_naive / t_lazy:.1f}x | {same}"
        else:
            naive_cols = "– | – | – | –"
        rows.append(f"| {n} | {covered} | {t_lazy:.3f} | {m_lazy:.1f} | {naive_cols} |")
    return rows


def _data_dir() -> Path:
    env = os.environ.get("CONMAX3D_DATA")
    return Path(env) if env else Path(__file__).resolve().parents[1].parent / "shared" / "data"


def pipeline_stages(
    inputs: Sequence[tuple[str, Path]],
    *,
    k: int,
    method: str,
    long_side: int,
    video_every: int | None,
) -> list[str]:
    """Markdown table of ``Selection.timings`` per input (cache disabled)."""
    import conmax3d

    results: list[tuple[str, int, dict[str, float]]] = []
    for label, path in inputs:
        if not path.exists():
            print(f"skipping {label}: {path} not found", file=sys.stderr)
            continue
        kwargs: dict[str, Any] = {}
        if path.is_file() and video_every is not None:
            kwargs["every"] = video_every
        sel = conmax3d.select(
            path, k=k, method=method, use_cache=False, long_side=long_side, **kwargs
        )
        results.append((label, len(sel.frames), dict(sel.timings)))
    if not results:
        return ["(no pipeline input found)"]
    stages = list(dict.fromkeys(s for _, _, t in results for s in t if s != "total"))
    rows = [
        f"### Pipeline stages ({method}, k={k}, long side {long_side}, cache off), seconds",
        "",
        "| input | frames | " + " | ".join(stages) + " | total |",
        "|---|---:|" + "---:|" * (len(stages) + 1),
    ]
    for label, n, t in results:
        cols = " | ".join(f"{t[s]:.2f}" if s in t else "–" for s in stages)
        rows.append(f"| {label} | {n} | {cols} | {t.get('total', float('nan')):.2f} |")
    return rows


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="tiny inputs (for tests)")
    parser.add_argument("--no-pipeline", action="store_true", help="skip part 1")
    parser.add_argument("--no-greedy", action="store_true", help="skip part 2")
    parser.add_argument(
        "--sizes",
        type=int,
        nargs="+",
        default=[100, 300, 1000, 3000, 10000],
        help="greedy: frame counts",
    )
    parser.add_argument("--concepts", type=int, default=1000)
    parser.add_argument("--k", type=int, default=20, help="greedy budget")
    parser.add_argument(
        "--naive-max", type=int, default=10000, help="largest N the naive greedy runs on"
    )
    parser.add_argument("--method", default="conmax3d")
    parser.add_argument("--select-k", type=int, default=10)
    parser.add_argument("--long-side", type=int, default=504)
    parser.add_argument(
        "--video-every", type=int, default=None, help="video pre-sampling: keep every n-th frame"
    )
    args = parser.parse_args(argv)

    out: list[str] = []
    if not args.no_greedy:
        if args.quick:
            sizes, concepts, k = [20, 60], 50, 5
        else:
            sizes, concepts, k = args.sizes, args.concepts, args.k
        out += greedy_scaling(sizes, n_concepts=concepts, k=k, naive_max=args.naive_max)
        out.append("")
    if not args.no_pipeline:
        data = _data_dir()
        if args.quick:
            import tempfile

            from conmax3d.sources import make_synthetic_scene

            with tempfile.TemporaryDirectory(prefix="bench_speed_") as tmp:
                inputs = [
                    (
                        "synthetic",
                        make_synthetic_scene(Path(tmp) / "syn", n_frames=8, size=(64, 48)),
                    )
                ]
                out += pipeline_stages(
                    inputs, k=3, method=args.method, long_side=64, video_every=None
                )
        else:
            inputs = [
                ("fern", data / "nerf_llff_data" / "fern"),
                ("horns", data / "nerf_llff_data" / "horns"),
                ("beer video", data / "handheld_yhuoyuh" / "beer" / "Beer.mp4"),
            ]
            out += pipeline_stages(
                inputs,
                k=args.select_k,
                method=args.method,
                long_side=args.long_side,
                video_every=args.video_every,
            )
    print("\n".join(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
