#pragma once
// Sparse Cholesky factorisation A = L Lᵀ of a symmetric positive definite matrix for the
// surface filters (NICP normal equations, constrained Laplacians): CHOLMOD's supernodal
// factorisation (Chen, Davis, Hager & Rajamanickam 2008; BLAS-3 on dense supernodes),
// with the fill-reducing ordering chosen once by analyze() and a numeric refactorisation
// by factorize() for every new set of values on the same pattern. Falls back to Eigen's
// SimplicialLDLT when CHOLMOD reports the matrix not positive definite (e.g. a
// semi-definite constrained Laplacian), so callers get a factor or a clear failure.
//
// Only the LOWER triangle of A is read (column-major Eigen::SparseMatrix<double>, square).
// The numeric result of CHOLMOD's supernodal factor depends on the BLAS (OpenBLAS) but not
// on the OpenMP thread count of the caller.
#include <Eigen/Core>
#include <Eigen/SparseCore>
#include <memory>
#include <string>

namespace reg {

class SparseCholesky {
 public:
  SparseCholesky();
  ~SparseCholesky();
  SparseCholesky(SparseCholesky&&) noexcept;
  SparseCholesky& operator=(SparseCholesky&&) noexcept;
  SparseCholesky(const SparseCholesky&) = delete;
  SparseCholesky& operator=(const SparseCholesky&) = delete;

  // Symbolic analysis (ordering, elimination tree, supernodes) of A's pattern.
  void analyze(const Eigen::SparseMatrix<double>& A);
  // Numeric factorisation of A (the pattern given to analyze()). Returns false when A is
  // not positive definite and the LDLᵀ fallback failed too.
  bool factorize(const Eigen::SparseMatrix<double>& A);
  // analyze + factorize.
  bool compute(const Eigen::SparseMatrix<double>& A) {
    analyze(A);
    return factorize(A);
  }
  // x = A⁻¹ b for every column of b (n × k).
  Eigen::MatrixXd solve(const Eigen::MatrixXd& b) const;

  bool factored() const;
  long rows() const;
  long factor_nonzeros() const;      // non-zeros of L (0 before factorize)
  std::string method() const;        // "cholmod-supernodal" or "eigen-simplicial-ldlt"

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace reg
