"""Benchmark: train a reconstruction on selected frames and score held-out views.

Sub-packages by role:

- :mod:`.splat`: the backend Protocol and ``BACKENDS`` registry (``base``), the backends
  (``backends``: ``splat-cpu``, ``gsplat``), 3D Gaussian Splatting (``gaussians``,
  ``trainer``, ``ssim_loss``) and the CPU tile rasterizer (``raster``, ``raster_ref``).
- :mod:`.metrics`: PSNR and SSIM (``image``), offline LPIPS (``lpips``).
- :mod:`.harness`: the ``conmax3d bench`` command (``config``, ``scenes``, ``run``,
  ``summarize``), the pose oracles it compares selectors with (``oracle``, registered by
  ``run``) and the camera-proximity distances (``proximity``).

Importing this package loads no torch; the backends are built through
``conmax3d.bench.splat.base.BACKENDS``. ``pip install conmax3d`` without the ``[bench]``
extra selects and reports without this package's dependencies.
"""

import os

# OpenMP threads that spin while waiting made torch 10-30x slower when the other core was
# busy (measured); it must be set before torch or the rasterizer start.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from conmax3d.bench.harness.config import BenchConfig
from conmax3d.bench.splat.base import (
    Backend,
    ReconScene,
    Reconstruction,
    TrainContext,
)

__all__ = ["Backend", "BenchConfig", "ReconScene", "Reconstruction", "TrainContext"]
