#pragma once
// Cubic B-spline free-form deformation on a regular control lattice (Rueckert et al. 1999):
//
//   T(x) = T_init(x) + Σ_n β3((x − x_n)/h) · d_n
//
// x_n: control points, the voxel centres of `lattice()` (world mm, RAS+; the lattice's axes
//      are those of the fixed image it was built for, its spacing h in mm);
// d_n: control-point displacements in mm (world RAS+), `coefficients()`, one per lattice node,
//      i running fastest; nodes outside the lattice count as zero.
// T_init: an optional initial transform (affine, an FE warp, …), identity when absent.
//
// Composition (stated because it matters for T = T_r ∘ T_m): the FFD is an ADDITIVE
// refinement of T_init, T = T_init + u_ffd. For an affine T_init this is exactly NiftyReg's
// convention of control-point positions φ_n = T_init(x_n) + d_n absorbing the affine (cubic
// B-splines reproduce affine maps); for a non-linear T_init (an FE warp) the initial transform
// is kept exact instead of being projected onto the lattice. Equivalently
// T = (id + u_ffd ∘ T_init⁻¹) ∘ T_init: the refinement acts in the target space of T_init.
// Pull-back convention as everywhere in regfem: W(x) = M(T(x)), u(x) = T(x) − x.
#include <Eigen/Core>
#include <vector>

#include "reg/image/geometry.hpp"
#include "reg/transform/transform.hpp"

namespace reg {

class BSplineTransform final : public Transform {
 public:
  BSplineTransform() = default;
  // All coefficients zero: T = T_init (identity when `initial` is null).
  explicit BSplineTransform(const Geometry& lattice, TransformPtr initial = nullptr);

  // A lattice over the voxel centres of `image`, along its axes, with spacing_mm between nodes:
  // one node before the first voxel centre, and enough after the last one for full support
  // (ceil(extent/h) + 3 nodes per axis, as in NiftyReg).
  static Geometry lattice_covering(const Geometry& image, double spacing_mm);

  Eigen::Vector3d apply(const Eigen::Vector3d& world) const override;
  Eigen::Matrix3d jacobian(const Eigen::Vector3d& world) const override;   // analytic + J_init
  // The FFD part only: Σ β d (mm).
  Eigen::Vector3d displacement(const Eigen::Vector3d& world) const;
  // u = apply(x) − x on `grid`. On a grid along the lattice's axes, with no or an affine initial
  // transform: separable passes (the 64-term sum per voxel as 4 + 4 + 4 terms, equal to
  // displacement() up to rounding; 4.2M voxels: 0.06 s instead of 0.3 s CPU); otherwise per voxel.
  DisplacementField rasterise(const Geometry& grid) const override;
  // Whether `grid` allows the separable passes (rasterise, the FFD's det J): its axes are the
  // lattice's and the initial transform is none or affine (a constant Jacobian).
  bool separable_on(const Geometry& grid) const;

  // Exact B-spline subdivision onto a lattice of half the spacing (the same function).
  BSplineTransform refined() const;

  const Geometry& lattice() const { return lattice_; }
  std::vector<Eigen::Vector3d>& coefficients() { return coefficients_; }
  const std::vector<Eigen::Vector3d>& coefficients() const { return coefficients_; }
  const TransformPtr& initial() const { return initial_; }
  void set_initial(TransformPtr initial) { initial_ = std::move(initial); }

  // The coefficients as a vector image on the lattice (d_n in mm), e.g. to write as NIfTI,
  // and back. The initial transform is not part of it.
  DisplacementField coefficient_image() const;
  static BSplineTransform from_coefficient_image(const DisplacementField& image, TransformPtr initial = nullptr);

 private:
  Geometry lattice_;
  std::vector<Eigen::Vector3d> coefficients_;
  TransformPtr initial_;
};

// Cubic B-spline basis weights for the 4 nodes floor(t)−1 … floor(t)+2 at fractional offset
// f = t − floor(t) in [0,1), and their derivatives d/dt.
void bspline_basis(double f, double w[4], double dw[4]);

}  // namespace reg
