"""summary.md from a results folder: aggregation over repeated runs, layout, charts."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from conmax3d.bench.harness.results import aggregate, collect
from conmax3d.bench.harness.summarize import summarize
from conmax3d.errors import InputError


def _write_run(
    root: Path,
    scene: str,
    method: str,
    k: int,
    seed: int,
    tseed: int,
    psnr: float,
    ssim: float,
    lpips: float,
) -> None:
    run = {
        "scene": scene,
        "method": method,
        "k": k,
        "seed": seed,
        "trainer_seed": tseed,
        "backend": "splat-cpu",
    }
    folder = root / scene / method / f"k{k}" / f"s{seed}t{tseed}_splat-cpu"
    folder.mkdir(parents=True)
    mean = {"psnr": psnr, "ssim": ssim, "lpips_alex": lpips}
    (folder / "metrics.json").write_text(
        json.dumps({"mean": mean, "run": run, "per_view": [], "n_views": 3})
    )
    cfg = {
        **run,
        "protocol": "holdout",
        "long_side": 126,
        "iterations": 1500,
        "select_long_side": 504,
    }
    (folder / "config.json").write_text(json.dumps(cfg))


@pytest.fixture()
def results(tmp_path: Path) -> Path:
    # random: 2 seeds x 2 trainer seeds on fern; uniform: one run per scene.
    for i, (s, t) in enumerate([(0, 0), (0, 1), (1, 0), (1, 1)]):
        _write_run(tmp_path, "fern", "random", 10, s, t, 20.0 + i, 0.6, 0.3)
    _write_run(tmp_path, "fern", "uniform", 10, 0, 0, 25.0, 0.7, 0.2)
    _write_run(tmp_path, "horns", "uniform", 10, 0, 0, 19.0, 0.5, 0.4)
    _write_run(tmp_path, "horns", "random", 10, 0, 0, 18.0, 0.45, 0.5)
    return tmp_path


def test_aggregate_mean_and_spread(results: Path) -> None:
    runs = collect(results)
    assert len(runs) == 7
    agg = aggregate(runs)
    mean, std, n = agg[("fern", "random", 10)]["psnr"]
    assert (mean, n) == (21.5, 4)
    assert std == pytest.approx(np.std([20.0, 21.0, 22.0, 23.0]))
    assert agg[("horns", "uniform", 10)]["lpips_alex"] == (0.4, None, 1)
    assert "lpips_vgg" not in agg[("horns", "uniform", 10)]


def test_summary_layout(results: Path) -> None:
    text = summarize(results).read_text()
    lines = text.splitlines()
    assert "- protocol: holdout" in lines
    assert "- iterations: 1500" in lines
    assert any("long side 126" in ln for ln in lines)
    # Tables: mean over scenes, then one per scene, methods in the paper's order.
    sections = [ln for ln in lines if ln.startswith("## ")]
    assert sections == [
        "## Mean over scenes (fern, horns)",
        "## PSNR difference to uniform (dB; same scene and k)",
        "## fern",
        "## horns",
    ]
    # random - uniform: fern 21.5 - 25, horns 18 - 19; mean -2.25, worst -3.5
    assert "| random | 10 | -3.50 | -1.00 | -2.25 (n=2) | -3.50 |" in lines
    fern = lines[lines.index("## fern") :]
    rows = [ln for ln in fern if ln.startswith("| random") or ln.startswith("| uniform")][:2]
    assert rows[0].startswith("| random | 10 | 21.50 ± 1.12 (n=4)")
    assert rows[1].startswith("| uniform | 10 | **25.00** | **0.700** | **0.200** |")
    # Mean over scenes: uniform psnr (25 + 19) / 2, random (21.5 + 18) / 2.
    mean_sec = lines[
        lines.index("## Mean over scenes (fern, horns)") : lines.index(
            "## PSNR difference to uniform (dB; same scene and k)"
        )
    ]
    # Spread: only fern has repeated random runs; uniform ran once per scene (no spread).
    assert any(ln.startswith("| uniform | 10 | **22.00** |") for ln in mean_sec)
    assert any(ln.startswith("| random | 10 | 19.75 ± 1.12 |") for ln in mean_sec)
    assert "LPIPS-alex↓" in text and "LPIPS-vgg" not in text
    for scene in ("fern", "horns"):
        png = results / f"summary_{scene}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f"![{scene}](summary_{scene}.png)" in text


def test_no_runs_is_an_input_error(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="no finished"):
        summarize(tmp_path)


def test_unreadable_metrics_are_skipped(results: Path) -> None:
    bad = results / "fern" / "fvs" / "k10" / "s0t0_splat-cpu"
    bad.mkdir(parents=True)
    (bad / "metrics.json").write_text("{not json")
    assert len(collect(results)) == 7
