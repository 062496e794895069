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


def test_conmax3d_options_reach_the_selector_or_are_refused(tmp_path, capsys):
    import json

    out = tmp_path / "a"
    args = ["select", "--demo", "-k", "4", "--no-report", "--out", str(out)]
    levers = ["--strata", "order", "--sharpness", "0.5", "--outliers", "singleton"]
    assert main([*args, *levers, "--first", "ends"]) == 0
    params = json.loads((out / "selection.json").read_text())["params"]
    assert params["strata"] == "order" and params["sharpness"] == 0.5
    assert params["first"] == "ends"
    assert params["outliers"] == "singleton"
    capsys.readouterr()
    bad = ["select", "--demo", "-k", "4", "--out", str(tmp_path / "b"), "--method", "uniform"]
    assert main([*bad, "--bitmap-scale", "8"]) == 2
    err = capsys.readouterr().err
    assert "bad parameters for selector 'uniform'" in err and "bitmap_scale" in err
    assert not (tmp_path / "b").exists()


def test_export_and_sfm_options(shared_data, tmp_path, capsys):
    fern = shared_data / "nerf_llff_data" / "fern"
    args = ["select", str(fern), "-k", "3", "--method", "random", "--quiet", "--no-cache"]
    assert main([*args, "--out", str(tmp_path / "a"), "--export", "colmap"]) == 1
    assert "add --sfm" in capsys.readouterr().err and not (tmp_path / "a").exists()
    assert main([*args, "--out", str(tmp_path / "b"), "--export", "llff"]) == 0
    assert (tmp_path / "b" / "poses_bounds.npy").is_file()
    assert main([*args, "--out", str(tmp_path / "c"), "--export", "gsplat"]) == 2
