#include "reg/phantom/known_warp.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <optional>

#include "reg/core/error.hpp"
#include "reg/core/random.hpp"
#include "reg/core/timer.hpp"
#include "reg/image/interpolate.hpp"

namespace reg {
namespace {

constexpr double kWendlandSlope = 2.109375;   // max |dψ/dt| = 20·(1/4)·(3/4)³ at t = 1/4

inline double wendland(double t) {
  if (t >= 1) return 0;
  const double s = 1 - t;
  return s * s * s * s * (4 * t + 1);
}
inline double wendland_slope(double t) {   // dψ/dt
  if (t >= 1) return 0;
  const double s = 1 - t;
  return -20 * t * s * s * s;
}

using Rng = SplitMixRng;

// Quintic smoothstep: 0 for s ≤ 0, 1 for s ≥ 1, C2; max slope 1.875 at s = 1/2.
inline double smoothstep(double s, double* slope) {
  if (s <= 0 || s >= 1) {
    if (slope) *slope = 0;
    return s <= 0 ? 0 : 1;
  }
  if (slope) *slope = 30 * s * s * (1 - s) * (1 - s);
  return s * s * s * (10 - 15 * s + 6 * s * s);
}

}  // namespace

double KnownWarp::Step::weight(const Eigen::Vector3d& x, Eigen::Vector3d* gradient) const {
  if (kind == Kind::Bump) {
    const Eigen::Vector3d q = (x - centre).cwiseQuotient(radii);
    const double t = q.norm();
    if (t >= 1) {
      if (gradient) gradient->setZero();
      return 0;
    }
    // ∇ψ = ψ'(t) ∇t, ∇t = (q ./ radii) / t.
    if (gradient) *gradient = t > 0 ? Eigen::Vector3d(wendland_slope(t) / t * q.cwiseQuotient(radii)) : Eigen::Vector3d::Zero();
    return wendland(t);
  }
  const double qx = (x[0] - centre[0]) / radii[0], qz = (x[2] - centre[2]) / radii[2];
  const double t = std::hypot(qx, qz);
  const double ry = x[1] - axis_y, r = std::hypot(x[0], ry);
  const double s = (r - surface_radius) / height;
  if (t >= 1 || s <= 0) {
    if (gradient) gradient->setZero();
    return 0;
  }
  double gs = 0;
  const double g = smoothstep(s, &gs);
  const double w = wendland(t);
  if (gradient) {
    // ∇f = g'(s)/H ∇r · w + g ψ'(t) ∇t, with ∇r = (x, y − axis_y, 0)/r.
    Eigen::Vector3d grad_r(x[0] / r, ry / r, 0);
    Eigen::Vector3d grad_t = Eigen::Vector3d::Zero();
    if (t > 0) grad_t = Eigen::Vector3d(qx / radii[0], 0, qz / radii[2]) / t;
    *gradient = gs / height * w * grad_r + g * wendland_slope(t) * grad_t;
  }
  return g * w;
}

double KnownWarp::Step::lipschitz() const {
  if (kind == Kind::Bump) return kWendlandSlope * amplitude.norm() / radii.minCoeff();
  return amplitude.norm() * (1.875 / height + kWendlandSlope / std::min(radii[0], radii[2]));
}

nlohmann::json KnownWarpParams::to_json() const {
  return {{"amplitude_mm", amplitude_mm}, {"lateral_fraction", lateral_fraction}, {"cranial_fraction", cranial_fraction},
          {"sag_support_fraction", sag_support_fraction}, {"random_bumps", random_bumps}, {"bump_fraction", bump_fraction}, {"bump_radius_mm", bump_radius_mm},
          {"seed", seed}, {"max_step_lipschitz", max_step_lipschitz}, {"inverse_tolerance_mm", inverse_tolerance_mm},
          {"inverse_max_iterations", inverse_max_iterations}, {"border_motion_mm", border_motion_mm}};
}

KnownWarp::KnownWarp(std::vector<Step> steps) : steps_(std::move(steps)) {
  for (std::size_t i = 0; i < steps_.size(); ++i) {
    const auto& s = steps_[i];
    if (!(s.radii.minCoeff() > 0) || !std::isfinite(s.radii.sum()) || !std::isfinite(s.centre.sum()) ||
        !std::isfinite(s.amplitude.sum()) || !(s.height > 0) || !(s.surface_radius > 0) || !std::isfinite(s.axis_y))
      fail("known warp: step " + std::to_string(i) + " has a non-positive radius or non-finite values");
    if (!(s.lipschitz() < 1))
      fail("known warp: step " + std::to_string(i) + " could fold (Lipschitz bound " + std::to_string(s.lipschitz()) +
           " >= 1)");
  }
}

KnownWarp KnownWarp::for_phantom(const BreastPhantomModel& model, const KnownWarpParams& params) {
  if (!(std::isfinite(params.amplitude_mm) && params.amplitude_mm >= 0))
    fail("known warp: amplitude must be non-negative, got " + std::to_string(params.amplitude_mm));
  if (!(params.max_step_lipschitz > 0 && params.max_step_lipschitz <= 0.9))
    fail("known warp: max step Lipschitz constant must be in (0, 0.9]");
  if (params.random_bumps < 0 || params.random_bumps > 100) fail("known warp: random bumps must be in [0, 100]");
  if (!(params.bump_radius_mm > 0)) fail("known warp: bump radius must be positive");
  if (!std::isfinite(params.border_motion_mm))
    fail("known warp: border motion must be finite (mm), got " + std::to_string(params.border_motion_mm));
  if (!(std::isfinite(params.sag_support_fraction) && params.sag_support_fraction > 0))
    fail("known warp: sag support fraction must be positive");
  if (!std::isfinite(params.lateral_fraction) || !std::isfinite(params.cranial_fraction) ||
      !(std::isfinite(params.bump_fraction) && params.bump_fraction >= 0))
    fail("known warp: fractions must be finite (bump fraction non-negative)");
  const auto& p = model.params();
  const double muscle = p.chest_wall_radius_mm + p.pectoral_thickness_mm;
  auto room = [&](const Eigen::Vector3d& c) { return model.radial_distance(c) - muscle; };   // ball stays off the muscle
  const double L = params.max_step_lipschitz;

  // Sag steps: full displacement at the nipple's height above the muscle, zero at the muscle,
  // in a lateral window `sag_support_fraction` times the breast radii around the nipple.
  std::vector<Step> steps;
  Eigen::Vector3d nipple = model.nipple();
  const Eigen::Vector3d target =
      nipple + params.amplitude_mm * Eigen::Vector3d(params.lateral_fraction, -1.0, params.cranial_fraction);
  const double initial_room = room(nipple);
  while ((target - nipple).norm() > 1e-9) {
    if (room(nipple) < 0.25 * initial_room || steps.size() >= 64)
      fail("known warp: amplitude " + std::to_string(params.amplitude_mm) +
           " mm moves the nipple too close to the pectoral muscle (room left " + std::to_string(room(nipple)) + " mm)");
    Step st;
    st.kind = Step::Kind::Sag;
    st.centre = nipple;
    st.radii = Eigen::Vector3d(params.sag_support_fraction * p.breast_radius_ml_mm, 1.0,
                               params.sag_support_fraction * p.breast_radius_cc_mm);
    st.axis_y = -p.chest_wall_radius_mm;
    st.surface_radius = muscle;
    st.height = room(nipple);
    const double f = st.weight(nipple);   // 1 at the nipple
    const Eigen::Vector3d r = target - nipple;
    st.amplitude = r.normalized();
    const double len = std::min(r.norm() / f, L / st.lipschitz());
    st.amplitude *= len;
    steps.push_back(st);
    nipple += st.amplitude * f;
  }
  KnownWarp flow(steps);
  Rng rng(params.seed);
  const Eigen::Vector3d mc = model.mound_centre();
  for (int b = 0, tries = 0; b < params.random_bumps && tries < 100000; ++tries) {
    const Eigen::Vector3d x(mc[0] + p.breast_radius_ml_mm * (2 * rng.uniform() - 1), mc[1] + p.projection_mm * rng.uniform(),
                            p.breast_radius_cc_mm * (2 * rng.uniform() - 1));
    Eigen::Vector3d dir(rng.normal(), rng.normal(), rng.normal());
    if (!model.in_breast_tissue(x) || dir.norm() < 1e-9) continue;
    const Eigen::Vector3d centre = flow.apply(x);
    const double R = std::min(params.bump_radius_mm, room(centre));
    if (R < 5) continue;
    const double amp = std::min(params.bump_fraction * params.amplitude_mm, L * R / kWendlandSlope);
    if (amp <= 0) break;
    Step bump;
    bump.centre = centre;
    bump.amplitude = amp * dir.normalized();
    bump.radii = Eigen::Vector3d::Constant(R);
    steps.push_back(bump);
    ++b;
  }
  if (params.border_motion_mm != 0) {
    Step border;  // Kind::Bump
    border.centre = 0.5 * (model.fov_min() + model.fov_max());
    border.radii = Eigen::Vector3d::Constant(1.5 * (model.fov_max() - model.fov_min()).norm());  // 3 half-diagonals
    border.amplitude = params.border_motion_mm * Eigen::Vector3d(1, -0.6, 0.8).normalized();
    if (!(border.lipschitz() < 1))
      fail("known warp: border motion " + std::to_string(params.border_motion_mm) + " mm could fold (Lipschitz bound " +
           std::to_string(border.lipschitz()) + " >= 1)");
    steps.push_back(border);
  }
  KnownWarp warp(steps);  // refuses a step that could fold
  warp.tolerance_mm = params.inverse_tolerance_mm;
  warp.max_iterations = params.inverse_max_iterations;
  return warp;
}

Eigen::Vector3d KnownWarp::apply(const Eigen::Vector3d& x) const {
  Eigen::Vector3d y = x;
  for (const auto& s : steps_) y += s.amplitude * s.weight(y);
  return y;
}

Eigen::Matrix3d KnownWarp::jacobian(const Eigen::Vector3d& x) const {
  Eigen::Matrix3d J = Eigen::Matrix3d::Identity();
  Eigen::Vector3d y = x, g;
  for (const auto& s : steps_) {
    const double psi = s.weight(y, &g);
    J = (Eigen::Matrix3d::Identity() + s.amplitude * g.transpose()) * J;
    y += s.amplitude * psi;
  }
  return J;
}

Eigen::Vector3d KnownWarp::inverse(const Eigen::Vector3d& y, double* residual_mm) const {
  Eigen::Vector3d x = y;
  for (auto it = steps_.rbegin(); it != steps_.rend(); ++it) {
    const Step& s = *it;
    const Eigen::Vector3d target = x;   // solve z + a ψ(z) = target
    // Outside a bump's reach: z in the support has |(z − c)./R| < 1, so |(target − c)./R| < 1 + |a|/min R.
    if (s.kind == Step::Kind::Bump &&
        (target - s.centre).cwiseQuotient(s.radii).norm() >= 1 + s.amplitude.norm() / s.radii.minCoeff())
      continue;
    Eigen::Vector3d z = target, g;
    double res = (z + s.amplitude * s.weight(z, &g) - target).norm();
    for (int iter = 0; iter < max_iterations && res > tolerance_mm; ++iter) {
      const Eigen::Vector3d r = z + s.amplitude * s.weight(z, &g) - target;
      // Newton with Sherman–Morrison ((I + a gᵀ)⁻¹ r); 1 + g·a ≥ 1 − L > 0.
      Eigen::Vector3d zn = z - (r - s.amplitude * (g.dot(r) / (1.0 + g.dot(s.amplitude))));
      double rn = (zn + s.amplitude * s.weight(zn) - target).norm();
      if (!(rn < res)) {   // safeguard: the fixed-point map z ↦ target − a ψ(z) is a contraction
        zn = target - s.amplitude * s.weight(z);
        rn = (zn + s.amplitude * s.weight(zn) - target).norm();
      }
      z = zn;
      res = rn;
    }
    x = z;
  }
  if (residual_mm) *residual_mm = (apply(x) - y).norm();
  return x;
}

double KnownWarp::guaranteed_min_det() const {
  double d = 1;
  for (const auto& s : steps_) d *= std::pow(1 - s.lipschitz(), 3);
  return d;
}

nlohmann::json KnownWarp::to_json() const {
  nlohmann::json steps = nlohmann::json::array();
  for (const auto& s : steps_)
    steps.push_back({{"kind", s.kind == Step::Kind::Sag ? "sag" : "bump"},
                     {"centre_mm", {s.centre[0], s.centre[1], s.centre[2]}},
                     {"amplitude_mm", {s.amplitude[0], s.amplitude[1], s.amplitude[2]}},
                     {"radii_mm", {s.radii[0], s.radii[1], s.radii[2]}},
                     {"height_mm", s.height},
                     {"surface_radius_mm", s.surface_radius},
                     {"axis_y_mm", s.axis_y},
                     {"lipschitz", s.lipschitz()}});
  return {{"model",
           "composition of steps x + a f(x): sag f = smoothstep5(height above muscle / H) * psi(lateral window), "
           "bump f = psi(|(x-c)./R|), psi(t) = (1-t)^4 (4t+1)"},
          {"steps", steps}, {"guaranteed_min_det", guaranteed_min_det()}, {"inverse_tolerance_mm", tolerance_mm}};
}

const char* warp_render_name(WarpRender r) { return r == WarpRender::Analytic ? "analytic" : "resample"; }

WarpRender parse_warp_render(const std::string& s) {
  if (s == "analytic") return WarpRender::Analytic;
  if (s == "resample") return WarpRender::Resample;
  fail("known warp: unknown render '" + s + "' (expected analytic or resample)");
}

WarpedPhantom apply_known_warp(const BreastPhantom& phantom, const KnownWarp& warp, Progress& progress,
                               const WarpRenderOptions& render) {
  Timer timer;
  const Geometry& g = phantom.image.geometry;
  require_congruent(g, "phantom image", phantom.labels.geometry, "phantom labels");
  const bool analytic = render.render == WarpRender::Analytic;
  WarpedPhantom out;
  out.image = ImageF(g, 0.f);
  out.labels = LabelImage(g, phantom_label::kBackground);
  out.u_true = DisplacementField(g, Eigen::Vector3f::Zero());
  out.u_true_inverse = DisplacementField(g, Eigen::Vector3f::Zero());
  std::optional<BreastPhantomModel> model;
  if (analytic) {
    model.emplace(phantom.params);
    SubProgress rp(progress, 0, 0.6);
    const KnownWarpInverse inverse(warp);
    PhantomRenderOptions ro;
    ro.pull_back = &inverse;
    ro.noise_stream = render.noise_stream;
    out.image = render_phantom_image(*model, g, ro, rp);
  }
  SubProgress fp(progress, analytic ? 0.6 : 0, 1);
  fp.update(0, "prefilter");
  std::optional<CubicBSplineInterpolator> cubic;
  if (!analytic) cubic.emplace(phantom.image);
  const OutsidePolicy outside{Outside::Value, phantom.params.intensities.background};
  double max_res = 0, min_det = std::numeric_limits<double>::infinity(), max_disp = 0;
  double min_det_body = std::numeric_limits<double>::infinity(), max_disp_body = 0;
  for (int k = 0; k < g.size[2]; ++k) {
    fp.update(0.05 + 0.9 * k / g.size[2], "warping");
    double slab_res = 0, slab_det = std::numeric_limits<double>::infinity(), slab_disp = 0;
    double slab_det_body = std::numeric_limits<double>::infinity(), slab_disp_body = 0;
#pragma omp parallel for schedule(dynamic, 4) reduction(max : slab_res, slab_disp, slab_disp_body) \
    reduction(min : slab_det, slab_det_body)
    for (int j = 0; j < g.size[1]; ++j)
      for (int i = 0; i < g.size[0]; ++i) {
        const Eigen::Vector3d y = g.voxel_world(i, j, k);
        double res = 0;
        const Eigen::Vector3d x = warp.inverse(y, &res);
        slab_res = std::max(slab_res, res);
        out.u_true.at(i, j, k) = (x - y).cast<float>();
        if (analytic) {
          out.labels.at(i, j, k) = model->label_at(x);
        } else {
          out.image.at(i, j, k) = static_cast<float>((*cubic)(x, outside));
          out.labels.at(i, j, k) = sample_nearest(phantom.labels, x, phantom_label::kBackground);
        }
        // Forward field and analytic det J on the prone grid (y read as a prone point).
        const Eigen::Vector3d d = warp.apply(y) - y;
        out.u_true_inverse.at(i, j, k) = d.cast<float>();
        const double det = warp.jacobian(y).determinant();
        slab_disp = std::max(slab_disp, d.norm());
        slab_det = std::min(slab_det, det);
        if (phantom.labels.at(i, j, k) != phantom_label::kBackground) {
          slab_disp_body = std::max(slab_disp_body, d.norm());
          slab_det_body = std::min(slab_det_body, det);
        }
      }
    max_res = std::max(max_res, slab_res);
    min_det = std::min(min_det, slab_det);
    max_disp = std::max(max_disp, slab_disp);
    min_det_body = std::min(min_det_body, slab_det_body);
    max_disp_body = std::max(max_disp_body, slab_disp_body);
  }
  out.skin = phantom.skin;
  for (auto& v : out.skin.vertices) v = warp.apply(v);
  out.chest_wall = phantom.chest_wall;
  for (auto& v : out.chest_wall.vertices) v = warp.apply(v);
  out.landmarks = phantom.landmarks;
  for (auto& l : out.landmarks.points) l.position = warp.apply(l.position);
  out.min_det_jacobian = min_det;
  out.guaranteed_min_det = warp.guaranteed_min_det();
  out.max_inverse_residual_mm = max_res;
  out.max_displacement_mm = max_disp;
  out.min_det_jacobian_body = min_det_body;
  out.max_displacement_body_mm = max_disp_body;
  progress.update(1, "done");
  out.report.filter = "known-warp";
  out.report.converged = max_res <= std::max(1e-6, 10 * warp.tolerance_mm);
  out.report.iterations = static_cast<int>(warp.steps().size());
  out.report.residual = max_res;
  out.report.seconds = timer.seconds();
  out.report.details = {{"min_det_jacobian", min_det}, {"guaranteed_min_det", out.guaranteed_min_det},
                        {"max_inverse_residual_mm", max_res}, {"max_displacement_mm", max_disp},
                        {"min_det_jacobian_body", min_det_body}, {"max_displacement_body_mm", max_disp_body},
                        {"warp", warp.to_json()},
                        {"render", warp_render_name(render.render)},
                        {"noise_stream", analytic ? render.noise_stream : 0},
                        {"convention",
                         "u_true: fixed = deformed, moving = prone, deformed(y) = prone(y + u_true(y)); "
                         "u_true_inverse: fixed = prone, moving = deformed"}};
  return out;
}

}  // namespace reg
