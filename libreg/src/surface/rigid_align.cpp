#include "reg/surface/rigid_align.hpp"

#include <algorithm>
#include <cmath>

#include "reg/core/error.hpp"
#include "reg/core/umeyama.hpp"

namespace reg {

LandmarkAlignment surface_landmark_alignment(const std::vector<Eigen::Vector3d>& a, const std::vector<Eigen::Vector3d>& b,
                                             bool with_scale, const std::vector<double>& weights) {
  const UmeyamaFit fit = umeyama(a, b, with_scale, weights);   // the one implementation (reg/core/umeyama.hpp)
  const double wsum = fit.weight_sum;
  LandmarkAlignment out;
  out.rotation = fit.rotation;
  out.scale = fit.scale;
  out.translation = fit.translation;
  const Eigen::Vector3d sv = fit.singular_values;
  out.degenerate = !(sv[1] > 1e-12 * std::max(1.0, sv[0]));
  Eigen::Matrix4d M = Eigen::Matrix4d::Identity();
  M.topLeftCorner<3, 3>() = out.scale * out.rotation;
  M.topRightCorner<3, 1>() = out.translation;
  out.transform = AffineTransform(M);
  double r2 = 0;
  for (std::size_t i = 0; i < a.size(); ++i) {
    const double w = (weights.empty() ? 1.0 : weights[i]) / wsum;
    r2 += w * (out.scale * out.rotation * a[i] + out.translation - b[i]).squaredNorm();
  }
  out.rms_mm = std::sqrt(r2);
  return out;
}

}  // namespace reg
