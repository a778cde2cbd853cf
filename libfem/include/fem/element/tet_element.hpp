#pragma once
// Reference-configuration data of total-Lagrangian tetrahedra: shape-function gradients
// ∂N/∂X (1/mm) and quadrature weights (mm³) at each integration point.
//  - Tet4: linear tet, one point (exact: gradients are constant).
//  - Tet10: quadratic tet (corners, then edge midpoints (0,1) (1,2) (0,2) (0,3) (1,3) (2,3)
//    as in Gmsh/VTK), the 4-point degree-2 Gauss rule (Keast), exact for the small-strain
//    stiffness and consistent body loads of straight-sided tets.
//    Optionally the 14-point degree-5 rule (Walkington 2000, "Quadrature on simplices of
//    arbitrary dimension"; positive weights, all points inside; coefficients re-derived here
//    from the moment equations, exact to rounding for every monomial of degree ≤ 5): under
//    large strain the 4-point rule lets a quadratic tet fold (its corner tet inverts, e.g.
//    det −0.45 at a three-boundary-face cap tet of the phantom) while its four Gauss-point
//    det F stay positive, a low-energy path that the 14 points see (docs/fem.md, session 6).
#include <Eigen/Core>
#include <vector>

namespace fem {

struct QuadraturePoint {
  double weight_mm3 = 0;              // w · det(∂X/∂ξ)
  std::vector<Eigen::Vector3d> grad;  // ∂N_a/∂X for each element node
  std::vector<double> N;              // N_a at the point
};

// Quadrature data of one tet from its reference node positions (4 or 10 of them); a 10-node
// tet uses `tet10_points` points (4 or 14). Returns false if the map ∂X/∂ξ has det ≤ `min_det`
// at any point (inverted/degenerate).
bool tet_quadrature(const std::vector<Eigen::Vector3d>& X, std::vector<QuadraturePoint>& points, double min_det = 0.0,
                    int tet10_points = 4);

// Quadratic tet shape functions and their barycentric-parameter derivatives at (ξ, η, ζ).
void tet10_shape(double xi, double eta, double zeta, double N[10], double dN[10][3]);

}  // namespace fem
