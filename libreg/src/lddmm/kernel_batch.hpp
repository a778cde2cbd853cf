#pragma once
// Internal: Gaussian kernel values for one point against many (a "row"), the inner loop of
// every landmark-LDDMM sum (hamiltonian.cpp, dense_flow.cpp). The exponentials go through
// glibc's vector math library (libmvec, 4 doubles per AVX2 call, ≤ 4 ulp) when the CPU has
// AVX2, else std::exp — about 4x faster than scalar exp. The choice depends on the CPU only,
// so results do not depend on the thread count.
#include "reg/lddmm/kernel.hpp"

namespace reg::detail {

// out[j] = exp(in[j]), j < n (in == out allowed).
void exp_batch(const double* in, double* out, long n);

// For y (3 values) against points c (3m values): r2[j] = |y − c_j|², g[j] = k(r2[j]) and,
// when non-null, g1[j] = dg/d(r²), g2[j] = d²g/d(r²)². `tmp` holds m scratch values.
void kernel_row(const GaussianKernel& k, const double* y, const double* c, long m, double* r2, double* g, double* g1,
                double* g2, double* tmp);

}  // namespace reg::detail
