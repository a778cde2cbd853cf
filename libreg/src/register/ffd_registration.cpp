#include "reg/register/ffd_registration.hpp"

#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <functional>
#include <limits>
#include <sstream>
#include <string>

#include "engine.hpp"
#include "ffd_affine_first.hpp"
#include "reg/core/error.hpp"
#include "reg/core/timer.hpp"
#include "reg/register/contrast_relation.hpp"
#include "reg/transform/affine_transform.hpp"

namespace reg {

using detail::LatticeTables;

namespace {

void to_vector(const std::vector<Eigen::Vector3d>& c, std::vector<double>& x) {
  x.resize(3 * c.size());
  for (std::size_t n = 0; n < c.size(); ++n)
    for (int d = 0; d < 3; ++d) x[3 * n + d] = c[n][d];
}
void to_coeffs(const std::vector<double>& x, std::vector<Eigen::Vector3d>& c) {
  c.resize(x.size() / 3);
  for (std::size_t n = 0; n < c.size(); ++n) c[n] = Eigen::Vector3d(x[3 * n], x[3 * n + 1], x[3 * n + 2]);
}

// ---- penalties at control points -------------------------------------------------------------
// 3-tap node kernels of the cubic B-spline: value, d/ds, d²/ds² (s in mm along the axis).
struct NodeOps {
  std::array<int, 3> n{};
  Eigen::Vector3d h;
  std::size_t interior = 0;

  explicit NodeOps(const Geometry& lattice) : n(lattice.size), h(lattice.spacing) {
    interior = 1;
    for (int d = 0; d < 3; ++d) interior *= static_cast<std::size_t>(std::max(0, n[d] - 2));
  }
  std::array<double, 3> kernel(int order, int axis) const {
    if (order == 0) return {1.0 / 6, 4.0 / 6, 1.0 / 6};
    if (order == 1) return {-0.5 / h[axis], 0.0, 0.5 / h[axis]};
    const double h2 = h[axis] * h[axis];
    return {1 / h2, -2 / h2, 1 / h2};
  }
  std::size_t idx(int i, int j, int k) const {
    return static_cast<std::size_t>(i) + static_cast<std::size_t>(n[0]) * (j + static_cast<std::size_t>(n[1]) * k);
  }
  // out(node) = Σ k0 k1 k2 c(node + offsets) on interior nodes (zero elsewhere), applied as
  // three 1-D passes (9 taps instead of 27).
  void apply(const std::vector<Eigen::Vector3d>& c, std::array<int, 3> ord, std::vector<Eigen::Vector3d>& out) const {
    resize(a_, c.size());
    resize(b_, c.size());
    filter_pass(c, 0, kernel(ord[0], 0), a_);
    filter_pass(a_, 1, kernel(ord[1], 1), b_);
    out.resize(c.size());
    filter_pass(b_, 2, kernel(ord[2], 2), out);
  }
  // g += apply^T(r): the transposed passes in reverse order.
  void adjoint(const std::vector<Eigen::Vector3d>& r, std::array<int, 3> ord, std::vector<Eigen::Vector3d>& g) const {
    resize(a_, r.size());
    resize(b_, r.size());
    // Only interior nodes carry a result.
    for (int z = 0; z < n[2]; ++z)
      for (int y = 0; y < n[1]; ++y)
        for (int x = 0; x < n[0]; ++x) {
          const std::size_t q = idx(x, y, z);
          const bool edge = x < 1 || y < 1 || z < 1 || x > n[0] - 2 || y > n[1] - 2 || z > n[2] - 2;
          a_[q] = edge ? Eigen::Vector3d::Zero() : r[q];
        }
    transposed_pass(a_, 2, kernel(ord[2], 2), b_);
    transposed_pass(b_, 1, kernel(ord[1], 1), a_);
    transposed_pass(a_, 0, kernel(ord[0], 0), b_);
    for (std::size_t q = 0; q < g.size(); ++q) g[q] += b_[q];
  }

 private:
  // Scratch of the passes, reused across calls (a level's energy is evaluated by one thread).
  mutable std::vector<Eigen::Vector3d> a_, b_;
  static void resize(std::vector<Eigen::Vector3d>& v, std::size_t size) {
    if (v.size() != size) v.assign(size, Eigen::Vector3d::Zero());
  }
  std::ptrdiff_t stride(int axis) const {
    return axis == 0 ? 1 : axis == 1 ? n[0] : static_cast<std::ptrdiff_t>(n[0]) * n[1];
  }
  // Calls f(q, position along axis) for every node, z-y-x order.
  template <class F>
  void for_nodes(int axis, F&& f) const {
    for (int z = 0; z < n[2]; ++z)
      for (int y = 0; y < n[1]; ++y) {
        const std::size_t row = idx(0, y, z);
        const int along = axis == 1 ? y : z;
        for (int x = 0; x < n[0]; ++x) f(row + static_cast<std::size_t>(x), axis == 0 ? x : along);
      }
  }
  // out[q] = k0 in[q − s] + k1 in[q] + k2 in[q + s] on nodes interior along axis, 0 elsewhere.
  void filter_pass(const std::vector<Eigen::Vector3d>& in, int axis, const std::array<double, 3>& k,
                   std::vector<Eigen::Vector3d>& out) const {
    const std::ptrdiff_t s = stride(axis);
    const int last = n[axis] - 2;
    for_nodes(axis, [&](std::size_t q, int pos) {
      if (pos < 1 || pos > last) {
        out[q].setZero();
        return;
      }
      out[q] = k[0] * in[q - s] + k[1] * in[q] + k[2] * in[q + s];
    });
  }
  // The transpose of filter_pass as a gather: out[q] collects, in increasing source order (the
  // order in which the scatter b[q' − s] += k0 in[q'], b[q'] += k1 in[q'], b[q' + s] += k2 in[q']
  // over interior q' would add them), the taps of its interior neighbours — bit-identical to it.
  void transposed_pass(const std::vector<Eigen::Vector3d>& in, int axis, const std::array<double, 3>& k,
                       std::vector<Eigen::Vector3d>& out) const {
    const std::ptrdiff_t s = stride(axis);
    const int last = n[axis] - 2;
    for_nodes(axis, [&](std::size_t q, int pos) {
      Eigen::Vector3d t = Eigen::Vector3d::Zero();
      if (pos - 1 >= 1 && pos - 1 <= last) t += k[2] * in[q - s];
      if (pos >= 1 && pos <= last) t += k[1] * in[q];
      if (pos + 1 >= 1 && pos + 1 <= last) t += k[0] * in[q + s];
      out[q] = t;
    });
  }
};

// Bending energy (world units, rotation invariant) and its gradient (added to g).
double bending_energy(const NodeOps& ops, const std::vector<Eigen::Vector3d>& c, std::vector<Eigen::Vector3d>* g) {
  if (ops.interior == 0) return 0;
  static const std::array<std::array<int, 3>, 6> orders = {{{2, 0, 0}, {0, 2, 0}, {0, 0, 2}, {1, 1, 0}, {1, 0, 1}, {0, 1, 1}}};
  static const double weight[6] = {1, 1, 1, 2, 2, 2};
  double e = 0;
  std::vector<Eigen::Vector3d> r;
  const double norm = 1.0 / static_cast<double>(ops.interior);
  for (int o = 0; o < 6; ++o) {
    ops.apply(c, orders[o], r);
    for (const auto& v : r) e += weight[o] * v.squaredNorm();
    if (g) {
      for (auto& v : r) v *= 2 * weight[o] * norm;
      ops.adjoint(r, orders[o], *g);
    }
  }
  return e * norm;
}

// Linear-elastic energy ‖sym(∇u)‖² with ∇u = G Dᵀ (G: derivatives along the lattice axes).
double linear_elastic_energy(const NodeOps& ops, const Eigen::Matrix3d& D, const std::vector<Eigen::Vector3d>& c,
                             std::vector<Eigen::Vector3d>* g) {
  if (ops.interior == 0) return 0;
  std::array<std::vector<Eigen::Vector3d>, 3> col;
  const std::array<std::array<int, 3>, 3> ord = {{{1, 0, 0}, {0, 1, 0}, {0, 0, 1}}};
  for (int d = 0; d < 3; ++d) ops.apply(c, ord[d], col[d]);
  const double norm = 1.0 / static_cast<double>(ops.interior);
  double e = 0;
  std::array<std::vector<Eigen::Vector3d>, 3> r;
  if (g)
    for (auto& v : r) v.assign(c.size(), Eigen::Vector3d::Zero());
  for (std::size_t q = 0; q < c.size(); ++q) {
    Eigen::Matrix3d G;
    for (int d = 0; d < 3; ++d) G.col(d) = col[d][q];
    const Eigen::Matrix3d M = G * D.transpose();
    const Eigen::Matrix3d eps = 0.5 * (M + M.transpose());
    e += eps.squaredNorm();
    if (g) {
      const Eigen::Matrix3d dG = 2 * norm * eps * D;
      for (int d = 0; d < 3; ++d) r[d][q] = dG.col(d);
    }
  }
  if (g)
    for (int d = 0; d < 3; ++d) ops.adjoint(r[d], ord[d], *g);
  return e * norm;
}

// log²(det) with a smooth quadratic continuation below eps (finite for folded voxels).
inline double log_jac_penalty(double det, double& deriv) {
  constexpr double eps = 0.01;
  if (det >= eps) {
    const double l = std::log(det);
    deriv = 2 * l / det;
    return l * l;
  }
  const double l = std::log(eps), f0 = l * l, f1 = 2 * l / eps, t = det - eps;
  deriv = f1 + 2 * t / (eps * eps);
  return f0 + f1 * t + t * t / (eps * eps);
}

// ---- one pyramid level --------------------------------------------------------------------

struct Level {
  Geometry grid;
  LatticeTables tables;
  detail::SampleSet samples;
  std::vector<Eigen::Vector3f> base;     // moving index of T_init(x) per sample
  Eigen::Matrix3f R;                     // world displacement → moving index shift
  Eigen::Matrix3d J0 = Eigen::Matrix3d::Identity();   // constant J_init (affine/identity)
  std::vector<Eigen::Matrix3f> J0_voxel;               // per voxel when T_init is non-linear
  Eigen::Matrix3d D;                     // lattice = image axes
  Eigen::Matrix3d J0_at(std::size_t v) const { return J0_voxel.empty() ? J0 : J0_voxel[v].cast<double>(); }
};

class LevelEnergy {
 public:
  // data_scale multiplies the data term and its gradient (fixed for the level: the objective stays
  // one function for the line search); bending is this level's bending weight.
  LevelEnergy(const Level& L, const detail::Metric& metric, const NodeOps& ops, const FfdParams& p, double data_scale,
              double bending)
      : L_(L), metric_(metric), ops_(ops), p_(p), data_scale_(data_scale), bending_(bending) {}

