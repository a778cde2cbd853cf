#include "reg/register/contrast_relation.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <vector>

#include "reg/core/error.hpp"
#include "reg/image/interpolate.hpp"

namespace reg {

namespace {

// Weighted isotonic (non-decreasing) regression of y by pool-adjacent-violators; empty bins (w 0)
// take no part and get their neighbour's pooled value.
std::vector<double> isotonic_increasing(const std::vector<double>& y, const std::vector<double>& w) {
  struct Block {
    double sum_wy, sum_w;
    std::size_t first, last;
  };
  std::vector<Block> blocks;
  for (std::size_t i = 0; i < y.size(); ++i) {
    if (w[i] <= 0) continue;
    blocks.push_back({w[i] * y[i], w[i], i, i});
    while (blocks.size() > 1) {
      const Block& b = blocks.back();
      const Block& a = blocks[blocks.size() - 2];
      if (a.sum_wy / a.sum_w <= b.sum_wy / b.sum_w) break;
      const Block merged{a.sum_wy + b.sum_wy, a.sum_w + b.sum_w, a.first, b.last};
      blocks.pop_back();
      blocks.back() = merged;
    }
  }
  std::vector<double> fit(y.size(), 0.0);
  for (const Block& b : blocks)
    for (std::size_t i = b.first; i <= b.last; ++i) fit[i] = b.sum_wy / b.sum_w;
  return fit;
}

double weighted_misfit(const std::vector<double>& y, const std::vector<double>& fit, const std::vector<double>& w) {
  double s = 0;
  for (std::size_t i = 0; i < y.size(); ++i) s += w[i] * (y[i] - fit[i]) * (y[i] - fit[i]);
  return s;
}

// The q-quantile of v (copied; v unchanged).
double quantile(std::vector<float> v, double q) {
  const auto k = static_cast<std::ptrdiff_t>(q * static_cast<double>(v.size() - 1));
  std::nth_element(v.begin(), v.begin() + k, v.end());
  return v[static_cast<std::size_t>(k)];
}

}  // namespace

std::string ContrastRelation::summary() const {
  char line[160];
  std::snprintf(line, sizeof line, "%s (%s): R2 %.3f of eta2 %.3f, %zu samples",
                monotone ? "monotone" : "not monotone", direction > 0 ? "increasing" : "decreasing",
                monotone_fraction, correlation_ratio, samples);
  return line;
}

ContrastRelation measure_contrast_relation(const ImageF& fixed, const ImageF& moving, const Mask* fixed_mask,
                                           const Transform* initial, const ContrastRelationParams& params,
                                           const std::string& what) {
  require(params.bins >= 4, what + ": the contrast test needs at least 4 bins");
  // A stride of ceil(candidates / max_samples) keeps more than max_samples / 2 of them: ≥ 200 leaves
  // the 100 the test needs wherever that many voxels overlap.
  require(params.max_samples >= 200, what + ": the contrast test needs max_samples >= 200");
  if (fixed_mask) require_congruent(fixed.geometry, "fixed image", fixed_mask->geometry, "fixed mask");
  const std::size_t n = fixed.voxels.size();
  std::size_t candidates = 0;
  for (std::size_t v = 0; v < n; ++v) candidates += !fixed_mask || fixed_mask->voxels[v];
  const std::size_t stride = std::max<std::size_t>(1, (candidates + params.max_samples - 1) / params.max_samples);

  std::vector<float> f, m;
  f.reserve(std::min(candidates, params.max_samples));
  m.reserve(f.capacity());
  const int nx = fixed.nx(), ny = fixed.ny();
  std::size_t seen = 0;
  for (std::size_t v = 0; v < n; ++v) {
    if (fixed_mask && !fixed_mask->voxels[v]) continue;
    if (seen++ % stride) continue;
    const float fv = fixed.voxels[v];
    if (!std::isfinite(fv)) continue;
    const int i = static_cast<int>(v % nx), j = static_cast<int>((v / nx) % ny), k = static_cast<int>(v / (nx * ny));
    const Eigen::Vector3d x = fixed.geometry.voxel_world(i, j, k);
    const double mv = sample_linear(moving, initial ? initial->apply(x) : x, {Outside::NaN});
    if (!std::isfinite(mv)) continue;
    f.push_back(fv);
    m.push_back(static_cast<float>(mv));
  }
  require(f.size() >= 100, what + ": fewer than 100 fixed voxels overlap the moving image for the contrast test");
  const double f_lo = quantile(f, 0.01), f_hi = quantile(f, 0.99);
  const double m_lo = quantile(m, 0.01), m_hi = quantile(m, 0.99);
  require(f_hi > f_lo && m_hi > m_lo, what + ": an image is constant where the pair overlaps (contrast test)");

  const int nb = params.bins;
  std::vector<double> count(nb, 0.0), sum(nb, 0.0), sum2(nb, 0.0);
  double total = 0, total2 = 0;
  for (std::size_t s = 0; s < f.size(); ++s) {
    const double fv = std::clamp<double>(f[s], f_lo, f_hi), mv = std::clamp<double>(m[s], m_lo, m_hi);
    const int b = std::min(nb - 1, static_cast<int>((fv - f_lo) / (f_hi - f_lo) * nb));
    count[b] += 1;
    sum[b] += mv;
    sum2[b] += mv * mv;
    total += mv;
    total2 += mv * mv;
  }
  const double ns = static_cast<double>(f.size());
  const double sst = total2 - total * total / ns;
  double ssw = 0;
  std::vector<double> mean(nb, 0.0);
  for (int b = 0; b < nb; ++b) {
    if (count[b] == 0) continue;
    mean[b] = sum[b] / count[b];
    ssw += sum2[b] - sum[b] * mean[b];
  }
  ContrastRelation r;
  r.samples = f.size();
  if (sst <= 0) return r;
  ssw = std::max(0.0, ssw);
  // Decreasing fit: the increasing fit of the negated means.
  std::vector<double> negated(nb);
  for (int b = 0; b < nb; ++b) negated[b] = -mean[b];
  const double up = weighted_misfit(mean, isotonic_increasing(mean, count), count);
  const double down = weighted_misfit(negated, isotonic_increasing(negated, count), count);
  r.direction = up <= down ? 1 : -1;
  r.correlation_ratio = std::clamp(1.0 - ssw / sst, 0.0, 1.0);
  r.monotone_fraction = std::clamp(1.0 - (ssw + std::min(up, down)) / sst, 0.0, r.correlation_ratio);
  r.monotone = r.correlation_ratio > 0 && r.monotone_fraction >= kMonotoneShareOfDependence * r.correlation_ratio;
  return r;
}

}  // namespace reg
