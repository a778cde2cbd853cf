// Unit tests of libreg/register: B-spline transform, landmark alignment, intensity affine and
// FFD registration on small deterministic synthetic volumes (48³), and their extremes.
#include <gtest/gtest.h>
#include <omp.h>

#include <Eigen/Geometry>
#include <cmath>
#include <limits>
#include <cstdlib>
#include <random>

#include "../../libreg/src/register/engine.hpp"
#include "reg/core/error.hpp"
#include "reg/image/interpolate.hpp"
#include "reg/register/affine_registration.hpp"
#include "reg/register/bspline_transform.hpp"
#include "reg/register/ffd_registration.hpp"
#include "reg/register/landmark_align.hpp"
#include "reg/transform/affine_transform.hpp"
#include "reg/transform/field_transform.hpp"
#include "reg/phantom/breast_phantom.hpp"
#include "reg/phantom/known_warp.hpp"
#include "small_phantom.hpp"

using namespace reg;

namespace {

// A smooth textured function of world position: 200 Gaussian blobs (σ 2.5–5.5 mm), deterministic.
struct Texture {
  std::vector<Eigen::Vector3d> c;
  std::vector<double> a, s;
  explicit Texture(double half_extent, unsigned seed = 7) {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<double> U(-1, 1);
    for (int k = 0; k < 200; ++k) {
      c.emplace_back(U(rng) * half_extent, U(rng) * half_extent, U(rng) * half_extent);
      a.push_back(0.5 + 0.5 * (U(rng) + 1));
      s.push_back(2.5 + 1.5 * (U(rng) + 1));
    }
  }
  double operator()(const Eigen::Vector3d& x) const {
    double v = 0;
    for (std::size_t k = 0; k < c.size(); ++k) v += a[k] * std::exp(-(x - c[k]).squaredNorm() / (2 * s[k] * s[k]));
    return v;
  }
};

Geometry cube(int n, Eigen::Vector3d spacing) {
  Geometry g;
  g.size = {n, n, n};
  g.spacing = spacing;
  g.origin = -0.5 * (n - 1) * spacing;
  return g;
}

// Smooth "mechanics-like" displacement (mm): a few low-frequency modes, amplitude ~amp.
Eigen::Vector3d true_u(const Eigen::Vector3d& x, double amp) {
  const double L = 60;
  return amp * Eigen::Vector3d(std::sin(2 * M_PI * x[1] / L) * std::cos(M_PI * x[2] / L),
                               0.7 * std::cos(2 * M_PI * x[0] / L) * std::sin(M_PI * x[2] / (1.5 * L)),
                               0.5 * std::sin(2 * M_PI * (x[0] + x[1]) / (1.5 * L)));
}

template <class F>
ImageF make_image(const Geometry& g, F f) {
  ImageF img(g);
  for (int k = 0; k < g.size[2]; ++k)
    for (int j = 0; j < g.size[1]; ++j)
      for (int i = 0; i < g.size[0]; ++i) img.at(i, j, k) = static_cast<float>(f(g.voxel_world(i, j, k)));
  return img;
}

// RMS of |error(x)| (mm) over every second voxel at least `margin` mm inside the grid.
template <class ErrorAt>
double rms_inside(const Geometry& g, double margin, ErrorAt error) {
  Eigen::Vector3d lo, hi;
  g.world_bounds(lo, hi);
  double ss = 0;
  int n = 0;
  for (int k = 0; k < g.size[2]; k += 2)
    for (int j = 0; j < g.size[1]; j += 2)
      for (int i = 0; i < g.size[0]; i += 2) {
        const Eigen::Vector3d x = g.voxel_world(i, j, k);
        if (((x - lo).array() < margin).any() || ((hi - x).array() < margin).any()) continue;
        ss += error(x).squaredNorm();
        ++n;
      }
  return std::sqrt(ss / n);
}

// RMSE (mm) of T(x) − x against the true u over voxels at least `margin` mm inside the grid.
double field_rmse(const Transform& t, const Geometry& g, double amp, double margin) {
  return rms_inside(g, margin, [&](const Eigen::Vector3d& x) { return Eigen::Vector3d(t.apply(x) - x - true_u(x, amp)); });
}

double rmse_zero(const Geometry& g, double amp, double margin) {
  IdentityTransform id;
  return field_rmse(id, g, amp, margin);
}

// The build machine is shared and oversubscribed: OpenMP barriers then cost more than they
// save on these small volumes, so the unit tests run single-threaded unless
// REGFEM_TEST_THREADS says otherwise (the thread-independence test sets its own counts).
struct SingleThreaded : ::testing::Environment {
  void SetUp() override {
    const char* t = std::getenv("REGFEM_TEST_THREADS");
    omp_set_num_threads(t ? std::max(1, std::atoi(t)) : 1);
  }
};
const auto* const kEnv = ::testing::AddGlobalTestEnvironment(new SingleThreaded);

}  // namespace

// ---- B-spline transform ------------------------------------------------------------------

TEST(BSplineTransform, RefinementIsExactAndJacobianAnalytic) {
  Geometry img = cube(20, {2, 2, 3});
  img.direction = Eigen::AngleAxisd(0.4, Eigen::Vector3d(1, 1, 0).normalized()).toRotationMatrix();
  BSplineTransform t(BSplineTransform::lattice_covering(img, 12));
  std::mt19937 rng(3);
  std::normal_distribution<double> N(0, 2);
  for (auto& c : t.coefficients()) c = Eigen::Vector3d(N(rng), N(rng), N(rng));
  const BSplineTransform f = t.refined();
  EXPECT_DOUBLE_EQ(f.lattice().spacing[0], 6);
  std::uniform_real_distribution<double> U(0, 1);
  for (int q = 0; q < 50; ++q) {
    const Eigen::Vector3d idx(U(rng) * 19, U(rng) * 19, U(rng) * 19);
    const Eigen::Vector3d x = img.to_world(idx);
    EXPECT_LT((t.apply(x) - f.apply(x)).norm(), 1e-9);
    // Analytic Jacobian vs central differences.
    const Eigen::Matrix3d J = t.jacobian(x);
    const Eigen::Matrix3d Jfd = t.Transform::jacobian(x);
    EXPECT_LT((J - Jfd).norm(), 1e-5);
  }
}

TEST(BSplineTransform, ComposesAdditivelyWithAnAffineInitialTransform) {
  const Geometry img = cube(16, {2, 2, 2});
  auto init = std::make_shared<AffineTransform>(AffineTransform::from_parameters({0.1, 0, 0.05}, {3, -2, 1}));
  BSplineTransform t(BSplineTransform::lattice_covering(img, 8), init);
  for (auto& c : t.coefficients()) c = Eigen::Vector3d(1, 0, 0);  // constant shift, partition of unity
  const Eigen::Vector3d x(1, 2, 3);
  EXPECT_LT((t.apply(x) - (init->apply(x) + Eigen::Vector3d(1, 0, 0))).norm(), 1e-9);
  EXPECT_LT((t.jacobian(x) - init->matrix().topLeftCorner<3, 3>()).norm(), 1e-9);
}

TEST(BSplineEngine, AnalysisIsTheAdjointOfSynthesis) {
  Geometry img = cube(11, {1.5, 1.5, 2.5});
  const Geometry lat = BSplineTransform::lattice_covering(img, 5);
  const auto tab = detail::make_tables(img, lat);
  std::mt19937 rng(5);
  std::normal_distribution<double> N(0, 1);
  std::vector<Eigen::Vector3d> c(lat.voxel_count()), d(img.voxel_count()), Sc, Ad;
  for (auto& v : c) v = Eigen::Vector3d(N(rng), N(rng), N(rng));
  for (auto& v : d) v = Eigen::Vector3d(N(rng), N(rng), N(rng));
  for (std::array<int, 3> ord : {std::array<int, 3>{0, 0, 0}, std::array<int, 3>{0, 1, 0}}) {
    detail::synthesize(tab, c, ord, Sc);
    detail::analyze(tab, d, ord, Ad);
    double a = 0, b = 0;
    for (std::size_t i = 0; i < d.size(); ++i) a += Sc[i].dot(d[i]);
    for (std::size_t i = 0; i < c.size(); ++i) b += c[i].dot(Ad[i]);
    EXPECT_NEAR(a, b, 1e-9 * std::abs(a) + 1e-9);
  }
  // Synthesis agrees with the transform's own evaluation.
  BSplineTransform t(lat);
  t.coefficients() = c;
  detail::synthesize(tab, c, {0, 0, 0}, Sc);
  EXPECT_LT((Sc[img.linear_index(3, 7, 5)] - t.displacement(img.voxel_world(3, 7, 5))).norm(), 1e-9);
}

// The sample-only synthesis / analysis and the per-voxel Jacobians (session 6) give exactly the dense
// passes' values: the FFD's fields and reports stay bit-identical.
TEST(BSplineEngine, SampleSynthesisAnalysisAndJacobiansAreBitIdenticalToTheDensePasses) {
  Geometry img = cube(13, {1.5, 1.5, 2.5});
  img.size = {13, 11, 9};
  const Geometry lat = BSplineTransform::lattice_covering(img, 5);
  const auto tab = detail::make_tables(img, lat);
  std::mt19937 rng(7);
  std::normal_distribution<double> N(0, 1);
  std::vector<Eigen::Vector3d> c(lat.voxel_count());
  for (auto& v : c) v = Eigen::Vector3d(N(rng), N(rng), N(rng));
  std::vector<int> voxels;  // ascending, ~1/3 of the voxels; slab 4 and row 3 of every slab left out
  for (int v = 0; v < static_cast<int>(img.voxel_count()); ++v)
    if (v / (13 * 11) != 4 && (v / 13) % 11 != 3 && std::uniform_real_distribution<double>(0, 1)(rng) < 0.35) voxels.push_back(v);
  std::vector<Eigen::Vector3d> values(voxels.size()), dense(img.voxel_count(), Eigen::Vector3d::Zero()), a, b, Sc, at;
  for (std::size_t s = 0; s < voxels.size(); ++s) dense[voxels[s]] = values[s] = Eigen::Vector3d(N(rng), N(rng), N(rng));
  for (std::array<int, 3> ord : {std::array<int, 3>{0, 0, 0}, std::array<int, 3>{1, 0, 0}, std::array<int, 3>{0, 0, 1}}) {
    detail::synthesize(tab, c, ord, Sc);
    detail::synthesize_at(tab, c, ord, voxels, at);
    ASSERT_EQ(at.size(), voxels.size());
    for (std::size_t s = 0; s < voxels.size(); ++s) EXPECT_EQ(at[s], Sc[voxels[s]]);
    detail::analyze(tab, dense, ord, a);
    ASSERT_TRUE(detail::analyze_at(tab, voxels, values, ord, b));
    EXPECT_EQ(a, b);
  }
  std::vector<int> unsorted = voxels;
  std::swap(unsorted[0], unsorted[1]);
  EXPECT_FALSE(detail::analyze_at(tab, unsorted, values, {0, 0, 0}, b));
  // Unsorted voxels (and repeats) take synthesize_at's dense route: the same values.
  unsorted.push_back(unsorted[5]);
  detail::synthesize(tab, c, {0, 0, 0}, Sc);
  detail::synthesize_at(tab, c, {0, 0, 0}, unsorted, at);
  for (std::size_t s = 0; s < unsorted.size(); ++s) EXPECT_EQ(at[s], Sc[unsorted[s]]);
  std::vector<int> visits(img.voxel_count(), 0);
  detail::for_each_value(tab, c, [&](std::ptrdiff_t v, const Eigen::Vector3d& u) {
    ++visits[v];
    EXPECT_EQ(u, Sc[v]);
  });
  for (int n : visits) EXPECT_EQ(n, 1);
  std::array<std::vector<Eigen::Vector3d>, 3> col;
  const std::array<std::array<int, 3>, 3> ord = {{{1, 0, 0}, {0, 1, 0}, {0, 0, 1}}};
  for (int d = 0; d < 3; ++d) detail::synthesize(tab, c, ord[d], col[d]);
  std::vector<int> seen(img.voxel_count(), 0);
  detail::for_each_jacobian(tab, c, [&](std::ptrdiff_t v, const Eigen::Matrix3d& G) {
    ++seen[v];
    for (int d = 0; d < 3; ++d) EXPECT_EQ(Eigen::Vector3d(G.col(d)), col[d][v]);
  });
  for (int n : seen) EXPECT_EQ(n, 1);
}

// BSplineTransform::rasterise takes separable passes on a grid along the lattice (no or an affine
// initial transform): the per-voxel apply(x) − x up to rounding; any other grid or initial
// transform goes through apply() itself.
TEST(BSplineTransform, RasteriseMatchesApplyOnAlignedAndRotatedGrids) {
  Geometry img = cube(12, {1.5, 1.25, 2.5});
  img.size = {12, 10, 7};
  std::mt19937 rng(3);
  std::normal_distribution<double> N(0, 1);
  Eigen::Matrix4d A = Eigen::Matrix4d::Identity();
  A.topLeftCorner<3, 3>() += 0.05 * Eigen::Matrix3d::Random();
  A.topRightCorner<3, 1>() = Eigen::Vector3d(2, -1, 0.5);
  const TransformPtr affine = std::make_shared<AffineTransform>(A);
  for (const TransformPtr& init : {TransformPtr(), affine}) {
    BSplineTransform t(BSplineTransform::lattice_covering(img, 4), init);
    for (auto& v : t.coefficients()) v = Eigen::Vector3d(N(rng), N(rng), N(rng));
    Geometry rotated = img;  // not along the lattice: the per-voxel route
    rotated.direction = Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitZ()).toRotationMatrix();
    for (const Geometry& g : {img, rotated}) {
      const DisplacementField u = t.rasterise(g);
      ASSERT_EQ(u.voxels.size(), g.voxel_count());
      double worst = 0;
      for (int k = 0; k < g.size[2]; ++k)
        for (int j = 0; j < g.size[1]; ++j)
          for (int i = 0; i < g.size[0]; ++i) {
            const Eigen::Vector3d x = g.voxel_world(i, j, k);
            worst = std::max(worst, (u.at(i, j, k).cast<double>() - (t.apply(x) - x)).norm());
          }
      EXPECT_LT(worst, 1e-5) << (init ? "affine initial" : "no initial");  // float output of ~3 mm vectors
    }
  }
}

