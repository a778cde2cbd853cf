#pragma once
// A Transform maps points of its source space into its target space (world mm RAS+).
// Registration convention throughout regfem: a transform T from fixed to moving gives the
// pull-back warp  W(x) = M(T(x)), and its field u(x) = T(x) − x, so F(x) ≈ M(x + u(x)).
#include <Eigen/Core>
#include <memory>

#include "reg/image/image.hpp"

namespace reg {

class Transform {
 public:
  virtual ~Transform() = default;
  virtual Eigen::Vector3d apply(const Eigen::Vector3d& world) const = 0;
  // Spatial Jacobian dT/dx at a point. Default: central differences with step 1e-3 mm.
  virtual Eigen::Matrix3d jacobian(const Eigen::Vector3d& world) const;
  // u(x) = apply(x) − x at every voxel centre of `grid` (OpenMP; deterministic). Virtual so that a
  // transform with a faster exact route (BSplineTransform: separable passes) can take it.
  virtual DisplacementField rasterise(const Geometry& grid) const;
};

using TransformPtr = std::shared_ptr<const Transform>;

class IdentityTransform final : public Transform {
 public:
  Eigen::Vector3d apply(const Eigen::Vector3d& world) const override { return world; }
  Eigen::Matrix3d jacobian(const Eigen::Vector3d&) const override { return Eigen::Matrix3d::Identity(); }
};

}  // namespace reg
