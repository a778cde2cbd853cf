#pragma once
// Distance fields of triangle meshes sampled on an image grid (world coordinates, mm RAS+).
//
// Distance: exact Euclidean point–triangle distance (to floating point) at every voxel
// centre: the minimum over all faces, with no narrow band and no propagation approximation.
// The grid is swept in blocks of 8³ → 4³ voxels: every block proves (from one BVH pass for 8³
// blocks, from its parent's list for 4³ blocks) which faces can be nearest anywhere in its
// bounding ball (TriangleBvh::block_candidates), and its voxels take the exact minimum over
// them, 8 voxels (a 2³ group) at a time, vectorised over the voxels. Where a list would exceed
// max_block_candidates a block splits or uses its parent's list; a single voxel then runs a
// pruned BVH query.
//
// Sign (inside negative):
//   Winding (default): thresholded generalised winding number w > winding_threshold (0.5)
//     (Jacobson et al. 2013; fast evaluation by Barill et al. 2018). Robust to holes,
//     duplicated faces and self-intersections. When the mesh is a closed cycle (every edge
//     used as often in each direction), w is piecewise constant off the surface, so voxels
//     a, b with d(a) + d(b) > |ab| (the segment ab lies in two surface-free balls) must share
//     w; w is then evaluated once per such connected set, at its voxel farthest from the
//     surface. Otherwise (holes, duplicated faces) w is evaluated at every voxel.
//   Parity: ray-crossing parity along the grid's i axis, one ray per (j,k) row, with a
//     watertight edge tie-breaking rule so rays through shared edges and vertices count
//     once. Needs a closed manifold (else a clear error).
//   None: unsigned distance (open surfaces such as a scanned skin surface).
// Voxels exactly on the surface get 0. Results do not depend on the OpenMP thread count.
#include <string>

#include "reg/core/progress.hpp"
#include "reg/core/report.hpp"
#include "reg/image/image.hpp"
#include "reg/mesh/triangle_mesh.hpp"

namespace reg {

enum class SignMethod { Winding, Parity, None };
SignMethod parse_sign_method(const std::string& name);   // "winding" | "parity" | "none"
std::string to_string(SignMethod method);

struct MeshSdfParams {
  SignMethod sign = SignMethod::Winding;
  double winding_threshold = 0.5;  // inside where w > threshold
  double winding_beta = 2.0;       // Barill et al.'s accuracy parameter (≤ 0: exact sums)
  // Evaluate w at every voxel even on a closed cycle (the reference for the propagation, which
  // gives the same signs; slower).
  bool winding_everywhere = false;
  int leaf_size = 4;               // triangles per BVH leaf
  // Largest candidate list of a 2³ voxel block (4³ blocks: 4×, 8³ blocks: 16×). A block whose
  // list would be longer uses its parent's list or splits; single voxels fall back to a pruned
  // BVH query. Only speed depends on it (tests make it tiny to exercise the fallbacks).
  int max_block_candidates = 1024;
};

struct MeshSdfResult {
  ImageF distance;   // mm; signed (inside negative) unless params.sign == None
  Report report;     // details: faces, voxels, boundary_edges, closed_cycle, winding_evaluations, ...
};

class MeshDistanceField {
 public:
  explicit MeshDistanceField(MeshSdfParams params = {}) : params_(params) {}
  // grid: any valid geometry (anisotropic and oblique grids allowed). Throws reg::Error for
  // an empty/invalid mesh or grid, or for Parity on a mesh that is not a closed manifold.
  MeshSdfResult run(const TriangleMesh& mesh, const Geometry& grid, Progress& progress = null_progress()) const;
  const MeshSdfParams& params() const { return params_; }

 private:
  MeshSdfParams params_;
};

// Binary mask of a closed mesh on a grid: 1 where the signed distance is ≤ 0 (winding
// number above threshold, or on the surface), 0 elsewhere.
struct VoxelizeResult {
  Mask mask;
  Report report;
};
VoxelizeResult voxelize_mesh(const TriangleMesh& mesh, const Geometry& grid, const MeshSdfParams& params = {},
                             Progress& progress = null_progress());

// True when every undirected edge is traversed equally often in both directions, i.e. the
// faces form a closed 2-cycle and the winding number is an integer off the surface.
bool is_closed_cycle(const TriangleMesh& mesh);

}  // namespace reg