// NMI with the joint histogram of an earlier value evaluation at the same positions: the same value
// and gradient as a full evaluation.
TEST(Metric, NmiGradientFromAReusedJointHistogramIsBitIdentical) {
  const Geometry g = cube(18, {2, 2, 2});
  const Texture tex(18);
  const ImageF f = detail::rescale(make_image(g, tex), {0, 2.5}, 31, 0);
  const ImageF m = detail::rescale(make_image(g, [&](const Eigen::Vector3d& x) { return tex(x + Eigen::Vector3d(0.9, 0.4, 0)); }),
                                   {0, 2.5}, 31, 0);
  detail::SampleSet S = detail::make_samples(f, m, Mask(g, 1), 1.0, MovingInterpolation::Cubic);
  std::vector<Eigen::Vector3f> pos(S.voxel.size()), other(S.voxel.size()), g1, g2;
  for (std::size_t s = 0; s < pos.size(); ++s) {
    const int v = S.voxel[s];
    pos[s] = Eigen::Vector3f(v % 18 + 0.3f * std::sin(0.5f * v), (v / 18) % 18 + 0.2f, v / 324 - 0.4f);
    other[s] = pos[s] + Eigen::Vector3f(0.5f, 0, 0);
  }
  detail::Metric metric(detail::MetricKind::NMI, 32);
  const auto full = metric.evaluate(S, pos, &g1);
  metric.evaluate(S, pos, nullptr);
  const std::vector<std::int64_t> joint = metric.last_joint();
  metric.evaluate(S, other, nullptr);  // the scratch now holds another evaluation
  const auto reused = metric.evaluate(S, pos, &g2, &joint);
  EXPECT_EQ(full.value, reused.value);
  EXPECT_EQ(full.valid, reused.valid);
  ASSERT_EQ(g1.size(), g2.size());
  for (std::size_t s = 0; s < g1.size(); ++s) EXPECT_EQ(g1[s], g2[s]);
}

TEST(Metric, NmiGradientMatchesFiniteDifferences) {
  const Geometry g = cube(20, {2, 2, 2});
  const Texture tex(20);
  ImageF f = detail::rescale(make_image(g, tex), {0, 2.5}, 31, 0);
  ImageF m = detail::rescale(make_image(g, [&](const Eigen::Vector3d& x) { return tex(x + Eigen::Vector3d(1.3, 0, 0)); }),
                             {0, 2.5}, 31, 0);
  detail::SampleSet S;
  S.fixed_geometry = g;
  S.moving = m;
  for (std::size_t v = 0; v < f.voxels.size(); ++v) {
    S.voxel.push_back(static_cast<int>(v));
    S.fixed.push_back(f.voxels[v]);
  }
  std::vector<Eigen::Vector3f> pos(S.voxel.size()), grad;
  for (std::size_t s = 0; s < pos.size(); ++s) {
    const int v = S.voxel[s];
    pos[s] = Eigen::Vector3f(v % 20 + 0.31f, (v / 20) % 20 + 0.17f, v / 400 + 0.23f);
    if (pos[s][0] > 18.5f) pos[s][0] = 18.5f;
    if (pos[s][1] > 18.5f) pos[s][1] = 18.5f;
    if (pos[s][2] > 18.5f) pos[s][2] = 18.5f;
  }
  for (MovingInterpolation interp : {MovingInterpolation::Linear, MovingInterpolation::Cubic})
  for (detail::MetricKind kind : {detail::MetricKind::NMI, detail::MetricKind::SSD, detail::MetricKind::NCC}) {
    S.interpolation = interp;
    if (interp == MovingInterpolation::Cubic) detail::cubic_moving(m, S.moving, S.moving_bad);
    detail::Metric metric(kind, 32);
    metric.evaluate(S, pos, &grad);
    // Directional derivative along a uniform shift of all samples in x vs finite differences.
    double analytic = 0;
    for (const auto& gv : grad) analytic += gv[0];
    const float h = 1e-2f;
    auto shifted = pos;
    for (auto& q : shifted) q[0] += h;
    const double ep = metric.evaluate(S, shifted, nullptr).value;
    for (auto& q : shifted) q[0] -= 2 * h;
    const double em = metric.evaluate(S, shifted, nullptr).value;
    const double fd = (ep - em) / (2 * h);
    EXPECT_NEAR(analytic, fd, 0.05 * std::abs(fd) + 1e-6) << "metric " << static_cast<int>(kind) << " "
                                                          << interpolation_name(interp);
  }
  // At identity every sample sits on a voxel centre. Cubic sampling is exact there (interpolating
  // spline) and smooth across: the one-sided difference quotients of the SSD under a uniform
  // shift agree, and the analytic gradient matches them. Trilinear sampling has a kink there:
  // its quotients differ, and its gradient is the forward one (the NMI stall's cause).
  std::vector<Eigen::Vector3f> at(S.voxel.size());
  for (std::size_t q = 0; q < at.size(); ++q) {
    const int v = S.voxel[q];
    at[q] = Eigen::Vector3f(std::min(v % 20, 18), (v / 20) % 20, v / 400);
  }
  double kink[2] = {0, 0};
  for (MovingInterpolation interp : {MovingInterpolation::Linear, MovingInterpolation::Cubic}) {
    S.interpolation = interp;
    if (interp == MovingInterpolation::Cubic)
      detail::cubic_moving(m, S.moving, S.moving_bad);
    else
      S.moving = m;
    detail::Metric ssd(detail::MetricKind::SSD, 32);  // no histogram quantisation or clamping
    auto e = [&](float dx) {
      auto p = at;
      for (auto& q : p) q[0] += dx;
      return ssd.evaluate(S, p, nullptr).value;
    };
    const float h = 2e-3f;  // the cubic quotients differ by ~h·E'', the linear ones by the kink
    const double forward = (e(h) - e(0)) / h, backward = (e(0) - e(-h)) / h;
    kink[interp == MovingInterpolation::Cubic] = std::abs(forward - backward) / (std::abs(forward) + std::abs(backward));
    if (interp == MovingInterpolation::Cubic) {
      ssd.evaluate(S, at, &grad);
      double analytic = 0;
      for (const auto& gv : grad) analytic += gv[0];
      EXPECT_NEAR(analytic, 0.5 * (forward + backward), 0.05 * std::abs(forward) + 1e-6);
    }
  }
  std::printf("one-sided quotient mismatch at the voxel centres: linear %.4f, cubic %.5f\n", kink[0], kink[1]);
  EXPECT_LT(kink[1], 0.01) << "cubic: one-sided quotients differ";
  EXPECT_GT(kink[0], 5 * kink[1]) << "linear " << kink[0] << " cubic " << kink[1];
}

// ---- landmarks --------------------------------------------------------------------------

TEST(LandmarkAlign, RecoversRigidSimilarityAndAffineExactly) {
  const std::vector<Eigen::Vector3d> p = {{0, 0, 0}, {50, 0, 0}, {0, 40, 0}, {0, 0, 30}, {20, 20, 20}, {-10, 5, 12}};
  const AffineTransform R = AffineTransform::from_parameters({0.1, -0.2, 0.3}, {5, -3, 8});
  const AffineTransform Sm = AffineTransform::from_parameters({0.1, -0.2, 0.3}, {5, -3, 8}, Eigen::Vector3d::Constant(1.1));
  const AffineTransform A = AffineTransform::from_parameters({0.1, -0.2, 0.3}, {5, -3, 8}, {1.1, 0.9, 1.05}, {0.05, -0.02, 0.1});
  for (auto [T, model] : {std::pair{R, LandmarkModel::Rigid}, std::pair{Sm, LandmarkModel::Similarity},
                          std::pair{A, LandmarkModel::Affine}}) {
    std::vector<Eigen::Vector3d> q;
    for (const auto& x : p) q.push_back(T.apply(x));
    const auto r = align_landmarks(p, q, model);
    EXPECT_LT((r.transform.matrix() - T.matrix()).norm(), 1e-8);
    EXPECT_LT(r.rms_mm, 1e-8);
  }
  // A rigid fit to a reflected configuration is still a proper rotation.
  std::vector<Eigen::Vector3d> q;
  for (const auto& x : p) q.push_back(Eigen::Vector3d(-x[0], x[1], x[2]));
  const Eigen::Matrix3d Rq = align_landmarks(p, q, LandmarkModel::Rigid).transform.matrix().topLeftCorner<3, 3>();
  EXPECT_GT(Rq.determinant(), 0);
}

TEST(LandmarkAlign, DegenerateConfigurationsAreClearErrors) {
  const std::vector<Eigen::Vector3d> same = {{1, 1, 1}, {1, 1, 1}, {1, 1, 1}};
  const std::vector<Eigen::Vector3d> line = {{0, 0, 0}, {1, 1, 1}, {2, 2, 2}, {5, 5, 5}};
  const std::vector<Eigen::Vector3d> plane = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {1, 1, 0}};
  EXPECT_THROW(align_landmarks(same, same, LandmarkModel::Rigid), Error);
  EXPECT_THROW(align_landmarks(line, line, LandmarkModel::Similarity), Error);
  EXPECT_THROW(align_landmarks(plane, plane, LandmarkModel::Affine), Error);
  EXPECT_NO_THROW(align_landmarks(plane, plane, LandmarkModel::Rigid));
  EXPECT_THROW(align_landmarks(std::vector<Eigen::Vector3d>(plane.begin(), plane.begin() + 2),
                               std::vector<Eigen::Vector3d>(plane.begin(), plane.begin() + 2), LandmarkModel::Rigid),
               Error);
}

// ---- intensity affine ---------------------------------------------------------------------

TEST(AffineRegistration, RecoversAKnownAffineWithNmi) {
  const Geometry g = cube(40, {2, 2, 2});
  const Texture tex(32);
  const AffineTransform truth =
      AffineTransform::from_parameters({0.05, -0.04, 0.06}, {2.5, -1.5, 2}, {1.04, 0.97, 1.02}, {0.03, 0, -0.02});
  // F(x) = M(T(x)) with M = tex; moving intensities remapped non-monotonically (multimodal).
  const ImageF fixed = make_image(g, [&](const Eigen::Vector3d& x) { return tex(truth.apply(x)); });
  const ImageF moving = make_image(g, [&](const Eigen::Vector3d& x) {
    const double v = tex(x);
    return std::sin(2.0 * v) + 0.3 * v;
  });
  AffineParams p;
  p.levels = 2;
  const auto r = AffineRegistration(p).run(fixed, moving, null_progress());
  double ss = 0;
  int n = 0;
  for (int k = 8; k < 32; k += 3)
    for (int j = 8; j < 32; j += 3)
      for (int i = 8; i < 32; i += 3) {
        const Eigen::Vector3d x = g.voxel_world(i, j, k);
        ss += (r.transform.apply(x) - truth.apply(x)).squaredNorm();
        ++n;
      }
  EXPECT_LT(std::sqrt(ss / n), 0.2) << r.report.to_json().dump();
  EXPECT_GT(r.report.iterations, 0);
}

TEST(AffineRegistration, RigidRecoversRotationAndTranslationWithSsd) {
  const Geometry g = cube(36, {2, 2, 2});
  const Texture tex(30, 11);
  const AffineTransform truth = AffineTransform::from_parameters({0.0, 0.05, -0.07}, {-2, 3, 1});
  const ImageF fixed = make_image(g, [&](const Eigen::Vector3d& x) { return tex(truth.apply(x)); });
  const ImageF moving = make_image(g, tex);
  AffineParams p;
  p.rigid = true;
  p.metric = SimilarityMetric::SSD;
  p.levels = 2;
  const auto r = AffineRegistration(p).run(fixed, moving, null_progress());
  const Eigen::Matrix4d diff = r.transform.matrix() - truth.matrix();
  const Eigen::Vector3d dt = diff.topRightCorner<3, 1>();
  const Eigen::Matrix3d dA = diff.topLeftCorner<3, 3>();
  EXPECT_LT(dt.norm(), 0.3);
  EXPECT_LT(dA.norm(), 0.01);
}

// ---- FFD -----------------------------------------------------------------------------------

namespace {
struct FfdCase {
  Geometry g;
  Texture tex{34};
  double amp = 3;
  ImageF fixed, moving;
  FfdCase(int n, Eigen::Vector3d spacing, bool multimodal) : g(cube(n, spacing)) {
    fixed = make_image(g, [&](const Eigen::Vector3d& x) { return tex(x + true_u(x, amp)); });
    moving = make_image(g, [&](const Eigen::Vector3d& x) {
      const double v = tex(x);
      return multimodal ? std::sin(2.0 * v) + 0.3 * v : v;
    });
  }
};

// The small two-level FFD of the session-9 tests: 8 mm final spacing, max_iterations at the finest level.
FfdParams two_level_ffd(int max_iterations) {
  FfdParams p;
  p.spacing_mm = 8;
  p.levels = 2;
  p.max_iterations = max_iterations;
  return p;
}

// The same registration on 1 and on 3 OpenMP threads (its results must not depend on the count).
std::pair<FfdResult, FfdResult> run_on_one_and_three_threads(const FfdParams& p, const ImageF& fixed,
                                                             const ImageF& moving) {
  const int saved = omp_get_max_threads();
  omp_set_num_threads(1);
  auto a = FfdRegistration(p).run(fixed, moving, null_progress());
  omp_set_num_threads(3);
  auto b = FfdRegistration(p).run(fixed, moving, null_progress());
  omp_set_num_threads(saved);
  return {std::move(a), std::move(b)};
}

// Both lattices hold bit-identical control-point coefficients.
::testing::AssertionResult identical_coefficients(const FfdResult& a, const FfdResult& b) {
  const auto &ca = a.transform.coefficients(), &cb = b.transform.coefficients();
  if (ca.size() != cb.size()) return ::testing::AssertionFailure() << ca.size() << " vs " << cb.size() << " nodes";
  for (std::size_t i = 0; i < ca.size(); ++i)
    if (ca[i] != cb[i]) return ::testing::AssertionFailure() << "node " << i << " differs";
  return ::testing::AssertionSuccess();
}

// The largest control-point difference between two lattices of the same size (mm).
double largest_coefficient_difference(const FfdResult& a, const FfdResult& b) {
  double m = 0;
  for (std::size_t i = 0; i < a.transform.coefficients().size(); ++i)
    m = std::max(m, (a.transform.coefficients()[i] - b.transform.coefficients()[i]).norm());
  return m;
}
}  // namespace

