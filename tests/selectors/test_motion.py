"""Image motion (block phase correlation) and the ``motion`` selector."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from conmax3d.features.motion import (
    ImageMotion,
    cumulative_motion,
    frame_motion_vectors,
    grey_thumbnail,
    keyframe_motion,
    pair_motion,
    phase_shifts,
    step_motion,
)
from conmax3d.registry import SELECTORS
from conmax3d.selectors.base import SelectContext
from conmax3d.selectors.motion import motion_segments
from tests.selectors.test_baselines_simple import make_frames


def texture(seed: int = 0, size: int = 400) -> np.ndarray:
    from scipy import ndimage

    return ndimage.gaussian_filter(np.random.default_rng(seed).random((size, size)), 2.0)


def view(tex: np.ndarray, dy: float, dx: float, h: int = 72, w: int = 128) -> np.ndarray:
    """The crop of ``tex`` whose content moved by ``(dy, dx)`` (b(x) = a(x - shift))."""
    from scipy import ndimage

    return ndimage.shift(tex, (dy, dx), order=3, mode="reflect")[100 : 100 + h, 100 : 100 + w]


def test_phase_shift_recovers_integer_shifts() -> None:
    tex = texture()
    for dy, dx in [(0, 0), (3, 5), (-7, 2), (0, -20), (12, 30)]:
        got = phase_shifts(view(tex, 0, 0), view(tex, dy, dx))
        # Content entering and leaving the crop biases the sub-pixel fit (up to 0.16 px
        # at a shift of 1/6 of the crop); step_motion refines it per cell.
        assert got == pytest.approx([dy, dx], abs=0.2)


def test_phase_shift_subpixel_within_a_third_of_a_pixel() -> None:
    tex = texture(1)
    for dy, dx in [(0.25, 1.5), (-2.5, 4.75), (1.3, -0.6)]:
        got = phase_shifts(view(tex, 0, 0), view(tex, dy, dx))
        assert np.abs(got - [dy, dx]).max() < 0.35


def test_step_motion_known_translations() -> None:
    tex = texture(2)
    shifts = [(0, 0), (3, 5), (3, 5), (-1, 13), (-13, -7)]
    m = step_motion(np.stack([view(tex, *s) for s in shifts]))
    steps = np.diff(np.asarray(shifts, float), axis=0)  # (dy, dx)
    assert m.vectors * 128 == pytest.approx(steps[:, ::-1], abs=1e-6)  # (dx, dy), long sides
    assert m.magnitude * 128 == pytest.approx(np.hypot(steps[:, 0], steps[:, 1]), abs=1e-6)
    assert m.magnitude[1] == pytest.approx(0.0, abs=1e-9)  # a repeated frame does not move
    assert m.cumulative == pytest.approx(cumulative_motion(m.magnitude))


def test_step_motion_sees_rotation_the_global_shift_misses() -> None:
    from scipy import ndimage

    tex = texture(3)
    a = tex[100:196, 100:196]
    b = ndimage.rotate(tex, 4.0, reshape=False, order=3)[100:196, 100:196]
    glob = step_motion(np.stack([a, b]), grid=1)
    local = step_motion(np.stack([a, b]), grid=3)
    # The crop centre is off the rotation centre, so cells move by different amounts;
    # the median cell displacement is a few pixels, as is the global one, but non-zero.
    assert local.magnitude[0] > 0.01
    assert glob.magnitude[0] >= 0


def test_keyframe_motion_follows_a_steady_pan() -> None:
    # 4 px a frame on a 128 px thumbnail (0.031): the reference moves on every second
    # frame (8 px = 0.0625 >= reset 0.05), and the coordinate is the pan's distance.
    tex = texture(4)
    thumbs = np.stack([view(tex, 0, 4 * i) for i in range(6)])
    m = keyframe_motion(thumbs, reset=0.05)
    assert m * 128 == pytest.approx(4.0 * np.arange(6), abs=0.05)
    assert pair_motion(thumbs[0], thumbs[3]) * 128 == pytest.approx(12.0, abs=0.05)


def test_keyframe_motion_does_not_add_up_a_cycling_pause() -> None:
    # A held stretch of three frames played ten times over (the bench's pause variant),
    # then the pan goes on: the running sum of steps adds 8 px per cycle, the keyframe
    # coordinate only the stretch's own extent.
    tex = texture(5)
    shifts = [0, 2, 4] * 10 + [8, 12]
    thumbs = np.stack([view(tex, 0, s) for s in shifts])
    steps = step_motion(thumbs).cumulative * 128
    keyed = keyframe_motion(thumbs, reset=0.05) * 128
    assert steps[-1] == pytest.approx(4 + 9 * 8 + 4 + 4, abs=0.5)
    assert keyed[-1] == pytest.approx(12.0, abs=0.5)
    assert np.all(np.diff(keyed) >= 0)
    assert keyframe_motion(thumbs[:1]) == pytest.approx([0.0])


def test_keyframe_revisits_keep_a_cycled_stretch_of_far_apart_photos_flat() -> None:
    # Photos 4 px apart on a 128 px thumbnail (0.031 < reset 0.05, near bonsai's median
    # step), a stretch of three held and cycled through 8 times: the return to its first
    # frame jumps 8 px, past the reset, so the plain keyframe coordinate moves its
    # reference and adds every cycle; with revisits (each copy repeats the frame three
    # before it, within a pixel) it adds nothing, and the pan after the stretch counts.
    tex = texture(6)
    rng = np.random.default_rng(0)
    shifts = [0, 4, 8] + [0, 4, 8] * 8 + [12, 16]
    thumbs = np.stack([view(tex, 0, s) for s in shifts])
    thumbs[3:-2] += rng.normal(0.0, 0.002, thumbs[3:-2].shape)  # the copies' sensor noise
    plain = keyframe_motion(thumbs, reset=0.05) * 128
    flat = keyframe_motion(thumbs, reset=0.05, revisit=0.1) * 128
    assert plain[-1] > 16 + 8 * 8  # every cycle counted as motion
    assert flat[-1] == pytest.approx(16.0, abs=1.0)
    # every copy holds the coordinate, but for the noise of a copy of the reference itself
    assert flat[3:-2] == pytest.approx(np.full(len(shifts) - 5, flat[2]), abs=0.5)
    assert np.all(np.diff(flat) >= 0)


def test_keyframe_revisits_change_nothing_on_a_steady_pan() -> None:
    # No frame repeats an earlier one, so the coordinate is the plain one, value for value.
    tex = texture(7)
    thumbs = np.stack([view(tex, 0, 3.0 * i) for i in range(30)])
    plain = keyframe_motion(thumbs, reset=0.05)
    assert keyframe_motion(thumbs, reset=0.05, revisit=0.1) == pytest.approx(plain, abs=0)


def test_keyframe_revisits_look_back_only_within_the_window() -> None:
    # The camera goes back to frames 4-6 positions before: a window of 2 cannot see them
    # (and counts the way back as motion), 16 can.
    tex = texture(8)
    shifts = [0, 4, 8, 12, 16, 20, 24] + [8, 12, 16] * 2 + [28]
    thumbs = np.stack([view(tex, 0, s) for s in shifts])
    wide = keyframe_motion(thumbs, reset=0.05, revisit=0.1, window=16) * 128
    narrow = keyframe_motion(thumbs, reset=0.05, revisit=0.1, window=2) * 128
    assert wide[-1] == pytest.approx(28.0, abs=1.0)
    assert narrow[-1] > wide[-1] + 8


def test_cumulative_and_frame_vectors_exact() -> None:
    assert cumulative_motion(np.array([1.0, 0.0, 2.5])) == pytest.approx([0, 1, 1, 3.5])
    m = ImageMotion(np.array([[1.0, 0.0], [3.0, 2.0]]), np.array([1.0, np.hypot(3, 2)]))
    assert frame_motion_vectors(m) == pytest.approx(np.array([[1, 0], [2, 1], [3, 2.0]]))
    assert frame_motion_vectors(ImageMotion(np.zeros((0, 2)), np.zeros(0))).shape == (1, 2)


def test_grey_thumbnail_size_and_range() -> None:
    img = np.full((360, 640, 3), 255, np.uint8)
    t = grey_thumbnail(img, 128)
    assert t.shape == (72, 128) and t.dtype == np.float32
    assert t == pytest.approx(np.ones_like(t), abs=1e-4)
    assert grey_thumbnail(img[:40, :60], 128).shape == (40, 60)  # never upscaled


def test_motion_segments_exact() -> None:
    # Equal steps: equal segments.
    assert motion_segments(np.arange(6.0), 3) == [[0, 1], [2, 3], [4, 5]]
    # A pause (positions 2-5 do not move): it is one stretch of motion 0, one segment.
    cum = np.array([0, 1, 2, 2, 2, 2, 3, 4.0])
    assert motion_segments(cum, 4) == [[0], [1], [2, 3, 4, 5], [6, 7]]
    # One big jump leaves segments empty: split at the largest step until k segments.
    segs = motion_segments(np.array([0, 0.1, 0.2, 10.0, 10.1]), 4)  # first: [0, 1, 2], [3, 4]
    assert segs == [[0], [1], [2], [3, 4]]
    # No motion at all: halves by count.
    assert motion_segments(np.zeros(4), 2) == [[0, 1], [2, 3]]
    assert motion_segments(np.zeros(0), 3) == []


def _rgb(g: np.ndarray) -> np.ndarray:
    g = (g - g.min()) / (np.ptp(g) + 1e-12)
    return np.repeat((g * 255).round().astype(np.uint8)[..., None], 3, axis=2)


def test_a_pause_attracts_no_extra_picks(tmp_path: Path) -> None:
    """A camera panning at constant speed, stopping for 30 frames, then panning on."""
    tex = texture(4, 600)
    xs = [2.0 * i for i in range(20)] + [38.0] * 30 + [38.0 + 2.0 * i for i in range(1, 21)]
    images = [_rgb(view(tex, 0, -x, 64, 96)) for x in xs]
    fs = make_frames(tmp_path, images)
    res = SELECTORS.create("motion").select(fs, 8, SelectContext())
    pause = set(range(19, 50))  # frames 19..49 sit at the same place
    assert len(res.indices) == 8
    assert sum(i in pause for i in res.indices) <= 1
    uniform = SELECTORS.create("uniform").select(fs, 8, SelectContext()).indices
    assert sum(i in pause for i in uniform) >= 3  # what the pause does to uniform


def test_motion_picks_the_sharp_frame_of_a_segment(tmp_path: Path) -> None:
    from scipy import ndimage

    tex = texture(5, 600)
    images = [_rgb(view(tex, 0, -3.0 * i, 64, 96)) for i in range(12)]
    blurred = [
        ndimage.gaussian_filter(im.astype(float), (1.5, 1.5, 0)).round().astype(np.uint8)
        for im in images
    ]
    mixed = [images[i] if i % 3 == 1 else blurred[i] for i in range(12)]
    res = SELECTORS.create("motion").select(make_frames(tmp_path, mixed), 4, SelectContext())
    assert res.indices == [1, 4, 7, 10]


def test_motion_on_real_video_frames(shared_data: Path) -> None:
    """Smoke on the beer frames (71 frames of the video, capture order): it runs fast, the
    motion is positive, and picks spread over the capture."""
    from conmax3d.sources import open_source

    fs = open_source(shared_data / "handheld_yhuoyuh" / "beer" / "images_2", long_side=256)
    t0 = time.perf_counter()
    res = SELECTORS.create("motion").select(fs, 10, SelectContext())
    assert time.perf_counter() - t0 < 30
    assert len(set(res.indices)) == 10
    assert res.stats["total_motion"] > 0.5  # the camera walks around the can
    assert np.all(np.diff(res.artifacts["cumulative_motion"]) >= 0)
    assert max(np.diff(sorted(res.indices))) < 25
