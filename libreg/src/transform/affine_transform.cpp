#include "reg/transform/affine_transform.hpp"

#include <Eigen/LU>
#include <cmath>

#include "reg/core/error.hpp"

namespace reg {

AffineTransform::AffineTransform(const Eigen::Matrix4d& m) : matrix_(m) {
  require(m.allFinite(), "affine matrix is not finite");
}

Eigen::Vector3d AffineTransform::apply(const Eigen::Vector3d& x) const {
  return matrix_.topLeftCorner<3, 3>() * x + matrix_.topRightCorner<3, 1>();
}

AffineTransform AffineTransform::inverse() const {
  const double det = matrix_.topLeftCorner<3, 3>().determinant();
  require(std::abs(det) > 1e-12, "affine matrix is singular and cannot be inverted");
  return AffineTransform(matrix_.inverse());
}

AffineTransform AffineTransform::from_parameters(const Eigen::Vector3d& r, const Eigen::Vector3d& t,
                                                 const Eigen::Vector3d& scale, const Eigen::Vector3d& shear,
                                                 const Eigen::Vector3d& c) {
  const Eigen::Matrix3d R = (Eigen::AngleAxisd(r[2], Eigen::Vector3d::UnitZ()) *
                             Eigen::AngleAxisd(r[1], Eigen::Vector3d::UnitY()) *
                             Eigen::AngleAxisd(r[0], Eigen::Vector3d::UnitX()))
                                .toRotationMatrix();
  Eigen::Matrix3d H = Eigen::Matrix3d::Identity();
  H(0, 1) = shear[0];
  H(0, 2) = shear[1];
  H(1, 2) = shear[2];
  const Eigen::Matrix3d A = R * scale.asDiagonal() * H;
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() = A;
  m.topRightCorner<3, 1>() = c + t - A * c;
  return AffineTransform(m);
}

nlohmann::json matrix_ras_json(const AffineTransform& t) {
  nlohmann::json rows = nlohmann::json::array();
  for (int i = 0; i < 4; ++i) rows.push_back({t.matrix()(i, 0), t.matrix()(i, 1), t.matrix()(i, 2), t.matrix()(i, 3)});
  return rows;
}

}  // namespace reg
