#pragma once
// Intensity-based rigid (6 DOF) and affine (12 DOF: translation, rotation, shear, anisotropic
// scaling) registration maximising normalised mutual information (Studholme et al. 1999) —
// the "rigid component" of IRTK's T_r in the seed's §2.3 — over a Gaussian-like image pyramid,
// with the same B-spline Parzen joint histogram and analytic gradient as the FFD, and
// Polak–Ribière conjugate gradient in parameters scaled to mm of motion.
//
// The result T maps fixed to moving (world mm RAS+), W(x) = M(T(x)):
//   T = T_init ∘ A(p),  A(p)(x) = R·S·H·(x − c) + c + t  (AffineTransform::from_parameters),
// c = the centroid of the fixed mask (or the fixed image centre); S = exp(log-scales).
// T_init is an optional affine (e.g. from align_landmarks), identity by default.
#include <optional>

#include "reg/core/progress.hpp"
#include "reg/core/report.hpp"
#include "reg/image/image.hpp"
#include "reg/register/similarity_metric.hpp"
#include "reg/transform/affine_transform.hpp"

namespace reg {

struct AffineParams {
  bool rigid = false;            // 6 DOF (rotation + translation) instead of 12
  SimilarityMetric metric = SimilarityMetric::NMI;
  int levels = 3;                // pyramid levels
  int bins = 64;                 // NMI histogram bins
  MovingInterpolation interpolation = MovingInterpolation::Cubic;  // moving-image sampling (similarity_metric.hpp)
  int max_iterations = 100;      // CG iterations per level
  double tolerance = 1e-6;       // relative energy decrease below which a level has converged
  double max_step_voxels = 1;    // largest line-search step (voxels of the level, as mm of motion)
  double sampling = 1;           // fraction (0,1] of mask voxels used (deterministic subsample)
  double clip_low_percentile = 1, clip_high_percentile = 99;
  int min_level_size = 16;
  // Gaussian σ (mm per grid axis of each image) applied after the clipping; zero: none (reg-affine).
  // The FFD's affine stage passes the lattice levels' smoothing (ffd_affine_first_params).
  Eigen::Vector3d smoothing_fixed_mm = Eigen::Vector3d::Zero(), smoothing_moving_mm = Eigen::Vector3d::Zero();
};

struct AffineResult {
  AffineTransform transform;     // fixed → moving, includes the initial transform
  Eigen::Matrix<double, 12, 1> parameters = Eigen::Matrix<double, 12, 1>::Zero();  // rot(3, rad) t(3, mm) log-scale(3) shear(3)
  Report report;
};

class AffineRegistration {
 public:
  explicit AffineRegistration(AffineParams params = {});
  AffineRegistration& initial(const AffineTransform& t);
  AffineRegistration& fixed_mask(const Mask& m);
  const AffineParams& params() const { return params_; }
  // Throws reg::Error for constant images, an empty mask, non-overlapping images.
  AffineResult run(const ImageF& fixed, const ImageF& moving, Progress& progress) const;

 private:
  AffineParams params_;
  AffineTransform initial_;
  std::optional<Mask> mask_;
};

}  // namespace reg