TEST(FfdRegistration, RecoversASmoothDeformationMonoAndMultiModal) {
  FfdCase mono(40, {2, 2, 2}, false), multi(40, {2, 2, 2}, true);
  FfdParams p;
  p.spacing_mm = 10;
  p.levels = 2;
  p.max_iterations = 40;
  const double before = rmse_zero(mono.g, mono.amp, 12);
  const auto rm = FfdRegistration(p).run(mono.fixed, mono.moving, null_progress());
  const auto rx = FfdRegistration(p).run(multi.fixed, multi.moving, null_progress());
  const double em = field_rmse(rm.transform, mono.g, mono.amp, 12);
  const double ex = field_rmse(rx.transform, multi.g, multi.amp, 12);
  EXPECT_LT(em, 0.1 * before) << "before " << before << " after " << em;
  EXPECT_LT(ex, 2.0 * em + 0.05) << "mono " << em << " multi " << ex;
  EXPECT_GT(rm.report.details["jacobian_min"].get<double>(), 0);
  EXPECT_EQ(rm.report.details["levels"].size(), 2u);
  // SSD and NCC on the mono-modal pair.
  for (SimilarityMetric metric : {SimilarityMetric::SSD, SimilarityMetric::NCC}) {
    FfdParams q = p;
    q.metric = metric;
    const auto r = FfdRegistration(q).run(mono.fixed, mono.moving, null_progress());
    EXPECT_LT(field_rmse(r.transform, mono.g, mono.amp, 12), 0.2 * before) << static_cast<int>(metric);
  }
}

TEST(FfdRegistration, NormalisedDataTermIsIndependentOfTheMetricScale) {
  // With the data term normalised by its RMS gradient at the start, scaling the data term by 10
  // (metric_weight; the same as a metric whose values are 10x larger) leaves the field unchanged;
  // without normalisation the same scaling weakens the bending by 10 and changes the field.
  FfdCase c(32, {2, 2, 2}, false);
  FfdParams p;
  p.metric = SimilarityMetric::SSD;
  p.spacing_mm = 12;
  p.levels = 2;
  p.max_iterations = 20;
  p.bending = 300;
  p.normalise_metric = MetricNormalisation::On;
  const auto a = FfdRegistration(p).run(c.fixed, c.moving, null_progress());
  p.metric_weight = 10;
  const auto b = FfdRegistration(p).run(c.fixed, c.moving, null_progress());
  EXPECT_TRUE(a.report.details["normalise_metric"].get<bool>());
  const double rms_a = a.report.details["data_gradient_rms"].get<double>();
  const double rms_b = b.report.details["data_gradient_rms"].get<double>();
  EXPECT_NEAR(rms_b / rms_a, 10.0, 1e-9);
  EXPECT_NEAR(a.report.details["data_scale"].get<double>(), b.report.details["data_scale"].get<double>(), 1e-9 * a.report.details["data_scale"].get<double>());
  EXPECT_LT(largest_coefficient_difference(a, b), 1e-4) << "normalised: mm";
  EXPECT_LT(field_rmse(a.transform, c.g, c.amp, 10), 0.6 * rmse_zero(c.g, c.amp, 10));   // 1.13 of 2.25 mm
  EXPECT_GT(a.report.details["jacobian_min"].get<double>(), 0);
  // Off (the default): the scaling changes the balance, hence the field.
  p.normalise_metric = MetricNormalisation::Off;
  p.metric_weight = 1;
  const auto d = FfdRegistration(p).run(c.fixed, c.moving, null_progress());
  EXPECT_FALSE(d.report.details["normalise_metric"].get<bool>());
  p.metric_weight = 10;
  const auto e = FfdRegistration(p).run(c.fixed, c.moving, null_progress());
  EXPECT_GT(largest_coefficient_difference(d, e), 1e-2) << "unnormalised: mm";
  EXPECT_FALSE(ffd_normalises_metric(FfdParams{}));
  FfdParams n;
  n.normalise_metric = MetricNormalisation::On;
  EXPECT_EQ(ffd_bending_weight(n), 450);
  EXPECT_EQ(ffd_bending_coarsest_weight(n), 600);
  EXPECT_EQ(ffd_bending_coarsest_weight(FfdParams{}), 600);  // NMI's default (session 14)
  EXPECT_EQ(ffd_bending_weight(FfdParams{}), 600);
  p.metric_weight = 0;
  EXPECT_THROW(FfdRegistration(p).run(c.fixed, c.moving, null_progress()), Error);
}

TEST(FfdRegistration, AnisotropicVoxelsAndAnInitialAffine) {
  // 0.684 x 0.684 x 2.5 mm voxels, as breast MRI; moving = fixed content under an affine init.
  Geometry g;
  g.size = {72, 72, 20};
  g.spacing = {0.684, 0.684, 2.5};
  g.origin = -0.5 * Eigen::Vector3d(71 * 0.684, 71 * 0.684, 19 * 2.5);
  const Texture tex(24, 19);
  auto init = std::make_shared<AffineTransform>(AffineTransform::from_parameters({0, 0, 0.05}, {1.5, -1, 0.5}));
  const double amp = 1.5;
  const ImageF fixed = make_image(g, [&](const Eigen::Vector3d& x) { return tex(init->apply(x) + true_u(x, amp)); });
  const ImageF moving = make_image(g, tex);
  FfdParams p;
  p.spacing_mm = 8;
  p.levels = 2;
  p.max_iterations = 30;
  const auto r = FfdRegistration(p).initial(init).run(fixed, moving, null_progress());
  // The recovered FFD part should match true_u inside.
  double ss = 0, ss0 = 0;
  int n = 0;
  for (int k = 5; k < 15; ++k)
    for (int j = 14; j < 58; j += 3)
      for (int i = 14; i < 58; i += 3) {
        const Eigen::Vector3d x = g.voxel_world(i, j, k);
        ss += (r.transform.apply(x) - init->apply(x) - true_u(x, amp)).squaredNorm();
        ss0 += true_u(x, amp).squaredNorm();
        ++n;
      }
  EXPECT_LT(std::sqrt(ss / n), 0.3 * std::sqrt(ss0 / n));
  EXPECT_GT(r.report.details["jacobian_min"].get<double>(), 0);
}

// The report's final det J statistics are those of ffd_jacobian_determinant on the fixed grid (inside
// the mask when given), whether they come from the finest level's own determinants (no or an affine
// initial transform) or are recomputed (a field as initial transform).
TEST(FfdRegistration, ReportedJacobianStatisticsAreThoseOfTheFinalTransform) {
  FfdCase c(24, {2, 2, 2.5}, false);
  Mask half(c.g);
  for (int k = 0; k < c.g.size[2]; ++k)
    for (int j = 0; j < c.g.size[1]; ++j)
      for (int i = 0; i < c.g.size[0] / 2 + 4; ++i) half.at(i, j, k) = 1;
  DisplacementField shift(c.g, Eigen::Vector3f(0.3f, -0.2f, 0.1f));
  const TransformPtr field_init = std::make_shared<FieldTransform>(shift);
  const FfdParams p = two_level_ffd(20);
  for (int variant = 0; variant < 3; ++variant) {
    FfdRegistration ffd(p);
    if (variant == 1) ffd.fixed_mask(half);
    if (variant == 2) ffd.initial(field_init);
    const auto r = ffd.run(c.fixed, c.moving, null_progress());
    const ImageF det = ffd_jacobian_determinant(r.transform, c.g);
    double jmin = std::numeric_limits<double>::infinity(), jmax = -jmin;
    for (std::size_t v = 0; v < det.voxels.size(); ++v) {
      if (variant == 1 && !half.voxels[v]) continue;
      jmin = std::min(jmin, static_cast<double>(det.voxels[v]));
      jmax = std::max(jmax, static_cast<double>(det.voxels[v]));
    }
    EXPECT_EQ(r.report.details["jacobian_min"].get<double>(), jmin) << "variant " << variant;
    EXPECT_EQ(r.report.details["jacobian_max"].get<double>(), jmax) << "variant " << variant;
    EXPECT_LT(jmin, 1.0);  // a deformation was recovered (det J not 1 everywhere)
  }
}

// Line-search trials in closed form (u0 + t·ud at the samples, the bending energy's quadratic in t)
// take the same path as trials evaluated from scratch: the same iterations and evaluations per level
// and the same lattice up to rounding, for CG and L-BFGS, mono- and multi-modal; with a
// linear-elastic penalty the trials go from scratch (the same result as switched off).
TEST(FfdRegistration, ClosedFormLineTrialsFollowTheFromScratchPath) {
  for (const bool multimodal : {false, true})
    for (const FfdOptimiser opt : {FfdOptimiser::CG, FfdOptimiser::LBFGS})
      for (const double elastic : {0.0, 0.05}) {
        FfdCase c(24, {2, 2, 2.5}, multimodal);
        FfdParams p = two_level_ffd(25);
        p.optimiser = opt;
        p.linear_elastic = elastic;
        FfdParams q = p;
        q.closed_form_line_trials = false;
        const auto a = FfdRegistration(p).run(c.fixed, c.moving, null_progress());
        const auto b = FfdRegistration(q).run(c.fixed, c.moving, null_progress());
        const auto &la = a.report.details["levels"], &lb = b.report.details["levels"];
        ASSERT_EQ(la.size(), lb.size());
        for (std::size_t l = 0; l < la.size(); ++l) {
          EXPECT_EQ(la[l]["iterations"], lb[l]["iterations"]) << multimodal << " " << static_cast<int>(opt) << " level " << l;
          EXPECT_EQ(la[l]["evaluations"], lb[l]["evaluations"]);
          EXPECT_NEAR(la[l]["energy_after"].get<double>(), lb[l]["energy_after"].get<double>(), 1e-12);
        }
        double worst = 0;
        for (std::size_t n = 0; n < a.transform.coefficients().size(); ++n)
          worst = std::max(worst, (a.transform.coefficients()[n] - b.transform.coefficients()[n]).norm());
        EXPECT_LT(worst, 1e-9) << "mm";
        EXPECT_GT(la[0]["iterations"].get<int>(), 3);  // the line search did run
      }
}

// The levels before the finest use min(bins, coarse_bins) bins (session 9): a 2-level run with 128 /
// 32 bins has the coarse level of an all-32-bin run (intensities scaled to its bin units: equal up to
// the rounding of that scaling), reports each level's count, and the default (64 / 64) is one count.
TEST(FfdRegistration, CoarseLevelsUseTheCoarseBinCount) {
  FfdCase c(24, {2, 2, 2.5}, true);
  FfdParams p = two_level_ffd(20);
  p.bins = 128;
  p.coarse_bins = 32;
  FfdParams q = p;
  q.bins = 32;
  const auto a = FfdRegistration(p).run(c.fixed, c.moving, null_progress());
  const auto b = FfdRegistration(q).run(c.fixed, c.moving, null_progress());
  const auto &la = a.report.details["levels"], &lb = b.report.details["levels"];
  EXPECT_EQ(la[0]["bins"], 32);
  EXPECT_EQ(la[1]["bins"], 128);
  EXPECT_EQ(lb[1]["bins"], 32);
  EXPECT_EQ(la[0]["iterations"], lb[0]["iterations"]);
  // The rounding of the bin-unit scaling: 2.1e-6 with session 13's overlap rule (fixed-domain, its
  // border-extended moving image), under 1e-6 with drop.
  EXPECT_NEAR(la[0]["nmi_after"].get<double>(), lb[0]["nmi_after"].get<double>(), 1e-5);
  EXPECT_NE(la[1]["nmi_after"].get<double>(), lb[1]["nmi_after"].get<double>());  // the finest level: 128 bins
  const auto d = FfdRegistration(FfdParams{}).run(c.fixed, c.moving, null_progress());
  for (const auto& l : d.report.details["levels"]) EXPECT_EQ(l["bins"], 64);
  FfdParams bad;
  bad.coarse_bins = 4;
  EXPECT_THROW(FfdRegistration(bad).run(c.fixed, c.moving, null_progress()), Error);
}

TEST(FfdRegistration, ResultsDoNotDependOnTheThreadCount) {
  FfdCase c(32, {2, 2, 2}, true);
  FfdParams p;
  p.spacing_mm = 12;
  p.levels = 2;
  p.max_iterations = 10;
  p.log_jacobian = 1e-3;
  p.linear_elastic = 1e-3;
  const auto [a, b] = run_on_one_and_three_threads(p, c.fixed, c.moving);
  ASSERT_TRUE(identical_coefficients(a, b));
  EXPECT_EQ(a.report.iterations, b.report.iterations);
  // With the affine stage first (session 17): its matrix too.
  p.affine_first = FfdAffineFirst::Affine;
  const auto [af, bf] = run_on_one_and_three_threads(p, c.fixed, c.moving);
  ASSERT_TRUE(identical_coefficients(af, bf));
  EXPECT_EQ(af.report.details["affine"]["matrix_ras"], bf.report.details["affine"]["matrix_ras"]);
}

// image_levels (session 5): the coarse lattice levels share the coarsest image of a shorter
// pyramid. image_levels = levels is the default run, bit for bit; image_levels 1 runs both lattice
// levels on the full-resolution image (its grid in the report), still recovers the deformation.
TEST(FfdRegistration, ImageLevelsDecoupleThePyramidFromTheLattice) {
  FfdCase c(32, {2, 2, 2}, false);
  FfdParams p;
  p.spacing_mm = 10;
  p.levels = 2;
  p.max_iterations = 10;
  const auto a = FfdRegistration(p).run(c.fixed, c.moving, null_progress());
  FfdParams same = p;
  same.image_levels = 2;
  const auto b = FfdRegistration(same).run(c.fixed, c.moving, null_progress());
  ASSERT_TRUE(identical_coefficients(a, b));
  EXPECT_EQ(a.report.details["image_levels"].get<int>(), 2);
  EXPECT_EQ(a.report.details["levels"][0]["grid"][0].get<int>(), 16);
  FfdParams one = p;
  one.image_levels = 1;
  const auto r = FfdRegistration(one).run(c.fixed, c.moving, null_progress());
  const auto& lv = r.report.details["levels"];
  ASSERT_EQ(lv.size(), 2u);
  EXPECT_EQ(r.report.details["image_levels"].get<int>(), 1);
  EXPECT_EQ(r.report.details["pyramid_levels"].get<int>(), 2);
  for (int l = 0; l < 2; ++l) EXPECT_EQ(lv[l]["grid"][0].get<int>(), 32) << "level " << l;
  EXPECT_DOUBLE_EQ(lv[0]["control_spacing_mm"].get<double>(), 20);
  EXPECT_DOUBLE_EQ(lv[1]["control_spacing_mm"].get<double>(), 10);
  const double before = rmse_zero(c.g, c.amp, 12), after = field_rmse(r.transform, c.g, c.amp, 12);
  EXPECT_LT(after, 0.2 * before) << "before " << before << " after " << after;
  FfdParams bad = p;
  bad.levels = 9;
  bad.image_levels = 2;
  EXPECT_THROW(FfdRegistration(bad).run(c.fixed, c.moving, null_progress()), Error);
}

