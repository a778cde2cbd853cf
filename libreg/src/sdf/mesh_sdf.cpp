#include "reg/sdf/mesh_sdf.hpp"

#include <omp.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <numeric>
#include <limits>
#include <tuple>

#include "reg/core/error.hpp"
#include "reg/core/timer.hpp"
#include "reg/sdf/triangle_bvh.hpp"

namespace reg {

SignMethod parse_sign_method(const std::string& name) {
  if (name == "winding") return SignMethod::Winding;
  if (name == "parity") return SignMethod::Parity;
  if (name == "none" || name == "unsigned") return SignMethod::None;
  fail("unknown sign method '" + name + "' (expected winding, parity or none)");
}

std::string to_string(SignMethod method) {
  switch (method) {
    case SignMethod::Winding: return "winding";
    case SignMethod::Parity: return "parity";
    case SignMethod::None: return "none";
  }
  return "?";
}

namespace {

struct EdgeCounts {
  std::size_t edges = 0;
  std::size_t unbalanced = 0;   // edges used more often in one direction than the other
  std::size_t odd = 0;          // edges with an odd number of faces (boundary or non-manifold)
};

EdgeCounts count_edges(const TriangleMesh& mesh) {
  // Keys (min, max, direction) packed in 64 bits (vertex indices < 2^31), sorted: each undirected
  // edge is one run, balanced when both directions occur equally often.
  std::vector<std::uint64_t> e;
  e.reserve(3 * mesh.faces.size());
  for (const auto& t : mesh.faces)
    for (int k = 0; k < 3; ++k) {
      const int a = t[k], b = t[(k + 1) % 3];
      if (a == b) continue;  // a collapsed edge of a degenerate face bounds nothing
      const std::uint64_t lo = static_cast<std::uint64_t>(std::min(a, b)), hi = static_cast<std::uint64_t>(std::max(a, b));
      e.push_back((((lo << 32) | hi) << 1) | (a < b ? 1u : 0u));
    }
  std::sort(e.begin(), e.end());
  EdgeCounts c;
  for (std::size_t s = 0; s < e.size();) {
    std::size_t t = s;
    long balance = 0;
    while (t < e.size() && (e[t] >> 1) == (e[s] >> 1)) balance += (e[t++] & 1) ? 1 : -1;
    ++c.edges;
    if (balance != 0) ++c.unbalanced;
    if ((t - s) % 2 == 1) ++c.odd;
    s = t;
  }
  return c;
}

// Union–find with path halving over voxel indices.
struct DisjointSets {
  std::vector<int> parent;
  explicit DisjointSets(std::size_t n) : parent(n) { std::iota(parent.begin(), parent.end(), 0); }
  int find(int x) {
    while (parent[x] != x) {
      parent[x] = parent[parent[x]];
      x = parent[x];
    }
    return x;
  }
  void unite(int a, int b) {
    a = find(a);
    b = find(b);
    if (a == b) return;
    if (a < b) std::swap(a, b);
    parent[a] = b;  // the smaller index is the root: independent of the visiting order
  }
};

// Sign of the SoS-perturbed edge function: P moved by (ε, ε²) in (y, z). Exactly
// antisymmetric in (a, b), so two faces sharing an edge always agree on P's side.
inline int edge_sign(double ay, double az, double by, double bz, double py, double pz) {
  const double e = (ay - py) * (bz - pz) - (az - pz) * (by - py);
  if (e > 0) return 1;
  if (e < 0) return -1;
  const double dy = az - bz;
  if (dy > 0) return 1;
  if (dy < 0) return -1;
  const double dz = by - ay;
  if (dz > 0) return 1;
  if (dz < 0) return -1;
  return 0;
}

// Ray-crossing parity along index axis i, one ray per (j, k) row. inside[v] = 1 for odd.
void parity_inside(const TriangleMesh& mesh, const Geometry& g, std::vector<unsigned char>& inside, bool par) {
  const int nx = g.size[0], ny = g.size[1], nz = g.size[2];
  std::vector<Eigen::Vector3d> q(mesh.vertices.size());
  for (std::size_t v = 0; v < q.size(); ++v) q[v] = g.to_index(mesh.vertices[v]);
  std::vector<std::vector<double>> crossings(static_cast<std::size_t>(ny) * nz);
  for (const auto& t : mesh.faces) {
    const Eigen::Vector3d &A = q[t[0]], &B = q[t[1]], &C = q[t[2]];
    const double ylo = std::min({A[1], B[1], C[1]}), yhi = std::max({A[1], B[1], C[1]});
    const double zlo = std::min({A[2], B[2], C[2]}), zhi = std::max({A[2], B[2], C[2]});
    // Clamp in floating point first: a mesh far outside the grid has huge index coordinates.
    auto lo_index = [](double x, int n) { return static_cast<int>(std::clamp(std::ceil(x), -1.0, static_cast<double>(n))); };
    auto hi_index = [](double x, int n) { return static_cast<int>(std::clamp(std::floor(x), -1.0, static_cast<double>(n))); };
    const int j0 = std::max(0, lo_index(ylo, ny)), j1 = std::min(ny - 1, hi_index(yhi, ny));
    const int k0 = std::max(0, lo_index(zlo, nz)), k1 = std::min(nz - 1, hi_index(zhi, nz));
    for (int k = k0; k <= k1; ++k)
      for (int j = j0; j <= j1; ++j) {
        const double py = j, pz = k;
        const int sab = edge_sign(A[1], A[2], B[1], B[2], py, pz);
        const int sbc = edge_sign(B[1], B[2], C[1], C[2], py, pz);
        const int sca = edge_sign(C[1], C[2], A[1], A[2], py, pz);
        if (sab == 0 || sab != sbc || sbc != sca) continue;
        const double wa = (B[1] - py) * (C[2] - pz) - (B[2] - pz) * (C[1] - py);
        const double wb = (C[1] - py) * (A[2] - pz) - (C[2] - pz) * (A[1] - py);
        const double wc = (A[1] - py) * (B[2] - pz) - (A[2] - pz) * (B[1] - py);
        const double sum = wa + wb + wc;
        const double x = sum != 0 ? (wa * A[0] + wb * B[0] + wc * C[0]) / sum : (A[0] + B[0] + C[0]) / 3.0;
        crossings[static_cast<std::size_t>(j) + static_cast<std::size_t>(ny) * k].push_back(x);
      }
  }
#pragma omp parallel for schedule(dynamic, 16) if (par)
  for (long r = 0; r < static_cast<long>(crossings.size()); ++r) {
    auto& c = crossings[r];
    std::sort(c.begin(), c.end());
    std::size_t next = 0;
    const std::size_t base = static_cast<std::size_t>(r) * nx;
    for (int i = 0; i < nx; ++i) {
      while (next < c.size() && c[next] < i) ++next;
      inside[base + i] = static_cast<unsigned char>(next % 2);
    }
  }
}

// Exact distances on one block of voxels (size 8, 4 or 2 per axis), recursively. A block whose
// bounding ball is provably served by a list of faces (TriangleBvh::block_candidates: from the
// BVH for 8³ blocks, from the enclosing 8³ list for 4³ blocks) hands an 8³ list to its 4³
// children; a 4³ list serves its voxels directly, in 2³ groups of 8 points
// (TriangleBvh::nearest_in_list8: the list's half-space bounds, tested for the group's box,
// skip the faces that cannot win; the rest are measured at the 8 points in one vector). A block
// whose list would be too long uses its parent's list or splits (its 2³ children then query the
// BVH); a single voxel then runs one pruned BVH query.
struct BlockSweep {
  const TriangleBvh& bvh;
  const Geometry& grid;
  float* dist;   // the output image's voxels (unsigned distances, mm)
  std::size_t max_candidates;   // of a 2³ list
  TriangleBvh::CandidateList lists[4];
  long list_voxels = 0;
  long exact_evaluations = 0;

