"""``conmax3d bench table``: the table's differences and the per-method figures, exact."""

from __future__ import annotations

import json

import pytest

from conmax3d.bench.harness import table as table_module
from conmax3d.cli import main


@pytest.fixture(scope="module")
def tables():
    return table_module


def run(psnr: float, seed: int = 0, model: str = "a") -> dict:
    return {"psnr": psnr, "ssim": 0.8, "lpips_alex": 0.2, "model": model, "trainer_seed": seed}


def test_delta_uses_the_same_build_and_trainer_seeds(tables):
    base = [run(20.0, 0), run(21.0, 1), run(30.0, 0, model="b")]
    assert tables.delta([run(22.0, 1)], base) == (1.0, "")
    assert tables.delta([run(22.0, 2)], base) == (1.5, "")  # no shared seed: the build's
    value, mark = tables.delta([run(22.0, 0, model="c")], base)
    assert mark == "*" and value == pytest.approx(22.0 - 71.0 / 3)


def test_per_method_figures(tables):
    cells = {
        ("s", 20, "uniform"): [run(20.0)],
        ("s", 20, "conmax3d"): [run(21.0)],
        ("s", 20, "motion"): [run(20.5)],
        ("s", 20, "sharpness"): [run(19.0)],
        ("s", 20, "fvs"): [run(22.0)],
        ("s@blur", 20, "uniform"): [run(18.0)],
        ("s@blur", 20, "conmax3d"): [run(21.0)],
    }
    lines = tables.per_method(cells, {}).splitlines()
    row = next(line for line in lines if line.startswith("| conmax3d |"))
    # vs uniform: +1 (clean) and +3 (blur); vs the best practice baseline (motion): +0.5;
    # vs fvs: -1; the lowest clean cell: s k=20
    assert (
        row == "| conmax3d | +2.00 (2) | +1.00 to +3.00 | +0.50 (1) | -1.00 (1) | +1.00 (s k=20) |"
    )
    motion = next(line for line in lines if line.startswith("| motion |"))
    assert "| +1.50 (1) |" in motion  # against sharpness only, not itself


def test_ceiling_splits_a_methods_gain_exactly(tables):
    cells = {
        ("s", 20, "uniform"): [run(20.0)],
        ("s@pause", 20, "uniform"): [run(19.0)],
        ("s@blur", 20, "uniform"): [run(20.0)],
        ("s@exposure", 20, "uniform"): [run(17.0)],
        ("s", 20, "m"): [run(20.5)],
        ("s@pause", 20, "m"): [run(20.5)],
        ("s@blur", 20, "m"): [run(20.0)],
        ("s@exposure", 20, "m"): [run(20.5)],
        ("s", 20, "partial"): [run(21.0)],  # no variant cells: left out of the split
    }
    out = tables.ceiling(cells, {})
    row = next(line for line in out.splitlines() if line.startswith("| s |"))
    # uniform loses 1 / 0 / 3 (mean of four with clean: 1.0); m is +0.5 clean, and its
    # variants are 0 / -0.5 / 0 from its clean cell: +0.5 / +1.5 / +0 / +3.5 -> 1.375
    assert "| +1.00 / +0.00 / +3.00 | +1.00 |" in row
    assert "m: +1.38 = +1.00 +0.50 -0.12" in row and "partial" not in row
    assert out.endswith("mean over 1 (scene, k): +1.00 dB")


def _record(folder, method: str, psnr: float, trainer_seed: int = 0) -> None:
    run_dir = folder / "s" / method / "k20" / f"s0t{trainer_seed}_splat-cpu"
    run_dir.mkdir(parents=True)
    info = {"scene": "s", "method": method, "k": 20, "seed": 0, "trainer_seed": trainer_seed}
    mean = {"psnr": psnr, "ssim": 0.8, "lpips_alex": 0.2}
    (run_dir / "metrics.json").write_text(json.dumps({"run": info, "mean": mean}))
    (run_dir / "timings.json").write_text(json.dumps({"backend_train": 10.0}))
    (run_dir / "config.json").write_text(json.dumps({"selector": {"name": method}}))


def test_a_copied_run_counts_once(tables, tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    _record(a, "uniform", 20.0)
    _record(b, "uniform", 20.0)  # the same record, copied to be reused by a resumed run
    _record(a, "m", 21.0)
    _record(b, "m", 22.0)  # the same identity, another result (another build): both count
    _record(b, "m", 23.0, trainer_seed=1)
    cells = tables.load([a, b])
    assert [r["psnr"] for r in cells[("s", 20, "uniform")]] == [20.0]
    assert sorted(r["psnr"] for r in cells[("s", 20, "m")]) == [21.0, 22.0, 23.0]


def test_matrix_rows_columns_and_best(tables):
    cells = {
        ("s", 20, "uniform"): [run(20.0), run(21.0, seed=1)],
        ("s", 20, "m"): [run(22.0)],  # against uniform's seed-0 run: +2
        ("s", 20, "n"): [run(19.0)],
        ("s@blur", 20, "uniform"): [run(18.0)],
    }
    out = tables.matrix(cells, {"s": "scene"}, ["uniform", "m", "n"]).splitlines()
    assert out[0] == "| scene | k | uniform | m | n |"
    assert out[2] == "| scene | 20 | 20.50 | **+2.00** | -1.00 |"
    assert out[3] == "| scene@blur | 20 | 18.00 | – | – |"  # alone in its row: not bold


def test_matrix_ranks_each_method_against_uniform_on_its_own_build(tables):
    # m ran on build b, whose uniform is 5 dB higher: its raw PSNR is the row's highest, but
    # it is 1 dB below uniform there, while n is 1 dB above uniform on build a.
    cells = {
        ("s", 20, "uniform"): [run(20.0), run(25.0, model="b")],
        ("s", 20, "m"): [run(24.0, model="b")],
        ("s", 20, "n"): [run(21.0)],
    }
    out = tables.matrix(cells, {}, ["uniform", "m", "n"]).splitlines()
    assert out[2] == "| s | 20 | 22.50 | -1.00 | **+1.00** |"


def test_the_command_prints_the_table_and_the_views_asked_for(tmp_path, capsys):
    _record(tmp_path / "a", "uniform", 20.0)
    _record(tmp_path / "a", "m", 21.5)
    assert main(["bench", "table", str(tmp_path / "a"), "--rename", "s=scene", "--per-method"]) == 0
    table, per_method = capsys.readouterr().out.rstrip("\n").split("\n\n")
    assert table.splitlines()[3].startswith("| scene | 20 | m | 1 | 21.50 |")
    assert "| +1.50 |" in table.splitlines()[3]
    assert per_method.splitlines()[2].startswith("| m | +1.50 (1) |")
    assert main(["bench", "table", str(tmp_path / "a"), "--matrix", "--methods", "m"]) == 0
    assert capsys.readouterr().out.splitlines()[0] == "| scene | k | m |"
    assert main(["bench", "table"]) == 2  # a folder is required
