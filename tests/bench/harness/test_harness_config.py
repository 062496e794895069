"""Exact small cases for the benchmark's plan (conmax3d/bench/harness/config.py)."""

from __future__ import annotations

from pathlib import Path

import pytest

from conmax3d.bench.harness.config import (
    holdout_split,
    resolve_scene,
    scene_name,
    selector_name,
    variant_scene,
)
from conmax3d.errors import UsageError


def test_holdout_split_follows_sorted_names_and_offset():
    names = ["c.png", "a.png", "e.png", "b.png", "d.png", "f.png"]
    # sorted: a(1) b(3) c(0) d(4) e(2) f(5); every 3rd from position 0: a, d
    pool, test = holdout_split(names, 3)
    assert test == [1, 4] and pool == [0, 2, 3, 5]
    pool, test = holdout_split(names, 3, offset=1)  # b, e
    assert test == [2, 3] and sorted(pool + test) == list(range(6))


def test_names_of_entries():
    assert selector_name("conmax3d@strata") == "conmax3d" and selector_name("fvs") == "fvs"
    assert scene_name("nerf_llff_data/fern/") == "fern"
    assert scene_name("synthetic:toy") == "toy"
    assert variant_scene("beer", "clean") == "beer" and variant_scene("beer", "blur") == "beer@blur"


def test_resolve_scene(tmp_path):
    assert resolve_scene("llff/fern", str(tmp_path)) == tmp_path / "llff" / "fern"
    assert resolve_scene(str(tmp_path / "x"), None) == tmp_path / "x"
    with pytest.raises(UsageError, match="results folder"):
        resolve_scene("synthetic:toy", None)
    toy = resolve_scene("synthetic:toy", None, tmp_path)
    assert toy == tmp_path / "_scenes" / "toy" and (toy / "transforms.json").is_file()
    assert resolve_scene("synthetic:toy", None, tmp_path) == toy  # written once, reused
    assert isinstance(toy, Path)
