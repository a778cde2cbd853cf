// reg-nicp: optimal-step non-rigid ICP (Amberg 2007) between two surfaces.
#include <cstdio>
#include <iomanip>
#include <sstream>

#include "common/tool.hpp"
#include "reg/core/error.hpp"
#include "reg/io/atomic_file.hpp"
#include "reg/io/landmark_io.hpp"
#include "reg/io/mesh_io.hpp"
#include "reg/surface/mesh_ops.hpp"
#include "reg/surface/nonrigid_icp.hpp"

int main(int argc, char** argv) {
  regtool::Tool tool(
      "reg-nicp",
      "Optimal-step non-rigid ICP (Amberg, Romdhani & Vetter 2007): per-vertex affine maps of the source "
      "surface (above --max-full-vertices: affines on ~--nodes embedded deformation nodes blended at each "
      "vertex, Sumner 2007), a decreasing stiffness schedule, optional landmark term, correspondences rejected by "
      "distance, normal angle and target boundary (holes). Output: the source surface deformed onto the "
      "target (same topology) and, optionally, dense point correspondences as two landmark CSVs whose "
      "rows match by name (v<index>): the reference positions (default: the source vertices) and their "
      "matched positions on the target — the input of reg-lddmm.",
      "reg-nicp --source prone_on_supine.ply --target supine_skin.ply -o nicp.ply --reference-surface prone_skin.ply "
      "--output-source-points P.csv --output-target-points S.csv --every 10");
  std::string source, target, output, src_lm, dst_lm, ref_path, out_p, out_s;
  std::vector<double> stiffness;
  const reg::NicpParams defaults;
  double max_distance = defaults.max_distance_mm, max_angle = defaults.max_normal_angle_deg,
         landmark_weight = defaults.landmark_weight, tolerance = defaults.tolerance_mm;
  bool keep_boundary = false, project = false;
  int every = 1, inner = defaults.max_inner_iterations, nodes = defaults.target_nodes;
  long max_full = defaults.max_full_vertices;
  tool.app.add_option("--source", source, "Source surface (moves)")->required();
  tool.app.add_option("--target", target, "Target surface")->required();
  tool.app.add_option("-o,--output", output, "Deformed source surface")->required();
  tool.app.add_option("--source-landmarks", src_lm, "Landmarks on the source (CSV; snapped to the nearest vertex)");
  tool.app.add_option("--target-landmarks", dst_lm, "Their target positions (CSV, same names)");
  tool.app.add_option("--stiffness", stiffness, "Stiffness schedule (default 100 50 25 12 6 3 1.5 1)");
  tool.app.add_option("--inner-iterations", inner, "Iterations per stiffness (cap)")->capture_default_str();
  tool.app.add_option("--tolerance", tolerance, "RMS vertex motion to stop a stiffness level (mm)")->capture_default_str();
  tool.app.add_option("--landmark-weight", landmark_weight, "beta, landmark weight")->capture_default_str();
  tool.app.add_option("--max-distance", max_distance, "Reject correspondences farther than this (mm; 0: off)")->capture_default_str();
  tool.app.add_option("--max-angle", max_angle, "Reject correspondences whose normals differ more (degrees)")->capture_default_str();
  tool.app.add_option("--max-full-vertices", max_full,
                      "Per-vertex affines up to this many source vertices; above it, embedded deformation nodes (0: always per-vertex)")
      ->capture_default_str();
  tool.app.add_option("--nodes", nodes, "Embedded mode: about this many deformation nodes")->capture_default_str();
  tool.app.add_flag("--keep-boundary", keep_boundary, "Do not reject closest points on the target's boundary");
  tool.app.add_option("--reference-surface", ref_path, "Same-topology surface whose vertices are written as source points");
  tool.app.add_option("--output-source-points", out_p, "Source (reference) positions of the correspondences, CSV");
  tool.app.add_option("--output-target-points", out_s, "Matched target positions, CSV");
  tool.app.add_option("--every", every, "Write every k-th vertex's correspondence")->capture_default_str();
  tool.app.add_flag("--project", project, "Target points = closest points on the target (default: NICP vertices)");
  return tool.run(argc, argv, [&] {
    reg::require_writable(output);
    for (const auto& p : {out_p, out_s})
      if (!p.empty()) reg::require_writable(p);
    if (out_p.empty() != out_s.empty()) reg::fail("--output-source-points and --output-target-points go together");
    if (every < 1) reg::fail("--every must be >= 1");
    const reg::TriangleMesh src = reg::read_triangle_mesh(source), dst = reg::read_triangle_mesh(target);
    reg::TriangleMesh ref = src;
    if (!ref_path.empty()) {
      ref = reg::read_triangle_mesh(ref_path);
      if (ref.vertices.size() != src.vertices.size()) reg::fail_file(ref_path, "has a different vertex count from " + source);
    }
    std::vector<reg::NicpLandmark> lms;
    if (!src_lm.empty() || !dst_lm.empty()) {
      if (src_lm.empty() || dst_lm.empty()) reg::fail("--source-landmarks and --target-landmarks go together");
      const reg::MatchedPoints mp = reg::match_by_name(reg::read_landmarks(src_lm), reg::read_landmarks(dst_lm));
      const reg::SurfaceLocator loc(src);
      for (std::size_t i = 0; i < mp.names.size(); ++i) lms.push_back({loc.nearest_vertex(mp.a[i]), mp.b[i]});
    }
    reg::NicpParams P;
    if (!stiffness.empty()) P.stiffness = stiffness;
    P.max_inner_iterations = inner;
    P.tolerance_mm = tolerance;
    P.landmark_weight = landmark_weight;
    P.max_distance_mm = max_distance;
    P.max_normal_angle_deg = max_angle;
    P.reject_target_boundary = !keep_boundary;
    if (max_full < 0) reg::fail("--max-full-vertices must be >= 0");
    if (nodes < 5) reg::fail("--nodes must be >= 5");
    P.max_full_vertices = max_full;
    P.target_nodes = nodes;
    const reg::NicpResult r = reg::nonrigid_icp(src, dst, lms, P, tool.progress());
    reg::write_triangle_mesh(output, r.deformed);
    if (!out_p.empty()) {
      reg::PointSet ps, pt;
      for (std::size_t v = 0; v < src.vertices.size(); v += static_cast<std::size_t>(every)) {
        if (project && !r.valid[v]) continue;
        const std::string name = "v" + std::to_string(v);
        ps.add(name, ref.vertices[v]);
        pt.add(name, project ? r.correspondence[v] : r.deformed.vertices[v]);
      }
      reg::write_landmarks(out_p, ps);
      reg::write_landmarks(out_s, pt);
    }
    std::ostringstream summary;
    summary << std::setprecision(3) << "mean distance " << r.mean_distance_mm << " mm over " << 100 * r.valid_fraction
            << "% valid correspondences, " << r.report.iterations << " iterations"
            << (r.report.converged ? "" : " (not every level converged)");
    tool.note(summary.str());
    tool.report({{"source", source}, {"target", target}, {"output", output}, {"nicp", r.report.to_json()}});
  });
}
