#pragma once
// A small, coarse breast phantom (1.5 x 1.5 x 2.5 mm voxels, 45/40 mm breast radii): quick
// enough for unit tests under the sanitizers. Tests change the few fields they care about.
#include "reg/phantom/breast_phantom.hpp"

namespace regtest {

inline reg::BreastPhantomParams small_phantom_params() {
  reg::BreastPhantomParams p;
  p.breast_radius_ml_mm = 45;
  p.breast_radius_cc_mm = 40;
  p.projection_mm = 50;
  p.breast_centre_x_mm = 60;
  p.medial_extent_mm = 25;
  p.chest_wall_depth_mm = 12;
  p.margin_mm = 6;
  p.voxel_size_mm = {1.5, 1.5, 2.5};
  return p;
}

}  // namespace regtest
