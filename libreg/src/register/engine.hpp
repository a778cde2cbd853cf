#pragma once
// Internal machinery shared by the intensity registrations (affine, FFD): intensity
// preprocessing, image pyramids, per-axis B-spline tables with separable synthesis/analysis,
// similarity metrics with analytic gradients, and the optimisers (Polak–Ribière conjugate gradient, L-BFGS).
// Not installed; used by src/register/*.cpp only.
#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "reg/image/image.hpp"
#include "reg/register/similarity_metric.hpp"

namespace reg::detail {

// Samples are split into this many fixed chunks, each with its own accumulators, merged in
// chunk order: sums do not depend on the thread count (bit-identical for any --threads).
constexpr int kChunks = 64;

using MetricKind = SimilarityMetric;

// Deterministic pseudo-random value in [0,1) for a voxel index (splitmix64): the subsampling
// of fixed voxels, identical on every run and thread count.
double voxel_hash(std::uint64_t i);

// ---- intensity preprocessing ---------------------------------------------------------------
struct IntensityRange {
  double lo = 0, hi = 1;
};
// Percentile range (p in [0,100]) of the voxels (inside `mask` when given). Throws naming
// `what` when the image (in the mask) is constant or the mask is empty.
IntensityRange percentile_range(const ImageF& image, const Mask* mask, double p_lo, double p_hi, const std::string& what);
// (v − lo)/(hi − lo) · scale + offset, clipped to [offset, offset + scale]; NaN stays NaN.
ImageF rescale(const ImageF& image, IntensityRange r, double scale, double offset);

// ---- pyramid --------------------------------------------------------------------------------
// Halves each axis that has ≥ 2·min_size voxels and is not much coarser than the finest axis
// (so 0.684 x 0.684 x 2.5 mm voxels first become near-isotropic). Smoothing [1 3 3 1]/8.
std::array<bool, 3> axes_to_halve(const Geometry& g, int min_size);
ImageF downsample(const ImageF& image, std::array<bool, 3> halve);
Geometry downsample_geometry(const Geometry& g, std::array<bool, 3> halve);
// Image pyramid, finest last; level count may be smaller than requested for small images.
std::vector<ImageF> pyramid(const ImageF& image, int levels, int min_size);
// The mask resampled (nearest) onto grid g; all ones when mask is null.
Mask mask_on(const Mask* mask, const Geometry& g);

// ---- B-spline tables ----------------------------------------------------------------------
// For each voxel along one image axis: the 4 lattice nodes carrying weight and the weights
// (value and derivative per mm along the axis). Out-of-lattice nodes get weight 0.
struct AxisTable {
  int nodes = 0;
  std::vector<std::array<int, 4>> node;
  std::vector<std::array<double, 4>> w, dw;
};
struct LatticeTables {
  std::array<int, 3> image_size{}, lattice_size{};
  AxisTable axis[3];
};
// image and lattice must share their direction (the lattice is built along the image axes).
LatticeTables make_tables(const Geometry& image, const Geometry& lattice);
// dense(v) = Σ_n B_n(v) c_n where B uses w (order 0) or dw (order 1) on each axis.
void synthesize(const LatticeTables& t, const std::vector<Eigen::Vector3d>& coeffs, std::array<int, 3> order,
                std::vector<Eigen::Vector3d>& dense);
// The adjoint: coeffs(n) = Σ_v B_n(v) dense(v). Deterministic (no atomics).
void analyze(const LatticeTables& t, const std::vector<Eigen::Vector3d>& dense, std::array<int, 3> order,
             std::vector<Eigen::Vector3d>& coeffs);
// synthesize() at the listed voxels (linear indices of the image grid) only: out[s] = dense(voxels[s]),
// bit-identical to synthesize's values, without the dense image.
void synthesize_at(const LatticeTables& t, const std::vector<Eigen::Vector3d>& coeffs, std::array<int, 3> order,
                   const std::vector<int>& voxels, std::vector<Eigen::Vector3d>& out);
// f(v, G) for every voxel v (linear index) of the image grid, G's columns the field's derivatives along
// the lattice axes (per mm): column d = synthesize() with order e_d at v, bit-identical, without the
// three dense images. f is called from several threads at once (distinct v).
void for_each_jacobian(const LatticeTables& t, const std::vector<Eigen::Vector3d>& coeffs,
                       const std::function<void(std::ptrdiff_t, const Eigen::Matrix3d&)>& f);
// f(v, u) for every voxel v (linear index) of the image grid, u = synthesize() with order 0 at v,
// bit-identical, without the dense image. f is called from several threads at once (distinct v).
void for_each_value(const LatticeTables& t, const std::vector<Eigen::Vector3d>& coeffs,
                    const std::function<void(std::ptrdiff_t, const Eigen::Vector3d&)>& f);
// analyze() of the dense image that is values[s] at voxels[s] and zero elsewhere, bit-identical to it
// (the zero terms change no sum). voxels must be strictly ascending; returns false (c untouched) if not.
bool analyze_at(const LatticeTables& t, const std::vector<int>& voxels, const std::vector<Eigen::Vector3d>& values,
                std::array<int, 3> order, std::vector<Eigen::Vector3d>& coeffs);

// ---- metric -------------------------------------------------------------------------------
// Fixed samples of one pyramid level and the moving image they are compared with.
struct SampleSet {
  Geometry fixed_geometry;
  std::vector<int> voxel;            // linear index of each sample in the fixed level grid
  std::vector<float> fixed;          // fixed intensity of each sample (bin units for NMI)
  // Linear: the level moving image (bin units for NMI). Cubic: its cubic B-spline coefficients
  // (non-finite voxels set to 0 first; `moving_bad` marks where they would take part).
  ImageF moving;
  MovingInterpolation interpolation = MovingInterpolation::Linear;
  // Cubic only, empty when every moving voxel is finite: 1 at voxel i when a non-finite voxel
  // lies within i−2 … i+2 along every axis (the support of a sample with floor index i).
  std::vector<unsigned char> moving_bad;
  Eigen::Matrix3d world_to_index;    // moving: index = world_to_index · (world − moving origin)
  Eigen::Vector3d moving_origin;
  // false: a sample more than half a voxel outside the moving image is excluded. true: the moving
  // image is extended by its border value everywhere (positions clamped to the image, zero
  // gradient across the border): no sample is excluded for its position (FfdOverlap::FixedDomain).
  bool extend_border = false;
};

struct MetricResult {
  double value = 0;          // energy to MINIMISE (−NMI, SSD, −NCC)
  double similarity = 0;     // NMI, SSD or NCC itself
  std::size_t valid = 0;     // samples that fell inside the moving image
};

class Metric {
 public:
  Metric(MetricKind kind, int bins) : kind_(kind), bins_(bins) {}
  // positions: moving continuous index per sample. With `gradient`, fills dE/d(index) per
  // sample (zero for excluded samples). Not for concurrent use of one Metric (scratch buffers).
  // NMI with `gradient` and `joint`: *joint is the integer joint histogram (last_joint()) of an
  // earlier evaluation at the same positions, reused instead of accumulated again (the result is
  // bit-identical; only the moving image's gradient and the gradient pass are computed).
  MetricResult evaluate(const SampleSet& s, const std::vector<Eigen::Vector3f>& positions,
                        std::vector<Eigen::Vector3f>* gradient, const std::vector<std::int64_t>* joint = nullptr) const;
  // NMI: the integer joint histogram of the last evaluation (empty for SSD / NCC).
  const std::vector<std::int64_t>& last_joint() const { return joint_; }
  MetricKind kind() const { return kind_; }
  int bins() const { return bins_; }

