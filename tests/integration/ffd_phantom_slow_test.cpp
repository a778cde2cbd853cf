// Acceptance of the intensity registrations on the digital breast phantom (issue 4, seed 000
// §2.3 verification protocol): a known smooth prone→supine-like warp applied to the prone
// phantom is recovered by the FFD (mono-modal and in a second, non-monotonic contrast), and
// a known 12-parameter affine by the affine registration. Phantom at 2 x 2 x 2.5 mm voxels to
// keep the whole file within a couple of minutes on two shared cores.
//
// The pair (as tests/bench/ffd.sh): rendered analytically, like two acquisitions — the fixed
// image is the phantom's anatomy sampled at φ⁻¹ per partial-volume sub-sample with its own
// noise realisation (WarpRender::Analytic), the multi-modal moving image the prone anatomy in
// the contrast g(v) = (v − 450)²/200 applied per sub-sample before the partial-volume average and
// its own noise. The session-3 pair (fixed = the noisy prone image resampled by cubic B-spline:
// the truth is an exact mono-modal optimum; moving = g of the rendered noisy image) is measured
// by tests/bench/ffd.sh (rows *-resample; 0.086 / 0.167 mm with these defaults).
// Both FFD runs use FfdParams{} = the reg-ffd defaults the bench runs (data-term normalisation
// off: session 4b measured it no better over phantom seeds 1-5, docs/register.md).
#include <gtest/gtest.h>

#include <cmath>

#include "reg/image/interpolate.hpp"
#include "reg/phantom/breast_phantom.hpp"
#include "reg/phantom/known_warp.hpp"
#include "reg/register/affine_registration.hpp"
#include "reg/register/ffd_registration.hpp"

using namespace reg;

namespace {

bool breast_label(short l) {
  return l == phantom_label::kFat || l == phantom_label::kFibroglandular || l == phantom_label::kTumour;
}

double remap(double v) { return (v - 450.0) * (v - 450.0) / 200.0; }   // non-monotonic second contrast

struct Fixture {
  BreastPhantom phantom;
  WarpedPhantom warped;      // analytic render (the acceptance pair)
  ImageF second_contrast;    // the prone anatomy in contrast g, own noise
  Fixture() {
    BreastPhantomParams pp;
    pp.voxel_size_mm = {2.0, 2.0, 2.5};
    phantom = generate_breast_phantom(pp, null_progress());
    KnownWarpParams wp;
    wp.amplitude_mm = 10;
    const BreastPhantomModel model(phantom.params);
    WarpRenderOptions ro;
    ro.render = WarpRender::Analytic;
    warped = apply_known_warp(phantom, KnownWarp::for_phantom(model, wp), null_progress(), ro);
    PhantomRenderOptions mo;
    mo.contrast = remap;
    mo.noise_stream = 2;   // fixed: stream 1, mono-modal moving (the prone image): 0
    second_contrast = render_phantom_image(model, phantom.image.geometry, mo, null_progress());
  }
};

const Fixture& fixture() {
  static const Fixture f;
  return f;
}

struct FieldError {
  double rmse = 0, max = 0, before = 0;
};

FieldError breast_error(const BSplineTransform& t, const WarpedPhantom& w) {
  const DisplacementField u = t.rasterise(w.image.geometry);
  FieldError e;
  double ss = 0, s0 = 0;
  std::size_t n = 0;
  for (std::size_t i = 0; i < u.voxels.size(); ++i) {
    if (!breast_label(w.labels.voxels[i])) continue;
    const double d = (u.voxels[i] - w.u_true.voxels[i]).cast<double>().norm();
    ss += d * d;
    s0 += w.u_true.voxels[i].cast<double>().squaredNorm();
    e.max = std::max(e.max, d);
    ++n;
  }
  e.rmse = std::sqrt(ss / n);
  e.before = std::sqrt(s0 / n);
  return e;
}

double mono_rmse = -1;

// The prone phantom at in-plane voxel `voxel_mm` (2.5 mm slices) and its analytic render under the
// known warp of 10 mm (and a motion of the field of view's borders, KnownWarpParams::border_motion_mm):
// the fixed image of the sessions-15 to 17 tests.
struct WarpedPair {
  BreastPhantom phantom;
  BreastPhantomModel model;
  WarpedPhantom warped;
  static BreastPhantom prone(double voxel_mm) {
    BreastPhantomParams pp;
    pp.voxel_size_mm = {voxel_mm, voxel_mm, 2.5};
    return generate_breast_phantom(pp, null_progress());
  }
  static WarpedPhantom warp(const BreastPhantom& phantom, const BreastPhantomModel& model, double border_motion_mm) {
    KnownWarpParams wp;
    wp.amplitude_mm = 10;
    wp.border_motion_mm = border_motion_mm;
    WarpRenderOptions ro;
    ro.render = WarpRender::Analytic;
    return apply_known_warp(phantom, KnownWarp::for_phantom(model, wp), null_progress(), ro);
  }
  explicit WarpedPair(double voxel_mm, double border_motion_mm = 0)
      : phantom(prone(voxel_mm)), model(phantom.params), warped(warp(phantom, model, border_motion_mm)) {}
};

}  // namespace

