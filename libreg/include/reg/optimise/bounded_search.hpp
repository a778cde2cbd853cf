#pragma once
// Bounded, derivative-free minimisation of an expensive objective Φ(θ) — e.g. one FE solve +
// FE-warp + registration per evaluation (Babarenda Gamage et al., seed 000 §2.4: material
// parameters θ chosen so that the residual registration is smallest).
//
// NLopt's local derivative-free methods (BOBYQA by default, Powell 2009) run inside the box.
// Every evaluation is recorded (θ, Φ, status, time, cached or not). Evaluations whose θ agree
// to `cache_resolution` (relative to each parameter's range) reuse the earlier result, so the
// optimiser's repeated points cost nothing. An evaluation that fails (the FE solve diverges,
// the registration refuses) is reported and, by policy, either stops the search cleanly or
// returns a penalty so the optimiser steps away from it.
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "reg/core/progress.hpp"
#include "reg/core/report.hpp"

namespace reg {

struct ParameterSpec {
  std::string name;
  double lower = 0, upper = 1;   // box bounds (lower < upper)
  double initial = 0.5;          // inside [lower, upper]
  bool log_scale = false;        // search in log θ (needs lower > 0): steps and tolerances are
                                 // relative, as suits stiffnesses that span a decade
};

enum class SearchAlgorithm { Bobyqa, Cobyla, NelderMead, Subplex };
enum class FailurePolicy { Penalty, Stop };

struct BoundedSearchParams {
  SearchAlgorithm algorithm = SearchAlgorithm::Bobyqa;
  int max_evaluations = 40;            // cap on evaluations (cached repeats do not count)
  double xtol_rel = 1e-3;              // stop when θ changes by less than this, relative (BOBYQA: the
                                       // final trust radius is xtol_rel × the initial step)
  double xtol_abs = 0;                 // stop when every search coordinate (θ, or log θ for a log-scaled
                                       // parameter) changes by less than this (0: off). For BOBYQA it is
                                       // also the smallest trust-region radius: NLopt takes
                                       // rhoend = max(xtol_rel·rhobeg, xtol_abs), so a tolerance above the
                                       // objective's noise scale keeps the search out of the noise (a
                                       // registration-based Φ is noisy at ~1 % steps: docs/mri2mri.md)
  double ftol_rel = 1e-6;              // stop when Φ changes by less than this, relative (1e-4
                                       // stops early where Φ hardly sees one parameter: bench-optimise)
  double initial_step_fraction = 0.2;  // first trust-region radius, as a fraction of the range
  double cache_resolution = 1e-6;      // relative θ agreement that counts as the same point
  FailurePolicy on_failure = FailurePolicy::Penalty;
  double penalty_factor = 10.0;        // penalty = factor × worst successful Φ so far (or 1e30)
};

struct Evaluation {
  int index = 0;                  // order of evaluation (0-based), repeats included
  std::vector<double> theta;
  double objective = 0;           // Φ, or the penalty for a failed evaluation
  bool ok = true;                 // false: the evaluation failed (see message)
  bool cached = false;            // reused an earlier evaluation
  double seconds = 0;
  std::string message;
};

struct BoundedSearchResult {
  std::vector<double> best_theta;
  double best_objective = 0;
  std::vector<Evaluation> evaluations;
  bool stopped_on_failure = false;
  std::string stop_reason;        // NLopt's reason, in words
  Report report;
};

// The objective: returns Φ(θ), or std::nullopt with `message` set when the evaluation failed.
using Objective = std::function<std::optional<double>(const std::vector<double>& theta, std::string& message)>;

// Throws reg::Error for empty or inconsistent parameter specs.
BoundedSearchResult minimise_bounded(const std::vector<ParameterSpec>& parameters, const Objective& objective,
                                     const BoundedSearchParams& params, Progress& progress);

SearchAlgorithm parse_search_algorithm(const std::string& name);   // bobyqa|cobyla|neldermead|subplex

}  // namespace reg