// sample_jitter (session 5): each sample moves by a fixed offset within ±amplitude voxels and takes
// the fixed image's cubic B-spline value there (analytic: the interpolator at that world point);
// deterministic; a sample that would leave the image keeps its voxel centre and value. The FFD with
// jitter is thread-count independent, still recovers the deformation, and refuses amplitudes > 0.5.
TEST(FfdRegistration, SampleJitterIsDeterministicAndInterpolatesTheFixedImage) {
  FfdCase c(24, {2, 2, 2}, false);
  const Mask all(c.fixed.geometry, 1);
  detail::SampleSet S = detail::make_samples(c.fixed, c.moving, all, 1.0, MovingInterpolation::Cubic, nullptr);
  const std::vector<float> centre = S.fixed;
  const auto off = detail::jitter_samples(S, c.fixed, 0.4, 7);
  detail::SampleSet S2 = detail::make_samples(c.fixed, c.moving, all, 1.0, MovingInterpolation::Cubic, nullptr);
  const auto off2 = detail::jitter_samples(S2, c.fixed, 0.4, 7);
  const CubicBSplineInterpolator spline(c.fixed);
  const auto [lo, hi] = std::minmax_element(c.fixed.voxels.begin(), c.fixed.voxels.end());
  double max_off = 0, mean_abs = 0, worst = 0;
  std::size_t kept = 0;
  for (std::size_t q = 0; q < S.voxel.size(); ++q) {
    ASSERT_EQ(off[q], off2[q]);
    ASSERT_EQ(S.fixed[q], S2.fixed[q]);
    max_off = std::max(max_off, off[q].cwiseAbs().maxCoeff());
    mean_abs += off[q].cwiseAbs().sum() / 3;
    const int v = S.voxel[q];
    const Eigen::Vector3d idx(v % 24 + off[q][0], (v / 24) % 24 + off[q][1], v / 576 + off[q][2]);
    const Eigen::Vector3d x = c.fixed.geometry.origin + c.fixed.geometry.direction * c.fixed.geometry.spacing.cwiseProduct(idx);
    if (off[q].isZero()) {
      EXPECT_EQ(S.fixed[q], centre[q]);
      ++kept;
    } else if ((idx.array() >= 0).all() && (idx.array() <= 23).all()) {  // inside the border centres
      const double expect = std::clamp(spline(x), static_cast<double>(*lo), static_cast<double>(*hi));
      worst = std::max(worst, std::abs(S.fixed[q] - expect));
    }
  }
  mean_abs /= static_cast<double>(S.voxel.size());
  EXPECT_LE(max_off, 0.4);
  EXPECT_NEAR(mean_abs, 0.2, 0.02);  // uniform in ±0.4: mean |offset| 0.2
  EXPECT_LT(worst, 1e-4);
  EXPECT_LT(kept, S.voxel.size() / 10);
  FfdParams p;
  p.spacing_mm = 10;
  p.levels = 2;
  p.max_iterations = 10;
  p.sample_jitter = 0.5;
  FfdCase big(32, {2, 2, 2}, false);
  const auto [a, b] = run_on_one_and_three_threads(p, big.fixed, big.moving);
  ASSERT_TRUE(identical_coefficients(a, b));
  EXPECT_DOUBLE_EQ(a.report.details["sample_jitter"].get<double>(), 0.5);
  const double before = rmse_zero(big.g, big.amp, 12), after = field_rmse(a.transform, big.g, big.amp, 12);
  EXPECT_LT(after, 0.2 * before) << "before " << before << " after " << after;
  p.sample_jitter = 0.6;
  EXPECT_THROW(FfdRegistration(p).run(big.fixed, big.moving, null_progress()), Error);
}

// sample_gradient_weight (session 10): a subsampled level keeps voxel v with probability
// min(1, fraction (1 + W g_v / mean g) / (1 + W)), g = |grad F| per mm. Analytic case: a step
// edge along x (0 | 10) on anisotropic voxels. Only the two columns beside the step have a
// gradient (central differences 10 / (2 h)); they are 2 of the 40 columns, so there g / mean g =
// 20 and p = min(1, 0.25 · 21 / 2) = 1; elsewhere p = 0.25 / 2. W = 0 is the uniform hash draw,
// bit for bit; a constant image falls back to it; a NaN neighbour gives a one-sided difference.
TEST(FfdSampling, GradientWeightedDrawKeepsEveryEdgeVoxelAndThinsFlatRegions) {
  Geometry g;
  g.size = {40, 30, 12};
  g.spacing = {1.5, 1, 2};
  ImageF F(g), M(g);
  for (int k = 0; k < 12; ++k)
    for (int j = 0; j < 30; ++j)
      for (int i = 0; i < 40; ++i) F.voxels[g.linear_index(i, j, k)] = i < 20 ? 0.0f : 10.0f;
  M = F;
  const Mask all(g, 1);
  const std::size_t n = g.voxel_count();
  const detail::SampleSet uniform = detail::make_samples(F, M, all, 0.25, MovingInterpolation::Linear);
  const detail::SampleSet w0 = detail::make_samples(F, M, all, 0.25, MovingInterpolation::Linear, nullptr, 0.0);
  EXPECT_EQ(uniform.voxel, w0.voxel);

  const std::vector<float> p = detail::gradient_sampling_density(F, all, 0.25, 1.0);
  ASSERT_EQ(p.size(), n);
  EXPECT_FLOAT_EQ(p[g.linear_index(19, 4, 5)], 1.0f);
  EXPECT_FLOAT_EQ(p[g.linear_index(20, 4, 5)], 1.0f);
  EXPECT_FLOAT_EQ(p[g.linear_index(5, 4, 5)], 0.125f);
  EXPECT_FLOAT_EQ(p[g.linear_index(39, 29, 11)], 0.125f);

  const detail::SampleSet edge = detail::make_samples(F, M, all, 0.25, MovingInterpolation::Linear, nullptr, 1.0);
  std::size_t at_edge = 0, flat = 0;
  for (int v : edge.voxel) {
    const int i = v % 40;
    (i == 19 || i == 20 ? at_edge : flat) += 1;
  }
  EXPECT_EQ(at_edge, 2u * 30 * 12);  // every edge voxel
  const double flat_voxels = 38.0 * 30 * 12;
  EXPECT_NEAR(flat / flat_voxels, 0.125, 0.02);  // the hash draw at half the fraction
  // Deterministic: the same set again.
  EXPECT_EQ(detail::make_samples(F, M, all, 0.25, MovingInterpolation::Linear, nullptr, 1.0).voxel, edge.voxel);
  // fraction 1 keeps every voxel whatever W.
  EXPECT_EQ(detail::make_samples(F, M, all, 1.0, MovingInterpolation::Linear, nullptr, 1.0).voxel.size(), n);
  // A larger W moves more of the draw to the edge; the flat regions thin further.
  const std::vector<float> p4 = detail::gradient_sampling_density(F, all, 0.25, 4.0);
  EXPECT_FLOAT_EQ(p4[g.linear_index(5, 4, 5)], 0.05f);

  // A constant image has no gradient: the uniform draw.
  ImageF C(g);
  std::fill(C.voxels.begin(), C.voxels.end(), 3.0f);
  EXPECT_TRUE(detail::gradient_sampling_density(C, all, 0.25, 1.0).empty());
  EXPECT_EQ(detail::make_samples(C, C, all, 0.25, MovingInterpolation::Linear, nullptr, 1.0).voxel,
            detail::make_samples(C, C, all, 0.25, MovingInterpolation::Linear).voxel);
  // A NaN voxel: its neighbours take the one-sided difference away from it, not a NaN
  // probability. With (20, 4, 5) NaN, (19, 4, 5) sees F(19) − F(18) = 0 and (21, 4, 5) sees
  // F(22) − F(21) = 0 along x: both become flat voxels; the edge one row over is unchanged.
  ImageF N = F;
  N.voxels[g.linear_index(20, 4, 5)] = std::numeric_limits<float>::quiet_NaN();
  const std::vector<float> pn = detail::gradient_sampling_density(N, all, 0.25, 1.0);
  for (float x : pn) ASSERT_TRUE(std::isfinite(x));
  EXPECT_FLOAT_EQ(pn[g.linear_index(19, 4, 5)], 0.125f);
  EXPECT_FLOAT_EQ(pn[g.linear_index(21, 4, 5)], 0.125f);
  EXPECT_FLOAT_EQ(pn[g.linear_index(19, 3, 5)], 1.0f);
}

// overlap = fixed-domain (session 5b): an identity pair on grids half a voxel apart (the same smooth
// texture rendered on the fixed grid and on the grid shifted by +1 mm on every axis: the true field
// is zero). With samples dropped where they leave the moving image, the fixed grid's border rows sit
// on the moving image's edge at identity and the optimiser gains by pushing them out: a spurious
// field. With each level's samples fixed at its start (3 moving voxels inside) and the moving image
// border-extended, the recovered field stays ~0. Thread-count independent; a negative margin refused.
TEST(FfdRegistration, FixedDomainOverlapKeepsAnOffsetGridIdentityPairAtIdentity) {
  const Texture tex(32, 11);
  const Geometry gf = cube(32, {2, 2, 2});
  Geometry gm = gf;
  gm.origin += Eigen::Vector3d(1, 1, 1);
  const ImageF fixed = make_image(gf, [&](const Eigen::Vector3d& x) { return 100 * tex(x); });
  const ImageF moving = make_image(gm, [&](const Eigen::Vector3d& x) { return 100 * tex(x); });
  FfdParams p;
  p.metric = SimilarityMetric::SSD;
  p.spacing_mm = 12;
  p.levels = 2;
  p.max_iterations = 30;
  p.bending = 0.3;
  p.overlap = FfdOverlap::Drop;
  const auto drop = FfdRegistration(p).run(fixed, moving, null_progress());
  p.overlap = FfdOverlap::FixedDomain;
  const auto [a, b] = run_on_one_and_three_threads(p, fixed, moving);
  ASSERT_TRUE(identical_coefficients(a, b));
  // The default (Auto) on grids that differ: fixed-domain, bit for bit.
  p.overlap = FfdOverlap::Auto;
  const auto autod = FfdRegistration(p).run(fixed, moving, null_progress());
  EXPECT_TRUE(identical_coefficients(autod, a));
  EXPECT_EQ(autod.report.details["overlap"].get<std::string>(), "auto");
  EXPECT_EQ(autod.report.details["overlap_applied"].get<std::string>(), "fixed-domain");
  p.overlap = FfdOverlap::FixedDomain;
  const double e_drop = field_rmse(drop.transform, gf, 0, 0), e_fixed = field_rmse(a.transform, gf, 0, 0);
  std::printf("offset-grid identity pair, field RMS: drop %.4f mm, fixed-domain %.4f mm\n", e_drop, e_fixed);
  EXPECT_EQ(a.report.details["overlap"].get<std::string>(), "fixed-domain");
  EXPECT_EQ(drop.report.details["overlap"].get<std::string>(), "drop");
  const auto& lv = a.report.details["levels"];
  EXPECT_LT(lv[1]["samples"].get<std::size_t>(), lv[1]["samples_before_overlap"].get<std::size_t>());
  EXPECT_LT(e_fixed, 0.02);
  // On two grids both images are smoothed by half a voxel (session 15) and the pair stays at identity
  // (the fixed image alone smoothed gave a 0.14 mm spurious field here: a blur mismatch).
  EXPECT_EQ(a.report.details["smoothing_mm"], nlohmann::json({1.0, 1.0, 1.0}));
  EXPECT_GT(e_drop, 5 * e_fixed);  // the old mode's spurious field (0.20 mm when written; 0.16 smoothed)
  // NMI (the default metric and bending): the same picture.
  p.metric = SimilarityMetric::NMI;
  p.bending = -1;
  const double n_fixed = field_rmse(FfdRegistration(p).run(fixed, moving, null_progress()).transform, gf, 0, 0);
  p.overlap = FfdOverlap::Drop;
  const double n_drop = field_rmse(FfdRegistration(p).run(fixed, moving, null_progress()).transform, gf, 0, 0);
  std::printf("NMI: drop %.4f mm, fixed-domain %.4f mm\n", n_drop, n_fixed);
  EXPECT_LT(n_fixed, 0.02);
  EXPECT_GT(n_drop, 5 * n_fixed);  // 0.13 mm when written
  p.overlap = FfdOverlap::FixedDomain;
  p.overlap_margin = -1.0;
  EXPECT_THROW(FfdRegistration(p).run(fixed, moving, null_progress()), Error);
}

