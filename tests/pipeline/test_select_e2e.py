"""End-to-end selection: synthetic scene, LLFF fern and the beer video."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import conmax3d
from conmax3d.registry import SELECTORS

FAST = {"embedder": "color"}
#: The ConMax3D family by every name it answers to (the former ``conmax3d-view`` included).
CONMAX3D_NAMES = [n for n in [*SELECTORS.names(), *SELECTORS.aliases()] if n.startswith("conmax3d")]


def check_outputs(out: Path, k: int) -> dict:
    doc = json.loads((out / "selection.json").read_text())
    assert doc["schema_version"] == 1 and doc["k"] == k == len(doc["picks"])
    names = [p["name"] for p in doc["picks"]]
    assert len(set(names)) == k
    assert (out / "image_list.txt").read_text().split("\n")[:-1] == names
    assert sorted(p.name for p in (out / "images").iterdir()) == sorted(names)
    idx = [p["index"] for p in doc["picks"]]
    assert len(set(idx)) == k
    assert all(p["index"] < doc["input"]["n_frames"] for p in doc["picks"])
    assert doc["input"]["fingerprint"] and len(doc["input"]["frames"]) == doc["input"]["n_frames"]
    return doc


def test_synthetic_scene_end_to_end(tree_digest, synthetic_scene, tmp_path):
    before = tree_digest(synthetic_scene)
    sel = conmax3d.select(synthetic_scene, k=4, params=FAST, cache_dir=tmp_path / "c")
    out = sel.save(tmp_path / "run")
    doc = check_outputs(out, 4)
    assert doc["method"] == "conmax3d" and doc["params"]["concept_cap"] == 16  # the default
    assert all(p["term"] in ("concepts", "viewpoint") for p in doc["picks"])
    cov = [p["coverage"] for p in doc["picks"]]
    assert cov == sorted(cov) and 0 < cov[-1] <= 1
    assert doc["stats"]["n_concepts"] >= 1
    # nerfstudio input: a transforms.json whose train_filenames are the picks
    tf = json.loads((out / "transforms.json").read_text())
    assert len(tf["train_filenames"]) == 4
    art = np.load(out / "artifacts" / "conmax3d.npz")
    assert art["thumbs"].shape[0] == doc["input"]["n_frames"]
    # the same result again, served from the cache
    again = conmax3d.select(synthetic_scene, k=4, params=FAST, cache_dir=tmp_path / "c")
    assert again.indices == sel.indices
    assert again.result.stats["cache_misses"] == 0 and again.result.stats["cache_hits"] > 0
    # another k reuses masks and embeddings (its picks may differ: k sets the motion segments)
    more = conmax3d.select(synthetic_scene, k=6, params=FAST, cache_dir=tmp_path / "c")
    assert len(set(more.indices)) == 6 and more.result.stats["cache_misses"] == 0
    assert tree_digest(synthetic_scene) == before


def test_corrupt_cache_entry_is_recomputed(synthetic_scene, tmp_path):
    sel = conmax3d.select(synthetic_scene, k=3, params=FAST, cache_dir=tmp_path / "c")
    entries = sorted((tmp_path / "c" / "embeddings").glob("*.npz"))
    entries[0].write_bytes(b"not a zip file")
    # The assembled table would be served without reading the frames' entries.
    for p in (tmp_path / "c" / "segment_table").glob("*.npz"):
        p.unlink()
    again = conmax3d.select(synthetic_scene, k=3, params=FAST, cache_dir=tmp_path / "c")
    assert again.indices == sel.indices and again.result.stats["cache_misses"] == 1


def test_fern_default_pipeline(tree_digest, shared_data, tmp_path):
    scene = shared_data / "nerf_llff_data" / "fern"
    before = tree_digest(scene)
    sel = conmax3d.select(scene, k=5, cache_dir=tmp_path / "c")
    out = sel.save(tmp_path / "fern")
    doc = check_outputs(out, 5)
    assert doc["input"]["kind"] == "llff" and doc["input"]["n_frames"] == 20
    assert doc["input"]["size"] == [504, 378]
    pb = np.load(out / "poses_bounds.npy")
    full = np.load(scene / "poses_bounds.npy")
    # rows in sorted-name order (fern's names sort as its indices), as LLFF loaders pair them
    assert np.array_equal(pb, full[sorted(p["index"] for p in doc["picks"])])
    st = doc["stats"]
    assert 2 <= st["n_concepts"] and 0 <= st["outlier_fraction"] < 0.8
    again = conmax3d.select(scene, k=5, cache_dir=tmp_path / "c")
    assert again.indices == sel.indices and again.result.stats["cache_misses"] == 0
    assert tree_digest(scene) == before


def test_beer_video(shared_data, tmp_path):
    video = shared_data / "handheld_yhuoyuh" / "beer" / "Beer.mp4"
    sel = conmax3d.select(video, k=5, max_frames=24, cache_dir=tmp_path / "c")
    out = sel.save(tmp_path / "beer")
    doc = check_outputs(out, 5)
    assert doc["input"]["kind"] == "video"
    for p in doc["picks"]:
        assert p["name"] == f"frame_{p['frame_number']:06d}.png"
        assert p["timestamp"] is not None and p["timestamp"] >= 0
    again = conmax3d.select(video, k=5, max_frames=24, cache_dir=tmp_path / "c")
    assert again.indices == sel.indices


def test_every_conmax3d_name_is_smoked():
    assert {"conmax3d", "conmax3d-concepts", "conmax3d-paper", "conmax3d-view"} <= set(
        CONMAX3D_NAMES
    )


@pytest.mark.parametrize("method", CONMAX3D_NAMES)
def test_conmax3d_variants_smoke(method, synthetic_scene, tmp_path):
    sel = conmax3d.select(
        synthetic_scene,
        k=3,
        method=method,
        params={**FAST, "embedder_params": {}},
        cache_dir=tmp_path / "c",
    )
    # An alias runs the selector it names, and selection.json says which one ran.
    assert len(set(sel.indices)) == 3 and sel.result.method == SELECTORS.resolve(method)
