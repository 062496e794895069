"""The 3DGS trainer: projection vs references, SSIM loss, densification, and a tiny scene."""

from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from conmax3d.bench.splat.base import Backend, ReconScene, TrainContext  # noqa: E402
from conmax3d.bench.splat.gaussians import project, random_points, render_cpu, sh_to_color  # noqa: E402
from conmax3d.bench.splat.ssim_loss import ssim  # noqa: E402
from conmax3d.bench.splat.trainer import TrainSettings, train_and_render  # noqa: E402

SPHERES = [
    ((-0.6, -0.2, 4.0), 0.5, (0.9, 0.2, 0.2)),
    ((0.5, 0.1, 3.6), 0.45, (0.2, 0.7, 0.3)),
    ((0.1, 0.6, 4.6), 0.4, (0.2, 0.3, 0.9)),
]


@pytest.fixture(autouse=True)
def _one_thread():
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)


def look_at(center, target):
    f = target - center
    f = f / np.linalg.norm(f)
    x = np.cross([0.0, 1.0, 0.0], f)
    x /= np.linalg.norm(x)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = x, np.cross(f, x), f, center
    return m


def trace(c2w, K, width, height):
    """Ray-trace shaded spheres before a checkered wall (independent of the splat renderer)."""
    j, i = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    d = np.stack([(j - K[0, 2]) / K[0, 0], (i - K[1, 2]) / K[1, 1], np.ones_like(j)], -1)
    d = d @ c2w[:3, :3].T
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    o = c2w[:3, 3]
    t_best = (6.0 - o[2]) / d[..., 2]
    p = o + t_best[..., None] * d
    chk = (np.floor(p[..., 0]) + np.floor(p[..., 1])) % 2
    img = np.where(chk[..., None] > 0, [0.85, 0.8, 0.6], [0.3, 0.35, 0.5])
    light = np.array([-0.5, -1.0, -0.6]) / np.linalg.norm([-0.5, -1.0, -0.6])
    for cen, r, col in SPHERES:
        oc = o - np.array(cen)
        b = (d * oc).sum(-1)
        disc = b * b - (oc * oc).sum() + r * r
        t = -b - np.sqrt(np.clip(disc, 0, None))
        hit = (disc > 0) & (t > 0) & (t < t_best)
        n = (o + t[..., None] * d - np.array(cen)) / r
        shade = 0.35 + 0.65 * np.clip(-(n * light).sum(-1), 0, 1)
        img = np.where(hit[..., None], np.array(col) * shade[..., None], img)
        t_best = np.where(hit, t, t_best)
    return img, o + t_best[..., None] * d


def toy_scene(width=64, height=48, n_train=8, n_test=2, n_points=1000, seed=0):
    """Forward-facing views of the toy; noisy visible surface points stand in for COLMAP's."""
    rng = np.random.default_rng(seed)
    K = np.array([[0.9 * width, 0, width / 2], [0, 0.9 * width, height / 2], [0, 0, 1.0]])
    n = n_train + n_test
    ang = np.linspace(0, 2 * np.pi, n, endpoint=False)
    c2w = np.stack(
        [
            look_at(np.array([0.4 * np.cos(a), 0.3 * np.sin(a), 0.0]), np.array([0.0, 0.0, 4.5]))
            for a in ang
        ]
    )
    K2 = K.copy()
    K2[:2] *= 2
    imgs, pts, cols = [], [], []
    for m in c2w:
        img = trace(m, K2, 2 * width, 2 * height)[0].reshape(height, 2, width, 2, 3).mean((1, 3))
        imgs.append(img)
        pts.append(trace(m, K, width, height)[1].reshape(-1, 3))
        cols.append(img.reshape(-1, 3))
    imgs = (np.clip(np.stack(imgs), 0, 1) * 255).round().astype(np.uint8)
    test = np.zeros(n, dtype=bool)
    test[np.linspace(0, n - 1, n_test).round().astype(int)] = True
    P = np.concatenate([p for p, t in zip(pts, test, strict=True) if not t])
    C = np.concatenate([c for c, t in zip(cols, test, strict=True) if not t])
    sel = rng.choice(len(P), n_points, replace=False)
    points = P[sel] * (1 + 0.01 * rng.normal(size=(n_points, 1)))
    colors = np.clip(C[sel] + 0.05 * rng.normal(size=(n_points, 3)), 0, 1)
    Ks = np.repeat(K[None], n, 0)
    scene = ReconScene(
        train_images=imgs[~test],
        train_c2w=c2w[~test],
        train_K=Ks[~test],
        test_c2w=c2w[test],
        test_K=Ks[test],
        points=points,
        colors=colors,
        near_far=np.array([2.0, 8.0]),
    )
    return scene, imgs[test]


def psnr(renders, gt):
    mse = ((renders - gt / 255.0) ** 2).reshape(len(gt), -1).mean(1)
    return float((-10 * np.log10(mse)).mean())


