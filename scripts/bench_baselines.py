"""Run every baseline selector on real scenes and print a markdown table.

Usage::

    python scripts/bench_baselines.py [--data ../shared/data] [--k 10] [--cache DIR]

For each scene (fern, horns, beer) and selector (random, uniform, fvs, thumbnail, sharpness,
pcm) it prints the wall time, the picked frames (indices, in pick order) and, for PCM, where
its points came from, the SfM time apart, and the frames SfM could not register. PCM runs
twice (the second run shows the cached SfM workspace being reused) and, on scenes with a
complete COLMAP model, once more with ``use_model=False`` (SfM on the frames).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from conmax3d.cache import Cache  # noqa: E402
from conmax3d.registry import SELECTORS  # noqa: E402
from conmax3d.selectors.base import SelectContext  # noqa: E402
from conmax3d.sources.base import FrameSet  # noqa: E402

SCENES = {
    "fern": "nerf_llff_data/fern",
    "horns": "nerf_llff_data/horns",
    "beer": "handheld_yhuoyuh/beer",
}
METHODS = ["random", "uniform", "fvs", "thumbnail", "sharpness", "pcm"]


def open_scene(path: Path) -> FrameSet:
    try:
        from conmax3d.sources import open_source  # type: ignore[attr-defined]
    except ImportError:
        from conmax3d.sources.llff import open_llff as open_source
    return open_source(path)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--data",
        type=Path,
        default=Path(os.environ.get("CONMAX3D_DATA", REPO.parent / "shared/data")),
    )
    ap.add_argument("--k", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cache", type=Path, default=None, help="cache folder (default: temporary)")
    ap.add_argument("--scenes", nargs="*", default=list(SCENES))
    args = ap.parse_args()
    tmp = None
    if args.cache is None:
        tmp = tempfile.TemporaryDirectory(prefix="bench-baselines-")
        args.cache = Path(tmp.name)
    cache = Cache(args.cache)
    print(f"k={args.k}, seed={args.seed}\n")
    print("| scene | n | selector | time (s) | picks (frame indices, pick order) | notes |")
    print("|---|---|---|---|---|---|")
    for scene in args.scenes:
        frames = open_scene(args.data / SCENES[scene])
        for i in range(len(frames)):
            frames.content_hash(i)  # hashing is the source's cost, not the selector's
        jobs: list[tuple[str, str, dict[str, object]]] = []
        for method in METHODS:
            jobs.append((method, method, {}))
            if method == "pcm":
                jobs.append(("pcm (re-run)", method, {}))
                if frames.colmap_dir is not None and (frames.colmap_dir / "images.bin").exists():
                    jobs.append(("pcm (SfM, use_model=False)", method, {"use_model": False}))
        for label, method, params in jobs:
            ctx = SelectContext(seed=args.seed, cache=cache)
            t0 = time.perf_counter()
            res = SELECTORS.create(method, **params).select(frames, args.k, ctx)
            dt = time.perf_counter() - t0
            notes = ""
            if method == "pcm":
                st = res.stats
                sfm = res.timings.get("sfm")
                notes = (
                    f"points: {st['source']} ({st['n_points']} pts, "
                    f"{st['registered']}/{len(frames)} registered); "
                )
                if sfm is not None:
                    notes += f"SfM {sfm:.1f} s{' (cached)' if st.get('cached') else ''}; "
                    notes += f"selection without SfM {dt - sfm:.2f} s; "
                notes += f"unregistered: {', '.join(st['unregistered']) or 'none'}; "
                notes += f"coverage at k: {res.picks[-1].coverage:.3f}"
                if st["filled"]:
                    notes += f"; filled {st['filled']}"
            print(
                f"| {scene} | {len(frames)} | {label} | {dt:.2f} | "
                f"{', '.join(map(str, res.indices))} | {notes} |",
                flush=True,
            )
    if tmp is not None:
        tmp.cleanup()


if __name__ == "__main__":
    main()
