#include "fem/solver/solver.hpp"

#include <algorithm>
#include <cmath>
#include <deque>
#include <limits>
#include <sstream>

#include "fem/solver/assembler.hpp"
#include "fem/solver/cholmod_solver.hpp"
#include "reg/core/error.hpp"
#include "reg/core/timer.hpp"

namespace fem {

TrustRegionMode parse_trust_region_mode(const std::string& name) {
  if (name == "auto") return TrustRegionMode::Auto;
  if (name == "always") return TrustRegionMode::Always;
  if (name == "never") return TrustRegionMode::Never;
  reg::fail("solver.trust_region: unknown mode \"" + name + "\" (use auto, always or never)");
}
std::string to_string(TrustRegionMode mode) {
  return mode == TrustRegionMode::Auto ? "auto" : mode == TrustRegionMode::Always ? "always" : "never";
}

NonlinearMethod parse_nonlinear_method(const std::string& name) {
  if (name == "newton") return NonlinearMethod::Newton;
  if (name == "bfgs") return NonlinearMethod::Bfgs;
  if (name == "newton-krylov") return NonlinearMethod::NewtonKrylov;
  reg::fail("solver.method: unknown method \"" + name + "\" (use newton-krylov, newton or bfgs)");
}
std::string to_string(NonlinearMethod method) {
  switch (method) {
    case NonlinearMethod::Newton: return "newton";
    case NonlinearMethod::Bfgs: return "bfgs";
    case NonlinearMethod::NewtonKrylov: return "newton-krylov";
  }
  return "?";
}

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
                      {"shifted_tangents", shifted_tangents},
                      {"cg_iterations", cg_iterations},
                      {"negative_curvature", negative_curvature}};
  if (trust_region) {
    j["trust_region"] = true;
    j["trust_rejections"] = trust_rejections;
  }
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

// y = K x for the symmetric matrix stored as its upper triangle in P's compressed columns.
// Serial, so the sums run in one fixed order whatever the thread count.
void sym_matvec(const SparsePattern& P, const std::vector<double>& K, const Eigen::VectorXd& x, Eigen::VectorXd& y) {
  y.setZero(P.dofs);
  const int* cp = P.colptr.data();
  const int* ri = P.rowind.data();
  const double* v = K.data();
  for (int c = 0; c < P.dofs; ++c) {
    const double xc = x[c];
    double yc = 0;
    const int end = cp[c + 1] - 1;  // the diagonal closes each column
    for (int k = cp[c]; k < end; ++k) {
      const int r = ri[k];
      y[r] += v[k] * xc;
      yc += v[k] * x[r];
    }
    y[c] += yc + v[end] * xc;
  }
}

struct CgResult {
  int iterations = 0;
  bool negative_curvature = false;
};

// Preconditioned CG on K x = b to ‖b − Kx‖ ≤ eta‖b‖, truncated at negative curvature
// (Steihaug 1983): returns the last iterate, or the preconditioned steepest-descent direction
// M⁻¹b when the first direction already has pᵀKp ≤ 0 — always a descent direction for
// ½xᵀKx − bᵀx's gradient model when M is positive definite.
CgResult pcg(const SparsePattern& P, const std::vector<double>& K, const CholmodSolver& M, const Eigen::VectorXd& b,
             double eta, int max_iterations, Eigen::VectorXd& x) {
  CgResult out;
  const double bn = b.norm();
  x.setZero(b.size());
  if (!(bn > 0)) return out;
  Eigen::VectorXd r = b, z, p, q;
  M.solve(r, z);
  p = z;
  double rz = r.dot(z);
  for (int it = 0; it < max_iterations; ++it) {
    sym_matvec(P, K, p, q);
    const double pq = p.dot(q);
    ++out.iterations;
    if (!(pq > 0)) {
      out.negative_curvature = true;
      if (it == 0) x = z;
      break;
    }
    const double alpha = rz / pq;
    x += alpha * p;
    r -= alpha * q;
    if (r.norm() <= eta * bn) break;
    M.solve(r, z);
    const double rz_new = r.dot(z);
    p = z + (rz_new / rz) * p;
    rz = rz_new;
  }
  return out;
}

