"""Image-quality metrics for novel-view evaluation: PSNR, SSIM, LPIPS.

Conventions (those of the NeRF / 3DGS evaluation scripts):

* Images are ``(H, W, 3)`` floats in ``[0, 1]`` (``uint8`` is divided by 255); renders are
  clipped to ``[0, 1]`` before any metric.
* PSNR is ``10 log10(1 / MSE)`` over all pixels and channels. Identical images have
  ``MSE = 0``; the MSE is floored at ``1e-10`` so that PSNR is capped at
  :data:`PSNR_CAP` = 100 dB instead of ``inf`` (JSON and means stay finite).
* SSIM uses an 11-tap Gaussian window with sigma 1.5, ``K1 = 0.01``, ``K2 = 0.03``, data
  range 1, population (not sample) covariances, computed per channel over the "valid"
  region (windows that lie inside the image, as in the mip-NeRF evaluation and
  ``skimage.metrics.structural_similarity(gaussian_weights=True)``), averaged over the map
  and then over the three channels. (3DGS's training-time SSIM zero-pads instead; that
  differs only in a 5-pixel border.)
* LPIPS is :mod:`conmax3d.bench.metrics.lpips` (v0.1 heads, inputs scaled to ``[-1, 1]``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from conmax3d.bench.metrics.lpips import NETS, lpips_distance
from conmax3d.errors import check_choice

#: PSNR of two identical images, in dB (the MSE floor ``1e-10``).
PSNR_CAP = 100.0
_MSE_FLOOR = 10.0 ** (-PSNR_CAP / 10.0)

SSIM_WINDOW = 11
SSIM_SIGMA = 1.5


def _as_float(img: np.ndarray) -> np.ndarray:
    arr = np.asarray(img)
    if arr.dtype == np.uint8:
        return arr.astype(np.float64) / 255.0
    return np.clip(arr.astype(np.float64), 0.0, 1.0)


def _check_pair(a: np.ndarray, b: np.ndarray) -> None:
    if a.shape != b.shape:
        raise ValueError(f"image shapes differ: {a.shape} vs {b.shape}")
    if a.ndim != 3 or a.shape[-1] != 3:
        raise ValueError(f"expected (H, W, 3) images, got shape {a.shape}")


def psnr(render: np.ndarray, target: np.ndarray) -> float:
    """PSNR in dB of ``render`` against ``target`` (capped at :data:`PSNR_CAP`)."""
    a, b = _as_float(render), _as_float(target)
    _check_pair(a, b)
    mse = float(np.mean((a - b) ** 2))
    return float(10.0 * np.log10(1.0 / max(mse, _MSE_FLOOR)))


def _gaussian_kernel(size: int, sigma: float) -> np.ndarray:
    x = np.arange(size, dtype=np.float64) - (size - 1) / 2.0
    g = np.exp(-(x**2) / (2.0 * sigma**2))
    return g / g.sum()


def _filter_valid(x: np.ndarray, g: np.ndarray) -> np.ndarray:
    """Separable correlation of a ``(H, W, C)`` array, keeping only full windows."""
    rows = _correlate_first_axis(x, g)
    return _correlate_first_axis(rows.swapaxes(0, 1), g).swapaxes(0, 1)


def _correlate_first_axis(x: np.ndarray, g: np.ndarray) -> np.ndarray:
    """Correlation of ``x`` with ``g`` along axis 0, full windows only."""
    n = x.shape[0] - g.size + 1
    out = g[0] * x[:n]
    for i in range(1, g.size):
        out = out + g[i] * x[i : i + n]
    return out


def ssim(render: np.ndarray, target: np.ndarray) -> float:
    """Mean SSIM of ``render`` against ``target`` (see the module docstring)."""
    a, b = _as_float(render), _as_float(target)
    _check_pair(a, b)
    if min(a.shape[0], a.shape[1]) < SSIM_WINDOW:
        raise ValueError(f"SSIM needs images of at least {SSIM_WINDOW}x{SSIM_WINDOW} pixels")
    g = _gaussian_kernel(SSIM_WINDOW, SSIM_SIGMA)
    c1, c2 = 0.01**2, 0.03**2
    mu_a, mu_b = _filter_valid(a, g), _filter_valid(b, g)
    var_a = _filter_valid(a * a, g) - mu_a**2
    var_b = _filter_valid(b * b, g) - mu_b**2
    cov = _filter_valid(a * b, g) - mu_a * mu_b
    num = (2 * mu_a * mu_b + c1) * (2 * cov + c2)
    den = (mu_a**2 + mu_b**2 + c1) * (var_a + var_b + c2)
    per_channel = (num / den).mean(axis=(0, 1))
    return float(per_channel.mean())


def evaluate(
    renders: np.ndarray | Sequence[np.ndarray],
    targets: np.ndarray | Sequence[np.ndarray],
    *,
    lpips_nets: Sequence[str] = ("alex", "vgg"),
    names: Sequence[str] | None = None,
    device: str | None = None,
) -> dict[str, Any]:
    """PSNR, SSIM and LPIPS of each render against its target, and their means.

    Args:
        renders: ``(m, H, W, 3)`` renders in ``[0, 1]`` (or a list of images).
        targets: The ground-truth test images, same shapes (uint8 or float).
        lpips_nets: LPIPS networks to compute ("alex", "vgg"); empty: no LPIPS.
        names: Optional view names stored with the per-view numbers.
        device: Torch device for LPIPS (None: the CPU).

    Returns:
        ``{"per_view": [{"name", "psnr", "ssim", "lpips_alex", ...}, ...],
        "mean": {"psnr": ..., ...}, "n_views": m}``.
    """
    r_list, t_list = list(renders), list(targets)
    if len(r_list) != len(t_list):
        raise ValueError(f"{len(r_list)} renders for {len(t_list)} targets")
    if names is not None and len(names) != len(r_list):
        raise ValueError(f"{len(names)} names for {len(r_list)} views")
    for net in lpips_nets:
        check_choice("lpips_nets", net, NETS)
    per_view: list[dict[str, Any]] = []
    for i, (r, t) in enumerate(zip(r_list, t_list, strict=True)):
        row: dict[str, Any] = {"name": names[i] if names is not None else str(i)}
        row["psnr"] = psnr(r, t)
        row["ssim"] = ssim(r, t)
        per_view.append(row)
    if r_list:
        for net in lpips_nets:
            # Grouped by shape so that every batch is one tensor.
            by_shape: dict[tuple[int, ...], list[int]] = {}
            for i, r in enumerate(r_list):
                by_shape.setdefault(np.shape(r), []).append(i)
            for idx in by_shape.values():
                a = np.stack([_as_float(r_list[i]) for i in idx])
                b = np.stack([_as_float(t_list[i]) for i in idx])
                d = lpips_distance(a, b, net=net, device=device)
                for i, v in zip(idx, d, strict=True):
                    per_view[i][f"lpips_{net}"] = float(v)
    keys = ["psnr", "ssim", *(f"lpips_{n}" for n in lpips_nets)]
    mean = {
        k: float(np.mean([row[k] for row in per_view])) if per_view else float("nan") for k in keys
    }
    return {"per_view": per_view, "mean": mean, "n_views": len(per_view)}
