// reg-convert: convert between the file formats regfem reads and writes, chosen by extension.
#include <cstdio>

#include "common/tool.hpp"
#include "field_convention.hpp"
#include "reg/core/error.hpp"
#include "reg/io/atomic_file.hpp"
#include "reg/io/data_kind.hpp"
#include "reg/io/hdf5_io.hpp"
#include "reg/io/landmark_io.hpp"
#include "reg/io/mesh_io.hpp"
#include "reg/io/nifti_io.hpp"
#include "reg/io/transform_io.hpp"

int main(int argc, char** argv) {
  regtool::Tool tool(
      "reg-convert",
      "Convert a file to another format, chosen by the output extension:\n"
      "  images and fields: .nii .nii.gz <-> .nii .nii.gz .h5 (HDF5 dataset 'image' or 'u')\n"
      "  triangle meshes:   .ply .obj .stl .off -> any of them (--ascii for ASCII PLY)\n"
      "  tet meshes:        .msh .vtu -> .vtu (point/cell data kept) or .msh (Gmsh 2.2 ASCII)\n"
      "  surfaces in .vtu:  triangle mesh <-> .vtu (VTK triangles)\n"
      "  landmarks:         .csv <-> .fcsv (RAS; LPS .fcsv input is converted)\n"
      "  affines:           .txt .mat <-> .tfm (ITK LPS <-> RAS handled)\n" REGFEM_FIELD_CONVENTION,
      "reg-convert u.nii.gz -o u.h5");
  std::string input, output, type = "auto";
  bool ascii = false;
  tool.app.add_option("input", input, "Input file")->required();
  tool.app.add_option("-o,--output", output, "Output file (format by extension)")->required();
  tool.app.add_option("--type", type, "Image voxel type for NIfTI output: auto | float32 | int16 | uint8 "
                                       "(auto keeps uint8/int16 inputs, else float32)")->capture_default_str();
  tool.app.add_flag("--ascii", ascii, "Write ASCII PLY instead of binary");
  return tool.run(argc, argv, [&] {
    reg::require_writable(output);
    if (type != "auto" && type != "float32" && type != "int16" && type != "uint8")
      reg::fail("unknown --type '" + type + "' (expected auto, float32, int16 or uint8)");
    const reg::DataKind in = reg::data_kind(input);
    const reg::DataKind out = reg::data_kind_from_name(output);
    auto mismatch = [&] {
      reg::fail_file(output, "cannot convert a " + reg::to_string(in) + " to a " + reg::to_string(out) + " file");
    };
    nlohmann::json j = {{"input", input}, {"output", output}, {"kind", reg::to_string(in)}};
    switch (in) {
      case reg::DataKind::Image: {
        if (out != reg::DataKind::Image) mismatch();
        const reg::ImageF img = reg::is_hdf5_path(input) ? reg::read_image_h5(input) : reg::read_image(input);
        if (reg::is_hdf5_path(output)) {
          reg::write_image_h5(output, img);
        } else {
          reg::VoxelType vt = reg::VoxelType::Float32;
          int dt = 0;
          if (!reg::is_hdf5_path(input)) dt = reg::read_nifti_header(input).datatype;
          if (type == "uint8" || (type == "auto" && dt == 2)) vt = reg::VoxelType::UInt8;
          if (type == "int16" || (type == "auto" && dt == 4)) vt = reg::VoxelType::Int16;
          reg::write_image(output, img, vt);
        }
        j["geometry"] = img.geometry.describe();
        break;
      }
      case reg::DataKind::Field: {
        if (out != reg::DataKind::Image) mismatch();
        const reg::DisplacementField u = reg::is_hdf5_path(input) ? reg::read_field_h5(input) : reg::read_field(input);
        if (reg::is_hdf5_path(output))
          reg::write_field_h5(output, u);
        else
          reg::write_field(output, u);
        j["geometry"] = u.geometry.describe();
        break;
      }
      case reg::DataKind::TriangleMesh: {
        const bool vtu = output.ends_with(".vtu");
        if (out != reg::DataKind::TriangleMesh && !vtu) mismatch();
        const reg::TriangleMesh m = reg::read_triangle_mesh(input);
        reg::validate_mesh(m, input);
        if (vtu)
          reg::write_surface_vtu(output, m);
        else
          reg::write_triangle_mesh(output, m, ascii ? reg::PlyEncoding::Ascii : reg::PlyEncoding::Binary);
        j["vertices"] = m.vertex_count();
        j["faces"] = m.face_count();
        break;
      }
      case reg::DataKind::TetMesh: {
        reg::VtkData data;
        if (input.ends_with(".vtu") && reg::vtu_holds_surface(input)) {  // a triangle surface in a .vtu
          const reg::TriangleMesh m = reg::read_surface_vtu(input, &data);
          if (output.ends_with(".vtu"))
            reg::write_surface_vtu(output, m, data);
          else if (out == reg::DataKind::TriangleMesh)
            reg::write_triangle_mesh(output, m, ascii ? reg::PlyEncoding::Ascii : reg::PlyEncoding::Binary);
          else
            reg::fail_file(output, "cannot convert a triangle surface to this file type");
          j["kind"] = "triangle mesh";
          j["vertices"] = m.vertex_count();
          j["faces"] = m.face_count();
          break;
        }
        if (out != reg::DataKind::TetMesh) mismatch();
        const reg::TetMesh m = reg::read_tet_mesh(input, &data);
        reg::validate_tet_mesh(m, input, 0);
        if (output.ends_with(".msh")) {
          if (!data.point_data.empty() || !data.cell_data.empty())
            tool.note("note: point and cell data are not written to .msh");
          reg::write_tet_mesh_msh(output, m);
        } else {
          reg::write_tet_mesh_vtu(output, m, data);
        }
        j["nodes"] = m.node_count();
        j["tets"] = m.tet_count();
        break;
      }
      case reg::DataKind::Landmarks: {
        if (out != reg::DataKind::Landmarks) mismatch();
        const reg::PointSet p = reg::read_landmarks(input);
        reg::write_landmarks(output, p);
        j["landmarks"] = p.size();
        break;
      }
      case reg::DataKind::Affine: {
        if (out != reg::DataKind::Affine) mismatch();
        reg::write_affine(output, reg::read_affine(input));
        break;
      }
    }
    tool.report(j);
  });
}