// Steihaug–Toint truncated PCG for the trust-region subproblem
//     min m(x) = −bᵀx + ½ xᵀKx   subject to ‖x‖_M ≤ Δ
// (Steihaug 1983; Toint 1981; Conn, Gould & Toint 2000, Alg. 7.5.1; Nocedal & Wright Alg. 7.2)
// in the norm of the preconditioner M (‖x‖²_M = xᵀMx, tracked by the CG recurrences, so M is
// only ever solved with): stops at ‖b − Kx‖ ≤ eta‖b‖, or on the boundary along the current
// direction when it meets negative curvature or leaves the region. With Δ = ∞ negative
// curvature ends it as pcg does (the last iterate, or M⁻¹b at the first iteration), so the
// first trial of a load step is the line-search method's direction. Returns ‖x‖_M in m_norm.
CgResult pcg_trust(const SparsePattern& P, const std::vector<double>& K, const CholmodSolver& M,
                   const Eigen::VectorXd& b, double eta, int max_iterations, double radius, Eigen::VectorXd& x,
                   double& m_norm, bool& on_boundary) {
  CgResult out;
  on_boundary = false;
  m_norm = 0;
  const double bn = b.norm();
  x.setZero(b.size());
  if (!(bn > 0)) return out;
  Eigen::VectorXd r = b, z, p, q;
  M.solve(r, z);
  p = z;
  double rz = r.dot(z), xMx = 0, xMp = 0, pMp = rz;
  auto to_boundary = [&] {  // x + τp with ‖x + τp‖_M = Δ, τ ≥ 0
    const double disc = std::max(0.0, xMp * xMp + pMp * (radius * radius - xMx));
    const double tau = (-xMp + std::sqrt(disc)) / pMp;
    x += tau * p;
    xMx = radius * radius;
    on_boundary = true;
  };
  for (int it = 0; it < max_iterations; ++it) {
    sym_matvec(P, K, p, q);
    const double pq = p.dot(q);
    ++out.iterations;
    if (!(pq > 0)) {
      out.negative_curvature = true;
      if (std::isfinite(radius)) {
        to_boundary();
      } else if (it == 0) {  // no region yet: Steihaug's fallback, as pcg (M⁻¹b, a descent direction)
        x = z;
        xMx = rz;
      }
      break;
    }
    const double alpha = rz / pq;
    const double next = xMx + 2 * alpha * xMp + alpha * alpha * pMp;
    if (next >= radius * radius) {
      to_boundary();
      break;
    }
    x += alpha * p;
    r -= alpha * q;
    xMx = next;
    if (r.norm() <= eta * bn) break;
    M.solve(r, z);
    const double rz_new = r.dot(z);
    const double beta = rz_new / rz;
    xMp = beta * (xMp + alpha * pMp);
    pMp = rz_new + beta * beta * pMp;
    p = z + beta * p;
    rz = rz_new;
  }
  m_norm = std::sqrt(std::max(0.0, xMx));
  return out;
}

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
  const bool krylov = params.method == NonlinearMethod::NewtonKrylov;
  const bool element_prec = krylov && params.element_preconditioner && asmb.nodal_pressure();
  const SparsePattern& factor_pattern = element_prec ? asmb.preconditioner_pattern() : asmb.pattern();
  CholmodSolver chol(factor_pattern);
  const int ndof = asmb.pattern().dofs;

  SolveResult res;
  res.u = Eigen::VectorXd::Zero(ndof);
  Eigen::VectorXd prescribed = Eigen::VectorXd::Zero(ndof);
  for (const auto& c : model.constraints) prescribed[c.dof] = c.value_mm;

  std::vector<double> K, Kp;
  Eigen::VectorXd R, Rn, delta, ut, un, u_prev = res.u, minus_R;
  double eta = 0.1, rn_prev = 0;  // NewtonKrylov forcing term, previous residual
  double last_shift = 0;          // NewtonKrylov: the diagonal shift the last refresh needed
  int total_cg = 0;
  // Trust region (Newton–Krylov): on from the start ("always") or after the first load step
  // that fails with the line search ("auto"); the radius Δ (M-norm, mm-like) lives per step.
  bool trust = krylov && params.trust_region == TrustRegionMode::Always;
  double radius = std::numeric_limits<double>::infinity();
  int trust_rejections = 0;
  Eigen::VectorXd Kd;
  Bfgs bfgs;
  bool have_factor = false;
  int total_iterations = 0, cutbacks = 0;
  double lambda = 0, dl = std::min(params.initial_load_step, params.max_load_step), dl_prev = 0;
  double last_residual = 0;
  bool first_factor = true;

  // Factorises M (values in factor_pattern order) or, when it is not positive definite away
  // from the undeformed state (e.g. a large rotation in progress), a shifted M + σ·diag(M):
  // still a fine metric for the (quasi-)Newton step, the line search keeping it a descent step
  // (Levenberg–Marquardt).
  auto factorise_matrix = [&](const std::vector<double>& M, const Eigen::VectorXd& u, StepRecord& rec,
                              std::string& why) {
    bfgs.clear();
    // Newton–Krylov only needs a positive definite preconditioner: once a shift was needed,
    // start the next refresh at that shift instead of paying for failing factorisations.
    // At u = 0 no shift is tried (the undeformed tangent must be SPD), so start unshifted there.
    const double start = krylov && !u.isZero(0) ? last_shift : 0.0;
    bool done = false;
    if (start == 0.0) {
      ++rec.factorisations;
      done = chol.factorise(M);
    }
    if (!done) {
      bool shifted = false;
      const int shifts = params.max_tangent_shifts + (krylov && params.max_tangent_shifts > 0 ? 2 : 0);
      if (shifts > 0 && !u.isZero(0)) {
        std::vector<double> Ks;
        for (double sigma = std::max(start, 1e-2); !shifted && sigma <= 1e-2 * std::pow(10.0, shifts - 1) * 1.0001;
             sigma *= 10) {
          Ks = M;
          for (int c = 0; c < factor_pattern.dofs; ++c) {
            const int d = factor_pattern.colptr[c + 1] - 1;  // the diagonal closes each column
            Ks[d] += sigma * std::abs(M[d]);
          }
          ++rec.factorisations;
          shifted = chol.factorise(Ks);
          if (shifted) last_shift = sigma;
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
  auto factorise_at = [&](const Eigen::VectorXd& u, double lam, StepRecord& rec, std::string& why) {
    const Evaluation ev = element_prec ? asmb.preconditioner(u, Kp, params.preconditioner_volumetric_scale)
                                       : asmb.evaluate(u, lam, nullptr, &K);
    if (!ev.ok) {
      why = "element " + std::to_string(ev.bad_element) + " inverted";
      return false;
    }
    std::vector<double>& M = element_prec ? Kp : K;
    asmb.apply_constraints(&M, nullptr, &factor_pattern);
    return factorise_matrix(M, u, rec, why);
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
    }
    // Linear predictor (where the secant extrapolation has no previous step, or the increment
    // applied to the prescribed nodes alone inverted an element): the prescribed
    // increment d spread into the interior by the tangent at the last converged state u₀,
    //     K_ff δ_f = −R_f(u₀; λ + Δλ) − K_fc d_c,   u = u₀ + d + δ,
    // kept when it evaluates and lowers the residual (or rescues a load increment that
    // inverted an element next to a prescribed surface: the tet10 phantom's first step).
    if (params.linear_predictor && (dl_prev == 0 || !params.extrapolate || !ok) && !model.constraints.empty()) {
      Eigen::VectorXd d = Eigen::VectorXd::Zero(ndof), b, dp;
      for (const auto& c : model.constraints) d[c.dof] = ut[c.dof] - res.u[c.dof];
      const Evaluation e0 = asmb.evaluate(res.u, lt, &b, &K);
      std::string pwhy;
      if (e0.ok && d.cwiseAbs().maxCoeff() > 0) {
        sym_matvec(asmb.pattern(), K, d, Kd);
        b = -(b + Kd);
        asmb.apply_constraints(&K, &b);
        const bool fok = krylov && !element_prec ? factorise_matrix(K, res.u, rec, pwhy) : factorise_at(res.u, lt, rec, pwhy);
        if (fok) {
          const CgResult cg = pcg(asmb.pattern(), K, chol, b, 1e-6, params.cg_max_iterations, dp);
          rec.cg_iterations += cg.iterations;
          total_cg += cg.iterations;
          un = res.u + d + dp;
          const Evaluation ep = asmb.evaluate(un, lt, &Rn, nullptr);
          bool taken = false;
          const double before = ok ? rn : std::numeric_limits<double>::infinity();
          if (ep.ok) {
            asmb.apply_constraints(nullptr, &Rn);
            if (!ok || Rn.norm() < rn) {
              taken = true;
              if (!ok) r0 = b.norm();  // the linearised residual the step has to remove
              ut = un;
              R = Rn;
              rn = Rn.norm();
              energy = ep.energy;
              ok = true;
              why.clear();
            }
          }
          if (params.trace)
            progress.message("λ " + num(lt) + ": linear predictor " + (taken ? "taken" : "not taken") + ", |R| " +
                             num(ep.ok ? Rn.norm() : std::numeric_limits<double>::infinity()) + " against " +
                             num(before) + ", cg " + std::to_string(cg.iterations));
        }
      }
    }
    if (ok) {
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
    const double rtol = lt < 1.0 - 1e-12 ? std::max(params.residual_tolerance, params.intermediate_residual_tolerance)
                                         : params.residual_tolerance;
    bool conv = ok && (rn <= params.absolute_residual || rn <= rtol * rref);
    bool need_factor = params.method == NonlinearMethod::Newton || params.reform_each_step || !have_factor;
    int it = 0;
    rn_prev = 0;
    radius = std::numeric_limits<double>::infinity();
    rec.trust_region = trust;
    const int max_it = trust ? std::max(params.max_iterations, params.trust_region_max_iterations) : params.max_iterations;
    bool reuse_tangent = false;  // a rejected trust-region trial: same state, same K
    while (ok && !conv && it < max_it) {
      ++it;
      if (krylov && !reuse_tangent) {
        // The exact tangent for the matrix-vector products.
        const Evaluation et = asmb.evaluate(ut, lt, nullptr, &K);
        if (!et.ok) {
          why = "element " + std::to_string(et.bad_element) + " inverted";
          ok = false;
          break;
        }
        asmb.apply_constraints(&K, nullptr);
      }
      if (need_factor) {
        // Newton–Krylov on a tangent with the element pattern: the preconditioner is the tangent.
        const bool fok = krylov && !element_prec ? factorise_matrix(K, ut, rec, why) : factorise_at(ut, lt, rec, why);
        if (!fok) {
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
      bool fresh_factor = false;
      if (krylov) {
        // Eisenstat–Walker forcing term (choice 2), never asking for more than convergence needs.
        if (rn_prev > 0) {
          double e = 0.9 * (rn / rn_prev) * (rn / rn_prev);
          if (0.9 * eta * eta > 0.1) e = std::max(e, 0.9 * eta * eta);
          eta = std::min(e, 0.5);
        } else {
          eta = 0.5;
        }
        eta = std::max({eta, 0.5 * rtol * rref / std::max(rn, 1e-300), 1e-10});
        minus_R = -R;
        double m_norm = 0;
        bool on_boundary = false;
        const CgResult cg = trust ? pcg_trust(asmb.pattern(), K, chol, minus_R, eta, params.cg_max_iterations, radius,
                                              delta, m_norm, on_boundary)
                                  : pcg(asmb.pattern(), K, chol, minus_R, eta, params.cg_max_iterations, delta);
        rec.cg_iterations += cg.iterations;
        total_cg += cg.iterations;
        if (cg.negative_curvature) ++rec.negative_curvature;
        fresh_factor = rec.factorisations > 0 && cg.iterations <= 1;
        if (cg.iterations > params.cg_refresh_iterations) need_factor = true;
        if (trust) {
          // Trust-region step: accept when the energy falls by a fair share of what the
          // quadratic model predicts (ρ = actual / predicted decrease), else shrink Δ and retry.
          sym_matvec(asmb.pattern(), K, delta, Kd);
          const double predicted = -(R.dot(delta) + 0.5 * delta.dot(Kd));
          un = ut + delta;
          const Evaluation e2 = asmb.evaluate(un, lt, &Rn, nullptr);
          double rho = -1;
          double rnew = std::numeric_limits<double>::infinity();
          if (e2.ok) {
            asmb.apply_constraints(nullptr, &Rn);
            rnew = Rn.norm();
            const double actual = energy - e2.energy;
            // Near convergence the energy difference drowns in rounding: judge by the residual.
            const double noise = 1e-11 * (std::abs(energy) + std::abs(e2.energy));
            if (std::abs(actual) <= noise && std::abs(predicted) <= noise)
              rho = rnew < rn ? 1.0 : -1.0;
            else if (predicted > 0)
              rho = actual / predicted;
          }
          const double dnorm = std::isfinite(m_norm) && m_norm > 0 ? m_norm : 1.0;
          if (rho < 0.25) radius = 0.25 * dnorm;
          else if (rho > 0.75 && on_boundary) radius = 2 * radius;
          if (params.trace)
            progress.message("λ " + num(lt) + " it " + std::to_string(it) + ": trust region " +
                             (rho > params.trust_region_accept ? "accepted" : "rejected") + ", ρ " + num(rho) +
                             ", |R| " + num(rnew) + ", |δ|_M " + num(m_norm) + (on_boundary ? " (boundary)" : "") +
                             ", min J " + num(e2.ok ? e2.min_J : 0.0) + ", cg " + std::to_string(cg.iterations));
          if (!(rho > params.trust_region_accept)) {
            ++trust_rejections;
            ++rec.trust_rejections;
            if (!(radius > 1e-12)) {
              why = "the trust region collapsed (no step lowers the energy)";
              ok = false;
              break;
            }
            reuse_tangent = true;
            continue;  // same state, same tangent and factor, smaller region
          }
          reuse_tangent = false;
          if (!std::isfinite(rnew) || rnew > 1e6 * rref) {
            why = "the iteration diverged (residual " + num(rnew) + ")";
            ok = false;
            break;
          }
          ut = un;
          R = Rn;
          rn_prev = rn;
          rn = rnew;
          energy = e2.energy;
          rec.min_J = e2.min_J;
          rec.increment_mm = max_nodal(delta);
          ++total_iterations;
          conv = rn <= rtol * rref || rn <= params.absolute_residual;
          continue;
        }
      } else {
        if (params.method == NonlinearMethod::Bfgs)
          bfgs.apply(chol, R, delta);
        else
          chol.solve(R, delta);
        delta = -delta;
      }
      // Line search on φ(s) = δ·R(u + sδ).
      const double phi0 = delta.dot(R);
      if (!(phi0 < 0)) {  // not a descent direction: refresh the tangent and retry
        if ((params.method == NonlinearMethod::Bfgs && bfgs.size() > 0) || (krylov && !fresh_factor)) {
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
      rn_prev = rn;
      rn = rnew;
      energy = best_energy;
      rec.min_J = best_minJ;
      rec.increment_mm = max_nodal(step);
      ++total_iterations;
      if (params.trace)
        progress.message("λ " + num(lt) + " it " + std::to_string(it) + ": |R| " + num(rn) + " (R0 " + num(rref) +
                         "), step " + num(best_s) + ", |du| " + num(rec.increment_mm) + " mm, min J " + num(best_minJ) +
                         ", cg " + std::to_string(rec.cg_iterations) + ", factorisations " +
                         std::to_string(rec.factorisations) + ", " + num(step_timer.seconds()) + " s");
      conv = rn <= rtol * rref || rn <= params.absolute_residual;
    }
    rec.iterations = it;
    rec.residual = rn;
    rec.energy = energy;
    if (ok && !conv) why = "no convergence in " + std::to_string(max_it) + " iterations";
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
      // Auto: a step the line search could not converge, for whatever reason, is retried (smaller)
      // with the trust region, and the rest of the solve keeps it.
      if (krylov && params.trust_region == TrustRegionMode::Auto) trust = true;
      progress.message("load factor " + num(lt) + ": " + why + "; cutting the step back (" +
                       num(step_timer.seconds()) + " s)");
      dl *= 0.5;
      have_factor = false;  // the factor belongs to a rejected state
      last_shift = 0;       // and so does the shift it needed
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
                 {"trust_region", trust},
                 {"trust_region_rejections", trust_rejections},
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
                 {"cg_iterations", total_cg},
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
