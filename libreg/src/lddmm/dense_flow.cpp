#include "reg/lddmm/dense_flow.hpp"

#include <fftw3.h>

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
class FftVelocity {
 public:
  FftVelocity(const GaussianKernel& k, const Eigen::Vector3d& lo, const std::array<int, 3>& n, double h,
              bool deconvolve)
      : n_(n), h_(h), lo_(lo) {
    total_ = static_cast<std::size_t>(n[0]) * n[1] * n[2];
    nc_ = static_cast<std::size_t>(n[0] / 2 + 1) * n[1] * n[2];
    real_.reset(static_cast<double*>(fftw_malloc(sizeof(double) * total_)));
    spec_.reset(static_cast<fftw_complex*>(fftw_malloc(sizeof(fftw_complex) * nc_)));
    forward_ = fftw_plan_dft_r2c_3d(n[2], n[1], n[0], real_.get(), spec_.get(), FFTW_ESTIMATE);
    backward_ = fftw_plan_dft_c2r_3d(n[2], n[1], n[0], spec_.get(), real_.get(), FFTW_ESTIMATE);
    require(forward_ && backward_, "LDDMM dense flow: FFTW could not plan the transform");
    // Kernel on the periodic grid (minimum-image distances), its spectrum (real: k is even).
    for (int z = 0; z < n[2]; ++z)
      for (int y = 0; y < n[1]; ++y)
        for (int x = 0; x < n[0]; ++x) {
          const double dx = std::min(x, n[0] - x) * h, dy = std::min(y, n[1] - y) * h, dz = std::min(z, n[2] - z) * h;
          real_.get()[index(x, y, z)] = k.value(dx * dx + dy * dy + dz * dz);
        }
    fftw_execute(forward_);
    kernel_hat_.resize(nc_);
    const int hx = n[0] / 2 + 1;
    for (int z = 0; z < n[2]; ++z)
      for (int y = 0; y < n[1]; ++y)
        for (int x = 0; x < hx; ++x) {
          const std::size_t q = static_cast<std::size_t>(x) + static_cast<std::size_t>(hx) * (y + static_cast<std::size_t>(n[1]) * z);
          double value = spec_.get()[q][0] / static_cast<double>(total_);
          if (deconvolve) {
            const int f[3] = {x, std::min(y, n[1] - y), std::min(z, n[2] - z)};
            for (int d = 0; d < 3; ++d) {
              const double a = M_PI * f[d] / n[d];
              const double sinc = a == 0 ? 1.0 : std::sin(a) / a;
              value /= std::pow(sinc, 4);
            }
          }
          kernel_hat_[q] = value;
        }
    field_.assign(3 * total_, 0.0);
  }
  ~FftVelocity() {
    fftw_destroy_plan(forward_);
    fftw_destroy_plan(backward_);
  }
  FftVelocity(const FftVelocity&) = delete;
  FftVelocity& operator=(const FftVelocity&) = delete;

  // v_t on the grid from control points c and momenta p.
  void compute(const FlatPoints& c, const FlatPoints& p) {
    const long m = static_cast<long>(c.size() / 3);
    for (int comp = 0; comp < 3; ++comp) {
      double* r = real_.get();
      std::fill(r, r + total_, 0.0);
      for (long j = 0; j < m; ++j) {   // serial: a fixed summation order
        int i0[3];
        double f[3];
        locate(&c[3 * j], i0, f);
        for (int dz = 0; dz < 2; ++dz)
          for (int dy = 0; dy < 2; ++dy)
            for (int dx = 0; dx < 2; ++dx) {
              const double w = (dx ? f[0] : 1 - f[0]) * (dy ? f[1] : 1 - f[1]) * (dz ? f[2] : 1 - f[2]);
              r[index(wrap(i0[0] + dx, 0), wrap(i0[1] + dy, 1), wrap(i0[2] + dz, 2))] += w * p[3 * j + comp];
            }
      }
      fftw_execute(forward_);
      fftw_complex* s = spec_.get();
      for (std::size_t q = 0; q < nc_; ++q) {
        s[q][0] *= kernel_hat_[q];
        s[q][1] *= kernel_hat_[q];
      }
      fftw_execute(backward_);
      for (std::size_t q = 0; q < total_; ++q) field_[3 * q + static_cast<std::size_t>(comp)] = r[q];
    }
  }
  void sample(const FlatPoints& x, FlatPoints& v) const {
    const long n = static_cast<long>(x.size() / 3);
    if (v.size() != x.size()) v.resize(x.size());   // every entry is written below
    const double* field = field_.data();
    const std::size_t sx = 3, sy = 3 * static_cast<std::size_t>(n_[0]), sz = sy * static_cast<std::size_t>(n_[1]);
#pragma omp parallel for schedule(static) if (n > 20000)
    for (long a = 0; a < n; ++a) {
      int i0[3];
      double f[3];
      double* out = &v[3 * a];
      if (!locate(&x[3 * a], i0, f)) {
        out[0] = out[1] = out[2] = 0;
        continue;
      }
      const double* b = field + 3 * index(i0[0], i0[1], i0[2]);
      const double wx[2] = {1 - f[0], f[0]}, wy[2] = {1 - f[1], f[1]}, wz[2] = {1 - f[2], f[2]};
      double acc0 = 0, acc1 = 0, acc2 = 0;
      for (int dz = 0; dz < 2; ++dz)
        for (int dy = 0; dy < 2; ++dy) {
          const double wyz = wy[dy] * wz[dz];
          const double* r = b + dz * sz + dy * sy;
          for (int dx = 0; dx < 2; ++dx) {
            const double w = wx[dx] * wyz;
            acc0 += w * r[dx * sx];
            acc1 += w * r[dx * sx + 1];
            acc2 += w * r[dx * sx + 2];
          }
        }
      out[0] = acc0;
      out[1] = acc1;
      out[2] = acc2;
    }
  }
  std::size_t points() const { return total_; }

