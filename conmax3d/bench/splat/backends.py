"""The registered reconstruction backends: ``splat-cpu`` (default) and ``gsplat`` (CUDA).

Both run the same trainer (:func:`conmax3d.bench.splat.trainer.train_and_render`); they differ only
in the render function. Importing this module is cheap (torch and gsplat load when a
backend runs).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

from conmax3d.bench.splat.base import BACKENDS, ReconScene, Reconstruction, TrainContext
from conmax3d.bench.splat.gaussians import RenderFn, render_cpu
from conmax3d.bench.splat.trainer import TrainSettings, train_and_render
from conmax3d.errors import ConMax3DError, check_int


def _settings(backend: Any, max_sh_degree: int) -> TrainSettings:
    return TrainSettings(
        iterations=backend.iterations,
        sh_degree=backend.sh_degree,
        max_sh_degree=max_sh_degree,
        max_gaussians=backend.max_gaussians,
        init_points=backend.init_points,
        ssim_lambda=backend.ssim_lambda,
        grow_grad2d=backend.grow_grad2d,
        refine_start=backend.refine_start,
        refine_stop=backend.refine_stop,
        refine_every=backend.refine_every,
        reset_every=backend.reset_every,
    )


@BACKENDS.register("splat-cpu")
@dataclass
class SplatCPU:
    """3D Gaussian Splatting on the CPU (compiled OpenMP tile rasterizer).

    Args:
        iterations: Training steps (one training view per step).
        tile: Rasterizer tile side in pixels (4-8 are fastest on a CPU).
        max_gaussians: Densification stops, and the least opaque Gaussians are dropped,
            beyond this count.
        sh_degree: Spherical-harmonic degree of the colours (0 or 1).
        init_points: Number of random Gaussians when the scene has no points.
        ssim_lambda: Weight of ``1 - SSIM`` in the loss (the rest is L1).
        grow_grad2d: ``DefaultStrategy`` gradient threshold for clone/split.
        refine_start: First refinement step (None: scaled to ``iterations``).
        refine_stop: Last refinement step (None: scaled).
        refine_every: Steps between refinements (None: scaled).
        reset_every: ``DefaultStrategy`` reset period (None: 3000 from 10000 iterations,
            else never).
    """

    iterations: int = 1500
    tile: int = 8
    max_gaussians: int = 200_000
    sh_degree: int = 0
    init_points: int = 10_000
    ssim_lambda: float = 0.2
    grow_grad2d: float = 2e-4
    refine_start: int | None = None
    refine_stop: int | None = None
    refine_every: int | None = None
    reset_every: int | None = None
    name: str = field(default="splat-cpu", init=False, repr=False)

    def __post_init__(self) -> None:
        check_int("tile", self.tile, low=1, high=32)
        _settings(self, 1).validate()

    def params(self) -> dict[str, Any]:
        return {k: v for k, v in asdict(self).items() if k != "name"}

    def check(self) -> list[str]:
        """Problems that would stop a training (the compiled rasterizer: g++, ninja)."""
        from conmax3d.bench.splat import raster

        try:
            raster.load_extension()  # built once and cached; the build is needed anyway
        except ConMax3DError as exc:
            return [str(exc).splitlines()[0]]
        return []

    def fit_render(self, scene: ReconScene, ctx: TrainContext) -> Reconstruction:
        from conmax3d.bench.splat import raster

        raster.load_extension()  # a first build is not counted as training time
        rec = train_and_render(scene, ctx, _settings(self, 1), render_cpu(self.tile))
        if raster.last_build_seconds is not None:
            rec.timings["build"] = raster.last_build_seconds
        return rec


def render_gsplat() -> RenderFn:
    """The gsplat render function (``gsplat.rasterization``, CUDA only)."""

    def render(
        params: dict[str, Any],
        viewmat: Any,
        K: Any,
        width: int,
        height: int,
        sh_degree: int,
        background: Any,
    ) -> tuple[Any, Any, dict[str, Any]]:
        import torch
        from gsplat import rasterization

        colors = params["sh0"]
        if "shN" in params:
            colors = torch.cat([colors, params["shN"]], 1)
        image, alpha, info = rasterization(
            means=params["means"],
            quats=params["quats"],
            scales=torch.exp(params["scales"]),
            opacities=torch.sigmoid(params["opacities"]),
            colors=colors,
            viewmats=viewmat[None],
            Ks=K[None],
            width=width,
            height=height,
            sh_degree=sh_degree,
            packed=False,
            backgrounds=background[None],
        )
        return image[0], alpha[0, ..., 0], info

    return render


@BACKENDS.register("gsplat")
@dataclass
class GsplatCUDA:
    """3D Gaussian Splatting with gsplat's CUDA rasterizer (same trainer as ``splat-cpu``).

    Args: as :class:`SplatCPU` (no ``tile``), with ``sh_degree`` up to 3.
    """

    iterations: int = 30_000
    max_gaussians: int = 2_000_000
    sh_degree: int = 3
    init_points: int = 100_000
    ssim_lambda: float = 0.2
    grow_grad2d: float = 2e-4
    refine_start: int | None = None
    refine_stop: int | None = None
    refine_every: int | None = None
    reset_every: int | None = None
    name: str = field(default="gsplat", init=False, repr=False)

    def __post_init__(self) -> None:
        _settings(self, 3).validate()

    def params(self) -> dict[str, Any]:
        return {k: v for k, v in asdict(self).items() if k != "name"}

    def check(self) -> list[str]:
        """Problems that would stop a training (gsplat installed, a CUDA GPU)."""
        import importlib.util

        import torch

        problems = []
        if importlib.util.find_spec("gsplat") is None:
            problems.append("gsplat backend needs the gsplat package (pip install gsplat)")
        if not torch.cuda.is_available():
            problems.append(
                "gsplat backend needs a CUDA GPU (torch sees none); use backend 'splat-cpu'"
            )
        return problems

    def fit_render(self, scene: ReconScene, ctx: TrainContext) -> Reconstruction:
        import torch

        if not torch.cuda.is_available():
            raise ConMax3DError(
                "gsplat backend needs a CUDA GPU (torch sees none); use backend 'splat-cpu'"
            )
        return train_and_render(scene, ctx, _settings(self, 3), render_gsplat(), device="cuda")
