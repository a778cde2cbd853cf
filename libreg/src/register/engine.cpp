#include "engine.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#ifdef __SSE2__
#include <emmintrin.h>
#endif
#ifdef _OPENMP
#include <omp.h>
#endif

#include "reg/core/error.hpp"
#include "reg/core/random.hpp"
#include "reg/image/interpolate.hpp"
#include "reg/image/smooth.hpp"
#include "reg/register/bspline_transform.hpp"

namespace reg::detail {

// ---- intensity preprocessing ---------------------------------------------------------------

IntensityRange percentile_range(const ImageF& image, const Mask* mask, double p_lo, double p_hi,
                                const std::string& what) {
  std::vector<float> v;
  v.reserve(image.voxels.size());
  if (mask) {
    require_congruent(image.geometry, what, mask->geometry, "its mask");
    for (std::size_t i = 0; i < image.voxels.size(); ++i)
      if (mask->voxels[i] && std::isfinite(image.voxels[i])) v.push_back(image.voxels[i]);
    if (v.empty()) fail_file(what, "the mask is empty (no voxel inside it)");
  } else {
    for (float x : image.voxels)
      if (std::isfinite(x)) v.push_back(x);
    if (v.empty()) fail_file(what, "image has no finite voxel");
  }
  const auto [mn, mx] = std::minmax_element(v.begin(), v.end());
  if (!(*mx > *mn)) fail_file(what, std::string("image is constant") + (mask ? " inside the mask" : "") + " (value " +
                                        std::to_string(*mn) + "): nothing to register");
  const double full_lo = *mn, full_hi = *mx;
  auto pick = [&](double p) {
    const std::size_t k = static_cast<std::size_t>(std::clamp(p / 100.0, 0.0, 1.0) * (v.size() - 1) + 0.5);
    std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(k), v.end());
    return static_cast<double>(v[k]);
  };
  IntensityRange r{pick(p_lo), pick(p_hi)};
  if (!(r.hi > r.lo)) r = {full_lo, full_hi};  // e.g. > 98 % background: fall back to min/max
  return r;
}

ImageF rescale(const ImageF& image, IntensityRange r, double scale, double offset) {
  ImageF out(image.geometry);
  const double k = scale / (r.hi - r.lo);
  for (std::size_t i = 0; i < image.voxels.size(); ++i) {
    const double v = image.voxels[i];
    out.voxels[i] = std::isfinite(v) ? static_cast<float>(std::clamp((v - r.lo) * k, 0.0, scale) + offset)
                                     : std::numeric_limits<float>::quiet_NaN();
  }
  return out;
}

// ---- pyramid --------------------------------------------------------------------------------

std::array<bool, 3> axes_to_halve(const Geometry& g, int min_size) {
  const double finest = g.spacing.minCoeff();
  std::array<bool, 3> h{};
  for (int d = 0; d < 3; ++d) h[d] = g.size[d] >= 2 * min_size && g.spacing[d] * 2 <= std::sqrt(2.0) * 2 * finest;
  return h;
}

Geometry downsample_geometry(const Geometry& g, std::array<bool, 3> halve) {
  Geometry out = g;
  for (int d = 0; d < 3; ++d) {
    if (!halve[d]) continue;
    out.size[d] = std::max(1, g.size[d] / 2);
    out.spacing[d] = g.spacing[d] * 2;
    out.origin += g.direction.col(d) * (0.5 * g.spacing[d]);
  }
  return out;
}

ImageF downsample(const ImageF& image, std::array<bool, 3> halve) {
  ImageF cur = image;
  for (int d = 0; d < 3; ++d) {
    if (!halve[d]) continue;
    std::array<bool, 3> one{};
    one[d] = true;
    ImageF next(downsample_geometry(cur.geometry, one));
    const auto& s = cur.geometry.size;
    const auto& t = next.geometry.size;
    const std::ptrdiff_t stride[3] = {1, s[0], static_cast<std::ptrdiff_t>(s[0]) * s[1]};
    const int n = s[d];
#pragma omp parallel for schedule(static)
    for (int k = 0; k < t[2]; ++k)
      for (int j = 0; j < t[1]; ++j)
        for (int i = 0; i < t[0]; ++i) {
          int idx[3] = {i, j, k};
          const int c = idx[d];
          idx[d] = 0;
          const float* line = cur.voxels.data() + idx[0] * stride[0] + idx[1] * stride[1] + idx[2] * stride[2];
          auto at = [&](int q) { return static_cast<double>(line[std::clamp(q, 0, n - 1) * stride[d]]); };
          const double v = (at(2 * c - 1) + 3 * at(2 * c) + 3 * at(2 * c + 1) + at(2 * c + 2)) / 8;
          next.at(i, j, k) = static_cast<float>(v);
        }
    cur = std::move(next);
  }
  return cur;
}

std::vector<ImageF> pyramid(const ImageF& image, int levels, int min_size) {
  std::vector<ImageF> out(static_cast<std::size_t>(std::max(1, levels)));
  out.back() = image;
  for (int l = static_cast<int>(out.size()) - 2; l >= 0; --l) {
    const auto h = axes_to_halve(out[l + 1].geometry, min_size);
    out[l] = downsample(out[l + 1], h);
  }
  return out;
}

Mask mask_on(const Mask* mask, const Geometry& g) {
  Mask out(g, 1);
  if (!mask) return out;
#pragma omp parallel for schedule(static)
  for (int k = 0; k < g.size[2]; ++k)
    for (int j = 0; j < g.size[1]; ++j)
      for (int i = 0; i < g.size[0]; ++i)
        out.at(i, j, k) = sample_nearest(*mask, g.voxel_world(i, j, k), static_cast<unsigned char>(0)) ? 1 : 0;
  return out;
}

// ---- B-spline tables ----------------------------------------------------------------------

LatticeTables make_tables(const Geometry& image, const Geometry& lattice) {
  if ((image.direction - lattice.direction).cwiseAbs().maxCoeff() > 1e-6)
    fail("internal: B-spline lattice is not aligned with the image axes");
  LatticeTables t;
  t.image_size = image.size;
  t.lattice_size = lattice.size;
  const Eigen::Vector3d o = lattice.to_index(image.origin);
  for (int d = 0; d < 3; ++d) {
    AxisTable& a = t.axis[d];
    const int n = image.size[d];
    a.nodes = lattice.size[d];
    a.node.resize(n);
    a.w.resize(n);
    a.dw.resize(n);
    const double step = image.spacing[d] / lattice.spacing[d];
    for (int i = 0; i < n; ++i) {
      const double x = o[d] + i * step;
      const double f = std::floor(x);
      double w[4], dw[4];
      bspline_basis(x - f, w, dw);
      for (int q = 0; q < 4; ++q) {
        int node = static_cast<int>(f) - 1 + q;
        if (node < 0 || node >= a.nodes) {
          node = std::clamp(node, 0, a.nodes - 1);
          w[q] = dw[q] = 0;
        }
        a.node[i][q] = node;
        a.w[i][q] = w[q];
        a.dw[i][q] = dw[q] / lattice.spacing[d];
      }
    }
  }
  return t;
}

namespace {
inline const std::array<double, 4>& weights(const AxisTable& a, int order, int i) { return order ? a.dw[i] : a.w[i]; }
}  // namespace

