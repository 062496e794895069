"""PCM on hand-made visibility: brute force, a naive reference, the fill rule, parameters."""

from __future__ import annotations

import itertools
import math
import struct
from pathlib import Path

import numpy as np
import pytest

from conmax3d.errors import UsageError
from conmax3d.registry import SELECTORS
from conmax3d.selectors.pcm import pcm_picks
from conmax3d.selectors.sfm import Visibility, _compact, has_complete_model, read_fused_vis


def visibility(sets: list[set[int]]) -> Visibility:
    raw = [sorted(s) for s in sets]
    return _compact(raw, np.array([bool(s) for s in sets]), "test", None)


def naive_pcm(sets: list[set[int]], pool: list[int], k: int) -> list[int]:
    """Algorithm 2, literally: add the frame with the most unseen points (ties: lowest)."""
    seen: set[int] = set()
    chosen: list[int] = []
    for _ in range(min(k, len(pool))):
        best, best_gain = None, 0
        for i in pool:
            if i not in chosen and len(sets[i] - seen) > best_gain:
                best, best_gain = i, len(sets[i] - seen)
        if best is None:
            break
        chosen.append(best)
        seen |= sets[best]
    return chosen


def random_sets(rng: np.random.Generator, n: int, universe: int) -> list[set[int]]:
    out = []
    for _ in range(n):
        size = int(rng.integers(0, universe // 2 + 1))
        out.append({int(x) for x in rng.choice(universe, size=size, replace=False)})
    return out


def test_pcm_matches_brute_force_bound_and_naive() -> None:
    rng = np.random.default_rng(0)
    for trial in range(60):
        n, universe, k = int(rng.integers(3, 8)), int(rng.integers(4, 20)), int(rng.integers(1, 5))
        sets = random_sets(rng, n, universe)
        pool = sorted(rng.choice(n, size=int(rng.integers(1, n + 1)), replace=False).tolist())
        picks, curve, _ = pcm_picks(visibility(sets), pool, k)
        greedy = [p.index for p in picks if not p.filled]
        assert greedy == naive_pcm(sets, pool, k), trial
        value = len(set().union(*(sets[i] for i in greedy)))
        m = min(k, len(pool))
        opt = max(len(set().union(*(sets[i] for i in c))) for c in itertools.combinations(pool, m))
        assert value >= (1 - 1 / math.e) * opt - 1e-9
        assert [p.gain for p in picks if not p.filled] == [
            len(sets[i] - set().union(*(sets[j] for j in greedy[:r]))) for r, i in enumerate(greedy)
        ]
        assert len(picks) == m and len({p.index for p in picks}) == m
        assert set(p.index for p in picks) <= set(pool)
        reach = len(set().union(*(sets[i] for i in pool)))
        if reach:
            assert curve[-1] == pytest.approx(1.0)
            assert picks[len(greedy) - 1].coverage == pytest.approx(value / reach)


def test_pcm_exact_small_case_and_fill() -> None:
    sets = [{0, 1}, {0, 1, 2, 3}, {3, 4}, set(), {1}, {0, 1, 2}, set()]
    picks, curve, steps = pcm_picks(visibility(sets), list(range(7)), 5)
    assert [p.index for p in picks[:2]] == [1, 2]
    assert [p.gain for p in picks[:2]] == [4, 1]
    assert curve == pytest.approx([0.8, 1.0])
    assert [s.item for s in steps] == [1, 2]
    # Filled: evenly spaced over the remaining pool [0, 3, 4, 5, 6] in input order.
    assert [p.index for p in picks[2:]] == [0, 4, 6]
    assert all(p.filled and p.gain == 0 and p.coverage == 1.0 for p in picks[2:])


def test_pcm_without_any_points_fills_uniformly() -> None:
    picks, curve, _ = pcm_picks(visibility([set()] * 9), list(range(9)), 3)
    assert [p.index for p in picks] == [0, 4, 8] and curve == []
    assert all(p.filled for p in picks)


def test_pcm_params_are_validated() -> None:
    with pytest.raises(UsageError, match="dense"):
        SELECTORS.create("pcm", dense="sometimes")
    with pytest.raises(UsageError, match="max_side"):
        SELECTORS.create("pcm", max_side=10)
    with pytest.raises(UsageError, match="bad parameters"):
        SELECTORS.create("pcm", colour=True)


def test_complete_model_detection(tmp_path: Path) -> None:
    assert not has_complete_model(None) and not has_complete_model(tmp_path / "nope")
    for stem in ("cameras", "points3D"):
        (tmp_path / f"{stem}.bin").write_bytes(b"")
    assert not has_complete_model(tmp_path)  # like the LLFF scenes: images.bin missing
    (tmp_path / "images.txt").write_text("")
    assert has_complete_model(tmp_path)


def test_read_fused_vis(tmp_path: Path) -> None:
    tracks = [[0, 2], [], [1, 2, 3]]
    blob = struct.pack("<Q", len(tracks))
    for t in tracks:
        blob += struct.pack("<I", len(t)) + struct.pack(f"<{len(t)}I", *t)
    (tmp_path / "fused.ply.vis").write_bytes(blob)
    got = read_fused_vis(tmp_path / "fused.ply.vis")
    assert [g.tolist() for g in got] == tracks


def test_dense_always_without_cuda_is_a_clear_error(tmp_path: Path) -> None:
    import pycolmap

    from conmax3d.errors import InputError
    from conmax3d.selectors.base import SelectContext
    from conmax3d.sources.base import FrameRecord, FrameSet
    from conmax3d.sources.imageio import read_rgb

    if pycolmap.has_cuda:
        pytest.skip("pycolmap has CUDA here")
    rec = [
        FrameRecord(f"f{i}.png", tmp_path / f"f{i}.png", tmp_path / f"f{i}.png") for i in range(3)
    ]
    frames = FrameSet("images", tmp_path, rec, (8, 8), read_rgb)
    with pytest.raises(InputError, match="needs pycolmap built with CUDA"):
        SELECTORS.create("pcm", dense="always").select(frames, 2, SelectContext())


def test_corrupt_model_falls_back_to_sfm_and_nothing_reconstructs(tmp_path: Path) -> None:
    from PIL import Image

    from conmax3d.selectors.base import SelectContext
    from conmax3d.sources.base import FrameRecord, FrameSet
    from conmax3d.sources.imageio import read_rgb

    model = tmp_path / "sparse" / "0"
    model.mkdir(parents=True)
    for stem in ("cameras", "images", "points3D"):
        (model / f"{stem}.bin").write_bytes(b"not a model")
    rng = np.random.default_rng(0)
    records = []
    for i in range(4):
        p = tmp_path / f"noise{i}.png"
        Image.fromarray(rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)).save(p)
        records.append(FrameRecord(p.name, p, p))
    frames = FrameSet("images", tmp_path, records, (64, 48), read_rgb, colmap_dir=model)
    res = SELECTORS.create("pcm", dense="never").select(
        frames, 2, SelectContext(workdir=tmp_path / "work")
    )
    assert any("could not read the COLMAP model" in w for w in res.warnings)
    assert res.stats["source"] == "sfm" and res.stats["registered"] == 0
    assert res.indices == [0, 3] and all(p.filled for p in res.picks)
    assert res.curve == [] and len(res.stats["unregistered"]) == 4
    assert len(list((tmp_path / "work" / "sfm").glob("*/done.json"))) == 1
