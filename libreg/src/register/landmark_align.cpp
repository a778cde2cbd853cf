#include "reg/register/landmark_align.hpp"

#include <Eigen/Dense>
#include <Eigen/SVD>
#include <cmath>

#include "reg/core/error.hpp"
#include "reg/core/timer.hpp"
#include "reg/core/umeyama.hpp"

namespace reg {

LandmarkAlignResult align_landmarks(const std::vector<Eigen::Vector3d>& fixed, const std::vector<Eigen::Vector3d>& moving,
                                    LandmarkModel model) {
  Timer timer;
  const std::size_t n = fixed.size();
  if (moving.size() != n)
    fail("landmarks: " + std::to_string(n) + " fixed but " + std::to_string(moving.size()) + " moving points");
  const std::size_t need = model == LandmarkModel::Affine ? 4 : 3;
  if (n < need)
    fail("landmarks: " + std::to_string(n) + " matched pairs, at least " + std::to_string(need) + " needed for a" +
         (model == LandmarkModel::Affine ? "n affine" : model == LandmarkModel::Rigid ? " rigid" : " similarity") +
         " fit");
  for (std::size_t i = 0; i < n; ++i)
    if (!fixed[i].allFinite() || !moving[i].allFinite()) fail("landmarks: point " + std::to_string(i) + " is not finite");
  Eigen::Vector3d cf = Eigen::Vector3d::Zero(), cm = Eigen::Vector3d::Zero();
  for (std::size_t i = 0; i < n; ++i) {
    cf += fixed[i];
    cm += moving[i];
  }
  cf /= static_cast<double>(n);
  cm /= static_cast<double>(n);
  Eigen::Matrix3d Sff = Eigen::Matrix3d::Zero(), Smf = Eigen::Matrix3d::Zero();
  for (std::size_t i = 0; i < n; ++i) {
    const Eigen::Vector3d a = fixed[i] - cf, b = moving[i] - cm;
    Sff += a * a.transpose();
    Smf += b * a.transpose();
  }
  Sff /= static_cast<double>(n);
  Smf /= static_cast<double>(n);
  // Degeneracy from the spread of the fixed points (eigenvalues of their covariance, mm²).
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(Sff);
  const Eigen::Vector3d ev = es.eigenvalues();  // ascending
  const double scale2 = std::max(ev[2], 1e-300);
  if (ev[2] < 1e-12) fail("landmarks: all fixed points coincide");
  if (model != LandmarkModel::Affine && ev[1] < 1e-8 * scale2)
    fail("landmarks: fixed points are collinear; the rotation about their line is undetermined");
  if (model == LandmarkModel::Affine && ev[0] < 1e-8 * scale2)
    fail("landmarks: fixed points are coplanar; an affine fit needs points off a common plane");
  Eigen::Matrix3d A;
  if (model == LandmarkModel::Affine) {
    A = Smf * Sff.inverse();
  } else {
    const UmeyamaFit fit = umeyama(fixed, moving, model == LandmarkModel::Similarity);   // reg/core/umeyama.hpp
    A = fit.scale * fit.rotation;
  }
  Eigen::Matrix4d M = Eigen::Matrix4d::Identity();
  M.topLeftCorner<3, 3>() = A;
  M.topRightCorner<3, 1>() = cm - A * cf;
  LandmarkAlignResult r;
  r.transform = AffineTransform(M);
  double ss = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const double e = (r.transform.apply(fixed[i]) - moving[i]).norm();
    r.residual_mm.push_back(e);
    ss += e * e;
    r.max_mm = std::max(r.max_mm, e);
  }
  r.rms_mm = std::sqrt(ss / static_cast<double>(n));
  r.report.filter = "landmark-align";
  r.report.converged = true;  // closed form
  r.report.iterations = 1;
  r.report.residual = r.rms_mm;
  r.report.seconds = timer.seconds();
  r.report.details = {{"model", model == LandmarkModel::Rigid ? "rigid" : model == LandmarkModel::Similarity ? "similarity" : "affine"},
                      {"pairs", n}, {"rms_mm", r.rms_mm}, {"max_mm", r.max_mm}};
  return r;
}

LandmarkAlignResult align_landmarks(const PointSet& fixed, const PointSet& moving, LandmarkModel model) {
  const MatchedPoints m = match_by_name(fixed, moving);
  LandmarkAlignResult r = align_landmarks(m.a, m.b, model);
  r.report.details["names"] = m.names;
  return r;
}

}  // namespace reg