  double value(const std::vector<double>& x) { return evaluate(x, nullptr); }
  double value_grad(const std::vector<double>& x, std::vector<double>& g) { return evaluate(x, &g); }

  // The energy along x0 + t·d for the line searches (detail::LineFunction). With only bending as
  // penalty (the default) the trials are cheap: the sample displacements are linear in t, u0 + t·ud
  // (one synthesis of d per line instead of one per trial), and the bending energy is a quadratic
  // form, E_b(x0) + t ∇E_b(x0)·d + t² E_b(d) (one bending evaluation of d instead of one per trial).
  // u0 and ∇E_b(x0) come from the gradient evaluation at x0 when there was one (x0 bitwise equal to
  // its point): the optimisers take the gradient at the accepted trial, whose u_t is kept. Equal to
  // value(x0 + t·d) up to rounding; with other penalties every trial is value(x0 + t·d).
  void line_begin(const std::vector<double>& x0, const std::vector<double>& d) {
    line_x0_ = x0;
    line_d_ = d;
    closed_form_ = p_.closed_form_line_trials && p_.linear_elastic == 0 && p_.log_jacobian == 0 && !data_only_;
    if (!closed_form_) return;
    const bool at_gradient = same_bits(grad_x_, x0);
    const std::size_t ns = L_.samples.voxel.size();
    if (at_gradient && u_grad_.size() == ns) {
      u0_.swap(u_grad_);
    } else {
      to_coeffs(x0, c_);
      detail::synthesize_at(L_.tables, c_, {0, 0, 0}, L_.samples.voxel, u0_);
    }
    u_grad_.clear();
    to_coeffs(d, cd_);
    detail::synthesize_at(L_.tables, cd_, {0, 0, 0}, L_.samples.voxel, ud_);
    if (bending_ > 0) {
      if (!(at_gradient && gb_valid_)) {
        to_coeffs(x0, c_);
        gb_.assign(c_.size(), Eigen::Vector3d::Zero());
        be_grad_ = bending_energy(ops_, c_, &gb_);
        gb_valid_ = true;
        grad_x_ = x0;
      }
      line_be0_ = be_grad_;
      line_be1_ = 0;
      for (std::size_t q = 0; q < gb_.size(); ++q) line_be1_ += gb_[q].dot(cd_[q]);
      line_be2_ = bending_energy(ops_, cd_, nullptr);
    }
  }
  double line_value(double t) {
    const std::size_t n = line_x0_.size();
    trial_.resize(n);
    for (std::size_t i = 0; i < n; ++i) trial_[i] = line_x0_[i] + t * line_d_[i];  // the optimisers' own expression
    if (!closed_form_) return value(trial_);
    const std::size_t ns = L_.samples.voxel.size();
    u_t_.resize(ns);
    pos_.resize(ns);
#pragma omp parallel for schedule(static)
    for (std::ptrdiff_t s = 0; s < static_cast<std::ptrdiff_t>(ns); ++s) {
      u_t_[s] = u0_[s] + t * ud_[s];
      pos_[s] = L_.base[s] + L_.R * u_t_[s].cast<float>();
    }
    last_metric = metric_.evaluate(L_.samples, pos_, nullptr, nullptr);
    double e = data_scale_ * last_metric.value;
    if (!std::isfinite(e)) return e;
    if (bending_ > 0) {
      last_be = line_be0_ + t * line_be1_ + t * t * line_be2_;
      e += bending_ * last_be;
    }
    keep_snapshot(e, trial_).u.swap(u_t_);
    return e;
  }
  // RMS over control points of the length of the (scaled) data term's gradient at x (per mm).
  double data_gradient_rms(const std::vector<double>& x) {
    std::vector<double> g;
    data_only_ = true;
    evaluate(x, &g);
    data_only_ = false;
    double s = 0;
    for (double v : g) s += v * v;
    return g.empty() ? 0.0 : std::sqrt(s / static_cast<double>(g.size() / 3));
  }
  detail::MetricResult last_metric;
  double last_be = 0, last_le = 0, last_lj = 0;

 private:
  // A value-only evaluation kept for a gradient evaluation at the same x (the optimisers evaluate
  // the gradient where the line search ended: its best or its last trial): the sample positions and
  // the NMI joint histogram are reused, not recomputed (bit-identical: the same x gives the same sums).
  struct Snapshot {
    bool valid = false;
    double e = 0;
    std::vector<double> x;
    std::vector<std::int64_t> joint;
    std::vector<Eigen::Vector3f> pos;
    std::vector<Eigen::Vector3d> u;  // a line trial's sample displacements (empty otherwise)
  };
  Snapshot lowest_, last_;  // since the last gradient evaluation: the lowest energy, the last one