TEST(FfdPhantom, RecoversTheKnownWarpInsideTheBreast) {
  const auto& f = fixture();
  const auto r = FfdRegistration().run(f.warped.image, f.phantom.image, null_progress());
  const FieldError e = breast_error(r.transform, f.warped);
  mono_rmse = e.rmse;
  std::printf("mono-modal: RMSE %.3f mm (max %.3f, before %.3f) in %.1f s, det J min %.3f\n", e.rmse, e.max, e.before,
              r.report.seconds, r.report.details["jacobian_min"].get<double>());
  EXPECT_LE(e.rmse, 0.3);   // issue 4's acceptance
  // Regression guard: measured 0.195 mm (phantom seeds 2-5: 0.191, 0.144, 0.199, 0.169) since
  // session 16 smooths a one-grid pair of one contrast; 0.185 mm (seeds 2-5: 0.202, 0.187, 0.215,
  // 0.212) unsmoothed with session 14's NMI bending 600; 0.248 mm with 300 and session 13's overlap
  // rule (docs/register.md).
  EXPECT_LE(e.rmse, 0.21);
  EXPECT_GT(r.report.details["jacobian_min"].get<double>(), 0);
  EXPECT_EQ(r.report.details["folded_fraction"].get<double>(), 0);
}

// Many bins (session 9): 128 at every level stalled the coarse levels on this pair (1.99 mm, reported
// converged); with the coarse levels at coarse_bins (64) it recovers like the default (measured
// 0.230 mm before session 13, 0.220 mm with its overlap rule, 0.213 with session 14's bending 600;
// 256 bins: 0.218 before).
TEST(FfdPhantom, ManyBinsAtTheFinestLevelStillRecoverTheWarp) {
  const auto& f = fixture();
  FfdParams p;
  p.bins = 128;
  const auto r = FfdRegistration(p).run(f.warped.image, f.phantom.image, null_progress());
  const FieldError e = breast_error(r.transform, f.warped);
  std::printf("mono-modal, 128 bins: RMSE %.3f mm\n", e.rmse);
  EXPECT_LE(e.rmse, 0.3);
  EXPECT_EQ(r.report.details["levels"][0]["bins"], 64);
}

// The quick preset (session 11) on the acceptance pair: at 2 mm its caps hardly bind, so it must
// recover the warp like the default (measured 0.203 mm; 0.239 with session 13's bending 300;
// docs/register.md).
TEST(FfdPhantom, QuickPresetRecoversTheKnownWarp) {
  const auto& f = fixture();
  const auto r = FfdRegistration(ffd_preset_params(FfdPreset::Quick)).run(f.warped.image, f.phantom.image, null_progress());
  const FieldError e = breast_error(r.transform, f.warped);
  std::printf("mono-modal, quick preset: RMSE %.3f mm in %.1f s\n", e.rmse, r.report.seconds);
  EXPECT_LE(e.rmse, 0.3);
  EXPECT_EQ(r.report.details["max_samples_per_control_point"].get<double>(), 32);
  EXPECT_GT(r.report.details["jacobian_min"].get<double>(), 0);
}

// Issue 4: the multi-modal RMSE within 1.5x of the mono-modal one. Measured (defaults, this
// pair): 0.266 vs 0.195 mm, 1.37x (session 16: the mono-modal run smoothed, the multi-modal one not,
// its contrasts differing; session 14's unsmoothed 0.266 vs 0.185, 1.44x; session 13's bending 300:
// 0.290 vs 0.248, 1.17x); phantom seeds 2-5 (bench-ffd prepare --seed): 1.34x, 1.93x, 1.46x, 1.47x
// (session 14: 1.27x, 1.49x, 1.35x, 1.17x; seed 3's mono-modal run went from 0.187 to 0.144 mm;
// docs/register.md).
TEST(FfdPhantom, MultiModalWithANonMonotonicRemap) {
  const auto& f = fixture();
  const auto r = FfdRegistration().run(f.warped.image, f.second_contrast, null_progress());
  const FieldError e = breast_error(r.transform, f.warped);
  if (mono_rmse <= 0)  // run alone (e.g. --gtest_filter): measure the mono-modal reference here
    mono_rmse = breast_error(FfdRegistration().run(f.warped.image, f.phantom.image, null_progress()).transform, f.warped).rmse;
  std::printf("multi-modal: RMSE %.3f mm (max %.3f) in %.1f s: %.2fx mono-modal\n", e.rmse, e.max, r.report.seconds,
              e.rmse / mono_rmse);
  EXPECT_LE(e.rmse, 0.3);
  EXPECT_LE(e.rmse / mono_rmse, 1.5);   // issue 4's acceptance
  EXPECT_GT(r.report.details["jacobian_min"].get<double>(), 0);
  EXPECT_EQ(r.report.details["folded_fraction"].get<double>(), 0);
}

