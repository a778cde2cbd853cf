#include "reg/optimise/bounded_search.hpp"

#include <algorithm>
#include <cmath>
#include <nlopt.hpp>

#include "reg/core/error.hpp"
#include "reg/core/timer.hpp"

namespace reg {
namespace {

nlopt::algorithm to_nlopt(SearchAlgorithm a) {
  switch (a) {
    case SearchAlgorithm::Bobyqa: return nlopt::LN_BOBYQA;
    case SearchAlgorithm::Cobyla: return nlopt::LN_COBYLA;
    case SearchAlgorithm::NelderMead: return nlopt::LN_NELDERMEAD;
    case SearchAlgorithm::Subplex: return nlopt::LN_SBPLX;
  }
  return nlopt::LN_BOBYQA;
}

const char* result_text(nlopt::result r) {
  switch (r) {
    case nlopt::SUCCESS: return "success";
    case nlopt::STOPVAL_REACHED: return "objective reached stopval";
    case nlopt::FTOL_REACHED: return "objective tolerance reached";
    case nlopt::XTOL_REACHED: return "parameter tolerance reached";
    case nlopt::MAXEVAL_REACHED: return "evaluation cap reached";
    case nlopt::MAXTIME_REACHED: return "time cap reached";
    default: return "stopped";
  }
}

struct SearchState {
  const std::vector<ParameterSpec>* specs;
  const Objective* objective;
  const BoundedSearchParams* params;
  Progress* progress;
  BoundedSearchResult* result;
  int fresh_evaluations = 0;
  double worst_ok = -1e300;
  bool any_ok = false;
};

bool same_point(const std::vector<double>& a, const std::vector<double>& b, const std::vector<ParameterSpec>& s,
                double tol) {
  for (std::size_t i = 0; i < a.size(); ++i)
    if (std::abs(a[i] - b[i]) > tol * (s[i].upper - s[i].lower)) return false;
  return true;
}

// The optimiser's coordinates: θ, or log θ for log-scaled parameters.
double to_search(const ParameterSpec& s, double theta) { return s.log_scale ? std::log(theta) : theta; }
double from_search(const ParameterSpec& s, double y) {
  // exp(log(θ)) may differ from θ by an ulp: clamp so a bound stays exactly a bound.
  return s.log_scale ? std::clamp(std::exp(y), s.lower, s.upper) : y;
}

double evaluate(const std::vector<double>& y, std::vector<double>& /*grad*/, void* data) {
  auto& st = *static_cast<SearchState*>(data);
  auto& result = *st.result;
  std::vector<double> theta(y.size());
  for (std::size_t i = 0; i < y.size(); ++i) theta[i] = from_search((*st.specs)[i], y[i]);
  Evaluation e;
  e.index = static_cast<int>(result.evaluations.size());
  e.theta = theta;
  for (const auto& earlier : result.evaluations) {
    if (!earlier.cached && same_point(earlier.theta, theta, *st.specs, st.params->cache_resolution)) {
      e.objective = earlier.objective;
      e.ok = earlier.ok;
      e.message = earlier.message;
      e.cached = true;
      result.evaluations.push_back(e);
      return e.objective;
    }
  }
  if (st.fresh_evaluations >= st.params->max_evaluations) throw nlopt::forced_stop();
  Timer timer;
  std::string message;
  std::optional<double> phi;
  try {
    phi = (*st.objective)(theta, message);
  } catch (const Error& err) {
    message = err.what();
  }
  ++st.fresh_evaluations;
  e.seconds = timer.seconds();
  if (phi && std::isfinite(*phi)) {
    e.objective = *phi;
    st.worst_ok = std::max(st.worst_ok, *phi);
    st.any_ok = true;
  } else {
    e.ok = false;
    e.message = message.empty() ? "evaluation returned no finite objective" : message;
    st.progress->message("evaluation " + std::to_string(e.index) + " failed: " + e.message);
    if (st.params->on_failure == FailurePolicy::Stop) {
      e.objective = std::numeric_limits<double>::quiet_NaN();
      result.evaluations.push_back(e);
      result.stopped_on_failure = true;
      throw nlopt::forced_stop();
    }
    e.objective = st.any_ok ? st.params->penalty_factor * std::max(std::abs(st.worst_ok), 1e-12) : 1e30;
  }
  result.evaluations.push_back(e);
  if (e.ok && (result.best_theta.empty() || e.objective < result.best_objective)) {
    result.best_theta = theta;
    result.best_objective = e.objective;
  }
  st.progress->update(static_cast<double>(st.fresh_evaluations) / st.params->max_evaluations,
                      "evaluation " + std::to_string(st.fresh_evaluations));
  return e.objective;
}

}  // namespace

SearchAlgorithm parse_search_algorithm(const std::string& name) {
  if (name == "bobyqa") return SearchAlgorithm::Bobyqa;
  if (name == "cobyla") return SearchAlgorithm::Cobyla;
  if (name == "neldermead") return SearchAlgorithm::NelderMead;
  if (name == "subplex") return SearchAlgorithm::Subplex;
  fail("unknown search algorithm '" + name + "' (bobyqa, cobyla, neldermead, subplex)");
}

BoundedSearchResult minimise_bounded(const std::vector<ParameterSpec>& specs, const Objective& objective,
                                     const BoundedSearchParams& params, Progress& progress) {
  require(!specs.empty(), "parameter search needs at least one parameter");
  require(params.max_evaluations >= 1, "parameter search needs max_evaluations >= 1");
  require(params.xtol_abs >= 0, "parameter search needs xtol_abs >= 0");
  for (const auto& s : specs) {
    require(std::isfinite(s.lower) && std::isfinite(s.upper) && s.lower < s.upper,
            "parameter '" + s.name + "': lower bound must be below the upper bound");
    require(s.initial >= s.lower && s.initial <= s.upper,
            "parameter '" + s.name + "': initial value lies outside its bounds");
    require(!s.log_scale || s.lower > 0, "parameter '" + s.name + "': a log-scaled parameter needs lower > 0");
  }
  Timer timer;
  BoundedSearchResult result;
  const unsigned n = static_cast<unsigned>(specs.size());
  // BOBYQA needs at least two parameters in NLopt; use Subplex-free fallback for one.
  SearchAlgorithm algorithm = params.algorithm;
  if (n == 1 && algorithm == SearchAlgorithm::Bobyqa) algorithm = SearchAlgorithm::Cobyla;
  nlopt::opt opt(to_nlopt(algorithm), n);
  std::vector<double> lo(n), hi(n), x(n), step(n);
  for (unsigned i = 0; i < n; ++i) {
    lo[i] = to_search(specs[i], specs[i].lower);
    hi[i] = to_search(specs[i], specs[i].upper);
    x[i] = to_search(specs[i], specs[i].initial);
    step[i] = params.initial_step_fraction * (hi[i] - lo[i]);
  }
  opt.set_lower_bounds(lo);
  opt.set_upper_bounds(hi);
  opt.set_initial_step(step);
  opt.set_xtol_rel(params.xtol_rel);
  if (params.xtol_abs > 0) opt.set_xtol_abs(params.xtol_abs);
  opt.set_ftol_rel(params.ftol_rel);
  // The evaluation cap is enforced in evaluate(); give NLopt room for cached repeats.
  opt.set_maxeval(params.max_evaluations * 4);
  SearchState state{&specs, &objective, &params, &progress, &result};
  opt.set_min_objective(evaluate, &state);
  double fx = 0;
  nlopt::result r = nlopt::FAILURE;
  bool capped = false;
  try {
    r = opt.optimize(x, fx);
    result.stop_reason = result_text(r);
  } catch (const nlopt::forced_stop&) {
    capped = !result.stopped_on_failure;
    result.stop_reason = result.stopped_on_failure ? "an evaluation failed (policy: stop)" : "evaluation cap reached";
  } catch (const nlopt::roundoff_limited&) {
    result.stop_reason = "round-off limited";
  } catch (const std::exception& e) {
    result.stop_reason = std::string("optimiser error: ") + e.what();
  }
  if (result.best_theta.empty()) {
    result.report.converged = false;
    if (!result.stopped_on_failure) result.stop_reason += "; no evaluation succeeded";
  } else {
    result.report.converged = !capped && !result.stopped_on_failure &&
                              (r == nlopt::XTOL_REACHED || r == nlopt::FTOL_REACHED || r == nlopt::SUCCESS);
  }
  result.report.filter = "bounded-search";
  result.report.iterations = state.fresh_evaluations;
  result.report.residual = result.best_objective;
  result.report.seconds = timer.seconds();
  nlohmann::json table = nlohmann::json::array();
  for (const auto& e : result.evaluations) {
    nlohmann::json row = {{"index", e.index}, {"objective", e.ok ? nlohmann::json(e.objective) : nlohmann::json()},
                          {"ok", e.ok}, {"cached", e.cached}, {"seconds", e.seconds}};
    for (unsigned i = 0; i < n; ++i) row[specs[i].name] = e.theta[i];
    if (!e.message.empty()) row["message"] = e.message;
    table.push_back(row);
  }
  nlohmann::json best = nlohmann::json::object();
  for (unsigned i = 0; i < n && !result.best_theta.empty(); ++i) best[specs[i].name] = result.best_theta[i];
  result.report.details = {{"stop_reason", result.stop_reason}, {"best", best},
                           {"fresh_evaluations", state.fresh_evaluations}, {"evaluations", table}};
  return result;
}

}  // namespace reg
