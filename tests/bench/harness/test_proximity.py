"""The camera-proximity study: exact distances, a planted slope, the oracle, the script."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from conmax3d.bench.harness.proximity import (
    camera_extent,
    fit_proximity_model,
    view_distances,
)
from conmax3d.bench.harness.run import run_bench
from tests.bench.harness.test_harness_run import MeanImageBackend, toy_config

SCRIPT = Path(__file__).resolve().parents[3] / "scripts" / "bench_proximity.py"


def line(n):
    return np.stack([np.arange(n, dtype=float), np.zeros(n), np.zeros(n)], axis=1)


def test_view_distances_exact():
    c = line(11)  # extent 10
    assert camera_extent(c) == 10.0
    d = view_distances(c, [0, 4, 10], [2, 9], n_nearest=2)
    # view 2: picks 0 and 4 at distance 2 each; view 9: picks 10 (1) and 4 (5)
    np.testing.assert_allclose(d, [0.2, 0.3])
    np.testing.assert_allclose(view_distances(c, [0, 4, 10], [2, 9], n_nearest=1), [0.2, 0.1])
    with pytest.raises(ValueError, match="at least one pick"):
        view_distances(c, [], [2])


def test_fit_recovers_a_planted_model():
    rng = np.random.default_rng(0)
    rows = []
    for _ in range(40):
        for v, a in ((0, 20.0), (8, 25.0), (16, 30.0)):
            d = rng.uniform(0.01, 0.5)
            rows.append((v, d, a - 4.0 * np.log(d + 1e-3) + rng.normal(0, 0.05)))
    m = fit_proximity_model(rows)
    assert m.slope == pytest.approx(-4.0, abs=0.05)
    assert m.offsets[8] == pytest.approx(25.0, abs=0.1)
    assert m.r2 > 0.99 and m.corr < -0.99 and m.n == 120
    pred = m.predict([0, 16], np.array([0.1, 0.1]))
    assert pred[1] - pred[0] == pytest.approx(10.0, abs=0.2)


@pytest.mark.skipif(importlib.util.find_spec("skimage") is None, reason="needs scikit-image")
def test_script_runs_on_a_toy_benchmark(tmp_path, capsys):
    cfg = toy_config(tmp_path, methods=["uniform", "random"], seeds=[0, 1])
    run_bench(cfg, tmp_path / "r", backend=MeanImageBackend())
    spec = importlib.util.spec_from_file_location("bench_proximity", SCRIPT)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.main([str(tmp_path / "r")]) == 0
    out = capsys.readouterr().out
    assert "| toy | uniform | 3 |" in out and "oracle k-median" in out
    spec = importlib.util.spec_from_file_location("bench_phase", SCRIPT.parent / "bench_phase.py")
    assert spec is not None and spec.loader is not None
    phase = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(phase)
    assert phase.main([str(tmp_path / "r"), "--methods", "random", "--every", "4"]) == 0
    out = capsys.readouterr().out
    # uniform against itself is 0 in every phase
    assert "| toy | 3 | +0.00 / +0.00 |" in out
