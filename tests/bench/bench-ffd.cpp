// bench-ffd: image pairs with a known answer for tests/bench/ffd.sh, and the evaluation of any
// tool's displacement field against it (so regfem, elastix and plastimatch are scored alike).
//
//   bench-ffd prepare DIR [--voxel MM] [--amplitude MM] [--multimodal] [--seed N] [--noise SIGMA]
//                         [--render analytic|resample] [--remap NAME] [--no-partial-volume] [--moving-offset F]
//                         [--skin-intensity V] [--pv-step MM] [--global-bump MM]
//       writes DIR/fixed.nii.gz (the phantom under a known prone→supine-like warp),
//       DIR/moving.nii.gz (the prone phantom; with --multimodal in a second, non-monotonic
//       contrast g(v) = (v − 450)²/200 of the T2-like signal v),
//       --noise sets the phantom's Rician noise sigma (default 10; 0: noise-free);
//       --render analytic (the default): both images rendered from the analytic anatomy, like
//       two acquisitions: the fixed one sampled at φ⁻¹ per partial-volume sub-sample with its own
//       noise realisation; the multimodal moving one with g applied per sub-sample before the
//       partial-volume average and before its own noise. --render resample: the session-3 pair
//       (fixed = the noisy prone image resampled by cubic B-spline; multimodal moving = g of
//       the noisy, partial-volume averaged prone image);
//       --remap (analytic multimodal only; diagnostics): quadratic (default, g above), invert
//       (1000 − v), quadratic-body (g, but the background kept at 0), identity (v);
//       --no-partial-volume: one sub-sample per voxel (no tissue mixtures) in both images;
//       --moving-offset F: the moving image rendered on the grid shifted by F voxels along every
//       axis (the pair no longer shares a grid; u_true, in world mm, is unchanged);
//       --skin-intensity V: the skin's T2-like signal (default 550, which equals a half fat / half
//       gland mixture; diagnostics of the multi-modal ambiguity, docs/register.md session 6);
//       --pv-step MM: the largest partial-volume sub-sample spacing of both renders (default: the phantom's, 1 mm; at least 2 sub-samples per axis);
//       --global-bump MM: one more step after the known warp, a smooth bump of MM mm along
//       (1, −0.6, 0.8)/|·| centred in the field of view, a Wendland bump of radius three half-diagonals
//       (weight 1 at the centre, 0.7–0.8 at the middles of the faces, 0.46 at the corners): the motion no longer vanishes at the field of view's
//       borders, as between two real scans (the default warp is confined to the breast; a rule that
//       leaves the border slabs to the prior gains from that; docs/register.md, session 12; since
//       session 13 the known warp's own KnownWarpParams::border_motion_mm, reg-phantom
//       --warp-border-motion);
//       DIR/u_true.nii.gz (F(x) = M(x + u_true(x)), mm RAS+), DIR/breast.nii.gz (the
//       evaluation mask: breast tissue of the fixed image) and DIR/body.nii.gz.
//   bench-ffd evaluate DIR FIELD [--lps]
//       prints "rmse_mm max_mm p95_mm jac_min folded_fraction" of FIELD against u_true inside the
//       breast mask; --lps negates x and y components (ITK-written fields: elastix/plastimatch).
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "reg/core/error.hpp"
#include "reg/io/nifti_io.hpp"
#include "reg/phantom/breast_phantom.hpp"
#include "reg/phantom/known_warp.hpp"
#include "reg/transform/jacobian.hpp"

