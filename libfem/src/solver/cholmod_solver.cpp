#include "fem/solver/cholmod_solver.hpp"

#include <cholmod.h>
#include <dlfcn.h>

#include <cmath>
#include <cstring>

#include "reg/core/error.hpp"
#include "reg/core/timer.hpp"

namespace fem {

namespace {
// OpenBLAS (the Debian BLAS alternative regfem installs) threads its BLAS-2 kernels too: in a
// triangular solve that means a thread wake-up per supernode, which costs far more than it
// gains (and burns system time on a loaded machine). Solves run its kernels on one thread;
// factorisations keep its default. Looked up at run time: any other BLAS is left alone.
struct BlasThreads {
  using Set = void (*)(int);
  using Get = int (*)();
  Set set = reinterpret_cast<Set>(dlsym(RTLD_DEFAULT, "openblas_set_num_threads"));
  Get get = reinterpret_cast<Get>(dlsym(RTLD_DEFAULT, "openblas_get_num_threads"));
};
const BlasThreads& blas_threads() {
  static const BlasThreads b;
  return b;
}
class SingleThreadBlas {
 public:
  SingleThreadBlas() {
    const auto& b = blas_threads();
    if (b.set && b.get) {
      saved_ = b.get();
      if (saved_ != 1) b.set(1);
    }
  }
  ~SingleThreadBlas() {
    if (saved_ > 1) blas_threads().set(saved_);
  }
  SingleThreadBlas(const SingleThreadBlas&) = delete;
  SingleThreadBlas& operator=(const SingleThreadBlas&) = delete;

 private:
  int saved_ = 0;
};
}  // namespace

struct CholmodSolver::Impl {
  cholmod_common common;
  cholmod_sparse* A = nullptr;
  cholmod_factor* L = nullptr;
  // cholmod_solve2's solution and workspaces, kept across solves: a fresh allocation per solve
  // (cholmod_solve) is an mmap + page faults + zeroing for every PCG iteration.
  cholmod_dense *X = nullptr, *Y = nullptr, *E = nullptr;
  bool factored = false;
};

CholmodSolver::CholmodSolver(const SparsePattern& pattern) : impl_(std::make_unique<Impl>()) {
  reg::Timer timer;
  cholmod_start(&impl_->common);
  impl_->common.supernodal = CHOLMOD_SUPERNODAL;
  impl_->common.print = 0;
  impl_->common.error_handler = nullptr;
  // Nested dissection (METIS) gives far less fill than AMD on 3-D tet meshes; keep AMD as the
  // fallback CHOLMOD compares against, and take whichever has the fewer factor non-zeros.
  impl_->common.nmethods = 2;
  impl_->common.method[0].ordering = CHOLMOD_METIS;
  impl_->common.method[1].ordering = CHOLMOD_AMD;
  const std::size_t n = pattern.dofs, nnz = pattern.nonzeros();
  impl_->A = cholmod_allocate_sparse(n, n, nnz, 1, 1, 1, CHOLMOD_REAL, &impl_->common);
  if (!impl_->A) reg::fail("CHOLMOD could not allocate the stiffness matrix (out of memory)");
  std::memcpy(impl_->A->p, pattern.colptr.data(), sizeof(int) * (n + 1));
  std::memcpy(impl_->A->i, pattern.rowind.data(), sizeof(int) * nnz);
  std::fill_n(static_cast<double*>(impl_->A->x), nnz, 0.0);
  impl_->L = cholmod_analyze(impl_->A, &impl_->common);
  if (!impl_->L) reg::fail("CHOLMOD symbolic analysis failed (status " + std::to_string(impl_->common.status) + ")");
  analyse_seconds_ = timer.seconds();
}

CholmodSolver::~CholmodSolver() {
  for (cholmod_dense** d : {&impl_->X, &impl_->Y, &impl_->E})
    if (*d) cholmod_free_dense(d, &impl_->common);
  if (impl_->L) cholmod_free_factor(&impl_->L, &impl_->common);
  if (impl_->A) cholmod_free_sparse(&impl_->A, &impl_->common);
  cholmod_finish(&impl_->common);
}

bool CholmodSolver::factorise(const std::vector<double>& values) {
  reg::Timer timer;
  std::memcpy(impl_->A->x, values.data(), sizeof(double) * values.size());
  impl_->common.status = CHOLMOD_OK;
  const int ok = cholmod_factorize(impl_->A, impl_->L, &impl_->common);
  ++factorisations_;
  factor_seconds_ += timer.seconds();
  impl_->factored = ok && impl_->common.status == CHOLMOD_OK && impl_->L->minor == impl_->L->n;
  if (impl_->factored) {
    const double r = rcond();
    if (!(r > 0) || !std::isfinite(r)) impl_->factored = false;
  }
  return impl_->factored;
}

void CholmodSolver::solve(const Eigen::VectorXd& b, Eigen::VectorXd& x) const {
  reg::require(impl_->factored, "CHOLMOD solve without a valid factorisation");
  reg::Timer timer;
  cholmod_dense B;
  B.nrow = b.size();
  B.ncol = 1;
  B.nzmax = b.size();
  B.d = b.size();
  B.x = const_cast<double*>(b.data());
  B.z = nullptr;
  B.xtype = CHOLMOD_REAL;
  B.dtype = CHOLMOD_DOUBLE;
  int ok = 0;
  {
    const SingleThreadBlas single;
    ok = cholmod_solve2(CHOLMOD_A, impl_->L, &B, nullptr, &impl_->X, nullptr, &impl_->Y, &impl_->E, &impl_->common);
  }
  if (!ok || !impl_->X) reg::fail("CHOLMOD solve failed (status " + std::to_string(impl_->common.status) + ")");
  x = Eigen::Map<const Eigen::VectorXd>(static_cast<const double*>(impl_->X->x), b.size());
  ++solves_;
  solve_seconds_ += timer.seconds();
}

double CholmodSolver::rcond() const { return cholmod_rcond(impl_->L, &impl_->common); }

double CholmodSolver::factor_nonzeros() const { return impl_->common.lnz; }

}  // namespace fem
