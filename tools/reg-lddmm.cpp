// reg-lddmm: landmark-driven LDDMM (geodesic shooting, weighted landmarks, optional mask
// term) producing dense forward/backward displacement fields on a reference grid.
#include <cstdio>
#include <map>
#include <sstream>

#include "common/tool.hpp"
#include "field_convention.hpp"
#include "reg/core/error.hpp"
#include "reg/io/atomic_file.hpp"
#include "reg/io/data_kind.hpp"
#include "reg/io/hdf5_io.hpp"
#include "reg/io/landmark_io.hpp"
#include "reg/io/nifti_io.hpp"
#include "reg/lddmm/dense_flow.hpp"
#include "reg/lddmm/landmark_lddmm.hpp"
#include "reg/transform/jacobian.hpp"

namespace {

void write_any_field(const std::string& path, const reg::DisplacementField& u) {
  if (reg::is_hdf5_path(path)) reg::write_field_h5(path, u);
  else reg::write_field(path, u);
}

}  // namespace

int main(int argc, char** argv) {
  regtool::Tool tool(
      "reg-lddmm",
      "Landmark LDDMM (Joshi & Miller 2000) by geodesic shooting with a Gaussian kernel "
      "k(x,y) = sum_s a_s exp(-|x-y|^2/(2 sigma_s^2)) (sigma = standard deviation, mm; Deformetrica's "
      "width is sqrt(2) sigma). Minimises gamma*H(p0) + sum_i w_i |phi1(P_i) - S_i|^2 (+ image weight * "
      "mean squared difference of the warped source mask/SDF and the target one) by L-BFGS with an "
      "adjoint gradient, then flows the reference grid.\n"
      "Outputs: --output-forward U: the FORWARD field, a source (prone) point p goes to p + U(p); "
      "--output-backward V: the BACKWARD (pull-back) field, V(y) = phi1^-1(y) - y, so a source image warped "
      "into target space is I_P(y + V(y)) (the regfem convention, see below).\n"
      "Landmark CSV rows name,x,y,z (mm RAS+), matched by name; weights CSV rows name,weight (default 1).\n" REGFEM_FIELD_CONVENTION,
      "reg-lddmm --reference grid.nii.gz --source-landmarks prone.csv --target-landmarks supine.csv "
      "--weights w.csv --sigma 20 10 --time-steps 10 --output-forward u.nii.gz --output-backward v.nii.gz "
      "--report lddmm.json");
  std::string reference, src_path, dst_path, weights_path, normals_path, src_mask, dst_mask, out_fwd, out_bwd, out_detj, out_lm,
      zero_mask, control = "auto", flow = "auto", integrator = "rk4";
  std::vector<double> sigmas{20.0}, sigma_weights;
  double image_weight = 1.0, regularity = 0.01, control_spacing = 0, tolerance = 1e-7, fft_spacing = 0.25,
         mask_smoothing = 3.0;
  int steps = 10, iterations = 200;
  bool zero_outside_source = false, allow_outside = false;
  tool.app.add_option("--reference", reference, "Grid of the output fields (NIfTI image; only its geometry is used)")->required();
  tool.app.add_option("--source-landmarks", src_path, "Source (prone) landmarks, CSV name,x,y,z mm")->required();
  tool.app.add_option("--target-landmarks", dst_path, "Target (supine) landmarks, CSV name,x,y,z mm")->required();
  tool.app.add_option("--weights", weights_path, "Per-landmark weights, CSV name,weight (missing names: 1)");
  tool.app.add_option("--sliding-normals", normals_path,
                      "Sliding landmarks, CSV name,nx,ny,nz: each named landmark is matched along that normal only "
                      "(it may slide in the plane through its target), e.g. chest-wall points with target = source");
  tool.app.add_option("--source-mask", src_mask, "Source (prone) mask or SDF for the image term");
  tool.app.add_option("--target-mask", dst_mask, "Target (supine) mask or SDF for the image term");
  tool.app.add_option("--image-weight", image_weight, "Weight of the image term against the landmark term")->capture_default_str();
  tool.app.add_option("--mask-smoothing", mask_smoothing, "Gaussian sigma (mm) applied to binary masks")->capture_default_str();
  tool.app.add_option("--sigma", sigmas, "Kernel widths sigma (mm, standard deviation); several give a sum of Gaussians")
      ->capture_default_str();
  tool.app.add_option("--sigma-weights", sigma_weights, "Weights a_s of the kernel scales (default 1 each)");
  tool.app.add_option("--time-steps", steps, "Integration steps from t=0 to 1")->capture_default_str();
  tool.app.add_option("--integrator", integrator, "euler, ralston or rk4")->capture_default_str();
  tool.app.add_option("--regularity", regularity, "gamma, the weight of H(q0,p0)")->capture_default_str();
  tool.app.add_option("--iterations", iterations, "L-BFGS evaluation cap")->capture_default_str();
  tool.app.add_option("--tolerance", tolerance, "Relative energy change to stop")->capture_default_str();
  tool.app.add_option("--control-points", control, "auto, landmarks (one momentum per landmark) or grid (Deformetrica style)")
      ->capture_default_str();
  tool.app.add_option("--control-spacing", control_spacing, "Grid control-point spacing in mm (0: smallest sigma)");
  tool.app.add_option("--flow", flow, "Dense flow: auto, exact (kernel sums) or fft (splat + FFT)")->capture_default_str();
  tool.app.add_option("--fft-spacing", fft_spacing, "FFT grid spacing as a fraction of the smallest sigma")->capture_default_str();
  tool.app.add_option("--output-forward", out_fwd, "Forward field U: p -> p + U(p) (.nii.gz or .h5)")->required();
  tool.app.add_option("--output-backward", out_bwd, "Backward (pull-back) field V: I_P(y + V(y)) (.nii.gz or .h5)");
  tool.app.add_option("--output-detj", out_detj, "det J of the forward map on the grid (.nii.gz)");
  tool.app.add_option("--output-landmarks", out_lm, "Source landmarks after shooting, CSV");
  tool.app.add_option("--zero-outside", zero_mask, "Zero the forward field outside this (prone) mask (learning-grid convention)");
  tool.app.add_flag("--zero-outside-source-mask", zero_outside_source, "Zero the forward field outside --source-mask");
  tool.app.add_flag("--allow-outside", allow_outside,
                    "Accept landmarks off the --reference grid (e.g. fixed chest-wall points beyond the field of view)");
  return tool.run(argc, argv, [&] {
    for (const auto& p : {out_fwd, out_bwd, out_detj, out_lm})
      if (!p.empty()) reg::require_writable(p);
    const reg::Geometry grid = reg::read_image(reference, true).geometry;
    const reg::PointSet src = reg::read_landmarks(src_path), dst = reg::read_landmarks(dst_path);
    const reg::MatchedPoints mp = reg::match_by_name(src, dst);
    if (mp.names.empty()) reg::fail_file(dst_path, "no landmark names in common with " + src_path);
    // The fields live on the reference grid: a landmark off it would pull the flow off the grid.
    for (std::size_t i = 0; i < mp.names.size() && !allow_outside; ++i)
      for (const auto& [path, p] : {std::pair{src_path, mp.a[i]}, std::pair{dst_path, mp.b[i]}})
        if (!grid.inside_index(grid.to_index(p))) {
          std::ostringstream o;
          o << "landmark '" << mp.names[i] << "' at (" << p.x() << ", " << p.y() << ", " << p.z()
            << ") mm lies outside the grid of " << reference << " (--allow-outside accepts it)";
          reg::fail_file(path, o.str());
        }
    if (mp.names.size() < src.size()) tool.note(std::to_string(src.size() - mp.names.size()) + " source landmarks have no target and are ignored");
    std::vector<double> w(mp.names.size(), 1.0);
    if (!weights_path.empty()) {
      std::map<std::string, double> wm;
      for (const auto& [name, value] : reg::read_weights(weights_path)) wm[name] = value;
      std::size_t used = 0;
      for (std::size_t i = 0; i < mp.names.size(); ++i) {
        auto it = wm.find(mp.names[i]);
        if (it != wm.end()) {
          w[i] = it->second;
          ++used;
        }
      }
      if (used < wm.size()) tool.note(std::to_string(wm.size() - used) + " weights name no matched landmark");
    }
    reg::LandmarkLddmmParams P;
    if (!sigma_weights.empty() && sigma_weights.size() != sigmas.size())
      reg::fail("--sigma-weights needs one weight per --sigma value");
    P.kernel.clear();
    for (std::size_t s = 0; s < sigmas.size(); ++s) P.kernel.push_back({sigmas[s], sigma_weights.empty() ? 1.0 : sigma_weights[s]});
    P.time_steps = steps;
    P.integrator = integrator == "euler" ? reg::Integrator::Euler
                   : integrator == "ralston" ? reg::Integrator::Ralston
                   : integrator == "rk4"     ? reg::Integrator::RK4
                                             : (reg::fail("--integrator must be euler, ralston or rk4"), reg::Integrator::RK4);
    P.regularity = regularity;
    P.max_iterations = iterations;
    P.tolerance = tolerance;
    P.control_spacing_mm = control_spacing;
    P.control_points = control == "auto"        ? reg::ControlPointMode::Auto
                       : control == "landmarks" ? reg::ControlPointMode::Landmarks
                       : control == "grid"      ? reg::ControlPointMode::Grid
                                                : (reg::fail("--control-points must be auto, landmarks or grid"), reg::ControlPointMode::Auto);
    reg::LandmarkLddmm lddmm(P);
    if (!normals_path.empty()) {
      const reg::PointSet ns = reg::read_landmarks(normals_path);
      std::map<std::string, Eigen::Vector3d> nm;
      for (const auto& l : ns.points) nm[l.name] = l.position;
      std::vector<Eigen::Vector3d> normals(mp.names.size(), Eigen::Vector3d::Zero());
      std::size_t used = 0;
      for (std::size_t i = 0; i < mp.names.size(); ++i)
        if (auto it = nm.find(mp.names[i]); it != nm.end()) {
          if (it->second.norm() == 0) reg::fail_file(normals_path, "landmark " + mp.names[i] + " has a zero normal");
          normals[i] = it->second;
          ++used;
        }
      if (used < nm.size()) tool.note("reg-lddmm: " + std::to_string(nm.size() - used) + " sliding normals name no matched landmark");
      lddmm.sliding_normals(std::move(normals));
    }
    reg::ImageF source_image;
    if (!src_mask.empty() || !dst_mask.empty()) {
      if (src_mask.empty() || dst_mask.empty()) reg::fail("the mask term needs both --source-mask and --target-mask");
      reg::LddmmImageTerm term;
      term.source = reg::read_image(src_mask);
      term.target = reg::read_image(dst_mask);
      term.weight = image_weight;
      term.mask_smoothing_mm = mask_smoothing;
      source_image = term.source;
      lddmm.image_term(std::move(term));
    }
    if (zero_outside_source && src_mask.empty()) reg::fail("--zero-outside-source-mask needs --source-mask");

    reg::SubProgress opt_progress(tool.progress(), 0.0, 0.7);
    const auto result = lddmm.run(mp.a, mp.b, w, opt_progress);
    reg::DenseFlowParams F;
    F.method = flow == "auto" ? reg::FlowMethod::Auto
               : flow == "exact" ? reg::FlowMethod::Exact
               : flow == "fft"   ? reg::FlowMethod::Fft
                                 : (reg::fail("--flow must be auto, exact or fft"), reg::FlowMethod::Auto);
    F.fft_spacing_sigma = fft_spacing;
    reg::SubProgress fwd_progress(tool.progress(), 0.7, out_bwd.empty() ? 1.0 : 0.85);
    auto fwd = reg::flow_grid(result.geodesic, grid, reg::FlowDirection::Forward, F, fwd_progress);
    const reg::ImageF det = reg::jacobian_determinant(fwd.field);
    const reg::JacobianStats js = reg::jacobian_stats(det);
    std::size_t zeroed = 0;
    if (!zero_mask.empty()) zeroed = reg::zero_outside_mask(fwd.field, reg::read_mask(zero_mask));
    if (zero_outside_source) {
      reg::Mask m(source_image.geometry);
      for (std::size_t q = 0; q < m.voxels.size(); ++q) m.voxels[q] = source_image.voxels[q] > 0.5f;
      zeroed = reg::zero_outside_mask(fwd.field, m);
    }
    nlohmann::json bwd_report;
    reg::DisplacementField bwd_field;
    if (!out_bwd.empty()) {
      reg::SubProgress bwd_progress(tool.progress(), 0.85, 1.0);
      auto bwd = reg::flow_grid(result.geodesic, grid, reg::FlowDirection::Backward, F, bwd_progress);
      bwd_report = bwd.report.to_json();
      bwd_field = std::move(bwd.field);
    }
    // Write everything only once everything has been computed.
    write_any_field(out_fwd, fwd.field);
    if (!out_bwd.empty()) write_any_field(out_bwd, bwd_field);
    if (!out_detj.empty()) reg::write_image(out_detj, det);
    if (!out_lm.empty()) {
      reg::PointSet moved;
      for (std::size_t i = 0; i < mp.names.size(); ++i) moved.add(mp.names[i], result.deformed[i]);
      reg::write_landmarks(out_lm, moved);
    }
    std::ostringstream o;
    o << mp.names.size() << " landmarks, mean error " << result.report.residual << " mm, max "
      << result.report.details["max_error_mm"].get<double>() << " mm; H drift "
      << result.report.details["hamiltonian_relative_drift"].get<double>() << "; min det J " << js.min << "; "
      << (result.report.converged ? "converged" : "NOT converged") << " after " << result.report.iterations
      << " evaluations";
    tool.note(o.str());
    nlohmann::json per;
    for (std::size_t i = 0; i < mp.names.size(); ++i) per[mp.names[i]] = {{"weight", w[i]}, {"error_mm", result.errors_mm[i]}};
    tool.report({{"lddmm", result.report.to_json()},
                 {"forward_flow", fwd.report.to_json()},
                 {"backward_flow", bwd_report},
                 {"landmarks", per},
                 {"det_jacobian", {{"min", js.min}, {"max", js.max}, {"mean", js.mean}, {"folded_fraction", js.folded_fraction}}},
                 {"zeroed_voxels", zeroed},
                 {"forward_field", out_fwd},
                 {"backward_field", out_bwd},
                 {"conventions", {{"forward", "prone point p -> p + U(p)"}, {"backward", "pull-back: I_P(y + V(y))"}}}});
  });
}