// The default overlap rule (Auto, session 13): fixed-domain at every level, with a margin of
// kFfdOverlapMarginOneGrid (2) moving voxels on congruent grids and kFfdOverlapMarginTwoGrids (3)
// otherwise; a margin given wins, and Drop stays Drop. Here: the resolver at the congruence
// tolerance, and a same-grid pair whose motion reaches the field of view's borders (a 2 mm Wendland
// bump as bench-ffd prepare --global-bump's, radius 60 mm: 0.7 mm at the cube's corners). Dropping
// samples lets the optimiser push the border samples that fit badly out of the image; the fixed
// domain keeps them. Judged 10 mm inside the faces (beyond, the truth leaves the image and both
// rules extrapolate). Measured when written on this and seven other motions (translations, the sine
// modes of true_u, a scaling, a rotation), SSD and NMI, 2 and 3 levels: fixed-domain under drop in
// all 32 there, by 1.2-11x; drop at the finest level only (fixed-domain before it) mostly near drop.
TEST(FfdRegistration, AutoOverlapFixesTheDomainWithAMarginByTheGrids) {
  const Geometry gf = cube(24, {2, 2, 2});
  Geometry near = gf, off = gf, finer = gf;
  near.origin += Eigen::Vector3d(1e-4, 0, 0);  // within Geometry::congruent's 1e-3 mm
  off.origin += Eigen::Vector3d(0, 0.5, 0);
  finer.spacing = Eigen::Vector3d(2, 2, 2.01);
  FfdParams p;
  auto rule = [&](const Geometry& m) { return ffd_resolve_overlap(p, gf, m); };
  for (const Geometry& m : {gf, near}) {
    EXPECT_EQ(rule(m).mode, FfdOverlap::FixedDomain);
    EXPECT_EQ(rule(m).margin_voxels, kFfdOverlapMarginOneGrid);
    EXPECT_TRUE(rule(m).congruent_grids);
  }
  for (const Geometry& m : {off, finer}) {
    EXPECT_EQ(rule(m).mode, FfdOverlap::FixedDomain);
    EXPECT_EQ(rule(m).margin_voxels, kFfdOverlapMarginTwoGrids);
    EXPECT_FALSE(rule(m).congruent_grids);
  }
  p.overlap_margin = 1;
  EXPECT_EQ(rule(gf).margin_voxels, 1);
  EXPECT_EQ(rule(off).margin_voxels, 1);
  p.overlap = FfdOverlap::Drop;
  EXPECT_EQ(rule(off).mode, FfdOverlap::Drop);
  p.overlap = FfdOverlap::FixedDomain;
  p.overlap_margin.reset();
  EXPECT_EQ(rule(gf).margin_voxels, kFfdOverlapMarginOneGrid);

  const Texture tex(24, 5);
  const Eigen::Vector3d dir = Eigen::Vector3d(1, -0.6, 0.8).normalized();
  auto u_true = [&](const Eigen::Vector3d& x) -> Eigen::Vector3d {
    const double r = x.norm() / 60;
    return 2.0 * std::pow(1 - r, 4) * (4 * r + 1) * dir;  // r < 1 inside the cube
  };
  const ImageF fixed = make_image(gf, [&](const Eigen::Vector3d& x) { return 100 * tex(x + u_true(x)); });
  const ImageF moving = make_image(gf, [&](const Eigen::Vector3d& x) { return 100 * tex(x); });
  auto central_error = [&](const FfdResult& r) {  // RMS over the voxels 10 mm inside the faces
    double ss = 0;
    int n = 0;
    for (int k = 0; k < gf.size[2]; ++k)
      for (int j = 0; j < gf.size[1]; ++j)
        for (int i = 0; i < gf.size[0]; ++i) {
          const Eigen::Vector3d x = gf.voxel_world(i, j, k);
          if (x.cwiseAbs().maxCoeff() >= 13) continue;
          ss += (r.transform.apply(x) - x - u_true(x)).squaredNorm();
          ++n;
        }
    return std::sqrt(ss / n);
  };
  FfdParams q;
  q.spacing_mm = 12;
  q.levels = 2;
  q.max_iterations = 20;
  // The overlap rule alone: this noise-free pair of one contrast is left unsmoothed (the one-grid
  // smoothing, tested in SmoothingIsAutomaticOnTwoGridsAndForOneContrast, takes it to 0.042 mm).
  q.same_contrast = FfdSameContrast::No;
  const auto autod = FfdRegistration(q).run(fixed, moving, null_progress());
  q.overlap = FfdOverlap::FixedDomain;
  q.overlap_margin = kFfdOverlapMarginOneGrid;
  const auto fixed_domain = FfdRegistration(q).run(fixed, moving, null_progress());
  EXPECT_TRUE(identical_coefficients(autod, fixed_domain));
  q.overlap = FfdOverlap::Drop;
  const auto drop = FfdRegistration(q).run(fixed, moving, null_progress());
  const auto& d = autod.report.details;
  EXPECT_EQ(d["overlap"].get<std::string>(), "auto");
  EXPECT_EQ(d["overlap_applied"].get<std::string>(), "fixed-domain");
  EXPECT_EQ(d["overlap_margin"].get<double>(), kFfdOverlapMarginOneGrid);
  EXPECT_FALSE(d["overlap_margin_given"].get<bool>());
  EXPECT_TRUE(d["congruent_grids"].get<bool>());
  EXPECT_LT(d["levels"][0]["samples"].get<std::size_t>(), d["levels"][0]["samples_before_overlap"].get<std::size_t>());
  EXPECT_TRUE(fixed_domain.report.details["overlap_margin_given"].get<bool>());
  EXPECT_EQ(drop.report.details["overlap_applied"].get<std::string>(), "drop");
  const double e_auto = central_error(autod), e_drop = central_error(drop);
  std::printf("same-grid bump to the borders, central field error RMS: auto (fixed-domain, margin 2) %.4f mm, "
              "drop %.4f mm\n", e_auto, e_drop);
  EXPECT_LT(e_auto, 0.03);          // 0.017 mm when written (the bump: 2 mm at the centre)
  EXPECT_LT(e_auto, 0.6 * e_drop);  // drop 0.043 mm when written
}

namespace {
// The minimiser tests' settings (blocks of 3 coordinates, as the FFD's control points) and the
// value-only view of a value-and-gradient function.
detail::CgParams minimiser_params(int max_iterations, double max_step, double min_step, double tolerance) {
  detail::CgParams p;
  p.max_iterations = max_iterations;
  p.max_step = max_step;
  p.min_step = min_step;
  p.tolerance = tolerance;
  p.block = 3;
  return p;
}

template <class ValueGrad>
auto value_only(const ValueGrad& value_grad) {
  return [&value_grad](const std::vector<double>& x) {
    std::vector<double> g;
    return value_grad(x, g);
  };
}
}  // namespace

// L-BFGS (detail::minimise_lbfgs) on analytic problems, in the FFD's units: blocks of 3
// coordinates (a control point), steps in mm capped at max_step.
TEST(Lbfgs, MinimisesAnIllConditionedQuadraticExactly) {
  // f = ½ Σ a_i (x_i − c_i)², a from 1 to 1000 (condition 1000), 30 unknowns (10 "nodes").
  const int n = 30;
  std::vector<double> a(n), c(n);
  for (int i = 0; i < n; ++i) {
    a[i] = std::pow(1000.0, i / (n - 1.0));
    c[i] = 3.0 * std::sin(1.7 * i);
  }
  auto value = [&](const std::vector<double>& x) {
    double f = 0;
    for (int i = 0; i < n; ++i) f += 0.5 * a[i] * (x[i] - c[i]) * (x[i] - c[i]);
    return f;
  };
  auto value_grad = [&](const std::vector<double>& x, std::vector<double>& g) {
    g.resize(n);
    for (int i = 0; i < n; ++i) g[i] = a[i] * (x[i] - c[i]);
    return value(x);
  };
  auto error = [&](const std::vector<double>& x) {
    double e = 0;
    for (int i = 0; i < n; ++i) e = std::max(e, std::abs(x[i] - c[i]));
    return e;
  };
  detail::CgParams p = minimiser_params(1000, 2, 1e-9, 1e-12);
  std::vector<double> x(n, 0.0);
  const auto r = detail::minimise_lbfgs(x, value, value_grad, p, 7);
  EXPECT_TRUE(r.converged);
  EXPECT_LT(r.iterations, p.max_iterations);
  EXPECT_LT(error(x), 1e-6) << "iterations " << r.iterations;
  // Quasi-Newton vs CG (with its NiftyReg-style line search) at the same iteration budget.
  p.max_iterations = 60;
  std::vector<double> xl(n, 0.0), xc(n, 0.0);
  detail::minimise_lbfgs(xl, value, value_grad, p, 7);
  detail::minimise_cg(xc, value, value_grad, p);
  // Measured: 0.24 vs 1.21 (L-BFGS-7 converges linearly on this spectrum, ~190 iterations to 1e-5).
  EXPECT_LT(error(xl), 0.5 * error(xc)) << "L-BFGS " << error(xl) << ", CG " << error(xc);
}

// Why each minimiser stopped (CgResult::stop_reason, in every level report): a converged
// quadratic (a converging reason), the iteration cap (not converged), a non-finite energy at the
// start (not converged), and a zero gradient at the minimum.
TEST(Lbfgs, BothMinimisersReportWhyTheyStopped) {
  const int n = 6;
  auto value_grad = [&](const std::vector<double>& x, std::vector<double>& g) {
    g.resize(n);
    double f = 0;
    for (int i = 0; i < n; ++i) {
      g[i] = (i + 1) * (x[i] - 1);
      f += 0.5 * (i + 1) * (x[i] - 1) * (x[i] - 1);
    }
    return f;
  };
  const auto value = value_only(value_grad);
  detail::CgParams p = minimiser_params(500, 1, 1e-9, 1e-10);
  auto converging = [](const std::string& r) {
    return r == "relative decrease" || r == "no descent" || r == "zero gradient";
  };
  for (const bool lbfgs : {false, true}) {
    auto run = [&](std::vector<double>& x, const auto& v, const auto& vg) {
      return lbfgs ? detail::minimise_lbfgs(x, v, vg, p, 5) : detail::minimise_cg(x, v, vg, p);
    };
    std::vector<double> x(n, 0.0);
    p.max_iterations = 500;
    const auto done = run(x, value, value_grad);
    EXPECT_TRUE(done.converged);
    EXPECT_TRUE(converging(done.stop_reason)) << lbfgs << " " << done.stop_reason;
    p.max_iterations = 2;
    std::vector<double> y(n, 0.0);
    const auto capped = run(y, value, value_grad);
    EXPECT_FALSE(capped.converged);
    EXPECT_EQ(capped.stop_reason, "iteration cap") << lbfgs;
    p.max_iterations = 500;
    std::vector<double> z(n, 0.0);
    auto nan_vg = [&](const std::vector<double>&, std::vector<double>& g) {
      g.assign(n, 0.0);
      return std::nan("");
    };
    auto nan_v = [&](const std::vector<double>&) { return std::nan(""); };
    const auto broken = run(z, nan_v, nan_vg);
    EXPECT_FALSE(broken.converged);
    EXPECT_EQ(broken.stop_reason, "non-finite energy") << lbfgs;
    std::vector<double> at_min(n, 1.0);
    const auto still = run(at_min, value, value_grad);
    EXPECT_TRUE(still.converged);
    EXPECT_EQ(still.stop_reason, "zero gradient") << lbfgs;
  }
}

TEST(Lbfgs, SolvesRosenbrockAndReportsTheIterationCap) {
  // Extended Rosenbrock in 6 unknowns: minimum 0 at (1, …, 1); start (−1.2, 1, …).
  const int n = 6;
  auto value_grad = [&](const std::vector<double>& x, std::vector<double>& g) {
    double f = 0;
    g.assign(n, 0.0);
    for (int i = 0; i < n; i += 2) {
      const double t1 = 1 - x[i], t2 = 10 * (x[i + 1] - x[i] * x[i]);
      f += t1 * t1 + t2 * t2;
      g[i] += -2 * t1 - 40 * x[i] * t2;
      g[i + 1] += 20 * t2;
    }
    return f;
  };
  const auto value = value_only(value_grad);
  detail::CgParams p = minimiser_params(1000, 1, 1e-12, 1e-15);
  std::vector<double> x0(n);
  for (int i = 0; i < n; i += 2) x0[i] = -1.2, x0[i + 1] = 1;
  std::vector<double> x = x0;
  const auto r = detail::minimise_lbfgs(x, value, value_grad, p, 5);
  EXPECT_TRUE(r.converged);
  for (int i = 0; i < n; ++i) EXPECT_NEAR(x[i], 1.0, 1e-4) << i;
  EXPECT_LT(r.value, 1e-8);
  // Every accepted step decreases f (Armijo), and the step cap holds: 3 iterations move no
  // coordinate block by more than 3 max_step.
  p.max_iterations = 3;
  std::vector<double> y = x0;
  const auto capped = detail::minimise_lbfgs(y, value, value_grad, p, 5);
  EXPECT_FALSE(capped.converged);
  EXPECT_EQ(capped.stop_reason, "iteration cap");
  EXPECT_EQ(capped.iterations, 3);
  EXPECT_LT(capped.value, value(x0));
  for (int i = 0; i < n; i += 3) {
    double l2 = 0;
    for (int b = 0; b < 3; ++b) l2 += (y[i + b] - x0[i + b]) * (y[i + b] - x0[i + b]);
    EXPECT_LE(std::sqrt(l2), 3 * p.max_step + 1e-12);
  }
}

TEST(FfdRegistration, LbfgsRecoversTheDeformationAndIsThreadIndependent) {
  FfdCase mono(40, {2, 2, 2}, false);
  FfdParams p;
  p.spacing_mm = 10;
  p.levels = 2;
  p.max_iterations = 40;
  p.optimiser = FfdOptimiser::LBFGS;
  const double before = rmse_zero(mono.g, mono.amp, 12);
  const auto r = FfdRegistration(p).run(mono.fixed, mono.moving, null_progress());
  EXPECT_LT(field_rmse(r.transform, mono.g, mono.amp, 12), 0.1 * before);
  EXPECT_EQ(r.report.details["optimiser"], "lbfgs");
  EXPECT_GT(r.report.details["jacobian_min"].get<double>(), 0);
  // At least as low an energy as CG at the finest level (same objective).
  FfdParams q = p;
  q.optimiser = FfdOptimiser::CG;
  const auto rc = FfdRegistration(q).run(mono.fixed, mono.moving, null_progress());
  EXPECT_EQ(rc.report.details["optimiser"], "cg");
  EXPECT_LE(r.report.details["levels"][1]["energy_after"].get<double>(),
            rc.report.details["levels"][1]["energy_after"].get<double>() + 1e-4);
  // Thread count: bit-identical.
  FfdCase c(32, {2, 2, 2}, true);
  p.spacing_mm = 12;
  p.max_iterations = 10;
  const auto [a, b] = run_on_one_and_three_threads(p, c.fixed, c.moving);
  ASSERT_TRUE(identical_coefficients(a, b));
  EXPECT_EQ(a.report.iterations, b.report.iterations);
  p.lbfgs_memory = 0;
  EXPECT_THROW(FfdRegistration(p).run(c.fixed, c.moving, null_progress()), Error);
}

