"""scripts/dense_table.py: the table's differences and issue 12's target figures, exact."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="module")
def dense_table(load_script):
    return load_script("dense_table")


def run(psnr: float, seed: int = 0, model: str = "a") -> dict:
    return {"psnr": psnr, "ssim": 0.8, "lpips_alex": 0.2, "model": model, "trainer_seed": seed}


def test_delta_uses_the_same_build_and_trainer_seeds(dense_table):
    base = [run(20.0, 0), run(21.0, 1), run(30.0, 0, model="b")]
    assert dense_table.delta([run(22.0, 1)], base) == (1.0, "")
    assert dense_table.delta([run(22.0, 2)], base) == (1.5, "")  # no shared seed: the build's
    value, mark = dense_table.delta([run(22.0, 0, model="c")], base)
    assert mark == "*" and value == pytest.approx(22.0 - 71.0 / 3)


def test_targets_per_method(dense_table):
    cells = {
        ("s", 20, "uniform"): [run(20.0)],
        ("s", 20, "conmax3d"): [run(21.0)],
        ("s", 20, "motion"): [run(20.5)],
        ("s", 20, "sharpness"): [run(19.0)],
        ("s", 20, "fvs"): [run(22.0)],
        ("s@blur", 20, "uniform"): [run(18.0)],
        ("s@blur", 20, "conmax3d"): [run(21.0)],
    }
    lines = dense_table.targets(cells, {}).splitlines()
    row = next(line for line in lines if line.startswith("| conmax3d |"))
    # vs uniform: +1 (clean) and +3 (blur); vs the best practice baseline (motion): +0.5;
    # vs fvs: -1; the lowest clean cell: s k=20
    assert (
        row == "| conmax3d | +2.00 (2) | +1.00 to +3.00 | +0.50 (1) | -1.00 (1) | +1.00 (s k=20) |"
    )
    motion = next(line for line in lines if line.startswith("| motion |"))
    assert "| +1.50 (1) |" in motion  # against sharpness only, not itself