  // Bitwise: −0 and +0 differ, NaN matches itself.
  static bool same_bits(const std::vector<double>& a, const std::vector<double>& b) {
    return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(double)) == 0;
  }
  // Keeps the value evaluation just made (positions in pos_, the metric's joint histogram).
  Snapshot& keep_snapshot(double e, const std::vector<double>& x) {
    Snapshot& keep = (!lowest_.valid || e < lowest_.e) ? lowest_ : last_;
    if (&keep == &lowest_) last_.valid = false;  // the last evaluation is the lowest one
    keep.valid = true;
    keep.e = e;
    keep.x = x;
    keep.joint = metric_.last_joint();
    keep.pos.swap(pos_);
    keep.u.clear();
    return keep;
  }

  double evaluate(const std::vector<double>& x, std::vector<double>* grad) {
    if (!grad) {
      const double e = evaluate_at(x, nullptr, nullptr);
      if (!std::isfinite(e)) return e;
      keep_snapshot(e, x);
      return e;
    }
    Snapshot* hit = nullptr;
    for (Snapshot* sn : {&lowest_, &last_})
      if (!hit && sn->valid && same_bits(sn->x, x)) hit = sn;
    const double e = evaluate_at(x, grad, hit);
    // What a line starting here can reuse: the trial's sample displacements, the bending gradient.
    grad_x_ = x;
    u_grad_.clear();
    if (hit) u_grad_.swap(hit->u);
    lowest_.valid = last_.valid = false;
    return e;
  }

  double evaluate_at(const std::vector<double>& x, std::vector<double>* grad, const Snapshot* hit) {
    to_coeffs(x, c_);
    const std::size_t ns = L_.samples.voxel.size();
    if (!hit) {
      detail::synthesize_at(L_.tables, c_, {0, 0, 0}, L_.samples.voxel, u_);  // u at the samples only
      pos_.resize(ns);
#pragma omp parallel for schedule(static)
      for (std::ptrdiff_t s = 0; s < static_cast<std::ptrdiff_t>(ns); ++s)
        pos_[s] = L_.base[s] + L_.R * u_[s].cast<float>();
    }
    last_metric = metric_.evaluate(L_.samples, hit ? hit->pos : pos_, grad ? &sg_ : nullptr,
                                   hit && !hit->joint.empty() ? &hit->joint : nullptr);
    double e = data_scale_ * last_metric.value;
    if (!std::isfinite(e)) {
      if (grad) grad->assign(x.size(), 0.0);
      return e;
    }
    std::vector<Eigen::Vector3d> gc;
    if (grad) {
      // Sample gradient (moving index) → world force per sample → lattice (adjoint synthesis from
      // the samples; only sampled voxels carry a force).
      force_.resize(ns);
      const Eigen::Matrix3f Rt = L_.R.transpose();
#pragma omp parallel for schedule(static)
      for (std::ptrdiff_t s = 0; s < static_cast<std::ptrdiff_t>(ns); ++s)
        force_[s] = data_scale_ * (Rt * sg_[s]).cast<double>();
      if (!detail::analyze_at(L_.tables, L_.samples.voxel, force_, {0, 0, 0}, gc)) {
        std::vector<Eigen::Vector3d> dense(L_.grid.voxel_count(), Eigen::Vector3d::Zero());
        for (std::size_t s = 0; s < ns; ++s) dense[L_.samples.voxel[s]] += force_[s];
        detail::analyze(L_.tables, dense, {0, 0, 0}, gc);
      }
    }
    if (data_only_) {
      if (grad) to_vector(gc, *grad);
      return e;
    }
    if (bending_ > 0) {
      if (grad) gb_.assign(c_.size(), Eigen::Vector3d::Zero());
      last_be = bending_energy(ops_, c_, grad ? &gb_ : nullptr);
      e += bending_ * last_be;
      if (grad) {
        for (std::size_t q = 0; q < gc.size(); ++q) gc[q] += bending_ * gb_[q];
        be_grad_ = last_be;
      }
      gb_valid_ = grad != nullptr;  // ∇E_b at the gradient evaluation's x (grad_x_)
    }
    if (p_.linear_elastic > 0) {
      std::vector<Eigen::Vector3d> gl(grad ? c_.size() : 0, Eigen::Vector3d::Zero());
      last_le = linear_elastic_energy(ops_, L_.D, c_, grad ? &gl : nullptr);
      e += p_.linear_elastic * last_le;
      if (grad)
        for (std::size_t q = 0; q < gc.size(); ++q) gc[q] += p_.linear_elastic * gl[q];
    }
    if (p_.log_jacobian > 0) {
      last_lj = log_jacobian(grad ? &gc : nullptr);
      e += p_.log_jacobian * last_lj;
    }
    if (grad) to_vector(gc, *grad);
    return e;
  }

  // Mean over the level's voxels of log²(det J); adds weight·gradient to *gc.
  double log_jacobian(std::vector<Eigen::Vector3d>* gc) {
    std::array<std::vector<Eigen::Vector3d>, 3> col;
    const std::array<std::array<int, 3>, 3> ord = {{{1, 0, 0}, {0, 1, 0}, {0, 0, 1}}};
    for (int d = 0; d < 3; ++d) detail::synthesize(L_.tables, c_, ord[d], col[d]);
    const std::ptrdiff_t nv = static_cast<std::ptrdiff_t>(col[0].size());
    std::array<std::vector<Eigen::Vector3d>, 3> r;
    if (gc)
      for (auto& v : r) v.assign(col[0].size(), Eigen::Vector3d::Zero());
    std::vector<double> part(detail::kChunks, 0.0);
    const std::ptrdiff_t chunk = (nv + detail::kChunks - 1) / detail::kChunks;
    const double norm = 1.0 / static_cast<double>(nv);
    const double w = p_.log_jacobian;
#pragma omp parallel for schedule(static)
    for (int ch = 0; ch < detail::kChunks; ++ch) {
      double acc = 0;
      for (std::ptrdiff_t v = ch * chunk; v < std::min(nv, (ch + 1) * chunk); ++v) {
        Eigen::Matrix3d G;
        for (int d = 0; d < 3; ++d) G.col(d) = col[d][v];
        const Eigen::Matrix3d J = L_.J0_at(static_cast<std::size_t>(v)) + G * L_.D.transpose();
        const double det = J.determinant();
        double deriv;
        acc += log_jac_penalty(det, deriv);
        if (gc) {
          // d det / dJ = cofactor(J); J = J0 + G Dᵀ → d/dG = cof(J) D.
          Eigen::Matrix3d cof;
          cof.col(0) = J.col(1).cross(J.col(2));
          cof.col(1) = J.col(2).cross(J.col(0));
          cof.col(2) = J.col(0).cross(J.col(1));
          const Eigen::Matrix3d dG = (w * norm * deriv) * cof * L_.D;
          for (int d = 0; d < 3; ++d) r[d][v] = dG.col(d);
        }
      }
      part[ch] = acc;
    }
    if (gc) {
      std::vector<Eigen::Vector3d> tmp;
      for (int d = 0; d < 3; ++d) {
        detail::analyze(L_.tables, r[d], ord[d], tmp);
        for (std::size_t q = 0; q < tmp.size(); ++q) (*gc)[q] += tmp[q];
      }
    }
    double s = 0;
    for (double v : part) s += v;
    return s * norm;
  }

