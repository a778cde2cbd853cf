// reg-phantom: the digital breast phantom with known truth (prone T2-like MRI, labels, skin
// and chest-wall meshes, landmarks) and, with --known-warp, a deformed copy with the exact
// ground-truth displacement fields.
#include <unistd.h>

#include <filesystem>
#include <vector>

#include "common/tool.hpp"
#include "reg/core/error.hpp"
#include "reg/io/landmark_io.hpp"
#include "reg/io/mesh_io.hpp"
#include "reg/io/nifti_io.hpp"
#include "reg/io/report_io.hpp"
#include "reg/phantom/breast_phantom.hpp"
#include "reg/phantom/known_warp.hpp"

namespace fs = std::filesystem;

namespace {

Eigen::Vector3d vec3(const std::vector<double>& v) { return {v[0], v[1], v[2]}; }

// All outputs are written into a staging folder inside DIR and moved into DIR only when every
// file has been written, so a failed run leaves no partial phantom behind.
class Staging {
 public:
  explicit Staging(const fs::path& dir) : dir_(dir), stage_(dir / (".reg-phantom-" + std::to_string(::getpid()))) {
    std::error_code ec;
    fs::remove_all(stage_, ec);
    fs::create_directory(stage_, ec);
    if (ec) reg::fail_file(dir.string(), "cannot write into the output folder (" + ec.message() + ")");
  }
  ~Staging() {
    std::error_code ec;
    fs::remove_all(stage_, ec);
  }
  std::string path(const std::string& name) {
    names_.push_back(name);
    return (stage_ / name).string();
  }
  void commit() {
    for (const auto& n : names_) {
      std::error_code ec;
      fs::rename(stage_ / n, dir_ / n, ec);
      if (ec) reg::fail_file((dir_ / n).string(), "cannot write output (" + ec.message() + ")");
    }
  }

 private:
  fs::path dir_, stage_;
  std::vector<std::string> names_;
};

}  // namespace

