#include "reg/surface/sparse_cholesky.hpp"

#include <Eigen/CholmodSupport>
#include <Eigen/SparseCholesky>

#include "reg/core/error.hpp"

namespace reg {

struct SparseCholesky::Impl {
  Eigen::CholmodSupernodalLLT<Eigen::SparseMatrix<double>, Eigen::Lower> cholmod;
  Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>, Eigen::Lower> fallback;
  bool analysed = false, fallback_analysed = false, use_fallback = false, ok = false;
  long n = 0;
};

SparseCholesky::SparseCholesky() : impl_(std::make_unique<Impl>()) {
  // Supernodal always (not CHOLMOD's simplicial/supernodal heuristic): the surface systems
  // are large and BLAS-3 wins. Orderings: CHOLMOD's default list (AMD, then METIS/NESDIS
  // when AMD's fill is poor).
  impl_->cholmod.cholmod().supernodal = CHOLMOD_SUPERNODAL;
}
SparseCholesky::~SparseCholesky() = default;
SparseCholesky::SparseCholesky(SparseCholesky&&) noexcept = default;
SparseCholesky& SparseCholesky::operator=(SparseCholesky&&) noexcept = default;

void SparseCholesky::analyze(const Eigen::SparseMatrix<double>& A) {
  require(A.rows() == A.cols(), "sparse Cholesky: the matrix is not square");
  impl_->n = A.rows();
  impl_->cholmod.analyzePattern(A);
  impl_->analysed = impl_->cholmod.info() == Eigen::Success;
  impl_->fallback_analysed = false;
  impl_->use_fallback = false;
  impl_->ok = false;
}

bool SparseCholesky::factorize(const Eigen::SparseMatrix<double>& A) {
  require(A.rows() == impl_->n && A.cols() == impl_->n, "sparse Cholesky: factorize() with a different size than analyze()");
  if (impl_->analysed && !impl_->use_fallback) {
    impl_->cholmod.factorize(A);
    if (impl_->cholmod.info() == Eigen::Success) return impl_->ok = true;
    impl_->use_fallback = true;   // not positive definite: LDLᵀ from now on
  }
  if (!impl_->fallback_analysed) {
    impl_->fallback.analyzePattern(A);
    impl_->fallback_analysed = true;
  }
  impl_->fallback.factorize(A);
  impl_->use_fallback = true;
  return impl_->ok = impl_->fallback.info() == Eigen::Success;
}

Eigen::MatrixXd SparseCholesky::solve(const Eigen::MatrixXd& b) const {
  require(impl_->ok, "sparse Cholesky: solve() without a successful factorisation");
  require(b.rows() == impl_->n, "sparse Cholesky: right-hand side of the wrong size");
  Eigen::MatrixXd x = impl_->use_fallback ? Eigen::MatrixXd(impl_->fallback.solve(b)) : Eigen::MatrixXd(impl_->cholmod.solve(b));
  return x;
}

bool SparseCholesky::factored() const { return impl_->ok; }
long SparseCholesky::rows() const { return impl_->n; }

long SparseCholesky::factor_nonzeros() const {
  if (!impl_->ok) return 0;
  if (impl_->use_fallback) return static_cast<long>(impl_->fallback.matrixL().nestedExpression().nonZeros());
  return static_cast<long>(impl_->cholmod.cholmod().lnz);
}

std::string SparseCholesky::method() const { return impl_->use_fallback ? "eigen-simplicial-ldlt" : "cholmod-supernodal"; }

}  // namespace reg
