"""Regression guard: every registered selector keeps its picks on the shared scenes and the demo.

``tests/same_selection.json`` holds every selector's recorded picks
(``python tests/test_same_selection.py --record`` rewrites it; do that only for an intended
change of behaviour, and say so in the commit). The demo scene's selection.json is compared
too, apart from the fields that change from run to run (time, timings, paths). The picks are
the same on every CPU: numpy's SIMD sort orders ties by the CPU's instruction set, and
HDBSCAN and Felzenszwalb depend on that order, so their calls use a stable sort
(conmax3d.determinism; docs/design.md, "Speed without changing the picks"); git history
says when and why each was recorded.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from typing import Any

import pytest

FIXTURE = Path(__file__).with_name("same_selection.json")
SCENES = ("fern", "flower", "horns")
K = 6
#: Pose-free selectors run on every scene; posed ones need the LLFF poses (the demo has them).
POSE_FREE = (
    "conmax3d",
    "conmax3d-concepts",
    "conmax3d-spread",
    "uniform",
    "random",
    "thumbnail",
    "sharpness",
)
#: conmax3d-paper embeds every segment's crop: minutes per scene on 2 cores, so one real
#: scene (the demo took 132 s of a 37-minute loaded run).
PAPER_SCENES = ("fern",)
POSED = ("fvs", "oracle-kmedian", "oracle-test")
#: The selector of the recorded demo selection.json (the default when it was recorded).
DEMO_METHOD = "conmax3d-concepts"
#: Varying fields of selection.json: the clock, the machine's paths and the cache counters.
VOLATILE = ("created", "timings")
#: Fields added to selection.json after the demo's record was made.
LATER_FIELDS = ("objective_unit", "k_auto", "registration", "view_curve")


def _data_dir() -> Path:
    repo = Path(__file__).resolve().parents[1]
    return Path(os.environ.get("CONMAX3D_DATA", repo.parent / "shared" / "data"))


def run_case(scene: str, method: str, cache_dir: Path) -> list[int]:
    import conmax3d
    from conmax3d.sources.synthetic import default_demo_dir

    if method.startswith("oracle-"):
        import conmax3d.bench.harness.oracle
    if scene == "demo":
        source = default_demo_dir(cache_dir)
    else:
        source = _data_dir() / "nerf_llff_data" / scene
    frames = conmax3d.open_source(source)
    # oracle-test scores picks against held-out frames: hold out every fourth one.
    pool = [i for i in range(len(frames)) if i % 4] if method == "oracle-test" else None
    sel = conmax3d.select(frames, K, method=method, pool=pool, cache_dir=cache_dir)
    return sel.indices


def stable_document(doc: dict[str, Any]) -> dict[str, Any]:
    """selection.json without what changes between runs and machines."""
    doc = {k: v for k, v in doc.items() if k not in VOLATILE}
    doc["input"] = {k: v for k, v in doc["input"].items() if k != "path"}
    doc["input"]["frames"] = [
        {k: v for k, v in f.items() if k != "source"} for f in doc["input"]["frames"]
    ]
    doc["picks"] = [{k: v for k, v in p.items() if k != "source"} for p in doc["picks"]]
    doc["stats"] = {
        k: v for k, v in doc["stats"].items() if k not in ("cache_hits", "cache_misses")
    }
    return doc


def demo_document(tmp: Path, cache: Path) -> dict[str, Any]:
    import conmax3d
    from conmax3d.sources.synthetic import default_demo_dir

    sel = conmax3d.select(default_demo_dir(cache), 8, method=DEMO_METHOD, cache_dir=cache)
    sel.save(tmp / "run")
    return stable_document(json.loads((tmp / "run" / "selection.json").read_text()))


def cases() -> list[tuple[str, str]]:
    out = [(s, m) for s in ("demo", *SCENES) for m in POSE_FREE + POSED]
    return out + [(s, "conmax3d-paper") for s in PAPER_SCENES]


def record(tmp: Path, cache: Path) -> dict[str, Any]:
    picks = {}
    for s, m in cases():
        picks[f"{s}/{m}"] = run_case(s, m, cache)
        print(s, m, picks[f"{s}/{m}"], flush=True)
    demo = demo_document(tmp, cache)
    for later in LATER_FIELDS:  # checked on their own by test_same_demo_selection_json
        demo.pop(later, None)
    return {"k": K, "picks": picks, "demo_selection": demo}


def _params() -> list[Any]:
    # The real scenes take minutes on a 2-core machine (feature extraction per scene).
    return [pytest.param(s, m, marks=() if s == "demo" else pytest.mark.slow) for s, m in cases()]


@pytest.fixture(scope="module")
def expected() -> dict[str, Any]:
    return json.loads(FIXTURE.read_text())


@pytest.fixture(scope="module")
def cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("same-selection-cache")


@pytest.mark.parametrize(("scene", "method"), _params())
def test_same_picks(scene: str, method: str, expected: dict[str, Any], cache: Path) -> None:
    if scene != "demo" and not (_data_dir() / "nerf_llff_data" / scene).is_dir():
        pytest.skip(f"real data not found at {_data_dir()} (set CONMAX3D_DATA)")
    assert run_case(scene, method, cache) == expected["picks"][f"{scene}/{method}"]


def test_same_demo_selection_json(expected: dict[str, Any], cache: Path, tmp_path: Path) -> None:
    doc = demo_document(tmp_path, cache)
    # The report reads it instead of testing the method's name.
    assert doc.pop("objective_unit") == "concept-pixels"
    # Null unless -k auto / a registration check ran; the demo's 24
    # frames all look alike at the view-coverage similarity, so one frame covers them.
    assert (doc.pop("k_auto"), doc.pop("registration")) == (None, None)
    assert doc.pop("view_curve") == [1.0]
    assert doc == expected["demo_selection"]


if __name__ == "__main__" and "--record" in sys.argv:
    import tempfile

    # An optional second argument: a cache folder to reuse (features only; picks are rerun).
    cache_arg = sys.argv[2:3]
    with tempfile.TemporaryDirectory() as d:
        cache = Path(cache_arg[0]) if cache_arg else Path(d) / "cache"
        FIXTURE.write_text(json.dumps(record(Path(d), cache), indent=1) + "\n")
    print(f"wrote {FIXTURE}")
