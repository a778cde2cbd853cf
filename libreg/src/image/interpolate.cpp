#include "reg/image/interpolate.hpp"

#include <algorithm>
#include <cmath>

namespace reg {
namespace {

inline int clampi(int v, int lo, int hi) { return v < lo ? lo : (v > hi ? hi : v); }

double outside_value(const OutsidePolicy& p) {
  return p.mode == Outside::NaN ? std::numeric_limits<double>::quiet_NaN() : p.value;
}

template <class T>
T lerp(const T& a, const T& b, double t) {
  return a * (1 - t) + b * t;
}

// Trilinear interpolation at a continuous index, clamped to the grid; `at(i, j, k)` gives
// the voxel value as a T (double or Eigen::Vector3d).
template <class T, class Size, class At>
T trilinear(const Size& s, Eigen::Vector3d idx, const At& at) {
  for (int d = 0; d < 3; ++d) idx[d] = std::clamp(idx[d], 0.0, static_cast<double>(s[d] - 1));
  const int i0 = clampi(static_cast<int>(std::floor(idx[0])), 0, s[0] - 1);
  const int j0 = clampi(static_cast<int>(std::floor(idx[1])), 0, s[1] - 1);
  const int k0 = clampi(static_cast<int>(std::floor(idx[2])), 0, s[2] - 1);
  const int i1 = std::min(i0 + 1, s[0] - 1), j1 = std::min(j0 + 1, s[1] - 1), k1 = std::min(k0 + 1, s[2] - 1);
  const double fx = idx[0] - i0, fy = idx[1] - j0, fz = idx[2] - k0;
  const T c00 = lerp<T>(at(i0, j0, k0), at(i1, j0, k0), fx), c10 = lerp<T>(at(i0, j1, k0), at(i1, j1, k0), fx);
  const T c01 = lerp<T>(at(i0, j0, k1), at(i1, j0, k1), fx), c11 = lerp<T>(at(i0, j1, k1), at(i1, j1, k1), fx);
  return lerp<T>(lerp<T>(c00, c10, fy), lerp<T>(c01, c11, fy), fz);
}

}  // namespace

double sample_linear_index(const ImageF& image, const Eigen::Vector3d& idx, OutsidePolicy outside) {
  if (!image.geometry.inside_index(idx) && outside.mode != Outside::Nearest) return outside_value(outside);
  const auto v = [&](int i, int j, int k) { return static_cast<double>(image.at(i, j, k)); };
  return trilinear<double>(image.geometry.size, idx, v);
}

double sample_linear(const ImageF& image, const Eigen::Vector3d& world, OutsidePolicy outside) {
  return sample_linear_index(image, image.geometry.to_index(world), outside);
}

Eigen::Vector3d sample_field(const DisplacementField& field, const Eigen::Vector3d& world, bool clamp_outside) {
  const Eigen::Vector3d idx = field.geometry.to_index(world);
  if (!field.geometry.inside_index(idx) && !clamp_outside) return Eigen::Vector3d::Zero();
  const auto v = [&](int i, int j, int k) -> Eigen::Vector3d { return field.at(i, j, k).cast<double>(); };
  return trilinear<Eigen::Vector3d>(field.geometry.size, idx, v);
}

Eigen::Vector3d gradient_linear(const ImageF& image, const Eigen::Vector3d& world) {
  // Central differences of the interpolant along the image axes, rotated to world.
  Eigen::Vector3d g_index;
  const Eigen::Vector3d idx = image.geometry.to_index(world);
  const OutsidePolicy clamp{Outside::Nearest, 0};
  for (int d = 0; d < 3; ++d) {
    Eigen::Vector3d a = idx, b = idx;
    a[d] -= 0.5;
    b[d] += 0.5;
    g_index[d] = (sample_linear_index(image, b, clamp) - sample_linear_index(image, a, clamp)) /
                 image.geometry.spacing[d];
  }
  return image.geometry.direction * g_index;
}

// ---- cubic B-spline ---------------------------------------------------------------------

namespace {

// In-place causal/anti-causal recursive prefilter along one line (Unser 1993, mirror bounds).
void prefilter_line(double* c, int n, std::ptrdiff_t stride) {
  if (n < 2) return;
  const double z = std::sqrt(3.0) - 2.0;
  const double lambda = (1 - z) * (1 - 1 / z);
  for (int i = 0; i < n; ++i) c[i * stride] *= lambda;
  // Initial causal coefficient (mirror boundary): a truncated sum on long lines, the exact
  // mirror-symmetric sum on short ones (Thevenaz, Blu & Unser 2000), so that constants are
  // reproduced exactly on small images too.
  constexpr int horizon = 30;   // |z|^30 ~ 1e-17
  double sum = c[0];
  if (n > horizon) {
    double zn = z;
    for (int i = 1; i < horizon; ++i) {
      sum += zn * c[i * stride];
      zn *= z;
    }
  } else {
    double zn = z, z2n = std::pow(z, n - 1);
    const double iz = 1.0 / z;
    sum = c[0] + z2n * c[(n - 1) * stride];
    z2n *= z2n * iz;
    for (int i = 1; i <= n - 2; ++i) {
      sum += (zn + z2n) * c[i * stride];
      zn *= z;
      z2n *= iz;
    }
    sum /= (1 - zn * zn);
  }
  c[0] = sum;
  for (int i = 1; i < n; ++i) c[i * stride] += z * c[(i - 1) * stride];
  c[(n - 1) * stride] = (z / (z * z - 1)) * (z * c[(n - 2) * stride] + c[(n - 1) * stride]);
  for (int i = n - 2; i >= 0; --i) c[i * stride] = z * (c[(i + 1) * stride] - c[i * stride]);
}

inline void bspline_weights(double t, double w[4], double dw[4]) {
  // t in [0,1): weights for nodes floor-1 .. floor+2.
  const double t2 = t * t, t3 = t2 * t, mt = 1 - t;
  w[0] = mt * mt * mt / 6;
  w[1] = (3 * t3 - 6 * t2 + 4) / 6;
  w[2] = (-3 * t3 + 3 * t2 + 3 * t + 1) / 6;
  w[3] = t3 / 6;
  dw[0] = -mt * mt / 2;
  dw[1] = (3 * t2 - 4 * t) / 2;
  dw[2] = (-3 * t2 + 2 * t + 1) / 2;
  dw[3] = t2 / 2;
}

inline int mirror(int i, int n) {
  if (n == 1) return 0;
  const int period = 2 * n - 2;
  i = ((i % period) + period) % period;
  return i < n ? i : period - i;
}

}  // namespace

CubicBSplineInterpolator::CubicBSplineInterpolator(const ImageF& image) {
  coefficients_.geometry = image.geometry;
  coefficients_.voxels.assign(image.voxels.begin(), image.voxels.end());
  const auto& s = image.geometry.size;
  double* c = coefficients_.voxels.data();
  const std::ptrdiff_t sx = 1, sy = s[0], sz = static_cast<std::ptrdiff_t>(s[0]) * s[1];
#pragma omp parallel for
  for (int k = 0; k < s[2]; ++k)
    for (int j = 0; j < s[1]; ++j) prefilter_line(c + j * sy + k * sz, s[0], sx);
#pragma omp parallel for
  for (int k = 0; k < s[2]; ++k)
    for (int i = 0; i < s[0]; ++i) prefilter_line(c + i + k * sz, s[1], sy);
#pragma omp parallel for
  for (int j = 0; j < s[1]; ++j)
    for (int i = 0; i < s[0]; ++i) prefilter_line(c + i + j * sy, s[2], sz);
}

double CubicBSplineInterpolator::value_and_gradient(const Eigen::Vector3d& world, Eigen::Vector3d& gradient,
                                                    OutsidePolicy outside) const {
  const Geometry& g = coefficients_.geometry;
  Eigen::Vector3d idx = g.to_index(world);
  if (!g.inside_index(idx)) {
    if (outside.mode != Outside::Nearest) {
      gradient.setZero();
      return outside_value(outside);
    }
    for (int d = 0; d < 3; ++d) idx[d] = std::clamp(idx[d], 0.0, static_cast<double>(g.size[d] - 1));
  }
  int base[3];
  double w[3][4], dw[3][4];
  for (int d = 0; d < 3; ++d) {
    const double f = std::floor(idx[d]);
    base[d] = static_cast<int>(f) - 1;
    bspline_weights(idx[d] - f, w[d], dw[d]);
  }
  double value = 0;
  Eigen::Vector3d gi = Eigen::Vector3d::Zero();
  for (int c = 0; c < 4; ++c) {
    const int k = mirror(base[2] + c, g.size[2]);
    for (int b = 0; b < 4; ++b) {
      const int j = mirror(base[1] + b, g.size[1]);
      for (int a = 0; a < 4; ++a) {
        const int i = mirror(base[0] + a, g.size[0]);
        const double v = coefficients_.at(i, j, k);
        value += v * w[0][a] * w[1][b] * w[2][c];
        gi[0] += v * dw[0][a] * w[1][b] * w[2][c];
        gi[1] += v * w[0][a] * dw[1][b] * w[2][c];
        gi[2] += v * w[0][a] * w[1][b] * dw[2][c];
      }
    }
  }
  gradient = g.direction * gi.cwiseQuotient(g.spacing);
  return value;
}

double CubicBSplineInterpolator::operator()(const Eigen::Vector3d& world, OutsidePolicy outside) const {
  Eigen::Vector3d g;
  return value_and_gradient(world, g, outside);
}

}  // namespace reg
