#include "fem/verification/cook_membrane.hpp"

#include <cmath>

#include "fem/boundary/node_set.hpp"
#include "fem/load/traction.hpp"
#include "fem/mesh/structured_mesh.hpp"
#include "reg/core/error.hpp"

namespace fem {

CookMembraneResult solve_cook_membrane(const CookMembraneParams& c, SolverParams p) {
  reg::require(c.elements_per_edge > 0 && c.elements_per_edge % 2 == 0,
               "Cook's membrane: elements_per_edge must be even (a node at (48, 52))");
  reg::require(c.layers > 0 && c.thickness_mm > 0 && c.load_steps > 0, "Cook's membrane: bad layers/thickness/steps");
  const bool half = c.out_of_plane == CookOutOfPlane::HalfSlab;
  const double t = half ? 0.5 * c.thickness_mm : c.thickness_mm;  // the modelled thickness
  FeModel m = model_from_mesh(cook_membrane_mesh(c.elements_per_edge, t, c.layers), c.element, "cook");
  m.materials = {c.material};
  m.materials[0].density_kg_m3 = 0;
  m.pressure_stabilisation = c.pressure_stabilisation;
  m.tet10_quadrature_points = c.tet10_quadrature_points;
  if (c.out_of_plane == CookOutOfPlane::PlaneStrain)
    for (std::size_t i = 0; i < m.node_count(); ++i) set_constraint(m, 3 * static_cast<int>(i) + 2, 0);
  if (half)
    for (int i : nodes_on_plane(m, {0, 0, 0}, {0, 0, 1}, 1e-9)) set_constraint(m, 3 * i + 2, 0);
  for (int i : nodes_on_plane(m, {0, 0, 0}, {1, 0, 0}, 1e-9))
    for (int k = 0; k < 3; ++k) set_constraint(m, 3 * i + k, 0);
  const auto right = nodes_on_plane(m, {48, 0, 0}, {1, 0, 0}, 1e-9);
  add_surface_traction(m, boundary_faces_within(m, right), {0, c.traction_pa, 0});
  p.initial_load_step = 1.0 / c.load_steps;
  p.max_load_step = 1.0 / c.load_steps;

  CookMembraneResult r;
  r.nodes = m.node_count();
  r.elements = m.element_count();
  r.dofs = 3 * m.node_count() - m.constraints.size();
  r.solve = solve(m, p, reg::null_progress());
  int found = 0;
  for (int i : right) {
    const Eigen::Vector3d& x = m.nodes[i];
    const double uy = r.solve.u[3 * i + 1];
    if (std::abs(x[1] - 52) < 1e-6 && std::abs(x[2]) < 1e-9) r.uy_mid_mm = uy, found |= 1;
    if (std::abs(x[1] - 60) < 1e-6 && std::abs(x[2]) < 1e-9) r.uy_corner_mm = uy, found |= 2;
    if (std::abs(x[1] - 60) < 1e-6 && std::abs(x[2] - t) < 1e-9) r.uy_corner_top_mm = uy, found |= 4;
  }
  reg::require(found == 7, "Cook's membrane: a probe node is missing");
  return r;
}

}  // namespace fem
