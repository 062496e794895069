"""Truncated or damaged COLMAP models: one clean InputError, quickly; glog quiet by default."""

from __future__ import annotations

import logging
import shutil
import time
from pathlib import Path

import pytest

from conmax3d.errors import InputError
from conmax3d.sources.colmap_model import check_model_files, quiet_colmap, read_model
from tests.pipeline.test_bad_input_corpus import colmap_scene


@pytest.fixture(scope="module")
def model(tmp_path_factory) -> Path:
    return colmap_scene(tmp_path_factory.mktemp("colmap")) / "sparse" / "0"


@pytest.mark.parametrize("name", ["images.bin", "points3D.bin"])
def test_every_truncation_is_refused_fast(model, tmp_path, name):
    data = (model / name).read_bytes()
    work = tmp_path / "m"
    shutil.copytree(model, work)
    assert read_model(work).num_images() == 5
    step = max(1, len(data) // 97)
    t0 = time.perf_counter()
    for cut in [*range(0, len(data), step), len(data) - 1]:
        (work / name).write_bytes(data[:cut])
        with pytest.raises(InputError, match=f"{name} is truncated or corrupt|{name} has"):
            read_model(work)
    (work / name).write_bytes(data + b"\0" * 5)
    with pytest.raises(InputError, match="5 bytes after its last record"):
        check_model_files(work)
    assert time.perf_counter() - t0 < 5


def test_colmap_log_lines_only_with_debug(capfd):
    import pycolmap

    logger = logging.getLogger("conmax3d")
    old = logger.level
    try:
        logger.setLevel(logging.INFO)
        with quiet_colmap():
            pycolmap.logging.error("conmax3d-quiet-check")
        assert "conmax3d-quiet-check" not in capfd.readouterr().err
        logger.setLevel(logging.DEBUG)
        with quiet_colmap():
            pycolmap.logging.error("conmax3d-debug-check")
        assert "conmax3d-debug-check" in capfd.readouterr().err
    finally:
        logger.setLevel(old)
