"""The CLI's small commands and its error contract."""

from conmax3d.cli import main
from conmax3d.registry import SELECTORS


def test_list_shows_every_registry(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    for name in ("conmax3d", "fvs", "pcm", "felzenszwalb", "efficientnet", "splat-cpu"):
        assert name in out
    # the default selector is the first one listed
    from conmax3d.pipeline.select import DEFAULT_METHOD

    assert out.splitlines()[1].split()[0] == DEFAULT_METHOD == "conmax3d"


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


def test_list_gives_one_plain_line_per_component(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    lines = {ln.split()[0]: ln for ln in out.splitlines() if ln.startswith("  ")}
    for name in ("conmax3d", "conmax3d-concepts", "uniform", "pcm", "felzenszwalb"):
        assert len(lines[name].split()) > 3, lines[name]  # the name and a description
    assert lines["conmax3d-concepts"].split(None, 1)[1] == SELECTORS.describe("conmax3d-concepts")
    assert "Concept coverage alone" in lines["conmax3d-concepts"]
    # A former name is listed as what it stands for, not as a second method.
    assert lines["conmax3d-view"].split() == ["conmax3d-view", "alias", "of", "conmax3d"]
    assert "``" not in out and "see the module docstring" not in out


def test_help_is_plain_and_names_the_defaults(capsys):
    assert main(["--help"]) == 0
    top = capsys.readouterr().out
    assert "``" not in top
    assert main(["select", "--help"]) == 0
    text = capsys.readouterr().out
    assert "``" not in text and ":class:" not in text
    assert "at most 300" in " ".join(text.split())  # the default video sampling
    for flag in ("--seed", "--sam-model", "--check-registration", "--ensure-registrable"):
        after = text.split(flag, 1)[1].split("\n  -", 1)[0]
        assert len(after.split()) > 2, flag  # has help text
    assert main(["report", "--help"]) == 0
    assert "selection.json" in capsys.readouterr().out


def test_k_auto_on_the_demo_records_rule_and_curve(tmp_path, capsys):
    import json

    out = tmp_path / "auto"
    assert main(["-q", "select", "--demo", "-k", "auto", "--k-min", "4", "--out", str(out)]) == 0
    doc = json.loads((out / "selection.json").read_text())
    auto = doc["k_auto"]
    assert auto["curve"] == "view" and auto["k_min"] == 4 and auto["target"] == 0.95
    assert doc["k"] == auto["k"] == doc["k_requested"] >= 4
    assert doc["view_curve"] and auto["values"] == doc["view_curve"][: len(auto["values"])]
    assert "-k auto" in (out / "report.html").read_text()
    assert f"k = {auto['k']}" in capsys.readouterr().out


def test_k_auto_needs_a_curve_and_margin_needs_ensure(tmp_path, capsys):
    args = ["select", "--demo", "--out", str(tmp_path / "o")]
    assert main([*args, "-k", "auto", "--method", "uniform"]) == 2
    assert "coverage curve" in capsys.readouterr().err
    assert main([*args, "--margin", "2"]) == 2
    assert "--ensure-registrable" in capsys.readouterr().err
    assert main([*args, "-k", "many"]) == 2


def test_a_selector_warning_is_logged_once(tmp_path, capsys):
    # 20 of the demo's 24 frames exhaust the concept coverage: the fill rule warns.
    args = ["-q", "select", "--demo", "-k", "20", "--method", "conmax3d-concepts", "--no-report"]
    assert main([*args, "--out", str(tmp_path / "o")]) == 0
    err = capsys.readouterr().err
    assert err.count("concept coverage was exhausted") == 1
    assert "WARNING: concept coverage was exhausted" in err


def test_a_terminal_gets_one_bar_per_stage(capsys):
    from conmax3d.progress_bars import ProgressBars

    bars = ProgressBars(enabled=True)
    bars.lines = None  # what a terminal gets (pytest's stderr is not one)
    for done in range(4):
        bars("segment", done, 3)
        bars("embed", done, 3)
        assert len(bars.bars) <= 2  # one open bar per stage, never a second one
    assert bars.bars == {}  # each closed when its stage ended
    err = capsys.readouterr().err
    assert err.count(" segment:") >= 1 and err.count("   embed:") >= 1


def test_a_closed_pipe_ends_quietly():
    import subprocess
    import sys

    proc = subprocess.run(
        f"{sys.executable} -m conmax3d list --params conmax3d | head -n 1",
        shell=True,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.stdout.strip() and "BrokenPipe" not in proc.stderr and "error" not in proc.stderr
