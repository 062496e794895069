"""The compiled CPU rasterizer against the dense pure-PyTorch reference (values, gradients)."""

from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from conmax3d.bench.splat.raster import bin_gaussians, load_extension, rasterize  # noqa: E402
from conmax3d.bench.splat.raster_ref import rasterize_reference  # noqa: E402


@pytest.fixture(scope="module", autouse=True)
def _one_thread():
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    load_extension()
    yield
    torch.set_num_threads(old)


def random_case(
    seed,
    n=40,
    width=23,
    height=17,
    dtype=torch.float64,
    opacity=(0.05, 1.0),
    sigma=(0.6, 4.0),
    margin=6.0,
):
    """Random projected Gaussians; radii are the 3.33-sigma boxes of their covariances."""
    rng = np.random.default_rng(seed)
    means = rng.uniform([-margin, -margin], [width + margin, height + margin], size=(n, 2))
    theta = rng.uniform(0, np.pi, n)
    s = rng.uniform(*sigma, size=(n, 2))
    rot = np.stack([np.cos(theta), -np.sin(theta), np.sin(theta), np.cos(theta)], -1)
    rot = rot.reshape(n, 2, 2)
    cov = rot @ (s[:, :, None] ** 2 * np.eye(2)) @ rot.transpose(0, 2, 1)
    inv = np.linalg.inv(cov)
    conics = np.stack([inv[:, 0, 0], inv[:, 0, 1], inv[:, 1, 1]], -1)
    radii = np.ceil(3.33 * np.sqrt(np.stack([cov[:, 0, 0], cov[:, 1, 1]], -1)))
    opac = rng.uniform(*opacity, size=n)
    colors = rng.uniform(0, 1, size=(n, 3))
    depths = rng.uniform(1, 10, size=n)
    bg = rng.uniform(0, 1, size=3)
    t = [torch.tensor(x, dtype=dtype) for x in (means, conics, opac, colors, depths, bg)]
    return (*t, torch.tensor(radii, dtype=torch.int32), width, height, rng)


def compare(case, tile, atol_value, rtol_grad):
    means, conics, opac, colors, depths, bg, radii, width, height, rng = case
    leaves = [x.clone().requires_grad_(True) for x in (means, conics, opac, colors, bg)]
    ref_leaves = [x.clone().requires_grad_(True) for x in (means, conics, opac, colors, bg)]
    img, alpha = rasterize(
        leaves[0],
        leaves[1],
        leaves[2],
        leaves[3],
        depths,
        radii,
        width,
        height,
        tile=tile,
        background=leaves[4],
    )
    rimg, ralpha = rasterize_reference(
        ref_leaves[0],
        ref_leaves[1],
        ref_leaves[2],
        ref_leaves[3],
        depths,
        width,
        height,
        ref_leaves[4],
    )
    np.testing.assert_allclose(img.detach().numpy(), rimg.detach().numpy(), atol=atol_value)
    np.testing.assert_allclose(alpha.detach().numpy(), ralpha.detach().numpy(), atol=atol_value)
    w_img = torch.tensor(rng.normal(size=img.shape), dtype=img.dtype)
    w_alpha = torch.tensor(rng.normal(size=alpha.shape), dtype=img.dtype)
    ((img * w_img).sum() + (alpha * w_alpha).sum()).backward()
    ((rimg * w_img).sum() + (ralpha * w_alpha).sum()).backward()
    for name, a, b in zip(
        ("means2d", "conics", "opacities", "colors", "background"), leaves, ref_leaves, strict=True
    ):
        ga, gb = a.grad.numpy(), b.grad.numpy()
        scale = max(np.abs(gb).max(), 1e-12)
        assert np.abs(ga - gb).max() <= rtol_grad * scale, (name, np.abs(ga - gb).max(), scale)
    return img, alpha


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
@pytest.mark.parametrize("tile", [4, 8, 16])
def test_matches_reference_float64(seed, tile):
    img, _ = compare(random_case(seed), tile, atol_value=1e-10, rtol_grad=1e-8)
    assert float(img.detach().std()) > 0.01  # the case is not trivially empty


