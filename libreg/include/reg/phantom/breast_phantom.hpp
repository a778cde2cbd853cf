#pragma once
// Digital breast phantom with known anatomy: a prone T2-like MRI of ONE (the left) breast,
// its label image, the skin and chest-wall surfaces and named landmarks.
//
// Coordinates: world mm, NIfTI RAS+, image direction identity:
//   +x  patient left   (the sternum/midline is the plane x = 0; the breast lies at x > 0,
//                        so the medial side of the breast is towards −x)
//   +y  anterior        (the breast protrudes along +y from the chest wall)
//   +z  cranial         (z = 0 is the level of the breast centre and nipple)
// Gravity: prone (patient face down, the acquisition modelled here) pulls along +y;
// supine pulls along −y.
//
// Anatomy (all analytic, defined in continuous space, so a phantom at another voxel size
// has the same anatomy):
//  * chest wall: the inside of a cylinder of radius `chest_wall_radius_mm` about the z axis
//    through (0, −R, ·), so the chest-wall surface passes through the origin at the
//    sternum; ribs (bands along z), intercostal tissue and, deeper, lung-like dark tissue,
//    all label kChestWall;
//  * pectoral muscle: a layer of `pectoral_thickness_mm` on the chest wall;
//  * subcutaneous fat of `subcutaneous_thickness_mm` over the thorax, and the breast mound:
//    a half-ellipsoid (semi-axes: medio-lateral, projection, cranio-caudal) whose centre is
//    on the chest-wall surface at x = `breast_centre_x_mm`, joined to the thorax by a smooth
//    union (the fold);
//  * skin: the outer `skin_thickness_mm` of the body;
//  * fibroglandular tissue: a smooth random field from the seed (sum of random plane waves
//    with wavelengths about `texture_scale_mm`), biased to be denser near the breast axis,
//    thresholded so that it fills `fibroglandular_fraction` of the breast tissue inside the
//    mound; a thin subcutaneous and retromammary fat layer stays free of it;
//  * tumour: a sphere.
// The image is the noise-free T2-like intensity (partial-volume averaged over sub-samples of
// each voxel) times an optional smooth bias field, with Rician noise of `noise_sigma`.
#include <Eigen/Core>
#include <cstdint>
#include <functional>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "reg/core/progress.hpp"
#include "reg/core/report.hpp"
#include "reg/image/image.hpp"
#include "reg/mesh/point_set.hpp"
#include "reg/mesh/triangle_mesh.hpp"
#include "reg/transform/transform.hpp"

