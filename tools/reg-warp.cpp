// reg-warp: apply a transform (or a chain) to an image, a triangle or tet mesh, or landmarks.
#include <cmath>
#include <cstdio>

#include "common/tool.hpp"
#include "field_convention.hpp"
#include "reg/core/error.hpp"
#include "reg/io/atomic_file.hpp"
#include "reg/image/resample.hpp"
#include "reg/io/data_kind.hpp"
#include "reg/io/hdf5_io.hpp"
#include "reg/io/landmark_io.hpp"
#include "reg/io/mesh_io.hpp"
#include "reg/io/nifti_io.hpp"
#include "reg/io/transform_chain.hpp"
#include "reg/mesh/tet_mesh.hpp"

namespace {
bool integral_int16(const reg::ImageF& img) {
  for (float v : img.voxels)
    if (!(v == std::round(v)) || v < -32768 || v > 32767) return false;
  return true;
}
}  // namespace

int main(int argc, char** argv) {
  regtool::Tool tool(
      "reg-warp",
      "Apply a transform, a displacement field, or a chain of them to an image, a mesh or landmarks.\n"
      "Images are pulled back: W(x) = M(T(x)) for x on the --reference grid (default: the grid of the field "
      "applied first, else the input's grid). Points (meshes .ply/.obj/.stl/.off, tet meshes .msh/.vtu, "
      "landmarks .csv/.fcsv) are pushed forward: p -> T(p); so a fixed->moving field carries fixed-space points "
      "into moving space. To carry moving-space points into fixed space, add --invert (inverts each part: "
      "affines exactly, fields by fixed-point iteration) or pass the inverse field.\n"
      "Several --transform options compose as in reg-compose: '-t A -t B' is A o B, B applied first.\n" REGFEM_FIELD_CONVENTION,
      "reg-warp moving.nii.gz -t affine.txt -t u.nii.gz --reference fixed.nii.gz --interpolation cubic -o warped.nii.gz");
  std::string input, moving, output, reference, interpolation = "linear", outside = "value", type = "auto";
  std::vector<std::string> transforms;
  double padding = 0;
  bool invert = false, allow_outside = false;
  tool.app.add_option("input", input, "Image, mesh, tet mesh or landmark file to warp");
  tool.app.add_option("-m,--moving", moving, "Same as the positional input");
  tool.app.add_option("-t,--transform", transforms, "Affine (.txt .mat .tfm) or field (.nii .nii.gz .h5); repeatable")
      ->required()
      ->allow_extra_args(false);  // one file per -t, so "-t A input" leaves input positional
  tool.app.add_option("-o,--output", output, "Output file (same kind as the input; format by extension)")->required();
  tool.app.add_option("-r,--reference", reference, "Image or field giving the output grid (images only)");
  tool.app.add_option("--interpolation", interpolation, "linear | cubic | nearest (labels)")->capture_default_str();
  tool.app.add_option("--outside", outside, "Where T(x) leaves the image: value | nearest | nan")->capture_default_str();
  tool.app.add_option("--padding", padding, "Value for --outside value")->capture_default_str();
  tool.app.add_option("--type", type, "Output voxel type: auto | float32 | int16 | uint8 (auto: int16 for nearest "
                                       "on integer images, else float32)")->capture_default_str();
  tool.app.add_flag("--invert", invert, "Apply the inverse of the transform chain");
  tool.app.add_flag("--allow-outside", allow_outside,
                    "Points outside a field's grid are left unmoved by it instead of failing");
  return tool.run(argc, argv, [&] {
    if (!input.empty() && !moving.empty()) reg::fail("give the input once (positional or --moving), not both");
    if (input.empty()) input = moving;
    if (input.empty()) reg::fail("no input given (see --help)");
    reg::require_writable(output);
    const reg::Interpolation interp = reg::parse_interpolation(interpolation);
    const reg::OutsidePolicy policy{reg::parse_outside(outside), padding};
    if (type != "auto" && type != "float32" && type != "int16" && type != "uint8")
      reg::fail("unknown --type '" + type + "' (expected auto, float32, int16 or uint8)");
    const reg::DataKind kind = reg::data_kind(input);
    const reg::DataKind out_name = reg::data_kind_from_name(output);
    auto want = [&](reg::DataKind k, const char* what) {
      if (out_name != k) reg::fail_file(output, std::string("output must be ") + what + " like the input");
    };
    if (kind == reg::DataKind::Field)
      reg::fail_file(input, "is a displacement field: compose fields with reg-compose instead");
    if (kind == reg::DataKind::Affine) reg::fail_file(input, "is a transform: compose transforms with reg-compose");

    reg::TransformPtr t = reg::read_transform_chain(transforms);
    nlohmann::json j = {{"input", input}, {"output", output}, {"transforms", transforms}, {"inverted", invert}};
    if (invert) {
      tool.progress().update(0, "inverting");
      reg::Report inv;
      try {
        t = reg::inverse_transform(t, &inv);
      } catch (const reg::Error& e) {
        std::string chain;
        for (const auto& p : transforms) chain += (chain.empty() ? "" : " ") + p;
        reg::fail(chain + ": cannot invert: " + e.what());
      }
      j["inverse_residual_mm"] = inv.residual;
      j["inverse_converged"] = inv.converged;
      if (!inv.converged)
        tool.note("warning: field inverse did not reach its tolerance (max residual " + std::to_string(inv.residual) +
                  " mm)");
    }

    if (kind == reg::DataKind::Image) {
      want(reg::DataKind::Image, "an image (.nii .nii.gz .h5)");
      const bool h5 = reg::is_hdf5_path(input);
      const reg::ImageF m = h5 ? reg::read_image_h5(input) : reg::read_image(input);
      reg::Geometry grid = m.geometry;
      if (!reference.empty())
        grid = reg::read_geometry(reference);
      else if (auto g = reg::innermost_field_grid(*t))
        grid = *g;
      const reg::ResampleResult r = reg::Resampler({interp, policy}).run(m, *t, grid, tool.progress());
      if (reg::is_hdf5_path(output)) {
        reg::write_image_h5(output, r.image);
      } else {
        reg::VoxelType vt = reg::VoxelType::Float32;
        if (type == "int16" || (type == "auto" && interp == reg::Interpolation::Nearest && integral_int16(m)))
          vt = reg::VoxelType::Int16;
        else if (type == "uint8")
          vt = reg::VoxelType::UInt8;
        reg::write_image(output, r.image, vt);
      }
      j["resample"] = r.report.to_json();
      const double frac = r.report.details["outside_fraction"].get<double>();
      if (frac > 0.5) tool.note("note: " + std::to_string(100 * frac) + "% of output voxels map outside the input image");
    } else if (kind == reg::DataKind::TriangleMesh) {
      want(reg::DataKind::TriangleMesh, "a triangle mesh (.ply .obj .stl .off)");
      const reg::TriangleMesh mesh = reg::read_triangle_mesh(input);
      reg::validate_mesh(mesh, input);
      if (!allow_outside) reg::require_points_inside_fields(*t, mesh.vertices, input);
      const reg::TriangleMesh w = reg::warp_mesh(mesh, *t);
      reg::write_triangle_mesh(output, w);
      j["vertices"] = w.vertex_count();
      j["signed_volume_before_mm3"] = mesh.signed_volume();
      j["signed_volume_after_mm3"] = w.signed_volume();
    } else if (kind == reg::DataKind::TetMesh && input.ends_with(".vtu") && reg::vtu_holds_surface(input)) {
      if (!output.ends_with(".vtu")) reg::fail_file(output, "a warped .vtu surface is written as .vtu");
      reg::VtkData data;
      const reg::TriangleMesh mesh = reg::read_surface_vtu(input, &data);
      reg::validate_mesh(mesh, input);
      if (!allow_outside) reg::require_points_inside_fields(*t, mesh.vertices, input);
      const reg::TriangleMesh w = reg::warp_mesh(mesh, *t);
      reg::write_surface_vtu(output, w, data);
      j["vertices"] = w.vertex_count();
    } else if (kind == reg::DataKind::TetMesh) {
      if (!output.ends_with(".vtu")) reg::fail_file(output, "a warped tet mesh is written as .vtu");
      reg::VtkData data;
      const reg::TetMesh mesh = reg::read_tet_mesh(input, &data);
      reg::validate_tet_mesh(mesh, input);
      if (!allow_outside) reg::require_points_inside_fields(*t, mesh.nodes, input);
      const reg::TetMesh w = reg::warp_tet_mesh(mesh, *t);
      std::size_t inverted = 0;
      for (std::size_t e = 0; e < w.tet_count(); ++e) inverted += w.tet_volume(e) <= 0;
      if (inverted) tool.note("warning: " + std::to_string(inverted) + " tetrahedra are inverted after warping");
      reg::write_tet_mesh_vtu(output, w, data);
      j["nodes"] = w.node_count();
      j["inverted_tets"] = inverted;
    } else if (kind == reg::DataKind::Landmarks) {
      want(reg::DataKind::Landmarks, "landmarks (.csv .fcsv)");
      const reg::PointSet p = reg::read_landmarks(input);
      if (p.size() == 0) reg::fail_file(input, "has no landmarks");
      std::vector<Eigen::Vector3d> pos;
      std::vector<std::string> names;
      for (const auto& l : p.points) {
        pos.push_back(l.position);
        names.push_back(l.name);
      }
      if (!allow_outside) reg::require_points_inside_fields(*t, pos, input, &names);
      const reg::PointSet w = reg::warp_points(p, *t);
      reg::write_landmarks(output, w);
      j["landmarks"] = w.size();
    }
    tool.report(j);
  });
}
