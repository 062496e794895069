"""The CLI's executor flags: same selection whatever the workers; misuse is one line."""

from __future__ import annotations

import json

from conmax3d.cli import main

FAST = ["--embedder", "color", "--no-report", "-k", "4"]


def _picks(out) -> list[str]:
    return [p["name"] for p in json.loads((out / "selection.json").read_text())["picks"]]


def test_workers_do_not_change_the_selection(synthetic_scene, tmp_path, capsys):
    for w in ("1", "2"):
        rc = main(
            [
                "-q",
                "select",
                str(synthetic_scene),
                "-o",
                str(tmp_path / w),
                *FAST,
                "--no-cache",
                "--workers",
                w,
            ]
        )
        assert rc == 0
    assert _picks(tmp_path / "1") == _picks(tmp_path / "2")


def test_ray_address_without_the_ray_executor_is_a_usage_error(synthetic_scene, tmp_path, capsys):
    rc = main(
        [
            "-q",
            "select",
            str(synthetic_scene),
            "-o",
            str(tmp_path / "o"),
            *FAST,
            "--ray-address",
            "auto",
        ]
    )
    err = capsys.readouterr().err
    assert rc == 2 and "--executor ray" in err and len(err.strip().splitlines()) == 1


def test_negative_workers_is_a_usage_error(synthetic_scene, tmp_path, capsys):
    rc = main(
        ["-q", "select", str(synthetic_scene), "-o", str(tmp_path / "o"), *FAST, "--workers", "-1"]
    )
    err = capsys.readouterr().err
    assert rc == 2 and "workers" in err and len(err.strip().splitlines()) == 1
