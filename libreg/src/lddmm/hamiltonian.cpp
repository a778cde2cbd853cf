#include "reg/lddmm/hamiltonian.hpp"

#include <algorithm>

#include "kernel_batch.hpp"

namespace reg {

// Every sum runs row by row: for output point i, the kernel row against all control points
// (detail::kernel_row, vectorised exponentials), then the accumulation in index order. Rows
// are distributed over OpenMP threads; each output is written by one thread, so results do
// not depend on the thread count.
namespace {

// Rows below this much work (rows × columns) run on one thread: a parallel region costs
// about as much as 10⁴ kernel evaluations.
constexpr long kParallelWork = 50000;

struct RowBuffers {
  std::vector<double> r2, g, g1, g2, tmp;
  explicit RowBuffers(long m, int derivatives)
      : r2(static_cast<std::size_t>(m)),
        g(static_cast<std::size_t>(m)),
        g1(derivatives >= 1 ? static_cast<std::size_t>(m) : 0),
        g2(derivatives >= 2 ? static_cast<std::size_t>(m) : 0),
        tmp(static_cast<std::size_t>(m)) {}
};

// Calls row(i, b) for i < n, b holding the kernel row of point y_i (y: 3n values) against
// the m points c, and its derivatives with respect to r² up to `derivatives` (0..2).
template <class Row>
void for_each_row(const GaussianKernel& k, const double* y, long n, const double* c, long m, int derivatives, Row&& row) {
#pragma omp parallel if (n * m > kParallelWork)
  {
    RowBuffers b(m, derivatives);
#pragma omp for schedule(static)
    for (long i = 0; i < n; ++i) {
      detail::kernel_row(k, y + 3 * i, c, m, b.r2.data(), b.g.data(), b.g1.empty() ? nullptr : b.g1.data(),
                         b.g2.empty() ? nullptr : b.g2.data(), b.tmp.data());
      row(i, b);
    }
  }
}

// Structure-of-arrays copy of 3-vectors (unit-stride loops for the vectoriser).
struct Soa {
  std::vector<double> x, y, z;
  explicit Soa(const FlatPoints& f) : x(f.size() / 3), y(f.size() / 3), z(f.size() / 3) {
    for (std::size_t i = 0; i < x.size(); ++i) {
      x[i] = f[3 * i];
      y[i] = f[3 * i + 1];
      z[i] = f[3 * i + 2];
    }
  }
};

void store(FlatPoints& out, long i, double a, double b, double c) {
  out[static_cast<std::size_t>(3 * i)] = a;
  out[static_cast<std::size_t>(3 * i + 1)] = b;
  out[static_cast<std::size_t>(3 * i + 2)] = c;
}

void add(FlatPoints& out, long i, double a, double b, double c) {
  out[static_cast<std::size_t>(3 * i)] += a;
  out[static_cast<std::size_t>(3 * i + 1)] += b;
  out[static_cast<std::size_t>(3 * i + 2)] += c;
}

}  // namespace

double hamiltonian(const GaussianKernel& k, const FlatPoints& q, const FlatPoints& p) {
  const long m = static_cast<long>(q.size() / 3);
  const Soa ps(p);
  // Per-row sums added serially: a reduction over threads would depend on their number.
  std::vector<double> row(static_cast<std::size_t>(m), 0.0);
  for_each_row(k, q.data(), m, q.data(), m, 0, [&](long i, const RowBuffers& b) {
    const double pi0 = p[3 * i], pi1 = p[3 * i + 1], pi2 = p[3 * i + 2];
    const double* g = b.g.data();
    double s = 0;
#pragma omp simd reduction(+ : s)
    for (long j = 0; j < m; ++j) s += g[j] * (pi0 * ps.x[j] + pi1 * ps.y[j] + pi2 * ps.z[j]);
    row[static_cast<std::size_t>(i)] = s;
  });
  double h = 0;
  for (double r : row) h += r;
  return 0.5 * h;
}

void hamiltonian_rhs(const GaussianKernel& k, const FlatPoints& q, const FlatPoints& p, FlatPoints& dq,
                     FlatPoints& dp) {
  const long m = static_cast<long>(q.size() / 3);
  dq.assign(q.size(), 0.0);
  dp.assign(q.size(), 0.0);
  const Soa qs(q), ps(p);
  for_each_row(k, q.data(), m, q.data(), m, 1, [&](long i, const RowBuffers& b) {
    const double qi0 = q[3 * i], qi1 = q[3 * i + 1], qi2 = q[3 * i + 2];
    const double pi0 = p[3 * i], pi1 = p[3 * i + 1], pi2 = p[3 * i + 2];
    const double *g = b.g.data(), *g1 = b.g1.data();
    double v0 = 0, v1 = 0, v2 = 0, f0 = 0, f1 = 0, f2 = 0;
#pragma omp simd reduction(+ : v0, v1, v2, f0, f1, f2)
    for (long j = 0; j < m; ++j) {
      v0 += g[j] * ps.x[j];
      v1 += g[j] * ps.y[j];
      v2 += g[j] * ps.z[j];
      const double c = 2.0 * g1[j] * (pi0 * ps.x[j] + pi1 * ps.y[j] + pi2 * ps.z[j]);
      f0 += c * (qi0 - qs.x[j]);
      f1 += c * (qi1 - qs.y[j]);
      f2 += c * (qi2 - qs.z[j]);
    }
    store(dq, i, v0, v1, v2);
    store(dp, i, -f0, -f1, -f2);
  });
}

void hamiltonian_hessian_vector(const GaussianKernel& k, const FlatPoints& q, const FlatPoints& p,
                                const FlatPoints& eq, const FlatPoints& ep, FlatPoints& hq, FlatPoints& hp) {
  // H_p_i = Σ_j g_ij p_j,  H_q_i = Σ_j 2 g'_ij (p_i·p_j) d_ij, with d_ij = q_i − q_j and
  // g as a function of r² = |d_ij|². Along (eq, ep), s_ij = δ(r²) = 2 d_ij·(eq_i − eq_j).
  // The j = i term needs no special case: d_ii = 0 and e_ii = 0 leave only g(0)·δp_i.
  const long m = static_cast<long>(q.size() / 3);
  hq.assign(q.size(), 0.0);
  hp.assign(q.size(), 0.0);
  const Soa qs(q), ps(p), es(eq), fs(ep);
  for_each_row(k, q.data(), m, q.data(), m, 2, [&](long i, const RowBuffers& b) {
    const double qi0 = q[3 * i], qi1 = q[3 * i + 1], qi2 = q[3 * i + 2];
    const double pi0 = p[3 * i], pi1 = p[3 * i + 1], pi2 = p[3 * i + 2];
    const double ei0 = eq[3 * i], ei1 = eq[3 * i + 1], ei2 = eq[3 * i + 2];
    const double fi0 = ep[3 * i], fi1 = ep[3 * i + 1], fi2 = ep[3 * i + 2];
    const double *g = b.g.data(), *g1 = b.g1.data(), *g2 = b.g2.data();
    double a0 = 0, a1 = 0, a2 = 0, b0 = 0, b1 = 0, b2 = 0;
#pragma omp simd reduction(+ : a0, a1, a2, b0, b1, b2)
    for (long j = 0; j < m; ++j) {
      const double d0 = qi0 - qs.x[j], d1 = qi1 - qs.y[j], d2 = qi2 - qs.z[j];
      const double e0 = ei0 - es.x[j], e1 = ei1 - es.y[j], e2 = ei2 - es.z[j];
      const double s = 2.0 * (d0 * e0 + d1 * e1 + d2 * e2);
      const double pp = pi0 * ps.x[j] + pi1 * ps.y[j] + pi2 * ps.z[j];
      const double dpp = fi0 * ps.x[j] + fi1 * ps.y[j] + fi2 * ps.z[j] + pi0 * fs.x[j] + pi1 * fs.y[j] + pi2 * fs.z[j];
      // δH_p_i
      b0 += g1[j] * s * ps.x[j] + g[j] * fs.x[j];
      b1 += g1[j] * s * ps.y[j] + g[j] * fs.y[j];
      b2 += g1[j] * s * ps.z[j] + g[j] * fs.z[j];
      // δH_q_i = Σ_j 2 [ g'' s pp d + g' dpp d + g' pp e ]
      const double cd = 2.0 * (g2[j] * s * pp + g1[j] * dpp);
      const double ce = 2.0 * g1[j] * pp;
      a0 += cd * d0 + ce * e0;
      a1 += cd * d1 + ce * e1;
      a2 += cd * d2 + ce * e2;
    }
    store(hq, i, a0, a1, a2);
    store(hp, i, b0, b1, b2);
  });
}

void kernel_velocity(const GaussianKernel& k, const FlatPoints& c, const FlatPoints& p, const FlatPoints& x,
                     FlatPoints& v) {
  const long m = static_cast<long>(c.size() / 3), n = static_cast<long>(x.size() / 3);
  v.assign(x.size(), 0.0);
  const Soa ps(p);
  for_each_row(k, x.data(), n, c.data(), m, 0, [&](long a, const RowBuffers& b) {
    const double* g = b.g.data();
    double v0 = 0, v1 = 0, v2 = 0;
#pragma omp simd reduction(+ : v0, v1, v2)
    for (long j = 0; j < m; ++j) {
      v0 += g[j] * ps.x[j];
      v1 += g[j] * ps.y[j];
      v2 += g[j] * ps.z[j];
    }
    store(v, a, v0, v1, v2);
  });
}

void kernel_velocity_adjoint(const GaussianKernel& k, const FlatPoints& c, const FlatPoints& p,
                             const FlatPoints& x, const FlatPoints& w, FlatPoints& gc, FlatPoints& gp,
                             FlatPoints& gx) {
  // S = Σ_a w_a·Σ_j g_aj p_j with e_aj = x_a − c_j:
  //   ∂S/∂x_a =  Σ_j 2 g'_aj (w_a·p_j) e_aj,   ∂S/∂c_j = −Σ_a 2 g'_aj (w_a·p_j) e_aj,
  //   ∂S/∂p_j =  Σ_a g_aj w_a.
  // Two passes (rows over a, then rows over j), each output owned by one thread. Passive
  // points with w_a = 0 (unmatched) are skipped in both.
  const long m = static_cast<long>(c.size() / 3), n = static_cast<long>(x.size() / 3);
  std::vector<long> active;
  active.reserve(static_cast<std::size_t>(n));
  for (long a = 0; a < n; ++a)
    if (w[3 * a] != 0 || w[3 * a + 1] != 0 || w[3 * a + 2] != 0) active.push_back(a);
  const long na = static_cast<long>(active.size());
  FlatPoints xa_pack(3 * static_cast<std::size_t>(na)), wa_pack(3 * static_cast<std::size_t>(na));
  for (long r = 0; r < na; ++r)
    for (int d = 0; d < 3; ++d) {
      xa_pack[static_cast<std::size_t>(3 * r + d)] = x[static_cast<std::size_t>(3 * active[static_cast<std::size_t>(r)] + d)];
      wa_pack[static_cast<std::size_t>(3 * r + d)] = w[static_cast<std::size_t>(3 * active[static_cast<std::size_t>(r)] + d)];
    }
  const Soa ps(p), cs(c), xs(xa_pack), ws(wa_pack);
  for_each_row(k, xa_pack.data(), na, c.data(), m, 1, [&](long r, const RowBuffers& b) {
    const double* g1 = b.g1.data();
    const double w0 = wa_pack[3 * r], w1 = wa_pack[3 * r + 1], w2 = wa_pack[3 * r + 2];
    const double x0 = xa_pack[3 * r], x1 = xa_pack[3 * r + 1], x2 = xa_pack[3 * r + 2];
    double s0 = 0, s1 = 0, s2 = 0;
#pragma omp simd reduction(+ : s0, s1, s2)
    for (long j = 0; j < m; ++j) {
      const double t = 2.0 * g1[j] * (w0 * ps.x[j] + w1 * ps.y[j] + w2 * ps.z[j]);
      s0 += t * (x0 - cs.x[j]);
      s1 += t * (x1 - cs.y[j]);
      s2 += t * (x2 - cs.z[j]);
    }
    add(gx, active[static_cast<std::size_t>(r)], s0, s1, s2);
  });
  for_each_row(k, c.data(), m, xa_pack.data(), na, 1, [&](long j, const RowBuffers& b) {
    const double *g = b.g.data(), *g1 = b.g1.data();
    const double p0 = p[3 * j], p1 = p[3 * j + 1], p2 = p[3 * j + 2], c0 = c[3 * j], c1 = c[3 * j + 1], c2 = c[3 * j + 2];
    double s0 = 0, s1 = 0, s2 = 0, r0 = 0, r1 = 0, r2 = 0;
#pragma omp simd reduction(+ : s0, s1, s2, r0, r1, r2)
    for (long r = 0; r < na; ++r) {
      const double t = 2.0 * g1[r] * (ws.x[r] * p0 + ws.y[r] * p1 + ws.z[r] * p2);
      s0 -= t * (xs.x[r] - c0);
      s1 -= t * (xs.y[r] - c1);
      s2 -= t * (xs.z[r] - c2);
      r0 += g[r] * ws.x[r];
      r1 += g[r] * ws.y[r];
      r2 += g[r] * ws.z[r];
    }
    add(gc, j, s0, s1, s2);
    add(gp, j, r0, r1, r2);
  });
}

}  // namespace reg
