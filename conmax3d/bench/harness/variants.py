"""A benchmark scene under a capture stress variant: the stressed pool plus the clean tests.

:func:`stressed_frames` decodes the pool frames at the working resolution, applies the
variant (:mod:`conmax3d.bench.harness.stress`), writes the result as PNG files into a folder of
the results tree (never next to the input), and returns one frame set of the stressed pool
(in capture order) followed by the clean test views, with their cameras. Selectors pick
from the pool part only; the test views are the original files.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from conmax3d.bench.harness.stress import StressPool, apply_variant
from conmax3d.cache import key_digest
from conmax3d.sources.base import Cameras, FrameRecord, FrameSet

_VERSION = 1


def stressed_frames(
    frames: FrameSet,
    pool: Sequence[int],
    test: Sequence[int],
    variant: str,
    seed: int,
    folder: Path,
) -> tuple[FrameSet, list[int], list[int], dict[str, Any]]:
    """The frame set of ``variant`` of ``frames``' pool, followed by the clean test views.

    Args:
        frames: A posed frame set.
        pool: Indices of the frames selectors may pick (capture order).
        test: Indices of the test views (kept as they are).
        variant: A name in :data:`conmax3d.bench.harness.stress.VARIANTS` other than "clean".
        seed: The variant's seed.
        folder: Where the stressed frames are written (reused when complete).

    Returns:
        ``(frame_set, pool, test, info)``: the new pool is ``0..m-1``, the test views
        follow; ``info`` has ``variant``, ``variant_seed``, ``n_pool`` (clean),
        ``n_stressed_pool`` and ``n_changed``.
    """
    if frames.cameras is None:
        raise ValueError("stress variants need a posed frame set")
    pool, test = [int(i) for i in pool], [int(i) for i in test]
    key = key_digest(
        {
            "v": _VERSION,
            "variant": variant,
            "seed": seed,
            "size": list(frames.size),
            "pool": [frames.content_hash(i) for i in pool],
        }
    )
    done = folder / "done.json"
    meta: dict[str, Any] | None = None
    if done.is_file():
        try:
            meta = json.loads(done.read_text())
            if meta.get("key") != key:
                meta = None
        except (OSError, ValueError):
            meta = None
    if meta is None:
        meta = _write_variant(frames, pool, variant, seed, folder, key)
    cams = frames.cameras
    c2w = np.concatenate([np.asarray(meta["c2w"]), cams.c2w[test]])
    K = np.concatenate([np.asarray(meta["K"]), cams.K[test]])
    records = [FrameRecord(n, folder / n, folder / n) for n in meta["names"]]
    records += [frames.records[i] for i in test]
    m = len(meta["names"])
    out = replace(
        frames,
        records=records,
        cameras=Cameras(c2w, K),
        _hashes={},
        meta={**frames.meta, "variant": variant},
    )
    info = {
        "variant": variant,
        "variant_seed": seed,
        "n_pool": len(pool),
        "n_stressed_pool": m,
        "n_changed": int(np.sum(meta["changed"])),
    }
    return out, list(range(m)), list(range(m, m + len(test))), info


def _write_variant(
    frames: FrameSet, pool: list[int], variant: str, seed: int, folder: Path, key: str
) -> dict[str, Any]:
    from PIL import Image

    assert frames.cameras is not None
    clean = StressPool(
        images=np.stack([frames.load(i) for i in pool]),
        names=[frames.records[i].name for i in pool],
        c2w=frames.cameras.c2w[pool],
        K=frames.cameras.K[pool],
    )
    out = apply_variant(variant, clean, seed)
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=folder.parent, prefix=".tmp-"))
    names = [f"{i:05d}_{Path(n).stem}.png" for i, n in enumerate(out.names)]
    for name, img in zip(names, out.images, strict=True):
        Image.fromarray(img).save(tmp / name)
    assert out.c2w is not None and out.K is not None and out.changed is not None
    meta = {
        "key": key,
        "names": names,
        "c2w": out.c2w.tolist(),
        "K": out.K.tolist(),
        "changed": out.changed.astype(int).tolist(),
    }
    (tmp / "done.json").write_text(json.dumps(meta))
    shutil.rmtree(folder, ignore_errors=True)
    os.replace(tmp, folder)
    return meta
