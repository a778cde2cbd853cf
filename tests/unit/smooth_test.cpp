// Gaussian smoothing in world units (reg/image/smooth.hpp): analytic answers and extremes.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "reg/image/smooth.hpp"

using namespace reg;

namespace {
Geometry grid(std::array<int, 3> n, Eigen::Vector3d spacing) {
  Geometry g;
  g.size = n;
  g.spacing = spacing;
  return g;
}
}  // namespace

TEST(GaussianSmooth, ImpulseSpreadsWithTheVarianceOfSigmaInMmAlongEveryAxis) {
  // Anisotropic voxels: the kernel is σ / spacing voxels wide per axis, so the impulse response's
  // second moment about the centre is σ² in mm² on every axis and its sum stays 1.
  const Geometry g = grid({41, 41, 21}, {0.5, 1.0, 2.0});
  ImageF img(g, 0.0f);
  const int c[3] = {20, 20, 10};
  img.at(c[0], c[1], c[2]) = 1;
  const double sigma = 2.0;
  const ImageF s = gaussian_smooth(img, sigma);
  double sum = 0, m2[3] = {0, 0, 0};
  for (int k = 0; k < g.size[2]; ++k)
    for (int j = 0; j < g.size[1]; ++j)
      for (int i = 0; i < g.size[0]; ++i) {
        const double v = s.at(i, j, k);
        sum += v;
        const int idx[3] = {i, j, k};
        for (int a = 0; a < 3; ++a) m2[a] += v * std::pow((idx[a] - c[a]) * g.spacing[a], 2);
      }
  EXPECT_NEAR(sum, 1.0, 1e-5);
  // The sampled, truncated Gaussian: within a few % of σ² (2 mm on 2 mm voxels is one voxel wide).
  for (int a = 0; a < 3; ++a) EXPECT_NEAR(m2[a], sigma * sigma, 0.05 * sigma * sigma) << "axis " << a;
}

TEST(GaussianSmooth, ConstantsAndInteriorRampsAreKept) {
  const Geometry g = grid({24, 20, 12}, {1.0, 1.5, 2.5});
  ImageF constant(g, 7.5f), ramp(g);
  for (int k = 0; k < g.size[2]; ++k)
    for (int j = 0; j < g.size[1]; ++j)
      for (int i = 0; i < g.size[0]; ++i) ramp.at(i, j, k) = static_cast<float>(3 * i - 2 * j + k);
  const ImageF sc = gaussian_smooth(constant, 1.2), sr = gaussian_smooth(ramp, 1.2);
  for (float v : sc.voxels) EXPECT_NEAR(v, 7.5f, 1e-5f);
  // A symmetric kernel keeps a linear function where it does not reach the clamped border.
  for (int k = 2; k < g.size[2] - 2; ++k)
    for (int j = 4; j < g.size[1] - 4; ++j)
      for (int i = 5; i < g.size[0] - 5; ++i) EXPECT_NEAR(sr.at(i, j, k), ramp.at(i, j, k), 1e-3f);
}

TEST(GaussianSmooth, NonFiniteVoxelsStayAndDoNotSpread) {
  // A NaN hole and an inf voxel in a constant image: they stay non-finite, and every finite voxel
  // keeps the constant (normalised over its finite neighbours), not NaN or a dip.
  const Geometry g = grid({16, 16, 8}, {1.0, 1.0, 2.0});
  ImageF img(g, 4.0f);
  img.at(8, 8, 4) = std::numeric_limits<float>::quiet_NaN();
  img.at(8, 9, 4) = std::numeric_limits<float>::quiet_NaN();
  img.at(2, 3, 1) = std::numeric_limits<float>::infinity();
  const ImageF s = gaussian_smooth(img, 1.5);
  EXPECT_TRUE(std::isnan(s.at(8, 8, 4)));
  EXPECT_TRUE(std::isnan(s.at(8, 9, 4)));
  EXPECT_FALSE(std::isfinite(s.at(2, 3, 1)));
  std::size_t finite = 0;
  for (float v : s.voxels)
    if (std::isfinite(v)) {
      ++finite;
      EXPECT_NEAR(v, 4.0f, 1e-5f);
    }
  EXPECT_EQ(finite, s.voxels.size() - 3);
}

TEST(GaussianSmooth, NonPositiveSigmaIsTheIdentity) {
  const Geometry g = grid({6, 5, 4}, {1, 1, 1});
  ImageF img(g);
  for (std::size_t i = 0; i < img.voxels.size(); ++i) img.voxels[i] = static_cast<float>(i % 7);
  for (double sigma : {0.0, -1.0}) EXPECT_EQ(gaussian_smooth(img, sigma).voxels, img.voxels);
  // Tiny σ: at least one voxel each side with weights exp(-1/(2s²)) ≈ 0, so (numerically) the identity.
  const ImageF tiny = gaussian_smooth(img, 1e-3);
  for (std::size_t i = 0; i < img.voxels.size(); ++i) EXPECT_FLOAT_EQ(tiny.voxels[i], img.voxels[i]);
}

TEST(GaussianSmooth, PerAxisSigmaLeavesAZeroAxisAlone) {
  // σ = (1, 0, 2) mm: the impulse spreads with variance 1 along i, not at all along j, 4 along k.
  const Geometry g = grid({21, 9, 61}, {0.5, 1.0, 0.5});   // k: ±15 mm, beyond the kernel's 3σ
  ImageF img(g, 0.0f);
  img.at(10, 4, 30) = 1;
  const ImageF s = gaussian_smooth(img, Eigen::Vector3d(1.0, 0.0, 2.0));
  double m2[3] = {0, 0, 0}, off_row = 0;
  for (int k = 0; k < g.size[2]; ++k)
    for (int j = 0; j < g.size[1]; ++j)
      for (int i = 0; i < g.size[0]; ++i) {
        const double v = s.at(i, j, k);
        if (j != 4) off_row += std::abs(v);
        m2[0] += v * std::pow((i - 10) * g.spacing[0], 2);
        m2[2] += v * std::pow((k - 30) * g.spacing[2], 2);
      }
  EXPECT_EQ(off_row, 0.0);
  EXPECT_NEAR(m2[0], 1.0, 0.05);
  EXPECT_NEAR(m2[2], 4.0, 0.2);
}
