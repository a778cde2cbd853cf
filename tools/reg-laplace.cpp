// reg-laplace: Laplacian surface deformation (Sorkine 2004) driven by matched landmarks.
#include <cstdio>
#include <fstream>
#include <set>

#include "common/tool.hpp"
#include "reg/core/error.hpp"
#include "reg/io/atomic_file.hpp"
#include "reg/io/landmark_io.hpp"
#include "reg/io/mesh_io.hpp"
#include "reg/surface/edge_refine.hpp"
#include "reg/surface/laplacian_deformation.hpp"
#include "reg/surface/mesh_ops.hpp"

int main(int argc, char** argv) {
  regtool::Tool tool(
      "reg-laplace",
      "Laplacian surface deformation (Sorkine et al. 2004) with cotangent weights (clamped for obtuse and "
      "near-degenerate triangles): the surface vertices nearest to the source landmarks move to the target "
      "landmarks (matched by name), fixed vertices stay, and the Laplacian coordinates (detail) of the rest "
      "are preserved up to one global rotation fitted to the constraints. The constrained Laplacian is "
      "factored once. Output: the deformed surface (same topology).",
      "reg-laplace prone_skin.ply --source-landmarks prone_fiducials.csv --target-landmarks supine_fiducials.csv "
      "--fixed-boundary -o prone_on_supine.ply --report laplace.json");
  std::string surface, src_path, dst_path, output, fixed_file, constrained_out;
  bool fixed_boundary = false, uniform = false, face_points = false;
  double fixed_y_below = std::numeric_limits<double>::quiet_NaN(), soft_weight = 0, max_snap = 5.0;
  int arap = 0;
  double face_weight = 1e3, max_edge = 0;
  double arap_tolerance = 1e-3;
  tool.app.add_option("surface", surface, "Surface to deform (.ply .obj .stl .off)")->required();
  tool.app.add_option("--source-landmarks", src_path, "Control points on the surface (CSV name,x,y,z mm)")->required();
  tool.app.add_option("--target-landmarks", dst_path, "Their targets (CSV, same names)")->required();
  tool.app.add_option("-o,--output", output, "Deformed surface")->required();
  tool.app.add_flag("--fixed-boundary", fixed_boundary, "Hold the vertices of open boundary loops fixed");
  tool.app.add_option("--fixed-vertices", fixed_file, "Text file of vertex indices (one per line) held fixed");
  tool.app.add_option("--fixed-y-below", fixed_y_below, "Hold vertices with y < this (mm; RAS y = anterior) fixed, e.g. the chest-wall side");
  tool.app.add_option("--soft-weight", soft_weight, "Soft instead of hard control constraints with this weight (0: hard)");
  tool.app.add_flag("--uniform", uniform, "Uniform (graph) instead of cotangent weights");
  tool.app.add_option("--arap", arap, "As-rigid-as-possible refinement: cap on the local-rotation iterations (stops earlier at --arap-tolerance)")->capture_default_str();
  tool.app.add_option("--arap-tolerance", arap_tolerance, "ARAP stops once an iteration moves the free vertices less (RMS, mm)")
      ->capture_default_str();
  tool.app.add_flag("--face-points", face_points,
                    "Constrain each source landmark where it lies on the surface (its closest point inside a face, "
                    "barycentric soft constraint) instead of at its nearest vertex");
  tool.app.add_option("--face-weight", face_weight, "Weight of the --face-points constraints (units of the cotangent weights)")
      ->capture_default_str();
  tool.app.add_option("--max-edge", max_edge,
                      "Solve on a copy refined by longest-edge bisection to edges <= this (mm; reg-remesh), then write "
                      "the input's vertices and faces (0: solve on the input mesh)")
      ->capture_default_str();
  tool.app.add_option("--output-constrained", constrained_out,
                      "Write the deformed positions of the constrained vertices (CSV): each landmark's vertex, or with "
                      "--face-points the vertices of its face (NAME_0..2), e.g. to pin them in reg-nicp");
  tool.app.add_option("--max-snap", max_snap, "Fail if a source landmark is farther than this from every vertex (mm)")->capture_default_str();
  return tool.run(argc, argv, [&] {
    reg::require_writable(output);
    const reg::TriangleMesh input_mesh = reg::read_triangle_mesh(surface);
    reg::TriangleMesh mesh = input_mesh;
    nlohmann::json refine_json;
    if (max_edge > 0) {
      reg::EdgeRefineParams rp;
      rp.max_edge_mm = max_edge;
      reg::EdgeRefineResult rr;
      try {
        rr = reg::refine_long_edges(input_mesh, rp);
      } catch (const reg::Error& e) {
        reg::fail_file(surface, e.what());
      }
      if (!rr.report.converged) reg::fail_file(surface, "--max-edge refinement hit its vertex cap");
      mesh = std::move(rr.mesh);
      refine_json = rr.report.to_json();
    } else if (max_edge < 0) {
      reg::fail("--max-edge must be >= 0");
    }
    const reg::MatchedPoints mp = reg::match_by_name(reg::read_landmarks(src_path), reg::read_landmarks(dst_path));
    if (mp.names.empty()) reg::fail_file(dst_path, "no landmark names in common with " + src_path);
    const reg::SurfaceLocator loc(mesh);
    std::vector<int> control;
    std::vector<Eigen::Vector3d> targets;
    std::set<int> used;
    double worst_snap = 0;
    std::vector<reg::FacePointConstraint> face_constraints;
    std::vector<Eigen::Vector3d> face_targets;
    if (face_points) {
      if (!(std::isfinite(face_weight) && face_weight > 0)) reg::fail("--face-weight must be > 0");
      if (soft_weight > 0) reg::fail("--face-points and --soft-weight are exclusive");
    }
    for (std::size_t i = 0; face_points && i < mp.names.size(); ++i) {
      const reg::SurfaceLocator::Hit h = loc.closest(mp.a[i]);
      if (h.distance > max_snap)
        reg::fail_file(src_path, "landmark '" + mp.names[i] + "' is " + std::to_string(h.distance) + " mm from the surface (--max-snap)");
      worst_snap = std::max(worst_snap, h.distance);
      const Eigen::Vector3i& t = mesh.faces[static_cast<std::size_t>(h.face)];
      reg::FacePointConstraint c;
      c.face = h.face;
      c.weight = face_weight;
      reg::closest_point_on_triangle(mp.a[i], mesh.vertices[static_cast<std::size_t>(t[0])], mesh.vertices[static_cast<std::size_t>(t[1])],
                                     mesh.vertices[static_cast<std::size_t>(t[2])], &c.barycentric);
      face_constraints.push_back(c);
      face_targets.push_back(mp.b[i]);
    }
    for (std::size_t i = 0; !face_points && i < mp.names.size(); ++i) {
      const int v = loc.nearest_vertex(mp.a[i]);
      const double snap = (mesh.vertices[static_cast<std::size_t>(v)] - mp.a[i]).norm();
      if (snap > max_snap)
        reg::fail_file(src_path, "landmark '" + mp.names[i] + "' is " + std::to_string(snap) + " mm from the surface (--max-snap)");
      worst_snap = std::max(worst_snap, snap);
      if (!used.insert(v).second) {
        tool.note("warning: landmark '" + mp.names[i] + "' snaps to an already used vertex; skipped");
        continue;
      }
      control.push_back(v);
      targets.push_back(mp.b[i]);
    }
    std::vector<int> fixed;
    std::set<int> fixed_set;
    auto add_fixed = [&](int v) {
      if (used.count(v) || !fixed_set.insert(v).second) return;
      fixed.push_back(v);
    };
    if (fixed_boundary) {
      const auto b = reg::boundary_vertices(mesh);
      for (std::size_t v = 0; v < b.size(); ++v)
        if (b[v]) add_fixed(static_cast<int>(v));
    }
    if (!std::isnan(fixed_y_below))
      for (std::size_t v = 0; v < mesh.vertices.size(); ++v)
        if (mesh.vertices[v][1] < fixed_y_below) add_fixed(static_cast<int>(v));
    if (!fixed_file.empty()) {
      std::ifstream in(fixed_file);
      if (!in) reg::fail_file(fixed_file, "cannot be read");
      long v;
      while (in >> v) {
        if (v < 0 || v >= static_cast<long>(mesh.vertices.size())) reg::fail_file(fixed_file, "vertex index " + std::to_string(v) + " out of range");
        add_fixed(static_cast<int>(v));
      }
      if (!in.eof()) reg::fail_file(fixed_file, "expected integer vertex indices");
    }
    if (!constrained_out.empty()) reg::require_writable(constrained_out);
    reg::LaplacianParams P;
    P.uniform_weights = uniform;
    P.arap_iterations = arap;
    P.arap_tolerance_mm = arap_tolerance;
    reg::LaplacianResult r;
    if (face_points) {
      const reg::LaplacianDeformation lap(mesh, {}, fixed, P, {}, {}, face_constraints);
      r = lap.deform({}, {}, {}, face_targets);
    } else if (soft_weight > 0) {
      const reg::LaplacianDeformation lap(mesh, {}, fixed, P, control, std::vector<double>(control.size(), soft_weight));
      r = lap.deform({}, {}, targets);
    } else {
      const reg::LaplacianDeformation lap(mesh, control, fixed, P);
      r = lap.deform(targets);
    }
    if (!constrained_out.empty()) {
      // Vertices of the output mesh only (with --max-edge, vertices added by the refinement are left out).
      reg::PointSet ps;
      std::set<int> written;
      auto add = [&](const std::string& name, int v) {
        if (v >= static_cast<int>(input_mesh.vertices.size()) || !written.insert(v).second) return;
        ps.add(name, r.mesh.vertices[static_cast<std::size_t>(v)]);
      };
      if (face_points) {
        for (std::size_t i = 0; i < face_constraints.size(); ++i)
          for (int k = 0; k < 3; ++k)
            add(mp.names[i] + "_" + std::to_string(k), mesh.faces[static_cast<std::size_t>(face_constraints[i].face)][k]);
      } else {
        std::size_t c = 0;
        for (std::size_t i = 0; i < mp.names.size() && c < control.size(); ++i)
          if (loc.nearest_vertex(mp.a[i]) == control[c]) add(mp.names[i], control[c++]);
      }
      if (ps.size() == 0) reg::fail_file(constrained_out, "no constrained vertex to write");
      reg::write_landmarks(constrained_out, ps);
    }
    // Refined solve: the input's vertices keep their indices, so the first #V rows are theirs.
    r.mesh.vertices.resize(input_mesh.vertices.size());
    r.mesh.faces = input_mesh.faces;
    reg::write_triangle_mesh(output, r.mesh);
    tool.note(std::to_string(control.size()) + " control vertices, " + std::to_string(face_constraints.size()) + " face points (max error " +
              std::to_string(r.face_point_error_mm) + " mm), " + std::to_string(fixed.size()) +
              " fixed vertices; change of Laplacian coordinates " + std::to_string(r.laplacian_change));
    tool.report({{"surface", surface}, {"output", output}, {"max_snap_mm", worst_snap}, {"face_point_error_mm", r.face_point_error_mm}, {"laplacian", r.report.to_json()}, {"refinement", refine_json}});
  });
}
