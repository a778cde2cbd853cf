#pragma once
// Longest-edge bisection of a triangle surface (Rivara 1984, "Algorithms for refining
// triangular grids suitable for adaptive and multigrid techniques"): the longest edge
// above max_edge_mm is split at its midpoint, and each face on it into two, until every
// edge is ≤ max_edge_mm. Midpoints lie on the edges, so the piecewise-linear surface (its
// shape, area and enclosed volume) is unchanged; only the discretisation gets finer. The
// median from a split edge to the opposite vertex is shorter than the edge (it is the
// longest edge of its faces when split), so the longest edge shrinks and the loop ends.
//
// Keeps: the face orientation (a face (x,y,z) split on xy becomes (x,m,z), (m,y,z)),
// manifoldness, the boundary loops (a boundary edge splits into two boundary edges), the
// Euler characteristic (each split adds 1 vertex, 3 edges and 2 faces on an interior edge,
// 1 vertex, 2 edges, 1 face on a boundary edge). The original vertices keep their indices
// (new ones are appended), so vertex lists of the input stay valid.
// Units: mm. Throws reg::Error on a non-manifold edge (> 2 faces), a degenerate input or
// max_edge_mm ≤ 0.
#include "reg/core/report.hpp"
#include "reg/mesh/triangle_mesh.hpp"

namespace reg {

struct EdgeRefineParams {
  double max_edge_mm = 6.0;          // target: no edge longer than this
  std::size_t max_vertices = 2000000; // cap on the output vertex count (converged = false if hit)
};

struct EdgeRefineResult {
  TriangleMesh mesh;
  std::size_t splits = 0;               // edges split
  double longest_edge_before_mm = 0, longest_edge_after_mm = 0;
  Report report;                        // iterations = splits, residual = longest edge after (mm)
};

EdgeRefineResult refine_long_edges(const TriangleMesh& mesh, const EdgeRefineParams& params = {});

}  // namespace reg
