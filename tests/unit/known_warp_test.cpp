// Known warp of the phantom: folding-free by construction, exact inverse, ground-truth fields.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "reg/core/error.hpp"
#include "reg/image/interpolate.hpp"
#include "reg/phantom/known_warp.hpp"
#include "reg/transform/jacobian.hpp"
#include "small_phantom.hpp"

using namespace reg;
namespace pl = reg::phantom_label;

namespace {

BreastPhantomParams small_params() {
  BreastPhantomParams p = regtest::small_phantom_params();
  p.partial_volume = true;
  p.noise_sigma = 5;
  p.mesh_spacing_mm = 3.0;
  return p;
}

struct Fixture {
  BreastPhantom phantom;
  KnownWarp warp;
  WarpedPhantom warped;
};

KnownWarp make_warp() {
  KnownWarpParams wp;
  wp.amplitude_mm = 12;
  return KnownWarp::for_phantom(BreastPhantomModel(small_params()), wp);
}

double correlation(const std::vector<double>& a, const std::vector<double>& b) {
  double ma = 0, mb = 0;
  for (std::size_t i = 0; i < a.size(); ++i) {
    ma += a[i];
    mb += b[i];
  }
  ma /= a.size();
  mb /= b.size();
  double sab = 0, saa = 0, sbb = 0;
  for (std::size_t i = 0; i < a.size(); ++i) {
    sab += (a[i] - ma) * (b[i] - mb);
    saa += (a[i] - ma) * (a[i] - ma);
    sbb += (b[i] - mb) * (b[i] - mb);
  }
  return sab / std::sqrt(saa * sbb);
}

}  // namespace

// IsFoldingFreeWithAPositiveGuaranteedBound
void check_folding_free(const Fixture& f) {
  EXPECT_GT(f.warp.guaranteed_min_det(), 0);
  for (const auto& s : f.warp.steps()) EXPECT_LE(s.lipschitz(), 0.4 + 1e-12);
  std::printf("min det J %.4f (body %.4f), guaranteed %.2e, %zu steps\n", f.warped.min_det_jacobian,
              f.warped.min_det_jacobian_body, f.warp.guaranteed_min_det(), f.warp.steps().size());
  EXPECT_GE(f.warped.min_det_jacobian, f.warp.guaranteed_min_det());
  EXPECT_GT(f.warped.min_det_jacobian, 0.2);
  EXPECT_LT(f.warped.min_det_jacobian, 0.99);   // it does deform
  // The finite-difference det J of the rasterised forward field agrees it does not fold.
  const JacobianStats st = jacobian_stats(jacobian_determinant(f.warped.u_true_inverse));
  EXPECT_EQ(st.folded_fraction, 0.0);
  EXPECT_GT(st.min, 0.15);
}

TEST(KnownWarp, AnalyticJacobianMatchesFiniteDifferences) {
  struct {
    KnownWarp warp;
  } f{make_warp()};
  const Eigen::Vector3d n = BreastPhantomModel(small_params()).nipple();
  for (int s = 0; s < 20; ++s) {
    const Eigen::Vector3d x = n + Eigen::Vector3d(3.0 * s - 30, -1.7 * s, 0.9 * s - 9);
    Eigen::Matrix3d fd;
    for (int d = 0; d < 3; ++d) {
      Eigen::Vector3d e = Eigen::Vector3d::Zero();
      e[d] = 1e-5;
      fd.col(d) = (f.warp.apply(x + e) - f.warp.apply(x - e)) / 2e-5;
    }
    EXPECT_LT((fd - f.warp.jacobian(x)).norm(), 1e-6) << s;
  }
}

