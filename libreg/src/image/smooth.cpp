#include "reg/image/smooth.hpp"

#include <algorithm>
#include <cmath>
#include <vector>

namespace reg {

ImageF gaussian_smooth(const ImageF& image, double sigma_mm) {
  return gaussian_smooth(image, Eigen::Vector3d::Constant(sigma_mm));
}

ImageF gaussian_smooth(const ImageF& image, const Eigen::Vector3d& sigma_mm) {
  ImageF out = image;
  const auto& g = image.geometry;
  std::vector<float> tmp(out.voxels.size());
  for (int axis = 0; axis < 3; ++axis) {
    if (!(sigma_mm[axis] > 0)) continue;
    const double s = sigma_mm[axis] / g.spacing[axis];
    const int radius = std::max(1, static_cast<int>(std::ceil(3 * s)));
    std::vector<double> w(static_cast<std::size_t>(2 * radius + 1));
    double sum = 0;
    for (int r = -radius; r <= radius; ++r) sum += (w[static_cast<std::size_t>(r + radius)] = std::exp(-0.5 * r * r / (s * s)));
    for (double& x : w) x /= sum;
    const int n = g.size[axis];
    const std::size_t stride = axis == 0 ? 1 : (axis == 1 ? static_cast<std::size_t>(g.size[0])
                                                          : static_cast<std::size_t>(g.size[0]) * g.size[1]);
#pragma omp parallel for schedule(static)
    for (long q = 0; q < static_cast<long>(out.voxels.size()); ++q) {
      const float centre = out.voxels[static_cast<std::size_t>(q)];
      if (!std::isfinite(centre)) {
        tmp[static_cast<std::size_t>(q)] = centre;
        continue;
      }
      const int coord = static_cast<int>((static_cast<std::size_t>(q) / stride) % static_cast<std::size_t>(n));
      const std::size_t base = static_cast<std::size_t>(q) - static_cast<std::size_t>(coord) * stride;
      double acc = 0, weight = 0;
      bool gap = false;
      for (int r = -radius; r <= radius; ++r) {
        const int c = std::clamp(coord + r, 0, n - 1);
        const float v = out.voxels[base + static_cast<std::size_t>(c) * stride];
        const double wr = w[static_cast<std::size_t>(r + radius)];
        if (std::isfinite(v)) {
          acc += wr * v;
          weight += wr;
        } else {
          gap = true;
        }
      }
      tmp[static_cast<std::size_t>(q)] = static_cast<float>(gap ? acc / weight : acc);
    }
    out.voxels.swap(tmp);
  }
  return out;
}

}  // namespace reg
