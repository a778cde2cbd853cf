#include "reg/surface/mesh_ops.hpp"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <map>
#include <nanoflann.hpp>
#include <numeric>
#include <queue>

#include "reg/core/error.hpp"

namespace reg {

std::vector<std::pair<int, int>> mesh_edges(const TriangleMesh& mesh) {
  std::vector<std::pair<int, int>> e;
  e.reserve(mesh.faces.size() * 3);
  for (const auto& f : mesh.faces)
    for (int k = 0; k < 3; ++k) {
      const int a = f[k], b = f[(k + 1) % 3];
      if (a != b) e.emplace_back(std::min(a, b), std::max(a, b));
    }
  std::sort(e.begin(), e.end());
  e.erase(std::unique(e.begin(), e.end()), e.end());
  return e;
}

std::vector<Eigen::Vector3d> vertex_normals(const TriangleMesh& mesh) {
  std::vector<Eigen::Vector3d> n(mesh.vertices.size(), Eigen::Vector3d::Zero());
  for (const auto& f : mesh.faces) {
    const Eigen::Vector3d c = (mesh.vertices[f[1]] - mesh.vertices[f[0]]).cross(mesh.vertices[f[2]] - mesh.vertices[f[0]]);
    for (int k = 0; k < 3; ++k) n[f[k]] += c;   // |c| = 2·area: area weighting
  }
  for (auto& v : n) {
    const double l = v.norm();
    if (l > 0) v /= l;
  }
  return n;
}

std::vector<bool> boundary_vertices(const TriangleMesh& mesh) {
  std::map<std::pair<int, int>, int> count;
  for (const auto& f : mesh.faces)
    for (int k = 0; k < 3; ++k) {
      const int a = f[k], b = f[(k + 1) % 3];
      if (a != b) ++count[{std::min(a, b), std::max(a, b)}];
    }
  std::vector<bool> out(mesh.vertices.size(), false);
  for (const auto& [e, c] : count)
    if (c == 1) out[e.first] = out[e.second] = true;
  return out;
}

int vertex_components(const TriangleMesh& mesh, std::vector<int>& component) {
  const int n = static_cast<int>(mesh.vertices.size());
  std::vector<int> parent(n);
  std::iota(parent.begin(), parent.end(), 0);
  auto find = [&](int x) {
    while (parent[x] != x) x = parent[x] = parent[parent[x]];
    return x;
  };
  for (const auto& [a, b] : mesh_edges(mesh)) parent[find(a)] = find(b);
  component.assign(n, -1);
  std::map<int, int> ids;
  for (int i = 0; i < n; ++i) {
    const int r = find(i);
    auto it = ids.find(r);
    if (it == ids.end()) it = ids.emplace(r, static_cast<int>(ids.size())).first;
    component[i] = it->second;
  }
  return static_cast<int>(ids.size());
}

Eigen::SparseMatrix<double> cotangent_laplacian(const TriangleMesh& mesh, bool uniform, const CotangentOptions& o,
                                                CotangentStats* stats) {
  const int n = static_cast<int>(mesh.vertices.size());
  CotangentStats st;
  std::map<std::pair<int, int>, double> w;
  for (const auto& f : mesh.faces) {
    if (f[0] == f[1] || f[1] == f[2] || f[0] == f[2]) {
      ++st.skipped_faces;
      continue;
    }
    const Eigen::Vector3d& a = mesh.vertices[f[0]];
    const Eigen::Vector3d& b = mesh.vertices[f[1]];
    const Eigen::Vector3d& c = mesh.vertices[f[2]];
    const double area2 = (b - a).cross(c - a).norm();
    const double longest = std::max({(b - a).squaredNorm(), (c - b).squaredNorm(), (a - c).squaredNorm()});
    const bool degenerate = !(area2 > 2 * o.degenerate_area_ratio * longest);
    for (int k = 0; k < 3; ++k) {
      const int i = f[(k + 1) % 3], j = f[(k + 2) % 3];   // edge opposite corner k
      const auto key = std::make_pair(std::min(i, j), std::max(i, j));
      if (uniform) {
        w[key] = 1.0;
        continue;
      }
      double& wij = w[key];   // creates the edge even for a degenerate face (connectivity)
      if (degenerate) continue;
      const Eigen::Vector3d u = mesh.vertices[i] - mesh.vertices[f[k]];
      const Eigen::Vector3d v = mesh.vertices[j] - mesh.vertices[f[k]];
      double cot = u.dot(v) / area2;
      if (std::abs(cot) > o.cot_limit) {
        cot = std::copysign(o.cot_limit, cot);
        ++st.clamped_angles;
      }
      wij += 0.5 * cot;
    }
    if (degenerate) ++st.skipped_faces;
  }
  double mean = 0;
  for (const auto& [e, v] : w) mean += std::abs(v);
  mean = w.empty() ? 1.0 : mean / static_cast<double>(w.size());
  if (!(mean > 0)) mean = 1.0;
  const double floor_w = o.min_weight_fraction * mean;
  std::vector<Eigen::Triplet<double>> t;
  t.reserve(w.size() * 4);
  std::vector<double> diag(static_cast<std::size_t>(n), 0.0);
  for (auto [e, v] : w) {
    if (!uniform && v < floor_w) {
      v = floor_w;
      ++st.raised_weights;
    }
    t.emplace_back(e.first, e.second, -v);
    t.emplace_back(e.second, e.first, -v);
    diag[static_cast<std::size_t>(e.first)] += v;
    diag[static_cast<std::size_t>(e.second)] += v;
  }
  for (int i = 0; i < n; ++i) t.emplace_back(i, i, diag[static_cast<std::size_t>(i)]);
  Eigen::SparseMatrix<double> L(n, n);
  L.setFromTriplets(t.begin(), t.end());
  if (stats) *stats = st;
  return L;
}

Eigen::Vector3d closest_point_on_triangle(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                                          const Eigen::Vector3d& c, Eigen::Vector3d* bary) {
  auto out = [&](double u, double v, double w) {
    if (bary) *bary = Eigen::Vector3d(u, v, w);
    return Eigen::Vector3d(u * a + v * b + w * c);
  };
  const Eigen::Vector3d ab = b - a, ac = c - a, ap = p - a;
  const double d1 = ab.dot(ap), d2 = ac.dot(ap);
  if (d1 <= 0 && d2 <= 0) return out(1, 0, 0);
  const Eigen::Vector3d bp = p - b;
  const double d3 = ab.dot(bp), d4 = ac.dot(bp);
  if (d3 >= 0 && d4 <= d3) return out(0, 1, 0);
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) {
    const double v = d1 / (d1 - d3);
    return out(1 - v, v, 0);
  }
  const Eigen::Vector3d cp = p - c;
  const double d5 = ab.dot(cp), d6 = ac.dot(cp);
  if (d6 >= 0 && d5 <= d6) return out(0, 0, 1);
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) {
    const double w = d2 / (d2 - d6);
    return out(1 - w, 0, w);
  }
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) {
    const double w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
    return out(0, 1 - w, w);
  }
  const double denom = va + vb + vc;
  if (!(std::abs(denom) > 0)) return out(1, 0, 0);   // degenerate triangle: a corner
  const double v = vb / denom, w = vc / denom;
  return out(1 - v - w, v, w);
}

