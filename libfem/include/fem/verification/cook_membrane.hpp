#pragma once
// Cook's membrane, the verification problem of anchors.md (FE section), set up once for the
// slow verification test and bench-cook: the quadrilateral (0,0), (48,44), (48,60), (0,44) mm,
// `layers` elements through a slab of `thickness_mm` (z from 0 to thickness_mm), the left edge
// x = 0 clamped in all components, a dead shear traction (Pa, along +y) on the right face x = 48,
// applied in equal load steps.
//
// Three out-of-plane conditions:
//  - PlaneStrain: uz = 0 at every node (the textbook 2-D plane-strain problem);
//  - FreeSlab: the z faces are traction free (a 3-D slab). This is the problem the deal.II
//    code-gallery "Quasi-static finite-strain compressible elasticity" program actually solves
//    for its 14.33 mm table: its z-face tagging tests the x coordinate of the face centre, so
//    the uz = 0 constraint it declares never reaches a face (read from its cook_membrane.cc);
//    it probes uy at the top corner (48, 60, +0.5) of a 1 mm slab with 1 N on the 16 mm² face.
//  - HalfSlab: the free slab's mirror-symmetric (planar) branch: the half thickness
//    z ∈ [0, thickness/2] with uz = 0 on the mid-plane z = 0 and the face z = thickness/2 free.
//    deal.II's hex grid is symmetric about the mid-plane, so its solution stays on this branch;
//    regfem's Kuhn split is not, and its FreeSlab solve leaves the plane (tet10 4/side: 101
//    load steps, 17.3 mm). tet10 16/side gives 14.311 mm against the reference 14.33.
//
// Outputs uy (mm) at the right-edge nodes (48, 52) and (48, 60), on the z = 0 face and on the
// other face (z = thickness; HalfSlab: thickness/2, the slab's free face).
#include <string>

#include "fem/material/material.hpp"
#include "fem/model/model.hpp"
#include "fem/solver/solver.hpp"

namespace fem {

enum class CookOutOfPlane { PlaneStrain, FreeSlab, HalfSlab };

struct CookMembraneParams {
  int elements_per_edge = 8;
  int layers = 1;
  double thickness_mm = 1.0;
  ElementType element = ElementType::Tet10;
  Material material;             // density is ignored (no gravity)
  double traction_pa = 62500.0;  // 1 N on the 16 mm² face of a 1 mm slab
  CookOutOfPlane out_of_plane = CookOutOfPlane::PlaneStrain;
  int load_steps = 10;  // fixed Δλ = 1/load_steps (the solver may still cut back)
  double pressure_stabilisation = 0.0;  // tet4-locking-free: β (FeModel::pressure_stabilisation)
  int tet10_quadrature_points = 4;      // tet10: 4 or 14 (FeModel::tet10_quadrature_points)
};

struct CookMembraneResult {
  SolveResult solve;
  std::size_t nodes = 0, elements = 0, dofs = 0;  // dofs: free ones
  double uy_mid_mm = 0;                           // uy at (48, 52, 0)
  double uy_corner_mm = 0;                        // uy at (48, 60, 0)
  double uy_corner_top_mm = 0;                    // uy at (48, 60, thickness) (HalfSlab: thickness/2)
};

// Builds and solves the problem; throws reg::Error if a probe node is missing (it cannot be for
// an even elements_per_edge: (48, 52) is the middle node of the right edge).
CookMembraneResult solve_cook_membrane(const CookMembraneParams& params, SolverParams solver);

}  // namespace fem
