"""The default refuses blurred frames: on a pool of every shared scene with half its frames
strongly blurred at random, at most 1 of 10 picks is blurred (uniform takes about half)."""

from __future__ import annotations

import pytest

import conmax3d
from conmax3d.bench.harness.stress import BLUR_SCENES, write_blurred_pool

POOL = 64
LONG_SIDE = 504


@pytest.mark.slow
@pytest.mark.parametrize("scene", list(BLUR_SCENES))
def test_at_most_one_blurred_pick_in_ten(scene, shared_data, tmp_path):
    src = shared_data / BLUR_SCENES[scene]
    if not src.is_dir():
        pytest.skip(f"{src} not found")
    blurred = write_blurred_pool(src, tmp_path / "pool", pool=POOL, long_side=LONG_SIDE)
    sel = conmax3d.select(tmp_path / "pool", k=10, cache_dir=tmp_path / "cache")
    taken = sorted(blurred & set(sel.indices))
    assert len(taken) <= 1, f"{scene}: blurred picks {taken} of {sel.indices}"
