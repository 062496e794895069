"""How many of each run's picks a stress variant altered (blurred, re-exposed, or a pause copy).

Usage::

    python scripts/stress_picks.py bench_results/dense_s10_beer bench_results/dense_s10_bonsai

Reads each variant run's ``selection.json`` and its variant's
``_scenes/<scene>@<variant>_o<offset>/done.json``
(which records, per stressed pool frame, whether the variant changed it), so it needs the
benchmark's own results folder, not the records copied into the repository (they leave the
stressed pools out). Prints one line per (scene, variant, k, method): the altered picks of
each trainer seed's run (the same selection, so one figure) out of k, and the pool's share
of altered frames for comparison.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def altered(folder: Path) -> dict[tuple[str, int, str], tuple[int, int, float]]:
    out = {}
    changed_of: dict[Path, list[int] | None] = {}  # one read per stressed pool
    for sel_path in sorted(folder.glob("*@*/*/k*/*/selection.json")):
        run = sel_path.parent
        scene = run.parents[2].name
        config = json.loads((run / "config.json").read_text())
        offset = config.get("scene_info", {}).get("holdout_phase", 0) or 0
        done = folder / "_scenes" / f"{scene}_o{offset}" / "done.json"
        if done not in changed_of:
            changed_of[done] = json.loads(done.read_text())["changed"] if done.is_file() else None
        changed = changed_of[done]
        if changed is None:
            continue
        picks = [p["index"] for p in json.loads(sel_path.read_text())["picks"]]
        n = sum(changed[i] for i in picks if i < len(changed))
        key = (scene, int(run.parent.name[1:]), run.parents[1].name)
        out[key] = (n, len(picks), sum(changed) / len(changed))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folders", nargs="+", type=Path)
    args = ap.parse_args()
    print("| scene | k | method | altered picks | pool share altered |")
    print("|---|---:|---|---:|---:|")
    for folder in args.folders:
        for (scene, k, method), (n, total, share) in sorted(altered(folder).items()):
            print(f"| {scene} | {k} | {method} | {n} of {total} | {share:.0%} |")


if __name__ == "__main__":
    main()
