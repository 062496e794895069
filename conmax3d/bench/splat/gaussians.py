"""3D Gaussian Splatting model: EWA projection, colours, initialisation, the CPU renderer.

Parameters are a dict of ``torch.nn.Parameter`` in gsplat's layout (``means (N, 3)``,
``scales (N, 3)`` as logs, ``quats (N, 4)`` as ``(w, x, y, z)``, ``opacities (N,)`` as
logits, ``sh0 (N, 1, 3)`` and optionally ``shN (N, K, 3)``), so that gsplat's
``DefaultStrategy`` and ``rasterization`` work on them unchanged. The trainer is in
:mod:`conmax3d.bench.splat.trainer`; the backend-specific piece is the render function
(:data:`RenderFn`): :func:`render_cpu` here, ``gsplat.rasterization`` for the CUDA backend.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from conmax3d.bench.splat.base import ReconScene
from conmax3d.errors import InputError

if TYPE_CHECKING:
    import torch

log = logging.getLogger(__name__)

SH_C0 = 0.28209479177387814
SH_C1 = 0.4886025119029199

#: ``render(params, viewmat, K, width, height, sh_degree, background) -> (image (H, W, 3),
#: alpha (H, W), info)``; ``info`` carries what ``DefaultStrategy`` reads ("means2d" of
#: shape (1, N, 2) in the autograd graph, "radii" (1, N, 2), "width", "height",
#: "n_cameras", "gaussian_ids").
RenderFn = Callable[..., tuple[Any, Any, dict[str, Any]]]


def quat_to_rotmat(quats: torch.Tensor) -> torch.Tensor:
    """``(n, 4)`` quaternions ``(w, x, y, z)`` (any norm) to ``(n, 3, 3)`` rotations."""
    import torch

    q = quats / quats.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    w, x, y, z = q.unbind(-1)
    rows = [
        1 - 2 * (y * y + z * z),
        2 * (x * y - w * z),
        2 * (x * z + w * y),
        2 * (x * y + w * z),
        1 - 2 * (x * x + z * z),
        2 * (y * z - w * x),
        2 * (x * z - w * y),
        2 * (y * z + w * x),
        1 - 2 * (x * x + y * y),
    ]
    return torch.stack(rows, -1).reshape(-1, 3, 3)


def project(
    means: torch.Tensor,
    quats: torch.Tensor,
    scales: torch.Tensor,
    viewmat: torch.Tensor,
    K: torch.Tensor,
    width: int,
    height: int,
    *,
    near: float = 0.01,
    far: float = 1e10,
    eps2d: float = 0.3,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """EWA projection of 3D Gaussians into a pinhole camera (differentiable).

    ``Sigma = R S S^T R^T``; ``Sigma2d = J W Sigma W^T J^T + eps2d I`` with the Jacobian
    evaluated at a position clamped to 1.3x the field of view (as gsplat and 3DGS do).

    Args:
        means: ``(n, 3)`` world positions.
        quats: ``(n, 4)`` rotations ``(w, x, y, z)``.
        scales: ``(n, 3)`` standard deviations (not logs).
        viewmat: ``(4, 4)`` world-to-camera, OpenCV axes.
        K: ``(3, 3)`` intrinsics.
        width: Image width.
        height: Image height.
        near: Gaussians closer than this depth are culled.
        far: Gaussians farther than this depth are culled.
        eps2d: Screen-space dilation added to the 2D covariance.

    Returns:
        ``means2d (n, 2)``, ``conics (n, 3)``, ``depths (n,)``, and integer ``radii (n, 2)``
        (``ceil(3.33 sigma)`` per axis, 0 when culled: behind ``near``, past ``far``, or off
        screen).
    """
    import torch

    R, t = viewmat[:3, :3], viewmat[:3, 3]
    pc = means @ R.T + t
    z = pc[:, 2]
    valid = (z > near) & (z < far)
    zs = torch.where(valid, z, torch.ones_like(z))
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    tan_x, tan_y = 0.5 * width / fx, 0.5 * height / fy
    u = pc[:, 0] / zs
    v = pc[:, 1] / zs
    uc = torch.minimum(torch.maximum(u, -(cx / fx + 0.3 * tan_x)), (width - cx) / fx + 0.3 * tan_x)
    vc = torch.minimum(torch.maximum(v, -(cy / fy + 0.3 * tan_y)), (height - cy) / fy + 0.3 * tan_y)
    zero = torch.zeros_like(zs)
    J = torch.stack([fx / zs, zero, -fx * uc / zs, zero, fy / zs, -fy * vc / zs], -1).reshape(
        -1, 2, 3
    )
    M = R[None] @ quat_to_rotmat(quats) * scales[:, None, :]
    JM = J @ M
    cov = JM @ JM.transpose(1, 2)
    a = cov[:, 0, 0] + eps2d
    b = cov[:, 0, 1]
    c = cov[:, 1, 1] + eps2d
    det = a * c - b * b
    valid = valid & (det > 0)
    det_s = torch.where(valid, det, torch.ones_like(det))
    conics = torch.stack([c / det_s, -b / det_s, a / det_s], -1)
    means2d = torch.stack([fx * u + cx, fy * v + cy], -1)
    with torch.no_grad():
        radii = torch.ceil(3.33 * torch.sqrt(torch.stack([a, c], -1).clamp_min(0)))
        inside = (
            (means2d[:, 0] + radii[:, 0] > 0)
            & (means2d[:, 0] - radii[:, 0] < width)
            & (means2d[:, 1] + radii[:, 1] > 0)
            & (means2d[:, 1] - radii[:, 1] < height)
        )
        radii = torch.where((valid & inside)[:, None], radii, torch.zeros_like(radii))
    return means2d, conics, z, radii.to(torch.int32)


def sh_to_color(
    sh0: torch.Tensor, shN: torch.Tensor | None, dirs: torch.Tensor | None, degree: int
) -> torch.Tensor:
    """RGB from spherical-harmonic coefficients of degree 0 or 1 (3DGS sign convention).

    Args:
        sh0: ``(n, 1, 3)`` DC coefficients.
        shN: ``(n, 3, 3)`` degree-1 coefficients, or None.
        dirs: ``(n, 3)`` viewing directions (camera to Gaussian), for ``degree`` 1.
        degree: SH degree to evaluate (0 or 1).

    Returns:
        ``(n, 3)`` colours ``clamp_min(sh + 0.5, 0)``.
    """
    color = SH_C0 * sh0[:, 0]
    if degree >= 1 and shN is not None and dirs is not None:
        d = dirs / dirs.norm(dim=-1, keepdim=True).clamp_min(1e-12)
        x, y, z = d[:, 0:1], d[:, 1:2], d[:, 2:3]
        color = color + SH_C1 * (-y * shN[:, 0] + z * shN[:, 1] - x * shN[:, 2])
    return (color + 0.5).clamp_min(0.0)


def render_cpu(tile: int) -> RenderFn:
    """The CPU render function: torch projection, compiled tile rasterizer."""

    def render(
        params: dict[str, Any],
        viewmat: torch.Tensor,
        K: torch.Tensor,
        width: int,
        height: int,
        sh_degree: int,
        background: torch.Tensor,
    ) -> tuple[Any, Any, dict[str, Any]]:
        import torch

        from conmax3d.bench.splat.raster import rasterize

        means = params["means"]
        scales = torch.exp(params["scales"])
        means2d, conics, depths, radii = project(
            means, params["quats"], scales, viewmat, K, width, height
        )
        means2d = means2d[None]  # (1, N, 2): DefaultStrategy reads this tensor's .grad
        dirs = None
        if sh_degree > 0:
            campos = -viewmat[:3, :3].T @ viewmat[:3, 3]
            dirs = means - campos
        colors = sh_to_color(params["sh0"], params.get("shN"), dirs, sh_degree)
        opac = torch.sigmoid(params["opacities"])
        image, alpha = rasterize(
            means2d[0],
            conics,
            opac,
            colors,
            depths,
            radii,
            width,
            height,
            tile=tile,
            background=background,
        )
        info = {
            "means2d": means2d,
            "radii": radii[None],
            "width": width,
            "height": height,
            "n_cameras": 1,
            "gaussian_ids": None,
        }
        return image, alpha, info

    return render


def scene_scale(scene: ReconScene) -> float:
    """gsplat's scene scale: 1.1 x the largest camera distance from the cameras' centroid."""
    centers = scene.train_c2w[:, :3, 3]
    s = float(np.linalg.norm(centers - centers.mean(0), axis=1).max()) * 1.1
    if s > 1e-6:
        return s
    if scene.points is not None and len(scene.points) > 1:
        return float(np.linalg.norm(scene.points - scene.points.mean(0), axis=1).max()) * 0.1
    if scene.near_far is not None:
        return float(np.asarray(scene.near_far).reshape(-1)[-1]) * 0.1
    return 1.0


def random_points(scene: ReconScene, n: int, rng: np.random.Generator, scale: float) -> np.ndarray:
    """``n`` points inside random training cameras' frustums, uniform in disparity."""
    if scene.near_far is not None:
        near, far = (float(x) for x in np.asarray(scene.near_far, dtype=float).reshape(-1)[:2])
    else:
        near, far = 0.1 * scale, 10.0 * scale
        log.warning("no near_far and no points: random init between %.3g and %.3g", near, far)
    if not 0 < near < far:
        raise InputError(f"invalid near_far=({near}, {far}): expected 0 < near < far")
    width, height = scene.size
    cam = rng.integers(0, len(scene.train_c2w), n)
    pix = np.stack([rng.uniform(0, width, n), rng.uniform(0, height, n), np.ones(n)], -1)
    rays = np.einsum("nij,nj->ni", np.linalg.inv(scene.train_K[cam]), pix)
    depth = 1.0 / (1.0 / near + rng.uniform(0, 1, n) * (1.0 / far - 1.0 / near))
    pc = rays * depth[:, None]
    c2w = scene.train_c2w[cam]
    return np.einsum("nij,nj->ni", c2w[:, :3, :3], pc) + c2w[:, :3, 3]


