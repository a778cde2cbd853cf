#include "fem/solver/assembler.hpp"

#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <limits>

#include "fem/element/tet_element.hpp"
#include "reg/core/error.hpp"
#include "reg/core/timer.hpp"

namespace fem {

int SparsePattern::block(int a, int b) const {
  const auto begin = node_rows.begin() + node_ptr[b], end = node_rows.begin() + node_ptr[b + 1];
  const auto it = std::lower_bound(begin, end, a);
  if (it == end || *it != a) return -1;
  return static_cast<int>(it - begin);
}

namespace {

// Adds the 3x3 block `Kab` (rows dofs of node a, columns dofs of node b, a ≤ b) at block k.
template <class M>
inline void scatter_block(const SparsePattern& P, double* values, int a, int b, int k, const M& Kab) {
  for (int j = 0; j < 3; ++j) {
    double* col = values + P.colptr[3 * b + j] + 3 * k;
    const int imax = (a == b) ? j : 2;
    for (int i = 0; i <= imax; ++i) col[i] += Kab(i, j);
  }
}

// Element kernel: energy, force (3·NPE) and tangent (3·NPE square) of one element.
// anp: add V p̄ ∂J/∂x and V p̄ ∂²J/∂x² with the isochoric-only material (tet4 only).
template <int NPE>
bool element_kernel(const Material& mat, int nq, const double* grad, const double* weight, const Eigen::Vector3d* ue,
                    bool anp, double pbar, double alpha, bool want_K, double& W, Eigen::Matrix<double, 3 * NPE, 1>& f,
                    Eigen::Matrix<double, 3 * NPE, 3 * NPE>& K, double& minJ) {
  f.setZero();
  if (want_K) K.setZero();
  W = 0;
  Tangent9 A;
  for (int q = 0; q < nq; ++q) {
    const double* g = grad + static_cast<std::size_t>(q) * NPE * 3;
    const double w = weight[q];
    Eigen::Matrix3d F = Eigen::Matrix3d::Identity();
    for (int a = 0; a < NPE; ++a)
      for (int J = 0; J < 3; ++J) F.col(J) += ue[a] * g[3 * a + J];
    const double detF = F.determinant();
    minJ = std::min(minJ, detF);
    if (mat.model == MaterialModel::NeoHookean && !(detF > 0)) return false;
    double We;
    Eigen::Matrix3d P;
    if (!evaluate_material(mat, F, We, P, want_K ? &A : nullptr, !anp)) return false;
    W += w * We;
    for (int a = 0; a < NPE; ++a) {
      const Eigen::Vector3d ga(g[3 * a], g[3 * a + 1], g[3 * a + 2]);
      f.template segment<3>(3 * a) += w * (P * ga);
    }
    if (want_K) {
      for (int b = 0; b < NPE; ++b) {
        // T(r, k) = Σ_L A(r, k + 3L) g_bL
        Eigen::Matrix<double, 9, 3> T;
        for (int k = 0; k < 3; ++k)
          T.col(k) = A.col(k) * g[3 * b] + A.col(k + 3) * g[3 * b + 1] + A.col(k + 6) * g[3 * b + 2];
        for (int a = 0; a < NPE; ++a) {
          Eigen::Matrix3d Kab = g[3 * a] * T.template block<3, 3>(0, 0) + g[3 * a + 1] * T.template block<3, 3>(3, 0) +
                                g[3 * a + 2] * T.template block<3, 3>(6, 0);
          K.template block<3, 3>(3 * a, 3 * b) += w * Kab;
        }
      }
    }
    if (anp) {
      // J-gradient term of the nodal volumetric energy (V_e p̄_e ∂J_e/∂x) and the element share
      // α of the volumetric energy, α V_e U(J_e) (stabilisation, see the header).
      const double V = w;
      const bool lin = mat.model == MaterialModel::LinearElastic;
      const double Je = lin ? F.trace() - 2.0 : detF;
      double Ue = 0, dUe = 0, d2Ue = 0;
      if (alpha > 0) {
        Material vm = mat;
        if (lin) vm.volumetric = VolumetricForm::Quadratic;
        if (!volumetric_energy(vm, Je, Ue, dUe, d2Ue)) return false;
        W += alpha * V * Ue;
      }
      const double pe = pbar + alpha * dUe;
      if (lin) {
        for (int a = 0; a < NPE; ++a)
          f.template segment<3>(3 * a) += V * pe * Eigen::Vector3d(g[3 * a], g[3 * a + 1], g[3 * a + 2]);
        if (want_K && alpha > 0)
          for (int a = 0; a < NPE; ++a)
            for (int b = 0; b < NPE; ++b)
              K.template block<3, 3>(3 * a, 3 * b) += (alpha * V * d2Ue) * Eigen::Vector3d(g[3 * a], g[3 * a + 1], g[3 * a + 2]) *
                                                      Eigen::Vector3d(g[3 * b], g[3 * b + 1], g[3 * b + 2]).transpose();
      } else {
        const Eigen::Matrix3d H = F.inverse().transpose();
        Eigen::Matrix<double, 3, NPE> h;
        for (int a = 0; a < NPE; ++a) h.col(a) = H * Eigen::Vector3d(g[3 * a], g[3 * a + 1], g[3 * a + 2]);
        for (int a = 0; a < NPE; ++a) f.template segment<3>(3 * a) += V * pe * detF * h.col(a);
        if (want_K)
          for (int a = 0; a < NPE; ++a)
            for (int b = 0; b < NPE; ++b) {
              K.template block<3, 3>(3 * a, 3 * b) +=
                  (V * pe * detF) * (h.col(a) * h.col(b).transpose() - h.col(b) * h.col(a).transpose());
              if (alpha > 0)
                K.template block<3, 3>(3 * a, 3 * b) += (alpha * V * d2Ue * detF * detF) * h.col(a) * h.col(b).transpose();
            }
      }
    }
  }
  return true;
}

// Node-level and dof-level patterns from per-node lists of rows a ≤ b (consumed).
SparsePattern build_pattern(std::vector<std::vector<int>>& adjacency) {
  SparsePattern P;
  const int nn = static_cast<int>(adjacency.size());
  P.dofs = 3 * nn;
  P.node_ptr.assign(1, 0);
  for (int b = 0; b < nn; ++b) {
    auto& rows = adjacency[b];
    rows.push_back(b);
    std::sort(rows.begin(), rows.end());
    rows.erase(std::unique(rows.begin(), rows.end()), rows.end());
    P.node_rows.insert(P.node_rows.end(), rows.begin(), rows.end());
    P.node_ptr.push_back(static_cast<int>(P.node_rows.size()));
    std::vector<int>().swap(rows);
  }
  P.colptr.assign(1, 0);
  for (int b = 0; b < nn; ++b) {
    const int m = P.node_ptr[b + 1] - P.node_ptr[b];
    for (int j = 0; j < 3; ++j) {
      for (int k = 0; k < m - 1; ++k) {
        const int a = P.node_rows[P.node_ptr[b] + k];
        for (int i = 0; i < 3; ++i) P.rowind.push_back(3 * a + i);
      }
      for (int i = 0; i <= j; ++i) P.rowind.push_back(3 * b + i);
      P.colptr.push_back(static_cast<int>(P.rowind.size()));
    }
  }
  return P;
}

}  // namespace

Assembler::Assembler(const FeModel& model) : model_(model) {
  const std::size_t ne = model.element_count();
  const int nn = static_cast<int>(model.node_count());
  npe_ = model.nodes_per_element;
  anp_ = model.element == ElementType::Tet4LockingFree;
  reg::require(!(anp_ && npe_ != 4), "tet4-locking-free needs 4-node tetrahedra");
  // Quadrature data.
  std::vector<QuadraturePoint> qp;
  std::vector<Eigen::Vector3d> X(npe_);
  nq_ = npe_ == 4 ? 1 : model.tet10_quadrature_points;
  grad_.resize(ne * nq_ * npe_ * 3);
  weight_.resize(ne * nq_);
  shape_.resize(ne * nq_ * npe_);
  body_.resize(ne * 3);
  f_ext_ = Eigen::VectorXd::Zero(3 * nn);
  for (std::size_t e = 0; e < ne; ++e) {
    for (int a = 0; a < npe_; ++a) X[a] = model.nodes[model.node_of(e, a)];
    if (!tet_quadrature(X, qp, 0.0, nq_ == 1 ? 4 : nq_))
      reg::fail("tetrahedron " + std::to_string(e) + " is inverted or degenerate in the reference configuration");
    const Material& mat = model.materials.at(model.element_material[e]);
    const Eigen::Vector3d b = 1e-3 * mat.density_kg_m3 * model.gravity_m_s2;  // Pa/mm
    for (int k = 0; k < 3; ++k) body_[3 * e + k] = b[k];
    for (int q = 0; q < nq_; ++q) {
      weight_[e * nq_ + q] = qp[q].weight_mm3;
      for (int a = 0; a < npe_; ++a) {
        shape_[(e * nq_ + q) * npe_ + a] = qp[q].N[a];
        for (int k = 0; k < 3; ++k) grad_[((e * nq_ + q) * npe_ + a) * 3 + k] = qp[q].grad[a][k];
        f_ext_.segment<3>(3 * model.node_of(e, a)) += qp[q].weight_mm3 * qp[q].N[a] * b;
      }
    }
  }
  for (const auto& [dof, force] : model.nodal_forces) f_ext_[dof] += force;

  // Element share of the volumetric energy per material (nodal-pressure stabilisation).
  material_alpha_.assign(model.materials.size(), 0.0);
  if (anp_) {
    reg::require(model.pressure_stabilisation >= 0 && std::isfinite(model.pressure_stabilisation),
                 "pressure_stabilisation must be a non-negative number");
    for (std::size_t m = 0; m < model.materials.size(); ++m) {
      const Material& mat = model.materials[m];
      const double bulk = mat.bulk_modulus_pa;  // the volumetric modulus (linear elastic too: λ + 2μ/3)
      material_alpha_[m] = bulk > 0 ? std::min(1.0, model.pressure_stabilisation * mat.shear_modulus_pa / bulk) : 0.0;
    }
  }

  // Averaged-nodal-pressure patches: one pressure node per (node, material).
  std::vector<std::vector<int>> adjacency(nn);
  auto add_pairs = [&](const std::vector<int>& nodes) {
    for (int a : nodes)
      for (int b : nodes)
        if (a <= b) adjacency[b].push_back(a);
  };
  std::vector<int> tmp;
  for (std::size_t e = 0; e < ne; ++e) {
    tmp.assign(model.connectivity.begin() + e * npe_, model.connectivity.begin() + (e + 1) * npe_);
    add_pairs(tmp);
  }
  std::vector<std::vector<int>> adjacency1;
  if (anp_) {
    adjacency1 = adjacency;
    std::vector<std::vector<std::pair<int, int>>> node_mats(nn);  // (material, pnode)
    element_pnode_.resize(ne * 4);
    for (std::size_t e = 0; e < ne; ++e) {
      const int mi = model.element_material[e];
      for (int a = 0; a < 4; ++a) {
        const int n = model.node_of(e, a);
        int p = -1;
        for (const auto& [m, pn] : node_mats[n])
          if (m == mi) p = pn;
        if (p < 0) {
          p = static_cast<int>(pnode_material_.size());
          node_mats[n].push_back({mi, p});
          pnode_material_.push_back(mi);
        }
        element_pnode_[e * 4 + a] = p;
      }
    }
    const int np = static_cast<int>(pnode_material_.size());
    pnode_volume_.assign(np, 0.0);
    std::vector<std::vector<int>> elems(np);
    for (std::size_t e = 0; e < ne; ++e)
      for (int a = 0; a < 4; ++a) {
        const int p = element_pnode_[e * 4 + a];
        elems[p].push_back(static_cast<int>(e));
        pnode_volume_[p] += weight_[e] / 4.0;
      }
    pnode_elem_ptr_.assign(1, 0);
    pnode_node_ptr_.assign(1, 0);
    for (int p = 0; p < np; ++p) {
      tmp.clear();
      for (int e : elems[p])
        for (int a = 0; a < 4; ++a) tmp.push_back(model.node_of(e, a));
      std::sort(tmp.begin(), tmp.end());
      tmp.erase(std::unique(tmp.begin(), tmp.end()), tmp.end());
      for (int e : elems[p]) {
        pnode_elems_.push_back(e);
        for (int a = 0; a < 4; ++a)
          pnode_local_.push_back(
              static_cast<int>(std::lower_bound(tmp.begin(), tmp.end(), model.node_of(e, a)) - tmp.begin()));
      }
      pnode_nodes_.insert(pnode_nodes_.end(), tmp.begin(), tmp.end());
      pnode_elem_ptr_.push_back(static_cast<int>(pnode_elems_.size()));
      pnode_node_ptr_.push_back(static_cast<int>(pnode_nodes_.size()));
      add_pairs(tmp);
    }
  }

  // Node-level and dof-level patterns: the full one and, with nodal pressure, the element one.
  pattern_ = build_pattern(adjacency);
  if (anp_) pattern1_ = build_pattern(adjacency1);

  // Element scatter map.
  for (int p = 0; p < npe_; ++p)
    for (int q = p; q < npe_; ++q) local_pairs_.push_back({p, q});
  pair_block_.resize(ne * local_pairs_.size());
  for (std::size_t e = 0; e < ne; ++e)
    for (std::size_t k = 0; k < local_pairs_.size(); ++k) {
      int a = model.node_of(e, local_pairs_[k].first), b = model.node_of(e, local_pairs_[k].second);
      if (a > b) std::swap(a, b);
      pair_block_[e * local_pairs_.size() + k] = pattern_.block(a, b);
      if (anp_) pair_block1_.push_back(pattern1_.block(a, b));
    }

  // Gather lists: each node's element corners, each column node's element pairs (the pair's
  // larger node), each node's pressure-node patches; all in increasing element / p order.
  {
    const int npairs = static_cast<int>(local_pairs_.size());
    node_slot_ptr_.assign(nn + 1, 0);
    col_pair_ptr_.assign(nn + 1, 0);
    for (std::size_t e = 0; e < ne; ++e) {
      for (int a = 0; a < npe_; ++a) ++node_slot_ptr_[model.node_of(e, a) + 1];
      for (int k = 0; k < npairs; ++k)
        ++col_pair_ptr_[std::max(model.node_of(e, local_pairs_[k].first), model.node_of(e, local_pairs_[k].second)) +
                        1];
    }
    for (int n = 0; n < nn; ++n) {
      node_slot_ptr_[n + 1] += node_slot_ptr_[n];
      col_pair_ptr_[n + 1] += col_pair_ptr_[n];
    }
    node_slot_.resize(node_slot_ptr_[nn]);
    col_pair_.resize(col_pair_ptr_[nn]);
    std::vector<int> f1(node_slot_ptr_.begin(), node_slot_ptr_.end() - 1), f2(col_pair_ptr_.begin(), col_pair_ptr_.end() - 1);
    for (std::size_t e = 0; e < ne; ++e) {
      for (int a = 0; a < npe_; ++a) node_slot_[f1[model.node_of(e, a)]++] = static_cast<int>(e * npe_ + a);
      for (int k = 0; k < npairs; ++k)
        col_pair_[f2[std::max(model.node_of(e, local_pairs_[k].first), model.node_of(e, local_pairs_[k].second))]++] =
            static_cast<int>(e * npairs + k);
    }
    if (anp_) {
      const int np = static_cast<int>(pnode_volume_.size());
      node_pn_ptr_.assign(nn + 1, 0);
      for (int q = 0; q < np; ++q)
        for (int k = pnode_node_ptr_[q]; k < pnode_node_ptr_[q + 1]; ++k) ++node_pn_ptr_[pnode_nodes_[k] + 1];
      for (int n = 0; n < nn; ++n) node_pn_ptr_[n + 1] += node_pn_ptr_[n];
      node_pn_.resize(node_pn_ptr_[nn]);
      std::vector<int> f3(node_pn_ptr_.begin(), node_pn_ptr_.end() - 1);
      for (int q = 0; q < np; ++q)
        for (int k = pnode_node_ptr_[q]; k < pnode_node_ptr_[q + 1]; ++k) node_pn_[f3[pnode_nodes_[k]]++] = q;
      Je_.resize(ne);
      pbar_.resize(ne);
      pU_.resize(np);
      pdU_.resize(np);
      pd2U_.resize(np);
      p_ok_.resize(np);
      gp_buf_.resize(3 * static_cast<std::size_t>(pnode_node_ptr_[np]));
    }
  }
  fe_buf_.resize(ne * npe_ * 3);
  elem_energy_.resize(ne);
  elem_minJ_.resize(ne);
  elem_ok_.resize(ne);

  constrained_.assign(3 * nn, 0);
  for (const auto& c : model.constraints) constrained_.at(c.dof) = 1;
}

Evaluation Assembler::evaluate(const Eigen::VectorXd& u, double lambda, Eigen::VectorXd* residual,
                               std::vector<double>* tangent) const {
  return evaluate_impl(u, lambda, residual, tangent, false, 1.0);
}

Evaluation Assembler::preconditioner(const Eigen::VectorXd& u, std::vector<double>& tangent,
                                     double volumetric_scale) const {
  return evaluate_impl(u, 0.0, nullptr, &tangent, anp_, volumetric_scale);
}

Evaluation Assembler::evaluate_impl(const Eigen::VectorXd& u, double lambda, Eigen::VectorXd* residual,
                                    std::vector<double>* tangent, bool element_volumetric,
                                    double volumetric_scale) const {
  const reg::Timer timer;
  struct Count {
    Counters& c;
    const reg::Timer& t;
    bool K;
    ~Count() { (K ? c.tangent_seconds : c.residual_seconds) += t.seconds(), ++(K ? c.tangents : c.residuals); }
  } count{counters_, timer, tangent != nullptr};
  Evaluation ev;
  const std::size_t ne = model_.element_count();
  const bool want_K = tangent != nullptr;
  if (residual) residual->setZero(pattern_.dofs);
  // element_volumetric (preconditioner of the nodal-pressure tangent): plain tet4 with the
  // bulk modulus scaled, element pattern.
  const bool anp = anp_ && !element_volumetric;
  const SparsePattern& P = element_volumetric ? pattern1_ : pattern_;
  const std::vector<int>& pair_block = element_volumetric ? pair_block1_ : pair_block_;
  std::vector<Material> scaled;
  if (element_volumetric) {
    scaled = model_.materials;
    for (auto& m : scaled) m.bulk_modulus_pa *= volumetric_scale;
  }
  const std::vector<Material>& materials = element_volumetric ? scaled : model_.materials;
  if (want_K) tangent->assign(P.nonzeros(), 0.0);
  if (want_K && ke_buf_.empty()) ke_buf_.resize(ne * local_pairs_.size() * 9);  // first tangent only
  const int nn = static_cast<int>(model_.node_count());
  const long nel = static_cast<long>(ne);

  // Averaged nodal pressure: element J, nodal J̄, U', U''.
  if (anp) {
#pragma omp parallel for schedule(static)
    for (long e = 0; e < nel; ++e) {
      const double* g = grad_.data() + e * 12;
      Eigen::Matrix3d F = Eigen::Matrix3d::Identity();
      for (int a = 0; a < 4; ++a)
        for (int J = 0; J < 3; ++J) F.col(J) += u.segment<3>(3 * model_.node_of(e, a)) * g[3 * a + J];
      const Material& mat = model_.materials[model_.element_material[e]];
      Je_[e] = mat.model == MaterialModel::LinearElastic ? F.trace() - 2.0 : F.determinant();
    }
    const int np = static_cast<int>(pnode_volume_.size());
#pragma omp parallel for schedule(static)
    for (int p = 0; p < np; ++p) {
      double s = 0;
      for (int k = pnode_elem_ptr_[p]; k < pnode_elem_ptr_[p + 1]; ++k)
        s += weight_[pnode_elems_[k]] / 4.0 * Je_[pnode_elems_[k]];
      const double Jbar = s / pnode_volume_[p];
      Material mat = model_.materials[pnode_material_[p]];
      if (mat.model == MaterialModel::LinearElastic) mat.volumetric = VolumetricForm::Quadratic;
      p_ok_[p] = volumetric_energy(mat, Jbar, pU_[p], pdU_[p], pd2U_[p]) &&
                 !(mat.model == MaterialModel::NeoHookean && !(Jbar > 0));
      const double keep = 1.0 - material_alpha_[pnode_material_[p]];  // the nodal share
      pU_[p] *= keep;
      pdU_[p] *= keep;
      pd2U_[p] *= keep;
    }
    for (int p = 0; p < np; ++p)
      if (!p_ok_[p]) {
        ev.ok = false;
        ev.bad_element = pnode_elems_[pnode_elem_ptr_[p]];
        return ev;
      }
#pragma omp parallel for schedule(static)
    for (long e = 0; e < nel; ++e) {
      double s = 0;
      for (int a = 0; a < 4; ++a) s += pdU_[element_pnode_[e * 4 + a]];
      pbar_[e] = s / 4.0;
    }
  }

  // Element kernels into the buffers: force with the body load, tangent blocks in node order.
  const std::size_t npairs = local_pairs_.size();
#pragma omp parallel for schedule(dynamic, 256)
  for (long e = 0; e < nel; ++e) {
    const Material& mat = materials[model_.element_material[e]];
    double W = 0, minJ = 1;
    bool ok;
    auto store = [&](auto& f, auto& K, int npe) {
      double* fe = fe_buf_.data() + static_cast<std::size_t>(e) * npe * 3;
      for (int a = 0; a < npe; ++a) {
        double Nw = 0;
        for (int q = 0; q < nq_; ++q) Nw += weight_[e * nq_ + q] * shape_[(e * nq_ + q) * npe_ + a];
        for (int k = 0; k < 3; ++k) fe[3 * a + k] = f[3 * a + k] - lambda * Nw * body_[3 * e + k];
      }
      if (want_K)
        for (std::size_t k = 0; k < npairs; ++k) {
          int p = local_pairs_[k].first, q = local_pairs_[k].second;
          if (model_.node_of(e, p) > model_.node_of(e, q)) std::swap(p, q);
          double* blk = ke_buf_.data() + (static_cast<std::size_t>(e) * npairs + k) * 9;
          for (int j = 0; j < 3; ++j)
            for (int i = 0; i < 3; ++i) blk[i + 3 * j] = K(3 * p + i, 3 * q + j);
        }
    };
    if (npe_ == 4) {
      Eigen::Vector3d ue[4];
      for (int a = 0; a < 4; ++a) ue[a] = u.segment<3>(3 * model_.node_of(e, a));
      Eigen::Matrix<double, 12, 1> f;
      Eigen::Matrix<double, 12, 12> K;
      ok = element_kernel<4>(mat, 1, grad_.data() + e * 12, weight_.data() + e, ue, anp, anp ? pbar_[e] : 0.0,
                             anp ? material_alpha_[model_.element_material[e]] : 0.0, want_K, W, f, K, minJ);
      if (ok) store(f, K, 4);
    } else {
      Eigen::Vector3d ue[10];
      for (int a = 0; a < 10; ++a) ue[a] = u.segment<3>(3 * model_.node_of(e, a));
      Eigen::Matrix<double, 30, 1> f;
      Eigen::Matrix<double, 30, 30> K;
      ok = element_kernel<10>(mat, nq_, grad_.data() + static_cast<std::size_t>(e) * nq_ * 30,
                              weight_.data() + static_cast<std::size_t>(e) * nq_, ue, false, 0.0, 0.0, want_K, W, f, K,
                              minJ);
      if (ok) store(f, K, 10);
    }
    elem_ok_[e] = ok;
    elem_energy_[e] = W;
    elem_minJ_[e] = minJ;
  }
  for (std::size_t e = 0; e < ne; ++e) {
    if (!elem_ok_[e]) {
      ev.ok = false;
      ev.bad_element = static_cast<int>(e);
      ev.min_J = std::min(ev.min_J, elem_minJ_[e]);
      return ev;
    }
    ev.energy += elem_energy_[e];
    ev.min_J = std::min(ev.min_J, elem_minJ_[e]);
  }

  // ∂J̄_p/∂x over each patch (tangent of the nodal volumetric energy).
  const int np = anp ? static_cast<int>(pnode_volume_.size()) : 0;
  if (anp && want_K) {
#pragma omp parallel for schedule(dynamic, 64)
    for (int p = 0; p < np; ++p) {
      const int n0 = pnode_node_ptr_[p], m = pnode_node_ptr_[p + 1] - n0;
      double* gp = gp_buf_.data() + 3 * static_cast<std::size_t>(n0);
      std::fill_n(gp, 3 * m, 0.0);
      for (int k = pnode_elem_ptr_[p]; k < pnode_elem_ptr_[p + 1]; ++k) {
        const int e = pnode_elems_[k];
        const double* g = grad_.data() + e * 12;
        const double s = weight_[e] / 4.0 / pnode_volume_[p];
        const Material& mat = model_.materials[model_.element_material[e]];
        Eigen::Matrix3d F = Eigen::Matrix3d::Identity();
        for (int a = 0; a < 4; ++a)
          for (int J = 0; J < 3; ++J) F.col(J) += u.segment<3>(3 * model_.node_of(e, a)) * g[3 * a + J];
        const bool lin = mat.model == MaterialModel::LinearElastic;
        const Eigen::Matrix3d H = lin ? Eigen::Matrix3d::Identity() : Eigen::Matrix3d(F.inverse().transpose());
        const double J = lin ? 1.0 : F.determinant();
        for (int a = 0; a < 4; ++a) {
          const Eigen::Vector3d v = (s * J) * (H * Eigen::Vector3d(g[3 * a], g[3 * a + 1], g[3 * a + 2]));
          double* t = gp + 3 * pnode_local_[4 * k + a];
          for (int i = 0; i < 3; ++i) t[i] += v[i];
        }
      }
    }
  }

  // Gathers, each node / column owned by one thread, contributions summed in a fixed order.
  if (residual) {
    double* r = residual->data();
#pragma omp parallel for schedule(static)
    for (int n = 0; n < nn; ++n)
      for (int k = node_slot_ptr_[n]; k < node_slot_ptr_[n + 1]; ++k) {
        const double* fe = fe_buf_.data() + 3 * static_cast<std::size_t>(node_slot_[k]);
        for (int i = 0; i < 3; ++i) r[3 * n + i] += fe[i];
      }
  }
  if (want_K) {
    double* values = tangent->data();
#pragma omp parallel for schedule(dynamic, 64)
    for (int b = 0; b < nn; ++b) {
      for (int k = col_pair_ptr_[b]; k < col_pair_ptr_[b + 1]; ++k) {
        const int slot = col_pair_[k];
        const int e = slot / static_cast<int>(npairs), pr = slot % static_cast<int>(npairs);
        const int a = std::min(model_.node_of(e, local_pairs_[pr].first), model_.node_of(e, local_pairs_[pr].second));
        const Eigen::Map<const Eigen::Matrix3d> blk(ke_buf_.data() + static_cast<std::size_t>(slot) * 9);
        scatter_block(P, values, a, b, pair_block[slot], blk);
      }
      if (!anp) continue;
      const int r0 = pattern_.node_ptr[b], r1 = pattern_.node_ptr[b + 1];
      for (int k = node_pn_ptr_[b]; k < node_pn_ptr_[b + 1]; ++k) {
        const int p = node_pn_[k];
        const int n0 = pnode_node_ptr_[p], m = pnode_node_ptr_[p + 1] - n0;
        const double c = pnode_volume_[p] * pd2U_[p];
        const double* gp = gp_buf_.data() + 3 * static_cast<std::size_t>(n0);
        const int jb = static_cast<int>(std::lower_bound(pnode_nodes_.begin() + n0, pnode_nodes_.begin() + n0 + m, b) -
                                        (pnode_nodes_.begin() + n0));
        const Eigen::Vector3d gb = c * Eigen::Vector3d(gp[3 * jb], gp[3 * jb + 1], gp[3 * jb + 2]);
        int row = r0;  // merge walk: patch nodes and column rows are both sorted
        for (int ia = 0; ia <= jb; ++ia) {
          const int a = pnode_nodes_[n0 + ia];
          while (row < r1 && pattern_.node_rows[row] < a) ++row;
          const Eigen::Matrix3d blk = Eigen::Vector3d(gp[3 * ia], gp[3 * ia + 1], gp[3 * ia + 2]) * gb.transpose();
          scatter_block(pattern_, values, a, b, row - r0, blk);
        }
      }
    }
  }

  if (anp)
    for (int p = 0; p < np; ++p) ev.energy += pnode_volume_[p] * pU_[p];
  if (residual) {
    for (const auto& [dof, force] : model_.nodal_forces) (*residual)[dof] -= lambda * force;
    ev.energy -= lambda * f_ext_.dot(u);
    if (!residual->allFinite()) {
      ev.ok = false;
      return ev;
    }
  } else {
    ev.energy -= lambda * f_ext_.dot(u);
  }
  if (!std::isfinite(ev.energy)) ev.ok = false;
  return ev;
}

void Assembler::apply_constraints(std::vector<double>* tangent, Eigen::VectorXd* residual,
                                  const SparsePattern* pattern) const {
  const SparsePattern& P = pattern ? *pattern : pattern_;
  if (residual)
    for (int d = 0; d < P.dofs; ++d)
      if (constrained_[d]) (*residual)[d] = 0;
  if (!tangent) return;
  auto& K = *tangent;
  for (int c = 0; c < P.dofs; ++c) {
    for (int k = P.colptr[c]; k < P.colptr[c + 1]; ++k) {
      const int r = P.rowind[k];
      if (r == c) {
        if (constrained_[c] && !(K[k] > 0)) K[k] = 1.0;
      } else if (constrained_[c] || constrained_[r]) {
        K[k] = 0;
      }
    }
  }
}

}  // namespace fem
