#pragma once
// Interpolation in world coordinates with an explicit policy for points outside the grid.
// Linear: trilinear between voxel centres. Cubic: cubic B-spline (Unser 1993 prefilter),
// which interpolates the voxel values exactly and is C2.
#include <Eigen/Core>
#include <limits>

#include "reg/image/image.hpp"

namespace reg {

enum class Outside {
  Value,    // return the given padding value (default 0)
  Nearest,  // clamp to the border voxel
  NaN       // return NaN: callers exclude the sample (e.g. from a histogram)
};

struct OutsidePolicy {
  Outside mode = Outside::Value;
  double value = 0.0;
};

// Trilinear sample of a scalar image at a world point.
double sample_linear(const ImageF& image, const Eigen::Vector3d& world, OutsidePolicy outside = {});
// Trilinear sample at a continuous voxel index (for hot loops that already hold the index).
double sample_linear_index(const ImageF& image, const Eigen::Vector3d& index, OutsidePolicy outside = {});
// Nearest-voxel sample (labels).
template <class T>
T sample_nearest(const Image<T>& image, const Eigen::Vector3d& world, T outside_value = T{}) {
  const Eigen::Vector3d idx = image.geometry.to_index(world);
  int i = static_cast<int>(std::lround(idx[0])), j = static_cast<int>(std::lround(idx[1])),
      k = static_cast<int>(std::lround(idx[2]));
  if (i < 0 || j < 0 || k < 0 || i >= image.nx() || j >= image.ny() || k >= image.nz()) return outside_value;
  return image.at(i, j, k);
}
// Trilinear sample of a displacement field (mm); outside: zero vector or clamped.
Eigen::Vector3d sample_field(const DisplacementField& field, const Eigen::Vector3d& world,
                             bool clamp_outside = false);
// Spatial gradient (per mm, world axes) of the trilinear interpolant.
Eigen::Vector3d gradient_linear(const ImageF& image, const Eigen::Vector3d& world);

// Cubic B-spline interpolation: construct once (prefilters coefficients), sample many.
class CubicBSplineInterpolator {
 public:
  explicit CubicBSplineInterpolator(const ImageF& image);
  double operator()(const Eigen::Vector3d& world, OutsidePolicy outside = {}) const;
  // Value and world-space gradient (per mm).
  double value_and_gradient(const Eigen::Vector3d& world, Eigen::Vector3d& gradient,
                            OutsidePolicy outside = {}) const;
  const Geometry& geometry() const { return coefficients_.geometry; }
  // The prefiltered B-spline coefficients (same grid as the image), for hot loops that
  // evaluate the spline themselves (e.g. the registration metrics).
  const Image<double>& coefficients() const { return coefficients_; }

 private:
  Image<double> coefficients_;
};

}  // namespace reg