 private:
  MetricKind kind_;
  int bins_;
  // Per-sample scratch reused between evaluations: a Metric serves one registration at a time.
  mutable std::vector<float> mval_;
  mutable std::vector<Eigen::Vector3f> mgrad_;
  mutable std::vector<unsigned char> ok_;
  mutable std::vector<std::int64_t> hist_, joint_;
};

// ---- the set-up shared by the affine and FFD registrations ---------------------------------
struct PairSetup {
  SimilarityMetric metric = SimilarityMetric::NMI;
  int bins = 64;
  double clip_low_percentile = 1, clip_high_percentile = 99;
  int levels = 3;
  int min_level_size = 16;
  double sampling = 1;
  MovingInterpolation interpolation = MovingInterpolation::Cubic;
  // Gaussian σ (mm per grid axis) of each image after clipping (FFD; zero: none).
  Eigen::Vector3d smoothing_fixed_mm = Eigen::Vector3d::Zero(), smoothing_moving_mm = Eigen::Vector3d::Zero();
  // The shared knobs of a registration's parameters (AffineParams, FfdParams).
  template <class Params>
  static PairSetup from(const Params& p) {
    return {p.metric, p.bins, p.clip_low_percentile, p.clip_high_percentile, p.levels, p.min_level_size, p.sampling,
            p.interpolation};
  }
};
struct PreparedPair {
  std::optional<Mask> mask;            // the fixed mask on the fixed grid, when one was given
  std::vector<ImageF> fixed, moving;   // pyramids of the metric's intensities, finest last
  Metric metric{SimilarityMetric::NMI, 64};
  MovingInterpolation interpolation = MovingInterpolation::Cubic;
  int levels = 1;                      // may be fewer than asked for small images
  const Mask* mask_ptr() const { return mask ? &*mask : nullptr; }
};
// Validates the set-up (errors prefixed with `who`), resamples the mask onto the fixed grid
// (refusing an empty one), clips intensities at the percentiles (fixed: inside the mask) —
// refusing constant images — and rescales them for the metric: NMI to histogram bin units
// [0, bins−1] each; SSD/NCC both in units of the fixed image's clipped range (the moving image
// clipped at its own percentiles first). Then builds both pyramids and the metric.
PreparedPair prepare_pair(const ImageF& fixed, const ImageF& moving, const Mask* mask, const PairSetup& s,
                          const std::string& who);
// The fixed samples of one pyramid level: voxels inside level_mask with a finite value, a
// deterministic hash subsample of `fraction` of them; `world` (optional) gets their positions.
// The moving level is stored for `interpolation` (cubic: prefiltered, see SampleSet).
// gradient_weight W > 0 (with fraction < 1): voxel v is kept with probability
// min(1, fraction · (1 + W·g_v/ḡ) / (1 + W)), where g_v is |∇F| at v (central differences, per mm)
// and ḡ its mean over the candidates: a mixture of uniform and gradient-magnitude sampling
// (Sabuncu & Ramadge 2004; Oreshkin & Arbel 2010). The expected count is at most fraction of the
// candidates (less by what the edge voxels clipped at 1 would exceed). W = 0 is the uniform draw.
SampleSet make_samples(const ImageF& fixed_level, const ImageF& moving_level, const Mask& level_mask, double fraction,
                       MovingInterpolation interpolation, std::vector<Eigen::Vector3d>* world = nullptr,
                       double gradient_weight = 0);
// The acceptance probability per voxel of make_samples' gradient-weighted draw (empty when it is
// uniform: gradient_weight 0, fraction ≥ 1, or a fixed image without gradient in the mask).
std::vector<float> gradient_sampling_density(const ImageF& fixed_level, const Mask& level_mask, double fraction,
                                             double gradient_weight);
// The cubic B-spline coefficient image of `moving` and the non-finite support flags (empty when
// every voxel is finite), as make_samples stores them.
void cubic_moving(const ImageF& moving, ImageF& coefficients, std::vector<unsigned char>& bad);

// ---- optimiser ----------------------------------------------------------------------------
struct CgParams;
struct CgResult;

// ---- the per-level steps shared by the affine and FFD registrations -----------------------
// Level l's samples: the mask on the level grid, a deterministic subsample of `sampling` of its
// voxels (capped at max_samples when > 0), their world positions when asked. Throws (prefixed
// with `who`) when fewer than 16 samples remain.
SampleSet level_samples(const PreparedPair& pair, int l, double sampling, std::size_t max_samples,
                        const std::string& who, std::vector<Eigen::Vector3d>* world = nullptr,
                        double gradient_weight = 0);
// Sub-voxel jitter of the fixed samples (FfdParams::sample_jitter): each sample moves by a
// deterministic pseudo-random offset, uniform in ±amplitude voxels per axis (hashed from its
// voxel and `salt`: the same on every run and thread count), and takes the fixed image's cubic
// B-spline value there (`fixed_level`: the level image in the metric's units). Returns the offsets
// (index units, per sample); a sample whose offset position leaves the image or whose spline
// support touches a non-finite voxel keeps offset 0 and its voxel value.
std::vector<Eigen::Vector3d> jitter_samples(SampleSet& S, const ImageF& fixed_level, double amplitude, std::uint64_t salt);
// Throws (prefixed with `who`) when the metric at a level's start found no overlap.
void require_overlap(const MetricResult& start, std::size_t samples, const std::string& who);
// The report entries of a level that both registrations write: level, grid, samples, the CG
// outcome (iterations, evaluations, converged, gradient_norm) and the metric (`similarity`_before
// / _after) and energy before / after, seconds.
nlohmann::json level_report(int l, const ImageF& level, std::size_t samples, const CgResult& cr,
                            const std::string& similarity, double s0, double s1, double e0, double e1, double seconds);

struct CgParams {
  int max_iterations = 100;
  double max_step = 1;        // mm: first and largest step along the normalised direction
  double min_step = 0.01;     // mm: stop when the line search cannot improve with this
  double tolerance = 1e-5;    // stop when the relative energy decrease stays below this
  int block = 3;              // direction normalised by its largest block (node) length
  bool stop_at_bracket = true;  // end the line search at the first failure after a success
  // Trials per CG line search (the FFD: more where its smallest step is below the default's).
  int max_line_evaluations = 12;
};
struct CgResult {
  int iterations = 0;
  int evaluations = 0;
  bool converged = false;
  // Why the minimiser stopped: "relative decrease" (below the tolerance three times in a row), "no
  // descent" (the steepest descent gains nothing at the smallest step), "zero gradient" (all three:
  // converged), "iteration cap" or "non-finite energy" (not converged); the FFD's levels also
  // "no iterations asked" (max_iterations 0).
  std::string stop_reason = "iteration cap";
  double value = 0;
  double gradient_norm = 0;   // largest block (node) length of the gradient at the end
};
// An objective's restriction to a line, for the minimisers' line searches: begin(x0, d) once per
// search direction, then value(t) = f(x0 + t·d) (equal up to rounding) for each trial step t. An
// energy that is cheap along a line (sample displacements linear in t, a quadratic penalty in
// closed form) skips its from-scratch passes there; empty: every trial calls value(x0 + t·d).
struct LineFunction {
  std::function<void(const std::vector<double>& x0, const std::vector<double>& d)> begin;
  std::function<double(double t)> value;
  explicit operator bool() const { return begin && value; }
};
// CG settings of a level: steps in mm of the level's coarsest voxel size.
CgParams level_cg(const ImageF& level, int max_iterations, double max_step_voxels, double min_step_fraction,
                  double tolerance, int block);
// Minimises f over x by Polak–Ribière CG with a NiftyReg-style line search (grow ×1.1 on
// success, halve on failure, ≤ p.max_line_evaluations per iteration). value_grad(x, g) returns f and
// fills g; value(x) returns f only. after_step(iteration, f) may be used for progress. `line`
// (optional) evaluates the trials instead of value(); the gradient is taken at x0 + t·d as computed
// here (the same bits as a trial's point, so an energy may reuse that trial's work).
CgResult minimise_cg(std::vector<double>& x, const std::function<double(const std::vector<double>&)>& value,
                     const std::function<double(const std::vector<double>&, std::vector<double>&)>& value_grad,
                     const CgParams& p, const std::function<void(int, double)>& after_step = {},
                     const LineFunction& line = {});

// Minimises f by limited-memory BFGS (Nocedal 1980; Nocedal & Wright 2006, Alg. 7.4: two-loop
// recursion with H0 = sᵀy / yᵀy) with a backtracking Armijo line search (c1 = 1e-4; safeguarded
// quadratic/cubic interpolation, each new step within [0.1, 0.5] of the last). Same step scaling as
// minimise_cg: every direction is capped so that its largest block (node) moves at most p.max_step
// (mm) at the unit step; the first direction (and every restart) is the steepest descent scaled to
// that length. `memory` correction pairs; a pair with sᵀy ≤ 1e-12·|s||y| (no positive curvature)
// is skipped. Stops converged when the relative energy decrease stays below p.tolerance for 3
// iterations, when the gradient vanishes, or when a steepest-descent step of p.min_step cannot
// decrease f; not converged at p.max_iterations or a non-finite value. Sequential vector
// arithmetic only: the result is as thread-independent as value / value_grad.
CgResult minimise_lbfgs(std::vector<double>& x, const std::function<double(const std::vector<double>&)>& value,
                        const std::function<double(const std::vector<double>&, std::vector<double>&)>& value_grad,
                        const CgParams& p, int memory, const std::function<void(int, double)>& after_step = {},
                        const LineFunction& line = {});

}  // namespace reg::detail
