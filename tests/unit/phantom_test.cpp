// Digital breast phantom: anatomy, labels, meshes, landmarks, determinism, extremes.
#include <gtest/gtest.h>
#include <omp.h>

#include <cmath>
#include <set>

#include "reg/core/error.hpp"
#include "reg/image/interpolate.hpp"
#include "reg/mesh/triangle_mesh.hpp"
#include "reg/phantom/breast_phantom.hpp"
#include "reg/phantom/isosurface.hpp"
#include "small_phantom.hpp"

using namespace reg;
namespace pl = reg::phantom_label;

namespace {

constexpr double kPi = 3.14159265358979323846;

// A small, coarse phantom: quick under the sanitizers.
BreastPhantomParams small_params() {
  BreastPhantomParams p = regtest::small_phantom_params();
  p.partial_volume = false;
  p.mesh_spacing_mm = 2.0;
  p.tumour_diameter_mm = 12;
  return p;
}


std::size_t count_label(const LabelImage& l, short v) {
  std::size_t n = 0;
  for (short x : l.voxels) n += x == v;
  return n;
}

bool on_box_face(const Eigen::Vector3d& v, const Geometry& g) {
  for (int d = 0; d < 3; ++d) {
    const double lo = g.origin[d], hi = g.origin[d] + (g.size[d] - 1) * g.spacing[d];
    if (std::abs(v[d] - lo) < 1e-6 || std::abs(v[d] - hi) < 1e-6) return true;
  }
  return false;
}

}  // namespace

TEST(BreastPhantom, DefaultVoxelsAreTheAnisotropicBreastMriVoxels) {
  const BreastPhantomParams p;
  const Geometry g = phantom_geometry(p);
  EXPECT_DOUBLE_EQ(g.spacing[0], 0.684);
  EXPECT_DOUBLE_EQ(g.spacing[1], 0.684);
  EXPECT_DOUBLE_EQ(g.spacing[2], 2.5);
  EXPECT_TRUE(g.direction.isIdentity());
  // The default field of view holds the breast, the sternum and some chest wall.
  const BreastPhantomModel m(p);
  EXPECT_LT(g.origin[0], -20);
  EXPECT_GT(g.origin[0] + (g.size[0] - 1) * g.spacing[0], p.breast_centre_x_mm + p.breast_radius_ml_mm);
  EXPECT_GT(g.origin[1] + (g.size[1] - 1) * g.spacing[1], m.nipple()[1]);
}

// AllLabelsPresentWithPlausibleVolumes
void check_labels_and_volumes(const BreastPhantom& ph) {
  const double vox = ph.labels.geometry.spacing.prod();
  for (short l = 1; l < pl::kCount; ++l) EXPECT_GT(count_label(ph.labels, l), 0u) << pl::name(l);
  // Tumour: sphere volume to voxelisation accuracy.
  const double r = 0.5 * ph.params.tumour_diameter_mm;
  EXPECT_NEAR(count_label(ph.labels, pl::kTumour) * vox, 4.0 / 3.0 * kPi * r * r * r, 0.12 * 4.0 / 3.0 * kPi * r * r * r);
  // Fibroglandular fraction of the breast tissue as asked.
  EXPECT_NEAR(ph.summary["fibroglandular_fraction"].get<double>(), ph.params.fibroglandular_fraction, 0.04);
  // Skin volume / skin area = thickness (area from the mesh faces off the box planes).
  double area = 0;
  for (std::size_t f = 0; f < ph.skin.face_count(); ++f) {
    const auto& t = ph.skin.faces[f];
    const Eigen::Vector3d c = (ph.skin.vertices[t[0]] + ph.skin.vertices[t[1]] + ph.skin.vertices[t[2]]) / 3.0;
    bool cap = true;
    for (int k = 0; k < 3 && cap; ++k) cap = on_box_face(ph.skin.vertices[t[k]], ph.labels.geometry);
    if (!cap) area += ph.skin.face_area(f);
    (void)c;
  }
  const double skin_volume = count_label(ph.labels, pl::kSkin) * vox;
  EXPECT_NEAR(skin_volume / area, ph.params.skin_thickness_mm, 0.3);
  // Body volume matches the closed skin mesh's volume.
  // (The mesh is clipped to the box of voxel centres: border voxels count half per face.)
  const Geometry& g = ph.labels.geometry;
  double body = 0;
  for (int k = 0; k < g.size[2]; ++k)
    for (int j = 0; j < g.size[1]; ++j)
      for (int i = 0; i < g.size[0]; ++i) {
        if (ph.labels.at(i, j, k) == pl::kBackground) continue;
        double w = 1;
        const int idx[3] = {i, j, k};
        for (int d = 0; d < 3; ++d) w *= (idx[d] == 0 || idx[d] == g.size[d] - 1) ? 0.5 : 1.0;
        body += w;
      }
  EXPECT_NEAR(ph.skin.signed_volume() / (body * vox), 1.0, 0.01);
}

