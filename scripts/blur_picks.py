"""How many blurred frames each method picks from half-blurred pools of the shared scenes.

Usage::

    python scripts/blur_picks.py [--data ../shared/data] [--k 10] [--seeds 0 1] \
        [--methods uniform sharpness motion conmax3d]

Each pool is at most 64 evenly spaced frames of a scene (long side at most 504), half of
them, chosen at random per seed, smeared by a strong linear motion blur
(:func:`conmax3d.bench.harness.stress.write_blurred_pool`). Prints a markdown table: per
scene, the blurred picks of each method for each seed (docs/benchmarks.md, "Bad input").
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

import conmax3d
from conmax3d.bench.harness.stress import BLUR_SCENES, write_blurred_pool


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--data", type=Path, default=Path(os.environ.get("CONMAX3D_DATA", "../shared/data"))
    )
    ap.add_argument("--k", type=int, default=10)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--methods", nargs="+", default=["uniform", "sharpness", "motion", "conmax3d"])
    a = ap.parse_args()
    print(f"| scene | frames | {' | '.join(a.methods)} |")
    print("|---|---:|" + "---:|" * len(a.methods))
    with tempfile.TemporaryDirectory() as tmp:
        for scene, rel in BLUR_SCENES.items():
            src = a.data / rel
            if not src.is_dir():
                continue
            counts: dict[str, list[int]] = {m: [] for m in a.methods}
            n = 0
            for seed in a.seeds:
                folder = Path(tmp) / scene / str(seed)
                blurred = write_blurred_pool(src, folder, seed)
                n = len(list(folder.iterdir()))
                for method in a.methods:
                    sel = conmax3d.select(
                        folder, k=a.k, method=method, cache_dir=Path(tmp) / "cache"
                    )
                    counts[method].append(len(blurred & set(sel.indices)))
            cells = " | ".join(" / ".join(map(str, counts[m])) for m in a.methods)
            print(f"| {scene} | {n} | {cells} |", flush=True)


if __name__ == "__main__":
    main()
