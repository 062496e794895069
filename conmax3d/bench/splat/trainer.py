"""The training loop shared by every 3DGS backend (only the render function differs).

It follows gsplat's ``simple_trainer`` defaults where they fit: loss
``0.8 L1 + 0.2 (1 - SSIM)``, one Adam per parameter (means ``1.6e-4 * scene_scale`` decaying
exponentially to 1/100, scales 5e-3, quats 1e-3, opacities 5e-2, sh0 2.5e-3, shN 2.5e-3/20),
opacity 0.1 and kNN scales at initialisation, and gsplat's own ``DefaultStrategy`` (clone,
split, prune) with its schedule scaled to the iteration count. One training view per step
(shuffled passes, seeded). The background is black, as in gsplat's trainer without
``random_bkgd``; held-out views are rendered on black too. The number of Gaussians is
capped: at ``max_gaussians`` refinement only prunes, and an overshoot drops the least
opaque ones.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from conmax3d.bench.splat.base import ReconScene, Reconstruction, TrainContext
from conmax3d.bench.splat.gaussians import RenderFn, init_params, scene_scale
from conmax3d.errors import InputError, check_float, check_int


@dataclass
class TrainSettings:
    """Settings of the shared trainer (the backends' dataclasses fill it in).

    ``refine_*`` of None are scaled to the iteration count: every
    ``min(100, iterations // 10)`` iterations, from ``min(500, max(every, iterations // 60))``
    to ``min(15000, 0.6 iterations)``, which gives gsplat's schedule at 30000 iterations.
    ``reset_every`` None: 3000 at 10000 iterations or more, else never.
    """

    iterations: int = 1500
    sh_degree: int = 0
    max_sh_degree: int = 1
    max_gaussians: int = 200_000
    init_points: int = 10_000
    init_opacity: float = 0.1
    ssim_lambda: float = 0.2
    means_lr: float = 1.6e-4
    grow_grad2d: float = 2e-4
    refine_start: int | None = None
    refine_stop: int | None = None
    refine_every: int | None = None
    reset_every: int | None = None

    def validate(self) -> None:
        check_int("iterations", self.iterations, low=1)
        check_int("sh_degree", self.sh_degree, low=0, high=self.max_sh_degree)
        check_int("max_gaussians", self.max_gaussians, low=1)
        check_int("init_points", self.init_points, low=4)
        check_float("init_opacity", self.init_opacity, low=0.0, high=1.0, low_open=True)
        check_float("ssim_lambda", self.ssim_lambda, low=0.0, high=1.0)
        check_float("means_lr", self.means_lr, low=0.0)
        check_float("grow_grad2d", self.grow_grad2d, low=0.0, low_open=True)
        for name in ("refine_start", "refine_stop", "refine_every", "reset_every"):
            if getattr(self, name) is not None:
                check_int(name, getattr(self, name), low=1 if name != "refine_start" else 0)

    def schedule(self) -> dict[str, int]:
        """The refinement schedule handed to ``DefaultStrategy``."""
        it = self.iterations
        every = self.refine_every or max(1, min(100, it // 10))
        start = self.refine_start
        if start is None:
            start = min(500, max(every, it // 60))
        stop = self.refine_stop or min(15_000, int(0.6 * it))
        reset = self.reset_every or (3000 if it >= 10_000 else it + 1)
        return {
            "refine_start_iter": start,
            "refine_stop_iter": stop,
            "refine_every": every,
            "reset_every": reset,
        }


def _optimizers(params: dict[str, Any], scale: float, settings: TrainSettings) -> dict[str, Any]:
    import torch

    lrs = {
        "means": settings.means_lr * scale,
        "scales": 5e-3,
        "quats": 1e-3,
        "opacities": 5e-2,
        "sh0": 2.5e-3,
        "shN": 2.5e-3 / 20,
    }
    return {
        name: torch.optim.Adam([{"params": [p], "lr": lrs[name], "name": name}], eps=1e-15)
        for name, p in params.items()
    }


def _cap(
    params: dict[str, Any], optimizers: dict[str, Any], state: dict[str, Any], max_gaussians: int
) -> None:
    """Drop the least opaque Gaussians beyond ``max_gaussians``."""
    import torch
    from gsplat.strategy.ops import remove

    n = len(params["means"])
    if n <= max_gaussians:
        return
    order = torch.argsort(params["opacities"].detach(), descending=True)
    mask = torch.ones(n, dtype=torch.bool, device=order.device)
    mask[order[:max_gaussians]] = False
    remove(params=params, optimizers=optimizers, state=state, mask=mask)


def train_and_render(
    scene: ReconScene,
    ctx: TrainContext,
    settings: TrainSettings,
    render: RenderFn,
    *,
    device: str = "cpu",
) -> Reconstruction:
    """Fit Gaussians to the training frames, then render the test cameras.

    Args:
        scene: Posed training frames and test cameras.
        ctx: Seed, progress callback ("train", then "render"), threads.
        settings: Trainer settings.
        render: The backend's render function.
        device: Torch device of the parameters.

    Returns:
        Renders ``float32 (m, H, W, 3)`` in [0, 1], stats (``n_gaussians``, ``iterations``,
        ``final_loss``, ...) and timings (``train``, ``render``).
    """
    import torch

    settings.validate()
    if scene.train_images.ndim != 4 or len(scene.train_images) == 0:
        raise InputError("the scene has no training images")
    width, height = scene.size
    if min(width, height) < 11:
        raise InputError(f"training images of {width}x{height} are too small (11 px minimum)")
    old_threads = torch.get_num_threads()
    if ctx.threads is not None:
        torch.set_num_threads(check_int("threads", ctx.threads, low=1))
    try:
        # DefaultStrategy's split draws from torch's global generator: seed a forked one.
        with torch.random.fork_rng(devices=[] if device == "cpu" else None):
            torch.manual_seed(ctx.seed)
            scale = scene_scale(scene)
            t0 = time.perf_counter()
            params, losses, schedule = _fit(scene, ctx, settings, render, device, scale)
            t_train = time.perf_counter() - t0
            bg = torch.zeros(3, device=device)
            renders = _render_views(params, scene, render, settings.sh_degree, bg, device, ctx)
            t_render = time.perf_counter() - t0 - t_train
        threads = torch.get_num_threads()
    finally:
        torch.set_num_threads(old_threads)
    stats = {
        "n_gaussians": len(params["means"]),
        "iterations": settings.iterations,
        "final_loss": float(np.mean(losses[-min(50, len(losses)) :])),
        "scene_scale": scale,
        "ms_per_iteration": 1000 * t_train / settings.iterations,
        "threads": threads,
        "sh_degree": settings.sh_degree,
        **{k: int(v) for k, v in schedule.items()},
    }
    return Reconstruction(
        renders=renders, stats=stats, timings={"train": t_train, "render": t_render}
    )


def _fit(
    scene: ReconScene,
    ctx: TrainContext,
    settings: TrainSettings,
    render: RenderFn,
    device: str,
    scale: float,
) -> tuple[dict[str, Any], list[float], dict[str, int]]:
    """The training loop; returns the parameters, the losses and the refinement schedule."""
    import torch
    from gsplat.strategy import DefaultStrategy

    from conmax3d.bench.splat.ssim_loss import ssim

    width, height = scene.size
    params = init_params(
        scene,
        seed=ctx.seed,
        scale=scale,
        max_gaussians=settings.max_gaussians,
        init_points=settings.init_points,
        init_opacity=settings.init_opacity,
        sh_degree=settings.sh_degree,
        device=device,
    )
    optimizers = _optimizers(params, scale, settings)
    schedule = settings.schedule()
    strategy = DefaultStrategy(grow_grad2d=settings.grow_grad2d, **schedule)
    strategy.check_sanity(params, optimizers)
    state = strategy.initialize_state(scene_scale=scale)
    sched = torch.optim.lr_scheduler.ExponentialLR(
        optimizers["means"], gamma=0.01 ** (1.0 / settings.iterations)
    )
    images = torch.tensor(scene.train_images, device=device).float() / 255.0
    viewmats = torch.tensor(np.linalg.inv(scene.train_c2w), dtype=torch.float32, device=device)
    Ks = torch.tensor(scene.train_K, dtype=torch.float32, device=device)
    bg = torch.zeros(3, device=device)
    # One training view per step: shuffled passes over the views, from the seed.
    rng = np.random.default_rng(ctx.seed)
    order = np.concatenate(
        [rng.permutation(len(images)) for _ in range(settings.iterations // len(images) + 1)]
    )
    sh_every = max(1, round(1000 * settings.iterations / 30_000))
    lam = settings.ssim_lambda
    losses: list[float] = []
    ctx.progress("train", 0, settings.iterations)
    for step in range(settings.iterations):
        view = int(order[step])
        degree = min(step // sh_every, settings.sh_degree)
        image, _, info = render(params, viewmats[view], Ks[view], width, height, degree, bg)
        strategy.step_pre_backward(params, optimizers, state, step, info)
        gt = images[view]
        loss = (1 - lam) * (image - gt).abs().mean() + lam * (1 - ssim(image, gt))
        loss.backward()
        for opt in optimizers.values():
            opt.step()
            opt.zero_grad(set_to_none=True)
        sched.step()
        # At the cap, refinement only prunes (no clone/split).
        full = len(params["means"]) >= settings.max_gaussians
        strategy.grow_grad2d = math.inf if full else settings.grow_grad2d
        strategy.step_post_backward(params, optimizers, state, step, info, packed=False)
        _cap(params, optimizers, state, settings.max_gaussians)
        losses.append(float(loss.detach()))
        if (step + 1) % max(1, settings.iterations // 100) == 0:
            ctx.progress("train", step + 1, settings.iterations)
    ctx.progress("train", settings.iterations, settings.iterations)
    return params, losses, schedule


def _render_views(
    params: dict[str, Any],
    scene: ReconScene,
    render: RenderFn,
    degree: int,
    bg: Any,
    device: str,
    ctx: TrainContext,
) -> np.ndarray:
    import torch

    width, height = scene.size
    m = len(scene.test_c2w)
    out = np.zeros((m, height, width, 3), dtype=np.float32)
    viewmats = torch.tensor(np.linalg.inv(scene.test_c2w), dtype=torch.float32, device=device)
    Ks = torch.tensor(scene.test_K, dtype=torch.float32, device=device)
    ctx.progress("render", 0, m)
    with torch.no_grad():
        for i in range(m):
            image, _, _ = render(params, viewmats[i], Ks[i], width, height, degree, bg)
            out[i] = image.clamp(0, 1).float().cpu().numpy()
            ctx.progress("render", i + 1, m)
    return out