  // hint: a face near the block (the parent's reference) seeding the BVH query at the centre.
  void process(int i0, int j0, int k0, int s, const TriangleBvh::CandidateList* from, int level, int hint_face = -1) {
    const int nx = grid.size[0], ny = grid.size[1], nz = grid.size[2];
    const int i1 = std::min(nx, i0 + s), j1 = std::min(ny, j0 + s), k1 = std::min(nz, k0 + s);
    if (i0 >= i1 || j0 >= j1 || k0 >= k1) return;
    const Eigen::Vector3d c = grid.to_world(Eigen::Vector3d(0.5 * (i0 + i1 - 1), 0.5 * (j0 + j1 - 1), 0.5 * (k0 + k1 - 1)));
    const double r = (grid.voxel_world(i0, j0, k0) - c).norm() * (1 + 1e-12);
    int ref = from ? -1 : bvh.nearest(c, hint_face).face;
    TriangleBvh::CandidateList& list = lists[level];
    const std::size_t cap = max_candidates * (s >= 8 ? 16 : s >= 4 ? 4 : 1);
    const bool ok = r > 0 && bvh.block_candidates(c, r, ref, list, cap, from, &ref);
    if (!ok) {
      if (from) {
        evaluate(i0, i1, j0, j1, k0, k1, *from);
        return;
      }
      if (s > 2) {
        children(i0, j0, k0, s, nullptr, level, ref);
        return;
      }
      if (ref < 0) ref = bvh.nearest(c, hint_face).face;
      int hint = ref;
      for (int k = k0; k < k1; ++k)
        for (int j = j0; j < j1; ++j)
          for (int i = i0; i < i1; ++i) {
            const TriangleBvh::Nearest n = bvh.nearest(grid.voxel_world(i, j, k), hint);
            hint = n.face;
            dist[grid.linear_index(i, j, k)] = static_cast<float>(std::sqrt(n.distance_sq));
          }
      return;
    }
    if (s > 4 && list.size() > 8) {
      children(i0, j0, k0, s, &list, level);
      return;
    }
    evaluate(i0, i1, j0, j1, k0, k1, list);
  }

