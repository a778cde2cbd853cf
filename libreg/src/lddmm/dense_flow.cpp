#include "reg/lddmm/dense_flow.hpp"

#include <fftw3.h>
#include <omp.h>

#include <algorithm>
#include <cmath>
#include <functional>
#include <memory>

#include "reg/core/error.hpp"
#include "reg/core/timer.hpp"
#include "reg/image/interpolate.hpp"

namespace reg {
namespace {

// Control-point states along the geodesic: index 2n at t_n, 2n+1 at t_n + h/2.
struct GeodesicStates {
  std::vector<FlatPoints> c, p;
  int steps = 0;
};

GeodesicStates geodesic_states(const LddmmGeodesic& g) {
  const GeodesicShooting s = g.shooting();
  std::vector<ShootingState> path;
  s.shoot(ShootingState{g.control_points, g.momenta, {}}, nullptr, &path);
  GeodesicStates out;
  out.steps = g.steps;
  const double h = 1.0 / g.steps;
  for (int n = 0; n <= g.steps; ++n) {
    out.c.push_back(path[static_cast<std::size_t>(n)].c);
    out.p.push_back(path[static_cast<std::size_t>(n)].p);
    if (n < g.steps) {
      const ShootingState half = s.step(path[static_cast<std::size_t>(n)], 0.5 * h);
      out.c.push_back(half.c);
      out.p.push_back(half.p);
    }
  }
  return out;
}

using VelocityAt = std::function<void(int state, const FlatPoints& x, FlatPoints& v)>;

// RK4 through the states; x is updated in place. Three work arrays (stage velocity k,
// stage point y, the weighted sum acc = k1 + 2k2 + 2k3 + k4) instead of five.
void integrate(FlatPoints& x, int steps, FlowDirection dir, const VelocityAt& velocity, Progress* progress) {
  const double h = 1.0 / steps;
  const double sign = dir == FlowDirection::Forward ? 1.0 : -1.0;
  const long n = static_cast<long>(x.size());
  FlatPoints k(x.size()), y(x.size()), acc(x.size());
  for (int s = 0; s < steps; ++s) {
    const int nstep = dir == FlowDirection::Forward ? s : steps - 1 - s;
    const int first = dir == FlowDirection::Forward ? 2 * nstep : 2 * nstep + 2;
    const int last = dir == FlowDirection::Forward ? 2 * nstep + 2 : 2 * nstep;
    velocity(first, x, k);
#pragma omp parallel for schedule(static) if (n > 20000)
    for (long i = 0; i < n; ++i) {
      acc[i] = k[i];
      y[i] = x[i] + 0.5 * h * sign * k[i];
    }
    velocity(2 * nstep + 1, y, k);
#pragma omp parallel for schedule(static) if (n > 20000)
    for (long i = 0; i < n; ++i) {
      acc[i] += 2 * k[i];
      y[i] = x[i] + 0.5 * h * sign * k[i];
    }
    velocity(2 * nstep + 1, y, k);
#pragma omp parallel for schedule(static) if (n > 20000)
    for (long i = 0; i < n; ++i) {
      acc[i] += 2 * k[i];
      y[i] = x[i] + h * sign * k[i];
    }
    velocity(last, y, k);
#pragma omp parallel for schedule(static) if (n > 20000)
    for (long i = 0; i < n; ++i) x[i] += sign * h / 6.0 * (acc[i] + k[i]);
    if (progress) progress->update(static_cast<double>(s + 1) / steps, "lddmm dense flow");
  }
}

int good_fft_size(int n) {
  for (int m = std::max(n, 2);; ++m) {
    int r = m;
    for (int f : {2, 3, 5, 7})
      while (r % f == 0) r /= f;
    if (r == 1) return m;
  }
}

struct FftwFree {
  void operator()(void* p) const { fftw_free(p); }
};

// Splat + FFT convolution + trilinear interpolation of v_t on an axis-aligned periodic grid.
//
// A "field" is v_t of one geodesic state on the auxiliary grid, interleaved (v_x, v_y, v_z)
// per grid point. compute() makes the fields of several states at once: every (state,
// component) pair is one independent convolution (splat in landmark order, r2c transform,
// product with the kernel spectrum, c2r transform), and the pairs run in parallel, one
// work buffer per thread. FFTW plans are made once, in the constructor, serially (FFTW's
// planner is not thread safe); the threads execute that one pair of plans on their own
// buffers through the new-array interface (fftw_execute_dft_r2c/_c2r, thread safe; every
// buffer comes from fftw_malloc, so all share the planned alignment). Each pair is computed
// the same way whichever thread runs it, so the fields do not depend on the thread count.
class FftVelocity {
 public:
  using Field = std::vector<double>;

