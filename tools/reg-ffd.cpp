// reg-ffd: free-form deformation (cubic B-spline) registration maximising NMI (or SSD/NCC),
// refining an optional initial transform. Writes u with F(x) ≈ M(x + u(x)) (mm RAS+) as a
// 5-D NIfTI DISPVECT field on the fixed grid.
#include <memory>

#include "common/tool.hpp"
#include "register_options.hpp"
#include "reg/core/error.hpp"
#include "reg/io/atomic_file.hpp"
#include "reg/io/nifti_io.hpp"
#include "reg/io/transform_io.hpp"
#include "reg/register/ffd_registration.hpp"
#include "reg/register/warp_moving.hpp"

int main(int argc, char** argv) {
  regtool::Tool tool(
      "reg-ffd",
      "B-spline free-form deformation registration (Rueckert 1999; NiftyReg f3d recipe): NMI with a B-spline\n"
      "Parzen joint histogram and analytic gradient (or SSD/NCC), bending-energy / linear-elastic /\n"
      "log-Jacobian penalties, conjugate gradient over a control lattice refined level by level, folding\n"
      "correction. Convention: the output field u is on the fixed grid and F(x) ≈ M(x + u(x)), mm RAS+\n"
      "(fixed → moving, pull-back); with --init T the result is T + u_ffd, i.e. u includes the initial\n"
      "transform. --output-transform writes the control lattice (d_n in mm, NIfTI DISPVECT on the lattice\n"
      "grid; the initial transform is not included).",
      "reg-ffd --fixed supine.nii.gz --moving sim_supine.nii.gz --init A.tfm --fixed-mask breast.nii.gz "
      "--output-field U.nii.gz --spacing 10 --levels 3 --report ffd.json");
  regtool::Tool::keep_freed_memory();  // per-level image-sized buffers (tool.cpp)
  std::string fixed_path, moving_path, field_out, image_out, transform_out, init_path, mask_path;
  bool no_folding = false;
  std::string normalise = "off";
  std::string optimiser = "cg";
  reg::FfdParams p;
  tool.app.add_option("--fixed", fixed_path, "Fixed (reference) image, NIfTI")->required();
  tool.app.add_option("--moving", moving_path, "Moving image, NIfTI")->required();
  tool.app.add_option("--output-field", field_out, "Output displacement u (NIfTI DISPVECT, mm RAS+)")->required();
  tool.app.add_option("--output-image", image_out, "Also write the registered moving image W(x) = M(x + u(x))");
  tool.app.add_option("--output-transform", transform_out, "Also write the control lattice coefficients (NIfTI)");
  tool.app.add_option("--init", init_path, "Initial transform fixed → moving (.tfm/.txt/.mat affine or a field)");
  tool.app.add_option("--fixed-mask", mask_path, "Only fixed voxels inside this mask drive the registration");
  regtool::SimilarityOptions similarity;
  similarity.add(tool.app, p);
  tool.app.add_option("--spacing", p.spacing_mm,
                       "Final control-point spacing (mm; default: 5 of the fixed image's finest voxels, at least --spacing-floor of its coarsest, at most 10 mm)")
      ->check(CLI::PositiveNumber);
  tool.app.add_option("--spacing-floor", p.spacing_floor_coarsest_voxels,
                      "Automatic spacing: at least this many of the fixed image's coarsest voxel axis (0: none; "
                      "--preset quick: 2)")
      ->check(CLI::NonNegativeNumber);
  std::string preset = "auto";
  regtool::add_choice(tool.app, "--preset", preset,
                      "Settings along the speed-accuracy trade: default, quick (--max-samples-per-control-point 32 "
                      "--sample-gradient-weight 1 --spacing-floor 2), or auto (quick for a fixed image of a million "
                      "voxels and more, default below; docs/register.md). Options given explicitly override the preset's",
                      {"auto", "default", "quick"});
  tool.app.add_option("--levels", p.levels, "Pyramid/lattice levels")->capture_default_str()->check(CLI::Range(1, 8));
  tool.app.add_option("--bending", p.bending, "Bending-energy weight in mm² (default: by metric, nmi 600, ncc 10, ssd 3; normalised: 450)")
      ->check(CLI::NonNegativeNumber);
  tool.app.add_option("--bending-coarsest", p.bending_coarsest, "Bending weight at the coarsest level (default: --bending; normalised: 600)")
      ->check(CLI::NonNegativeNumber);
  regtool::add_choice(tool.app, "--normalise-metric", normalise, "Divide the data term by its RMS gradient at the start of the coarsest level, so a bending weight means the same for every metric and pair (then default bending 450, coarsest 600)",
                      {"on", "off"});
  tool.app.add_option("--linear-elastic", p.linear_elastic, "Linear-elastic weight")->capture_default_str()->check(CLI::NonNegativeNumber);
  tool.app.add_option("--log-jacobian", p.log_jacobian, "Log-Jacobian weight")->capture_default_str()->check(CLI::NonNegativeNumber);
  tool.app.add_option("--max-iterations", p.max_iterations, "CG iterations at the finest level (x2 per coarser level)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  tool.app.add_option("--tolerance", p.tolerance, "Relative energy decrease that ends a level")->capture_default_str()->check(CLI::NonNegativeNumber);
  tool.app.add_option("--finest-tolerance", p.finest_tolerance, "Tolerance of the finest level (default: nmi 1e-4, ssd/ncc --tolerance; the coarser levels use --tolerance)")->check(CLI::NonNegativeNumber);
  tool.app.add_option("--min-step-fraction", p.min_step_fraction,
                      "Smallest line-search step as a fraction of the largest (one voxel of the level): a level ends where the steepest descent gains nothing at this step")
      ->capture_default_str()
      ->check(CLI::Range(1e-9, 0.5));
  tool.app.add_option("--sampling", p.sampling, "Fraction (0,1] of fixed voxels used")->capture_default_str()->check(CLI::Range(1e-6, 1.0));
  tool.app.add_option("--max-samples", p.max_samples, "Cap on fixed samples per level (0: no cap)")->capture_default_str();
  tool.app.add_option("--max-samples-per-control-point", p.max_samples_per_control_point,
                      "Second cap: samples per control point of the level's lattice (0: none)")
      ->capture_default_str();
  tool.app.add_option("--sample-gradient-weight", p.sample_gradient_weight,
                      "Subsampled levels keep voxel v with probability ∝ 1 + W·|∇F(v)|/mean|∇F| (0: uniform)")
      ->capture_default_str();
  tool.app.add_option("--coarse-bins", p.coarse_bins,
                      "NMI bins of the levels before the finest (at most --bins; many bins stall coarse levels)")
      ->capture_default_str()
      ->check(CLI::Range(8, 1024));
  tool.app.add_flag("--no-folding-correction", no_folding, "Report folding but do not correct it");
  tool.app.add_option("--image-levels", p.image_levels,
                      "Image pyramid levels (<= --levels; the coarsest lattice levels share the coarsest image; 0: = --levels)")
      ->capture_default_str()
      ->check(CLI::Range(0, 8));
  tool.app.add_option("--smoothing", p.smoothing_mm,
                      "Gaussian sigma (mm) of both images along every axis before the pyramid (default: automatic, on two "
                      "grids half a voxel of each image along each axis, on one grid the same for a pair of one contrast "
                      "(--same-contrast) and none otherwise; the report's smoothing_rule says which)")
      ->check(CLI::Range(0.0, 100.0));
  tool.app.add_option("--smoothing-voxels", p.smoothing_voxels,
                      "Gaussian sigma of both images as a fraction of each image's voxel along each axis (instead of --smoothing)")
      ->check(CLI::Range(0.0, 10.0));
  std::string affine_first = "none";
  regtool::add_choice(tool.app, "--affine-first", affine_first,
                      "An affine stage before the lattice levels (same images, mask, metric, smoothing; at most 262144 samples a "
                      "level), from --init if that is affine: none, rigid (6 DOF) or affine (12 DOF). For pairs whose "
                      "motion reaches the borders of the field of view or weakly textured regions",
                      {"none", "rigid", "affine"});
  std::string same_contrast = "auto";
  regtool::add_choice(tool.app, "--same-contrast", same_contrast,
                      "Whether the moving contrast is a monotone function of the fixed one, for the automatic smoothing "
                      "on one grid: auto (measured at the start; the report's contrast_relation), yes, or no",
                      {"auto", "yes", "no"});
  tool.app.add_option("--sample-jitter", p.sample_jitter,
                      "Sub-voxel jitter of the fixed samples in voxels (0-0.5; fixed pseudo-random offsets, the fixed image "
                      "interpolated there; 0: voxel centres)")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 0.5));
  std::string overlap = "auto";
  regtool::add_choice(tool.app, "--overlap", overlap,
                      "Samples that leave the moving image: drop (left out while outside), fixed-domain (each level's "
                      "samples fixed at its start: those mapping --overlap-margin voxels inside the moving image; the "
                      "moving image extended by its border value, so none is dropped), or auto (fixed-domain with the "
                      "default margin; before session 13 auto chose drop when both images lie on one grid)",
                      {"auto", "drop", "fixed-domain"});
  double overlap_margin = 0;
  tool.app.add_option("--overlap-margin", overlap_margin,
                      "fixed-domain: margin in voxels of the level's moving image (default: 2 when both images lie "
                      "on one grid, 3 otherwise)")
      ->check(CLI::NonNegativeNumber);
  regtool::add_choice(tool.app, "--optimiser", optimiser, "Optimiser of every level: cg (Polak-Ribiere) or lbfgs (L-BFGS, Armijo backtracking)",
                      {"cg", "lbfgs"});
  tool.app.add_option("--lbfgs-memory", p.lbfgs_memory, "L-BFGS correction pairs")->capture_default_str()->check(CLI::PositiveNumber);
  tool.app.add_option("--bending-continuation", p.bending_continuation, "Minimise every level first with this factor x its bending weight, then with the weight (1: off)")
      ->capture_default_str()
      ->check(CLI::Range(1.0, 1e6));
  return tool.run(argc, argv, [&] {
    reg::require_writable(field_out);
    if (!image_out.empty()) reg::require_writable(image_out);
    if (!transform_out.empty()) reg::require_writable(transform_out);
    const reg::ImageF fixed = reg::read_image(fixed_path);
    const reg::ImageF moving = reg::read_image(moving_path);
    similarity.apply(p);
    // The preset's values for the options not given on the command line.
    const reg::FfdPreset preset_applied = reg::ffd_resolve_preset(reg::parse_ffd_preset(preset), fixed.geometry);
    const reg::FfdParams preset_params = reg::ffd_preset_params(preset_applied);
    if (!tool.app.count("--max-samples-per-control-point"))
      p.max_samples_per_control_point = preset_params.max_samples_per_control_point;
    if (!tool.app.count("--sample-gradient-weight")) p.sample_gradient_weight = preset_params.sample_gradient_weight;
    if (!tool.app.count("--spacing-floor")) p.spacing_floor_coarsest_voxels = preset_params.spacing_floor_coarsest_voxels;
    p.correct_folding = !no_folding;
    if (tool.app.count("--overlap-margin")) p.overlap_margin = overlap_margin;
    p.overlap = overlap == "fixed-domain" ? reg::FfdOverlap::FixedDomain
                : overlap == "drop"       ? reg::FfdOverlap::Drop
                                          : reg::FfdOverlap::Auto;
    p.same_contrast = reg::parse_ffd_same_contrast(same_contrast);
    p.affine_first = reg::parse_ffd_affine_first(affine_first);
    p.normalise_metric = normalise == "on" ? reg::MetricNormalisation::On : reg::MetricNormalisation::Off;
    p.optimiser = optimiser == "lbfgs" ? reg::FfdOptimiser::LBFGS : reg::FfdOptimiser::CG;
    reg::FfdRegistration ffd(p);
    if (!init_path.empty()) ffd.initial(reg::read_transform(init_path));
    reg::Mask mask;
    if (!mask_path.empty()) {
      mask = reg::read_mask(mask_path);
      ffd.fixed_mask(mask);
    }
    const auto r = ffd.run(fixed, moving, tool.progress());
    const reg::DisplacementField u = r.transform.rasterise(fixed.geometry);
    reg::ImageF warped;
    if (!image_out.empty()) warped = reg::warp_moving_image(moving, r.transform, fixed.geometry);
    reg::write_field(field_out, u);
    if (!image_out.empty()) reg::write_image(image_out, warped);
    if (!transform_out.empty()) reg::write_field(transform_out, r.transform.coefficient_image());
    const double folded = r.report.details["folded_fraction"].get<double>();
    if (folded > 0) tool.note("warning: " + std::to_string(folded * 100) + " % of the fixed voxels are folded (det J <= 0)");
    if (!r.report.converged) tool.note("iteration cap reached before convergence at some level");
    tool.report({{"fixed", fixed_path}, {"moving", moving_path}, {"preset", preset},
                 {"preset_applied", reg::ffd_preset_name(preset_applied)},
                 {"fixed_voxels", fixed.geometry.voxel_count()},
                 {"registration", r.report.to_json()}});
  });
}
