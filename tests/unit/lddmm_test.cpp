// Landmark LDDMM: kernel, Hamiltonian derivatives, shooting, adjoint gradient, optimiser,
// dense flow, and the extremes (coincident/collinear landmarks, one landmark, kernel widths).
#include <gtest/gtest.h>
#include <omp.h>

#include <cmath>
#include <random>
#include <string>

#include "reg/core/error.hpp"
#include "reg/core/progress.hpp"
#include "reg/lddmm/dense_flow.hpp"
#include "reg/lddmm/hamiltonian.hpp"
#include "reg/lddmm/landmark_lddmm.hpp"
#include "reg/transform/jacobian.hpp"

namespace {

using reg::FlatPoints;

FlatPoints random_points(int n, double scale, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-scale, scale);
  FlatPoints x(3 * static_cast<std::size_t>(n));
  for (double& v : x) v = u(rng);
  return x;
}

reg::LddmmGeodesic sample_geodesic(int m, double sigma, unsigned seed) {
  reg::LddmmGeodesic g{reg::GaussianKernel::single(sigma), 8, reg::Integrator::RK4, random_points(m, 20, seed),
                       random_points(m, 4, seed + 1)};
  return g;
}

// The objective's adjoint gradient at p0 against central finite differences.
void expect_gradient_matches_fd(const reg::LddmmObjective& obj, const FlatPoints& p0, const std::string& what) {
  FlatPoints g;
  obj.evaluate(p0, &g);
  const double eps = 1e-6;
  for (std::size_t i = 0; i < p0.size(); ++i) {
    FlatPoints a = p0, b = p0;
    a[i] += eps;
    b[i] -= eps;
    const double fd = (obj.evaluate(a, nullptr) - obj.evaluate(b, nullptr)) / (2 * eps);
    EXPECT_NEAR(g[i], fd, 1e-5 * (1 + std::abs(fd))) << what << " i=" << i;
  }
}

TEST(LddmmDenseFlow, ForwardAndBackwardAreInverseAndDetJPositive) {
  const auto geo = sample_geodesic(12, 12.0, 20);
  const reg::Geometry grid = reg::Geometry::covering({-30, -30, -30}, {30, 30, 30}, {16, 16, 16});
  reg::DenseFlowParams P;
  P.method = reg::FlowMethod::Exact;
  const auto fwd = reg::flow_grid(geo, grid, reg::FlowDirection::Forward, P, reg::null_progress());
  // Points flowed forward then backward come home.
  std::vector<Eigen::Vector3d> pts{{0, 0, 0}, {10, -5, 3}, {-20, 15, 8}};
  const auto there = reg::flow_points(geo, pts, reg::FlowDirection::Forward);
  const auto back = reg::flow_points(geo, there, reg::FlowDirection::Backward);
  for (std::size_t i = 0; i < pts.size(); ++i) EXPECT_LT((back[i] - pts[i]).norm(), 1e-4);
  // The grid field agrees with flow_points at a voxel centre.
  const Eigen::Vector3d c = grid.voxel_world(5, 7, 9);
  const auto fc = reg::flow_points(geo, {c}, reg::FlowDirection::Forward);
  EXPECT_LT((fwd.field.at(5, 7, 9).cast<double>() - (fc[0] - c)).norm(), 1e-4);
  double umax = 0;
  for (const auto& u : fwd.field.voxels) umax = std::max(umax, static_cast<double>(u.norm()));
  EXPECT_GT(umax, 2.0);
  const auto stats = reg::jacobian_stats(reg::jacobian_determinant(fwd.field));
  EXPECT_GT(stats.min, 0.0);
  EXPECT_EQ(fwd.method_used, reg::FlowMethod::Exact);
}

