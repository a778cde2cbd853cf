// No floating-point contraction in this file: the vectorised distance loops must give the scalar
// results bit for bit, and the AVX-512 clones below would otherwise fuse multiply-adds.
#pragma GCC optimize("fp-contract=off")
#include "reg/sdf/triangle_bvh.hpp"

#include <Eigen/Geometry>
#include <Eigen/LU>
#include <algorithm>
#include <bit>
#include <cstdint>
#include <cmath>
#include <numeric>

#include "reg/core/error.hpp"

namespace reg {

namespace {

double point_segment_distance_sq(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                                 Eigen::Vector3d* closest) {
  const Eigen::Vector3d ab = b - a;
  const double len2 = ab.squaredNorm();
  double t = len2 > 0 ? (p - a).dot(ab) / len2 : 0.0;
  t = std::clamp(t, 0.0, 1.0);
  const Eigen::Vector3d q = a + t * ab;
  if (closest) *closest = q;
  return (p - q).squaredNorm();
}

// Squared distance from p to the box [lo, hi] (0 inside).
inline double box_distance_sq(const Eigen::Vector3d& p, const Eigen::Vector3d& lo, const Eigen::Vector3d& hi) {
  double d = 0;
  for (int k = 0; k < 3; ++k) {
    const double e = std::max({lo[k] - p[k], 0.0, p[k] - hi[k]});
    d += e * e;
  }
  return d;
}

constexpr double kPi = 3.14159265358979323846;

// The vectorised loops are also compiled for AVX-512F and AVX2 and picked at run time (x86-64).
// No FMA (fp-contract=off above): the same IEEE operations as the default build, bit for bit.
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
#define REG_SIMD_CLONES __attribute__((target_clones("avx512f", "avx2", "default")))
#else
#define REG_SIMD_CLONES
#endif

}  // namespace

namespace {
// m ? a : b as a bit select (no branch; vectorises; exact).
__attribute__((always_inline)) inline double sel(bool m, double a, double b) {
  const std::uint64_t k = -static_cast<std::uint64_t>(m);
  return std::bit_cast<double>((std::bit_cast<std::uint64_t>(a) & k) | (std::bit_cast<std::uint64_t>(b) & ~k));
}
inline bool is_degenerate(const Eigen::Vector3d& a, const Eigen::Vector3d& b, const Eigen::Vector3d& c) {
  const Eigen::Vector3d ab = b - a, ac = c - a;
  const double cross2 = ab.cross(ac).squaredNorm();
  return !(cross2 > 1e-28 * ab.squaredNorm() * ac.squaredNorm()) || cross2 == 0;
}
// Ericson, Real-Time Collision Detection, §5.1.5: Voronoi regions of a non-degenerate triangle,
// written without branches (every region's candidate is formed, the first matching region in
// Ericson's order is selected) so that the same function, inlined into a vectorised loop over
// a structure of arrays, gives bitwise the scalar result: only IEEE +, −, ×, ÷ in a fixed
// order, no contraction. The nearest point is q = (P + s E) + w (c − a).
__attribute__((always_inline)) inline double ericson_sq(double px, double py, double pz, double ax, double ay,
                                                        double az, double bx, double by, double bz, double cx,
                                                        double cy, double cz, double& qx, double& qy, double& qz) {
  const double abx = bx - ax, aby = by - ay, abz = bz - az;
  const double acx = cx - ax, acy = cy - ay, acz = cz - az;
  const double apx = px - ax, apy = py - ay, apz = pz - az;
  const double bpx = px - bx, bpy = py - by, bpz = pz - bz;
  const double cpx = px - cx, cpy = py - cy, cpz = pz - cz;
  const double d1 = abx * apx + aby * apy + abz * apz, d2 = acx * apx + acy * apy + acz * apz;
  const double d3 = abx * bpx + aby * bpy + abz * bpz, d4 = acx * bpx + acy * bpy + acz * bpz;
  const double d5 = abx * cpx + aby * cpy + abz * cpz, d6 = acx * cpx + acy * cpy + acz * cpz;
  const double vc = d1 * d4 - d3 * d2, vb = d5 * d2 - d1 * d6, va = d3 * d6 - d5 * d4;
  const double e43 = d4 - d3, e56 = d5 - d6;
  // Regions in Ericson's order: vertex a, vertex b, edge ab, vertex c, edge ac, edge bc, face.
  // Non-short-circuit & and bit selects (sel): no control flow, so the loops vectorise.
  const bool in_a = (d1 <= 0) & (d2 <= 0);
  const bool in_b = !in_a & (d3 >= 0) & (d4 <= d3);
  const bool in_ab = !in_a & !in_b & (vc <= 0) & (d1 >= 0) & (d3 <= 0);
  const bool rest = !in_a & !in_b & !in_ab;
  const bool in_c = rest & (d6 >= 0) & (d5 <= d6);
  const bool in_ac = rest & !in_c & (vb <= 0) & (d2 >= 0) & (d6 <= 0);
  const bool in_bc = rest & !in_c & !in_ac & (va <= 0) & (e43 >= 0) & (e56 >= 0);
  const bool in_face = rest & !in_c & !in_ac & !in_bc;
  const double num = sel(in_ab, d1, sel(in_ac, d2, e43));
  const double den = sel(in_ab, d1 - d3, sel(in_ac, d2 - d6, e43 + e56));
  const double t = num / den;
  const double inv = 1.0 / (va + vb + vc);
  const double s = sel(in_ab | in_ac | in_bc, t, sel(in_face, vb * inv, 0.0));
  const double w = sel(in_face, vc * inv, 0.0);
  const bool at_b = in_b | in_bc;
  const double Px = sel(at_b, bx, sel(in_c, cx, ax)), Py = sel(at_b, by, sel(in_c, cy, ay)),
               Pz = sel(at_b, bz, sel(in_c, cz, az));
  const double Ex = sel(in_ac, acx, sel(in_bc, cx - bx, abx));
  const double Ey = sel(in_ac, acy, sel(in_bc, cy - by, aby));
  const double Ez = sel(in_ac, acz, sel(in_bc, cz - bz, abz));
  qx = (Px + s * Ex) + w * acx;
  qy = (Py + s * Ey) + w * acy;
  qz = (Pz + s * Ez) + w * acz;
  const double dx = px - qx, dy = py - qy, dz = pz - qz;
  return dx * dx + dy * dy + dz * dz;
}
inline double ericson_sq(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                         const Eigen::Vector3d& c, Eigen::Vector3d* closest) {
  double qx, qy, qz;
  const double d2 = ericson_sq(p.x(), p.y(), p.z(), a.x(), a.y(), a.z(), b.x(), b.y(), b.z(), c.x(), c.y(), c.z(), qx, qy, qz);
  if (closest) *closest = Eigen::Vector3d(qx, qy, qz);
  return d2;
}
}  // namespace

double point_triangle_distance_sq(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                                  const Eigen::Vector3d& c, Eigen::Vector3d* closest) {
  if (is_degenerate(a, b, c)) {
    // Zero-area triangle: its point set is the union of its edges.
    Eigen::Vector3d q1, q2, q3;
    const double d1 = point_segment_distance_sq(p, a, b, &q1);
    const double d2 = point_segment_distance_sq(p, b, c, &q2);
    const double d3 = point_segment_distance_sq(p, c, a, &q3);
    if (d1 <= d2 && d1 <= d3) {
      if (closest) *closest = q1;
      return d1;
    }
    if (d2 <= d3) {
      if (closest) *closest = q2;
      return d2;
    }
    if (closest) *closest = q3;
    return d3;
  }
  return ericson_sq(p, a, b, c, closest);
}

double TriangleBvh::tri_distance_sq(const Eigen::Vector3d& p, int s, Eigen::Vector3d* closest) const {
  const Eigen::Vector3d* t = &tri_[3 * static_cast<std::size_t>(s)];
  if (degenerate_[s]) return point_triangle_distance_sq(p, t[0], t[1], t[2], closest);
  return ericson_sq(p, t[0], t[1], t[2], closest);
}

double TriangleBvh::slot_distance_sq(const Eigen::Vector3d& p, int slot) const { return tri_distance_sq(p, slot); }

double triangle_solid_angle(const Eigen::Vector3d& p, const Eigen::Vector3d& A, const Eigen::Vector3d& B,
                            const Eigen::Vector3d& C) {
  const Eigen::Vector3d a = A - p, b = B - p, c = C - p;
  const double la = a.norm(), lb = b.norm(), lc = c.norm();
  const double num = a.dot(b.cross(c));
  const double den = la * lb * lc + a.dot(b) * lc + b.dot(c) * la + c.dot(a) * lb;
  if (num == 0 && den <= 0) return 0.0;  // p on the triangle's plane (or a vertex): no solid angle
  return 2.0 * std::atan2(num, den);
}

struct TriangleBvh::BuildData {
  int leaf_size = 4;
  std::vector<Eigen::Vector3d> vertices, centroids, area_normals;   // by mesh face (3 vertices each)
  std::vector<double> areas;
};

int TriangleBvh::subtree_nodes(int count, int leaf_size, int depth) {
  if (count <= leaf_size || depth > 60) return 1;
  const int mid = count / 2;
  return 1 + subtree_nodes(mid, leaf_size, depth + 1) + subtree_nodes(count - mid, leaf_size, depth + 1);
}

TriangleBvh::TriangleBvh(const TriangleMesh& mesh, int leaf_size) {
  validate_mesh(mesh, "mesh");
  const int n = static_cast<int>(mesh.faces.size());
  face_ids_.resize(n);
  std::iota(face_ids_.begin(), face_ids_.end(), 0);
  BuildData data;
  data.leaf_size = std::max(1, leaf_size);
  data.centroids.resize(n);
  data.area_normals.resize(n);
  data.areas.resize(n);
  data.vertices.resize(3 * static_cast<std::size_t>(n));
  // The build reads the vertices per mesh face; the triangles are copied into tree order after
  // it has permuted face_ids_.
  const bool par = n >= 20000;
#pragma omp parallel for schedule(static) if (par)
  for (int f = 0; f < n; ++f) {
    const auto& t = mesh.faces[f];
    const Eigen::Vector3d &a = mesh.vertices[t[0]], &b = mesh.vertices[t[1]], &c = mesh.vertices[t[2]];
    data.vertices[3 * static_cast<std::size_t>(f)] = a;
    data.vertices[3 * static_cast<std::size_t>(f) + 1] = b;
    data.vertices[3 * static_cast<std::size_t>(f) + 2] = c;
    data.centroids[f] = (a + b + c) / 3.0;
    data.area_normals[f] = 0.5 * (b - a).cross(c - a);
    data.areas[f] = data.area_normals[f].norm();
  }
  const std::size_t nodes = static_cast<std::size_t>(subtree_nodes(n, data.leaf_size, 0));
  nodes_.resize(nodes);
  poles_.resize(nodes);
#pragma omp parallel if (par)
#pragma omp single
  build(0, 0, n, data, 0);
  tri_.resize(3 * static_cast<std::size_t>(n));
  slot_of_face_.resize(n);
  degenerate_.resize(n);
  double edge_sum = 0;
#pragma omp parallel for schedule(static) if (par)
  for (int s = 0; s < n; ++s) {
    const int f = face_ids_[s];
    slot_of_face_[f] = s;
    for (int e = 0; e < 3; ++e) tri_[3 * s + e] = data.vertices[3 * static_cast<std::size_t>(f) + e];
    degenerate_[s] = is_degenerate(tri_[3 * s], tri_[3 * s + 1], tri_[3 * s + 2]);
  }
  any_degenerate_ = std::find(degenerate_.begin(), degenerate_.end(), 1) != degenerate_.end();
  // The mean edge length in face order (a fixed summation order, whatever the threads).
  for (int s = 0; s < n; ++s)
    for (int e = 0; e < 3; ++e) edge_sum += (tri_[3 * s + (e + 1) % 3] - tri_[3 * s + e]).norm() / (3.0 * n);
  mean_edge_ = edge_sum;
  for (const Eigen::Vector3d& v : mesh.vertices) coord_scale_ = std::max(coord_scale_, v.cwiseAbs().maxCoeff());
}

void TriangleBvh::build(int index, int first, int count, const BuildData& data, int depth) {
  Node node;
  Multipole pole;
  node.lo = Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity());
  node.hi = -node.lo;
  Eigen::Vector3d clo = node.lo, chi = node.hi;
  Eigen::Vector3d weighted = Eigen::Vector3d::Zero();
  double area_sum = 0;
  pole.area_normal.setZero();
  const auto& centroids = data.centroids;
  for (int s = first; s < first + count; ++s) {
    const int f = face_ids_[s];
    const Eigen::Vector3d& a = data.vertices[3 * static_cast<std::size_t>(f)];
    const Eigen::Vector3d& b = data.vertices[3 * static_cast<std::size_t>(f) + 1];
    const Eigen::Vector3d& c = data.vertices[3 * static_cast<std::size_t>(f) + 2];
    node.lo = node.lo.cwiseMin(a).cwiseMin(b).cwiseMin(c);
    node.hi = node.hi.cwiseMax(a).cwiseMax(b).cwiseMax(c);
    clo = clo.cwiseMin(centroids[f]);
    chi = chi.cwiseMax(centroids[f]);
    pole.area_normal += data.area_normals[f];
    weighted += data.areas[f] * centroids[f];
    area_sum += data.areas[f];
  }
  pole.centre = area_sum > 0 ? Eigen::Vector3d(weighted / area_sum) : Eigen::Vector3d(0.5 * (node.lo + node.hi));
  pole.moment.setZero();
  for (int s = first; s < first + count; ++s) {
    const int f = face_ids_[s];
    for (int e = 0; e < 3; ++e)
      pole.radius = std::max(pole.radius, (data.vertices[3 * static_cast<std::size_t>(f) + e] - pole.centre).norm());
    pole.moment += (centroids[f] - pole.centre) * data.area_normals[f].transpose();
  }
  poles_[index] = pole;
  if (count <= data.leaf_size || depth > 60) {
    node.first = first;
    node.count = count;
    nodes_[index] = node;
    return;
  }
  int axis = 0;
  const Eigen::Vector3d extent = chi - clo;
  if (extent[1] > extent[axis]) axis = 1;
  if (extent[2] > extent[axis]) axis = 2;
  const int mid = first + count / 2;
  std::nth_element(face_ids_.begin() + first, face_ids_.begin() + mid, face_ids_.begin() + first + count,
                   [&](int x, int y) {
                     if (centroids[x][axis] != centroids[y][axis]) return centroids[x][axis] < centroids[y][axis];
                     return x < y;
                   });
  const int right = index + 1 + subtree_nodes(mid - first, data.leaf_size, depth + 1);
  node.right = right;
  nodes_[index] = node;
  // Disjoint ranges of face_ids_ and of the node arrays: the subtrees build independently.
#pragma omp task if (count > 8192) default(shared) firstprivate(index, first, mid, depth)
  build(index + 1, first, mid - first, data, depth + 1);
#pragma omp task if (count > 8192) default(shared) firstprivate(right, mid, first, count, depth)
  build(right, mid, first + count - mid, data, depth + 1);
#pragma omp taskwait
}

