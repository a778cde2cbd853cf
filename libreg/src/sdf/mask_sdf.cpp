#include "reg/sdf/mask_sdf.hpp"

#include <omp.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <memory>
#if defined(__linux__)
#include <sys/mman.h>
#endif

#include "reg/core/error.hpp"
#include "reg/core/timer.hpp"

namespace reg {

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

// Per-axis cost of an index offset n: squared distance from a voxel centre to the cell n
// voxels away, ((|n| − ½) h)², and 0 for the voxel's own cell.
std::vector<double> cost_table(int n, double h) {
  std::vector<double> c(std::max(n, 1));
  c[0] = 0;
  for (int k = 1; k < n; ++k) c[k] = ((k - 0.5) * h) * ((k - 0.5) * h);
  return c;
}

// Smallest integer x at which candidate r (> q) is at least as good as q:
// Δ(x) = g(x − q) − g(x − r) ≥ fr − fq, with g(n) = H (|n| − ½)² (n ≠ 0), g(0) = 0.
// Δ is non-decreasing (g is convex on the integers), piecewise linear on five pieces.
long separation(int q, int r, double fq, double fr, double H) {
  const double delta = fr - fq;
  const double m = r - q;
  if (delta <= -H * m * (m + 1)) return static_cast<long>(std::ceil((delta / (H * m) + q + r - 1) / 2));
  if (delta <= -H * (m - 0.5) * (m - 0.5)) return q;
  if (m >= 2 && delta <= H * (m - 1) * (m - 2))
    return std::max<long>(q + 1, static_cast<long>(std::ceil((delta / (H * (m - 1)) + q + r) / 2)));
  if (delta <= H * (m - 0.5) * (m - 0.5)) return r;
  return std::max<long>(r + 1, static_cast<long>(std::ceil((delta / (H * m) + q + r + 1) / 2)));
}

struct Scratch {
  std::vector<int> v;
  std::vector<long> z;
  std::vector<double> f, out;
  explicit Scratch(int n) : v(n), z(n), f(n), out(n) {}
};

// out[x] = min_q f[q] + cost[|x − q|] for x in [0, n) (lower envelope, linear time).
void envelope(Scratch& s, int n, const std::vector<double>& cost, double H) {
  const double* f = s.f.data();
  int top = -1;
  for (int q = 0; q < n; ++q) {
    if (!(f[q] < kInf)) continue;
    long sep = 0;
    while (top >= 0) {
      sep = separation(s.v[top], q, f[s.v[top]], f[q], H);
      if (sep <= s.z[top]) --top;
      else break;
    }
    if (top < 0) sep = 0;
    if (sep >= n) continue;  // q never wins inside the row
    ++top;
    s.v[top] = q;
    s.z[top] = sep;
  }
  if (top < 0) {
    std::fill(s.out.begin(), s.out.begin() + n, kInf);
    return;
  }
  int k = 0;
  for (int x = 0; x < n; ++x) {
    while (k < top && s.z[k + 1] <= x) ++k;
    // The closed-form separation may round onto a neighbour: take the best of three.
    double best = f[s.v[k]] + cost[std::abs(x - s.v[k])];
    if (k > 0) best = std::min(best, f[s.v[k - 1]] + cost[std::abs(x - s.v[k - 1])]);
    if (k < top) best = std::min(best, f[s.v[k + 1]] + cost[std::abs(x - s.v[k + 1])]);
    s.out[x] = best;
  }
}

// Large buffers are touched page by page on first use; on Linux ask for transparent huge
// pages (a hint: a refusal changes nothing but the time).
void advise_huge_pages([[maybe_unused]] void* data, [[maybe_unused]] std::size_t bytes) {
#if defined(__linux__) && defined(MADV_HUGEPAGE)
  constexpr std::uintptr_t page = std::uintptr_t{1} << 21;
  const std::uintptr_t lo = (reinterpret_cast<std::uintptr_t>(data) + page - 1) & ~(page - 1);
  const std::uintptr_t hi = (reinterpret_cast<std::uintptr_t>(data) + bytes) & ~(page - 1);
  if (hi > lo) madvise(reinterpret_cast<void*>(lo), hi - lo, MADV_HUGEPAGE);
#endif
}

// D[v] = squared distance (mm²) from voxel v's centre to the union of the cells of the
// voxels w with (m[w] != 0) == want; +inf everywhere when there is none. D is fully written.
void transform(const Geometry& g, const unsigned char* mask, bool want, double* D) {
  const int nx = g.size[0], ny = g.size[1], nz = g.size[2];
  const std::size_t sy = static_cast<std::size_t>(nx), sz = static_cast<std::size_t>(nx) * ny;
  const std::vector<double> cx = cost_table(nx, g.spacing[0]), cy = cost_table(ny, g.spacing[1]),
                            cz = cost_table(nz, g.spacing[2]);
  const bool par = g.voxel_count() >= 32768;   // small grids: no parallel-region overhead

  // Pass along i on the binary input: distance to the nearest source in the row (an index
  // offset, then its cost; offset nx stands for "none": cost +inf).
  std::vector<double> cxi(cx);
  cxi.push_back(kInf);
  const unsigned char hit = want ? 1 : 0;
#pragma omp parallel if (par)
  {
    std::vector<int> off(nx);
#pragma omp for schedule(static)
    for (long r = 0; r < static_cast<long>(ny) * nz; ++r) {
      const std::size_t base = static_cast<std::size_t>(r) * nx;
      const unsigned char* m = mask + base;
      double* out = D + base;
      int last = -(nx + 1);
      for (int i = 0; i < nx; ++i) {
        if ((m[i] != 0) == hit) last = i;
        off[i] = std::min(i - last, nx);
      }
      last = 2 * nx + 1;
      for (int i = nx - 1; i >= 0; --i) {
        if ((m[i] != 0) == hit) last = i;
        out[i] = cxi[std::min({off[i], last - i, nx})];
      }
    }
  }
  // Passes along j and k: columns are gathered W at a time (W adjacent i share cache lines),
  // transformed one by one, and scattered back. Columns without a finite value (no source in
  // their plane yet) stay +inf and are skipped; so are columns that are all zero.
  constexpr int W = 16;
  const double Hy = g.spacing[1] * g.spacing[1], Hz = g.spacing[2] * g.spacing[2];
  auto column_pass = [&](int n, std::size_t stride, int outer, std::size_t outer_stride, const std::vector<double>& cost,
                         double H) {
#pragma omp parallel if (par)
    {
      Scratch s(n);
      std::vector<double> buf(static_cast<std::size_t>(W) * n);
#pragma omp for schedule(static)
      for (int o = 0; o < outer; ++o)
        for (int i0 = 0; i0 < nx; i0 += W) {
          const int w = std::min(W, nx - i0);
          double* base = D + i0 + outer_stride * o;
          unsigned finite = 0, nonzero = 0;   // bit c: column c has a finite / a non-zero value
          for (int t = 0; t < n; ++t) {
            const double* row = base + stride * t;
            for (int c = 0; c < w; ++c) {
              const double v = row[c];
              buf[static_cast<std::size_t>(c) * n + t] = v;
              finite |= static_cast<unsigned>(v < kInf) << c;
              nonzero |= static_cast<unsigned>(v != 0) << c;
            }
          }
          const unsigned work = finite & nonzero;
          if (!work) continue;
          for (int c = 0; c < w; ++c) {
            if (!((work >> c) & 1u)) continue;
            std::copy_n(buf.data() + static_cast<std::size_t>(c) * n, n, s.f.data());
            envelope(s, n, cost, H);
            std::copy_n(s.out.data(), n, buf.data() + static_cast<std::size_t>(c) * n);
          }
          for (int t = 0; t < n; ++t) {
            double* row = base + stride * t;
            for (int c = 0; c < w; ++c)
              if ((work >> c) & 1u) row[c] = buf[static_cast<std::size_t>(c) * n + t];
          }
        }
    }
  };
  if (ny > 1) column_pass(ny, sy, nz, sz, cy, Hy);
  if (nz > 1) column_pass(nz, sz, ny, sy, cz, Hz);
}

}  // namespace

