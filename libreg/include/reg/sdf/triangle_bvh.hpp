#pragma once
// A bounding-volume hierarchy over the triangles of a mesh (world coordinates, mm) for
//   - exact nearest-triangle queries (point–triangle distance, Ericson 2005 §5.1.5), pruned
//     depth-first traversal, nearer child first, with an optional hint face as upper bound;
//   - the fast generalised winding number (Barill, Dickson, Schmidt, Levin, Jacobson 2018,
//     "Fast winding numbers for soups and clouds"): dipole plus first-gradient (their
//     "order 2") expansion of a node's triangles when the query lies farther than beta × the node's radius from its area-
//     weighted centre, exact solid angles (Van Oosterom & Strackee 1983) otherwise.
// The hierarchy copies the triangles it needs; the mesh may go away after construction.
#include <Eigen/Core>
#include <algorithm>
#include <cstdint>
#include <limits>
#include <memory>
#include <type_traits>
#include <utility>
#include <vector>

#include "reg/mesh/triangle_mesh.hpp"

namespace reg {

// An allocator that leaves resized elements default-initialised (uninitialised for numbers), so
// that scratch arrays resized for every block are not zero-filled each time.
template <class T, class A = std::allocator<T>>
class NoInitAllocator : public A {
  using traits = std::allocator_traits<A>;

 public:
  template <class U>
  struct rebind {
    using other = NoInitAllocator<U, typename traits::template rebind_alloc<U>>;
  };
  using A::A;
  template <class U>
  void construct(U* p) noexcept(std::is_nothrow_default_constructible_v<U>) {
    ::new (static_cast<void*>(p)) U;
  }
  template <class U, class... Args>
  void construct(U* p, Args&&... args) {
    traits::construct(static_cast<A&>(*this), p, std::forward<Args>(args)...);
  }
};
template <class T>
using ScratchVector = std::vector<T, NoInitAllocator<T>>;

// Squared Euclidean distance (mm²) from p to the closed triangle abc; `closest` (if given)
// receives the closest point. Degenerate (zero-area) triangles are treated as the union of
// their three edges, so the result is exact for them too.
double point_triangle_distance_sq(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                                  const Eigen::Vector3d& c, Eigen::Vector3d* closest = nullptr);

// Signed solid angle (steradians, in (-2π, 2π)) of triangle abc seen from p: positive when
// abc is counter-clockwise seen from p's side opposite to its normal (i.e. p is "inside"
// an outward-oriented surface). Zero for p on the triangle's plane.
double triangle_solid_angle(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                            const Eigen::Vector3d& c);

class TriangleBvh {
 public:
  struct Nearest {
    double distance_sq = std::numeric_limits<double>::infinity();  // mm²
    int face = -1;                                                  // index into the mesh's faces
  };

  // Throws reg::Error (naming "mesh") for an empty or invalid mesh.
  explicit TriangleBvh(const TriangleMesh& mesh, int leaf_size = 4);

  // The exact nearest face to p. hint_face (a face index, or -1) seeds the upper bound: a
  // good hint (the previous grid point's answer) prunes most of the tree. The distance is
  // the minimum over all faces of point_triangle_distance_sq (ties: any minimiser).
  Nearest nearest(const Eigen::Vector3d& p, int hint_face = -1) const;

  // Generalised winding number at p: Σ solid angles / 4π. 1 inside and 0 outside a closed,
  // outward-oriented surface; fractional near holes. beta ≤ 0 evaluates every triangle
  // exactly (O(#F)); beta = 2 is Barill et al.'s default accuracy.
  double winding_number(const Eigen::Vector3d& p, double beta = 2.0) const;