def random_gaussians(n, seed, dtype=torch.float64):
    g = torch.Generator().manual_seed(seed)
    means = torch.randn(n, 3, generator=g, dtype=dtype) * 2 + torch.tensor([0, 0, 5.0], dtype=dtype)
    quats = torch.randn(n, 4, generator=g, dtype=dtype)
    scales = torch.rand(n, 3, generator=g, dtype=dtype) * 0.3 + 0.01
    c2w = np.eye(4)
    c2w[:3, :3] = [[np.cos(0.3), 0, np.sin(0.3)], [0, 1, 0], [-np.sin(0.3), 0, np.cos(0.3)]]
    c2w[:3, 3] = [0.5, -0.2, 0.3]
    viewmat = torch.tensor(np.linalg.inv(c2w), dtype=dtype)
    K = torch.tensor([[60.0, 0, 31], [0, 62, 25], [0, 0, 1]], dtype=dtype)
    return means, quats, scales, viewmat, K


def test_projection_simple_case():
    # Isotropic Gaussian on the optical axis: conic = 1 / (sigma^2 f^2 / z^2 + 0.3).
    means = torch.tensor([[0.0, 0.0, 4.0]], dtype=torch.float64)
    quats = torch.tensor([[1.0, 0, 0, 0]], dtype=torch.float64)
    scales = torch.full((1, 3), 0.1, dtype=torch.float64)
    K = torch.tensor([[50.0, 0, 32], [0, 50, 24], [0, 0, 1]], dtype=torch.float64)
    m2, conics, depths, radii = project(
        means, quats, scales, torch.eye(4, dtype=torch.float64), K, 64, 48
    )
    var = (0.1 * 50 / 4) ** 2 + 0.3
    torch.testing.assert_close(m2, torch.tensor([[32.0, 24.0]], dtype=torch.float64))
    torch.testing.assert_close(conics, torch.tensor([[1 / var, 0, 1 / var]], dtype=torch.float64))
    assert float(depths[0]) == 4.0
    assert radii.tolist() == [[int(np.ceil(3.33 * np.sqrt(var)))] * 2]
    # Behind the camera: culled.
    _, _, _, radii = project(-means, quats, scales, torch.eye(4, dtype=torch.float64), K, 64, 48)
    assert radii.tolist() == [[0, 0]]


def test_projection_matches_gsplat_torch_reference():
    impl = pytest.importorskip("gsplat.cuda._torch_impl")
    means, quats, scales, viewmat, K = random_gaussians(300, 0)
    m2, conics, depths, radii = project(means, quats, scales, viewmat, K, 64, 48)
    covars, _ = impl._quat_scale_to_covar_preci(quats, scales, compute_preci=False)
    r_ref, m_ref, d_ref, c_ref, _ = impl._fully_fused_projection(
        means, covars, viewmat[None], K[None], 64, 48
    )
    vis = (radii > 0).all(-1)
    assert int(vis.sum()) > 50 and int((~vis).sum()) > 20
    assert torch.equal(radii, r_ref[0])
    torch.testing.assert_close(depths, d_ref[0])
    torch.testing.assert_close(m2[vis], m_ref[0][vis])
    torch.testing.assert_close(conics[vis], c_ref[0][vis])


def test_sh_degree1_matches_gsplat_torch_reference():
    impl = pytest.importorskip("gsplat.cuda._torch_impl")
    g = torch.Generator().manual_seed(1)
    coeffs = torch.randn(50, 4, 3, generator=g, dtype=torch.float64)
    dirs = torch.randn(50, 3, generator=g, dtype=torch.float64)
    ours = sh_to_color(coeffs[:, :1], coeffs[:, 1:], dirs, 1)
    ref = torch.clamp_min(impl._spherical_harmonics(1, dirs, coeffs) + 0.5, 0.0)
    torch.testing.assert_close(ours, ref)
    torch.testing.assert_close(
        sh_to_color(coeffs[:, :1], None, None, 0),
        torch.clamp_min(impl._spherical_harmonics(0, dirs, coeffs) + 0.5, 0),
    )


def test_render_gradients_reach_all_parameters():
    means, quats, scales, viewmat, K = random_gaussians(100, 2, dtype=torch.float32)
    params = {
        "means": means,
        "quats": quats,
        "scales": scales.log(),
        "opacities": torch.zeros(100),
        "sh0": torch.rand(100, 1, 3),
    }
    for p in params.values():
        p.requires_grad_(True)
    image, alpha, info = render_cpu(4)(params, viewmat, K, 64, 48, 0, torch.zeros(3))
    info["means2d"].retain_grad()
    assert image.shape == (48, 64, 3) and alpha.shape == (48, 64)
    assert info["means2d"].shape == (1, 100, 2) and info["radii"].shape == (1, 100, 2)
    (image.sum() + alpha.sum()).backward()
    for name, p in params.items():
        assert torch.isfinite(p.grad).all() and float(p.grad.abs().sum()) > 0, name
    assert float(info["means2d"].grad.abs().sum()) > 0


