#include "fem/boundary/node_set.hpp"

#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <set>

#include "reg/core/error.hpp"

namespace fem {

namespace {
std::vector<int> finish(std::vector<int> v) {
  std::sort(v.begin(), v.end());
  v.erase(std::unique(v.begin(), v.end()), v.end());
  return v;
}
const reg::TetMesh::Surface& find_surface(const reg::TetMesh& mesh, const std::string& name) {
  std::string names;
  for (const auto& s : mesh.surfaces) {
    if (s.name == name) return s;
    names += (names.empty() ? "" : ", ") + s.name;
  }
  reg::fail("surface \"" + name + "\" is not in the mesh (its named surfaces: " + (names.empty() ? "none" : names) +
            ")");
}
}  // namespace

std::vector<int> nodes_on_plane(const FeModel& m, const Eigen::Vector3d& p, const Eigen::Vector3d& normal, double tol) {
  reg::require(normal.norm() > 0, "plane normal must be non-zero");
  const Eigen::Vector3d n = normal.normalized();
  std::vector<int> out;
  for (std::size_t i = 0; i < m.nodes.size(); ++i)
    if (std::abs((m.nodes[i] - p).dot(n)) <= tol) out.push_back(static_cast<int>(i));
  return out;
}

std::vector<int> nodes_in_box(const FeModel& m, const Eigen::Vector3d& lo, const Eigen::Vector3d& hi, double tol) {
  std::vector<int> out;
  for (std::size_t i = 0; i < m.nodes.size(); ++i)
    if ((m.nodes[i].array() >= lo.array() - tol).all() && (m.nodes[i].array() <= hi.array() + tol).all())
      out.push_back(static_cast<int>(i));
  return out;
}

std::vector<int> nodes_with_label(const FeModel& m, int label) {
  std::vector<int> out;
  for (std::size_t e = 0; e < m.element_count(); ++e)
    if (m.element_label[e] == label)
      for (int a = 0; a < m.nodes_per_element; ++a) out.push_back(m.node_of(e, a));
  return finish(out);
}

std::map<std::pair<int, int>, int> edge_midpoints(const FeModel& m) {
  std::map<std::pair<int, int>, int> mid;
  if (m.nodes_per_element != 10) return mid;
  static const int edge[6][2] = {{0, 1}, {1, 2}, {0, 2}, {0, 3}, {1, 3}, {2, 3}};
  for (std::size_t e = 0; e < m.element_count(); ++e)
    for (int k = 0; k < 6; ++k)
      mid[std::minmax(m.node_of(e, edge[k][0]), m.node_of(e, edge[k][1]))] = m.node_of(e, 4 + k);
  return mid;
}

std::vector<int> with_edge_midpoints(const FeModel& m, std::vector<int> nodes) {
  if (m.nodes_per_element != 10) return finish(std::move(nodes));
  std::vector<char> in(m.nodes.size(), 0);
  for (int n : nodes) in.at(n) = 1;
  for (const auto& [edge, mid] : edge_midpoints(m))
    if (in[edge.first] && in[edge.second]) nodes.push_back(mid);
  return finish(std::move(nodes));
}

std::vector<int> nodes_of_surface(const FeModel& m, const reg::TetMesh& mesh, const std::string& name) {
  const auto& s = find_surface(mesh, name);
  std::vector<int> out;
  const auto mid = edge_midpoints(m);
  for (const auto& t : s.triangles)
    for (int k = 0; k < 3; ++k) {
      out.push_back(t[k]);
      if (!mid.empty()) {
        auto it = mid.find(std::minmax(t[k], t[(k + 1) % 3]));
        if (it != mid.end()) out.push_back(it->second);
      }
    }
  return finish(out);
}

double point_triangle_distance(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                               const Eigen::Vector3d& c) {
  // Ericson, Real-Time Collision Detection §5.1.5 (closest point on triangle).
  const Eigen::Vector3d ab = b - a, ac = c - a, ap = p - a;
  const double d1 = ab.dot(ap), d2 = ac.dot(ap);
  if (d1 <= 0 && d2 <= 0) return ap.norm();
  const Eigen::Vector3d bp = p - b;
  const double d3 = ab.dot(bp), d4 = ac.dot(bp);
  if (d3 >= 0 && d4 <= d3) return bp.norm();
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) return (p - (a + d1 / (d1 - d3) * ab)).norm();
  const Eigen::Vector3d cp = p - c;
  const double d5 = ab.dot(cp), d6 = ac.dot(cp);
  if (d6 >= 0 && d5 <= d6) return cp.norm();
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) return (p - (a + d2 / (d2 - d6) * ac)).norm();
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0)
    return (p - (b + (d4 - d3) / ((d4 - d3) + (d5 - d6)) * (c - b))).norm();
  const double denom = 1.0 / (va + vb + vc);
  return (p - (a + ab * (vb * denom) + ac * (vc * denom))).norm();
}

