#pragma once
// Scene files for fem-solve: a JSON description of one static solve. A scene builds only what
// it names. Units are in the key names (_mm, _pa, _kg_m3, _m_s2, _n); an unknown key or a key
// with the wrong unit is an error naming it. Paths are relative to the scene file.
//
//   {"mesh": {"file": "breast.msh"},
//    "materials": [{"region": "all", "model": "neo-hookean", "shear_modulus_pa": 240,
//                   "bulk_modulus_pa": 12000, "density_kg_m3": 1000}],
//    "loads": [{"type": "gravity", "acceleration_m_s2": [9.81, 0, 0]}],
//    "boundaries": [{"type": "fixed", "nodes": {"plane": {"point_mm": [0,0,0], "normal": [0,0,1]},
//                                               "tolerance_mm": 1e-6}}],
//    "solver": {"element": "tet4-locking-free"},
//    "output": {"mesh": "u.vtu", "nodal_displacement_csv": "u.csv", "report": "report.json"}}
//
// materials[]: region ("all", a label or a list of labels; later entries override earlier
//   ones), model ("neo-hookean" | "linear-elastic"), shear_modulus_pa with one of
//   bulk_modulus_pa / poisson_ratio (or youngs_modulus_pa with poisson_ratio), density_kg_m3,
//   volumetric ("quadratic" K/2(J−1)² | "log" K/2 ln²J | "ogden" K/4(J²−1−2 ln J)), name.
// loads[]: {"type": "gravity", "acceleration_m_s2": [x,y,z]};
//   {"type": "traction", "faces": NODES, "traction_pa": [..] | "total_force_n": [..]}
//   (dead load on the boundary faces whose corners are all in NODES).
// boundaries[]: {"type": "fixed", "nodes": NODES, "components": ["x","z"]?};
//   {"type": "symmetry", "nodes": NODES, "normal": [..]?} (normal component zero; the normal
//   must be along an axis; default: the node set's plane normal);
//   {"type": "displacement", "nodes": NODES, "displacement_mm": [..], "components": [..]?};
//   {"type": "linear-displacement", "nodes": NODES, "from_point_mm", "to_point_mm",
//    "from_displacement_mm", "to_displacement_mm", "components"?}: u varies linearly with the
//    projection on from→to (clamped), seed 000's pectoral sliding.
// NODES: one of {"plane": {"point_mm", "normal"}}, {"box": {"min_mm", "max_mm"}},
//   {"label": L}, {"surface": "name"} (Gmsh physical surface), {"near_surface": {"surface",
//   "distance_mm"}}, {"list": [i, ...]} (mesh node indices; a tet10 model adds the midpoint of every edge
//   whose two ends are listed), {"boundary": true}; optional
//   "tolerance_mm" (default 1e-6). An empty node set is an error naming the boundary.
// solver: element ("tet4" | "tet4-locking-free" | "tet10"), method ("newton-krylov" | "bfgs" |
//   "newton"), initial_load_step, min_load_step, max_load_step, max_iterations, target_iterations,
//   residual_tolerance, intermediate_residual_tolerance, line_search, max_bfgs_updates, reform_each_step, extrapolate,
//   linear_predictor (false: see fem/solver/solver.hpp), max_steps,
//   preconditioner ("tangent" | "element": newton-krylov's factor for tet4-locking-free),
//   preconditioner_volumetric_scale, cg_refresh_iterations (see fem/solver/solver.hpp),
//   trust_region ("auto" | "always" | "never"), trust_region_max_iterations,
//   pressure_stabilisation (β ≥ 0, tet4-locking-free: the element share of the volumetric
//   energy in units of μ, default 0; see fem/solver/assembler.hpp), tet10_quadrature (4 |
//   14 points per tet10, default 4; see fem/element/tet_element.hpp).
// output: mesh (.vtu with point data displacement_mm), nodal_displacement_csv
//   (node,x,y,z,ux,uy,uz in mm, the mesh file's node order), report (.json).
#include <nlohmann/json.hpp>
#include <string>

#include "fem/model/model.hpp"
#include "fem/solver/solver.hpp"
#include "reg/mesh/tet_mesh.hpp"

namespace fem {

struct Scene {
  std::string path;       // the scene file
  nlohmann::json json;    // as read (validated)
  std::string mesh_file;  // resolved against the scene's directory
  ElementType element = ElementType::Tet4LockingFree;
  double pressure_stabilisation = FeModel{}.pressure_stabilisation;  // solver.pressure_stabilisation
  int tet10_quadrature = FeModel{}.tet10_quadrature_points;           // solver.tet10_quadrature
  SolverParams solver;
  std::string output_mesh, output_csv, output_report;  // resolved; empty when not asked for
};

// Reads and validates a scene (keys, units, types, enums); throws reg::Error "<file>: <key>: ...".
Scene read_scene(const std::string& path);
Scene parse_scene(const nlohmann::json& json, const std::string& path);

// Builds the model the scene names on `mesh` (materials, loads, boundaries).
FeModel build_model(const Scene& scene, const reg::TetMesh& mesh);

// Writes the outputs the scene asks for (atomically); `report` is the JSON written as report.
void write_outputs(const Scene& scene, const reg::TetMesh& mesh, const FeModel& model, const SolveResult& result,
                   const nlohmann::json& report);

}  // namespace fem
