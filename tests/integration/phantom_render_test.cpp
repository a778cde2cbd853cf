// The analytic render of the known-warp phantom (WarpRender::Analytic) against the cubic
// resampling of the prone image (WarpRender::Resample): integration, not unit, because the
// analytic render inverts the warp at every partial-volume sub-sample (~10 s under the sanitizers).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "../unit/small_phantom.hpp"
#include "reg/phantom/known_warp.hpp"

using namespace reg;
namespace pl = reg::phantom_label;

// The analytic render (WarpRender::Analytic: the deformed anatomy rendered at φ⁻¹ per
// partial-volume sub-sample) agrees with the cubic resampling of the prone image up to
// interpolation, and its labels with the nearest-neighbour pulled-back labels except at
// boundaries; the ground truth does not depend on the render.
TEST(KnownWarp, AnalyticRenderAgreesWithTheResampledImage) {
  BreastPhantomParams p = regtest::small_phantom_params();
  p.mesh_spacing_mm = 3.0;
  p.noise_sigma = 0;
  p.voxel_size_mm = {2, 2, 2};   // 8 sub-samples per voxel: quick under the sanitizers
  const BreastPhantom ph = generate_breast_phantom(p, null_progress());
  KnownWarpParams wp;
  wp.amplitude_mm = 12;
  const KnownWarp warp = KnownWarp::for_phantom(BreastPhantomModel(p), wp);
  const WarpedPhantom rs = apply_known_warp(ph, warp, null_progress());
  WarpRenderOptions ro;
  ro.render = WarpRender::Analytic;
  const WarpedPhantom an = apply_known_warp(ph, warp, null_progress(), ro);
  EXPECT_EQ(an.report.details["render"], "analytic");
  EXPECT_EQ(rs.report.details["render"], "resample");
  ASSERT_EQ(an.u_true.voxels.size(), rs.u_true.voxels.size());
  EXPECT_TRUE(an.u_true.voxels == rs.u_true.voxels);
  EXPECT_EQ(an.min_det_jacobian, rs.min_det_jacobian);
  const Geometry& g = ph.image.geometry;
  double diff = 0, moved = 0;
  std::size_t n = 0, mismatch = 0, interior_mismatch = 0, body = 0;
  for (int k = 0; k < g.size[2]; ++k)
    for (int j = 0; j < g.size[1]; ++j)
      for (int i = 0; i < g.size[0]; ++i) {
        const short la = an.labels.at(i, j, k), lr = rs.labels.at(i, j, k);
        if (la != pl::kBackground) {
          ++n;
          diff += std::abs(an.image.at(i, j, k) - rs.image.at(i, j, k));
          moved += std::abs(an.image.at(i, j, k) - ph.image.at(i, j, k));
        }
        body += la != pl::kBackground || lr != pl::kBackground;
        if (la == lr) continue;
        ++mismatch;
        // A mismatch must be at a boundary: the analytic label occurs within two voxels (nearest
        // neighbour is off by up to half a prone voxel, stretched by the warp; thin skin).
        bool near = false;
        for (int c = -2; c <= 2 && !near; ++c)
          for (int b = -2; b <= 2 && !near; ++b)
            for (int a = -2; a <= 2 && !near; ++a) {
              const int x = i + a, y = j + b, z = k + c;
              if (x < 0 || y < 0 || z < 0 || x >= g.size[0] || y >= g.size[1] || z >= g.size[2]) continue;
              near = rs.labels.at(x, y, z) == la;
            }
        interior_mismatch += !near;
      }
  ASSERT_GT(n, 10000u);
  diff /= n;
  moved /= n;
  std::printf("analytic vs resampled (noise 0): mean |difference| %.2f inside the body (vs the unwarped prone %.2f); "
              "labels differ at %zu of %zu body voxels, %zu not at a boundary\n",
              diff, moved, mismatch, body, interior_mismatch);
  EXPECT_LT(diff, 0.02 * p.intensities.fat);   // interpolation of partial-volume edges only
  EXPECT_GT(moved, 3 * diff);                  // the deformation is not trivial
  EXPECT_LT(static_cast<double>(mismatch) / body, 0.02);
  EXPECT_EQ(interior_mismatch, 0u);
}

