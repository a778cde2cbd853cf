#pragma once
// Free-form deformation registration (Rueckert et al. 1999; the recipe of NiftyReg f3d,
// Modat et al. 2010): a cubic B-spline control lattice refined level by level over an
// image pyramid, maximising normalised mutual information (Studholme 1999) with a cubic
// B-spline Parzen joint histogram and its analytic gradient — or SSD / NCC for mono-modal
// pairs — minus bending-energy, linear-elastic and log-Jacobian penalties, by Polak–Ribière
// conjugate gradient (or L-BFGS) with a line search in mm; folding is detected on the voxel grid and
// corrected after every level.
//
// Conventions: world mm RAS+; the result T maps fixed points to moving points and the
// registered image is W(x) = M(T(x)), so u(x) = T(x) − x gives F(x) ≈ M(x + u(x)).
// T = T_init + Σ β d (see bspline_transform.hpp for the composition with an initial transform).
// Inputs may have any (anisotropic) voxel size and orientation; the lattice follows the fixed
// image's axes with an isotropic spacing in mm.
//
// Energy minimised (per level):  E = −NMI (or SSD/σ², −NCC) + bending·BE + linear_elastic·LE
//                                    + log_jacobian·LJ
//   BE = mean over interior control points of Σ_ij ‖∂²u/∂x_i∂x_j‖²    (mm⁻², world)
//   LE = mean over interior control points of ‖sym ∇u‖²_F              (dimensionless)
//   LJ = mean over voxels of log²(det J_T)
// Results do not depend on the thread count (fixed-order chunked histograms and sums).
#include <memory>
#include <optional>
#include <string>

#include "reg/core/progress.hpp"
#include "reg/core/report.hpp"
#include "reg/image/image.hpp"
#include "reg/register/affine_registration.hpp"
#include "reg/register/bspline_transform.hpp"
#include "reg/register/similarity_metric.hpp"

