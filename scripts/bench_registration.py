"""Registered fraction of k picks before and after ``--ensure-registrable``, against uniform.

Usage::

    python scripts/bench_registration.py [--data DIR] [--k 20] [--methods conmax3d uniform]

For each scene (beer: the video at the default sampling of 300 frames; bonsai: its 252
images) and method it selects k frames (through the cache), runs sparse pycolmap SfM on the
picks alone (:func:`conmax3d.selectors.registration.check_registration`), then the repair
(:func:`~conmax3d.selectors.registration.ensure_registrable`, margin ceil(k/4)), and prints
a markdown row per run: registered fraction of each round, frames added or swapped, and the
SfM seconds (0 for a reused workspace).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from conmax3d.cache import default_cache_dir  # noqa: E402
from conmax3d.pipeline import select  # noqa: E402
from conmax3d.selectors.registration import ensure_registrable  # noqa: E402

SCENES = {
    "beer": "handheld_yhuoyuh/beer/Beer.mp4",
    "bonsai": "mipnerf360/bonsai/images",
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=os.environ.get("CONMAX3D_DATA", "../shared/data"))
    ap.add_argument("--k", type=int, default=20)
    ap.add_argument("--methods", nargs="+", default=["conmax3d", "uniform"])
    ap.add_argument("--scenes", nargs="+", default=list(SCENES))
    args = ap.parse_args()
    workdir = default_cache_dir() / "sfm"
    print("| scene | method | k | registered (round by round) | added | swapped | SfM s |")
    print("|---|---|---|---|---|---|---|")
    for scene in args.scenes:
        for method in args.methods:
            sel = select(Path(args.data) / SCENES[scene], args.k, method=method)
            t0 = time.perf_counter()
            rep = ensure_registrable(
                sel.frames,
                sel.indices,
                list(range(len(sel.frames))),
                workdir,
                margin=math.ceil(args.k / 4),
            )
            seconds = time.perf_counter() - t0
            rounds = " -> ".join(
                f"{sum(c.registered)}/{len(c.picks)} ({100 * c.fraction:.0f}%)" for c in rep.rounds
            )
            print(
                f"| {scene} ({len(sel.frames)} frames) | {method} | {args.k} | {rounds} | "
                f"{len(rep.added)} | {len(rep.swapped)} | {seconds:.0f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
