// libfem: elements, materials, tangent, patch test, small verification problems.
#include <gtest/gtest.h>
#include <omp.h>

#include <Eigen/Geometry>

#include <cmath>
#include <functional>
#include <random>
#include <utility>
#include <vector>

#include "fem/boundary/node_set.hpp"
#include "fem/element/tet_element.hpp"
#include "fem/load/traction.hpp"
#include "fem/mesh/structured_mesh.hpp"
#include "fem/solver/assembler.hpp"
#include "fem/solver/solver.hpp"
#include "reg/core/error.hpp"

using namespace fem;

namespace {

Material neo(double mu, double K, VolumetricForm form = VolumetricForm::Quadratic, double rho = 1000) {
  Material m;
  m.shear_modulus_pa = mu;
  m.bulk_modulus_pa = K;
  m.volumetric = form;
  m.density_kg_m3 = rho;
  return m;
}

// y = K x with K stored as the upper triangle.
Eigen::VectorXd symmetric_product(const SparsePattern& P, const std::vector<double>& K, const Eigen::VectorXd& x) {
  Eigen::VectorXd y = Eigen::VectorXd::Zero(x.size());
  for (int c = 0; c < P.dofs; ++c)
    for (int k = P.colptr[c]; k < P.colptr[c + 1]; ++k) {
      const int r = P.rowind[k];
      y[r] += K[k] * x[c];
      if (r != c) y[c] += K[k] * x[r];
    }
  return y;
}

double tangent_error(ElementType type, const Material& mat, double amplitude, double stabilisation = 0.0,
                     int tet10_points = 4) {
  FeModel m = model_from_mesh(box_tet_mesh(2, 2, 2, {0, 0, 0}, {10, 8, 12}), type, "box");
  m.pressure_stabilisation = stabilisation;
  m.tet10_quadrature_points = tet10_points;
  m.materials = {mat};
  m.gravity_m_s2 = {3, -9.81, 2};
  // Two materials so that ANP pressure nodes split at the interface.
  m.materials.push_back(neo(mat.shear_modulus_pa * 3, mat.bulk_modulus_pa * 2, mat.volumetric));
  m.materials[1].model = mat.model;
  for (std::size_t e = 0; e < m.element_count(); e += 3) m.element_material[e] = 1;
  Assembler a(m);
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> U(-1, 1);
  Eigen::VectorXd u(3 * m.node_count()), v(3 * m.node_count());
  for (int i = 0; i < u.size(); ++i) {
    u[i] = amplitude * U(rng);
    v[i] = U(rng);
  }
  std::vector<double> K;
  Eigen::VectorXd R, Rp, Rm;
  EXPECT_TRUE(a.evaluate(u, 0.7, &R, &K).ok);
  const Eigen::VectorXd Kv = symmetric_product(a.pattern(), K, v);
  const double h = 1e-6;
  EXPECT_TRUE(a.evaluate(u + h * v, 0.7, &Rp, nullptr).ok);
  EXPECT_TRUE(a.evaluate(u - h * v, 0.7, &Rm, nullptr).ok);
  const Eigen::VectorXd fd = (Rp - Rm) / (2 * h);
  // Residual = gradient of the energy: check it too.
  const double Ep = a.evaluate(u + h * v, 0.7, nullptr, nullptr).energy;
  const double Em = a.evaluate(u - h * v, 0.7, nullptr, nullptr).energy;
  EXPECT_NEAR((Ep - Em) / (2 * h), R.dot(v), 1e-6 * std::abs(R.dot(v)) + 1e-9);
  return (Kv - fd).norm() / Kv.norm();
}

}  // namespace

TEST(FemMaterial, TangentMatchesFiniteDifferences) {
  Eigen::Matrix3d F;
  F << 1.1, 0.2, -0.1, 0.05, 0.9, 0.15, -0.2, 0.1, 1.2;
  for (auto form : {VolumetricForm::Quadratic, VolumetricForm::Log, VolumetricForm::Ogden})
    for (bool vol : {true, false}) {
      Material m = neo(300, 15000, form);
      double W;
      Eigen::Matrix3d P;
      Tangent9 A;
      ASSERT_TRUE(evaluate_material(m, F, W, P, &A, vol));
      const double h = 1e-6;
      for (int c = 0; c < 9; ++c) {
        Eigen::Matrix3d Fp = F, Fm = F;
        Fp(c % 3, c / 3) += h;
        Fm(c % 3, c / 3) -= h;
        double Wp, Wm;
        Eigen::Matrix3d Pp, Pm;
        evaluate_material(m, Fp, Wp, Pp, nullptr, vol);
        evaluate_material(m, Fm, Wm, Pm, nullptr, vol);
        EXPECT_NEAR((Wp - Wm) / (2 * h), P(c % 3, c / 3), 1e-6 * P.norm());
        const Eigen::Matrix3d dP = (Pp - Pm) / (2 * h);
        for (int r = 0; r < 9; ++r) EXPECT_NEAR(dP(r % 3, r / 3), A(r, c), 1e-6 * A.norm());
      }
    }
  // Undeformed: no stress.
  double W;
  Eigen::Matrix3d P;
  ASSERT_TRUE(evaluate_material(neo(300, 15000), Eigen::Matrix3d::Identity(), W, P, nullptr));
  EXPECT_NEAR(P.norm(), 0, 1e-9);
  EXPECT_NEAR(W, 0, 1e-9);
  // Inverted F is refused, not NaN.
  EXPECT_FALSE(evaluate_material(neo(300, 15000), -Eigen::Matrix3d::Identity(), W, P, nullptr));
}

