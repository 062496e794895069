"""Registration check and repair: exact bridging, and real SfM on a scene with a stray frame."""

from __future__ import annotations

import shutil

import pytest

from conmax3d.selectors.registration import (
    bridge_frames,
    check_registration,
    ensure_registrable,
)


def test_bridge_frames_goes_halfway_to_the_nearest_registered_pick():
    pool = list(range(20))
    picks = [0, 5, 10, 19]
    # 19 is stray: nearest registered pick is 10, halfway 14.
    assert bridge_frames(picks, [True, True, True, False], pool) == {19: 14}
    # Two strays next to each other bridge to different frames; an adjacent one needs none.
    assert bridge_frames([3, 4, 12], [True, False, False], pool) == {12: 7}
    # No registered pick: towards the middle pick.
    assert bridge_frames([0, 10, 19], [False, False, False], pool) == {0: 5, 19: 14}


def test_bridge_frames_follows_the_pool_order():
    pool = [2, 4, 6, 8, 10]
    assert bridge_frames([2, 10], [True, False], pool) == {10: 6}


@pytest.fixture(scope="module")
def fern_with_a_stray(shared_data, tmp_path_factory):
    """Six fern frames and one horns frame (same size): the horns frame cannot register."""
    folder = tmp_path_factory.mktemp("stray")
    fern = sorted((shared_data / "nerf_llff_data" / "fern" / "images_8").iterdir())
    horns = sorted((shared_data / "nerf_llff_data" / "horns" / "images_8").iterdir())
    for i, src in enumerate(fern[:14:2]):
        shutil.copy(src, folder / f"a{i:02d}.png")
    shutil.copy(horns[0], folder / "z_horns.png")
    from conmax3d.sources import open_source

    return open_source(folder)


@pytest.mark.slow
def test_stray_frame_is_reported_then_swapped(fern_with_a_stray, tmp_path):
    frames = fern_with_a_stray
    n = len(frames)
    picks = [0, 2, 4, n - 1]  # three fern frames and the horns frame
    chk = check_registration(frames, picks, tmp_path)
    assert chk.unregistered == [n - 1] and chk.fraction == 0.75
    assert chk.model_sizes[0] == 3
    # No margin: the stray is swapped for the frame halfway to its nearest registered pick.
    rep = ensure_registrable(frames, picks, list(range(n)), tmp_path, margin=0)
    assert rep.swapped == [(n - 1, (4 + n - 1) // 2)] and not rep.added
    assert rep.final.fraction == 1.0 and len(rep.picks) == len(picks) == rep.budget
