"""Registries: registration, lookup with a clear error, construction with checked parameters."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from conmax3d.errors import UsageError
from conmax3d.registry import EMBEDDERS, SEGMENTERS, SELECTORS, SOURCES, Registry


def test_register_get_create_and_errors():
    reg: Registry[object] = Registry("widget", "conmax3d.errors")

    @reg.register("a")
    @dataclass
    class A:
        size: int = 1

    assert reg.names() == ["a"] and "a" in reg and list(reg) == ["a"]
    assert reg.create("a", size=3).size == 3
    with pytest.raises(UsageError, match="unknown widget 'b': expected one of a"):
        reg.get("b")
    with pytest.raises(UsageError, match="bad parameters for widget 'a'"):
        reg.create("a", colour=2)
    reg.register("a")(A)  # the same factory again is fine
    with pytest.raises(ValueError, match="already registered"):
        reg.register("a")(dataclass(type("B", (), {})))


def test_every_core_role_loads_its_built_ins():
    assert {"images", "video", "llff", "colmap", "nerfstudio"} <= set(SOURCES.names())
    assert {"felzenszwalb", "slic", "sam"} <= set(SEGMENTERS.names())
    assert {"efficientnet", "color"} <= set(EMBEDDERS.names())
    assert {"conmax3d", "uniform", "random", "fvs", "pcm"} <= set(SELECTORS.names())