namespace {
// Per-thread scratch of the separable passes, reused between calls (no page faults per evaluation).
std::vector<Eigen::Vector3d>& scratch(int which) {
  thread_local std::vector<Eigen::Vector3d> buffers[4];
  return buffers[which];
}

// The z pass of the synthesis: A(a, b, k) = Σ_c B_c(k) coeffs(a, b, c), into scratch(0).
const std::vector<Eigen::Vector3d>& synthesize_z(const LatticeTables& t, const std::vector<Eigen::Vector3d>& c,
                                                 std::array<int, 3> order) {
  const int L0 = t.lattice_size[0], L1 = t.lattice_size[1];
  const int N2 = t.image_size[2];
  std::vector<Eigen::Vector3d>& A = scratch(0);
  A.resize(static_cast<std::size_t>(L0) * L1 * N2);
#pragma omp parallel for schedule(static)
  for (int k = 0; k < N2; ++k) {
    const auto& nz = t.axis[2].node[k];
    const auto& wz = weights(t.axis[2], order[2], k);
    for (int b = 0; b < L1; ++b)
      for (int a = 0; a < L0; ++a) {
        Eigen::Vector3d s = Eigen::Vector3d::Zero();
        for (int q = 0; q < 4; ++q) s += wz[q] * c[a + static_cast<std::size_t>(L0) * (b + static_cast<std::size_t>(L1) * nz[q])];
        A[a + static_cast<std::size_t>(L0) * (b + static_cast<std::size_t>(L1) * k)] = s;
      }
  }
  return A;
}

// One row of the y pass: row(a) = Σ_b B_b(j) A(a, b, k), a = 0 … L0−1.
inline void synthesize_row(const LatticeTables& t, const std::vector<Eigen::Vector3d>& A, std::array<int, 3> order, int j,
                           int k, Eigen::Vector3d* row) {
  const int L0 = t.lattice_size[0], L1 = t.lattice_size[1];
  const auto& ny = t.axis[1].node[j];
  const auto& wy = weights(t.axis[1], order[1], j);
  for (int a = 0; a < L0; ++a) {
    Eigen::Vector3d s = Eigen::Vector3d::Zero();
    for (int q = 0; q < 4; ++q) s += wy[q] * A[a + static_cast<std::size_t>(L0) * (ny[q] + static_cast<std::size_t>(L1) * k)];
    row[a] = s;
  }
}

// The z and y passes of the synthesis: B(a, j, k) = Σ_b,c B_b(j) B_c(k) coeffs(a, b, c), rows of L0,
// into scratch(into) (1 … 3; scratch(0) holds the z pass).
const std::vector<Eigen::Vector3d>& synthesize_zy(const LatticeTables& t, const std::vector<Eigen::Vector3d>& c,
                                                  std::array<int, 3> order, int into = 1) {
  const int L0 = t.lattice_size[0];
  const int N1 = t.image_size[1], N2 = t.image_size[2];
  const std::vector<Eigen::Vector3d>& A = synthesize_z(t, c, order);
  std::vector<Eigen::Vector3d>& B = scratch(into);
  B.resize(static_cast<std::size_t>(L0) * N1 * N2);
#pragma omp parallel for schedule(static)
  for (int k = 0; k < N2; ++k)
    for (int j = 0; j < N1; ++j) synthesize_row(t, A, order, j, k, B.data() + static_cast<std::size_t>(L0) * (j + static_cast<std::size_t>(N1) * k));
  return B;
}

// The z pass of the analysis: coeffs(a, b, c) = Σ_k B_c(k) A(a, b, k), from A = scratch(0).
void analyze_z(const LatticeTables& t, std::array<int, 3> order, std::vector<Eigen::Vector3d>& c) {
  const int L0 = t.lattice_size[0], L1 = t.lattice_size[1], L2 = t.lattice_size[2];
  const int N2 = t.image_size[2];
  const std::vector<Eigen::Vector3d>& A = scratch(0);
  c.assign(static_cast<std::size_t>(L0) * L1 * L2, Eigen::Vector3d::Zero());
#pragma omp parallel for schedule(static)
  for (int b = 0; b < L1; ++b)
    for (int k = 0; k < N2; ++k) {
      const auto& nz = t.axis[2].node[k];
      const auto& wz = weights(t.axis[2], order[2], k);
      const Eigen::Vector3d* in = A.data() + static_cast<std::size_t>(L0) * (b + static_cast<std::size_t>(L1) * k);
      for (int q = 0; q < 4; ++q) {
        Eigen::Vector3d* out = c.data() + static_cast<std::size_t>(L0) * (b + static_cast<std::size_t>(L1) * nz[q]);
        for (int a = 0; a < L0; ++a) out[a] += wz[q] * in[a];
      }
    }
}

// One row of the analysis' y pass: A(a, b, k) += B_b(j) row(a) for the 4 nodes b of image row j.
inline void analyze_row(const LatticeTables& t, std::array<int, 3> order, int j, int k, const Eigen::Vector3d* row,
                        std::vector<Eigen::Vector3d>& A) {
  const int L0 = t.lattice_size[0], L1 = t.lattice_size[1];
  const auto& ny = t.axis[1].node[j];
  const auto& wy = weights(t.axis[1], order[1], j);
  for (int q = 0; q < 4; ++q) {
    Eigen::Vector3d* out = A.data() + static_cast<std::size_t>(L0) * (ny[q] + static_cast<std::size_t>(L1) * k);
    for (int a = 0; a < L0; ++a) out[a] += wy[q] * row[a];
  }
}

// The y and z passes of the analysis, from B (rows of L0 per image row (j, k)); B is scratch(1).
void analyze_yz(const LatticeTables& t, std::array<int, 3> order, std::vector<Eigen::Vector3d>& c) {
  const int L0 = t.lattice_size[0], L1 = t.lattice_size[1];
  const int N1 = t.image_size[1], N2 = t.image_size[2];
  const std::vector<Eigen::Vector3d>& B = scratch(1);
  std::vector<Eigen::Vector3d>& A = scratch(0);
  A.assign(static_cast<std::size_t>(L0) * L1 * N2, Eigen::Vector3d::Zero());
#pragma omp parallel for schedule(static)
  for (int k = 0; k < N2; ++k)
    for (int j = 0; j < N1; ++j) analyze_row(t, order, j, k, B.data() + static_cast<std::size_t>(L0) * (j + static_cast<std::size_t>(N1) * k), A);
  analyze_z(t, order, c);
}

// Calls f(j, k, first, last, row) for every image row (j, k) that holds samples: voxels[first, last)
// of the ascending `voxels`, in order. The slabs k are split over the OpenMP threads (a row's work
// stays on one thread); row is a per-thread scratch of L0 vectors.
template <class F>
void for_each_sample_row(const LatticeTables& t, const std::vector<int>& voxels, F&& f) {
  const int L0 = t.lattice_size[0];
  const int N0 = t.image_size[0], N1 = t.image_size[1], N2 = t.image_size[2];
  const std::ptrdiff_t slab = static_cast<std::ptrdiff_t>(N0) * N1;
#pragma omp parallel
  {
    std::vector<Eigen::Vector3d> row(static_cast<std::size_t>(L0));
#pragma omp for schedule(static)
    for (int k = 0; k < N2; ++k) {
      auto s = static_cast<std::size_t>(std::lower_bound(voxels.begin(), voxels.end(), k * slab) - voxels.begin());
      while (s < voxels.size() && voxels[s] < (k + 1) * slab) {
        const int jk = voxels[s] / N0;
        std::size_t e = s;
        while (e < voxels.size() && voxels[e] / N0 == jk) ++e;
        f(jk - N1 * k, k, s, e, row.data());
        s = e;
      }
    }
  }
}
}  // namespace

void synthesize(const LatticeTables& t, const std::vector<Eigen::Vector3d>& c, std::array<int, 3> order,
                std::vector<Eigen::Vector3d>& dense) {
  const int L0 = t.lattice_size[0];
  const int N0 = t.image_size[0], N1 = t.image_size[1], N2 = t.image_size[2];
  const std::vector<Eigen::Vector3d>& B = synthesize_zy(t, c, order);
  dense.resize(static_cast<std::size_t>(N0) * N1 * N2);
#pragma omp parallel for schedule(static)
  for (int k = 0; k < N2; ++k)
    for (int j = 0; j < N1; ++j) {
      const Eigen::Vector3d* row = B.data() + static_cast<std::size_t>(L0) * (j + static_cast<std::size_t>(N1) * k);
      Eigen::Vector3d* out = dense.data() + static_cast<std::size_t>(N0) * (j + static_cast<std::size_t>(N1) * k);
      for (int i = 0; i < N0; ++i) {
        const auto& nx = t.axis[0].node[i];
        const auto& wx = weights(t.axis[0], order[0], i);
        out[i] = wx[0] * row[nx[0]] + wx[1] * row[nx[1]] + wx[2] * row[nx[2]] + wx[3] * row[nx[3]];
      }
    }
}

void synthesize_at(const LatticeTables& t, const std::vector<Eigen::Vector3d>& c, std::array<int, 3> order,
                   const std::vector<int>& voxels, std::vector<Eigen::Vector3d>& out) {
  const int L0 = t.lattice_size[0];
  const int N0 = t.image_size[0];
  const std::ptrdiff_t n = static_cast<std::ptrdiff_t>(voxels.size());
  out.resize(voxels.size());
  auto x_pass = [&](const Eigen::Vector3d* row, int i) {
    const auto& nx = t.axis[0].node[i];
    const auto& wx = weights(t.axis[0], order[0], i);
    return Eigen::Vector3d(wx[0] * row[nx[0]] + wx[1] * row[nx[1]] + wx[2] * row[nx[2]] + wx[3] * row[nx[3]]);
  };
  if (!std::is_sorted(voxels.begin(), voxels.end())) {  // any order: through the dense y pass
    const std::vector<Eigen::Vector3d>& B = synthesize_zy(t, c, order);
#pragma omp parallel for schedule(static)
    for (std::ptrdiff_t s = 0; s < n; ++s) {
      const int v = voxels[s], jk = v / N0;  // jk = j + N1·k: the row's index in B
      out[s] = x_pass(B.data() + static_cast<std::size_t>(L0) * jk, v % N0);
    }
    return;
  }
  // Ascending voxels: the y pass only for the image rows that hold samples, one row at a time (the
  // dense pass's arithmetic, bit-identical; at fine levels its L0 x N1 x N2 buffer outgrew the caches).
  const std::vector<Eigen::Vector3d>& A = synthesize_z(t, c, order);
  for_each_sample_row(t, voxels, [&](int j, int k, std::size_t first, std::size_t last, Eigen::Vector3d* row) {
    synthesize_row(t, A, order, j, k, row);
    for (std::size_t s = first; s < last; ++s) out[s] = x_pass(row, voxels[s] % N0);
  });
}

