#pragma once
// Laplacian surface deformation (Sorkine et al. 2004; Sorkine 2006; seed 001 §7.3.1).
//
// With the cotangent Laplacian L = D − W (mesh_ops.hpp) and the rest positions V, the
// Laplacian coordinates are δ = L V. The deformed positions V' solve
//
//   min ½ V'ᵀ L V' − V'ᵀ (R δ) + ½ Σ_s λ_s |V'_s − u_s|²      subject to V'_h = u_h
//
// i.e. (L + Λ)_ff V'_f = R δ_f − L_fh u_h + Λ u_s: hard constraints h (control vertices
// with targets and the fixed set, e.g. the internal boundary against the chest wall) by
// elimination, soft constraints s with weights λ_s (mm⁻² relative to L's units). The
// matrix depends only on the mesh and the constraint SETS: it is factored once (Eigen
// SimplicialLDLT) and every deform() call with new targets is three triangular solves.
// R: `Global` fits one rotation (Umeyama, no scale) from the rest to the target
// positions of the constrained vertices and rotates δ, so a rigid motion of all
// constraints yields exactly that rigid motion everywhere; `arap_iterations` > 0 refines
// with per-vertex rotations (Sorkine & Alexa 2007, ARAP right-hand side
// Σ_j w_ij (R_i + R_j)/2 (v_i − v_j)), reusing the same factorisation.
//
// Face points: a constraint on a point INSIDE a face (barycentric b over the face's
// vertices a, b, c), soft with weight λ_p: + ½ λ_p |Σ_k b_k V'_k − u_p|², i.e. λ_p b bᵀ added
// to the free block and λ_p b_k u_p to the right-hand side (terms on hard vertices move to
// the right-hand side). It lets a control point sit anywhere on the surface instead of at its
// nearest vertex (a fiducial inside a long sliver face is then constrained where it is). A
// rigid motion of all constraints (vertices and face points) is reproduced exactly for any
// λ_p; otherwise the residual falls like 1/λ_p (reported as face_point_error_mm).
#include <Eigen/Core>
#include <Eigen/SparseCholesky>
#include <vector>

#include "reg/core/report.hpp"
#include "reg/mesh/triangle_mesh.hpp"
#include "reg/surface/mesh_ops.hpp"

namespace reg {

enum class LaplacianRotation { None, Global };

struct LaplacianParams {
  bool uniform_weights = false;                  // graph Laplacian instead of cotangent
  CotangentOptions cotangent;                    // robustness of the cotangent weights
  LaplacianRotation rotation = LaplacianRotation::Global;
  int arap_iterations = 0;                       // local-rotation refinements: the cap (0: none)
  double arap_tolerance_mm = 1e-3;               // ARAP stops once an iteration moves the free
                                                 // vertices by less than this (RMS, mm)
};

// A soft constraint on the point Σ_k barycentric[k]·V[face[k]] of one face.
struct FacePointConstraint {
  int face = -1;                            // face index
  Eigen::Vector3d barycentric{1.0 / 3, 1.0 / 3, 1.0 / 3};  // ≥ 0 (within 1e-6), sum 1
  double weight = 1e3;                      // λ_p, in the units of L (cotangent weights)
};

struct LaplacianResult {
  TriangleMesh mesh;                  // deformed surface (same faces)
  double constraint_error_mm = 0;     // max |V'_h − u_h| (hard) — rounding only
  double face_point_error_mm = 0;     // max |Σ b_k V'_k − u_p| over the face points (soft)
  double laplacian_change = 0;        // RMS |L V' − R δ| / RMS |δ| over all vertices (detail change)
  Report report;
};

class LaplacianDeformation {
 public:
  // rest: the surface; control: vertex indices that receive targets in deform();
  // fixed: vertices held at their rest position (unless fixed targets are given);
  // soft: vertices pulled towards soft targets with soft_weights (one per soft vertex).
  // face_points: soft constraints on points inside faces (above).
  // Throws reg::Error for indices out of range, a vertex in two sets, a face point with a face
  // index out of range or barycentric coordinates not on the face (negative, or not summing
  // to 1), or a connected component without any constraint (the system would be singular).
  LaplacianDeformation(const TriangleMesh& rest, std::vector<int> control, std::vector<int> fixed = {},
                       LaplacianParams params = {}, std::vector<int> soft = {}, std::vector<double> soft_weights = {},
                       std::vector<FacePointConstraint> face_points = {});

  // control_targets: one per control vertex (mm). fixed_targets: empty (rest positions) or
  // one per fixed vertex. soft_targets: one per soft vertex (required if soft is set).
  // face_targets: one per face point (required if face points are set).
  LaplacianResult deform(const std::vector<Eigen::Vector3d>& control_targets,
                         const std::vector<Eigen::Vector3d>& fixed_targets = {},
                         const std::vector<Eigen::Vector3d>& soft_targets = {},
                         const std::vector<Eigen::Vector3d>& face_targets = {}) const;

  double factor_seconds() const { return factor_seconds_; }
  const CotangentStats& cotangent_stats() const { return stats_; }
  std::size_t free_vertices() const { return free_.size(); }

 private:
  TriangleMesh rest_;
  std::vector<int> control_, fixed_, soft_;
  std::vector<double> soft_weights_;
  std::vector<FacePointConstraint> face_points_;
  LaplacianParams params_;
  Eigen::SparseMatrix<double> L_, Lff_, Lfh_;
  Eigen::MatrixXd delta_;              // n×3
  std::vector<int> free_, hard_;       // vertex lists
  std::vector<int> position_;          // vertex -> row in free block (or −1)
  Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> solver_;
  CotangentStats stats_;
  double factor_seconds_ = 0;
};

}  // namespace reg