TEST(FfdRegistration, BendingContinuationRunsAStiffStageFirst) {
  // Continuation factor K: every level is minimised with K x its bending weight first, then with
  // the weight. The stiff stage is reported; the result is a recovery of the same quality, and the
  // factor 1 is the plain run, bit-identical.
  FfdCase mono(32, {2, 2, 2}, false);
  FfdParams p;
  p.spacing_mm = 12;
  p.levels = 2;
  p.max_iterations = 15;
  const double before = rmse_zero(mono.g, mono.amp, 10);
  const auto plain = FfdRegistration(p).run(mono.fixed, mono.moving, null_progress());
  p.bending_continuation = 1;
  const auto one = FfdRegistration(p).run(mono.fixed, mono.moving, null_progress());
  ASSERT_TRUE(identical_coefficients(plain, one));
  EXPECT_EQ(one.report.details["levels"][0]["continuation_iterations"], 0);
  p.bending_continuation = 4;
  const auto cont = FfdRegistration(p).run(mono.fixed, mono.moving, null_progress());
  EXPECT_EQ(cont.report.details["bending_continuation"], 4.0);
  int stiff_iterations = 0, final_iterations = 0;
  for (const auto& lv : cont.report.details["levels"]) {
    stiff_iterations += lv["continuation_iterations"].get<int>();
    final_iterations += lv["iterations"].get<int>();
    EXPECT_GT(lv["continuation_evaluations"].get<int>(), 0);
  }
  EXPECT_GT(stiff_iterations, 0);
  EXPECT_EQ(cont.report.iterations, stiff_iterations + final_iterations);
  EXPECT_LT(field_rmse(cont.transform, mono.g, mono.amp, 10), 0.2 * before);
  // The stiff stage changes the path: not the plain run's result.
  EXPECT_GT(largest_coefficient_difference(plain, cont), 0);
  p.bending_continuation = 0.5;
  EXPECT_THROW(FfdRegistration(p).run(mono.fixed, mono.moving, null_progress()), Error);
}

TEST(FfdRegistration, MinStepFractionIsWhereALevelStopsForNoDescent) {
  // A level ends ("no descent") where a steepest-descent trial of min_step_fraction x the largest
  // step cannot lower the energy: with half a voxel only coarse steps are tried and the level
  // stops short of where 1e-4 of a voxel gets; a bad fraction is refused.
  FfdCase mono(32, {2, 2, 2}, false);
  FfdParams p;
  p.spacing_mm = 12;
  p.levels = 1;
  p.max_iterations = 100;
  p.tolerance = 0;  // no relative-decrease stop: only the line search ends the level
  p.finest_tolerance = 0;
  p.min_step_fraction = 0.5;
  const auto coarse = FfdRegistration(p).run(mono.fixed, mono.moving, null_progress());
  p.min_step_fraction = 1e-4;
  const auto fine = FfdRegistration(p).run(mono.fixed, mono.moving, null_progress());
  const auto& lc = coarse.report.details["levels"][0];
  const auto& lf = fine.report.details["levels"][0];
  EXPECT_EQ(coarse.report.details["min_step_fraction"], 0.5);
  EXPECT_EQ(lc["stop_reason"], "no descent");
  EXPECT_LT(lc["iterations"].get<int>(), lf["iterations"].get<int>());
  EXPECT_GT(lc["energy_after"].get<double>(), lf["energy_after"].get<double>());
  EXPECT_LT(field_rmse(fine.transform, mono.g, mono.amp, 10), field_rmse(coarse.transform, mono.g, mono.amp, 10));
  EXPECT_EQ(FfdParams{}.min_step_fraction, kFfdMinStepFraction);
  for (double bad : {0.0, 1.0, -0.1, std::nan("")}) {
    p.min_step_fraction = bad;
    EXPECT_THROW(FfdRegistration(p).run(mono.fixed, mono.moving, null_progress()), Error) << bad;
  }
}

TEST(FfdRegistration, SmoothingIsAutomaticOnTwoGridsAndForOneContrast) {
  // The rule (sessions 15-16): on two grids both images are smoothed by half a voxel of each along
  // each axis, whatever the metric; on one grid the same for a pair of one contrast (measured, or
  // declared by same_contrast) and none otherwise; a given σ (mm, or voxels) is kept. The report
  // says so, and σ 0 is the unsmoothed run, bit-identical.
  Geometry fixed = cube(20, {1.5, 1.5, 2.5}), moving = fixed;
  moving.origin += Eigen::Vector3d(0.75, 0.75, 1.25);
  moving.spacing = {1.5, 1.5, 3.0};
  FfdParams p;
  for (SimilarityMetric m : {SimilarityMetric::NMI, SimilarityMetric::SSD, SimilarityMetric::NCC}) {
    p.metric = m;
    for (bool one_contrast : {false, true}) {
      const auto two = ffd_resolve_smoothing(p, fixed, moving, one_contrast);
      EXPECT_TRUE(two.fixed_mm.isApprox(Eigen::Vector3d(0.75, 0.75, 1.25))) << two.fixed_mm.transpose();
      EXPECT_TRUE(two.moving_mm.isApprox(Eigen::Vector3d(0.75, 0.75, 1.5))) << two.moving_mm.transpose();
    }
    EXPECT_EQ(ffd_resolve_smoothing(p, fixed, fixed, false).fixed_mm, Eigen::Vector3d::Zero());
    EXPECT_TRUE(ffd_resolve_smoothing(p, fixed, fixed, true).fixed_mm.isApprox(0.5 * fixed.spacing));
  }
  EXPECT_FALSE(ffd_smoothing_needs_contrast_test(p, fixed, moving));  // two grids: the rule needs no test
  EXPECT_TRUE(ffd_smoothing_needs_contrast_test(p, fixed, fixed));
  p.same_contrast = FfdSameContrast::No;  // a declaration wins over the measurement
  EXPECT_FALSE(ffd_smoothing_needs_contrast_test(p, fixed, fixed));
  EXPECT_EQ(ffd_resolve_smoothing(p, fixed, fixed, true).fixed_mm, Eigen::Vector3d::Zero());
  p.same_contrast = FfdSameContrast::Yes;
  EXPECT_TRUE(ffd_resolve_smoothing(p, fixed, fixed, false).moving_mm.isApprox(0.5 * fixed.spacing));
  EXPECT_NE(ffd_resolve_smoothing(p, fixed, fixed, false).rule.find("declared"), std::string::npos);
  p.same_contrast = FfdSameContrast::Auto;
  for (FfdSameContrast c : {FfdSameContrast::Auto, FfdSameContrast::Yes, FfdSameContrast::No})
    EXPECT_EQ(parse_ffd_same_contrast(ffd_same_contrast_name(c)), c);
  EXPECT_THROW(parse_ffd_same_contrast("maybe"), Error);
  p.smoothing_voxels = 1;
  EXPECT_FALSE(ffd_smoothing_needs_contrast_test(p, fixed, fixed));
  EXPECT_EQ(ffd_resolve_smoothing(p, fixed, fixed).fixed_mm, fixed.spacing);
  EXPECT_EQ(ffd_resolve_smoothing(p, fixed, fixed).rule, "given (voxels)");
  p.smoothing_mm = 2;  // mm wins over voxels
  const auto given = ffd_resolve_smoothing(p, fixed, moving);
  EXPECT_EQ(given.fixed_mm, Eigen::Vector3d::Constant(2));
  EXPECT_EQ(given.moving_mm, Eigen::Vector3d::Constant(2));
  EXPECT_EQ(given.rule, "given (mm)");

  // Runs on one grid: the mono-modal pair measures as one contrast and is smoothed by half its 2 mm
  // voxel; the non-monotone second contrast (sin 2v + 0.3 v) is not.
  FfdCase mono(24, {2, 2, 2}, false), multi(24, {2, 2, 2}, true);
  FfdParams q = two_level_ffd(5);
  const auto automatic = FfdRegistration(q).run(mono.fixed, mono.moving, null_progress());
  EXPECT_EQ(automatic.report.details["smoothing_mm"], nlohmann::json({1.0, 1.0, 1.0}));
  EXPECT_NE(automatic.report.details["smoothing_rule"].get<std::string>().find("one contrast as measured"),
            std::string::npos);
  EXPECT_TRUE(automatic.report.details["contrast_relation"]["monotone"].get<bool>());
  EXPECT_EQ(automatic.report.details["contrast_relation"]["direction"], 1);
  const auto two_contrasts = FfdRegistration(q).run(multi.fixed, multi.moving, null_progress());
  EXPECT_EQ(two_contrasts.report.details["smoothing_mm"], nlohmann::json({0.0, 0.0, 0.0}));
  EXPECT_FALSE(two_contrasts.report.details["contrast_relation"]["monotone"].get<bool>());
  EXPECT_NE(two_contrasts.report.details["smoothing_rule"].get<std::string>().find("two contrasts as measured"),
            std::string::npos);
  q.smoothing_voxels = 0.5;  // the measured rule is the given half voxel, bit for bit
  EXPECT_TRUE(identical_coefficients(automatic, FfdRegistration(q).run(mono.fixed, mono.moving, null_progress())));
  q.smoothing_voxels = -1;
  q.same_contrast = FfdSameContrast::No;
  const auto unsmoothed = FfdRegistration(q).run(mono.fixed, mono.moving, null_progress());
  EXPECT_EQ(unsmoothed.report.details["smoothing_mm"], nlohmann::json({0.0, 0.0, 0.0}));
  EXPECT_NE(unsmoothed.report.details["smoothing_rule"].get<std::string>().find("as declared"), std::string::npos);
  EXPECT_TRUE(unsmoothed.report.details["contrast_relation"].is_null());  // declared: not measured
  q.same_contrast = FfdSameContrast::Auto;
  q.smoothing_mm = 0;
  EXPECT_TRUE(identical_coefficients(unsmoothed, FfdRegistration(q).run(mono.fixed, mono.moving, null_progress())));
  q.smoothing_mm = 2;
  const auto smoothed = FfdRegistration(q).run(mono.fixed, mono.moving, null_progress());
  EXPECT_EQ(smoothed.report.details["smoothing_moving_mm"], nlohmann::json({2.0, 2.0, 2.0}));
  EXPECT_GT(largest_coefficient_difference(unsmoothed, smoothed), 0);
  q.smoothing_mm = std::nan("");
  EXPECT_THROW(FfdRegistration(q).run(mono.fixed, mono.moving, null_progress()), Error);
  q.smoothing_mm = -1;
  q.smoothing_voxels = std::nan("");
  EXPECT_THROW(FfdRegistration(q).run(mono.fixed, mono.moving, null_progress()), Error);
}

// ---- FFD: the affine stage (affine_first, session 17) --------------------------------------

namespace {
// A pair whose motion is an affine map and whose texture fills only the middle of the field of
// view (|x|∞ < 16 mm of 40 mm): outside it the images are flat, so only the texture's region
// constrains the motion, as a homogeneous fat band or the border of a scan does.
struct FlatRimCase {
  Geometry g = cube(40, {2, 2, 2});
  Texture tex{16, 23};
  AffineTransform truth =
      AffineTransform::from_parameters({0.03, -0.02, 0.04}, {3.0, -2.0, 2.5}, {1.03, 0.98, 1.02}, {0.02, 0, -0.01});
  ImageF fixed, moving;
  static double window(const Eigen::Vector3d& x) {
    double w = 1;
    for (int d = 0; d < 3; ++d) w *= 0.5 * (1 - std::tanh((std::abs(x[d]) - 16) / 1.5));
    return w;
  }
  double content(const Eigen::Vector3d& x) const { return 1 + tex(x) * window(x); }
  FlatRimCase() {
    fixed = make_image(g, [&](const Eigen::Vector3d& x) { return content(truth.apply(x)); });
    moving = make_image(g, [&](const Eigen::Vector3d& x) { return content(x); });
  }
  // RMSE (mm) of T against the truth over voxels at least `margin` mm inside the grid.
  double rmse(const Transform& t, double margin) const {
    return rms_inside(g, margin, [&](const Eigen::Vector3d& x) { return Eigen::Vector3d(t.apply(x) - truth.apply(x)); });
  }
};

AffineTransform matrix_of(const nlohmann::json& m) {
  Eigen::Matrix4d a;
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j) a(i, j) = m[i][j].get<double>();
  return AffineTransform(a);
}
}  // namespace

TEST(FfdRegistration, AffineFirstCarriesTheMotionIntoRegionsTheImagesDoNotConstrain) {
  const FlatRimCase c;
  FfdParams p = two_level_ffd(40);
  const auto lattice_only = FfdRegistration(p).run(c.fixed, c.moving, null_progress());
  p.affine_first = FfdAffineFirst::Affine;
  const auto with_affine = FfdRegistration(p).run(c.fixed, c.moving, null_progress());
  IdentityTransform id;
  const double before = c.rmse(id, 4), lattice = c.rmse(lattice_only.transform, 4),
               affine = c.rmse(with_affine.transform, 4);
  // The textured middle constrains both; the flat rim only the affine stage's global model.
  EXPECT_LT(affine, 0.25) << "before " << before << " lattice only " << lattice;
  EXPECT_LT(affine, 0.15 * lattice) << "before " << before << " lattice only " << lattice;
  // The report: the stage's model, its matrix (the output transform includes it) and its registration.
  const auto& d = with_affine.report.details;
  EXPECT_EQ(d["affine_first"], "affine");
  EXPECT_EQ(d["affine"]["model"], "affine");
  EXPECT_TRUE(d["affine"]["registration"]["converged"].get<bool>());
  bool levels_converged = true;  // the run's verdict is the stage's and every level's
  for (const auto& level : d["levels"]) levels_converged = levels_converged && level["converged"].get<bool>();
  EXPECT_EQ(with_affine.report.converged, levels_converged);
  const AffineTransform stage = matrix_of(d["affine"]["matrix_ras"]);
  EXPECT_LT(c.rmse(stage, 4), 0.2);
  EXPECT_EQ(lattice_only.report.details["affine_first"], "none");
  EXPECT_TRUE(lattice_only.report.details["affine"].is_null());
  // The lattice refines from the stage: T = A + Σ β d, with small coefficients here.
  double largest = 0;
  for (const auto& cf : with_affine.transform.coefficients()) largest = std::max(largest, cf.norm());
  EXPECT_LT(largest, 0.5);
}