void for_each_value(const LatticeTables& t, const std::vector<Eigen::Vector3d>& c,
                    const std::function<void(std::ptrdiff_t, const Eigen::Vector3d&)>& f) {
  const std::vector<Eigen::Vector3d>& B = synthesize_zy(t, c, {0, 0, 0});
  const int L0 = t.lattice_size[0];
  const int N0 = t.image_size[0], N1 = t.image_size[1], N2 = t.image_size[2];
#pragma omp parallel for schedule(static)
  for (int k = 0; k < N2; ++k)
    for (int j = 0; j < N1; ++j) {
      const Eigen::Vector3d* row = B.data() + static_cast<std::size_t>(L0) * (j + static_cast<std::size_t>(N1) * k);
      const std::ptrdiff_t v0 = static_cast<std::ptrdiff_t>(N0) * (j + static_cast<std::ptrdiff_t>(N1) * k);
      for (int i = 0; i < N0; ++i) {
        const auto& nx = t.axis[0].node[i];
        const auto& wx = t.axis[0].w[i];
        f(v0 + i, wx[0] * row[nx[0]] + wx[1] * row[nx[1]] + wx[2] * row[nx[2]] + wx[3] * row[nx[3]]);
      }
    }
}

void for_each_jacobian(const LatticeTables& t, const std::vector<Eigen::Vector3d>& c,
                       const std::function<void(std::ptrdiff_t, const Eigen::Matrix3d&)>& f) {
  const std::array<std::array<int, 3>, 3> ord = {{{1, 0, 0}, {0, 1, 0}, {0, 0, 1}}};
  const std::vector<Eigen::Vector3d>* B[3];
  for (int d = 0; d < 3; ++d) B[d] = &synthesize_zy(t, c, ord[d], 1 + d);
  const int L0 = t.lattice_size[0];
  const int N0 = t.image_size[0], N1 = t.image_size[1], N2 = t.image_size[2];
#pragma omp parallel for schedule(static)
  for (int k = 0; k < N2; ++k)
    for (int j = 0; j < N1; ++j) {
      const std::size_t r = static_cast<std::size_t>(L0) * (j + static_cast<std::size_t>(N1) * k);
      const std::ptrdiff_t v0 = static_cast<std::ptrdiff_t>(N0) * (j + static_cast<std::ptrdiff_t>(N1) * k);
      for (int i = 0; i < N0; ++i) {
        const auto& nx = t.axis[0].node[i];
        Eigen::Matrix3d G;
        for (int d = 0; d < 3; ++d) {
          const Eigen::Vector3d* row = B[d]->data() + r;
          const auto& wx = weights(t.axis[0], ord[d][0], i);
          G.col(d) = wx[0] * row[nx[0]] + wx[1] * row[nx[1]] + wx[2] * row[nx[2]] + wx[3] * row[nx[3]];
        }
        f(v0 + i, G);
      }
    }
}

void analyze(const LatticeTables& t, const std::vector<Eigen::Vector3d>& dense, std::array<int, 3> order,
             std::vector<Eigen::Vector3d>& c) {
  const int L0 = t.lattice_size[0];
  const int N0 = t.image_size[0], N1 = t.image_size[1], N2 = t.image_size[2];
  std::vector<Eigen::Vector3d>& B = scratch(1);
  B.assign(static_cast<std::size_t>(L0) * N1 * N2, Eigen::Vector3d::Zero());
#pragma omp parallel for schedule(static)
  for (int k = 0; k < N2; ++k)
    for (int j = 0; j < N1; ++j) {
      Eigen::Vector3d* row = B.data() + static_cast<std::size_t>(L0) * (j + static_cast<std::size_t>(N1) * k);
      const Eigen::Vector3d* in = dense.data() + static_cast<std::size_t>(N0) * (j + static_cast<std::size_t>(N1) * k);
      for (int i = 0; i < N0; ++i) {
        const auto& nx = t.axis[0].node[i];
        const auto& wx = weights(t.axis[0], order[0], i);
        for (int q = 0; q < 4; ++q) row[nx[q]] += wx[q] * in[i];
      }
    }
  analyze_yz(t, order, c);
}

bool analyze_at(const LatticeTables& t, const std::vector<int>& voxels, const std::vector<Eigen::Vector3d>& values,
                std::array<int, 3> order, std::vector<Eigen::Vector3d>& c) {
  if (!std::is_sorted(voxels.begin(), voxels.end()) || std::adjacent_find(voxels.begin(), voxels.end()) != voxels.end())
    return false;
  const int L0 = t.lattice_size[0], L1 = t.lattice_size[1];
  const int N0 = t.image_size[0], N2 = t.image_size[2];
  std::vector<Eigen::Vector3d>& A = scratch(0);
  A.assign(static_cast<std::size_t>(L0) * L1 * N2, Eigen::Vector3d::Zero());
  // Row by row: the x pass of one image row's samples (ascending: the dense pass's order of the
  // non-zero terms), then its y pass into A. Rows without samples add only zeros to A, which change
  // no sum (A holds no −0: it starts at +0 and a sum that cancels rounds to +0): skipped.
  // Bit-identical to analyze() of the dense image, without its L0 x N1 x N2 buffer.
  for_each_sample_row(t, voxels, [&](int j, int k, std::size_t first, std::size_t last, Eigen::Vector3d* row) {
    std::fill(row, row + L0, Eigen::Vector3d::Zero());
    for (std::size_t s = first; s < last; ++s) {
      const int i = voxels[s] % N0;
      const auto& nx = t.axis[0].node[i];
      const auto& wx = weights(t.axis[0], order[0], i);
      for (int q = 0; q < 4; ++q) row[nx[q]] += wx[q] * values[s];
    }
    analyze_row(t, order, j, k, row, A);
  });
  analyze_z(t, order, c);
  return true;
}

// ---- metric -------------------------------------------------------------------------------