TEST(FemAssembler, TangentMatchesFiniteDifferences) {
  for (auto type : {ElementType::Tet4, ElementType::Tet4LockingFree, ElementType::Tet10}) {
    for (auto form : {VolumetricForm::Quadratic, VolumetricForm::Log, VolumetricForm::Ogden}) {
      const double err = tangent_error(type, neo(500, 20000, form), 0.4);
      EXPECT_LT(err, 1e-6) << to_string(type);
    }
    Material lin = neo(500, 20000);
    lin.model = MaterialModel::LinearElastic;
    EXPECT_LT(tangent_error(type, lin, 0.4), 1e-6) << to_string(type) << " linear";
  }
}

// The 14-point tet10 rule (Walkington, degree 5): the weights sum to the volume and every
// monomial x^i y^j z^k of degree ≤ 5 is integrated exactly on a general straight-sided tet
// (reference: the 4-point rule is exact to degree 2 only, so degree 3 must differ there).
TEST(FemElement, Tet10FourteenPointRuleIsExactToDegreeFive) {
  std::vector<Eigen::Vector3d> X = {{0.3, -0.2, 0.1}, {2.1, 0.4, -0.3}, {0.5, 1.7, 0.2}, {-0.1, 0.6, 1.9}};
  for (auto [a, b] : {std::pair{0, 1}, {1, 2}, {0, 2}, {0, 3}, {1, 3}, {2, 3}}) X.push_back(0.5 * (X[a] + X[b]));
  // Exact integrals from the 1-point-per-monomial barycentric formula on the affine map:
  // ∫ L0^a L1^b L2^c L3^d dV = 6 V a! b! c! d! / (a + b + c + d + 3)!; expand x in L.
  const double V = (X[1] - X[0]).cross(X[2] - X[0]).dot(X[3] - X[0]) / 6;
  auto fact = [](int n) { return std::tgamma(n + 1.0); };
  std::vector<QuadraturePoint> q14, q4;
  ASSERT_TRUE(tet_quadrature(X, q14, 0.0, 14));
  ASSERT_TRUE(tet_quadrature(X, q4, 0.0, 4));
  ASSERT_EQ(q14.size(), 14u);
  auto point = [&](const QuadraturePoint& q) {
    Eigen::Vector3d x = Eigen::Vector3d::Zero();
    for (int n = 0; n < 10; ++n) x += q.N[n] * X[n];
    return x;
  };
  // Exact value of ∫ x^i y^j z^k by the multinomial expansion of x = Σ L_a X_a.
  auto exact = [&](int i, int j, int k) {
    double total = 0;
    const int deg = i + j + k;
    // Enumerate the assignment of each of the deg factors to a corner: sum over exponent tuples.
    std::vector<int> f;
    for (int t = 0; t < i; ++t) f.push_back(0);
    for (int t = 0; t < j; ++t) f.push_back(1);
    for (int t = 0; t < k; ++t) f.push_back(2);
    const int combos = static_cast<int>(std::pow(4, deg));
    for (int c = 0; c < combos; ++c) {
      int e[4] = {0, 0, 0, 0}, cc = c;
      double coef = 1;
      for (int t = 0; t < deg; ++t) {
        const int corner = cc % 4;
        cc /= 4;
        ++e[corner];
        coef *= X[corner][f[t]];
      }
      total += coef * 6 * V * fact(e[0]) * fact(e[1]) * fact(e[2]) * fact(e[3]) / fact(deg + 3);
    }
    return total;
  };
  double w = 0;
  for (const auto& q : q14) w += q.weight_mm3;
  EXPECT_NEAR(w, V, 1e-14 * V);
  bool degree3_differs = false;
  for (int i = 0; i <= 5; ++i)
    for (int j = 0; i + j <= 5; ++j)
      for (int k = 0; i + j + k <= 5; ++k) {
        double s14 = 0, s4 = 0;
        for (const auto& q : q14) s14 += q.weight_mm3 * std::pow(point(q)[0], i) * std::pow(point(q)[1], j) * std::pow(point(q)[2], k);
        for (const auto& q : q4) s4 += q.weight_mm3 * std::pow(point(q)[0], i) * std::pow(point(q)[1], j) * std::pow(point(q)[2], k);
        const double ex = exact(i, j, k);
        EXPECT_NEAR(s14, ex, 1e-12 * (1 + std::abs(ex))) << i << j << k;
        if (i + j + k <= 2) {
          EXPECT_NEAR(s4, ex, 1e-12 * (1 + std::abs(ex))) << i << j << k;
        }
        if (i + j + k == 3 && std::abs(s4 - ex) > 1e-6 * (1 + std::abs(ex))) degree3_differs = true;
      }
  EXPECT_TRUE(degree3_differs);
  std::vector<QuadraturePoint> bad;
  EXPECT_THROW(tet_quadrature(X, bad, 0.0, 5), reg::Error);
}

