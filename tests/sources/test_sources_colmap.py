"""COLMAP source on the real beer project, and projects with missing poses."""

from __future__ import annotations

import logging

import numpy as np

from conmax3d.sources import open_source
from conmax3d.sources.colmap import open_colmap


def test_beer(tree_digest, shared_data):
    import pycolmap

    scene = shared_data / "handheld_yhuoyuh" / "beer"
    before = tree_digest(scene)
    fs = open_source(scene)
    assert fs.kind == "colmap" and len(fs) == 71
    assert fs.size == (284, 504)  # images_2 is 360x640; the cameras are 720x1280
    assert fs.names[:2] == ["0000.jpg", "0001.jpg"]
    assert fs.colmap_dir == scene / "sparse" / "0"
    assert fs.meta["unposed"] == [] and fs.meta["downscale"] == 2
    cams = fs.cameras
    assert cams is not None and cams.c2w.shape == (71, 4, 4)
    assert cams.K[0, 0, 2] == 142 and cams.K[0, 1, 2] == 252

    rec = pycolmap.Reconstruction(str(scene / "sparse" / "0"))
    index = {name: i for i, name in enumerate(fs.names)}
    errors, inside, total = [], 0, 0
    w2c = np.linalg.inv(cams.c2w)
    for point in list(rec.points3D.values())[::10]:
        for el in point.track.elements:
            im = rec.images[el.image_id]
            i = index[im.name]
            cam = w2c[i, :3, :3] @ point.xyz + w2c[i, :3, 3]
            uv = cams.K[i] @ cam
            uv = uv[:2] / uv[2]
            obs = np.asarray(im.points2D[el.point2D_idx].xy) * (284 / 720, 504 / 1280)
            errors.append(np.linalg.norm(uv - obs))
            total += 1
            inside += cam[2] > 0 and 0 <= uv[0] < 284 and 0 <= uv[1] < 504
    # Observed keypoints match the projections (distortion is ignored: a few pixels).
    assert np.median(errors) < 1.5 and np.percentile(errors, 95) < 5
    assert inside / total > 0.95
    img = fs.load(0)
    assert img.shape == (504, 284, 3)
    assert tree_digest(scene) == before


def _project_copy(tmp_path, beer, names, extra=False, with_images_bin=True):
    """A COLMAP project in tmp_path with links to some beer images and the beer model."""
    root = tmp_path / "proj"
    (root / "images").mkdir(parents=True)
    (root / "sparse" / "0").mkdir(parents=True)
    for f in ("cameras.bin", "images.bin", "points3D.bin"):
        if f != "images.bin" or with_images_bin:
            (root / "sparse" / "0" / f).symlink_to(beer / "sparse" / "0" / f)
    for n in names:
        (root / "images" / n).symlink_to(beer / "images_2" / n)
    if extra:
        (root / "images" / "zz_extra.jpg").symlink_to(beer / "images_2" / names[0])
    return root


def test_frames_without_poses(shared_data, tmp_path, caplog):
    beer = shared_data / "handheld_yhuoyuh" / "beer"
    names = ["0003.jpg", "0010.jpg", "0042.jpg"]
    root = _project_copy(tmp_path, beer, names)
    full = open_source(beer)
    fs = open_source(root)
    assert fs.kind == "colmap" and fs.names == names and fs.cameras is not None
    ref = [full.names.index(n) for n in names]
    assert np.allclose(fs.cameras.c2w, full.cameras.c2w[ref])

    root2 = _project_copy(tmp_path / "b", beer, names, extra=True)
    with caplog.at_level(logging.WARNING):
        fs = open_colmap(root2)
    assert len(fs) == 4 and fs.cameras is None
    assert fs.meta["unposed"] == ["zz_extra.jpg"]
    assert any("1 of 4 frames have no pose" in r.message for r in caplog.records)

    root3 = _project_copy(tmp_path / "c", beer, names, with_images_bin=False)
    fs = open_source(root3)
    assert fs.kind == "colmap" and fs.cameras is None and fs.colmap_dir == root3 / "sparse" / "0"
    assert fs.meta["unposed"] == names
