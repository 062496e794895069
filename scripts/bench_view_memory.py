#!/usr/bin/env python
"""Peak memory and time of the default selector's viewpoint term against the capture length.

Synthetic ordered grey thumbnails (128x72 windows panning over a smooth random texture),
k = 50: the viewpoint geometry, the quality neighbours and the coverage items, with the
motion coordinate given (it is cached per pool). Run each length in its own process, with
the code to measure first on ``PYTHONPATH``::

    for n in 1000 3000 5400; do PYTHONPATH=CHECKOUT python scripts/bench_view_memory.py $n; done

Run it from a folder outside the checkout, so that the current folder does not shadow
``PYTHONPATH``. Code before 4d6b75c (dense ``N x N`` matrices) takes the dense branch.
"""

from __future__ import annotations

import resource
import sys
import time

import numpy as np
from scipy import ndimage

from conmax3d.coverage.viewpoint import quality_levels, viewpoint_elements
from conmax3d.features.frame_quality import FrameMeasures, relative_quality
from conmax3d.selectors import conmax3d as v

if not hasattr(v, "viewpoint_geometry"):  # a checkout from when the default was conmax3d_view
    from conmax3d.selectors import conmax3d_view as v


def main() -> None:
    n, k = int(sys.argv[1]), 50
    rng = np.random.default_rng(0)
    big = ndimage.gaussian_filter(rng.random((400, 2000)), 3).astype(np.float32)
    xs = np.cumsum(rng.random(n) * 1.5).astype(int) % 1800
    thumbs = np.stack([big[100:172, x : x + 128] for x in xs])
    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    coord = v.keyframe_motion(thumbs)
    t = time.perf_counter()
    m = FrameMeasures(thumbs, rng.random(n), rng.random(n), np.zeros(n))
    if hasattr(v, "motion_coordinate"):
        geo = v.viewpoint_geometry(
            thumbs, order="auto", duplicate=0.25, coordinate_of=lambda _: coord
        )
        q = relative_quality(m, geo.neighbours(v.QUALITY_NEIGHBOURS))
        items, _, _ = geo.elements(k, quality_levels(q))
    else:  # the dense code: it computes the coordinate itself
        geo = v.viewpoint_geometry(thumbs, order="auto", duplicate=0.25)
        nearest = np.argsort(geo.dist, axis=1, kind="stable")[:, : v.QUALITY_NEIGHBOURS]
        q = relative_quality(m, list(nearest))
        items, _, _ = viewpoint_elements(geo.dist, k, geo.weights, quality_levels(q))
    took = time.perf_counter() - t
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(
        f"{n} frames: ordered {geo.ordered}, peak {peak:.0f} MiB (thumbnails and imports "
        f"{base:.0f}), +{peak - base:.0f} MiB, {took:.2f} s, items {sum(len(i) for i in items)}"
    )


if __name__ == "__main__":
    main()
