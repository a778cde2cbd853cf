// bench-fem: a half-ellipsoid "breast" (radii 70, 70, 80 mm, base z = 0 fixed, μ 240 Pa,
// K = 50μ, ρ 1000 kg/m³, gravity 9.81 m/s² along +x) solved by regfem and, with --ccx, by
// CalculiX on the same mesh (C3D4, *HYPERELASTIC NEO HOOKE, NLGEOM, *DLOAD GRAV): max |u|,
// nodal differences and wall-clock times side by side. The mesh is a structured mapped
// half ball (fem/mesh/structured_mesh.hpp): n=32 gives 98,304 tets.
// The machine is shared and noisy: quote medians of --repeat runs.
#include <omp.h>
#include <sys/resource.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "fem/boundary/node_set.hpp"
#include "fem/mesh/structured_mesh.hpp"
#include "fem/mesh/tet_mesher.hpp"
#include "fem/solver/solver.hpp"
#include "reg/core/error.hpp"

namespace {

void write_deck(const std::string& path, const fem::FeModel& m, const std::vector<int>& base, double mu, double K,
                double rho, const Eigen::Vector3d& g) {
  std::ofstream o(path);
  o.precision(12);
  o << "*HEADING\nregfem bench-fem half-ellipsoid (units mm, tonne, s, N, MPa)\n*NODE, NSET=NALL\n";
  for (std::size_t i = 0; i < m.node_count(); ++i)
    o << i + 1 << ", " << m.nodes[i][0] << ", " << m.nodes[i][1] << ", " << m.nodes[i][2] << "\n";
  o << "*ELEMENT, TYPE=C3D4, ELSET=EALL\n";
  for (std::size_t e = 0; e < m.element_count(); ++e)
    o << e + 1 << ", " << m.node_of(e, 0) + 1 << ", " << m.node_of(e, 1) + 1 << ", " << m.node_of(e, 2) + 1 << ", "
      << m.node_of(e, 3) + 1 << "\n";
  o << "*NSET, NSET=BASE\n";
  for (std::size_t i = 0; i < base.size(); ++i)
    o << base[i] + 1 << ((i % 8 == 7 || i + 1 == base.size()) ? "\n" : ", ");
  o << "*BOUNDARY\nBASE, 1, 3\n";
  o << "*MATERIAL, NAME=TISSUE\n*HYPERELASTIC, NEO HOOKE\n" << mu / 2 * 1e-6 << ", " << 2.0 / (K * 1e-6) << "\n";
  o << "*DENSITY\n" << rho * 1e-12 << "\n";
  o << "*SOLID SECTION, ELSET=EALL, MATERIAL=TISSUE\n";
  o << "*STEP, NLGEOM, INC=1000\n*STATIC\n0.1, 1.0\n";
  o << "*DLOAD\nEALL, GRAV, " << g.norm() * 1e3 << ", " << g[0] / g.norm() << ", " << g[1] / g.norm() << ", "
    << g[2] / g.norm() << "\n";
  o << "*NODE PRINT, NSET=NALL\nU\n*END STEP\n";
}

// Last displacement block of a CalculiX .dat file.
std::vector<Eigen::Vector3d> read_dat(const std::string& path, std::size_t n) {
  std::ifstream in(path);
  if (!in) reg::fail_file(path, "cannot read the CalculiX output");
  std::vector<Eigen::Vector3d> u(n, Eigen::Vector3d::Zero());
  std::string line;
  bool block = false;
  while (std::getline(in, line)) {
    if (line.find("displacements") != std::string::npos) {
      block = true;
      continue;
    }
    std::istringstream s(line);
    long id;
    double x, y, z;
    if (block && (s >> id >> x >> y >> z) && id >= 1 && static_cast<std::size_t>(id) <= n) u[id - 1] = {x, y, z};
  }
  return u;
}

// CPU seconds (user + system) of this process or of its waited-for children: the machine is
// shared, so CPU time compares the two solvers more fairly than wall-clock time.
double cpu_seconds(int who) {
  rusage u{};
  getrusage(who, &u);
  return u.ru_utime.tv_sec + u.ru_stime.tv_sec + 1e-6 * (u.ru_utime.tv_usec + u.ru_stime.tv_usec);
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app("bench-fem: regfem vs CalculiX on a gravity-loaded half-ellipsoid (see the source header)");
  int n = 32, repeat = 1;
  bool run_ccx = false;
  std::string work = "bench-fem-work", method = "newton-krylov", element = "tet4", ccx = "ccx";
  const fem::SolverParams defaults;
  double tol = 1e-6, step = defaults.initial_load_step, ratio = 0.9, cgal_size = 0;
  int updates = 20;
  bool no_reform = false, p_elem = false;
  double p_scale = 1.0, inter_tol = defaults.intermediate_residual_tolerance;
  bool trace = false;
  int cg_refresh = 25;
  app.add_option("--n", n, "Hexes along x and y (n·n·n/2·6 tets; 32 → 98,304)");
  app.add_option("--repeat", repeat, "regfem runs (median time)");
  app.add_option("--method", method, "newton-krylov (default), bfgs or newton");
  app.add_option("--element", element, "tet4, tet4-locking-free, tet10");
  app.add_option("--tolerance", tol, "Relative residual tolerance");
  app.add_option("--cgal-size", cgal_size, "Mesh with CGAL (fem-mesh's mesh_half_ellipsoid) at this cell/facet size, mm (3.3: ~100k tets) instead of the structured map");
  app.add_option("--initial-step", step, "First load step (fraction)");
  app.add_option("--bfgs-updates", updates, "BFGS updates before a refactorisation");
  app.add_option("--reform-ratio", ratio, "BFGS: refactorise when the residual falls by less than this factor");
  app.add_flag("--reform-each-step", no_reform, "BFGS: a fresh factorisation at every load step");
  app.add_flag("--element-preconditioner", p_elem, "newton-krylov, tet4-locking-free: element-pattern preconditioner");
  app.add_option("--preconditioner-scale", p_scale, "Its volumetric scale");
  app.add_option("--intermediate-tolerance", inter_tol, "Relative residual tolerance of the load steps before the last");
  app.add_flag("--trace", trace, "One line per Newton iteration on stderr");
  app.add_option("--cg-refresh", cg_refresh, "newton-krylov: refactorise after this many CG iterations");
  app.add_flag("--ccx", run_ccx, "Also run CalculiX on the same mesh (minutes)");
  app.add_option("--ccx-binary", ccx, "CalculiX executable");
  app.add_option("--work", work, "Directory for the CalculiX deck and output");
  CLI11_PARSE(app, argc, argv);
  std::setvbuf(stdout, nullptr, _IOLBF, 0);
  try {
    const double mu = 240, K = 50 * mu, rho = 1000;
    const Eigen::Vector3d g(9.81, 0, 0);
    reg::TetMesh mesh;
    if (cgal_size > 0) {
      fem::TetMesherParams mp;
      mp.criteria.cell_size_mm = mp.criteria.facet_size_mm = cgal_size;
      mesh = fem::mesh_half_ellipsoid({}, mp).mesh;
    } else {
      mesh = fem::half_ellipsoid_mesh(n, 70, 70, 80);
    }
    fem::FeModel m = fem::model_from_mesh(mesh, fem::parse_element_type(element), "half-ellipsoid");
    fem::Material mat;
    mat.shear_modulus_pa = mu;
    mat.bulk_modulus_pa = K;
    mat.density_kg_m3 = rho;
    m.materials = {mat};
    m.gravity_m_s2 = g;
    // CGAL places surface vertices by bisection (1e-3 mm): a looser plane tolerance there.
    const auto base = fem::nodes_on_plane(m, {0, 0, 0}, {0, 0, 1}, cgal_size > 0 ? 1e-2 : 1e-6);
    for (int i : base)
      for (int k = 0; k < 3; ++k) fem::set_constraint(m, 3 * i + k, 0);
    fem::SolverParams p;
    p.method = fem::parse_nonlinear_method(method);
    p.residual_tolerance = tol;
    p.initial_load_step = step;
    p.max_bfgs_updates = updates;
    p.reform_each_step = no_reform;
    p.bfgs_reform_ratio = ratio;
    p.element_preconditioner = p_elem;
    p.preconditioner_volumetric_scale = p_scale;
    p.cg_refresh_iterations = cg_refresh;
    p.intermediate_residual_tolerance = inter_tol;
    p.trace = trace;
    reg::StderrProgress err_progress("bench-fem");
    std::printf("mesh: %zu nodes, %zu tets (%s), %zu fixed base nodes, %d threads\n", m.node_count(), m.element_count(),
                element.c_str(), base.size(), omp_get_max_threads());
    std::vector<double> times, cpu;
    fem::SolveResult r;
    for (int k = 0; k < repeat; ++k) {
      const double c0 = cpu_seconds(RUSAGE_SELF);
      r = fem::solve(m, p, trace ? static_cast<reg::Progress&>(err_progress) : reg::null_progress());
      times.push_back(r.report.seconds);
      cpu.push_back(cpu_seconds(RUSAGE_SELF) - c0);
      if (!r.converged) {
        std::printf("regfem: FAILED: %s\n", r.failure.c_str());
        return 1;
      }
    }
    double umax = 0;
    for (std::size_t i = 0; i < mesh.nodes.size(); ++i) umax = std::max(umax, r.u.segment<3>(3 * i).norm());
    const auto& d = r.report.details;
    std::printf(
        "regfem %s/%s: max|u| %.4f mm, median time %.2f s wall, %.2f s cpu (%d runs), %zu load steps, %d iterations, "
        "%d "
        "factorisations (%.2f s factor, %.2f s analyse), matrix nnz %zu, factor nnz %.0f\n",
        element.c_str(), method.c_str(), umax, median(times), median(cpu), repeat, r.steps.size(), r.report.iterations,
        d["factorisations"].get<int>(), d["factor_seconds"].get<double>(), d["analyse_seconds"].get<double>(),
        d["matrix_nonzeros"].get<std::size_t>(), d["factor_nonzeros"].get<double>());
    std::printf("  profile (wall s): factor %.2f, solve %.2f (%d CG), tangent %.2f (%d), residual %.2f (%d)\n",
                d["factor_seconds"].get<double>(), d["solve_seconds"].get<double>(), d["cg_iterations"].get<int>(),
                d["tangent_seconds"].get<double>(), d["tangent_evaluations"].get<int>(),
                d["residual_seconds"].get<double>(), d["residual_evaluations"].get<int>());
    for (const auto& s : r.steps)
      std::printf("  step λ=%.4f dλ=%.4f it=%d fact=%d cg=%d res0=%.3g res=%.3g du=%.3g mm %.2f s %s\n", s.lambda,
                  s.dlambda, s.iterations, s.factorisations, s.cg_iterations, s.residual0, s.residual, s.increment_mm,
                  s.seconds, s.note.c_str());
    if (run_ccx) {
      if (element != "tet4") reg::fail("--ccx compares the same element: use --element tet4");
      std::filesystem::create_directories(work);
      const std::string deck = work + "/breast";
      write_deck(deck + ".inp", m, base, mu, K, rho, g);
      const auto t0 = std::chrono::steady_clock::now();
      const double c0 = cpu_seconds(RUSAGE_CHILDREN);
      const std::string cmd = "cd '" + work + "' && OMP_NUM_THREADS=" + std::to_string(omp_get_max_threads()) + " " +
                              ccx + " -i breast > ccx.log 2>&1";
      const int rc = std::system(cmd.c_str());
      const double tc = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      const double cc = cpu_seconds(RUSAGE_CHILDREN) - c0;
      if (rc != 0) reg::fail("CalculiX failed (see " + work + "/ccx.log)");
      const auto uc = read_dat(deck + ".dat", mesh.nodes.size());
      double cmax = 0, dmax = 0, dsum = 0;
      for (std::size_t i = 0; i < uc.size(); ++i) {
        cmax = std::max(cmax, uc[i].norm());
        const double diff = (uc[i] - r.u.segment<3>(3 * i)).norm();
        dmax = std::max(dmax, diff);
        dsum += diff * diff;
      }
      std::printf("calculix C3D4: max|u| %.4f mm, time %.2f s wall, %.2f s cpu\n", cmax, tc, cc);
      std::printf(
          "side by side: max|u| regfem %.4f vs ccx %.4f mm (%.3f%%), nodal |du| max %.4f rms %.4f mm; "
          "wall regfem %.2f s vs ccx %.2f s (%.1fx); cpu regfem %.2f s vs ccx %.2f s (%.1fx faster)\n",
          umax, cmax, 100 * (umax - cmax) / cmax, dmax, std::sqrt(dsum / uc.size()), median(times), tc,
          tc / median(times), median(cpu), cc, cc / median(cpu));
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "bench-fem: %s\n", e.what());
    return 1;
  }
  return 0;
}
