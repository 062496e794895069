"""Reconstruct a benchmark scene with SfM (the step ``conmax3d bench`` runs for pose-free scenes).

Usage: ``python scripts/sfm_scene.py SCENE [--long-side 640] [--seq-overlap 10] [--cache DIR]
[--pin DIR --label NAME]``.
Fills the cache the benchmark reads (same workspace key, for the same options), so that a
later benchmark reuses the model, and prints one JSON line: frames, registered frames, SfM
seconds, matcher. With ``--pin`` it also stores the model as ``DIR/NAME-<key>.npz``
(:mod:`conmax3d.bench.harness.sfm_pin`) and rewrites the workspace from that pin, so this
machine trains on exactly what every other machine that finds the pin will.
"""

from __future__ import annotations

import argparse
import json
import logging
import time
from pathlib import Path

from conmax3d.bench.harness.sfm_scene import SfMSceneOptions, sfm_scene
from conmax3d.cache import default_cache_dir
from conmax3d.sources import open_source


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("scene", type=Path)
    ap.add_argument("--long-side", type=int, default=640)
    ap.add_argument("--seq-overlap", type=int, default=10)
    ap.add_argument("--cache", type=Path, default=None)
    ap.add_argument("--pin", type=Path, default=None, help="folder to store the model in")
    ap.add_argument("--label", default="", help="scene name in the pin's file name")
    args = ap.parse_args()
    if args.pin is not None and not args.label:
        ap.error("--pin needs --label")
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    cache = args.cache or default_cache_dir()
    t_last = [time.time()]

    def progress(stage: str, done: int, total: int) -> None:
        now = time.time()
        if done in (0, total) or now - t_last[0] > 60:
            t_last[0] = now
            logging.info("%s %d/%d", stage, done, total)

    frames = open_source(args.scene, long_side=args.long_side, cache_dir=cache)
    opts = SfMSceneOptions(long_side=args.long_side, seq_overlap=args.seq_overlap)
    try:
        _, info = sfm_scene(args.scene, frames, opts, cache, progress=progress)
    except Exception as exc:  # the one-line record of a failed scene
        print(json.dumps({"scene": str(args.scene), "error": str(exc)}))
        raise SystemExit(1) from None
    info["unregistered"] = len(info["unregistered"])
    if args.pin is not None:
        from conmax3d.bench.harness.sfm_pin import use_pin, write_pin
        from conmax3d.selectors.sfm import SFM_VERSION

        workspace = Path(info["workspace"])
        done = json.loads((workspace / "done.json").read_text())
        pin = write_pin(workspace / "model", workspace.name, done, args.pin, args.label)
        use_pin(pin, workspace, SFM_VERSION)
        info["pin"] = str(pin)
    print(json.dumps({"scene": str(args.scene), **info}))


if __name__ == "__main__":
    main()
