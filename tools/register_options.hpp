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

// A string option that takes one of `choices`, its default shown in --help.
inline CLI::Option* add_choice(CLI::App& app, const std::string& name, std::string& value, const std::string& help,
                               const std::vector<std::string>& choices) {
  return app.add_option(name, value, help)->capture_default_str()->check(CLI::IsMember(choices));
}

struct SimilarityOptions {
  std::string metric = "nmi", interpolation = "cubic";
  std::vector<double> clip;

  template <class Params>
  void add(CLI::App& app, Params& p) {
    add_choice(app, "--metric", metric, "Similarity: nmi|ssd|ncc", {"nmi", "ssd", "ncc"});
    add_choice(app, "--interpolation", interpolation,
               "Moving-image sampling in the metric: cubic (B-spline, smooth gradient) | linear (cheaper)", {"cubic", "linear"});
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