namespace {

double remap(double v) { return (v - 450.0) * (v - 450.0) / 200.0; }  // non-monotonic second contrast

// Diagnostic variants of the second contrast (--remap; docs/register.md, session 5): the default
// quadratic g; "invert" 1000 − v (monotone, bright background like g); "quadratic-body" g inside
// the body, the background (signal 0) kept at 0; "identity" v itself (the mono-modal contrast
// with the multimodal noise stream); "quadratic-lung-dark" g, the lung (signal ≤ 30) as the
// background (g(0) = 1012); "quadratic-skin-step" below.
std::function<double(double)> remap_named(const std::string& name) {
  if (name == "quadratic") return remap;
  if (name == "invert") return [](double v) { return 1000.0 - v; };
  if (name == "quadratic-body") return [](double v) { return v <= 0 ? 0.0 : remap(v); };
  if (name == "identity") return [](double v) { return v; };
  // g, but the skin (signal 550) at 800, between the background (1012) and fat (612): the skin is a
  // step in both contrasts instead of a dark line between two bright regions (session 6).
  if (name == "quadratic-skin-step") return [](double v) { return std::abs(v - 550.0) < 1 ? 800.0 : remap(v); };
  if (name == "quadratic-lung-dark") return [](double v) { return v <= 30 ? remap(0) : remap(v); };
  reg::fail("--remap: unknown contrast '" + name +
            "' (quadratic, invert, quadratic-body, identity, quadratic-lung-dark, quadratic-skin-step)");
}

int prepare(const std::string& dir, double voxel, double amplitude, bool multimodal, int seed, double noise,
            reg::WarpRender render, const std::string& remap_name, bool partial_volume, double moving_offset,
            std::optional<double> skin_intensity, std::optional<double> pv_step, double global_bump) {
  reg::BreastPhantomParams pp;
  if (pv_step) pp.partial_volume_step_mm = *pv_step;   // a bad step is refused by the phantom's validation
  if (skin_intensity) pp.intensities.skin = *skin_intensity;
  pp.partial_volume = partial_volume;
  pp.voxel_size_mm = {voxel, voxel, 2.5};
  pp.seed = static_cast<std::uint64_t>(seed);
  pp.noise_sigma = noise;
  const reg::BreastPhantom ph = reg::generate_breast_phantom(pp, reg::null_progress());
  reg::KnownWarpParams wp;
  wp.amplitude_mm = amplitude;
  const reg::BreastPhantomModel model(ph.params);
  if (!std::isfinite(global_bump)) reg::fail("--global-bump: the amplitude must be finite (mm)");
  wp.border_motion_mm = global_bump;  // refused by the known warp when it could fold
  const reg::KnownWarp warp = reg::KnownWarp::for_phantom(model, wp);
  reg::WarpRenderOptions ro;
  ro.render = render;
  const reg::WarpedPhantom w = reg::apply_known_warp(ph, warp, reg::null_progress(), ro);
  reg::ImageF moving = ph.image;
  if (moving_offset != 0) {  // the moving image on a grid shifted by a fraction of a voxel (analytic render)
    if (render != reg::WarpRender::Analytic) reg::fail("--moving-offset needs --render analytic");
    reg::Geometry g = ph.image.geometry;
    g.origin += g.direction * (moving_offset * g.spacing);
    reg::PhantomRenderOptions mo;
    if (multimodal) mo.contrast = remap_named(remap_name);
    mo.noise_stream = multimodal ? 2 : 0;
    moving = reg::render_phantom_image(model, g, mo, reg::null_progress());
  } else if (multimodal && render == reg::WarpRender::Resample) {
    for (float& v : moving.voxels) v = static_cast<float>(remap(v));
  } else if (multimodal) {
    reg::PhantomRenderOptions mo;
    mo.contrast = remap_named(remap_name);
    mo.noise_stream = 2;   // the fixed image has stream 1, the mono-modal moving image 0
    moving = reg::render_phantom_image(model, ph.image.geometry, mo, reg::null_progress());
  }
  reg::Mask breast(w.labels.geometry, 0), body(w.labels.geometry, 0);
  for (std::size_t i = 0; i < breast.voxels.size(); ++i) {
    const short l = w.labels.voxels[i];
    breast.voxels[i] = l == reg::phantom_label::kFat || l == reg::phantom_label::kFibroglandular ||
                       l == reg::phantom_label::kTumour;
    body.voxels[i] = l != reg::phantom_label::kBackground;
  }
  reg::write_image(dir + "/fixed.nii.gz", w.image);
  reg::write_image(dir + "/moving.nii.gz", moving);
  reg::write_field(dir + "/u_true.nii.gz", w.u_true);
  reg::write_mask(dir + "/breast.nii.gz", breast);
  reg::write_mask(dir + "/body.nii.gz", body);
  std::printf("%s: %dx%dx%d voxels of %.3fx%.3fx%.3f mm, max |u_true| %.2f mm, render %s\n", dir.c_str(), w.image.nx(),
              w.image.ny(), w.image.nz(), w.image.geometry.spacing[0], w.image.geometry.spacing[1],
              w.image.geometry.spacing[2], w.max_displacement_mm, reg::warp_render_name(render));
  return 0;
}

int evaluate(const std::string& dir, const std::string& field, bool lps) {
  const reg::DisplacementField truth = reg::read_field(dir + "/u_true.nii.gz");
  reg::DisplacementField u = reg::read_field(field);
  reg::require_congruent(truth.geometry, "u_true", u.geometry, field, 1e-2);
  if (lps)
    for (auto& v : u.voxels) v = Eigen::Vector3f(-v[0], -v[1], v[2]);
  const reg::Mask breast = reg::read_mask(dir + "/breast.nii.gz");
  std::vector<double> err;
  double ss = 0;
  for (std::size_t i = 0; i < u.voxels.size(); ++i) {
    if (!breast.voxels[i]) continue;
    const double e = (u.voxels[i] - truth.voxels[i]).cast<double>().norm();
    err.push_back(e);
    ss += e * e;
  }
  if (err.empty()) reg::fail("empty breast mask");
  std::sort(err.begin(), err.end());
  const reg::ImageF det = reg::jacobian_determinant(u);
  const reg::JacobianStats js = reg::jacobian_stats(det, &breast);
  std::printf("%.4f %.4f %.4f %.4f %.6f\n", std::sqrt(ss / err.size()), err.back(), err[err.size() * 95 / 100], js.min,
              js.folded_fraction);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    if (argc >= 3 && std::string(argv[1]) == "prepare") {
      double voxel = 1.368, amplitude = 10;
      bool multimodal = false, partial_volume = true;
      double moving_offset = 0;
      std::optional<double> skin_intensity, pv_step;
      double global_bump = 0;
      std::string remap_name = "quadratic";
      int seed = 1;
      reg::WarpRender render = reg::WarpRender::Analytic;
      double noise = reg::BreastPhantomParams{}.noise_sigma;
      for (int i = 3; i < argc; ++i) {
        const std::string a = argv[i];
        if (a == "--voxel" && i + 1 < argc) voxel = std::atof(argv[++i]);
        else if (a == "--amplitude" && i + 1 < argc) amplitude = std::atof(argv[++i]);
        else if (a == "--seed" && i + 1 < argc) seed = std::atoi(argv[++i]);
        else if (a == "--noise" && i + 1 < argc) noise = std::atof(argv[++i]);
        else if (a == "--multimodal") multimodal = true;
        else if (a == "--render" && i + 1 < argc) render = reg::parse_warp_render(argv[++i]);
        else if (a == "--remap" && i + 1 < argc) {
          remap_name = argv[++i];
          remap_named(remap_name);  // an unknown name fails here, before the phantom is generated
        }
        else if (a == "--no-partial-volume") partial_volume = false;
        else if (a == "--moving-offset" && i + 1 < argc) moving_offset = std::atof(argv[++i]);
        else if (a == "--skin-intensity" && i + 1 < argc) skin_intensity = std::atof(argv[++i]);
        else if (a == "--pv-step" && i + 1 < argc) pv_step = std::atof(argv[++i]);
        else if (a == "--global-bump" && i + 1 < argc) global_bump = std::atof(argv[++i]);
        else reg::fail("unknown option " + a);
      }
      return prepare(argv[2], voxel, amplitude, multimodal, seed, noise, render, remap_name, partial_volume, moving_offset,
                     skin_intensity, pv_step, global_bump);
    }
    if (argc >= 4 && std::string(argv[1]) == "evaluate")
      return evaluate(argv[2], argv[3], argc > 4 && std::string(argv[4]) == "--lps");
    std::fprintf(stderr, "usage: bench-ffd prepare DIR [--voxel MM] [--amplitude MM] [--multimodal] [--seed N] [--noise SIGMA]\n"
                         "                         [--render analytic|resample] [--remap quadratic|invert|quadratic-body|identity|quadratic-lung-dark]\n"
                         "                         [--no-partial-volume] [--moving-offset FRACTION] [--skin-intensity V] [--pv-step MM] [--global-bump MM]\n"
                         "       bench-ffd evaluate DIR FIELD [--lps]\n");
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "bench-ffd: %s\n", e.what());
    return 1;
  }
}
