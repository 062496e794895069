"""Pinned SfM models: the round trip is exact; a pinned scene gets the pin, not a new build."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from conmax3d.bench.harness.sfm_pin import (
    _quat_wxyz,
    find_pin,
    load_pin,
    materialize_pin,
    model_arrays,
    use_pin,
    write_pin,
)
from conmax3d.errors import InputError

pycolmap = pytest.importorskip("pycolmap")


def _beer_model(shared_data: Path) -> Path:
    return shared_data / "handheld_yhuoyuh" / "beer" / "sparse" / "0"


def _seen(rec) -> dict[str, set[tuple[float, ...]]]:
    """Per image name, the positions of the points it observes."""
    return {
        im.name: {tuple(rec.points3D[p.point3D_id].xyz) for p in im.get_observation_points2D()}
        for im in rec.images.values()
    }


def test_quaternion_of_rotations_round_trips() -> None:
    rng = np.random.default_rng(0)
    # Random rotations plus the branches of Shepperd's method (half turns about each axis).
    mats = [np.linalg.qr(rng.normal(size=(3, 3)))[0] for _ in range(50)]
    mats = [m * np.sign(np.linalg.det(m)) for m in mats] + [
        np.diag(d) for d in ([1, -1, -1], [-1, 1, -1], [-1, -1, 1], [1, 1, 1])
    ]
    for R in mats:
        w, x, y, z = _quat_wxyz(R)
        back = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
            ]
        )
        np.testing.assert_allclose(back, R, atol=1e-12)
        assert w >= 0


def test_pin_round_trip_is_exact(shared_data: Path, tmp_path: Path) -> None:
    src = _beer_model(shared_data)
    pin = write_pin(
        src, "k123", {"seconds": 5.0, "v": 2, "cached": True}, tmp_path / "pins", "beer"
    )
    assert pin.name == "beer-k123.npz" and find_pin(tmp_path / "pins", "k123") == pin
    assert find_pin(tmp_path / "pins", "other") is None
    done = materialize_pin(pin, tmp_path / "ws" / "k123", 2)
    assert done == {"seconds": 5.0, "v": 2, "pinned": "beer-k123.npz"}  # "cached" not stored
    assert json.loads((tmp_path / "ws" / "k123" / "done.json").read_text()) == done
    a = pycolmap.Reconstruction(str(src))
    b = pycolmap.Reconstruction(str(tmp_path / "ws" / "k123" / "model"))
    assert (b.num_reg_images(), b.num_points3D()) == (a.num_reg_images(), a.num_points3D())
    by_name = {im.name: im for im in a.images.values()}
    for im in b.images.values():
        ref = by_name[im.name]
        np.testing.assert_allclose(
            im.cam_from_world().matrix(), ref.cam_from_world().matrix(), atol=1e-12
        )
        np.testing.assert_array_equal(im.camera.params, ref.camera.params)
        assert (im.camera.width, im.camera.height) == (ref.camera.width, ref.camera.height)
    assert _seen(a) == _seen(b)  # the same points, exactly, seen by the same images
    # (The shipped model holds points at the same position: compare whole rows, sorted.)
    rows = [sorted((*p.xyz, *p.color, p.error) for p in r.points3D.values()) for r in (a, b)]
    assert rows[0] == rows[1]
    assert b.compute_mean_reprojection_error() == pytest.approx(
        a.compute_mean_reprojection_error(), abs=1e-4
    )
    # A second pin of the materialized model holds the same arrays (poses to rounding).
    again = model_arrays(tmp_path / "ws" / "k123" / "model")
    _, _, first = load_pin(pin)
    for name, arr in again.items():
        if name == "image_w2c":
            np.testing.assert_allclose(arr, first[name], atol=1e-14)
        else:
            np.testing.assert_array_equal(arr, first[name], err_msg=name)


def test_use_pin_reuses_and_replaces(shared_data: Path, tmp_path: Path) -> None:
    pin = write_pin(_beer_model(shared_data), "k1", {"v": 2}, tmp_path / "pins", "beer")
    ws = tmp_path / "ws" / "k1"
    use_pin(pin, ws, 2)
    stamp = (ws / "model" / "points3D.bin").stat().st_mtime_ns
    use_pin(pin, ws, 2)  # already the pin's model: untouched
    assert (ws / "model" / "points3D.bin").stat().st_mtime_ns == stamp
    (ws / "done.json").write_text(json.dumps({"v": 2}))  # a model this machine built
    (ws / "database.db").write_text("x")
    assert use_pin(pin, ws, 2)["pinned"] == "beer-k1.npz"
    assert not (ws / "database.db").exists()


def test_bad_pins_are_one_line_errors(shared_data: Path, tmp_path: Path) -> None:
    pin = write_pin(_beer_model(shared_data), "k1", {"v": 2}, tmp_path / "pins", "beer")
    with pytest.raises(InputError, match="pinned for workspace k1, not k2"):
        materialize_pin(pin, tmp_path / "ws" / "k2", 2)
    assert not (tmp_path / "ws" / "k2").exists()
    junk = tmp_path / "pins" / "junk-k3.npz"
    junk.write_bytes(b"not an npz")
    with pytest.raises(InputError, match="not a pinned SfM model"):
        materialize_pin(junk, tmp_path / "ws" / "k3", 2)
    (tmp_path / "pins" / "copy-k1.npz").write_bytes(pin.read_bytes())
    with pytest.raises(InputError, match="2 pinned SfM models for workspace k1"):
        find_pin(tmp_path / "pins", "k1")
    with pytest.raises(InputError, match="pin label"):
        write_pin(_beer_model(shared_data), "k4", {}, tmp_path / "pins", "a/b")


def test_pinned_scene_trains_on_the_pin_without_sfm(shared_data: Path, tmp_path: Path) -> None:
    """A scene whose workspace key has a pin gets the pin's cameras; no SfM runs."""
    from conmax3d.bench.harness.sfm_scene import SfMSceneOptions, sfm_scene
    from conmax3d.selectors.sfm import sfm_workspace_key
    from conmax3d.sources import open_source

    scene = shared_data / "handheld_yhuoyuh" / "beer" / "images_2"
    opts = SfMSceneOptions(long_side=320, pins=str(tmp_path / "pins"))
    sfm_frames = open_source(scene, long_side=320, cache_dir=tmp_path / "c")
    key = sfm_workspace_key(sfm_frames, opts.sfm_options())
    # The shipped model of the same 71 frames, renamed as an SfM workspace names them.
    arrays = model_arrays(_beer_model(shared_data))
    order = np.argsort(arrays["image_names"])
    assert len(order) == len(sfm_frames)
    names = np.empty(len(order), dtype=object)
    names[order] = [f"frame_{i:05d}.png" for i in range(len(order))]
    arrays["image_names"] = names.astype(str)
    (tmp_path / "pins").mkdir()
    np.savez_compressed(
        tmp_path / "pins" / f"beer-{key}.npz",
        key=np.array(key),
        sfm_info=np.array(json.dumps({"v": 2, "seconds": 99.0, "n_models": 1})),
        **arrays,
    )
    frames = open_source(scene, long_side=160, cache_dir=tmp_path / "c")
    posed, info = sfm_scene(scene, frames, opts, tmp_path / "c")
    assert info["pinned"] == f"beer-{key}.npz" and info["seconds"] == 99.0
    assert info["n_registered"] == len(frames) == 71
    assert not (tmp_path / "c" / "sfm" / key / "database.db").exists()  # no SfM ran
    ref = pycolmap.Reconstruction(str(_beer_model(shared_data)))
    first = min(ref.images.values(), key=lambda im: im.name)
    w2c = np.linalg.inv(posed.cameras.c2w[0])
    np.testing.assert_allclose(w2c[:3], first.cam_from_world().matrix(), atol=1e-9)
    # Intrinsics follow the working size (160 px long side), from the model's 720x1280.
    assert posed.cameras.K[0, 1, 2] == pytest.approx(640 * frames.size[1] / 1280)


