#pragma once
// A known, smooth, folding-free warp of the breast phantom with an exact inverse: the
// ground truth for registration tests.
//
// The forward map φ (prone phantom space → deformed space) is a composition of n steps,
//   φ = φ_n ∘ … ∘ φ_1,   φ_i(x) = x + a_i f_i(x),   0 ≤ f_i ≤ 1,
// each with a displacement gradient a_i ⊗ ∇f_i of spectral norm ≤ L_i = |a_i| max|∇f_i|.
// Steps are built with L_i ≤ max_step_lipschitz < 1, so each step is a diffeomorphism
// (x ↦ y − a_i f_i(x) is a contraction) with det J_i ≥ (1 − L_i)³ > 0, and so is the
// composition: det J ≥ Π (1 − L_i)³ > 0 is guaranteed, not just observed.
// Two kinds of f (ψ(t) = (1 − t)⁴₊ (4t + 1), the Wendland C2 function, |ψ'| ≤ 2.1094):
//  * Sag: f = g(h(x)/H) · ψ(|((x − c_x)/R_x, (z − c_z)/R_z)|), where h is the height above the
//    muscle's anterior surface (the cylinder r = R_m about the chest-wall axis), g the C2
//    quintic smoothstep (0 below the muscle surface, 1 at height H and above, |g'| ≤ 1.875),
//    and ψ a lateral window: the displacement grows from zero at the chest wall to its full
//    value at the nipple's height, like a gravity sag, and fades beyond R_x, R_z.
//    L = |a| (1.875/H + 2.1094/min(R_x, R_z)).
//  * Bump: f = ψ(|(x − c) ./ R|) on an ellipsoid; L = 2.1094 |a| / min(R).
//
// The default steps model a prone→supine-like change of gravity (prone gravity +y, supine
// −y): the breast sags by `amplitude_mm` at the nipple towards the chest wall (−y), swings
// laterally (+x) and shifts cranially (+z), by sag steps whose lateral window follows the
// moving nipple (a discrete flow); the muscle and chest wall do not move (f = 0 there).
// A few random bumps from the seed, kept off the muscle, add local non-rigid detail. The
// warp is compressive, not volume-preserving (tissue is nearly incompressible; a known warp
// need not be): see min_det_jacobian in the result.
//
// Inverse: each step is inverted by Newton's method (safeguarded by the contraction), in
// reverse order, to `inverse_tolerance_mm` (default 1e-9 mm).
#include <Eigen/Core>
#include <Eigen/LU>
#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "reg/core/progress.hpp"
#include "reg/core/report.hpp"
#include "reg/image/image.hpp"
#include "reg/mesh/point_set.hpp"
#include "reg/mesh/triangle_mesh.hpp"
#include "reg/phantom/breast_phantom.hpp"
#include "reg/transform/transform.hpp"

namespace reg {

struct KnownWarpParams {
  double amplitude_mm = 15;          // nipple displacement towards the chest wall (−y)
  double lateral_fraction = 0.4;     // lateral (+x) nipple displacement / amplitude
  double cranial_fraction = 0.2;     // cranial (+z) nipple displacement / amplitude
  double sag_support_fraction = 1.8; // sag lateral window semi-axes in x and z / the breast radii
  int random_bumps = 3;              // extra local bumps inside the breast
  double bump_fraction = 0.15;       // bump amplitude / amplitude
  double bump_radius_mm = 30;        // bump support radius (capped by the distance to the muscle)
  std::uint64_t seed = 7;            // bump centres and directions
  double max_step_lipschitz = 0.4;   // L_i cap per step, in (0, 0.9]
  double inverse_tolerance_mm = 1e-9;
  int inverse_max_iterations = 50;   // Newton iterations per step
  // A last step that moves the field of view's borders, where the steps above vanish (session 13):
  // a Wendland bump of this amplitude (mm) along (1, -0.6, 0.8)/|.|, centred in the field of view,
  // of radius three half-diagonals. Its weight is 1 at the centre, 0.7-0.8 at the faces' middles and
  // 0.46 at the corners: 2 mm moves the border slabs 1.3-1.6 mm. 0: none. An amplitude that could
  // fold is refused (Lipschitz bound 2.11 |a| / radius >= 1: about 210 mm for the default phantom).
  double border_motion_mm = 0;

  nlohmann::json to_json() const;
};

class KnownWarp final : public Transform {
 public:
  struct Step {
    enum class Kind { Bump, Sag };
    Kind kind = Kind::Bump;
    Eigen::Vector3d centre{0, 0, 0};     // Bump: ellipsoid centre; Sag: window centre (x, z used), mm
    Eigen::Vector3d amplitude{0, 0, 0};  // a, mm
    Eigen::Vector3d radii{1, 1, 1};      // Bump: semi-axes; Sag: window semi-axes (x, z used), mm
    double axis_y = 0;                   // Sag: the muscle cylinder's axis is (0, axis_y, ·), mm
    double surface_radius = 1;           // Sag: radius R_m of the muscle's anterior surface, mm
    double height = 1;                   // Sag: H, height of full displacement above it, mm
    double weight(const Eigen::Vector3d& x, Eigen::Vector3d* gradient = nullptr) const;   // f, ∇f
    double lipschitz() const;            // bound on |a| |∇f|
  };