namespace {

// Trilinear value and index-space gradient. The image extends half a voxel past its border
// voxel centres (constant there, zero gradient across the border) so that samples sitting
// exactly on the border centres — every border sample of an aligned pair at identity — do
// not drop out under a tiny motion; false beyond that, and where a non-finite voxel takes part.
inline bool trilinear(const ImageF& img, const Eigen::Vector3f& p_in, float& value, Eigen::Vector3f* grad) {
  const auto& s = img.geometry.size;
  int i0[3];
  float f[3];
  bool clamped[3];
  Eigen::Vector3f p = p_in;
  for (int d = 0; d < 3; ++d) {
    const float hi = static_cast<float>(s[d] - 1);
    if (!(p[d] >= -0.5f && p[d] <= hi + 0.5f)) return false;
    clamped[d] = p[d] < 0.0f || p[d] > hi;
    p[d] = std::clamp(p[d], 0.0f, hi);
    i0[d] = std::min(static_cast<int>(p[d]), std::max(s[d] - 2, 0));
    f[d] = p[d] - static_cast<float>(i0[d]);
  }
  const int dx = s[0] > 1 ? 1 : 0;
  const std::ptrdiff_t dy = s[1] > 1 ? s[0] : 0, dz = s[2] > 1 ? static_cast<std::ptrdiff_t>(s[0]) * s[1] : 0;
  const float* v = img.voxels.data() + img.geometry.linear_index(i0[0], i0[1], i0[2]);
  const float v000 = v[0], v100 = v[dx], v010 = v[dy], v110 = v[dx + dy];
  const float v001 = v[dz], v101 = v[dx + dz], v011 = v[dy + dz], v111 = v[dx + dy + dz];
  const float gx = 1 - f[0], gy = 1 - f[1], gz = 1 - f[2];
  const float c00 = v000 * gx + v100 * f[0], c10 = v010 * gx + v110 * f[0];
  const float c01 = v001 * gx + v101 * f[0], c11 = v011 * gx + v111 * f[0];
  const float c0 = c00 * gy + c10 * f[1], c1 = c01 * gy + c11 * f[1];
  value = c0 * gz + c1 * f[2];
  if (!std::isfinite(value)) return false;  // NaN/Inf voxels of the moving image: sample excluded
  if (grad) {
    const float d00 = v100 - v000, d10 = v110 - v010, d01 = v101 - v001, d11 = v111 - v011;
    (*grad)[0] = (d00 * gy + d10 * f[1]) * gz + (d01 * gy + d11 * f[1]) * f[2];
    (*grad)[1] = (c10 - c00) * gz + (c11 - c01) * f[2];
    (*grad)[2] = c1 - c0;
    for (int d = 0; d < 3; ++d)
      if (clamped[d]) (*grad)[d] = 0;
  }
  return true;
}

inline int mirror_index(int i, int n) {
  if (i >= -n + 1 && i < 2 * n - 1) return i < 0 ? -i : i < n ? i : 2 * n - 2 - i;  // within one reflection
  if (n == 1) return 0;
  const int period = 2 * n - 2;
  i = ((i % period) + period) % period;
  return i < n ? i : period - i;
}

// Cubic B-spline value and index-space gradient from the coefficient image `c` (mirror
// boundary, as CubicBSplineInterpolator). Like trilinear(): defined up to half a voxel past the
// border centres (constant there: clamped, zero gradient across the border), false beyond, where
// a non-finite voxel takes part (bad) or the value is not finite.
// Forced inline: the metric's sample loops call it once per sample (measured 11 % faster value passes).
template <bool Gradient>
__attribute__((always_inline)) inline bool cubic(const ImageF& c, const std::vector<unsigned char>& bad, const Eigen::Vector3f& p_in, float& value,
                  Eigen::Vector3f* grad) {
  const auto& s = c.geometry.size;
  int f0[3];
  float w[3][4], dw[3][4];
  bool clamped[3];
  for (int d = 0; d < 3; ++d) {
    const float hi = static_cast<float>(s[d] - 1);
    float p = p_in[d];
    if (!(p >= -0.5f && p <= hi + 0.5f)) return false;
    clamped[d] = p < 0.0f || p > hi;
    p = std::clamp(p, 0.0f, hi);
    f0[d] = static_cast<int>(p);  // p >= 0: truncation is floor
    const float t = p - static_cast<float>(f0[d]), t2 = t * t, t3 = t2 * t, mt = 1 - t;
    w[d][0] = mt * mt * mt * (1.0f / 6);
    w[d][1] = (3 * t3 - 6 * t2 + 4) * (1.0f / 6);
    w[d][2] = (-3 * t3 + 3 * t2 + 3 * t + 1) * (1.0f / 6);
    w[d][3] = t3 * (1.0f / 6);
    dw[d][0] = -0.5f * mt * mt;
    dw[d][1] = 0.5f * (3 * t2 - 4 * t);
    dw[d][2] = 0.5f * (-3 * t2 + 2 * t + 1);
    dw[d][3] = 0.5f * t2;
  }
  const std::ptrdiff_t sy = s[0], sz = static_cast<std::ptrdiff_t>(s[0]) * s[1];
  if (!bad.empty() && bad[static_cast<std::size_t>(f0[0] + f0[1] * sy + f0[2] * sz)]) return false;
  std::ptrdiff_t ix[4], iy[4], iz[4];
  if (f0[0] >= 1 && f0[0] + 2 < s[0] && f0[1] >= 1 && f0[1] + 2 < s[1] && f0[2] >= 1 && f0[2] + 2 < s[2]) {
    for (int a = 0; a < 4; ++a) {  // interior: no mirroring
      ix[a] = f0[0] - 1 + a;
      iy[a] = (f0[1] - 1 + a) * sy;
      iz[a] = (f0[2] - 1 + a) * sz;
    }
  } else {
    for (int a = 0; a < 4; ++a) {
      ix[a] = mirror_index(f0[0] - 1 + a, s[0]);
      iy[a] = mirror_index(f0[1] - 1 + a, s[1]) * sy;
      iz[a] = mirror_index(f0[2] - 1 + a, s[2]) * sz;
    }
  }
  // Accumulate the 16 x-rows weighted by their y·z weights (4-wide), then one dot product with
  // the x weights: 16 multiply-adds of 4 floats for the value, 48 with the gradient. With SSE the
  // 4 lanes are one register and an interior row is one unaligned load; every lane does the
  // scalar code's multiply and add in the same order (no FMA): bit-identical results.
  const float* v = c.voxels.data();
  float acc[4], accy[4], accz[4];
#ifdef __SSE2__
  const bool contiguous = ix[3] - ix[0] == 3;
  __m128 vacc = _mm_setzero_ps(), vaccy = _mm_setzero_ps(), vaccz = _mm_setzero_ps();
  for (int k = 0; k < 4; ++k)
    for (int j = 0; j < 4; ++j) {
      const float* row = v + iz[k] + iy[j];
      const __m128 r = contiguous ? _mm_loadu_ps(row + ix[0]) : _mm_setr_ps(row[ix[0]], row[ix[1]], row[ix[2]], row[ix[3]]);
      vacc = _mm_add_ps(vacc, _mm_mul_ps(_mm_set1_ps(w[1][j] * w[2][k]), r));
      if (Gradient) {
        vaccy = _mm_add_ps(vaccy, _mm_mul_ps(_mm_set1_ps(dw[1][j] * w[2][k]), r));
        vaccz = _mm_add_ps(vaccz, _mm_mul_ps(_mm_set1_ps(w[1][j] * dw[2][k]), r));
      }
    }
  _mm_storeu_ps(acc, vacc);
  if (Gradient) {
    _mm_storeu_ps(accy, vaccy);
    _mm_storeu_ps(accz, vaccz);
  }
#else
  for (int a = 0; a < 4; ++a) acc[a] = accy[a] = accz[a] = 0;
  for (int k = 0; k < 4; ++k)
    for (int j = 0; j < 4; ++j) {
      const float* row = v + iz[k] + iy[j];
      float r[4];
      if (ix[3] - ix[0] == 3) {
        for (int a = 0; a < 4; ++a) r[a] = row[ix[0] + a];
      } else {
        for (int a = 0; a < 4; ++a) r[a] = row[ix[a]];
      }
      const float wyz = w[1][j] * w[2][k];
      for (int a = 0; a < 4; ++a) acc[a] += wyz * r[a];
      if (Gradient) {
        const float dy = dw[1][j] * w[2][k], dz = w[1][j] * dw[2][k];
        for (int a = 0; a < 4; ++a) {
          accy[a] += dy * r[a];
          accz[a] += dz * r[a];
        }
      }
    }
#endif
  float val = 0, gx = 0, gy = 0, gz = 0;
  for (int a = 0; a < 4; ++a) {
    val += w[0][a] * acc[a];
    if (Gradient) {
      gx += dw[0][a] * acc[a];
      gy += w[0][a] * accy[a];
      gz += w[0][a] * accz[a];
    }
  }
  value = val;
  if (!std::isfinite(value)) return false;
  if (Gradient) *grad = Eigen::Vector3f(clamped[0] ? 0.0f : gx, clamped[1] ? 0.0f : gy, clamped[2] ? 0.0f : gz);
  return true;
}

__attribute__((always_inline)) inline bool sample_moving(const SampleSet& s, const Eigen::Vector3f& p_in, float& value, Eigen::Vector3f* grad) {
  Eigen::Vector3f p = p_in;
  if (s.extend_border)  // border extension: clamped into the half-voxel rim, which is flat (NaN stays NaN)
    for (int d = 0; d < 3; ++d)
      p[d] = std::clamp(p[d], -0.5f, static_cast<float>(s.moving.geometry.size[d]) - 0.5f);
  if (s.interpolation == MovingInterpolation::Linear) return trilinear(s.moving, p, value, grad);
  return grad ? cubic<true>(s.moving, s.moving_bad, p, value, grad) : cubic<false>(s.moving, s.moving_bad, p, value, nullptr);
}

// std::floor for the finite bin-unit values of the Parzen window (|v| < 2^31): truncation and a
// correction, bit-identical to std::floor (−0 included), without the libm call that x86-64's baseline
// instruction set (no SSE4.1 round) makes of std::floor.
inline double floor_bin(double v) {
  const double t = static_cast<double>(static_cast<int>(v));
  return t > v ? t - 1 : (v == 0 ? v : t);
}

// Cubic B-spline Parzen weights of the 4 bins floor(v)−1 … floor(v)+2 (inlined: hot path).
inline void parzen_w(double v, int& first, double w[4]) {
  const double f = floor_bin(v), t = v - f, t2 = t * t, t3 = t2 * t, mt = 1 - t;
  first = static_cast<int>(f) + 1;  // padded index of bin floor(v) − 1 (padding offset 2)
  w[0] = mt * mt * mt * (1.0 / 6);
  w[1] = (3 * t3 - 6 * t2 + 4) * (1.0 / 6);
  w[2] = (-3 * t3 + 3 * t2 + 3 * t + 1) * (1.0 / 6);
  w[3] = t3 * (1.0 / 6);
}
inline void parzen(double v, int& first, double w[4], double dw[4]) {
  parzen_w(v, first, w);
  const double t = v - floor_bin(v), t2 = t * t, mt = 1 - t;
  dw[0] = -mt * mt / 2;
  dw[1] = (3 * t2 - 4 * t) / 2;
  dw[2] = (-3 * t2 + 2 * t + 1) / 2;
  dw[3] = t2 / 2;
}

}  // namespace