TEST(BreastPhantom, SkinIsOnePointFiveMillimetresThickAlongTheNormal) {
  const BreastPhantomModel m(small_params());
  // Walk inward along the body normal at many surface points of the mound and of the thorax.
  const Eigen::Vector3d c = m.mound_centre();
  const auto& p = m.params();
  int checked = 0;
  for (int a = 0; a < 8; ++a)
    for (int b = 1; b < 4; ++b) {
      const double th = 2 * kPi * a / 8, ph = 0.4 * b;   // direction on the upper mound
      const Eigen::Vector3d dir(std::sin(ph) * std::cos(th), std::cos(ph), std::sin(ph) * std::sin(th));
      // Surface point along the ray from the mound centre.
      double lo = 0, hi = 200;
      for (int it = 0; it < 80; ++it) {
        const double mid = 0.5 * (lo + hi);
        (m.body_function(c + mid * dir) < 0 ? lo : hi) = mid;
      }
      const Eigen::Vector3d s = c + lo * dir;
      Eigen::Vector3d n;
      for (int d = 0; d < 3; ++d) {
        Eigen::Vector3d e = Eigen::Vector3d::Zero();
        e[d] = 1e-4;
        n[d] = m.body_function(s + e) - m.body_function(s - e);
      }
      n.normalize();
      double t = 0.001;
      while (m.label_at(s - t * n) == pl::kSkin && t < 10) t += 0.005;
      EXPECT_NEAR(t, p.skin_thickness_mm, 0.08) << "direction " << a << "," << b;
      ++checked;
    }
  EXPECT_EQ(checked, 24);
}

TEST(BreastPhantom, TumourHasTheRequestedDiameter) {
  const BreastPhantomModel m(small_params());
  const Eigen::Vector3d c = m.tumour_centre();
  for (int d = 0; d < 3; ++d) {
    Eigen::Vector3d e = Eigen::Vector3d::Zero();
    e[d] = 1;
    double a = 0, b = 0;
    while (m.label_at(c + a * e) == pl::kTumour) a += 0.01;
    while (m.label_at(c - b * e) == pl::kTumour) b += 0.01;
    EXPECT_NEAR(a + b, m.params().tumour_diameter_mm, 0.03) << "axis " << d;
  }
}

// LandmarksLieInTheRightLabels
void check_landmarks(const BreastPhantom& ph) {
  const BreastPhantomModel m(small_params());
  auto label = [&](const std::string& name) {
    const auto p = ph.landmarks.find(name);
    EXPECT_TRUE(p.has_value()) << name;
    return p ? sample_nearest(ph.labels, *p, short(-1)) : short(-1);
  };
  EXPECT_EQ(label("tumour"), pl::kTumour);
  EXPECT_EQ(label("sternoclavicular_left"), pl::kChestWall);
  EXPECT_EQ(label("sternoclavicular_right"), pl::kChestWall);
  EXPECT_EQ(label("lower_sternum"), pl::kChestWall);
  for (int g = 1; g <= 6; ++g) EXPECT_EQ(label("gland_" + std::to_string(g)), pl::kFibroglandular) << g;
  // The nipple is on the skin surface, the most anterior point of the breast axis.
  const Eigen::Vector3d nipple = *ph.landmarks.find("nipple");
  EXPECT_NEAR(m.body_function(nipple), 0.0, 1e-6);
  EXPECT_EQ(m.label_at(nipple - Eigen::Vector3d(0, 0.5, 0)), pl::kSkin);
  EXPECT_EQ(m.label_at(nipple + Eigen::Vector3d(0, 0.5, 0)), pl::kBackground);
  // Left/right: the left sternoclavicular joint is at +x (patient left, RAS+).
  EXPECT_GT((*ph.landmarks.find("sternoclavicular_left"))[0], 0);
  EXPECT_LT((*ph.landmarks.find("sternoclavicular_right"))[0], 0);
  EXPECT_EQ(ph.landmarks.size(), 11u);
}