  FftVelocity(const GaussianKernel& k, const Eigen::Vector3d& lo, const std::array<int, 3>& n, double h,
              bool deconvolve, int buffers)
      : n_(n), h_(h), inv_h_(1.0 / h), lo_(lo) {
    total_ = static_cast<std::size_t>(n[0]) * n[1] * n[2];
    nc_ = static_cast<std::size_t>(n[0] / 2 + 1) * n[1] * n[2];
    for (int d = 0; d < 3; ++d) upper_[d] = n[d] - 1.000001;
    for (int b = 0; b < std::max(buffers, 1); ++b) {
      real_.emplace_back(static_cast<double*>(fftw_malloc(sizeof(double) * total_)));
      spec_.emplace_back(static_cast<fftw_complex*>(fftw_malloc(sizeof(fftw_complex) * nc_)));
      require(real_.back() && spec_.back(), "LDDMM dense flow: out of memory for the FFT grid");
    }
    forward_ = fftw_plan_dft_r2c_3d(n[2], n[1], n[0], real_[0].get(), spec_[0].get(), FFTW_ESTIMATE);
    backward_ = fftw_plan_dft_c2r_3d(n[2], n[1], n[0], spec_[0].get(), real_[0].get(), FFTW_ESTIMATE);
    require(forward_ && backward_, "LDDMM dense flow: FFTW could not plan the transform");
    // Kernel on the periodic grid (minimum-image distances), its spectrum (real: k is even).
    double* r = real_[0].get();
#pragma omp parallel for schedule(static) if (total_ > 100000)
    for (int z = 0; z < n[2]; ++z)
      for (int y = 0; y < n[1]; ++y)
        for (int x = 0; x < n[0]; ++x) {
          const double dx = std::min(x, n[0] - x) * h, dy = std::min(y, n[1] - y) * h, dz = std::min(z, n[2] - z) * h;
          r[index(x, y, z)] = k.value(dx * dx + dy * dy + dz * dz);
        }
    fftw_execute(forward_);
    // 1 / sinc⁴ per axis (trilinear splat ⊗ trilinear interpolation), tabulated.
    std::array<std::vector<double>, 3> deconv;
    for (int d = 0; d < 3; ++d) {
      deconv[d].assign(static_cast<std::size_t>(n[d]), 1.0);
      if (!deconvolve) continue;
      for (int i = 0; i < n[d]; ++i) {
        const double a = M_PI * std::min(i, n[d] - i) / n[d];
        const double sinc = a == 0 ? 1.0 : std::sin(a) / a;
        deconv[d][static_cast<std::size_t>(i)] = 1.0 / std::pow(sinc, 4);
      }
    }
    kernel_hat_.resize(nc_);
    const int hx = n[0] / 2 + 1;
    const fftw_complex* s = spec_[0].get();
    for (int z = 0; z < n[2]; ++z)
      for (int y = 0; y < n[1]; ++y)
        for (int x = 0; x < hx; ++x) {
          const std::size_t q = static_cast<std::size_t>(x) + static_cast<std::size_t>(hx) * (y + static_cast<std::size_t>(n[1]) * z);
          kernel_hat_[q] = s[q][0] / static_cast<double>(total_) * deconv[0][static_cast<std::size_t>(x)] *
                           deconv[1][static_cast<std::size_t>(y)] * deconv[2][static_cast<std::size_t>(z)];
        }
  }
  ~FftVelocity() {
    fftw_destroy_plan(forward_);
    fftw_destroy_plan(backward_);
  }
  FftVelocity(const FftVelocity&) = delete;
  FftVelocity& operator=(const FftVelocity&) = delete;

