// libfem verification problems with published reference values (anchors.md, FE section).
// The Cook's membrane set-up lives in fem/verification/cook_membrane.hpp; bench-cook prints the
// full convergence tables (docs/fem.md).
#include <gtest/gtest.h>

#include <cstdio>

#include "fem/verification/cook_membrane.hpp"

using namespace fem;

namespace {
Material make(double mu, double K, MaterialModel model, VolumetricForm form) {
  Material m;
  m.model = model;
  m.shear_modulus_pa = mu;
  m.bulk_modulus_pa = K;
  m.volumetric = form;
  m.density_kg_m3 = 0;
  return m;
}

CookMembraneResult cook(int n, ElementType type, const Material& mat, double traction_pa, CookOutOfPlane oop) {
  CookMembraneParams c;
  c.elements_per_edge = n;
  c.element = type;
  c.material = mat;
  c.traction_pa = traction_pa;
  c.out_of_plane = oop;
  CookMembraneResult r = solve_cook_membrane(c, SolverParams{});
  EXPECT_TRUE(r.solve.converged) << r.solve.failure;
  return r;
}
}  // namespace

// Linear elasticity (E = 1, ν = 1/3 plane stress ≡ plane strain E = 0.9375, ν = 0.25), F = 1:
// the classic reference tip deflection 23.96 at (48, 52) (checks element, traction, constraints).
TEST(FemVerification, CookMembraneLinearElastic) {
  const double E = 0.9375, nu = 0.25;
  const Material m =
      make(E / (2 * (1 + nu)), E / (3 * (1 - 2 * nu)), MaterialModel::LinearElastic, VolumetricForm::Quadratic);
  const double uy = cook(16, ElementType::Tet10, m, 1.0 / 16.0, CookOutOfPlane::PlaneStrain).uy_mid_mm;
  std::printf("Cook linear tet10 n=16: uy(48,52) = %.4f mm (reference 23.96)\n", uy);
  EXPECT_NEAR(uy, 23.96, 0.005 * 23.96);
}

// Compressible neo-Hookean, the deal.II code-gallery problem as its program solves it (μ 422.5
// kPa, ν 0.3, κ/4(J²−1−2 ln J), a 1 mm slab with traction-free z faces, 1 N on the 16 mm² right
// face in 10 steps, uy at the top corner (48, 60)): reference 14.33 mm (Q2, 32 and 64 per
// edge). Modelled as the slab's symmetric half (fem/verification/cook_membrane.hpp).
// tet10 4/8/16/32 per edge: 14.023, 14.256, 14.311, 14.325. The plane-strain problem is
// stiffer (tet10 16/side: 13.73 at the corner, 14.72 at (48, 52)): docs/fem.md.
TEST(FemVerification, CookMembraneCompressible) {
  const double mu = 422.5e3, nu = 0.3;
  const Material m = make(mu, bulk_from_poisson(mu, nu), MaterialModel::NeoHookean, VolumetricForm::Ogden);
  const CookMembraneResult r = cook(16, ElementType::Tet10, m, 1e6 / 16.0, CookOutOfPlane::HalfSlab);
  std::printf("Cook compressible slab tet10 n=16: uy(48,60) = %.4f mm, face z=0.5 %.4f (reference 14.33)\n",
              r.uy_corner_mm, r.uy_corner_top_mm);
  EXPECT_NEAR(r.uy_corner_top_mm, 14.33, 0.01 * 14.33);
  EXPECT_NEAR(r.uy_corner_mm, r.uy_corner_top_mm, 1e-3);  // a thin slab: uy nearly uniform through it
}

// Nearly incompressible (OpenGeoSys large-deformation benchmark: plane strain, G 80.1938 MPa,
// K 4.00942e5 MPa, 6.25 MPa shear, K/2(J−1)², uy at the top corner (48, 60)): 6.89 mm with its
// F-bar quadrilaterals at 30 per side (6.75/6.82/6.86/6.87 at 10/15/20/25), 4.70 with the
// locking ones. Measured (bench-cook): tet10 16/24/32 per side 6.726/6.815/6.852; the
// averaged-nodal-pressure tet 30/40/48: 6.57/6.70/6.75; the plain tet 30: 2.36.
TEST(FemVerification, CookMembraneNearlyIncompressibleLockingDetector) {
  const Material m = make(80.1938e6, 4.00942e11, MaterialModel::NeoHookean, VolumetricForm::Quadratic);
  const auto oop = CookOutOfPlane::PlaneStrain;
  const double q = cook(24, ElementType::Tet10, m, 6.25e6, oop).uy_corner_mm;
  const double anp = cook(30, ElementType::Tet4LockingFree, m, 6.25e6, oop).uy_corner_mm;
  const double tet4 = cook(30, ElementType::Tet4, m, 6.25e6, oop).uy_corner_mm;
  std::printf("Cook incompressible: tet10 n=24 %.4f, n=30 tet4-locking-free %.4f, tet4 %.4f mm "
              "(reference 6.89 / locking 4.70)\n", q, anp, tet4);
  EXPECT_NEAR(q, 6.89, 0.02 * 6.89);
  EXPECT_NEAR(anp, 6.89, 0.05 * 6.89);
  EXPECT_LT(tet4, 4.70);  // the plain tet locks
  EXPECT_GT(anp, 2.0 * tet4);
}
