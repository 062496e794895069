"""scripts/stress_picks.py: altered picks counted from a run's selection and its variant's
record of changed frames, exact."""

from __future__ import annotations

import json
from pathlib import Path


def test_counts_the_picks_the_variant_changed(tmp_path: Path, load_script) -> None:
    module = load_script("stress_picks")
    scenes = tmp_path / "_scenes" / "cap@blur_o0"
    scenes.mkdir(parents=True)
    (scenes / "done.json").write_text(json.dumps({"changed": [0, 1, 1, 0, 0, 0, 1, 0]}))
    run = tmp_path / "cap@blur" / "uniform" / "k3" / "s0t0_splat-cpu"
    run.mkdir(parents=True)
    (run / "config.json").write_text(json.dumps({"scene_info": {"variant": "blur"}}))
    picks = [{"index": i} for i in (1, 3, 6)]
    (run / "selection.json").write_text(json.dumps({"picks": picks}))
    assert module.altered(tmp_path) == {("cap@blur", 3, "uniform"): (2, 3, 3 / 8)}
