#!/usr/bin/env python
"""Picks, gains and terms of one selector on a few shared inputs, as JSON, to compare two
checkouts of the code (a refactoring must not change them).

Usage (from a folder outside both checkouts, so that ``PYTHONPATH`` picks the code)::

    PYTHONPATH=OLD python scripts/same_picks.py old.json --cache c_old
    PYTHONPATH=NEW python scripts/same_picks.py new.json --cache c_new
    python scripts/same_picks.py --compare old.json new.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

DATA = Path(
    os.environ.get("CONMAX3D_DATA", Path(__file__).resolve().parents[2] / "shared" / "data")
)


def _links(src: Path, into: Path, names: list[str]) -> Path:
    into.mkdir(parents=True, exist_ok=True)
    for j, name in enumerate(names):
        link = into / f"{j:03d}_{name}"
        if not link.exists():
            link.symlink_to(src / name)
    return into


def cases(work: Path) -> list[tuple[str, Path, dict]]:
    """Ordered photos, a shuffled folder (the appearance path), a video and a walk-around."""
    import random

    horns = DATA / "nerf_llff_data" / "horns" / "images_8"
    names = sorted(p.name for p in horns.iterdir())
    shuffled = list(names)
    random.Random(3).shuffle(shuffled)
    bonsai = DATA / "mipnerf360" / "bonsai" / "images"
    return [
        ("horns50", _links(horns, work / "horns50", names[:50]), {}),
        ("fern", DATA / "nerf_llff_data" / "fern" / "images_8", {}),
        ("horns_shuffled", _links(horns, work / "hshuf", shuffled), {}),
        ("beer120", DATA / "handheld_yhuoyuh" / "beer" / "Beer.mp4", {"max_frames": 120}),
        (
            "bonsai60",
            _links(bonsai, work / "bonsai60", sorted(p.name for p in bonsai.iterdir())[:60]),
            {},
        ),
    ]


def record(out: Path, cache: Path, method: str, ks: list[int]) -> None:
    import conmax3d

    result = {}
    work = Path(tempfile.mkdtemp(prefix="same_picks_"))
    for name, src, kw in cases(work):
        for k in ks:
            t = time.perf_counter()
            r = conmax3d.select(src, k, method=method, cache_dir=cache / name, **kw).result
            result[f"{name}/k{k}"] = {
                "picks": r.indices,
                "gains": [p.gain for p in r.picks],
                "terms": [p.term for p in r.picks],
                "s": round(time.perf_counter() - t, 2),
            }
            print(name, k, r.indices, result[f"{name}/k{k}"]["s"], file=sys.stderr, flush=True)
    out.write_text(json.dumps(result, indent=1))


def compare(a: Path, b: Path) -> int:
    x, y = json.loads(a.read_text()), json.loads(b.read_text())
    bad = [
        key
        for key in x
        if {f: x[key][f] for f in ("picks", "gains", "terms")}
        != {f: y.get(key, {}).get(f) for f in ("picks", "gains", "terms")}
    ]
    print(f"{len(x) - len(bad)} of {len(x)} cases identical" + (f"; differ: {bad}" if bad else ""))
    return 1 if bad else 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", nargs="?", type=Path)
    ap.add_argument("--cache", type=Path, default=None)
    ap.add_argument("--method", default="conmax3d")
    ap.add_argument("-k", type=int, nargs="+", default=[5, 12])
    ap.add_argument("--compare", type=Path, nargs=2, metavar=("A", "B"))
    a = ap.parse_args()
    if a.compare:
        return compare(*a.compare)
    if a.out is None:
        ap.error("give an output file, or --compare A B")
    record(a.out, a.cache or Path(tempfile.mkdtemp(prefix="same_picks_cache_")), a.method, a.k)
    return 0


if __name__ == "__main__":
    sys.exit(main())