  void evaluate(int i0, int i1, int j0, int j1, int k0, int k1, const TriangleBvh::CandidateList& list) {
    const Eigen::Vector3d far = grid.voxel_world(i1 - 1, j1 - 1, k1 - 1).cwiseAbs().cwiseMax(grid.voxel_world(i0, j0, k0).cwiseAbs());
    // Rounding in the bounds is far below this margin (mm); it only costs evaluations.
    const double tol = 1e-9 * (bvh.coordinate_scale() + far.maxCoeff() + list.max_d) + 1e-12;
    // 2³ groups of voxels, 8 points measured at once.
    Eigen::Vector3d pts[8];
    std::size_t idx[8];
    double d2[8];
    for (int k = k0; k < k1; k += 2)
      for (int j = j0; j < j1; j += 2)
        for (int i = i0; i < i1; i += 2) {
          int n = 0;
          for (int kk = k; kk < std::min(k + 2, k1); ++kk)
            for (int jj = j; jj < std::min(j + 2, j1); ++jj)
              for (int ii = i; ii < std::min(i + 2, i1); ++ii) {
                pts[n] = grid.voxel_world(ii, jj, kk);
                idx[n++] = grid.linear_index(ii, jj, kk);
              }
          // The group's full 2³ box (its voxels are corners of it).
          const Eigen::Vector3d o = grid.voxel_world(i, j, k);
          const Eigen::Vector3d box[4] = {grid.to_world(Eigen::Vector3d(i + 0.5, j + 0.5, k + 0.5)),
                                          0.5 * (grid.voxel_world(i + 1, j, k) - o), 0.5 * (grid.voxel_world(i, j + 1, k) - o),
                                          0.5 * (grid.voxel_world(i, j, k + 1) - o)};
          bvh.nearest_in_list8(pts, n, list, tol, d2, &exact_evaluations, box);
          for (int v = 0; v < n; ++v) dist[idx[v]] = static_cast<float>(std::sqrt(d2[v]));
          list_voxels += n;
        }
  }