TriangleBvh::Nearest TriangleBvh::nearest(const Eigen::Vector3d& p, int hint_face) const {
  Nearest best;
  if (hint_face >= 0 && hint_face < static_cast<int>(slot_of_face_.size())) {
    const int s = slot_of_face_[hint_face];
    best.distance_sq = tri_distance_sq(p, s);
    best.face = hint_face;
  }
  struct Entry {
    int node;
    double d2;
  };
  Entry stack[128];
  int top = 0;
  stack[top++] = {0, box_distance_sq(p, nodes_[0].lo, nodes_[0].hi)};
  while (top > 0) {
    const Entry e = stack[--top];
    if (e.d2 >= best.distance_sq) continue;
    const Node& n = nodes_[e.node];
    if (n.count > 0) {
      for (int s = n.first; s < n.first + n.count; ++s) {
        const double d2 = tri_distance_sq(p, s);
        if (d2 < best.distance_sq) {
          best.distance_sq = d2;
          best.face = face_ids_[s];
        }
      }
      continue;
    }
    const int l = e.node + 1, r = n.right;
    const double dl = box_distance_sq(p, nodes_[l].lo, nodes_[l].hi);
    const double dr = box_distance_sq(p, nodes_[r].lo, nodes_[r].hi);
    // Push the farther child first so the nearer one is searched first.
    if (dl <= dr) {
      if (dr < best.distance_sq) stack[top++] = {r, dr};
      if (dl < best.distance_sq) stack[top++] = {l, dl};
    } else {
      if (dl < best.distance_sq) stack[top++] = {l, dl};
      if (dr < best.distance_sq) stack[top++] = {r, dr};
    }
  }
  return best;
}