// ---- SurfaceLocator ----------------------------------------------------------------------

namespace {
struct VertexCloud {
  const std::vector<Eigen::Vector3d>* v;
  std::size_t kdtree_get_point_count() const { return v->size(); }
  double kdtree_get_pt(std::size_t i, std::size_t d) const { return (*v)[i][static_cast<long>(d)]; }
  template <class B>
  bool kdtree_get_bbox(B&) const { return false; }
};
using VertexTree = nanoflann::KDTreeSingleIndexAdaptor<nanoflann::L2_Simple_Adaptor<double, VertexCloud>, VertexCloud, 3>;
}  // namespace

struct SurfaceLocator::Impl {
  VertexCloud cloud;
  std::unique_ptr<VertexTree> tree;
  std::vector<std::vector<int>> vertex_faces;
  std::vector<std::array<bool, 3>> boundary_edge;   // per face: edge (k, k+1) is a boundary
  int k = 8;
};

SurfaceLocator::SurfaceLocator(const TriangleMesh& mesh, int neighbours) : impl_(std::make_unique<Impl>()), mesh_(mesh) {
  require(!mesh.vertices.empty() && !mesh.faces.empty(), "surface locator: empty surface");
  impl_->cloud.v = &mesh.vertices;
  impl_->tree = std::make_unique<VertexTree>(3, impl_->cloud, nanoflann::KDTreeSingleIndexAdaptorParams(16));
  impl_->tree->buildIndex();
  impl_->k = std::max(1, std::min<int>(neighbours, static_cast<int>(mesh.vertices.size())));
  impl_->vertex_faces.resize(mesh.vertices.size());
  std::map<std::pair<int, int>, int> count;
  for (std::size_t f = 0; f < mesh.faces.size(); ++f)
    for (int k = 0; k < 3; ++k) {
      impl_->vertex_faces[static_cast<std::size_t>(mesh.faces[f][k])].push_back(static_cast<int>(f));
      const int a = mesh.faces[f][k], b = mesh.faces[f][(k + 1) % 3];
      ++count[{std::min(a, b), std::max(a, b)}];
    }
  impl_->boundary_edge.resize(mesh.faces.size());
  for (std::size_t f = 0; f < mesh.faces.size(); ++f)
    for (int k = 0; k < 3; ++k) {
      const int a = mesh.faces[f][k], b = mesh.faces[f][(k + 1) % 3];
      impl_->boundary_edge[f][k] = count[{std::min(a, b), std::max(a, b)}] == 1;
    }
}

