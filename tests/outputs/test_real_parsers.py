"""The exported folders load with the real parsers: ``conmax3d check`` runs pycolmap, the
original 3DGS loader's conventions and the LLFF convention in this Python, and nerfstudio
1.1.5's nerfstudio-data and colmap dataparsers (train and val splits) and its
colmap_to_json (against a COLMAP input's transforms.json) in the Python named by
``CONMAX3D_NS_PYTHON`` (scripts/make_ns_venv.sh builds it; skipped when unset)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

import conmax3d

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def exported(shared_data, tmp_path_factory) -> list[Path]:
    tmp = tmp_path_factory.mktemp("exports")
    scenes = [
        ("fern6", shared_data / "nerf_llff_data" / "fern", 6),
        ("fox8", shared_data / "instant_ngp" / "fox", 8),
        ("beer10", shared_data / "handheld_yhuoyuh" / "beer", 10),
    ]
    outs = []
    for name, scene, k in scenes:
        sel = conmax3d.select(scene, k, method="random", seed=1, cache_dir=tmp / "c")
        outs.append(sel.save(tmp / name))
    return outs


def _check(folders: list[Path], ns_python: str | None) -> str:
    env = {k: v for k, v in os.environ.items() if k != "CONMAX3D_NS_PYTHON"}
    env["PYTHONPATH"] = str(REPO)
    if ns_python:
        env["CONMAX3D_NS_PYTHON"] = ns_python
    proc = subprocess.run(
        [sys.executable, "-m", "conmax3d", "check", *map(str, folders)],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc.stdout


def test_pycolmap_3dgs_and_llff_convention(exported):
    text = _check(exported, None)
    lines = text.splitlines()
    assert "OK   " in text and "FAIL" not in text
    assert any(line.startswith("OK") and "pycolmap" in line for line in lines)
    assert any(line.startswith("OK") and " llff:" in line for line in lines)
    # the COLMAP input's LLFF export agrees with the poses_bounds.npy LLFF made of its model
    beer = next(line for line in lines if "beer10 llff:" in line)
    assert beer.startswith("OK") and "vs the input's poses_bounds.npy" in beer, beer
    # its sparse/0 as 3DGS reads it: images by name, sizes; SfM's distorted camera a note
    gs = next(line for line in lines if "beer10 3dgs:" in line)
    assert gs.startswith("NOTE") and "3DGS needs undistorted PINHOLE/SIMPLE_PINHOLE" in gs, gs
    assert "10 images found by name in images/, each the size of its camera" in gs
    # which checkers ran, which were skipped and why
    assert any(line.startswith("checkers run in ") and "3dgs" in line for line in lines)
    if not any(" nerfstudio-data: " in line and line.startswith("OK") for line in lines):
        skipped = next(line for line in lines if line.startswith("checkers skipped: "))
        assert "nerfstudio-data, nerfstudio colmap" in skipped and "not installed in" in skipped
        assert "CONMAX3D_NS_PYTHON" in text


def test_real_nerfstudio_parsers(exported):
    python = os.environ.get("CONMAX3D_NS_PYTHON")
    if not python or not Path(python).is_file():
        pytest.skip("CONMAX3D_NS_PYTHON (a Python with nerfstudio 1.1.5) is not set")
    text = _check(exported, python)
    ok = [line for line in text.splitlines() if line.startswith("OK")]
    assert any("nerfstudio-data: train 8 images" in line for line in ok), text
    assert any("nerfstudio colmap: train" in line for line in ok), text
    # the COLMAP input's transforms.json: nerfstudio-data loads it, and it is what
    # nerfstudio's own colmap_to_json writes from the exported sparse/0
    assert any("beer10 nerfstudio-data: train 10 images" in line for line in ok), text
    assert any("beer10 nerfstudio colmap_to_json: 10 train frames" in line for line in ok), text
    assert any(line.startswith("OK") and "pycolmap" in line for line in ok), text  # here
    assert "FAIL" not in text