TEST(FemAssembler, Tet10FourteenPointTangentMatchesFiniteDifferences) {
  for (auto form : {VolumetricForm::Quadratic, VolumetricForm::Ogden})
    EXPECT_LT(tangent_error(ElementType::Tet10, neo(500, 20000, form), 0.4, 0.0, 14), 1e-6);
}

// Homogeneous deformation prescribed on the boundary: interior nodes reproduce it exactly.
TEST(FemSolver, PatchTestIsExact) {
  Eigen::Matrix3d G;
  G << 0.05, 0.02, -0.01, 0.01, -0.03, 0.02, 0.015, 0.0, 0.04;
  for (int variant = 0; variant < 4; ++variant) {  // tet4, tet4-locking-free, tet10, tet10 with 14 points
    const ElementType type = variant == 0 ? ElementType::Tet4 : variant == 1 ? ElementType::Tet4LockingFree : ElementType::Tet10;
    for (auto model : {MaterialModel::NeoHookean, MaterialModel::LinearElastic}) {
      reg::TetMesh mesh = box_tet_mesh(3, 3, 3, {0, 0, 0}, {10, 10, 10});
      // Perturb interior nodes so that the mesh is irregular.
      std::mt19937 rng(3);
      std::uniform_real_distribution<double> U(-0.8, 0.8);
      for (auto& x : mesh.nodes)
        if ((x.array() > 0.1).all() && (x.array() < 9.9).all()) x += Eigen::Vector3d(U(rng), U(rng), U(rng));
      FeModel m = model_from_mesh(mesh, type, "patch");
      m.pressure_stabilisation = model == MaterialModel::NeoHookean ? 5.0 : 0.0;  // ANP: stabilised, plain
      if (variant == 3) m.tet10_quadrature_points = 14;
      Material mat = neo(1000, 50000);
      mat.model = model;
      mat.density_kg_m3 = 0;
      m.materials = {mat};
      for (int n : boundary_nodes(m))
        for (int k = 0; k < 3; ++k) set_constraint(m, 3 * n + k, (G * m.nodes[n])[k]);
      SolverParams p;
      p.residual_tolerance = 1e-12;
      p.absolute_residual = 1e-10;
      const SolveResult r = solve(m, p, reg::null_progress());
      ASSERT_TRUE(r.converged) << r.failure;
      double err = 0;
      for (std::size_t n = 0; n < m.node_count(); ++n)
        err = std::max(err, (r.u.segment<3>(3 * n) - G * m.nodes[n]).norm());
      EXPECT_LT(err, 1e-9) << to_string(type) << " variant " << variant;
    }
  }
}

// Nearly incompressible analytic case for the 14-point tet10: the bar under self-weight at
// ν = 0.4999 (K/G ≈ 1.7e4, linear elastic). Its exact solution is quadratic, so tet10 with the
// degree-5 rule (exact for the degree-2 stiffness integrand of straight tets) reproduces
// ΔL = ρgL²/(2E) to round-off however close ν is to 0.5 (no locking), as the 4-point rule does.
namespace {
// A 10 x 10 x L mm bar hanging under its own weight (linear elastic, Young's modulus E Pa, Poisson
// ratio nu, density rho): symmetry planes x = 0 and y = 0, the top z = L held in z at the exact
// small-strain displacement uz = ν ρ g (x² + y²) / (2E) (lateral contraction bends the top face).
// The exact solution is quadratic, so tet10 reproduces ΔL = ρ g L² / (2E) to round-off.
constexpr double kBarL = 100, kBarE = 1e5, kBarRho = 1000, kBarG = 9.81;
FeModel hanging_bar(ElementType type, int layers, double nu) {
  FeModel m = model_from_mesh(box_tet_mesh(2, 2, layers, {0, 0, 0}, {10, 10, kBarL}), type, "bar");
  Material mat;
  mat.model = MaterialModel::LinearElastic;
  mat.shear_modulus_pa = kBarE / (2 * (1 + nu));
  mat.bulk_modulus_pa = bulk_from_poisson(mat.shear_modulus_pa, nu);
  mat.density_kg_m3 = kBarRho;
  m.materials = {mat};
  m.gravity_m_s2 = {0, 0, -kBarG};
  for (int n : nodes_on_plane(m, {0, 0, 0}, {1, 0, 0}, 1e-9)) set_constraint(m, 3 * n, 0);
  for (int n : nodes_on_plane(m, {0, 0, 0}, {0, 1, 0}, 1e-9)) set_constraint(m, 3 * n + 1, 0);
  for (int n : nodes_on_plane(m, {0, 0, kBarL}, {0, 0, 1}, 1e-9)) {
    const Eigen::Vector3d& x = m.nodes[n];
    set_constraint(m, 3 * n + 2, nu * kBarRho * kBarG * 1e-3 * (x[0] * x[0] + x[1] * x[1]) / (2 * kBarE));
  }
  return m;
}
}  // namespace

