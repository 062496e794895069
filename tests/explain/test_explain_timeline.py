"""The report's capture timeline: the default's per-frame arrays, and the figure drawn from them."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

import conmax3d
from conmax3d.explain import write_report
from conmax3d.explain.rundata import load_run
from conmax3d.explain.timeline import TIMELINE_KEYS, timeline_svg
from conmax3d.selectors.conmax3d import ConMax3D


def _arrays(n: int, ordered: bool = True) -> dict[str, np.ndarray]:
    return {
        "view_position": np.linspace(0, 2, n) if ordered else np.full(n, np.nan),
        "view_quality": np.linspace(0.2, 1.0, n),
        "view_eligible": np.arange(n) % 3 != 0,
        "view_segment": np.repeat(np.arange(3), -(-n // 3))[:n] if ordered else np.full(n, -1),
    }


@pytest.mark.parametrize("ordered", [True, False])
def test_one_marker_per_frame_and_a_square_per_pick(tmp_path, ordered):
    n = 9
    out = tmp_path / "t.svg"
    timeline_svg(out, _arrays(n, ordered), [(1, "concepts"), (4, "viewpoint"), (7, "viewpoint")])
    svg = out.read_text()
    # Legend keys are drawn outside the axes' markers; count the frame markers by radius.
    assert len(re.findall(r"<circle [^>]*r='2\.5'", svg)) == n
    rings = re.findall(r"<circle [^>]*r='2\.5' fill='#ffffff'", svg)
    assert len(rings) == 3  # frames 0, 3 and 6 are outshone
    assert len(re.findall(r"<rect [^>]*width='10\.0'", svg)) == 3
    assert ("polyline" in svg and "stroke-dasharray='3,3'" in svg) is ordered
    assert "pick won by concepts" in svg and "pick won by viewpoint" in svg


def test_the_default_stores_the_timeline_and_the_report_draws_it(synthetic_scene, tmp_path):
    sel = conmax3d.select(
        synthetic_scene,
        4,
        method=ConMax3D(order="capture", embedder="color", dims=4),
        cache_dir=tmp_path / "c",
    )
    run_dir = sel.save(tmp_path / "run")
    run = load_run(run_dir)
    arrays = run.conmax3d
    assert arrays is not None
    n = run.n_frames
    for key in TIMELINE_KEYS:
        assert arrays[key].shape == (n,), key
    assert np.all(np.diff(arrays["view_position"]) >= 0)  # the synthetic walk is in order
    assert arrays["view_eligible"][run.pick_indices].all()
    assert sorted(set(arrays["view_segment"].tolist())) == [0, 1, 2, 3]
    html = write_report(run_dir).read_text()
    assert "id='timeline'" in html and (run_dir / "report" / "timeline.svg").is_file()
    doc = json.loads((run_dir / "selection.json").read_text())
    wins = {t: sum(p["term"] == t for p in doc["picks"]) for t in {p["term"] for p in doc["picks"]}}
    for term, count in wins.items():
        assert f"{count} by {term}" in html


def test_a_run_without_the_timeline_has_no_section(tmp_path, synthetic_run):
    run = synthetic_run(tmp_path / "r", n_frames=8, k=3, method="conmax3d-concepts")
    assert "id='timeline'" not in write_report(Path(run)).read_text()
