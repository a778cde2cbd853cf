#pragma once
// Sparse symmetric positive-definite solves through CHOLMOD (SuiteSparse), supernodal LLᵀ.
// The symbolic analysis (fill-reducing ordering, elimination tree, supernodes) is done once
// per pattern and reused by every numeric factorisation.
#include <Eigen/Core>
#include <memory>
#include <vector>

#include "fem/solver/assembler.hpp"

namespace fem {

class CholmodSolver {
 public:
  explicit CholmodSolver(const SparsePattern& pattern);
  ~CholmodSolver();
  CholmodSolver(const CholmodSolver&) = delete;
  CholmodSolver& operator=(const CholmodSolver&) = delete;

  // Numeric factorisation of the matrix with `values` in pattern order. Returns false when the
  // matrix is not positive definite (or a pivot is not finite).
  bool factorise(const std::vector<double>& values);
  // x = A⁻¹ b with the last successful factorisation. Reuses one workspace: not for concurrent
  // calls on one solver.
  void solve(const Eigen::VectorXd& b, Eigen::VectorXd& x) const;
  // Reciprocal condition estimate (min/max diagonal of L, squared) of the last factorisation.
  double rcond() const;

  double analyse_seconds() const { return analyse_seconds_; }
  double factor_seconds() const { return factor_seconds_; }
  double solve_seconds() const { return solve_seconds_; }
  int factorisations() const { return factorisations_; }
  int solves() const { return solves_; }
  double factor_nonzeros() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  double analyse_seconds_ = 0, factor_seconds_ = 0;
  mutable double solve_seconds_ = 0;
  int factorisations_ = 0;
  mutable int solves_ = 0;
};

}  // namespace fem