namespace reg {

// SimilarityMetric (NMI, SSD, NCC): reg/register/similarity_metric.hpp

// Normalisation of the data term (session 4b; off by default, docs/register.md).
enum class MetricNormalisation { Off, On };
// The optimiser of every level (session 5, docs/register.md): Polak–Ribière conjugate gradient
// with the NiftyReg-style line search, or L-BFGS with a backtracking Armijo line search; both take
// steps in mm (the largest control point moves at most max_step_voxels voxels per iteration).
enum class FfdOptimiser { CG, LBFGS };
const char* ffd_optimiser_name(FfdOptimiser o);

// How samples that leave the moving image are handled (session 5b; docs/register.md).
// Drop: a sample is left out of the metric while it maps outside the moving image (the sample set
// changes during the optimisation: the metric jumps where samples cross the image's edge).
// FixedDomain: each level's sample set is fixed at the level's start — the fixed samples whose
// T(x) lies at least `overlap_margin` moving voxels inside the moving image — and no sample is
// dropped during the level: outside the image the moving image is extended by its border value
// (clamped, zero gradient across the border), so the objective is continuous.
// Auto (the default; session 13): FixedDomain at every level, with a margin of
// kFfdOverlapMarginOneGrid voxels when the two images lie on congruent grids (Geometry::congruent:
// same size, voxel centres within 1e-3 mm) and kFfdOverlapMarginTwoGrids otherwise. Sessions 6-12
// resolved Auto to Drop on one grid: better only while the motion vanished at the field of view's
// borders (the bench's known warp). Once the borders move (bench-ffd prepare --global-bump 2),
// dropping samples lets the optimiser push the badly fitting border samples out; on one grid
// fixed-domain takes the mono-modal error from 0.533 to 0.367 mm at 0.684 mm (seeds 1-3, --preset
// quick), 0.595 to 0.453 at 1.368 mm, 0.862 to 0.746 at 2 mm, and the multi-modal one from 0.511 to
// 0.387 at 1.368 mm and 0.899 to 0.585 at 2 mm (0.405 -> 0.416 at 0.684 mm). Where the borders stay
// it costs, mono ; multi: 0.085 ; 0.179 -> 0.092 ; 0.196 mm at 0.684 mm, 0.098 ; 0.193 -> 0.094 ;
// 0.210 at 1.368 mm (seeds 1-3), 0.191 ; 0.278 -> 0.222 ; 0.279 at 2 mm (seeds 1-5). Drop at the
// finest level only (fixed-domain before it) is a little better there but no better where the
// borders move, and 1.1-5.5x worse than fixed-domain at every level on analytic pairs (the unit
// test's; docs/register.md, session 13). On two grids margin 3 beats 2 (2 mm offset seeds 1-3:
// 0.213 against 0.254 mm mono-modal).
enum class FfdOverlap { Drop, FixedDomain, Auto };
enum class FfdSameContrast { Auto, Yes, No };
// An affine stage before the lattice levels (session 17): none, rigid (6 DOF) or affine (12 DOF).
// AffineRegistration (affine_registration.hpp) runs on the same images, fixed mask, metric, bins,
// interpolation, clipping and smoothing, from the initial transform (which must then be affine, or
// none), with at most kFfdAffineFirstMaxSamples samples per level; the lattice levels refine its
// result, which the output transform includes (T = A + Σ β d). Why: where a smooth motion reaches
// regions the images barely constrain (the tangential motion of a homogeneous fat band, the borders
// of the field of view), the lattice levels keep about their start there, while a global model
// fitted to all the data carries the motion over. Measured on the phantom pairs whose borders move
// (bench-ffd prepare --global-bump 2, seeds 1-3, mono-modal medians): 0.684 mm 0.372 -> 0.203,
// 1.368 mm 0.396 -> 0.221, 2 mm 0.672 -> 0.432 mm. It is a prior: where the motion is local (the
// bench's known warp, zero at the chest wall) its global fit is not zero, and the lattice keeps that
// too: 0.684 mm 0.068 -> 0.081, 1.368 mm 0.080 -> 0.091 (2 mm 0.191 -> 0.138), grids half a voxel
// apart 0.111 -> 0.149 at 1.368 mm (docs/register.md, session 17). So off by default.
enum class FfdAffineFirst { None, Rigid, Affine };
const char* ffd_affine_first_name(FfdAffineFirst a);
FfdAffineFirst parse_ffd_affine_first(const std::string& name);  // "none" | "rigid" | "affine"; throws reg::Error otherwise
inline constexpr std::size_t kFfdAffineFirstMaxSamples = 262144;
const char* ffd_same_contrast_name(FfdSameContrast c);
FfdSameContrast parse_ffd_same_contrast(const std::string& name);  // "auto" | "yes" | "no"; throws reg::Error otherwise
const char* ffd_overlap_name(FfdOverlap o);
inline constexpr double kFfdOverlapMarginOneGrid = 2;  // voxels of the level's moving image
inline constexpr double kFfdOverlapMarginTwoGrids = 3;
// FfdParams::min_step_fraction's default (fixed at this value before session 15).
inline constexpr double kFfdMinStepFraction = 0.01;

struct FfdParams {
  SimilarityMetric metric = SimilarityMetric::NMI;
  // Final control-point spacing (mm, isotropic); 0: automatic, 5 of the fixed image's finest voxel
  // axis and at most 10 mm (NiftyReg f3d's 5 voxels; 10 mm from 2 mm voxels up, as before session
  // 7; 6.84 mm at 1.368 mm took seeds 1-5 from 0.181 / 0.242 to 0.119 / 0.227 mm, docs/register.md).
  double spacing_mm = 0;
  // A floor under the automatic spacing, in voxels of the fixed image's coarsest axis (0: none; the
  // quick preset: 2). On thick-slice images 5 in-plane voxels are under two slices (0.684 x 0.684 x
  // 2.5 mm: 3.42 mm, 1.4 slices), and the finest lattice is barely determined along the slices. The
  // 10 mm ceiling still applies. No effect on a given spacing_mm, nor where 5 finest voxels already
  // exceed the floor (1.368 and 2 mm voxels with 2.5 mm slices).
  double spacing_floor_coarsest_voxels = 0;
  int levels = 3;                // pyramid levels; coarsest lattice spacing = spacing·2^(levels−1)
  // NMI histogram bins of the finest level (plus 5 padding bins for the Parzen window); the coarser
  // levels use min(bins, coarse_bins) (session 9). Why: with 128 bins at every level the coarse
  // levels stalled on the phantom pairs at 2 and 0.684 mm (RMSE ~2 mm, reported converged, although
  // the truth scores the higher NMI): a finer histogram's NMI is rougher where the field is still
  // far off. A level with fewer bins sees both images' intensities scaled to its bin units. With
  // 64 / 64 every level has 64 (the behaviour before); 128 / 64 recovers those pairs (0.684 mm mono
  // 0.101 mm, as 64 bins).
  int bins = 64;
  int coarse_bins = 64;
  // Sampling of the moving image (similarity_metric.hpp). Cubic took the phantom from 0.142 to
  // 0.072 mm mono-modal and from 0.265 to 0.156 mm multi-modal (docs/register.md).
  MovingInterpolation interpolation = MovingInterpolation::Cubic;
  // Bending-energy weight in mm² (BE is in mm⁻²); < 0 picks the metric's default, tuned on the
  // phantom (tests/bench/ffd.sh): NMI 600 (300 before session 14), NCC 10, SSD 3 (the metrics'
  // scales differ).
  double bending = -1;
  // Data-term normalisation: when on, the data term (−NMI, SSD/σ², −NCC) and its gradient are
  // divided by the RMS over control points of its gradient (per mm) at the start of the coarsest
  // level (the initial transform), held fixed for the whole run, so that a bending weight means
  // the same thing for every pair and metric (the multi-modal NMI gradient is ~4x weaker than the
  // mono-modal one on the phantom); the data gradient is rescaled to an RMS of 1e-4 mm⁻¹ per
  // control point, so the weights stay in the range of the unnormalised NMI ones. Off by
  // default: on the analytic phantom pairs no normalised weights beat the unnormalised default
  // on held-out seeds (docs/register.md, session 4b). Default weights when on: bending 450,
  // coarsest level 600 (any metric).
  MetricNormalisation normalise_metric = MetricNormalisation::Off;
  // Bending weight at the coarsest level; < 0: `bending` (normalised and bending < 0: 600).
  double bending_coarsest = -1;
  double metric_weight = 1;      // weight of the data term (no effect when normalised: the scale absorbs it)
  double linear_elastic = 0;     // linear-elastic weight
  double log_jacobian = 0;       // log-Jacobian weight
  int max_iterations = 150;      // CG iterations at the finest level; ×2 per coarser level
  double tolerance = 1e-5;       // relative energy decrease below which a level has converged
  // The finest level's tolerance; < 0: by metric, NMI 1e-4, SSD/NCC `tolerance`. NMI 1e-4: with
  // independent noise in the two images (the analytic phantom pairs, docs/register.md) the NMI
  // finest level's last iterations fit noise: 1e-5 there cost ~3x the CPU and gave 0.24-0.36 mm
  // instead of 0.18-0.21 mm mono-modal (multi-modal unchanged, 0.27-0.32 mm), phantom seeds 1-3.
  double finest_tolerance = -1;
  double max_step_voxels = 1;    // largest line-search step, in voxels of the level (mm = ×max spacing)
  // Smallest line-search step, as a fraction of the largest: where a steepest-descent trial of
  // this step cannot lower the energy, the level ends ("no descent", reported converged). It is
  // where the coarse levels stop, so it acts as a regulariser by early stopping, and the phantom
  // results are sensitive to it (docs/register.md, session 15; medians, mono ; multi mm):
  //   1e-3: 2 mm same grid 0.150 ; 0.283 (0.01: 0.202 ; 0.266), borders moving 0.645 ; 0.540
  //         (0.723 ; 0.536), but grids half a voxel apart 1.368 mm 0.215 ; 0.326 (0.145 ; 0.303)
  //         and 0.684 mm 0.206 ; 0.287 (0.172 ; 0.279), +25 % CPU at 0.684 mm;
  //   0.02: 0.684 mm same grid mono-modal capture lost (1.5-2.0 mm; level 1 stops after 21
  //         iterations instead of 118).
  // 0.01 (fixed before session 15) is kept: the best of the three on the two-grid pairs.
  double min_step_fraction = kFfdMinStepFraction;
  double sampling = 1;           // fraction (0,1] of mask voxels used (deterministic subsample)
  std::size_t max_samples = 262144;  // per level cap on samples (deterministic subsample); 0 = all
  // A second per-level cap: this many samples per control point of the level's lattice (0: none).
  // The coarse lattices have few control points but, on fine images, as many samples as the fine
  // ones: at 0.684 x 0.684 x 2.5 mm the 13.7 mm level has 63 samples per point and 40 % of the CPU.
  // Measured there (seed 1, docs/register.md session 8; mono ; multi mm, CPU s): off 0.101 ; 0.214,
  // 10.4 ; 9.7 — 32: 0.105 ; 0.227, 7.2 ; 7.4 — 16: 0.102 ; 0.272 — 8 (with 1M samples at the
  // finest level): the multimodal coarse level fails (1.98 mm). Off by default; 32 in the quick preset
  // (FfdPreset, with the edge weight 1 that keeps the edges a thin draw would lose); below ~32 the
  // multimodal joint histogram is too sparse.
  double max_samples_per_control_point = 0;
  // Where a level is subsampled (a cap or sampling < 1), the draw favours edges: voxel v is kept
  // with probability ∝ 1 + W·|∇F(v)| / mean |∇F| (at most 1); 0 = the uniform draw of sessions 1–9.
  // A mixture of uniform and gradient-magnitude sampling (Sabuncu & Ramadge 2004; Oreshkin & Arbel
  // 2010): flat regions add noise to the gradient, not information. Medians over phantom seeds
  // (docs/register.md session 10; mono ; multi mm, CPU unchanged), W = 0 → 0.3 → 1: same-grid 2 mm
  // 0.203 → 0.191 → 0.190 ; 0.304 → 0.278 → 0.267, 1.368 mm 0.110 → 0.098 → 0.091 ; 0.219 → 0.195
  // → 0.183; moving grid half a voxel off, 2 mm multimodal 0.436 → 0.433 → 0.477. 0.3: better than
  // the uniform draw on every pair measured; 1 gains more on same-grid pairs, loses on that one.
  double sample_gradient_weight = 0.3;
  double clip_low_percentile = 1, clip_high_percentile = 99;  // intensity outlier clipping
  int min_level_size = 16;       // an image axis stops halving below this many voxels
  bool correct_folding = true;   // after each level, remove det J ≤ jacobian_floor
  double jacobian_floor = 0.02;  // target minimum det J of the folding correction
  // Image pyramid levels (session 5), decoupled from the lattice levels: the images are halved
  // image_levels − 1 times, and the coarsest levels − image_levels lattice levels all run on the
  // coarsest image of that pyramid (e.g. levels 3, image_levels 2: the 40 mm lattice on the
  // 4 x 4 x 5 mm image instead of the 8 x 8 x 5 mm one). ≤ 0 or ≥ levels: one image level per
  // lattice level (the default). Measured on the analytic phantom pairs, seeds 1-5 (docs/register.md,
  // session 5): 2 of 3 takes the mono-modal median from 0.203 to 0.164 mm and the multi-modal one
  // from 0.304 to 0.294 mm at ~+0.4 s CPU, but the multi / mono ratio from 1.48 to 1.79: off by default.
  int image_levels = 0;
  // Sub-voxel jitter of the fixed samples (session 5), in voxels: each sample sits at a fixed
  // pseudo-random offset, uniform in ±sample_jitter per axis (deterministic; the same on every
  // run and thread count), with the fixed image's cubic B-spline value there; its displacement is
  // that of its voxel centre (error |∇u|·offset, zero-mean). 0 (default): voxel centres. Why: when
  // both images share a grid, every sample sits on a moving voxel centre at identity, and
  // off-grid sampling averages the moving image's noise, which NMI rewards (a field that moves
  // samples off the grid sharpens the histogram); jittered samples are off-grid whatever the
  // field. Measured on the analytic phantom pairs, seeds 1-5 (docs/register.md, session 5):
  // 0.5 takes the mono-modal RMSE from 0.179-0.214 to 0.146-0.178 mm but the multi-modal one from
  // 0.274-0.321 to 0.42-0.49 mm (interpolating the fixed image mixes tissues that the second
  // contrast does not map linearly): off by default.
  double sample_jitter = 0;
  // Gaussian smoothing of both images before the pyramid (reg/image/smooth.hpp; after the intensity
  // clipping, non-finite voxels left out). smoothing_mm ≥ 0: σ in mm along every axis of both;
  // otherwise smoothing_voxels ≥ 0: σ = that fraction of each image's own voxel along each of its
  // axes; both < 0: automatic (ffd_resolve_smoothing). Why (session 15): the fixed samples sit on
  // the fixed grid while the moving image is read by cubic interpolation, whose blur of an edge
  // depends on the sample's sub-voxel phase along each axis; where the grids differ the metric then
  // prefers the phases whose blur matches, not the truth. Smoothing both images by about half a
  // voxel makes that phase-dependent part small against the blur they share (the fixed image alone
  // would add a blur mismatch: an offset-grid identity pair then gets a 0.14 mm spurious field, both
  // alike keep it at 0.006). docs/register.md, session 15. Since session 16 the same on one grid
  // for a pair of one contrast (same_contrast below).
  double smoothing_mm = -1;
  double smoothing_voxels = -1;
  // Whether the pair shares a contrast (the moving intensity a monotone function of the fixed one),
  // for the automatic smoothing on one grid: Auto measures it at the start (contrast_relation.hpp),
  // Yes / No declare it. Session 16: on one grid, smoothing helps same-contrast pairs (it takes away
  // the reward NMI gives a field for averaging the moving image's noise by interpolation) but costs
  // pairs whose contrasts differ non-monotonically (it mixes tissues that the second contrast does not
  // map along one line).
  FfdSameContrast same_contrast = FfdSameContrast::Auto;
  // The affine stage before the lattice levels (FfdAffineFirst above).
  FfdAffineFirst affine_first = FfdAffineFirst::None;
  // Samples that leave the moving image (session 5b, FfdOverlap above) and, for FixedDomain, the
  // margin in voxels of the level's moving image that a sample must lie inside at the level's start
  // (unset: kFfdOverlapMarginOneGrid on congruent grids, kFfdOverlapMarginTwoGrids otherwise).
  // Measured on the analytic phantom pairs (docs/register.md, session 5b): with the moving image on
  // a grid half a voxel off the fixed one, fixed-domain (margin 3) takes the mono-modal RMSE from
  // 0.60-0.88 to 0.22-0.28 mm and the multi-modal one from 0.46-0.52 to 0.40-0.48 mm (seeds 1-5),
  // and a noise-free identity pair's spurious field from 0.42 to 0.06 mm.
  FfdOverlap overlap = FfdOverlap::Auto;
  std::optional<double> overlap_margin;
  // Session 5: the optimiser (CG default; see FfdOptimiser) and L-BFGS's number of correction pairs.
  FfdOptimiser optimiser = FfdOptimiser::CG;
  int lbfgs_memory = 7;
  // Continuation in the bending weight (session 5; 1 = off): > 1 first minimises every level with
  // this factor × its bending weight, then with the weight itself, from the stiff stage's end (a
  // homotopy from stiff to soft: the path, not the objective, changes). Off by default: on phantom
  // seeds 1-5, 4 took the mono-modal median from 0.203 to 0.180 mm at an unchanged multi-modal
  // median, not the goal's 0.178, at 1.4x the CPU (docs/register.md, session 5).
  double bending_continuation = 1;
  // Session 9: line-search trials along x0 + t·d in closed form when bending is the only penalty
  // (sample displacements u0 + t·ud, the bending energy as the quadratic in t it is; equal to a
  // from-scratch evaluation up to rounding; 0.684 mm phantom: -4 % CPU, the same field to the
  // float bit). false evaluates every trial from scratch: a verification switch, not a trade-off.
  bool closed_form_line_trials = true;
};

// The overlap rule a run applies to this pair at every level: Drop or FixedDomain, and
// FixedDomain's margin in voxels of the level's moving image (0 for Drop). Auto resolves as
// documented at FfdOverlap.
struct FfdOverlapRule {
  FfdOverlap mode = FfdOverlap::FixedDomain;
  double margin_voxels = kFfdOverlapMarginTwoGrids;
  bool congruent_grids = false;  // the pair lies on one grid (Geometry::congruent)
};
FfdOverlapRule ffd_resolve_overlap(const FfdParams& p, const Geometry& fixed, const Geometry& moving);

// Both images' smoothing (FfdParams::smoothing_mm / smoothing_voxels), σ in mm per grid axis of
// each image: given values as given; automatic: kFfdAutoSmoothingVoxels of each image's voxel along
// each axis on two grids, and on one grid (where at u = 0 every sample sits on a moving voxel
// centre) for a pair of one contrast; none for one-grid pairs whose contrasts differ.
// `same_contrast`: the measured relation's verdict (contrast_relation.hpp; read on one grid only,
// and overridden by FfdParams::same_contrast Yes / No). `rule` names why.
// Measured (docs/register.md, sessions 15-16): two grids, every metric; one grid, NMI on the
// mono-modal phantom pairs, seeds 1-5: 0.085 -> 0.068 mm at 0.684 mm, 0.093 -> 0.080 at 1.368 mm,
// 0.202 -> 0.191 at 2 mm; the multimodal one-grid pairs lose with it (0.198 -> 0.23 at 0.684 mm).
inline constexpr double kFfdAutoSmoothingVoxels = 0.5;
struct FfdSmoothing {
  Eigen::Vector3d fixed_mm = Eigen::Vector3d::Zero(), moving_mm = Eigen::Vector3d::Zero();
  std::string rule;
};
FfdSmoothing ffd_resolve_smoothing(const FfdParams& p, const Geometry& fixed, const Geometry& moving,
                                   bool same_contrast = false);
// The parameters of FfdParams::affine_first's stage for this fixed image: the FFD's metric, bins,
// interpolation and clipping, and its smoothing (ffd_resolve_smoothing's, which run() passes);
// rigid for FfdAffineFirst::Rigid; sampling so that the finest level has at most
// kFfdAffineFirstMaxSamples of the fixed image's voxels (all below that).
AffineParams ffd_affine_first_params(const FfdParams& p, const Geometry& fixed, const FfdSmoothing& smoothing = {});
// Whether ffd_resolve_smoothing reads the contrast relation for this pair (automatic, one grid, and
// FfdParams::same_contrast Auto): only then does a run measure it.
bool ffd_smoothing_needs_contrast_test(const FfdParams& p, const Geometry& fixed, const Geometry& moving);

// Named settings along the speed-accuracy trade (session 11; docs/register.md). Default: FfdParams{}.
// Quick: the coarse levels capped at 32 samples per control point, the edge-favouring draw at weight 1
// (it keeps the edges the thinner sample sets would lose), and the automatic spacing at least 2 of the
// coarsest voxel axis. Measured on the analytic phantom pairs against the default (medians over
// seeds; mono ; multi mm, CPU): 0.684 x 0.684 x 2.5 mm (seeds 1-5) 0.089 ; 0.197 -> 0.090 ; 0.185 mm
// (multi better on 3 seeds, worse on 2) at 40 % / 30 % less CPU; 1.368 mm (seeds 1-5) 0.098 ; 0.195 -> 0.096 ; 0.194 mm at 26 % less CPU; 2 mm
// (seeds 1-5; the caps hardly bind under ~0.5M voxels) no faster, 0.191 ; 0.278 -> 0.192 ; 0.293 mm,
// and on the moving grid half a voxel off 0.213 ; 0.433 -> 0.205 ; 0.453 mm: a setting for images of
// a million voxels and more. Below 32 samples per control point the multimodal coarse level fails
// (16 at 0.684 mm: 1.5-1.8 mm on 2 of 3 seeds).
// Auto (reg-ffd's default since session 14): Quick for a fixed image of at least
// kFfdQuickPresetMinVoxels voxels, Default below, where the caps hardly bind. Measured with session
// 13's overlap rule (seeds 1-5, docs/register.md session 14): the phantom pairs at 1.368 mm are 1.05M
// voxels, at 0.684 mm 4.2M (both: quick), at 2 mm 0.49M (default).
enum class FfdPreset { Default, Quick, Auto };
inline constexpr std::size_t kFfdQuickPresetMinVoxels = 1'000'000;
const char* ffd_preset_name(FfdPreset p);
FfdPreset parse_ffd_preset(const std::string& name);  // "default" | "quick" | "auto"; throws reg::Error otherwise
// Auto resolved against the fixed image's grid (Default or Quick); the others unchanged.
FfdPreset ffd_resolve_preset(FfdPreset preset, const Geometry& fixed);
// The FfdParams of a resolved preset (Default: FfdParams{}); Auto throws (resolve it first).
FfdParams ffd_preset_params(FfdPreset preset);

struct FfdResult {
  BSplineTransform transform;
  Report report;                 // details: per level metric, iterations, time; Jacobian min, folded fraction
};

// Whether run() normalises the data term (normalise_metric).
bool ffd_normalises_metric(const FfdParams& p);
// The bending weight run() uses: p.bending, or the metric's default when p.bending < 0.
double ffd_bending_weight(const FfdParams& p);
// The coarsest level's bending weight run() uses: p.bending_coarsest, or the default when < 0.
double ffd_bending_coarsest_weight(const FfdParams& p);
// The final control-point spacing run() uses for this fixed image (mm): p.spacing_mm, or the
// automatic one when it is 0: min(10, max(5 x the finest voxel axis, spacing_floor_coarsest_voxels x
// the coarsest)).
double ffd_final_spacing(const FfdParams& p, const Geometry& fixed);
// The sample cap of a level whose lattice has this many control points: max_samples (0: none),
// and max_samples_per_control_point x control_points (at least 16) where that is set and smaller.
// The samples are a deterministic hash draw of fraction cap / candidates: about the cap (within
// ~1 % for caps of thousands, the binomial spread).
std::size_t ffd_level_sample_cap(const FfdParams& p, std::size_t control_points);
// The bending energy run() penalises (Rueckert et al. 1999, at the lattice nodes): the mean over
// the interior nodes of Σ_ij |∂²u/∂s_i∂s_j|² (s in mm along the lattice axes, each cross term
// counted twice), in mm⁻². With `gradient`, adds ∂E/∂d_n (per coefficient, mm⁻³) to it (resized
// to the lattice when it has another size).
double ffd_bending_energy(const BSplineTransform& transform, std::vector<Eigen::Vector3d>* gradient = nullptr);
// The finest level's tolerance run() uses: p.finest_tolerance, or the metric's default when < 0.
double ffd_finest_tolerance(const FfdParams& p);

class FfdRegistration {
 public:
  explicit FfdRegistration(FfdParams params = {});
  // Initial transform (fixed → moving), e.g. an affine from reg-affine or an FE warp T_m.
  FfdRegistration& initial(TransformPtr t);
  FfdRegistration& initial(const Transform& t);   // kept by reference: must outlive run()
  // Only fixed voxels where the mask is non-zero drive the registration (any grid; sampled
  // nearest). Throws in run() when the mask selects no voxel.
  FfdRegistration& fixed_mask(const Mask& m);
  const FfdParams& params() const { return params_; }

  // fixed, moving: scalar images (any grids). Throws reg::Error for constant images, an empty
  // mask, images that do not overlap under the initial transform, or invalid parameters.
  FfdResult run(const ImageF& fixed, const ImageF& moving, Progress& progress) const;

 private:
  FfdParams params_;
  TransformPtr initial_;
  std::optional<Mask> mask_;
};

// Determinant of J_T on the voxel centres of `grid` (analytic B-spline derivatives).
ImageF ffd_jacobian_determinant(const BSplineTransform& t, const Geometry& grid);

}  // namespace reg