TEST(LddmmDenseFlow, FftAgreesWithExactSumsToOnePercent) {
  const auto geo = sample_geodesic(40, 10.0, 30);
  const reg::Geometry grid = reg::Geometry::covering({-30, -30, -30}, {30, 30, 30}, {20, 20, 20});
  reg::DenseFlowParams P;
  P.method = reg::FlowMethod::Exact;
  const auto exact = reg::flow_grid(geo, grid, reg::FlowDirection::Forward, P, reg::null_progress());
  P.method = reg::FlowMethod::Fft;
  const auto fft = reg::flow_grid(geo, grid, reg::FlowDirection::Forward, P, reg::null_progress());
  double err = 0, mag = 0;
  for (std::size_t q = 0; q < exact.field.voxels.size(); ++q) {
    err = std::max(err, static_cast<double>((exact.field.voxels[q] - fft.field.voxels[q]).norm()));
    mag = std::max(mag, static_cast<double>(exact.field.voxels[q].norm()));
  }
  EXPECT_LT(err / mag, 0.01) << "max error " << err << " of " << mag;
  EXPECT_LT(fft.relative_error, 0.01);
  EXPECT_GT(fft.relative_error, 0.0);   // the reported check really compares two methods
  EXPECT_NEAR(fft.max_error_mm, err, err);   // same order as the full comparison
  // Backward through FFT as well.
  const auto bwd = reg::flow_grid(geo, grid, reg::FlowDirection::Backward, P, reg::null_progress());
  EXPECT_LT(bwd.relative_error, 0.01);
  // The convolutions run in parallel, one work buffer per thread: the field is the same
  // to the bit with 1 thread and with 3 (more threads than the machine's 2 cores).
  const int threads = omp_get_max_threads();
  std::vector<reg::DisplacementField> fields;
  for (int t : {1, 3}) {
    omp_set_num_threads(t);
    fields.push_back(reg::flow_grid(geo, grid, reg::FlowDirection::Backward, P, reg::null_progress()).field);
  }
  omp_set_num_threads(threads);
  EXPECT_EQ(fields[0].voxels, fields[1].voxels);
  EXPECT_EQ(fields[0].voxels, bwd.field.voxels);
}

TEST(LddmmDenseFlow, ZeroOutsideMask) {
  const auto geo = sample_geodesic(5, 15.0, 40);
  const reg::Geometry grid = reg::Geometry::covering({-20, -20, -20}, {20, 20, 20}, {8, 8, 8});
  auto r = reg::flow_grid(geo, grid, reg::FlowDirection::Forward, {}, reg::null_progress());
  reg::Mask mask(grid);
  for (int k = 0; k < 4; ++k)
    for (int j = 0; j < 8; ++j)
      for (int i = 0; i < 8; ++i) mask.at(i, j, k) = 1;
  EXPECT_EQ(reg::zero_outside_mask(r.field, mask), 256u);
  EXPECT_EQ(r.field.at(3, 3, 6).norm(), 0.f);
  EXPECT_GT(r.field.at(3, 3, 2).norm(), 0.f);
}

TEST(LddmmKernel, SigmaConventionAndSums) {
  const reg::GaussianKernel k({{10.0, 1.0}, {5.0, 0.5}});
  const double r2 = 49.0;
  EXPECT_NEAR(k.value(r2), std::exp(-r2 / 200.0) + 0.5 * std::exp(-r2 / 50.0), 1e-15);
  double g, g1, g2;
  k.derivatives(r2, g, g1, g2);
  const double h = 1e-4;
  EXPECT_NEAR(g1, (k.value(r2 + h) - k.value(r2 - h)) / (2 * h), 1e-9);
  double a, b, c, a2, b2, c2;
  k.derivatives(r2 + h, a, b, c);
  k.derivatives(r2 - h, a2, b2, c2);
  EXPECT_NEAR(g2, (b - b2) / (2 * h), 1e-9);
  EXPECT_THROW(reg::GaussianKernel({{0.0, 1.0}}), reg::Error);
  EXPECT_THROW(reg::GaussianKernel({{5.0, -1.0}}), reg::Error);
  EXPECT_THROW(reg::GaussianKernel(std::vector<reg::KernelScale>{}), reg::Error);
}

