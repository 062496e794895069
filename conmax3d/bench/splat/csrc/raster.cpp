// CPU tile rasterizer for 3D Gaussian Splatting, with an analytic backward pass.
//
// Inputs are already projected Gaussians: 2D means (pixels), conics (the upper triangle
// a, b, c of the inverse 2D covariance), opacities, colours, depths (sort keys) and
// per-axis pixel radii (0 = culled). Compositing follows the 3DGS rules:
//   alpha = min(0.99, o * exp(-power)), power = 0.5 (a dx^2 + c dy^2) + b dx dy;
//   a Gaussian with alpha < 1/255 (or power < 0) is skipped; the Gaussian that would bring
//   the transmittance below 1e-4 is not blended and ends the pixel.
// Pixel (row i, column j) is sampled at (j + 0.5, i + 0.5).
//
// Parallelism: OpenMP over tiles; inside a tile the loop runs Gaussian-outer, pixel-inner
// so that one Gaussian's parameters stay in registers while the tile's pixels stream.
// The backward pass walks each pixel's list back to front, recovering the transmittance
// by dividing by (1 - alpha); every thread accumulates into its own gradient buffer and
// the buffers are summed at the end (no atomics, and reproducible for a thread count).

#include <torch/extension.h>

#include <algorithm>
#include <cmath>
#include <vector>

#ifdef _OPENMP
#include <omp.h>
#endif

