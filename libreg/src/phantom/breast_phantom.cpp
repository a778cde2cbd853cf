#include "reg/phantom/breast_phantom.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include "reg/core/error.hpp"
#include "reg/core/random.hpp"
#include "reg/core/timer.hpp"
#include <array>

namespace reg {

namespace phantom_label {
const char* name(short label) {
  switch (label) {
    case kBackground: return "background";
    case kFat: return "fat";
    case kFibroglandular: return "fibroglandular";
    case kSkin: return "skin";
    case kPectoralMuscle: return "pectoral_muscle";
    case kChestWall: return "chest_wall";
    case kTumour: return "tumour";
    default: return "unknown";
  }
}
}  // namespace phantom_label

namespace {

constexpr double kPi = 3.14159265358979323846;

using Rng = SplitMixRng;

// Polynomial smooth minimum (Quilez): equals min(a,b) when |a−b| ≥ k.
inline double smooth_min(double a, double b, double k) {
  if (k <= 0) return std::min(a, b);
  const double h = std::max(k - std::abs(a - b), 0.0) / k;
  return std::min(a, b) - h * h * k * 0.25;
}

std::string vec_str(const Eigen::Vector3d& v) {
  return "(" + std::to_string(v[0]) + ", " + std::to_string(v[1]) + ", " + std::to_string(v[2]) + ")";
}

}  // namespace

nlohmann::json BreastPhantomParams::to_json() const {
  nlohmann::json j;
  j["seed"] = seed;
  j["breast_radius_ml_mm"] = breast_radius_ml_mm;
  j["breast_radius_cc_mm"] = breast_radius_cc_mm;
  j["projection_mm"] = projection_mm;
  j["breast_centre_x_mm"] = breast_centre_x_mm;
  j["chest_wall_radius_mm"] = chest_wall_radius_mm;
  j["pectoral_thickness_mm"] = pectoral_thickness_mm;
  j["subcutaneous_thickness_mm"] = subcutaneous_thickness_mm;
  j["skin_thickness_mm"] = skin_thickness_mm;
  j["fold_radius_mm"] = fold_radius_mm;
  j["chest_wall_depth_mm"] = chest_wall_depth_mm;
  j["medial_extent_mm"] = medial_extent_mm;
  j["fibroglandular_fraction"] = fibroglandular_fraction;
  j["texture_scale_mm"] = texture_scale_mm;
  j["gland_free_layer_mm"] = gland_free_layer_mm;
  if (tumour_centre_mm) j["tumour_centre_mm"] = {(*tumour_centre_mm)[0], (*tumour_centre_mm)[1], (*tumour_centre_mm)[2]};
  else j["tumour_centre_mm"] = nullptr;
  j["tumour_diameter_mm"] = tumour_diameter_mm;
  j["voxel_size_mm"] = {voxel_size_mm[0], voxel_size_mm[1], voxel_size_mm[2]};
  j["margin_mm"] = margin_mm;
  j["partial_volume"] = partial_volume;
  j["noise_sigma"] = noise_sigma;
  j["bias_amplitude"] = bias_amplitude;
  j["mesh_spacing_mm"] = mesh_spacing_mm;
  j["partial_volume_step_mm"] = partial_volume_step_mm;
  j["intensities"] = {{"background", intensities.background}, {"fat", intensities.fat},
                      {"fibroglandular", intensities.fibroglandular}, {"skin", intensities.skin},
                      {"pectoral_muscle", intensities.pectoral_muscle}, {"rib", intensities.rib},
                      {"intercostal", intensities.intercostal}, {"lung", intensities.lung},
                      {"tumour", intensities.tumour}, {"texture_amplitude", intensities.texture_amplitude}};
  return j;
}

void BreastPhantomParams::validate() const {
  auto positive = [](double v, const char* what) {
    if (!(std::isfinite(v) && v > 0)) fail(std::string("phantom: ") + what + " must be positive, got " + std::to_string(v));
  };
  auto non_negative = [](double v, const char* what) {
    if (!(std::isfinite(v) && v >= 0))
      fail(std::string("phantom: ") + what + " must be non-negative, got " + std::to_string(v));
  };
  positive(breast_radius_ml_mm, "breast medio-lateral radius");
  positive(breast_radius_cc_mm, "breast cranio-caudal radius");
  positive(projection_mm, "breast projection");
  positive(chest_wall_radius_mm, "chest-wall radius");
  positive(pectoral_thickness_mm, "pectoral muscle thickness");
  positive(subcutaneous_thickness_mm, "subcutaneous thickness");
  positive(skin_thickness_mm, "skin thickness");
  positive(chest_wall_depth_mm, "chest-wall depth");
  positive(texture_scale_mm, "texture scale");
  positive(mesh_spacing_mm, "mesh spacing");
  positive(partial_volume_step_mm, "partial-volume step");
  non_negative(fold_radius_mm, "fold radius");
  non_negative(medial_extent_mm, "medial extent");
  non_negative(gland_free_layer_mm, "gland-free layer");
  non_negative(margin_mm, "margin");
  non_negative(noise_sigma, "noise sigma");
  non_negative(bias_amplitude, "bias amplitude");
  non_negative(breast_centre_x_mm, "breast centre x");
  for (int d = 0; d < 3; ++d) {
    if (!(std::isfinite(voxel_size_mm[d]) && voxel_size_mm[d] > 0))
      fail("phantom: voxel size must be positive in every axis, got " + vec_str(voxel_size_mm));
    if (voxel_size_mm[d] < 0.1) fail("phantom: voxel size below 0.1 mm is not supported, got " + vec_str(voxel_size_mm));
  }
  if (!(std::isfinite(tumour_diameter_mm) && tumour_diameter_mm > 0))
    fail("phantom: tumour diameter must be positive, got " + std::to_string(tumour_diameter_mm));
  if (!(std::isfinite(fibroglandular_fraction) && fibroglandular_fraction > 0 && fibroglandular_fraction <= 0.8))
    fail("phantom: fibroglandular fraction must be in (0, 0.8], got " + std::to_string(fibroglandular_fraction));
  if (subcutaneous_thickness_mm <= skin_thickness_mm)
    fail("phantom: subcutaneous thickness must exceed the skin thickness");
  if (projection_mm <= pectoral_thickness_mm + subcutaneous_thickness_mm)
    fail("phantom: breast projection must exceed pectoral + subcutaneous thickness (" +
         std::to_string(pectoral_thickness_mm + subcutaneous_thickness_mm) + " mm)");
  const double lateral = breast_centre_x_mm + breast_radius_ml_mm + margin_mm;
  if (chest_wall_radius_mm <= lateral + 1 || chest_wall_radius_mm <= medial_extent_mm + 1)
    fail("phantom: chest-wall radius must exceed the lateral extent of the field of view (" + std::to_string(lateral) +
         " mm)");
  if (intensities.texture_amplitude < 0 || intensities.texture_amplitude > 0.5)
    fail("phantom: texture amplitude must be in [0, 0.5]");
  if (tumour_centre_mm && !std::isfinite(tumour_centre_mm->sum())) fail("phantom: tumour centre must be finite");
}

BreastPhantomModel::BreastPhantomModel(BreastPhantomParams params) : p_(std::move(params)) {
  p_.validate();
  const double R = p_.chest_wall_radius_mm, xb = p_.breast_centre_x_mm;
  mound_centre_ = {xb, -R + std::sqrt(R * R - xb * xb), 0.0};

  // Textures and bias from the seed.
  Rng rng(p_.seed);
  auto make_waves = [&](int count, double wavelength) {
    std::vector<Wave> waves;
    for (int w = 0; w < count; ++w) {
      Eigen::Vector3d dir(rng.normal(), rng.normal(), rng.normal());
      if (dir.norm() < 1e-9) dir = Eigen::Vector3d::UnitX();
      const double lambda = wavelength * (0.6 + 0.8 * rng.uniform());
      waves.push_back({dir.normalized() * (2 * kPi / lambda), 2 * kPi * rng.uniform()});
    }
    return waves;
  };
  gland_waves_ = make_waves(64, p_.texture_scale_mm);
  fat_waves_ = make_waves(16, 4 * p_.texture_scale_mm);
  bias_coefficients_.setZero();
  double l1 = 0;
  for (int c = 1; c < 10; ++c) {
    bias_coefficients_[c] = rng.normal();
    l1 += std::abs(bias_coefficients_[c]);
  }
  if (l1 > 0) bias_coefficients_ /= l1;

  // Nipple: the anterior-most point of the skin on the breast axis (bisection).
  {
    double lo = mound_centre_[1], hi = mound_centre_[1] + p_.projection_mm + p_.fold_radius_mm + 20;
    for (int it = 0; it < 100; ++it) {
      const double mid = 0.5 * (lo + hi);
      (body_function({xb, mid, 0}) < 0 ? lo : hi) = mid;
    }
    nipple_ = {xb, 0.5 * (lo + hi), 0};
  }
  // Field of view.
  auto chest_y = [&](double x) { return -R + std::sqrt(R * R - x * x); };
  fov_min_ = {-p_.medial_extent_mm, 0, -(p_.breast_radius_cc_mm + p_.margin_mm)};
  fov_max_ = {xb + p_.breast_radius_ml_mm + p_.margin_mm, nipple_[1] + p_.margin_mm, p_.breast_radius_cc_mm + p_.margin_mm};
  fov_min_[1] = std::min(chest_y(fov_min_[0]), chest_y(fov_max_[0])) - p_.chest_wall_depth_mm;

  // Tumour: default in the upper outer quadrant at mid-depth.
  tumour_centre_ = p_.tumour_centre_mm.value_or(Eigen::Vector3d(
      xb + 0.25 * p_.breast_radius_ml_mm, mound_centre_[1] + 0.45 * p_.projection_mm, 0.25 * p_.breast_radius_cc_mm));
  p_.tumour_centre_mm = tumour_centre_;
  {
    // The whole sphere must lie inside the breast tissue.
    const double rad = 0.5 * p_.tumour_diameter_mm;
    Rng dirs(12345);
    bool ok = in_breast_tissue(tumour_centre_);
    for (int s = 0; s < 400 && ok; ++s) {
      Eigen::Vector3d d(dirs.normal(), dirs.normal(), dirs.normal());
      ok = in_breast_tissue(tumour_centre_ + rad * d.normalized());
    }
    if (!ok)
      fail("phantom: tumour (centre " + vec_str(tumour_centre_) + " mm, diameter " + std::to_string(p_.tumour_diameter_mm) +
           " mm) is not inside the breast tissue");
  }

  // Gland threshold: the (1 − fraction) quantile of the gland field over Monte Carlo samples
  // of the breast tissue (grid-independent, so every voxel size gives the same anatomy).
  {
    Rng mc(p_.seed ^ 0xA5A5A5A5ull);
    std::vector<double> values;
    const Eigen::Vector3d lo(xb - p_.breast_radius_ml_mm, mound_centre_[1] - p_.projection_mm, -p_.breast_radius_cc_mm);
    const Eigen::Vector3d hi(xb + p_.breast_radius_ml_mm, nipple_[1], p_.breast_radius_cc_mm);
    const double rad = 0.5 * p_.tumour_diameter_mm;
    gland_threshold_ = -std::numeric_limits<double>::infinity();
    for (int s = 0; s < 400000 && values.size() < 40000; ++s) {
      const Eigen::Vector3d x(lo[0] + (hi[0] - lo[0]) * mc.uniform(), lo[1] + (hi[1] - lo[1]) * mc.uniform(),
                              lo[2] + (hi[2] - lo[2]) * mc.uniform());
      if (!in_breast_tissue(x) || (x - tumour_centre_).norm() <= rad) continue;
      const bool candidate = -body_function(x) > p_.skin_thickness_mm + p_.gland_free_layer_mm &&
                             radial_distance(x) > R + p_.pectoral_thickness_mm + p_.gland_free_layer_mm;
      values.push_back(candidate ? gland_field(x) : -std::numeric_limits<double>::infinity());
    }
    if (values.size() < 1000) fail("phantom: the breast tissue is too small to place fibroglandular tissue");
    std::sort(values.begin(), values.end());
    const std::size_t q = std::min(values.size() - 1,
                                   static_cast<std::size_t>((1.0 - p_.fibroglandular_fraction) * values.size()));
    gland_threshold_ = values[q];
    if (!std::isfinite(gland_threshold_))
      fail("phantom: fibroglandular fraction " + std::to_string(p_.fibroglandular_fraction) +
           " exceeds the breast tissue outside the gland-free fat layers");
  }
}

double BreastPhantomModel::radial_distance(const Eigen::Vector3d& x) const {
  return std::hypot(x[0], x[1] + p_.chest_wall_radius_mm);
}

double BreastPhantomModel::mound_function(const Eigen::Vector3d& x) const {
  const Eigen::Vector3d r(p_.breast_radius_ml_mm, p_.projection_mm, p_.breast_radius_cc_mm);
  const Eigen::Vector3d q = (x - mound_centre_).cwiseQuotient(r);
  const double k0 = q.norm();
  const double k1 = q.cwiseQuotient(r).norm();
  if (k1 < 1e-12) return -r.minCoeff();
  return k0 * (k0 - 1.0) / k1;   // Quilez's ellipsoid bound: = distance to first order at the surface
}

double BreastPhantomModel::body_function(const Eigen::Vector3d& x) const {
  const double thorax =
      radial_distance(x) - (p_.chest_wall_radius_mm + p_.pectoral_thickness_mm + p_.subcutaneous_thickness_mm);
  return smooth_min(thorax, mound_function(x), p_.fold_radius_mm);
}

double BreastPhantomModel::skin_depth(const Eigen::Vector3d& x) const {
  const double v = body_function(x);
  const double e = 1e-4;
  Eigen::Vector3d g;
  for (int d = 0; d < 3; ++d) {
    Eigen::Vector3d a = x, b = x;
    a[d] -= e;
    b[d] += e;
    g[d] = (body_function(b) - body_function(a)) / (2 * e);
  }
  const double n = g.norm();
  return n > 1e-9 ? -v / n : -v;
}

double BreastPhantomModel::texture(const std::vector<Wave>& waves, const Eigen::Vector3d& x) const {
  double s = 0;
  for (const auto& w : waves) s += std::cos(w.k.dot(x) + w.phase);
  return s * std::sqrt(2.0 / static_cast<double>(waves.size()));   // unit variance
}

double BreastPhantomModel::gland_field(const Eigen::Vector3d& x) const {
  // Denser near the breast axis (the line from the chest wall to the nipple).
  const double u = (x[0] - mound_centre_[0]) / p_.breast_radius_ml_mm, w = x[2] / p_.breast_radius_cc_mm;
  const double rho2 = u * u + w * w;
  return texture(gland_waves_, x) + 1.2 * (1.0 - 2.0 * rho2);
}

bool BreastPhantomModel::in_breast_tissue(const Eigen::Vector3d& x) const {
  if (body_function(x) >= 0 || mound_function(x) >= 0) return false;
  if (radial_distance(x) < p_.chest_wall_radius_mm + p_.pectoral_thickness_mm) return false;
  return skin_depth(x) >= p_.skin_thickness_mm;
}

short BreastPhantomModel::label_at(const Eigen::Vector3d& x) const {
  using namespace phantom_label;
  const double f = body_function(x);
  if (f >= 0) return kBackground;
  const double r = radial_distance(x), R = p_.chest_wall_radius_mm;
  if (r < R) return kChestWall;
  if (r < R + p_.pectoral_thickness_mm) return kPectoralMuscle;
  if (-f < 3 * p_.skin_thickness_mm + 1 && skin_depth(x) < p_.skin_thickness_mm) return kSkin;
  if ((x - tumour_centre_).norm() <= 0.5 * p_.tumour_diameter_mm) return kTumour;
  if (-f > p_.skin_thickness_mm + p_.gland_free_layer_mm && r > R + p_.pectoral_thickness_mm + p_.gland_free_layer_mm &&
      mound_function(x) < 0 && gland_field(x) > gland_threshold_)
    return kFibroglandular;
  return kFat;
}

double BreastPhantomModel::chest_wall_intensity(const Eigen::Vector3d& x) const {
  const auto& in = p_.intensities;
  const double depth = p_.chest_wall_radius_mm - radial_distance(x);
  if (depth > 20) return in.lung;
  // Ribs: bands stacked along z every 24 mm, sloping down laterally, centred 9 mm deep.
  const double period = 24, zz = x[2] + 0.25 * x[0];
  const double dz = (zz / period - std::floor(zz / period + 0.5)) * period;
  const double e = (dz / 6.0) * (dz / 6.0) + ((depth - 9.0) / 4.5) * ((depth - 9.0) / 4.5);
  if (e < 1) return in.rib;
  if (depth > 17) return in.intercostal + (in.lung - in.intercostal) * (depth - 17) / 3.0;
  return in.intercostal;
}

double BreastPhantomModel::clean_intensity_at(const Eigen::Vector3d& x) const {
  using namespace phantom_label;
  const auto& in = p_.intensities;
  switch (label_at(x)) {
    case kFat: return in.fat * (1 + in.texture_amplitude * texture(fat_waves_, x));
    case kFibroglandular: return in.fibroglandular * (1 + in.texture_amplitude * texture(fat_waves_, x));
    case kSkin: return in.skin;
    case kPectoralMuscle: return in.pectoral_muscle;
    case kChestWall: return chest_wall_intensity(x);
    case kTumour: return in.tumour;
    default: return in.background;
  }
}

double BreastPhantomModel::bias_at(const Eigen::Vector3d& x) const {
  if (p_.bias_amplitude <= 0) return 1.0;
  Eigen::Vector3d q;
  for (int d = 0; d < 3; ++d) q[d] = 2 * (x[d] - fov_min_[d]) / (fov_max_[d] - fov_min_[d]) - 1;
  const double m[10] = {1, q[0], q[1], q[2], q[0] * q[0], q[1] * q[1], q[2] * q[2], q[0] * q[1], q[0] * q[2], q[1] * q[2]};
  double s = 0;
  for (int c = 1; c < 10; ++c) s += bias_coefficients_[c] * m[c];
  return std::exp(p_.bias_amplitude * s);
}

Geometry phantom_geometry(const BreastPhantomParams& params) {
  const BreastPhantomModel model(params);
  Geometry g;
  g.spacing = params.voxel_size_mm;
  g.origin = model.fov_min();
  for (int d = 0; d < 3; ++d)
    g.size[d] = static_cast<int>(std::floor((model.fov_max()[d] - model.fov_min()[d]) / g.spacing[d] + 1e-9)) + 1;
  return g;
}

TriangleMesh skin_surface_mesh(const BreastPhantomModel& model, const Eigen::Vector3d& box_min,
                               const Eigen::Vector3d& box_max, double spacing_mm) {
  require(spacing_mm > 0 && std::isfinite(spacing_mm), "phantom: mesh spacing must be positive");
  // Height of the skin over each (x, z): the top crossing of body_function along y, found by
  // a downward scan and bisection to 1e-7 mm.
  const int nx = std::max(2, static_cast<int>(std::ceil((box_max[0] - box_min[0]) / spacing_mm)) + 1);
  const int nz = std::max(2, static_cast<int>(std::ceil((box_max[2] - box_min[2]) / spacing_mm)) + 1);
  std::vector<double> xs(nx), zs(nz), top(static_cast<std::size_t>(nx) * nz);
  for (int i = 0; i < nx; ++i) xs[i] = box_min[0] + (box_max[0] - box_min[0]) * i / (nx - 1);
  for (int k = 0; k < nz; ++k) zs[k] = box_min[2] + (box_max[2] - box_min[2]) * k / (nz - 1);
  bool bad = false;
#pragma omp parallel for schedule(static) reduction(|| : bad)
  for (int q = 0; q < nx * nz; ++q) {
    const double x = xs[q % nx], z = zs[q / nx];
    double hi = box_max[1];
    if (model.body_function({x, hi, z}) < 0) {
      bad = true;
      continue;
    }
    double lo = hi;
    while (lo > box_min[1] && model.body_function({x, lo, z}) >= 0) lo -= 0.5;
    if (lo <= box_min[1]) {
      bad = true;
      continue;
    }
    hi = lo + 0.5;
    for (int it = 0; it < 60 && hi - lo > 1e-7; ++it) {
      const double mid = 0.5 * (lo + hi);
      (model.body_function({x, mid, z}) < 0 ? lo : hi) = mid;
    }
    top[q] = 0.5 * (lo + hi);
  }
  if (bad) fail("phantom: the body does not fit the field of view (enlarge the margin)");
  double tallest = 0;
  for (double t : top) tallest = std::max(tallest, t - box_min[1]);
  const int ny = std::max(2, static_cast<int>(std::ceil(tallest / spacing_mm)) + 1);

  // The boundary of the nx × ny × nz lattice, mapped to (x_i, y_min + t_j (top(i,k) − y_min), z_k):
  // a closed quad surface; the map preserves orientation (y increases with j), so faces that
  // are counter-clockwise seen from outside in index space stay so in the world.
  TriangleMesh mesh;
  std::vector<int> id(static_cast<std::size_t>(nx) * ny * nz, -1);
  auto vertex = [&](int i, int j, int k) {
    int& v = id[i + static_cast<std::size_t>(nx) * (j + static_cast<std::size_t>(ny) * k)];
    if (v < 0) {
      v = static_cast<int>(mesh.vertices.size());
      const double t = static_cast<double>(j) / (ny - 1);
      mesh.vertices.emplace_back(xs[i], box_min[1] + t * (top[i + static_cast<std::size_t>(nx) * k] - box_min[1]), zs[k]);
    }
    return v;
  };
  auto quad = [&](const std::array<int, 3>& a, const std::array<int, 3>& b, const std::array<int, 3>& c,
                  const std::array<int, 3>& d) {   // counter-clockwise seen from outside
    const int va = vertex(a[0], a[1], a[2]), vb = vertex(b[0], b[1], b[2]), vc = vertex(c[0], c[1], c[2]),
              vd = vertex(d[0], d[1], d[2]);
    // Split along the shorter diagonal.
    if ((mesh.vertices[va] - mesh.vertices[vc]).squaredNorm() <= (mesh.vertices[vb] - mesh.vertices[vd]).squaredNorm()) {
      mesh.faces.emplace_back(va, vb, vc);
      mesh.faces.emplace_back(va, vc, vd);
    } else {
      mesh.faces.emplace_back(va, vb, vd);
      mesh.faces.emplace_back(vb, vc, vd);
    }
  };
  const int n[3] = {nx, ny, nz};
  // For a face with outward normal ±e_a, in-face axes (u, v) with e_u × e_v = normal.
  struct Face { int axis, side, u, v; };
  const Face faces[6] = {{0, 0, 2, 1}, {0, 1, 1, 2}, {1, 0, 0, 2}, {1, 1, 2, 0}, {2, 0, 1, 0}, {2, 1, 0, 1}};
  for (const Face& f : faces)
    for (int b = 0; b + 1 < n[f.v]; ++b)
      for (int a = 0; a + 1 < n[f.u]; ++a) {
        auto at = [&](int da, int db) {
          std::array<int, 3> c{};
          c[f.axis] = f.side ? n[f.axis] - 1 : 0;
          c[f.u] = a + da;
          c[f.v] = b + db;
          return c;
        };
        quad(at(0, 0), at(1, 0), at(1, 1), at(0, 1));
      }
  return mesh;
}

ImageF render_phantom_image(const BreastPhantomModel& model, const Geometry& g, const PhantomRenderOptions& options,
                            Progress& progress) {
  const BreastPhantomParams& p = model.params();
  ImageF image(g, 0.f);
  // Partial volume: sub-samples at most partial_volume_step_mm apart, at least 2 per axis (the
  // 1e-9 keeps a whole ratio such as 2 mm / 1 mm at 2).
  int sub[3] = {1, 1, 1};
  if (p.partial_volume)
    for (int d = 0; d < 3; ++d)
      sub[d] = std::max(2, static_cast<int>(std::ceil(g.spacing[d] / p.partial_volume_step_mm - 1e-9)));
  std::uint64_t noise_seed = splitmix64(p.seed ^ 0x6E6F697365ull);
  if (options.noise_stream != 0) noise_seed = splitmix64(noise_seed ^ splitmix64(options.noise_stream * 0x9E3779B97F4A7C15ull));
  const Transform* pull = options.pull_back;
  const auto& contrast = options.contrast;

  for (int k = 0; k < g.size[2]; ++k) {
    progress.update(static_cast<double>(k) / g.size[2], "voxels");
#pragma omp parallel for schedule(dynamic, 4)
    for (int j = 0; j < g.size[1]; ++j)
      for (int i = 0; i < g.size[0]; ++i) {
        const Eigen::Vector3d x = g.voxel_world(i, j, k);
        double sum = 0;
        for (int a = 0; a < sub[0]; ++a)
          for (int b = 0; b < sub[1]; ++b)
            for (int c = 0; c < sub[2]; ++c) {
              const Eigen::Vector3d off((a + 0.5) / sub[0] - 0.5, (b + 0.5) / sub[1] - 0.5, (c + 0.5) / sub[2] - 0.5);
              Eigen::Vector3d s = x + off.cwiseProduct(g.spacing);
              if (pull) s = pull->apply(s);
              const double v = model.clean_intensity_at(s);
              sum += contrast ? contrast(v) : v;
            }
        double v = sum / (sub[0] * sub[1] * sub[2]) * model.bias_at(x);
        if (p.noise_sigma > 0) {
          double n1, n2;
          hashed_normals(noise_seed, g.linear_index(i, j, k), n1, n2);
          v = std::hypot(v + p.noise_sigma * n1, p.noise_sigma * n2);   // Rician magnitude
        }
        image.at(i, j, k) = static_cast<float>(v);
      }
  }
  progress.update(1.0, "voxels");
  return image;
}

BreastPhantom generate_breast_phantom(const BreastPhantomParams& params, Progress& progress) {
  using namespace phantom_label;
  Timer timer;
  const BreastPhantomModel model(params);
  const BreastPhantomParams& p = model.params();
  Geometry g;
  g.spacing = p.voxel_size_mm;
  g.origin = model.fov_min();
  for (int d = 0; d < 3; ++d)
    g.size[d] = static_cast<int>(std::floor((model.fov_max()[d] - model.fov_min()[d]) / g.spacing[d] + 1e-9)) + 1;
  if (static_cast<double>(g.size[0]) * g.size[1] * g.size[2] > 6e8)
    fail("phantom: image of " + std::to_string(g.size[0]) + "x" + std::to_string(g.size[1]) + "x" +
         std::to_string(g.size[2]) + " voxels is too large; use larger voxels");

  BreastPhantom out;
  out.params = p;
  out.labels = LabelImage(g, kBackground);

  {
    SubProgress voxels(progress, 0, 0.8);
    out.image = render_phantom_image(model, g, PhantomRenderOptions{}, voxels);
  }
#pragma omp parallel for schedule(static)
  for (int k = 0; k < g.size[2]; ++k)
    for (int j = 0; j < g.size[1]; ++j)
      for (int i = 0; i < g.size[0]; ++i) out.labels.at(i, j, k) = model.label_at(g.voxel_world(i, j, k));

  // Skin: the body clipped to the box of voxel centres (closed; see skin_surface_mesh).
  progress.update(0.8, "skin mesh");
  Eigen::Vector3d box_min = g.origin, box_max;
  for (int d = 0; d < 3; ++d) box_max[d] = g.origin[d] + (g.size[d] - 1) * g.spacing[d];
  out.skin = skin_surface_mesh(model, box_min, box_max, p.mesh_spacing_mm);

  // Chest wall: the cylinder r = R, parametrised by angle and z, clipped to the box.
  progress.update(0.9, "chest-wall mesh");
  {
    const double R = p.chest_wall_radius_mm;
    const double t0 = std::asin(std::clamp(box_min[0] / R, -1.0, 1.0)), t1 = std::asin(std::clamp(box_max[0] / R, -1.0, 1.0));
    const int nt = std::max(2, static_cast<int>(std::ceil(R * (t1 - t0) / p.mesh_spacing_mm)) + 1);
    const int nz = std::max(2, static_cast<int>(std::ceil((box_max[2] - box_min[2]) / p.mesh_spacing_mm)) + 1);
    for (int b = 0; b < nz; ++b)
      for (int a = 0; a < nt; ++a) {
        const double t = t0 + (t1 - t0) * a / (nt - 1), z = box_min[2] + (box_max[2] - box_min[2]) * b / (nz - 1);
        out.chest_wall.vertices.emplace_back(R * std::sin(t), -R + R * std::cos(t), z);
      }
    for (int b = 0; b + 1 < nz; ++b)
      for (int a = 0; a + 1 < nt; ++a) {
        const int v00 = a + nt * b, v10 = v00 + 1, v01 = v00 + nt, v11 = v01 + 1;
        // Normal = ∂z × ∂θ: radially outward, i.e. anterior.
        out.chest_wall.faces.emplace_back(v00, v01, v10);
        out.chest_wall.faces.emplace_back(v01, v11, v10);
      }
  }

  // Landmarks.
  progress.update(0.95, "landmarks");
  {
    const double R = p.chest_wall_radius_mm, depth = 8;
    auto in_chest_wall = [&](double x_surface, double z) {
      const double t = std::asin(std::clamp(x_surface / R, -1.0, 1.0));
      return Eigen::Vector3d((R - depth) * std::sin(t), -R + (R - depth) * std::cos(t), z);
    };
    out.landmarks.add("nipple", model.nipple());
    out.landmarks.add("tumour", model.tumour_centre());
    out.landmarks.add("sternoclavicular_left", in_chest_wall(20, box_max[2] - 10));
    out.landmarks.add("sternoclavicular_right", in_chest_wall(-20, box_max[2] - 10));
    out.landmarks.add("lower_sternum", in_chest_wall(0, box_min[2] + 10));
    // Internal fibroglandular landmarks: points well inside gland blobs (their own voxel and
    // the neighbourhood are gland), spread by farthest-point selection.
    const double muscle = p.chest_wall_radius_mm + p.pectoral_thickness_mm;
    Rng rng(p.seed ^ 0x4C414E44ull);
    const Eigen::Vector3d c = model.mound_centre();
    std::vector<Eigen::Vector3d> candidates;
    const Eigen::Vector3d s = g.spacing;
    for (int t = 0; t < 200000 && candidates.size() < 400; ++t) {
      Eigen::Vector3d x(c[0] + p.breast_radius_ml_mm * (2 * rng.uniform() - 1), c[1] + p.projection_mm * rng.uniform(),
                        p.breast_radius_cc_mm * (2 * rng.uniform() - 1));
      // Snap to the nearest voxel centre so that the landmark's voxel is certainly gland.
      const Eigen::Vector3d idx = g.to_index(x).array().round().matrix();
      if (!g.inside_index(idx)) continue;
      x = g.to_world(idx);
      // Mid-depth (30% .. 85% of the nipple's height above the muscle) and not at the rim
      // (within 70% of the breast radii of the axis): tissue that moves
      // under a sag, so the landmarks are informative in TRE tables.
      const double height = (model.radial_distance(x) - muscle) / (model.radial_distance(model.nipple()) - muscle);
      const double lateral = std::hypot((x[0] - c[0]) / p.breast_radius_ml_mm, x[2] / p.breast_radius_cc_mm);
      if (height < 0.3 || height > 0.85 || lateral > 0.7) continue;
      bool ok = model.label_at(x) == kFibroglandular;
      for (int d = 0; d < 3 && ok; ++d)
        for (int sign = -1; sign <= 1 && ok; sign += 2) {
          Eigen::Vector3d y = x;
          y[d] += sign * std::max(2.0, s[d]);
          ok = model.label_at(y) == kFibroglandular;
        }
      if (ok) candidates.push_back(x);
    }
    if (candidates.size() < 6) fail("phantom: too little fibroglandular tissue to place 6 gland landmarks");
    std::vector<Eigen::Vector3d> chosen;
    // Start from the candidate nearest the breast's mid-depth point on its axis.
    const Eigen::Vector3d mid(c[0], c[1] + 0.5 * p.projection_mm, 0);
    std::size_t best = 0;
    for (std::size_t q = 1; q < candidates.size(); ++q)
      if ((candidates[q] - mid).norm() < (candidates[best] - mid).norm()) best = q;
    chosen.push_back(candidates[best]);
    while (chosen.size() < 6) {
      double far = -1;
      for (std::size_t q = 0; q < candidates.size(); ++q) {
        double dmin = std::numeric_limits<double>::infinity();
        for (const auto& y : chosen) dmin = std::min(dmin, (candidates[q] - y).norm());
        if (dmin > far) {
          far = dmin;
          best = q;
        }
      }
      chosen.push_back(candidates[best]);
    }
    for (std::size_t q = 0; q < chosen.size(); ++q) out.landmarks.add("gland_" + std::to_string(q + 1), chosen[q]);
  }

  // Summary: label volumes and geometry.
  {
    std::vector<std::size_t> counts(kCount, 0);
    for (short l : out.labels.voxels)
      if (l >= 0 && l < kCount) ++counts[l];
    const double vox = g.spacing.prod();
    nlohmann::json volumes;
    for (short l = 0; l < kCount; ++l) volumes[phantom_label::name(l)] = counts[l] * vox;
    const std::size_t tissue = counts[kFat] + counts[kFibroglandular];
    out.summary["label_volumes_mm3"] = volumes;
    out.summary["size"] = {g.size[0], g.size[1], g.size[2]};
    out.summary["spacing_mm"] = {g.spacing[0], g.spacing[1], g.spacing[2]};
    out.summary["origin_mm"] = {g.origin[0], g.origin[1], g.origin[2]};
    out.summary["fibroglandular_fraction_of_fat_and_gland"] =
        tissue ? static_cast<double>(counts[kFibroglandular]) / tissue : 0.0;
    // The fraction the parameter controls: gland / (fat + gland) inside the breast mound.
    std::size_t mound_tissue = 0, mound_gland = 0;
#pragma omp parallel for schedule(static) reduction(+ : mound_tissue, mound_gland)
    for (std::ptrdiff_t q = 0; q < static_cast<std::ptrdiff_t>(out.labels.voxels.size()); ++q) {
      const short l = out.labels.voxels[q];
      if (l != kFat && l != kFibroglandular) continue;
      const std::size_t uq = static_cast<std::size_t>(q);
      const int i = static_cast<int>(uq % g.size[0]), j = static_cast<int>((uq / g.size[0]) % g.size[1]),
                k = static_cast<int>(uq / (static_cast<std::size_t>(g.size[0]) * g.size[1]));
      if (!model.in_breast_tissue(g.voxel_world(i, j, k))) continue;
      ++mound_tissue;
      mound_gland += l == kFibroglandular;
    }
    out.summary["fibroglandular_fraction"] = mound_tissue ? static_cast<double>(mound_gland) / mound_tissue : 0.0;
    out.summary["breast_tissue_volume_mm3"] = mound_tissue * vox;
    out.summary["skin_mesh"] = {{"vertices", out.skin.vertex_count()}, {"faces", out.skin.face_count()}};
    out.summary["chest_wall_mesh"] = {{"vertices", out.chest_wall.vertex_count()}, {"faces", out.chest_wall.face_count()}};
    out.summary["gland_threshold"] = model.gland_threshold();
    nlohmann::json lm;
    for (const auto& l : out.landmarks.points) lm[l.name] = {l.position[0], l.position[1], l.position[2]};
    out.summary["landmarks_mm"] = lm;
    out.summary["coordinates"] = "world mm RAS+: +x patient left, +y anterior, +z cranial; prone gravity +y";
  }
  progress.update(1.0, "done");
  out.report.filter = "breast-phantom";
  out.report.converged = true;
  out.report.iterations = 0;
  out.report.seconds = timer.seconds();
  out.report.details = out.summary;
  return out;
}

}  // namespace reg