namespace {
// L[t] = A[t] + (X, Y, Z)[t]·p; returns min_t L[t].
REG_SIMD_CLONES double half_space_bounds(const Eigen::Vector3d& p, const double* A, const double* X, const double* Y,
                                         const double* Z, std::size_t K, double* L) {
  const double px = p.x(), py = p.y(), pz = p.z();
  double lo = std::numeric_limits<double>::infinity();
#pragma omp simd reduction(min : lo)
  for (std::size_t t = 0; t < K; ++t) {
    L[t] = A[t] + X[t] * px + Y[t] * py + Z[t] * pz;
    lo = L[t] < lo ? L[t] : lo;
  }
  return lo;
}
}  // namespace

std::size_t TriangleBvh::CandidateList::bounds(const Eigen::Vector3d& p, ScratchVector<double>& out) const {
  const std::size_t K = slot.size();
  out.resize(K);
  const double lo = half_space_bounds(p, a.data(), ux.data(), uy.data(), uz.data(), K, out.data());
  std::size_t first = 0;
  while (first + 1 < K && !(out[first] <= lo)) ++first;
  return first;
}

void TriangleBvh::gather(const ScratchVector<int>& slots, FaceSoA& out) const {
  const std::size_t K = slots.size();
  for (auto& v : out.v) v.resize(K);
  out.degenerate.resize(K);
  for (std::size_t t = 0; t < K; ++t) {
    const int s = slots[t];
    const double* src = row9(s);
    for (int k = 0; k < 9; ++k) out.v[k][t] = src[k];
    out.degenerate[t] = degenerate_[s];
  }
}

