#include "reg/surface/nonrigid_icp.hpp"

#include <Eigen/Geometry>
#include <Eigen/IterativeLinearSolvers>
#include <Eigen/LU>
#include <array>
#include <cmath>
#include <ctime>
#include <map>
#include <nanoflann.hpp>
#include <set>

#include "reg/core/error.hpp"
#include "reg/core/timer.hpp"
#include "reg/surface/mesh_ops.hpp"
#include "reg/surface/sparse_cholesky.hpp"

namespace reg {

namespace {
// Process CPU time (all threads), s: phase figures that a loaded machine does not distort.
double cpu_now() {
  timespec t{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
}

struct NodeCloud {
  const std::vector<Eigen::Vector3d>* v;
  std::size_t kdtree_get_point_count() const { return v->size(); }
  double kdtree_get_pt(std::size_t i, std::size_t d) const { return (*v)[i][static_cast<long>(d)]; }
  template <class B>
  bool kdtree_get_bbox(B&) const { return false; }
};
}  // namespace

NicpResult nonrigid_icp(const TriangleMesh& source_mm, const TriangleMesh& target_mm,
                        const std::vector<NicpLandmark>& landmarks, const NicpParams& P, Progress& progress) {
  Timer timer;
  const double cpu_start = cpu_now();
  validate_mesh(source_mm, "NICP source surface");
  validate_mesh(target_mm, "NICP target surface");
  require(!P.stiffness.empty(), "NICP: empty stiffness schedule");
  for (double a : P.stiffness) require(std::isfinite(a) && a > 0, "NICP: stiffness values must be > 0");
  require(P.max_inner_iterations >= 1, "NICP: max_inner_iterations must be >= 1");
  const long n = static_cast<long>(source_mm.vertices.size());
  for (const auto& l : landmarks)
    require(l.source_vertex >= 0 && l.source_vertex < n && l.target.allFinite(),
            "NICP: landmark vertex " + std::to_string(l.source_vertex) + " out of range or target not finite");

  // Normalise: centroid and RMS radius of the source.
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();
  for (const auto& v : source_mm.vertices) centre += v / static_cast<double>(n);
  double scale = 0;
  for (const auto& v : source_mm.vertices) scale += (v - centre).squaredNorm() / static_cast<double>(n);
  scale = std::sqrt(scale);
  require(scale > 0, "NICP: the source surface has no extent");
  auto norm = [&](const Eigen::Vector3d& p) { return Eigen::Vector3d((p - centre) / scale); };
  TriangleMesh source = source_mm, target = target_mm;
  for (auto& v : source.vertices) v = norm(v);
  for (auto& v : target.vertices) v = norm(v);
  const SurfaceLocator locator(target, P.neighbours);
  const double max_d = P.max_distance_mm > 0 ? P.max_distance_mm / scale : std::numeric_limits<double>::infinity();
  const double cos_max = std::cos(std::min(P.max_normal_angle_deg, 180.0) * M_PI / 180.0);
  const bool check_normals = P.max_normal_angle_deg < 180.0;

  // Unknowns: one affine X_J (4×3) per NODE J. Per-vertex mode (n ≤ max_full_vertices):
  // the nodes are the vertices, vertex i uses X_i, and the stiffness runs over mesh edges
  // (Amberg's formulation exactly). Embedded mode (Sumner et al. 2007's deformation graph):
  // ~target_nodes nodes sampled on the source by voxel clustering; vertex i uses the
  // blend X(i) = Σ_a b_ia X_{J_a} of its K = 4 nearest nodes with b ∝ (1 − d_a/d_{K+1})²
  // (a partition of unity, so one affine for all nodes moves every vertex by it); the
  // stiffness runs over node pairs sharing a vertex, scaled by Σ_fine ℓ² / Σ_node ℓ² so
  // that it approximates the same Dirichlet energy as the fine mesh edges and the α
  // schedule keeps its meaning. The data and landmark terms stay on every vertex.
  constexpr int K = 4;
  const bool embedded = P.max_full_vertices > 0 && n > P.max_full_vertices;
  const auto mesh_edge_list = mesh_edges(source);
  long m = n;                                       // nodes
  std::vector<std::array<int, K>> vnode(static_cast<std::size_t>(n));
  std::vector<std::array<double, K>> vweight(static_cast<std::size_t>(n));
  std::vector<int> vcount(static_cast<std::size_t>(n), 1);
  std::vector<std::pair<int, int>> node_edges;      // (J, L), J < L
  double edge_scale = 1.0;
  if (!embedded) {
    for (long i = 0; i < n; ++i) {
      vnode[static_cast<std::size_t>(i)].fill(static_cast<int>(i));
      vweight[static_cast<std::size_t>(i)] = {1.0, 0.0, 0.0, 0.0};
    }
    node_edges = mesh_edge_list;
  } else {
    require(P.target_nodes >= K + 1, "NICP: target_nodes must be >= 5");
    double area = 0;
    for (const auto& f : source.faces)
      area += 0.5 * (source.vertices[f[1]] - source.vertices[f[0]]).cross(source.vertices[f[2]] - source.vertices[f[0]]).norm();
    double h = std::sqrt(std::max(area, 1e-12) / P.target_nodes);
    std::vector<int> nodes;
    for (int attempt = 0; attempt < 30; ++attempt) {
      // Voxel clustering: per occupied cell the vertex nearest the cell's vertex centroid.
      std::map<std::array<long, 3>, std::pair<Eigen::Vector3d, std::vector<int>>> cells;
      for (long i = 0; i < n; ++i) {
        const Eigen::Vector3d& v = source.vertices[static_cast<std::size_t>(i)];
        const std::array<long, 3> key{static_cast<long>(std::floor(v[0] / h)), static_cast<long>(std::floor(v[1] / h)),
                                      static_cast<long>(std::floor(v[2] / h))};
        auto& c = cells[key];
        if (c.second.empty()) c.first.setZero();
        c.first += v;
        c.second.push_back(static_cast<int>(i));
      }
      nodes.clear();
      for (auto& [key, c] : cells) {
        const Eigen::Vector3d centroid = c.first / static_cast<double>(c.second.size());
        int best = c.second.front();
        double bd = std::numeric_limits<double>::infinity();
        for (int i : c.second) {
          const double d = (source.vertices[static_cast<std::size_t>(i)] - centroid).squaredNorm();
          if (d < bd) bd = d, best = i;
        }
        nodes.push_back(best);
      }
      if (static_cast<double>(nodes.size()) <= 1.25 * P.target_nodes || static_cast<long>(nodes.size()) <= K + 1) break;
      h *= 1.1;
    }
    std::sort(nodes.begin(), nodes.end());
    m = static_cast<long>(nodes.size());
    require(m >= K + 1, "NICP: too few deformation nodes (the source surface is too small)");
    std::vector<Eigen::Vector3d> node_pos(static_cast<std::size_t>(m));
    for (long J = 0; J < m; ++J) node_pos[static_cast<std::size_t>(J)] = source.vertices[static_cast<std::size_t>(nodes[static_cast<std::size_t>(J)])];
    NodeCloud cloud{&node_pos};
    using Tree = nanoflann::KDTreeSingleIndexAdaptor<nanoflann::L2_Simple_Adaptor<double, NodeCloud>, NodeCloud, 3, std::size_t>;
    Tree tree(3, cloud, nanoflann::KDTreeSingleIndexAdaptorParams(16));
    tree.buildIndex();
#pragma omp parallel for schedule(static)
    for (long i = 0; i < n; ++i) {
      std::size_t idx[K + 1] = {};
      double d2[K + 1] = {};
      tree.knnSearch(source.vertices[static_cast<std::size_t>(i)].data(), K + 1, idx, d2);
      const double dmax = std::sqrt(d2[K]) * (1 + 1e-9) + 1e-12;
      double sum = 0;
      auto& nd = vnode[static_cast<std::size_t>(i)];
      auto& wt = vweight[static_cast<std::size_t>(i)];
      for (int a = 0; a < K; ++a) {
        nd[static_cast<std::size_t>(a)] = static_cast<int>(idx[a]);
        const double t = 1.0 - std::sqrt(d2[a]) / dmax;
        wt[static_cast<std::size_t>(a)] = t * t;
        sum += t * t;
      }
      for (int a = 0; a < K; ++a) wt[static_cast<std::size_t>(a)] /= sum;
      vcount[static_cast<std::size_t>(i)] = K;
    }
    std::set<std::pair<int, int>> pairs;
    for (long i = 0; i < n; ++i)
      for (int a = 0; a < K; ++a)
        for (int c = a + 1; c < K; ++c) {
          const int J = vnode[static_cast<std::size_t>(i)][static_cast<std::size_t>(a)],
                    L = vnode[static_cast<std::size_t>(i)][static_cast<std::size_t>(c)];
          if (J != L) pairs.insert({std::min(J, L), std::max(J, L)});
        }
    node_edges.assign(pairs.begin(), pairs.end());
    double fine = 0, coarse = 0;
    for (const auto& [a, b] : mesh_edge_list) fine += (source.vertices[static_cast<std::size_t>(a)] - source.vertices[static_cast<std::size_t>(b)]).squaredNorm();
    for (const auto& [a, b] : node_edges) coarse += (node_pos[static_cast<std::size_t>(a)] - node_pos[static_cast<std::size_t>(b)]).squaredNorm();
    edge_scale = coarse > 0 ? fine / coarse : 1.0;
  }
  std::vector<double> degree(static_cast<std::size_t>(m), 0.0);
  for (const auto& [a, b] : node_edges) {
    degree[static_cast<std::size_t>(a)] += edge_scale;
    degree[static_cast<std::size_t>(b)] += edge_scale;
  }
  const double g2[4] = {1, 1, 1, P.gamma * P.gamma};
  std::vector<double> lm_weight(static_cast<std::size_t>(n), 0.0);
  std::vector<Eigen::Vector3d> lm_target(static_cast<std::size_t>(n), Eigen::Vector3d::Zero());
  for (const auto& l : landmarks) {
    lm_weight[static_cast<std::size_t>(l.source_vertex)] += P.landmark_weight * P.landmark_weight;
    lm_target[static_cast<std::size_t>(l.source_vertex)] = norm(l.target);
  }
  const long N = 4 * m;

  // The normal matrix A(α, w) = α²·K_s + Σ_i (w_i + β²_i) (B_i ⊗ h_i)(B_i ⊗ h_i)ᵀ + ridge
  // has the same pattern for every α and w: 4×4 blocks for every node and node pair coupled
  // by a vertex or an edge. Lower triangle only (what the Cholesky reads). Built once; each
  // iteration accumulates the blocks and rewrites the values in place.
  std::vector<std::pair<int, int>> blocks;          // (row node ≥ col node)
  for (long J = 0; J < m; ++J) blocks.push_back({static_cast<int>(J), static_cast<int>(J)});
  for (const auto& [a, b] : node_edges) blocks.push_back({b, a});
  std::sort(blocks.begin(), blocks.end(), [](const auto& x, const auto& y) { return x.second != y.second ? x.second < y.second : x.first < y.first; });
  auto block_id = [&](int J, int L) {
    const std::pair<int, int> key{std::max(J, L), std::min(J, L)};
    const auto it = std::lower_bound(blocks.begin(), blocks.end(), key, [](const auto& x, const auto& y) {
      return x.second != y.second ? x.second < y.second : x.first < y.first;
    });
    return static_cast<int>(it - blocks.begin());
  };
  const std::size_t nb = blocks.size();
  std::vector<std::array<int, K * K>> vblock(static_cast<std::size_t>(n));   // block of node pair (a, c)
  for (long i = 0; i < n; ++i)
    for (int a = 0; a < vcount[static_cast<std::size_t>(i)]; ++a)
      for (int c = 0; c < vcount[static_cast<std::size_t>(i)]; ++c)
        vblock[static_cast<std::size_t>(i)][static_cast<std::size_t>(a * K + c)] =
            block_id(vnode[static_cast<std::size_t>(i)][static_cast<std::size_t>(a)], vnode[static_cast<std::size_t>(i)][static_cast<std::size_t>(c)]);
  Eigen::SparseMatrix<double> A(N, N);
  std::vector<std::array<int, 16>> block_pos(nb);   // value index of entry (r, c), −1 above the diagonal
  std::vector<double> kval;                          // α = 1 stiffness + ridge, aligned with A's values
  {
    std::vector<Eigen::Triplet<double>> trip;
    trip.reserve(16 * nb);
    for (const auto& [J, L] : blocks)
      for (int r = 0; r < 4; ++r)
        for (int c = 0; c < 4; ++c) {
          if (J == L && r < c) continue;
          double v = 0;
          if (r == c) v = J == L ? g2[r] * degree[static_cast<std::size_t>(J)] + 1e-9 : -edge_scale * g2[r];
          trip.emplace_back(4 * J + r, 4 * L + c, v);
        }
    A.setFromTriplets(trip.begin(), trip.end());
    A.makeCompressed();
    kval.assign(A.valuePtr(), A.valuePtr() + A.nonZeros());
    const int* outer = A.outerIndexPtr();
    const int* inner = A.innerIndexPtr();
    for (std::size_t b = 0; b < nb; ++b) {
      const auto [J, L] = blocks[b];
      for (int r = 0; r < 4; ++r)
        for (int c = 0; c < 4; ++c) {
          int pos = -1;
          if (!(J == L && r < c)) {
            const int col = 4 * L + c, row = 4 * J + r;
            const int* it = std::lower_bound(inner + outer[col], inner + outer[col + 1], row);
            pos = static_cast<int>(it - inner);
          }
          block_pos[b][static_cast<std::size_t>(4 * r + c)] = pos;
        }
    }
  }
  // f(iv, wd, h) for every vertex iv with a data (wv) or landmark weight, wd their sum,
  // h = (v, 1) its homogeneous source position. Serial: a fixed summation order.
  auto for_each_weighted = [&](const std::vector<double>& wv, auto&& f) {
    for (std::size_t iv = 0; iv < static_cast<std::size_t>(n); ++iv) {
      const double wd = wv[iv] + lm_weight[iv];
      if (wd == 0) continue;
      const Eigen::Vector3d& v = source.vertices[iv];
      f(iv, wd, Eigen::Vector4d(v[0], v[1], v[2], 1.0));
    }
  };
  std::vector<Eigen::Matrix4d> acc(nb);
  auto assemble = [&](double alpha, const std::vector<double>& wv) {
    const double a2 = alpha * alpha;
    for (auto& b : acc) b.setZero();
    for_each_weighted(wv, [&](std::size_t iv, double wd, const Eigen::Vector4d& h) {
      const Eigen::Matrix4d hh = wd * h * h.transpose();
      for (int a = 0; a < vcount[iv]; ++a)
        for (int c = 0; c < vcount[iv]; ++c) {
          const int J = vnode[iv][static_cast<std::size_t>(a)], L = vnode[iv][static_cast<std::size_t>(c)];
          if (J < L) continue;   // the lower block; (J, L) and (L, J) give the same symmetric hh
          acc[static_cast<std::size_t>(vblock[iv][static_cast<std::size_t>(a * K + c)])] +=
              (vweight[iv][static_cast<std::size_t>(a)] * vweight[iv][static_cast<std::size_t>(c)]) * hh;
        }
    });
    double* val = A.valuePtr();
    for (long k = 0; k < A.nonZeros(); ++k) val[k] = a2 * kval[static_cast<std::size_t>(k)];
#pragma omp parallel for schedule(static)
    for (long b = 0; b < static_cast<long>(nb); ++b)
      for (int e = 0; e < 16; ++e) {
        const int pos = block_pos[static_cast<std::size_t>(b)][static_cast<std::size_t>(e)];
        if (pos >= 0) val[pos] += acc[static_cast<std::size_t>(b)](e / 4, e % 4);
      }
  };

  // X starts at the identity affine per node.
  Eigen::MatrixXd X = Eigen::MatrixXd::Zero(N, 3);
  for (long J = 0; J < m; ++J) X.block<3, 3>(4 * J, 0).setIdentity();
  auto positions = [&](const Eigen::MatrixXd& Xm) {
    std::vector<Eigen::Vector3d> pos(static_cast<std::size_t>(n));
#pragma omp parallel for schedule(static)
    for (long i = 0; i < n; ++i) {
      const std::size_t iv = static_cast<std::size_t>(i);
      const Eigen::Vector3d& v = source.vertices[iv];
      const Eigen::Vector4d h(v[0], v[1], v[2], 1.0);
      Eigen::Vector3d p = Eigen::Vector3d::Zero();
      for (int a = 0; a < vcount[iv]; ++a)
        p += vweight[iv][static_cast<std::size_t>(a)] * (Xm.block<4, 3>(4 * vnode[iv][static_cast<std::size_t>(a)], 0).transpose() * h);
      pos[iv] = p;
    }
    return pos;
  };
  TriangleMesh current = source;
  std::vector<double> w(static_cast<std::size_t>(n), 0.0);
  std::vector<Eigen::Vector3d> U(static_cast<std::size_t>(n));
  std::vector<bool> valid(static_cast<std::size_t>(n), false);
  auto correspond = [&]() {
    const auto normals = vertex_normals(current);
#pragma omp parallel for schedule(static)
    for (long i = 0; i < n; ++i) {
      const auto hit = locator.closest(current.vertices[static_cast<std::size_t>(i)]);
      bool ok = hit.face >= 0 && hit.distance <= max_d;
      if (ok && P.reject_target_boundary && hit.on_boundary) ok = false;
      if (ok && check_normals && normals[static_cast<std::size_t>(i)].squaredNorm() > 0 &&
          normals[static_cast<std::size_t>(i)].dot(hit.normal) < cos_max)
        ok = false;
      U[static_cast<std::size_t>(i)] = hit.point;
      valid[static_cast<std::size_t>(i)] = ok;
      w[static_cast<std::size_t>(i)] = ok ? 1.0 : 0.0;
    }
  };

  // Direct: CHOLMOD supernodal, analysed once, refactored when α changes. Within a level
  // the weights change only where a correspondence is accepted or rejected anew: a
  // rank-k update A' = A + Σ Δw_i (e_i⊗h_i)(e_i⊗h_i)ᵀ of the factored A, solved exactly by
  // the Sherman–Morrison–Woodbury identity with k extra right-hand sides, up to
  // max_update_rank changes; more changes refactor.
  auto ridge_rhs = [&](double alpha) {   // the ridge 1e-9·α² pulls towards X_prev
    return Eigen::MatrixXd(1e-9 * alpha * alpha * X);
  };
  SparseCholesky chol;
  Eigen::ConjugateGradient<Eigen::SparseMatrix<double>, Eigen::Lower> cg;
  cg.setTolerance(P.cg_tolerance);
  cg.setMaxIterations(P.cg_max_iterations);
  const bool direct = P.solver != NicpSolver::ConjugateGradient;
  long cg_iterations = 0;
  double t_correspond = 0, t_solve = 0, t_factor = 0, c_correspond = 0, c_solve = 0, c_factor = 0;
  const double c_setup = cpu_now() - cpu_start;
  long factorisations = 0, low_rank_updates = 0, max_rank_used = 0;
  bool cg_converged = true;
  double factored_alpha = -1;
  std::vector<double> factored_w;
  int iterations = 0;
  bool converged_all = true;
  double last_motion = 0;
  nlohmann::json levels = nlohmann::json::array();
  for (std::size_t level = 0; level < P.stiffness.size(); ++level) {
    const double alpha = P.stiffness[level];
    bool converged = false;
    int inner = 0;
    for (; inner < P.max_inner_iterations; ++inner) {
      Timer tc;
      const double c0 = cpu_now();
      correspond();
      t_correspond += tc.seconds();
      const double c1 = cpu_now();
      c_correspond += c1 - c0;
      Timer ts;
      Eigen::MatrixXd b = ridge_rhs(alpha);
      for_each_weighted(w, [&](std::size_t iv, double, const Eigen::Vector4d& h) {
        const Eigen::RowVector3d rhs = w[iv] * U[iv].transpose() + lm_weight[iv] * lm_target[iv].transpose();
        const Eigen::Matrix<double, 4, 3> hr = h * rhs;
        for (int a = 0; a < vcount[iv]; ++a)
          b.block<4, 3>(4 * vnode[iv][static_cast<std::size_t>(a)], 0) += vweight[iv][static_cast<std::size_t>(a)] * hr;
      });
      Eigen::MatrixXd Xn;
      if (direct) {
        std::vector<long> changed;
        if (alpha == factored_alpha)
          for (long i = 0; i < n; ++i)
            if (w[static_cast<std::size_t>(i)] != factored_w[static_cast<std::size_t>(i)]) changed.push_back(i);
        if (alpha != factored_alpha || static_cast<long>(changed.size()) > P.max_update_rank) {
          Timer tf;
          const double f0 = cpu_now();
          assemble(alpha, w);
          if (!chol.factored()) chol.analyze(A);
          require(chol.factorize(A), "NICP: the normal equations could not be factored");
          t_factor += tf.seconds();
          c_factor += cpu_now() - f0;
          ++factorisations;
          factored_alpha = alpha;
          factored_w = w;
          changed.clear();
        }
        Xn = chol.solve(b);
        if (!changed.empty()) {
          // Woodbury: A'⁻¹b = A⁻¹b − Z (C⁻¹ + UᵀZ)⁻¹ Uᵀ A⁻¹b, Z = A⁻¹U, C = diag(Δw).
          const long k = static_cast<long>(changed.size());
          Eigen::MatrixXd Um = Eigen::MatrixXd::Zero(N, k);
          Eigen::VectorXd cinv(k);
          for (long j = 0; j < k; ++j) {
            const std::size_t i = static_cast<std::size_t>(changed[static_cast<std::size_t>(j)]);
            const Eigen::Vector3d& v = source.vertices[i];
            for (int a = 0; a < vcount[i]; ++a)
              Um.block<4, 1>(4 * vnode[i][static_cast<std::size_t>(a)], j) +=
                  vweight[i][static_cast<std::size_t>(a)] * Eigen::Vector4d(v[0], v[1], v[2], 1.0);
            cinv[j] = 1.0 / (w[i] - factored_w[i]);
          }
          const Eigen::MatrixXd Z = chol.solve(Um);
          Eigen::MatrixXd S = Um.transpose() * Z;
          S.diagonal() += cinv;
          Xn -= Z * S.partialPivLu().solve(Um.transpose() * Xn);
          ++low_rank_updates;
          max_rank_used = std::max(max_rank_used, k);
        }
      } else {
        assemble(alpha, w);
        cg.compute(A);
        Xn = cg.solveWithGuess(b, X);
        cg_iterations += static_cast<long>(cg.iterations());
        if (cg.info() != Eigen::Success) cg_converged = false;
      }
      require(Xn.allFinite(), "NICP: the solve produced non-finite values");
      t_solve += ts.seconds();
      c_solve += cpu_now() - c1;
      const auto before = positions(X);
      X = Xn;
      current.vertices = positions(X);
      double motion = 0;
      for (long i = 0; i < n; ++i) motion += (current.vertices[static_cast<std::size_t>(i)] - before[static_cast<std::size_t>(i)]).squaredNorm();
      last_motion = std::sqrt(motion / static_cast<double>(n)) * scale;
      ++iterations;
      if (last_motion < P.tolerance_mm) {
        converged = true;
        ++inner;
        break;
      }
    }
    converged_all = converged_all && converged;
    levels.push_back({{"stiffness", alpha}, {"iterations", inner}, {"rms_motion_mm", last_motion}, {"converged", converged}});
    progress.update(static_cast<double>(level + 1) / static_cast<double>(P.stiffness.size()), "nicp");
  }
  correspond();

  NicpResult out;
  out.deformed = source_mm;
  out.correspondence.resize(static_cast<std::size_t>(n));
  out.valid = valid;
  double sum = 0;
  std::size_t count = 0;
  for (long i = 0; i < n; ++i) {
    const std::size_t k = static_cast<std::size_t>(i);
    out.deformed.vertices[k] = centre + scale * current.vertices[k];
    out.correspondence[k] = centre + scale * U[k];
    if (valid[k]) {
      const double d = (out.deformed.vertices[k] - out.correspondence[k]).norm();
      sum += d;
      out.max_distance_mm = std::max(out.max_distance_mm, d);
      ++count;
    }
  }
  out.mean_distance_mm = count ? sum / static_cast<double>(count) : 0.0;
  out.valid_fraction = static_cast<double>(count) / static_cast<double>(n);
  out.report.filter = "nonrigid-icp";
  out.report.converged = converged_all && cg_converged;
  out.report.iterations = iterations;
  out.report.residual = out.mean_distance_mm;
  out.report.seconds = timer.seconds();
  out.report.details = {{"levels", levels},
                        {"vertices", n},
                        {"mode", embedded ? "embedded-nodes" : "per-vertex"},
                        {"nodes", m},
                        {"node_edges", node_edges.size()},
                        {"landmarks", landmarks.size()},
                        {"valid_fraction", out.valid_fraction},
                        {"mean_distance_mm", out.mean_distance_mm},
                        {"max_distance_mm", out.max_distance_mm},
                        {"normalisation_scale_mm", scale},
                        {"solver", direct ? chol.method() : std::string("conjugate-gradient")},
                        {"factorisations", factorisations},
                        {"low_rank_updates", low_rank_updates},
                        {"max_update_rank", max_rank_used},
                        {"factor_nonzeros", direct ? chol.factor_nonzeros() : 0L},
                        {"factor_seconds", t_factor},
                        {"cg_iterations", cg_iterations},
                        {"correspondence_seconds", t_correspond},
                        {"solve_seconds", t_solve},
                        {"cpu_seconds", {{"setup", c_setup}, {"correspondence", c_correspond}, {"assemble_factor", c_factor},
                                         {"assemble_solve", c_solve}, {"total", cpu_now() - cpu_start}}},
                        {"residual_units", "mean distance of deformed vertices to their valid correspondences, mm"}};
  return out;
}

}  // namespace reg
