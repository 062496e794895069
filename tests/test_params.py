"""Selector parameters come from the dataclass fields: listing, parsing, the CLI, select()."""

from __future__ import annotations

import pytest

import conmax3d
from conmax3d.cli import build_parser, main
from conmax3d.errors import UsageError
from conmax3d.params import parameters, parse_assignments, parse_value
from conmax3d.registry import SELECTORS
from conmax3d.selectors.conmax3d import ConMax3D
from conmax3d.selectors.conmax3d_concepts import ConMax3DConcepts, ConMax3DPaper


def test_parameters_are_the_dataclass_fields_with_their_defaults():
    params = {p.name: p for p in parameters(ConMax3DPaper)}
    assert "name" not in params
    assert params["min_samples"].default is None  # the paper's, not ConMax3D's 3
    assert params["reduce"].default == "none"
    assert params["embedder_params"].default == {"mode": "crop"}
    assert parameters(ConMax3DConcepts)[0].name == "segmenter"
    assert params["dims"].help == "Dimensions kept by the reduction."
    assert params["dims"].flag == "--dims" and params["dims"].scalar
    assert not params["segmenter_params"].scalar


def test_list_params_prints_every_field_and_its_default(capsys):
    assert main(["list", "--params", "conmax3d-paper"]) == 0
    out = capsys.readouterr().out
    for f in parameters(SELECTORS.get("conmax3d-paper")):
        line = next(x for x in out.splitlines() if x.split()[:1] == [f.name])
        assert repr(f.default) in line
    assert main(["list", "--params", "random"]) == 0
    assert "no parameters" in capsys.readouterr().out
    assert main(["list", "--params", "nope"]) == 2


def test_values_parse_as_toml():
    assert parse_value("3") == 3 and parse_value("0.5") == 0.5 and parse_value("true") is True
    assert parse_value("order") == "order" and parse_value('"3"') == "3"
    from conmax3d.params import _parse_scalar  # the Python 3.10 path, without tomllib

    for text in ("3", "0.5", "true", "order", '"3"'):
        assert _parse_scalar(text) == parse_value(text)
    assert parse_assignments(["dims=8", "min-samples = 2", "first=ends"]) == {
        "dims": 8,
        "min_samples": 2,
        "first": "ends",
    }
    with pytest.raises(UsageError, match="expected NAME=VALUE"):
        parse_assignments(["dims"])


def test_cli_options_are_derived_from_every_selectors_fields():
    flags = {
        s
        for a in build_parser()._subparsers._group_actions[0].choices["select"]._actions
        for s in a.option_strings
    }
    for name in SELECTORS.names():
        for p in parameters(SELECTORS.get(name)):
            if p.scalar:
                assert p.flag in flags, p.flag


def test_select_takes_a_selector_instance(synthetic_scene, tmp_path):
    by_name = conmax3d.select(
        synthetic_scene, 3, params={"embedder": "color", "dims": 4}, cache_dir=tmp_path
    )
    typed = conmax3d.select(
        synthetic_scene, 3, method=ConMax3D(embedder="color", dims=4), cache_dir=tmp_path
    )
    assert typed.indices == by_name.indices
    assert typed.result.params == by_name.result.params
    with pytest.raises(UsageError, match="selector instance"):
        conmax3d.select(synthetic_scene, 3, method=ConMax3DConcepts(), params={"dims": 4})


def test_set_reaches_the_selector(tmp_path, capsys):
    import json

    out = tmp_path / "a"
    args = ["select", "--demo", "-k", "3", "--no-report", "--embedder", "color", "--out"]
    assert main([*args, str(out), "--set", "dims=4", "--set", "strata=order"]) == 0
    params = json.loads((out / "selection.json").read_text())["params"]
    assert params["dims"] == 4 and params["strata"] == "order"
    assert main([*args, str(tmp_path / "b"), "--method", "uniform", "--set", "dims=4"]) == 2
    assert "bad parameters for selector 'uniform'" in capsys.readouterr().err