  // fields[i] = v_t on the grid for geodesic state states[i] (control points c, momenta p).
  void compute(const GeodesicStates& st, const std::vector<int>& states, const std::vector<Field*>& fields) {
    const int tasks = 3 * static_cast<int>(states.size());
    for (Field* f : fields) f->resize(3 * total_);
    const int buffers = static_cast<int>(real_.size());
#pragma omp parallel num_threads(std::min(buffers, tasks))
    {
      const int b = omp_get_thread_num();
      double* r = real_[static_cast<std::size_t>(b)].get();
      fftw_complex* s = spec_[static_cast<std::size_t>(b)].get();
#pragma omp for schedule(dynamic, 1)
      for (int t = 0; t < tasks; ++t) {
        const int comp = t % 3;
        const auto state = static_cast<std::size_t>(states[static_cast<std::size_t>(t / 3)]);
        convolve(st.c[state], st.p[state], comp, r, s);
        double* out = fields[static_cast<std::size_t>(t / 3)]->data() + comp;
        for (std::size_t q = 0; q < total_; ++q) out[3 * q] = r[q];
      }
    }
  }

  // v at one world point (trilinear); zero outside the grid.
  void sample(const Field& field, const double* w, double* v) const {
    double u[3];
    for (int d = 0; d < 3; ++d) {
      u[d] = (w[d] - lo_[d]) * inv_h_;
      if (!(u[d] >= 0 && u[d] <= upper_[d])) {
        v[0] = v[1] = v[2] = 0;
        return;
      }
    }
    const int i0 = static_cast<int>(u[0]), j0 = static_cast<int>(u[1]), k0 = static_cast<int>(u[2]);
    const double fx = u[0] - i0, fy = u[1] - j0, fz = u[2] - k0;
    const double* b = field.data() + 3 * index(i0, j0, k0);
    const std::size_t sy = 3 * static_cast<std::size_t>(n_[0]), sz = sy * static_cast<std::size_t>(n_[1]);
    const double wy[2] = {1 - fy, fy}, wz[2] = {1 - fz, fz};
    double acc0 = 0, acc1 = 0, acc2 = 0;
    for (int dz = 0; dz < 2; ++dz)
      for (int dy = 0; dy < 2; ++dy) {
        const double wyz = wy[dy] * wz[dz];
        const double* r = b + dz * sz + dy * sy;
        const double w0 = (1 - fx) * wyz, w1 = fx * wyz;
        acc0 += w0 * r[0] + w1 * r[3];
        acc1 += w0 * r[1] + w1 * r[4];
        acc2 += w0 * r[2] + w1 * r[5];
      }
    v[0] = acc0;
    v[1] = acc1;
    v[2] = acc2;
  }

 private:
  std::array<int, 3> n_;
  double h_, inv_h_;
  Eigen::Vector3d lo_;
  double upper_[3] = {0, 0, 0};
  std::size_t total_ = 0, nc_ = 0;
  std::vector<std::unique_ptr<double, FftwFree>> real_;
  std::vector<std::unique_ptr<fftw_complex, FftwFree>> spec_;
  fftw_plan forward_ = nullptr, backward_ = nullptr;
  std::vector<double> kernel_hat_;

  std::size_t index(int x, int y, int z) const {
    return static_cast<std::size_t>(x) + static_cast<std::size_t>(n_[0]) * (y + static_cast<std::size_t>(n_[1]) * z);
  }
  int wrap(int i, int d) const { return ((i % n_[d]) + n_[d]) % n_[d]; }

