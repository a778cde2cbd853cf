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
// Method NewtonKrylov (default): inexact Newton. Each iteration assembles the exact tangent
// K and solves K δ = −R by preconditioned conjugate gradients to the Eisenstat–Walker forcing
// tolerance (choice 2), truncated at negative curvature (Steihaug: an indefinite tangent
// still yields a descent step, no cutback). The preconditioner is a CHOLMOD factor kept across
// iterations and load steps and refreshed only when CG needed more than cg_refresh_iterations:
// the tangent itself (for tet4-locking-free the 2-ring nodal-pressure tangent). Optionally
// (element_preconditioner) the element-pattern tangent with its volumetric stiffness scaled
// by 0.2 (Assembler::preconditioner), whose factor has 2.5–4x fewer non-zeros: faster on the
// phantom, but on the nearly incompressible Cook membrane (K/G = 5000, 30/side) it ended at a
// wrong state (3.54 mm against 6.57), so it is off by default. A preconditioner
// that is not positive definite is shifted, the next refresh starting at the shift that
// worked. Measured (bench-fem, the mri2mri phantom): see docs/fem.md.
//
// Trust region (TrustRegionMode; Newton–Krylov only): the step minimises the quadratic model
// of the energy Π inside ‖δ‖_M ≤ Δ by Steihaug–Toint PCG (M: the kept preconditioner factor)
// and is accepted when the actual energy decrease is more than 1e-4 of the predicted one;
// Δ shrinks to ¼‖δ‖_M when ρ < ¼ and doubles when ρ > ¾ on the boundary; Δ = ∞ at the start
// of each load step (the plain inexact Newton step when it lowers the energy). Energy and
// element inversion (Π = +∞) are what it tests, so an indefinite tangent (negative curvature
// taken to the region's boundary) or a step that would crush an element cannot be accepted.
// Why: where the tangent becomes indefinite (soft tissue under large load; the averaged
// nodal-pressure tet's element modes) the line search on δ·R accepts steps that raise both
// the residual and the energy, and Newton wanders until the step is cut back to nothing
// (docs/fem.md, session 5: the μ 112 Pa DVF case and the 5 mm phantom mesh).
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

enum class NonlinearMethod { Newton, Bfgs, NewtonKrylov };
// "newton", "bfgs", "newton-krylov"
NonlinearMethod parse_nonlinear_method(const std::string& name);
std::string to_string(NonlinearMethod method);

// Globalisation of Newton–Krylov: the line search on δ·R (fast when the tangent is positive
// definite), or a trust region on the energy Π (robust where the tangent is indefinite).
//   Auto (default): line search; after the first load step that fails (no convergence, a
//   failed line search, divergence, an inverted element) the retry and the rest of the solve
//   use the trust region. Always / Never: one of the two throughout.
enum class TrustRegionMode { Auto, Always, Never };
TrustRegionMode parse_trust_region_mode(const std::string& name);  // "auto", "always", "never"
std::string to_string(TrustRegionMode mode);

struct SolverParams {
  NonlinearMethod method = NonlinearMethod::NewtonKrylov;
  double initial_load_step = 0.5;   // first Δλ (cut back on failure; 0.25 cost 25 % more CPU on the bench)
  double min_load_step = 1e-4;      // smallest Δλ before giving up
  double max_load_step = 1.0;
  int max_iterations = 30;           // per load step
  int target_iterations = 8;         // per step; fewer grow the next step
  double residual_tolerance = 1e-6;  // relative to the step's first residual
  // Load steps before the last (λ < 1) stop at this looser relative residual when it is larger
  // (set it to residual_tolerance for full accuracy at every step). Only the λ = 1 state is
  // written, the intermediate states just seed the next step, and hyperelastic equilibrium is
  // path independent, so the λ = 1 state still meets residual_tolerance. A path-dependent
  // model (viscoelasticity, contact) must tighten this. With 0.5 above: 21x less CPU than
  // CalculiX on the bench instead of 16x (docs/fem.md).
  double intermediate_residual_tolerance = 1e-3;
  double absolute_residual = 1e-9;   // Pa·mm²
  bool line_search = true;
  int max_line_search = 5;
  double line_search_ratio = 0.9;
  int max_bfgs_updates = 20;
  double bfgs_reform_ratio = 0.9;  // Bfgs: refactorise when ‖R‖ falls by less than this factor
  bool reform_each_step = false;   // Bfgs: a fresh tangent at the start of every step
  int max_tangent_shifts = 2;      // tries K + σ diag(K), σ = 1e-2, 1e-1, … when K is not SPD
  int cg_max_iterations = 200;          // NewtonKrylov: PCG iterations per Newton iteration
  int cg_refresh_iterations = 25;       // NewtonKrylov: refactorise the preconditioner beyond this
  bool element_preconditioner = false;           // tet4-locking-free: the element-pattern preconditioner
  double preconditioner_volumetric_scale = 0.2;  // its volumetric scale (see Assembler::preconditioner)
  TrustRegionMode trust_region = TrustRegionMode::Auto;  // NewtonKrylov only
  int trust_region_max_iterations = 60;  // per load step with the trust region (rejections count)
  double trust_region_accept = 1e-4;     // accept a step when actual/predicted energy decrease > this
  bool extrapolate = true;         // predictor u + (Δλ/Δλ_prev)(u − u_prev)
  // Linear predictor for a step without a previous one to extrapolate from (the first, and its
  // retries) or whose increment inverts an element: the prescribed-displacement increment spread into the interior by one solve with
  // the tangent at the last converged state (see solver.cpp); off by default (docs/fem.md,
  // session 6: the tet10 phantom's first increment).
  bool linear_predictor = false;
  int max_steps = 200;
  bool trace = false;  // one progress message per iteration
};

struct StepRecord {
  double lambda = 0, dlambda = 0;
  bool converged = false;
  int iterations = 0, factorisations = 0, shifted_tangents = 0;
  int cg_iterations = 0, negative_curvature = 0;  // NewtonKrylov
  bool trust_region = false;                      // the step used the trust region
  int trust_rejections = 0;                       // its rejected trial steps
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
