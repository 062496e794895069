"""Registries: registration, lookup with a clear error, construction with checked parameters."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from conmax3d.errors import UsageError
from conmax3d.registry import EMBEDDERS, SEGMENTERS, SELECTORS, SOURCES, Registry


def widgets(name: str) -> tuple[Registry[object], type]:
    """A registry of the role "widget" holding one dataclass factory, under ``name``."""
    reg: Registry[object] = Registry("widget", "conmax3d.errors")

    @reg.register(name)
    @dataclass
    class Widget:
        """The widget. More text."""

        size: int = 1

    return reg, Widget


def test_register_get_create_and_errors():
    reg, A = widgets("a")
    assert reg.names() == ["a"] and "a" in reg and list(reg) == ["a"]
    assert reg.create("a", size=3).size == 3
    with pytest.raises(UsageError, match="unknown widget 'b': expected one of a"):
        reg.get("b")
    with pytest.raises(UsageError, match="bad parameters for widget 'a'"):
        reg.create("a", colour=2)
    reg.register("a")(A)  # the same factory again is fine
    with pytest.raises(ValueError, match="already registered"):
        reg.register("a")(dataclass(type("B", (), {})))


def test_an_alias_is_another_name_of_one_factory():
    reg, New = widgets("new")
    reg.alias("old", "new")
    assert reg.get("old") is New and reg.create("old", size=2) == New(size=2)
    assert reg.names() == ["new"] and reg.aliases() == {"old": "new"} and "old" in reg
    assert reg.resolve("old") == "new" and reg.resolve("new") == "new"
    assert reg.describe("old") == "alias of new" and reg.describe("new") == "The widget"
    reg.alias("old", "new")  # the same alias again is fine
    with pytest.raises(ValueError, match="'gone' is not registered"):
        reg.alias("older", "gone")
    with pytest.raises(ValueError, match="already registered"):
        reg.alias("new", "new")
    with pytest.raises(ValueError, match="already registered"):
        reg.register("old")(New)
    with pytest.raises(UsageError, match="unknown widget 'b': expected one of new"):
        reg.get("b")


def test_every_core_role_loads_its_built_ins():
    assert {"images", "video", "llff", "colmap", "nerfstudio"} <= set(SOURCES.names())
    assert {"felzenszwalb", "slic", "sam"} <= set(SEGMENTERS.names())
    assert {"efficientnet", "color"} <= set(EMBEDDERS.names())
    assert {"conmax3d", "conmax3d-concepts", "uniform", "random", "fvs", "pcm"} <= set(
        SELECTORS.names()
    )
    assert SELECTORS.aliases()["conmax3d-view"] == "conmax3d"
