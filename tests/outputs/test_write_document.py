"""selection.json and the output folder: JSON types, the document's fields, refusals."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import conmax3d
from conmax3d.errors import InputError
from conmax3d.outputs.write import check_output_folder, jsonable


def test_jsonable_turns_numpy_and_paths_into_json_types():
    doc = jsonable(
        {
            1: np.int64(2),
            "f": np.float32(0.5),
            "b": np.bool_(True),
            "a": np.arange(2),
            "p": Path("x/y"),
            "t": (1, 2),
        }
    )
    assert doc == {"1": 2, "f": 0.5, "b": True, "a": [0, 1], "p": "x/y", "t": [1, 2]}
    json.dumps(doc)


def test_check_output_folder_refuses_files_and_non_empty_folders(tmp_path):
    check_output_folder(tmp_path / "new")
    (tmp_path / "file").write_text("x")
    with pytest.raises(InputError, match="is not a folder"):
        check_output_folder(tmp_path / "file")
    with pytest.raises(InputError, match="not empty"):
        check_output_folder(tmp_path)
    with pytest.raises(InputError, match="not a previous conmax3d output"):
        check_output_folder(tmp_path, overwrite=True)  # --overwrite replaces only those


def test_document_and_folder_of_a_selection(synthetic_scene, tmp_path):
    sel = conmax3d.select(synthetic_scene, 3, method="uniform", cache_dir=tmp_path / "c")
    doc = sel.to_dict()
    assert doc["method"] == "uniform" and doc["k"] == doc["k_requested"] == 3
    assert [p["index"] for p in doc["picks"]] == sel.indices
    assert doc["input"]["n_frames"] == len(sel.frames) and doc["artifacts"] == {}
    out = sel.save(tmp_path / "run")
    assert json.loads((out / "selection.json").read_text())["picks"] == doc["picks"]
    assert sorted(p.name for p in (out / "images").iterdir()) == sorted(sel.names)
    # the nerfstudio source exports its own transforms.json with the picks
    tf = json.loads((out / "transforms.json").read_text())
    assert len(tf["train_filenames"]) == 3
    with pytest.raises(InputError, match="inside the input"):
        sel.save(Path(synthetic_scene) / "out")


def test_artifacts_npz_round_trips_every_dtype_and_is_smaller_than_stored(tmp_path):
    from conmax3d.outputs.write import save_npz

    rng = np.random.default_rng(0)
    arrays = {
        "bits": (rng.random((40, 64)) < 0.1).astype(np.uint8),
        "embeddings": rng.standard_normal((40, 8)).astype(np.float16),
        "curve": np.linspace(0, 1, 7),
        "empty": np.zeros((0, 3), np.int32),
    }
    save_npz(tmp_path / "a.npz", arrays)
    np.savez(tmp_path / "stored.npz", **arrays)
    with np.load(tmp_path / "a.npz") as back:
        assert sorted(back.files) == sorted(arrays)
        for name, a in arrays.items():
            assert back[name].dtype == a.dtype and np.array_equal(back[name], a)
    assert (tmp_path / "a.npz").stat().st_size < (tmp_path / "stored.npz").stat().st_size