namespace {
// Rows of 9 doubles (a, b, c) into a structure of arrays.
void gather_rows(const double* const* rows, std::size_t K, TriangleBvh::FaceSoA& out) {
  for (auto& v : out.v) v.resize(K);
  for (std::size_t t = 0; t < K; ++t)
    for (int k = 0; k < 9; ++k) out.v[k][t] = rows[t][k];
}
}  // namespace

void TriangleBvh::gather(const CandidateList& list, FaceSoA& out) const {
  const std::size_t K = list.size();
  if (list.v9.size() != 9 * K) {
    gather(list.slot, out);
    return;
  }
  for (auto& v : out.v) v.resize(K);
  out.degenerate.resize(K);
  for (std::size_t t = 0; t < K; ++t) {
    for (int k = 0; k < 9; ++k) out.v[k][t] = list.v9[9 * t + k];
    out.degenerate[t] = degenerate_[list.slot[t]];
  }
}

namespace {
// Exact squared distances (and nearest points) from p to K faces stored as structure of arrays
// (v[0..8] = a, b, c), vectorised.
REG_SIMD_CLONES void soa_distances(const Eigen::Vector3d& p, const double* const* v, std::size_t K, double* D, double* QX, double* QY,
                   double* QZ) {
  const double px = p.x(), py = p.y(), pz = p.z();
  const double *AX = v[0], *AY = v[1], *AZ = v[2], *BX = v[3], *BY = v[4], *BZ = v[5], *CX = v[6], *CY = v[7], *CZ = v[8];
#pragma omp simd
  for (std::size_t t = 0; t < K; ++t)
    D[t] = ericson_sq(px, py, pz, AX[t], AY[t], AZ[t], BX[t], BY[t], BZ[t], CX[t], CY[t], CZ[t], QX[t], QY[t], QZ[t]);
}
REG_SIMD_CLONES double soa_min_distance(const Eigen::Vector3d& p, const double* const* v, std::size_t K) {
  const double px = p.x(), py = p.y(), pz = p.z();
  const double *AX = v[0], *AY = v[1], *AZ = v[2], *BX = v[3], *BY = v[4], *BZ = v[5], *CX = v[6], *CY = v[7], *CZ = v[8];
  double best = std::numeric_limits<double>::infinity();
#pragma omp simd reduction(min : best)
  for (std::size_t t = 0; t < K; ++t) {
    double qx, qy, qz;
    const double d2 = ericson_sq(px, py, pz, AX[t], AY[t], AZ[t], BX[t], BY[t], BZ[t], CX[t], CY[t], CZ[t], qx, qy, qz);
    best = d2 < best ? d2 : best;
  }
  return best;
}
// The exclusion test of block_candidates for a ball (c, r) and its reference face (distance
// d_ref, direction u_ref): a face with half-space bound ell and direction u at c is kept unless
// ell − d_ref − 2r > tol or, where the gradient bound applies, ell − d_ref − r |u − u_ref| −
// slack > tol (base = d_ref + slack + tol, +inf without it).
struct BallTest {
  double plain, base, r2, vx, vy, vz;
  bool kept(double ell, double ux, double uy, double uz) const {
    const double x = ell - base;
    const double dx = ux - vx, dy = uy - vy, dz = uz - vz;
    return (ell <= plain) & ((x <= 0) | (x * x <= r2 * (dx * dx + dy * dy + dz * dz)));
  }
};
// P[t] = kept by the enclosing list's half-space (bound L[t], direction (X, Y, Z)[t]) and not the reference.
REG_SIMD_CLONES void pretest(const BallTest& b, const double* L, const double* X, const double* Y, const double* Z,
                             const int* S, int ref_slot, std::size_t K, unsigned char* P) {
#pragma omp simd
  for (std::size_t t = 0; t < K; ++t) P[t] = static_cast<unsigned char>(b.kept(L[t], X[t], Y[t], Z[t]) & (S[t] != ref_slot));
}
// From squared distances D and nearest points Q seen from c: D becomes the distance, U the unit
// direction, A the half-space offset, P the exact test.
REG_SIMD_CLONES void measured_test(const BallTest& b, const Eigen::Vector3d& c, std::size_t K, double* D,
                                   const double* QX, const double* QY, const double* QZ, double* UX, double* UY,
                                   double* UZ, double* A, unsigned char* P) {
  const double cx = c.x(), cy = c.y(), cz = c.z();
  // std::sqrt may set errno (control flow): a loop of its own, the rest vectorises.
  for (std::size_t t = 0; t < K; ++t) D[t] = std::sqrt(D[t]);
#pragma omp simd
  for (std::size_t t = 0; t < K; ++t) {
    const double d = D[t];
    const double inv = sel(d > 0, 1.0 / d, 0.0);
    const double ux = (cx - QX[t]) * inv, uy = (cy - QY[t]) * inv, uz = (cz - QZ[t]) * inv;
    UX[t] = ux;
    UY[t] = uy;
    UZ[t] = uz;
    A[t] = -(ux * QX[t] + uy * QY[t] + uz * QZ[t]);
    P[t] = static_cast<unsigned char>((d <= 0) | b.kept(d, ux, uy, uz));
  }
}
}  // namespace