int main(int argc, char** argv) {
  regtool::Tool tool("reg-phantom",
                     "Digital breast phantom with known truth: a prone T2-like MRI of the left breast (fat bright, "
                     "fibroglandular darker, muscle dark, Rician noise, optional bias), labels (0 background, 1 fat, "
                     "2 fibroglandular, 3 skin, 4 pectoral muscle, 5 chest wall, 6 tumour), skin and chest-wall "
                     "meshes (PLY) and landmarks (CSV, mm RAS+). World frame: +x patient left (sternum at x = 0), +y "
                     "anterior (prone gravity +y, supine -y), +z cranial.\n\n"
                     "Writes DIR/prone.nii.gz, prone_labels.nii.gz, skin.ply, chest_wall.ply, landmarks.csv, "
                     "phantom.json; with --known-warp also warped.nii.gz, warped_labels.nii.gz, warped_skin.ply, "
                     "warped_chest_wall.ply, warped_landmarks.csv, u_true.nii.gz and u_true_inverse.nii.gz.\n"
                     "Field convention F(x) = M(x + u(x)) (u maps fixed to moving, mm): u_true has fixed = warped, "
                     "moving = prone (warped(x) = prone(x + u_true(x))); u_true_inverse has fixed = prone, moving = "
                     "warped.",
                     "reg-phantom -o phantom --seed 3 --voxel-size 1.5 1.5 2.5 --known-warp --warp-amplitude 20");
  std::string out_dir;
  reg::BreastPhantomParams p;
  reg::KnownWarpParams w;
  std::vector<double> voxel, radii, tumour_centre;
  bool known_warp = false, no_partial_volume = false, ascii = false, int16 = false;
  auto& app = tool.app;
  app.add_option("-o,--output", out_dir, "Output folder (created if missing)")->required();
  app.add_option("--seed", p.seed, "Seed of texture, noise, bias and gland landmarks")->capture_default_str();
  app.add_option("--voxel-size", voxel, "Voxel size X Y Z in mm (default 0.684 0.684 2.5)")->expected(3);
  app.add_option("--breast-radii", radii, "Breast semi-axes ML CC in mm (default 60 55)")->expected(2);
  app.add_option("--projection", p.projection_mm, "Chest wall to nipple (mm)")->capture_default_str();
  app.add_option("--breast-centre-x", p.breast_centre_x_mm, "Breast axis distance from the midline (mm)")
      ->capture_default_str();
  app.add_option("--chest-wall-radius", p.chest_wall_radius_mm, "Chest-wall curvature radius (mm)")->capture_default_str();
  app.add_option("--pectoral-thickness", p.pectoral_thickness_mm, "Pectoral muscle thickness (mm)")->capture_default_str();
  app.add_option("--subcutaneous-thickness", p.subcutaneous_thickness_mm, "Fat + skin over the thorax (mm)")
      ->capture_default_str();
  app.add_option("--skin-thickness", p.skin_thickness_mm, "Skin thickness (mm)")->capture_default_str();
  app.add_option("--tumour-centre", tumour_centre, "Tumour centre X Y Z (mm RAS+; default upper outer quadrant)")
      ->expected(3);
  app.add_option("--tumour-diameter", p.tumour_diameter_mm, "Tumour diameter (mm)")->capture_default_str();
  app.add_option("--fibroglandular-fraction", p.fibroglandular_fraction, "Gland / (fat + gland) in the breast")
      ->capture_default_str();
  app.add_option("--texture-scale", p.texture_scale_mm, "Typical wavelength of the gland texture (mm)")
      ->capture_default_str();
  app.add_option("--noise", p.noise_sigma, "Rician noise sigma (fat = 800); 0: none")->capture_default_str();
  app.add_option("--bias", p.bias_amplitude, "Peak relative amplitude of a smooth bias field; 0: none")
      ->capture_default_str();
  app.add_option("--medial-extent", p.medial_extent_mm, "Field of view past the midline (mm)")->capture_default_str();
  app.add_option("--chest-wall-depth", p.chest_wall_depth_mm, "Chest wall shown behind the muscle (mm)")
      ->capture_default_str();
  app.add_option("--margin", p.margin_mm, "Field of view margin around the breast (mm)")->capture_default_str();
  app.add_flag("--no-partial-volume", no_partial_volume, "Sample each voxel at its centre only");
  app.add_option("--mesh-spacing", p.mesh_spacing_mm, "Skin and chest-wall mesh spacing (mm)")->capture_default_str();
  app.add_flag("--ascii-ply", ascii, "Write ASCII PLY (default binary)");
  app.add_flag("--int16", int16, "Write the images as int16 (rounded; smaller files) instead of float32");
  app.add_flag("--known-warp", known_warp, "Also write the phantom after a known prone-to-supine-like warp");
  app.add_option("--warp-amplitude", w.amplitude_mm, "Nipple sag towards the chest wall (mm)")->capture_default_str();
  app.add_option("--warp-lateral", w.lateral_fraction, "Lateral swing / amplitude")->capture_default_str();
  app.add_option("--warp-cranial", w.cranial_fraction, "Cranial shift / amplitude")->capture_default_str();
  app.add_option("--warp-bumps", w.random_bumps, "Random local bumps")->capture_default_str();
  app.add_option("--warp-seed", w.seed, "Seed of the random bumps")->capture_default_str();
  app.add_option("--warp-border-motion", w.border_motion_mm,
                 "A last smooth step that moves the field of view's borders too (mm at the centre; 0.45-0.8x of it at "
                 "the borders, where the warp otherwise vanishes): pairs like two real scans")
      ->capture_default_str();
  std::string render = "resample";
  app.add_option("--render", render,
                 "How warped.nii.gz is made: resample (the prone image pulled back by cubic B-spline, same noise) or "
                 "analytic (rendered from the analytic anatomy at the warped positions, per partial-volume sub-sample, "
                 "with its own noise realisation: no interpolation inverse crime for registration tests)")
      ->check(CLI::IsMember({"resample", "analytic"}))
      ->capture_default_str();

  return tool.run(argc, argv, [&] {
    if (!voxel.empty()) p.voxel_size_mm = vec3(voxel);
    if (!radii.empty()) {
      p.breast_radius_ml_mm = radii[0];
      p.breast_radius_cc_mm = radii[1];
    }
    if (!tumour_centre.empty()) p.tumour_centre_mm = vec3(tumour_centre);
    p.partial_volume = !no_partial_volume;
    p.validate();
    // Check the warp can be built before the long generation.
    const reg::BreastPhantomModel model(p);
    reg::KnownWarp warp;
    if (known_warp) warp = reg::KnownWarp::for_phantom(model, w);

    std::error_code ec;
    fs::create_directories(out_dir, ec);
    if (ec || !fs::is_directory(out_dir)) reg::fail_file(out_dir, "cannot create the output folder");
    Staging stage(out_dir);

    reg::SubProgress gen(tool.progress(), 0, known_warp ? 0.6 : 0.9);
    const reg::BreastPhantom ph = reg::generate_breast_phantom(p, gen);
    const auto ply = ascii ? reg::PlyEncoding::Ascii : reg::PlyEncoding::Binary;
    nlohmann::json doc;
    doc["generator"] = "reg-phantom";
    doc["params"] = ph.params.to_json();
    doc["phantom"] = ph.summary;
    doc["labels"] = {{"0", "background"}, {"1", "fat"}, {"2", "fibroglandular"}, {"3", "skin"},
                     {"4", "pectoral_muscle"}, {"5", "chest_wall"}, {"6", "tumour"}};
    doc["coordinates"] = "world mm RAS+: +x patient left, +y anterior, +z cranial; prone gravity +y, supine -y";
    doc["report"] = ph.report.to_json();

    tool.progress().update(known_warp ? 0.6 : 0.9, "writing");
    const auto voxel_type = int16 ? reg::VoxelType::Int16 : reg::VoxelType::Float32;
    reg::write_image(stage.path("prone.nii.gz"), ph.image, voxel_type);
    reg::write_labels(stage.path("prone_labels.nii.gz"), ph.labels);
    reg::write_triangle_mesh(stage.path("skin.ply"), ph.skin, ply);
    reg::write_triangle_mesh(stage.path("chest_wall.ply"), ph.chest_wall, ply);
    reg::write_landmarks(stage.path("landmarks.csv"), ph.landmarks);

    nlohmann::json figures = {{"phantom", ph.summary}, {"seconds", ph.report.seconds}};
    if (known_warp) {
      reg::SubProgress wp(tool.progress(), 0.65, 0.95);
      reg::WarpRenderOptions ro;
      ro.render = reg::parse_warp_render(render);
      const reg::WarpedPhantom warped = reg::apply_known_warp(ph, warp, wp, ro);
      reg::write_image(stage.path("warped.nii.gz"), warped.image, voxel_type);
      reg::write_labels(stage.path("warped_labels.nii.gz"), warped.labels);
      reg::write_triangle_mesh(stage.path("warped_skin.ply"), warped.skin, ply);
      reg::write_triangle_mesh(stage.path("warped_chest_wall.ply"), warped.chest_wall, ply);
      reg::write_landmarks(stage.path("warped_landmarks.csv"), warped.landmarks);
      reg::write_field(stage.path("u_true.nii.gz"), warped.u_true);
      reg::write_field(stage.path("u_true_inverse.nii.gz"), warped.u_true_inverse);
      doc["known_warp"] = {{"params", w.to_json()}, {"render", render}, {"report", warped.report.to_json()}};
      figures["known_warp"] = warped.report.details;
      tool.note("known warp: " + std::to_string(warp.steps().size()) + " steps, max |u| " +
                std::to_string(warped.max_displacement_mm) + " mm, min det J " +
                std::to_string(warped.min_det_jacobian) + ", inverse residual " +
                std::to_string(warped.max_inverse_residual_mm) + " mm");
    }
    reg::write_json(stage.path("phantom.json"), doc);
    stage.commit();
    tool.progress().update(1, "done");
    tool.report(figures);
  });
}