SurfaceLocator::~SurfaceLocator() = default;

int SurfaceLocator::nearest_vertex(const Eigen::Vector3d& p) const {
  std::size_t idx = 0;
  double d2 = 0;
  nanoflann::KNNResultSet<double> rs(1);
  rs.init(&idx, &d2);
  impl_->tree->findNeighbors(rs, p.data(), nanoflann::SearchParams());
  return static_cast<int>(idx);
}

SurfaceLocator::Hit SurfaceLocator::closest(const Eigen::Vector3d& p) const {
  const int k = impl_->k;
  constexpr int kStack = 32;
  std::size_t idx_stack[kStack];
  double d2_stack[kStack];
  std::vector<std::size_t> idx_heap;
  std::vector<double> d2_heap;
  std::size_t* idx = idx_stack;
  double* d2 = d2_stack;
  if (k > kStack) {
    idx_heap.resize(static_cast<std::size_t>(k));
    d2_heap.resize(static_cast<std::size_t>(k));
    idx = idx_heap.data();
    d2 = d2_heap.data();
  }
  nanoflann::KNNResultSet<double> rs(static_cast<std::size_t>(k));
  rs.init(idx, d2);
  impl_->tree->findNeighbors(rs, p.data(), nanoflann::SearchParams());
  Hit best;
  best.distance = std::numeric_limits<double>::infinity();
  double best_d2 = std::numeric_limits<double>::infinity();
  Eigen::Vector3d best_bary(1, 0, 0);
  // Faces around neighbouring vertices overlap: test each once (small linear set).
  constexpr int kSeen = 96;
  int seen[kSeen];
  int nseen = 0;
  for (std::size_t r = 0; r < rs.size(); ++r)
    for (int f : impl_->vertex_faces[idx[r]]) {
      bool dup = false;
      for (int s2 = 0; s2 < nseen && !dup; ++s2) dup = seen[s2] == f;
      if (dup) continue;
      if (nseen < kSeen) seen[nseen++] = f;
      const auto& t = mesh_.faces[static_cast<std::size_t>(f)];
      Eigen::Vector3d bary;
      const Eigen::Vector3d q = closest_point_on_triangle(p, mesh_.vertices[t[0]], mesh_.vertices[t[1]], mesh_.vertices[t[2]], &bary);
      const double d = (q - p).squaredNorm();
      if (d < best_d2) {
        best_d2 = d;
        best.point = q;
        best.face = f;
        best_bary = bary;
      }
    }
  if (best.face >= 0) best.distance = std::sqrt(best_d2);
  if (best.face < 0) {   // isolated vertices only
    const Eigen::Vector3d& v = mesh_.vertices[idx[0]];
    best.point = v;
    best.distance = (v - p).norm();
    best.normal.setZero();
    return best;
  }
  best.normal = mesh_.face_normal(static_cast<std::size_t>(best.face));
  // On a boundary edge: the barycentric coordinate of the opposite corner vanishes.
  const auto& be = impl_->boundary_edge[static_cast<std::size_t>(best.face)];
  const double tol = 1e-9;
  for (int e = 0; e < 3; ++e)
    if (be[e] && best_bary[(e + 2) % 3] < tol) best.on_boundary = true;
  return best;
}

