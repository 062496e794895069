"""Time the ``motion`` selector's stages on a video (default: the 706-frame beer video).

Usage: ``python scripts/bench_motion_speed.py [VIDEO] [--long-side 640] [-k 40]``. Prints the
seconds to decode every frame, make the grey thumbnails, estimate the motion and score the
sharpness, then the whole ``motion`` selector and, as the baseline measured in the same run,
the ``sharpness`` selector on the same frames.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np

import conmax3d.selectors  # noqa: F401  (registers the selectors)
from conmax3d.features.motion import grey_thumbnail, step_motion
from conmax3d.registry import SELECTORS
from conmax3d.selectors.base import SelectContext
from conmax3d.selectors.sharpness import laplacian_variance
from conmax3d.sources import open_source

DATA = Path(os.environ.get("CONMAX3D_DATA", Path(__file__).resolve().parents[2] / "shared/data"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument(
        "video", nargs="?", type=Path, default=DATA / "handheld_yhuoyuh" / "beer" / "Beer.mp4"
    )
    ap.add_argument("--long-side", type=int, default=640)
    ap.add_argument("-k", type=int, default=40)
    a = ap.parse_args()
    fs = open_source(a.video, long_side=a.long_side)
    t = time.perf_counter()
    imgs = [fs.load(i) for i in range(len(fs))]
    t_dec = time.perf_counter() - t
    t = time.perf_counter()
    thumbs = np.stack([grey_thumbnail(im, 128) for im in imgs])
    t_th = time.perf_counter() - t
    t = time.perf_counter()
    m = step_motion(thumbs)
    t_mo = time.perf_counter() - t
    t = time.perf_counter()
    for im in imgs:
        laplacian_variance(im)
    t_sh = time.perf_counter() - t
    print(
        f"N={len(fs)} size={fs.size}: decode {t_dec:.2f} s, thumbnails {t_th:.2f} s, "
        f"motion {t_mo:.2f} s, sharpness {t_sh:.2f} s"
    )
    for name in ("motion", "sharpness"):
        t = time.perf_counter()
        SELECTORS.create(name).select(fs, a.k, SelectContext())
        print(f"{name} selector k={a.k}: {time.perf_counter() - t:.2f} s")
    pct = np.percentile(m.magnitude, [50, 90, 100]) * 100
    print(
        f"total motion {m.cumulative[-1]:.2f} long sides; step median {pct[0]:.2f} %, "
        f"p90 {pct[1]:.2f} %, max {pct[2]:.2f} %"
    )


if __name__ == "__main__":
    main()