namespace {

constexpr int kMaxTile = 32;
constexpr double kAlphaMin = 1.0 / 255.0;
constexpr double kAlphaMax = 0.99;
constexpr double kTMin = 1e-4;

int thread_count() {
#ifdef _OPENMP
  return omp_get_max_threads();
#else
  return 1;
#endif
}

int thread_id() {
#ifdef _OPENMP
  return omp_get_thread_num();
#else
  return 0;
#endif
}

// Mahalanobis radius^2 inside which alpha = o exp(-power) can reach 1/255, slightly
// enlarged so that rounding never drops a Gaussian the exact alpha test would keep.
inline double power_limit(double o) {
  if (!(o * 255.0 > 1.0)) return -1.0;
  const double lim = std::log(255.0 * o);
  return lim * (1.0 + 1e-6) + 1e-6;
}

template <typename scalar_t>
void bin_impl(const scalar_t* means, const int32_t* radii, const scalar_t* conics,
              const scalar_t* opac, const scalar_t* depths, int64_t n, int64_t width,
              int64_t height, int64_t tile, std::vector<int64_t>& offsets,
              std::vector<int64_t>& ids) {
  const int64_t tw = (width + tile - 1) / tile;
  const int64_t th = (height + tile - 1) / tile;
  std::vector<int64_t> rect(4 * n, 0);
  std::vector<int64_t> counts(tw * th + 1, 0);
  std::vector<int64_t> binned;
  for (int64_t g = 0; g < n; ++g) {
    if (radii[2 * g] <= 0 || radii[2 * g + 1] <= 0) continue;
    const double mx = means[2 * g], my = means[2 * g + 1];
    if (!std::isfinite(mx) || !std::isfinite(my) || !std::isfinite((double)depths[g])) continue;
    // The box of the ellipse power = limit (tighter than 3.33 sigma for faint Gaussians):
    // its half-widths are sqrt(2 limit Sigma_xx), sqrt(2 limit Sigma_yy), Sigma = conic^-1.
    const double plim = power_limit(opac[g]);
    if (plim <= 0) continue;
    const double a = conics[3 * g], b = conics[3 * g + 1], c = conics[3 * g + 2];
    const double det = a * c - b * b;
    if (!(det > 0) || !(a > 0)) continue;
    const double rx = std::min<double>(radii[2 * g], std::sqrt(2.0 * plim * c / det) + 1e-3);
    const double ry = std::min<double>(radii[2 * g + 1], std::sqrt(2.0 * plim * a / det) + 1e-3);
    // Conservative tile range of the box [m - r, m + r] (pixel centres inside it), clamped
    // in floating point before the integer conversion.
    auto tile_of = [tile](double v, int64_t hi) {
      return (int64_t)std::clamp(std::floor(v / tile), -1.0, (double)hi);
    };
    const int64_t x0 = std::max<int64_t>(tile_of(mx - rx, tw), 0);
    const int64_t x1 = std::min<int64_t>(tile_of(mx + rx, tw) + 1, tw);
    const int64_t y0 = std::max<int64_t>(tile_of(my - ry, th), 0);
    const int64_t y1 = std::min<int64_t>(tile_of(my + ry, th) + 1, th);
    if (x0 >= x1 || y0 >= y1) continue;
    binned.push_back(g);
    rect[4 * g] = x0;
    rect[4 * g + 1] = x1;
    rect[4 * g + 2] = y0;
    rect[4 * g + 3] = y1;
    for (int64_t ty = y0; ty < y1; ++ty)
      for (int64_t tx = x0; tx < x1; ++tx) counts[ty * tw + tx + 1]++;
  }
  offsets.assign(tw * th + 1, 0);
  for (int64_t t = 0; t < tw * th; ++t) offsets[t + 1] = offsets[t] + counts[t + 1];
  ids.assign(offsets[tw * th], 0);
  // Visiting Gaussians front to back fills every tile's list already sorted by depth
  // (ties broken by index, like a stable sort).
  std::stable_sort(binned.begin(), binned.end(),
                   [depths](int64_t a, int64_t b) { return depths[a] < depths[b]; });
  std::vector<int64_t> cursor(offsets.begin(), offsets.end() - 1);
  for (int64_t g : binned) {
    for (int64_t ty = rect[4 * g + 2]; ty < rect[4 * g + 3]; ++ty)
      for (int64_t tx = rect[4 * g]; tx < rect[4 * g + 1]; ++tx) ids[cursor[ty * tw + tx]++] = g;
  }
}

template <typename scalar_t>
void forward_impl(const scalar_t* means, const scalar_t* conics, const scalar_t* opac,
                  const scalar_t* colors, const scalar_t* bg, const int64_t* offsets,
                  const int64_t* ids, int64_t width, int64_t height, int64_t tile,
                  scalar_t* out_img, scalar_t* out_T, int32_t* out_last) {
  const int64_t tw = (width + tile - 1) / tile;
  const int64_t th = (height + tile - 1) / tile;
#pragma omp parallel for schedule(dynamic, 1)
  for (int64_t t = 0; t < tw * th; ++t) {
    const int64_t x0 = (t % tw) * tile, y0 = (t / tw) * tile;
    const int64_t nx = std::min(tile, width - x0), ny = std::min(tile, height - y0);
    const int64_t np = nx * ny;
    scalar_t px[kMaxTile * kMaxTile], py[kMaxTile * kMaxTile];
    scalar_t T[kMaxTile * kMaxTile], C[3 * kMaxTile * kMaxTile];
    int32_t last[kMaxTile * kMaxTile];
    bool done[kMaxTile * kMaxTile];
    for (int64_t p = 0; p < np; ++p) {
      px[p] = (scalar_t)(x0 + p % nx) + (scalar_t)0.5;
      py[p] = (scalar_t)(y0 + p / nx) + (scalar_t)0.5;
      T[p] = 1;
      C[3 * p] = C[3 * p + 1] = C[3 * p + 2] = 0;
      last[p] = 0;
      done[p] = false;
    }
    int64_t n_done = 0;
    const int64_t begin = offsets[t], end = offsets[t + 1];
    for (int64_t k = begin; k < end && n_done < np; ++k) {
      const int64_t g = ids[k];
      const scalar_t mx = means[2 * g], my = means[2 * g + 1];
      const scalar_t a = conics[3 * g], b = conics[3 * g + 1], c = conics[3 * g + 2];
      const scalar_t o = opac[g];
      const scalar_t plim = (scalar_t)power_limit(o);
      const scalar_t r = colors[3 * g], gr = colors[3 * g + 1], bl = colors[3 * g + 2];
      for (int64_t p = 0; p < np; ++p) {
        if (done[p]) continue;
        const scalar_t dx = mx - px[p], dy = my - py[p];
        const scalar_t power = (scalar_t)0.5 * (a * dx * dx + c * dy * dy) + b * dx * dy;
        if (power < 0 || power > plim) continue;  // cheap pre-test before exp
        const scalar_t alpha = std::min((scalar_t)kAlphaMax, o * std::exp(-power));
        if (alpha < (scalar_t)kAlphaMin) continue;
        const scalar_t next_T = T[p] * (1 - alpha);
        if (next_T < (scalar_t)kTMin) {
          done[p] = true;
          ++n_done;
          continue;
        }
        const scalar_t w = alpha * T[p];
        C[3 * p] += w * r;
        C[3 * p + 1] += w * gr;
        C[3 * p + 2] += w * bl;
        T[p] = next_T;
        last[p] = (int32_t)(k - begin + 1);
      }
    }
    for (int64_t p = 0; p < np; ++p) {
      const int64_t pix = (y0 + p / nx) * width + (x0 + p % nx);
      for (int ch = 0; ch < 3; ++ch) out_img[3 * pix + ch] = C[3 * p + ch] + T[p] * bg[ch];
      out_T[pix] = T[p];
      out_last[pix] = last[p];
    }
  }
}

template <typename scalar_t>
void backward_impl(const scalar_t* means, const scalar_t* conics, const scalar_t* opac,
                   const scalar_t* colors, const scalar_t* bg, const int64_t* offsets,
                   const int64_t* ids, int64_t width, int64_t height, int64_t tile,
                   const scalar_t* fin_T, const int32_t* fin_last, const scalar_t* g_img,
                   const scalar_t* g_alpha, scalar_t* buffers, int64_t n) {
  const int64_t tw = (width + tile - 1) / tile;
  const int64_t th = (height + tile - 1) / tile;
  // Static round-robin tiles: each thread's accumulation order is fixed, so gradients are
  // reproducible for a given thread count.
#pragma omp parallel for schedule(static, 1)
  for (int64_t t = 0; t < tw * th; ++t) {
    scalar_t* grad = buffers + (int64_t)thread_id() * n * 9;
    const int64_t x0 = (t % tw) * tile, y0 = (t / tw) * tile;
    const int64_t nx = std::min(tile, width - x0), ny = std::min(tile, height - y0);
    const int64_t np = nx * ny;
    scalar_t px[kMaxTile * kMaxTile], py[kMaxTile * kMaxTile];
    scalar_t T[kMaxTile * kMaxTile], acc[3 * kMaxTile * kMaxTile];
    scalar_t dC[3 * kMaxTile * kMaxTile], dTf[kMaxTile * kMaxTile], Tf[kMaxTile * kMaxTile];
    int32_t last[kMaxTile * kMaxTile];
    int32_t max_last = 0;
    for (int64_t p = 0; p < np; ++p) {
      const int64_t pix = (y0 + p / nx) * width + (x0 + p % nx);
      px[p] = (scalar_t)(x0 + p % nx) + (scalar_t)0.5;
      py[p] = (scalar_t)(y0 + p / nx) + (scalar_t)0.5;
      T[p] = fin_T[pix];
      Tf[p] = fin_T[pix];
      last[p] = fin_last[pix];
      max_last = std::max(max_last, last[p]);
      for (int ch = 0; ch < 3; ++ch) {
        dC[3 * p + ch] = g_img[3 * pix + ch];
        acc[3 * p + ch] = T[p] * bg[ch];
      }
      // alpha_out = 1 - T_final, so dL/dT_final = -dL/dalpha_out.
      dTf[p] = -g_alpha[pix];
    }
    const int64_t begin = offsets[t];
    for (int64_t k = begin + max_last - 1; k >= begin; --k) {
      const int64_t g = ids[k];
      const int32_t pos = (int32_t)(k - begin);
      const scalar_t mx = means[2 * g], my = means[2 * g + 1];
      const scalar_t a = conics[3 * g], b = conics[3 * g + 1], c = conics[3 * g + 2];
      const scalar_t o = opac[g];
      const scalar_t plim = (scalar_t)power_limit(o);
      const scalar_t col[3] = {colors[3 * g], colors[3 * g + 1], colors[3 * g + 2]};
      scalar_t gm0 = 0, gm1 = 0, ga = 0, gb = 0, gc = 0, go = 0, gr = 0, gg = 0, gbl = 0;
      for (int64_t p = 0; p < np; ++p) {
        if (pos >= last[p]) continue;
        const scalar_t dx = mx - px[p], dy = my - py[p];
        const scalar_t power = (scalar_t)0.5 * (a * dx * dx + c * dy * dy) + b * dx * dy;
        if (power < 0 || power > plim) continue;
        const scalar_t vis = std::exp(-power);
        const scalar_t raw = o * vis;
        const scalar_t alpha = std::min((scalar_t)kAlphaMax, raw);
        if (alpha < (scalar_t)kAlphaMin) continue;
        const scalar_t inv = 1 / (1 - alpha);
        const scalar_t Tk = T[p] * inv;  // transmittance in front of this Gaussian
        const scalar_t w = alpha * Tk;
        gr += w * dC[3 * p];
        gg += w * dC[3 * p + 1];
        gbl += w * dC[3 * p + 2];
        scalar_t d_alpha = 0;
        for (int ch = 0; ch < 3; ++ch)
          d_alpha += dC[3 * p + ch] * (col[ch] * Tk - acc[3 * p + ch] * inv);
        d_alpha -= dTf[p] * Tf[p] * inv;
        for (int ch = 0; ch < 3; ++ch) acc[3 * p + ch] += w * col[ch];
        T[p] = Tk;
        if (raw < (scalar_t)kAlphaMax) {
          go += d_alpha * vis;
          const scalar_t d_power = -d_alpha * raw;
          ga += d_power * (scalar_t)0.5 * dx * dx;
          gb += d_power * dx * dy;
          gc += d_power * (scalar_t)0.5 * dy * dy;
          gm0 += d_power * (a * dx + b * dy);
          gm1 += d_power * (b * dx + c * dy);
        }
      }
      scalar_t* gp = grad + 9 * g;
      gp[0] += gm0;
      gp[1] += gm1;
      gp[2] += ga;
      gp[3] += gb;
      gp[4] += gc;
      gp[5] += go;
      gp[6] += gr;
      gp[7] += gg;
      gp[8] += gbl;
    }
  }
}

void check_inputs(const torch::Tensor& means, const torch::Tensor& conics,
                  const torch::Tensor& opac, const torch::Tensor& colors,
                  const torch::Tensor& bg, int64_t tile) {
  TORCH_CHECK(means.dim() == 2 && means.size(1) == 2, "means2d must be (n, 2)");
  const int64_t n = means.size(0);
  TORCH_CHECK(conics.sizes() == torch::IntArrayRef({n, 3}), "conics must be (n, 3)");
  TORCH_CHECK(opac.sizes() == torch::IntArrayRef({n}), "opacities must be (n,)");
  TORCH_CHECK(colors.sizes() == torch::IntArrayRef({n, 3}), "colors must be (n, 3)");
  TORCH_CHECK(bg.sizes() == torch::IntArrayRef({3}), "background must be (3,)");
  TORCH_CHECK(tile >= 1 && tile <= kMaxTile, "tile must be in [1, 32]");
  for (const auto* x : {&means, &conics, &opac, &colors, &bg}) {
    TORCH_CHECK(x->device().is_cpu(), "rasterizer inputs must be CPU tensors");
    TORCH_CHECK(x->is_contiguous(), "rasterizer inputs must be contiguous");
    TORCH_CHECK(x->scalar_type() == means.scalar_type(), "rasterizer inputs must share a dtype");
  }
}

}  // namespace

