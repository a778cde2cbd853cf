#pragma once
// Landmark-driven LDDMM by geodesic shooting (Joshi & Miller 2000; Miller, Trouvé & Younes
// 2006; Vaillant et al. 2004), with per-landmark weights and an optional mask/SDF term as
// in the seed's ground-truth energy (seed 001 §7.3.2: image term + spring term + regularity):
//
//   E(p0) = γ·H(c0, p0) + Σ_i w_i |φ1(s_i) − t_i|² + λ_I · (1/S) Σ_s (T(φ1(x_s)) − A(x_s))²
//
//   s_i, t_i   source (prone) and target (supine) landmarks, mm; w_i ≥ 0 their weights
//   (sliding landmarks, LandmarkLddmm::sliding_normals: the term is w_i ((φ1(s_i) − t_i)·n_i)²
//   with a unit normal n_i, so s_i may move freely in the plane through t_i normal to n_i —
//   a sliding surface such as the chest wall, with t_i = s_i, to first order in the slide)
//   c0, p0     control points and their initial momenta (the unknowns), mm
//   γ          `regularity` (dimensionless); H in mm² (see hamiltonian.hpp)
//   A, T       source and target mask images (smoothed) or SDFs (mm), sampled at S points
//              x_s of A's boundary band; λ_I `image weight` (mm² per unit²)
//
// Control points (Deformetrica style): `Landmarks` carries one momentum per landmark
// (Joshi–Miller "dense" mode; coincident landmarks are merged, with a message);
// `Grid` carries them on a regular grid of spacing `control_spacing_mm` (default: the
// smallest σ) over the landmarks' bounding box, the landmarks being flowed passively —
// O(T·N·M) instead of O(T·N²), and coincident landmarks cannot make K singular.
// Optimiser: L-BFGS (NLopt LD_LBFGS) on p0, gradient by the discrete adjoint of the
// shooting (shooting.hpp), started from the minimiser of the linearised energy.
#include <optional>
#include <vector>

#include <Eigen/Core>

#include "reg/core/progress.hpp"
#include "reg/core/report.hpp"
#include "reg/image/image.hpp"
#include "reg/lddmm/shooting.hpp"

namespace reg {

enum class ControlPointMode { Auto, Landmarks, Grid };

struct LddmmImageTerm {
  ImageF source;                 // prone: binary mask or SDF (mm), any grid
  ImageF target;                 // supine: the same kind as the source
  double weight = 1.0;           // λ_I
  double mask_smoothing_mm = 3;  // binary masks are smoothed by a Gaussian of this σ (mm)
  double sdf_band_mm = 6;        // SDFs: samples where |A| < band
  int max_samples = 3000;        // sample points x_s (a deterministic stride subsample)
};

struct LandmarkLddmmParams {
  std::vector<KernelScale> kernel{KernelScale{20.0, 1.0}};   // σ in mm (std. dev.), weights
  int time_steps = 10;
  Integrator integrator = Integrator::RK4;
  double regularity = 0.01;                 // γ
  ControlPointMode control_points = ControlPointMode::Auto;
  int auto_grid_above = 800;                // Auto: a grid above this many landmarks
  double control_spacing_mm = 0;            // Grid: 0 → the smallest σ
  int max_control_points = 20000;           // Grid: refuse larger grids (clear error)
  double merge_distance_mm = 1e-3;          // Landmarks: merge sources closer than this
  int max_iterations = 200;                 // L-BFGS evaluations (cap)
  double tolerance = 1e-7;                  // relative change of E between iterations
  int lbfgs_memory = 10;
  bool linearised_start = true;             // start from the linearised minimiser
};

struct LandmarkLddmmResult {
  LddmmGeodesic geodesic;                   // c0, p0 and the shooting settings
  std::vector<Eigen::Vector3d> deformed;    // φ1(s_i), one per input landmark (mm)
  std::vector<double> errors_mm;            // |φ1(s_i) − t_i|
  double energy = 0, regularity_term = 0, landmark_term = 0, image_term = 0;
  double hamiltonian_start = 0, hamiltonian_end = 0;   // H(0), H(1): conservation check
  int merged_landmarks = 0;                 // coincident sources merged (Landmarks mode)
  Report report;
};

// The objective as a function of p0 (exposed for tests: gradient against finite differences).
class LddmmObjective {
 public:
  // control: c0 (3M); passive: x0 (3N, landmarks then image samples); the first
  // `landmark_count` passive points — or, when match_controls, the control points —
  // are matched to `targets` with `weights`.
  LddmmObjective(GeodesicShooting shooting, FlatPoints control, FlatPoints passive, bool match_controls,
                 FlatPoints targets, std::vector<double> weights, double regularity);
  // Image samples (appended to the passive points by the caller): A(x_s) values and the
  // target image; weight λ_I.
  void set_image_term(const ImageF* target, std::vector<double> source_values, std::size_t first_sample,
                      double weight);
  // Unit normals of sliding matched points (3 per matched point; a zero vector: matched in full).
  void set_normals(FlatPoints normals) { normals_ = std::move(normals); }
  double evaluate(const FlatPoints& p0, FlatPoints* gradient) const;
  struct Parts { double regularity = 0, landmarks = 0, image = 0; };
  Parts parts(const FlatPoints& p0) const;
  std::size_t unknowns() const { return control_.size(); }
  int evaluations() const { return evaluations_; }

 private:
  GeodesicShooting shooting_;
  FlatPoints control_, passive_, targets_;
  bool match_controls_;
  std::vector<double> weights_;
  FlatPoints normals_;   // empty: every point matched in full
  double regularity_;
  const ImageF* image_target_ = nullptr;
  std::vector<double> image_source_values_;
  std::size_t image_first_ = 0;
  double image_weight_ = 0;
  mutable int evaluations_ = 0;
  double terminal(const ShootingState& z1, ShootingState* lambda, Parts* parts) const;
};

class LandmarkLddmm {
 public:
  explicit LandmarkLddmm(LandmarkLddmmParams params = {});
  LandmarkLddmm& image_term(LddmmImageTerm term);
  // Sliding landmarks: one vector per landmark of the next run(); a non-zero vector n_i (any
  // length, normalised here) matches landmark i along n_i only (see the energy above); a
  // zero vector matches it in full. Coincident landmarks are merged only if their normals
  // agree, else the merged one is matched in full (with a message). Its error in
  // errors_mm is then |(φ1(s_i) − t_i)·n_i|.
  LandmarkLddmm& sliding_normals(std::vector<Eigen::Vector3d> normals);
  // source, target: matched landmarks (mm, same count ≥ 1); weights: empty (all 1) or one
  // per landmark, ≥ 0 and not all zero. Throws reg::Error for mismatched sizes, NaN/Inf.
  LandmarkLddmmResult run(const std::vector<Eigen::Vector3d>& source, const std::vector<Eigen::Vector3d>& target,
                          const std::vector<double>& weights, Progress& progress) const;
  const LandmarkLddmmParams& params() const { return params_; }

 private:
  LandmarkLddmmParams params_;
  std::optional<LddmmImageTerm> image_;
  std::vector<Eigen::Vector3d> normals_;
};

}  // namespace reg
