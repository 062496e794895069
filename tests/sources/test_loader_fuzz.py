"""Mutation fuzz of the frame loaders: a damaged file is decoded or skipped, never half-used.

Each mutated PNG / JPEG is placed among 4 good frames. The folder must open (the good ones
remain), and every frame the source accepted must decode at the working size: a frame is
either fully decoded, checked and used, or skipped with a warning naming it. Every
``CLI_EVERY``-th mutation also goes through ``conmax3d select --method uniform``, whose
output must hold only decodable images, with the input untouched.

The default run (a fixed seed, 300 mutations) takes seconds; the ``slow`` one 3000.
"""

from __future__ import annotations

import io
import logging
import random
import struct
import zlib
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from conmax3d.cli import main
from conmax3d.sources import open_source
from tests.conftest import _tree_digest

CLI_EVERY = 10


def _encode(fmt: str, seed: int) -> bytes:
    rng = np.random.default_rng(seed)
    arr = (rng.random((48, 64, 3)) * 255).astype(np.uint8)
    arr[:24, :20] = 40 * seed % 255
    buf = io.BytesIO()
    Image.fromarray(arr).save(buf, fmt, **({"quality": 90} if fmt == "JPEG" else {}))
    return buf.getvalue()


def _png_chunks(data: bytes) -> list[tuple[int, int]]:
    """``(offset of the length field, data length)`` of each chunk of a PNG."""
    out, at = [], 8
    while at + 8 <= len(data):
        (n,) = struct.unpack_from(">I", data, at)
        out.append((at, n))
        at += 12 + n
    return out


def mutate(data: bytes, rng: random.Random, png: bool) -> bytes:
    """One mutation: byte flips, truncation, insertion, deletion, a chunk re-signed after
    flips (so CRCs match and only the decoder can notice), or a header claiming a huge size.
    """
    b = bytearray(data)
    op = rng.randrange(7 if png else 5)
    if op == 0:
        for _ in range(rng.randint(1, 16)):
            b[rng.randrange(len(b))] = rng.randrange(256)
    elif op == 1:
        b = b[: rng.randrange(8, len(b))]
    elif op == 2:
        i = rng.randrange(len(b))
        b[i:i] = bytes(rng.randrange(256) for _ in range(rng.randint(1, 64)))
    elif op == 3:
        i = rng.randrange(len(b))
        del b[i : i + rng.randint(1, 64)]
    elif op == 4:
        i = rng.randrange(len(b) - 4)
        b[i : i + 4] = bytes([0xFF, 0xFF, rng.randrange(256), rng.randrange(256)])
    elif op == 5:  # damage a chunk's data and fix its CRC
        at, n = rng.choice([c for c in _png_chunks(data) if c[1] > 0])
        body = bytearray(b[at + 8 : at + 8 + n])
        for _ in range(rng.randint(1, 8)):
            body[rng.randrange(n)] ^= 1 << rng.randrange(8)
        kind = bytes(b[at + 4 : at + 8])
        b[at + 8 : at + 8 + n] = body
        b[at + 8 + n : at + 12 + n] = struct.pack(">I", zlib.crc32(kind + bytes(body)))
    else:  # IHDR claims a huge (bomb) or merely large size, CRC fixed
        w, h = rng.choice([(20000, 10000), (40000, 40000), (12000, 8000), (1 << 30, 2)])
        ihdr = struct.pack(">II", w, h) + bytes(b[24:29])
        b[16:29] = ihdr
        b[29:33] = struct.pack(">I", zlib.crc32(b"IHDR" + ihdr))
    return bytes(b)


def fuzz(tmp: Path, n: int, seed: int) -> Counter[str]:
    rng = random.Random(seed)
    goods = {fmt: _encode(fmt, 9) for fmt in ("PNG", "JPEG")}
    counts: Counter[str] = Counter()
    for t in range(n):
        fmt = "PNG" if t % 2 == 0 else "JPEG"
        folder = tmp / f"case{t:04d}"
        folder.mkdir()
        for i in range(4):
            (folder / f"good_{i}.png").write_bytes(_encode("PNG", i))
        name = f"mutant.{'png' if fmt == 'PNG' else 'jpg'}"
        (folder / name).write_bytes(mutate(goods[fmt], rng, fmt == "PNG"))
        fs = open_source(folder, long_side=64)
        assert len(fs) in (4, 5)
        for i in range(len(fs)):
            img = fs.load(i)  # accepted frames decode: no OSError, no bomb
            assert img.shape == (fs.height, fs.width, 3) and img.dtype == np.uint8
        used = name in fs.names
        counts["decoded" if used else "skipped"] += 1
        assert used != (name in fs.meta["skipped"])
        if t % CLI_EVERY == 0:
            before = _tree_digest(folder)
            out = tmp / f"out{t:04d}"
            args = ["--quiet", "select", str(folder), "-k", "3", "--out", str(out)]
            assert main([*args, "--method", "uniform", "--no-report"]) == 0
            for p in (out / "images").iterdir():
                with Image.open(p) as im:
                    im.load()
            assert _tree_digest(folder) == before
            counts["cli"] += 1
    return counts


def test_loader_fuzz(tmp_path, caplog):
    caplog.set_level(logging.WARNING)
    counts = fuzz(tmp_path, 300, seed=14)
    # Both outcomes occur, so the fuzz exercises the skip path and the accept path.
    assert counts["skipped"] > 50 and counts["decoded"] > 20, counts
    assert counts["cli"] == 30


@pytest.mark.slow
def test_loader_fuzz_long(tmp_path):
    counts = fuzz(tmp_path, 3000, seed=1414)
    assert counts["skipped"] + counts["decoded"] == 3000
