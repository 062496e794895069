"""k needed for 90/95/99% view coverage of Beer.mp4 at two samplings and several similarities.

Usage::

    python scripts/view_coverage_levels.py [--data DIR]

Decodes the video at the default sampling (300 frames) and at every frame, builds the
bitmap-resolution thumbnails ConMax3D stores, and prints, per similarity threshold, the k
of each level (docs/benchmarks.md, "-k auto and the budget advice").
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from conmax3d.coverage.spread import appearance_descriptors  # noqa: E402
from conmax3d.coverage.views import view_curve  # noqa: E402
from conmax3d.explain.analysis import k_for_level  # noqa: E402
from conmax3d.sources import open_source  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=os.environ.get("CONMAX3D_DATA", "../shared/data"))
    args = ap.parse_args()
    from PIL import Image

    video = Path(args.data) / "handheld_yhuoyuh" / "beer" / "Beer.mp4"
    print("| frames | similarity | k for 90% | 95% | 99% | frames for 100% |")
    print("|---|---|---|---|---|---|")
    for sampling in ({"max_frames": 300}, {"every": 1}):
        frames = open_source(video, long_side=504, **sampling)
        thumbs = np.stack(
            [
                np.asarray(Image.fromarray(frames.load(i)).resize((71, 126)))
                for i in range(len(frames))
            ]
        )
        desc = appearance_descriptors(thumbs)
        for sim in (0.5, 0.6, 0.65, 0.7):
            _, curve = view_curve(desc, range(len(frames)), sim)
            ks = [k_for_level(curve, lv) for lv in (0.90, 0.95, 0.99)]
            print(f"| {len(frames)} | {sim} | {ks[0]} | {ks[1]} | {ks[2]} | {len(curve)} |")


if __name__ == "__main__":
    main()