TEST(FemSolver, Tet10FourteenPointNearlyIncompressibleBarIsExact) {
  const double L = kBarL, E = kBarE, nu = 0.4999, rho = kBarRho, g = kBarG;
  const double expected = rho * g * std::pow(L * 1e-3, 2) / (2 * E) * 1e3;  // mm
  for (int points : {14, 4}) {
    FeModel m = hanging_bar(ElementType::Tet10, 4, nu);
    m.tet10_quadrature_points = points;
    const SolveResult r = solve(m, {}, reg::null_progress());
    ASSERT_TRUE(r.converged) << r.failure;
    // ΔL at the bottom, and the lateral contraction ux = −ν ε x at the top corner (10, 10, L),
    // where the axial strain is largest: ε = ρgL/E (the weight of the whole bar).
    const auto bottom = nodes_on_plane(m, {0, 0, 0}, {0, 0, 1}, 1e-9);
    EXPECT_NEAR(-r.u[3 * bottom.front() + 2], expected, 1e-8 * expected) << points;
    const double eps = rho * g * 1e-3 * L / E;
    int corners = 0;
    for (int n : nodes_on_plane(m, {0, 0, L}, {0, 0, 1}, 1e-9)) {
      if (m.nodes[n][0] != 10 || m.nodes[n][1] != 10) continue;
      EXPECT_NEAR(r.u[3 * n], -nu * eps * 10, 1e-9) << points;
      ++corners;
    }
    EXPECT_EQ(corners, 1);
  }
}

// The hanging bar (hanging_bar above): tet10 exact to round-off, tet4 (16 layers) within 1 %.
TEST(FemSolver, BarUnderSelfWeight) {
  const double expected = kBarRho * kBarG * std::pow(kBarL * 1e-3, 2) / (2 * kBarE) * 1e3;  // mm
  for (auto type : {ElementType::Tet10, ElementType::Tet4}) {
    FeModel m = hanging_bar(type, type == ElementType::Tet10 ? 4 : 16, 0.3);
    const SolveResult r = solve(m, {}, reg::null_progress());
    ASSERT_TRUE(r.converged) << r.failure;
    const auto bottom = nodes_on_plane(m, {0, 0, 0}, {0, 0, 1}, 1e-9);
    const double dL = -r.u[3 * bottom.front() + 2];
    if (type == ElementType::Tet10)
      EXPECT_NEAR(dL, expected, 1e-9 * expected);
    else
      EXPECT_NEAR(dL, expected, 1e-2 * expected);
    EXPECT_EQ(r.steps.front().iterations, 1);  // linear: one Newton step
  }
}

namespace {
FeModel gravity_box(ElementType type, double mu, double K, int n = 3) {
  FeModel m = model_from_mesh(box_tet_mesh(n, n, n, {0, 0, 0}, {30, 30, 30}), type, "box");
  m.materials = {neo(mu, K)};
  m.gravity_m_s2 = {9.81, 0, 0};
  for (int i : nodes_on_plane(m, {0, 0, 0}, {0, 0, 1}, 1e-9))
    for (int k = 0; k < 3; ++k) set_constraint(m, 3 * i + k, 0);
  return m;
}
std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const reg::Error& e) {
    return e.what();
  }
  return "";
}
}  // namespace

TEST(FemExtremes, InvertedInputElementIsNamed) {
  reg::TetMesh mesh = box_tet_mesh(2, 2, 2, {0, 0, 0}, {1, 1, 1});
  std::swap(mesh.tets[5][1], mesh.tets[5][2]);
  const std::string e = error_of([&] { model_from_mesh(mesh, ElementType::Tet4, "in.msh"); });
  EXPECT_NE(e.find("in.msh"), std::string::npos) << e;
  EXPECT_NE(e.find("tetrahedron 5 is inverted"), std::string::npos) << e;
}

