#pragma once
// The similarity options shared by reg-affine and reg-ffd (one definition, the same help text):
// --metric nmi|ssd|ncc, --interpolation cubic|linear, --bins N, --clip-percentiles LO HI. Call
// apply() inside the tool's run() to parse them into the registration's parameters (AffineParams,
// FfdParams).
#include <CLI/CLI.hpp>
#include <string>
#include <vector>

#include "reg/register/similarity_metric.hpp"

namespace regtool {

struct SimilarityOptions {
  std::string metric = "nmi", interpolation = "cubic";
  std::vector<double> clip;

  template <class Params>
  void add(CLI::App& app, Params& p) {
    app.add_option("--metric", metric, "Similarity: nmi|ssd|ncc")->capture_default_str()->check(CLI::IsMember({"nmi", "ssd", "ncc"}));
    app.add_option("--interpolation", interpolation,
                   "Moving-image sampling in the metric: cubic (B-spline, smooth gradient) | linear (cheaper)")
        ->capture_default_str()
        ->check(CLI::IsMember({"cubic", "linear"}));
    app.add_option("--bins", p.bins, "NMI histogram bins (FFD: of the finest level; see --coarse-bins)")->capture_default_str()->check(CLI::Range(8, 1024));
    app.add_option("--clip-percentiles", clip,
                   "Intensity range of each image: its LOW and HIGH percentiles (values outside are clipped; "
                   "default 1 99; 0 100: no clipping)")
        ->expected(2);
  }
  template <class Params>
  void apply(Params& p) const {
    p.metric = reg::parse_similarity_metric(metric);
    p.interpolation = reg::parse_moving_interpolation(interpolation);
    if (clip.size() == 2) {
      p.clip_low_percentile = clip[0];
      p.clip_high_percentile = clip[1];
    }
  }
};

}  // namespace regtool
