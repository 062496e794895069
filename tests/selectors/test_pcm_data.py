"""PCM end to end on real scenes: beer's own COLMAP model, and pycolmap SfM on fern."""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from conmax3d.cache import Cache
from conmax3d.registry import SELECTORS
from conmax3d.selectors.base import SelectContext
from conmax3d.sources import open_source
from conmax3d.sources.base import FrameRecord, FrameSet
from conmax3d.sources.imageio import read_rgb

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def data_root() -> Path:
    root = Path(os.environ.get("CONMAX3D_DATA", REPO.parent / "shared" / "data"))
    if not root.is_dir():
        pytest.skip(f"no test data at {root}")
    return root


@pytest.fixture(scope="module")
def sfm_cache(tmp_path_factory: pytest.TempPathFactory) -> Cache:
    """One cache for the module, so that fern's SfM runs once."""
    return Cache(tmp_path_factory.mktemp("pcm-cache"))


def folder_frames(
    images: Path, size: tuple[int, int], colmap_dir: Path | None, extra: tuple[Path, ...] = ()
) -> FrameSet:
    paths = sorted(p for p in images.iterdir() if p.suffix in (".png", ".jpg")) + list(extra)
    records = [FrameRecord(p.name, p, p) for p in paths]
    return FrameSet("images", images, records, size, read_rgb, colmap_dir=colmap_dir)


def naive_pcm(sets: list[set[int]], k: int) -> list[int]:
    seen: set[int] = set()
    chosen: list[int] = []
    for _ in range(k):
        gains = [len(s - seen) if i not in chosen else -1 for i, s in enumerate(sets)]
        best = int(np.argmax(gains))
        if gains[best] <= 0:
            break
        chosen.append(best)
        seen |= sets[best]
    return chosen


def test_pcm_on_beer_uses_its_colmap_model(data_root: Path, tmp_path: Path) -> None:
    import pycolmap

    beer = data_root / "handheld_yhuoyuh" / "beer"
    frames = open_source(beer)  # images_2/ and the full-resolution model of the originals
    assert frames.colmap_dir == beer / "sparse" / "0" and len(frames) == 71
    cache = Cache(tmp_path / "cache")
    res = SELECTORS.create("pcm").select(frames, 10, SelectContext(seed=0, cache=cache))
    assert res.stats["source"] == "colmap" and res.stats["registered"] == 71
    assert res.stats["unregistered"] == [] and res.warnings == []
    assert "sfm" not in res.timings and not (tmp_path / "cache" / "sfm").exists()
    # Independent reference: the model's point tracks, images matched by name.
    rec = pycolmap.Reconstruction(str(beer / "sparse" / "0"))
    index = {r.name: i for i, r in enumerate(frames.records)}
    sets: list[set[int]] = [set() for _ in frames.records]
    for pid, point in rec.points3D.items():
        for el in point.track.elements:
            sets[index[rec.images[el.image_id].name]].add(int(pid))
    assert res.stats["n_points"] == len(set().union(*sets)) == rec.num_points3D()
    assert res.indices == naive_pcm(sets, 10)
    covered = len(set().union(*(sets[i] for i in res.indices)))
    assert res.picks[-1].coverage == pytest.approx(covered / rec.num_points3D())
    assert res.curve is not None and res.curve[-1] == pytest.approx(1.0)
    assert np.all(np.diff(res.curve) > 0)


def test_pcm_on_fern_runs_sfm_once_then_reuses_it(data_root: Path, sfm_cache: Cache) -> None:
    fern = data_root / "nerf_llff_data" / "fern"
    frames = open_source(fern)
    assert len(frames) == 20 and frames.colmap_dir == fern / "sparse" / "0"
    cache = sfm_cache
    sel = SELECTORS.create("pcm", dense="never")
    t0 = time.perf_counter()
    first = sel.select(frames, 10, SelectContext(seed=0, cache=cache))
    t_first = time.perf_counter() - t0
    # fern's sparse/0 has no images.bin, so the points come from SfM on the frames.
    assert first.stats["source"] == "sfm" and first.stats["cached"] is False
    assert first.stats["registered"] >= 18 and first.stats["n_points"] > 500
    assert len(first.indices) == 10 and not any(p.filled for p in first.picks)
    gains = [p.gain for p in first.picks]
    assert gains == sorted(gains, reverse=True) and gains[-1] > 0
    workspaces = list((cache.root / "sfm").iterdir())
    assert len(workspaces) == 1 and (workspaces[0] / "done.json").is_file()
    t0 = time.perf_counter()
    second = sel.select(frames, 10, SelectContext(seed=0, cache=cache))
    t_second = time.perf_counter() - t0
    assert second.stats["cached"] is True and second.indices == first.indices
    assert t_second < t_first / 3
    print(f"fern SfM {first.timings['sfm']:.1f} s; cached run {t_second:.2f} s")


def test_pcm_reports_frames_sfm_cannot_register(data_root: Path, tmp_path: Path) -> None:
    fern = data_root / "nerf_llff_data" / "fern"
    noise = tmp_path / "zz_noise.png"
    rng = np.random.default_rng(0)
    Image.fromarray(rng.integers(0, 256, (378, 504, 3), dtype=np.uint8)).save(noise)
    frames = folder_frames(fern / "images_8", (504, 378), None, extra=(noise,))
    # No cache: the workspace is temporary and removed afterwards.
    res = SELECTORS.create("pcm", dense="never").select(
        frames, 25, SelectContext(seed=0, workdir=None)
    )
    assert "zz_noise.png" in res.stats["unregistered"]
    assert any("zz_noise.png" in w and "see no 3D points" in w for w in res.warnings)
    assert len(res.indices) == 21  # the whole pool, the unregistered frames filled last
    filled = [p.index for p in res.picks if p.filled]
    assert 20 in filled and all(p.gain == 0 for p in res.picks if p.filled)


@pytest.mark.parametrize("method", ["random", "uniform", "fvs", "thumbnail", "sharpness", "pcm"])
def test_every_baseline_on_fern(method: str, data_root: Path, sfm_cache: Cache) -> None:
    frames = open_source(data_root / "nerf_llff_data" / "fern")
    res = SELECTORS.create(method).select(frames, 10, SelectContext(seed=0, cache=sfm_cache))
    assert len(set(res.indices)) == 10 and all(0 <= i < 20 for i in res.indices)
    again = SELECTORS.create(method).select(frames, 10, SelectContext(seed=0, cache=sfm_cache))
    assert again.indices == res.indices


@pytest.mark.gpu
@pytest.mark.slow
def test_pcm_dense_on_fern(data_root: Path, sfm_cache: Cache) -> None:
    import pycolmap

    if not pycolmap.has_cuda:
        pytest.skip("dense reconstruction needs pycolmap built with CUDA")
    frames = open_source(data_root / "nerf_llff_data" / "fern")
    sparse = SELECTORS.create("pcm", dense="never").select(
        frames, 10, SelectContext(seed=0, cache=sfm_cache)
    )
    dense = SELECTORS.create("pcm", dense="always").select(
        frames, 10, SelectContext(seed=0, cache=sfm_cache)
    )
    assert dense.stats["source"] == "dense" and "dense" in dense.timings
    assert dense.stats["n_points"] > sparse.stats["n_points"]
    assert len(set(dense.indices)) == 10 and not any(p.filled for p in dense.picks)