def test_matches_reference_float32():
    compare(random_case(7, dtype=torch.float32), 8, atol_value=2e-6, rtol_grad=2e-5)


def test_saturation_and_early_stop():
    # Many near-opaque, wide Gaussians stacked: alpha hits the 0.99 clamp and T < 1e-4.
    case = random_case(11, n=30, opacity=(0.995, 1.0), sigma=(5.0, 9.0), margin=0.0)
    _, alpha = compare(case, 8, atol_value=1e-10, rtol_grad=1e-8)
    alpha = alpha.detach()
    # Without the T < 1e-4 stop, three 0.99 layers would already give alpha = 1 - 1e-6.
    assert 1 - 1e-3 < float(alpha.max()) < 1 - 0.9e-4
    assert float((alpha > 0.989).float().mean()) > 0.5


def test_straddling_tiles_and_image_border():
    # Small Gaussians placed exactly on tile corners and outside the image.
    case = list(random_case(5, n=12, sigma=(0.5, 1.5), margin=0.0))
    case[0] = torch.tensor(
        [
            [8.0, 8.0],
            [4.0, 12.0],
            [16.0, 4.0],
            [0.0, 0.0],
            [23.0, 17.0],
            [-2.0, 5.0],
            [25.0, 3.0],
            [11.5, 8.5],
            [7.9, 4.1],
            [12.0, 0.2],
            [20.0, 16.9],
            [3.0, 3.0],
        ],
        dtype=torch.float64,
    )
    for tile in (4, 8):
        compare(tuple(case), tile, atol_value=1e-10, rtol_grad=1e-8)


def test_all_transparent_gives_background():
    case = random_case(3, opacity=(0.0, 1.0 / 256.0))
    means, conics, opac, colors, depths, bg, radii, width, height, _ = case
    leaves = [x.clone().requires_grad_(True) for x in (means, conics, opac, colors)]
    img, alpha = rasterize(*leaves, depths, radii, width, height, tile=8, background=bg)
    assert torch.allclose(img, bg.expand(height, width, 3))
    assert float(alpha.detach().abs().max()) == 0.0
    img.sum().backward()
    for leaf in leaves:
        assert float(leaf.grad.abs().max()) == 0.0


def test_culled_gaussians_are_ignored():
    means, conics, opac, colors, depths, _, radii, width, height, _ = random_case(4)
    img, _ = rasterize(means, conics, opac, colors, depths, radii, width, height)
    radii2 = radii.clone()
    radii2[::2] = 0
    img2, _ = rasterize(means, conics, opac, colors, depths, radii2, width, height)
    keep = torch.arange(len(means)) % 2 == 1
    ref, _ = rasterize_reference(
        means[keep], conics[keep], opac[keep], colors[keep], depths[keep], width, height
    )
    assert not torch.allclose(img, img2)
    np.testing.assert_allclose(img2.numpy(), ref.numpy(), atol=1e-10)