TEST(KnownWarp, SagGrowsFromTheChestWallToTheNipple) {
  struct {
    KnownWarp warp;
  } f{make_warp()};
  const BreastPhantomModel m(small_params());
  const Eigen::Vector3d n = m.nipple();
  // Along the breast axis, displacement rises monotonically from 0 at the muscle to the full
  // nipple displacement; the muscle and chest wall do not move.
  const double muscle_y = -m.params().chest_wall_radius_mm +
                          std::sqrt(std::pow(m.params().chest_wall_radius_mm + m.params().pectoral_thickness_mm, 2) - n[0] * n[0]);
  double previous = -1;
  for (int s = 0; s <= 10; ++s) {
    const Eigen::Vector3d x(n[0], muscle_y + (n[1] - muscle_y) * s / 10.0, n[2]);
    const double d = (f.warp.apply(x) - x).norm();
    if (s == 0) {
      EXPECT_LT(d, 1e-9);
    }
    EXPECT_GE(d, previous - 0.05);   // (random bumps may add small wiggles)
    previous = d;
  }
  EXPECT_GT(previous, 10);
  // Mid-depth moves a good part of the nipple's displacement (a sag, not a dent at the tip).
  const Eigen::Vector3d mid(n[0], 0.5 * (muscle_y + n[1]), n[2]);
  EXPECT_GT((f.warp.apply(mid) - mid).norm(), 0.3 * 12);
  // Points in the muscle and the chest wall stay exactly.
  const double R = m.params().chest_wall_radius_mm;
  for (const double depth : {-5.0, 3.0, 20.0})
    for (const double th : {-0.1, 0.2, 0.5}) {
      const Eigen::Vector3d x((R - depth) * std::sin(th), -R + (R - depth) * std::cos(th), 10 * th);
      EXPECT_EQ(f.warp.apply(x), x);
    }
  // Step gradients match finite differences for both kinds.
  for (const auto& st : f.warp.steps())
    for (int k = 0; k < 5; ++k) {
      const Eigen::Vector3d x = n + Eigen::Vector3d(7.0 * k - 14, -6.0 * k, 3.0 * k - 5);
      Eigen::Vector3d g, fd;
      st.weight(x, &g);
      for (int d = 0; d < 3; ++d) {
        Eigen::Vector3d e = Eigen::Vector3d::Zero();
        e[d] = 1e-6;
        fd[d] = (st.weight(x + e) - st.weight(x - e)) / 2e-6;
      }
      EXPECT_LT((g - fd).norm(), 1e-6);
      EXPECT_LE(st.amplitude.norm() * g.norm(), st.lipschitz() + 1e-12);
    }
}

// ForwardAfterInverseIsTheIdentity
void check_inverse(const Fixture& f) {
  const Eigen::Vector3d n = *f.phantom.landmarks.find("nipple");
  double worst = 0;
  for (int s = 0; s < 200; ++s) {
    const Eigen::Vector3d y = n + Eigen::Vector3d(std::sin(1.3 * s) * 50, std::cos(0.7 * s) * 40 - 20, std::sin(0.31 * s) * 45);
    double res = 1;
    const Eigen::Vector3d x = f.warp.inverse(y, &res);
    worst = std::max(worst, (f.warp.apply(x) - y).norm());
    worst = std::max(worst, (f.warp.inverse(f.warp.apply(y)) - y).norm());
    EXPECT_LE(res, 1e-6);
  }
  EXPECT_LE(worst, 1e-6);   // well below the 1e-3 mm asked for
  EXPECT_LE(f.warped.max_inverse_residual_mm, 1e-6);
  // The rasterised fields compose to the identity at grid points: u(y) + d(y + u(y)) = 0
  // (trilinear interpolation of d between voxel centres is the only error).
  const Geometry& g = f.warped.u_true.geometry;
  double field_worst = 0, field_sum = 0;
  std::size_t field_n = 0;
  for (int k = 2; k < g.size[2] - 2; k += 3)
    for (int j = 2; j < g.size[1] - 2; j += 3)
      for (int i = 2; i < g.size[0] - 2; i += 3) {
        if (f.warped.labels.at(i, j, k) == pl::kBackground) continue;
        const Eigen::Vector3d y = g.voxel_world(i, j, k);
        const Eigen::Vector3d u = f.warped.u_true.at(i, j, k).cast<double>();
        const double e = (u + sample_field(f.warped.u_true_inverse, y + u)).norm();
        field_worst = std::max(field_worst, e);
        field_sum += e;
        ++field_n;
      }
  std::printf("|u + d(y + u)| of the rasterised fields in the body: max %.4f mean %.4f mm\n", field_worst,
              field_sum / field_n);
  EXPECT_LT(field_worst, 0.2);
  EXPECT_LT(field_sum / field_n, 0.03);
}

