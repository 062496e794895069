"""Pure-PyTorch reference of the CPU rasterizer, differentiated by autograd.

It composites every Gaussian at every pixel (O(pixels x Gaussians), no tiles), in depth
order, with the same rules as ``csrc/raster.cpp``. It exists to check the compiled
rasterizer's values and analytic gradients on small cases; it is far too slow to train with.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import torch

ALPHA_MIN = 1.0 / 255.0
ALPHA_MAX = 0.99
T_MIN = 1e-4


def rasterize_reference(
    means2d: torch.Tensor,
    conics: torch.Tensor,
    opacities: torch.Tensor,
    colors: torch.Tensor,
    depths: torch.Tensor,
    width: int,
    height: int,
    background: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Dense front-to-back compositing (see :func:`conmax3d.bench.splat.raster.rasterize`).

    Radii are not needed: a Gaussian outside its 3.33-sigma box has alpha < 1/255 anyway.

    Returns:
        ``image (H, W, 3)`` and ``alpha (H, W)``.
    """
    import torch

    dtype = means2d.dtype
    if background is None:
        background = torch.zeros(3, dtype=dtype)
    ys, xs = torch.meshgrid(
        torch.arange(height, dtype=dtype) + 0.5,
        torch.arange(width, dtype=dtype) + 0.5,
        indexing="ij",
    )
    px, py = xs.reshape(-1), ys.reshape(-1)
    order = torch.argsort(depths.detach(), stable=True)
    T = torch.ones_like(px)
    color = torch.zeros((px.numel(), 3), dtype=dtype)
    done = torch.zeros(px.numel(), dtype=torch.bool)
    for g in order.tolist():
        dx = means2d[g, 0] - px
        dy = means2d[g, 1] - py
        a, b, c = conics[g, 0], conics[g, 1], conics[g, 2]
        power = 0.5 * (a * dx * dx + c * dy * dy) + b * dx * dy
        alpha = torch.clamp(opacities[g] * torch.exp(-power), max=ALPHA_MAX)
        next_T = T * (1.0 - alpha)
        live = ~done & (power >= 0) & (alpha >= ALPHA_MIN)
        stop = live & (next_T < T_MIN)
        blend = live & ~stop
        done = done | stop
        w = torch.where(blend, alpha * T, torch.zeros_like(T))
        color = color + w[:, None] * colors[g][None, :]
        T = torch.where(blend, next_T, T)
    image = color + T[:, None] * background[None, :]
    return image.reshape(height, width, 3), (1.0 - T).reshape(height, width)