std::vector<int> nodes_near_surface(const FeModel& m, const reg::TetMesh& mesh, const std::string& name,
                                    double max_mm) {
  const auto& s = find_surface(mesh, name);
  std::vector<int> out;
  std::vector<Eigen::Vector3d> lo(s.triangles.size()), hi(s.triangles.size());
  for (std::size_t t = 0; t < s.triangles.size(); ++t) {
    const auto& tri = s.triangles[t];
    lo[t] = mesh.nodes[tri[0]].cwiseMin(mesh.nodes[tri[1]]).cwiseMin(mesh.nodes[tri[2]]).array() - max_mm;
    hi[t] = mesh.nodes[tri[0]].cwiseMax(mesh.nodes[tri[1]]).cwiseMax(mesh.nodes[tri[2]]).array() + max_mm;
  }
  std::vector<char> hit(m.nodes.size(), 0);
#pragma omp parallel for schedule(dynamic, 256)
  for (long i = 0; i < static_cast<long>(m.nodes.size()); ++i) {
    const Eigen::Vector3d& p = m.nodes[i];
    for (std::size_t t = 0; t < s.triangles.size(); ++t) {
      if ((p.array() < lo[t].array()).any() || (p.array() > hi[t].array()).any()) continue;
      const auto& tri = s.triangles[t];
      if (point_triangle_distance(p, mesh.nodes[tri[0]], mesh.nodes[tri[1]], mesh.nodes[tri[2]]) <= max_mm) {
        hit[i] = 1;
        break;
      }
    }
  }
  for (std::size_t i = 0; i < hit.size(); ++i)
    if (hit[i]) out.push_back(static_cast<int>(i));
  return out;
}

namespace {
// Boundary faces of the model's corner mesh, outward (positively oriented tets).
std::vector<Eigen::Vector3i> boundary_faces(const FeModel& m) {
  static const int local[4][3] = {{0, 2, 1}, {0, 1, 3}, {1, 2, 3}, {0, 3, 2}};
  std::map<std::array<int, 3>, std::pair<int, Eigen::Vector3i>> faces;
  for (std::size_t e = 0; e < m.element_count(); ++e)
    for (const auto& f : local) {
      Eigen::Vector3i tri(m.node_of(e, f[0]), m.node_of(e, f[1]), m.node_of(e, f[2]));
      std::array<int, 3> key{tri[0], tri[1], tri[2]};
      std::sort(key.begin(), key.end());
      auto [it, inserted] = faces.emplace(key, std::make_pair(1, tri));
      if (!inserted) ++it->second.first;
    }
  std::vector<Eigen::Vector3i> out;
  for (const auto& [k, v] : faces)
    if (v.first == 1) out.push_back(v.second);
  return out;
}
}  // namespace

std::vector<int> boundary_nodes(const FeModel& m) {
  std::vector<int> out;
  const auto mid = edge_midpoints(m);
  for (const auto& t : boundary_faces(m))
    for (int k = 0; k < 3; ++k) {
      out.push_back(t[k]);
      if (!mid.empty()) out.push_back(mid.at(std::minmax(t[k], t[(k + 1) % 3])));
    }
  return finish(out);
}

std::vector<Eigen::Vector3i> boundary_faces_within(const FeModel& m, const std::vector<int>& nodes) {
  std::vector<char> in(m.nodes.size(), 0);
  for (int n : nodes) in.at(n) = 1;
  std::vector<Eigen::Vector3i> out;
  for (const auto& t : boundary_faces(m))
    if (in[t[0]] && in[t[1]] && in[t[2]]) out.push_back(t);
  return out;
}

}  // namespace fem