TEST(FfdRegistration, AffineFirstRigidKeepsARotationAndStartsFromAnAffineInitialTransform) {
  const FlatRimCase c;
  FfdParams p = two_level_ffd(20);
  p.affine_first = FfdAffineFirst::Rigid;
  const auto rigid = FfdRegistration(p).run(c.fixed, c.moving, null_progress());
  const Eigen::Matrix3d R = matrix_of(rigid.report.details["affine"]["matrix_ras"]).matrix().topLeftCorner<3, 3>();
  EXPECT_LT((R.transpose() * R - Eigen::Matrix3d::Identity()).norm(), 1e-9);
  EXPECT_EQ(rigid.report.details["affine"]["model"], "rigid");
  // The fixed mask reaches the stage: only the textured middle drives it, and it still finds the motion.
  p.affine_first = FfdAffineFirst::Affine;
  Mask middle(c.g, 0);
  for (int k = 0; k < c.g.size[2]; ++k)
    for (int j = 0; j < c.g.size[1]; ++j)
      for (int i = 0; i < c.g.size[0]; ++i)
        middle.at(i, j, k) = (c.g.voxel_world(i, j, k).array().abs() < 14).all();
  const auto masked = FfdRegistration(p).fixed_mask(middle).run(c.fixed, c.moving, null_progress());
  EXPECT_LT(c.rmse(matrix_of(masked.report.details["affine"]["matrix_ras"]), 4), 0.2);
  std::size_t inside = 0;
  for (unsigned char m : middle.voxels) inside += m != 0;
  const auto& stage_levels = masked.report.details["affine"]["registration"]["details"]["levels"];
  EXPECT_LE(stage_levels.back()["samples"].get<std::size_t>(), inside);
  EXPECT_GT(stage_levels.back()["samples"].get<std::size_t>(), inside / 2);
  // From the truth as the initial transform the stage has nothing left to find.
  const auto from_truth = FfdRegistration(p).initial(c.truth).run(c.fixed, c.moving, null_progress());
  EXPECT_LT(c.rmse(matrix_of(from_truth.report.details["affine"]["matrix_ras"]), 4), 0.05);
  // A non-affine initial transform cannot be refined by an affine and kept exact: refused.
  const auto field = std::make_shared<FieldTransform>(DisplacementField(c.g));
  try {
    FfdRegistration(p).initial(field).run(c.fixed, c.moving, null_progress());
    FAIL() << "a field as initial transform accepted with affine_first";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("affine first"), std::string::npos) << e.what();
  }
  // The stage's own errors name it.
  const ImageF constant(c.g, 5.0f);
  try {
    FfdRegistration(p).run(c.fixed, constant, null_progress());
    FAIL() << "a constant moving image accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("ffd: affine first: "), std::string::npos) << e.what();
  }
}

TEST(FfdRegistration, AffineFirstParametersFollowTheFfdsAndCapTheSamples) {
  FfdParams p;
  p.affine_first = FfdAffineFirst::Rigid;
  p.metric = SimilarityMetric::NCC;
  p.bins = 96;
  p.interpolation = MovingInterpolation::Linear;
  p.clip_low_percentile = 2;
  p.clip_high_percentile = 97;
  const AffineParams small = ffd_affine_first_params(p, cube(40, {2, 2, 2}));
  EXPECT_TRUE(small.rigid);
  EXPECT_EQ(small.metric, SimilarityMetric::NCC);
  EXPECT_EQ(small.bins, 96);
  EXPECT_EQ(small.interpolation, MovingInterpolation::Linear);
  EXPECT_EQ(small.clip_low_percentile, 2);
  EXPECT_EQ(small.clip_high_percentile, 97);
  EXPECT_EQ(small.sampling, 1);  // 64000 voxels: all of them
  Geometry big = cube(128, {1, 1, 1});  // 2.1M voxels
  p.affine_first = FfdAffineFirst::Affine;
  const AffineParams capped = ffd_affine_first_params(p, big);
  EXPECT_FALSE(capped.rigid);
  EXPECT_DOUBLE_EQ(capped.sampling * big.voxel_count(), static_cast<double>(kFfdAffineFirstMaxSamples));
  for (FfdAffineFirst a : {FfdAffineFirst::None, FfdAffineFirst::Rigid, FfdAffineFirst::Affine})
    EXPECT_EQ(parse_ffd_affine_first(ffd_affine_first_name(a)), a);
  EXPECT_THROW(parse_ffd_affine_first("similarity"), Error);
}

TEST(FfdRegistration, ExtremesGiveClearErrors) {
  FfdCase c(24, {2, 2, 2}, false);
  FfdParams p;
  p.levels = 1;
  p.max_iterations = 2;
  const ImageF constant(c.g, 5.0f);
  EXPECT_THROW(FfdRegistration(p).run(constant, c.moving, null_progress()), Error);
  EXPECT_THROW(FfdRegistration(p).run(c.fixed, constant, null_progress()), Error);
  Mask empty(c.g, 0);
  try {
    FfdRegistration(p).fixed_mask(empty).run(c.fixed, c.moving, null_progress());
    FAIL() << "empty mask accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("empty"), std::string::npos) << e.what();
  }
  ImageF far = c.moving;
  far.geometry.origin += Eigen::Vector3d(500, 0, 0);
  try {
    FfdRegistration(p).run(c.fixed, far, null_progress());
    FAIL() << "non-overlapping images accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("do not overlap"), std::string::npos) << e.what();
  }
  EXPECT_THROW(AffineRegistration().run(c.fixed, far, null_progress()), Error);
  FfdParams bad = p;
  bad.spacing_mm = -1;   // 0 is the automatic spacing
  EXPECT_THROW(FfdRegistration(bad).run(c.fixed, c.moving, null_progress()), Error);
  bad.spacing_mm = std::nan("");
  EXPECT_THROW(FfdRegistration(bad).run(c.fixed, c.moving, null_progress()), Error);
  bad = p;
  bad.max_samples_per_control_point = -1;
  EXPECT_THROW(FfdRegistration(bad).run(c.fixed, c.moving, null_progress()), Error);
  bad.max_samples_per_control_point = std::nan("");
  EXPECT_THROW(FfdRegistration(bad).run(c.fixed, c.moving, null_progress()), Error);
}

// spacing_mm = 0 (the default): 5 of the fixed image's finest voxel axis, at most 10 mm; a given
// spacing is kept. The report gives the spacing used and the rule.
TEST(FfdRegistration, AutomaticSpacingIsFiveFinestVoxelsAndAtMostTenMm) {
  FfdParams p;
  Geometry g;
  g.spacing = {0.684, 0.684, 2.5};
  EXPECT_DOUBLE_EQ(ffd_final_spacing(p, g), 5 * 0.684);
  g.spacing = {2.5, 1.368, 2.5};
  EXPECT_DOUBLE_EQ(ffd_final_spacing(p, g), 5 * 1.368);
  g.spacing = {2, 2, 2.5};
  EXPECT_DOUBLE_EQ(ffd_final_spacing(p, g), 10);
  g.spacing = {4, 4, 6};
  EXPECT_DOUBLE_EQ(ffd_final_spacing(p, g), 10);
  p.spacing_mm = 7;
  EXPECT_DOUBLE_EQ(ffd_final_spacing(p, g), 7);
  // The floor in coarsest voxels (the quick preset's 2): binds on thick slices only, under the ceiling.
  p.spacing_mm = 0;
  p.spacing_floor_coarsest_voxels = 2;
  g.spacing = {0.684, 0.684, 2.5};
  EXPECT_DOUBLE_EQ(ffd_final_spacing(p, g), 5.0);
  g.spacing = {1.368, 1.368, 2.5};
  EXPECT_DOUBLE_EQ(ffd_final_spacing(p, g), 5 * 1.368);
  g.spacing = {0.5, 0.5, 6};
  EXPECT_DOUBLE_EQ(ffd_final_spacing(p, g), 10);
  p.spacing_mm = 7;
  EXPECT_DOUBLE_EQ(ffd_final_spacing(p, g), 7);

  FfdCase c(24, {1.5, 1.5, 3}, false);
  FfdParams q;
  q.levels = 1;
  q.max_iterations = 2;
  const auto r = FfdRegistration(q).run(c.fixed, c.moving, null_progress());
  EXPECT_DOUBLE_EQ(r.report.details["spacing_mm"].get<double>(), 7.5);
  EXPECT_NE(r.report.details["spacing_rule"].get<std::string>().find("automatic"), std::string::npos);
  EXPECT_DOUBLE_EQ(r.report.details["levels"][0]["control_spacing_mm"].get<double>(), 7.5);
  EXPECT_EQ(r.report.details["spacing_rule"].get<std::string>().find("at least"), std::string::npos);

  // With the floor: 2 x 3 mm slices = 6 mm over 5 x 1.5 = 7.5 mm, so unchanged; 3 slices: 9 mm.
  q.spacing_floor_coarsest_voxels = 3;
  const auto r3 = FfdRegistration(q).run(c.fixed, c.moving, null_progress());
  EXPECT_DOUBLE_EQ(r3.report.details["spacing_mm"].get<double>(), 9);
  EXPECT_NE(r3.report.details["spacing_rule"].get<std::string>().find("at least 3 coarsest"), std::string::npos);
  for (double bad : {-1.0, std::nan("")}) {
    q.spacing_floor_coarsest_voxels = bad;
    EXPECT_THROW(FfdRegistration(q).run(c.fixed, c.moving, null_progress()), Error);
  }
}

// The presets: default is FfdParams{}; quick changes exactly its three values (the header's rationale).
TEST(FfdRegistration, PresetsSetTheirValuesAndNamesRoundTrip) {
  const FfdParams d = ffd_preset_params(FfdPreset::Default), q = ffd_preset_params(FfdPreset::Quick), ref{};
  EXPECT_EQ(d.max_samples_per_control_point, ref.max_samples_per_control_point);
  EXPECT_EQ(d.sample_gradient_weight, ref.sample_gradient_weight);
  EXPECT_EQ(d.spacing_floor_coarsest_voxels, 0);
  EXPECT_EQ(q.max_samples_per_control_point, 32);
  EXPECT_EQ(q.sample_gradient_weight, 1);
  EXPECT_EQ(q.spacing_floor_coarsest_voxels, 2);
  EXPECT_EQ(q.max_samples, ref.max_samples);
  EXPECT_EQ(q.bins, ref.bins);
  EXPECT_EQ(q.levels, ref.levels);
  EXPECT_EQ(q.spacing_mm, ref.spacing_mm);
  for (FfdPreset p : {FfdPreset::Default, FfdPreset::Quick, FfdPreset::Auto}) EXPECT_EQ(parse_ffd_preset(ffd_preset_name(p)), p);
  EXPECT_THROW(parse_ffd_preset("fast"), Error);
  EXPECT_THROW(ffd_preset_params(FfdPreset::Auto), Error);  // it depends on the fixed image
}

// Auto is quick from a million fixed voxels up, whatever the spacing; the named presets stay as named.
TEST(FfdRegistration, AutoPresetIsQuickFromAMillionFixedVoxels) {
  Geometry g;
  g.spacing = Eigen::Vector3d(0.684, 0.684, 2.5);
  g.size = {100, 100, 100};
  ASSERT_EQ(g.voxel_count(), kFfdQuickPresetMinVoxels);
  EXPECT_EQ(ffd_resolve_preset(FfdPreset::Auto, g), FfdPreset::Quick);
  EXPECT_EQ(ffd_resolve_preset(FfdPreset::Default, g), FfdPreset::Default);
  g.size = {100, 100, 99};
  EXPECT_EQ(ffd_resolve_preset(FfdPreset::Auto, g), FfdPreset::Default);
  EXPECT_EQ(ffd_resolve_preset(FfdPreset::Quick, g), FfdPreset::Quick);
  g.size = {96, 90, 57};    // the 2 mm phantom pair: 0.49M voxels
  EXPECT_EQ(ffd_resolve_preset(FfdPreset::Auto, g), FfdPreset::Default);
  g.size = {139, 132, 57};  // the 1.368 mm one: 1.05M
  EXPECT_EQ(ffd_resolve_preset(FfdPreset::Auto, g), FfdPreset::Quick);
}

// The bending energy at the nodes, analytically: coefficients sampled from u = (a x², b x z, 0)
// reproduce that quadratic up to a constant, so ∂²u_x/∂x² = 2a, ∂²u_y/∂x∂z = b (counted twice):
// E = 4a² + 2b² exactly; an affine field costs nothing; the gradient is the energy's.
TEST(FfdBendingEnergy, QuadraticFieldGivesTheAnalyticEnergyAndAffineNone) {
  Geometry g;
  g.size = {8, 7, 6};
  g.spacing = {2.0, 3.0, 2.5};
  g.origin = {-7, 4, 1};
  BSplineTransform t(g);
  const double a = 0.01, b = 0.02;
  for (int k = 0; k < g.size[2]; ++k)
    for (int j = 0; j < g.size[1]; ++j)
      for (int i = 0; i < g.size[0]; ++i) {
        const Eigen::Vector3d x = g.voxel_world(i, j, k);
        t.coefficients()[g.linear_index(i, j, k)] = {a * x.x() * x.x(), b * x.x() * x.z(), 0};
      }
  EXPECT_NEAR(ffd_bending_energy(t), 4 * a * a + 2 * b * b, 1e-12);
  Eigen::Matrix3d A;
  A << 0.1, -0.2, 0.05, 0.3, 0.02, -0.1, 0.0, 0.4, -0.3;
  for (int k = 0; k < g.size[2]; ++k)
    for (int j = 0; j < g.size[1]; ++j)
      for (int i = 0; i < g.size[0]; ++i)
        t.coefficients()[g.linear_index(i, j, k)] = A * g.voxel_world(i, j, k) + Eigen::Vector3d(1, 2, 3);
  EXPECT_NEAR(ffd_bending_energy(t), 0.0, 1e-20);
}

TEST(FfdBendingEnergy, GradientMatchesCentralDifferences) {
  Geometry g;
  g.size = {7, 6, 5};
  g.spacing = {2.0, 1.5, 3.0};
  BSplineTransform t(g);
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> uni(-1, 1);
  for (auto& c : t.coefficients()) c = {uni(rng), uni(rng), uni(rng)};
  std::vector<Eigen::Vector3d> grad;
  const double e = ffd_bending_energy(t, &grad);
  ASSERT_EQ(grad.size(), t.coefficients().size());
  EXPECT_GT(e, 0);
  const double h = 1e-4;
  double largest = 0;
  for (std::size_t n = 0; n < grad.size(); ++n)
    for (int d = 0; d < 3; ++d) {
      // The energy is quadratic: the central difference is exact up to rounding.
      const double keep = t.coefficients()[n][d];
      t.coefficients()[n][d] = keep + h;
      const double up = ffd_bending_energy(t);
      t.coefficients()[n][d] = keep - h;
      const double down = ffd_bending_energy(t);
      t.coefficients()[n][d] = keep;
      EXPECT_NEAR(grad[n][d], (up - down) / (2 * h), 1e-7 * (1 + std::abs(grad[n][d]))) << n << " " << d;
      largest = std::max(largest, std::abs(grad[n][d]));
    }
  EXPECT_GT(largest, 1e-3);  // the check is not vacuous
}

