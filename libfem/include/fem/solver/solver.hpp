#pragma once
// Static nonlinear solve of a FeModel: Π(u) stationary at load factor λ = 1.
//
// Incremental loading λ: 0 → 1 (gravity, nodal forces and prescribed displacements scale with
// λ) with automatic steps: a step that converges in few iterations grows the next one
// (× √(target/iterations), at most × 2); divergence, an inverted element, a tangent that is
// not positive definite or a failed line search cut the step back by half and retry, down to
// `min_load_step`, after which the solve stops with a message (never NaN).
//
// Per step, Newton–Raphson on R(u) = f_int − λ f_ext = 0 with the exact tangent
// (fem/solver/assembler.hpp), CHOLMOD supernodal factorisations reusing one symbolic analysis,
// and a line search on the directional residual φ(s) = δ·R(u + sδ) (accept |φ(s)| ≤ 0.9|φ(0)|,
// ≤ 5 secant updates, halving while an element is inverted; FEBio's rule).
// Method Bfgs (default) keeps the factorisation of one tangent — across load steps too — and
// corrects it with limited-memory BFGS updates (Matthies & Strang 1979, as FEBio's default),
// refactorising when the update count reaches its cap, the residual falls by less than
// bfgs_reform_ratio in an iteration, or the direction is not a descent one; Newton refactorises
// at every iteration. A tangent that is not positive definite away from λ = 0 is shifted
// (K + σ·diag K, Levenberg–Marquardt) before the step is cut back. Measured on the issue's
// half-ellipsoid (bench-fem): BFGS needs about half the CPU time of Newton.
//
// Convergence: ‖R‖ ≤ residual_tolerance · ‖R₀‖ (R₀: the step's first residual) or
// ‖R‖ ≤ absolute_residual (Pa·mm², = 1e-6 N). Units: u in mm, forces Pa·mm², energy Pa·mm³.
#include <Eigen/Core>
#include <string>
#include <vector>

#include "fem/model/model.hpp"
#include "reg/core/progress.hpp"
#include "reg/core/report.hpp"

namespace fem {

enum class NonlinearMethod { Newton, Bfgs };
NonlinearMethod parse_nonlinear_method(const std::string& name);  // "newton", "bfgs"
std::string to_string(NonlinearMethod method);

struct SolverParams {
  NonlinearMethod method = NonlinearMethod::Bfgs;
  double initial_load_step = 0.25;  // first Δλ
  double min_load_step = 1e-4;      // smallest Δλ before giving up
  double max_load_step = 1.0;
  int max_iterations = 30;           // per load step
  int target_iterations = 8;         // per step; fewer grow the next step
  double residual_tolerance = 1e-6;  // relative to the step's first residual
  double absolute_residual = 1e-9;   // Pa·mm²
  bool line_search = true;
  int max_line_search = 5;
  double line_search_ratio = 0.9;
  int max_bfgs_updates = 20;
  double bfgs_reform_ratio = 0.9;  // Bfgs: refactorise when ‖R‖ falls by less than this factor
  bool reform_each_step = false;   // Bfgs: a fresh tangent at the start of every step
  int max_tangent_shifts = 2;      // tries K + σ diag(K), σ = 1e-2, 1e-1, … when K is not SPD
  bool extrapolate = true;         // predictor u + (Δλ/Δλ_prev)(u − u_prev)
  int max_steps = 200;
};

struct StepRecord {
  double lambda = 0, dlambda = 0;
  bool converged = false;
  int iterations = 0, factorisations = 0, shifted_tangents = 0;
  double residual0 = 0, residual = 0;  // Pa·mm²
  double increment_mm = 0;             // max nodal |Δu| of the last iteration
  double energy = 0;                   // Π at the end of the step (Pa·mm³)
  double min_J = 1;
  double seconds = 0;  // wall time of the step
  std::string note;  // cutback reason
  nlohmann::json to_json() const;
};

struct SolveResult {
  bool converged = false;
  std::string failure;            // why the solve stopped, when !converged
  Eigen::VectorXd u;              // 3·n displacements, mm (last converged state)
  double lambda = 0;              // load factor reached
  std::vector<StepRecord> steps;  // every attempted step, cutbacks included
  reg::Report report;             // iterations, residual, seconds, details
};

// Solves the model; throws reg::Error only for invalid models (check_model). A solve that
// cannot reach λ = 1 returns converged = false with `failure` set.
SolveResult solve(const FeModel& model, const SolverParams& params, reg::Progress& progress);

}  // namespace fem
