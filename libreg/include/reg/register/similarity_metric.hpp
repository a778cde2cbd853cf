#pragma once
// The intensity similarity measures shared by the affine and FFD registrations.
//   NMI: normalised mutual information (H(F)+H(M))/H(F,M) (Studholme et al. 1999), cubic B-spline
//        Parzen joint histogram; any intensity relationship (multi-modal).
//   SSD: mean squared difference with intensities in units of the fixed image's clipped range.
//   NCC: Pearson correlation (linear intensity relationship).
#include <string>

namespace reg {

enum class SimilarityMetric { NMI, SSD, NCC };

// How the moving image is sampled at the warped fixed samples (value and gradient):
//   Cubic:  cubic B-spline interpolation (Unser 1993 prefilter: exact at the voxel centres, C2),
//           so the metric and its analytic gradient are smooth in the transform. The default of
//           both registrations: trilinear sampling makes the metric piecewise smooth with kinks
//           wherever a sample crosses a voxel centre — at identity every sample of a pair on
//           the same grid sits on one — and its gradient one-sided there (the NMI stall of
//           noise-free pairs), and biases NMI towards voxel-aligned displacements.
//   Linear: trilinear (cheaper: 8 voxels a sample instead of 64).
enum class MovingInterpolation { Linear, Cubic };

const char* metric_name(SimilarityMetric m);                 // "nmi", "ssd", "ncc"
// Inverse of metric_name; throws reg::Error naming the accepted values otherwise.
SimilarityMetric parse_similarity_metric(const std::string& name);
const char* interpolation_name(MovingInterpolation i);       // "linear", "cubic"
// Inverse of interpolation_name; throws reg::Error naming the accepted values otherwise.
MovingInterpolation parse_moving_interpolation(const std::string& name);

}  // namespace reg
