// Brute-force exactness of the distance filters on the sizes the issue names (32³ mask,
// a 5120-face sphere and a 100k-voxel torus grid). Release: a few seconds.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>

#include "reg/sdf/mask_sdf.hpp"
#include "reg/sdf/mesh_sdf.hpp"
#include "reg/sdf/shapes.hpp"
#include "reg/sdf/triangle_bvh.hpp"

using namespace reg;
using Eigen::Vector3d;

TEST(SdfExact, MaskSdfMatchesBruteForceOn32Cubed) {
  Geometry g;
  g.size = {32, 32, 32};
  g.spacing = Vector3d(0.684, 0.684, 2.5);
  Mask m(g);
  std::mt19937 rng(2);
  std::uniform_real_distribution<double> u(0, 31);
  std::vector<Vector3d> c(7);
  for (auto& x : c) x = Vector3d(u(rng), u(rng), u(rng));
  for (int k = 0; k < 32; ++k)
    for (int j = 0; j < 32; ++j)
      for (int i = 0; i < 32; ++i) {
        bool in = false;
        for (const auto& x : c) in |= (Vector3d(i, j, k) - x).norm() < 6;
        m.at(i, j, k) = in;
      }
  m.at(0, 31, 3) = 1;     // isolated voxels and a one-voxel-thick line
  m.at(31, 0, 30) = 1;
  for (int i = 0; i < 32; ++i) m.at(i, 16, 0) = 1;
  const ImageF fast = mask_sdf(m).distance;
  // Brute force: min over other-class cells of (gx + gy) + gz, the same per-axis costs.
  std::vector<int> in_idx, out_idx;
  for (int v = 0; v < 32 * 32 * 32; ++v) (m.voxels[v] ? in_idx : out_idx).push_back(v);
  auto cost = [](int n, double h) { return n == 0 ? 0.0 : ((std::abs(n) - 0.5) * h) * ((std::abs(n) - 0.5) * h); };
  int differ = 0;
  for (int v = 0; v < 32 * 32 * 32; ++v) {
    const int i = v % 32, j = (v / 32) % 32, k = v / 1024;
    const bool inside = m.voxels[v] != 0;
    double best = std::numeric_limits<double>::infinity();
    for (int w : inside ? out_idx : in_idx) {
      const int a = w % 32, b = (w / 32) % 32, cc = w / 1024;
      best = std::min(best, (cost(i - a, g.spacing[0]) + cost(j - b, g.spacing[1])) + cost(k - cc, g.spacing[2]));
    }
    const float expect = static_cast<float>(inside ? -std::sqrt(best) : std::sqrt(best));
    differ += fast.voxels[v] != expect;
  }
  EXPECT_EQ(differ, 0);
}

TEST(SdfExact, MeshSdfMatchesBruteForce) {
  for (const TriangleMesh& mesh : {make_icosphere(20, 4, Vector3d(0.3, 0.1, -0.2)), make_torus(18, 7, 64, 32)}) {
    Geometry g;
    g.size = {32, 32, 22};
    g.spacing = Vector3d(1.6, 1.6, 2.1);
    g.origin = Vector3d(-26, -25.5, -23);
    // Default lists, and lists capped at 40 faces: then blocks split, fall back to their
    // parent's list or, for single voxels, to pruned BVH queries; every path must be exact.
    MeshSdfParams tiny;
    tiny.max_block_candidates = 80;
    const MeshSdfResult res = MeshDistanceField().run(mesh, g);
    const MeshSdfResult res_tiny = MeshDistanceField(tiny).run(mesh, g);
    EXPECT_EQ(res.report.details["voxels_from_block_candidates"].get<long>(), static_cast<long>(g.voxel_count()));
    EXPECT_GT(res_tiny.report.details["voxels_from_block_candidates"].get<long>(), 1000);
    EXPECT_LT(res_tiny.report.details["voxels_from_block_candidates"].get<long>(), static_cast<long>(g.voxel_count()) - 1000);
    const TriangleBvh bvh(mesh);
    double err = 0;
    int sign_wrong = 0, not_bitwise = 0;
    std::mt19937 rng(4);
    std::uniform_int_distribution<int> skip(0, 6);
    for (int k = 0; k < g.size[2]; ++k)
      for (int j = 0; j < g.size[1]; ++j)
        for (int i = 0; i < g.size[0]; i += 1 + skip(rng)) {
          const Vector3d p = g.voxel_world(i, j, k);
          double d2 = std::numeric_limits<double>::infinity();
          for (const auto& t : mesh.faces)
            d2 = std::min(d2, point_triangle_distance_sq(p, mesh.vertices[t[0]], mesh.vertices[t[1]], mesh.vertices[t[2]]));
          const bool inside = d2 > 1e-8 && bvh.winding_number(p, 0.0) > 0.5;
          for (const ImageF* f : {&res.distance, &res_tiny.distance}) {
            const float v = f->at(i, j, k);
            err = std::max(err, std::abs(std::abs(static_cast<double>(v)) - std::sqrt(d2)));
            // The pruned search returns the very floating-point minimum of the brute force.
            not_bitwise += std::abs(v) != static_cast<float>(std::sqrt(d2));
            if (d2 > 1e-8) sign_wrong += (v < 0) != inside;
          }
        }
    EXPECT_LE(err, 1e-5);
    EXPECT_EQ(not_bitwise, 0);
    EXPECT_EQ(sign_wrong, 0);
  }
}