// WarpingBackWithTheExactFieldRestoresTheOriginal
void check_restores(const Fixture& f) {
  const CubicBSplineInterpolator warped(f.warped.image);
  const Geometry& g = f.phantom.image.geometry;
  std::vector<double> a, b;
  for (int k = 0; k < g.size[2]; ++k)
    for (int j = 0; j < g.size[1]; ++j)
      for (int i = 0; i < g.size[0]; ++i) {
        const short l = f.phantom.labels.at(i, j, k);
        if (l != pl::kFat && l != pl::kFibroglandular && l != pl::kTumour) continue;   // inside the breast
        const Eigen::Vector3d x = g.voxel_world(i, j, k);
        const Eigen::Vector3d d = f.warped.u_true_inverse.at(i, j, k).cast<double>();
        a.push_back(f.phantom.image.at(i, j, k));
        b.push_back(warped(x + d));   // prone(x) = warped(x + d(x))
      }
  ASSERT_GT(a.size(), 1000u);
  const double r = correlation(a, b);
  std::printf("restored correlation inside the breast: %.5f over %zu voxels\n", r, a.size());
  EXPECT_GE(r, 0.99);
  // The deformation is not trivial: the unwarped deformed image does not match as well.
  std::vector<double> c;
  for (int k = 0; k < g.size[2]; ++k)
    for (int j = 0; j < g.size[1]; ++j)
      for (int i = 0; i < g.size[0]; ++i) {
        const short l = f.phantom.labels.at(i, j, k);
        if (l == pl::kFat || l == pl::kFibroglandular || l == pl::kTumour) c.push_back(f.warped.image.at(i, j, k));
      }
  EXPECT_LT(correlation(a, c), r - 0.05);
}

// LabelsSurfacesAndLandmarksMoveWithTheTissue
void check_moves(const Fixture& f) {
  // The nipple moves by exactly the requested sag, swing and shift.
  const Eigen::Vector3d n0 = *f.phantom.landmarks.find("nipple");
  const Eigen::Vector3d n1 = *f.warped.landmarks.find("nipple");
  const Eigen::Vector3d expected = n0 + 12.0 * Eigen::Vector3d(0.4, -1.0, 0.2);
  // The random bumps may add a little at the nipple.
  EXPECT_LT((n1 - expected).norm(), 0.25 * 12);
  // The chest-wall landmarks stay.
  for (const char* name : {"sternoclavicular_left", "sternoclavicular_right", "lower_sternum"})
    EXPECT_LT((*f.warped.landmarks.find(name) - *f.phantom.landmarks.find(name)).norm(), 1e-12) << name;
  // Pushed-forward tumour centre lies in the pulled-back tumour label.
  EXPECT_EQ(sample_nearest(f.warped.labels, *f.warped.landmarks.find("tumour"), short(-1)), pl::kTumour);
  // The warped skin is still closed and moved.
  EXPECT_TRUE(analyse_topology(f.warped.skin).closed_manifold());
  double moved = 0;
  for (std::size_t v = 0; v < f.warped.skin.vertex_count(); ++v)
    moved = std::max(moved, (f.warped.skin.vertices[v] - f.phantom.skin.vertices[v]).norm());
  EXPECT_GT(moved, 10);
  // Label volumes are changed by the compression but every label survives.
  for (short l = 1; l < pl::kCount; ++l) {
    std::size_t n = 0;
    for (short x : f.warped.labels.voxels) n += x == l;
    EXPECT_GT(n, 0u) << pl::name(l);
  }
}

// ctest runs each test in its own process: one phantom and warp checks everything that needs them.
TEST(KnownWarp, WarpedPhantomAndGroundTruth) {
  Fixture f;
  f.phantom = generate_breast_phantom(small_params(), null_progress());
  f.warp = make_warp();
  f.warped = apply_known_warp(f.phantom, f.warp, null_progress());
  {
    SCOPED_TRACE("folding-free");
    check_folding_free(f);
  }
  {
    SCOPED_TRACE("inverse");
    check_inverse(f);
  }
  {
    SCOPED_TRACE("restores");
    check_restores(f);
  }
  {
    SCOPED_TRACE("moves with the tissue");
    check_moves(f);
  }
}

TEST(KnownWarp, ZeroAmplitudeIsTheIdentity) {
  KnownWarpParams wp;
  wp.amplitude_mm = 0;
  const KnownWarp w = KnownWarp::for_phantom(BreastPhantomModel(small_params()), wp);
  EXPECT_TRUE(w.steps().empty());
  const Eigen::Vector3d x(10, 20, 30);
  EXPECT_EQ(w.apply(x), x);
  EXPECT_EQ(w.inverse(x), x);
}