TEST(LddmmHamiltonian, GradientsAndHessianAgainstFiniteDifferences) {
  const reg::GaussianKernel k({{8.0, 1.0}, {20.0, 0.3}});
  const FlatPoints q = random_points(7, 15, 1), p = random_points(7, 5, 2);
  FlatPoints dq, dp;
  reg::hamiltonian_rhs(k, q, p, dq, dp);
  const double eps = 1e-5;
  for (std::size_t i = 0; i < q.size(); ++i) {
    FlatPoints qa = q, qb = q, pa = p, pb = p;
    qa[i] += eps;
    qb[i] -= eps;
    pa[i] += eps;
    pb[i] -= eps;
    const double dHdq = (reg::hamiltonian(k, qa, p) - reg::hamiltonian(k, qb, p)) / (2 * eps);
    const double dHdp = (reg::hamiltonian(k, q, pa) - reg::hamiltonian(k, q, pb)) / (2 * eps);
    EXPECT_NEAR(-dp[i], dHdq, 1e-6 * (1 + std::abs(dHdq)));
    EXPECT_NEAR(dq[i], dHdp, 1e-6 * (1 + std::abs(dHdp)));
  }
  // Hessian-vector product = directional derivative of the gradient.
  const FlatPoints eq = random_points(7, 1, 3), ep = random_points(7, 1, 4);
  FlatPoints hq, hp;
  reg::hamiltonian_hessian_vector(k, q, p, eq, ep, hq, hp);
  FlatPoints qa = q, qb = q, pa = p, pb = p;
  for (std::size_t i = 0; i < q.size(); ++i) {
    qa[i] += eps * eq[i];
    qb[i] -= eps * eq[i];
    pa[i] += eps * ep[i];
    pb[i] -= eps * ep[i];
  }
  FlatPoints va, fa, vb, fb;
  reg::hamiltonian_rhs(k, qa, pa, va, fa);
  reg::hamiltonian_rhs(k, qb, pb, vb, fb);
  for (std::size_t i = 0; i < q.size(); ++i) {
    EXPECT_NEAR(hq[i], -(fa[i] - fb[i]) / (2 * eps), 1e-6);
    EXPECT_NEAR(hp[i], (va[i] - vb[i]) / (2 * eps), 1e-6);
  }
}

TEST(LddmmShooting, HamiltonianConservedWithRk4) {
  const reg::GeodesicShooting s(reg::GaussianKernel::single(10.0), 20, reg::Integrator::RK4);
  reg::ShootingState z0{random_points(30, 20, 5), random_points(30, 6, 6), {}};
  std::vector<reg::ShootingState> path;
  s.shoot(z0, nullptr, &path);
  const double h0 = reg::hamiltonian(s.kernel(), z0.c, z0.p);
  double worst = 0;
  for (const auto& z : path) worst = std::max(worst, std::abs(reg::hamiltonian(s.kernel(), z.c, z.p) - h0) / h0);
  EXPECT_LT(worst, 1e-3);
  // The control points really moved (not a trivial flow).
  double moved = 0;
  for (std::size_t i = 0; i < z0.c.size(); ++i) moved = std::max(moved, std::abs(path.back().c[i] - z0.c[i]));
  EXPECT_GT(moved, 5.0);
}

// Two landmarks moving head-on: s = |q1 − q2|, momenta ±π along the axis. With H conserved,
// ṡ = −2√(H (1 − g(s²))), so the time to go from s0 to s1 is ∫ ds / (2√(H(1−g))) — a 1-D
// quadrature independent of the shooting code.
TEST(LddmmShooting, TwoLandmarksHeadOnMatchDirectQuadrature) {
  const double sigma = 10, s0 = 20, pi0 = 4;
  const reg::GaussianKernel k = reg::GaussianKernel::single(sigma);
  const reg::GeodesicShooting s(k, 40, reg::Integrator::RK4);
  reg::ShootingState z0{{-s0 / 2, 0, 0, s0 / 2, 0, 0}, {pi0, 0, 0, -pi0, 0, 0}, {}};
  const reg::ShootingState z1 = s.shoot(z0);
  const double s1 = z1.c[3] - z1.c[0];
  const double H = pi0 * pi0 * (1 - k.value(s0 * s0));
  EXPECT_NEAR(reg::hamiltonian(k, z0.c, z0.p), H, 1e-12);
  // Simpson quadrature of the travel time from s0 down to s1.
  auto dt = [&](double s) { return 1.0 / (2.0 * std::sqrt(H * (1.0 - k.value(s * s)))); };
  const int n = 2000;
  double t = 0;
  for (int i = 0; i <= n; ++i) {
    const double si = s1 + (s0 - s1) * i / n;
    t += (i == 0 || i == n ? 1 : (i % 2 ? 4 : 2)) * dt(si);
  }
  t *= (s0 - s1) / (3.0 * n);
  EXPECT_NEAR(t, 1.0, 1e-5);
  EXPECT_LT(s1, s0 - 1.0);   // they did approach
  // Momentum conservation: p1 + p2 stays zero, centre stays put.
  EXPECT_NEAR(z1.p[0] + z1.p[3], 0, 1e-12);
  EXPECT_NEAR(z1.c[0] + z1.c[3], 0, 1e-12);
}

