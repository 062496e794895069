"""``conmax3d`` (formerly ``conmax3d-view``, the default): order detection, the unordered
fallback, terms per pick, the concept cap, its names."""

import numpy as np
import pytest

import conmax3d
from conmax3d.coverage.spread import appearance_descriptors
from conmax3d.errors import UsageError
from conmax3d.outputs.selection import selection_document
from conmax3d.selectors.conmax3d import (
    ConMax3D,
    capped_min_cluster_size,
    eligible_segments,
    is_ordered,
    viewpoint_geometry,
)


def _walk(n: int, seed: int = 0, pause: int = 0) -> np.ndarray:
    """Grey crops of a random texture, the window moving 2 px a frame (a pan)."""
    from scipy import ndimage

    rng = np.random.default_rng(seed)
    # Fine texture: at sigma 5 phase correlation read 2 px steps as 0.07 px.
    tex = ndimage.gaussian_filter(rng.random((48, 48 + 2 * n + 8)), 2.0)
    crops = [tex[:, 2 * i : 2 * i + 48] for i in range(n)]
    if pause:
        crops = crops[: n // 2] + [crops[n // 2]] * pause + crops[n // 2 :]
    return np.stack(crops).astype(np.float32)


def test_the_default_name_is_the_view_objective_and_its_former_name_an_alias():
    from conmax3d.pipeline.select import select
    from conmax3d.registry import SELECTORS
    from conmax3d.selectors.conmax3d_concepts import ConMax3DConcepts

    assert SELECTORS.get("conmax3d") is ConMax3D
    assert SELECTORS.get("conmax3d-view") is ConMax3D
    assert SELECTORS.get("conmax3d-concepts") is ConMax3DConcepts
    assert SELECTORS.aliases()["conmax3d-view"] == "conmax3d"
    assert "conmax3d-view" not in SELECTORS.names() and "conmax3d-view" in SELECTORS
    # What ran is named by the selector, whichever name built it.
    assert SELECTORS.create("conmax3d-view").name == "conmax3d"
    assert ConMax3D().motion == "keyframe" and ConMax3DConcepts().name == "conmax3d-concepts"
    assert select.__kwdefaults__["method"] == "conmax3d"


def test_the_import_the_readme_showed_still_gives_the_default():
    from conmax3d.selectors.conmax3d_view import ConMax3DView

    assert ConMax3DView is ConMax3D


def test_capped_min_cluster_size():
    assert capped_min_cluster_size(20, 16) == 5
    assert capped_min_cluster_size(60, 16) == 15
    assert capped_min_cluster_size(706, 16) == 16
    assert capped_min_cluster_size(5, 16) == 2


def test_capture_order_is_detected_and_a_shuffle_falls_back_to_appearance():
    t = _walk(40)
    rgb = np.repeat(t[..., None], 3, axis=3)
    assert is_ordered(appearance_descriptors(rgb))
    geo = viewpoint_geometry(t, order="auto", duplicate=0.25)
    assert geo.ordered
    # cumulative motion: about 2 px of 48 per step, so distances grow with the frame gap
    assert geo.dist[0, 39] > geo.dist[0, 20] > geo.dist[0, 1] > 0
    perm = np.random.default_rng(1).permutation(40)
    shuffled = viewpoint_geometry(t[perm], order="auto", duplicate=0.25)
    assert not shuffled.ordered
    # the appearance distance still ranks true neighbours nearest
    inv = np.argsort(perm)
    d = shuffled.dist[np.ix_(inv, inv)]
    assert d[0, 1] < d[0, 20]


def test_a_pause_is_one_duplicate_group_in_both_orders():
    t = _walk(30, pause=15)
    for order in ("capture", "none"):
        geo = viewpoint_geometry(t, order=order, duplicate=0.25)
        pause = geo.groups[15:31]
        assert len(np.unique(pause)) == 1, order
        assert geo.weights[15:31].sum() <= 2.5 * np.median(geo.weights)


def test_selector_records_terms_and_params(synthetic_scene, tmp_path):
    sel = conmax3d.select(
        synthetic_scene,
        4,
        method="conmax3d",
        params={"embedder": "color", "dims": 4},
        cache_dir=tmp_path,
    )
    r = sel.result
    assert r.method == "conmax3d"
    assert len(r.picks) == 4 and len(set(r.indices)) == 4
    assert {"concepts", "viewpoint"} <= set(r.picks[0].term_gains)
    assert all(p.term in {"concepts", "viewpoint", None} for p in r.picks)
    assert r.params["view"] == 1.0 and r.params["concept_cap"] == 16
    assert r.stats["viewpoint_distance"] in {"keyframe image motion", "appearance"}
    data = selection_document(sel)
    assert data["picks"][0]["term"] in {"concepts", "viewpoint"}
    assert set(data["picks"][0]["term_gains"]) == {"concepts", "viewpoint"}


def test_view_weight_zero_is_concepts_with_the_cap(synthetic_scene, tmp_path):
    params = {"embedder": "color", "dims": 4}
    a = conmax3d.select(
        synthetic_scene,
        3,
        method=ConMax3D(view=0.0, duplicate=0.0, **params),
        cache_dir=tmp_path,
    )
    b = conmax3d.select(
        synthetic_scene,
        3,
        method="conmax3d-concepts",
        params={**params, "min_cluster_size": 3},
        cache_dir=tmp_path,
    )
    assert a.indices == b.indices


def test_a_cycled_stretch_adds_no_motion_weight_or_segment_with_revisits():
    # Three frames 2 px apart (a stretch spanning 4 px of 48, past the keyframe reset)
    # cycled through six times after frame 14, as the bench's pause variant does.
    from conmax3d.selectors.conmax3d import motion_coordinate
    from conmax3d.selectors.motion import motion_segments

    t = _walk(30)
    cycled = np.concatenate([t[:15], np.tile(t[12:15], (6, 1, 1)), t[15:]])
    copies = slice(15, 33)
    geo = viewpoint_geometry(cycled, order="capture", duplicate=0.25)
    plain = viewpoint_geometry(
        cycled,
        order="capture",
        duplicate=0.25,
        coordinate_of=lambda th: motion_coordinate(th, "keyframe", revisit=0.0),
    )
    assert geo.coordinate is not None and plain.coordinate is not None
    clean = viewpoint_geometry(t, order="capture", duplicate=0.25).coordinate
    assert clean is not None
    # with revisits the copies add nothing: the extent is the clean walk's
    assert geo.coordinate[-1] == pytest.approx(clean[-1], rel=0.02)
    assert plain.coordinate[-1] > 1.3 * clean[-1]
    # all the copies together weigh half a step (the last one's way on to frame 15)
    step = np.median(geo.weights)
    assert geo.weights[copies].sum() <= 0.55 * step
    assert plain.weights[copies].sum() > 5 * step
    # the copies share the segment of the frames they repeat, so they cost no extra pick
    seg_of = np.empty(len(cycled), int)
    for g, seg in enumerate(motion_segments(geo.from_first(), 6)):
        seg_of[seg] = g
    assert len(np.unique(seg_of[12:33])) <= 2
    with pytest.raises(UsageError, match="revisit"):
        ConMax3D(revisit=-0.1)


def test_bad_parameters_are_one_line_errors():
    with pytest.raises(UsageError, match="order"):
        ConMax3D(order="sideways")
    with pytest.raises(UsageError, match="view"):
        ConMax3D(view=-1.0)


@pytest.mark.parametrize("spacing", ["segments", "free"])
def test_spacing_picks_k_distinct_frames_and_segments_spread_them(
    synthetic_scene, tmp_path, spacing
):
    from conmax3d.features.frame_quality import measure_frames
    from conmax3d.selectors.motion import motion_segments
    from conmax3d.sources import open_source

    sel = conmax3d.select(
        synthetic_scene,
        4,
        method=ConMax3D(spacing=spacing, embedder="color", dims=4),
        cache_dir=tmp_path,
    )
    assert len(set(sel.indices)) == 4
    if spacing == "segments":
        frames = open_source(synthetic_scene)
        geo = viewpoint_geometry(
            measure_frames(frames, range(len(frames))).thumbs, order="auto", duplicate=0.25
        )
        if geo.ordered:
            segs = motion_segments(geo.dist[0], 4)
            owner = {i: g for g, s in enumerate(segs) for i in s}
            assert len({owner[i] for i in sel.indices}) == 4


def test_segment_cores_keep_the_middle_of_each_segment():
    from conmax3d.selectors.motion import segment_cores

    even = np.arange(10.0)
    segs = [[0, 1, 2, 3, 4], [5, 6, 7, 8, 9]]
    assert np.flatnonzero(segment_cores(even, segs, 0.5)).tolist() == [1, 2, 3, 6, 7, 8]
    assert np.flatnonzero(segment_cores(even, segs, 0.01)).tolist() == [2, 7]
    assert segment_cores(even, segs, 1.0).all()
    # No frame in the middle: the one nearest the centre stays (ties: the first).
    lopsided = np.array([0.0, 0.1, 0.2, 5.0])
    assert np.flatnonzero(segment_cores(lopsided, [[0, 1, 2, 3]], 0.5)).tolist() == [2]
    assert np.flatnonzero(segment_cores(np.zeros(3), [[0, 1, 2]], 0.5)).tolist() == [0, 1, 2]
    # With quality levels, a worse frame in the middle gives way to the best level's frames.
    # With quality levels: the middle's best level; a middle of bad frames (level 0) gives
    # way to the segment's best frames, a slightly worse middle (level 1) does not.
    levels = np.array([2, 2, 0, 1, 2, 2, 2, 2, 2, 2])
    assert np.flatnonzero(segment_cores(even, segs, 0.5, levels)).tolist() == [1, 6, 7, 8]
    levels = np.array([2, 0, 0, 0, 2, 1, 1, 1, 1, 2])
    assert np.flatnonzero(segment_cores(even, segs, 0.5, levels)).tolist() == [0, 4, 6, 7, 8]
    levels = np.zeros(10, dtype=int)
    assert np.flatnonzero(segment_cores(even, segs, 0.5, levels)).tolist() == [1, 2, 3, 6, 7, 8]
    with pytest.raises(UsageError, match="core"):
        ConMax3D(core=0.0)
    with pytest.raises(UsageError, match="core"):
        ConMax3D(core=1.5)


def test_core_takes_each_pick_from_the_middle_of_its_segment(synthetic_scene, tmp_path):
    from conmax3d.features.frame_quality import measure_frames
    from conmax3d.selectors.motion import motion_segments, segment_cores
    from conmax3d.sources import open_source

    frames = open_source(synthetic_scene)
    geo = viewpoint_geometry(
        measure_frames(frames, range(len(frames))).thumbs, order="capture", duplicate=0.25
    )
    method = ConMax3D(order="capture", core=0.3, quality=False, embedder="color", dims=4)
    sel = conmax3d.select(synthetic_scene, 4, method=method, cache_dir=tmp_path)
    segs = motion_segments(geo.from_first(), 4)
    keep = segment_cores(geo.from_first(), segs, 0.3)
    assert len(set(sel.indices)) == 4 and all(keep[i] for i in sel.indices)
    assert not keep.all()  # the constraint is not empty on this scene


def test_another_k_from_a_warm_cache_decodes_no_frame(synthetic_scene, tmp_path, monkeypatch):
    from conmax3d.sources.base import FrameSet

    params = {"embedder": "color", "dims": 4}
    first = conmax3d.select(synthetic_scene, 3, params=params, cache_dir=tmp_path)
    assert (tmp_path / "view_motion").is_dir() or first.result.stats["viewpoint_distance"] == (
        "appearance"
    )

    def no_decode(self, index):
        raise AssertionError(f"frame {index} was decoded again")

    monkeypatch.setattr(FrameSet, "load", no_decode)
    warm = conmax3d.select(synthetic_scene, 3, params=params, cache_dir=tmp_path)
    assert warm.indices == first.indices
    more = conmax3d.select(synthetic_scene, 5, params=params, cache_dir=tmp_path)
    assert len(set(more.indices)) == 5


def test_a_cold_run_decodes_each_frame_once(synthetic_scene, tmp_path, monkeypatch):
    """The segmenting pass stores the frame measures, so the quality term decodes nothing."""
    from collections import Counter

    from conmax3d.parallel import LocalExecutor
    from conmax3d.sources import open_source
    from conmax3d.sources.base import FrameSet

    params = {"embedder": "color", "dims": 4}
    n = len(open_source(synthetic_scene))
    loads: Counter[int] = Counter()
    load = FrameSet.load

    def counted(self, index):
        loads[index] += 1
        return load(self, index)

    monkeypatch.setattr(FrameSet, "load", counted)
    sel = conmax3d.select(
        synthetic_scene, 3, params=params, cache_dir=tmp_path, executor=LocalExecutor(workers=1)
    )
    assert sorted(loads) == list(range(n))
    assert set(loads.values()) == {1}
    # Without a cache the quality term measures the frames itself: the same picks.
    monkeypatch.setattr(FrameSet, "load", load)
    plain = conmax3d.select(synthetic_scene, 3, params=params, use_cache=False)
    assert sel.indices == plain.indices
    assert [p.term_gains for p in sel.result.picks] == [p.term_gains for p in plain.result.picks]


def test_order_detection_on_a_sample_of_a_long_capture(monkeypatch):
    import conmax3d.selectors.conmax3d as view

    t = _walk(60)
    desc = appearance_descriptors(t)
    perm = np.random.default_rng(2).permutation(60)
    exact = (is_ordered(desc), is_ordered(desc[perm]))
    assert exact == (True, False)
    monkeypatch.setattr(view, "ORDER_SAMPLE", 20)  # 60 frames: the sampled branch
    assert (is_ordered(desc), is_ordered(desc[perm])) == exact


def test_capture_order_geometry_keeps_no_square_matrix():
    geo = viewpoint_geometry(_walk(40), order="capture", duplicate=0.25)
    assert geo.appearance is None and geo.coordinate is not None
    assert geo.coordinate.shape == (40,)
    # the neighbours and the distances to the first frame read from the coordinate
    assert np.array_equal(geo.from_first(), geo.dist[0])
    assert np.array_equal(
        np.stack(geo.neighbours(9)), np.argsort(geo.dist, axis=1, kind="stable")[:, :9]
    )


def test_index_share_spaces_the_segments_by_frame_count():
    from conmax3d.selectors.motion import motion_segments

    t = _walk(30, pause=15)
    plain = viewpoint_geometry(t, order="capture", duplicate=0.25)
    blended = viewpoint_geometry(t, order="capture", duplicate=0.25, index_share=1.0)
    # the pause stays one near-duplicate group, and weighs no more than before
    assert len(np.unique(blended.groups[15:31])) == 1
    assert blended.weights[15:31].sum() <= 2.5 * np.median(blended.weights)
    assert plain.coordinate is not None and blended.coordinate is not None
    segs = motion_segments(blended.from_first(), 5)
    sizes = [len([i for i in s if not 15 < i <= 30]) for s in segs]  # moving frames
    assert max(sizes) - min(sizes) <= 1
    with pytest.raises(UsageError, match="index_share"):
        ConMax3D(index_share=1.5)
    from conmax3d.selectors.conmax3d import _distance_name

    assert _distance_name(True, "keyframe", 0.0) == "keyframe image motion"
    assert (
        _distance_name(True, "keyframe", 0.5) == "keyframe image motion + frames that moved (0.5)"
    )
    assert _distance_name(False, "keyframe", 0.5) == "appearance"


def test_a_frame_decoded_again_keeps_its_cached_measures(synthetic_scene, tmp_path, monkeypatch):
    """New embeddings decode every frame again, but the measures stay as they were."""
    from conmax3d.features import frame_quality
    from conmax3d.parallel import LocalExecutor
    from conmax3d.sources import open_source
    from conmax3d.sources.base import FrameSet

    run = {"cache_dir": tmp_path, "executor": LocalExecutor(workers=1)}
    first = conmax3d.select(synthetic_scene, 3, params={"embedder": "color", "dims": 4}, **run)
    stored: list[int] = []
    store = frame_quality.store_measures

    def counted(cache, frames, i, image, side):
        stored.append(i)
        return store(cache, frames, i, image, side)

    monkeypatch.setattr(frame_quality, "store_measures", counted)
    loads: list[int] = []
    load = FrameSet.load

    def counted_load(self, index):
        loads.append(index)
        return load(self, index)

    monkeypatch.setattr(FrameSet, "load", counted_load)
    new = {"embedder": "color", "embedder_params": {"color_bins": 4}, "dims": 4}
    again = conmax3d.select(synthetic_scene, 3, params=new, **run)
    assert sorted(loads) == list(range(len(open_source(synthetic_scene))))
    assert stored == []
    assert again.result.stats["quality_median"] == first.result.stats["quality_median"]


def test_eligible_segments_exact():
    m = np.arange(8.0)
    eligible = np.array([True, True, True, False, True, True, True, True])
    segments, groups = eligible_segments(m, 2, eligible)
    # Cut among frames 0-2 and 4-7 alone; frame 3 joins the segment of frame 2 before it.
    assert segments == [[0, 1, 2], [4, 5, 6, 7]]
    assert groups.tolist() == [0, 0, 0, 0, 1, 1, 1, 1]
    segments, groups = eligible_segments(m, 2, np.array([False] + [True] * 7))
    assert segments == [[1, 2, 3], [4, 5, 6, 7]] and groups.tolist() == [0] * 4 + [1] * 4
    segments, _ = eligible_segments(m, 2, None)
    assert segments == [[0, 1, 2, 3], [4, 5, 6, 7]]


def test_a_blurred_frame_beside_a_sharp_one_is_never_picked(synthetic_scene, tmp_path):
    """Half the frames blurred: every term may only pick a frame no sharp neighbour outshines."""
    from PIL import Image
    from scipy import ndimage

    names = sorted(p for p in synthetic_scene.iterdir() if p.suffix == ".png")
    rng = np.random.default_rng(0)
    blurred = set(rng.choice(len(names), len(names) // 2, replace=False).tolist())
    pool = tmp_path / "pool"
    pool.mkdir()
    for i, p in enumerate(names):
        img = np.asarray(Image.open(p).convert("RGB"))
        if i in blurred:
            img = ndimage.gaussian_filter(img, (3, 3, 0))
        Image.fromarray(img).save(pool / p.name)
    for k in (4, 6):  # 6 sharp frames of 12
        method = ConMax3D(embedder="color", dims=4)
        sel = conmax3d.select(pool, k, method=method, cache_dir=tmp_path / "cache")
        assert not blurred & set(sel.indices), (k, sel.indices, sorted(blurred))
