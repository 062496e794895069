"""scripts/bench_speed.py --quick runs and prints both tables; its instances are sound."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

SCRIPT = Path(__file__).resolve().parents[3] / "scripts" / "bench_speed.py"


@pytest.fixture(scope="module")
def bench_speed():
    spec = importlib.util.spec_from_file_location("bench_speed", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules["bench_speed"] = module
    spec.loader.exec_module(module)
    yield module
    del sys.modules["bench_speed"]


def test_synthetic_instance_shape(bench_speed) -> None:
    items, n_el = bench_speed.synthetic_instance(30, 40, seed=1)
    assert n_el == 40 * 32 * 24 and len(items) == 30
    for a in items:
        assert a.size and a.min() >= 0 and a.max() < n_el
        assert len(np.unique(a // (32 * 24))) <= 8  # a few concepts per frame
    again, _ = bench_speed.synthetic_instance(30, 40, seed=1)
    assert all(np.array_equal(x, y) for x, y in zip(items, again, strict=True))


def test_quick_greedy_table(bench_speed, capsys: pytest.CaptureFixture[str]) -> None:
    assert bench_speed.main(["--quick", "--no-pipeline"]) == 0
    out = capsys.readouterr().out
    assert "| N frames |" in out
    rows = [ln for ln in out.splitlines() if ln.startswith("| 20 ") or ln.startswith("| 60 ")]
    assert len(rows) == 2 and all(r.rstrip().endswith("| yes |") for r in rows)


def test_quick_pipeline_table(bench_speed, capsys: pytest.CaptureFixture[str]) -> None:
    import torch

    torch.set_num_threads(1)
    assert bench_speed.main(["--quick", "--no-greedy"]) == 0
    out = capsys.readouterr().out
    row = next(ln for ln in out.splitlines() if ln.startswith("| synthetic |"))
    assert float(row.rstrip(" |").split("|")[-1]) > 0.0
