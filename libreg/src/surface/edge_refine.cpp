#include "reg/surface/edge_refine.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <queue>
#include <tuple>
#include <unordered_map>

#include "reg/core/error.hpp"
#include "reg/core/timer.hpp"

namespace reg {
namespace {

std::uint64_t edge_key(int a, int b) {
  const auto lo = static_cast<std::uint64_t>(std::min(a, b)), hi = static_cast<std::uint64_t>(std::max(a, b));
  return (lo << 32) | hi;
}

}  // namespace

EdgeRefineResult refine_long_edges(const TriangleMesh& mesh, const EdgeRefineParams& params) {
  Timer timer;
  validate_mesh(mesh, "edge refinement surface");
  require(std::isfinite(params.max_edge_mm) && params.max_edge_mm > 0, "edge refinement: --max-edge must be > 0 mm");
  EdgeRefineResult out;
  out.mesh = mesh;
  auto& V = out.mesh.vertices;
  auto& F = out.mesh.faces;
  // Edge → incident faces (≤ 2 on a manifold surface).
  std::unordered_map<std::uint64_t, std::vector<int>> edges;
  edges.reserve(F.size() * 2);
  for (std::size_t f = 0; f < F.size(); ++f)
    for (int k = 0; k < 3; ++k) {
      const int a = F[f][k], b = F[f][(k + 1) % 3];
      require(a != b, "edge refinement: face " + std::to_string(f) + " repeats a vertex");
      auto& list = edges[edge_key(a, b)];
      list.push_back(static_cast<int>(f));
      require(list.size() <= 2, "edge refinement: edge (" + std::to_string(a) + ", " + std::to_string(b) +
                                    ") has more than two faces (non-manifold surface)");
    }
  // Max-heap of (length, a, b); stale entries (edges already split) are skipped on pop.
  using Item = std::tuple<double, int, int>;
  std::priority_queue<Item> heap;
  auto push = [&](int a, int b) {
    const double len = (V[static_cast<std::size_t>(a)] - V[static_cast<std::size_t>(b)]).norm();
    out.longest_edge_after_mm = std::max(out.longest_edge_after_mm, len);
    if (len > params.max_edge_mm) heap.emplace(len, std::min(a, b), std::max(a, b));
  };
  for (const auto& [key, faces] : edges) {
    (void)faces;
    push(static_cast<int>(key >> 32), static_cast<int>(key & 0xffffffffu));
  }
  out.longest_edge_before_mm = out.longest_edge_after_mm;
  bool capped = false;
  while (!heap.empty()) {
    const auto [len, a, b] = heap.top();
    heap.pop();
    (void)len;
    const auto it = edges.find(edge_key(a, b));
    if (it == edges.end()) continue;   // stale
    if (V.size() >= params.max_vertices) {
      capped = true;
      break;
    }
    const std::vector<int> faces = it->second;
    edges.erase(it);
    const int m = static_cast<int>(V.size());
    V.push_back(0.5 * (V[static_cast<std::size_t>(a)] + V[static_cast<std::size_t>(b)]));
    std::vector<int> low, high;   // faces on (a,m) and (m,b)
    for (int f : faces) {
      Eigen::Vector3i& t = F[static_cast<std::size_t>(f)];
      int k = 0;   // rotate so that the split edge is (t[k], t[k+1])
      while (!((t[k] == a && t[(k + 1) % 3] == b) || (t[k] == b && t[(k + 1) % 3] == a))) ++k;
      const int x = t[k], y = t[(k + 1) % 3], z = t[(k + 2) % 3];
      const int g = static_cast<int>(F.size());
      t = Eigen::Vector3i(x, m, z);
      F.emplace_back(m, y, z);
      // Edge (y,z) now belongs to g instead of f.
      for (int& ff : edges[edge_key(y, z)])
        if (ff == f) ff = g;
      edges[edge_key(m, z)] = {f, g};
      (x == a ? low : high).push_back(f);
      (y == a ? low : high).push_back(g);
      push(m, z);
    }
    edges[edge_key(a, m)] = low;
    edges[edge_key(m, b)] = high;
    push(a, m);
    push(m, b);
    ++out.splits;
  }
  out.longest_edge_after_mm = 0;
  for (const auto& [key, faces] : edges) {
    (void)faces;
    const int a = static_cast<int>(key >> 32), b = static_cast<int>(key & 0xffffffffu);
    out.longest_edge_after_mm = std::max(out.longest_edge_after_mm, (V[static_cast<std::size_t>(a)] - V[static_cast<std::size_t>(b)]).norm());
  }
  out.report.filter = "edge-refine";
  out.report.converged = !capped && out.longest_edge_after_mm <= params.max_edge_mm;
  out.report.iterations = static_cast<int>(out.splits);
  out.report.residual = out.longest_edge_after_mm;
  out.report.seconds = timer.seconds();
  out.report.details = {{"max_edge_mm", params.max_edge_mm},
                        {"splits", out.splits},
                        {"vertices_before", mesh.vertices.size()},
                        {"vertices_after", V.size()},
                        {"faces_before", mesh.faces.size()},
                        {"faces_after", F.size()},
                        {"longest_edge_before_mm", out.longest_edge_before_mm},
                        {"longest_edge_after_mm", out.longest_edge_after_mm},
                        {"capped", capped},
                        {"residual_units", "longest edge after refinement, mm"}};
  return out;
}

}  // namespace reg
