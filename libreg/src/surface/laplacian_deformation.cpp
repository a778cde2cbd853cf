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
                                           std::vector<double> soft_weights, std::vector<FacePointConstraint> face_points)
    : rest_(rest),
      control_(std::move(control)),
      fixed_(std::move(fixed)),
      soft_(std::move(soft)),
      soft_weights_(std::move(soft_weights)),
      face_points_(std::move(face_points)),
      params_(params) {
  Timer timer;
  validate_mesh(rest_, "Laplacian deformation surface");
  const int n = static_cast<int>(rest_.vertices.size());
  std::vector<int> role(static_cast<std::size_t>(n), 0);   // 0 free, 1 control, 2 fixed, 3 soft, 4 free on a face point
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
  const long nfaces = static_cast<long>(rest_.faces.size());
  for (std::size_t p = 0; p < face_points_.size(); ++p) {
    const FacePointConstraint& c = face_points_[p];
    const std::string which = "Laplacian deformation: face point " + std::to_string(p) + ": ";
    require(c.face >= 0 && c.face < nfaces, which + "face " + std::to_string(c.face) + " out of range (mesh has " +
                                                std::to_string(nfaces) + " faces)");
    require(c.barycentric.allFinite() && c.barycentric.minCoeff() >= -1e-6 && std::abs(c.barycentric.sum() - 1) <= 1e-6,
            which + "barycentric coordinates (" + std::to_string(c.barycentric[0]) + ", " + std::to_string(c.barycentric[1]) +
                ", " + std::to_string(c.barycentric[2]) + ") are not a point of face " + std::to_string(c.face) +
                " (each >= 0, sum 1)");
    require(std::isfinite(c.weight) && c.weight > 0, which + "weight must be > 0");
    for (int k = 0; k < 3; ++k) {
      const int v = rest_.faces[static_cast<std::size_t>(c.face)][k];
      if (role[static_cast<std::size_t>(v)] == 0) role[static_cast<std::size_t>(v)] = 4;   // free, but anchored
    }
  }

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
    if (role[static_cast<std::size_t>(i)] == 0 || role[static_cast<std::size_t>(i)] == 3 || role[static_cast<std::size_t>(i)] == 4) {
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
  // Face points: λ b_k b_l between the face's vertices; couplings to hard vertices go into
  // Lfh_ (the right-hand side takes −Lfh_ U).
  for (const FacePointConstraint& c : face_points_) {
    const Eigen::Vector3i& t = rest_.faces[static_cast<std::size_t>(c.face)];
    for (int k = 0; k < 3; ++k) {
      const int r = position_[static_cast<std::size_t>(t[k])];
      if (r < 0) continue;
      for (int l = 0; l < 3; ++l) {
        const double w = c.weight * c.barycentric[k] * c.barycentric[l];
        const int cf = position_[static_cast<std::size_t>(t[l])];
        if (cf >= 0) tff.emplace_back(r, cf, w);
        else tfh.emplace_back(r, hard_pos[static_cast<std::size_t>(t[l])], w);
      }
    }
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
                                             const std::vector<Eigen::Vector3d>& soft_targets,
                                             const std::vector<Eigen::Vector3d>& face_targets) const {
  Timer timer;
  require(control_targets.size() == control_.size(), "Laplacian deformation: " + std::to_string(control_targets.size()) +
                                                         " targets for " + std::to_string(control_.size()) + " control vertices");
  require(fixed_targets.empty() || fixed_targets.size() == fixed_.size(),
          "Laplacian deformation: one fixed target per fixed vertex (or none)");
  require(soft_targets.size() == soft_.size(), "Laplacian deformation: one soft target per soft vertex");
  require(face_targets.size() == face_points_.size(), "Laplacian deformation: " + std::to_string(face_targets.size()) +
                                                          " targets for " + std::to_string(face_points_.size()) + " face points");
  auto face_point = [&](const TriangleMesh& m, const FacePointConstraint& c) {
    const Eigen::Vector3i& t = m.faces[static_cast<std::size_t>(c.face)];
    Eigen::Vector3d p = Eigen::Vector3d::Zero();
    for (int k = 0; k < 3; ++k) p += c.barycentric[k] * m.vertices[static_cast<std::size_t>(t[k])];
    return p;
  };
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
  for (std::size_t p = 0; p < face_points_.size(); ++p) {
    require(face_targets[p].allFinite(), "Laplacian deformation: non-finite face-point target");
    from.push_back(face_point(rest_, face_points_[p]));
    to.push_back(face_targets[p]);
  }
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  if (params_.rotation == LaplacianRotation::Global && from.size() >= 3) {
    const auto al = surface_landmark_alignment(from, to, false);
    if (!al.degenerate) R = al.rotation;
  }
  Eigen::MatrixXd rhs_base = -(Lfh_ * U);
  for (std::size_t s = 0; s < soft_.size(); ++s)
    rhs_base.row(position_[static_cast<std::size_t>(soft_[s])]) += soft_weights_[s] * soft_targets[s].transpose();
  for (std::size_t p = 0; p < face_points_.size(); ++p) {
    const FacePointConstraint& c = face_points_[p];
    const Eigen::Vector3i& t = rest_.faces[static_cast<std::size_t>(c.face)];
    for (int k = 0; k < 3; ++k) {
      const int r = position_[static_cast<std::size_t>(t[k])];
      if (r >= 0) rhs_base.row(r) += c.weight * c.barycentric[k] * face_targets[p].transpose();
    }
  }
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
  for (std::size_t p = 0; p < face_points_.size(); ++p)
    out.face_point_error_mm = std::max(out.face_point_error_mm, (face_point(out.mesh, face_points_[p]) - face_targets[p]).norm());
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
                        {"face_points", face_points_.size()},
                        {"face_point_error_mm", out.face_point_error_mm},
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
