// fem-solve: static nonlinear finite-element solve of a scene (mesh, materials, gravity,
// boundaries) — the tissue motion T_m under gravity. See fem/scene/scene.hpp for the format.
#include <Eigen/Core>
#include <Eigen/LU>
#include <algorithm>
#include <cstdio>
#include <map>
#include <numeric>

#include "fem/mesh/mesh_quality.hpp"

#include "common/tool.hpp"
#include "fem/scene/scene.hpp"
#include "fem/solver/solver.hpp"
#include "reg/core/error.hpp"
#include "reg/io/atomic_file.hpp"
#include "reg/io/mesh_io.hpp"

namespace {

// --weakest: the elements with the smallest corner-tet det F at u, one line each on stderr:
// element, region, J, the mean nodal J-bar of its corners (volume-weighted average of the
// element J over each corner's same-material patch, as tet4-locking-free integrates the
// volumetric energy), reference min dihedral angle, volume, boundary faces, constrained dofs.
// det F of each element's corner tet at u (J) and its reference volume in mm³ (V).
void corner_jacobians(const fem::FeModel& model, const Eigen::VectorXd& u, std::vector<double>& J,
                      std::vector<double>& V) {
  const std::size_t ne = model.element_count();
  J.assign(ne, 0.0);
  V.assign(ne, 0.0);
  for (std::size_t e = 0; e < ne; ++e) {
    Eigen::Matrix3d D, d;
    for (int k = 0; k < 3; ++k) {
      const int a = model.node_of(e, 0), b = model.node_of(e, k + 1);
      D.col(k) = model.nodes[b] - model.nodes[a];
      d.col(k) = D.col(k) + u.segment<3>(3 * b) - u.segment<3>(3 * a);
    }
    V[e] = D.determinant() / 6.0;
    J[e] = d.determinant() / D.determinant();
  }
}

void print_weakest(const fem::FeModel& model, const Eigen::VectorXd& u, int count) {
  const std::size_t ne = model.element_count();
  std::vector<double> J, V;
  corner_jacobians(model, u, J, V);
  std::map<std::pair<int, int>, std::pair<double, double>> patch;  // (node, material) -> (ΣVJ, ΣV)
  std::map<std::array<int, 3>, int> faces;
  for (std::size_t e = 0; e < ne; ++e)
    for (int a = 0; a < 4; ++a) {
      auto& pv = patch[{model.node_of(e, a), model.element_material[e]}];
      pv.first += V[e] / 4 * J[e];
      pv.second += V[e] / 4;
      std::array<int, 3> f;
      for (int k = 0, j = 0; k < 4; ++k)
        if (k != a) f[j++] = model.node_of(e, k);
      std::sort(f.begin(), f.end());
      ++faces[f];
    }
  std::vector<char> fixed(model.node_count(), 0);
  for (const auto& c : model.constraints) fixed[c.dof / 3] += 1;
  std::vector<std::size_t> order(ne);
  std::iota(order.begin(), order.end(), 0);
  const std::size_t n = std::min<std::size_t>(count, ne);
  std::partial_sort(order.begin(), order.begin() + n, order.end(), [&](auto a, auto b) { return J[a] < J[b]; });
  std::fprintf(stderr, "element region J J-bar(corners) min-dihedral-deg volume-mm3 boundary-faces constrained-dofs\n");
  for (std::size_t i = 0; i < n; ++i) {
    const std::size_t e = order[i];
    double jbar = 0;
    int bf = 0, cd = 0;
    for (int a = 0; a < 4; ++a) {
      const auto& pv = patch[{model.node_of(e, a), model.element_material[e]}];
      jbar += pv.first / pv.second / 4;
      cd += fixed[model.node_of(e, a)];
      std::array<int, 3> f;
      for (int k = 0, j = 0; k < 4; ++k)
        if (k != a) f[j++] = model.node_of(e, k);
      std::sort(f.begin(), f.end());
      bf += faces[f] == 1;
    }
    const auto ang = fem::dihedral_angles_deg(model.nodes[model.node_of(e, 0)], model.nodes[model.node_of(e, 1)],
                                              model.nodes[model.node_of(e, 2)], model.nodes[model.node_of(e, 3)]);
    std::fprintf(stderr, "%zu %d %.4f %.4f %.2f %.4g %d %d\n", e, model.element_label[e], J[e], jbar,
                 *std::min_element(ang.begin(), ang.end()), V[e], bf, cd);
  }
}

}  // namespace