  const Level& L_;
  const detail::Metric& metric_;
  const NodeOps& ops_;
  const FfdParams& p_;
  double data_scale_ = 1, bending_ = 0;
  bool data_only_ = false;
  std::vector<Eigen::Vector3d> c_, u_, force_;
  std::vector<Eigen::Vector3f> pos_, sg_;
  // The line (line_begin): its start and direction, u0 and ud at the samples, the bending energy's
  // coefficients; what the last gradient evaluation leaves for it (at grad_x_).
  bool closed_form_ = false;
  std::vector<double> line_x0_, line_d_, trial_, grad_x_;
  std::vector<Eigen::Vector3d> cd_, u0_, ud_, u_t_, u_grad_, gb_;
  double line_be0_ = 0, line_be1_ = 0, line_be2_ = 0, be_grad_ = 0;
  bool gb_valid_ = false;
};

// det J on the level grid; returns min and count of det ≤ 0.
struct DetStats {
  double min = 0, max = 0;
  std::size_t folded = 0, voxels = 0;
};

DetStats determinants(const Level& L, const std::vector<Eigen::Vector3d>& c, std::vector<double>& det,
                      std::array<std::vector<Eigen::Vector3d>, 3>* cols_out = nullptr) {
  std::array<std::vector<Eigen::Vector3d>, 3> col;
  const std::array<std::array<int, 3>, 3> ord = {{{1, 0, 0}, {0, 1, 0}, {0, 0, 1}}};
  const std::ptrdiff_t nv = static_cast<std::ptrdiff_t>(L.grid.voxel_count());
  det.resize(static_cast<std::size_t>(nv));
  if (cols_out) {
    for (int d = 0; d < 3; ++d) detail::synthesize(L.tables, c, ord[d], col[d]);
#pragma omp parallel for schedule(static)
    for (std::ptrdiff_t v = 0; v < nv; ++v) {
      Eigen::Matrix3d G;
      for (int d = 0; d < 3; ++d) G.col(d) = col[d][v];
      det[v] = (L.J0_at(static_cast<std::size_t>(v)) + G * L.D.transpose()).determinant();
    }
  } else {  // the same values, without the dense derivative images
    detail::for_each_jacobian(L.tables, c, [&](std::ptrdiff_t v, const Eigen::Matrix3d& G) {
      det[v] = (L.J0_at(static_cast<std::size_t>(v)) + G * L.D.transpose()).determinant();
    });
  }
  DetStats s;
  s.voxels = static_cast<std::size_t>(nv);
  s.min = *std::min_element(det.begin(), det.end());
  s.max = *std::max_element(det.begin(), det.end());
  for (double d : det) s.folded += !(d > 0);
  if (cols_out) *cols_out = std::move(col);
  return s;
}

// Folding correction: gradient descent on Σ max(0, floor − det)² over the voxel grid, moving
// control points along the determinant's gradient until no voxel has det J ≤ 0.
int correct_folding(const Level& L, std::vector<Eigen::Vector3d>& c, double floor, int max_iterations) {
  std::vector<double> det;
  const std::array<std::array<int, 3>, 3> ord = {{{1, 0, 0}, {0, 1, 0}, {0, 0, 1}}};
  auto penalty = [&](const std::vector<Eigen::Vector3d>& cc, std::vector<Eigen::Vector3d>* g, DetStats& st) {
    std::array<std::vector<Eigen::Vector3d>, 3> col;
    st = determinants(L, cc, det, &col);
    double P = 0;
    std::array<std::vector<Eigen::Vector3d>, 3> r;
    if (g)
      for (auto& v : r) v.assign(det.size(), Eigen::Vector3d::Zero());
    for (std::size_t v = 0; v < det.size(); ++v) {
      if (det[v] >= floor) continue;
      const double t = floor - det[v];
      P += t * t;
      if (g) {
        Eigen::Matrix3d G;
        for (int d = 0; d < 3; ++d) G.col(d) = col[d][v];
        const Eigen::Matrix3d J = L.J0_at(v) + G * L.D.transpose();
        Eigen::Matrix3d cof;
        cof.col(0) = J.col(1).cross(J.col(2));
        cof.col(1) = J.col(2).cross(J.col(0));
        cof.col(2) = J.col(0).cross(J.col(1));
        const Eigen::Matrix3d dG = (-2 * t) * cof * L.D;
        for (int d = 0; d < 3; ++d) r[d][v] = dG.col(d);
      }
    }
    if (g) {
      g->assign(cc.size(), Eigen::Vector3d::Zero());
      std::vector<Eigen::Vector3d> tmp;
      for (int d = 0; d < 3; ++d) {
        detail::analyze(L.tables, r[d], ord[d], tmp);
        for (std::size_t q = 0; q < tmp.size(); ++q) (*g)[q] += tmp[q];
      }
    }
    return P;
  };
  DetStats st;
  std::vector<Eigen::Vector3d> g, trial;
  double P = penalty(c, &g, st);
  double step = 0.25 * L.grid.spacing.minCoeff();
  int it = 0;
  for (; it < max_iterations && st.folded > 0 && P > 0; ++it) {
    double gmax = 0;
    for (const auto& v : g) gmax = std::max(gmax, v.norm());
    if (!(gmax > 0)) break;
    bool improved = false;
    for (int tries = 0; tries < 20 && !improved; ++tries) {
      trial = c;
      for (std::size_t q = 0; q < c.size(); ++q) trial[q] -= (step / gmax) * g[q];
      DetStats ts;
      const double Pt = penalty(trial, nullptr, ts);
      if (Pt < P) {
        c.swap(trial);
        improved = true;
        step *= 1.2;
      } else {
        step *= 0.5;
      }
    }
    if (!improved) break;
    P = penalty(c, &g, st);
  }
  return it;
}

// FfdOverlap::FixedDomain: keeps the samples whose position under the coefficients c (the
// transform at the level's start) lies at least margin[d] voxels inside the level's moving image
// along every axis d, and extends the moving image by its border value for the rest of the level. When
// fewer than 16 samples would remain, the margin is dropped (samples inside the image's half-voxel
// rim). Deterministic: the kept samples keep their order.
void restrict_to_overlap(Level& L, const std::vector<Eigen::Vector3d>& c, const Eigen::Vector3d& margin) {
  std::vector<Eigen::Vector3d> u;
  detail::synthesize(L.tables, c, {0, 0, 0}, u);
  const auto& size = L.samples.moving.geometry.size;
  auto select = [&](const Eigen::Vector3d& m) {
    std::vector<std::size_t> keep;
    for (std::size_t s = 0; s < L.samples.voxel.size(); ++s) {
      const Eigen::Vector3f q = L.base[s] + L.R * u[L.samples.voxel[s]].cast<float>();
      bool in = true;
      for (int d = 0; d < 3; ++d) in = in && q[d] >= m[d] && q[d] <= (size[d] - 1) - m[d];  // false for NaN
      if (in) keep.push_back(s);
    }
    return keep;
  };
  std::vector<std::size_t> keep = select(margin);
  if (keep.size() < 16) keep = select(Eigen::Vector3d::Constant(-0.5));
  if (keep.size() < 16) return;  // no overlap: left to require_overlap, as without the option
  for (std::size_t k = 0; k < keep.size(); ++k) {
    L.samples.voxel[k] = L.samples.voxel[keep[k]];
    L.samples.fixed[k] = L.samples.fixed[keep[k]];
    L.base[k] = L.base[keep[k]];
  }
  L.samples.voxel.resize(keep.size());
  L.samples.fixed.resize(keep.size());
  L.base.resize(keep.size());
  L.samples.extend_border = true;
}

}  // namespace

const char* ffd_overlap_name(FfdOverlap o) {
  switch (o) {
    case FfdOverlap::Drop: return "drop";
    case FfdOverlap::FixedDomain: return "fixed-domain";
    case FfdOverlap::Auto: return "auto";
  }
  return "?";
}

