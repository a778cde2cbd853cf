// reg-decompose: the seed paper's Table 3 — per-voxel statistics of T = T_r ∘ T_m, of the FE
// model part T_m and of the residual registration T_r over a region of the prone image, and
// the optimisation objective Φ_MSE = mean |T_r|² over that region.
#include <algorithm>
#include <cstdio>
#include <sstream>

#include "common/tool.hpp"
#include "field_convention.hpp"
#include "reg/core/error.hpp"
#include "reg/io/atomic_file.hpp"
#include "reg/io/nifti_io.hpp"
#include "reg/io/transform_chain.hpp"
#include "reg/metrics/displacement_decomposition.hpp"

int main(int argc, char** argv) {
  regtool::Tool tool("reg-decompose",
                     "Statistics of T = T_r o T_m and its parts over a labelled region of the prone image: for each "
                     "prone voxel p, d_m = T_m(p) - p, d_r = T_r(T_m(p)) - T_m(p), d = d_m + d_r; mean +- std of "
                     "|d| and of x, y, z (mm). --model maps prone to model-simulated supine (e.g. the FE-warp field "
                     "from fem-warp --output-forward); --residual maps model-simulated supine to acquired supine "
                     "(reg-ffd's field with --fixed = model-simulated supine). Prints phi_mse_mm2 = mean |d_r|^2. " REGFEM_FIELD_CONVENTION,
                     "reg-decompose --model Tm.nii.gz --residual Tr.nii.gz --labels prone_labels.nii.gz --label 2 "
                     "--table table3.md --report table3.json");
  std::vector<std::string> model, residual;
  std::string labels_path, table;
  std::vector<int> regions;
  tool.app.add_option("--model", model, "T_m: transform chain from prone to model-simulated supine")->required();
  tool.app.add_option("--residual", residual, "T_r: transform chain from model-simulated to acquired supine")->required();
  tool.app.add_option("--labels", labels_path, "Prone label image")->required();
  tool.app.add_option("--label", regions, "Region label(s) to average over (default: all non-zero)");
  tool.app.add_option("--table", table, "Markdown table output");
  return tool.run(argc, argv, [&] {
    if (!table.empty()) reg::require_writable(table);
    const reg::LabelImage labels = reg::read_labels(labels_path);
    const reg::TransformPtr tm = reg::read_transform_chain(model);
    const reg::TransformPtr tr = reg::read_transform_chain(residual);
    const bool any_region = std::any_of(labels.voxels.begin(), labels.voxels.end(), [&](short v) {
      return regions.empty() ? v != 0 : std::find(regions.begin(), regions.end(), v) != regions.end();
    });
    if (!any_region) reg::fail_file(labels_path, "no voxel carries the requested region label(s)");
    const reg::DisplacementDecomposition d = reg::decompose_displacements(*tm, *tr, labels, regions);
    if (!table.empty()) reg::write_text_file(table, d.markdown_table());
    std::printf("phi_mse_mm2=%.6g\nvoxels=%zu\n", d.residual.mean_squared_magnitude, d.voxels);
    tool.report(d.to_json());
  });
}
