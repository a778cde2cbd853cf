#include "ffd_affine_first.hpp"

#include <algorithm>
#include <cstdio>
#include <memory>
#include <string>

#include "reg/core/error.hpp"
#include "reg/transform/affine_transform.hpp"

namespace reg {

const char* ffd_affine_first_name(FfdAffineFirst a) {
  switch (a) {
    case FfdAffineFirst::None: return "none";
    case FfdAffineFirst::Rigid: return "rigid";
    case FfdAffineFirst::Affine: return "affine";
  }
  return "?";
}

FfdAffineFirst parse_ffd_affine_first(const std::string& name) {
  if (name == "none") return FfdAffineFirst::None;
  if (name == "rigid") return FfdAffineFirst::Rigid;
  if (name == "affine") return FfdAffineFirst::Affine;
  fail("unknown affine-first value '" + name + "' (none, rigid, affine)");
}

AffineParams ffd_affine_first_params(const FfdParams& p, const Geometry& fixed, const FfdSmoothing& smoothing) {
  AffineParams a;
  a.rigid = p.affine_first == FfdAffineFirst::Rigid;
  a.metric = p.metric;
  a.bins = p.bins;
  a.interpolation = p.interpolation;
  a.clip_low_percentile = p.clip_low_percentile;
  a.clip_high_percentile = p.clip_high_percentile;
  a.smoothing_fixed_mm = smoothing.fixed_mm;
  a.smoothing_moving_mm = smoothing.moving_mm;
  // A global model needs far fewer samples than a lattice: the cap keeps the stage at a fraction of
  // the lattice levels' CPU (1.368 mm phantom whose borders move, 1.05M voxels: the affine alone
  // 3.5 s with every voxel, +0.8 s for the stage at the cap; the FFD after it 0.216 against 0.221 mm).
  const double voxels = static_cast<double>(fixed.voxel_count());
  a.sampling = std::min(1.0, static_cast<double>(kFfdAffineFirstMaxSamples) / std::max(1.0, voxels));
  return a;
}

namespace detail {

AffineFirstStage run_affine_first(const FfdParams& p, const FfdSmoothing& smoothing, const ImageF& fixed,
                                  const ImageF& moving, const Mask* mask, const TransformPtr& initial,
                                  Progress& progress) {
  if (p.affine_first == FfdAffineFirst::None) return {initial, nullptr};
  const auto* affine_initial = dynamic_cast<const AffineTransform*>(initial.get());
  require(!initial || affine_initial,
          std::string("ffd: affine first (") + ffd_affine_first_name(p.affine_first) +
              ") needs an affine initial transform or none; this one is not affine (run without --affine-first, "
              "or compose the affine first)");
  AffineRegistration stage(ffd_affine_first_params(p, fixed.geometry, smoothing));
  if (affine_initial) stage.initial(*affine_initial);
  if (mask) stage.fixed_mask(*mask);
  AffineResult r;
  try {
    r = stage.run(fixed, moving, progress);
  } catch (const Error& e) {
    fail(std::string("ffd: affine first: ") + e.what());
  }
  // The motion at the fixed image's centre (the matrix's own translation is about the origin).
  Eigen::Vector3d lo, hi;
  fixed.geometry.world_bounds(lo, hi);
  const Eigen::Vector3d centre = 0.5 * (lo + hi);
  const Eigen::Vector3d t = r.transform.apply(centre) - centre;
  char line[200];
  std::snprintf(line, sizeof line, "ffd: affine first (%s): %.3f %.3f %.3f mm at the fixed image's centre, %d iterations%s",
                ffd_affine_first_name(p.affine_first), t[0], t[1], t[2], r.report.iterations,
                r.report.converged ? "" : " (not converged)");
  progress.message(line);
  nlohmann::json report = {{"model", ffd_affine_first_name(p.affine_first)},
                           {"matrix_ras", matrix_ras_json(r.transform)},
                           {"registration", r.report.to_json()}};
  return {std::make_shared<AffineTransform>(r.transform), std::move(report)};
}

}  // namespace detail
}  // namespace reg
