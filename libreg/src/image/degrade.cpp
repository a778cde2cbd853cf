#include "reg/image/degrade.hpp"

#include <cmath>
#include "reg/core/error.hpp"
#include "reg/core/random.hpp"

namespace reg {

ImageF bias_field(const Geometry& g, const DegradeParams& p) {
  require(std::isfinite(p.bias_amplitude) && std::abs(p.bias_amplitude) < 1, "bias amplitude must lie in (-1, 1)");
  require(p.bias_scale_mm > 0, "bias scale must be positive");
  SplitMixRng rng(static_cast<std::uint64_t>(p.seed) * 2654435761u + 17);
  const auto U = [](SplitMixRng& r) { return r.uniform(); };
  constexpr int kTerms = 4;
  Eigen::Vector3d k[kTerms];
  double phase[kTerms];
  for (int t = 0; t < kTerms; ++t) {
    Eigen::Vector3d dir(U(rng) - 0.5, U(rng) - 0.5, U(rng) - 0.5);
    k[t] = dir.normalized() * (2 * M_PI / p.bias_scale_mm) * (0.5 + 0.5 * U(rng));
    phase[t] = 2 * M_PI * U(rng);
  }
  ImageF b(g);
#pragma omp parallel for schedule(static)
  for (int kk = 0; kk < g.size[2]; ++kk)
    for (int j = 0; j < g.size[1]; ++j)
      for (int i = 0; i < g.size[0]; ++i) {
        const Eigen::Vector3d x = g.voxel_world(i, j, kk);
        double s = 0;
        for (int t = 0; t < kTerms; ++t) s += std::cos(k[t].dot(x) + phase[t]);
        b.at(i, j, kk) = static_cast<float>(1 + p.bias_amplitude * s / kTerms);
      }
  return b;
}

ImageF degrade_image(const ImageF& image, const DegradeParams& p) {
  require(std::isfinite(p.noise_sigma) && p.noise_sigma >= 0, "noise sigma must be >= 0");
  ImageF out = image;
  if (p.bias_amplitude != 0) {
    const ImageF b = bias_field(image.geometry, p);
    for (std::size_t q = 0; q < out.voxels.size(); ++q) out.voxels[q] *= b.voxels[q];
  }
  if (p.noise_sigma > 0) {
    // Two normals hashed from (seed, voxel): identical for any thread count and platform.
    const std::uint64_t seed = splitmix64(static_cast<std::uint64_t>(p.seed) ^ 0x5269636961ull);
    const auto n = static_cast<std::ptrdiff_t>(out.voxels.size());
#pragma omp parallel for schedule(static)
    for (std::ptrdiff_t q = 0; q < n; ++q) {
      double n1, n2;
      hashed_normals(seed, static_cast<std::uint64_t>(q), n1, n2);
      const double re = out.voxels[q] + p.noise_sigma * n1, im = p.noise_sigma * n2;
      out.voxels[q] = static_cast<float>(std::sqrt(re * re + im * im));
    }
  }
  return out;
}

}  // namespace reg
