#pragma once
// Is the moving image's contrast a monotone function of the fixed image's? A test on the pair as it
// stands at the start of a registration (the initial transform applied), for rules that suit
// same-contrast pairs only (the FFD's smoothing on one grid, ffd_resolve_smoothing).
//
// Method: fixed voxels (inside the mask; a deterministic stride keeps at most max_samples of them)
// and the moving image's trilinear value at T(x); samples outside the moving image or non-finite
// are left out; both intensities clipped to their 1st-99th percentiles. The fixed range is cut
// into `bins` equal bins; with m̄_b the moving mean of bin b:
//   correlation ratio   η² = 1 − Σ_b Σ (m − m̄_b)² / Σ (m − m̄)²       (any function of f; Pearson 1905)
//   monotone fraction   R²_mono = 1 − [Σ_b Σ (m − m̄_b)² + Σ_b n_b (m̄_b − g_b)²] / Σ (m − m̄)²
// where g is the weighted isotonic (pool-adjacent-violators) fit of m̄_b, increasing or decreasing,
// whichever fits better. `monotone` holds when R²_mono ≥ kMonotoneShareOfDependence · η²: a
// monotone map explains nearly all of the dependence that any map of the fixed intensity explains.
// On the analytic phantom pairs: the same contrast (noise, misaligned by the known warp) and
// the inverted one give a share near 1; the non-monotone remap g(v) = (v − 450)²/200 far less
// (docs/register.md, session 16).
#include <string>

#include "reg/image/image.hpp"
#include "reg/transform/transform.hpp"

namespace reg {

inline constexpr double kMonotoneShareOfDependence = 0.97;

struct ContrastRelationParams {
  int bins = 64;                     // fixed-intensity bins (≥ 4)
  std::size_t max_samples = 200000;  // fixed voxels visited at most (a stride over the mask; ≥ 200)
};

struct ContrastRelation {
  double correlation_ratio = 0;  // η², in [0, 1]
  double monotone_fraction = 0;  // R²_mono, in [0, η²]
  int direction = 0;             // +1 increasing, −1 decreasing (the better isotonic fit)
  bool monotone = false;         // R²_mono ≥ kMonotoneShareOfDependence · η² (and η² > 0)
  std::size_t samples = 0;       // samples that entered
  // One line for notes: "monotone (increasing): R2 0.917 of eta2 0.917, 198453 samples".
  std::string summary() const;
};

// Throws (naming `what`) when fewer than 100 samples overlap, or the images are constant there.
ContrastRelation measure_contrast_relation(const ImageF& fixed, const ImageF& moving, const Mask* fixed_mask,
                                           const Transform* initial, const ContrastRelationParams& params = {},
                                           const std::string& what = "contrast");

}  // namespace reg
