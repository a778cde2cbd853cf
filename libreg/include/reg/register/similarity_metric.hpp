#pragma once
// The intensity similarity measures shared by the affine and FFD registrations.
//   NMI: normalised mutual information (H(F)+H(M))/H(F,M) (Studholme et al. 1999), cubic B-spline
//        Parzen joint histogram; any intensity relationship (multi-modal).
//   SSD: mean squared difference with intensities in units of the fixed image's clipped range.
//   NCC: Pearson correlation (linear intensity relationship).
#include <string>

namespace reg {

enum class SimilarityMetric { NMI, SSD, NCC };

const char* metric_name(SimilarityMetric m);                 // "nmi", "ssd", "ncc"
// Inverse of metric_name; throws reg::Error naming the accepted values otherwise.
SimilarityMetric parse_similarity_metric(const std::string& name);

}  // namespace reg