// border_motion_mm (session 13): one more step, a Wendland bump centred in the field of view of
// radius three half-diagonals along (1, -0.6, 0.8)/|.|, on top of the default warp (which vanishes
// at the field of view's borders). Its weight is 1 at the centre and (2/3)^4 (4/3 + 1) = 0.461 at the
// corners; the other steps are kept as they were; the inverse still holds; NaN and an amplitude that
// could fold are refused.
TEST(KnownWarp, BorderMotionMovesTheFieldOfViewsBorders) {
  const BreastPhantomModel m(small_params());
  KnownWarpParams wp;
  wp.amplitude_mm = 12;
  const KnownWarp base = KnownWarp::for_phantom(m, wp);
  wp.border_motion_mm = 2;
  const KnownWarp moved = KnownWarp::for_phantom(m, wp);
  ASSERT_EQ(moved.steps().size(), base.steps().size() + 1);
  for (std::size_t i = 0; i < base.steps().size(); ++i) EXPECT_EQ(moved.steps()[i].amplitude, base.steps()[i].amplitude);
  const Eigen::Vector3d dir = Eigen::Vector3d(1, -0.6, 0.8).normalized();
  const Eigen::Vector3d lo = m.fov_min(), hi = m.fov_max(), centre = 0.5 * (lo + hi);
  const double radius = 1.5 * (hi - lo).norm();
  auto wendland = [](double q) { return q < 1 ? std::pow(1 - q, 4) * (4 * q + 1) : 0.0; };
  for (int c = 0; c < 8; ++c) {
    const Eigen::Vector3d x((c & 1) ? hi[0] : lo[0], (c & 2) ? hi[1] : lo[1], (c & 4) ? hi[2] : lo[2]);
    const Eigen::Vector3d y = base.apply(x);  // the last step acts on the default warp's output
    const Eigen::Vector3d d = moved.apply(x) - y;
    const double w = wendland((y - centre).norm() / radius);
    EXPECT_NEAR(w, 0.461, 0.02) << c;  // a corner: a third of the radius out
    EXPECT_LT((d - 2 * w * dir).norm(), 1e-12) << c;
    EXPECT_LT((moved.inverse(moved.apply(x)) - x).norm(), 1e-6);
  }
  const Eigen::Vector3d dc = moved.apply(centre) - base.apply(centre);
  EXPECT_GT(dc.norm(), 1.9);
  EXPECT_LE(dc.norm(), 2.0 + 1e-12);
  EXPECT_EQ(moved.steps().back().amplitude, 2 * dir);
  EXPECT_TRUE(std::isfinite(moved.jacobian(centre).determinant()));
  EXPECT_EQ(wp.to_json()["border_motion_mm"].get<double>(), 2);
  wp.border_motion_mm = std::nan("");
  EXPECT_THROW(KnownWarp::for_phantom(m, wp), Error);
  wp.border_motion_mm = 1000;  // could fold
  EXPECT_THROW(KnownWarp::for_phantom(m, wp), Error);
}

TEST(KnownWarp, ExtremesGiveClearErrors) {
  const BreastPhantomModel m(small_params());
  KnownWarpParams wp;
  wp.amplitude_mm = 45;   // beyond the room between the nipple and the muscle
  EXPECT_THROW(KnownWarp::for_phantom(m, wp), Error);
  wp = {};
  wp.amplitude_mm = -1;
  EXPECT_THROW(KnownWarp::for_phantom(m, wp), Error);
  wp = {};
  wp.max_step_lipschitz = 1.0;
  EXPECT_THROW(KnownWarp::for_phantom(m, wp), Error);
  // A step that could fold is refused, and so is a degenerate one.
  KnownWarp::Step bump;
  bump.amplitude = Eigen::Vector3d(10, 0, 0);
  bump.radii = Eigen::Vector3d(10, 20, 30);
  EXPECT_GT(bump.lipschitz(), 1);
  EXPECT_THROW(KnownWarp({bump}), Error);
  bump.amplitude = Eigen::Vector3d(1, 0, 0);
  bump.radii = Eigen::Vector3d(10, 0, 10);
  EXPECT_THROW(KnownWarp({bump}), Error);
}

