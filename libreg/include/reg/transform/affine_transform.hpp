#pragma once
// Affine map y = A x + t (world mm), stored as a 4x4 homogeneous matrix.
#include <Eigen/Core>
#include <Eigen/Geometry>
#include <nlohmann/json.hpp>

#include "reg/transform/transform.hpp"

namespace reg {

class AffineTransform final : public Transform {
 public:
  AffineTransform() : matrix_(Eigen::Matrix4d::Identity()) {}
  explicit AffineTransform(const Eigen::Matrix4d& m);
  Eigen::Vector3d apply(const Eigen::Vector3d& world) const override;
  Eigen::Matrix3d jacobian(const Eigen::Vector3d&) const override { return matrix_.topLeftCorner<3, 3>(); }
  const Eigen::Matrix4d& matrix() const { return matrix_; }
  AffineTransform inverse() const;   // throws reg::Error if singular
  // Rotation (radians, about x then y then z, R = Rz Ry Rx), translation (mm),
  // scale and shear (xy, xz, yz) about `centre`: y = R·S·H·(x − c) + c + t.
  static AffineTransform from_parameters(const Eigen::Vector3d& rotation_rad, const Eigen::Vector3d& translation_mm,
                                         const Eigen::Vector3d& scale = Eigen::Vector3d::Ones(),
                                         const Eigen::Vector3d& shear = Eigen::Vector3d::Zero(),
                                         const Eigen::Vector3d& centre = Eigen::Vector3d::Zero());

 private:
  Eigen::Matrix4d matrix_;
};

// The 4x4 matrix (world mm RAS+) as rows of a JSON array: the reports' "matrix_ras".
nlohmann::json matrix_ras_json(const AffineTransform& t);

}  // namespace reg