MetricResult Metric::evaluate(const SampleSet& s, const std::vector<Eigen::Vector3f>& pos,
                              std::vector<Eigen::Vector3f>* gradient, const std::vector<std::int64_t>* reuse) const {
  const std::ptrdiff_t n = static_cast<std::ptrdiff_t>(s.voxel.size());
  const std::ptrdiff_t chunk = (n + kChunks - 1) / kChunks;
  // Scratch kept between calls (no reallocation and page faults per evaluation).
  std::vector<float>& mval = mval_;
  std::vector<Eigen::Vector3f>& mgrad = mgrad_;
  std::vector<unsigned char>& ok = ok_;
  mval.resize(static_cast<std::size_t>(n));
  ok.resize(static_cast<std::size_t>(n));
  if (gradient) {
    mgrad.resize(static_cast<std::size_t>(n));
    gradient->resize(static_cast<std::size_t>(n));
  }
  // Every entry of *gradient is written below (zero for excluded samples), except on the early
  // returns, which zero it.
  auto zero_gradient = [&] {
    if (gradient) std::fill(gradient->begin(), gradient->end(), Eigen::Vector3f::Zero());
  };
  MetricResult r;
  const double inf = std::numeric_limits<double>::infinity();

  if (kind_ == MetricKind::NMI) {
    // Intensities are in bin units [0, bins−1]; 2 padding bins below and 3 above take the Parzen
    // window of any value in [−1, bins] (cubic sampling overshoots near edges).
    const int H = bins_ + 5;
    const float lo = -1.0f, hi = static_cast<float>(bins_);
    // Joint histogram in integers: each Parzen weight is quantised to S bits and the products
    // are summed exactly in int64, so per-thread histograms merge to the same counts for any
    // thread count (integer addition is associative) without a per-chunk histogram to merge.
    const int S = std::clamp(static_cast<int>(std::floor((61.0 - std::log2(std::max<double>(1.0, static_cast<double>(n)))) / 2)), 8, 20);
    const double qscale = std::ldexp(1.0, S);
#ifdef _OPENMP
    const int threads = omp_get_max_threads();
#else
    const int threads = 1;
#endif
    std::vector<std::int64_t>& hist = hist_;
    const bool accumulate = !(reuse && gradient && reuse->size() == static_cast<std::size_t>(H) * H);
    hist.assign(accumulate ? static_cast<std::size_t>(threads) * H * H : 0, 0);
#pragma omp parallel num_threads(threads)
    {
#ifdef _OPENMP
      const int tid = omp_get_thread_num();
#else
      const int tid = 0;
#endif
      std::int64_t* h = accumulate ? hist.data() + static_cast<std::size_t>(tid) * H * H : nullptr;
#pragma omp for schedule(static)
      for (std::ptrdiff_t q = 0; q < n; ++q) {
        float m;
        if (!sample_moving(s, pos[q], m, gradient ? &mgrad[q] : nullptr)) {
          ok[q] = 0;
          continue;
        }
        ok[q] = 1;
        if (!(m >= lo && m <= hi)) {  // overshoot by more than a bin: clamped, flat there
          m = std::clamp(m, lo, hi);
          if (gradient) mgrad[q].setZero();
        }
        mval[q] = m;
        if (!accumulate) continue;
        int fa, mb;
        double wf[4], wm[4];
        parzen_w(s.fixed[q], fa, wf);
        parzen_w(m, mb, wm);
        // Quantised weights are < 2^21 (weights <= 2/3, S <= 20): 32-bit conversions and 32 x 32 ->
        // 64-bit products, exact.
        std::uint32_t qf[4], qm[4];
        for (int a = 0; a < 4; ++a) {
          qf[a] = static_cast<std::uint32_t>(static_cast<std::int32_t>(wf[a] * qscale + 0.5));  // weights >= 0
          qm[a] = static_cast<std::uint32_t>(static_cast<std::int32_t>(wm[a] * qscale + 0.5));
        }
        for (int a = 0; a < 4; ++a) {
          std::int64_t* row = h + static_cast<std::size_t>(fa + a) * H + mb;
          for (int bb = 0; bb < 4; ++bb)
            row[bb] += static_cast<std::int64_t>(static_cast<std::uint64_t>(qf[a]) * qm[bb]);
        }
      }
    }
    std::vector<std::int64_t>& joint_i = joint_;
    if (accumulate) {
      joint_i.assign(hist.begin(), hist.begin() + static_cast<std::ptrdiff_t>(H) * H);
      for (int t = 1; t < threads; ++t) {
        const std::int64_t* h = hist.data() + static_cast<std::size_t>(t) * H * H;
        for (int q = 0; q < H * H; ++q) joint_i[q] += h[q];
      }
    } else {
      joint_i = *reuse;
    }
    std::int64_t total = 0;
    for (std::int64_t v : joint_i) total += v;
    std::size_t valid = 0;
    for (unsigned char o : ok) valid += o;
    r.valid = valid;
    const double N = static_cast<double>(total) / (qscale * qscale);  // ≈ valid samples
    if (valid < 16 || total <= 0) {
      zero_gradient();
      r.value = inf;
      return r;
    }
    std::vector<double> joint(static_cast<std::size_t>(H) * H, 0.0);
    const double inv_total = 1.0 / static_cast<double>(total);
    for (int q = 0; q < H * H; ++q) joint[q] = static_cast<double>(joint_i[q]) * inv_total;
    std::vector<double> pf(H, 0.0), pm(H, 0.0);
    for (int a = 0; a < H; ++a)
      for (int b = 0; b < H; ++b) {
        const double p = joint[static_cast<std::size_t>(a) * H + b];
        pf[a] += p;
        pm[b] += p;
      }
    auto ent = [](double p) { return p > 0 ? -p * std::log(p) : 0.0; };
    double hf = 0, hm = 0, hfm = 0;
    for (int a = 0; a < H; ++a) {
      hf += ent(pf[a]);
      hm += ent(pm[a]);
    }
    for (double p : joint) hfm += ent(p);
    const double nmi = hfm > 0 ? (hf + hm) / hfm : 2.0;
    r.similarity = nmi;
    r.value = -nmi;
    if (gradient && !(hfm > 0)) zero_gradient();
    if (gradient && hfm > 0) {
      std::vector<double> Q(static_cast<std::size_t>(H) * H, 0.0);
      for (int a = 0; a < H; ++a)
        for (int b = 0; b < H; ++b) {
          const double p = joint[static_cast<std::size_t>(a) * H + b];
          if (p > 0 && pm[b] > 0) Q[static_cast<std::size_t>(a) * H + b] = nmi * std::log(p) - std::log(pm[b]);
        }
      const double scale = -1.0 / (N * hfm);  // dE/dm = −dNMI/dm
#pragma omp parallel for schedule(static)
      for (std::ptrdiff_t q = 0; q < n; ++q) {
        if (!ok[q]) {
          (*gradient)[q].setZero();
          continue;
        }
        int fa, mb;
        double wf[4], wm[4], dwm[4];
        parzen_w(s.fixed[q], fa, wf);
        parzen(mval[q], mb, wm, dwm);
        double d = 0;
        for (int a = 0; a < 4; ++a) {
          const double* row = Q.data() + static_cast<std::size_t>(fa + a) * H + mb;
          double t = 0;
          for (int bb = 0; bb < 4; ++bb) t += dwm[bb] * row[bb];
          d += wf[a] * t;
        }
        (*gradient)[q] = static_cast<float>(scale * d) * mgrad[q];
      }
    }
    return r;
  }

  // SSD and NCC: chunked moment sums.
  struct Sums {
    double n = 0, f = 0, m = 0, ff = 0, mm = 0, fm = 0, sq = 0;
  };
  std::vector<Sums> sums(kChunks);
#pragma omp parallel for schedule(static)
  for (int c = 0; c < kChunks; ++c) {
    Sums z;
    const std::ptrdiff_t b = c * chunk, e = std::min(n, b + chunk);
    for (std::ptrdiff_t q = b; q < e; ++q) {
      float m;
      if (!sample_moving(s, pos[q], m, gradient ? &mgrad[q] : nullptr)) {
        ok[q] = 0;
        continue;
      }
      ok[q] = 1;
      mval[q] = m;
      const double f = s.fixed[q];
      z.n += 1;
      z.f += f;
      z.m += m;
      z.ff += f * f;
      z.mm += static_cast<double>(m) * m;
      z.fm += f * m;
      z.sq += (m - f) * (m - f);
    }
    sums[c] = z;
  }
  Sums t;
  for (const Sums& z : sums) {
    t.n += z.n;
    t.f += z.f;
    t.m += z.m;
    t.ff += z.ff;
    t.mm += z.mm;
    t.fm += z.fm;
    t.sq += z.sq;
  }
  r.valid = static_cast<std::size_t>(t.n);
  if (t.n < 16) {
    zero_gradient();
    r.value = inf;
    return r;
  }
  if (kind_ == MetricKind::SSD) {
    r.similarity = t.sq / t.n;
    r.value = r.similarity;
    if (gradient) {
#pragma omp parallel for schedule(static)
      for (std::ptrdiff_t q = 0; q < n; ++q)
        (*gradient)[q] = ok[q] ? Eigen::Vector3f(static_cast<float>(2.0 * (mval[q] - s.fixed[q]) / t.n) * mgrad[q])
                               : Eigen::Vector3f::Zero();
    }
    return r;
  }
  const double fbar = t.f / t.n, mbar = t.m / t.n;
  const double vf = std::max(t.ff / t.n - fbar * fbar, 0.0), vm = std::max(t.mm / t.n - mbar * mbar, 0.0);
  const double cov = t.fm / t.n - fbar * mbar;
  if (vf <= 1e-20 || vm <= 1e-20) {
    zero_gradient();
    r.similarity = 0;
    r.value = 0;
    return r;
  }
  const double sf = std::sqrt(vf), sm = std::sqrt(vm), rho = cov / (sf * sm);
  r.similarity = rho;
  r.value = -rho;
  if (gradient) {
#pragma omp parallel for schedule(static)
    for (std::ptrdiff_t q = 0; q < n; ++q)
      if (ok[q]) {
        const double d = (s.fixed[q] - fbar) / (t.n * sf * sm) - rho * (mval[q] - mbar) / (t.n * vm);
        (*gradient)[q] = static_cast<float>(-d) * mgrad[q];
      } else {
        (*gradient)[q].setZero();
      }
  }
  return r;
}

