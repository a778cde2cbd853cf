#include <gtest/gtest.h>

#include <cmath>

#include "reg/core/error.hpp"
#include "reg/optimise/bounded_search.hpp"

using namespace reg;

namespace {
std::optional<double> bowl(const std::vector<double>& t, std::string&) {
  return (t[0] - 106.0) * (t[0] - 106.0) / 100.0 + (t[1] - 190.0) * (t[1] - 190.0) / 400.0 + 0.25;
}
}  // namespace

TEST(BoundedSearch, FindsInteriorMinimumWithinTolerance) {
  std::vector<ParameterSpec> specs = {{"theta_breast", 50, 500, 240}, {"theta_muscle", 50, 500, 240}};
  BoundedSearchParams p;
  p.max_evaluations = 80;
  p.xtol_rel = 1e-6;
  const auto r = minimise_bounded(specs, bowl, p, null_progress());
  ASSERT_EQ(r.best_theta.size(), 2u);
  EXPECT_NEAR(r.best_theta[0], 106.0, 0.5);
  EXPECT_NEAR(r.best_theta[1], 190.0, 1.0);
  EXPECT_NEAR(r.best_objective, 0.25, 1e-3);
  EXPECT_TRUE(r.report.converged);
  EXPECT_LE(r.report.iterations, 80);
}

TEST(BoundedSearch, MinimumOutsideTheBoxLandsOnTheBound) {
  std::vector<ParameterSpec> specs = {{"a", 120, 500, 300}, {"b", 50, 500, 300}};
  BoundedSearchParams p;
  p.max_evaluations = 80;
  const auto r = minimise_bounded(specs, bowl, p, null_progress());
  EXPECT_NEAR(r.best_theta[0], 120.0, 1e-6);
  EXPECT_NEAR(r.best_theta[1], 190.0, 1.0);
}

TEST(BoundedSearch, FailedEvaluationsArePenalisedAndRecorded) {
  // The "FE solve" fails for stiff breasts; the optimiser must carry on and find the minimum.
  std::vector<ParameterSpec> specs = {{"a", 50, 500, 400}, {"b", 50, 500, 240}};
  auto objective = [](const std::vector<double>& t, std::string& message) -> std::optional<double> {
    if (t[0] > 450) {
      message = "Newton diverged";
      return std::nullopt;
    }
    std::string unused;
    return bowl(t, unused);
  };
  BoundedSearchParams p;
  p.max_evaluations = 80;
  const auto r = minimise_bounded(specs, objective, p, null_progress());
  EXPECT_NEAR(r.best_theta[0], 106.0, 1.0);
  bool saw_failure = false;
  for (const auto& e : r.evaluations) saw_failure |= !e.ok && e.message == "Newton diverged";
  // BOBYQA's first trust region reaches 400 + 0.2*450 = 490 > 450.
  EXPECT_TRUE(saw_failure);
}

TEST(BoundedSearch, StopPolicyEndsCleanly) {
  std::vector<ParameterSpec> specs = {{"a", 50, 500, 240}, {"b", 50, 500, 240}};
  auto objective = [](const std::vector<double>&, std::string& message) -> std::optional<double> {
    message = "mesh inverted";
    return std::nullopt;
  };
  BoundedSearchParams p;
  p.on_failure = FailurePolicy::Stop;
  const auto r = minimise_bounded(specs, objective, p, null_progress());
  EXPECT_TRUE(r.stopped_on_failure);
  EXPECT_FALSE(r.report.converged);
  EXPECT_EQ(r.evaluations.size(), 1u);
  EXPECT_TRUE(r.best_theta.empty());
}

TEST(BoundedSearch, CapIsHonouredAndRepeatsAreCached) {
  int calls = 0;
  auto objective = [&](const std::vector<double>& t, std::string& m) {
    ++calls;
    return bowl(t, m);
  };
  std::vector<ParameterSpec> specs = {{"a", 50, 500, 240}, {"b", 50, 500, 240}};
  BoundedSearchParams p;
  p.max_evaluations = 5;
  const auto r = minimise_bounded(specs, objective, p, null_progress());
  EXPECT_EQ(calls, 5);
  EXPECT_FALSE(r.report.converged);
  EXPECT_EQ(r.stop_reason, "evaluation cap reached");
}

