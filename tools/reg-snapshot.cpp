// reg-snapshot: a PNG picture of an image slice with optional label/mask contours, displacement
// arrows, a Jacobian-determinant colour map, a checkerboard or difference with a second image,
// and landmarks. World coordinates (mm RAS+) throughout; radiological display orientation.
#include <cmath>
#include <opencv2/imgproc.hpp>
#include <vector>

#include "common/tool.hpp"
#include "reg/core/error.hpp"
#include "reg/io/atomic_file.hpp"
#include "reg/io/landmark_io.hpp"
#include "reg/io/nifti_io.hpp"
#include "reg/transform/jacobian.hpp"
#include "reg/viz/render.hpp"

int main(int argc, char** argv) {
  regtool::Tool tool("reg-snapshot",
                     "PNG slice of an image (axial, coronal, sagittal or all three) at a world position, with square "
                     "pixels (correct aspect for anisotropic voxels) and window/level; optional label or mask "
                     "contours, in-plane displacement arrows, a det J colour map of a field (blue < 1 < red, black = "
                     "folding), a checkerboard or difference with a second image, and landmarks near the plane.\n"
                     "Display: axial/coronal show patient right on the left (radiological), anterior/cranial up; "
                     "sagittal shows anterior on the left. Field convention F(x) = M(x + u(x)) (u in mm, fixed to "
                     "moving); arrows start at x and point along the in-plane part of u(x).",
                     "reg-snapshot prone.nii.gz -o axial.png --overlay-labels prone_labels.nii.gz --field u.nii.gz "
                     "--plane axial --at 80 0 10");
  std::string image_path, out, labels_path, mask_path, field_path, checker_path, diff_path, landmarks_path, title;
  std::string plane_text = "axial";
  std::vector<double> at, jac_range;
  double window = 0, level = 0, pixel = 0, arrow_scale = 1, diff_range = 0, slab = 2.5;
  int arrow_step = 16, tile = 32;
  bool jacobian = false, no_arrows = false;
  auto& app = tool.app;
  app.add_option("image", image_path, "Image (NIfTI)")->required();
  app.add_option("-o,--output", out, "Output picture (.png)")->required();
  app.add_option("--plane", plane_text, "axial | coronal | sagittal | all")->capture_default_str();
  app.add_option("--at", at, "World point X Y Z (mm) the planes pass through (default: image centre)")->expected(3);
  app.add_option("--window", window, "Display window (default: 1%..99.5% percentiles)");
  app.add_option("--level", level, "Display level (centre of the window)");
  app.add_option("--pixel", pixel, "Pixel size in mm (default: finest in-plane voxel spacing)");
  app.add_option("--overlay-labels", labels_path, "Label image: coloured contours of every label");
  app.add_option("--mask", mask_path, "Mask: yellow contour");
  app.add_option("--field", field_path, "Displacement field (5-D NIfTI, mm): in-plane arrows");
  app.add_flag("--jacobian", jacobian, "Show det J of --field as a colour map instead of the image");
  app.add_option("--jacobian-range", jac_range, "det J colour range LOW HIGH (default 0.5 2)")->expected(2);
  app.add_flag("--no-arrows", no_arrows, "With --field, do not draw arrows");
  app.add_option("--arrow-step", arrow_step, "Pixels between arrows")->capture_default_str();
  app.add_option("--arrow-scale", arrow_scale, "Arrow length / displacement")->capture_default_str();
  app.add_option("--checkerboard", checker_path, "Second image: checkerboard of the two");
  app.add_option("--tile", tile, "Checkerboard tile size (pixels)")->capture_default_str();
  app.add_option("--difference", diff_path, "Second image: colour map of IMAGE - second");
  app.add_option("--difference-range", diff_range, "Difference colour range +-R (default: the window)");
  app.add_option("--landmarks", landmarks_path, "Landmarks (.csv/.fcsv): marked when within --slab mm of the plane");
  app.add_option("--slab", slab, "Landmark distance from the plane (mm)")->capture_default_str();
  app.add_option("--title", title, "Caption");

  return tool.run(argc, argv, [&] {
    reg::require(!(jacobian && field_path.empty()), "--jacobian needs --field");
    reg::require(checker_path.empty() || diff_path.empty(), "--checkerboard and --difference exclude each other");
    reg::require_writable(out);
    if (out.size() < 4 || out.compare(out.size() - 4, 4, ".png") != 0) reg::fail_file(out, "output must end in .png");
    const reg::ImageF image = reg::read_image(image_path);
    reg::LabelImage labels;
    reg::Mask mask;
    reg::DisplacementField field;
    reg::ImageF second, det;
    reg::PointSet landmarks;
    if (!labels_path.empty()) labels = reg::read_labels(labels_path);
    if (!mask_path.empty()) mask = reg::read_mask(mask_path);
    if (!field_path.empty()) field = reg::read_field(field_path);
    if (!checker_path.empty()) second = reg::read_image(checker_path);
    if (!diff_path.empty()) second = reg::read_image(diff_path);
    if (!landmarks_path.empty()) landmarks = reg::read_landmarks(landmarks_path);
    if (jacobian) det = reg::jacobian_determinant(field);
    reg::WindowLevel wl = reg::WindowLevel::automatic(image);
    if (window > 0) wl.window = window;
    if (app.count("--level")) wl.level = level;
    reg::require(std::isfinite(wl.window) && wl.window > 0, "--window must be positive");
    const Eigen::Vector3d point = at.empty() ? reg::image_centre(image.geometry) : Eigen::Vector3d(at[0], at[1], at[2]);
    if (!image.geometry.inside_index(image.geometry.to_index(point)))
      reg::fail_file(image_path, "--at (" + std::to_string(point.x()) + ", " + std::to_string(point.y()) + ", " +
                                     std::to_string(point.z()) + ") mm lies outside the image");
    std::vector<reg::Plane> planes;
    if (plane_text == "all") planes = {reg::Plane::Axial, reg::Plane::Coronal, reg::Plane::Sagittal};
    else planes = {reg::parse_plane(plane_text)};
    double low = 0.5, high = 2.0;
    if (!jac_range.empty()) {
      low = jac_range[0];
      high = jac_range[1];
    }

    std::vector<cv::Mat> panels;
    nlohmann::json figures = nlohmann::json::array();
    for (const reg::Plane plane : planes) {
      const reg::SliceGrid s = reg::slice_grid(image.geometry, plane, point, pixel);
      cv::Mat pic, legend;
      if (jacobian) {
        cv::Mat full = reg::render_jacobian(det, s, low, high, true);
        pic = full(cv::Rect(0, 0, s.width, s.height)).clone();
        legend = full(cv::Rect(s.width, 0, full.cols - s.width, full.rows)).clone();
      } else if (!checker_path.empty()) {
        pic = reg::render_checkerboard(image, second, s, wl, tile);
      } else if (!diff_path.empty()) {
        cv::Mat full = reg::render_difference(image, second, s, diff_range > 0 ? diff_range : 0.5 * wl.window, true);
        pic = full(cv::Rect(0, 0, s.width, s.height)).clone();
        legend = full(cv::Rect(s.width, 0, full.cols - s.width, full.rows)).clone();
      } else {
        pic = reg::render_image(image, s, wl);
      }
      std::size_t contour_px = 0, arrows = 0, marks = 0;
      if (!labels.empty()) contour_px += reg::overlay_label_contours(pic, labels, s);
      if (!mask.empty()) contour_px += reg::overlay_mask_contour(pic, mask, s);
      if (!field.empty() && !no_arrows) {
        reg::ArrowParams ap;
        ap.step_px = arrow_step;
        ap.scale = arrow_scale;
        arrows = reg::draw_field_arrows(pic, field, s, ap);
      }
      for (const auto& l : landmarks.points) {
        if (std::abs(s.distance(l.position)) > slab) continue;
        const Eigen::Vector2d px = s.pixel(l.position);
        const cv::Point c(static_cast<int>(std::lround(px[0])), static_cast<int>(std::lround(px[1])));
        cv::drawMarker(pic, c, cv::Scalar(0, 255, 255), cv::MARKER_CROSS, 9, 1);
        cv::putText(pic, l.name, c + cv::Point(5, -4), cv::FONT_HERSHEY_SIMPLEX, 0.3, cv::Scalar(0, 255, 255), 1,
                    cv::LINE_AA);
        ++marks;
      }
      std::string cap = std::string(reg::plane_name(plane));
      const int n = plane == reg::Plane::Axial ? 2 : (plane == reg::Plane::Coronal ? 1 : 0);
      cap += std::string(" ") + "xyz"[n] + "=" + std::to_string(static_cast<int>(std::lround(point[n]))) + "mm";
      if (!title.empty()) cap = title + "  " + cap;
      reg::caption(pic, cap);
      panels.push_back(pic);
      if (!legend.empty()) panels.push_back(legend);
      figures.push_back({{"plane", reg::plane_name(plane)}, {"width", s.width}, {"height", s.height},
                         {"pixel_mm", s.pixel_mm}, {"contour_pixels", contour_px}, {"arrows", arrows},
                         {"landmarks", marks}});
    }
    const cv::Mat picture = panels.size() == 1 ? panels[0] : reg::side_by_side(panels, 4);
    reg::write_png(out, picture);
    tool.report({{"output", out}, {"width", picture.cols}, {"height", picture.rows}, {"panels", figures}});
  });
}
