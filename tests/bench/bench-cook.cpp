// bench-cook: Cook's membrane mesh-convergence study (fem/verification/cook_membrane.hpp):
// uy at (48, 52) and at the top corner (48, 60) per refinement, plane strain or the free
// 1 mm slab the deal.II code gallery solves, with free dofs and CPU/wall seconds.
//   bench-cook --case compressible --out-of-plane free --element tet10 --n 4,8,16
// Reference values (anchors.md): compressible 14.33 mm (deal.II Q2 at 32/64 per edge),
// nearly incompressible 6.89 mm. The machine is shared: CPU seconds are the fair figure.
#include <omp.h>
#include <sys/resource.h>

#include <CLI/CLI.hpp>
#include <cstdio>
#include <string>
#include <vector>

#include "fem/verification/cook_membrane.hpp"

namespace {
double cpu_seconds() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return u.ru_utime.tv_sec + u.ru_stime.tv_sec + 1e-6 * (u.ru_utime.tv_usec + u.ru_stime.tv_usec);
}
}  // namespace

int main(int argc, char** argv) {
  CLI::App app("bench-cook: Cook's membrane convergence (see the source header)");
  std::vector<int> ns{4, 8, 16};
  std::string element = "tet10", kase = "compressible", oop = "free", method = "newton-krylov";
  int layers = 1, steps = 10;
  double thickness = 1.0;
  app.add_option("--n", ns, "Elements per edge (even), comma separated")->delimiter(',');
  app.add_option("--element", element, "tet4, tet4-locking-free, tet10");
  app.add_option("--case", kase, "compressible (μ 422.5 kPa, ν 0.3, 1 N), incompressible (G 80.1938 MPa, "
                                 "K 4.00942e5 MPa, 6.25 MPa) or linear (E 1, ν 1/3 plane stress, F 1)");
  app.add_option("--out-of-plane", oop, "plane-strain (uz = 0), free (traction-free z faces) or half (the half thickness, uz = 0 on the mid-plane)");
  app.add_option("--layers", layers, "Elements through the thickness");
  app.add_option("--thickness", thickness, "Slab thickness, mm (the traction keeps the total force per mm)");
  app.add_option("--steps", steps, "Load steps");
  app.add_option("--method", method, "newton-krylov, newton or bfgs");
  double beta = 0;
  int tet10_points = 4;
  app.add_option("--tet10-quadrature", tet10_points, "tet10: quadrature points, 4 or 14");
  app.add_option("--pressure-stabilisation", beta, "tet4-locking-free: β, the element share of the volumetric energy in units of μ");
  CLI11_PARSE(app, argc, argv);
  std::setvbuf(stdout, nullptr, _IOLBF, 0);
  try {
    fem::CookMembraneParams c;
    c.element = fem::parse_element_type(element);
    c.layers = layers;
    c.thickness_mm = thickness;
    c.load_steps = steps;
    c.pressure_stabilisation = beta;
    c.tet10_quadrature_points = tet10_points;
    if (oop == "free")
      c.out_of_plane = fem::CookOutOfPlane::FreeSlab;
    else if (oop == "half")
      c.out_of_plane = fem::CookOutOfPlane::HalfSlab;
    else if (oop != "plane-strain")
      throw std::runtime_error("--out-of-plane: use plane-strain, free or half");
    fem::Material& m = c.material;
    if (kase == "compressible") {
      m.shear_modulus_pa = 422.5e3;
      m.bulk_modulus_pa = fem::bulk_from_poisson(422.5e3, 0.3);
      m.volumetric = fem::VolumetricForm::Ogden;
      c.traction_pa = 1e6 / 16.0;
    } else if (kase == "incompressible") {
      m.shear_modulus_pa = 80.1938e6;
      m.bulk_modulus_pa = 4.00942e11;
      c.traction_pa = 6.25e6;
    } else if (kase == "linear") {
      const double E = 0.9375, nu = 0.25;  // plane-strain equivalent of E 1, ν 1/3 plane stress
      m.model = fem::MaterialModel::LinearElastic;
      m.shear_modulus_pa = E / (2 * (1 + nu));
      m.bulk_modulus_pa = E / (3 * (1 - 2 * nu));
      c.traction_pa = 1.0 / 16.0;
    } else {
      throw std::runtime_error("--case: use compressible, incompressible or linear");
    }
    fem::SolverParams p;
    p.method = fem::parse_nonlinear_method(method);
    std::printf("Cook %s, %s, %s (β %g, tet10 %d points), %d layer(s) through %.3g mm, %d load steps, %d threads\n",
                kase.c_str(), oop.c_str(), element.c_str(), beta, tet10_points, layers, thickness, steps,
                omp_get_max_threads());
    std::printf("%4s %8s %8s %10s %10s %12s %6s %6s %8s %8s\n", "n", "tets", "dofs", "uy(48,52)", "uy(48,60)",
                "uy(48,60,t)", "steps", "iters", "cpu s", "wall s");
    for (int n : ns) {
      c.elements_per_edge = n;
      const double c0 = cpu_seconds();
      const fem::CookMembraneResult r = fem::solve_cook_membrane(c, p);
      const double cpu = cpu_seconds() - c0;
      if (!r.solve.converged) {
        std::printf("%4d FAILED: %s\n", n, r.solve.failure.c_str());
        continue;
      }
      std::printf("%4d %8zu %8zu %10.4f %10.4f %12.4f %6zu %6d %8.2f %8.2f\n", n, r.elements, r.dofs, r.uy_mid_mm,
                  r.uy_corner_mm, r.uy_corner_top_mm, r.solve.steps.size(), r.solve.report.iterations, cpu,
                  r.solve.report.seconds);
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "bench-cook: %s\n", e.what());
    return 1;
  }
  return 0;
}
