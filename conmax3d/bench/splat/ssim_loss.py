"""A differentiable SSIM for the training loss (11x11 Gaussian window, sigma 1.5).

This is the loss term only (valid padding, like gsplat's trainer); the benchmark's SSIM
metric lives in :mod:`conmax3d.bench.metrics.image`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import torch

_C1 = 0.01**2
_C2 = 0.03**2


def _window(size: int, sigma: float, channels: int, like: torch.Tensor) -> torch.Tensor:
    import torch

    x = torch.arange(size, dtype=like.dtype, device=like.device) - (size - 1) / 2
    g = torch.exp(-(x**2) / (2 * sigma**2))
    g = g / g.sum()
    return (g[:, None] * g[None, :]).expand(channels, 1, size, size).contiguous()


def ssim(a: torch.Tensor, b: torch.Tensor, *, window: int = 11, sigma: float = 1.5) -> torch.Tensor:
    """Mean SSIM of two images in [0, 1], differentiable in both.

    Args:
        a: ``(H, W, C)`` or ``(B, H, W, C)`` image.
        b: Same shape as ``a``.
        window: Gaussian window side (the image must be at least this large).
        sigma: Gaussian window standard deviation.

    Returns:
        A scalar tensor.
    """
    import torch.nn.functional as F

    if a.dim() == 3:
        a, b = a[None], b[None]
    x = a.permute(0, 3, 1, 2)
    y = b.permute(0, 3, 1, 2)
    ch = x.shape[1]
    w = _window(window, sigma, ch, x)

    def blur(t: torch.Tensor) -> torch.Tensor:
        return F.conv2d(t, w, groups=ch)

    mu_x, mu_y = blur(x), blur(y)
    sxx = blur(x * x) - mu_x**2
    syy = blur(y * y) - mu_y**2
    sxy = blur(x * y) - mu_x * mu_y
    num = (2 * mu_x * mu_y + _C1) * (2 * sxy + _C2)
    den = (mu_x**2 + mu_y**2 + _C1) * (sxx + syy + _C2)
    return (num / den).mean()