FfdOverlapRule ffd_resolve_overlap(const FfdParams& p, const Geometry& fixed, const Geometry& moving) {
  const bool one_grid = fixed.congruent(moving);
  if (p.overlap == FfdOverlap::Drop) return {FfdOverlap::Drop, 0, one_grid};
  const double margin = one_grid ? kFfdOverlapMarginOneGrid : kFfdOverlapMarginTwoGrids;
  return {FfdOverlap::FixedDomain, p.overlap_margin.value_or(margin), one_grid};
}

bool ffd_smoothing_needs_contrast_test(const FfdParams& p, const Geometry& fixed, const Geometry& moving) {
  return p.smoothing_mm < 0 && p.smoothing_voxels < 0 && p.same_contrast == FfdSameContrast::Auto &&
         fixed.congruent(moving);
}

FfdSmoothing ffd_resolve_smoothing(const FfdParams& p, const Geometry& fixed, const Geometry& moving,
                                   bool same_contrast) {
  if (p.smoothing_mm >= 0)
    return {Eigen::Vector3d::Constant(p.smoothing_mm), Eigen::Vector3d::Constant(p.smoothing_mm), "given (mm)"};
  if (p.smoothing_voxels >= 0)
    return {p.smoothing_voxels * fixed.spacing, p.smoothing_voxels * moving.spacing, "given (voxels)"};
  if (fixed.congruent(moving)) {
    const bool declared = p.same_contrast != FfdSameContrast::Auto;
    const std::string how = declared ? "as declared" : "as measured";
    if (declared ? p.same_contrast == FfdSameContrast::No : !same_contrast)
      return {Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero(), "auto: none on one grid (two contrasts " + how + ")"};
    return {kFfdAutoSmoothingVoxels * fixed.spacing, kFfdAutoSmoothingVoxels * moving.spacing,
            "auto: half a voxel of each image along each axis (one grid, one contrast " + how + ")"};
  }
  return {kFfdAutoSmoothingVoxels * fixed.spacing, kFfdAutoSmoothingVoxels * moving.spacing,
          "auto: half a voxel of each image along each axis (two grids)"};
}

bool ffd_normalises_metric(const FfdParams& p) { return p.normalise_metric == MetricNormalisation::On; }

const char* ffd_optimiser_name(FfdOptimiser o) { return o == FfdOptimiser::LBFGS ? "lbfgs" : "cg"; }

// The normalised data term's RMS gradient per control point at the start (mm⁻¹): of the order
// of the mono-modal phantom NMI's (2.2e-4; multi-modal 0.7e-4), so the weights stay in the
// range of the unnormalised NMI ones.
constexpr double kReferenceGradient = 1e-4;
// Bending weights of the normalised data term: one pair for every metric and image pair, the
// best of a sweep on the analytic phantom pairs, seeds 1-3 (docs/register.md, session 4b).
constexpr double kNormalisedBending = 450, kNormalisedBendingCoarsest = 600;
// NMI's default weight: 300 in sessions 4-13; 600 since session 14, measured with the fixed-domain
// overlap rule of session 13 on seeds 1-5 at 2, 1.368 and 0.684 mm, on the offset-grid pairs and on
// the pairs whose borders move (docs/register.md, session 14): better or level on every group.
constexpr double kNmiBending = 600;

double ffd_bending_weight(const FfdParams& p) {
  if (p.bending >= 0) return p.bending;
  if (ffd_normalises_metric(p)) return kNormalisedBending;
  switch (p.metric) {
    case SimilarityMetric::NMI: return kNmiBending;
    case SimilarityMetric::NCC: return 10;
    case SimilarityMetric::SSD: return 3;
  }
  return kNmiBending;
}

double ffd_bending_coarsest_weight(const FfdParams& p) {
  if (p.bending_coarsest >= 0) return p.bending_coarsest;
  if (p.bending < 0 && ffd_normalises_metric(p)) return kNormalisedBendingCoarsest;
  return ffd_bending_weight(p);
}

namespace {
// The automatic spacing's rule (ffd_final_spacing), shared with the report's spacing_rule text.
constexpr int kAutomaticSpacingVoxels = 5;
constexpr int kLargestAutomaticSpacingMm = 10;
}  // namespace

double ffd_final_spacing(const FfdParams& p, const Geometry& fixed) {
  if (p.spacing_mm != 0) return p.spacing_mm;
  const double floor = std::max(0.0, p.spacing_floor_coarsest_voxels) * fixed.spacing.maxCoeff();
  return std::min<double>(kLargestAutomaticSpacingMm, std::max(kAutomaticSpacingVoxels * fixed.spacing.minCoeff(), floor));
}

namespace {
// The report's spacing_rule: how ffd_final_spacing chose the spacing.
std::string ffd_spacing_rule(const FfdParams& p) {
  if (p.spacing_mm != 0) return "given";
  std::ostringstream rule;
  rule << "automatic: " << kAutomaticSpacingVoxels << " finest fixed voxels";
  if (p.spacing_floor_coarsest_voxels > 0) rule << ", at least " << p.spacing_floor_coarsest_voxels << " coarsest";
  rule << ", at most " << kLargestAutomaticSpacingMm << " mm";
  return rule.str();
}
}  // namespace

const char* ffd_preset_name(FfdPreset p) {
  switch (p) {
    case FfdPreset::Quick: return "quick";
    case FfdPreset::Auto: return "auto";
    case FfdPreset::Default: break;
  }
  return "default";
}

const char* ffd_same_contrast_name(FfdSameContrast c) {
  switch (c) {
    case FfdSameContrast::Yes: return "yes";
    case FfdSameContrast::No: return "no";
    case FfdSameContrast::Auto: return "auto";
  }
  return "?";
}

FfdSameContrast parse_ffd_same_contrast(const std::string& name) {
  if (name == "auto") return FfdSameContrast::Auto;
  if (name == "yes") return FfdSameContrast::Yes;
  if (name == "no") return FfdSameContrast::No;
  fail("unknown same-contrast value '" + name + "' (auto, yes, no)");
}

FfdPreset parse_ffd_preset(const std::string& name) {
  if (name == "default") return FfdPreset::Default;
  if (name == "quick") return FfdPreset::Quick;
  if (name == "auto") return FfdPreset::Auto;
  fail("unknown FFD preset '" + name + "' (default, quick, auto)");
}

FfdPreset ffd_resolve_preset(FfdPreset preset, const Geometry& fixed) {
  if (preset != FfdPreset::Auto) return preset;
  return fixed.voxel_count() >= kFfdQuickPresetMinVoxels ? FfdPreset::Quick : FfdPreset::Default;
}

FfdParams ffd_preset_params(FfdPreset preset) {
  if (preset == FfdPreset::Auto) fail("ffd_preset_params: the auto preset depends on the fixed image; resolve it first (ffd_resolve_preset)");
  FfdParams p;
  if (preset == FfdPreset::Quick) {
    p.max_samples_per_control_point = 32;
    p.sample_gradient_weight = 1;
    p.spacing_floor_coarsest_voxels = 2;
  }
  return p;
}

double ffd_bending_energy(const BSplineTransform& transform, std::vector<Eigen::Vector3d>* gradient) {
  if (gradient && gradient->size() != transform.coefficients().size())
    gradient->assign(transform.coefficients().size(), Eigen::Vector3d::Zero());
  return bending_energy(NodeOps(transform.lattice()), transform.coefficients(), gradient);
}

