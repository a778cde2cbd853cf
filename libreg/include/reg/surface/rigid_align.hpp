#pragma once
// Least-squares rigid or similarity alignment of matched landmarks (Umeyama 1991):
// finds R (rotation, det +1), s (scale, 1 unless allowed) and t minimising
// Σ_i w_i |s R a_i + t − b_i|². Points in mm; the result maps a-space into b-space.
// The fit itself is reg::umeyama (reg/core/umeyama.hpp), shared with
// reg/register/landmark_align; this wrapper adds weights' RMS and the degeneracy flag.
#include <Eigen/Core>
#include <vector>

#include "reg/transform/affine_transform.hpp"

namespace reg {

struct LandmarkAlignment {
  AffineTransform transform;     // b ≈ transform(a)
  Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();
  double scale = 1.0;
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();
  double rms_mm = 0;             // weighted RMS residual
  bool degenerate = false;       // fewer than 3 non-collinear points: rotation not unique
};

// Throws reg::Error for size mismatches, fewer than one point, NaN, or all-zero weights.
// Collinear or coincident input is not an error: the rotation about the degenerate
// direction is then the smallest one (and `degenerate` is set).
LandmarkAlignment surface_landmark_alignment(const std::vector<Eigen::Vector3d>& a, const std::vector<Eigen::Vector3d>& b,
                                             bool with_scale = false, const std::vector<double>& weights = {});

}  // namespace reg
