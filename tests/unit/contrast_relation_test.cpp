// The contrast test (reg/register/contrast_relation.hpp): analytic answers and extremes.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <numbers>
#include <random>

#include "reg/register/contrast_relation.hpp"
#include "reg/transform/affine_transform.hpp"

using namespace reg;

namespace {
Geometry grid(std::array<int, 3> n) {
  Geometry g;
  g.size = n;
  g.spacing = {1.0, 1.0, 2.0};
  return g;
}

// An image whose value is a function of the index i along x alone.
template <class F>
ImageF along_x(const Geometry& g, F value) {
  ImageF img(g, 0.0f);
  for (int k = 0; k < g.size[2]; ++k)
    for (int j = 0; j < g.size[1]; ++j)
      for (int i = 0; i < g.size[0]; ++i) img.at(i, j, k) = static_cast<float>(value(i));
  return img;
}
}  // namespace

TEST(ContrastRelation, AMonotoneMapOfTheSameImageIsMonotoneInItsDirection) {
  const Geometry g = grid({64, 6, 4});
  const ImageF ramp = along_x(g, [](int i) { return i; });
  const ContrastRelation same = measure_contrast_relation(ramp, ramp, nullptr, nullptr);
  EXPECT_TRUE(same.monotone);
  EXPECT_EQ(same.direction, 1);
  // 64 bins over 64 values: every bin holds one value, so any function explains all of it.
  EXPECT_NEAR(same.correlation_ratio, 1.0, 1e-9);
  EXPECT_NEAR(same.monotone_fraction, 1.0, 1e-9);
  EXPECT_EQ(same.samples, ramp.voxels.size());

  const ImageF inverted = along_x(g, [](int i) { return std::exp(-0.05 * i); });  // decreasing, nonlinear
  const ContrastRelation down = measure_contrast_relation(ramp, inverted, nullptr, nullptr);
  EXPECT_TRUE(down.monotone);
  EXPECT_EQ(down.direction, -1);
  EXPECT_NEAR(down.monotone_fraction, down.correlation_ratio, 1e-9);
  EXPECT_NE(same.summary().find("monotone (increasing)"), std::string::npos) << same.summary();
}

TEST(ContrastRelation, AParabolaKeepsTheIsotonicShareOfUniformIntensities) {
  // f uniform on [−1, 1], m = f²: Var m = 1/5 − 1/9 = 4/45; the best non-decreasing fit is 1/4 on
  // [−1, 1/2] and f² above, misfit ∫(f² − 1/4)² df / 2 over [−1, 1/2] = 0.05625, so R²_mono =
  // 1 − 0.05625 · 45/4 = 0.367 (the decreasing fit is its mirror), while η² = 1.
  const Geometry g = grid({64, 6, 4});
  const ImageF ramp = along_x(g, [](int i) { return i; });
  const ImageF parabola = along_x(g, [](int i) { return (i - 31.5) * (i - 31.5); });
  const ContrastRelation r = measure_contrast_relation(ramp, parabola, nullptr, nullptr);
  EXPECT_FALSE(r.monotone);
  EXPECT_NEAR(r.correlation_ratio, 1.0, 1e-9);
  EXPECT_NEAR(r.monotone_fraction, 0.367, 0.02);
  EXPECT_NE(r.summary().find("not monotone"), std::string::npos) << r.summary();

  // The mask keeps the rising half only: monotone there.
  Mask right(g, 0);
  for (int k = 0; k < g.size[2]; ++k)
    for (int j = 0; j < g.size[1]; ++j)
      for (int i = 32; i < g.size[0]; ++i) right.at(i, j, k) = 1;
  const ContrastRelation half = measure_contrast_relation(ramp, parabola, &right, nullptr);
  EXPECT_TRUE(half.monotone);
  EXPECT_EQ(half.direction, 1);
  EXPECT_EQ(half.samples, right.voxels.size() / 2);
}

