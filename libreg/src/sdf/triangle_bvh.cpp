#include "reg/sdf/triangle_bvh.hpp"

#include <Eigen/Geometry>
#include <algorithm>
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

}  // namespace

namespace {
inline bool is_degenerate(const Eigen::Vector3d& a, const Eigen::Vector3d& b, const Eigen::Vector3d& c) {
  const Eigen::Vector3d ab = b - a, ac = c - a;
  const double cross2 = ab.cross(ac).squaredNorm();
  return !(cross2 > 1e-28 * ab.squaredNorm() * ac.squaredNorm()) || cross2 == 0;
}
// Ericson, Real-Time Collision Detection, §5.1.5: Voronoi regions of a non-degenerate triangle.
inline double ericson_sq(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                         const Eigen::Vector3d& c, Eigen::Vector3d* closest) {
  const Eigen::Vector3d ab = b - a, ac = c - a;
  auto result = [&](const Eigen::Vector3d& q) {
    if (closest) *closest = q;
    return (p - q).squaredNorm();
  };
  const Eigen::Vector3d ap = p - a;
  const double d1 = ab.dot(ap), d2 = ac.dot(ap);
  if (d1 <= 0 && d2 <= 0) return result(a);
  const Eigen::Vector3d bp = p - b;
  const double d3 = ab.dot(bp), d4 = ac.dot(bp);
  if (d3 >= 0 && d4 <= d3) return result(b);
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) return result(a + (d1 / (d1 - d3)) * ab);
  const Eigen::Vector3d cp = p - c;
  const double d5 = ab.dot(cp), d6 = ac.dot(cp);
  if (d6 >= 0 && d5 <= d6) return result(c);
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) return result(a + (d2 / (d2 - d6)) * ac);
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0)
    return result(b + ((d4 - d3) / ((d4 - d3) + (d5 - d6))) * (c - b));
  const double denom = 1.0 / (va + vb + vc);
  return result(a + ab * (vb * denom) + ac * (vc * denom));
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

TriangleBvh::TriangleBvh(const TriangleMesh& mesh, int leaf_size) {
  validate_mesh(mesh, "mesh");
  const int n = static_cast<int>(mesh.faces.size());
  face_ids_.resize(n);
  std::iota(face_ids_.begin(), face_ids_.end(), 0);
  std::vector<Eigen::Vector3d> centroids(n);
  for (int f = 0; f < n; ++f) {
    const auto& t = mesh.faces[f];
    centroids[f] = (mesh.vertices[t[0]] + mesh.vertices[t[1]] + mesh.vertices[t[2]]) / 3.0;
  }
  tri_.resize(3 * static_cast<std::size_t>(n));
  // Triangles are copied into tree order after the build has permuted face_ids_.
  nodes_.reserve(2 * static_cast<std::size_t>(n / std::max(1, leaf_size) + 1));
  poles_.reserve(nodes_.capacity());
  // Temporarily store the mesh's vertices per face so build() can compute boxes.
  for (int f = 0; f < n; ++f)
    for (int e = 0; e < 3; ++e) tri_[3 * f + e] = mesh.vertices[mesh.faces[f][e]];
  std::vector<Eigen::Vector3d> by_face = tri_;
  build(0, n, std::max(1, leaf_size), centroids, 0);
  slot_of_face_.resize(n);
  degenerate_.resize(n);
  for (int s = 0; s < n; ++s) {
    const int f = face_ids_[s];
    slot_of_face_[f] = s;
    for (int e = 0; e < 3; ++e) tri_[3 * s + e] = by_face[3 * f + e];
    degenerate_[s] = is_degenerate(tri_[3 * s], tri_[3 * s + 1], tri_[3 * s + 2]);
  }
  for (const Eigen::Vector3d& v : mesh.vertices) coord_scale_ = std::max(coord_scale_, v.cwiseAbs().maxCoeff());
  planes_.assign(16 * static_cast<std::size_t>(n), 0.0);   // degenerate faces: bound 0
  for (int s = 0; s < n; ++s) {
    if (degenerate_[s]) continue;
    const Eigen::Vector3d* t = &tri_[3 * static_cast<std::size_t>(s)];
    const Eigen::Vector3d nrm = (t[1] - t[0]).cross(t[2] - t[0]).normalized();
    double* dst = &planes_[16 * static_cast<std::size_t>(s)];
    dst[0] = nrm.x();
    dst[1] = nrm.y();
    dst[2] = nrm.z();
    dst[3] = -nrm.dot(t[0]);
    for (int e = 0; e < 3; ++e) {
      const Eigen::Vector3d m = (t[(e + 1) % 3] - t[e]).cross(nrm).normalized();   // outward, in the plane
      dst[4 + 4 * e] = m.x();
      dst[5 + 4 * e] = m.y();
      dst[6 + 4 * e] = m.z();
      dst[7 + 4 * e] = -m.dot(t[e]);
    }
  }
}