namespace {
// Squared distances from 8 points (X, Y, Z) to the non-degenerate faces rows[0..n) (9 doubles
// each), minimum into B: the loop over the points vectorises (one face in all lanes).
REG_SIMD_CLONES void min_distances8(const double* X, const double* Y, const double* Z, const double* const* rows,
                                    std::size_t n, double* B) {
  double b[8];
  for (int v = 0; v < 8; ++v) b[v] = B[v];
  for (std::size_t e = 0; e < n; ++e) {
    const double* f = rows[e];
    const double ax = f[0], ay = f[1], az = f[2], bx = f[3], by = f[4], bz = f[5], cx = f[6], cy = f[7], cz = f[8];
#pragma omp simd
    for (int v = 0; v < 8; ++v) {
      double qx, qy, qz;
      const double d = ericson_sq(X[v], Y[v], Z[v], ax, ay, az, bx, by, bz, cx, cy, cz, qx, qy, qz);
      b[v] = sel(d < b[v], d, b[v]);
    }
  }
  for (int v = 0; v < 8; ++v) B[v] = b[v];
}
// P[t] = some point v has ℓ_t(p_v) = A[t] + (X, Y, Z)[t]·p_v below cut[v].
REG_SIMD_CLONES void needed8(const double* X, const double* Y, const double* Z, const double* cut, const double* A,
                             const double* UX, const double* UY, const double* UZ, std::size_t K, unsigned char* P) {
#pragma omp simd
  for (std::size_t t = 0; t < K; ++t) {
    bool need = false;
    for (int v = 0; v < 8; ++v) need |= A[t] + UX[t] * X[v] + UY[t] * Y[v] + UZ[t] * Z[v] < cut[v];
    P[t] = static_cast<unsigned char>(need);
  }
}
// The same for points inside the box g + Σ s_k a_k, |s_k| ≤ 1 (G = g; H = a1, a2, a3, 9
// doubles), given a linear model of their cuts, cut_v ≤ C + Σ_k β_k s_vk (F = C, W = β): with
// α_k = u_t·a_k, ℓ_t(p_v) = ℓ_t(g) + Σ_k s_vk α_k < cut_v for some v implies
// ℓ_t(g) − Σ_k |β_k − α_k| < C, which is tested instead (about half the work).
REG_SIMD_CLONES void needed_box(const double* G, const double* H, const double* W, double F, const double* A,
                                const double* UX, const double* UY, const double* UZ, std::size_t K, unsigned char* P) {
  const double gx = G[0], gy = G[1], gz = G[2];
#pragma omp simd
  for (std::size_t t = 0; t < K; ++t) {
    const double ell = A[t] + UX[t] * gx + UY[t] * gy + UZ[t] * gz;
    const double s1 = std::abs(W[0] - (UX[t] * H[0] + UY[t] * H[1] + UZ[t] * H[2]));
    const double s2 = std::abs(W[1] - (UX[t] * H[3] + UY[t] * H[4] + UZ[t] * H[5]));
    const double s3 = std::abs(W[2] - (UX[t] * H[6] + UY[t] * H[7] + UZ[t] * H[8]));
    P[t] = static_cast<unsigned char>(ell - ((s1 + s2) + s3) < F);
  }
}
}  // namespace