std::vector<torch::Tensor> bin_gaussians(torch::Tensor means, torch::Tensor radii,
                                         torch::Tensor conics, torch::Tensor opac,
                                         torch::Tensor depths, int64_t width, int64_t height,
                                         int64_t tile) {
  TORCH_CHECK(means.dim() == 2 && means.size(1) == 2 && means.is_contiguous(),
              "means2d must be contiguous (n, 2)");
  const int64_t n = means.size(0);
  TORCH_CHECK(radii.scalar_type() == torch::kInt32 && radii.is_contiguous() &&
                  radii.sizes() == torch::IntArrayRef({n, 2}),
              "radii must be contiguous int32 (n, 2)");
  TORCH_CHECK(depths.scalar_type() == means.scalar_type() && depths.is_contiguous() &&
                  depths.sizes() == torch::IntArrayRef({n}),
              "depths must be contiguous (n,) of the means' dtype");
  TORCH_CHECK(conics.scalar_type() == means.scalar_type() && conics.is_contiguous() &&
                  conics.sizes() == torch::IntArrayRef({n, 3}),
              "conics must be contiguous (n, 3) of the means' dtype");
  TORCH_CHECK(opac.scalar_type() == means.scalar_type() && opac.is_contiguous() &&
                  opac.sizes() == torch::IntArrayRef({n}),
              "opacities must be contiguous (n,) of the means' dtype");
  TORCH_CHECK(tile >= 1 && tile <= kMaxTile, "tile must be in [1, 32]");
  std::vector<int64_t> offsets, ids;
  AT_DISPATCH_FLOATING_TYPES(means.scalar_type(), "bin_gaussians", [&] {
    bin_impl<scalar_t>(means.data_ptr<scalar_t>(), radii.data_ptr<int32_t>(),
                       conics.data_ptr<scalar_t>(), opac.data_ptr<scalar_t>(),
                       depths.data_ptr<scalar_t>(), n, width, height, tile, offsets, ids);
  });
  auto opts = torch::TensorOptions().dtype(torch::kInt64);
  torch::Tensor t_off = torch::empty({(int64_t)offsets.size()}, opts);
  torch::Tensor t_ids = torch::empty({(int64_t)ids.size()}, opts);
  std::copy(offsets.begin(), offsets.end(), t_off.data_ptr<int64_t>());
  std::copy(ids.begin(), ids.end(), t_ids.data_ptr<int64_t>());
  return {t_off, t_ids};
}

