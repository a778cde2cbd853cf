#pragma once
// A finite-element model ready to solve: reference nodes, elements, materials, loads and
// Dirichlet constraints. Scenes (fem/scene/scene.hpp) build it; tests may build it directly.
//
// Units: node positions and displacements mm; stresses Pa; forces Pa·mm² (= 1e-6 N);
// gravity m/s² and densities kg/m³, converted to body force Pa/mm = 1e-3·ρ·g.
//
// Extension points (not built yet, by design): contact with a rigid chest wall, Prony
// viscoelasticity, skin layers and anchoring forces add further energy terms next to the
// element terms in fem::Assembler; the reference-state solve and LIBR reuse Solver as is.
#include <Eigen/Core>
#include <string>
#include <vector>

#include "fem/material/material.hpp"
#include "reg/mesh/tet_mesh.hpp"

namespace fem {

enum class ElementType {
  Tet4,             // plain linear tet (comparable with CalculiX C3D4); locks when ν → 0.5
  Tet4LockingFree,  // linear tet with averaged nodal pressure (see fem/solver/assembler.hpp)
  Tet10             // quadratic tet, 4 Gauss points
};
ElementType parse_element_type(const std::string& name);  // "tet4", "tet4-locking-free", "tet10"
std::string to_string(ElementType type);

struct Constraint {
  int dof = 0;            // 3·node + component
  double value_mm = 0.0;  // prescribed displacement at full load (λ = 1)
};

struct FeModel {
  ElementType element = ElementType::Tet4;
  std::vector<Eigen::Vector3d> nodes;  // reference positions, mm
  int nodes_per_element = 4;
  std::vector<int> connectivity;      // nodes_per_element per element, flat
  std::vector<int> element_material;  // index into materials, one per element
  std::vector<int> element_label;     // region label, one per element (reports only)
  std::vector<Material> materials;
  Eigen::Vector3d gravity_m_s2 = Eigen::Vector3d::Zero();  // uniform acceleration, scaled by λ
  std::vector<std::pair<int, double>> nodal_forces;        // (dof, Pa·mm²) dead loads, scaled by λ
  std::vector<Constraint> constraints;                     // one per constrained dof (no repeats)
  // Tet4LockingFree: element share of the volumetric energy, in units of the shear modulus
  // (α = min(1, β μ/K); see fem/solver/assembler.hpp). 0: pure averaged nodal pressure.
  double pressure_stabilisation = 0.0;
  // Tet10: quadrature points per element, 4 (degree 2, default) or 14 (degree 5; see
  // fem/element/tet_element.hpp: the 4-point rule misses a folding element under large strain).
  int tet10_quadrature_points = 4;
  int mesh_node_count = 0;  // nodes of the input mesh (a tet10 built from tet4 appends midpoints)

  std::size_t node_count() const { return nodes.size(); }
  std::size_t element_count() const { return element_material.size(); }
  int node_of(std::size_t element, int local) const { return connectivity[element * nodes_per_element + local]; }
};

// Builds the element part of a model from a tet mesh: copies nodes and tets, and for Tet10
// from a 4-node mesh inserts straight-edge midpoints (appended after the mesh nodes).
// `element_material` is filled with 0 and `element_label` with the mesh labels.
// Throws reg::Error naming `what` and the element for inverted or degenerate tets
// (|V| ≤ 1e-12 · mean |V|, or ≤ 1e-12 mm³).
FeModel model_from_mesh(const reg::TetMesh& mesh, ElementType element, const std::string& what);

// Adds/overrides a constraint (dof value) keeping one entry per dof.
void set_constraint(FeModel& model, int dof, double value_mm);

// Checks before solving: element data finite, materials valid, at least one constraint and
// no unconstrained rigid-body mode (translation/rotation leaving every constrained dof
// unchanged). Throws reg::Error with a clear message otherwise.
void check_model(const FeModel& model);

}  // namespace fem