  // Faces that may be nearest somewhere in a ball, measured from its centre c: for face t
  // (tree slot) with nearest point q to c, distance d and u = (c − q)/d, the face lies in the
  // half-space u·(x − q) ≤ 0, so for every p
  //     d_t(p) ≥ ℓ_t(p) = u·(p − q) = a + u·p,  a = −u·q,
  // a lower bound that costs three multiply-adds and is exact to first order about c.
  // Stored as structure of arrays (the bounds of a whole list vectorise).
  struct CandidateList {
    ScratchVector<int> slot;
    ScratchVector<double> a, ux, uy, uz;
    ScratchVector<double> v9;   // block_candidates' lists: each entry's vertices a, b, c (9 doubles)
    double max_d = 0;   // largest d (mm)
    std::size_t size() const { return slot.size(); }
    void clear() {
      slot.clear();
      a.clear();
      ux.clear();
      uy.clear();
      uz.clear();
      v9.clear();
      max_d = 0;
    }
    void push(int s, double d, const Eigen::Vector3d& u, double aa) {
      slot.push_back(s);
      a.push_back(aa);
      ux.push_back(u.x());
      uy.push_back(u.y());
      uz.push_back(u.z());
      max_d = std::max(max_d, d);
    }
    void resize(std::size_t n) {
      slot.resize(n);
      a.resize(n);
      ux.resize(n);
      uy.resize(n);
      uz.resize(n);
    }
    // ℓ_t(p) for every t into out (resized); returns the first t with the lowest bound (0 if empty).
    std::size_t bounds(const Eigen::Vector3d& p, ScratchVector<double>& out) const;
  };

  // Faces that can be nearest to some point within distance r of c (a voxel block's
  // bounding ball). With q_ref the nearest point to c of a reference face, u_ref the unit
  // vector from it to c, and for |p − c| ≤ r
  //   d_t(p) ≥ ℓ_t(p) = ℓ_t(c) + u_t·(p − c)            (supporting half-space, t convex)
  //   d_ref(p) ≤ |p − q_ref| ≤ d_ref(c) + u_ref·(p − c) + r²/(2 (d_ref(c) − r))   (d_ref(c) > r)
  //   d_ref(p) ≤ d_ref(c) + r                              (always)
  // face t is excluded (farther than the reference everywhere in the ball) when
  //   ℓ_t(c) − d_ref(c) − 2r > 0, or, for d_ref(c) > 1.5 r, when
  //   ℓ_t(c) − d_ref(c) − r |u_t − u_ref| − r²/(2 (d_ref(c) − r)) > 0.
  // ℓ_t(c) is the exact distance at c or, with `from`, the bound of an enclosing ball's
  // candidate (its half-space): then only the survivors of that cheap test are measured
  // (vectorised, in one batch). Nodes are tested like faces with their boxes (convex, nearer
  // than their faces).
  // Without `from`, the reference is ref_face (the nearest face to c) and the BVH is searched;
  // with `from` (the answer for a ball or block containing c and all points that matter), the
  // reference is the nearest of its faces to c and only they are tested. ref_out receives the
  // reference face. Replaces `out` with the survivors, measured from c. Returns false (out
  // then undefined) when more than max_candidates faces survive, or when d_ref(c) ≤ 1.5 r and
  // r exceeds 4 mean edge lengths (the plain bound would keep too many faces): the caller
  // then splits the ball, uses the enclosing list, or queries point by point.
  bool block_candidates(const Eigen::Vector3d& c, double r, int ref_face, CandidateList& out,
                        std::size_t max_candidates, const CandidateList* from = nullptr,
                        int* ref_out = nullptr) const;
  // The faces of a list (in its order) as a structure of arrays of their vertices, for the
  // vectorised exact distance; zero-area faces are flagged (measured as their edges).
  struct FaceSoA {
    ScratchVector<double> v[9];                // a, b, c (x, y, z each)
    ScratchVector<unsigned char> degenerate;   // zero-area face
  };
  void gather(const ScratchVector<int>& slots, FaceSoA& out) const;
  // The same for a list (from its own copy of the vertices where it has one).
  void gather(const CandidateList& list, FaceSoA& out) const;
  // The exact minimum over the list (faces: gather(list.slot)) of the squared distance to p
  // (mm²), bitwise the minimum of point_triangle_distance_sq over its faces: faces whose
  // half-space bound ℓ_t(p) is at least the distance of the lowest-bound face + tol (mm,
  // covers rounding) are skipped, the others measured in one vectorised pass (the same
  // arithmetic as the scalar distance). The list must contain a nearest face of p. evaluations
  // (if given) is increased by the number of exact distances computed.
  double nearest_in_list(const Eigen::Vector3d& p, const CandidateList& list, const FaceSoA& faces, double tol,
                         long* evaluations = nullptr) const;
  // The same exact minimum for n ≤ 8 points at once (out[v] for points[v], mm²), bitwise the
  // minimum of point_triangle_distance_sq over the list's faces for each point: the list's first
  // face (its reference) gives each point an upper bound; every face whose half-space bound is
  // below it (+ tol) at some point is measured at all points, vectorised over the points. The
  // list must contain a nearest face of every point. With box = {g, a1, a2, a3} (mm) holding
  // every point (p = g + Σ s_k a_k, |s_k| ≤ 1; e.g. a 2³ group of voxels), the bounds are tested
  // for the box at once, against a linear model of the points' upper bounds (same answer, less work).
  void nearest_in_list8(const Eigen::Vector3d* points, int n, const CandidateList& list, double tol, double* out,
                        long* evaluations = nullptr, const Eigen::Vector3d* box = nullptr) const;
  // Exact squared distance (mm²) from p to the face in tree slot `slot` (the same arithmetic
  // as point_triangle_distance_sq on the mesh's face slot_face(slot)).
  double slot_distance_sq(const Eigen::Vector3d& p, int slot) const;
  int slot_face(int slot) const { return face_ids_[slot]; }
  // Largest |coordinate| of any vertex (mm): scales the floating-point safety margins.
  double coordinate_scale() const { return coord_scale_; }