void TriangleBvh::nearest_in_list8(const Eigen::Vector3d* points, int n, const CandidateList& list, double tol,
                                   double* out, long* evaluations, const Eigen::Vector3d* box) const {
  if (n <= 0) return;
  const std::size_t K = list.size();
  if (K == 0) {
    for (int v = 0; v < n; ++v) out[v] = std::numeric_limits<double>::infinity();
    return;
  }
  alignas(64) double X[8], Y[8], Z[8], B[8], cut[8];
  for (int v = 0; v < 8; ++v) {
    const Eigen::Vector3d& p = points[std::min(v, n - 1)];   // unused lanes repeat the last point
    X[v] = p.x();
    Y[v] = p.y();
    Z[v] = p.z();
    B[v] = std::numeric_limits<double>::infinity();
  }
  const bool own_rows = list.v9.size() == 9 * K;
  auto row_of = [&](std::size_t t) {
    return own_rows ? &list.v9[9 * t] : row9(list.slot[t]);
  };
  thread_local ScratchVector<const double*> rows;
  thread_local ScratchVector<unsigned char> need;
  // Upper bound: the face with the lowest half-space bound at the points' centre.
  thread_local ScratchVector<double> lower;
  Eigen::Vector3d g = Eigen::Vector3d::Zero();
  for (int v = 0; v < n; ++v) g += points[v];
  g /= n;
  if (box) g = box[0];
  const std::size_t first = list.bounds(g, lower);
  if (degenerate_[list.slot[first]]) {
    for (int v = 0; v < 8; ++v) B[v] = tri_distance_sq(Eigen::Vector3d(X[v], Y[v], Z[v]), list.slot[first]);
  } else {
    const double* r0 = row_of(first);
    min_distances8(X, Y, Z, &r0, 1, B);
  }
  for (int v = 0; v < 8; ++v) cut[v] = std::sqrt(B[v]) + tol;
  // Faces whose half-space bound is below the cut at some point; the others cannot be nearer.
  need.resize(K);
  if (box) {
    // The points' box coordinates s_v (p_v = g + Σ s_vk a_k) and a least-squares linear model of
    // their cuts, made an upper bound by its largest misfit (any model is valid).
    Eigen::Matrix3d M;
    for (int k = 0; k < 3; ++k) M.col(k) = box[1 + k];
    const Eigen::Matrix3d Minv = M.inverse();
    double S[8][3], C = 0, W[3] = {0, 0, 0};
    for (int v = 0; v < 8; ++v) {
      const Eigen::Vector3d sv = Minv * (Eigen::Vector3d(X[v], Y[v], Z[v]) - g);
      for (int k = 0; k < 3; ++k) {
        S[v][k] = sv[k];
        W[k] += cut[v] * sv[k] / 8;
      }
      C += cut[v] / 8;
    }
    double E = -std::numeric_limits<double>::infinity();
    for (int v = 0; v < 8; ++v) E = std::max(E, cut[v] - (C + W[0] * S[v][0] + W[1] * S[v][1] + W[2] * S[v][2]));
    const double F = C + E + tol;   // tol covers the rounding of the rearranged bounds
    const double G[3] = {g.x(), g.y(), g.z()};
    double H[9];
    for (int k = 0; k < 3; ++k)
      for (int d = 0; d < 3; ++d) H[3 * k + d] = box[1 + k][d];
    needed_box(G, H, W, F, list.a.data(), list.ux.data(), list.uy.data(), list.uz.data(), K, need.data());
  } else {
    needed8(X, Y, Z, cut, list.a.data(), list.ux.data(), list.uy.data(), list.uz.data(), K, need.data());
  }
  rows.resize(K);
  std::size_t m = 0, measured = 1;
  need[first] = 0;
  if (!any_degenerate_) {   // branch-free compaction
    for (std::size_t t = 0; t < K; ++t) {
      rows[m] = row_of(t);
      m += need[t];
    }
    measured += m;
  } else {
    for (std::size_t t = 0; t < K; ++t) {
      if (!need[t]) continue;
      ++measured;
      if (degenerate_[list.slot[t]]) {
        for (int v = 0; v < 8; ++v)
          B[v] = std::min(B[v], tri_distance_sq(Eigen::Vector3d(X[v], Y[v], Z[v]), list.slot[t]));
        continue;
      }
      rows[m++] = row_of(t);
    }
  }
  min_distances8(X, Y, Z, rows.data(), m, B);
  for (int v = 0; v < n; ++v) out[v] = B[v];
  if (evaluations) *evaluations += static_cast<long>(measured) * n;
}