TEST(FemExtremes, DegenerateTetIsNamed) {
  reg::TetMesh mesh = box_tet_mesh(2, 2, 2, {0, 0, 0}, {1, 1, 1});
  mesh.tets[3][3] = mesh.tets[3][0];  // repeated node: zero volume
  const std::string e = error_of([&] { model_from_mesh(mesh, ElementType::Tet4, "in.msh"); });
  EXPECT_NE(e.find("tetrahedron 3 is degenerate"), std::string::npos) << e;
  // A flat (coplanar) tet among normal ones.
  reg::TetMesh flat = box_tet_mesh(1, 1, 1, {0, 0, 0}, {1, 1, 1});
  flat.nodes.push_back({0.5, 0.5, 0});
  flat.nodes.push_back({0.2, 0.1, 0});
  flat.tets.push_back({0, 1, static_cast<int>(flat.nodes.size()) - 2, static_cast<int>(flat.nodes.size()) - 1});
  flat.labels.push_back(1);
  EXPECT_NE(error_of([&] { model_from_mesh(flat, ElementType::Tet10, "f.msh"); }).find("tetrahedron 6 is degenerate"),
            std::string::npos);
}

TEST(FemExtremes, NoBoundaryConditionIsARigidBodyError) {
  FeModel m = gravity_box(ElementType::Tet4, 240, 12000, 2);
  m.constraints.clear();
  const std::string e = error_of([&] { solve(m, {}, reg::null_progress()); });
  EXPECT_NE(e.find("rigid-body"), std::string::npos) << e;
  // One fixed node still leaves the three rotations free.
  set_constraint(m, 0, 0);
  set_constraint(m, 1, 0);
  set_constraint(m, 2, 0);
  const std::string e2 = error_of([&] { solve(m, {}, reg::null_progress()); });
  EXPECT_NE(e2.find("3 rigid-body mode(s)"), std::string::npos) << e2;
}

TEST(FemExtremes, CutBackToTheUndeformedStateRecovers) {
  // ν = 0.4999 tet10 in one full load step fails and cuts back to λ = 0. Regression: the
  // diagonal shift the failed attempt needed used to carry over, and at u = 0 no shift is
  // tried, so every retry failed at once ("not positive definite ... after 13 cutbacks").
  FeModel m = gravity_box(ElementType::Tet10, 500, bulk_from_poisson(500, 0.4999));
  SolverParams p;
  p.initial_load_step = 1.0;
  const SolveResult r = solve(m, p, reg::null_progress());
  ASSERT_TRUE(r.converged) << r.failure;
  EXPECT_GT(r.report.details["cutbacks"].get<int>(), 0);
  EXPECT_TRUE(r.u.allFinite());
}

TEST(FemExtremes, NearlyIncompressibleConverges) {
  // ν = 0.4999 (K/μ ≈ 1.7e4) under gravity, all three elements: converges, no NaN.
  const double mu = 500, K = bulk_from_poisson(mu, 0.4999);
  double energy[2] = {0, 0};
  for (auto type : {ElementType::Tet4, ElementType::Tet4LockingFree, ElementType::Tet10}) {
    FeModel m = gravity_box(type, mu, K);
    const SolveResult r = solve(m, {}, reg::null_progress());
    ASSERT_TRUE(r.converged) << to_string(type) << ": " << r.failure;
    ASSERT_TRUE(r.u.allFinite());
    if (type != ElementType::Tet10) energy[type == ElementType::Tet4LockingFree] = r.steps.back().energy;
  }
  // Nodal averaging of a convex U(J) can only lower the volumetric energy (Jensen), so the
  // equilibrium potential of the locking-free element lies below the plain tet's.
  EXPECT_LT(energy[1], energy[0]);
}

TEST(FemExtremes, VerySoftTissueUnderFullGravity) {
  // μ = 50 Pa, a 30 mm cube hanging sideways under 1 g: large deformation. It either
  // converges through load stepping or stops with a message — never NaN.
  for (auto form : {VolumetricForm::Quadratic, VolumetricForm::Log}) {
    FeModel m = gravity_box(ElementType::Tet4LockingFree, 50, 2500);
    m.materials[0].volumetric = form;
    const SolveResult r = solve(m, {}, reg::null_progress());
    ASSERT_TRUE(r.u.allFinite());
    if (r.converged) {
      EXPECT_GT(r.u.cwiseAbs().maxCoeff(), 5.0);
      EXPECT_GT(r.steps.size(), 1u);
    } else {
      EXPECT_FALSE(r.failure.empty());
    }
  }
}