std::vector<torch::Tensor> rasterize_forward(torch::Tensor means, torch::Tensor conics,
                                             torch::Tensor opac, torch::Tensor colors,
                                             torch::Tensor bg, torch::Tensor offsets,
                                             torch::Tensor ids, int64_t width, int64_t height,
                                             int64_t tile) {
  check_inputs(means, conics, opac, colors, bg, tile);
  auto opts = means.options();
  torch::Tensor img = torch::empty({height, width, 3}, opts);
  torch::Tensor fin_T = torch::empty({height, width}, opts);
  torch::Tensor last = torch::empty({height, width}, opts.dtype(torch::kInt32));
  AT_DISPATCH_FLOATING_TYPES(means.scalar_type(), "rasterize_forward", [&] {
    forward_impl<scalar_t>(means.data_ptr<scalar_t>(), conics.data_ptr<scalar_t>(),
                           opac.data_ptr<scalar_t>(), colors.data_ptr<scalar_t>(),
                           bg.data_ptr<scalar_t>(), offsets.data_ptr<int64_t>(),
                           ids.data_ptr<int64_t>(), width, height, tile,
                           img.data_ptr<scalar_t>(), fin_T.data_ptr<scalar_t>(),
                           last.data_ptr<int32_t>());
  });
  return {img, fin_T, last};
}