int TriangleBvh::build(int first, int count, int leaf_size, std::vector<Eigen::Vector3d>& centroids, int depth) {
  const int index = static_cast<int>(nodes_.size());
  nodes_.emplace_back();
  poles_.emplace_back();
  Node node;
  Multipole pole;
  node.lo = Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity());
  node.hi = -node.lo;
  Eigen::Vector3d clo = node.lo, chi = node.hi;
  Eigen::Vector3d weighted = Eigen::Vector3d::Zero();
  double area_sum = 0;
  pole.area_normal.setZero();
  for (int s = first; s < first + count; ++s) {
    const int f = face_ids_[s];
    const Eigen::Vector3d& a = tri_[3 * f];
    const Eigen::Vector3d& b = tri_[3 * f + 1];
    const Eigen::Vector3d& c = tri_[3 * f + 2];
    node.lo = node.lo.cwiseMin(a).cwiseMin(b).cwiseMin(c);
    node.hi = node.hi.cwiseMax(a).cwiseMax(b).cwiseMax(c);
    clo = clo.cwiseMin(centroids[f]);
    chi = chi.cwiseMax(centroids[f]);
    const Eigen::Vector3d an = 0.5 * (b - a).cross(c - a);
    const double area = an.norm();
    pole.area_normal += an;
    weighted += area * centroids[f];
    area_sum += area;
  }
  pole.centre = area_sum > 0 ? Eigen::Vector3d(weighted / area_sum) : Eigen::Vector3d(0.5 * (node.lo + node.hi));
  pole.moment.setZero();
  for (int s = first; s < first + count; ++s) {
    const int f = face_ids_[s];
    for (int e = 0; e < 3; ++e) pole.radius = std::max(pole.radius, (tri_[3 * f + e] - pole.centre).norm());
    const Eigen::Vector3d an = 0.5 * (tri_[3 * f + 1] - tri_[3 * f]).cross(tri_[3 * f + 2] - tri_[3 * f]);
    pole.moment += (centroids[f] - pole.centre) * an.transpose();
  }
  poles_[index] = pole;
  if (count <= leaf_size || depth > 60) {
    node.first = first;
    node.count = count;
    nodes_[index] = node;
    return index;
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
  nodes_[index] = node;
  build(first, mid - first, leaf_size, centroids, depth + 1);
  const int right = build(mid, first + count - mid, leaf_size, centroids, depth + 1);
  nodes_[index].right = right;
  return index;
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


void TriangleBvh::CandidateList::bounds(const Eigen::Vector3d& p, std::vector<double>& out) const {
  const std::size_t K = slot.size();
  out.resize(K);
  const double px = p.x(), py = p.y(), pz = p.z();
  const double* A = a.data();
  const double* X = ux.data();
  const double* Y = uy.data();
  const double* Z = uz.data();
  double* L = out.data();
#pragma omp simd
  for (std::size_t t = 0; t < K; ++t) L[t] = A[t] + X[t] * px + Y[t] * py + Z[t] * pz;
}

void TriangleBvh::load_bounds(const CandidateList& list, ListBounds& out) const {
  const std::size_t K = list.size();
  out.slot = list.slot;
  for (int k = 0; k < 20; ++k) out.c[k].resize(K);
  for (std::size_t t = 0; t < K; ++t) {
    const double* src = &planes_[16 * static_cast<std::size_t>(list.slot[t])];
    for (int k = 0; k < 16; ++k) out.c[k][t] = src[k];
  }
  std::copy(list.ux.begin(), list.ux.end(), out.c[16].begin());
  std::copy(list.uy.begin(), list.uy.end(), out.c[17].begin());
  std::copy(list.uz.begin(), list.uz.end(), out.c[18].begin());
  std::copy(list.a.begin(), list.a.end(), out.c[19].begin());
  out.lb2.resize(K);
}

double TriangleBvh::nearest_in_list(const Eigen::Vector3d& p, ListBounds& list, double tol, long* evaluations) const {
  const std::size_t K = list.slot.size();
  if (K == 0) return std::numeric_limits<double>::infinity();
  const double px = p.x(), py = p.y(), pz = p.z();
  const double* C[20];
  for (int k = 0; k < 20; ++k) C[k] = list.c[k].data();
  double* L = list.lb2.data();
#pragma omp simd
  for (std::size_t t = 0; t < K; ++t) {
    const double h = C[0][t] * px + C[1][t] * py + C[2][t] * pz + C[3][t];
    const double s0 = C[4][t] * px + C[5][t] * py + C[6][t] * pz + C[7][t];
    const double s1 = C[8][t] * px + C[9][t] * py + C[10][t] * pz + C[11][t];
    const double s2 = C[12][t] * px + C[13][t] * py + C[14][t] * pz + C[15][t];
    const double s = std::max(std::max(0.0, s0), std::max(s1, s2));
    const double l = std::max(0.0, C[16][t] * px + C[17][t] * py + C[18][t] * pz + C[19][t]);
    L[t] = std::max(h * h + s * s, l * l);
  }
  std::size_t first = 0;
  for (std::size_t t = 1; t < K; ++t)
    if (L[t] < L[first]) first = t;
  double best = tri_distance_sq(p, list.slot[first]);
  double cut = std::sqrt(best) + tol;
  double cut2 = cut * cut;
  long evals = 1;
  for (std::size_t t = 0; t < K; ++t) {
    if (L[t] >= cut2 || t == first) continue;
    const double e = tri_distance_sq(p, list.slot[t]);
    ++evals;
    if (e < best) {
      best = e;
      cut = std::sqrt(best) + tol;
      cut2 = cut * cut;
    }
  }
  if (evaluations) *evaluations += evals;
  return best;
}

bool TriangleBvh::block_candidates(const Eigen::Vector3d& c, double r, int ref_face, CandidateList& out,
                                   std::size_t max_candidates, const CandidateList* from, int* ref_out) const {
  out.clear();
  // Floating-point safety margin (mm): rounding in nearest points and bounds scales with the
  // coordinates; it only ever keeps more faces.
  const double tol0 = 1e-9 * (r + coord_scale_ + c.cwiseAbs().maxCoeff()) + 1e-12;
  // Exact distance, nearest point and unit direction of a face seen from c.
  struct Measured {
    int slot = -1;
    double d = 0;
    Eigen::Vector3d q{0, 0, 0}, u{0, 0, 0};
  };
  auto measure = [&](int s) {
    Measured e;
    e.slot = s;
    e.d = std::sqrt(tri_distance_sq(c, s, &e.q));
    if (e.d > 0) e.u = (c - e.q) / e.d;
    return e;
  };
  Measured ref;
  thread_local std::vector<double> lower;
  if (from) {
    // The nearest of the enclosing list's faces to c (exactly; the bounds skip most).
    const std::size_t K = from->size();
    if (K == 0) return false;
    from->bounds(c, lower);
    std::size_t first = 0;
    for (std::size_t t = 1; t < K; ++t)
      if (lower[t] < lower[first]) first = t;
    // Any face is a valid reference; the one with the lowest bound is nearly the nearest.
    ref = measure(from->slot[first]);
  } else {
    ref = measure(slot_of_face_[ref_face]);
  }
  if (ref_out) *ref_out = face_ids_[ref.slot];
  if (!(ref.d > 1.5 * r)) return false;
  const double d_ref = ref.d;
  const Eigen::Vector3d u_ref = ref.u;
  const double slack = r * r / (2 * (d_ref - r));
  const double tol = tol0 + 1e-9 * d_ref;
  // Excluded when ell − d_ref − r |u − u_ref| − slack > tol (|u − u_ref| ≤ 2).
  auto excluded = [&](double ell, double ux, double uy, double uz) {
    const double x = ell - d_ref - slack - tol;
    if (x <= 0) return false;
    if (x >= 2 * r) return true;
    const double dx = ux - u_ref.x(), dy = uy - u_ref.y(), dz = uz - u_ref.z();
    return x * x > r * r * (dx * dx + dy * dy + dz * dz);
  };
  auto keep = [&](const Measured& e) {
    if (out.size() >= max_candidates) return false;
    out.push(e.slot, e.d, e.u, -e.u.dot(e.q));
    return true;
  };
  if (from) {
    // The enclosing half-spaces first, for the whole list at once (vectorised), then the
    // survivors are measured exactly from c and tested again.
    const std::size_t K = from->size();
    thread_local std::vector<unsigned char> pass;
    pass.resize(K);
    const double base = d_ref + slack + tol, r2 = r * r, two_r = 2 * r;
    const double vx = u_ref.x(), vy = u_ref.y(), vz = u_ref.z();
    const double* L = lower.data();
    const double* X = from->ux.data();
    const double* Y = from->uy.data();
    const double* Z = from->uz.data();
    unsigned char* P = pass.data();
#pragma omp simd
    for (std::size_t t = 0; t < K; ++t) {
      const double x = L[t] - base;
      const double dx = X[t] - vx, dy = Y[t] - vy, dz = Z[t] - vz;
      P[t] = static_cast<unsigned char>(x <= 0 || (x < two_r && x * x <= r2 * (dx * dx + dy * dy + dz * dz)));
    }
    for (std::size_t t = 0; t < K; ++t) {
      const int s = from->slot[t];
      if (s == ref.slot) {
        if (!keep(ref)) return false;
        continue;
      }
      if (!P[t]) continue;   // excluded by the enclosing half-space
      const Measured e = measure(s);
      if (e.d > 0 && excluded(e.d, e.u.x(), e.u.y(), e.u.z())) continue;   // exact distance at c
      if (!keep(e)) return false;
    }
    return true;
  }
  int stack[128];
  int top = 0;
  stack[top++] = 0;
  while (top > 0) {
    const int id = stack[--top];
    const Node& n = nodes_[id];
    const Eigen::Vector3d v = c - c.cwiseMax(n.lo).cwiseMin(n.hi);
    const double dv = v.norm();
    if (dv > 0 && excluded(dv, v.x() / dv, v.y() / dv, v.z() / dv)) continue;
    if (n.count > 0) {
      for (int s = n.first; s < n.first + n.count; ++s) {
        if (s == ref.slot) {
          if (!keep(ref)) return false;
          continue;
        }
        const Measured e = measure(s);
        if (e.d > 0 && excluded(e.d, e.u.x(), e.u.y(), e.u.z())) continue;
        if (!keep(e)) return false;
      }
      continue;
    }
    stack[top++] = n.right;
    stack[top++] = id + 1;
  }
  return true;
}

double TriangleBvh::winding_number(const Eigen::Vector3d& p, double beta) const {
  double omega = 0;
  int stack[128];
  int top = 0;
  stack[top++] = 0;
  while (top > 0) {
    const int id = stack[--top];
    const Node& n = nodes_[id];
    const Multipole& pole = poles_[id];
    if (beta > 0) {
      const Eigen::Vector3d r = pole.centre - p;
      const double dist = r.norm();
      if (dist > beta * pole.radius) {
        // ∫ n·∇(1/|x−p|) expanded about the centre: dipole + first-gradient terms.
        const double r2 = dist * dist, r3 = r2 * dist;
        omega += pole.area_normal.dot(r) / r3 + pole.moment.trace() / r3 - 3.0 * r.dot(pole.moment * r) / (r3 * r2);
        continue;
      }
    }
    if (n.count > 0) {
      for (int s = n.first; s < n.first + n.count; ++s)
        omega += triangle_solid_angle(p, tri_[3 * s], tri_[3 * s + 1], tri_[3 * s + 2]);
      continue;
    }
    stack[top++] = n.right;
    stack[top++] = id + 1;
  }
  return omega / (4.0 * kPi);
}

}  // namespace reg
