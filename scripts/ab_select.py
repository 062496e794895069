#!/usr/bin/env python
"""A/B timing of two checkouts on the first horns frames, the codes alternating.

``cold``: a fresh cache per run, CLI without the report. ``warm``: each code warms its own
cache once (k = 10), then selects another k per round (11, 12, ...) from the CLI with the
report. ``process``: three ``select()`` calls with other k in one process, warm. Each row
is one JSON line: the code, the round, wall and CPU seconds (the run's process tree), the
peak RSS, the load and the picks (which must agree between the codes).

Usage (from a folder outside both checkouts, so that ``PYTHONPATH`` picks the code)::

    python scripts/ab_select.py warm OLD_CHECKOUT NEW_CHECKOUT --rounds 3
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_scale as bs  # the measuring helpers of the scale benchmark

DATA = Path(
    os.environ.get("CONMAX3D_DATA", Path(__file__).resolve().parents[2] / "shared" / "data")
)


def _picks(out: Path) -> list[int]:
    return [p["index"] for p in json.loads((out / "selection.json").read_text())["picks"]]


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mode", choices=("cold", "warm", "process"))
    ap.add_argument("old", type=Path, help="checkout of the code before")
    ap.add_argument("new", type=Path, help="checkout of the code after")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--frames", type=int, default=50)
    a = ap.parse_args(argv)
    codes = {"old": a.old.resolve(), "new": a.new.resolve()}
    tmp = Path(tempfile.mkdtemp(prefix=f"ab-{a.mode}-"))
    src = bs.first_frames(DATA / "nerf_llff_data" / "horns" / "images_8", a.frames, tmp / "h")
    if a.mode != "cold":
        for name, code in codes.items():
            os.environ["PYTHONPATH"] = str(code)
            bs.run(bs.select_cmd(src, 10, tmp / f"warm_{name}", tmp / f"cache_{name}"))
    for r in range(a.rounds):
        for name, code in codes.items():
            os.environ["PYTHONPATH"] = str(code)
            out, cache = tmp / f"{name}{r}", tmp / f"cache_{name}"
            row: dict[str, object] = {"code": name, "round": r}
            if a.mode == "cold":
                res = bs.run(bs.select_cmd(src, 10, out, tmp / f"cold_{name}{r}", "--no-report"))
                row["picks"] = _picks(out)
            elif a.mode == "warm":
                res = bs.run(bs.select_cmd(src, 11 + r, out, cache))
                row.update(k=11 + r, picks=_picks(out))
            else:
                res = bs.run(bs.in_process_cmd(src, cache, [14, 15, 16]))
                calls = json.loads(res["stdout"].strip().splitlines()[-1])
                row["calls_s"] = [round(c, 2) for c in calls]
            row.update(
                wall_s=round(res["wall_s"], 2),
                cpu_s=round(res["cpu_s"], 2),
                peak_mib=round(res["peak_mib"]),
                load=round(res["load"], 2),
            )
            print(json.dumps(row), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
