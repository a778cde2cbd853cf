#include "reg/register/affine_registration.hpp"

#include <cmath>
#include <cstdint>

#include "engine.hpp"
#include "reg/core/error.hpp"
#include "reg/core/timer.hpp"

namespace reg {

namespace {

using Params12 = Eigen::Matrix<double, 12, 1>;

Eigen::Matrix4d param_matrix(const Params12& q, const Eigen::Vector3d& centre) {
  return AffineTransform::from_parameters(q.segment<3>(0), q.segment<3>(3), q.segment<3>(6).array().exp().matrix(),
                                          q.segment<3>(9), centre)
      .matrix();
}

}  // namespace

AffineRegistration::AffineRegistration(AffineParams params) : params_(std::move(params)) {}
AffineRegistration& AffineRegistration::initial(const AffineTransform& t) {
  initial_ = t;
  return *this;
}
AffineRegistration& AffineRegistration::fixed_mask(const Mask& m) {
  mask_ = m;
  return *this;
}

AffineResult AffineRegistration::run(const ImageF& fixed_in, const ImageF& moving_in, Progress& progress) const {
  Timer timer;
  const AffineParams& p = params_;
  require(p.max_iterations >= 0, "affine: max_iterations must be >= 0");
  require((p.smoothing_fixed_mm.array() >= 0).all() && (p.smoothing_moving_mm.array() >= 0).all() &&
              p.smoothing_fixed_mm.allFinite() && p.smoothing_moving_mm.allFinite(),
          "affine: smoothing must be finite and >= 0 mm");
  detail::PairSetup setup = detail::PairSetup::from(p);
  setup.smoothing_fixed_mm = p.smoothing_fixed_mm;
  setup.smoothing_moving_mm = p.smoothing_moving_mm;
  const detail::PreparedPair pair = detail::prepare_pair(fixed_in, moving_in, mask_ ? &*mask_ : nullptr, setup, "affine");
  const Mask* mp = pair.mask_ptr();
  const auto& fpyr = pair.fixed;
  const int levels = pair.levels;
  const detail::Metric& metric = pair.metric;

  // Centre and radius of the region that drives the registration (fixed mask or image).
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();
  double count = 0;
  const Geometry& fg = fixed_in.geometry;
  for (int k = 0; k < fg.size[2]; ++k)
    for (int j = 0; j < fg.size[1]; ++j)
      for (int i = 0; i < fg.size[0]; ++i)
        if (!mp || mp->at(i, j, k)) {
          centre += fg.voxel_world(i, j, k);
          count += 1;
        }
  centre /= count;
  double r2 = 0;
  for (int k = 0; k < fg.size[2]; ++k)
    for (int j = 0; j < fg.size[1]; ++j)
      for (int i = 0; i < fg.size[0]; ++i)
        if (!mp || mp->at(i, j, k)) r2 += (fg.voxel_world(i, j, k) - centre).squaredNorm();
  const double radius = std::max(std::sqrt(r2 / count), 1.0);
  // Parameter scaling: one unit of every scaled parameter moves a point at `radius` ~1 mm.
  Params12 unit;
  unit << Eigen::Vector3d::Constant(1 / radius), Eigen::Vector3d::Ones(), Eigen::Vector3d::Constant(1 / radius),
      Eigen::Vector3d::Constant(1 / radius);
  const int dof = p.rigid ? 6 : 12;
  const Eigen::Matrix4d B = initial_.matrix();

  Params12 q = Params12::Zero();
  AffineResult result;
  Report& rep = result.report;
  rep.filter = p.rigid ? "rigid-registration" : "affine-registration";
  nlohmann::json level_details = nlohmann::json::array();

  for (int l = 0; l < levels; ++l) {
    Timer lt;
    const ImageF& F = fpyr[l];
    std::vector<Eigen::Vector3d> xs;
    const detail::SampleSet S = detail::level_samples(pair, l, p.sampling, 0, "affine", &xs);
    const std::ptrdiff_t ns = static_cast<std::ptrdiff_t>(xs.size());
    std::vector<Eigen::Vector3f> pos(xs.size()), sg;

    // Energy of scaled parameters z (dof entries).
    auto full = [&](const std::vector<double>& z) {
      Params12 qq = Params12::Zero();
      for (int d = 0; d < dof; ++d) qq[d] = z[d] * unit[d];
      return qq;
    };
    auto positions = [&](const Params12& qq) {
      const Eigen::Matrix4d T = B * param_matrix(qq, centre);
      const Eigen::Matrix3d A = S.world_to_index * T.topLeftCorner<3, 3>();
      const Eigen::Vector3d b = S.world_to_index * (T.topRightCorner<3, 1>() - S.moving_origin);
#pragma omp parallel for schedule(static)
      for (std::ptrdiff_t s = 0; s < ns; ++s) pos[s] = (A * xs[s] + b).cast<float>();
    };
    detail::MetricResult last;
    auto value = [&](const std::vector<double>& z) {
      positions(full(z));
      last = metric.evaluate(S, pos, nullptr);
      return last.value;
    };
    auto value_grad = [&](const std::vector<double>& z, std::vector<double>& g) {
      const Params12 qq = full(z);
      positions(qq);
      last = metric.evaluate(S, pos, &sg);
      g.assign(dof, 0.0);
      if (!std::isfinite(last.value)) return last.value;
      // dE/dT(x_s) = R_mᵀ g_s (world); T(x) = B·P(q)·x → dE/dP = Bᵀ Σ f xᵀ (homogeneous).
      std::vector<Eigen::Matrix4d> part(detail::kChunks, Eigen::Matrix4d::Zero());
      const std::ptrdiff_t chunk = (ns + detail::kChunks - 1) / detail::kChunks;
      const Eigen::Matrix3d Rt = S.world_to_index.transpose();
#pragma omp parallel for schedule(static)
      for (int c = 0; c < detail::kChunks; ++c) {
        Eigen::Matrix4d acc = Eigen::Matrix4d::Zero();
        for (std::ptrdiff_t s = c * chunk; s < std::min(ns, (c + 1) * chunk); ++s) {
          const Eigen::Vector3d f = Rt * sg[s].cast<double>();
          Eigen::Vector4d xh;
          xh << xs[s], 1.0;
          acc.topRows<3>() += f * xh.transpose();
        }
        part[c] = acc;
      }
      Eigen::Matrix4d dEdT = Eigen::Matrix4d::Zero();
      for (const auto& m : part) dEdT += m;
      const Eigen::Matrix4d dEdP = B.transpose() * dEdT;
      for (int d = 0; d < dof; ++d) {
        Params12 a = qq, b = qq;
        const double h = 1e-6;
        a[d] += h * unit[d];
        b[d] -= h * unit[d];
        const Eigen::Matrix4d dP = (param_matrix(a, centre) - param_matrix(b, centre)) / (2 * h);
        g[d] = (dEdP.array() * dP.array()).sum();
      }
      return last.value;
    };
    std::vector<double> z(dof);
    for (int d = 0; d < dof; ++d) z[d] = q[d] / unit[d];
    const double e0 = value(z);
    const double s0 = last.similarity;
    detail::require_overlap(last, static_cast<std::size_t>(ns), "affine");
    const detail::CgParams cg = detail::level_cg(F, p.max_iterations, p.max_step_voxels, 1.0 / 200, p.tolerance, 1);
    const std::string stage = "level " + std::to_string(l + 1) + "/" + std::to_string(levels);
    progress.update(static_cast<double>(l) / levels, stage);
    const auto cr = detail::minimise_cg(z, value, value_grad, cg, [&](int it, double) {
      progress.update((l + std::min(1.0, (it + 1.0) / cg.max_iterations)) / levels, stage);
    });
    const double e1 = value(z);
    for (int d = 0; d < dof; ++d) q[d] = z[d] * unit[d];
    rep.iterations += cr.iterations;
    rep.converged = (l == 0 ? true : rep.converged) && cr.converged;
    rep.residual = last.similarity;
    level_details.push_back(detail::level_report(l, F, static_cast<std::size_t>(ns), cr, "similarity", s0, last.similarity,
                                                 e0, e1, lt.seconds()));
  }
  progress.update(1.0, "done");
  result.parameters = q;
  result.transform = AffineTransform(B * param_matrix(q, centre));
  rep.seconds = timer.seconds();
  rep.details = {{"model", p.rigid ? "rigid" : "affine"},
                 {"metric", metric_name(p.metric)},
                 {"interpolation", interpolation_name(p.interpolation)},
                 {"levels", level_details},
                 {"centre_mm", {centre[0], centre[1], centre[2]}},
                 {"rotation_rad", {q[0], q[1], q[2]}},
                 {"translation_mm", {q[3], q[4], q[5]}},
                 {"scale", {std::exp(q[6]), std::exp(q[7]), std::exp(q[8])}},
                 {"shear", {q[9], q[10], q[11]}}};
  return result;
}

}  // namespace reg