def test_binning_lists_are_depth_sorted_and_complete():
    means, conics, opac, _, depths, _, radii, width, height, _ = random_case(9, n=60)
    tile = 4
    offsets, ids = bin_gaussians(means, radii, conics, opac, depths, width, height, tile)
    tw, th = -(-width // tile), -(-height // tile)
    assert offsets.shape == (tw * th + 1,)
    # brute force: pixel centres of the tile where some Gaussian reaches alpha >= 1/255
    ys, xs = torch.meshgrid(torch.arange(height) + 0.5, torch.arange(width) + 0.5, indexing="ij")
    dx = means[:, 0, None, None] - xs
    dy = means[:, 1, None, None] - ys
    a, b, c = (conics[:, i, None, None] for i in range(3))
    power = 0.5 * (a * dx * dx + c * dy * dy) + b * dx * dy
    reach = opac[:, None, None] * torch.exp(-power) >= 1 / 255  # (n, H, W)
    total = 0
    for t in range(tw * th):
        lst = ids[offsets[t] : offsets[t + 1]]
        assert torch.all(depths[lst][1:] >= depths[lst][:-1])
        x0, y0 = (t % tw) * tile, (t // tw) * tile
        hit = reach[:, y0 : y0 + tile, x0 : x0 + tile].flatten(1).any(1)
        assert set(torch.where(hit)[0].tolist()) <= set(lst.tolist())
        assert len(set(lst.tolist())) == len(lst)
        total += int(hit.sum())
    assert total > 0
    assert len(ids) < 2 * total  # the boxes are reasonably tight


def test_two_threads_match_one_and_are_reproducible():
    case = random_case(12, n=200, width=40, height=33)
    means, conics, opac, colors, depths, bg, radii, width, height, _ = case
    leaves = [x.clone().requires_grad_(True) for x in (means, conics, opac, colors)]

    def run():
        for x in leaves:
            x.grad = None
        img, _ = rasterize(*leaves, depths, radii, width, height, tile=4, background=bg)
        img.sum().backward()
        return img.detach(), [x.grad.clone() for x in leaves]

    img1, g1 = run()
    torch.set_num_threads(2)
    try:
        img2, g2 = run()
        _, g3 = run()
    finally:
        torch.set_num_threads(1)
    assert torch.equal(img1, img2)
    for a, b, c in zip(g1, g2, g3, strict=True):
        torch.testing.assert_close(a, b, atol=1e-12, rtol=1e-10)
        assert torch.equal(b, c)  # same thread count: bitwise the same


def test_non_finite_and_far_away_gaussians_are_skipped():
    means, conics, opac, colors, depths, _, radii, width, height, _ = random_case(13, n=20)
    ref, _ = rasterize(means, conics, opac, colors, depths, radii, width, height)
    extra_means = torch.tensor(
        [[float("nan"), 3.0], [1e30, 5.0], [-1e30, 5.0], [5.0, 5.0]], dtype=torch.float64
    )
    extra_depths = torch.tensor([1.0, 1.0, 1.0, float("nan")], dtype=torch.float64)
    m = torch.cat([means, extra_means])
    c = torch.cat([conics, conics[:4]])
    o = torch.cat([opac, torch.ones(4, dtype=torch.float64)])
    col = torch.cat([colors, colors[:4]])
    d = torch.cat([depths, extra_depths])
    r = torch.cat([radii, torch.full((4, 2), 10**6, dtype=torch.int32)])
    img, _ = rasterize(m, c, o, col, d, r, width, height)
    assert torch.equal(img, ref)


def test_build_lock_clears_the_lock_a_killed_build_left(tmp_path, caplog):
    from conmax3d.bench.splat.raster import build_lock

    (tmp_path / "lock").touch()  # torch's build lock, left by a build that was killed
    with caplog.at_level("WARNING"), build_lock(tmp_path):
        assert not (tmp_path / "lock").exists()
    assert "killed rasterizer build" in caplog.text


def test_build_lock_waits_for_a_live_build(tmp_path):
    import subprocess
    import sys
    import time

    from conmax3d.bench.splat.raster import build_lock

    # A live build holds the flock and its own lock file, and removes the file when done.
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import fcntl, os, sys, time\n"
            "f = open(sys.argv[1] + '/.conmax3d.flock', 'a+')\n"
            "fcntl.flock(f, fcntl.LOCK_EX)\n"
            "open(sys.argv[1] + '/lock', 'w').close()\n"
            "print('held', flush=True)\n"
            "time.sleep(1.0)\n"
            "os.remove(sys.argv[1] + '/lock')\n",
            str(tmp_path),
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
    t0 = time.perf_counter()
    with build_lock(tmp_path):
        waited = time.perf_counter() - t0
        assert holder.wait(timeout=30) == 0
    assert waited > 0.5
