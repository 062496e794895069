"""``conmax3d check`` on small folders written here: the original 3DGS loader's conventions
on ``sparse/0``, and the nerfstudio checks run in another Python."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from conmax3d.cli import main

pytest.importorskip("pycolmap")


@pytest.fixture(autouse=True)
def _no_nerfstudio_python(monkeypatch):
    """These folders are for the 3DGS and hand-off checks: nerfstudio's own parsers (run when
    ``CONMAX3D_NS_PYTHON`` names their venv, as in CI) reject a model without points, and
    tests/outputs/test_real_parsers.py runs them on real exports."""
    monkeypatch.delenv("CONMAX3D_NS_PYTHON", raising=False)


def _folder(
    tmp_path: Path,
    model: str = "PINHOLE",
    names: tuple[str, ...] = ("a.png", "b.png"),
    files: dict[str, tuple[int, int]] | None = None,
    points: bool = True,
) -> Path:
    """An output folder: a text COLMAP model of a 32x24 camera with ``names`` for images,
    and the files of ``images/`` with their sizes (default: each name, 32x24)."""
    d = tmp_path / "out"
    sparse = d / "sparse" / "0"
    sparse.mkdir(parents=True)
    params = "20 20 16 12" if model == "PINHOLE" else "20 16 12 0"
    (sparse / "cameras.txt").write_text(f"1 {model} 32 24 {params}\n")
    (sparse / "images.txt").write_text(
        "".join(f"{n + 1} 1 0 0 0 {n} 0 0 1 {name}\n\n" for n, name in enumerate(names))
    )
    if points:
        (sparse / "points3D.txt").write_text("")
    (d / "images").mkdir()
    for name, size in (files or {Path(n).name: (32, 24) for n in names}).items():
        Image.fromarray(np.zeros((size[1], size[0], 3), np.uint8)).save(d / "images" / name)
    return d


def _check(capsys, *args: str) -> tuple[int, str]:
    rc = main(["check", *args])
    return rc, capsys.readouterr().out


def _line(text: str, check: str) -> str:
    return next(line for line in text.splitlines() if f" {check}: " in line)


def test_undistorted_cameras_found_by_name_pass(tmp_path, capsys):
    rc, text = _check(capsys, str(_folder(tmp_path)))
    gs = _line(text, "3dgs")
    assert rc == 0 and gs.startswith("OK   ") and "camera model PINHOLE" in gs
    assert "2 images found by name in images/, each the size of its camera" in gs


def test_a_distorted_camera_is_a_note_not_a_failure(tmp_path, capsys):
    rc, text = _check(capsys, str(_folder(tmp_path, model="SIMPLE_RADIAL")))
    gs = _line(text, "3dgs")
    assert rc == 0 and gs.startswith("NOTE ")
    assert "camera model SIMPLE_RADIAL: 3DGS needs undistorted PINHOLE/SIMPLE_PINHOLE" in gs


def test_images_are_found_by_their_base_name(tmp_path, capsys):
    # the loader opens images/<basename>: a model name with a folder still finds its file
    # (the pycolmap check, which wants the names of images/ themselves, fails on it)
    _, text = _check(capsys, str(_folder(tmp_path, names=("sub/a.png",))))
    assert _line(text, "3dgs").startswith("OK")


@pytest.mark.parametrize(
    ("kwargs", "reason"),
    [
        ({"files": {"a.png": (32, 24)}}, "b.png is not in images/"),
        ({"files": {"a.png": (32, 24), "b.png": (64, 48)}}, "b.png is 64x48, its camera 32x24"),
        ({"points": False}, "no points3D.ply, .bin or .txt"),
    ],
)
def test_what_the_loader_cannot_read_fails(tmp_path, capsys, kwargs, reason):
    rc, text = _check(capsys, str(_folder(tmp_path, **kwargs)))
    gs = _line(text, "3dgs")
    assert rc == 1 and gs.startswith("FAIL ") and reason in gs, gs


def test_nerfstudio_checks_run_in_the_python_given(tmp_path, capsys, monkeypatch):
    # This Python as the nerfstudio one: the file runs there as a script and answers for
    # the nerfstudio checks (skipped, as nerfstudio is not installed here).
    if _has("nerfstudio"):
        pytest.skip("nerfstudio is installed here")
    monkeypatch.delenv("CONMAX3D_NS_PYTHON", raising=False)
    d = str(_folder(tmp_path))
    rc, text = _check(capsys, d, "--ns-python", sys.executable)
    ns = _line(text, "nerfstudio colmap")
    assert (
        rc == 0
        and ns == f"SKIP {d} nerfstudio colmap: nerfstudio is not installed in {sys.executable}"
    )
    assert f"checkers run in {sys.executable}: pycolmap, 3dgs" in text
    assert "checkers skipped: nerfstudio colmap: nerfstudio is not installed in" in text
    monkeypatch.setenv("CONMAX3D_NS_PYTHON", str(tmp_path / "missing" / "python"))
    rc, text = _check(capsys, d)
    assert rc == 0 and "(--ns-python or $CONMAX3D_NS_PYTHON) does not exist" in text


def _has(module: str) -> bool:
    import importlib.util

    return importlib.util.find_spec(module) is not None
