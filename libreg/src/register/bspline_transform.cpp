#include "reg/register/bspline_transform.hpp"

#include <cmath>

#include "engine.hpp"
#include "reg/core/error.hpp"
#include "reg/transform/affine_transform.hpp"

namespace reg {

void bspline_basis(double f, double w[4], double dw[4]) {
  const double f2 = f * f, f3 = f2 * f, mf = 1 - f;
  w[0] = mf * mf * mf / 6;
  w[1] = (3 * f3 - 6 * f2 + 4) / 6;
  w[2] = (-3 * f3 + 3 * f2 + 3 * f + 1) / 6;
  w[3] = f3 / 6;
  dw[0] = -mf * mf / 2;
  dw[1] = (3 * f2 - 4 * f) / 2;
  dw[2] = (-3 * f2 + 2 * f + 1) / 2;
  dw[3] = f2 / 2;
}

BSplineTransform::BSplineTransform(const Geometry& lattice, TransformPtr initial)
    : lattice_(lattice), coefficients_(lattice.voxel_count(), Eigen::Vector3d::Zero()), initial_(std::move(initial)) {
  lattice_.validate("B-spline lattice");
}

Geometry BSplineTransform::lattice_covering(const Geometry& image, double spacing_mm) {
  if (!(spacing_mm > 0) || !std::isfinite(spacing_mm))
    fail("control-point spacing must be positive (got " + std::to_string(spacing_mm) + " mm)");
  Geometry g;
  g.direction = image.direction;
  g.spacing = Eigen::Vector3d::Constant(spacing_mm);
  for (int d = 0; d < 3; ++d) {
    const double extent = (image.size[d] - 1) * image.spacing[d];
    g.size[d] = static_cast<int>(std::ceil(extent / spacing_mm - 1e-9)) + 3;
  }
  // One node before the first voxel centre, along the image axes.
  g.origin = image.origin - image.direction * g.spacing;
  return g;
}

namespace {

struct Stencil {
  int node[3][4];
  double w[3][4], dw[3][4];
};

Stencil stencil_at(const Geometry& lattice, const Eigen::Vector3d& world) {
  Stencil s;
  const Eigen::Vector3d t = lattice.to_index(world);
  for (int d = 0; d < 3; ++d) {
    const double f = std::floor(t[d]);
    bspline_basis(t[d] - f, s.w[d], s.dw[d]);
    for (int a = 0; a < 4; ++a) {
      s.node[d][a] = static_cast<int>(f) - 1 + a;
      if (s.node[d][a] < 0 || s.node[d][a] >= lattice.size[d]) {
        s.node[d][a] = 0;  // outside the lattice: coefficient zero
        s.w[d][a] = s.dw[d][a] = 0;
      }
      s.dw[d][a] /= lattice.spacing[d];
    }
  }
  return s;
}

}  // namespace

Eigen::Vector3d BSplineTransform::displacement(const Eigen::Vector3d& world) const {
  if (coefficients_.empty()) return Eigen::Vector3d::Zero();
  const Eigen::Vector3d t = lattice_.to_index(world);
  for (int d = 0; d < 3; ++d)
    if (!(t[d] > -2.0 && t[d] < lattice_.size[d] + 1.0)) return Eigen::Vector3d::Zero();
  const Stencil s = stencil_at(lattice_, world);
  Eigen::Vector3d u = Eigen::Vector3d::Zero();
  for (int c = 0; c < 4; ++c)
    for (int b = 0; b < 4; ++b) {
      const double wbc = s.w[1][b] * s.w[2][c];
      if (wbc == 0) continue;
      for (int a = 0; a < 4; ++a)
        u += (s.w[0][a] * wbc) * coefficients_[lattice_.linear_index(s.node[0][a], s.node[1][b], s.node[2][c])];
    }
  return u;
}

bool BSplineTransform::separable_on(const Geometry& grid) const {
  const bool aligned = (grid.direction - lattice_.direction).cwiseAbs().maxCoeff() < 1e-6;
  return aligned && (!initial_ || dynamic_cast<const AffineTransform*>(initial_.get()));
}

DisplacementField BSplineTransform::rasterise(const Geometry& grid) const {
  if (!separable_on(grid) || coefficients_.empty()) return Transform::rasterise(grid);
  const auto* affine = dynamic_cast<const AffineTransform*>(initial_.get());
  DisplacementField u(grid, Eigen::Vector3f::Zero());
  const Eigen::Matrix4d A = affine ? affine->matrix() : Eigen::Matrix4d::Identity();
  const Eigen::Matrix3d L = A.topLeftCorner<3, 3>() - Eigen::Matrix3d::Identity();
  const Eigen::Vector3d b = A.topRightCorner<3, 1>();
  const int nx = grid.size[0], ny = grid.size[1];
  detail::for_each_value(detail::make_tables(grid, lattice_), coefficients_, [&](std::ptrdiff_t v, const Eigen::Vector3d& d) {
    const int i = static_cast<int>(v % nx), j = static_cast<int>((v / nx) % ny), k = static_cast<int>(v / (static_cast<std::ptrdiff_t>(nx) * ny));
    const Eigen::Vector3d x = grid.voxel_world(i, j, k);
    u.voxels[static_cast<std::size_t>(v)] = (affine ? Eigen::Vector3d(L * x + b + d) : d).cast<float>();
  });
  return u;
}

Eigen::Vector3d BSplineTransform::apply(const Eigen::Vector3d& world) const {
  return (initial_ ? initial_->apply(world) : world) + displacement(world);
}

Eigen::Matrix3d BSplineTransform::jacobian(const Eigen::Vector3d& world) const {
  Eigen::Matrix3d J = initial_ ? initial_->jacobian(world) : Eigen::Matrix3d::Identity();
  if (coefficients_.empty()) return J;
  const Eigen::Vector3d t = lattice_.to_index(world);
  for (int d = 0; d < 3; ++d)
    if (!(t[d] > -2.0 && t[d] < lattice_.size[d] + 1.0)) return J;
  const Stencil s = stencil_at(lattice_, world);
  Eigen::Matrix3d G = Eigen::Matrix3d::Zero();  // columns: ∂u/∂(mm along lattice axis d)
  for (int c = 0; c < 4; ++c)
    for (int b = 0; b < 4; ++b)
      for (int a = 0; a < 4; ++a) {
        const Eigen::Vector3d& d = coefficients_[lattice_.linear_index(s.node[0][a], s.node[1][b], s.node[2][c])];
        G.col(0) += (s.dw[0][a] * s.w[1][b] * s.w[2][c]) * d;
        G.col(1) += (s.w[0][a] * s.dw[1][b] * s.w[2][c]) * d;
        G.col(2) += (s.w[0][a] * s.w[1][b] * s.dw[2][c]) * d;
      }
  return J + G * lattice_.direction.transpose();
}

BSplineTransform BSplineTransform::refined() const {
  // Coarse node m sits at fine index 2m − 1 (the fine lattice starts half a coarse spacing
  // later). Per axis: odd fine index 2m−1 ← (c[m−1] + 6 c[m] + c[m+1]) / 8,
  // even fine index 2m ← (c[m] + c[m+1]) / 2 (Catmull–Clark style cubic subdivision).
  Geometry fine = lattice_;
  fine.spacing = lattice_.spacing / 2;
  for (int d = 0; d < 3; ++d) fine.size[d] = 2 * lattice_.size[d] - 1;
  fine.origin = lattice_.origin + lattice_.direction * fine.spacing;
  std::vector<Eigen::Vector3d> cur = coefficients_;
  std::array<int, 3> n = lattice_.size;
  for (int axis = 0; axis < 3; ++axis) {
    std::array<int, 3> m = n;
    m[axis] = fine.size[axis];
    std::vector<Eigen::Vector3d> next(static_cast<std::size_t>(m[0]) * m[1] * m[2], Eigen::Vector3d::Zero());
    const std::ptrdiff_t in_stride[3] = {1, n[0], static_cast<std::ptrdiff_t>(n[0]) * n[1]};
    const std::ptrdiff_t out_stride[3] = {1, m[0], static_cast<std::ptrdiff_t>(m[0]) * m[1]};
    const int a1 = (axis + 1) % 3, a2 = (axis + 2) % 3;
    for (int q = 0; q < m[a2]; ++q)
      for (int p = 0; p < m[a1]; ++p) {
        const Eigen::Vector3d* src = cur.data() + p * in_stride[a1] + q * in_stride[a2];
        Eigen::Vector3d* dst = next.data() + p * out_stride[a1] + q * out_stride[a2];
        const int len = n[axis];
        auto c = [&](int i) -> Eigen::Vector3d {
          return (i < 0 || i >= len) ? Eigen::Vector3d::Zero() : Eigen::Vector3d(src[i * in_stride[axis]]);
        };
        for (int f = 0; f < m[axis]; ++f) {
          Eigen::Vector3d v;
          if (f % 2 == 1) {
            const int mm = (f + 1) / 2;
            v = (c(mm - 1) + 6 * c(mm) + c(mm + 1)) / 8;
          } else {
            const int mm = f / 2;
            v = (c(mm) + c(mm + 1)) / 2;
          }
          dst[f * out_stride[axis]] = v;
        }
      }
    cur.swap(next);
    n = m;
  }
  BSplineTransform out(fine, initial_);
  out.coefficients_ = std::move(cur);
  return out;
}

DisplacementField BSplineTransform::coefficient_image() const {
  DisplacementField f(lattice_);
  for (std::size_t i = 0; i < coefficients_.size(); ++i) f.voxels[i] = coefficients_[i].cast<float>();
  return f;
}

BSplineTransform BSplineTransform::from_coefficient_image(const DisplacementField& image, TransformPtr initial) {
  BSplineTransform t(image.geometry, std::move(initial));
  for (std::size_t i = 0; i < image.voxels.size(); ++i) t.coefficients_[i] = image.voxels[i].cast<double>();
  return t;
}

}  // namespace reg