// Two grids (session 15): the 1.368 mm pair with the moving image rendered on a grid half a voxel
// off the fixed one (as tests/bench/ffd.sh's offset rows), registered with NCC. Its automatic
// smoothing of both images (half a voxel per axis: 0.684, 0.684, 1.25 mm) must beat none: measured
// here 0.117 against 0.189 mm (NMI over seeds 1-3 through the tools: 0.111 against 0.145 mm;
// docs/register.md, session 15).
TEST(FfdPhantom, AutomaticSmoothingOfBothImagesHelpsOnTwoGrids) {
  const WarpedPair pair(1.368);
  const BreastPhantom& phantom = pair.phantom;
  const BreastPhantomModel& model = pair.model;
  const WarpedPhantom& warped = pair.warped;
  Geometry g = phantom.image.geometry;
  g.origin += g.direction * (0.5 * g.spacing);
  PhantomRenderOptions mo;
  mo.noise_stream = 0;
  const ImageF moving = render_phantom_image(model, g, mo, null_progress());
  FfdParams p;
  p.metric = SimilarityMetric::NCC;
  const auto smoothed = FfdRegistration(p).run(warped.image, moving, null_progress());
  p.smoothing_mm = 0;
  const auto plain = FfdRegistration(p).run(warped.image, moving, null_progress());
  const double es = breast_error(smoothed.transform, warped).rmse, ep = breast_error(plain.transform, warped).rmse;
  std::printf("two grids, NCC: RMSE %.3f mm with the automatic smoothing, %.3f without\n", es, ep);
  const auto& sigma = smoothed.report.details["smoothing_mm"];
  EXPECT_NEAR(sigma[0].get<double>(), 0.684, 1e-6);
  EXPECT_NEAR(sigma[2].get<double>(), 1.25, 1e-6);
  EXPECT_LT(es, 0.8 * ep);
  EXPECT_LE(es, 0.16);   // regression guard
  EXPECT_GT(smoothed.report.details["jacobian_min"].get<double>(), 0);
}

// One grid (session 16): the phantom's own 0.684 x 0.684 x 2.5 mm voxels, the prone image as the
// moving one, NMI with what reg-ffd runs there (--preset auto: the quick preset's values from a
// million fixed voxels up). The contrast test finds one contrast and the automatic smoothing (0.342,
// 0.342, 1.25 mm) beats none: measured here 0.065 against 0.090 mm (seeds 1-5 through the tools:
// 0.068 against 0.085 mm, every seed better; at 1.368 mm the gain, 0.080 against 0.093, is of the
// order of what a float-rounded voxel size changes on one pair, so it is not asserted there).
TEST(FfdPhantom, AutomaticSmoothingHelpsAPairOfOneContrastOnOneGrid) {
  const WarpedPair pair(0.684);
  const BreastPhantom& phantom = pair.phantom;
  const WarpedPhantom& warped = pair.warped;
  FfdParams q = ffd_preset_params(ffd_resolve_preset(FfdPreset::Auto, warped.image.geometry));
  const auto one = FfdRegistration(q).run(warped.image, phantom.image, null_progress());
  q.same_contrast = FfdSameContrast::No;
  const auto plain = FfdRegistration(q).run(warped.image, phantom.image, null_progress());
  const double e1 = breast_error(one.transform, warped).rmse, e1p = breast_error(plain.transform, warped).rmse;
  std::printf("one grid, 0.684 mm, NMI: RMSE %.3f mm with the automatic smoothing, %.3f without\n", e1, e1p);
  EXPECT_TRUE(one.report.details["contrast_relation"]["monotone"].get<bool>());
  EXPECT_NEAR(one.report.details["smoothing_moving_mm"][0].get<double>(), 0.342, 1e-6);
  EXPECT_NEAR(one.report.details["smoothing_moving_mm"][2].get<double>(), 1.25, 1e-6);
  EXPECT_EQ(plain.report.details["smoothing_mm"], nlohmann::json({0.0, 0.0, 0.0}));
  EXPECT_LT(e1, 0.9 * e1p);
  EXPECT_LE(e1, 0.08);   // regression guard
  EXPECT_GT(one.report.details["jacobian_min"].get<double>(), 0);
}

