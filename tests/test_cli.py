"""The CLI's small commands and its error contract."""

from conmax3d.cli import main


def test_list_shows_every_registry(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    for name in ("conmax3d", "fvs", "pcm", "felzenszwalb", "efficientnet", "splat-cpu"):
        assert name in out


def test_report_needs_a_selection_folder(tmp_path, capsys):
    assert main(["report", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert "no selection.json" in err and len(err.strip().splitlines()) == 1


def test_bench_summarize_needs_a_folder(capsys):
    assert main(["bench", "summarize"]) == 2
    assert "usage" in capsys.readouterr().err


def test_version(capsys):
    assert main(["--version"]) == 0
    assert "conmax3d" in capsys.readouterr().out
