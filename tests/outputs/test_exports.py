"""Export formats of the output folder: LLFF, nerfstudio, COLMAP, and what gsplat reads.

The real nerfstudio parsers run in tests/outputs/test_real_parsers.py (their own venv);
here the folders are checked against each format's convention with the project's readers
and pycolmap.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import conmax3d
from conmax3d.errors import InputError
from conmax3d.sources.colmap import open_colmap
from conmax3d.sources.colmap_model import read_model
from conmax3d.sources.llff import llff_to_opencv, open_llff


def _random(scene: Path, k: int, tmp_path: Path, seed: int = 3) -> conmax3d.Selection:
    return conmax3d.select(scene, k, method="random", seed=seed, cache_dir=tmp_path / "c")


def test_llff_rows_follow_sorted_names_not_pick_order(shared_data, tmp_path):
    fern = shared_data / "nerf_llff_data" / "fern"
    sel = _random(fern, 6, tmp_path)
    assert sel.names != sorted(sel.names)  # the case the pick-order rows got wrong
    out = sel.save(tmp_path / "fern6")
    full = np.load(fern / "poses_bounds.npy")
    pb = np.load(out / "poses_bounds.npy")
    # The LLFF convention: row r is the r-th name of the sorted images_8/ listing (the
    # folder name the input had, so that hwf and the factor still agree).
    listing = sorted(os.listdir(out / "images_8"))
    assert listing == sorted(sel.names) and os.path.realpath(out / "images_8") == str(
        (out / "images").resolve()
    )
    src = sorted(os.listdir(fern / "images_8"))
    for r, name in enumerate(listing):
        assert np.array_equal(pb[r], full[src.index(name)])
    # Our own reader on the output: every frame keeps its pose, under either folder.
    before = open_llff(fern)
    c2w = {n: before.cameras.c2w[i] for i, n in enumerate(before.names)}
    for downscale in (None, 1, 8):
        again = open_llff(out, downscale=downscale)
        assert sorted(again.names) == sorted(sel.names)
        for j, n in enumerate(again.names):
            assert np.allclose(again.cameras.c2w[j], c2w[n])
            assert np.allclose(again.cameras.K[j], before.cameras.K[before.names.index(n)])
        rows = llff_to_opencv(pb[:, :15].reshape(-1, 3, 5))
        assert np.allclose(rows, again.cameras.c2w)
    # Selecting again from the output uses the right poses (fvs reads them).
    sub = conmax3d.select(out, 3, method="fvs", cache_dir=tmp_path / "c")
    assert len(sub.indices) == 3


def test_nerfstudio_transforms_load_from_the_output(shared_data, tmp_path):
    fox = shared_data / "instant_ngp" / "fox"
    sel = _random(fox, 6, tmp_path)
    out = sel.save(tmp_path / "fox6")
    src = json.loads((fox / "transforms_images_2.json").read_text())
    doc = json.loads((out / "transforms.json").read_text())
    # every camera field of the input is kept
    for key, value in src.items():
        if key != "frames":
            assert doc[key] == value
    by_name = {Path(f["file_path"]).name: f for f in src["frames"]}
    assert doc["train_filenames"] == [f"images/{n}" for n in sel.names]
    held = doc["val_filenames"]
    assert held == doc["test_filenames"] and 0 < len(held) <= 8
    assert not {Path(h).name for h in held} & set(sel.names)
    listed = [f["file_path"] for f in doc["frames"]]
    assert sorted(listed) == sorted(doc["train_filenames"] + held)
    for f in doc["frames"]:
        assert (out / f["file_path"]).is_file()  # relative to the output, as nerfstudio reads
        orig = by_name[Path(f["file_path"]).name]
        assert f["transform_matrix"] == orig["transform_matrix"]
        assert {k for k in orig if k != "file_path"} <= set(f)
    # conmax3d reads the output back with the same cameras
    before = conmax3d.open_source(fox)
    again = conmax3d.open_source(out)
    for j, n in enumerate(again.names):
        i = before.names.index(n)
        assert np.allclose(again.cameras.c2w[j], before.cameras.c2w[i])


def test_nerfstudio_split_when_every_frame_is_picked(synthetic_scene, tmp_path):
    sel = conmax3d.select(synthetic_scene, 100, method="uniform", cache_dir=tmp_path / "c")
    out = sel.save(tmp_path / "all")
    doc = json.loads((out / "transforms.json").read_text())
    assert doc["val_filenames"] == doc["train_filenames"] and not (out / "eval").exists()
    assert doc["conmax3d_synthetic"]  # kept: conmax3d reopens it as the synthetic scene


def test_colmap_model_restricted_to_the_picks(shared_data, tmp_path):
    beer = shared_data / "handheld_yhuoyuh" / "beer"
    sel = _random(beer, 7, tmp_path)
    out = sel.save(tmp_path / "beer7")
    rec = read_model(out / "sparse" / "0")
    full = read_model(beer / "sparse" / "0")
    assert sorted(im.name for im in rec.images.values()) == sorted(sel.names)
    assert rec.num_reg_images() == 7
    picked = set(rec.images)
    for pt in rec.points3D.values():
        assert {e.image_id for e in pt.track.elements} <= picked
    assert 0 < rec.num_points3D() < full.num_points3D()
    # cameras describe the exported files (images_2 of a 720x1280 model)
    size = Image.open(out / "images" / sel.names[0]).size
    assert all((c.width, c.height) == size for c in rec.cameras.values())
    src = {im.name: im for im in full.images.values()}
    for im in rec.images.values():
        a = np.asarray(im.cam_from_world().matrix())
        b = np.asarray(src[im.name].cam_from_world().matrix())
        assert np.allclose(a, b)
        full_cam = full.cameras[src[im.name].camera_id]
        fx = rec.cameras[im.camera_id].calibration_matrix()[0, 0]
        assert fx == pytest.approx(full_cam.calibration_matrix()[0, 0] * size[0] / 720)
    # conmax3d reopens the output as a COLMAP project with every frame posed
    again = open_colmap(out)
    assert again.cameras is not None and sorted(again.names) == sorted(sel.names)


def test_gsplat_colmap_conventions(shared_data, tmp_path):
    """What gsplat's examples/datasets/colmap.py Parser needs from ``--data_dir`` (factor 1):
    ``sparse/0`` read by pycolmap with registered images of a supported camera model,
    every model image name a file of ``images/`` (it pairs the sorted listings of
    ``images/`` and ``images_<factor>/`` by position), and the cameras' size that of the files
    (it rescales K by the ratio of the first image's size to its camera's)."""
    import pycolmap

    beer = shared_data / "handheld_yhuoyuh" / "beer"
    out = _random(beer, 5, tmp_path).save(tmp_path / "beer5")
    rec = pycolmap.Reconstruction(str(out / "sparse" / "0"))
    reg = list(rec.reg_image_ids())
    assert reg
    supported = {"SIMPLE_PINHOLE", "PINHOLE", "SIMPLE_RADIAL", "RADIAL", "OPENCV", "OPENCV_FISHEYE"}
    files = sorted(os.listdir(out / "images"))
    for i in reg:
        im = rec.images[i]
        cam = rec.cameras[im.camera_id]
        assert cam.model.name in supported
        assert im.name in files
        assert Image.open(out / "images" / im.name).size == (cam.width, cam.height)
    # the points' tracks only name registered images, and each pick observes some
    seen = {e.image_id for pt in rec.points3D.values() for e in pt.track.elements}
    assert seen == set(reg)


def test_export_option_picks_the_formats(shared_data, tmp_path):
    fern = shared_data / "nerf_llff_data" / "fern"
    sel = _random(fern, 3, tmp_path)
    with pytest.raises(InputError, match=r"cannot be exported as colmap \(add --sfm"):
        sel.save(tmp_path / "a", export="colmap")
    with pytest.raises(InputError, match="cannot be exported as nerfstudio"):
        sel.save(tmp_path / "b", export="nerfstudio")
    with pytest.raises(InputError, match="--sfm writes sparse/0"):
        sel.save(tmp_path / "e", export="llff", sfm=True)
    assert not any((tmp_path / n).exists() for n in "abe")
    beer = shared_data / "handheld_yhuoyuh" / "beer"
    out = _random(beer, 3, tmp_path).save(tmp_path / "beer_colmap", export="colmap")
    assert (out / "sparse" / "0" / "images.bin").is_file()
    out = _random(beer, 3, tmp_path).save(tmp_path / "beer_all", export="all")
    assert (out / "sparse" / "0").is_dir()


def test_overwrite_replaces_an_output_with_exports(shared_data, tmp_path):
    fern = shared_data / "nerf_llff_data" / "fern"
    sel = _random(fern, 3, tmp_path)
    sel.save(tmp_path / "o")
    sel.save(tmp_path / "o", overwrite=True)  # images_8/ is an entry conmax3d writes
    (tmp_path / "o" / "notes.txt").write_text("mine")
    with pytest.raises(InputError, match="did not write"):
        sel.save(tmp_path / "o", overwrite=True)


def test_sfm_writes_a_model_of_the_picks(shared_data, tmp_path):
    fern = shared_data / "nerf_llff_data" / "fern"
    sel = conmax3d.select(fern, 6, method="uniform", cache_dir=tmp_path / "c")
    out = sel.save(tmp_path / "sfm", sfm=True, export="colmap", cache_dir=tmp_path / "c")
    rec = read_model(out / "sparse" / "0")
    names = {im.name for im in rec.images.values()}
    assert names <= set(sel.names) and len(names) >= 3
    size = Image.open(out / "images" / sel.names[0]).size
    assert all((c.width, c.height) == size for c in rec.cameras.values())
    doc = json.loads((out / "selection.json").read_text())
    missing = set(sel.names) - names
    assert any("did not register" in w for w in doc["warnings"]) == bool(missing)
    assert not (out / "poses_bounds.npy").exists()  # --export colmap writes only that
    again = open_colmap(out)
    assert sorted(again.names) == sorted(sel.names)


def test_linked_output_links_the_eval_frames_too(shared_data, tmp_path, tree_digest):
    fox = shared_data / "instant_ngp" / "fox"
    before = tree_digest(fox)
    out = _random(fox, 4, tmp_path).save(tmp_path / "fox4", link=True)
    doc = json.loads((out / "transforms.json").read_text())
    for name in doc["train_filenames"] + doc["val_filenames"]:
        assert (out / name).is_symlink() and (out / name).resolve().is_relative_to(fox.resolve())
    assert tree_digest(fox) == before
