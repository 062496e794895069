"""One markdown table of finished benchmark runs across result folders.

Usage::

    conmax3d bench table bench_results/dense_beer bench_results/dense_bonsai \
        --rename images=bonsai

Rows: scene (with its stress variant), k, method; cells: PSNR / SSIM / LPIPS-alex mean over
the finished runs of the cell (trainer and selection seeds) ± population std, the number of
runs, and the PSNR difference to ``uniform`` of the same scene, variant and k (means over
the same trainer seeds where uniform has them). Also the mean training time per run. Runs
still in progress or failed (no ``metrics.json``) are left out, so a partial table is
honest about what it holds. ``--per-method``, ``--ceiling`` and ``--matrix`` add or print
other views of the same cells.

The SfM of a pose-free scene is not repeatable to the point (docs/benchmarks.md, "SfM of the
dense scenes"), so runs made on two builds of its model are told apart: by the model's
initial point count (``model_id``; the fingerprint ``scene_info.sfm.model_fingerprint``
that newer records carry agrees with it). The "SfM model" column names the builds a cell's
runs used, and the difference to uniform is taken against uniform runs on the same build
(on the same trainer seeds where there are some); a cell with no such uniform run is
marked ``*`` and compared with every uniform run of its scene.
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

import numpy as np

from conmax3d.errors import InputError


def load(folders: list[Path]) -> dict[tuple[str, int, str], list[dict]]:
    """Every finished run under ``folders``, by (scene, k, method).

    A run found in two folders with the same identity and the same scores (one record
    copied into another folder to be reused by a resumed benchmark) counts once; two
    different runs that share an identity (another build or code) both count.
    """
    cells: dict[tuple[str, int, str], list[dict]] = defaultdict(list)
    seen: set[tuple] = set()
    for folder in folders:
        for metrics in sorted(folder.glob("*/*/k*/*/metrics.json")):
            run = json.loads(metrics.read_text())
            timings = json.loads((metrics.parent / "timings.json").read_text())
            scene = metrics.parents[3].name
            info = run["run"]
            config = json.loads((metrics.parent / "config.json").read_text())
            key = (
                scene,
                metrics.parent.name,
                json.dumps(info, sort_keys=True),
                json.dumps(run["mean"], sort_keys=True),
            )
            if key in seen:
                continue
            seen.add(key)
            cells[(scene, int(info["k"]), method_label(info["method"], config))].append(
                {
                    **run["mean"],
                    "model": model_id(config.get("scene_info", {})),
                    "trainer_seed": info["trainer_seed"],
                    "train_s": timings.get("backend_train", float("nan")),
                }
            )
    return cells


def method_label(method: str, config: dict) -> str:
    """The row name of a run: its method, except that ``conmax3d`` recorded without the
    selector's identity (records older than the selector's rename, when that name meant
    concept coverage alone) is ``conmax3d-concepts``, the name that selector has now."""
    if method == "conmax3d" and not config.get("selector"):
        return "conmax3d-concepts"
    return method


def model_id(scene_info: dict) -> str:
    """Which build of the scene's model a run trained on (see the module docstring).

    The initial point count, which every record has: records made before the fingerprint
    existed (the frozen checkout of the dense table) have only that, and a build is to be
    compared with itself across both kinds of record. Two builds of one scene with the
    same count have not occurred (11,118 and 11,110 points for beer, 45,455 and 46,082 for
    bonsai), and the fingerprints recorded so far agree with the counts.
    """
    n = scene_info.get("n_points")
    return f"{n:,} pts" if n is not None else "-"


def fmt(values: list[float], digits: int) -> str:
    v = np.asarray(values, dtype=float)
    if len(v) == 1:
        return f"{v[0]:.{digits}f}"
    return f"{v.mean():.{digits}f} ± {v.std():.{digits}f}"


def table(cells: dict[tuple[str, int, str], list[dict]], rename: dict[str, str]) -> str:
    lines = [
        "| scene | k | method | runs | PSNR↑ | SSIM↑ | LPIPS-alex↓ | ΔPSNR vs uniform "
        "| SfM model | train s/run |",
        "|---|---:|---|---:|---:|---:|---:|---:|---|---:|",
    ]
    for scene, k, method in sorted(cells, key=lambda c: (c[0], c[1], c[2] != "uniform", c[2])):
        runs = cells[(scene, k, method)]
        base = cells.get((scene, k, "uniform"), [])
        diff = "–"
        if base and method != "uniform":
            value, mark = delta(runs, base)
            diff = f"{value:+.2f}{mark}"
        lines.append(
            f"| {_label(scene, rename)} | {k} | {method} | {len(runs)} "
            f"| {fmt([r['psnr'] for r in runs], 2)} "
            f"| {fmt([r['ssim'] for r in runs], 3)} | {fmt([r['lpips_alex'] for r in runs], 3)} "
            f"| {diff} | {' / '.join(sorted({r['model'] for r in runs}))} "
            f"| {np.mean([r['train_s'] for r in runs]):.0f} |"
        )
    return "\n".join(lines)


def delta(runs: list[dict], base: list[dict]) -> tuple[float, str]:
    """Mean PSNR of ``runs`` minus that of ``base`` on the same SfM build and, where
    ``base`` has them, the same trainer seeds; ``"*"`` when no ``base`` run shares a build
    (then every ``base`` run counts)."""
    models = {r["model"] for r in runs}
    seeds = {r["trainer_seed"] for r in runs}
    built = [r for r in base if r["model"] in models]
    same = [r["psnr"] for r in built if r["trainer_seed"] in seeds] or [r["psnr"] for r in built]
    mark = "" if same else "*"
    same = same or [r["psnr"] for r in base]
    return float(np.mean([r["psnr"] for r in runs]) - np.mean(same)), mark


#: The baselines of common practice (the best of them per cell counts in :func:`per_method`).
PRACTICE = ("motion", "sharpness")


def per_method(cells: dict[tuple[str, int, str], list[dict]], rename: dict[str, str]) -> str:
    """One row per method: the mean over cells (scene, variant, k) of its PSNR difference
    to uniform, to the best practice baseline of the cell and to ``fvs``, each over the
    cells that have both (their count in brackets), and the lowest clean cell against
    uniform. Differences are taken as in the table (:func:`delta`)."""
    lines = [
        "| method | Δ uniform, mean (cells) | range | Δ best practice (cells) "
        "| Δ fvs (cells) | lowest clean cell vs uniform |",
        "|---|---:|---:|---:|---:|---|",
    ]
    methods = sorted({m for _, _, m in cells} - {"uniform"})
    for method in methods:
        vs_u, vs_p, vs_f, clean = [], [], [], []
        for scene, k, m in sorted(cells):
            if m != method:
                continue
            runs = cells[(scene, k, m)]
            if (scene, k, "uniform") in cells:
                d = delta(runs, cells[(scene, k, "uniform")])[0]
                vs_u.append(d)
                if "@" not in scene:
                    clean.append((d, f"{_label(scene, rename)} k={k}"))
            practice = [
                delta(runs, cells[(scene, k, b)])[0]
                for b in PRACTICE
                if (scene, k, b) in cells and b != method
            ]
            if practice:
                vs_p.append(min(practice))
            if (scene, k, "fvs") in cells and method != "fvs":
                vs_f.append(delta(runs, cells[(scene, k, "fvs")])[0])
        low = min(clean) if clean else None
        lines.append(
            f"| {method} | {_mean(vs_u)} | "
            + (f"{min(vs_u):+.2f} to {max(vs_u):+.2f}" if vs_u else "–")
            + f" | {_mean(vs_p)} | {_mean(vs_f)} | "
            + (f"{low[0]:+.2f} ({low[1]})" if low else "–")
            + " |"
        )
    return "\n".join(lines)


VARIANTS = ("pause", "blur", "exposure")


def ceiling(cells: dict[tuple[str, int, str], list[dict]], rename: dict[str, str]) -> str:
    """What the stress variants cost uniform, and what a selector that matched uniform on
    the clean scene and lost nothing to the stress would gain over it.

    Per scene and k with a clean uniform run: uniform's PSNR loss under each variant (its
    clean cell minus the variant's, on the same build and trainer seeds), and their mean
    over the four cells (clean counts 0), the "immune at uniform" gain; then, for every
    other method with all four cells, its mean difference to uniform over the four, which
    is exactly that gain, plus its clean cell's difference to uniform, plus its own change
    under the stress (its variant cells minus its clean cell, summed over the three
    variants and divided by four).
    """
    lines = [
        "| scene | k | uniform clean | uniform's loss: pause / blur / exposure "
        "| immune at uniform (mean of 4) | method: Δ mean of 4 = immune + clean Δ + own change |",
        "|---|---:|---:|---|---:|---|",
    ]
    ceilings: list[float] = []
    for scene, k in sorted({(s, k) for s, k, _ in cells if "@" not in s}):
        base = cells.get((scene, k, "uniform"))
        if not base or not all((f"{scene}@{v}", k, "uniform") in cells for v in VARIANTS):
            continue
        loss = [-delta(cells[(f"{scene}@{v}", k, "uniform")], base)[0] for v in VARIANTS]
        immune = float(np.mean([0.0, *loss]))
        ceilings.append(immune)
        parts = []
        for m in sorted({m for s, kk, m in cells if s == scene and kk == k} - {"uniform"}):
            if not all((f"{scene}@{v}", k, m) in cells for v in VARIANTS):
                continue
            clean = delta(cells[(scene, k, m)], base)[0]
            vs_u = [clean] + [
                delta(cells[(f"{scene}@{v}", k, m)], cells[(f"{scene}@{v}", k, "uniform")])[0]
                for v in VARIANTS
            ]
            kept = [delta(cells[(f"{scene}@{v}", k, m)], cells[(scene, k, m)])[0] for v in VARIANTS]
            own = float(np.sum(kept)) / 4
            parts.append(f"{m}: {np.mean(vs_u):+.2f} = {immune:+.2f} {clean:+.2f} {own:+.2f}")
        lines.append(
            f"| {_label(scene, rename)} | {k} | {np.mean([r['psnr'] for r in base]):.2f} | "
            + " / ".join(f"{round(x, 2) + 0.0:+.2f}" for x in loss)
            + f" | {immune:+.2f} | {'; '.join(parts) or '–'} |"
        )
    if ceilings:
        lines.append(
            f"\nImmune at uniform, mean over {len(ceilings)} (scene, k): "
            f"{np.mean(ceilings):+.2f} dB"
        )
    return "\n".join(lines)


def matrix(
    cells: dict[tuple[str, int, str], list[dict]],
    rename: dict[str, str],
    methods: list[str] | None = None,
) -> str:
    """One row per scene, variant and k, one column per method: uniform's PSNR, and every
    other method's difference to it (as in the table, :func:`delta`); the best of the row in
    bold (by that difference, uniform's being 0, so that a row whose runs span two SfM builds
    ranks each method against uniform on its own build), "–" where a method has no run.
    Columns follow ``methods`` (default: uniform, then the others by name)."""
    names = methods or sorted({m for _, _, m in cells}, key=lambda m: (m != "uniform", m))
    lines = [
        "| scene | k | " + " | ".join(names) + " |",
        "|---|---:|" + "---:|" * len(names),
    ]
    for scene, k in sorted({(s, k) for s, k, _ in cells}):
        base = cells.get((scene, k, "uniform"), [])
        texts: dict[str, str] = {}
        scores: dict[str, float] = {}
        for m in names:
            if (scene, k, m) not in cells:
                continue
            mean = float(np.mean([r["psnr"] for r in cells[(scene, k, m)]]))
            if m == "uniform" or not base:
                texts[m], scores[m] = f"{mean:.2f}", (0.0 if base else mean)
            else:
                value, mark = delta(cells[(scene, k, m)], base)
                texts[m], scores[m] = f"{value:+.2f}{mark}", value
        best = max(scores.values()) if scores else None
        row = []
        for m in names:
            if m not in texts:
                row.append("–")
            elif scores[m] == best and len(scores) > 1:
                row.append(f"**{texts[m]}**")
            else:
                row.append(texts[m])
        lines.append(f"| {_label(scene, rename)} | {k} | " + " | ".join(row) + " |")
    return "\n".join(lines)


def _mean(values: list[float]) -> str:
    return f"{np.mean(values):+.2f} ({len(values)})" if values else "–"


def _label(scene: str, rename: dict[str, str]) -> str:
    name, at, variant = scene.partition("@")
    return rename.get(name, name) + at + variant


def add_arguments(ap: argparse.ArgumentParser) -> None:
    """The options of ``conmax3d bench table``."""
    ap.add_argument("folders", nargs="+", type=Path, metavar="FOLDER", help="results folders")
    ap.add_argument("--rename", nargs="*", default=[], help="OLD=NEW scene labels")
    ap.add_argument("--methods", nargs="*", help="only these rows (default: every method)")
    ap.add_argument(
        "--per-method",
        action="store_true",
        help="also print each method's mean PSNR difference to uniform, to the best "
        "practice baseline (motion, sharpness) and to fvs over the cells",
    )
    ap.add_argument(
        "--ceiling", action="store_true", help="also print what the stress costs uniform"
    )
    ap.add_argument(
        "--matrix",
        action="store_true",
        help="print instead a row per scene and k, a column per method (uniform's PSNR, "
        "the others' difference to it)",
    )


def render(args: argparse.Namespace) -> str:
    """What ``conmax3d bench table`` prints for the options ``args``."""
    rename = dict(r.split("=", 1) for r in args.rename)
    if missing := [str(f) for f in args.folders if not f.is_dir()]:
        raise InputError(f"not a results folder: {', '.join(missing)}")
    cells = load(args.folders)
    if args.methods:
        cells = {c: runs for c, runs in cells.items() if c[2] in args.methods}
    parts = [matrix(cells, rename, args.methods) if args.matrix else table(cells, rename)]
    if args.per_method:
        parts.append(per_method(cells, rename))
    if args.ceiling:
        parts.append(ceiling(cells, rename))
    return "\n\n".join(parts)


def run(args: argparse.Namespace) -> int:
    """``conmax3d bench table``: print :func:`render`."""
    print(render(args))
    return 0
