"""Benchmark: train a reconstruction on selected frames and score held-out views.

Modules: :mod:`.base` (the backend Protocol), :mod:`.backends` (``splat-cpu``, ``gsplat``),
:mod:`.raster` / :mod:`.raster_ref` (the CPU tile rasterizer and its PyTorch reference),
:mod:`.splat` and :mod:`.trainer` (3D Gaussian Splatting), :mod:`.metrics` and
:mod:`.lpips` (PSNR, SSIM, offline LPIPS), :mod:`.scenes`, :mod:`.config`,
:mod:`.harness` and :mod:`.summarize` (the ``conmax3d bench`` command),
:mod:`.proximity` and :mod:`.oracle` (the camera-proximity study and the pose oracles the
benchmark compares selectors with; the harness registers the oracles).
Importing this package loads no torch; the backends are built through
``conmax3d.registry.BACKENDS``.
"""

from conmax3d.bench.harness.config import BenchConfig
from conmax3d.bench.splat.base import Backend, ReconScene, Reconstruction, TrainContext

__all__ = ["Backend", "BenchConfig", "ReconScene", "Reconstruction", "TrainContext"]