  void children(int i0, int j0, int k0, int s, const TriangleBvh::CandidateList* from, int level, int hint_face = -1) {
    const int h = s / 2;
    for (int c = 0; c < 8; ++c)
      process(i0 + ((c & 1) ? h : 0), j0 + ((c & 2) ? h : 0), k0 + ((c & 4) ? h : 0), h, from, level + 1, hint_face);
  }
};

}  // namespace

bool is_closed_cycle(const TriangleMesh& mesh) { return count_edges(mesh).unbalanced == 0; }

MeshSdfResult MeshDistanceField::run(const TriangleMesh& mesh, const Geometry& grid, Progress& progress) const {
  Timer timer;
  grid.validate("grid");
  validate_mesh(mesh, "mesh");
  require(grid.voxel_count() < static_cast<std::size_t>(std::numeric_limits<int>::max()),
          "grid: more than 2^31 voxels are not supported");
  require(params_.winding_threshold > 0 && params_.winding_threshold < 1,
          "winding threshold must lie in (0, 1)");
  require(params_.max_block_candidates >= 1, "max_block_candidates must be at least 1");
  const EdgeCounts edges = count_edges(mesh);
  if (params_.sign == SignMethod::Parity && edges.odd > 0)
    fail("mesh: ray parity needs a closed surface, but " + std::to_string(edges.odd) +
         " edges have an odd number of faces (holes or non-manifold edges); use --sign winding");

  MeshSdfResult result;
  result.report.filter = "mesh-distance-field";
  const TriangleBvh bvh(mesh, params_.leaf_size);
  const double t_bvh = timer.seconds();
  const int nx = grid.size[0], ny = grid.size[1], nz = grid.size[2];
  const std::size_t nvox = grid.voxel_count();
  // The unsigned distances go straight into the output (float, as stored); every voxel is
  // written by the sweep and signed afterwards.
  result.distance = ImageF(grid);
  float* const dist = result.distance.voxels.data();

  // 1. Exact unsigned distance, in blocks of 8³ → 4³ → 2³ voxels (BlockSweep): every voxel takes
  //    the exact minimum over a list of faces proven to contain its nearest one. Blocks are
  //    independent, so the result does not depend on the threads.
  const long rows = static_cast<long>(ny) * nz;
  const double sign_share = params_.sign == SignMethod::None ? 0.0 : 0.3;
  // Few parallel regions, and none for small grids: on a loaded machine every region's
  // barrier costs a scheduling round.
  const bool par = nvox >= 32768;
  const long chunk = std::max(1L, rows / std::clamp<long>(static_cast<long>(nvox / 100000), 1, 50));
  constexpr int B = 8;
  const int bx = (nx + B - 1) / B, by = (ny + B - 1) / B, bz = (nz + B - 1) / B;
  const long blocks = static_cast<long>(bx) * by * bz;
  long list_voxels = 0, exact_evaluations = 0;
  // One parallel region (one barrier: the blocks' costs vary widely, so every barrier would idle
  // a thread); the calling thread reports progress between its blocks.
  std::atomic<long> done{0};
#pragma omp parallel if (par) reduction(+ : list_voxels, exact_evaluations)
  {
    BlockSweep sweep{bvh, grid, dist, static_cast<std::size_t>(params_.max_block_candidates), {}, 0, 0};
    const bool reporter = omp_get_thread_num() == 0;
    long next_report = blocks / 50;
#pragma omp for schedule(dynamic, 1) nowait
    for (long b = 0; b < blocks; ++b) {
      sweep.process(static_cast<int>(b % bx) * B, static_cast<int>((b / bx) % by) * B,
                    static_cast<int>(b / (static_cast<long>(bx) * by)) * B, B, nullptr, 0);
      const long d = done.fetch_add(1, std::memory_order_relaxed) + 1;
      if (reporter && d >= next_report) {
        progress.update((1.0 - sign_share) * static_cast<double>(d) / blocks, "distance");
        next_report = d + blocks / 50;
      }
    }
    list_voxels += sweep.list_voxels;
    exact_evaluations += sweep.exact_evaluations;
  }
  progress.update(1.0 - sign_share, "distance");

  const double t_distance = timer.seconds();
  // 2. Sign.
  std::vector<unsigned char> inside;
  long winding_evaluations = 0, components = 0;
  if (params_.sign == SignMethod::Parity) {
    inside.assign(nvox, 0);
    parity_inside(mesh, grid, inside, par);
  } else if (params_.sign == SignMethod::Winding) {
    inside.assign(nvox, 0);
    const double thr = params_.winding_threshold, beta = params_.winding_beta;
    if (edges.unbalanced == 0 && !params_.winding_everywhere) {
      // Closed cycle: w is constant on sets of voxels joined by surface-free segments.
      // The sets are unique (connected components) and a set's root is its lowest index, so
      // the result does not depend on the order of the unions: z slabs are joined in parallel
      // (their unions stay inside the slab), then across the slabs' borders.
      DisjointSets sets(0);
      sets.parent.resize(nvox);
      const double len[3] = {grid.spacing[0], grid.spacing[1], grid.spacing[2]};
      auto joined = [&](std::size_t a, std::size_t b, double l) {
        // float storage rounds by at most 2^-24 relative: the margin keeps the test conservative
        return static_cast<double>(dist[a]) + static_cast<double>(dist[b]) > l * (1 + 1e-6) + 1e-9;
      };
      const std::size_t plane = static_cast<std::size_t>(nx) * ny;
      const int slabs = par ? std::min(nz, 16) : 1;
      auto slab_start = [&](int s) { return static_cast<int>(static_cast<long>(s) * nz / slabs); };
#pragma omp parallel for schedule(dynamic, 1) if (par)
      for (int sl = 0; sl < slabs; ++sl) {
        const int k0 = slab_start(sl), k1 = slab_start(sl + 1);
        for (std::size_t v = k0 * plane; v < k1 * plane; ++v) sets.parent[v] = static_cast<int>(v);
        for (int k = k0; k < k1; ++k)
          for (int j = 0; j < ny; ++j)
            for (int i = 0; i < nx; ++i) {
              const std::size_t a = grid.linear_index(i, j, k);
              if (i + 1 < nx && joined(a, a + 1, len[0])) sets.unite(static_cast<int>(a), static_cast<int>(a + 1));
              if (j + 1 < ny && joined(a, a + nx, len[1])) sets.unite(static_cast<int>(a), static_cast<int>(a + nx));
              if (k + 1 < k1 && joined(a, a + plane, len[2])) sets.unite(static_cast<int>(a), static_cast<int>(a + plane));
            }
      }
      for (int sl = 1; sl < slabs; ++sl) {
        const std::size_t base = static_cast<std::size_t>(slab_start(sl) - 1) * plane;
        for (std::size_t a = base; a < base + plane; ++a)
          if (joined(a, a + plane, len[2])) sets.unite(static_cast<int>(a), static_cast<int>(a + plane));
      }
      // Every voxel's root (read-only walks, in parallel).
      std::vector<int> root(nvox);
#pragma omp parallel for schedule(static) if (par)
      for (long v = 0; v < static_cast<long>(nvox); ++v) {
        int x = static_cast<int>(v);
        while (sets.parent[x] != x) x = sets.parent[x];
        root[v] = x;
      }
      // Representative of each set: its voxel farthest from the surface (lowest index on ties).
      std::vector<int> rep = std::move(sets.parent);
      std::fill(rep.begin(), rep.end(), -1);
      for (std::size_t v = 0; v < nvox; ++v) {
        const int r = root[v];
        if (rep[r] < 0 || dist[v] > dist[rep[r]]) rep[r] = static_cast<int>(v);
      }
      std::vector<int> roots;
      for (std::size_t v = 0; v < nvox; ++v)
        if (rep[v] >= 0 && dist[rep[v]] > 0) roots.push_back(static_cast<int>(v));
      std::vector<unsigned char> root_inside(roots.size());
#pragma omp parallel for schedule(dynamic, 64) if (roots.size() > 256)
      for (long s = 0; s < static_cast<long>(roots.size()); ++s) {
        const std::size_t v = static_cast<std::size_t>(rep[roots[s]]);
        const int i = static_cast<int>(v % nx), j = static_cast<int>((v / nx) % ny), k = static_cast<int>(v / (static_cast<std::size_t>(nx) * ny));
        root_inside[s] = bvh.winding_number(grid.voxel_world(i, j, k), beta) > thr;
      }
      for (std::size_t s = 0; s < roots.size(); ++s) rep[roots[s]] = root_inside[s] ? -2 : -3;
#pragma omp parallel for schedule(static) if (par)
      for (long v = 0; v < static_cast<long>(nvox); ++v) inside[v] = rep[root[v]] == -2;
      winding_evaluations = static_cast<long>(roots.size());
      components = winding_evaluations;
    } else {
      // Open or unbalanced surface (w varies continuously) or on request: evaluate it everywhere.
      for (long r0 = 0; r0 < rows; r0 += chunk) {
        const long r1 = std::min(rows, r0 + chunk);
#pragma omp parallel for schedule(dynamic, 1) if (par)
        for (long r = r0; r < r1; ++r) {
          const int j = static_cast<int>(r % ny), k = static_cast<int>(r / ny);
          for (int i = 0; i < nx; ++i) {
            const std::size_t v = grid.linear_index(i, j, k);
            if (dist[v] > 0) inside[v] = bvh.winding_number(grid.voxel_world(i, j, k), beta) > thr;
          }
        }
        progress.update(1.0 - sign_share + sign_share * static_cast<double>(r1) / rows, "winding number");
      }
      winding_evaluations = static_cast<long>(nvox);
    }
  }

  const double t_sign = timer.seconds();
  float dmin = std::numeric_limits<float>::infinity(), dmax = -dmin;
  long inside_count = 0;
  const bool sign = !inside.empty();
#pragma omp parallel for schedule(static) if (par) reduction(min : dmin) reduction(max : dmax) reduction(+ : inside_count)
  for (long v = 0; v < static_cast<long>(nvox); ++v) {
    float d = dist[v];
    if (sign && inside[v]) {
      d = -d;
      dist[v] = d;
      ++inside_count;
    }
    dmin = std::min(dmin, d);
    dmax = std::max(dmax, d);
  }
  progress.update(1.0, "done");
  Report& rep = result.report;
  rep.seconds = timer.seconds();
  rep.iterations = 1;
  rep.converged = true;
  rep.residual = 0;
  rep.details = {{"faces", mesh.faces.size()},
                 {"voxels", nvox},
                 {"sign", to_string(params_.sign)},
                 {"winding_threshold", params_.winding_threshold},
                 {"winding_beta", params_.winding_beta},
                 {"bvh_nodes", bvh.node_count()},
                 {"unbalanced_edges", edges.unbalanced},
                 {"odd_edges", edges.odd},
                 {"closed_cycle", edges.unbalanced == 0},
                 {"winding_evaluations", winding_evaluations},
                 {"voxels_from_block_candidates", list_voxels},
                 {"exact_evaluations_in_blocks", exact_evaluations},
                 {"constant_winding_sets", components},
                 {"inside_voxels", inside_count},
                 {"min_mm", dmin},
                 {"max_mm", dmax},
                 {"seconds_bvh", t_bvh},
                 {"seconds_distance", t_distance - t_bvh},
                 {"seconds_sign", t_sign - t_distance},
                 {"seconds_output", rep.seconds - t_sign},
                 {"threads", omp_get_max_threads()}};
  return result;
}

VoxelizeResult voxelize_mesh(const TriangleMesh& mesh, const Geometry& grid, const MeshSdfParams& params,
                             Progress& progress) {
  require(params.sign != SignMethod::None, "voxelisation needs a sign method (winding or parity)");
  const MeshSdfResult sdf = MeshDistanceField(params).run(mesh, grid, progress);
  VoxelizeResult out;
  out.mask = Mask(grid);
  long count = 0;
  for (std::size_t v = 0; v < out.mask.voxels.size(); ++v) {
    out.mask.voxels[v] = sdf.distance.voxels[v] <= 0 ? 1 : 0;
    count += out.mask.voxels[v];
  }
  out.report = sdf.report;
  out.report.filter = "voxelize-mesh";
  out.report.details["mask_voxels"] = count;
  return out;
}

}  // namespace reg
