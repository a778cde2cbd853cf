#include "reg/lddmm/hamiltonian.hpp"

#include <algorithm>

#include "kernel_batch.hpp"

namespace reg {

// Every sum runs row by row: for output point i, the kernel row against all control points
// (detail::kernel_row, vectorised exponentials), then the accumulation in index order. Rows
// are distributed over OpenMP threads; each output is written by one thread, so results do
// not depend on the thread count.
namespace {

struct RowBuffers {
  std::vector<double> r2, g, g1, g2, tmp;
  explicit RowBuffers(long m, int derivatives)
      : r2(static_cast<std::size_t>(m)),
        g(static_cast<std::size_t>(m)),
        g1(derivatives >= 1 ? static_cast<std::size_t>(m) : 0),
        g2(derivatives >= 2 ? static_cast<std::size_t>(m) : 0),
        tmp(static_cast<std::size_t>(m)) {}
  void row(const GaussianKernel& k, const double* y, const double* c, long m) {
    detail::kernel_row(k, y, c, m, r2.data(), g.data(), g1.empty() ? nullptr : g1.data(), g2.empty() ? nullptr : g2.data(),
                       tmp.data());
  }
};

// Structure-of-arrays copy of 3-vectors (unit-stride loops for the vectoriser).
struct Soa {
  std::vector<double> xv, yv, zv;
  const double *x, *y, *z;
  explicit Soa(const FlatPoints& f) {
    const std::size_t n = f.size() / 3;
    xv.resize(n);
    yv.resize(n);
    zv.resize(n);
    for (std::size_t i = 0; i < n; ++i) {
      xv[i] = f[3 * i];
      yv[i] = f[3 * i + 1];
      zv[i] = f[3 * i + 2];
    }
    x = xv.data();
    y = yv.data();
    z = zv.data();
  }
};

}  // namespace

double hamiltonian(const GaussianKernel& k, const FlatPoints& q, const FlatPoints& p) {
  const long m = static_cast<long>(q.size() / 3);
  double h = 0;
  // Reduction over i in a fixed order per thread block is not thread-count independent;
  // accumulate per row and sum serially instead.
  std::vector<double> row(static_cast<std::size_t>(m), 0.0);
#pragma omp parallel if (m * m > 400000)
  {
    RowBuffers b(m, 0);
#pragma omp for schedule(static)
    for (long i = 0; i < m; ++i) {
      const double* pi = &p[3 * i];
      b.row(k, &q[3 * i], q.data(), m);
      double s = 0;
      for (long j = 0; j < m; ++j) {
        const double* pj = &p[3 * j];
        s += b.g[static_cast<std::size_t>(j)] * (pi[0] * pj[0] + pi[1] * pj[1] + pi[2] * pj[2]);
      }
      row[static_cast<std::size_t>(i)] = s;
    }
  }
  for (double r : row) h += r;
  return 0.5 * h;
}

void hamiltonian_rhs(const GaussianKernel& k, const FlatPoints& q, const FlatPoints& p, FlatPoints& dq,
                     FlatPoints& dp) {
  const long m = static_cast<long>(q.size() / 3);
  dq.assign(q.size(), 0.0);
  dp.assign(q.size(), 0.0);
#pragma omp parallel if (m * m > 400000)
  {
    RowBuffers b(m, 1);
#pragma omp for schedule(static)
    for (long i = 0; i < m; ++i) {
      const double* qi = &q[3 * i];
      const double* pi = &p[3 * i];
      b.row(k, qi, q.data(), m);
      double v0 = 0, v1 = 0, v2 = 0, f0 = 0, f1 = 0, f2 = 0;
      for (long j = 0; j < m; ++j) {
        const double* qj = &q[3 * j];
        const double* pj = &p[3 * j];
        const double g = b.g[static_cast<std::size_t>(j)], g1 = b.g1[static_cast<std::size_t>(j)];
        v0 += g * pj[0];
        v1 += g * pj[1];
        v2 += g * pj[2];
        const double c = 2.0 * g1 * (pi[0] * pj[0] + pi[1] * pj[1] + pi[2] * pj[2]);
        f0 += c * (qi[0] - qj[0]);
        f1 += c * (qi[1] - qj[1]);
        f2 += c * (qi[2] - qj[2]);
      }
      dq[3 * i] = v0;
      dq[3 * i + 1] = v1;
      dq[3 * i + 2] = v2;
      dp[3 * i] = -f0;
      dp[3 * i + 1] = -f1;
      dp[3 * i + 2] = -f2;
    }
  }
}

void hamiltonian_hessian_vector(const GaussianKernel& k, const FlatPoints& q, const FlatPoints& p,
                                const FlatPoints& eq, const FlatPoints& ep, FlatPoints& hq, FlatPoints& hp) {
  // H_p_i = Σ_j g_ij p_j,  H_q_i = Σ_j 2 g'_ij (p_i·p_j) d_ij, with d_ij = q_i − q_j and
  // g as a function of r² = |d_ij|². Along (eq, ep), s_ij = δ(r²) = 2 d_ij·(eq_i − eq_j).
  // The j = i term needs no special case: d_ii = 0 and e_ii = 0 leave only g(0)·δp_i.
  const long m = static_cast<long>(q.size() / 3);
  hq.assign(q.size(), 0.0);
  hp.assign(q.size(), 0.0);
#pragma omp parallel if (m * m > 400000)
  {
    RowBuffers b(m, 2);
#pragma omp for schedule(static)
    for (long i = 0; i < m; ++i) {
      const double* qi = &q[3 * i];
      const double* pi = &p[3 * i];
      const double* ei = &eq[3 * i];
      const double* fi = &ep[3 * i];
      b.row(k, qi, q.data(), m);
      double a0 = 0, a1 = 0, a2 = 0, b0 = 0, b1 = 0, b2 = 0;
      for (long j = 0; j < m; ++j) {
        const double* qj = &q[3 * j];
        const double* pj = &p[3 * j];
        const double* ej = &eq[3 * j];
        const double* fj = &ep[3 * j];
        const double d0 = qi[0] - qj[0], d1 = qi[1] - qj[1], d2 = qi[2] - qj[2];
        const double e0 = ei[0] - ej[0], e1 = ei[1] - ej[1], e2 = ei[2] - ej[2];
        const std::size_t js = static_cast<std::size_t>(j);
        const double g = b.g[js], g1 = b.g1[js], g2 = b.g2[js];
        const double s = 2.0 * (d0 * e0 + d1 * e1 + d2 * e2);
        const double pp = pi[0] * pj[0] + pi[1] * pj[1] + pi[2] * pj[2];
        const double dpp = fi[0] * pj[0] + fi[1] * pj[1] + fi[2] * pj[2] + pi[0] * fj[0] + pi[1] * fj[1] +
                           pi[2] * fj[2];
        // δH_p_i
        b0 += g1 * s * pj[0] + g * fj[0];
        b1 += g1 * s * pj[1] + g * fj[1];
        b2 += g1 * s * pj[2] + g * fj[2];
        // δH_q_i = Σ_j 2 [ g'' s pp d + g' dpp d + g' pp e ]
        const double cd = 2.0 * (g2 * s * pp + g1 * dpp);
        const double ce = 2.0 * g1 * pp;
        a0 += cd * d0 + ce * e0;
        a1 += cd * d1 + ce * e1;
        a2 += cd * d2 + ce * e2;
      }
      hq[3 * i] = a0;
      hq[3 * i + 1] = a1;
      hq[3 * i + 2] = a2;
      hp[3 * i] = b0;
      hp[3 * i + 1] = b1;
      hp[3 * i + 2] = b2;
    }
  }
}

void kernel_velocity(const GaussianKernel& k, const FlatPoints& c, const FlatPoints& p, const FlatPoints& x,
                     FlatPoints& v) {
  const long m = static_cast<long>(c.size() / 3), n = static_cast<long>(x.size() / 3);
  v.assign(x.size(), 0.0);
  const Soa ps(p);
#pragma omp parallel if (n * m > 400000)
  {
    RowBuffers b(m, 0);
#pragma omp for schedule(static)
    for (long a = 0; a < n; ++a) {
      b.row(k, &x[3 * a], c.data(), m);
      double v0 = 0, v1 = 0, v2 = 0;
      const double* g = b.g.data();
#pragma omp simd reduction(+ : v0, v1, v2)
      for (long j = 0; j < m; ++j) {
        v0 += g[j] * ps.x[j];
        v1 += g[j] * ps.y[j];
        v2 += g[j] * ps.z[j];
      }
      v[3 * a] = v0;
      v[3 * a + 1] = v1;
      v[3 * a + 2] = v2;
    }
  }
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
#pragma omp parallel if (na * m > 400000)
  {
    RowBuffers b(std::max(m, na), 1);
#pragma omp for schedule(static)
    for (long r = 0; r < na; ++r) {
      const double* xa = &xa_pack[static_cast<std::size_t>(3 * r)];
      const double* wa = &wa_pack[static_cast<std::size_t>(3 * r)];
      b.row(k, xa, c.data(), m);
      double s0 = 0, s1 = 0, s2 = 0;
      const double* g1 = b.g1.data();
      const double w0 = wa[0], w1 = wa[1], w2 = wa[2], x0 = xa[0], x1 = xa[1], x2 = xa[2];
#pragma omp simd reduction(+ : s0, s1, s2)
      for (long j = 0; j < m; ++j) {
        const double t = 2.0 * g1[j] * (w0 * ps.x[j] + w1 * ps.y[j] + w2 * ps.z[j]);
        s0 += t * (x0 - cs.x[j]);
        s1 += t * (x1 - cs.y[j]);
        s2 += t * (x2 - cs.z[j]);
      }
      const long a = active[static_cast<std::size_t>(r)];
      gx[3 * a] += s0;
      gx[3 * a + 1] += s1;
      gx[3 * a + 2] += s2;
    }
#pragma omp for schedule(static)
    for (long j = 0; j < m; ++j) {
      const double* cj = &c[3 * j];
      const double* pj = &p[3 * j];
      b.row(k, cj, xa_pack.data(), na);
      double s0 = 0, s1 = 0, s2 = 0, r0 = 0, r1 = 0, r2 = 0;
      const double* g = b.g.data();
      const double* g1 = b.g1.data();
      const double p0 = pj[0], p1 = pj[1], p2 = pj[2], c0 = cj[0], c1 = cj[1], c2 = cj[2];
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
      gc[3 * j] += s0;
      gc[3 * j + 1] += s1;
      gc[3 * j + 2] += s2;
      gp[3 * j] += r0;
      gp[3 * j + 1] += r1;
      gp[3 * j + 2] += r2;
    }
  }
}

}  // namespace reg