std::vector<torch::Tensor> rasterize_backward(torch::Tensor means, torch::Tensor conics,
                                              torch::Tensor opac, torch::Tensor colors,
                                              torch::Tensor bg, torch::Tensor offsets,
                                              torch::Tensor ids, int64_t width, int64_t height,
                                              int64_t tile, torch::Tensor fin_T,
                                              torch::Tensor last, torch::Tensor g_img,
                                              torch::Tensor g_alpha) {
  check_inputs(means, conics, opac, colors, bg, tile);
  g_img = g_img.contiguous().to(means.scalar_type());
  g_alpha = g_alpha.contiguous().to(means.scalar_type());
  const int64_t n = means.size(0);
  const int threads = thread_count();
  torch::Tensor buffers = torch::zeros({threads, n, 9}, means.options());
  AT_DISPATCH_FLOATING_TYPES(means.scalar_type(), "rasterize_backward", [&] {
    backward_impl<scalar_t>(means.data_ptr<scalar_t>(), conics.data_ptr<scalar_t>(),
                            opac.data_ptr<scalar_t>(), colors.data_ptr<scalar_t>(),
                            bg.data_ptr<scalar_t>(), offsets.data_ptr<int64_t>(),
                            ids.data_ptr<int64_t>(), width, height, tile,
                            fin_T.data_ptr<scalar_t>(), last.data_ptr<int32_t>(),
                            g_img.data_ptr<scalar_t>(), g_alpha.data_ptr<scalar_t>(),
                            buffers.data_ptr<scalar_t>(), n);
  });
  torch::Tensor grad = buffers.sum(0);
  return {grad.slice(1, 0, 2).contiguous(), grad.slice(1, 2, 5).contiguous(),
          grad.select(1, 5).contiguous(), grad.slice(1, 6, 9).contiguous()};
}

PYBIND11_MODULE(TORCH_EXTENSION_NAME, m) {
  m.def("bin_gaussians", &bin_gaussians, "Per-tile depth-sorted Gaussian lists");
  m.def("rasterize_forward", &rasterize_forward, "Tile rasterizer, forward");
  m.def("rasterize_backward", &rasterize_backward, "Tile rasterizer, analytic backward");
}