TEST(LddmmShooting, AdjointGradientMatchesFiniteDifferences) {
  for (reg::Integrator integ : {reg::Integrator::Euler, reg::Integrator::Ralston, reg::Integrator::RK4}) {
    const reg::GeodesicShooting s(reg::GaussianKernel({{9.0, 1.0}, {25.0, 0.5}}), 6, integ);
    const FlatPoints c = random_points(6, 15, 7), x = random_points(5, 15, 8);
    const FlatPoints targets = random_points(5, 18, 9);
    const std::vector<double> w{1, 2, 0.5, 3, 1};
    reg::LddmmObjective obj(s, c, x, false, targets, w, 0.3);
    expect_gradient_matches_fd(obj, random_points(6, 4, 10), reg::integrator_name(integ));
  }
  // Dense (Joshi–Miller) mode: matching the control points themselves.
  const reg::GeodesicShooting s(reg::GaussianKernel::single(12.0), 8, reg::Integrator::RK4);
  const FlatPoints c = random_points(8, 15, 11), targets = random_points(8, 18, 12);
  reg::LddmmObjective obj(s, c, {}, true, targets, std::vector<double>(8, 1.5), 0.1);
  expect_gradient_matches_fd(obj, random_points(8, 3, 13), "landmark mode");
}

// One landmark: q̇ = k(0)p, ṗ = 0, so q1 = q0 + p0 and E = γ|p|²/2 + w|q0 + p − y|² has the
// minimiser p = 2w(y − q0)/(γ + 2w).
TEST(LandmarkLddmm, OneLandmarkAnalytic) {
  reg::LandmarkLddmmParams P;
  P.regularity = 0.5;
  P.kernel = {{15.0, 1.0}};
  const Eigen::Vector3d s(1, 2, 3), t(6, -2, 10);
  const auto r = reg::LandmarkLddmm(P).run({s}, {t}, {2.0}, reg::null_progress());
  const Eigen::Vector3d p(r.geodesic.momenta[0], r.geodesic.momenta[1], r.geodesic.momenta[2]);
  const Eigen::Vector3d expect = 2 * 2.0 * (t - s) / (0.5 + 2 * 2.0);
  EXPECT_LT((p - expect).norm(), 1e-6);
  EXPECT_LT((r.deformed[0] - (s + expect)).norm(), 1e-6);
  EXPECT_TRUE(r.report.converged);
}

// A sliding landmark (normal n) is matched along n only: E = γ|p|²/2 + w((q0 + p − y)·n)²
// has the minimiser p = 2w((y − q0)·n) n/(γ + 2w); the tangential part of y − q0 is ignored.
TEST(LandmarkLddmm, SlidingLandmarkMovesAlongItsNormalOnly) {
  reg::LandmarkLddmmParams P;
  P.regularity = 0.5;
  P.kernel = {{15.0, 1.0}};
  const Eigen::Vector3d s(1, 2, 3), t(6, -2, 10), n(0, 0, 1);
  const auto r = reg::LandmarkLddmm(P).sliding_normals({2.0 * n}).run({s}, {t}, {2.0}, reg::null_progress());
  const Eigen::Vector3d p(r.geodesic.momenta[0], r.geodesic.momenta[1], r.geodesic.momenta[2]);
  const Eigen::Vector3d expect = 2 * 2.0 * (t - s).dot(n) * n / (0.5 + 2 * 2.0);
  EXPECT_LT((p - expect).norm(), 1e-6);
  EXPECT_NEAR(r.errors_mm[0], (t - s).dot(n) * 0.5 / (0.5 + 2 * 2.0), 1e-6);   // the normal residual
  EXPECT_EQ(r.report.details["sliding_landmarks"], 1);
  // Normals: one per landmark, finite.
  EXPECT_THROW(reg::LandmarkLddmm(P).sliding_normals({n, n}).run({s}, {t}, {}, reg::null_progress()), reg::Error);
  EXPECT_THROW(reg::LandmarkLddmm(P).sliding_normals({Eigen::Vector3d(NAN, 0, 0)}), reg::Error);
  // The objective's gradient with sliding points against finite differences (grid mode).
  const reg::GeodesicShooting sh(reg::GaussianKernel::single(12.0), 6, reg::Integrator::RK4);
  const FlatPoints c = random_points(6, 15, 21), x = random_points(4, 15, 22), targets = random_points(4, 18, 23);
  reg::LddmmObjective obj(sh, c, x, false, targets, {1, 2, 0.5, 3}, 0.2);
  obj.set_normals({0, 0, 1, 0, 0, 0, 0.6, 0.8, 0, 1, 0, 0});   // the second point is matched in full
  expect_gradient_matches_fd(obj, random_points(6, 4, 24), "sliding");
}