// SkinMeshIsAClosedManifoldOnTheLabelBoundary
void check_skin_mesh(const BreastPhantom& ph) {
  const BreastPhantomModel m(small_params());
  const MeshTopology t = analyse_topology(ph.skin);
  EXPECT_TRUE(t.closed_manifold());
  EXPECT_EQ(t.inconsistent_edges, 0u);
  EXPECT_EQ(t.degenerate_faces, 0u);
  EXPECT_EQ(t.euler_characteristic, 2);
  EXPECT_GT(ph.skin.signed_volume(), 0);   // outward orientation
  const Geometry& g = ph.labels.geometry;
  std::size_t skin_vertices = 0, near_boundary = 0;
  double worst = 0;
  for (const auto& v : ph.skin.vertices) {
    if (on_box_face(v, g)) continue;
    ++skin_vertices;
    worst = std::max(worst, std::abs(m.body_function(v)));
    // Within one voxel there are both background and body voxels.
    const Eigen::Vector3d idx = g.to_index(v);
    bool in = false, out = false;
    for (int dk = -1; dk <= 1; ++dk)
      for (int dj = -1; dj <= 1; ++dj)
        for (int di = -1; di <= 1; ++di) {
          const int i = static_cast<int>(std::lround(idx[0])) + di, j = static_cast<int>(std::lround(idx[1])) + dj,
                    k = static_cast<int>(std::lround(idx[2])) + dk;
          if (i < 0 || j < 0 || k < 0 || i >= g.size[0] || j >= g.size[1] || k >= g.size[2]) continue;
          (ph.labels.at(i, j, k) == pl::kBackground ? out : in) = true;
        }
    near_boundary += in && out;
  }
  EXPECT_GT(skin_vertices, 500u);
  EXPECT_LT(worst, 1e-5);   // vertices on the analytic surface
  EXPECT_EQ(near_boundary, skin_vertices);
}

// ChestWallMeshIsThePosteriorSurfaceOfTheMuscle
void check_chest_wall_mesh(const BreastPhantom& ph) {
  const BreastPhantomModel m(small_params());
  const MeshTopology t = analyse_topology(ph.chest_wall);
  EXPECT_EQ(t.non_manifold_edges, 0u);
  EXPECT_EQ(t.inconsistent_edges, 0u);
  EXPECT_GT(t.boundary_edges, 0u);   // an open sheet
  const double R = m.params().chest_wall_radius_mm;
  for (const auto& v : ph.chest_wall.vertices) ASSERT_NEAR(m.radial_distance(v), R, 1e-9);
  for (std::size_t f = 0; f < ph.chest_wall.face_count(); f += 97) {
    const auto& tri = ph.chest_wall.faces[f];
    const Eigen::Vector3d c = (ph.chest_wall.vertices[tri[0]] + ph.chest_wall.vertices[tri[1]] + ph.chest_wall.vertices[tri[2]]) / 3;
    const Eigen::Vector3d n = ph.chest_wall.face_normal(f);
    EXPECT_GT(n[1], 0);   // anterior
    EXPECT_EQ(m.label_at(c + 0.5 * n), pl::kPectoralMuscle);
    EXPECT_EQ(m.label_at(c - 0.5 * n), pl::kChestWall);
  }
}

TEST(BreastPhantom, DeterministicFromTheSeedAndTheThreadCount) {
  BreastPhantomParams p = small_params();
  p.voxel_size_mm = {3, 3, 3};
  p.mesh_spacing_mm = 4;
  const int threads = omp_get_max_threads();
  omp_set_num_threads(1);
  const BreastPhantom a = generate_breast_phantom(p, null_progress());
  omp_set_num_threads(std::max(2, threads));
  const BreastPhantom b = generate_breast_phantom(p, null_progress());
  omp_set_num_threads(threads);
  EXPECT_EQ(a.image.voxels, b.image.voxels);
  EXPECT_EQ(a.labels.voxels, b.labels.voxels);
  ASSERT_EQ(a.landmarks.size(), b.landmarks.size());
  for (std::size_t i = 0; i < a.landmarks.size(); ++i)
    EXPECT_EQ(a.landmarks.points[i].position, b.landmarks.points[i].position);
  p.seed = 2;
  const BreastPhantom c = generate_breast_phantom(p, null_progress());
  EXPECT_NE(a.labels.voxels, c.labels.voxels);
  EXPECT_NE(a.image.voxels, c.image.voxels);
}