TEST(FemSolver, ResultsDoNotDependOnThreadCount) {
  FeModel m = gravity_box(ElementType::Tet4LockingFree, 240, 12000, 6);
  const int saved = omp_get_max_threads();
  omp_set_num_threads(1);
  const SolveResult a = solve(m, {}, reg::null_progress());
  omp_set_num_threads(2);
  const SolveResult b = solve(m, {}, reg::null_progress());
  omp_set_num_threads(saved);
  ASSERT_TRUE(a.converged && b.converged);
  EXPECT_EQ((a.u - b.u).cwiseAbs().maxCoeff(), 0.0);
  // The trust region and the stabilised element too.
  FeModel s = gravity_box(ElementType::Tet4LockingFree, 100, 5000, 3);
  s.pressure_stabilisation = 5;
  SolverParams p;
  p.trust_region = TrustRegionMode::Always;
  omp_set_num_threads(1);
  const SolveResult c = solve(s, p, reg::null_progress());
  omp_set_num_threads(2);
  const SolveResult d = solve(s, p, reg::null_progress());
  omp_set_num_threads(saved);
  ASSERT_TRUE(c.converged && d.converged);
  EXPECT_EQ((c.u - d.u).cwiseAbs().maxCoeff(), 0.0);
  // And tet10 with the 14-point rule.
  FeModel t = gravity_box(ElementType::Tet10, 240, 12000, 2);
  t.tet10_quadrature_points = 14;
  omp_set_num_threads(1);
  const SolveResult e = solve(t, {}, reg::null_progress());
  omp_set_num_threads(2);
  const SolveResult f = solve(t, {}, reg::null_progress());
  omp_set_num_threads(saved);
  ASSERT_TRUE(e.converged && f.converged);
  EXPECT_EQ((e.u - f.u).cwiseAbs().maxCoeff(), 0.0);
}

// The linear predictor (SolverParams::linear_predictor) spreads a prescribed boundary motion
// into the interior before the first Newton iteration. A block of 4 layers whose top face is
// pushed down by 30 % of its height in one load step: applied to the top nodes alone, the
// motion (3 mm) crushes the top layer (2.5 mm thick), so the step is cut back; the predictor
// spreads it over the height and the one step converges, to the same equilibrium.
TEST(FemSolver, LinearPredictorSpreadsThePrescribedMotion) {
  FeModel m = model_from_mesh(box_tet_mesh(2, 2, 4, {0, 0, 0}, {10, 10, 10}), ElementType::Tet10, "block");
  m.materials = {neo(200, 10000)};
  for (int i : nodes_on_plane(m, {0, 0, 0}, {0, 0, 1}, 1e-9))
    for (int k = 0; k < 3; ++k) set_constraint(m, 3 * i + k, 0);
  for (int i : nodes_on_plane(m, {0, 0, 10}, {0, 0, 1}, 1e-9)) set_constraint(m, 3 * i + 2, -3.0);
  // Symmetry planes x = 0 and y = 0.
  for (int i : nodes_on_plane(m, {0, 0, 0}, {1, 0, 0}, 1e-9)) set_constraint(m, 3 * i, 0);
  for (int i : nodes_on_plane(m, {0, 0, 0}, {0, 1, 0}, 1e-9)) set_constraint(m, 3 * i + 1, 0);
  SolverParams p;
  p.initial_load_step = 1.0;
  const SolveResult a = solve(m, p, reg::null_progress());
  p.linear_predictor = true;
  const SolveResult b = solve(m, p, reg::null_progress());
  ASSERT_TRUE(a.converged && b.converged) << a.failure << b.failure;
  EXPECT_LT((a.u - b.u).cwiseAbs().maxCoeff(), 1e-4);
  EXPECT_GT(a.steps.size(), 1u);  // cut back: the top layer inverted
  EXPECT_EQ(b.steps.size(), 1u);  // one step with the predictor
  EXPECT_LT(b.report.iterations, a.report.iterations);
  std::printf("compressed block: %zu load steps, %d iterations without the predictor; %zu, %d with\n", a.steps.size(),
              a.report.iterations, b.steps.size(), b.report.iterations);
}

TEST(FemSolver, NewtonAndBfgsAgree) {
  FeModel m = gravity_box(ElementType::Tet4, 240, 12000, 4);
  SolverParams p;
  p.residual_tolerance = 1e-10;
  p.method = NonlinearMethod::Newton;
  const SolveResult a = solve(m, p, reg::null_progress());
  p.method = NonlinearMethod::Bfgs;
  const SolveResult b = solve(m, p, reg::null_progress());
  ASSERT_TRUE(a.converged && b.converged);
  EXPECT_LT((a.u - b.u).cwiseAbs().maxCoeff(), 1e-6 * a.u.cwiseAbs().maxCoeff());
  // Newton converges quadratically: few iterations per step.
  for (const auto& s : a.steps)
    if (s.converged) {
      EXPECT_LE(s.iterations, 8);
    }
}

