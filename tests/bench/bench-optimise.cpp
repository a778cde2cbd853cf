// bench-optimise: the bounded derivative-free search of the MRI-to-MRI experiment (issue 7:
// θ = (θ_breast, θ_muscle) in Pa, one FE solve + warp + registration per evaluation), on
// analytic stand-ins for Φ_MSE(θ) whose minimiser θ* is known. Each evaluation is what costs,
// so the figures are evaluations used and the θ error reached, per algorithm; the same
// objectives through scipy.optimize run in tests/bench/optimise.sh beside this.
//   bowl         Φ = Σ w_i (ln θ_i − ln θ*_i)² with a cross term (θ* = 106, 190 Pa: seed Table 1)
//   flat-muscle  as bowl with the muscle 100x less sensitive (Φ hardly sees θ_muscle)
//   noisy        bowl + 1e-4 relative ripple (registration noise in Φ)
//   at-bound     θ* = (40, 190) Pa lies outside the box [50, 600]² (the search must stop at 50)
// Output: one row per (objective, algorithm): evaluations, θ error (% of the box minimiser), Φ
// at the end, NLopt's stop reason. Usage: bench-optimise [--max-evaluations N] [--xtol X] [--ftol F]
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include "common/tool.hpp"
#include "reg/core/progress.hpp"
#include "reg/optimise/bounded_search.hpp"

namespace {

struct Problem {
  std::string name;
  double target_breast, target_muscle;   // θ* (Pa), possibly outside the box
  double muscle_weight;                  // sensitivity of Φ to θ_muscle
  double ripple;                         // relative ripple amplitude
};

double phi(const Problem& p, const std::vector<double>& t) {
  const double a = std::log(t[0] / p.target_breast), b = std::log(t[1] / p.target_muscle);
  const double bowl = a * a + p.muscle_weight * b * b + 0.5 * std::sqrt(p.muscle_weight) * a * b;
  return 4.0 * (bowl + p.ripple * std::sin(40.0 * t[0] / p.target_breast) * std::cos(35.0 * t[1] / p.target_muscle)) +
         1.0;   // Φ_MSE never reaches zero: registration noise floor (mm²)
}

const char* algorithm_name(reg::SearchAlgorithm a) {
  switch (a) {
    case reg::SearchAlgorithm::Bobyqa: return "bobyqa";
    case reg::SearchAlgorithm::Cobyla: return "cobyla";
    case reg::SearchAlgorithm::NelderMead: return "neldermead";
    case reg::SearchAlgorithm::Subplex: return "subplex";
  }
  return "?";
}

}  // namespace

int main(int argc, char** argv) {
  regtool::Tool tool("bench-optimise", "Bounded derivative-free search on analytic stand-ins for Φ_MSE(θ).",
                     "bench-optimise --max-evaluations 60");
  int max_evaluations = 60;
  reg::BoundedSearchParams defaults;
  double xtol = defaults.xtol_rel, ftol = defaults.ftol_rel;
  tool.app.add_option("--max-evaluations", max_evaluations, "Cap on evaluations per run");
  tool.app.add_option("--xtol", xtol, "Relative θ tolerance")->capture_default_str();
  tool.app.add_option("--ftol", ftol, "Relative Φ tolerance")->capture_default_str();
  return tool.run(argc, argv, [&] {
    const std::vector<Problem> problems = {{"bowl", 106, 190, 1.0, 0.0},
                                           {"flat-muscle", 106, 190, 0.01, 0.0},
                                           {"noisy", 106, 190, 1.0, 1e-4},
                                           {"at-bound", 40, 190, 1.0, 0.0}};
    const std::vector<reg::SearchAlgorithm> algorithms = {reg::SearchAlgorithm::Bobyqa, reg::SearchAlgorithm::Cobyla,
                                                          reg::SearchAlgorithm::NelderMead, reg::SearchAlgorithm::Subplex};
    std::printf("%-12s %-12s %6s %14s %14s %10s  %s\n", "objective", "algorithm", "evals", "breast err %",
                "muscle err %", "Phi", "stop");
    for (const Problem& p : problems) {
      for (reg::SearchAlgorithm algorithm : algorithms) {
        reg::BoundedSearchParams params;
        params.algorithm = algorithm;
        params.max_evaluations = max_evaluations;
        params.xtol_rel = xtol;
        params.ftol_rel = ftol;
        const std::vector<reg::ParameterSpec> specs = {{"theta_breast_pa", 50, 600, 250}, {"theta_muscle_pa", 50, 600, 250}};
        const reg::BoundedSearchResult r = reg::minimise_bounded(
            specs, [&](const std::vector<double>& t, std::string&) -> std::optional<double> { return phi(p, t); }, params,
            reg::null_progress());
        int evaluations = 0;
        for (const reg::Evaluation& e : r.evaluations) evaluations += e.cached ? 0 : 1;
        // The box minimiser: θ_breast clamped to the bound, θ_muscle then minimises the bowl
        // along it (∂Φ/∂b = 0: b = −c a / 2w with c = 0.5 √w).
        const double want_breast = std::max(p.target_breast, 50.0);
        const double a = std::log(want_breast / p.target_breast);
        const double want_muscle = p.target_muscle * std::exp(-0.5 * std::sqrt(p.muscle_weight) * a / (2 * p.muscle_weight));
        std::printf("%-12s %-12s %6d %14.3f %14.3f %10.6f  %s\n", p.name.c_str(), algorithm_name(algorithm), evaluations,
                    100.0 * std::abs(r.best_theta[0] - want_breast) / want_breast,
                    100.0 * std::abs(r.best_theta[1] - want_muscle) / want_muscle, r.best_objective, r.stop_reason.c_str());
      }
    }
  });
}
