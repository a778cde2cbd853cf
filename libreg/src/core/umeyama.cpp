#include "reg/core/umeyama.hpp"

#include <Eigen/LU>
#include <Eigen/SVD>
#include <cmath>
#include <string>

#include "reg/core/error.hpp"

namespace reg {

UmeyamaFit umeyama(const std::vector<Eigen::Vector3d>& a, const std::vector<Eigen::Vector3d>& b, bool with_scale,
                   const std::vector<double>& weights) {
  require(!a.empty() && a.size() == b.size(), "landmark alignment: need matched, non-empty point lists (" +
                                                  std::to_string(a.size()) + " vs " + std::to_string(b.size()) + ")");
  require(weights.empty() || weights.size() == a.size(), "landmark alignment: one weight per point");
  double wsum = 0;
  Eigen::Vector3d ma = Eigen::Vector3d::Zero(), mb = Eigen::Vector3d::Zero();
  for (std::size_t i = 0; i < a.size(); ++i) {
    require(a[i].allFinite() && b[i].allFinite(), "landmark alignment: point " + std::to_string(i) + " is not finite");
    const double w = weights.empty() ? 1.0 : weights[i];
    require(std::isfinite(w) && w >= 0, "landmark alignment: weights must be finite and >= 0");
    wsum += w;
    ma += w * a[i];
    mb += w * b[i];
  }
  require(wsum > 0, "landmark alignment: all weights are zero");
  ma /= wsum;
  mb /= wsum;
  UmeyamaFit out;
  out.weight_sum = wsum;
  Eigen::Matrix3d C = Eigen::Matrix3d::Zero();
  for (std::size_t i = 0; i < a.size(); ++i) {
    const double w = (weights.empty() ? 1.0 : weights[i]) / wsum;
    const Eigen::Vector3d da = a[i] - ma;
    C += w * (b[i] - mb) * da.transpose();
    out.source_covariance += w * da * da.transpose();
  }
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(C, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d S = Eigen::Matrix3d::Identity();
  if ((svd.matrixU() * svd.matrixV().transpose()).determinant() < 0) S(2, 2) = -1;
  out.rotation = svd.matrixU() * S * svd.matrixV().transpose();
  out.singular_values = svd.singularValues();
  const double var_a = out.source_covariance.trace();
  if (with_scale && var_a > 0) out.scale = (out.singular_values.asDiagonal() * S).trace() / var_a;
  out.translation = mb - out.scale * out.rotation * ma;
  return out;
}

}  // namespace reg