TEST(ContrastRelation, TheInitialTransformIsAppliedAndNoiseLowersBothShares) {
  // A sine along x and the same sine moved a quarter period: at identity the moving value is the
  // cosine of the fixed one's phase (not a function of it), under the initial shift the same image.
  const Geometry g = grid({96, 6, 4});
  const double period = 32;
  auto wave = [&](double x) { return 100.0 * std::sin(2 * std::numbers::pi * x / period); };
  const ImageF fixed = along_x(g, [&](int i) { return wave(i); });
  const ImageF moving = along_x(g, [&](int i) { return wave(i - period / 4); });
  const ContrastRelation at_identity = measure_contrast_relation(fixed, moving, nullptr, nullptr);
  EXPECT_FALSE(at_identity.monotone);
  EXPECT_LT(at_identity.correlation_ratio, 0.2);
  const AffineTransform shift = AffineTransform::from_parameters({0, 0, 0}, {period / 4, 0, 0});
  const ContrastRelation aligned = measure_contrast_relation(fixed, moving, nullptr, &shift);
  EXPECT_TRUE(aligned.monotone);
  EXPECT_GT(aligned.correlation_ratio, 0.99);
  EXPECT_LT(aligned.samples, fixed.voxels.size());  // the last 8 columns map outside the moving image

  // Noise of SD 30 on the same contrast: η² falls (Var 100²/2 against 30²: about 0.85), and a
  // monotone map still explains nearly all of what any map does.
  std::mt19937 rng(7);
  std::normal_distribution<float> noise(0.0f, 30.0f);
  ImageF noisy = fixed;
  for (float& v : noisy.voxels) v += noise(rng);
  const ContrastRelation r = measure_contrast_relation(fixed, noisy, nullptr, nullptr);
  EXPECT_TRUE(r.monotone);
  EXPECT_NEAR(r.correlation_ratio, 0.85, 0.05);
  EXPECT_GE(r.monotone_fraction, kMonotoneShareOfDependence * r.correlation_ratio);
}

TEST(ContrastRelation, ExtremesGiveClearErrorsOrLeaveNonFiniteVoxelsOut) {
  const Geometry g = grid({32, 6, 4});
  const ImageF ramp = along_x(g, [](int i) { return i; });
  // Non-finite fixed voxels and moving values take no part.
  ImageF holes = ramp;
  for (std::size_t v = 0; v < holes.voxels.size(); v += 3) holes.voxels[v] = std::numeric_limits<float>::quiet_NaN();
  const ContrastRelation r = measure_contrast_relation(holes, ramp, nullptr, nullptr);
  EXPECT_TRUE(r.monotone);
  EXPECT_EQ(r.samples, ramp.voxels.size() - (ramp.voxels.size() + 2) / 3);

  // No overlap: the moving image 1 m away.
  ImageF far = ramp;
  far.geometry.origin = {1000, 0, 0};
  try {
    measure_contrast_relation(ramp, far, nullptr, nullptr, {}, "test-pair");
    FAIL() << "no overlap accepted";
  } catch (const std::exception& e) {
    EXPECT_NE(std::string(e.what()).find("test-pair"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("overlap"), std::string::npos) << e.what();
  }
  // A constant image.
  const ImageF flat(g, 5.0f);
  EXPECT_THROW(measure_contrast_relation(ramp, flat, nullptr, nullptr), std::exception);
  EXPECT_THROW(measure_contrast_relation(flat, ramp, nullptr, nullptr), std::exception);
  // An empty mask, and bad parameters.
  const Mask empty(g, 0);
  EXPECT_THROW(measure_contrast_relation(ramp, ramp, &empty, nullptr), std::exception);
  ContrastRelationParams few;
  few.bins = 2;
  EXPECT_THROW(measure_contrast_relation(ramp, ramp, nullptr, nullptr, few), std::exception);
  few.bins = 64;
  few.max_samples = 199;
  EXPECT_THROW(measure_contrast_relation(ramp, ramp, nullptr, nullptr, few), std::exception);

  // The stride at its smallest cap: 768 voxels, at most 200 kept (every 4th), and the verdict stands.
  few.max_samples = 200;
  const ContrastRelation strided = measure_contrast_relation(ramp, ramp, nullptr, nullptr, few);
  EXPECT_EQ(strided.samples, 192u);
  EXPECT_TRUE(strided.monotone);
}
