"""Reading a COLMAP model's sparse points (``points3D.bin``) without pycolmap.

``pycolmap.Reconstruction`` needs ``images.bin`` too, which some shared scenes lack.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from conmax3d.errors import InputError


def read_points3d_bin(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read a COLMAP ``points3D.bin``.

    Layout (little endian): ``uint64 n``, then per point ``uint64 id, 3 x float64 xyz,
    3 x uint8 rgb, float64 error, uint64 track_length, track_length x (int32 image_id,
    int32 point2D_idx)``.

    Returns:
        ``xyz float64 (P, 3)``, ``rgb uint8 (P, 3)``, ``error float64 (P,)``.
    """
    data = Path(path).read_bytes()
    if len(data) < 8:
        raise InputError(f"{path}: not a COLMAP points3D.bin (file too short)")
    (n,) = struct.unpack_from("<Q", data, 0)
    head = struct.Struct("<Q3d3BdQ")
    xyz = np.empty((n, 3), dtype=np.float64)
    rgb = np.empty((n, 3), dtype=np.uint8)
    err = np.empty(n, dtype=np.float64)
    off = 8
    try:
        for i in range(n):
            _, x, y, z, r, g, b, e, track = head.unpack_from(data, off)
            xyz[i] = (x, y, z)
            rgb[i] = (r, g, b)
            err[i] = e
            off += head.size + 8 * track
    except struct.error:
        raise InputError(f"{path}: truncated COLMAP points3D.bin") from None
    if off != len(data):
        raise InputError(f"{path}: {len(data) - off} trailing bytes after {n} points")
    return xyz, rgb, err
