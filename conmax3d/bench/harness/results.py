"""The finished runs of a benchmark results folder, and their means over repeated runs.

:func:`collect` reads every ``<scene>/<method>/k<k>/<run>/metrics.json`` (with the run's
``config.json``) under a results folder (see :mod:`conmax3d.bench.harness.run`) into a
:class:`RunResult`; :func:`aggregate` averages them over the repeated runs of each scene,
method and k. The tables of :mod:`conmax3d.bench.harness.summarize` and
:mod:`conmax3d.bench.harness.phases` are made from these.
"""

from __future__ import annotations

import json
import logging
import os
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from conmax3d.bench.harness.config import RunSpec

log = logging.getLogger(__name__)

#: Metrics reported, with their direction (True: higher is better) and format.
METRICS: dict[str, tuple[str, bool, str]] = {
    "psnr": ("PSNR↑", True, "{:.2f}"),
    "ssim": ("SSIM↑", True, "{:.3f}"),
    "lpips_alex": ("LPIPS-alex↓", False, "{:.3f}"),
    "lpips_vgg": ("LPIPS-vgg↓", False, "{:.3f}"),
}


@dataclass(frozen=True)
class RunResult(RunSpec):
    """The numbers of one finished run: its :class:`RunSpec` plus its mean metrics."""

    mean: dict[str, float] = field(default_factory=dict)
    config: dict[str, Any] = field(default_factory=dict)


def collect(results_dir: str | os.PathLike[str]) -> list[RunResult]:
    """Every finished run under ``results_dir`` (sorted by scene, method, k, seeds)."""
    root = Path(results_dir)
    out = []
    for mpath in sorted(root.glob("*/*/k*/*/metrics.json")):
        try:
            metrics = json.loads(mpath.read_text())
            cfg_path = mpath.parent / "config.json"
            cfg = json.loads(cfg_path.read_text()) if cfg_path.is_file() else {}
            run = metrics["run"]
            out.append(
                RunResult(
                    scene=run["scene"],
                    method=run["method"],
                    k=int(run["k"]),
                    seed=int(run["seed"]),
                    trainer_seed=int(run["trainer_seed"]),
                    backend=run["backend"],
                    phase=run.get("phase"),
                    mean=metrics["mean"],
                    config=cfg,
                )
            )
        except (OSError, ValueError, KeyError) as exc:
            log.warning("skipping unreadable %s: %s", mpath, exc)
    return out


def aggregate(runs: list[RunResult]) -> dict[tuple[str, str, int], dict[str, Any]]:
    """Per (scene, method, k): ``{metric: (mean, std, n)}`` over the repeated runs.

    ``std`` is the population standard deviation, None for a single run.
    """
    groups: dict[tuple[str, str, int], list[RunResult]] = defaultdict(list)
    for r in runs:
        groups[(r.scene, r.method, r.k)].append(r)
    out: dict[tuple[str, str, int], dict[str, Any]] = {}
    for key, rs in groups.items():
        cell: dict[str, Any] = {}
        for m in METRICS:
            vals = np.array([r.mean[m] for r in rs if m in r.mean], dtype=np.float64)
            if vals.size:
                std = float(vals.std()) if vals.size > 1 else None
                cell[m] = (float(vals.mean()), std, int(vals.size))
        out[key] = cell
    return out