std::vector<double> cell_distance_sq(const Mask& source) {
  std::vector<double> D(source.geometry.voxel_count());
  transform(source.geometry, source.voxels.data(), true, D.data());
  return D;
}

MaskSdfResult mask_sdf(const Mask& mask_in, const MaskSdfParams& params, Progress& progress) {
  Timer timer;
  mask_in.geometry.validate("mask");
  require(mask_in.voxels.size() == mask_in.geometry.voxel_count(), "mask: voxel count does not match its grid");
  std::size_t inside = 0;
  for (unsigned char v : mask_in.voxels) inside += v != 0;
  if (inside == 0) fail("mask: no voxel is inside, so the mask has no surface and no distance field");
  if (inside == mask_in.voxels.size() && !params.border_is_outside)
    fail("mask: every voxel is inside, so there is no boundary within the grid (use border_is_outside / --border-outside)");

  // With border_is_outside, embed the mask in a grid one voxel larger on every side.
  const Geometry& g0 = mask_in.geometry;
  const int pad = params.border_is_outside ? 1 : 0;
  Mask work;
  if (pad) {
    Geometry gp = g0;
    for (int d = 0; d < 3; ++d) gp.size[d] = g0.size[d] + 2;
    work = Mask(gp);
    for (int k = 0; k < g0.size[2]; ++k)
      for (int j = 0; j < g0.size[1]; ++j)
        for (int i = 0; i < g0.size[0]; ++i) work.at(i + 1, j + 1, k + 1) = mask_in.at(i, j, k) ? 1 : 0;
  }
  const Mask& m = pad ? work : mask_in;

  // One scratch buffer (not zero-filled: every pass writes it fully) serves both transforms.
  const std::size_t nw = m.geometry.voxel_count();
  std::unique_ptr<double[]> D(new double[nw]);
  advise_huge_pages(D.get(), nw * sizeof(double));
  MaskSdfResult result;
  result.distance.geometry = g0;
  result.distance.voxels.reserve(g0.voxel_count());
  advise_huge_pages(result.distance.voxels.data(), g0.voxel_count() * sizeof(float));
  result.distance.voxels.resize(g0.voxel_count());
  const int nx0 = g0.size[0], ny0 = g0.size[1], nz0 = g0.size[2];
  const bool par = nw >= 32768;
  double dmin = 0, dmax = 0;
  for (int pass = 0; pass < 2; ++pass) {
    // pass 0: outside voxels, distance to the inside cells; pass 1: inside voxels, to the outside.
    progress.update(0.5 * pass, pass == 0 ? "distance to inside" : "distance to outside");
    transform(m.geometry, m.voxels.data(), pass == 0, D.get());
    const bool want_inside = pass == 1;
#pragma omp parallel for schedule(static) if (par) reduction(min : dmin) reduction(max : dmax)
    for (long r = 0; r < static_cast<long>(ny0) * nz0; ++r) {
      const int j = static_cast<int>(r % ny0), k = static_cast<int>(r / ny0);
      const std::size_t w0 = m.geometry.linear_index(pad, j + pad, k + pad);
      float* out = result.distance.voxels.data() + static_cast<std::size_t>(r) * nx0;
      for (int i = 0; i < nx0; ++i) {
        if ((m.voxels[w0 + i] != 0) != want_inside) continue;
        const double d = want_inside ? -std::sqrt(D[w0 + i]) : std::sqrt(D[w0 + i]);
        out[i] = static_cast<float>(d);
        dmin = std::min(dmin, d);
        dmax = std::max(dmax, d);
      }
    }
  }
  progress.update(1.0, "done");
  Report& r = result.report;
  r.filter = "mask-sdf";
  r.seconds = timer.seconds();
  r.iterations = 1;
  r.details = {{"voxels", g0.voxel_count()}, {"inside_voxels", inside}, {"min_mm", dmin}, {"max_mm", dmax},
               {"border_is_outside", params.border_is_outside}, {"threads", omp_get_max_threads()},
               {"zero_level", "boundary of the union of inside voxel cells (halfway between centres)"}};
  return result;
}

}  // namespace reg
