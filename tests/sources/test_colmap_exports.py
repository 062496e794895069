"""A posed COLMAP input exported as nerfstudio and LLFF: the folders reopen with the
project's readers with the input's cameras, follow nerfstudio's conversion of a COLMAP
model, and agree with the LLFF poses_bounds.npy that LLFF's imgs2poses made of beer's model.
(nerfstudio's own parser and colmap_to_json run in tests/outputs/test_real_parsers.py.)"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

import conmax3d
from conmax3d.sources.colmap import open_colmap
from conmax3d.sources.colmap_exports import APPLIED_TRANSFORM
from conmax3d.sources.colmap_model import image_c2w, point_depth_bounds, read_model
from conmax3d.sources.llff import open_llff
from conmax3d.sources.nerfstudio import open_nerfstudio

TO_NS = np.vstack([APPLIED_TRANSFORM, [0.0, 0.0, 0.0, 1.0]])


@pytest.fixture(scope="module")
def beer(shared_data) -> Path:
    return shared_data / "handheld_yhuoyuh" / "beer"


@pytest.fixture(scope="module")
def beer7(beer, tmp_path_factory) -> tuple[conmax3d.Selection, Path]:
    tmp = tmp_path_factory.mktemp("beer7")
    sel = conmax3d.select(beer, 7, method="random", seed=3, cache_dir=tmp / "c")
    return sel, sel.save(tmp / "out")


def _scene(beer: Path, folder: Path, edit) -> Path:
    """A COLMAP project of beer's images_2/ (linked) and its model changed by ``edit``."""
    (folder / "sparse" / "0").mkdir(parents=True)
    os.symlink(beer / "images_2", folder / "images_2")
    rec = read_model(beer / "sparse" / "0")
    edit(rec)
    rec.write(str(folder / "sparse" / "0"))
    return folder


def test_a_posed_colmap_input_offers_every_format(beer, beer7, tmp_path):
    out = beer7[1]
    assert sorted(open_colmap(beer).exporters) == ["colmap", "llff", "nerfstudio"]
    for entry in ("sparse/0/images.bin", "transforms.json", "sparse_pc.ply", "poses_bounds.npy"):
        assert (out / entry).is_file(), entry
    # one frame without a pose: no cameras, so only the restricted model can be written
    partial = _scene(beer, tmp_path / "partial", lambda rec: rec.deregister_frame(min(rec.frames)))
    assert list(open_colmap(partial).exporters) == ["colmap"]
    with pytest.raises(conmax3d.InputError, match="cannot be exported as llff"):
        conmax3d.select(partial, 3, method="uniform", export="llff")


def test_transforms_json_round_trip(beer, beer7):
    sel, out = beer7
    before = open_colmap(beer)
    doc = json.loads((out / "transforms.json").read_text())
    assert doc["train_filenames"] == [f"images/{n}" for n in sel.names]
    assert doc["val_filenames"] == doc["test_filenames"] and len(doc["val_filenames"]) == 8
    assert doc["applied_transform"] == APPLIED_TRANSFORM.tolist()
    # beer's 71 cameras differ: per-frame intrinsics at the size of the exported files
    assert "fl_x" not in doc and doc["camera_model"] == "OPENCV"
    assert {(f["w"], f["h"]) for f in doc["frames"]} == {(360, 640)}
    again = open_nerfstudio(out)
    assert sorted(again.names) == sorted(
        [Path(n).name for n in doc["train_filenames"] + doc["val_filenames"]]
    )
    at = {n: i for i, n in enumerate(before.names)}
    assert again.cameras is not None and before.cameras is not None
    for j, n in enumerate(again.names):
        # the world of the json is COLMAP's turned by applied_transform
        c2w = np.linalg.inv(TO_NS) @ again.cameras.c2w[j]
        assert np.allclose(c2w, before.cameras.c2w[at[n]], atol=1e-9)
        assert np.allclose(again.cameras.K[j], before.cameras.K[at[n]], rtol=1e-9)
    # the ply holds sparse/0's points, in the json's world
    rec = read_model(out / "sparse" / "0")
    head = (out / "sparse_pc.ply").read_bytes().split(b"end_header\n")[0].decode()
    assert f"element vertex {rec.num_points3D()}" in head
    body = (out / "sparse_pc.ply").read_bytes()[len(head) + len("end_header\n") :]
    rows = np.frombuffer(body, dtype=[("xyz", "<f4", 3), ("rgb", "u1", 3)])
    xyz = np.asarray([pt.xyz for pt in rec.points3D.values()]) @ APPLIED_TRANSFORM[:, :3].T
    assert np.allclose(np.sort(rows["xyz"], axis=0), np.sort(xyz, axis=0), atol=1e-4)