namespace reg {

// Label codes of the phantom's label image.
namespace phantom_label {
inline constexpr short kBackground = 0;
inline constexpr short kFat = 1;
inline constexpr short kFibroglandular = 2;
inline constexpr short kSkin = 3;
inline constexpr short kPectoralMuscle = 4;
inline constexpr short kChestWall = 5;   // ribs, intercostal tissue and lung behind the muscle
inline constexpr short kTumour = 6;
inline constexpr short kCount = 7;
const char* name(short label);           // "fat", "fibroglandular", ... ("unknown" otherwise)
}  // namespace phantom_label

// T2-like intensities (arbitrary units, fat = 800).
struct PhantomIntensities {
  double background = 0;
  double fat = 800;
  double fibroglandular = 300;
  double skin = 550;
  double pectoral_muscle = 170;
  double rib = 420;            // rib marrow
  double intercostal = 220;    // intercostal muscle between the ribs
  double lung = 30;            // deep chest wall
  double tumour = 480;
  double texture_amplitude = 0.04;   // relative smooth variation inside fat and gland
};

struct BreastPhantomParams {
  std::uint64_t seed = 1;                    // texture, noise, bias and gland landmarks
  // Breast mound (mm).
  double breast_radius_ml_mm = 60;           // medio-lateral semi-axis
  double breast_radius_cc_mm = 55;           // cranio-caudal semi-axis
  double projection_mm = 65;                 // chest wall → nipple along +y at the breast centre
  double breast_centre_x_mm = 80;            // lateral distance of the breast axis from the midline
  // Thorax (mm).
  double chest_wall_radius_mm = 180;         // curvature radius of the chest wall
  double pectoral_thickness_mm = 10;
  double subcutaneous_thickness_mm = 12;     // body surface over the muscle, outside the mound
  double skin_thickness_mm = 1.5;
  double fold_radius_mm = 8;                 // smooth-union radius where the mound meets the thorax
  double chest_wall_depth_mm = 30;           // how much chest wall the field of view shows
  double medial_extent_mm = 35;              // field of view past the midline (−x)
  // Fibroglandular tissue.
  double fibroglandular_fraction = 0.3;      // of the breast tissue (fat + gland) in the mound, (0, 0.8]
  double texture_scale_mm = 10;              // typical wavelength of the gland texture
  double gland_free_layer_mm = 4;            // subcutaneous/retromammary fat without gland
  // Tumour: centre (mm RAS+; default: in the upper outer quadrant, mid-depth) and diameter.
  std::optional<Eigen::Vector3d> tumour_centre_mm;
  double tumour_diameter_mm = 15;
  // Image.
  Eigen::Vector3d voxel_size_mm{0.684, 0.684, 2.5};
  double margin_mm = 15;                     // field of view around the breast
  bool partial_volume = true;                // average sub-samples ≤ partial_volume_step_mm apart inside a voxel
  double noise_sigma = 10;                   // Rician noise (intensity units); 0: none
  double bias_amplitude = 0;                 // peak relative amplitude of a smooth bias field; 0: none
  PhantomIntensities intensities;
  // Meshes.
  double mesh_spacing_mm = 1.0;              // grid spacing of the skin isosurface and chest-wall mesh
  // Partial volume: per axis, ceil(voxel size / step) sub-samples, and at least 2, so that the
  // sub-samples are at most `step` apart and no voxel is point-sampled (a point-sampled render
  // puts every edge on the voxel grid: two renders on grids half a voxel apart then differ at
  // every edge; session 7, docs/register.md). 1 mm: 2 x 2 x 3 at 0.684 x 0.684 x 2.5 mm and at
  // 1.368 or 2 mm in-plane; voxel sizes that are whole or half millimetres render as before.
  double partial_volume_step_mm = 1.0;

  nlohmann::json to_json() const;
  // Throws reg::Error with one clear line for non-positive sizes, fractions out of range,
  // a tumour with zero diameter or not inside the breast tissue, and so on.
  void validate() const;
};

// The continuous anatomy: evaluate labels, clean intensities and distances anywhere.
class BreastPhantomModel {
 public:
  explicit BreastPhantomModel(BreastPhantomParams params);   // validates

  const BreastPhantomParams& params() const { return p_; }
  // Signed distance-like function of the body's outer (skin) surface: < 0 inside, mm;
  // |∇| = 1 on the surface, accurate to first order near it.
  double body_function(const Eigen::Vector3d& x) const;
  // Distance (mm) below the skin surface, first-order accurate near the surface
  // (−body_function/|∇body_function|); negative outside.
  double skin_depth(const Eigen::Vector3d& x) const;
  // Radial distance from the chest-wall cylinder's axis (mm); the chest-wall surface is at
  // chest_wall_radius_mm.
  double radial_distance(const Eigen::Vector3d& x) const;
  // The mound ellipsoid's function (< 0 inside; ≈ distance near its surface).
  double mound_function(const Eigen::Vector3d& x) const;
  // Smooth gland field: tissue is fibroglandular where gland_field > gland_threshold().
  double gland_field(const Eigen::Vector3d& x) const;
  double gland_threshold() const { return gland_threshold_; }
  short label_at(const Eigen::Vector3d& x) const;
  double clean_intensity_at(const Eigen::Vector3d& x) const;   // noise- and bias-free
  double bias_at(const Eigen::Vector3d& x) const;              // multiplicative, 1 when off
  // True inside the breast tissue (fat or gland inside the mound, anterior of the muscle,
  // below the skin) — where the tumour must lie.
  bool in_breast_tissue(const Eigen::Vector3d& x) const;