double TriangleBvh::nearest_in_list(const Eigen::Vector3d& p, const CandidateList& list, const FaceSoA& faces,
                                    double tol, long* evaluations) const {
  const std::size_t K = list.size();
  if (K == 0) return std::numeric_limits<double>::infinity();
  thread_local ScratchVector<double> lower;
  thread_local ScratchVector<int> pick;
  thread_local FaceSoA near;
  const std::size_t first = list.bounds(p, lower);
  double best = tri_distance_sq(p, list.slot[first]);
  const double cut = std::sqrt(best) + tol;
  // The faces whose half-space bound does not exclude them, gathered for one vectorised pass.
  pick.resize(K);
  std::size_t n = 0;
  for (std::size_t t = 0; t < K; ++t) {
    pick[n] = static_cast<int>(t);
    n += lower[t] < cut;
  }
  for (auto& v : near.v) v.resize(n);
  std::size_t m = 0;
  for (std::size_t e = 0; e < n; ++e) {
    const std::size_t t = static_cast<std::size_t>(pick[e]);
    if (t == first) continue;
    if (faces.degenerate[t]) {
      best = std::min(best, tri_distance_sq(p, list.slot[t]));
      continue;
    }
    for (int k = 0; k < 9; ++k) near.v[k][m] = faces.v[k][t];
    ++m;
  }
  if (evaluations) *evaluations += static_cast<long>(n + (n == 0));
  const double* v[9];
  for (int k = 0; k < 9; ++k) v[k] = near.v[k].data();
  return std::min(best, soa_min_distance(p, v, m));
}

TriangleBvh::Measured TriangleBvh::measure(const Eigen::Vector3d& c, int s) const {
  Measured e;
  e.slot = s;
  e.d = std::sqrt(tri_distance_sq(c, s, &e.q));
  if (e.d > 0) e.u = (c - e.q) / e.d;
  return e;
}