std::size_t ffd_level_sample_cap(const FfdParams& p, std::size_t control_points) {
  if (!(p.max_samples_per_control_point > 0)) return p.max_samples;
  const double per_point = std::ceil(p.max_samples_per_control_point * static_cast<double>(control_points));
  // A K so large that the product leaves size_t caps nothing (and must not be cast).
  if (!(per_point < 1e18)) return p.max_samples;
  const std::size_t cap = std::max<std::size_t>(static_cast<std::size_t>(per_point), 16);
  return p.max_samples == 0 ? cap : std::min(p.max_samples, cap);
}

double ffd_finest_tolerance(const FfdParams& p) {
  if (p.finest_tolerance >= 0) return p.finest_tolerance;
  return p.metric == SimilarityMetric::NMI ? 1e-4 : p.tolerance;
}

FfdRegistration::FfdRegistration(FfdParams params) : params_(std::move(params)) {}

FfdRegistration& FfdRegistration::initial(TransformPtr t) {
  initial_ = std::move(t);
  return *this;
}
FfdRegistration& FfdRegistration::initial(const Transform& t) {
  initial_ = TransformPtr(&t, [](const Transform*) {});
  return *this;
}
FfdRegistration& FfdRegistration::fixed_mask(const Mask& m) {
  mask_ = m;
  return *this;
}

