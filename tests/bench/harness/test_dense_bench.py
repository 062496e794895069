"""Dense-capture benchmark plumbing: holdout phases, stress variants, scenes from SfM."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image

from conmax3d.bench.harness.run import BenchConfig, plan_runs, run_bench
from conmax3d.errors import UsageError
from tests.bench.harness.test_harness_run import MeanImageBackend


def _cfg(tmp_path: Path, data: Path, **kw: Any) -> BenchConfig:
    base: dict[str, Any] = dict(
        scenes=["nerf_llff_data/fern"],
        methods=["uniform", "motion"],
        ks=[3],
        trainer_seeds=[0],
        backend="mean-image",
        long_side=48,
        select_long_side=96,
        data_dir=str(data),
        lpips=[],
        cache_dir=str(tmp_path / "cache"),
        save_renders=False,
    )
    base.update(kw)
    return BenchConfig(**base)


def test_phase_and_variant_plans(tmp_path: Path) -> None:
    cfg = BenchConfig(
        scenes=["a/fern"],
        methods=["uniform"],
        protocol="holdout-phases",
        variants=["clean", "blur"],
    )
    runs = plan_runs(cfg)
    assert [(r.scene, r.phase) for r in runs] == [
        (s, p) for s in ("fern", "fern@blur") for p in (0, 2, 4, 6)
    ]
    assert runs[1].folder(tmp_path).name == "s0t0_splat-cpu_p2"
    with pytest.raises(UsageError, match="at least 4 distinct"):
        BenchConfig(
            scenes=["x"],
            methods=["uniform"],
            protocol="holdout-phases",
            holdout_phases=[0, 2, 2, 4],
        )
    with pytest.raises(UsageError, match="holdout protocol"):
        BenchConfig(scenes=["x"], methods=["uniform"], protocol="complement", variants=["blur"])
    with pytest.raises(UsageError, match="invalid sfm options"):
        BenchConfig(scenes=["x"], methods=["uniform"], sfm={"long_sid": 640})
    with pytest.raises(UsageError, match="min_registered"):
        BenchConfig(scenes=["x"], methods=["uniform"], sfm={"min_registered": 2})
    with pytest.raises(UsageError, match="invalid variant"):
        BenchConfig(scenes=["x"], methods=["uniform"], variants=["rain"])


def test_holdout_phases_same_tests_per_phase(shared_data: Path, tmp_path: Path) -> None:
    from conmax3d.bench.harness.summarize import summarize

    cfg = _cfg(tmp_path, shared_data, protocol="holdout-phases")
    out = tmp_path / "r"
    folders = run_bench(cfg, out, backend=MeanImageBackend())
    assert len(folders) == 2 * 4 and all((f / "metrics.json").is_file() for f in folders)
    tests: dict[int, set[tuple[int, ...]]] = {}
    for f in folders:
        sel = json.loads((f / "selection.json").read_text())
        phase = int(f.name.rsplit("_p", 1)[1])
        tests.setdefault(phase, set()).add(tuple(sel["test_indices"]))
        assert not set(sel["test_indices"]) & {p["index"] for p in sel["picks"]}
    assert all(len(v) == 1 for v in tests.values())  # one test set per phase
    assert len({next(iter(v)) for v in tests.values()}) == 4  # four different grids
    # fern: 20 frames; offsets 0, 2, 4, 6 of every 8th: 3, 3, 2, 2 test views
    assert [len(next(iter(tests[p]))) for p in (0, 2, 4, 6)] == [3, 3, 2, 2]
    text = summarize(out).read_text()
    assert "## Holdout phases" in text and "phase 6" in text
    assert "every 8th frame by sorted name from position 0, 2, 4, 6" in text


def test_stress_variants_keep_clean_test_views(
    shared_data: Path, tmp_path: Path, tree_digest: Any
) -> None:
    scene = shared_data / "nerf_llff_data" / "fern"
    before = tree_digest(scene)
    cfg = _cfg(
        tmp_path, shared_data, variants=["clean", "pause", "blur", "exposure"], methods=["uniform"]
    )
    out = tmp_path / "r"
    folders = run_bench(cfg, out, backend=MeanImageBackend())
    assert [f.parts[-4] for f in folders] == ["fern", "fern@pause", "fern@blur", "fern@exposure"]
    docs = [json.loads((f / "selection.json").read_text()) for f in folders]
    cfgs = [json.loads((f / "config.json").read_text()) for f in folders]
    clean_tests = docs[0]["test_names"]
    for d, c in zip(docs[1:], cfgs[1:], strict=True):
        assert d["test_names"] == clean_tests  # the clean originals, every variant
        info = c["scene_info"]
        assert info["n_pool"] == 17 and info["n_changed"] >= 1
    pause_info = cfgs[1]["scene_info"]
    assert pause_info["n_stressed_pool"] == 17 + 3 * 2  # 3 pauses of round(0.1 * 17) copies
    m0 = json.loads((folders[0] / "metrics.json").read_text())["mean"]["psnr"]
    m2 = json.loads((folders[2] / "metrics.json").read_text())["mean"]["psnr"]
    assert m0 != m2  # blurred training frames change the (mean-image) render
    assert tree_digest(scene) == before  # the input is never written


def _copy_frames(src: Path, dst: Path, n: int) -> Path:
    dst.mkdir(parents=True)
    for p in sorted(src.iterdir())[:n]:
        shutil.copy(p, dst / p.name)
    return dst


def test_scene_from_sfm_and_bad_scenes(shared_data: Path, tmp_path: Path) -> None:
    """A pose-free image folder is reconstructed (cached); unusable scenes are recorded."""
    good = _copy_frames(
        shared_data / "handheld_yhuoyuh" / "beer" / "images_2", tmp_path / "in" / "beer12", 12
    )
    noise = tmp_path / "in" / "noise"
    noise.mkdir()
    rng = np.random.default_rng(0)
    for i in range(6):
        Image.fromarray(rng.integers(0, 256, (64, 96, 3), dtype=np.uint8)).save(noise / f"n{i}.png")
    bad_video = tmp_path / "in" / "broken.mp4"
    bad_video.write_bytes(b"not a video at all" * 100)
    cfg = _cfg(
        tmp_path,
        tmp_path / "in",
        scenes=[str(bad_video), str(noise), str(good)],
        methods=["uniform"],
        holdout_every=4,
        select_long_side=160,
    )
    out = tmp_path / "r"
    folders = run_bench(cfg, out, backend=MeanImageBackend())
    err_video = json.loads((folders[0] / "error.json").read_text())
    err_noise = json.loads((folders[1] / "error.json").read_text())
    assert err_video["stage"] == "scene" and "\n" not in err_video["message"]
    assert err_noise["stage"] == "scene" and "registered" in err_noise["message"]
    run_cfg = json.loads((folders[2] / "config.json").read_text())
    sfm = run_cfg["scene_info"]["sfm"]
    assert sfm["n_frames"] == 12 and sfm["n_registered"] >= 10
    assert len(sfm["model_fingerprint"]) == 16  # which build of the model the run used
    assert run_cfg["scene_info"]["points"] == "colmap"  # the SfM points initialise training
    assert run_cfg["n_train"] + run_cfg["n_test"] <= sfm["n_registered"]
    # Resumed with other settings: the SfM model is reused, not recomputed.
    cfg2 = _cfg(
        tmp_path,
        tmp_path / "in",
        scenes=[str(good)],
        methods=["uniform"],
        holdout_every=4,
        select_long_side=160,
        long_side=40,
    )
    f2 = run_bench(cfg2, out, backend=MeanImageBackend())[0]
    assert json.loads((f2 / "config.json").read_text())["scene_info"]["sfm"]["cached"] is True


def test_sfm_cameras_project_their_points(shared_data: Path, tmp_path: Path) -> None:
    """The pose and intrinsics conversion: the model's points land inside the images."""
    from conmax3d.bench.harness.scenes import points_in_view
    from conmax3d.bench.harness.sfm_scene import SfMSceneOptions, sfm_scene
    from conmax3d.sources import open_source
    from conmax3d.sources.points3d import read_points3d_bin

    good = _copy_frames(
        shared_data / "handheld_yhuoyuh" / "beer" / "images_2", tmp_path / "beer12", 12
    )
    frames = open_source(good, long_side=128)
    posed, info = sfm_scene(good, frames, SfMSceneOptions(long_side=320), tmp_path / "c")
    assert posed.cameras is not None and len(posed) == info["n_registered"]
    xyz, _, _ = read_points3d_bin(Path(info["workspace"]) / "model" / "points3D.bin")
    frac = points_in_view(xyz, posed.cameras.c2w, posed.cameras.K, posed.size)
    assert np.median(frac) > 0.6
    assert posed.cameras.K[0, 0, 2] == pytest.approx(posed.size[0] / 2, rel=0.02)


def test_view_breaks_exact() -> None:
    from conmax3d.bench.harness.sfm_scene import view_breaks

    def cam(yaw_deg: float) -> np.ndarray:
        a = np.radians(yaw_deg)
        c2w = np.eye(4)
        c2w[:3, :3] = [[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]]
        return c2w

    yaws = [0, 5, 10, 15, 175, 180, 185, 150, 145]  # a flip after 15 and a 35-degree jump
    assert view_breaks(np.stack([cam(y) for y in yaws])) == [3, 6]
    assert view_breaks(np.stack([cam(y) for y in yaws]), deg=40) == [3]
    assert view_breaks(np.stack([cam(0)])) == []
