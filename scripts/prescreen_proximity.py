"""Pose-proximity pre-screen of the selectors on the dense SfM scenes (a proxy, not PSNR).

Usage::

    python scripts/prescreen_proximity.py --out prescreen.json [--scenes beer bonsai]
        [--ks 20 40] [--offsets 0 2 4 6] [--variants clean blur exposure pause]
        [--methods uniform motion conmax3d@view=2] [--long-side 320]

For each scene (the cached SfM model of ``scripts/sfm_scene.py``: the frames it saw and its
registered cameras; nothing is recomputed), each holdout-phases offset (every 8th frame
from the offset is a test view, the same for every method), each stress variant of
:mod:`conmax3d.bench.harness.stress` (applied to the pool only; test views stay clean) and
each method and budget, it runs the selector on the pool and measures, per test view, the
mean distance to its two nearest picked cameras in units of the camera extent
(:func:`conmax3d.bench.harness.proximity.view_distances`). The docs' proximity fit
(docs/benchmarks.md) found PSNR falling 2.3-5.8 dB per log-unit of that distance; this
script reports mean ``log d`` per cell and its difference to uniform. It is a pre-screen:
it says nothing about blur, exposure or content that training would see, except through
which frames (and so which cameras) a selector picks.

A method ``name@key=value,key=value`` sets selector parameters (numbers parsed as such).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

SFM = Path("/root/.cache/conmax3d/sfm")
#: The SfM workspaces of the docs' "SfM of the dense scenes" table (default recipe).
SCENES = {
    "beer": "31fdebb7f194d8b6c9fee9f4a42a2438",
    "bonsai": "8d881ce2f8fac61da4f58216dcfadd33",
}
METHODS = [
    "uniform",
    "random",
    "sharpness",
    "motion",
    "fvs",
    # The concept-only selector and the default; the docs' table (made before the 2026-12-16
    # rename) calls them "conmax3d" and "conmax3d-view".
    "conmax3d-concepts",
    "conmax3d",
]


def parse_method(spec: str) -> tuple[str, dict[str, Any]]:
    name, _, rest = spec.partition("@")
    params: dict[str, Any] = {}
    for kv in filter(None, rest.split(",")):
        key, _, val = kv.partition("=")
        try:
            params[key] = int(val)
        except ValueError:
            try:
                params[key] = float(val)
            except ValueError:
                params[key] = {"true": True, "false": False}.get(val.lower(), val)
    return name, params


def memo_loader(frames: Any) -> Any:
    """The frame set with a decoding cache (every method reads the same pool)."""
    seen: dict[Any, np.ndarray] = {}
    inner = frames.loader

    def load(path: Any, size: Any) -> np.ndarray:
        key = (str(path), tuple(size))
        if key not in seen:
            seen[key] = inner(path, size)
        return seen[key]

    return replace(frames, loader=load)


def open_scene(key: str, long_side: int) -> Any:
    from conmax3d.bench.harness.sfm_scene import sfm_cameras
    from conmax3d.sources.images import open_image_folder

    fs = open_image_folder(SFM / key / "images", long_side=long_side)
    cams, registered = sfm_cameras(SFM / key / "model", len(fs), fs.size)
    if not registered.all():
        fs = fs.subset(np.flatnonzero(registered).tolist())
    return memo_loader(replace(fs, cameras=cams))


def stressed(pool_fs: Any, variant: str, seed: int, work: Path) -> tuple[Any, np.ndarray]:
    """The pool under a stress variant, written once as PNGs and opened with its cameras,
    and which of its frames the variant altered or made."""
    from PIL import Image

    from conmax3d.bench.harness.stress import StressPool, apply_variant
    from conmax3d.sources.base import Cameras
    from conmax3d.sources.images import open_image_folder

    cams = pool_fs.cameras
    base = StressPool(
        images=np.stack([pool_fs.load(i) for i in range(len(pool_fs))]),
        names=pool_fs.names,
        c2w=cams.c2w,
        K=cams.K,
    )
    out = apply_variant(variant, base, seed)
    work.mkdir(parents=True, exist_ok=True)
    if not (work / "done").exists():
        for j, img in enumerate(out.images):
            Image.fromarray(img).save(work / f"{j:05d}.png")
        (work / "done").write_text("ok")
    fs = open_image_folder(work, long_side=max(pool_fs.size))
    assert out.c2w is not None and out.K is not None
    assert out.changed is not None
    return memo_loader(replace(fs, cameras=Cameras(out.c2w, out.K))), out.changed


#: dB per log-unit used to express a log-distance difference in dB (the middle of the
#: 2.3-5.8 range the docs' proximity fit found; an illustration, not a prediction).
SLOPE = 4.0


def table(rows: list[dict[str, Any]], methods: list[str] | None = None) -> list[str]:
    """Markdown: per scene, variant and k, each method's mean log d over phases, and its
    difference to uniform in the same phases as dB at :data:`SLOPE` (positive: nearer
    the test views than uniform; mean ± std over phases), and under a stress variant the
    share of picks the variant altered."""
    from collections import defaultdict

    cell: dict[tuple[str, str, int], dict[str, dict[int, float]]] = defaultdict(
        lambda: defaultdict(dict)
    )
    altered: dict[tuple[str, str, int, str], list[float]] = defaultdict(list)
    for r in rows:
        cell[(r["scene"], r["variant"], r["k"])][r["method"]][r["offset"]] = r["mean_log_d"]
        altered[(r["scene"], r["variant"], r["k"], r["method"])].append(r.get("altered", 0.0))
    names = methods or list(dict.fromkeys(r["method"] for r in rows))
    out = [
        "| scene | variant | k | " + " | ".join(names) + " |",
        "|---|---|---:|" + "---:|" * len(names),
    ]
    for (scene, variant, k), by in sorted(cell.items()):
        uni = by.get("uniform", {})
        vals = []
        for m in names:
            ph = by.get(m, {})
            common = sorted(set(ph) & set(uni))
            if not common:
                vals.append("")
                continue
            diff = np.array([ph[o] - uni[o] for o in common])
            mean = float(np.mean([ph[o] for o in common]))
            db = -SLOPE * diff
            txt = f"{mean:.2f} ({db.mean():+.2f}"
            txt += f" ± {db.std():.2f})" if len(common) > 1 else ")"
            if variant != "clean":
                txt += f" {np.mean(altered[(scene, variant, k, m)]):.0%}"
            vals.append(txt)
        out.append(f"| {scene} | {variant} | {k} | " + " | ".join(vals) + " |")
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--scenes", nargs="+", default=list(SCENES))
    ap.add_argument("--ks", nargs="+", type=int, default=[20, 40])
    ap.add_argument("--offsets", nargs="+", type=int, default=[0, 2, 4, 6])
    ap.add_argument("--variants", nargs="+", default=["clean"])
    ap.add_argument("--methods", nargs="+", default=METHODS)
    ap.add_argument("--long-side", type=int, default=320)
    ap.add_argument("--work", type=Path, default=Path("/tmp/conmax3d-prescreen"))
    ap.add_argument("--table", action="store_true", help="print the table of --out and stop")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    if args.table:
        print("\n".join(table(json.loads(args.out.read_text()), args.methods)))
        return 0

    import conmax3d.selectors  # noqa: F401  (registers every selector)
    from conmax3d.bench.harness.config import holdout_split
    from conmax3d.bench.harness.proximity import EPS, view_distances
    from conmax3d.cache import Cache, default_cache_dir
    from conmax3d.registry import SELECTORS
    from conmax3d.selectors.base import SelectContext

    rows = json.loads(args.out.read_text()) if args.out.exists() else []
    done = {(r["scene"], r["variant"], r["offset"], r["method"], r["k"]) for r in rows}
    cache = Cache(default_cache_dir())
    for scene in args.scenes:
        fs = open_scene(SCENES[scene], args.long_side)
        centers = fs.cameras.centers
        for offset in args.offsets:
            pool, test = holdout_split(fs.names, 8, offset)
            clean_pool = fs.subset(pool)
            for variant in args.variants:
                todo = [
                    (m, k)
                    for m in args.methods
                    for k in args.ks
                    if (scene, variant, offset, m, k) not in done
                ]
                if not todo:
                    continue
                if variant == "clean":
                    pfs, changed = clean_pool, np.zeros(len(clean_pool), dtype=bool)
                else:
                    pfs, changed = stressed(
                        clean_pool, variant, 0, args.work / f"{scene}@{variant}_o{offset}"
                    )
                pc = pfs.cameras.centers
                allc = np.concatenate([pc, centers[test]])
                test_rows = list(range(len(pc), len(allc)))
                for spec, k in todo:
                    name, params = parse_method(spec)
                    sel = SELECTORS.create(name, **params)
                    t0 = time.perf_counter()
                    res = sel.select(pfs, k, SelectContext(seed=0, cache=cache))
                    secs = time.perf_counter() - t0
                    d = view_distances(allc, res.indices, test_rows)
                    terms: dict[str, int] = {}
                    for p in res.picks:
                        if p.term:
                            terms[p.term] = terms.get(p.term, 0) + 1
                    row = {
                        "scene": scene,
                        "variant": variant,
                        "offset": offset,
                        "method": spec,
                        "k": k,
                        "mean_log_d": float(np.mean(np.log(d + EPS))),
                        "altered": float(np.mean(changed[res.indices])),
                        "picks": res.indices,
                        "n_pool": len(pfs),
                        "seconds": secs,
                        "terms": terms,
                        "n_concepts": res.stats.get("n_concepts"),
                    }
                    rows.append(row)
                    print(
                        f"{scene} {variant} o{offset} {spec} k{k}: "
                        f"log d {row['mean_log_d']:.3f} ({secs:.1f} s) {terms or ''}",
                        flush=True,
                    )
                    args.out.write_text(json.dumps(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