TEST(LandmarkLddmm, MatchesLandmarksAndConservesHamiltonian) {
  std::vector<Eigen::Vector3d> src, dst;
  for (int i = 0; i < 20; ++i) {
    const double a = i * 0.7;
    src.emplace_back(20 * std::cos(a), 20 * std::sin(a), 3.0 * i - 30);
    dst.push_back(src.back() + Eigen::Vector3d(5 * std::sin(0.1 * i), 3, -0.2 * src.back()[2]));
  }
  reg::LandmarkLddmmParams P;
  P.kernel = {{15.0, 1.0}};
  P.regularity = 1e-3;
  const auto r = reg::LandmarkLddmm(P).run(src, dst, {}, reg::null_progress());
  double worst = 0;
  for (double e : r.errors_mm) worst = std::max(worst, e);
  EXPECT_LT(worst, 0.2);
  EXPECT_LT(std::abs(r.hamiltonian_end - r.hamiltonian_start) / r.hamiltonian_start, 1e-3);
  EXPECT_EQ(r.report.details["control_mode"], "landmarks");
}

TEST(LandmarkLddmm, HeavierWeightsPullTheirLandmarkCloser) {
  // Two close landmarks with conflicting targets: the heavier one wins.
  const std::vector<Eigen::Vector3d> src{{0, 0, 0}, {1, 0, 0}}, dst{{0, 10, 0}, {1, -10, 0}};
  reg::LandmarkLddmmParams P;
  P.kernel = {{30.0, 1.0}};
  P.regularity = 1.0;
  const auto r = reg::LandmarkLddmm(P).run(src, dst, {10.0, 1.0}, reg::null_progress());
  EXPECT_LT(r.errors_mm[0], r.errors_mm[1]);
}

TEST(LandmarkLddmmExtremes, CoincidentLandmarksAreMerged) {
  const std::vector<Eigen::Vector3d> src{{0, 0, 0}, {0, 0, 0}, {10, 0, 0}}, dst{{2, 0, 0}, {4, 0, 0}, {10, 3, 0}};
  reg::LandmarkLddmmParams P;
  P.kernel = {{5.0, 1.0}};
  P.regularity = 1e-4;
  const auto r = reg::LandmarkLddmm(P).run(src, dst, {}, reg::null_progress());
  EXPECT_EQ(r.merged_landmarks, 1);
  EXPECT_EQ(r.geodesic.control_points.size(), 6u);
  EXPECT_NEAR(r.deformed[0][0], 3.0, 0.05);   // the average of the two targets
  EXPECT_LT(r.errors_mm[2], 0.05);
  for (const auto& d : r.deformed) EXPECT_TRUE(d.allFinite());
}

TEST(LandmarkLddmmExtremes, CollinearLandmarksAndKernelWidths) {
  std::vector<Eigen::Vector3d> src, dst;
  for (int i = 0; i < 10; ++i) {
    src.emplace_back(10.0 * i, 0, 0);
    dst.emplace_back(10.0 * i, 2.0 + 0.1 * i, 0);
  }
  for (double sigma : {0.5, 10.0, 1e4}) {   // far below the spacing, comparable, far above the extent
    reg::LandmarkLddmmParams P;
    P.kernel = {{sigma, 1.0}};
    P.regularity = 1e-3;
    P.max_iterations = 150;
    const auto r = reg::LandmarkLddmm(P).run(src, dst, {}, reg::null_progress());
    for (const auto& d : r.deformed) ASSERT_TRUE(d.allFinite()) << sigma;
    double mean = 0;
    for (double e : r.errors_mm) mean += e / 10;
    EXPECT_LT(mean, 0.3) << "sigma=" << sigma;
    if (sigma == 0.5) {
      // Isolated Gaussians: a point between landmarks does not move.
      const auto u = reg::flow_points(r.geodesic, {Eigen::Vector3d(5, 0, 0)}, reg::FlowDirection::Forward);
      EXPECT_LT((u[0] - Eigen::Vector3d(5, 0, 0)).norm(), 1e-6);
    }
  }
}