// ---- shared set-up ------------------------------------------------------------------------

double voxel_hash(std::uint64_t i) { return unit_interval(splitmix64(i)); }

PreparedPair prepare_pair(const ImageF& fixed_in, const ImageF& moving_in, const Mask* mask, const PairSetup& s,
                          const std::string& who) {
  require(s.levels >= 1 && s.levels <= 8, who + ": levels must be in 1..8");
  require(s.bins >= 8 && s.bins <= 1024, who + ": bins must be in 8..1024");
  require(s.sampling > 0 && s.sampling <= 1, who + ": sampling must be in (0,1]");
  require(s.clip_low_percentile >= 0 && s.clip_high_percentile <= 100 && s.clip_low_percentile < s.clip_high_percentile,
          who + ": clip percentiles must satisfy 0 <= low < high <= 100");
  require(s.min_level_size >= 2, who + ": min_level_size must be >= 2");
  fixed_in.geometry.validate("fixed image");
  moving_in.geometry.validate("moving image");
  PreparedPair out;
  if (mask) {
    out.mask = mask_on(mask, fixed_in.geometry);
    if (count_nonzero(*out.mask) == 0) fail("fixed mask: the mask is empty on the fixed image grid (no voxel to register)");
  }
  const Mask* mp = out.mask_ptr();
  const auto rf = percentile_range(fixed_in, mp, s.clip_low_percentile, s.clip_high_percentile, "fixed image");
  const auto rm = percentile_range(moving_in, nullptr, s.clip_low_percentile, s.clip_high_percentile, "moving image");
  ImageF fixed, moving;
  if (s.metric == SimilarityMetric::NMI) {
    fixed = rescale(fixed_in, rf, s.bins - 1, 0);
    moving = rescale(moving_in, rm, s.bins - 1, 0);
  } else {
    fixed = rescale(fixed_in, rf, 1, 0);
    // Clip at the moving image's own percentiles, then express in the fixed image's units.
    moving = ImageF(moving_in.geometry);
    const double k = 1.0 / (rf.hi - rf.lo);
    for (std::size_t i = 0; i < moving.voxels.size(); ++i) {
      const double v = moving_in.voxels[i];
      moving.voxels[i] = std::isfinite(v) ? static_cast<float>((std::clamp(v, rm.lo, rm.hi) - rf.lo) * k)
                                          : std::numeric_limits<float>::quiet_NaN();
    }
  }
  // Both images alike (their difference keeps no blur mismatch); an axis with σ 0 is not touched.
  if (s.smoothing_fixed_mm.maxCoeff() > 0) fixed = gaussian_smooth(fixed, s.smoothing_fixed_mm);
  if (s.smoothing_moving_mm.maxCoeff() > 0) moving = gaussian_smooth(moving, s.smoothing_moving_mm);
  out.fixed = pyramid(fixed, s.levels, s.min_level_size);
  out.moving = pyramid(moving, s.levels, s.min_level_size);
  out.levels = static_cast<int>(out.fixed.size());
  out.metric = Metric(s.metric, s.bins);
  out.interpolation = s.interpolation;
  return out;
}

void cubic_moving(const ImageF& moving, ImageF& coefficients, std::vector<unsigned char>& bad) {
  const auto& s = moving.geometry.size;
  const std::size_t nv = moving.voxels.size();
  std::vector<unsigned char> nonfinite(nv, 0);
  bool any = false;
  ImageF finite = moving;
  for (std::size_t i = 0; i < nv; ++i)
    if (!std::isfinite(finite.voxels[i])) {
      finite.voxels[i] = 0;  // keeps the recursive prefilter finite; such samples are excluded
      nonfinite[i] = 1;
      any = true;
    }
  const CubicBSplineInterpolator spline(finite);
  coefficients = ImageF(moving.geometry);
  const auto& c = spline.coefficients().voxels;
  for (std::size_t i = 0; i < nv; ++i) coefficients.voxels[i] = static_cast<float>(c[i]);
  bad.clear();
  if (!any) return;
  // Dilate by −2 … +2 along each axis (separable): covers the mirrored support at the borders.
  const std::ptrdiff_t stride[3] = {1, s[0], static_cast<std::ptrdiff_t>(s[0]) * s[1]};
  std::vector<unsigned char> cur = nonfinite, next(nv);
  for (int d = 0; d < 3; ++d) {
    for (std::size_t i = 0; i < nv; ++i) {
      const int pos = static_cast<int>((static_cast<std::ptrdiff_t>(i) / stride[d]) % s[d]);
      unsigned char b = 0;
      for (int o = std::max(0, pos - 2); o <= std::min(s[d] - 1, pos + 2) && !b; ++o)
        b = cur[static_cast<std::size_t>(static_cast<std::ptrdiff_t>(i) + (o - pos) * stride[d])];
      next[i] = b;
    }
    cur.swap(next);
  }
  bad = std::move(cur);
}

std::vector<float> gradient_sampling_density(const ImageF& F, const Mask& level_mask, double fraction,
                                             double gradient_weight) {
  std::vector<float> density;
  if (!(gradient_weight > 0) || !(fraction < 1)) return density;
  const int nx = F.nx(), ny = F.ny(), nz = F.nz();
  const auto& h = F.geometry.spacing;
  // |∇F| per mm by central differences (one-sided at the border and next to non-finite voxels).
  auto value = [&](int i, int j, int k) { return F.voxels[F.geometry.linear_index(i, j, k)]; };
  auto derivative = [&](int i, int j, int k, int axis) {
    float lo = value(i, j, k), hi = lo;
    int span = 0;
    for (int side : {-1, 1}) {
      int q[3] = {i, j, k};
      q[axis] += side;
      if (q[axis] < 0 || q[axis] >= F.geometry.size[axis]) continue;
      const float x = value(q[0], q[1], q[2]);
      if (!std::isfinite(x)) continue;
      (side < 0 ? lo : hi) = x;
      ++span;
    }
    return span > 0 ? (static_cast<double>(hi) - lo) / (span * h[axis]) : 0.0;
  };
  density.assign(F.voxels.size(), 0.0f);
  double sum = 0;
  std::size_t candidates = 0;
  for (int k = 0; k < nz; ++k)
    for (int j = 0; j < ny; ++j)
      for (int i = 0; i < nx; ++i) {
        const std::size_t v = F.geometry.linear_index(i, j, k);
        if (!level_mask.voxels[v] || !std::isfinite(F.voxels[v])) continue;
        const double gx = derivative(i, j, k, 0), gy = derivative(i, j, k, 1), gz = derivative(i, j, k, 2);
        const double g = std::sqrt(gx * gx + gy * gy + gz * gz);
        density[v] = static_cast<float>(g);
        sum += g;
        ++candidates;
      }
  if (!(sum > 0)) return {};  // no gradient in the mask: the uniform draw
  // Mixture weights with mean 1 over the candidates; the edge voxels that reach probability 1 take
  // their excess out of the count (rescaling it back in, measured on seeds 1–5 in session 10, was
  // no better and costs the samples' CPU).
  const double mean = sum / static_cast<double>(candidates), W = gradient_weight;
  for (float& d : density) d = static_cast<float>(std::min(1.0, fraction * (1 + W * d / mean) / (1 + W)));
  return density;
}