def init_params(
    scene: ReconScene,
    *,
    seed: int,
    scale: float,
    max_gaussians: int = 200_000,
    init_points: int = 10_000,
    init_opacity: float = 0.1,
    sh_degree: int = 0,
    device: str = "cpu",
) -> dict[str, Any]:
    """Gaussians at the scene's points (or random in the frustums), gsplat-style."""
    import torch
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(seed)
    if scene.points is not None and len(scene.points) >= 4:
        pts = np.asarray(scene.points, dtype=np.float64)
        if scene.colors is not None:
            rgb = np.asarray(scene.colors, dtype=np.float64)
        else:
            rgb = np.full_like(pts, 0.5)
        if len(pts) > max_gaussians:
            keep = rng.choice(len(pts), max_gaussians, replace=False)
            pts, rgb = pts[keep], rgb[keep]
    else:
        pts = random_points(scene, min(init_points, max_gaussians), rng, scale)
        rgb = rng.uniform(0, 1, pts.shape)
    dist, _ = cKDTree(pts).query(pts, k=4)
    knn = np.sqrt((dist[:, 1:] ** 2).mean(1)).clip(min=1e-7)
    n = len(pts)

    def param(x: np.ndarray) -> torch.nn.Parameter:
        return torch.nn.Parameter(torch.tensor(x, dtype=torch.float32, device=device))

    params = {
        "means": param(pts),
        "scales": param(np.repeat(np.log(knn)[:, None], 3, 1)),
        "quats": param(rng.uniform(0, 1, (n, 4))),
        "opacities": param(
            np.full(n, math.log(init_opacity / (1 - init_opacity)))
            if init_opacity < 1
            else np.full(n, 10.0)
        ),
        "sh0": param(((rgb - 0.5) / SH_C0)[:, None, :]),
    }
    if sh_degree > 0:
        params["shN"] = param(np.zeros((n, (sh_degree + 1) ** 2 - 1, 3)))
    return params
