"""The ray executor on a local Ray instance (2 CPUs): same results and records as local,
worker deaths retried by Ray or named in a one-line error. Marked ``ray``."""

from __future__ import annotations

import json
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

ray = pytest.importorskip("ray")
import dying_segmenter  # noqa: E402
from dying_segmenter import DyingSegmenter  # noqa: E402

from conmax3d.bench.harness.run import BenchConfig, run_bench  # noqa: E402
from conmax3d.bench.splat.base import ReconScene, Reconstruction, TrainContext  # noqa: E402
from conmax3d.cache import Cache  # noqa: E402
from conmax3d.errors import ConMax3DError  # noqa: E402
from conmax3d.features.embedders.color import ColorEmbedder  # noqa: E402
from conmax3d.features.segmenters.classical import FelzenszwalbSegmenter  # noqa: E402
from conmax3d.features.segments import compute_segments  # noqa: E402
from conmax3d.parallel import LocalExecutor, RayExecutor, WorkerError  # noqa: E402
from conmax3d.sources import open_source  # noqa: E402

pytestmark = pytest.mark.ray


@pytest.fixture(scope="module", autouse=True)
def local_ray():
    from ray import cloudpickle

    # Ray workers cannot import test modules by name: ship their classes by value.
    cloudpickle.register_pickle_by_value(dying_segmenter)
    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


def _double(shared: int, item: int) -> int:
    return shared * item


def _bad(shared: Any, item: int) -> int:
    if item == 2:
        raise ConMax3DError("item 2 is bad")
    return item


def test_map_returns_every_result_and_task_errors_propagate():
    got: dict[int, int] = {}
    RayExecutor().map(_double, 3, list(range(7)), on_result=lambda p, r: got.__setitem__(p, r))
    assert got == {i: 3 * i for i in range(7)}
    with pytest.raises(ConMax3DError, match="item 2 is bad"):
        RayExecutor().map(_bad, None, list(range(4)), on_result=lambda p, r: None)


@pytest.fixture(scope="module")
def frames(tmp_path_factory):
    from conmax3d.sources.synthetic import make_synthetic_scene

    scene = make_synthetic_scene(tmp_path_factory.mktemp("syn"), n_frames=8, seed=0)
    return open_source(scene, long_side=96)


def _table(frames, seg, cache, executor):
    return compute_segments(frames, seg, ColorEmbedder(), cache=cache, executor=executor)


def _same(a, b):
    for name in ("frame", "area", "bbox", "bits", "embeddings", "thumbs"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def test_ray_writes_the_same_cache_and_table_as_local(frames, tmp_path):
    local = _table(frames, FelzenszwalbSegmenter(), Cache(tmp_path / "a"), LocalExecutor(1))
    remote = _table(frames, FelzenszwalbSegmenter(), Cache(tmp_path / "b"), RayExecutor())
    _same(local, remote)
    names = sorted(p.relative_to(tmp_path / "a") for p in (tmp_path / "a").rglob("*.npz"))
    assert names == sorted(p.relative_to(tmp_path / "b") for p in (tmp_path / "b").rglob("*.npz"))


def test_a_killed_ray_worker_is_retried(frames, tmp_path):
    (tmp_path / "d").mkdir()
    target = int(frames.load(3).astype(np.int64).sum())
    seg = DyingSegmenter(die_on=target, marker_dir=str(tmp_path / "d"), times=1)
    got = _table(frames, seg, Cache(tmp_path / "c"), RayExecutor(retries=2))
    assert len(os.listdir(tmp_path / "d")) == 1
    _same(got, _table(frames, FelzenszwalbSegmenter(), None, LocalExecutor(1)))


def test_a_frame_killing_every_ray_worker_fails_naming_it(frames, tmp_path):
    (tmp_path / "d").mkdir()
    target = int(frames.load(2).astype(np.int64).sum())
    seg = DyingSegmenter(die_on=target, marker_dir=str(tmp_path / "d"), times=99)
    with pytest.raises(WorkerError) as exc:
        _table(frames, seg, Cache(tmp_path / "c"), RayExecutor(retries=1))
    msg = str(exc.value)
    assert frames.records[2].name in msg and "\n" not in msg
    for p in (tmp_path / "c").rglob("*.npz"):
        with np.load(p) as z:
            _ = [z[k] for k in z.files]


@dataclass
class MeanImage:
    """Renders the mean training image at every test camera (a trivial real backend)."""

    name: str = "mean-image"

    def fit_render(self, scene: ReconScene, ctx: TrainContext) -> Reconstruction:
        mean = scene.train_images.astype(np.float32).mean(axis=0) / 255.0
        mean = np.clip(mean + 0.01 * ctx.seed, 0, 1)
        renders = np.repeat(mean[None], len(scene.test_c2w), axis=0)
        return Reconstruction(renders=renders, stats={"pid": 0}, timings={"train": 0.0})

    def params(self) -> dict[str, Any]:
        return {}


def _records(root: Path) -> dict[str, Any]:
    out = {}
    for p in sorted(root.rglob("metrics.json")):
        m = json.loads(p.read_text())
        out[str(p.parent.relative_to(root))] = (m["mean"], [r["psnr"] for r in m["per_view"]])
    return out


def test_bench_on_ray_writes_the_records_of_a_local_bench(tmp_path):
    data = Path(__file__).resolve().parents[2].parent / "shared" / "data"
    data = Path(os.environ.get("CONMAX3D_DATA", data))
    if not (data / "nerf_llff_data" / "fern").is_dir():
        pytest.skip("real data not found")
    cfg = BenchConfig(
        scenes=["nerf_llff_data/fern"],
        methods=["uniform", "random"],
        ks=[3],
        seeds=[0],
        trainer_seeds=[0, 1],
        backend="mean-image",
        long_side=48,
        select_long_side=126,
        data_dir=str(data),
        lpips=[],
        cache_dir=str(tmp_path / "cache"),
    )
    run_bench(cfg, tmp_path / "local", backend=MeanImage())
    run_bench(cfg, tmp_path / "ray", backend=MeanImage(), executor=RayExecutor())
    local, remote = _records(tmp_path / "local"), _records(tmp_path / "ray")
    assert len(local) == 4 and local == remote
