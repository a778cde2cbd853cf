// fem-solve: static nonlinear finite-element solve of a scene (mesh, materials, gravity,
// boundaries) — the tissue motion T_m under gravity. See fem/scene/scene.hpp for the format.
#include <Eigen/Core>

#include "common/tool.hpp"
#include "fem/scene/scene.hpp"
#include "fem/solver/solver.hpp"
#include "reg/core/error.hpp"
#include "reg/io/atomic_file.hpp"
#include "reg/io/mesh_io.hpp"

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
  return tool.run(argc, argv, [&] {
    fem::Scene scene = fem::read_scene(scene_path);
    if (!element.empty()) scene.element = fem::parse_element_type(element);
    if (!method.empty()) scene.solver.method = fem::parse_nonlinear_method(method);
    scene.solver.trace = trace;
    for (const auto* p : {&scene.output_mesh, &scene.output_csv, &scene.output_report})
      if (!p->empty()) reg::require_writable(*p);
    const reg::TetMesh mesh = reg::read_tet_mesh(scene.mesh_file);
    const fem::FeModel model = fem::build_model(scene, mesh);
    const fem::SolveResult result = fem::solve(model, scene.solver, tool.progress());
    nlohmann::json report = result.report.to_json();
    report["scene"] = scene_path;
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