TEST(LandmarkLddmmExtremes, BadInputIsAClearError) {
  reg::LandmarkLddmm l;
  EXPECT_THROW(l.run({}, {}, {}, reg::null_progress()), reg::Error);
  EXPECT_THROW(l.run({{0, 0, 0}}, {{0, 0, 0}, {1, 1, 1}}, {}, reg::null_progress()), reg::Error);
  EXPECT_THROW(l.run({{NAN, 0, 0}}, {{0, 0, 0}}, {}, reg::null_progress()), reg::Error);
  EXPECT_THROW(l.run({{0, 0, 0}}, {{1, 0, 0}}, {0.0}, reg::null_progress()), reg::Error);
  reg::LandmarkLddmmParams P;
  P.control_points = reg::ControlPointMode::Grid;
  P.kernel = {{0.01, 1.0}};
  EXPECT_THROW(reg::LandmarkLddmm(P).run({{0, 0, 0}, {100, 100, 100}}, {{1, 0, 0}, {100, 100, 101}}, {},
                                         reg::null_progress()),
               reg::Error);
}

TEST(LandmarkLddmm, ControlGridModeMatchesManyLandmarks) {
  std::vector<Eigen::Vector3d> src, dst;
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-30, 30);
  for (int i = 0; i < 120; ++i) {
    const Eigen::Vector3d p(u(rng), u(rng), u(rng));
    src.push_back(p);
    dst.push_back(p + Eigen::Vector3d(4 * std::sin(p[1] / 20), 3 * std::cos(p[0] / 25), 2));
  }
  reg::LandmarkLddmmParams P;
  P.kernel = {{20.0, 1.0}};
  P.control_points = reg::ControlPointMode::Grid;
  P.regularity = 1e-3;
  P.time_steps = 4;
  P.max_iterations = 80;
  const auto r = reg::LandmarkLddmm(P).run(src, dst, {}, reg::null_progress());
  EXPECT_EQ(r.report.details["control_mode"], "grid");
  EXPECT_LT(r.report.residual, 0.3) << r.report.to_json().dump();
}

}  // namespace

namespace {

// Kernel sums above the parallel threshold (n·m > 4e5) with 1 and 2 threads, against a
// direct scalar evaluation with std::exp (the vectorised exponential is ≤ 4 ulp).
TEST(LddmmKernelSums, ThreadCountIndependentAndMatchDirectSums) {
  const reg::GaussianKernel k({{8.0, 1.0}, {25.0, 0.5}});
  const int m = 300, n = 2000;
  const FlatPoints c = random_points(m, 40, 3), p = random_points(m, 2, 4), x = random_points(n, 45, 5),
                   w = random_points(n, 1, 6);
  const int threads = omp_get_max_threads();
  FlatPoints v[2], dq[2], dp[2], gc[2], gp[2], gx[2];
  for (int t = 0; t < 2; ++t) {
    omp_set_num_threads(t + 1);
    reg::kernel_velocity(k, c, p, x, v[t]);
    reg::hamiltonian_rhs(k, c, p, dq[t], dp[t]);
    gc[t].assign(c.size(), 0.0);
    gp[t].assign(c.size(), 0.0);
    gx[t].assign(x.size(), 0.0);
    reg::kernel_velocity_adjoint(k, c, p, x, w, gc[t], gp[t], gx[t]);
  }
  omp_set_num_threads(threads);
  EXPECT_EQ(v[0], v[1]);
  EXPECT_EQ(dq[0], dq[1]);
  EXPECT_EQ(dp[0], dp[1]);
  EXPECT_EQ(gc[0], gc[1]);
  EXPECT_EQ(gp[0], gp[1]);
  EXPECT_EQ(gx[0], gx[1]);
  double worst = 0, scale = 0;
  for (int a = 0; a < n; a += 37)
    for (int d = 0; d < 3; ++d) {
      double s = 0;
      for (int j = 0; j < m; ++j) {
        double r2 = 0;
        for (int e = 0; e < 3; ++e) r2 += std::pow(x[3 * a + e] - c[3 * j + e], 2);
        s += (std::exp(-r2 / (2 * 64.0)) + 0.5 * std::exp(-r2 / (2 * 625.0))) * p[3 * j + d];
      }
      worst = std::max(worst, std::abs(s - v[0][3 * a + d]));
      scale = std::max(scale, std::abs(s));
    }
  EXPECT_LT(worst, 1e-12 * scale);
}

}  // namespace
