// reg-remesh: refine a triangle surface by longest-edge bisection until no edge is longer than --max-edge.
#include "common/tool.hpp"
#include "reg/core/error.hpp"
#include "reg/io/atomic_file.hpp"
#include "reg/io/mesh_io.hpp"
#include "reg/mesh/triangle_mesh.hpp"
#include "reg/surface/edge_refine.hpp"

int main(int argc, char** argv) {
  regtool::Tool tool(
      "reg-remesh",
      "Refine a triangle surface (mm) by longest-edge bisection (Rivara 1984): the longest edge above --max-edge\n"
      "is split at its midpoint together with its one or two faces, until every edge is <= --max-edge. The surface\n"
      "shape is unchanged (midpoints lie on the edges); orientation, boundary loops and the Euler characteristic\n"
      "are kept; the input vertices keep their indices (new ones are appended). Use it before reg-laplace /\n"
      "reg-nicp on meshes with long, sliver triangles (e.g. a steep wall spanned by one strip of faces).",
      "reg-remesh skin_open.ply --max-edge 6 -o skin_fine.ply --report remesh.json");
  std::string input, output;
  reg::EdgeRefineParams p;
  tool.app.add_option("input", input, "Surface (.ply .obj .stl .off)")->required();
  tool.app.add_option("-o,--output", output, "Refined surface")->required();
  tool.app.add_option("--max-edge", p.max_edge_mm, "Longest edge allowed in the output (mm)")->capture_default_str();
  tool.app.add_option("--max-vertices", p.max_vertices, "Cap on the output vertex count (error if reached)")->capture_default_str();
  return tool.run(argc, argv, [&] {
    reg::require_writable(output);
    const reg::TriangleMesh mesh = reg::read_triangle_mesh(input);
    reg::EdgeRefineResult r;
    try {
      r = reg::refine_long_edges(mesh, p);
    } catch (const reg::Error& e) {
      reg::fail_file(input, e.what());
    }
    if (!r.report.converged)
      reg::fail_file(input, "refinement reached --max-vertices " + std::to_string(p.max_vertices) + " with edges up to " +
                                std::to_string(r.longest_edge_after_mm) + " mm left");
    reg::write_triangle_mesh(output, r.mesh);
    const reg::MeshTopology t = reg::analyse_topology(r.mesh, -1.0);
    tool.note(std::to_string(r.splits) + " edges split: " + std::to_string(mesh.vertices.size()) + " -> " +
              std::to_string(r.mesh.vertices.size()) + " vertices, longest edge " + std::to_string(r.longest_edge_before_mm) +
              " -> " + std::to_string(r.longest_edge_after_mm) + " mm");
    nlohmann::json j = r.report.to_json();
    j["input"] = input;
    j["output"] = output;
    j["euler_characteristic"] = t.euler_characteristic;
    j["boundary_edges"] = t.boundary_edges;
    tool.report(j);
  });
}