// max_samples_per_control_point: a second cap, K x the level's control points (at least 16), the
// smaller of the two; 0 (the default) leaves max_samples alone. The coarse levels get fewer samples.
TEST(FfdRegistration, SamplesPerControlPointCapsTheCoarseLevels) {
  FfdParams p;
  EXPECT_EQ(ffd_level_sample_cap(p, 1000), p.max_samples);
  p.max_samples_per_control_point = 32;
  EXPECT_EQ(ffd_level_sample_cap(p, 1000), 32000u);
  EXPECT_EQ(ffd_level_sample_cap(p, 100000), p.max_samples);
  EXPECT_EQ(ffd_level_sample_cap(p, 0), 16u);
  p.max_samples = 0;  // no count cap: the per-point one alone
  EXPECT_EQ(ffd_level_sample_cap(p, 100000), 3200000u);
  p.max_samples_per_control_point = 0.5;
  EXPECT_EQ(ffd_level_sample_cap(p, 1001), 501u);
  p.max_samples_per_control_point = 1e300;  // beyond size_t: no per-point cap, no overflow
  EXPECT_EQ(ffd_level_sample_cap(p, 1000), 0u);
  p.max_samples = 262144;
  EXPECT_EQ(ffd_level_sample_cap(p, 1000), 262144u);

  FfdCase c(24, {1.5, 1.5, 3}, false);
  FfdParams q;
  q.spacing_mm = 6;
  q.levels = 2;
  q.max_iterations = 2;
  q.max_samples_per_control_point = 2;
  q.sample_gradient_weight = 0;  // the uniform draw: its count is the cap's (the gradient draw's is at most)
  const auto r = FfdRegistration(q).run(c.fixed, c.moving, null_progress());
  EXPECT_DOUBLE_EQ(r.report.details["max_samples_per_control_point"].get<double>(), 2);
  const auto& levels = r.report.details["levels"];
  ASSERT_EQ(levels.size(), 2u);
  for (const auto& level : levels) {
    // The subsample is a deterministic hash draw of fraction cap / candidates: about the cap.
    const double cap = 2.0 * level["control_points"].get<double>();
    const auto samples = level["samples_before_overlap"].get<double>();
    EXPECT_LE(samples, 1.2 * cap + 10) << level.dump();
    EXPECT_GE(samples, 0.8 * cap - 10) << level.dump();
    EXPECT_DOUBLE_EQ(level["samples_per_control_point"].get<double>(), samples / (cap / 2)) << level.dump();
  }
  // Uncapped, the coarse level samples its whole (smaller) image: more than 2 per control point.
  q.max_samples_per_control_point = 0;
  const auto u = FfdRegistration(q).run(c.fixed, c.moving, null_progress());
  EXPECT_GT(u.report.details["levels"][0]["samples_before_overlap"].get<std::size_t>(),
            levels[0]["samples_before_overlap"].get<std::size_t>());
}

TEST(FfdRegistration, TwoVoxelSpacingWithoutRegularisationStaysFiniteAndUnfolded) {
  FfdCase c(24, {2, 2, 2}, false);
  c.amp = 4;
  c.fixed = make_image(c.g, [&](const Eigen::Vector3d& x) { return c.tex(x + true_u(x, 6)); });
  FfdParams p;
  p.spacing_mm = 4;  // two voxels
  p.levels = 1;
  p.bending = 0;
  p.max_iterations = 40;
  p.max_step_voxels = 2;
  const auto r = FfdRegistration(p).run(c.fixed, c.moving, null_progress());
  for (const auto& v : r.transform.coefficients()) ASSERT_TRUE(v.allFinite());
  const auto& lvl = r.report.details["levels"][0];
  std::printf("2-voxel spacing: folded voxels %zu before correction, %zu after (%d correction steps), det J min %.3f\n",
              lvl["folded_voxels"].get<std::size_t>(), lvl["folded_voxels_after_correction"].get<std::size_t>(),
              lvl["folding_correction_iterations"].get<int>(), lvl["jacobian_min_after_correction"].get<double>());
  // Two-voxel spacing without regularisation folds here (deterministically), and the
  // correction removes it.
  EXPECT_GT(lvl["folded_voxels"].get<std::size_t>(), 0u) << lvl.dump();
  EXPECT_EQ(lvl["folded_voxels_after_correction"].get<std::size_t>(), 0u) << lvl.dump();
  EXPECT_TRUE(std::isfinite(r.report.residual));
}

TEST(FfdRegistration, IntensityOutliersAreClipped) {
  FfdCase c(32, {2, 2, 2}, false);
  ImageF spiky = c.moving;
  std::mt19937 rng(1);
  for (int q = 0; q < 200; ++q) spiky.voxels[rng() % spiky.voxels.size()] = 1e6f;  // 0.3 % hot voxels
  FfdParams p;
  p.levels = 2;
  p.max_iterations = 30;
  const double before = rmse_zero(c.g, c.amp, 10);
  const auto r = FfdRegistration(p).run(c.fixed, spiky, null_progress());
  EXPECT_LT(field_rmse(r.transform, c.g, c.amp, 10), 0.3 * before);
}

// ---- more extremes (DESIGN.md's list) ------------------------------------------------------

TEST(AffineRegistration, ExtremesGiveClearErrors) {
  FfdCase c(24, {2, 2, 2}, false);
  AffineParams p;
  p.levels = 1;
  p.max_iterations = 2;
  auto message = [&](const ImageF& f, const ImageF& m, const Mask* mask) {
    try {
      AffineRegistration r(p);
      if (mask) r.fixed_mask(*mask);
      r.run(f, m, null_progress());
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string("accepted");
  };
  const ImageF constant(c.g, 5.0f);
  EXPECT_NE(message(constant, c.moving, nullptr).find("fixed image"), std::string::npos);
  EXPECT_NE(message(constant, c.moving, nullptr).find("constant"), std::string::npos);
  EXPECT_NE(message(c.fixed, constant, nullptr).find("moving image"), std::string::npos);
  const Mask empty(c.g, 0);
  EXPECT_NE(message(c.fixed, c.moving, &empty).find("empty"), std::string::npos);
  ImageF far = c.moving;
  far.geometry.origin += Eigen::Vector3d(0, 0, -400);
  EXPECT_NE(message(c.fixed, far, nullptr).find("do not overlap"), std::string::npos);
  ImageF nan_image(c.g, std::numeric_limits<float>::quiet_NaN());
  EXPECT_NE(message(nan_image, c.moving, nullptr).find("no finite voxel"), std::string::npos);
  // The smoothing (session 17; the FFD's affine stage passes its own) must be finite and >= 0.
  p.smoothing_fixed_mm = Eigen::Vector3d(1, -1, 1);
  EXPECT_NE(message(c.fixed, c.moving, nullptr).find("smoothing"), std::string::npos);
  p.smoothing_fixed_mm = Eigen::Vector3d::Zero();
  p.smoothing_moving_mm = Eigen::Vector3d(0, std::nan(""), 0);
  EXPECT_NE(message(c.fixed, c.moving, nullptr).find("smoothing"), std::string::npos);
  p.smoothing_moving_mm = Eigen::Vector3d::Constant(1.5);  // a valid σ: runs
  EXPECT_EQ(message(c.fixed, c.moving, nullptr), "accepted");
}

// NaN and Inf voxels (e.g. outside a resampled field of view): excluded from the samples
// (fixed) and from the histogram (moving), never propagated into the transform.
TEST(FfdRegistration, NanAndInfVoxelsAreExcluded) {
  FfdCase c(32, {2, 2, 2}, false);
  ImageF fixed = c.fixed, moving = c.moving;
  for (int k = 0; k < 32; ++k)
    for (int j = 0; j < 32; ++j) {
      fixed.at(0, j, k) = std::numeric_limits<float>::quiet_NaN();
      moving.at(31, j, k) = std::numeric_limits<float>::infinity();
      moving.at(30, j, k) = -std::numeric_limits<float>::infinity();
    }
  FfdParams p;
  p.levels = 2;
  p.max_iterations = 30;
  const double before = rmse_zero(c.g, c.amp, 10);
  for (SimilarityMetric metric : {SimilarityMetric::NMI, SimilarityMetric::SSD}) {
    p.metric = metric;
    const auto r = FfdRegistration(p).run(fixed, moving, null_progress());
    for (const auto& v : r.transform.coefficients()) ASSERT_TRUE(v.allFinite());
    EXPECT_TRUE(std::isfinite(r.report.residual));
    EXPECT_LT(field_rmse(r.transform, c.g, c.amp, 10), 0.4 * before) << metric_name(metric);
  }
}

// Control-point spacing above the image extent (4 nodes per axis: a near-affine cubic) and
// below two voxels (one voxel, no regularisation): finite results, folding reported/corrected.
TEST(FfdRegistration, SpacingAboveTheImageAndBelowTwoVoxels) {
  FfdCase c(24, {2, 2, 2}, false);
  FfdParams p;
  p.levels = 1;
  p.max_iterations = 15;
  p.spacing_mm = 500;
  const auto big = FfdRegistration(p).run(c.fixed, c.moving, null_progress());
  EXPECT_EQ(big.transform.lattice().size[0], 4);
  for (const auto& v : big.transform.coefficients()) ASSERT_TRUE(v.allFinite());
  EXPECT_LT(field_rmse(big.transform, c.g, c.amp, 10), rmse_zero(c.g, c.amp, 10));
  p.spacing_mm = 2;  // one voxel
  p.bending = 0;
  p.max_iterations = 20;
  const auto tiny = FfdRegistration(p).run(c.fixed, c.moving, null_progress());
  for (const auto& v : tiny.transform.coefficients()) ASSERT_TRUE(v.allFinite());
  const auto& lvl = tiny.report.details["levels"][0];
  EXPECT_EQ(lvl["folded_voxels_after_correction"].get<std::size_t>(), 0u) << lvl.dump();
  EXPECT_GT(tiny.report.details["jacobian_min"].get<double>(), 0);
  // Without the correction, folding is reported, not hidden.
  p.correct_folding = false;
  p.max_step_voxels = 3;
  const auto raw = FfdRegistration(p).run(c.fixed, c.moving, null_progress());
  const auto& rl = raw.report.details["levels"][0];
  EXPECT_EQ(rl["folded_voxels_after_correction"].get<std::size_t>(), rl["folded_voxels"].get<std::size_t>());
  EXPECT_EQ(raw.report.details["folded_fraction"].get<double>() > 0, raw.report.details["jacobian_min"].get<double>() <= 0);
}

// A one-voxel-thick image (a single slice): in-plane motion recovered, nothing non-finite.
TEST(FfdRegistration, OneVoxelThickImage) {
  Geometry g;
  g.size = {48, 48, 1};
  g.spacing = {1.5, 1.5, 3};
  g.origin = {-35.25, -35.25, 0};
  const Texture tex(30, 11);
  const Eigen::Vector3d shift(1.2, -0.8, 0);
  const ImageF fixed = make_image(g, [&](const Eigen::Vector3d& x) { return tex(x + shift); });
  const ImageF moving = make_image(g, tex);
  FfdParams p;
  p.levels = 2;
  p.spacing_mm = 15;
  p.max_iterations = 30;
  const auto r = FfdRegistration(p).run(fixed, moving, null_progress());
  for (const auto& v : r.transform.coefficients()) ASSERT_TRUE(v.allFinite());
  double ss = 0;
  int n = 0;
  for (int j = 12; j < 36; ++j)
    for (int i = 12; i < 36; ++i) {
      const Eigen::Vector3d x = g.voxel_world(i, j, 0);
      ss += (r.transform.apply(x) - x - shift).head<2>().squaredNorm();
      ++n;
    }
  EXPECT_LT(std::sqrt(ss / n), 0.3 * shift.norm());
}

// The NMI stall of noise-free pairs (docs/mri2mri.md: "NMI makes no step at all" on FE-warped
// phantom pairs). Root cause: with trilinear sampling of the moving image the metric has a kink
// wherever a sample crosses a voxel centre, and at identity every sample of a pair on one grid
// sits on one; the trilinear gradient there is one-sided (a forward difference whatever the
// direction of motion), so the CG direction is often not a descent direction and the line
// search gives up early. Cubic B-spline sampling (the default) is C2 with an exact gradient.
// Pair: the noise-free small phantom (3 mm voxels) under a 2.5 mm known warp vs itself.
TEST(FfdRegistration, NoiseFreePairConvergesWithCubicSampling) {
  BreastPhantomParams pp = regtest::small_phantom_params();
  pp.voxel_size_mm = {3, 3, 3};
  pp.noise_sigma = 0;
  pp.mesh_spacing_mm = 3;
  const BreastPhantom ph = generate_breast_phantom(pp, null_progress());
  KnownWarpParams wp;
  wp.amplitude_mm = 2.5;
  const WarpedPhantom w = apply_known_warp(ph, KnownWarp::for_phantom(BreastPhantomModel(pp), wp), null_progress());
  auto breast_rmse = [&](const BSplineTransform* t) {
    const DisplacementField u = t ? t->rasterise(w.image.geometry) : DisplacementField(w.image.geometry);
    double ss = 0;
    std::size_t n = 0;
    for (std::size_t i = 0; i < w.u_true.voxels.size(); ++i) {
      const short l = w.labels.voxels[i];
      if (l != phantom_label::kFat && l != phantom_label::kFibroglandular && l != phantom_label::kTumour) continue;
      ss += (u.voxels[i] - w.u_true.voxels[i]).cast<double>().squaredNorm();
      ++n;
    }
    return std::sqrt(ss / static_cast<double>(n));
  };
  const double before = breast_rmse(nullptr);
  FfdParams p;
  p.spacing_mm = 12;
  p.levels = 2;
  p.max_iterations = 40;
  double rmse[2];
  for (MovingInterpolation interp : {MovingInterpolation::Linear, MovingInterpolation::Cubic}) {
    p.interpolation = interp;
    const auto r = FfdRegistration(p).run(w.image, ph.image, null_progress());
    const int k = interp == MovingInterpolation::Cubic;
    rmse[k] = breast_rmse(&r.transform);
    std::printf("noise-free pair, %s sampling: RMSE %.3f mm (before %.3f), %d iterations, converged %d\n",
                interpolation_name(interp), rmse[k], before, r.report.iterations, r.report.converged);
    EXPECT_TRUE(r.report.converged);
  }
  EXPECT_LT(rmse[1], 0.15 * before);   // cubic: converges to a small error
  EXPECT_GT(rmse[0], 2 * rmse[1]);     // the diagnosis: trilinear sampling stops far short of it
}