// ImageIsT2LikeAndNoisy
void check_image(const BreastPhantom& ph) {
  std::vector<double> sum(pl::kCount, 0);
  std::vector<std::size_t> n(pl::kCount, 0);
  for (std::size_t q = 0; q < ph.image.voxels.size(); ++q) {
    sum[ph.labels.voxels[q]] += ph.image.voxels[q];
    ++n[ph.labels.voxels[q]];
  }
  auto mean = [&](short l) { return sum[l] / n[l]; };
  EXPECT_GT(mean(pl::kFat), mean(pl::kTumour));
  EXPECT_GT(mean(pl::kTumour), mean(pl::kFibroglandular));
  EXPECT_GT(mean(pl::kFibroglandular), mean(pl::kPectoralMuscle));
  // Rician background: mean sigma·sqrt(pi/2).
  EXPECT_NEAR(mean(pl::kBackground), ph.params.noise_sigma * std::sqrt(kPi / 2), 0.1 * ph.params.noise_sigma);
  for (float v : ph.image.voxels) ASSERT_TRUE(std::isfinite(v) && v >= 0);
}

TEST(BreastPhantom, BiasFieldIsSmoothAndBounded) {
  BreastPhantomParams p = small_params();
  p.bias_amplitude = 0.2;
  const BreastPhantomModel m(p);
  double lo = 10, hi = 0;
  for (int i = 0; i <= 10; ++i)
    for (int k = 0; k <= 10; ++k) {
      const Eigen::Vector3d x = m.fov_min() + (m.fov_max() - m.fov_min()).cwiseProduct(Eigen::Vector3d(i / 10.0, 0.5, k / 10.0));
      lo = std::min(lo, m.bias_at(x));
      hi = std::max(hi, m.bias_at(x));
    }
  EXPECT_GE(lo, std::exp(-0.2) - 1e-12);
  EXPECT_LE(hi, std::exp(0.2) + 1e-12);
  EXPECT_GT(hi - lo, 0.02);
  p.bias_amplitude = 0;
  EXPECT_EQ(BreastPhantomModel(p).bias_at(m.nipple()), 1.0);
}