TEST(BoundedSearch, RejectsBadSpecs) {
  BoundedSearchParams p;
  EXPECT_THROW(minimise_bounded({}, bowl, p, null_progress()), Error);
  EXPECT_THROW(minimise_bounded({{"a", 5, 1, 3}}, bowl, p, null_progress()), Error);
  EXPECT_THROW(minimise_bounded({{"a", 0, 1, 3}}, bowl, p, null_progress()), Error);
}

TEST(BoundedSearch, LogScaledParametersFindTheMinimumAndHitBoundsExactly) {
  // Φ = (log θ_b − log 106)² + (log θ_m − log 190)²: in log coordinates a round bowl.
  auto logbowl = [](const std::vector<double>& t, std::string&) -> std::optional<double> {
    EXPECT_GT(t[0], 0.0);
    const double a = std::log(t[0] / 106.0), b = std::log(t[1] / 190.0);
    return a * a + b * b;
  };
  ParameterSpec sb{"theta_breast", 75, 750, 237}, sm{"theta_muscle", 75, 750, 237};
  sb.log_scale = sm.log_scale = true;
  BoundedSearchParams p;
  p.max_evaluations = 60;
  p.xtol_rel = 1e-6;
  const auto r = minimise_bounded({sb, sm}, logbowl, p, null_progress());
  ASSERT_EQ(r.best_theta.size(), 2u);
  EXPECT_NEAR(r.best_theta[0], 106.0, 0.5);
  EXPECT_NEAR(r.best_theta[1], 190.0, 1.0);
  // Every evaluated θ lies in the box (physical units), and the first is the initial point.
  for (const auto& e : r.evaluations) {
    EXPECT_GE(e.theta[0], 75.0);
    EXPECT_LE(e.theta[0], 750.0);
  }
  EXPECT_NEAR(r.evaluations.front().theta[0], 237.0, 1e-9);
  // A minimum beyond the box lands exactly on the bound, not an ulp away from it.
  ParameterSpec lo{"a", 150, 750, 300};
  lo.log_scale = true;
  const auto r2 = minimise_bounded({lo, sm}, logbowl, p, null_progress());
  EXPECT_EQ(r2.best_theta[0], 150.0);
  // log scaling needs a positive lower bound.
  ParameterSpec bad{"c", 0, 10, 5};
  bad.log_scale = true;
  EXPECT_THROW(minimise_bounded({bad}, logbowl, p, null_progress()), Error);
}

TEST(BoundedSearch, AbsoluteToleranceStopsAboveTheNoiseScale) {
  // A registration-based Φ is noisy at small steps (docs/mri2mri.md). A narrow valley in log θ
  // (along log θ_b = −log θ_m) with a rough term of amplitude 2e-3 that changes at every 1e-4
  // of log θ: BOBYQA with the default tolerances shrinks its trust region into the roughness and
  // spends the whole cap there; with xtol_abs = 0.02 (2 % in θ) it stops earlier, converged, and
  // no further from the minimum (106, 190) than the roughness allows (±3 % here).
  auto valley = [](const std::vector<double>& t, std::string&) -> std::optional<double> {
    const double a = std::log(t[0] / 106.0), b = std::log(t[1] / 190.0);
    const double along = (a - b) / std::sqrt(2.0), across = (a + b) / std::sqrt(2.0);
    return 0.05 + 2.0 * along * along + 50.0 * across * across + 2e-3 * std::sin(1e4 * a) * std::cos(1e4 * b);
  };
  ParameterSpec sb{"theta_breast", 75, 750, 150}, sm{"theta_muscle", 75, 750, 150};
  sb.log_scale = sm.log_scale = true;
  BoundedSearchParams p;
  p.max_evaluations = 60;
  p.xtol_rel = 1e-6;
  p.initial_step_fraction = 0.05;
  const auto noisy = minimise_bounded({sb, sm}, valley, p, null_progress());
  p.xtol_abs = 0.02;
  const auto r = minimise_bounded({sb, sm}, valley, p, null_progress());
  EXPECT_TRUE(r.report.converged) << r.stop_reason;
  EXPECT_LT(r.report.iterations, noisy.report.iterations);
  EXPECT_NEAR(std::log(r.best_theta[0] / 106.0), 0.0, 0.05);
  EXPECT_NEAR(std::log(r.best_theta[1] / 190.0), 0.0, 0.05);
  p.xtol_abs = -1;
  EXPECT_THROW(minimise_bounded({sb, sm}, valley, p, null_progress()), Error);
}
