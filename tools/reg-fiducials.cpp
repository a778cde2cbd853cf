// reg-fiducials: breast-axis fiducials on a skin surface (nipple → medial/lateral/cranial/
// caudal base edges, sampled at equal arc-length fractions). See docs/fiducials.md.
#include <cstdio>

#include "common/tool.hpp"
#include "reg/core/error.hpp"
#include "reg/io/atomic_file.hpp"
#include "reg/io/landmark_io.hpp"
#include "reg/io/mesh_io.hpp"
#include "reg/surface/breast_axes.hpp"

int main(int argc, char** argv) {
  regtool::Tool tool(
      "reg-fiducials",
      "Breast-axis fiducials: on the skin surface, curves from the nipple towards the medial, lateral, "
      "cranial and caudal edges of the breast base (plane sections through the nipple, the base point and "
      "the skin normal at the nipple; or mesh geodesics), sampled at equal arc-length fractions k/K. "
      "Run it on the prone and on the supine skin: the output names (nipple, medial_1..K, lateral_1..K, "
      "cranial_1..K, caudal_1..K) match fraction to fraction. The landmark file must name nipple, "
      "base_medial, base_lateral, base_cranial and base_caudal (CSV name,x,y,z mm RAS+).",
      "reg-fiducials prone_skin.ply --landmarks prone_landmarks.csv --samples 5 -o prone_fiducials.csv");
  std::string surface, landmarks, output, curves_out, curve = "plane";
  int samples = 5;
  tool.app.add_option("surface", surface, "Skin surface (.ply .obj .stl .off)")->required();
  tool.app.add_option("--landmarks", landmarks, "nipple and base_{medial,lateral,cranial,caudal} (CSV)")->required();
  tool.app.add_option("-o,--output", output, "Fiducials (CSV name,x,y,z)")->required();
  tool.app.add_option("--samples", samples, "Samples per axis K (fractions 1/K .. 1)")->capture_default_str();
  tool.app.add_option("--curve", curve, "plane (plane sections) or geodesic (mesh-edge shortest paths)")->capture_default_str();
  tool.app.add_option("--output-curves", curves_out, "The traced curves as CSV (name = axis_index)");
  return tool.run(argc, argv, [&] {
    reg::require_writable(output);
    if (!curves_out.empty()) reg::require_writable(curves_out);
    const reg::TriangleMesh skin = reg::read_triangle_mesh(surface);
    const reg::PointSet lm = reg::read_landmarks(landmarks);
    auto need = [&](const std::string& name) {
      const auto p = lm.find(name);
      if (!p) reg::fail_file(landmarks, "has no landmark named '" + name + "'");
      return *p;
    };
    const Eigen::Vector3d nipple = need("nipple");
    const std::array<Eigen::Vector3d, 4> base{need("base_medial"), need("base_lateral"), need("base_cranial"), need("base_caudal")};
    reg::BreastAxesParams P;
    P.samples_per_axis = samples;
    if (curve == "plane") P.curve = reg::AxisCurve::PlaneSection;
    else if (curve == "geodesic") P.curve = reg::AxisCurve::Geodesic;
    else reg::fail("--curve must be plane or geodesic");
    const reg::BreastAxes axes = reg::breast_axes(skin, nipple, base, P);
    reg::write_landmarks(output, axes.fiducials);
    if (!curves_out.empty()) {
      reg::PointSet c;
      for (int d = 0; d < 4; ++d)
        for (std::size_t i = 0; i < axes.curves[d].size(); ++i)
          c.add(std::string(reg::kBreastAxisNames[d]) + "_curve_" + std::to_string(i), axes.curves[d][i]);
      reg::write_landmarks(curves_out, c);
    }
    tool.note("axis lengths (mm) medial " + std::to_string(axes.lengths_mm[0]) + ", lateral " +
              std::to_string(axes.lengths_mm[1]) + ", cranial " + std::to_string(axes.lengths_mm[2]) + ", caudal " +
              std::to_string(axes.lengths_mm[3]));
    tool.report({{"surface", surface}, {"output", output}, {"fiducials", axes.fiducials.size()}, {"axes", axes.report.to_json()}});
  });
}
