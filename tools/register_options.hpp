#pragma once
// The similarity options shared by reg-affine and reg-ffd (one definition, the same help text):
// --metric nmi|ssd|ncc, --interpolation cubic|linear, --bins N. Call apply() inside the tool's
// run() to parse them into the registration's parameters (AffineParams, FfdParams).
#include <CLI/CLI.hpp>
#include <string>

#include "reg/register/similarity_metric.hpp"

namespace regtool {

struct SimilarityOptions {
  std::string metric = "nmi", interpolation = "cubic";

  template <class Params>
  void add(CLI::App& app, Params& p) {
    app.add_option("--metric", metric, "Similarity: nmi|ssd|ncc")->capture_default_str()->check(CLI::IsMember({"nmi", "ssd", "ncc"}));
    app.add_option("--interpolation", interpolation,
                   "Moving-image sampling in the metric: cubic (B-spline, smooth gradient) | linear (cheaper)")
        ->capture_default_str()
        ->check(CLI::IsMember({"cubic", "linear"}));
    app.add_option("--bins", p.bins, "NMI histogram bins")->capture_default_str()->check(CLI::Range(8, 1024));
  }
  template <class Params>
  void apply(Params& p) const {
    p.metric = reg::parse_similarity_metric(metric);
    p.interpolation = reg::parse_moving_interpolation(interpolation);
  }
};

}  // namespace regtool