int main(int argc, char** argv) {
  regtool::Tool tool("fem-solve",
                     "Solves a finite-element scene (JSON; units in key names, paths relative to it):\n"
                     "neo-Hookean or linear-elastic tetrahedra under gravity, tractions and prescribed\n"
                     "displacements, by load-stepped Newton/BFGS with CHOLMOD. Writes the nodal\n"
                     "displacements u(X) in mm (X: reference node positions of the mesh file, in its order).",
                     "fem-solve breast.json --report fig.json");
  std::string scene_path, element, method;
  tool.app.add_option("scene", scene_path, "Scene file (.json)")->required();
  tool.app.add_option("--element", element, "Override solver.element: tet4, tet4-locking-free, tet10");
  tool.app.add_option("--method", method, "Override solver.method: newton-krylov, bfgs, newton");
  bool trace = false;
  tool.app.add_flag("--trace", trace, "One progress line per nonlinear iteration (residual, step, CG, time)");
  std::string trust_region;
  tool.app.add_option("--trust-region", trust_region, "Override solver.trust_region: auto, always, never");
  double stabilisation = -1;
  tool.app.add_option("--pressure-stabilisation", stabilisation,
                      "Override solver.pressure_stabilisation (tet4-locking-free; element share of the volumetric "
                      "energy in units of mu; 0 = pure averaged nodal pressure)");
  int weakest = 0;
  tool.app.add_option("--weakest", weakest,
                      "Diagnostics: print the N elements with the smallest det F (corner tet) at the last converged "
                      "state, with their region, reference quality, boundary faces and patch J-bar");
  return tool.run(argc, argv, [&] {
    fem::Scene scene = fem::read_scene(scene_path);
    if (!element.empty()) scene.element = fem::parse_element_type(element);
    if (!method.empty()) scene.solver.method = fem::parse_nonlinear_method(method);
    scene.solver.trace = trace;
    if (!trust_region.empty()) scene.solver.trust_region = fem::parse_trust_region_mode(trust_region);
    if (stabilisation >= 0) scene.pressure_stabilisation = stabilisation;
    for (const auto* p : {&scene.output_mesh, &scene.output_csv, &scene.output_report})
      if (!p->empty()) reg::require_writable(*p);
    const reg::TetMesh mesh = reg::read_tet_mesh(scene.mesh_file);
    const fem::FeModel model = fem::build_model(scene, mesh);
    const fem::SolveResult result = fem::solve(model, scene.solver, tool.progress());
    if (weakest > 0) print_weakest(model, result.u, weakest);
    nlohmann::json report = result.report.to_json();
    report["scene"] = scene_path;
    {
      // The smallest element volume ratio: tissue under gravity is nearly incompressible, so a
      // value near 0 flags a collapsed element (docs/fem.md), which callers may refuse as truth.
      std::vector<double> J, V;
      corner_jacobians(model, result.u, J, V);
      if (!J.empty()) report["details"]["min_element_j"] = *std::min_element(J.begin(), J.end());
    }
    if (!result.converged) {
      tool.report(report);
      reg::fail_file(scene_path, result.failure);
    }
    fem::write_outputs(scene, mesh, model, result, report);
    tool.report(report);
    tool.note("solved " + std::to_string(model.element_count()) + " elements in " +
              std::to_string(result.steps.size()) + " load steps, " + std::to_string(result.report.iterations) +
              " iterations, max |u| " + std::to_string(result.report.details["max_displacement_mm"].get<double>()) +
              " mm, " + std::to_string(result.report.seconds) + " s");
  });
}
