#pragma once
// The one least-squares rigid / similarity fit of matched 3-D points in regfem (Umeyama
// 1991, IEEE TPAMI 13(4)): R (proper rotation, det +1), s and t minimising
//   Σ_i w_i |s R a_i + t − b_i|²          (points in mm; b ≈ s R a + t)
// by the SVD of the weighted cross-covariance. Used by reg/register/landmark_align
// (registration initialisation) and reg/surface/rigid_align (surface pre-alignment), which
// add their own checks for degenerate input on top of it.
#include <Eigen/Core>
#include <vector>

namespace reg {

struct UmeyamaFit {
  Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();
  double scale = 1.0;                                   // 1 unless with_scale
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();
  Eigen::Vector3d singular_values = Eigen::Vector3d::Zero();   // of the cross-covariance, descending (mm²)
  Eigen::Matrix3d source_covariance = Eigen::Matrix3d::Zero(); // weighted covariance of a (mm²)
  double weight_sum = 0;
};

// a[i] ↔ b[i]; weights empty (all 1) or one per pair, ≥ 0, not all zero. Throws reg::Error
// for empty or mismatched lists, non-finite points or bad weights. Degenerate input
// (coincident or collinear points) is NOT an error here: the rotation about the
// undetermined direction is the smallest one; callers judge singular_values /
// source_covariance.
UmeyamaFit umeyama(const std::vector<Eigen::Vector3d>& a, const std::vector<Eigen::Vector3d>& b, bool with_scale,
                   const std::vector<double>& weights = {});

}  // namespace reg