 private:
  std::array<int, 3> n_;
  double h_;
  Eigen::Vector3d lo_;
  std::size_t total_ = 0, nc_ = 0;
  std::unique_ptr<double, FftwFree> real_;
  std::unique_ptr<fftw_complex, FftwFree> spec_;
  fftw_plan forward_ = nullptr, backward_ = nullptr;
  std::vector<double> kernel_hat_;
  std::vector<double> field_;   // interleaved (v_x, v_y, v_z) per grid point

  std::size_t index(int x, int y, int z) const {
    return static_cast<std::size_t>(x) + static_cast<std::size_t>(n_[0]) * (y + static_cast<std::size_t>(n_[1]) * z);
  }
  int wrap(int i, int d) const { return ((i % n_[d]) + n_[d]) % n_[d]; }
  // Cell and fractions of a world point; false if outside the grid (then v = 0).
  bool locate(const double* w, int i0[3], double f[3]) const {
    bool inside = true;
    for (int d = 0; d < 3; ++d) {
      const double u = (w[d] - lo_[d]) / h_;
      if (!(u >= 0 && u <= n_[d] - 1.000001)) inside = false;
      const double uc = std::clamp(u, 0.0, n_[d] - 1.000001);
      i0[d] = static_cast<int>(std::floor(uc));
      f[d] = uc - i0[d];
    }
    return inside;
  }
};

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

  // Grid points, flowed.
  FlatPoints x(3 * g);
  const long nx = grid.size[0], ny = grid.size[1], nz = grid.size[2];
#pragma omp parallel for schedule(static)
  for (long k = 0; k < nz; ++k)
    for (long j = 0; j < ny; ++j)
      for (long i = 0; i < nx; ++i) {
        const std::size_t q = grid.linear_index(static_cast<int>(i), static_cast<int>(j), static_cast<int>(k));
        const Eigen::Vector3d w = grid.voxel_world(static_cast<int>(i), static_cast<int>(j), static_cast<int>(k));
        for (int d = 0; d < 3; ++d) x[3 * q + d] = w[d];
      }
  const FlatPoints x0 = x;
  DenseFlowResult result;
  result.method_used = method;
  if (method == FlowMethod::Exact) {
    integrate(x, st.steps, direction,
              [&](int s, const FlatPoints& xs, FlatPoints& v) {
                kernel_velocity(geodesic.kernel, st.c[static_cast<std::size_t>(s)], st.p[static_cast<std::size_t>(s)], xs, v);
              },
              &progress);
  } else {
    FftVelocity fv(geodesic.kernel, lo, nfft, h, params.fft_deconvolve);
    int cached = -1;
    integrate(x, st.steps, direction,
              [&](int s, const FlatPoints& xs, FlatPoints& v) {
                if (s != cached) {
                  fv.compute(st.c[static_cast<std::size_t>(s)], st.p[static_cast<std::size_t>(s)]);
                  cached = s;
                }
                fv.sample(xs, v);
              },
              &progress);
    result.report.details["fft_grid"] = {nfft[0], nfft[1], nfft[2]};
    result.report.details["fft_spacing_mm"] = h;
  }
  result.field = DisplacementField(grid);
  for (std::size_t q = 0; q < g; ++q)
    result.field.voxels[q] = Eigen::Vector3f(static_cast<float>(x[3 * q] - x0[3 * q]), static_cast<float>(x[3 * q + 1] - x0[3 * q + 1]),
                                             static_cast<float>(x[3 * q + 2] - x0[3 * q + 2]));

  // FFT against exact sums at a deterministic subsample of grid points.
  if (method == FlowMethod::Fft && params.error_samples > 0) {
    const std::size_t count = std::min<std::size_t>(g, static_cast<std::size_t>(params.error_samples));
    std::vector<Eigen::Vector3d> pts;
    std::vector<std::size_t> ids;
    // A multiplicative stride visits the grid evenly without aligning with its axes.
    for (std::size_t s = 0; s < count; ++s) {
      const std::size_t q = static_cast<std::size_t>((static_cast<unsigned long long>(s) * 2654435761ULL + g / 2) % g);
      ids.push_back(q);
      pts.emplace_back(x0[3 * q], x0[3 * q + 1], x0[3 * q + 2]);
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