// Session 17: where the motion reaches the field of view's borders (a 2 mm bump on top of the known
// warp, as bench-ffd prepare --global-bump 2), the lattice levels leave the motion half recovered
// where the images barely constrain it (the tangential motion of the fat band over the chest wall,
// the borders); the affine stage (affine_first) carries it there. Measured through the tools, 2 mm
// seeds 1-3: 0.809 / 0.672 / 0.624 mm -> 0.494 / 0.432 / 0.408 mm (docs/register.md, session 17).
TEST(FfdPhantom, AffineFirstRecoversAMotionThatReachesTheBorders) {
  const WarpedPair pair(2.0, 2.0);
  FfdParams p;
  const auto lattice_only = FfdRegistration(p).run(pair.warped.image, pair.phantom.image, null_progress());
  p.affine_first = FfdAffineFirst::Affine;
  const auto with_affine = FfdRegistration(p).run(pair.warped.image, pair.phantom.image, null_progress());
  const FieldError e0 = breast_error(lattice_only.transform, pair.warped), e1 = breast_error(with_affine.transform, pair.warped);
  std::printf("borders moving, 2 mm, NMI: RMSE %.3f mm with the affine stage, %.3f without (before %.3f)\n", e1.rmse,
              e0.rmse, e0.before);
  EXPECT_LT(e1.rmse, 0.75 * e0.rmse);
  EXPECT_LE(e1.rmse, 0.6);   // regression guard
  EXPECT_EQ(with_affine.report.details["affine"]["model"], "affine");
  EXPECT_GT(with_affine.report.details["jacobian_min"].get<double>(), 0);
}

namespace {
// The affine acceptance pair: the prone phantom image and its copy under a known 12-parameter affine
// about the breast's mound; returns the RMSE over the breast of the registration with `params`.
double affine_rmse(const AffineParams& params, int* iterations, double* seconds) {
  const auto& f = fixture();
  const ImageF& fixed = f.phantom.image;
  const BreastPhantomModel model(f.phantom.params);
  const AffineTransform truth = AffineTransform::from_parameters(
      {0.03, -0.02, 0.04}, {3, -2, 1.5}, {1.03, 0.98, 1.02}, {0.02, -0.01, 0.015}, model.mound_centre());
  // moving(y) = fixed(A⁻¹ y), so fixed(x) = moving(A x).
  const AffineTransform inv = truth.inverse();
  const CubicBSplineInterpolator cubic(fixed);
  ImageF moving(fixed.geometry);
  for (int k = 0; k < fixed.nz(); ++k)
    for (int j = 0; j < fixed.ny(); ++j)
      for (int i = 0; i < fixed.nx(); ++i)
        moving.at(i, j, k) = static_cast<float>(cubic(inv.apply(fixed.geometry.voxel_world(i, j, k))));
  const auto r = AffineRegistration(params).run(fixed, moving, null_progress());
  double ss = 0;
  std::size_t n = 0;
  for (int k = 0; k < fixed.nz(); ++k)
    for (int j = 0; j < fixed.ny(); ++j)
      for (int i = 0; i < fixed.nx(); ++i) {
        if (!breast_label(f.phantom.labels.at(i, j, k))) continue;
        const Eigen::Vector3d x = fixed.geometry.voxel_world(i, j, k);
        ss += (r.transform.apply(x) - truth.apply(x)).squaredNorm();
        ++n;
      }
  *iterations = r.report.iterations;
  *seconds = r.report.seconds;
  return std::sqrt(ss / n);
}
}  // namespace

TEST(AffinePhantom, RecoversAKnownTwelveParameterAffine) {
  int iterations = 0;
  double seconds = 0;
  const double rmse = affine_rmse(AffineParams{}, &iterations, &seconds);
  std::printf("affine: RMSE %.4f mm over the breast in %.1f s (%d iterations)\n", rmse, seconds, iterations);
  EXPECT_LE(rmse, 0.1);
}

// Many bins (session 9): 256 at every level still recover the known affine (measured 0.025 mm; the FFD
// needed coarse-to-fine bins on the deformed pairs, the affine does not on this one).
TEST(AffinePhantom, ManyBinsStillRecoverTheAffine) {
  AffineParams p;
  p.bins = 256;
  int iterations = 0;
  double seconds = 0;
  const double rmse = affine_rmse(p, &iterations, &seconds);
  std::printf("affine, 256 bins: RMSE %.4f mm (%d iterations)\n", rmse, iterations);
  EXPECT_LE(rmse, 0.1);
}