def test_one_camera_is_written_at_the_top(beer, tmp_path):
    """Cameras with the same parameters become top-level fields, as colmap_to_json writes
    a single-camera model."""
    first = read_model(beer / "sparse" / "0").cameras[1]

    def one_camera(rec) -> None:
        for cam in rec.cameras.values():
            cam.params = first.params

    scene = _scene(beer, tmp_path / "scene", one_camera)
    out = conmax3d.select(scene, 4, method="uniform", cache_dir=tmp_path / "c").save(
        tmp_path / "out", export="nerfstudio"
    )
    doc = json.loads((out / "transforms.json").read_text())
    assert doc["fl_x"] == pytest.approx(first.params[0] / 2)  # 720x1280 model, 360x640 files
    assert doc["w"] == 360 and doc["k1"] == pytest.approx(first.params[3])
    assert not any("fl_x" in f for f in doc["frames"])
    assert not (out / "poses_bounds.npy").exists() and not (out / "sparse").exists()


def test_poses_bounds_round_trip_and_llff_imgs2poses(beer, beer7):
    sel, out = beer7
    pb = np.load(out / "poses_bounds.npy")
    assert sorted(os.listdir(out / "images_2")) == sorted(sel.names)
    before = open_colmap(beer)
    at = {n: i for i, n in enumerate(before.names)}
    assert before.cameras is not None
    for downscale in (None, 1, 2):
        again = open_llff(out, downscale=downscale)
        assert again.names == sorted(sel.names) and again.cameras is not None
        for j, n in enumerate(again.names):
            assert np.allclose(again.cameras.c2w[j], before.cameras.c2w[at[n]], atol=1e-9)
            assert np.allclose(again.cameras.K[j], before.cameras.K[at[n]], rtol=1e-9)
            assert np.allclose(again.cameras.near_far[j], before.cameras.near_far[at[n]])
    # beer's own poses_bounds.npy is LLFF's imgs2poses of this model: the same poses and
    # bounds; hwf is each image's own camera (imgs2poses writes the first one's for all)
    ref = np.load(beer / "poses_bounds.npy")[[int(Path(n).stem) for n in sorted(sel.names)]]
    poses, ref_poses = pb[:, :15].reshape(-1, 3, 5), ref[:, :15].reshape(-1, 3, 5)
    assert np.allclose(poses[:, :, :4], ref_poses[:, :, :4], atol=1e-9)
    assert np.allclose(pb[:, 15:], ref[:, 15:], atol=1e-9)
    assert np.array_equal(poses[:, :2, 4], ref_poses[:, :2, 4])  # 1280 x 720
    rec = read_model(beer / "sparse" / "0")
    focal = {im.name: rec.cameras[im.camera_id].params[0] for im in rec.images.values()}
    assert np.allclose(poses[:, 2, 4], [focal[n] for n in sorted(sel.names)])


def test_llff_bounds_of_a_pick_that_observes_no_point(beer, tmp_path, caplog):
    def blind(rec) -> None:  # 0005.jpg observes no point; a model without points at all
        im = next(im for im in rec.images.values() if im.name == "0005.jpg")
        for pid in {q.point3D_id for q in im.points2D if q.has_point3D()}:
            rec.delete_point3D(pid)

    frames = open_colmap(_scene(beer, tmp_path / "blind", blind))
    assert frames.cameras is not None and frames.cameras.near_far is None
    (tmp_path / "out").mkdir()
    picks = [frames.names.index("0005.jpg"), frames.names.index("0040.jpg")]
    frames.export(picks, tmp_path / "out", ["llff"])
    pb = np.load(tmp_path / "out" / "poses_bounds.npy")
    assert "0005.jpg observe no 3D point" in caplog.text
    rec = read_model(tmp_path / "blind" / "sparse" / "0")
    ims = sorted(rec.images.values(), key=lambda im: im.name)
    every = point_depth_bounds(rec, ims, np.stack([image_c2w(im) for im in ims]))
    assert np.isnan(every[5]).all() and not np.isnan(every[40]).any()
    assert np.allclose(pb[1, 15:], every[40])  # 0040.jpg keeps its own bounds
    assert np.allclose(pb[0, 15:], [np.nanmin(every[:, 0]), np.nanmax(every[:, 1])])

    def no_points(rec) -> None:
        for pid in list(rec.points3D):
            rec.delete_point3D(pid)

    assert "llff" not in open_colmap(_scene(beer, tmp_path / "none", no_points)).exporters
