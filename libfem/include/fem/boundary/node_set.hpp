#pragma once
// Node sets for boundary conditions and loads, selected on a model's nodes (mm). For a tet10
// model built from a linear mesh, the selections include the edge-midpoint nodes (geometric
// tests see them directly; label and surface selections add the midpoints of selected edges).
#include <Eigen/Core>
#include <map>
#include <string>
#include <vector>

#include "fem/model/model.hpp"
#include "reg/mesh/tet_mesh.hpp"

namespace fem {

// Nodes within tolerance_mm of the plane through point with the given normal.
std::vector<int> nodes_on_plane(const FeModel& model, const Eigen::Vector3d& point_mm, const Eigen::Vector3d& normal,
                                double tolerance_mm);
// Nodes inside the axis-aligned box (inclusive, grown by tolerance_mm).
std::vector<int> nodes_in_box(const FeModel& model, const Eigen::Vector3d& min_mm, const Eigen::Vector3d& max_mm,
                              double tolerance_mm);
// Nodes of the elements with region label `label`.
std::vector<int> nodes_with_label(const FeModel& model, int label);
// Nodes of the named surface of the mesh (Gmsh physical surface); throws naming the surface
// and the available names when it is missing.
std::vector<int> nodes_of_surface(const FeModel& model, const reg::TetMesh& mesh, const std::string& name);
// Nodes whose distance to the named surface is at most max_mm.
std::vector<int> nodes_near_surface(const FeModel& model, const reg::TetMesh& mesh, const std::string& name,
                                    double max_mm);
// All nodes on the boundary of the mesh.
std::vector<int> boundary_nodes(const FeModel& model);

// Edge (a, b) → midpoint node, for 10-node models (empty for linear ones).
std::map<std::pair<int, int>, int> edge_midpoints(const FeModel& model);
// `nodes` (corner nodes, e.g. a list of mesh node indices) with, for a 10-node model, the
// midpoint of every element edge whose two ends are both in `nodes` (sorted, unique). A
// displacement prescribed on the corners of an edge then holds along the whole edge, as it
// does for the linear element (without it the midpoints stay free and a prescribed motion of
// the corners bends the edge: the tet10 inversions at the phantom's sliding surface).
std::vector<int> with_edge_midpoints(const FeModel& model, std::vector<int> nodes);
// Boundary faces (corner node triples, outward) whose corners are all in `nodes`.
std::vector<Eigen::Vector3i> boundary_faces_within(const FeModel& model, const std::vector<int>& nodes);

// Distance from p to the triangle (a, b, c), mm.
double point_triangle_distance(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                               const Eigen::Vector3d& c);

}  // namespace fem