  // One component of v_t into r (work buffers r, s): splat, transform, filter, transform back.
  void convolve(const FlatPoints& c, const FlatPoints& p, int comp, double* r, fftw_complex* s) const {
    std::fill(r, r + total_, 0.0);
    const long m = static_cast<long>(c.size() / 3);
    for (long j = 0; j < m; ++j) {   // a fixed summation order
      int i0[3];
      double f[3];
      for (int d = 0; d < 3; ++d) {
        const double u = std::clamp((c[3 * j + d] - lo_[d]) * inv_h_, 0.0, upper_[d]);
        i0[d] = static_cast<int>(u);
        f[d] = u - i0[d];
      }
      for (int dz = 0; dz < 2; ++dz)
        for (int dy = 0; dy < 2; ++dy)
          for (int dx = 0; dx < 2; ++dx) {
            const double w = (dx ? f[0] : 1 - f[0]) * (dy ? f[1] : 1 - f[1]) * (dz ? f[2] : 1 - f[2]);
            r[index(wrap(i0[0] + dx, 0), wrap(i0[1] + dy, 1), wrap(i0[2] + dz, 2))] += w * p[3 * j + comp];
          }
    }
    fftw_execute_dft_r2c(forward_, r, s);
    for (std::size_t q = 0; q < nc_; ++q) {
      s[q][0] *= kernel_hat_[q];
      s[q][1] *= kernel_hat_[q];
    }
    fftw_execute_dft_c2r(backward_, s, r);
  }
};

// RK4 through the states as integrate() does, with v_t from the FFT fields, fused per
// point: each step needs the fields of three states (t_n, t_n+½, t_n+1; the last is the
// next step's first), and every point then takes its whole step in registers, so no
// stage arrays are stored. Same arithmetic, in the same order, as integrate().
void integrate_fft(FlatPoints& x, const GeodesicStates& st, FlowDirection dir, FftVelocity& fv, Progress* progress) {
  const int steps = st.steps;
  const double h = 1.0 / steps;
  const double sign = dir == FlowDirection::Forward ? 1.0 : -1.0;
  const long n = static_cast<long>(x.size() / 3);
  FftVelocity::Field first, mid, last;
  for (int s = 0; s < steps; ++s) {
    const int nstep = dir == FlowDirection::Forward ? s : steps - 1 - s;
    const int a = dir == FlowDirection::Forward ? 2 * nstep : 2 * nstep + 2;
    const int b = dir == FlowDirection::Forward ? 2 * nstep + 2 : 2 * nstep;
    if (s == 0) {
      fv.compute(st, {a, 2 * nstep + 1, b}, {&first, &mid, &last});
    } else {
      std::swap(first, last);   // the previous step's end state
      fv.compute(st, {2 * nstep + 1, b}, {&mid, &last});
    }
#pragma omp parallel for schedule(static) if (n > 20000)
    for (long i = 0; i < n; ++i) {
      double* p = &x[3 * static_cast<std::size_t>(i)];
      double k[3], acc[3], y[3];
      fv.sample(first, p, k);
      for (int d = 0; d < 3; ++d) {
        acc[d] = k[d];
        y[d] = p[d] + 0.5 * h * sign * k[d];
      }
      fv.sample(mid, y, k);
      for (int d = 0; d < 3; ++d) {
        acc[d] += 2 * k[d];
        y[d] = p[d] + 0.5 * h * sign * k[d];
      }
      fv.sample(mid, y, k);
      for (int d = 0; d < 3; ++d) {
        acc[d] += 2 * k[d];
        y[d] = p[d] + h * sign * k[d];
      }
      fv.sample(last, y, k);
      for (int d = 0; d < 3; ++d) p[d] += sign * h / 6.0 * (acc[d] + k[d]);
    }
    if (progress) progress->update(static_cast<double>(s + 1) / steps, "lddmm dense flow");
  }
}

FlatPoints flat(const std::vector<Eigen::Vector3d>& p) {
  FlatPoints x;
  x.reserve(3 * p.size());
  for (const auto& v : p)
    for (int d = 0; d < 3; ++d) x.push_back(v[d]);
  return x;
}

}  // namespace

std::vector<Eigen::Vector3d> flow_points(const LddmmGeodesic& geodesic, const std::vector<Eigen::Vector3d>& points,
                                         FlowDirection direction) {
  const GeodesicStates st = geodesic_states(geodesic);
  FlatPoints x = flat(points);
  integrate(x, st.steps, direction,
            [&](int s, const FlatPoints& xs, FlatPoints& v) {
              kernel_velocity(geodesic.kernel, st.c[static_cast<std::size_t>(s)], st.p[static_cast<std::size_t>(s)], xs, v);
            },
            nullptr);
  std::vector<Eigen::Vector3d> out(points.size());
  for (std::size_t i = 0; i < points.size(); ++i) out[i] = Eigen::Vector3d(x[3 * i], x[3 * i + 1], x[3 * i + 2]);
  return out;
}

DenseFlowResult flow_grid(const LddmmGeodesic& geodesic, const Geometry& grid, FlowDirection direction,
                          const DenseFlowParams& params, Progress& progress) {
  Timer timer;
  grid.validate("LDDMM output grid");
  require(params.fft_spacing_sigma > 0 && params.fft_padding_sigma >= 0, "LDDMM dense flow: bad FFT parameters");
  const GeodesicStates st = geodesic_states(geodesic);
  const std::size_t m = geodesic.control_points.size() / 3;
  const std::size_t g = grid.voxel_count();

  // Auxiliary FFT grid: covers the output grid and every control-point state, padded.
  const double h = params.fft_spacing_sigma * geodesic.kernel.min_sigma();
  const double pad = params.fft_padding_sigma * geodesic.kernel.max_sigma() + 2 * h;
  Eigen::Vector3d lo, hi;
  grid.world_bounds(lo, hi);
  for (const auto& c : st.c)
    for (std::size_t j = 0; j < c.size() / 3; ++j)
      for (int d = 0; d < 3; ++d) {
        lo[d] = std::min(lo[d], c[3 * j + d]);
        hi[d] = std::max(hi[d], c[3 * j + d]);
      }
  lo.array() -= pad;
  hi.array() += pad;
  std::array<int, 3> nfft{};
  double fft_points = 1;
  for (int d = 0; d < 3; ++d) {
    const double cells = std::ceil((hi[d] - lo[d]) / h) + 1;
    nfft[d] = cells < 1e6 ? good_fft_size(static_cast<int>(cells)) : 1000000;
    fft_points *= nfft[d];
  }
  FlowMethod method = params.method;
  if (method == FlowMethod::Auto)
    method = (static_cast<double>(g) * static_cast<double>(m) <= params.auto_exact_budget ||
              fft_points > static_cast<double>(params.fft_max_points))
                 ? FlowMethod::Exact
                 : FlowMethod::Fft;
  if (method == FlowMethod::Fft)
    require(fft_points <= static_cast<double>(params.fft_max_points),
            "LDDMM dense flow: the FFT grid would have " + std::to_string(static_cast<long>(fft_points)) +
                " points (sigma too small for the extent); use exact sums or raise fft_spacing_sigma");

  // Grid points, flowed (written in parallel: the pages are touched by the threads that use them).
  const long nx = grid.size[0], ny = grid.size[1];
  auto voxel_position = [&](std::size_t q) {
    const long i = static_cast<long>(q) % nx, j = (static_cast<long>(q) / nx) % ny, k = static_cast<long>(q) / (nx * ny);
    return grid.voxel_world(static_cast<int>(i), static_cast<int>(j), static_cast<int>(k));
  };
  FlatPoints x(3 * g);
#pragma omp parallel for schedule(static)
  for (long q = 0; q < static_cast<long>(g); ++q) {
    const Eigen::Vector3d w = voxel_position(static_cast<std::size_t>(q));
    for (int d = 0; d < 3; ++d) x[3 * static_cast<std::size_t>(q) + static_cast<std::size_t>(d)] = w[d];
  }
  DenseFlowResult result;
  result.method_used = method;
  if (method == FlowMethod::Exact) {
    integrate(x, st.steps, direction,
              [&](int s, const FlatPoints& xs, FlatPoints& v) {
                kernel_velocity(geodesic.kernel, st.c[static_cast<std::size_t>(s)], st.p[static_cast<std::size_t>(s)], xs, v);
              },
              &progress);
  } else {
    // One work buffer per thread, at most the 9 convolutions of the first step.
    FftVelocity fv(geodesic.kernel, lo, nfft, h, params.fft_deconvolve, std::min(omp_get_max_threads(), 9));
    integrate_fft(x, st, direction, fv, &progress);
    result.report.details["fft_grid"] = {nfft[0], nfft[1], nfft[2]};
    result.report.details["fft_spacing_mm"] = h;
  }
  result.field = DisplacementField(grid);
#pragma omp parallel for schedule(static)
  for (long q = 0; q < static_cast<long>(g); ++q) {
    const std::size_t a = static_cast<std::size_t>(q);
    const Eigen::Vector3d u = Eigen::Vector3d(x[3 * a], x[3 * a + 1], x[3 * a + 2]) - voxel_position(a);
    result.field.voxels[a] = u.cast<float>();
  }

  // FFT against exact sums at a deterministic subsample of grid points.
  if (method == FlowMethod::Fft && params.error_samples > 0) {
    const std::size_t count = std::min<std::size_t>(g, static_cast<std::size_t>(params.error_samples));
    std::vector<Eigen::Vector3d> pts;
    std::vector<std::size_t> ids;
    // A multiplicative stride visits the grid evenly without aligning with its axes.
    for (std::size_t s = 0; s < count; ++s) {
      const std::size_t q = static_cast<std::size_t>((static_cast<unsigned long long>(s) * 2654435761ULL + g / 2) % g);
      ids.push_back(q);
      pts.push_back(voxel_position(q));
    }
    const auto exact = flow_points(geodesic, pts, direction);
    double max_err = 0, sum2 = 0, max_mag = 0;
    for (std::size_t s = 0; s < count; ++s) {
      const Eigen::Vector3d ue = exact[s] - pts[s];
      const Eigen::Vector3d uf = result.field.voxels[ids[s]].cast<double>();
      max_err = std::max(max_err, (ue - uf).norm());
      sum2 += (ue - uf).squaredNorm();
      max_mag = std::max(max_mag, ue.norm());
    }
    result.max_error_mm = max_err;
    result.rms_error_mm = std::sqrt(sum2 / static_cast<double>(count));
    result.relative_error = max_mag > 0 ? max_err / max_mag : 0.0;
    result.report.details["check_points"] = count;
    result.report.details["fft_vs_exact_max_mm"] = max_err;
    result.report.details["fft_vs_exact_rms_mm"] = result.rms_error_mm;
    result.report.details["fft_vs_exact_relative"] = result.relative_error;
  }
  result.report.filter = "lddmm-dense-flow";
  result.report.iterations = st.steps;
  result.report.seconds = timer.seconds();
  result.report.residual = result.max_error_mm;
  result.report.details["method"] = method == FlowMethod::Fft ? "fft" : "exact";
  result.report.details["direction"] = direction == FlowDirection::Forward ? "forward u: x -> x+u(x)" : "backward v: pull-back y+v(y)";
  result.report.details["control_points"] = m;
  result.report.details["grid_points"] = g;
  result.report.details["residual_units"] = "max |fft - exact| at the check points, mm (0 for exact)";
  return result;
}

std::size_t zero_outside_mask(DisplacementField& field, const Mask& mask) {
  require(!mask.empty(), "zero-outside: empty mask");
  std::size_t zeroed = 0;
  const auto& g = field.geometry;
  for (int k = 0; k < g.size[2]; ++k)
    for (int j = 0; j < g.size[1]; ++j)
      for (int i = 0; i < g.size[0]; ++i) {
        if (sample_nearest(mask, g.voxel_world(i, j, k), static_cast<unsigned char>(0)) != 0) continue;
        field.at(i, j, k).setZero();
        ++zeroed;
      }
  return zeroed;
}

}  // namespace reg