SampleSet make_samples(const ImageF& F, const ImageF& M, const Mask& level_mask, double fraction,
                       MovingInterpolation interpolation, std::vector<Eigen::Vector3d>* world, double gradient_weight) {
  SampleSet S;
  S.fixed_geometry = F.geometry;
  S.interpolation = interpolation;
  if (interpolation == MovingInterpolation::Cubic)
    cubic_moving(M, S.moving, S.moving_bad);
  else
    S.moving = M;
  S.moving_origin = M.geometry.origin;
  S.world_to_index = M.geometry.spacing.cwiseInverse().asDiagonal() * M.geometry.direction.transpose();
  if (world) world->clear();
  const int nx = F.nx(), ny = F.ny();
  const std::vector<float> density = gradient_sampling_density(F, level_mask, fraction, gradient_weight);
  for (std::size_t v = 0; v < F.voxels.size(); ++v) {
    if (!level_mask.voxels[v] || !std::isfinite(F.voxels[v])) continue;
    if (!density.empty() ? voxel_hash(v) >= density[v] : fraction < 1 && voxel_hash(v) >= fraction) continue;
    S.voxel.push_back(static_cast<int>(v));
    S.fixed.push_back(F.voxels[v]);
    if (world) {
      const int i = static_cast<int>(v % nx), j = static_cast<int>((v / nx) % ny),
                k = static_cast<int>(v / (static_cast<std::size_t>(nx) * ny));
      world->push_back(F.geometry.voxel_world(i, j, k));
    }
  }
  return S;
}

// ---- per-level steps ------------------------------------------------------------------------

SampleSet level_samples(const PreparedPair& pair, int l, double sampling, std::size_t max_samples,
                        const std::string& who, std::vector<Eigen::Vector3d>* world, double gradient_weight) {
  const ImageF& F = pair.fixed[static_cast<std::size_t>(l)];
  const Mask lmask = mask_on(pair.mask_ptr(), F.geometry);
  double fraction = sampling;
  if (max_samples > 0) {
    std::size_t candidates = 0;
    for (std::size_t v = 0; v < F.voxels.size(); ++v) candidates += lmask.voxels[v] && std::isfinite(F.voxels[v]);
    if (candidates > 0) fraction = std::min(fraction, static_cast<double>(max_samples) / static_cast<double>(candidates));
  }
  SampleSet S = make_samples(F, pair.moving[static_cast<std::size_t>(l)], lmask, fraction, pair.interpolation, world,
                             gradient_weight);
  if (S.voxel.size() < 16)
    fail(who + ": fewer than 16 fixed samples at pyramid level " + std::to_string(l + 1) +
         " (mask too small or sampling too low)");
  return S;
}

std::vector<Eigen::Vector3d> jitter_samples(SampleSet& S, const ImageF& fixed_level, double amplitude, std::uint64_t salt) {
  const std::size_t n = S.voxel.size();
  std::vector<Eigen::Vector3d> offset(n, Eigen::Vector3d::Zero());
  if (!(amplitude > 0)) return offset;
  ImageF coefficients;
  std::vector<unsigned char> bad;
  cubic_moving(fixed_level, coefficients, bad);  // the same prefilter and non-finite handling
  const auto& g = fixed_level.geometry;
  const int nx = g.size[0], ny = g.size[1];
  // The spline overshoots near edges: clamp to the image's own range (e.g. the histogram's bins).
  float lo = std::numeric_limits<float>::infinity(), hi = -lo;
  for (float x : fixed_level.voxels)
    if (std::isfinite(x)) {
      lo = std::min(lo, x);
      hi = std::max(hi, x);
    }
#pragma omp parallel for schedule(static)
  for (std::ptrdiff_t q = 0; q < static_cast<std::ptrdiff_t>(n); ++q) {
    const int v = S.voxel[q];
    const std::uint64_t h = splitmix64(static_cast<std::uint64_t>(v) ^ splitmix64(salt + 0x6A09E667F3BCC909ull));
    Eigen::Vector3d d;
    for (int a = 0; a < 3; ++a) d[a] = amplitude * (2 * unit_interval(splitmix64(h + static_cast<std::uint64_t>(a))) - 1);
    const Eigen::Vector3f p(static_cast<float>(v % nx + d[0]), static_cast<float>((v / nx) % ny + d[1]),
                            static_cast<float>(v / (static_cast<std::ptrdiff_t>(nx) * ny) + d[2]));
    float value;
    if (!cubic<false>(coefficients, bad, p, value, nullptr)) continue;  // keeps offset 0
    S.fixed[q] = std::clamp(value, lo, hi);
    offset[q] = d;
  }
  return offset;
}

void require_overlap(const MetricResult& start, std::size_t samples, const std::string& who) {
  if (!std::isfinite(start.value) || start.valid == 0)
    fail(who + ": fixed and moving images do not overlap under the initial transform (" + std::to_string(start.valid) +
         " of " + std::to_string(samples) + " fixed samples map inside the moving image)");
}

CgParams level_cg(const ImageF& level, int max_iterations, double max_step_voxels, double min_step_fraction,
                  double tolerance, int block) {
  CgParams cg;
  cg.max_iterations = max_iterations;
  cg.max_step = max_step_voxels * level.geometry.spacing.maxCoeff();
  cg.min_step = cg.max_step * min_step_fraction;
  cg.tolerance = tolerance;
  cg.block = block;
  return cg;
}

nlohmann::json level_report(int l, const ImageF& level, std::size_t samples, const CgResult& cr,
                            const std::string& similarity, double s0, double s1, double e0, double e1, double seconds) {
  return {{"level", l + 1},
          {"grid", {level.nx(), level.ny(), level.nz()}},
          {"samples", samples},
          {"iterations", cr.iterations},
          {"evaluations", cr.evaluations},
          {"converged", cr.converged},
          {"stop_reason", cr.stop_reason},
          {"gradient_norm", cr.gradient_norm},
          {similarity + "_before", s0},
          {similarity + "_after", s1},
          {"energy_before", e0},
          {"energy_after", e1},
          {"seconds", seconds}};
}

// ---- optimiser ----------------------------------------------------------------------------

namespace {
// The largest Euclidean length over consecutive blocks of `block` entries (one control point's
// displacement): the optimisers' gradient norm and direction scale, in the units of v.
double largest_block_length(const std::vector<double>& v, int block) {
  const std::size_t n = v.size(), b = static_cast<std::size_t>(std::max(1, block));
  double largest = 0;
  for (std::size_t i = 0; i < n; i += b) {
    double l2 = 0;
    for (std::size_t k = 0; k < b && i + k < n; ++k) l2 += v[i + k] * v[i + k];
    largest = std::max(largest, l2);
  }
  return std::sqrt(largest);
}

// Both optimisers' stopping rule: the relative energy decrease stayed below `tolerance` for three
// iterations in a row (one small step alone is often a line-search artefact).
class RelativeDecreaseStop {
 public:
  explicit RelativeDecreaseStop(double tolerance) : tolerance_(tolerance) {}
  bool converged(double f_old, double f) {
    if (f_old - f < tolerance_ * std::max(std::abs(f), 1e-12)) return ++small_ >= 3;
    small_ = 0;
    return false;
  }

 private:
  double tolerance_;
  int small_ = 0;
};
}  // namespace

