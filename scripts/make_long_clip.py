#!/usr/bin/env python
"""Build a long 1080p test clip from a short one: upscale, then play it forward and back.

The shared data holds no 1,000-frame 1080p video; the speed targets need one. This
script makes it deterministically from ``Beer.mp4`` (720x1280 portrait, 706 frames):
every source frame is upscaled to 1080x1920 (swscale, bicubic) and the frames are written
in ping-pong order (0, 1, ..., 705, 704, ..., 1, 0, 1, ...) until ``--frames`` frames,
encoded with libx264 (PyAV, single-threaded so that the bytes do not depend on the
machine's cores). The decoded source frames are kept in a temporary file beside the
output, not in memory, so a longer clip costs no more memory.

Usage::

    python scripts/make_long_clip.py /work/tmp/beer1000_1080p.mp4
    python scripts/make_long_clip.py /work/tmp/beer2000_1080p.mp4 --frames 2000

Write the clip outside the repository (it is tens of megabytes).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_SOURCE = ROOT.parent / "shared" / "data" / "handheld_yhuoyuh" / "beer" / "Beer.mp4"


def ping_pong(n_source: int, n_out: int) -> list[int]:
    """Source frame of each output frame: forward, then backward, then forward again..."""
    if n_source == 1:
        return [0] * n_out
    period = 2 * (n_source - 1)
    return [t % period if t % period < n_source else period - t % period for t in range(n_out)]


def make_clip(
    source: Path,
    out: Path,
    *,
    frames: int = 1000,
    width: int = 1080,
    height: int = 1920,
    crf: int = 18,
) -> int:
    """Write the clip; returns the number of source frames it was built from."""
    import av

    out.parent.mkdir(parents=True, exist_ok=True)
    with av.open(str(source)) as src:
        stream = src.streams.video[0]
        rate = stream.average_rate or 30
        fd, tmp_name = tempfile.mkstemp(prefix=".frames_", suffix=".yuv", dir=out.parent)
        os.close(fd)
        shape: tuple[int, ...] | None = None
        n = 0
        try:
            # Decoded frames (yuv420p planes, as PyAV lays them out) appended to one file.
            with open(tmp_name, "wb") as f:
                for frame in src.decode(stream):
                    arr = frame.to_ndarray(format="yuv420p")
                    shape = arr.shape
                    f.write(arr.tobytes())
                    n += 1
            if shape is None:
                raise SystemExit(f"{source}: no frame decoded")
            store = np.memmap(tmp_name, dtype=np.uint8, mode="r", shape=(n, *shape))
            tmp_out = out.with_name(f".{out.name}.partial{out.suffix}")
            with av.open(str(tmp_out), "w") as dst:
                vs = dst.add_stream("libx264", rate=rate)
                vs.width, vs.height, vs.pix_fmt = width, height, "yuv420p"
                vs.options = {"crf": str(crf), "preset": "veryfast"}
                vs.codec_context.thread_count = 1
                for t, i in enumerate(ping_pong(n, frames)):
                    vf = av.VideoFrame.from_ndarray(np.asarray(store[i]), format="yuv420p")
                    vf = vf.reformat(width=width, height=height, interpolation="BICUBIC")
                    vf.pts = t
                    for packet in vs.encode(vf):
                        dst.mux(packet)
                for packet in vs.encode():
                    dst.mux(packet)
            del store
            tmp_out.replace(out)
        finally:
            Path(tmp_name).unlink(missing_ok=True)
    return n


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path, help="the clip to write (outside the repository)")
    ap.add_argument("--source", type=Path, default=DEFAULT_SOURCE)
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--width", type=int, default=1080)
    ap.add_argument("--height", type=int, default=1920)
    ap.add_argument("--crf", type=int, default=18, help="libx264 quality (lower: larger file)")
    a = ap.parse_args(argv)
    if a.out.resolve().is_relative_to(ROOT):
        ap.error(f"{a.out}: write the clip outside the repository ({ROOT})")
    n = make_clip(a.source, a.out, frames=a.frames, width=a.width, height=a.height, crf=a.crf)
    print(f"{a.out}: {a.frames} frames of {a.width}x{a.height} from {n} frames of {a.source}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
