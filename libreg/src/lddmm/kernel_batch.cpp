#include "kernel_batch.hpp"

#include <cmath>

#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
#include <immintrin.h>
#define REGFEM_LIBMVEC_AVX2 1
#endif

namespace reg::detail {

#ifdef REGFEM_LIBMVEC_AVX2
#pragma GCC push_options
#pragma GCC target("avx2,fma")
extern "C" __m256d _ZGVdN4v_exp(__m256d);   // glibc libmvec, AVX2 variant of exp
namespace {
void exp_avx2(const double* in, double* out, long n) {
  long i = 0;
  for (; i + 4 <= n; i += 4) _mm256_storeu_pd(out + i, _ZGVdN4v_exp(_mm256_loadu_pd(in + i)));
  for (; i < n; ++i) out[i] = std::exp(in[i]);
}
}  // namespace
#pragma GCC pop_options

namespace {
const bool kHaveAvx2 = __builtin_cpu_supports("avx2");
}
#endif

void exp_batch(const double* in, double* out, long n) {
#ifdef REGFEM_LIBMVEC_AVX2
  if (kHaveAvx2) {
    exp_avx2(in, out, n);
    return;
  }
#endif
  for (long i = 0; i < n; ++i) out[i] = std::exp(in[i]);
}

void kernel_row(const GaussianKernel& k, const double* y, const double* c, long m, double* r2, double* g, double* g1,
                double* g2, double* tmp) {
  const double y0 = y[0], y1 = y[1], y2 = y[2];
  for (long j = 0; j < m; ++j) {
    const double d0 = y0 - c[3 * j], d1 = y1 - c[3 * j + 1], d2 = y2 - c[3 * j + 2];
    r2[j] = d0 * d0 + d1 * d1 + d2 * d2;
  }
  const auto& scales = k.scales();
  for (std::size_t s = 0; s < scales.size(); ++s) {
    const double cs = 1.0 / (2.0 * scales[s].sigma_mm * scales[s].sigma_mm), a = scales[s].weight;
    for (long j = 0; j < m; ++j) tmp[j] = -cs * r2[j];
    exp_batch(tmp, tmp, m);
    if (s == 0) {
      for (long j = 0; j < m; ++j) g[j] = a * tmp[j];
      if (g1)
        for (long j = 0; j < m; ++j) g1[j] = -cs * a * tmp[j];
      if (g2)
        for (long j = 0; j < m; ++j) g2[j] = cs * cs * a * tmp[j];
    } else {
      for (long j = 0; j < m; ++j) g[j] += a * tmp[j];
      if (g1)
        for (long j = 0; j < m; ++j) g1[j] -= cs * a * tmp[j];
      if (g2)
        for (long j = 0; j < m; ++j) g2[j] += cs * cs * a * tmp[j];
    }
  }
}

}  // namespace reg::detail
