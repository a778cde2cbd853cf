#include "reg/register/similarity_metric.hpp"

#include "reg/core/error.hpp"

namespace reg {

const char* metric_name(SimilarityMetric m) {
  switch (m) {
    case SimilarityMetric::NMI: return "nmi";
    case SimilarityMetric::SSD: return "ssd";
    case SimilarityMetric::NCC: return "ncc";
  }
  return "?";
}

SimilarityMetric parse_similarity_metric(const std::string& name) {
  if (name == "nmi") return SimilarityMetric::NMI;
  if (name == "ssd") return SimilarityMetric::SSD;
  if (name == "ncc") return SimilarityMetric::NCC;
  fail("unknown similarity metric '" + name + "' (use nmi, ssd or ncc)");
}

const char* interpolation_name(MovingInterpolation i) { return i == MovingInterpolation::Cubic ? "cubic" : "linear"; }

MovingInterpolation parse_moving_interpolation(const std::string& name) {
  if (name == "cubic") return MovingInterpolation::Cubic;
  if (name == "linear") return MovingInterpolation::Linear;
  fail("unknown interpolation '" + name + "' (use cubic or linear)");
}

}  // namespace reg
