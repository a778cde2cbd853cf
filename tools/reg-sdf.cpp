// reg-sdf: signed (or unsigned) distance field of a triangle mesh or a binary mask.
#include <memory>

#include "common/tool.hpp"
#include "reg/core/error.hpp"
#include "reg/io/data_kind.hpp"
#include "reg/io/hdf5_io.hpp"
#include "reg/io/mesh_io.hpp"
#include "reg/io/nifti_io.hpp"
#include "reg/sdf/mask_sdf.hpp"
#include "reg/sdf/mesh_sdf.hpp"
#include "sdf_grid.hpp"

int main(int argc, char** argv) {
  regtool::Tool tool(
      "reg-sdf",
      "Distance field (mm, inside negative) of a closed triangle mesh, an open surface (--unsigned) or a binary\n"
      "mask, sampled at voxel centres.\n"
      "  Mesh input: exact point-triangle distance at every voxel; sign from the generalised winding number\n"
      "  (w > 0.5 inside; robust to holes, duplicated faces, self-intersections) or ray parity (--sign parity,\n"
      "  closed surfaces only). Grid: --reference IMAGE, or a learning grid: the box of the mesh (and --with\n"
      "  MESH2) plus --margin, --grid N voxels per axis (cubic unless --no-cubic); --normalise divides the\n"
      "  distances by the box half-size (coordinates x' = (x - centre)/half-size lie in [-1,1]).\n"
      "  Mask input (NIfTI/HDF5, non-zero inside): exact Euclidean distance transform on the mask's grid;\n"
      "  the zero level is the boundary of the union of inside voxel cells (halfway between centres), so a\n"
      "  voxel next to the boundary along axis d has |value| = spacing_d / 2.\n"
      "  Output: NIfTI (.nii, .nii.gz) with a JSON sidecar (<name>.json) of the grid and normalisation, or\n"
      "  HDF5 (.h5) dataset --dataset with the same metadata as attributes.",
      "reg-sdf prone_skin.ply -o sdf_p.nii.gz --grid 64 --margin 10 --with supine_skin.ply");
  std::string input, output, sign = "winding", dataset = "image";
  bool unsigned_field = false, normalise = false, border_outside = false, winding_everywhere = false;
  double threshold = 0.5;
  regtool::GridOptions grid;
  tool.app.add_option("input", input, "Triangle mesh (.ply .obj .stl .off) or mask image (.nii .nii.gz .h5)")->required();
  tool.app.add_option("-o,--output", output, "Output image (.nii .nii.gz .h5)")->required();
  grid.add(tool.app);
  tool.app.add_flag("--unsigned", unsigned_field, "Unsigned distance (open surfaces, e.g. a scanned skin surface)");
  tool.app.add_option("--sign", sign, "Sign method for meshes: winding | parity")->capture_default_str();
  tool.app.add_option("--winding-threshold", threshold, "Inside where the winding number exceeds this")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 1.0));
  tool.app.add_flag("--winding-everywhere", winding_everywhere,
                    "Evaluate the winding number at every voxel, also on closed surfaces (where by default it is\n"
                    "propagated between voxels joined by surface-free segments: the same signs, faster)");
  tool.app.add_flag("--normalise", normalise, "Divide distances by the learning box half-size (recorded in metadata)");
  tool.app.add_flag("--border-outside", border_outside, "Mask input: count the space beyond the grid as outside");
  tool.app.add_option("--dataset", dataset, "HDF5 dataset name")->capture_default_str();
  return tool.run(argc, argv, [&] {
    reg::require_writable(output);
    const reg::DataKind out_kind = reg::data_kind_from_name(output);
    if (out_kind != reg::DataKind::Image) reg::fail_file(output, "output must be an image (.nii, .nii.gz or .h5)");
    const reg::DataKind kind = reg::data_kind(input);
    nlohmann::json meta = {{"input", input}, {"units", normalise ? "box half-sizes" : "mm"},
                           {"sign_convention", unsigned_field ? "unsigned" : "inside negative"}};
    reg::ImageF field;
    nlohmann::json figures;
    if (kind == reg::DataKind::TriangleMesh) {
      const reg::TriangleMesh mesh = reg::read_triangle_mesh(input);
      reg::validate_mesh(mesh, input);
      std::unique_ptr<reg::LearningGrid> learning;
      const reg::Geometry g = grid.resolve(tool.app, mesh, input, learning);
      if (normalise && !learning) reg::fail("--normalise needs a learning grid (--grid/--margin), not --reference");
      reg::MeshSdfParams p;
      p.sign = unsigned_field ? reg::SignMethod::None : reg::parse_sign_method(sign);
      if (p.sign == reg::SignMethod::None && !unsigned_field) reg::fail("use --unsigned for an unsigned field");
      p.winding_threshold = threshold;
      p.winding_everywhere = winding_everywhere;
      tool.note(std::to_string(mesh.faces.size()) + " triangles on " + g.describe());
      reg::MeshSdfResult r = reg::MeshDistanceField(p).run(mesh, g, tool.progress());
      if (!unsigned_field && !r.report.details["closed_cycle"].get<bool>())
        tool.note("note: " + input + " is not closed (" + r.report.details["unbalanced_edges"].dump() +
                  " unbalanced edges): the sign follows the winding number (use --unsigned for open surfaces)");
      if (learning) {
        meta.update(learning->to_json(normalise));
        if (normalise) reg::normalise_distances(r.distance, *learning);
      }
      meta["sign_method"] = reg::to_string(p.sign);
      meta["winding_threshold"] = threshold;
      field = std::move(r.distance);
      figures = r.report.to_json();
    } else if (kind == reg::DataKind::Image) {
      if (grid.explicit_grid(tool.app)) reg::fail("--grid/--margin/--with/--no-cubic apply to mesh inputs only");
      if (unsigned_field || normalise || tool.app.count("--sign") || winding_everywhere)
        reg::fail("--unsigned, --normalise, --sign and --winding-everywhere apply to mesh inputs only");
      reg::Mask mask;
      if (reg::is_hdf5_path(input)) {
        const reg::ImageF img = reg::read_image_h5(input);
        mask = reg::Mask(img.geometry);
        for (std::size_t v = 0; v < img.voxels.size(); ++v) mask.voxels[v] = img.voxels[v] != 0;
      } else {
        mask = reg::read_mask(input);
      }
      if (!grid.reference.empty())
        reg::require_congruent(mask.geometry, input, reg::read_geometry(grid.reference), grid.reference);
      reg::MaskSdfParams p;
      p.border_is_outside = border_outside;
      reg::MaskSdfResult r;
      try {
        r = reg::mask_sdf(mask, p, tool.progress());
      } catch (const reg::Error& e) {
        reg::fail_file(input, e.what());
      }
      meta["zero_level"] = "boundary of the union of inside voxel cells (halfway between voxel centres)";
      meta["border_is_outside"] = border_outside;
      field = std::move(r.distance);
      figures = r.report.to_json();
    } else {
      reg::fail_file(input, "expected a triangle mesh or a mask image, got a " + reg::to_string(kind));
    }
    regtool::write_image_with_metadata(output, field, meta, dataset);
    figures["metadata"] = meta;
    figures["output"] = output;
    tool.report(figures);
  });
}