CgResult minimise_cg(std::vector<double>& x, const std::function<double(const std::vector<double>&)>& value,
                     const std::function<double(const std::vector<double>&, std::vector<double>&)>& value_grad,
                     const CgParams& p, const std::function<void(int, double)>& after_step, const LineFunction& line) {
  CgResult res;
  const std::size_t n = x.size();
  std::vector<double> g(n), g_prev, d(n), d_prev, trial(n);
  double f = value_grad(x, g);
  ++res.evaluations;
  double step = p.max_step;
  bool steepest = true;
  RelativeDecreaseStop stop(p.tolerance);
  for (int it = 0; it < p.max_iterations; ++it) {
    if (!std::isfinite(f)) {
      res.stop_reason = "non-finite energy";
      break;
    }
    // Polak–Ribière direction (β clipped at 0 = automatic restart).
    double beta = 0;
    if (!steepest && !g_prev.empty()) {
      double num = 0, den = 0;
      for (std::size_t i = 0; i < n; ++i) {
        num += g[i] * (g[i] - g_prev[i]);
        den += g_prev[i] * g_prev[i];
      }
      beta = den > 0 ? std::max(0.0, num / den) : 0.0;
    }
    double slope = 0;
    for (std::size_t i = 0; i < n; ++i) {
      d[i] = -g[i] + (beta > 0 ? beta * d_prev[i] : 0.0);
      slope += d[i] * g[i];
    }
    if (slope >= 0) {
      for (std::size_t i = 0; i < n; ++i) d[i] = -g[i];
      beta = 0;
    }
    // Normalise: the largest block (node) moves by one unit (mm) per unit step.
    const double maxlen = largest_block_length(d, p.block);
    if (!(maxlen > 0)) {
      res.converged = true;
      res.stop_reason = "zero gradient";
      break;
    }
    std::vector<double> dn(n);
    for (std::size_t i = 0; i < n; ++i) dn[i] = d[i] / maxlen;
    // Line search along dn, from the best point found so far.
    double total = 0, best = f, s = std::clamp(step, p.min_step, p.max_step);
    if (line) line.begin(x, dn);
    for (int e = 0; e < p.max_line_evaluations && s >= p.min_step; ++e) {
      if (total + s > p.max_step) s = p.max_step - total;
      if (s < p.min_step) break;
      double ft;
      if (line) {
        ft = line.value(total + s);
      } else {
        for (std::size_t i = 0; i < n; ++i) trial[i] = x[i] + (total + s) * dn[i];
        ft = value(trial);
      }
      ++res.evaluations;
      if (ft < best) {
        best = ft;
        total += s;
        s *= 1.1;
      } else {
        if (total > 0 && p.stop_at_bracket) break;  // improved, then failed: bracketed
        s *= 0.5;
      }
    }
    ++res.iterations;
    if (total <= 0) {
      if (beta == 0) {  // steepest descent cannot improve: converged
        res.converged = true;
        res.stop_reason = "no descent";
        break;
      }
      steepest = true;  // restart CG once
      g_prev.clear();
      continue;
    }
    for (std::size_t i = 0; i < n; ++i) {
      x[i] += total * dn[i];
      d_prev.resize(n);
      d_prev[i] = d[i];
    }
    step = total;
    g_prev = g;
    const double f_old = f;
    f = value_grad(x, g);
    ++res.evaluations;
    steepest = false;
    if (after_step) after_step(it, f);
    if (stop.converged(f_old, f)) {
      res.converged = true;
      res.stop_reason = "relative decrease";
      break;
    }
  }
  res.value = f;
  res.gradient_norm = largest_block_length(g, p.block);
  return res;
}

CgResult minimise_lbfgs(std::vector<double>& x, const std::function<double(const std::vector<double>&)>& value,
                        const std::function<double(const std::vector<double>&, std::vector<double>&)>& value_grad,
                        const CgParams& p, int memory, const std::function<void(int, double)>& after_step,
                        const LineFunction& line) {
  CgResult res;
  const std::size_t n = x.size();
  const int m = std::max(1, memory);
  auto dot = [n](const std::vector<double>& a, const std::vector<double>& b) {
    double s = 0;
    for (std::size_t i = 0; i < n; ++i) s += a[i] * b[i];
    return s;
  };
  std::vector<double> g(n), d(n), trial(n), g_new(n), q(n);
  std::vector<std::vector<double>> S, Y;  // correction pairs, oldest first
  std::vector<double> rho;
  double f = value_grad(x, g);
  ++res.evaluations;
  RelativeDecreaseStop stop(p.tolerance);
  for (int it = 0; it < p.max_iterations; ++it) {
    if (!std::isfinite(f)) {
      res.stop_reason = "non-finite energy";
      break;
    }
    const bool steepest = S.empty();
    // Two-loop recursion: d = −H g.
    q = g;
    std::vector<double> alpha(S.size());
    for (std::size_t k = S.size(); k-- > 0;) {
      alpha[k] = rho[k] * dot(S[k], q);
      for (std::size_t i = 0; i < n; ++i) q[i] -= alpha[k] * Y[k][i];
    }
    if (!steepest) {
      const double gamma = dot(S.back(), Y.back()) / dot(Y.back(), Y.back());
      for (std::size_t i = 0; i < n; ++i) q[i] *= gamma;
    }
    for (std::size_t k = 0; k < S.size(); ++k) {
      const double beta = rho[k] * dot(Y[k], q);
      for (std::size_t i = 0; i < n; ++i) q[i] += (alpha[k] - beta) * S[k][i];
    }
    for (std::size_t i = 0; i < n; ++i) d[i] = -q[i];
    double slope = dot(d, g);
    if (!(slope < 0)) {  // not a descent direction: restart from the steepest descent
      S.clear(), Y.clear(), rho.clear();
      for (std::size_t i = 0; i < n; ++i) d[i] = -g[i];
      slope = dot(d, g);
    }
    const double len = largest_block_length(d, p.block);
    if (!(len > 0) || !(slope < 0)) {
      res.converged = true;  // zero gradient
      res.stop_reason = "zero gradient";
      break;
    }
    // Steepest descent: scaled to p.max_step; quasi-Newton: the unit step, capped at p.max_step.
    const double scale = (S.empty() || len > p.max_step) ? p.max_step / len : 1.0;
    for (std::size_t i = 0; i < n; ++i) d[i] *= scale;
    slope *= scale;
    const double dlen = len * scale;  // mm moved by the largest block at t = 1
    // Backtracking Armijo line search with safeguarded interpolation.
    double t = 1, ft = 0, t_prev = 0, f_prev = 0;
    bool accepted = false;
    if (line) line.begin(x, d);
    for (int e = 0; e < 20 && t * dlen >= p.min_step; ++e) {
      if (line) {
        ft = line.value(t);
      } else {
        for (std::size_t i = 0; i < n; ++i) trial[i] = x[i] + t * d[i];
        ft = value(trial);
      }
      ++res.evaluations;
      if (std::isfinite(ft) && ft <= f + 1e-4 * t * slope) {
        accepted = true;
        break;
      }
      double t_new;
      if (!std::isfinite(ft)) {
        t_new = 0.1 * t;
      } else if (e == 0) {  // quadratic through f, slope, f(t)
        t_new = -slope * t * t / (2 * (ft - f - slope * t));
      } else {  // cubic through f, slope, f(t), f(t_prev)
        const double r1 = ft - f - slope * t, r2 = f_prev - f - slope * t_prev;
        const double a = (r1 / (t * t) - r2 / (t_prev * t_prev)) / (t - t_prev);
        const double b = (-t_prev * r1 / (t * t) + t * r2 / (t_prev * t_prev)) / (t - t_prev);
        if (a == 0) {
          t_new = -slope / (2 * b);
        } else {
          const double disc = b * b - 3 * a * slope;
          t_new = disc >= 0 ? (-b + std::sqrt(disc)) / (3 * a) : 0.5 * t;
        }
      }
      if (!std::isfinite(t_new)) t_new = 0.5 * t;
      t_prev = t, f_prev = ft;
      t = std::clamp(t_new, 0.1 * t, 0.5 * t);
    }
    ++res.iterations;
    if (!accepted) {
      if (steepest) {  // even the steepest descent cannot decrease f at p.min_step: converged
        res.converged = true;
        res.stop_reason = "no descent";
        break;
      }
      S.clear(), Y.clear(), rho.clear();  // restart once from the steepest descent
      continue;
    }
    if (line)
      for (std::size_t i = 0; i < n; ++i) trial[i] = x[i] + t * d[i];
    const double f_new = value_grad(trial, g_new);
    ++res.evaluations;
    // Correction pair s = t d, y = Δg (kept when the curvature is positive).
    std::vector<double> s_k(n), y_k(n);
    for (std::size_t i = 0; i < n; ++i) {
      s_k[i] = t * d[i];
      y_k[i] = g_new[i] - g[i];
    }
    const double sy = dot(s_k, y_k);
    if (sy > 1e-12 * std::sqrt(dot(s_k, s_k) * dot(y_k, y_k))) {
      if (static_cast<int>(S.size()) == m) {
        S.erase(S.begin()), Y.erase(Y.begin()), rho.erase(rho.begin());
      }
      S.push_back(std::move(s_k)), Y.push_back(std::move(y_k)), rho.push_back(1 / sy);
    }
    x.swap(trial);
    g.swap(g_new);
    const double f_old = f;
    f = f_new;
    if (after_step) after_step(it, f);
    if (stop.converged(f_old, f)) {
      res.converged = true;
      res.stop_reason = "relative decrease";
      break;
    }
  }
  res.value = f;
  res.gradient_norm = largest_block_length(g, p.block);
  return res;
}

}  // namespace reg::detail