  KnownWarp() = default;
  explicit KnownWarp(std::vector<Step> steps);   // throws if a step could fold (L_i ≥ 1)
  // The default prone→supine-like warp of a phantom (throws reg::Error when the amplitude
  // cannot be reached without the support touching the muscle, e.g. a sag beyond the
  // breast's projection).
  static KnownWarp for_phantom(const BreastPhantomModel& model, const KnownWarpParams& params);

  // Forward map φ(x) (prone → deformed), exact.
  Eigen::Vector3d apply(const Eigen::Vector3d& x) const override;
  // dφ/dx, analytic (chain rule over the steps).
  Eigen::Matrix3d jacobian(const Eigen::Vector3d& x) const override;
  // φ⁻¹(y); `residual_mm` (if given) receives |φ(φ⁻¹(y)) − y|.
  Eigen::Vector3d inverse(const Eigen::Vector3d& y, double* residual_mm = nullptr) const;

  const std::vector<Step>& steps() const { return steps_; }
  double guaranteed_min_det() const;   // Π (1 − L_i)³
  double tolerance_mm = 1e-9;
  int max_iterations = 50;
  nlohmann::json to_json() const;

 private:
  std::vector<Step> steps_;
};

// φ⁻¹ as a Transform (deformed → prone).
class KnownWarpInverse final : public Transform {
 public:
  explicit KnownWarpInverse(const KnownWarp& warp) : warp_(warp) {}
  Eigen::Vector3d apply(const Eigen::Vector3d& y) const override { return warp_.inverse(y); }
  Eigen::Matrix3d jacobian(const Eigen::Vector3d& y) const override { return warp_.jacobian(warp_.inverse(y)).inverse(); }

 private:
  const KnownWarp& warp_;
};

// How the deformed image is made.
//  * Resample (the default, what earlier sessions used): the prone image — noise, partial
//    volume and all — pulled back by cubic B-spline interpolation, prone(φ⁻¹(y)); labels by
//    nearest neighbour. Quick, but for registration tests an "inverse crime": the fixed image is
//    the moving image resampled by the interpolator a registration uses, with the same noise
//    realisation, so the true field is an exact optimum of a mono-modal metric.
//  * Analytic: the deformed image rendered from the analytic anatomy, like another
//    acquisition: every partial-volume sub-sample y of a voxel is sampled at φ⁻¹(y)
//    (render_phantom_image with pull_back = φ⁻¹), the bias at the voxel centre, and its own
//    Rician noise realisation (`noise_stream`); labels are the anatomy's at φ⁻¹(voxel centre).
//    The deformed image and the prone image then differ by the deformation, the partial-volume
//    sampling and independent noise only, as a real pair would.
enum class WarpRender { Resample, Analytic };
const char* warp_render_name(WarpRender r);           // "resample", "analytic"
WarpRender parse_warp_render(const std::string& s);   // throws reg::Error for anything else

struct WarpRenderOptions {
  WarpRender render = WarpRender::Resample;
  std::uint64_t noise_stream = 1;   // Analytic: the deformed image's noise (0 would reuse the prone image's)
};

// The phantom after the known warp, and the exact ground truth.
// Registration convention (F(x) ≈ M(x + u(x))):
//  * u_true, on the deformed image's grid: fixed = deformed image, moving = prone image,
//    u_true(y) = φ⁻¹(y) − y, so deformed(y) = prone(y + u_true(y));
//  * u_true_inverse, on the prone grid: fixed = prone, moving = deformed,
//    u_true_inverse(x) = φ(x) − x, so prone(x) = deformed(x + u_true_inverse(x)).
// The deformed image shares the prone image's grid.
struct WarpedPhantom {
  ImageF image;                       // Resample: prone(φ⁻¹(y)), cubic B-spline; Analytic: rendered at φ⁻¹
  LabelImage labels;                  // Resample: prone labels at φ⁻¹(y), nearest neighbour; Analytic: exact
  TriangleMesh skin, chest_wall;      // vertices pushed forward by φ
  PointSet landmarks;                 // pushed forward by φ
  DisplacementField u_true;           // φ⁻¹ − id on the deformed grid (fixed = deformed)
  DisplacementField u_true_inverse;   // φ − id on the prone grid (fixed = prone)
  double min_det_jacobian = 0;        // analytic det dφ/dx over the prone grid
  double guaranteed_min_det = 0;      // the bound Π (1 − L_i)³
  double max_inverse_residual_mm = 0; // max |φ(φ⁻¹(y)) − y| over the deformed grid
  double max_displacement_mm = 0;     // over the whole grid (air included)
  double min_det_jacobian_body = 0;   // over the prone body (labels > 0)
  double max_displacement_body_mm = 0;
  Report report;
};

WarpedPhantom apply_known_warp(const BreastPhantom& phantom, const KnownWarp& warp, Progress& progress,
                               const WarpRenderOptions& render = {});

}  // namespace reg