TEST(FemSolver, NewtonKrylovAgreesWithNewton) {
  // Inexact Newton (PCG on the exact tangent, kept factor) reaches the same equilibrium as
  // full Newton, with either preconditioner for the nodal-pressure tet.
  for (auto element : {ElementType::Tet4, ElementType::Tet4LockingFree}) {
    FeModel m = gravity_box(element, 240, 12000, 3);
    SolverParams p;
    p.residual_tolerance = 1e-10;
    p.method = NonlinearMethod::Newton;
    const SolveResult a = solve(m, p, reg::null_progress());
    p.method = NonlinearMethod::NewtonKrylov;
    const SolveResult b = solve(m, p, reg::null_progress());
    p.element_preconditioner = true;
    p.preconditioner_volumetric_scale = 0.2;
    const SolveResult c = solve(m, p, reg::null_progress());
    ASSERT_TRUE(a.converged && b.converged && c.converged);
    const double scale = a.u.cwiseAbs().maxCoeff();
    EXPECT_LT((a.u - b.u).cwiseAbs().maxCoeff(), 1e-6 * scale);
    EXPECT_LT((a.u - c.u).cwiseAbs().maxCoeff(), 1e-6 * scale);
    // The factor is kept: far fewer factorisations than Newton iterations.
    EXPECT_LT(b.report.details["factorisations"].get<int>(), b.report.iterations);
    EXPECT_GT(b.report.details["cg_iterations"].get<int>(), 0);
  }
}

TEST(FemSolver, LooseIntermediateStepsReachTheSameFinalState) {
  // Intermediate load steps stopped at a loose residual still end at the λ = 1 equilibrium
  // to the final tolerance (hyperelastic equilibrium is path independent), in fewer iterations.
  FeModel m = gravity_box(ElementType::Tet4, 240, 12000, 3);
  SolverParams p;
  p.residual_tolerance = 1e-10;
  p.initial_load_step = p.max_load_step = 0.25;
  const SolveResult a = solve(m, p, reg::null_progress());
  p.intermediate_residual_tolerance = 1e-2;
  const SolveResult b = solve(m, p, reg::null_progress());
  ASSERT_TRUE(a.converged && b.converged);
  ASSERT_EQ(a.steps.size(), 4u);
  ASSERT_EQ(b.steps.size(), 4u);
  EXPECT_LT((a.u - b.u).cwiseAbs().maxCoeff(), 1e-6 * a.u.cwiseAbs().maxCoeff());
  EXPECT_LT(b.report.iterations, a.report.iterations);
  // The last step met the final tolerance, the others only the loose one.
  EXPECT_LE(b.steps.back().residual, 1e-10 * b.steps.back().residual0 + p.absolute_residual);
  EXPECT_GT(b.steps.front().residual, 1e-10 * b.steps.front().residual0);
}

// Stabilised nodal pressure (FeModel::pressure_stabilisation β): the element share α = βμ/K of
// the volumetric energy. Jensen per pressure node (U convex): Σ_e V_e U(J_e) ≥ Σ_p V_p U(J̄_p),
// so the energy grows with β for an inhomogeneous field, and stays the material's U(J)·V for a
// homogeneous one (the patch test); a collapsed element inside an undisturbed patch costs
// α V_e U(J_e) more than without the stabilisation.
TEST(FemAssembler, PressureStabilisationAddsTheElementVolumetricEnergy) {
  reg::TetMesh mesh = box_tet_mesh(3, 3, 3, {0, 0, 0}, {9, 9, 9});
  auto energy = [&](double beta, const Eigen::VectorXd& u) {
    FeModel m = model_from_mesh(mesh, ElementType::Tet4LockingFree, "box");
    m.materials = {neo(100, 5000)};
    m.pressure_stabilisation = beta;
    Assembler a(m);
    const Evaluation ev = a.evaluate(u, 0.0, nullptr, nullptr);
    EXPECT_TRUE(ev.ok);
    return ev.energy;
  };
  Eigen::Matrix3d G;
  G << -0.1, 0.02, 0.0, 0.01, -0.05, 0.03, 0.0, 0.02, 0.04;
  Eigen::VectorXd uh(3 * mesh.nodes.size()), ur = Eigen::VectorXd::Zero(3 * mesh.nodes.size());
  for (std::size_t n = 0; n < mesh.nodes.size(); ++n) uh.segment<3>(3 * n) = G * mesh.nodes[n];
  // Homogeneous: the same energy whatever β (and the exact one: isochoric + volumetric).
  const double e0 = energy(0, uh), e5 = energy(5, uh);
  EXPECT_NEAR(e5, e0, 1e-10 * std::abs(e0));
  double W;
  Eigen::Matrix3d P;
  ASSERT_TRUE(evaluate_material(neo(100, 5000), Eigen::Matrix3d::Identity() + G, W, P, nullptr));
  EXPECT_NEAR(e0, W * 729.0, 1e-9 * W * 729.0);
  // Inhomogeneous: one interior node pushed 1 mm (its elements change volume).
  const int centre = [&] {
    for (std::size_t n = 0; n < mesh.nodes.size(); ++n)
      if ((mesh.nodes[n] - Eigen::Vector3d(3, 3, 3)).norm() < 1e-9) return static_cast<int>(n);
    return -1;
  }();
  ASSERT_GE(centre, 0);
  ur[3 * centre] = 1.0;
  const double r0 = energy(0, ur), r1 = energy(1, ur), r10 = energy(10, ur), r50 = energy(50, ur);
  EXPECT_LT(r0, r1);
  EXPECT_LT(r1, r10);
  EXPECT_LT(r10, r50);
  // β = K/μ (α = 1) is the plain tet4.
  FeModel t4 = model_from_mesh(mesh, ElementType::Tet4, "box");
  t4.materials = {neo(100, 5000)};
  const double plain = Assembler(t4).evaluate(ur, 0.0, nullptr, nullptr).energy;
  EXPECT_NEAR(r50, plain, 1e-10 * plain);
  // Energy and residual linear in α at fixed u: E(β) = E(0) + (β/50)(E_tet4 − E(0)).
  EXPECT_NEAR(r10, r0 + 0.2 * (plain - r0), 1e-10 * plain);
}