TEST(BreastPhantom, ExtremesGiveClearErrors) {
  auto message = [](BreastPhantomParams p) {
    try {
      BreastPhantomModel m(p);
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  BreastPhantomParams p = small_params();
  p.tumour_diameter_mm = 0;
  EXPECT_NE(message(p).find("tumour diameter must be positive"), std::string::npos) << message(p);
  p = small_params();
  p.voxel_size_mm = {1, 0, 1};
  EXPECT_NE(message(p).find("voxel size must be positive"), std::string::npos) << message(p);
  p = small_params();
  p.voxel_size_mm = {1, 1, std::nan("")};
  EXPECT_NE(message(p).find("voxel size"), std::string::npos);
  p = small_params();
  p.tumour_centre_mm = Eigen::Vector3d(-20, 0, 0);   // medial of the breast, in the thorax
  EXPECT_NE(message(p).find("not inside the breast"), std::string::npos) << message(p);
  p = small_params();
  p.tumour_centre_mm = BreastPhantomModel(small_params()).nipple();   // reaches through the skin
  EXPECT_NE(message(p).find("not inside the breast"), std::string::npos) << message(p);
  p = small_params();
  p.tumour_diameter_mm = 200;
  EXPECT_NE(message(p).find("not inside the breast"), std::string::npos) << message(p);
  p = small_params();
  p.fibroglandular_fraction = 0;
  EXPECT_NE(message(p).find("fibroglandular fraction"), std::string::npos);
  p = small_params();
  p.noise_sigma = -1;
  EXPECT_NE(message(p).find("noise"), std::string::npos);
  p = small_params();
  p.chest_wall_radius_mm = 50;
  EXPECT_NE(message(p).find("chest-wall radius"), std::string::npos);
  p = small_params();
  p.skin_thickness_mm = 20;
  EXPECT_NE(message(p).find("subcutaneous thickness must exceed"), std::string::npos);
}

// partial_volume_step_mm: ceil(voxel / step) sub-samples per axis, at least 2. A step larger than
// the voxel still averages 2 per axis (never point sampling, which partial_volume = false gives);
// a whole or half-millimetre voxel renders as with the session-6 rule round(voxel / 1 mm), which
// the golden test covers; a finer step averages more sub-samples, which changes voxels with a
// boundary or texture inside them (not the uniform background) and gives more distinct mixture
// values. A non-positive step is refused.
TEST(BreastPhantom, PartialVolumeStepSetsTheSubSamples) {
  BreastPhantomParams p = regtest::small_phantom_params();   // 1.5 x 1.5 x 2.5 mm voxels
  p.noise_sigma = 0;
  Geometry g = phantom_geometry(p);
  g.origin[2] += (g.size[2] / 2) * g.spacing[2];
  g.size[2] = 2;   // two slices through the breast: quick
  auto render = [&](bool pv, double step) {
    BreastPhantomParams q = p;
    q.partial_volume = pv;
    q.partial_volume_step_mm = step;
    return render_phantom_image(BreastPhantomModel(q), g, PhantomRenderOptions{}, null_progress()).voxels;
  };
  const auto point = render(false, 1.0), coarse = render(true, 10.0), standard = render(true, 1.0), fine = render(true, 0.5);
  const auto two_by_two_by_three = render(true, 0.9);   // ceil(1.5 / 0.9) = 2, ceil(2.5 / 0.9) = 3
  EXPECT_NE(coarse, point);                 // 2 x 2 x 2 sub-samples, not point sampling
  EXPECT_EQ(coarse, render(true, 1.5));     // ceil(1.5 / 1.5) = 1 → 2, ceil(2.5 / 1.5) = 2: also 2 x 2 x 2
  EXPECT_NE(coarse, standard);
  EXPECT_EQ(standard, two_by_two_by_three);  // 1 mm: 2 x 2 x 3 sub-samples
  std::size_t changed = 0;
  std::set<float> levels_standard(standard.begin(), standard.end()), levels_fine(fine.begin(), fine.end());
  for (std::size_t i = 0; i < fine.size(); ++i) changed += fine[i] != standard[i];
  EXPECT_GT(changed, 0u);
  EXPECT_LT(changed, fine.size() / 2);   // the background (most of the field of view) is unchanged
  EXPECT_GT(levels_fine.size(), levels_standard.size());
  p.partial_volume_step_mm = 0;
  try {
    BreastPhantomModel m(p);
    ADD_FAILURE() << "a zero partial-volume step was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("partial-volume step"), std::string::npos) << e.what();
  }
}

TEST(Isosurface, SphereIsClosedOrientedAndOnTheSurface) {
  const double r = 10;
  IsosurfaceParams ip;
  ip.spacing_mm = 1.0;
  const TriangleMesh m = isosurface([&](const Eigen::Vector3d& x) { return x.norm() - r; }, Eigen::Vector3d::Constant(-r),
                                    Eigen::Vector3d::Constant(r), ip);
  const MeshTopology t = analyse_topology(m);
  EXPECT_TRUE(t.closed_manifold());
  EXPECT_EQ(t.inconsistent_edges, 0u);
  EXPECT_EQ(t.euler_characteristic, 2);
  for (const auto& v : m.vertices) ASSERT_NEAR(v.norm(), r, 1e-6);
  EXPECT_NEAR(m.signed_volume(), 4.0 / 3.0 * kPi * r * r * r, 0.02 * 4.0 / 3.0 * kPi * r * r * r);
  // A surface that reaches the grid border is refused.
  EXPECT_THROW(isosurface([](const Eigen::Vector3d& x) { return x.norm() - 100; }, Eigen::Vector3d::Constant(-5),
                          Eigen::Vector3d::Constant(5), ip),
               Error);
  ip.spacing_mm = 0;
  EXPECT_THROW(isosurface([](const Eigen::Vector3d& x) { return x.norm() - 1; }, Eigen::Vector3d::Constant(-5),
                          Eigen::Vector3d::Constant(5), ip),
               Error);
}

// ctest runs each test in its own process: one generation checks everything that needs it.
TEST(BreastPhantom, GeneratedPhantomLabelsImageMeshesAndLandmarks) {
  const BreastPhantom ph = generate_breast_phantom(small_params(), null_progress());
  {
    SCOPED_TRACE("labels and volumes");
    check_labels_and_volumes(ph);
  }
  {
    SCOPED_TRACE("image");
    check_image(ph);
  }
  {
    SCOPED_TRACE("landmarks");
    check_landmarks(ph);
  }
  {
    SCOPED_TRACE("skin mesh");
    check_skin_mesh(ph);
  }
  {
    SCOPED_TRACE("chest-wall mesh");
    check_chest_wall_mesh(ph);
  }
}
