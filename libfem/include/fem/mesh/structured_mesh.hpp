#pragma once
// Structured tetrahedral meshes for verification problems and benchmarks: a grid of hexahedra,
// each split into 6 tetrahedra around its main diagonal (Kuhn), so neighbouring hexes conform.
// All tets are positively oriented (reg::TetMesh convention). Coordinates in mm.
#include <Eigen/Core>
#include <functional>

#include "reg/mesh/tet_mesh.hpp"

namespace fem {

// nx·ny·nz hexes on the unit cube [0,1]³, each node mapped through `map` (must keep the
// orientation of the cube; a mapping that flips it makes every tet inverted).
reg::TetMesh structured_tet_mesh(int nx, int ny, int nz,
                                 const std::function<Eigen::Vector3d(const Eigen::Vector3d&)>& map);

// The box [min, max] (mm).
reg::TetMesh box_tet_mesh(int nx, int ny, int nz, const Eigen::Vector3d& min, const Eigen::Vector3d& max);

// Cook's membrane: the quadrilateral (0,0), (48,44), (48,60), (0,44) mm, n elements per edge,
// `layers` elements through `thickness_mm` along z (z from 0 to thickness_mm; plane strain is
// imposed by fixing uz, a free slab leaves it).
reg::TetMesh cook_membrane_mesh(int n, double thickness_mm = 1.0, int layers = 1);

// The half-ellipsoid z ≥ 0 with radii (a, b, c) mm: the half cube [-1,1]²×[0,1] with n×n×(n/2)
// hexes mapped onto the half ball (cube-to-sphere map), then scaled. Base on z = 0.
reg::TetMesh half_ellipsoid_mesh(int n, double a_mm, double b_mm, double c_mm);

}  // namespace fem