// ---- synthetic surfaces --------------------------------------------------------------------

TriangleMesh make_icosphere(int subdivisions, double radius, const Eigen::Vector3d& centre) {
  const double t = (1.0 + std::sqrt(5.0)) / 2.0;
  TriangleMesh m;
  m.vertices = {{-1, t, 0}, {1, t, 0}, {-1, -t, 0}, {1, -t, 0}, {0, -1, t}, {0, 1, t},
                {0, -1, -t}, {0, 1, -t}, {t, 0, -1}, {t, 0, 1}, {-t, 0, -1}, {-t, 0, 1}};
  m.faces = {{0, 11, 5}, {0, 5, 1},  {0, 1, 7},   {0, 7, 10}, {0, 10, 11}, {1, 5, 9}, {5, 11, 4},
             {11, 10, 2}, {10, 7, 6}, {7, 1, 8},  {3, 9, 4},  {3, 4, 2},   {3, 2, 6}, {3, 6, 8},
             {3, 8, 9},  {4, 9, 5},  {2, 4, 11}, {6, 2, 10}, {8, 6, 7},   {9, 8, 1}};
  for (auto& v : m.vertices) v.normalize();
  for (int s = 0; s < subdivisions; ++s) {
    std::map<std::pair<int, int>, int> mid;
    auto midpoint = [&](int a, int b) {
      const auto key = std::make_pair(std::min(a, b), std::max(a, b));
      auto it = mid.find(key);
      if (it != mid.end()) return it->second;
      m.vertices.push_back((m.vertices[a] + m.vertices[b]).normalized());
      const int id = static_cast<int>(m.vertices.size() - 1);
      mid[key] = id;
      return id;
    };
    std::vector<Eigen::Vector3i> faces;
    for (const auto& f : m.faces) {
      const int a = midpoint(f[0], f[1]), b = midpoint(f[1], f[2]), c = midpoint(f[2], f[0]);
      faces.emplace_back(f[0], a, c);
      faces.emplace_back(f[1], b, a);
      faces.emplace_back(f[2], c, b);
      faces.emplace_back(a, b, c);
    }
    m.faces = std::move(faces);
  }
  for (auto& v : m.vertices) v = centre + radius * v;
  return m;
}

TriangleMesh make_hemisphere(int subdivisions, double radius, const Eigen::Vector3d& centre) {
  // Rings of 6r vertices at polar angle θ_r = (π/2)·r/R around the pole (0,0,1), R = 2^(s+1).
  const int R = 1 << std::max(0, subdivisions + 1);
  TriangleMesh m;
  m.vertices.push_back(centre + radius * Eigen::Vector3d(0, 0, 1));
  std::vector<int> first{0};
  for (int r = 1; r <= R; ++r) {
    first.push_back(static_cast<int>(m.vertices.size()));
    const double theta = 0.5 * M_PI * r / R;
    for (int k = 0; k < 6 * r; ++k) {
      const double phi = 2 * M_PI * k / (6 * r);
      m.vertices.push_back(centre + radius * Eigen::Vector3d(std::sin(theta) * std::cos(phi), std::sin(theta) * std::sin(phi), std::cos(theta)));
    }
  }
  for (int k = 0; k < 6; ++k) m.faces.emplace_back(0, 1 + k, 1 + (k + 1) % 6);
  for (int r = 2; r <= R; ++r) {
    // Merge walk between ring r−1 (6(r−1) vertices) and ring r (6r) by azimuth.
    const int na = 6 * (r - 1), nb = 6 * r;
    int ia = 0, ib = 0;
    while (ia < na || ib < nb) {
      const double next_a = static_cast<double>(ia + 1) / na, next_b = static_cast<double>(ib + 1) / nb;
      const int a0 = first[r - 1] + ia % na, b0 = first[r] + ib % nb;
      if (ib < nb && (ia >= na || next_b <= next_a)) {
        m.faces.emplace_back(a0, b0, first[r] + (ib + 1) % nb);
        ++ib;
      } else {
        m.faces.emplace_back(a0, b0, first[r - 1] + (ia + 1) % na);
        ++ia;
      }
    }
  }
  return m;
}

}  // namespace reg