// The analytic render against the resampled image (a 12 mm warp): tests/integration/phantom_render_test.cpp
// (~10 s under the sanitizers).

// Zero warp: the analytic render is the prone phantom itself (same sub-samples) when noise-free,
// while with noise it is another acquisition: independent noise of the same sigma (the resampled
// image repeats the prone image's noise, the inverse crime of the old protocol).
TEST(KnownWarp, AnalyticRenderOfTheIdentityIsAnotherAcquisition) {
  KnownWarpParams wp;
  wp.amplitude_mm = 0;
  BreastPhantomParams p = small_params();
  p.voxel_size_mm = {3, 3, 3};
  const KnownWarp id = KnownWarp::for_phantom(BreastPhantomModel(p), wp);
  // Noise-free: the same sub-samples of the same anatomy, bit for bit.
  {
    const KnownWarpInverse inverse(id);
    PhantomRenderOptions pulled;
    pulled.pull_back = &inverse;
    const BreastPhantomModel model(p);
    const Geometry g = phantom_geometry(p);
    EXPECT_TRUE(render_phantom_image(model, g, pulled, null_progress()).voxels ==
                render_phantom_image(model, g, PhantomRenderOptions{}, null_progress()).voxels);
  }
  const double sigma = 8;
  p.noise_sigma = sigma;
  const BreastPhantom ph = generate_breast_phantom(p, null_progress());
  WarpRenderOptions ro;
  ro.render = WarpRender::Analytic;
  const WarpedPhantom an = apply_known_warp(ph, id, null_progress(), ro);
  const WarpedPhantom rs = apply_known_warp(ph, id, null_progress());
  EXPECT_TRUE(an.labels.voxels == ph.labels.voxels);
  double ss = 0, sr = 0;
  std::size_t n = 0;
  for (std::size_t v = 0; v < ph.image.voxels.size(); ++v) {
    if (ph.labels.voxels[v] != pl::kFat) continue;   // bright: Rician ≈ Gaussian
    ss += std::pow(an.image.voxels[v] - ph.image.voxels[v], 2);
    sr += std::pow(rs.image.voxels[v] - ph.image.voxels[v], 2);
    ++n;
  }
  const double sd = std::sqrt(ss / n), sd_resampled = std::sqrt(sr / n);
  std::printf("identity warp, noise %.0f: sd of (render - prone) %.2f analytic, %.4f resampled\n", sigma, sd,
              sd_resampled);
  EXPECT_NEAR(sd, sigma * std::sqrt(2.0), 0.15 * sigma * std::sqrt(2.0));   // two independent realisations
  EXPECT_LT(sd_resampled, 0.01 * sigma);                                    // the same realisation
}

// A second contrast is applied per sub-sample before the partial-volume average: for a convex
// remap g, mean(g(v)) ≥ g(mean(v)) (Jensen), with equality inside a tissue and a clear excess at
// partial-volume edges — the dark rim of remapping a rendered image is absent.
TEST(KnownWarp, SecondContrastIsAveragedAfterTheRemap) {
  BreastPhantomParams p = small_params();
  p.noise_sigma = 0;
  p.voxel_size_mm = {3, 3, 3};
  const BreastPhantomModel model(p);
  const Geometry g = phantom_geometry(p);
  auto remap = [](double v) { return (v - 450.0) * (v - 450.0) / 200.0; };
  PhantomRenderOptions t2;
  const ImageF plain = render_phantom_image(model, g, t2, null_progress());
  PhantomRenderOptions second;
  second.contrast = remap;
  const ImageF other = render_phantom_image(model, g, second, null_progress());
  double worst = 0, excess = 0;
  for (std::size_t v = 0; v < plain.voxels.size(); ++v) {
    const double d = other.voxels[v] - remap(plain.voxels[v]);
    worst = std::min(worst, d / std::max(1.0, remap(plain.voxels[v])));
    excess = std::max(excess, d);
  }
  std::printf("second contrast: min relative (mean g - g(mean)) %.2e, max excess %.1f\n", worst, excess);
  EXPECT_GT(worst, -1e-5);   // float rounding only
  EXPECT_GT(excess, 100);    // edges between tissues of different T2 signal
}
