#pragma once
// The FFD's affine stage (FfdParams::affine_first, ffd_registration.hpp; session 17): an
// AffineRegistration before the lattice levels, whose result becomes their initial transform.
#include <nlohmann/json.hpp>
#include "reg/register/ffd_registration.hpp"

namespace reg::detail {

struct AffineFirstStage {
  TransformPtr initial;      // what the lattice levels refine: the stage's affine, or `initial` unchanged
  nlohmann::json report;     // null when the stage is off; else {model, matrix_ras, registration}
};

// Runs the stage of p.affine_first (None: returns `initial` and a null report). `initial` must be
// null or an AffineTransform when the stage is on (reg::Error otherwise: an FE warp cannot be
// refined by an affine and then kept exact). Errors of the registration itself (constant images,
// an empty mask, no overlap) are AffineRegistration's, prefixed "ffd: affine first: ".
// `smoothing`: the lattice levels' (ffd_resolve_smoothing), applied to the stage's images too.
AffineFirstStage run_affine_first(const FfdParams& p, const FfdSmoothing& smoothing, const ImageF& fixed,
                                  const ImageF& moving, const Mask* mask, const TransformPtr& initial,
                                  Progress& progress);

}  // namespace reg::detail
