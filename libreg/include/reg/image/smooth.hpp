#pragma once
// Separable Gaussian smoothing of an image in world units: σ in mm along each grid axis (the
// kernel in voxels is σ / spacing per axis, truncated at 3σ, at least one voxel each side; the
// border clamps to the edge voxel). Non-finite voxels (NaN, ±inf: "no data") take no part: they
// stay non-finite, and a finite voxel next to them is the normalised average of its finite
// neighbours (normalised convolution, Knutsson & Westin 1993). σ ≤ 0 returns the image unchanged.
// Where no neighbour is skipped the value is the plain weighted sum (bit-identical to a smoothing
// that does not look for gaps). An axis with σ ≤ 0 is left as it is.
#include "reg/image/image.hpp"

namespace reg {

ImageF gaussian_smooth(const ImageF& image, const Eigen::Vector3d& sigma_mm);  // σ per grid axis (i, j, k)
ImageF gaussian_smooth(const ImageF& image, double sigma_mm);                  // the same σ along every axis

}  // namespace reg
