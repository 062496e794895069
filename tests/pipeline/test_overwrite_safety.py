"""``--out`` and ``--overwrite`` never delete or write anything but a previous conmax3d output."""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path

import pytest

from conmax3d.cli import main
from tests.pipeline.test_cli_bad_inputs import run, write_images
from tests.sources.test_sources_video import write_video


def select_fast(capsys, inp: Path, k: int, out: Path, *extra: str) -> tuple[int, str]:
    """``conmax3d select`` with the cheapest method (uniform) unless ``extra`` names one."""
    method = [] if "--method" in extra else ["--method", "uniform"]
    return run(
        capsys, "select", str(inp), "-k", str(k), "--out", str(out), *method, *extra, "--no-report"
    )


def test_overwrite_onto_folder_containing_the_input_is_refused(tree_digest, tmp_path, capsys):
    proj = tmp_path / "proj"
    write_images(proj / "images", 4)
    (proj / "notes.txt").write_text("precious")
    before = tree_digest(proj)
    rc, err = select_fast(capsys, proj / "images", 2, proj, "--overwrite")
    assert rc == 1 and "contains the input" in err and len(err.strip().splitlines()) == 1
    assert tree_digest(proj) == before


def test_overwrite_onto_folder_containing_the_video_is_refused(tree_digest, tmp_path, capsys):
    work = tmp_path / "work"
    work.mkdir()
    clip = write_video(work / "clip.mp4", n=12)
    (work / "work").mkdir()
    before = tree_digest(work)
    rc, err = select_fast(capsys, clip, 2, work, "--overwrite")
    assert rc == 1 and "contains the input" in err
    assert tree_digest(work) == before and clip.is_file()


def test_overwrite_never_deletes_a_folder_that_is_not_an_output(tree_digest, tmp_path, capsys):
    write_images(tmp_path / "in", 3)
    out = tmp_path / "o"
    out.mkdir()
    (out / "keep.txt").write_text("precious")
    rc, err = select_fast(capsys, tmp_path / "in", 2, out, "--overwrite")
    assert rc == 1 and "not a previous conmax3d output" in err
    assert (out / "keep.txt").read_text() == "precious"
    # A previous output is replaced; one the user added a file to is not.
    out2 = tmp_path / "o2"
    assert select_fast(capsys, tmp_path / "in", 2, out2)[0] == 0
    assert select_fast(capsys, tmp_path / "in", 3, out2, "--overwrite")[0] == 0
    assert json.loads((out2 / "selection.json").read_text())["k"] == 3
    (out2 / "mine.txt").write_text("mine")
    rc, err = select_fast(capsys, tmp_path / "in", 2, out2, "--overwrite")
    assert rc == 1 and "mine.txt" in err and (out2 / "mine.txt").is_file()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_video_input_output_beside_it_is_allowed(tmp_path, capsys, monkeypatch):
    # The README example, run from the video's folder: only the video file is the input.
    d = tmp_path / "dir"
    d.mkdir()
    write_video(d / "Beer.mp4", n=12)
    monkeypatch.chdir(d)
    rc, err = select_fast(capsys, Path("Beer.mp4"), 2, Path("runs/beer"))
    assert rc == 0, err
    assert (d / "runs" / "beer" / "selection.json").is_file()


def test_output_checks_happen_before_any_work(tmp_path, capsys, monkeypatch):
    import conmax3d.pipeline as pipeline

    def boom(*a, **k):
        raise AssertionError("select() ran although the destination is refused")

    monkeypatch.setattr(pipeline, "select", boom)
    write_images(tmp_path / "in", 3)
    rc, err = select_fast(capsys, tmp_path / "in", 2, tmp_path)
    assert rc == 1 and "contains the input" in err


def test_current_folder_is_refused_as_output(tmp_path, capsys, monkeypatch):
    write_images(tmp_path / "in", 3)
    work = tmp_path / "w"
    work.mkdir()
    monkeypatch.chdir(work)
    rc, err = select_fast(capsys, tmp_path / "in", 2, Path("."), "--overwrite")
    assert rc == 1 and "current folder" in err and "Errno" not in err


def test_unwritable_destination_is_one_clean_line(tmp_path, capsys):
    write_images(tmp_path / "in", 3)
    rc, err = select_fast(capsys, tmp_path / "in", 2, Path("/proc/conmax3d-x"))
    assert rc == 1 and err.startswith("conmax3d: error: ") and "Error:" not in err


def test_output_folder_follows_the_umask(tmp_path, capsys):
    write_images(tmp_path / "in", 3)
    old = os.umask(0o022)
    try:
        assert select_fast(capsys, tmp_path / "in", 2, tmp_path / "o")[0] == 0
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "o").stat().st_mode) == 0o755


def test_interrupt_during_report_leaves_nothing_and_rerun_works(tmp_path, capsys, monkeypatch):
    import conmax3d.explain as explain

    write_images(tmp_path / "in", 3)
    real = explain.write_report

    def interrupted(run_dir, **kw):
        (Path(run_dir) / "report").mkdir(exist_ok=True)
        raise KeyboardInterrupt

    monkeypatch.setattr(explain, "write_report", interrupted)
    out = tmp_path / "o"
    args = ["--quiet", "select", str(tmp_path / "in"), "-k", "2", "--out", str(out)]
    assert main([*args, "--embedder", "color"]) == 130
    assert not out.exists() and not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    monkeypatch.setattr(explain, "write_report", real)
    capsys.readouterr()
    assert main([*args, "--embedder", "color"]) == 0
    assert (out / "report.html").is_file() and (out / "selection.json").is_file()


@pytest.mark.parametrize("inside", [True, False])
def test_output_inside_or_equal_to_input_is_refused(tree_digest, tmp_path, capsys, inside):
    write_images(tmp_path / "in", 3)
    before = tree_digest(tmp_path / "in")
    out = tmp_path / "in" / "o" if inside else tmp_path / "in"
    rc, err = select_fast(capsys, tmp_path / "in", 2, out, "--overwrite")
    assert rc == 1 and "inside the input" in err
    assert tree_digest(tmp_path / "in") == before


def test_failing_report_still_saves_the_selection(tmp_path, capsys, monkeypatch):
    import conmax3d.explain as explain

    def broken(run_dir, **kw):
        (Path(run_dir) / "report").mkdir()
        (Path(run_dir) / "report.html").write_text("<half")
        raise RuntimeError("figure failed")

    monkeypatch.setattr(explain, "write_report", broken)
    write_images(tmp_path / "in", 3)
    out = tmp_path / "o"
    args = ["select", str(tmp_path / "in"), "-k", "2", "--out", str(out), "--method", "uniform"]
    rc = main(["--quiet", *args])
    err = capsys.readouterr().err
    assert rc == 0 and "report not written (RuntimeError: figure failed)" in err
    assert (out / "selection.json").is_file()
    assert not (out / "report.html").exists() and not (out / "report").exists()
