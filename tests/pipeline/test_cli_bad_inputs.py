"""Bad input gives a clear one-line error, the right exit code, and loses nothing."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from conmax3d.cli import main


def run(capsys, *args: str) -> tuple[int, str]:
    rc = main(["--quiet", *args])
    err = capsys.readouterr().err
    return rc, err


def write_images(folder: Path, n: int, size=(96, 64)) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    for i in range(n):
        arr = (rng.random((size[1], size[0], 3)) * 255).astype(np.uint8)
        arr[: size[1] // 2, : size[0] // 3] = (40 * i) % 255
        Image.fromarray(arr).save(folder / f"IMG_{i}.png")


FAST = ["--embedder", "color"]


def select_fast(capsys, inp: Path, k: int, out: Path, *extra: str) -> tuple[int, str]:
    """``conmax3d select INP -k K --out OUT --no-report`` with the cheap embedder."""
    return run(
        capsys, "select", str(inp), "-k", str(k), "--out", str(out), *extra, "--no-report", *FAST
    )


def test_not_a_folder_or_video(tmp_path, capsys):
    f = tmp_path / "notes.txt"
    f.write_text("hello")
    rc, err = run(capsys, "select", str(f), "-k", "2", "--out", str(tmp_path / "o"))
    assert rc == 1 and "error:" in err and len(err.strip().splitlines()) == 1
    assert f.read_text() == "hello"
    rc, err = run(
        capsys, "select", str(tmp_path / "missing"), "-k", "2", "--out", str(tmp_path / "o")
    )
    assert rc == 1 and "missing" in err


@pytest.mark.parametrize("k", ["0", "-3"])
def test_bad_k(tmp_path, capsys, k):
    write_images(tmp_path / "in", 3)
    rc, err = run(capsys, "select", str(tmp_path / "in"), "-k", k, "--out", str(tmp_path / "o"))
    assert rc == 2 and "invalid k" in err
    assert not (tmp_path / "o").exists()


def test_k_larger_than_n_selects_all(tree_digest, tmp_path, capsys):
    write_images(tmp_path / "in", 3)
    before = tree_digest(tmp_path / "in")
    rc, err = select_fast(capsys, tmp_path / "in", 7, tmp_path / "o")
    assert rc == 0 and "exceeds" in err
    doc = json.loads((tmp_path / "o" / "selection.json").read_text())
    assert doc["k"] == 3 and doc["k_requested"] == 7
    assert any("exceeds" in w for w in doc["warnings"])
    assert tree_digest(tmp_path / "in") == before


def test_existing_output_is_refused_unless_overwrite(tmp_path, capsys):
    write_images(tmp_path / "in", 3)
    out = tmp_path / "o"
    out.mkdir()
    (out / "keep.txt").write_text("precious")
    rc, err = run(capsys, "select", str(tmp_path / "in"), "-k", "2", "--out", str(out), *FAST)
    assert rc == 1 and "--overwrite" in err
    assert (out / "keep.txt").read_text() == "precious"
    # --overwrite replaces only a previous conmax3d output (tests/pipeline/test_overwrite_safety).
    (out / "keep.txt").unlink()
    assert select_fast(capsys, tmp_path / "in", 2, out)[0] == 0
    rc, _ = select_fast(capsys, tmp_path / "in", 2, out, "--overwrite")
    assert rc == 0 and (out / "selection.json").exists()


def test_unwritable_output(tmp_path, capsys):
    write_images(tmp_path / "in", 3)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    rc, err = run(
        capsys, "select", str(tmp_path / "in"), "-k", "2", "--out", str(blocker / "sub"), *FAST
    )
    assert rc == 1 and "error:" in err and "Traceback" not in err


def test_output_inside_input_is_refused(tree_digest, tmp_path, capsys):
    write_images(tmp_path / "in", 3)
    before = tree_digest(tmp_path / "in")
    rc, err = select_fast(capsys, tmp_path / "in", 2, tmp_path / "in" / "out")
    assert rc == 1 and "inside the input" in err
    assert tree_digest(tmp_path / "in") == before


def test_unreadable_images_are_skipped_or_fatal(tree_digest, tmp_path, capsys):
    write_images(tmp_path / "in", 4)
    (tmp_path / "in" / "IMG_9.png").write_bytes(b"\x89PNG\r\n\x1a\n truncated")
    before = tree_digest(tmp_path / "in")
    rc, err = select_fast(capsys, tmp_path / "in", 2, tmp_path / "o")
    assert rc == 0 and "IMG_9.png" in err
    doc = json.loads((tmp_path / "o" / "selection.json").read_text())
    assert "IMG_9.png" in doc["input"]["skipped"]
    rc, err = select_fast(capsys, tmp_path / "in", 5, tmp_path / "o2")
    assert rc == 1 and "fewer than k=5" in err
    assert tree_digest(tmp_path / "in") == before


def test_mixed_inputs_grayscale_rgba_16bit(tmp_path, capsys):
    d = tmp_path / "in"
    write_images(d, 2)
    rng = np.random.default_rng(1)
    Image.fromarray((rng.random((64, 96)) * 255).astype(np.uint8), "L").save(d / "IMG_3.png")
    Image.fromarray((rng.random((64, 96, 4)) * 255).astype(np.uint8), "RGBA").save(d / "IMG_4.png")
    Image.fromarray((rng.random((64, 96)) * 65535).astype(np.uint16)).save(d / "IMG_5.png")
    Image.fromarray((rng.random((128, 192, 3)) * 255).astype(np.uint8)).save(d / "IMG_6.jpg")
    rc, err = select_fast(capsys, d, 3, tmp_path / "o")
    assert rc == 0, err
    doc = json.loads((tmp_path / "o" / "selection.json").read_text())
    assert doc["input"]["n_frames"] == 6
    names = [f["name"] for f in doc["input"]["frames"]]
    assert names == ["IMG_0.png", "IMG_1.png", "IMG_3.png", "IMG_4.png", "IMG_5.png", "IMG_6.jpg"]


def test_demo_and_usage(tmp_path, capsys):
    rc, err = run(capsys, "select", "-k", "2", "--out", str(tmp_path / "o"))
    assert rc == 2 and "--demo" in err
    rc, err = run(
        capsys, "select", "x", "-k", "2", "--out", str(tmp_path / "o"), "--method", "nope"
    )
    assert rc == 2 and "unknown selector" in err


def test_link_symlinks_the_originals(tmp_path, capsys):
    write_images(tmp_path / "in", 3)
    rc, err = select_fast(capsys, tmp_path / "in", 2, tmp_path / "o", "--link")
    assert rc == 0, err
    links = sorted((tmp_path / "o" / "images").iterdir())
    assert len(links) == 2 and all(p.is_symlink() for p in links)
    assert all(p.resolve().parent == (tmp_path / "in").resolve() for p in links)
