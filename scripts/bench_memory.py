#!/usr/bin/env python
"""Peak memory of a ConMax3D selection against the number of frames, for two checkouts.

Issue 16 asks for memory that does not grow with the video's length. This script runs the
same selection on the first N frames of ``Beer.mp4`` (every frame, 720x1280 -> 284x504)
for each N, with each checkout's code back to back (``--code``: repository roots, e.g.
the main checkout and a work tree), and reports the process's peak resident memory
(``VmHWM``), the peak per stage and the slope in MiB per frame.

Each run is one process (``python -c``, the checkout on ``PYTHONPATH``) running
``conmax3d.select(..., executor=LocalExecutor(workers=1))`` and ``Selection.save`` (what
``conmax3d select --no-report --workers 1`` does), so the peak is one process's, with no
pool workers to add up. The per-frame cache entries (masks, embeddings) are expected warm
in ``--cache`` (run the selection once, e.g. ``conmax3d select Beer.mp4 --every 1 --cache
DIR``), so a run costs seconds, not minutes; the assembled table and the concepts are
removed from the cache before every run, so the table is built from the frames' entries
and the concepts are clustered, as on a cold run. The picks of the checkouts are compared.

Usage::

    python scripts/bench_memory.py --cache /work/tmp/memcache --code /work/main . \\
        --frames 100 300 706 --json mem.json
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]

# Runs in the measured process: samples its own RSS every 20 ms, by stage (the progress
# callback's stage; "after X" once X reported done), then prints one JSON line.
DRIVER = r"""
import json, os, sys, threading, time
page = os.sysconf("SC_PAGE_SIZE")
def rss():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * page
stage, peaks, stop = ["imports"], {}, threading.Event()
def sample():
    while not stop.is_set():
        s, r = stage[0], rss()
        peaks[s] = max(peaks.get(s, 0), r)
        stop.wait(0.02)
th = threading.Thread(target=sample, daemon=True)
th.start()
src, k, cache, out = sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4]
import conmax3d
from conmax3d.parallel import LocalExecutor
def progress(name, done, total):
    stage[0] = f"after {name}" if total and done >= total else name
stage[0] = "open"
t0 = time.process_time()
sel = conmax3d.select(src, k, cache_dir=cache, executor=LocalExecutor(workers=1),
                      progress=progress)
stage[0] = "save"
sel.save(out)
cpu = time.process_time() - t0
stop.set()
th.join()
hwm = next(int(line.split()[1]) * 1024 for line in open("/proc/self/status")
           if line.startswith("VmHWM"))
print(json.dumps({"hwm": hwm, "peaks": peaks, "cpu_s": cpu, "picks": sel.indices,
                  "stats": {k: v for k, v in sel.result.stats.items()
                            if isinstance(v, (int, float))}}))
"""


def _data_dir() -> Path:
    env = os.environ.get("CONMAX3D_DATA")
    return Path(env) if env else ROOT.parent / "shared" / "data"


def extracted_frames(video: Path, cache: Path) -> list[Path]:
    """The PNG files of ``video`` sampled at every frame, extracted into ``cache``."""
    sys.path.insert(0, str(ROOT))
    from conmax3d.sources import open_source

    fs = open_source(str(video), every=1, cache_dir=str(cache))
    return [r.path for r in fs.records]


def linked_folder(files: Sequence[Path], into: Path) -> Path:
    into.mkdir(parents=True)
    for p in files:
        (into / p.name).symlink_to(p)
    return into


def measure(code: Path, src: Path, k: int, cache: Path, out: Path) -> dict[str, Any]:
    """One selection in a fresh process with ``code`` first on the path."""
    for ns in ("segment_table", "concepts"):
        shutil.rmtree(cache / ns, ignore_errors=True)
    env = {**os.environ, "PYTHONPATH": str(code)}
    cmd = [sys.executable, "-c", DRIVER, str(src), str(k), str(cache), str(out)]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=code)
    if proc.returncode:
        raise RuntimeError(f"{code}: selection failed: {proc.stderr[-2000:]}")
    r: dict[str, Any] = json.loads(proc.stdout.strip().splitlines()[-1])
    return r


def slope(xs: Sequence[float], ys: Sequence[float]) -> float:
    """Least-squares slope of ``ys`` against ``xs``."""
    mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
    den = sum((x - mx) ** 2 for x in xs)
    return sum((x - mx) * (y - my) for x, y in zip(xs, ys, strict=True)) / den if den else 0.0


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", type=Path, required=True, help="cache with warm frame entries")
    ap.add_argument("--code", type=Path, nargs="+", default=[ROOT], help="checkouts to run")
    ap.add_argument("--frames", type=int, nargs="+", default=[100, 300, 706])
    ap.add_argument("-k", type=int, default=50)
    ap.add_argument("--video", type=Path, default=None, help="default: the shared Beer.mp4")
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args(argv)
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_scale import load

    video = a.video or _data_dir() / "handheld_yhuoyuh" / "beer" / "Beer.mp4"
    files = extracted_frames(video, a.cache)
    codes = [c.resolve() for c in a.code]
    tmp = Path(tempfile.mkdtemp(prefix="bench_memory_"))
    rows: list[dict[str, Any]] = []
    try:
        for n in a.frames:
            src = linked_folder(files[:n], tmp / f"beer{n}")
            picks = {}
            for c, code in enumerate(codes):
                load0 = load()
                r = measure(code, src, a.k, a.cache, tmp / f"out{n}_{c}")
                r.update(code=str(code), frames=n, load=(load0 + load()) / 2)
                picks[str(code)] = r.pop("picks")
                rows.append(r)
                stages = ", ".join(f"{s} {v / 2**20:.0f}" for s, v in r["peaks"].items())
                print(
                    f"{code} N={n}: peak {r['hwm'] / 2**20:.0f} MiB, CPU {r['cpu_s']:.1f} s, "
                    f"load {r['load']:.1f} (MiB by stage: {stages})",
                    file=sys.stderr,
                    flush=True,
                )
            same = len({json.dumps(p) for p in picks.values()}) == 1
            print(f"N={n}: same picks in every checkout: {same}", file=sys.stderr, flush=True)
            for r in rows[-len(codes) :]:
                r["same_picks"] = same
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print("| code | frames | peak MiB | segments | CPU s | load | same picks |")
    print("|---|---:|---:|---:|---:|---:|---|")
    for r in rows:
        print(
            f"| {r['code']} | {r['frames']} | {r['hwm'] / 2**20:.0f} "
            f"| {r['stats'].get('n_segments', 0):.0f} | {r['cpu_s']:.1f} | {r['load']:.1f} "
            f"| {r['same_picks']} |"
        )
    for code in codes:
        mine = [r for r in rows if r["code"] == str(code)]
        mib = slope([r["frames"] for r in mine], [r["hwm"] / 2**20 for r in mine])
        print(f"{code}: {mib:.3f} MiB per frame (least-squares slope of the peak)")
    if a.json:
        a.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
