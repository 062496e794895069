"""transforms.json rotations: a folded-in uniform scale is factored out; others refused."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from conmax3d.errors import InputError
from conmax3d.sources import open_source
from tests.pipeline.test_bad_input_corpus import ns_scene


def test_uniform_scale_is_factored_out_of_rotation_and_translation(tmp_path, caplog):
    ref = open_source(ns_scene(tmp_path / "a"))
    with caplog.at_level(logging.WARNING):
        scaled = open_source(ns_scene(tmp_path / "b", scale=0.21))
    assert "scaled by 0.21 to 0.21" in caplog.text
    r = scaled.cameras.c2w[:, :3, :3]
    np.testing.assert_allclose(
        np.einsum("nji,njk->nik", r, r), np.broadcast_to(np.eye(3), r.shape), atol=1e-9
    )
    np.testing.assert_allclose(r, ref.cameras.c2w[:, :3, :3], atol=1e-9)
    # The whole 3x4 was scaled: the translation is divided by the same factor.
    np.testing.assert_allclose(scaled.cameras.centers, ref.cameras.centers / 0.21, rtol=1e-9)


def test_unscaled_poses_are_untouched(tmp_path, caplog):
    with caplog.at_level(logging.WARNING):
        fs = open_source(ns_scene(tmp_path))
    assert "scaled" not in caplog.text
    assert fs.cameras.centers[1, 0] == pytest.approx(np.cos(0.2))


def test_uneven_scale_is_refused_naming_the_frame(tmp_path):
    def frame(i, f):
        if i == 3:
            m = np.asarray(f["transform_matrix"])
            m[:3, 0] *= 2.0
            return {**f, "transform_matrix": m.tolist()}
        return f

    with pytest.raises(InputError, match=r"IMG_3\.png: transform_matrix rotation is not orth"):
        open_source(ns_scene(tmp_path, frame=frame))
