// reg-affine: rigid (6 DOF) or affine (12 DOF) registration of two images maximising NMI,
// optionally initialised (or replaced) by a landmark fit (Umeyama). Writes the fixed→moving
// transform (.tfm ITK/LPS, or .txt/.mat 4x4 RAS): W(x) = M(T(x)).
#include <memory>

#include "common/tool.hpp"
#include "register_options.hpp"
#include "reg/core/error.hpp"
#include "reg/io/landmark_io.hpp"
#include "reg/io/nifti_io.hpp"
#include "reg/io/transform_io.hpp"
#include "reg/io/atomic_file.hpp"
#include "reg/register/affine_registration.hpp"
#include "reg/register/landmark_align.hpp"
#include "reg/register/warp_moving.hpp"

int main(int argc, char** argv) {
  regtool::Tool tool("reg-affine",
                     "Rigid or affine (12 DOF) intensity registration maximising normalised mutual information over\n"
                     "an image pyramid, optionally initialised from matched landmarks (rigid/similarity/affine\n"
                     "Umeyama fit). The output transform T maps fixed to moving points (world mm RAS+): the\n"
                     "registered image is W(x) = M(T(x)).",
                     "reg-affine --fixed supine.nii.gz --moving prone.nii.gz --output-transform A.tfm "
                     "--landmarks-fixed sternum_supine.csv --landmarks-moving sternum_prone.csv --report affine.json");
  std::string fixed_path, moving_path, out_path, lm_fixed, lm_moving, mask_path, image_out,
                                                                                           lm_model = "rigid";
  bool rigid = false, landmarks_only = false;
  reg::AffineParams p;
  tool.app.add_option("--fixed", fixed_path, "Fixed (reference) image, NIfTI")->required();
  tool.app.add_option("--moving", moving_path, "Moving image, NIfTI")->required();
  tool.app.add_option("--output-transform", out_path, "Output affine: .tfm (ITK, LPS) or .txt/.mat (4x4 RAS)")->required();
  tool.app.add_flag("--rigid", rigid, "6 DOF (rotation + translation) instead of 12");
  tool.app.add_option("--landmarks-fixed", lm_fixed, "Fixed landmarks (.csv name,x,y,z or .fcsv), matched by name");
  tool.app.add_option("--landmarks-moving", lm_moving, "Moving landmarks (.csv or .fcsv)");
  regtool::add_choice(tool.app, "--landmark-model", lm_model, "Landmark fit: rigid|similarity|affine",
                      {"rigid", "similarity", "affine"});
  tool.app.add_flag("--landmarks-only", landmarks_only, "Write the landmark fit without intensity registration");
  tool.app.add_option("--fixed-mask", mask_path, "Only fixed voxels inside this mask drive the registration");
  tool.app.add_option("--output-image", image_out, "Also write the registered moving image W on the fixed grid");
  regtool::SimilarityOptions similarity;
  similarity.add(tool.app, p);
  tool.app.add_option("--levels", p.levels, "Pyramid levels")->capture_default_str()->check(CLI::Range(1, 8));
  tool.app.add_option("--max-iterations", p.max_iterations, "CG iterations per level")->capture_default_str()->check(CLI::NonNegativeNumber);
  tool.app.add_option("--sampling", p.sampling, "Fraction (0,1] of fixed voxels used")->capture_default_str()->check(CLI::Range(1e-6, 1.0));
  return tool.run(argc, argv, [&] {
    reg::require_writable(out_path);
    if (!image_out.empty()) reg::require_writable(image_out);
    if (lm_fixed.empty() != lm_moving.empty()) reg::fail("--landmarks-fixed and --landmarks-moving go together");
    if (landmarks_only && lm_fixed.empty()) reg::fail("--landmarks-only needs --landmarks-fixed and --landmarks-moving");
    const reg::ImageF fixed = reg::read_image(fixed_path);
    const reg::ImageF moving = reg::read_image(moving_path);
    nlohmann::json figures = {{"fixed", fixed_path}, {"moving", moving_path}};
    reg::AffineTransform init;
    if (!lm_fixed.empty()) {
      const auto model = lm_model == "rigid" ? reg::LandmarkModel::Rigid
                         : lm_model == "similarity" ? reg::LandmarkModel::Similarity
                                                    : reg::LandmarkModel::Affine;
      const auto fit = reg::align_landmarks(reg::read_landmarks(lm_fixed), reg::read_landmarks(lm_moving), model);
      init = fit.transform;
      figures["landmarks"] = fit.report.to_json();
      tool.note("landmark " + lm_model + " fit: RMS " + std::to_string(fit.rms_mm) + " mm over " +
                std::to_string(fit.residual_mm.size()) + " pairs");
    }
    reg::AffineTransform result = init;
    if (!landmarks_only) {
      p.rigid = rigid;
      similarity.apply(p);
      reg::AffineRegistration reg(p);
      reg.initial(init);
      reg::Mask mask;
      if (!mask_path.empty()) {
        mask = reg::read_mask(mask_path);
        reg.fixed_mask(mask);
      }
      const auto r = reg.run(fixed, moving, tool.progress());
      result = r.transform;
      figures["registration"] = r.report.to_json();
      if (!r.report.converged) tool.note("iteration cap reached before convergence at some level");
    }
    figures["matrix_ras"] = reg::matrix_ras_json(result);
    reg::ImageF warped;
    if (!image_out.empty()) warped = reg::warp_moving_image(moving, result, fixed.geometry);
    reg::write_affine(out_path, result);
    if (!image_out.empty()) reg::write_image(image_out, warped);
    tool.report(figures);
  });
}