def test_ssim_loss_matches_skimage():
    from skimage.metrics import structural_similarity

    rng = np.random.default_rng(0)
    a = rng.uniform(0, 1, (30, 40, 3))
    b = np.clip(a + rng.normal(0, 0.1, a.shape), 0, 1)
    ref = structural_similarity(
        a,
        b,
        channel_axis=2,
        gaussian_weights=True,
        sigma=1.5,
        use_sample_covariance=False,
        data_range=1.0,
    )
    ours = float(ssim(torch.tensor(a), torch.tensor(b)))
    assert abs(ours - ref) < 1e-6
    assert float(ssim(torch.tensor(a), torch.tensor(a))) == pytest.approx(1.0)


def test_random_init_points_lie_in_frustums():
    scene, _ = toy_scene(n_points=10)
    pts = random_points(scene, 500, np.random.default_rng(0), 1.0)
    w2c = np.linalg.inv(scene.train_c2w)
    pc = np.einsum("cij,nj->cni", w2c[:, :3, :3], pts) + w2c[:, None, :3, 3]
    uv = np.einsum("cij,cnj->cni", scene.train_K, pc)
    uv = uv[..., :2] / uv[..., 2:]
    inside = (
        (pc[..., 2] >= 2.0 - 1e-9)
        & (pc[..., 2] <= 8.0 + 1e-9)
        & (uv[..., 0] >= 0)
        & (uv[..., 0] <= 64)
        & (uv[..., 1] >= 0)
        & (uv[..., 1] <= 48)
    )
    assert inside.any(0).all()  # every point is inside some training frustum


def test_tiny_scene_trains_to_psnr_floor():
    pytest.importorskip("gsplat", reason="the trainer needs conmax3d[bench]")
    scene, gt = toy_scene()
    ctx = TrainContext(seed=0, threads=1)
    before = train_and_render(scene, ctx, TrainSettings(iterations=1), render_cpu(8))
    rec = train_and_render(scene, ctx, TrainSettings(iterations=300), render_cpu(8))
    assert rec.renders.shape == gt.shape and rec.renders.dtype == np.float32
    assert 0 <= rec.renders.min() and rec.renders.max() <= 1
    p0, p1 = psnr(before.renders, gt), psnr(rec.renders, gt)
    assert p1 > 24.0 and p1 > p0 + 10, (p0, p1)
    assert rec.stats["iterations"] == 300 and rec.stats["final_loss"] < 0.1
    assert set(rec.timings) >= {"train", "render"}
    # Densification by gsplat's DefaultStrategy changed the count.
    assert rec.stats["n_gaussians"] != len(scene.points)


def test_densification_cap_and_random_init():
    pytest.importorskip("gsplat", reason="the trainer needs conmax3d[bench]")
    scene, _ = toy_scene(n_points=10)
    scene.points = scene.colors = None
    settings = TrainSettings(
        iterations=60,
        init_points=400,
        max_gaussians=500,
        refine_every=10,
        refine_start=5,
        refine_stop=50,
    )
    rec = train_and_render(scene, TrainContext(seed=1), settings, render_cpu(8))
    assert 400 < rec.stats["n_gaussians"] <= 500
    again = train_and_render(scene, TrainContext(seed=1), settings, render_cpu(8))
    np.testing.assert_array_equal(rec.renders, again.renders)  # seeded


def test_registered_backends():
    pytest.importorskip("gsplat", reason="the trainer needs conmax3d[bench]")
    from conmax3d.bench.splat.base import BACKENDS
    from conmax3d.errors import ConMax3DError, UsageError

    assert {"splat-cpu", "gsplat"} <= set(BACKENDS.names())
    cpu = BACKENDS.create("splat-cpu", iterations=20, tile=4)
    assert isinstance(cpu, Backend) and cpu.name == "splat-cpu"
    assert cpu.params()["tile"] == 4 and "name" not in cpu.params()
    with pytest.raises(UsageError):
        BACKENDS.create("splat-cpu", tile=0)
    with pytest.raises(UsageError):
        BACKENDS.create("splat-cpu", sh_degree=3)
    scene, _ = toy_scene(n_points=300)
    rec = cpu.fit_render(scene, TrainContext(seed=0))
    assert rec.renders.shape == (2, 48, 64, 3) and rec.stats["iterations"] == 20
    gs = BACKENDS.create("gsplat", iterations=10)
    assert isinstance(gs, Backend)
    if not torch.cuda.is_available():
        with pytest.raises(ConMax3DError, match="CUDA"):
            gs.fit_render(scene, TrainContext(seed=0))


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_gsplat_backend_trains_on_cuda():
    from conmax3d.bench.splat.backends import GsplatCUDA

    scene, gt = toy_scene()
    rec = GsplatCUDA(iterations=300, sh_degree=0).fit_render(scene, TrainContext(seed=0))
    assert psnr(rec.renders, gt) > 24.0