FfdResult FfdRegistration::run(const ImageF& fixed_in, const ImageF& moving_in, Progress& progress_in) const {
  Timer timer;
  FfdParams p = params_;
  p.bending = ffd_bending_weight(params_);
  p.bending_coarsest = ffd_bending_coarsest_weight(params_);
  const bool normalise = ffd_normalises_metric(params_);
  p.finest_tolerance = ffd_finest_tolerance(params_);
  require(p.spacing_mm >= 0 && std::isfinite(p.spacing_mm), "ffd: --spacing must be positive (0: automatic)");
  require(p.spacing_floor_coarsest_voxels >= 0 && std::isfinite(p.spacing_floor_coarsest_voxels),
          "ffd: spacing_floor_coarsest_voxels must be >= 0 (0: none)");
  p.spacing_mm = ffd_final_spacing(params_, fixed_in.geometry);
  require(p.levels >= 1 && p.levels <= 8, "ffd: levels must be in 1..8");
  require(p.max_samples_per_control_point >= 0 && std::isfinite(p.max_samples_per_control_point),
          "ffd: max_samples_per_control_point must be >= 0 (0: no such cap)");
  require(p.sample_jitter >= 0 && p.sample_jitter <= 0.5, "ffd: sample_jitter must be in [0, 0.5] voxels");
  require(p.sample_gradient_weight >= 0 && std::isfinite(p.sample_gradient_weight),
          "ffd: sample_gradient_weight must be >= 0 (0: uniform sampling)");
  require(!p.overlap_margin || (*p.overlap_margin >= 0 && std::isfinite(*p.overlap_margin)),
          "ffd: overlap_margin must be >= 0 voxels");
  require(p.max_iterations >= 0, "ffd: max_iterations must be >= 0");
  require(p.max_step_voxels > 0 && std::isfinite(p.max_step_voxels), "ffd: max_step_voxels must be positive");
  require(p.min_step_fraction > 0 && p.min_step_fraction < 1, "ffd: min_step_fraction must be in (0, 1)");
  require(p.bending >= 0 && p.linear_elastic >= 0 && p.log_jacobian >= 0, "ffd: penalty weights must be >= 0");
  require(p.metric_weight > 0 && std::isfinite(p.metric_weight), "ffd: metric_weight must be positive");
  require(p.lbfgs_memory >= 1, "ffd: lbfgs_memory must be >= 1");
  require(p.coarse_bins >= 8 && p.coarse_bins <= 1024, "ffd: coarse_bins must be in 8..1024");
  require(p.bending_continuation >= 1 && std::isfinite(p.bending_continuation), "ffd: bending_continuation must be >= 1");
  require(std::isfinite(p.smoothing_mm) && std::isfinite(p.smoothing_voxels),
          "ffd: smoothing_mm and smoothing_voxels must be finite (< 0: automatic)");
  // The affine stage (FfdParams::affine_first) takes the first 15 % of the progress bar.
  const double affine_share = p.affine_first == FfdAffineFirst::None ? 0.0 : 0.15;
  SubProgress affine_progress(progress_in, 0, affine_share), progress(progress_in, affine_share, 1);
  // The contrast test (only where the automatic smoothing reads it): on the inputs as they stand
  // under the initial transform.
  // Where the test itself fails (constant images, an empty mask, no overlap) the pair counts as of
  // two contrasts, and prepare_pair below refuses it with the pair's own error.
  std::optional<ContrastRelation> contrast;
  if (ffd_smoothing_needs_contrast_test(p, fixed_in.geometry, moving_in.geometry)) {
    try {
      contrast = measure_contrast_relation(fixed_in, moving_in, mask_ ? &*mask_ : nullptr, initial_.get(), {}, "ffd");
    } catch (const Error&) {
      contrast.reset();
    }
  }
  const FfdSmoothing smoothing =
      ffd_resolve_smoothing(p, fixed_in.geometry, moving_in.geometry, contrast && contrast->monotone);
  if (contrast) {
    char sigma[96];
    std::snprintf(sigma, sizeof sigma, "%.3g %.3g %.3g mm", smoothing.fixed_mm[0], smoothing.fixed_mm[1],
                  smoothing.fixed_mm[2]);
    progress.message("ffd: contrast test: " + contrast->summary() + "; smoothing " + sigma);
  }
  // The affine stage runs on the images smoothed as the lattice levels' are (on two grids the
  // unsmoothed pair biases it as it does them: 1.368 mm phantom, grids half a voxel apart, 0.3 mm of
  // translation and 1.4 % of scale). Its result is the initial transform of everything below.
  const detail::AffineFirstStage affine_stage = detail::run_affine_first(
      p, smoothing, fixed_in, moving_in, mask_ ? &*mask_ : nullptr, initial_, affine_progress);
  const TransformPtr& init = affine_stage.initial;
  detail::PairSetup setup = detail::PairSetup::from(p);
  setup.smoothing_fixed_mm = smoothing.fixed_mm;
  setup.smoothing_moving_mm = smoothing.moving_mm;
  if (p.image_levels > 0) setup.levels = std::min(p.levels, p.image_levels);
  const detail::PreparedPair pair = detail::prepare_pair(fixed_in, moving_in, mask_ ? &*mask_ : nullptr, setup, "ffd");
  const Mask* mp = pair.mask_ptr();
  const auto& fpyr = pair.fixed;
  const auto& mpyr = pair.moving;
  // Lattice levels: the pyramid's (fewer than asked for small images) plus the coarse lattice
  // levels that share its coarsest image (image_levels); lattice level l runs on image level img(l).
  const int shared = p.levels - setup.levels;
  const int levels = pair.levels + shared;
  auto img = [&](int l) { return static_cast<std::size_t>(std::max(0, l - shared)); };
  const bool nmi = p.metric == SimilarityMetric::NMI;
  const FfdOverlapRule overlap = ffd_resolve_overlap(p, fixed_in.geometry, moving_in.geometry);

  const double coarse_spacing = p.spacing_mm * std::pow(2.0, levels - 1);
  BSplineTransform transform(BSplineTransform::lattice_covering(fixed_in.geometry, coarse_spacing), init);
  const auto* affine_init = dynamic_cast<const AffineTransform*>(init.get());

  FfdResult result;
  Report& rep = result.report;
  rep.filter = "ffd-registration";
  // The run has converged when the affine stage (where it ran) and every lattice level have.
  rep.converged = affine_stage.report.is_null() || affine_stage.report["registration"]["converged"].get<bool>();
  nlohmann::json level_details = nlohmann::json::array();
  double work_total = 0, work_done = 0;
  for (int l = 0; l < levels; ++l) work_total += static_cast<double>(fpyr[img(l)].voxels.size()) * (1 << (levels - 1 - l));
  // Data-term scale: metric_weight, or (normalised) 1 / RMS gradient at the coarsest level's start.
  double data_scale = p.metric_weight, data_gradient_rms = 0;

  // The finest level's determinants, when its grid is the fixed image's and J_init is constant:
  // the final statistics below are those values (the same passes), not recomputed.
  std::vector<double> finest_det;
  for (int l = 0; l < levels; ++l) {
    Timer level_timer;
    if (l > 0) transform = transform.refined();
    const ImageF& F = fpyr[img(l)];
    const ImageF& M = mpyr[img(l)];
    Level L;
    L.grid = F.geometry;
    L.D = F.geometry.direction;
    L.tables = detail::make_tables(F.geometry, transform.lattice());
    // Samples: every mask voxel, or a deterministic subsample (sampling, max_samples).
    L.samples = detail::level_samples(pair, static_cast<int>(img(l)), p.sampling,
                                      ffd_level_sample_cap(p, transform.lattice().voxel_count()), "ffd", nullptr,
                                      p.sample_gradient_weight);
    L.R = L.samples.world_to_index.cast<float>();
    const std::size_t ns = L.samples.voxel.size();
    // Sub-voxel jitter (sample_jitter): offsets in fixed index units, fixed values interpolated.
    const std::vector<Eigen::Vector3d> jitter =
        detail::jitter_samples(L.samples, F, p.sample_jitter, static_cast<std::uint64_t>(l));
    // The level's histogram: coarse levels at most coarse_bins (intensities scaled from bin units of
    // `bins` to the level's; the cubic coefficients scale with the image, the prefilter being linear).
    const int level_bins = nmi && l < levels - 1 ? std::min(p.bins, p.coarse_bins) : p.bins;
    std::optional<detail::Metric> coarse_metric;
    if (level_bins != p.bins) {
      const float k = static_cast<float>(level_bins - 1) / static_cast<float>(p.bins - 1);
      for (float& v : L.samples.fixed) v *= k;
      for (float& v : L.samples.moving.voxels) v *= k;
      coarse_metric.emplace(detail::MetricKind::NMI, level_bins);
    }
    const detail::Metric& metric = coarse_metric ? *coarse_metric : pair.metric;
    const Eigen::Matrix3d index_to_world = F.geometry.direction * F.geometry.spacing.asDiagonal();
    L.base.resize(ns);
    const int nx = F.nx(), ny = F.ny();
#pragma omp parallel for schedule(static)
    for (std::ptrdiff_t s = 0; s < static_cast<std::ptrdiff_t>(ns); ++s) {
      const int v = L.samples.voxel[s];
      const int i = v % nx, j = (v / nx) % ny, k = v / (nx * ny);
      const Eigen::Vector3d x = F.geometry.voxel_world(i, j, k) + index_to_world * jitter[s];
      const Eigen::Vector3d y = init ? init->apply(x) : x;
      L.base[s] = (L.samples.world_to_index * (y - M.geometry.origin)).cast<float>();
    }
    if (affine_init) {
      L.J0 = affine_init->matrix().topLeftCorner<3, 3>();
    } else if (init) {
      L.J0_voxel.resize(F.voxels.size());
#pragma omp parallel for schedule(static)
      for (int k = 0; k < F.nz(); ++k)
        for (int j = 0; j < ny; ++j)
          for (int i = 0; i < nx; ++i)
            L.J0_voxel[F.geometry.linear_index(i, j, k)] = init->jacobian(F.geometry.voxel_world(i, j, k)).cast<float>();
    }

    NodeOps ops(transform.lattice());
    std::vector<double> x;
    to_vector(transform.coefficients(), x);
    const std::size_t ns_all = ns;
    if (overlap.mode == FfdOverlap::FixedDomain)  // margin: voxels of the level's moving image
      restrict_to_overlap(L, transform.coefficients(), Eigen::Vector3d::Constant(overlap.margin_voxels));
    const std::size_t ns_level = L.samples.voxel.size();
    if (l == 0 && normalise) {
      LevelEnergy probe(L, metric, ops, p, p.metric_weight, 0);
      data_gradient_rms = probe.data_gradient_rms(x);
      if (data_gradient_rms > 0 && std::isfinite(data_gradient_rms))
        data_scale = p.metric_weight * kReferenceGradient / data_gradient_rms;
      else if (std::isfinite(data_gradient_rms))
        progress.message("ffd: zero data-term gradient at the start; the data term is not normalised");
    }
    LevelEnergy energy(L, metric, ops, p, data_scale, l == 0 ? p.bending_coarsest : p.bending);
    const double e0 = energy.value(x);
    const auto m0 = energy.last_metric;
    detail::require_overlap(m0, ns_level, "ffd");

    detail::CgParams cg =
        detail::level_cg(F, p.max_iterations * (1 << (levels - 1 - l)), p.max_step_voxels, p.min_step_fraction,
                         l == levels - 1 ? p.finest_tolerance : p.tolerance, 3);
    // 12 trials (NiftyReg's) down to the default smallest step, two more per halving below it.
    cg.max_line_evaluations =
        12 + 2 * std::max(0, static_cast<int>(std::ceil(std::log2(kFfdMinStepFraction / p.min_step_fraction) - 1e-9)));
    const double level_work = static_cast<double>(F.voxels.size()) * (1 << (levels - 1 - l));
    const std::string stage = "level " + std::to_string(l + 1) + "/" + std::to_string(levels);
    progress.update(work_done / work_total, stage);
    auto after = [&](int it, double) {
      progress.update((work_done + level_work * std::min(1.0, (it + 1.0) / cg.max_iterations)) / work_total, stage);
    };
    auto minimise = [&](LevelEnergy& en, const std::function<void(int, double)>& progress_step) {
      const auto value = [&](const std::vector<double>& z) { return en.value(z); };
      const auto value_grad = [&](const std::vector<double>& z, std::vector<double>& g) { return en.value_grad(z, g); };
      detail::LineFunction line;
      line.begin = [&](const std::vector<double>& x0, const std::vector<double>& d) { en.line_begin(x0, d); };
      line.value = [&](double t) { return en.line_value(t); };
      return p.optimiser == FfdOptimiser::LBFGS
                 ? detail::minimise_lbfgs(x, value, value_grad, cg, p.lbfgs_memory, progress_step, line)
                 : detail::minimise_cg(x, value, value_grad, cg, progress_step, line);
    };
    // Continuation in the bending weight: first minimise with bending_continuation × the level's
    // weight, then with the weight itself (from the stiff stage's end).
    detail::CgResult stiff_cr;
    if (cg.max_iterations > 0 && p.bending_continuation > 1) {
      LevelEnergy stiff(L, metric, ops, p, data_scale, p.bending_continuation * (l == 0 ? p.bending_coarsest : p.bending));
      stiff_cr = minimise(stiff, {});
    }
    detail::CgResult cr;
    if (cg.max_iterations > 0) {
      cr = minimise(energy, after);
    } else {
      cr.converged = true;
      cr.stop_reason = "no iterations asked";
      cr.value = e0;
    }
    const double e1 = energy.value(x);
    const auto m1 = energy.last_metric;
    to_coeffs(x, transform.coefficients());
    work_done += level_work;

    // Folding detection and correction on this level's voxel grid.
    std::vector<double> det;
    DetStats before = determinants(L, transform.coefficients(), det);
    int corr_it = 0;
    DetStats after_corr = before;
    if (before.folded > 0 && p.correct_folding) {
      corr_it = correct_folding(L, transform.coefficients(), p.jacobian_floor, 200);
      after_corr = determinants(L, transform.coefficients(), det);
      if (after_corr.folded > 0)
        progress.message("ffd: " + std::to_string(after_corr.folded) + " voxels remain folded after correction at " + stage);
    }
    rep.iterations += cr.iterations + stiff_cr.iterations;
    rep.converged = rep.converged && cr.converged;
    const char* mname = metric_name(p.metric);
    nlohmann::json lj = detail::level_report(l, F, ns_level, cr, mname, m0.similarity, m1.similarity, e0, e1, level_timer.seconds());
    lj.update({{"voxel_mm", {F.geometry.spacing[0], F.geometry.spacing[1], F.geometry.spacing[2]}},
               {"control_spacing_mm", transform.lattice().spacing[0]},
               {"control_points", transform.lattice().voxel_count()},
               {"bins", nmi ? level_bins : 0},
               // Where the level sat on the sampling trade (max_samples, max_samples_per_control_point).
               {"samples_per_control_point",
                static_cast<double>(ns_all) / static_cast<double>(std::max<std::size_t>(1, transform.lattice().voxel_count()))},
               {"bending", energy.last_be},
               {"bending_weight", l == 0 ? p.bending_coarsest : p.bending},
               {"continuation_iterations", stiff_cr.iterations},
               {"continuation_evaluations", stiff_cr.evaluations},
               {"continuation_converged", p.bending_continuation > 1 ? stiff_cr.converged : true},
               {"jacobian_min", before.min},
               {"folded_voxels", before.folded},
               {"folding_correction_iterations", corr_it},
               {"folded_voxels_after_correction", after_corr.folded},
               {"jacobian_min_after_correction", after_corr.min},
               {"samples_before_overlap", ns_all}});
    level_details.push_back(std::move(lj));
    rep.residual = m1.similarity;
    const Geometry& g = fixed_in.geometry;
    if (l == levels - 1 && (!init || affine_init) && L.grid.size == g.size && L.grid.spacing == g.spacing &&
        L.grid.origin == g.origin && L.grid.direction == g.direction)
      finest_det = std::move(det);
  }
  progress.update(1.0, "done");

  // Final Jacobian statistics on the full-resolution fixed grid (inside the mask when given).
  // (ffd_jacobian_determinant's values: the same expression, stored as float.)
  ImageF det_image;
  if (finest_det.empty()) det_image = ffd_jacobian_determinant(transform, fixed_in.geometry);
  const std::size_t nv = finest_det.empty() ? det_image.voxels.size() : finest_det.size();
  double jmin = std::numeric_limits<double>::infinity(), jmax = -jmin;
  std::size_t folded = 0, counted = 0;
  for (std::size_t v = 0; v < nv; ++v) {
    if (mp && !mp->voxels[v]) continue;
    ++counted;
    const float d = finest_det.empty() ? det_image.voxels[v] : static_cast<float>(finest_det[v]);
    jmin = std::min(jmin, static_cast<double>(d));
    jmax = std::max(jmax, static_cast<double>(d));
    folded += !(d > 0);
  }
  rep.seconds = timer.seconds();
  rep.details = {{"metric", metric_name(p.metric)},
                 {"levels", level_details},
                 {"spacing_mm", p.spacing_mm},
                 {"spacing_rule", ffd_spacing_rule(params_)},
                 {"spacing_floor_coarsest_voxels", p.spacing_floor_coarsest_voxels},
                 {"pyramid_levels", levels},
                 {"image_levels", pair.levels},
                 {"sample_jitter", p.sample_jitter},
                 {"overlap", ffd_overlap_name(p.overlap)},
                 {"overlap_applied", ffd_overlap_name(overlap.mode)},
                 {"overlap_margin", overlap.margin_voxels},
                 {"overlap_margin_given", p.overlap_margin.has_value()},
                 {"congruent_grids", overlap.congruent_grids},
                 {"bins", p.bins},
                 {"coarse_bins", p.coarse_bins},
                 {"clip_percentiles", {p.clip_low_percentile, p.clip_high_percentile}},
                 {"smoothing_mm", {smoothing.fixed_mm[0], smoothing.fixed_mm[1], smoothing.fixed_mm[2]}},
                 {"smoothing_moving_mm", {smoothing.moving_mm[0], smoothing.moving_mm[1], smoothing.moving_mm[2]}},
                 {"smoothing_rule", smoothing.rule},
                 {"affine_first", ffd_affine_first_name(p.affine_first)},
                 {"affine", affine_stage.report},
                 {"same_contrast", ffd_same_contrast_name(p.same_contrast)},
                 {"contrast_relation", contrast ? nlohmann::json{{"monotone", contrast->monotone},
                                                                 {"direction", contrast->direction},
                                                                 {"correlation_ratio", contrast->correlation_ratio},
                                                                 {"monotone_fraction", contrast->monotone_fraction},
                                                                 {"samples", contrast->samples}}
                                                : nlohmann::json()},
                 {"interpolation", interpolation_name(p.interpolation)},
                 {"bending", p.bending},
                 {"bending_coarsest", p.bending_coarsest},
                 {"normalise_metric", normalise},
                 {"metric_weight", p.metric_weight},
                 {"data_scale", data_scale},
                 {"data_gradient_rms", data_gradient_rms},
                 {"linear_elastic", p.linear_elastic},
                 {"log_jacobian", p.log_jacobian},
                 {"optimiser", ffd_optimiser_name(p.optimiser)},
                 {"lbfgs_memory", p.lbfgs_memory},
                 {"bending_continuation", p.bending_continuation},
                 {"max_iterations", p.max_iterations},
                 {"tolerance", p.tolerance},
                 {"finest_tolerance", p.finest_tolerance},
                 {"max_step_voxels", p.max_step_voxels},
                 {"min_step_fraction", p.min_step_fraction},
                 {"sampling", p.sampling},
                 {"max_samples", p.max_samples},
                 {"max_samples_per_control_point", p.max_samples_per_control_point},
                 {"sample_gradient_weight", p.sample_gradient_weight},
                 {"jacobian_min", jmin},
                 {"jacobian_max", jmax},
                 {"folded_fraction", counted ? static_cast<double>(folded) / counted : 0.0},
                 {"residual_is", nmi ? "final NMI" : p.metric == SimilarityMetric::SSD ? "final SSD (fixed range = 1)" : "final NCC"}};
  result.transform = std::move(transform);
  return result;
}

ImageF ffd_jacobian_determinant(const BSplineTransform& t, const Geometry& grid) {
  ImageF det(grid);
  if (t.separable_on(grid)) {
    const auto* affine = dynamic_cast<const AffineTransform*>(t.initial().get());
    const LatticeTables tab = detail::make_tables(grid, t.lattice());
    const Eigen::Matrix3d J0 = affine ? Eigen::Matrix3d(affine->matrix().topLeftCorner<3, 3>()) : Eigen::Matrix3d::Identity();
    const Eigen::Matrix3d D = grid.direction;
    detail::for_each_jacobian(tab, t.coefficients(), [&](std::ptrdiff_t v, const Eigen::Matrix3d& G) {
      det.voxels[v] = static_cast<float>((J0 + G * D.transpose()).determinant());
    });
    return det;
  }
#pragma omp parallel for schedule(static)
  for (int k = 0; k < grid.size[2]; ++k)
    for (int j = 0; j < grid.size[1]; ++j)
      for (int i = 0; i < grid.size[0]; ++i)
        det.at(i, j, k) = static_cast<float>(t.jacobian(grid.voxel_world(i, j, k)).determinant());
  return det;
}

}  // namespace reg