  Eigen::Vector3d tumour_centre() const { return tumour_centre_; }
  Eigen::Vector3d nipple() const { return nipple_; }
  Eigen::Vector3d mound_centre() const { return mound_centre_; }   // on the chest-wall surface
  // World box [min, max] (mm) of the field of view (voxel centres lie inside it).
  Eigen::Vector3d fov_min() const { return fov_min_; }
  Eigen::Vector3d fov_max() const { return fov_max_; }

 private:
  struct Wave { Eigen::Vector3d k; double phase; };
  double texture(const std::vector<Wave>& waves, const Eigen::Vector3d& x) const;
  double chest_wall_intensity(const Eigen::Vector3d& x) const;

  BreastPhantomParams p_;
  Eigen::Vector3d mound_centre_, nipple_, tumour_centre_, fov_min_, fov_max_;
  std::vector<Wave> gland_waves_, fat_waves_;
  Eigen::Matrix<double, 10, 1> bias_coefficients_;
  double gland_threshold_ = 0;
};

struct BreastPhantom {
  BreastPhantomParams params;     // as used (tumour centre resolved)
  ImageF image;                   // prone T2-like MRI
  LabelImage labels;              // phantom_label codes
  TriangleMesh skin;              // outer body surface clipped to the field of view: closed,
                                  // outward; its faces on the box planes close it
  TriangleMesh chest_wall;        // posterior surface of the pectoral muscle (open, normals anterior)
  PointSet landmarks;             // nipple, tumour, sternoclavicular_left/right, lower_sternum, gland_1..6
  nlohmann::json summary;         // label volumes (mm³), geometry, mesh sizes
  Report report;
};

// How an MR image of the analytic anatomy is rendered on a grid (render_phantom_image).
// The defaults give generate_breast_phantom's prone image. Each voxel is the mean, over its
// partial-volume sub-samples s (about 1 mm apart; one at the centre without partial volume),
// of contrast(clean_intensity_at(pull_back(s))), times the bias field at the voxel centre (the
// scanner's frame: the coil does not move with the tissue), with Rician noise of noise_sigma.
struct PhantomRenderOptions {
  // Where the anatomy is sampled: pull_back(s) for a sub-sample s of the rendered grid (mm RAS+
  // → prone mm RAS+), e.g. the inverse of a known warp, so the image shows the deformed
  // anatomy without resampling an image (no interpolation). Null: the prone anatomy itself.
  // The transform must outlive the call.
  const Transform* pull_back = nullptr;
  // A second contrast: a map of the noise- and bias-free tissue signal (T2-like units), applied
  // to every sub-sample BEFORE the partial-volume average, as a real voxel averages its tissues'
  // signals in that contrast. Empty: the T2-like signal itself.
  std::function<double(double)> contrast;
  // Noise realisation: 0 is the phantom's own (that of generate_breast_phantom's image); any
  // other value an independent one (another acquisition).
  std::uint64_t noise_stream = 0;
};

// Renders the phantom's image on grid `g` (any grid; OpenMP, deterministic for any thread
// count). Labels are not rendered: use model.label_at(pull_back(voxel centre)).
ImageF render_phantom_image(const BreastPhantomModel& model, const Geometry& g, const PhantomRenderOptions& options,
                            Progress& progress);

// Generates the phantom. Deterministic for a given parameter set (also across thread counts).
BreastPhantom generate_breast_phantom(const BreastPhantomParams& params, Progress& progress);

// The skin surface of `model` clipped to the box [box_min, box_max] (mm): a closed, outward-
// oriented triangle mesh whose top is the skin (vertices on the analytic surface to 1e-7 mm,
// a structured grid of `spacing_mm` in x and z) and whose other faces lie on the box planes.
// Requires the body to span, over every (x, z) of the box, y from box_min.y up to one skin
// height below box_max.y (true for the phantom's field of view).
TriangleMesh skin_surface_mesh(const BreastPhantomModel& model, const Eigen::Vector3d& box_min,
                               const Eigen::Vector3d& box_max, double spacing_mm);

// The grid of the phantom image for `params` (validated).
Geometry phantom_geometry(const BreastPhantomParams& params);

}  // namespace reg