TEST(FemAssembler, StabilisedNodalPressureTangentMatchesFiniteDifferences) {
  for (auto form : {VolumetricForm::Quadratic, VolumetricForm::Log, VolumetricForm::Ogden})
    EXPECT_LT(tangent_error(ElementType::Tet4LockingFree, neo(500, 20000, form), 0.4, 20.0), 1e-6);
  Material lin = neo(500, 20000);
  lin.model = MaterialModel::LinearElastic;
  EXPECT_LT(tangent_error(ElementType::Tet4LockingFree, lin, 0.4, 20.0), 1e-6);
}

// The trust region (Steihaug–Toint PCG on the energy) reaches the line search's equilibrium.
TEST(FemSolver, TrustRegionAgreesWithLineSearch) {
  for (auto type : {ElementType::Tet4, ElementType::Tet4LockingFree}) {
    FeModel m = gravity_box(type, 100, 5000, 3);
    m.gravity_m_s2 = {9.81, -3, 0};
    SolverParams p;
    p.residual_tolerance = 1e-10;
    p.trust_region = TrustRegionMode::Never;
    const SolveResult a = solve(m, p, reg::null_progress());
    p.trust_region = TrustRegionMode::Always;
    const SolveResult b = solve(m, p, reg::null_progress());
    ASSERT_TRUE(a.converged && b.converged) << a.failure << b.failure;
    EXPECT_TRUE(b.report.details["trust_region"].get<bool>());
    EXPECT_FALSE(a.report.details["trust_region"].get<bool>());
    EXPECT_LT((a.u - b.u).cwiseAbs().maxCoeff(), 1e-6 * a.u.cwiseAbs().maxCoeff()) << to_string(type);
    EXPECT_LE(b.steps.back().energy, a.steps.back().energy + 1e-9 * std::abs(a.steps.back().energy));
  }
}

// Auto: a load step the line search cannot converge hands the retries to the trust region.
// Here the line search gets 3 iterations per step and may cut the step only to 0.3: alone
// ("never") it stops at λ = 0; with the hand-over the trust region (its own iteration cap)
// solves the retried steps. (The mechanics only; the phantom case of docs/fem.md is the
// robustness evidence.)
TEST(FemSolver, TrustRegionTakesOverAfterAFailedStep) {
  FeModel m = gravity_box(ElementType::Tet4LockingFree, 100, 5000, 3);
  SolverParams p;
  p.initial_load_step = 1.0;
  p.max_iterations = 3;
  p.min_load_step = 0.3;
  p.trust_region_max_iterations = 40;
  p.trust_region = TrustRegionMode::Never;
  const SolveResult n = solve(m, p, reg::null_progress());
  EXPECT_FALSE(n.converged);
  EXPECT_FALSE(n.report.details["trust_region"].get<bool>());
  EXPECT_NE(n.failure.find("no convergence"), std::string::npos) << n.failure;
  p.trust_region = TrustRegionMode::Auto;
  const SolveResult r = solve(m, p, reg::null_progress());
  ASSERT_TRUE(r.converged) << r.failure;
  EXPECT_TRUE(r.report.details["trust_region"].get<bool>());
  EXPECT_FALSE(r.steps.front().trust_region);
  EXPECT_FALSE(r.steps.front().converged);
  EXPECT_TRUE(r.steps.back().trust_region);
  // The same equilibrium as an unhampered line-search solve.
  const SolveResult ref = solve(m, {}, reg::null_progress());
  ASSERT_TRUE(ref.converged);
  EXPECT_LT((ref.u - r.u).cwiseAbs().maxCoeff(), 1e-3 * ref.u.cwiseAbs().maxCoeff());
}