  std::size_t face_count() const { return face_ids_.size(); }
  std::size_t node_count() const { return nodes_.size(); }

 private:
  struct Node {                  // compact: what nearest-face traversal touches
    Eigen::Vector3d lo, hi;       // box of the node's triangles
    int first = 0, count = 0;     // leaf: triangles [first, first+count); inner: count = 0
    int right = 0;                // inner: right child (left child is this node + 1)
  };
  struct Multipole {              // what the winding number touches
    Eigen::Vector3d centre;       // area-weighted centroid (dipole position)
    Eigen::Vector3d area_normal;  // Σ ½ (b−a)×(c−a): the dipole moment
    Eigen::Matrix3d moment;       // Σ (c_t − centre) ⊗ ½ (b−a)×(c−a): second-order term
    double radius = 0;            // max distance from centre to the node's vertices
  };
  double tri_distance_sq(const Eigen::Vector3d& p, int slot, Eigen::Vector3d* closest = nullptr) const;
  // Exact distance, nearest point and unit direction (c − q)/d of a face seen from c.
  struct Measured {
    int slot = -1;
    double d = 0;
    Eigen::Vector3d q{0, 0, 0}, u{0, 0, 0};
  };
  Measured measure(const Eigen::Vector3d& c, int slot) const;
  // Builds the subtree of faces [first, first + count) into node `index` (nodes_ pre-sized; the
  // children's indices follow from subtree_nodes, so subtrees are built as parallel tasks).
  struct BuildData;
  void build(int index, int first, int count, const BuildData& data, int depth);
  static int subtree_nodes(int count, int leaf_size, int depth);
  // Depth-first traversal from the root: visit(id, node) handles the node (a leaf's faces too)
  // and returns whether to go on into an inner node's children.
  template <class Visit>
  void descend(Visit&& visit) const {
    int stack[128];
    int top = 0;
    stack[top++] = 0;
    while (top > 0) {
      const int id = stack[--top];
      const Node& n = nodes_[id];
      if (!visit(id, n) || n.count > 0) continue;
      stack[top++] = n.right;
      stack[top++] = id + 1;
    }
  }

  std::vector<Node> nodes_;
  std::vector<Multipole> poles_;
  std::vector<Eigen::Vector3d> tri_;   // 3 vertices per triangle, in tree order
  // Slot s's vertices a, b, c as 9 contiguous doubles (x, y, z each).
  const double* row9(int s) const { return tri_[3 * static_cast<std::size_t>(s)].data(); }
  static_assert(sizeof(Eigen::Vector3d) == 3 * sizeof(double), "Vector3d must be 3 packed doubles");
  std::vector<int> face_ids_;          // tree order -> mesh face
  std::vector<unsigned char> degenerate_;   // tree order: zero-area triangle
  bool any_degenerate_ = false;
  std::vector<int> slot_of_face_;      // mesh face -> tree order
  double coord_scale_ = 0;
  double mean_edge_ = 0;               // mean edge length (mm)
};

}  // namespace reg
