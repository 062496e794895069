"""``conmax3d-concepts``: the concept-only ConMax3D (once the default, then named ``conmax3d``).

The picks below were recorded with ``conmax3d.select(scene, k, params=...)``: renaming or
moving the selector must not change what it picks. They are the same on every CPU: numpy's
SIMD sort orders ties one way with AVX-512 and another with AVX2, and HDBSCAN and
Felzenszwalb depend on the order of tied edges, so their calls use a stable sort
(conmax3d.determinism; docs/design.md, "Speed without changing the picks").
"""

from __future__ import annotations

from typing import Any

import pytest

import conmax3d
from conmax3d.registry import SELECTORS
from conmax3d.selectors.conmax3d_concepts import ConMax3DConcepts

FAST = {"embedder": "color"}

#: (lever parameters, k) -> picks of the former default on the 12-frame synthetic scene.
FORMER_PICKS: dict[tuple[tuple[tuple[str, Any], ...], int], list[int]] = {
    ((), 6): [8, 11, 3, 0, 6, 10],
    ((("dims", 4),), 6): [11, 5, 8, 2, 1, 6],
    ((("strata", "order"),), 5): [8, 11, 3, 0, 6],
    ((("first", "ends"),), 5): [0, 11, 6, 3, 8],
    ((("sharpness", 0.5),), 5): [8, 11, 3, 0, 6],
    ((("outliers", "singleton"),), 5): [11, 3, 6, 1, 4],
}


def test_the_name_builds_the_concept_only_class():
    sel = SELECTORS.create("conmax3d-concepts", **FAST)
    assert type(sel) is ConMax3DConcepts and sel.name == "conmax3d-concepts"
    assert SELECTORS.describe("conmax3d-concepts").startswith("Concept coverage alone")


def test_the_same_picks_and_gains_as_the_former_default(synthetic_scene, tmp_path):
    by_name = conmax3d.select(
        synthetic_scene, 6, method="conmax3d-concepts", params=FAST, cache_dir=tmp_path
    )
    typed = conmax3d.select(synthetic_scene, 6, method=ConMax3DConcepts(**FAST), cache_dir=tmp_path)
    assert by_name.indices == typed.indices == [8, 11, 3, 0, 6, 10]
    assert [p.gain for p in by_name.result.picks] == [1208, 612, 492, 371, 296, 188]
    assert by_name.result.method == "conmax3d-concepts"
    assert by_name.result.params == typed.result.params
    # The concept greedy is submodular and budget-free: another k gives a prefix.
    fewer = conmax3d.select(
        synthetic_scene, 4, method="conmax3d-concepts", params=FAST, cache_dir=tmp_path
    )
    assert fewer.indices == by_name.indices[:4]
    gains = [p.gain for p in by_name.result.picks]
    assert gains == sorted(gains, reverse=True)


@pytest.mark.parametrize(("levers", "k"), list(FORMER_PICKS))
def test_every_lever_keeps_its_picks(synthetic_scene, tmp_path, levers, k):
    params = {**FAST, **dict(levers)}
    sel = conmax3d.select(
        synthetic_scene, k, method="conmax3d-concepts", params=params, cache_dir=tmp_path
    )
    assert sel.indices == FORMER_PICKS[(levers, k)]


def test_a_variants_component_defaults_do_not_reach_another_component():
    # conmax3d-paper's crop mode is for efficientnet; with the color embedder it used to fail
    # with "unexpected keyword argument 'mode'".
    paper = SELECTORS.create("conmax3d-paper", embedder="color")
    assert paper.embedder_params == {}
    assert SELECTORS.create("conmax3d-paper").embedder_params == {"mode": "crop"}
    given = SELECTORS.create("conmax3d-paper", embedder="efficientnet", embedder_params={})
    assert given.embedder_params == {}  # what the caller gives is kept
    mine = SELECTORS.create("conmax3d-paper", embedder="color", embedder_params={"color_bins": 4})
    assert mine.embedder_params == {"color_bins": 4}


def test_conmax3d_paper_selects_with_the_color_embedder(synthetic_scene, tmp_path):
    res = conmax3d.select(
        synthetic_scene, 4, method="conmax3d-paper", params=FAST, cache_dir=tmp_path
    )
    assert len(res.indices) == 4
