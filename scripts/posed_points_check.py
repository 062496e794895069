"""Train a posed scene from different initialisations (docs/benchmarks.md, "Posed scenes
without points").

For one scene: holdout every 8th frame, ``uniform`` picks k frames of the pool, splat-cpu
trains at a small size, and the test views are scored, once per initialisation:

* ``random``: random points between the scene's ``near_far`` (a nerfstudio scene has
  none: the optical-axes heuristic gives it), as ``points = "random"`` does;
* ``random-points-depth``: random points between the 1st and 99th percentile of the
  triangulated (or COLMAP) points' depths in the training cameras;
* ``points``: the scene's points: COLMAP's, else triangulated with its cameras
  (``conmax3d.bench.harness.posed_points``), as ``points = "auto"`` does.

``--as-nerfstudio DIR`` first writes a COLMAP scene's model as a nerfstudio
``transforms.json`` in ``DIR`` (OpenGL camera-to-world, the model's pinhole intrinsics,
images linked from ``images_2/``) and runs on that copy (beer: the same frames, picks and
test views as the COLMAP folder, without its points).

Usage::

    python scripts/posed_points_check.py SCENE [--k 20] [--iterations 500] [--long-side 126]
        [--seeds 0 1] [--inits random points] [--cache /tmp/cache] [--json out.json]
        [--as-nerfstudio DIR]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np

from conmax3d.bench.harness.config import holdout_split
from conmax3d.bench.harness.posed_points import (
    TriangulationOptions,
    attach_points,
    model_points_file,
)
from conmax3d.bench.harness.scenes import build_bench_scene
from conmax3d.bench.metrics.image import evaluate
from conmax3d.bench.splat.backends import SplatCPU
from conmax3d.bench.splat.base import TrainContext
from conmax3d.pipeline.select import select
from conmax3d.sources import open_source
from conmax3d.sources.nerfstudio import GL_TO_CV


def write_as_nerfstudio(scene: Path, out: Path, images: str = "images_2") -> Path:
    """``scene``'s COLMAP model (``sparse/0``) as ``out/transforms.json``; images linked."""
    import pycolmap

    rec = pycolmap.Reconstruction(str(scene / "sparse" / "0"))
    (out / images).mkdir(parents=True, exist_ok=True)
    frames = []
    for im in sorted(rec.images.values(), key=lambda im: im.name):
        cam = rec.cameras[im.camera_id]
        w2c = np.eye(4)
        w2c[:3] = im.cam_from_world().matrix()
        f, cx, cy = cam.params[:3]  # SIMPLE_RADIAL / SIMPLE_PINHOLE: f, cx, cy first
        link = out / images / im.name
        if not link.exists():
            link.symlink_to((scene / images / im.name).resolve())
        frames.append(
            {
                "file_path": f"{images}/{im.name}",
                "transform_matrix": (np.linalg.inv(w2c) @ GL_TO_CV).tolist(),
                **{"fl_x": f, "fl_y": f, "cx": cx, "cy": cy, "w": cam.width, "h": cam.height},
            }
        )
    (out / "transforms.json").write_text(json.dumps({"frames": frames}, indent=1))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene", type=Path)
    ap.add_argument("--k", type=int, default=20)
    ap.add_argument("--iterations", type=int, default=500)
    ap.add_argument("--long-side", type=int, default=126)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--inits", nargs="+", default=["random", "random-points-depth", "points"])
    ap.add_argument("--cache", type=Path, default=Path("/tmp/conmax3d-posed-points"))
    ap.add_argument("--json", type=Path)
    ap.add_argument("--as-nerfstudio", type=Path)
    args = ap.parse_args()
    if args.as_nerfstudio:
        args.scene = write_as_nerfstudio(args.scene, args.as_nerfstudio)

    frames = open_source(args.scene, long_side=504)
    if model_points_file(frames) is None:
        t0 = time.perf_counter()
        frames, tri = attach_points(args.scene, frames, TriangulationOptions(), args.cache)
        print(f"triangulation ({time.perf_counter() - t0:.1f} s):", json.dumps(tri))
    pool, test = holdout_split(frames.names, 8, 0)
    picks = select(frames, args.k, method="uniform", pool=pool).indices
    rows = []
    for init in args.inits:
        bs = build_bench_scene(
            frames,
            picks,
            test,
            long_side=args.long_side,
            points="random" if init == "random" else "auto",
        )
        recon = bs.recon
        if init == "random-points-depth":
            recon = dataclasses.replace(recon, points=None, colors=None)
        for seed in args.seeds:
            t0 = time.perf_counter()
            rec = SplatCPU(iterations=args.iterations).fit_render(recon, TrainContext(seed=seed))
            m = evaluate(np.asarray(rec.renders), bs.test_images, lpips_nets=())
            row = {
                "scene": str(args.scene),
                "init": init,
                "seed": seed,
                "psnr": m["mean"]["psnr"],
                "ssim": m["mean"]["ssim"],
                "near_far": [float(v) for v in recon.near_far]
                if recon.near_far is not None
                else None,
                "n_points": None if recon.points is None else len(recon.points),
                "points_info": bs.info.get("points"),
                "n_gaussians": rec.stats.get("n_gaussians"),
                "seconds": time.perf_counter() - t0,
                "n_train": len(picks),
                "n_test": len(test),
                "size": bs.info["size"],
            }
            rows.append(row)
            print(json.dumps(row), flush=True)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
