#include "fem/solver/solver.hpp"

#include <algorithm>
#include <cmath>
#include <deque>
#include <sstream>

#include "fem/solver/assembler.hpp"
#include "fem/solver/cholmod_solver.hpp"
#include "reg/core/error.hpp"
#include "reg/core/timer.hpp"

namespace fem {

NonlinearMethod parse_nonlinear_method(const std::string& name) {
  if (name == "newton") return NonlinearMethod::Newton;
  if (name == "bfgs") return NonlinearMethod::Bfgs;
  reg::fail("solver.method: unknown method \"" + name + "\" (use newton or bfgs)");
}
std::string to_string(NonlinearMethod method) { return method == NonlinearMethod::Newton ? "newton" : "bfgs"; }

nlohmann::json StepRecord::to_json() const {
  nlohmann::json j = {{"lambda", lambda},
                      {"dlambda", dlambda},
                      {"converged", converged},
                      {"iterations", iterations},
                      {"factorisations", factorisations},
                      {"residual0", residual0},
                      {"residual", residual},
                      {"increment_mm", increment_mm},
                      {"energy", energy},
                      {"min_J", min_J},
                      {"seconds", seconds},
                      {"shifted_tangents", shifted_tangents}};
  if (!note.empty()) j["note"] = note;
  return j;
}

namespace {

std::string num(double v) {
  std::ostringstream s;
  s.precision(4);
  s << v;
  return s.str();
}

double max_nodal(const Eigen::VectorXd& v) {
  double m = 0;
  for (Eigen::Index i = 0; i + 2 < v.size(); i += 3) m = std::max(m, v.segment<3>(i).norm());
  return m;
}

struct Bfgs {
  std::deque<Eigen::VectorXd> s, y;
  std::deque<double> rho;
  void clear() {
    s.clear();
    y.clear();
    rho.clear();
  }
  int size() const { return static_cast<int>(s.size()); }
  // Adds a pair if the curvature yᵀs is positive; returns whether it was kept.
  bool add(Eigen::VectorXd ds, Eigen::VectorXd dy) {
    const double ys = dy.dot(ds);
    if (!(ys > 1e-300) || !std::isfinite(ys)) return false;
    s.push_back(std::move(ds));
    y.push_back(std::move(dy));
    rho.push_back(1.0 / ys);
    return true;
  }
  // r = H g with H0 = K⁻¹ (two-loop recursion).
  void apply(const CholmodSolver& K, const Eigen::VectorXd& g, Eigen::VectorXd& r) const {
    Eigen::VectorXd q = g;
    std::vector<double> alpha(s.size());
    for (int i = size() - 1; i >= 0; --i) {
      alpha[i] = rho[i] * s[i].dot(q);
      q -= alpha[i] * y[i];
    }
    K.solve(q, r);
    for (int i = 0; i < size(); ++i) {
      const double beta = rho[i] * y[i].dot(r);
      r += (alpha[i] - beta) * s[i];
    }
  }
};

}  // namespace

SolveResult solve(const FeModel& model, const SolverParams& params, reg::Progress& progress) {
  reg::Timer timer;
  check_model(model);
  reg::require(params.initial_load_step > 0 && params.initial_load_step <= 1,
               "solver: initial_load_step must be in (0, 1]");
  reg::require(params.min_load_step > 0, "solver: min_load_step must be positive");
  reg::require(params.max_iterations > 0, "solver: max_iterations must be positive");
  reg::require(params.residual_tolerance > 0, "solver: residual_tolerance must be positive");

  progress.update(0, "assembly setup");
  const Assembler asmb(model);
  CholmodSolver chol(asmb.pattern());
  const int ndof = asmb.pattern().dofs;

  SolveResult res;
  res.u = Eigen::VectorXd::Zero(ndof);
  Eigen::VectorXd prescribed = Eigen::VectorXd::Zero(ndof);
  for (const auto& c : model.constraints) prescribed[c.dof] = c.value_mm;

  std::vector<double> K;
  Eigen::VectorXd R, Rn, delta, ut, un, u_prev = res.u;
  Bfgs bfgs;
  bool have_factor = false;
  int total_iterations = 0, cutbacks = 0;
  double lambda = 0, dl = std::min(params.initial_load_step, params.max_load_step), dl_prev = 0;
  double last_residual = 0;
  bool first_factor = true;

  auto factorise_at = [&](const Eigen::VectorXd& u, double lam, StepRecord& rec, std::string& why) {
    Eigen::VectorXd dummy;
    const Evaluation ev = asmb.evaluate(u, lam, nullptr, &K);
    if (!ev.ok) {
      why = "element " + std::to_string(ev.bad_element) + " inverted";
      return false;
    }
    asmb.apply_constraints(&K, nullptr);
    ++rec.factorisations;
    bfgs.clear();
    if (!chol.factorise(K)) {
      // Not positive definite away from equilibrium (e.g. a large rotation in progress): a
      // shifted tangent K + σ·diag(K) is still a fine metric for the (quasi-)Newton step and
      // the line search keeps it a descent step (Levenberg–Marquardt). Not at λ = 0.
      bool shifted = false;
      if (params.max_tangent_shifts > 0 && !u.isZero(0)) {
        std::vector<double> Ks;
        const auto& P = asmb.pattern();
        for (double sigma = 1e-2; !shifted && sigma <= 1e-2 * std::pow(10.0, params.max_tangent_shifts - 1) * 1.0001;
             sigma *= 10) {
          Ks = K;
          for (int c = 0; c < P.dofs; ++c) {
            const int d = P.colptr[c + 1] - 1;  // the diagonal closes each column
            Ks[d] += sigma * std::abs(K[d]);
          }
          ++rec.factorisations;
          shifted = chol.factorise(Ks);
        }
      }
      if (!shifted) {
        have_factor = false;
        why = "tangent stiffness not positive definite";
        return false;
      }
      ++rec.shifted_tangents;
    }
    have_factor = true;
    return true;
  };

  while (lambda < 1.0 - 1e-12) {
    if (static_cast<int>(res.steps.size()) >= params.max_steps) {
      res.failure =
          "no convergence within " + std::to_string(params.max_steps) + " load steps (reached λ = " + num(lambda) + ")";
      break;
    }
    dl = std::min(dl, 1.0 - lambda);
    const double lt = lambda + dl;
    const reg::Timer step_timer;
    StepRecord rec;
    rec.lambda = lt;
    rec.dlambda = dl;
    std::string why;

    // The step's load and prescribed displacements at the last converged state give the
    // reference residual R₀ (what the step has to remove); then the predictor, if it helps.
    ut = res.u;
    for (const auto& c : model.constraints) ut[c.dof] = lt * prescribed[c.dof];
    Evaluation ev = asmb.evaluate(ut, lt, &R, nullptr);
    bool ok = ev.ok;
    if (!ok) why = "element " + std::to_string(ev.bad_element) + " inverted by the load increment";
    double r0 = 0, rn = 0, energy = ev.energy;
    if (ok) {
      asmb.apply_constraints(nullptr, &R);
      r0 = rn = R.norm();
      rec.residual0 = r0;
      if (params.extrapolate && dl_prev > 0) {
        un = ut + (dl / dl_prev) * (res.u - u_prev);
        for (const auto& c : model.constraints) un[c.dof] = lt * prescribed[c.dof];
        const Evaluation ep = asmb.evaluate(un, lt, &Rn, nullptr);
        if (ep.ok) {
          asmb.apply_constraints(nullptr, &Rn);
          if (Rn.norm() < rn) {
            ut = un;
            R = Rn;
            rn = Rn.norm();
            energy = ep.energy;
          }
        }
      }
    }
    const double rref = std::max(r0, 1e-300);
    bool conv = ok && (rn <= params.absolute_residual || rn <= params.residual_tolerance * rref);
    bool need_factor = params.method == NonlinearMethod::Newton || params.reform_each_step || !have_factor;
    int it = 0;
    while (ok && !conv && it < params.max_iterations) {
      ++it;
      if (need_factor) {
        if (!factorise_at(ut, lt, rec, why)) {
          if (first_factor && lambda == 0 && why.find("positive") != std::string::npos && ut.isZero(0)) {
            res.failure =
                "the tangent stiffness is singular at the undeformed state: the boundary conditions "
                "leave a rigid-body mode or mechanism (e.g. a part with no constrained node)";
            res.report.converged = false;
            res.report.seconds = timer.seconds();
            return res;
          }
          ok = false;
          break;
        }
        first_factor = false;
        need_factor = false;
      }
      if (params.method == NonlinearMethod::Bfgs)
        bfgs.apply(chol, R, delta);
      else
        chol.solve(R, delta);
      delta = -delta;
      // Line search on φ(s) = δ·R(u + sδ).
      const double phi0 = delta.dot(R);
      if (!(phi0 < 0)) {  // not a descent direction: refresh the tangent and retry
        if (params.method == NonlinearMethod::Bfgs && bfgs.size() > 0) {
          need_factor = true;
          continue;
        }
        why = "the search direction is not a descent direction";
        ok = false;
        break;
      }
      double s = 1.0, best_s = -1, best_phi = 0;
      Eigen::VectorXd best_R;
      double best_energy = 0, best_minJ = 1;
      int halvings = 0;
      for (int ls = 0; ls <= params.max_line_search + 20; ++ls) {
        un = ut + s * delta;
        const Evaluation e2 = asmb.evaluate(un, lt, &Rn, nullptr);
        if (!e2.ok) {  // inverted: halve
          if (++halvings > 20) break;
          s *= 0.5;
          continue;
        }
        asmb.apply_constraints(nullptr, &Rn);
        const double phi = delta.dot(Rn);
        if (best_s < 0 || std::abs(phi) < std::abs(best_phi)) {
          best_s = s;
          best_phi = phi;
          best_R = Rn;
          best_energy = e2.energy;
          best_minJ = e2.min_J;
        }
        if (!params.line_search || std::abs(phi) <= params.line_search_ratio * std::abs(phi0)) break;
        if (ls >= params.max_line_search + halvings) break;
        // Secant on φ between 0 and s, kept inside [0.1 s, 2 s]... bounded to (0, 1].
        double sn = s * phi0 / (phi0 - phi);
        if (!std::isfinite(sn)) sn = 0.5 * s;
        sn = std::clamp(sn, 0.1 * s, 1.0);
        if (std::abs(sn - s) < 1e-3) break;
        s = sn;
      }
      if (best_s < 0) {
        why = "every line-search point inverts an element";
        ok = false;
        break;
      }
      Eigen::VectorXd step = best_s * delta;
      un = ut + step;
      const double rnew = best_R.norm();
      if (params.method == NonlinearMethod::Bfgs) {
        if (!bfgs.add(step, best_R - R) || bfgs.size() >= params.max_bfgs_updates) need_factor = true;
      }
      // Divergence: residual blowing up against the step's first residual.
      if (!std::isfinite(rnew) || rnew > 1e6 * rref) {
        why = "the iteration diverged (residual " + num(rnew) + ")";
        ok = false;
        break;
      }
      // A poor quasi-Newton step (the residual not at least halved) means the tangent is stale.
      if (params.method == NonlinearMethod::Bfgs && rnew > params.bfgs_reform_ratio * rn) need_factor = true;
      if (params.method == NonlinearMethod::Newton) need_factor = true;
      ut = un;
      R = best_R;
      rn = rnew;
      energy = best_energy;
      rec.min_J = best_minJ;
      rec.increment_mm = max_nodal(step);
      ++total_iterations;
      conv = rn <= params.residual_tolerance * rref || rn <= params.absolute_residual;
    }
    rec.iterations = it;
    rec.residual = rn;
    rec.energy = energy;
    if (ok && !conv) why = "no convergence in " + std::to_string(params.max_iterations) + " iterations";
    rec.converged = ok && conv;
    rec.seconds = step_timer.seconds();
    if (rec.converged) {
      u_prev = res.u;
      res.u = ut;
      lambda = lt;
      dl_prev = dl;
      last_residual = rn;
      const double grow =
          std::clamp(std::sqrt(static_cast<double>(params.target_iterations) / std::max(it, 1)), 1.0, 2.0);
      dl = std::min(params.max_load_step, dl * grow);
      res.steps.push_back(rec);
      progress.update(lambda, "load step " + std::to_string(res.steps.size()));
    } else {
      rec.note = why;
      res.steps.push_back(rec);
      ++cutbacks;
      progress.message("load factor " + num(lt) + ": " + why + "; cutting the step back");
      dl *= 0.5;
      have_factor = false;  // the factor belongs to a rejected state
      if (dl < params.min_load_step) {
        res.failure = "cannot continue past load factor " + num(lambda) + ": " + why + " (step below " +
                      num(params.min_load_step) + " after " + std::to_string(cutbacks) + " cutbacks)";
        break;
      }
    }
  }
  res.lambda = lambda;
  res.converged = res.failure.empty() && lambda >= 1.0 - 1e-12;
  int factorisations = 0;
  for (const auto& s : res.steps) factorisations += s.factorisations;
  auto& rep = res.report;
  rep.filter = "fem-solve";
  rep.converged = res.converged;
  rep.iterations = total_iterations;
  rep.residual = last_residual;
  rep.seconds = timer.seconds();
  nlohmann::json steps = nlohmann::json::array();
  for (const auto& s : res.steps) steps.push_back(s.to_json());
  rep.details = {{"element", to_string(model.element)},
                 {"method", to_string(params.method)},
                 {"nodes", model.node_count()},
                 {"elements", model.element_count()},
                 {"dofs", ndof},
                 {"free_dofs", ndof - static_cast<int>(model.constraints.size())},
                 {"matrix_nonzeros", asmb.pattern().nonzeros()},
                 {"factor_nonzeros", chol.factor_nonzeros()},
                 {"load_steps", steps.size()},
                 {"cutbacks", cutbacks},
                 {"factorisations", factorisations},
                 {"analyse_seconds", chol.analyse_seconds()},
                 {"factor_seconds", chol.factor_seconds()},
                 {"solve_seconds", chol.solve_seconds()},
                 {"residual_evaluations", asmb.counters().residuals},
                 {"residual_seconds", asmb.counters().residual_seconds},
                 {"tangent_evaluations", asmb.counters().tangents},
                 {"tangent_seconds", asmb.counters().tangent_seconds},
                 {"lambda", lambda},
                 {"max_displacement_mm", max_nodal(res.u)},
                 {"steps", steps}};
  if (!res.converged) rep.details["failure"] = res.failure;
  return res;
}

}  // namespace fem
