#include "reg/surface/laplacian_deformation.hpp"

#include <Eigen/SVD>
#include <algorithm>
#include <cmath>

#include "reg/core/error.hpp"
#include "reg/core/timer.hpp"
#include "reg/surface/rigid_align.hpp"

namespace reg {

LaplacianDeformation::LaplacianDeformation(const TriangleMesh& rest, std::vector<int> control, std::vector<int> fixed,
                                           LaplacianParams params, std::vector<int> soft,
                                           std::vector<double> soft_weights)
    : rest_(rest),
      control_(std::move(control)),
      fixed_(std::move(fixed)),
      soft_(std::move(soft)),
      soft_weights_(std::move(soft_weights)),
      params_(params) {
  Timer timer;
  validate_mesh(rest_, "Laplacian deformation surface");
  const int n = static_cast<int>(rest_.vertices.size());
  std::vector<int> role(static_cast<std::size_t>(n), 0);   // 0 free, 1 control, 2 fixed, 3 soft
  auto mark = [&](const std::vector<int>& ids, int r, const char* what) {
    for (int v : ids) {
      require(v >= 0 && v < n, std::string("Laplacian deformation: ") + what + " vertex " + std::to_string(v) +
                                   " out of range (mesh has " + std::to_string(n) + ")");
      require(role[static_cast<std::size_t>(v)] == 0,
              std::string("Laplacian deformation: vertex ") + std::to_string(v) + " is listed twice (" + what + ")");
      role[static_cast<std::size_t>(v)] = r;
    }
  };
  mark(control_, 1, "control");
  mark(fixed_, 2, "fixed");
  mark(soft_, 3, "soft");
  require(soft_weights_.size() == soft_.size(), "Laplacian deformation: one weight per soft constraint");
  for (double w : soft_weights_) require(std::isfinite(w) && w > 0, "Laplacian deformation: soft weights must be > 0");

  L_ = cotangent_laplacian(rest_, params_.uniform_weights, params_.cotangent, &stats_);
  Eigen::MatrixXd V(n, 3);
  for (int i = 0; i < n; ++i) V.row(i) = rest_.vertices[static_cast<std::size_t>(i)].transpose();
  delta_ = L_ * V;

  // Every connected component needs a constraint, or L_ff is singular there.
  std::vector<int> comp;
  const int ncomp = vertex_components(rest_, comp);
  std::vector<bool> anchored(static_cast<std::size_t>(ncomp), false);
  for (int i = 0; i < n; ++i)
    if (role[static_cast<std::size_t>(i)] != 0) anchored[static_cast<std::size_t>(comp[static_cast<std::size_t>(i)])] = true;
  for (int c = 0; c < ncomp; ++c)
    require(anchored[static_cast<std::size_t>(c)], "Laplacian deformation: a connected part of the surface (component " +
                                                       std::to_string(c) + ") has no control, fixed or soft vertex");

  hard_ = control_;
  hard_.insert(hard_.end(), fixed_.begin(), fixed_.end());
  position_.assign(static_cast<std::size_t>(n), -1);
  std::vector<int> hard_pos(static_cast<std::size_t>(n), -1);
  for (int i = 0; i < n; ++i)
    if (role[static_cast<std::size_t>(i)] == 0 || role[static_cast<std::size_t>(i)] == 3) {
      position_[static_cast<std::size_t>(i)] = static_cast<int>(free_.size());
      free_.push_back(i);
    }
  for (std::size_t h = 0; h < hard_.size(); ++h) hard_pos[static_cast<std::size_t>(hard_[h])] = static_cast<int>(h);
  require(!free_.empty(), "Laplacian deformation: every vertex is constrained; nothing to solve");
  std::vector<Eigen::Triplet<double>> tff, tfh;
  for (int k = 0; k < L_.outerSize(); ++k)
    for (Eigen::SparseMatrix<double>::InnerIterator it(L_, k); it; ++it) {
      const int r = position_[static_cast<std::size_t>(it.row())];
      if (r < 0) continue;
      const int cf = position_[static_cast<std::size_t>(it.col())];
      if (cf >= 0) tff.emplace_back(r, cf, it.value());
      else tfh.emplace_back(r, hard_pos[static_cast<std::size_t>(it.col())], it.value());
    }
  for (std::size_t s = 0; s < soft_.size(); ++s) {
    const int r = position_[static_cast<std::size_t>(soft_[s])];
    tff.emplace_back(r, r, soft_weights_[s]);
  }
  const long nf = static_cast<long>(free_.size()), nh = static_cast<long>(hard_.size());
  Lff_.resize(nf, nf);
  Lff_.setFromTriplets(tff.begin(), tff.end());
  Lfh_.resize(nf, nh);
  Lfh_.setFromTriplets(tfh.begin(), tfh.end());
  solver_.compute(Lff_);
  require(solver_.info() == Eigen::Success, "Laplacian deformation: the constrained Laplacian could not be factored");
  factor_seconds_ = timer.seconds();
}

LaplacianResult LaplacianDeformation::deform(const std::vector<Eigen::Vector3d>& control_targets,
                                             const std::vector<Eigen::Vector3d>& fixed_targets,
                                             const std::vector<Eigen::Vector3d>& soft_targets) const {
  Timer timer;
  require(control_targets.size() == control_.size(), "Laplacian deformation: " + std::to_string(control_targets.size()) +
                                                         " targets for " + std::to_string(control_.size()) + " control vertices");
  require(fixed_targets.empty() || fixed_targets.size() == fixed_.size(),
          "Laplacian deformation: one fixed target per fixed vertex (or none)");
  require(soft_targets.size() == soft_.size(), "Laplacian deformation: one soft target per soft vertex");
  const long nh = static_cast<long>(hard_.size()), nf = static_cast<long>(free_.size());
  Eigen::MatrixXd U(nh, 3);
  std::vector<Eigen::Vector3d> from, to;
  for (std::size_t c = 0; c < control_.size(); ++c) {
    require(control_targets[c].allFinite(), "Laplacian deformation: non-finite control target");
    U.row(static_cast<long>(c)) = control_targets[c].transpose();
  }
  for (std::size_t f = 0; f < fixed_.size(); ++f) {
    const Eigen::Vector3d t = fixed_targets.empty() ? rest_.vertices[static_cast<std::size_t>(fixed_[f])] : fixed_targets[f];
    require(t.allFinite(), "Laplacian deformation: non-finite fixed target");
    U.row(static_cast<long>(control_.size() + f)) = t.transpose();
  }
  for (long h = 0; h < nh; ++h) {
    from.push_back(rest_.vertices[static_cast<std::size_t>(hard_[static_cast<std::size_t>(h)])]);
    to.emplace_back(U.row(h).transpose());
  }
  for (std::size_t s = 0; s < soft_.size(); ++s) {
    from.push_back(rest_.vertices[static_cast<std::size_t>(soft_[s])]);
    to.push_back(soft_targets[s]);
  }
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  if (params_.rotation == LaplacianRotation::Global && from.size() >= 3) {
    const auto al = surface_landmark_alignment(from, to, false);
    if (!al.degenerate) R = al.rotation;
  }
  Eigen::MatrixXd rhs_base = -(Lfh_ * U);
  for (std::size_t s = 0; s < soft_.size(); ++s)
    rhs_base.row(position_[static_cast<std::size_t>(soft_[s])]) += soft_weights_[s] * soft_targets[s].transpose();
  Eigen::MatrixXd Rdelta_f(nf, 3);
  for (long r = 0; r < nf; ++r) Rdelta_f.row(r) = (R * delta_.row(free_[static_cast<std::size_t>(r)]).transpose()).transpose();
  Eigen::MatrixXd Vf = solver_.solve(Rdelta_f + rhs_base);

  const std::size_t n = rest_.vertices.size();
  LaplacianResult out;
  out.mesh = rest_;
  auto scatter = [&](const Eigen::MatrixXd& X) {
    for (long r = 0; r < nf; ++r) out.mesh.vertices[static_cast<std::size_t>(free_[static_cast<std::size_t>(r)])] = X.row(r).transpose();
    for (long h = 0; h < nh; ++h) out.mesh.vertices[static_cast<std::size_t>(hard_[static_cast<std::size_t>(h)])] = U.row(h).transpose();
  };
  scatter(Vf);
  // ARAP refinement: local rotations from the one-ring covariances, same factorisation.
  int arap_done = 0;
  double arap_motion = 0;
  for (int it = 0; it < params_.arap_iterations; ++it) {
    std::vector<Eigen::Matrix3d> S(n, Eigen::Matrix3d::Zero()), Ri(n);
    for (int k = 0; k < L_.outerSize(); ++k)
      for (Eigen::SparseMatrix<double>::InnerIterator e(L_, k); e; ++e) {
        if (e.row() == e.col()) continue;
        const double w = -e.value();
        const std::size_t i = static_cast<std::size_t>(e.row()), j = static_cast<std::size_t>(e.col());
        S[i] += w * (rest_.vertices[i] - rest_.vertices[j]) * (out.mesh.vertices[i] - out.mesh.vertices[j]).transpose();
      }
    for (std::size_t i = 0; i < n; ++i) {
      Eigen::JacobiSVD<Eigen::Matrix3d> svd(S[i], Eigen::ComputeFullU | Eigen::ComputeFullV);
      Eigen::Matrix3d D = Eigen::Matrix3d::Identity();
      if ((svd.matrixV() * svd.matrixU().transpose()).determinant() < 0) D(2, 2) = -1;
      Ri[i] = svd.matrixV() * D * svd.matrixU().transpose();
    }
    Eigen::MatrixXd b = Eigen::MatrixXd::Zero(nf, 3);
    for (int k = 0; k < L_.outerSize(); ++k)
      for (Eigen::SparseMatrix<double>::InnerIterator e(L_, k); e; ++e) {
        if (e.row() == e.col()) continue;
        const int r = position_[static_cast<std::size_t>(e.row())];
        if (r < 0) continue;
        const std::size_t i = static_cast<std::size_t>(e.row()), j = static_cast<std::size_t>(e.col());
        b.row(r) += (-e.value() * 0.5 * (Ri[i] + Ri[j]) * (rest_.vertices[i] - rest_.vertices[j])).transpose();
      }
    const Eigen::MatrixXd previous = Vf;
    Vf = solver_.solve(b + rhs_base);
    scatter(Vf);
    ++arap_done;
    arap_motion = nf > 0 ? std::sqrt((Vf - previous).squaredNorm() / static_cast<double>(nf)) : 0.0;
    if (arap_motion < params_.arap_tolerance_mm) break;
  }

  // Figures.
  Eigen::MatrixXd Vd(static_cast<long>(n), 3);
  for (std::size_t i = 0; i < n; ++i) Vd.row(static_cast<long>(i)) = out.mesh.vertices[i].transpose();
  const Eigen::MatrixXd LV = L_ * Vd;
  // Over ALL vertices: with hard constraints eliminated the free rows hold L V' = R δ
  // exactly (the seed's square system), so the change sits at and next to the constraints.
  double change = 0, ref = 0;
  for (long i = 0; i < static_cast<long>(n); ++i) {
    change += (LV.row(i) - (R * delta_.row(i).transpose()).transpose()).squaredNorm();
    ref += delta_.row(i).squaredNorm();
  }
  out.laplacian_change = ref > 0 ? std::sqrt(change / ref) : 0.0;
  for (long h = 0; h < nh; ++h)
    out.constraint_error_mm = std::max(out.constraint_error_mm,
                                       (out.mesh.vertices[static_cast<std::size_t>(hard_[static_cast<std::size_t>(h)])] - U.row(h).transpose()).norm());
  bool finite = true;
  for (const auto& v : out.mesh.vertices) finite = finite && v.allFinite();
  require(finite, "Laplacian deformation: the solve produced non-finite positions");
  out.report.filter = "laplacian-deformation";
  out.report.converged = params_.arap_iterations == 0 || arap_motion < params_.arap_tolerance_mm;
  out.report.iterations = 1 + arap_done;
  out.report.residual = out.laplacian_change;
  out.report.seconds = timer.seconds();
  out.report.details = {{"vertices", n},
                        {"free_vertices", nf},
                        {"control_vertices", control_.size()},
                        {"fixed_vertices", fixed_.size()},
                        {"soft_vertices", soft_.size()},
                        {"arap_iterations", arap_done},
                        {"arap_last_motion_mm", arap_motion},
                        {"weights", params_.uniform_weights ? "uniform" : "cotangent"},
                        {"clamped_cotangents", stats_.clamped_angles},
                        {"raised_weights", stats_.raised_weights},
                        {"skipped_degenerate_faces", stats_.skipped_faces},
                        {"factor_seconds", factor_seconds_},
                        {"solve_seconds", out.report.seconds},
                        {"laplacian_change", out.laplacian_change},
                        {"residual_units", "RMS |L V' - R delta| / RMS |delta| over all vertices"}};
  return out;
}

}  // namespace reg
