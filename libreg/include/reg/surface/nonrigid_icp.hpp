#pragma once
// Optimal-step non-rigid ICP (Amberg, Romdhani & Vetter 2007).
//
// Unknowns: one affine map per source vertex, X = [X_1ᵀ … X_nᵀ]ᵀ (4n×3), so vertex i moves
// to X_iᵀ [v_i; 1]. For each stiffness α of a decreasing schedule, iterate
//   1. correspondences u_i: closest points on the target to the current vertices, with
//      weight w_i ∈ {0, 1} after rejection (distance > max_distance_mm, normal angle >
//      max_normal_angle_deg, closest point on a target boundary — holes, open borders);
//   2. X = argmin ‖α (M ⊗ G) X‖² + ‖W (D X − U)‖² + β² ‖D_L X − U_L‖²
//      (M: edge–vertex incidence, G = diag(1,1,1,γ), D: rows [v_iᵀ 1], landmarks L)
// until the RMS vertex motion falls below tolerance_mm, then lower α.
// The normal matrix has a fixed sparsity pattern, assembled once and rewritten in place.
// Direct (the default): CHOLMOD's supernodal Cholesky (sparse_cholesky.hpp) analyses the
// pattern once and refactors only when α changes; within a stiffness level the weights
// change only where a correspondence is newly accepted or rejected, a rank-k change solved
// exactly by the Sherman–Morrison–Woodbury identity on the level's factor (k ≤
// max_update_rank, else a refactorisation). ConjugateGradient (Jacobi-preconditioned,
// warm-started from the previous X) is offered for experiments only: the stiffness term
// makes the system ill-conditioned and CG is far slower than Direct (bench-surface).
// Auto = Direct. Coordinates are normalised internally (centroid,
// RMS radius) so the schedule does not depend on units; inputs and outputs are mm.
// Large surfaces (more than max_full_vertices vertices): the affines live on ~target_nodes
// deformation nodes sampled on the source and are blended at each vertex (Sumner, Schmid &
// Pauly 2007 embedded deformation, 4 nearest nodes); the data, landmark and rejection terms
// stay per vertex, the stiffness approximates the fine mesh's (see nonrigid_icp.cpp). This
// keeps the system at 4·target_nodes unknowns: 50k vertices in seconds (bench-surface).
// A rigid pre-alignment is expected (surface_landmark_alignment in rigid_align.hpp).
#include <Eigen/Core>
#include <vector>

#include "reg/core/progress.hpp"
#include "reg/core/report.hpp"
#include "reg/mesh/triangle_mesh.hpp"

namespace reg {

enum class NicpSolver { Auto, Direct, ConjugateGradient };

struct NicpParams {
  std::vector<double> stiffness{100, 50, 25, 12, 6, 3, 1.5, 1};  // α schedule (Amberg: ~100 → ~1)
  double gamma = 1.0;                  // weight of the translation column in G
  int max_inner_iterations = 6;        // per stiffness (cap)
  double tolerance_mm = 0.02;          // RMS vertex motion between iterations
  double landmark_weight = 10.0;       // β (relative to a correspondence weight of 1)
  double max_distance_mm = 20.0;       // reject farther correspondences (0: no limit)
  double max_normal_angle_deg = 60.0;  // reject larger angles between normals (≥ 180: off)
  bool reject_target_boundary = true;  // reject closest points on target boundary edges
  int neighbours = 8;                  // kd-tree vertices examined per closest-point query
  NicpSolver solver = NicpSolver::Auto;
  int max_update_rank = 32;            // Direct: weight changes solved by Woodbury before refactoring
  long max_full_vertices = 8000;       // above this many source vertices: embedded nodes (0: never)
  int target_nodes = 2000;             // embedded mode: about this many deformation nodes
  double cg_tolerance = 1e-9;          // CG: relative residual
  int cg_max_iterations = 2000;        // CG: cap per solve
};

struct NicpLandmark {
  int source_vertex = -1;              // index into the source mesh
  Eigen::Vector3d target;              // mm
};

struct NicpResult {
  TriangleMesh deformed;                        // source topology, vertices moved (mm)
  std::vector<Eigen::Vector3d> correspondence;  // closest target point of each deformed vertex
  std::vector<bool> valid;                      // the correspondence passed rejection
  double mean_distance_mm = 0;                  // mean |deformed − correspondence| over valid
  double max_distance_mm = 0;
  double valid_fraction = 0;
  Report report;
};

// Throws reg::Error for empty or invalid meshes, landmark indices out of range, or a
// schedule with non-positive stiffness.
NicpResult nonrigid_icp(const TriangleMesh& source, const TriangleMesh& target, const std::vector<NicpLandmark>& landmarks,
                        const NicpParams& params, Progress& progress);

}  // namespace reg