def test_config_resolves_pins_beside_the_config(tmp_path: Path) -> None:
    from conmax3d.bench.harness.config import BenchConfig

    cfg = tmp_path / "configs" / "c.toml"
    cfg.parent.mkdir()
    cfg.write_text('scenes = ["x"]\nmethods = ["uniform"]\n[sfm]\npins = "../sfm"\n')
    loaded = BenchConfig.load(cfg)
    assert loaded.sfm["pins"] == str((tmp_path / "sfm").resolve())
    assert loaded.sfm_options().pins == loaded.sfm["pins"]


def test_committed_pins_are_whole() -> None:
    """Each pin in benchmarks/sfm is named after its key and indexes only what it holds."""
    from conmax3d.bench.harness.config import BenchConfig

    repo = Path(__file__).resolve().parents[3]
    pins = sorted((repo / "benchmarks" / "sfm").glob("*.npz"))
    assert {p.name.split("-")[0] for p in pins} >= {"beer", "bonsai"}
    for pin in pins:
        key, info, a = load_pin(pin)
        assert pin.stem.endswith(key) and info["n_models"] >= 1
        n_img, n_pts = len(a["image_names"]), len(a["points_xyz"])
        assert a["image_w2c"].shape == (n_img, 3, 4) and a["points_rgb"].shape == (n_pts, 3)
        assert 0 <= a["obs_image"].min() and a["obs_image"].max() < n_img
        assert np.array_equal(np.unique(a["obs_point"]), np.arange(n_pts))  # no trackless point
        np.testing.assert_allclose(
            np.einsum("nij,nkj->nik", a["image_w2c"][:, :, :3], a["image_w2c"][:, :, :3]),
            np.broadcast_to(np.eye(3), (n_img, 3, 3)),
            atol=1e-9,
        )
    dense = BenchConfig.load(repo / "benchmarks" / "configs" / "dense_beer.toml")
    assert Path(dense.sfm_options().pins) == (repo / "benchmarks" / "sfm").resolve()