bool TriangleBvh::block_candidates(const Eigen::Vector3d& c, double r, int ref_face, CandidateList& out,
                                   std::size_t max_candidates, const CandidateList* from, int* ref_out) const {
  out.clear();
  // Floating-point safety margin (mm): rounding in nearest points and bounds scales with the
  // coordinates; it only ever keeps more faces.
  const double tol0 = 1e-9 * (r + coord_scale_ + c.cwiseAbs().maxCoeff()) + 1e-12;
  Measured ref;
  thread_local ScratchVector<double> lower;
  // Vertex rows (9 doubles) of the faces: the enclosing list's copies (in cache) or the tree's.
  const bool rows_from_list = from && from->v9.size() == 9 * from->size();
  auto row_of = [&](std::size_t t, int s) {
    return rows_from_list ? &from->v9[9 * t] : row9(s);
  };
  const double* ref_row = nullptr;
  if (from) {
    // The enclosing list's face with the lowest bound at c: nearly the nearest (any face is a
    // valid reference).
    if (from->size() == 0) return false;
    const std::size_t first = from->bounds(c, lower);
    ref = measure(c, from->slot[first]);
    ref_row = row_of(first, ref.slot);
  } else {
    ref = measure(c, slot_of_face_[ref_face]);
    ref_row = row_of(0, ref.slot);
  }
  if (ref_out) *ref_out = face_ids_[ref.slot];
  const double d_ref = ref.d;
  const double vx = ref.u.x(), vy = ref.u.y(), vz = ref.u.z();
  // The gradient-aware bound needs the ball well away from the reference face; without it the
  // test below reduces to ell > plain (base = +inf).
  const bool gradient = d_ref > 1.5 * r;
  // Without it, a ball much larger than the faces would collect too many of them: the caller
  // does better splitting it.
  if (!gradient && r > 4 * mean_edge_) return false;
  const double tol = tol0 + 1e-9 * d_ref;
  const double plain = d_ref + 2 * r + tol, r2 = r * r;
  const double base = gradient ? d_ref + r * r / (2 * (d_ref - r)) + tol : std::numeric_limits<double>::infinity();
  const BallTest test{plain, base, r2, vx, vy, vz};
  // Candidates that pass the cheap test are measured exactly from c, in one batch.
  thread_local ScratchVector<int> pending;
  thread_local ScratchVector<const double*> rows;
  thread_local ScratchVector<unsigned char> pass;
  if (from) {
    // The enclosing half-spaces first, for the whole list at once (vectorised).
    const std::size_t K = from->size();
    pass.resize(K);
    pending.resize(K);
    rows.resize(K);
    const int* S = from->slot.data();
    const unsigned char* P = pass.data();
    pretest(test, lower.data(), from->ux.data(), from->uy.data(), from->uz.data(), S, ref.slot, K, pass.data());
    std::size_t n = 0;
    for (std::size_t t = 0; t < K; ++t) {
      pending[n] = S[t];
      rows[n] = row_of(t, S[t]);
      n += P[t];
    }
    pending.resize(n);
    rows.resize(n);
  } else {
    pending.clear();
    rows.clear();
    descend([&](int, const Node& n) {
      const Eigen::Vector3d v = c - c.cwiseMax(n.lo).cwiseMin(n.hi);
      const double dv = v.norm();
      if (dv > 0 && !test.kept(dv, v.x() / dv, v.y() / dv, v.z() / dv)) return false;
      for (int s = n.first; s < n.first + n.count; ++s)   // leaves only
        if (s != ref.slot) {
          pending.push_back(s);
          rows.push_back(row_of(0, s));
        }
      return true;
    });
  }
  // Exact distances, nearest points and directions of the pending faces from c (vectorised;
  // zero-area faces are measured one by one), then the exact test.
  thread_local FaceSoA faces;
  thread_local ScratchVector<double> buf;
  const std::size_t K = pending.size();
  gather_rows(rows.data(), K, faces);
  buf.resize(8 * K);
  double *D = buf.data(), *QX = D + K, *QY = QX + K, *QZ = QY + K, *UX = QZ + K, *UY = UX + K, *UZ = UY + K, *A = UZ + K;
  const double* v[9];
  for (int k = 0; k < 9; ++k) v[k] = faces.v[k].data();
  soa_distances(c, v, K, D, QX, QY, QZ);
  for (std::size_t t = 0; t < K && any_degenerate_; ++t)
    if (degenerate_[pending[t]]) {
      Eigen::Vector3d q;
      D[t] = tri_distance_sq(c, pending[t], &q);
      QX[t] = q.x();
      QY[t] = q.y();
      QZ[t] = q.z();
    }
  pass.resize(K);
  const unsigned char* P = pass.data();
  measured_test(test, c, K, D, QX, QY, QZ, UX, UY, UZ, A, pass.data());
  out.push(ref.slot, ref.d, ref.u, -ref.u.dot(ref.q));
  out.v9.assign(ref_row, ref_row + 9);
  std::size_t n = 1;
  for (std::size_t t = 0; t < K; ++t) n += P[t];
  if (n > max_candidates) return false;
  out.resize(n + 1);   // the branch-free compaction below writes one entry past the last kept
  std::size_t m = 1;
  double max_d = out.max_d;
  for (std::size_t t = 0; t < K; ++t) {
    out.slot[m] = pending[t];
    out.a[m] = A[t];
    out.ux[m] = UX[t];
    out.uy[m] = UY[t];
    out.uz[m] = UZ[t];
    max_d = P[t] ? std::max(max_d, D[t]) : max_d;
    m += P[t];
  }
  out.resize(n);
  out.max_d = max_d;
  out.v9.resize(9 * n);
  double* dst = out.v9.data() + 9;
  for (std::size_t t = 0; t < K; ++t)
    if (P[t]) {
      std::copy(rows[t], rows[t] + 9, dst);
      dst += 9;
    }
  return true;
}

double TriangleBvh::winding_number(const Eigen::Vector3d& p, double beta) const {
  double omega = 0;
  descend([&](int id, const Node& n) {
    const Multipole& pole = poles_[id];
    if (beta > 0) {
      const Eigen::Vector3d r = pole.centre - p;
      const double dist = r.norm();
      if (dist > beta * pole.radius) {
        // ∫ n·∇(1/|x−p|) expanded about the centre: dipole + first-gradient terms.
        const double r2 = dist * dist, r3 = r2 * dist;
        omega += pole.area_normal.dot(r) / r3 + pole.moment.trace() / r3 - 3.0 * r.dot(pole.moment * r) / (r3 * r2);
        return false;
      }
    }
    for (int s = n.first; s < n.first + n.count; ++s)   // leaves only
      omega += triangle_solid_angle(p, tri_[3 * s], tri_[3 * s + 1], tri_[3 * s + 2]);
    return true;
  });
  return omega / (4.0 * kPi);
}

}  // namespace reg
