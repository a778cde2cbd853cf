#include "reg/sdf/isosurface.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <unordered_map>

#include <Eigen/LU>

#include "reg/core/error.hpp"
#include "reg/core/timer.hpp"

namespace reg {

namespace {

// Kuhn triangulation of the unit cube: for every permutation σ of the axes, the path
// 0 → e_σ0 → e_σ0+e_σ1 → (1,1,1). Corners are bit codes (x = 1, y = 2, z = 4). Each tet
// is listed positively oriented (det(b−a, c−a, d−a) > 0).
struct KuhnTets {
  std::array<std::array<int, 4>, 6> tets{};
  KuhnTets() {
    const int perms[6][3] = {{0, 1, 2}, {0, 2, 1}, {1, 0, 2}, {1, 2, 0}, {2, 0, 1}, {2, 1, 0}};
    const int parity[6] = {1, -1, -1, 1, 1, -1};
    for (int p = 0; p < 6; ++p) {
      const int a = 0, b = 1 << perms[p][0], c = b | (1 << perms[p][1]), d = 7;
      tets[p] = parity[p] > 0 ? std::array<int, 4>{a, b, c, d} : std::array<int, 4>{a, c, b, d};
    }
  }
};

// Even permutations of (0,1,2,3) that start with a given vertex.
constexpr int kLead[4][4] = {{0, 1, 2, 3}, {1, 0, 3, 2}, {2, 0, 1, 3}, {3, 0, 2, 1}};

int inversions(const int* p) {
  int n = 0;
  for (int i = 0; i < 4; ++i)
    for (int j = i + 1; j < 4; ++j) n += p[i] > p[j];
  return n;
}

}  // namespace

double taubin_smooth(TriangleMesh& mesh, int iterations, double lambda, double mu, bool preserve_volume) {
  require(iterations >= 0, "smoothing iterations must be ≥ 0");
  require(lambda > 0 && lambda < 1 && mu < -lambda, "Taubin smoothing needs 0 < λ < 1 and μ < −λ");
  if (iterations == 0 || mesh.faces.empty()) return 1.0;
  const std::size_t nv = mesh.vertices.size();
  // Unique neighbours per vertex (CSR), from the face edges.
  std::vector<std::pair<int, int>> edges;
  edges.reserve(6 * mesh.faces.size());
  for (const auto& t : mesh.faces)
    for (int e = 0; e < 3; ++e) {
      edges.emplace_back(t[e], t[(e + 1) % 3]);
      edges.emplace_back(t[(e + 1) % 3], t[e]);
    }
  std::sort(edges.begin(), edges.end());
  edges.erase(std::unique(edges.begin(), edges.end()), edges.end());
  std::vector<int> start(nv + 1, 0), nbr(edges.size());
  for (const auto& e : edges) ++start[e.first + 1];
  for (std::size_t v = 0; v < nv; ++v) start[v + 1] += start[v];
  for (std::size_t e = 0; e < edges.size(); ++e) nbr[e] = edges[e].second;

  const double volume0 = mesh.signed_volume();
  std::vector<Eigen::Vector3d> next(nv);
  auto step = [&](double w) {
#pragma omp parallel for schedule(static) if (nv > 20000)
    for (long v = 0; v < static_cast<long>(nv); ++v) {
      const int b = start[v], e = start[v + 1];
      if (e == b) {
        next[v] = mesh.vertices[v];
        continue;
      }
      Eigen::Vector3d mean = Eigen::Vector3d::Zero();
      for (int k = b; k < e; ++k) mean += mesh.vertices[nbr[k]];
      mean /= (e - b);
      next[v] = mesh.vertices[v] + w * (mean - mesh.vertices[v]);
    }
    mesh.vertices.swap(next);
  };
  for (int it = 0; it < iterations; ++it) {
    step(lambda);
    step(mu);
  }
  const double volume1 = mesh.signed_volume();
  if (!preserve_volume || volume1 == 0 || volume0 == 0) return volume0 != 0 ? volume1 / volume0 : 1.0;
  Eigen::Vector3d c = Eigen::Vector3d::Zero();
  for (const auto& v : mesh.vertices) c += v;
  c /= static_cast<double>(nv);
  const double s = std::cbrt(volume0 / volume1);
  for (auto& v : mesh.vertices) v = c + s * (v - c);
  return mesh.signed_volume() / volume0;
}

IsosurfaceResult extract_isosurface(const ImageF& image, const IsosurfaceParams& params, Progress& progress) {
  Timer timer;
  const Geometry& g = image.geometry;
  g.validate("image");
  require(image.voxels.size() == g.voxel_count(), "image: voxel count does not match its grid");
  require(std::isfinite(params.iso), "iso value must be finite");
  const int nx = g.size[0], ny = g.size[1], nz = g.size[2];
  // s > 0 inside, s ≤ 0 outside.
  const double sgn = params.inside_above ? 1.0 : -1.0;
  double smin = 0;
  for (std::size_t v = 0; v < image.voxels.size(); ++v) {
    if (!std::isfinite(image.voxels[v]))
      fail("image: voxel " + std::to_string(v) + " is not finite; cannot extract a surface");
    smin = std::min(smin, sgn * (image.voxels[v] - params.iso));
  }
  // Beyond the grid: as far outside as anything, or the given value (which must be outside).
  double s_border = std::min(smin, -1e-6);
  if (!std::isnan(params.border_value)) {
    s_border = sgn * (params.border_value - params.iso);
    require(s_border <= 0, "border value must lie outside the iso level");
  }
  auto s_at = [&](int i, int j, int k) -> double {
    if (i < 0 || j < 0 || k < 0 || i >= nx || j >= ny || k >= nz) return s_border;
    return sgn * (image.at(i, j, k) - params.iso);
  };
  const long px = nx + 2, py = ny + 2;
  auto lattice = [&](int i, int j, int k) -> long { return (i + 1) + px * ((j + 1) + py * static_cast<long>(k + 1)); };

  static const KuhnTets kuhn;
  IsosurfaceResult result;
  TriangleMesh& mesh = result.mesh;
  std::unordered_map<long, int> vertex_of_edge;
  std::vector<Eigen::Vector3d> index_pos;

  auto edge_vertex = [&](const std::array<int, 3>& P, int cP, int cQ, double sP, double sQ) -> int {
    // Lattice points P + corner offsets; the edge always runs from the componentwise lower
    // corner to the higher (Kuhn chains), so the key and the interpolation are canonical.
    if (cP > cQ) {
      std::swap(cP, cQ);
      std::swap(sP, sQ);
    }
    const std::array<int, 3> a{P[0] + (cP & 1), P[1] + ((cP >> 1) & 1), P[2] + ((cP >> 2) & 1)};
    const int delta = cQ & ~cP;  // the axes along which the edge runs (cQ ⊇ cP)
    const long key = lattice(a[0], a[1], a[2]) * 8 + delta;
    auto it = vertex_of_edge.find(key);
    if (it != vertex_of_edge.end()) return it->second;
    const double t = sP / (sP - sQ);
    const Eigen::Vector3d pa(a[0], a[1], a[2]);
    const Eigen::Vector3d d((delta & 1) ? 1.0 : 0.0, (delta & 2) ? 1.0 : 0.0, (delta & 4) ? 1.0 : 0.0);
    const int id = static_cast<int>(index_pos.size());
    index_pos.push_back(pa + t * d);
    vertex_of_edge.emplace(key, id);
    return id;
  };

  for (int k = -1; k < nz; ++k) {
    for (int j = -1; j < ny; ++j)
      for (int i = -1; i < nx; ++i) {
        double s[8];
        bool any_in = false, any_out = false;
        for (int c = 0; c < 8; ++c) {
          s[c] = s_at(i + (c & 1), j + ((c >> 1) & 1), k + ((c >> 2) & 1));
          (s[c] > 0 ? any_in : any_out) = true;
        }
        if (!any_in || !any_out) continue;
        const std::array<int, 3> P{i, j, k};
        for (const auto& tet : kuhn.tets) {
          int n_in = 0;
          for (int v = 0; v < 4; ++v) n_in += s[tet[v]] > 0;
          if (n_in == 0 || n_in == 4) continue;
          auto ev = [&](int x, int y) { return edge_vertex(P, tet[x], tet[y], s[tet[x]], s[tet[y]]); };
          if (n_in == 1 || n_in == 3) {
            // The lone vertex x (inside for n_in = 1, outside for 3), led by an even permutation.
            int x = 0;
            for (int v = 0; v < 4; ++v)
              if ((s[tet[v]] > 0) == (n_in == 1)) x = v;
            const int* p = kLead[x];
            const int a = ev(p[0], p[1]), b = ev(p[0], p[2]), c = ev(p[0], p[3]);
            if (n_in == 1) mesh.faces.emplace_back(a, b, c);
            else mesh.faces.emplace_back(a, c, b);
          } else {
            int p[4], in = 0, out = 2;
            for (int v = 0; v < 4; ++v) p[s[tet[v]] > 0 ? in++ : out++] = v;
            if (inversions(p) % 2 == 1) std::swap(p[2], p[3]);
            // (x, y) inside, (z, w) outside, even: quad x-z, x-w, y-w, y-z faces outwards.
            const int xz = ev(p[0], p[2]), xw = ev(p[0], p[3]), yw = ev(p[1], p[3]), yz = ev(p[1], p[2]);
            mesh.faces.emplace_back(xz, xw, yw);
            mesh.faces.emplace_back(xz, yw, yz);
          }
        }
      }
    if ((k & 15) == 0) progress.update(0.8 * (k + 1.0) / (nz + 1.0), "marching tetrahedra");
  }
  mesh.vertices.resize(index_pos.size());
  for (std::size_t v = 0; v < index_pos.size(); ++v) mesh.vertices[v] = g.to_world(index_pos[v]);
  if (g.direction.determinant() < 0)
    for (auto& f : mesh.faces) std::swap(f[1], f[2]);   // a mirroring grid flips orientation

  const double volume_raw = mesh.signed_volume();
  double ratio = 1.0;
  if (params.smoothing_iterations > 0) {
    progress.update(0.8, "smoothing");
    ratio = taubin_smooth(mesh, params.smoothing_iterations, params.lambda, params.mu, params.preserve_volume);
  }
  progress.update(1.0, "done");
  Report& r = result.report;
  r.filter = "isosurface";
  r.seconds = timer.seconds();
  r.iterations = params.smoothing_iterations;
  r.converged = true;
  r.residual = std::abs(ratio - 1.0);
  r.details = {{"vertices", mesh.vertices.size()},
               {"faces", mesh.faces.size()},
               {"iso", params.iso},
               {"volume_before_smoothing_mm3", volume_raw},
               {"volume_mm3", mesh.signed_volume()},
               {"smoothing_iterations", params.smoothing_iterations},
               {"empty", mesh.faces.empty()}};
  return result;
}

IsosurfaceResult mask_surface(const Mask& mask, int smoothing_iterations, bool preserve_volume, Progress& progress) {
  ImageF f(mask.geometry);
  require(mask.voxels.size() == mask.geometry.voxel_count(), "mask: voxel count does not match its grid");
  for (std::size_t v = 0; v < f.voxels.size(); ++v) f.voxels[v] = mask.voxels[v] ? 1.0f : 0.0f;
  IsosurfaceParams p;
  p.iso = 0.5;
  p.inside_above = true;
  p.border_value = 0.0;   // beyond the grid is outside: the surface lies half a voxel out
  p.smoothing_iterations = smoothing_iterations;
  p.preserve_volume = preserve_volume;
  IsosurfaceResult r = extract_isosurface(f, p, progress);
  r.report.filter = "mask-surface";
  return r;
}

}  // namespace reg
