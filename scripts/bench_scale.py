#!/usr/bin/env python
"""The speed targets (docs/benchmarks.md, "How fast and how large?") side by side in one run:
this project, the same code on one core, and the decode-only floor, with the machine's load at
the time of each figure.

Every figure is a whole process (``conmax3d`` CLI or ``python -c``) started from this
script: its wall clock, the CPU seconds of its process tree (user + system, pool workers
included; Ray's workers are not children and are not counted) and its peak resident
memory (summed over the tree, so pages shared by forked workers count once per worker),
sampled from ``/proc`` every 50 ms. On a loaded machine the wall clock says more about the
other users than about the code; CPU seconds do not depend on the load, and on ``c`` free
cores a run's wall clock is at least CPU / c. "One core" is the same command under
``taskset -c 0`` with ``--workers 1``. Output: a markdown table on stdout and the
rows as JSON (``--json``).

Usage::

    python scripts/bench_scale.py                    # everything (about 10 min under load)
    python scripts/bench_scale.py --frames 20 --video-frames 30 60 --no-ray   # quicker
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]


def _data_dir() -> Path:
    env = os.environ.get("CONMAX3D_DATA")
    return Path(env) if env else ROOT.parent / "shared" / "data"


def load() -> float:
    """The 1-minute load average."""
    return float(Path("/proc/loadavg").read_text().split()[0])


def _tree_rss(pid: int) -> int:
    """Resident bytes of ``pid`` and all its descendants."""
    children: dict[int, list[int]] = {}
    rss: dict[int, int] = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
            pages = int((d / "statm").read_text().split()[1])
        except (OSError, ValueError, IndexError):
            continue
        children.setdefault(ppid, []).append(int(d.name))
        rss[int(d.name)] = pages * os.sysconf("SC_PAGE_SIZE")
    total, todo = 0, [pid]
    while todo:
        p = todo.pop()
        total += rss.get(p, 0)
        todo += children.get(p, [])
    return total


def run(cmd: Sequence[str], *, one_core: bool = False) -> dict[str, Any]:
    """Wall seconds, peak tree RSS (MiB) and load of one command (which must succeed)."""
    full = (["taskset", "-c", "0"] if one_core else []) + list(cmd)
    load0 = load()
    ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.Popen(full, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    peak = 0
    stop = threading.Event()

    def sample() -> None:
        nonlocal peak
        while not stop.is_set():
            peak = max(peak, _tree_rss(proc.pid))
            stop.wait(0.05)

    th = threading.Thread(target=sample, daemon=True)
    th.start()
    out, err = proc.communicate()
    wall = time.perf_counter() - t0
    stop.set()
    th.join()
    ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime)
    if proc.returncode:
        raise RuntimeError(f"{' '.join(full)} failed ({proc.returncode}): {err[-2000:]}")
    return {
        "wall_s": wall,
        "peak_mib": peak / 2**20,
        # Every descendant that was waited for (pool workers; not Ray's workers).
        "cpu_s": cpu,
        "load": (load0 + load()) / 2,
        "stdout": out[-3000:],
    }


CLI = [sys.executable, "-m", "conmax3d.cli", "-q"]


def select_cmd(src: Path, k: int, out: Path, cache: Path, *extra: str) -> list[str]:
    return [*CLI, "select", str(src), "-k", str(k), "-o", str(out), "--cache", str(cache), *extra]


def decode_cmd(src: Path, extra: str = "") -> list[str]:
    code = (
        "from conmax3d.sources import open_source\n"
        f"fs = open_source({str(src)!r}{extra})\n"
        "for i in range(len(fs)):\n    fs.load(i)\n"
    )
    return [sys.executable, "-c", code]


def in_process_cmd(src: Path, cache: Path, ks: Sequence[int]) -> list[str]:
    """Seconds of each ``select`` call in one process (the first one included)."""
    code = (
        "import json, time, conmax3d\n"
        "out = []\n"
        f"for k in {list(ks)!r}:\n"
        "    t = time.perf_counter()\n"
        f"    conmax3d.select({str(src)!r}, k, cache_dir={str(cache)!r})\n"
        "    out.append(time.perf_counter() - t)\n"
        "print(json.dumps(out))\n"
    )
    return [sys.executable, "-c", code]


def ray_stage_cmd(src: Path, workers: int) -> list[str]:
    """Wall seconds of the per-frame stage on a local Ray instance of ``workers`` CPUs."""
    code = (
        "import json, time, ray\n"
        "from conmax3d.sources import open_source\n"
        "from conmax3d.features.segments import compute_segments\n"
        "from conmax3d.registry import SEGMENTERS, EMBEDDERS\n"
        "from conmax3d.parallel import RayExecutor\n"
        f"ray.init(num_cpus={workers}, include_dashboard=False, log_to_driver=False)\n"
        f"fs = open_source({str(src)!r})\n"
        "t = time.perf_counter()\n"
        "tab = compute_segments(fs, SEGMENTERS.create('felzenszwalb'),"
        " EMBEDDERS.create('efficientnet'), executor=RayExecutor())\n"
        "print(json.dumps(time.perf_counter() - t))\n"
    )
    return [sys.executable, "-c", code]


def greedy_cmd() -> list[str]:
    code = (
        "import json, sys, time\n"
        f"sys.path.insert(0, {str(ROOT / 'scripts')!r})\n"
        "from bench_speed import synthetic_instance\n"
        "from conmax3d.selectors.greedy import greedy_after\n"
        "items, n_el = synthetic_instance(10000, 1000)\n"
        "best = 1e9\n"
        "for _ in range(3):\n"
        "    t = time.process_time()\n"
        "    greedy_after(items, n_el, len(items), [0, len(items) - 1])\n"
        "    best = min(best, time.process_time() - t)\n"
        "print(json.dumps(best))\n"
    )
    return [sys.executable, "-c", code]


def calibration_cmd() -> list[str]:
    """CPU seconds of two fixed workloads: a pure-Python loop and the Felzenszwalb segmenter
    at full size (``work_side=0``, pinned whatever the default) on a fixed 504x378 image.
    The shared machine's speed changes between sessions (the same commands have run 2-3x
    slower with the load average near 1), so each table carries these two figures: compare
    tables through them, not through the wall clocks."""
    code = (
        "import json, time\n"
        "import numpy as np\n"
        "from conmax3d.features.segmenters.classical import FelzenszwalbSegmenter\n"
        "t = time.process_time()\n"
        "s = 0\n"
        "for i in range(10**7):\n    s += i\n"
        "loop = time.process_time() - t\n"
        "rng = np.random.default_rng(0)\n"
        "img = (rng.random((378, 504, 3)) * 255).astype(np.uint8)\n"
        "seg = FelzenszwalbSegmenter(work_side=0)\n"
        "seg.segment(img)\n"
        "t = time.process_time()\n"
        "for _ in range(3):\n    seg.segment(img)\n"
        "print(json.dumps([loop, (time.process_time() - t) / 3]))\n"
    )
    return [sys.executable, "-c", code]


def first_frames(folder: Path, n: int, into: Path) -> Path:
    """A folder of links to the first ``n`` images of ``folder`` (sorted by name)."""
    into.mkdir(parents=True)
    for p in sorted(folder.iterdir())[:n]:
        (into / p.name).symlink_to(p)
    return into


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=50, help="horns frames of the cold run")
    ap.add_argument("--video-frames", type=int, nargs="+", default=[60, 120])
    ap.add_argument("--no-ray", action="store_true")
    ap.add_argument("--no-one-core", action="store_true", help="skip the slow one-core runs")
    ap.add_argument("--json", default=None, help="also write the rows here")
    a = ap.parse_args(argv)
    data = _data_dir()
    horns = data / "nerf_llff_data" / "horns" / "images_8"
    fern = data / "nerf_llff_data" / "fern" / "images_8"
    beer = data / "handheld_yhuoyuh" / "beer" / "Beer.mp4"
    tmp = Path(tempfile.mkdtemp(prefix="bench_scale_"))
    rows: list[dict[str, Any]] = []

    def add(target: str, what: str, r: dict[str, Any], value: float | None = None) -> None:
        v = r["wall_s"] if value is None else value
        rows.append({"target": target, "what": what, "s": v, **r})
        print(
            f"{target} | {what}: {v:.2f} s, CPU {r['cpu_s']:.1f} s, {r['peak_mib']:.0f} MiB, "
            f"load {r['load']:.1f}",
            file=sys.stderr,
            flush=True,
        )

    try:
        r = run(calibration_cmd())
        loop, felz = json.loads(r["stdout"].strip().splitlines()[-1])
        t = "machine speed (read the other rows through these)"
        add(t, "pure-Python loop of 10**7 additions, CPU s", r, loop)
        add(t, "Felzenszwalb on a fixed 504x378 image, CPU s", r, felz)
        src = first_frames(horns, a.frames, tmp / "horns")
        t = f"{a.frames} horns frames, cold, CLI, no report"
        add(t, "decode-only floor", run(decode_cmd(src)))
        add(
            t,
            "uniform selector",
            run(select_cmd(src, 10, tmp / "u", tmp / "cu", "--method", "uniform", "--no-report")),
        )
        add(
            t,
            "conmax3d, all cores",
            run(select_cmd(src, 10, tmp / "o1", tmp / "c1", "--no-report")),
        )
        if not a.no_one_core:
            add(
                t,
                "conmax3d, one core",
                run(
                    select_cmd(src, 10, tmp / "o2", tmp / "c2", "--no-report", "--workers", "1"),
                    one_core=True,
                ),
            )
        t = "another k, warm cache"
        r = run(in_process_cmd(src, tmp / "c1", [12, 14, 16]))
        calls = json.loads(r["stdout"].strip().splitlines()[-1])
        add(t, "in process, first select() call", r, calls[0])
        add(t, "in process, later select() call", r, min(calls[1:]))
        add(t, "CLI with the report", run(select_cmd(src, 12, tmp / "o3", tmp / "c1")))
        add(
            t,
            "CLI without the report",
            run(select_cmd(src, 13, tmp / "o4", tmp / "c1", "--no-report")),
        )
        r = run(greedy_cmd())
        add(
            "greedy 10,000 frames x 1,000 concepts",
            "greedy_after to exhaustion, ends forced (as select runs it), CPU s, best of 3",
            r,
            json.loads(r["stdout"].strip().splitlines()[-1]),
        )
        for n in a.video_frames:
            t = f"Beer.mp4, {n} frames spread over the clip (720x1280), cold, no report"
            add(
                t,
                "decode-only floor",
                run(decode_cmd(beer, f", max_frames={n}, cache_dir={str(tmp / f'vd{n}')!r}")),
            )
            add(
                t,
                "conmax3d, all cores",
                run(
                    select_cmd(
                        beer,
                        10,
                        tmp / f"v{n}",
                        tmp / f"cv{n}",
                        "--max-frames",
                        str(n),
                        "--no-report",
                    )
                ),
            )
        if not a.no_ray:
            for w in (1, 2):
                r = run(ray_stage_cmd(fern, w))
                add(
                    "Ray: fern 20 frames, per-frame stage, cold",
                    f"{w} local Ray worker(s)",
                    r,
                    json.loads(r["stdout"].strip().splitlines()[-1]),
                )
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print("| target | run | seconds | CPU s (process tree) | peak MiB (tree) | load |")
    print("|---|---|---:|---:|---:|---:|")
    for row in rows:
        print(
            f"| {row['target']} | {row['what']} | {row['s']:.2f} | {row['cpu_s']:.1f} "
            f"| {row['peak_mib']:.0f} | {row['load']:.1f} |"
        )
    if a.json:
        Path(a.json).write_text(
            json.dumps([{k: v for k, v in r.items() if k != "stdout"} for r in rows], indent=1)
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
