// Distance fields, voxelisation, mask EDT, isosurfaces and learning grids (reg/sdf).
#include <gtest/gtest.h>
#include <omp.h>

#include <Eigen/Geometry>
#include <cmath>
#include <random>

#include "reg/core/error.hpp"
#include "reg/sdf/isosurface.hpp"
#include "reg/sdf/learning_grid.hpp"
#include "reg/sdf/mask_sdf.hpp"
#include "reg/sdf/mesh_sdf.hpp"
#include "reg/sdf/shapes.hpp"
#include "reg/sdf/triangle_bvh.hpp"

using namespace reg;
using Eigen::Vector3d;

namespace {

constexpr double kPi = 3.14159265358979323846;

// Independent reference: project onto the plane, test barycentric inclusion, else the
// nearest of the three edges.
double ref_segment(const Vector3d& p, const Vector3d& a, const Vector3d& b) {
  const Vector3d ab = b - a;
  const double l2 = ab.squaredNorm();
  const double t = l2 > 0 ? std::clamp((p - a).dot(ab) / l2, 0.0, 1.0) : 0.0;
  return (p - (a + t * ab)).norm();
}
double ref_triangle(const Vector3d& p, const Vector3d& a, const Vector3d& b, const Vector3d& c) {
  const Vector3d n = (b - a).cross(c - a);
  const double edges = std::min({ref_segment(p, a, b), ref_segment(p, b, c), ref_segment(p, c, a)});
  if (n.norm() < 1e-14 * (b - a).norm() * (c - a).norm() || n.norm() == 0) return edges;
  const Vector3d u = n.normalized();
  const Vector3d q = p - u.dot(p - a) * u;
  const double wa = (b - q).cross(c - q).dot(u), wb = (c - q).cross(a - q).dot(u), wc = (a - q).cross(b - q).dot(u);
  if (wa >= 0 && wb >= 0 && wc >= 0) return std::abs(u.dot(p - a));
  return edges;
}
double ref_distance(const TriangleMesh& m, const Vector3d& p) {
  double d = 1e300;
  for (const auto& f : m.faces) d = std::min(d, ref_triangle(p, m.vertices[f[0]], m.vertices[f[1]], m.vertices[f[2]]));
  return d;
}
// Exact generalised winding number (Σ solid angles / 4π), written independently.
double ref_winding(const TriangleMesh& m, const Vector3d& p) {
  double w = 0;
  for (const auto& f : m.faces) {
    const Vector3d a = m.vertices[f[0]] - p, b = m.vertices[f[1]] - p, c = m.vertices[f[2]] - p;
    const double det = a.dot(b.cross(c));
    const double la = a.norm(), lb = b.norm(), lc = c.norm();
    w += 2 * std::atan2(det, la * lb * lc + a.dot(b) * lc + b.dot(c) * la + c.dot(a) * lb);
  }
  return w / (4 * kPi);
}

Geometry cube_grid(int n, double spacing, const Vector3d& origin) {
  Geometry g;
  g.size = {n, n, n};
  g.spacing.setConstant(spacing);
  g.origin = origin;
  return g;
}

// Compares a field against the brute-force distance (and, where signed, the sign of the exact
// winding number thresholded at 0.5 where |w − 0.5| > margin). Returns the max |error|.
double check_field(const TriangleMesh& mesh, const ImageF& f, bool is_signed, double wind_margin = 0.05,
                   int* sign_checked = nullptr, int stride = 1) {
  double err = 0;
  int checked = 0;
  const Geometry& g = f.geometry;
  long n = 0;
  for (int k = 0; k < g.size[2]; ++k)
    for (int j = 0; j < g.size[1]; ++j)
      for (int i = 0; i < g.size[0]; ++i) {
        if (n++ % stride != 0) continue;
        const Vector3d p = g.voxel_world(i, j, k);
        const double d = ref_distance(mesh, p);
        const double v = f.at(i, j, k);
        err = std::max(err, std::abs(std::abs(v) - d));
        if (is_signed && d > 1e-6) {
          const double w = ref_winding(mesh, p);
          if (std::abs(w - 0.5) > wind_margin) {
            EXPECT_EQ(v < 0, w > 0.5) << "voxel " << i << "," << j << "," << k << " w=" << w << " v=" << v;
            ++checked;
          }
        }
      }
  if (sign_checked) *sign_checked = checked;
  return err;
}

double box_sdf(const Vector3d& p, const Vector3d& lo, const Vector3d& hi) {
  const Vector3d c = 0.5 * (lo + hi), h = 0.5 * (hi - lo);
  const Vector3d q = (p - c).cwiseAbs() - h;
  return q.cwiseMax(0.0).norm() + std::min(q.maxCoeff(), 0.0);
}

}  // namespace

TEST(PointTriangle, MatchesIndependentReferenceIncludingDegenerate) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-2, 2);
  auto rv = [&] { return Vector3d(u(rng), u(rng), u(rng)); };
  double err = 0;
  for (int t = 0; t < 3000; ++t) {
    Vector3d a = rv(), b = rv(), c = rv();
    if (t % 10 == 0) c = a + 0.3 * (b - a);  // collinear
    if (t % 10 == 1) b = a;                   // repeated vertex
    if (t % 10 == 2) b = c = a;               // a point
    const Vector3d p = rv();
    Vector3d q;
    const double d2 = point_triangle_distance_sq(p, a, b, c, &q);
    ASSERT_TRUE(std::isfinite(d2));
    err = std::max(err, std::abs(std::sqrt(d2) - ref_triangle(p, a, b, c)));
    EXPECT_NEAR((p - q).squaredNorm(), d2, 1e-12);
  }
  EXPECT_LT(err, 1e-12);
}

// The vectorised distance over a candidate list is the scalar point–triangle distance, bit for
// bit: a soup of random triangles (some degenerate) and points on and near their Voronoi
// boundaries (vertices, edge lines, planes), each list entry measured in a vector lane.
TEST(PointTriangle, VectorisedListMinimumIsBitwiseScalar) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-3, 3);
  auto rv = [&] { return Vector3d(u(rng), u(rng), u(rng)); };
  TriangleMesh soup;
  for (int t = 0; t < 40; ++t) {
    const Vector3d a = rv(), b = rv();
    Vector3d c = rv();
    if (t % 13 == 0) c = a + 0.4 * (b - a);   // degenerate
    const int v0 = static_cast<int>(soup.vertices.size());
    soup.vertices.insert(soup.vertices.end(), {a, b, c});
    soup.faces.push_back({v0, v0 + 1, v0 + 2});
  }
  const TriangleBvh bvh(soup, 2);
  const int n = static_cast<int>(soup.faces.size());
  int mismatches = 0;
  for (int trial = 0; trial < 4000; ++trial) {
    // A random subset of faces (at least 9 so that vector lanes are used) ...
    TriangleBvh::CandidateList list;
    for (int s = 0; s < n; ++s)
      if (list.size() < 9 || rng() % 3 == 0) list.push(s, 0, Vector3d::Zero(), -1e300 + s);   // bounds never exclude
    // ... and a point: random, or on a vertex / an edge / a face's plane of a listed face.
    const int f = bvh.slot_face(list.slot[rng() % list.size()]);
    const Vector3d& a = soup.vertices[soup.faces[f][0]];
    const Vector3d& b = soup.vertices[soup.faces[f][1]];
    const Vector3d& c = soup.vertices[soup.faces[f][2]];
    Vector3d p = rv();
    switch (trial % 4) {
      case 1: p = a + 1e-3 * rv(); break;
      case 2: p = a + 0.37 * (b - a) + (b - a).cross(c - a).normalized() * u(rng); break;
      case 3: p = p - (p - a).dot((b - a).cross(c - a).normalized()) * (b - a).cross(c - a).normalized(); break;
      default: break;
    }
    TriangleBvh::FaceSoA faces;
    bvh.gather(list.slot, faces);
    double brute = std::numeric_limits<double>::infinity();
    for (const int s : list.slot) {
      const auto& t = soup.faces[bvh.slot_face(s)];
      brute = std::min(brute, point_triangle_distance_sq(p, soup.vertices[t[0]], soup.vertices[t[1]], soup.vertices[t[2]]));
    }
    mismatches += bvh.nearest_in_list(p, list, faces, 1e-9) != brute;
  }
  EXPECT_EQ(mismatches, 0);
}

// The 8-point list minimum (voxel groups), with and without the box test, is the brute-force
// minimum over the list bit for bit, for points at a block's corners near the faces.
TEST(PointTriangle, EightPointListMinimumIsBitwiseScalar) {
  const TriangleMesh m = make_torus(4, 1.5, 40, 16);
  const TriangleBvh bvh(m);
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-6, 6);
  int mismatches = 0, lanes = 0;
  for (int trial = 0; trial < 300; ++trial) {
    // A 2³ box (random orientation and spacing) and its list, proven for its bounding ball.
    const Vector3d g(u(rng), u(rng), 0.3 * u(rng));
    const Eigen::Matrix3d R = Eigen::AngleAxisd(u(rng), Vector3d(u(rng), u(rng), 1).normalized()).toRotationMatrix();
    const Vector3d h(0.1 + 0.05 * std::abs(u(rng)), 0.2, 0.15 + 0.05 * std::abs(u(rng)));
    Vector3d box[4] = {g, h[0] * R.col(0), h[1] * R.col(1), h[2] * R.col(2)};
    TriangleBvh::CandidateList list;
    const double r = (box[1] + box[2] + box[3]).norm() * (1 + 1e-12);
    ASSERT_TRUE(bvh.block_candidates(g, r, bvh.nearest(g).face, list, 100000));
    // 1 to 8 of the box's corners (partial groups at a grid's edge).
    const int n = 1 + trial % 8;
    Vector3d pts[8];
    for (int v = 0; v < n; ++v)
      pts[v] = g + ((v & 1) ? 1 : -1) * box[1] + ((v & 2) ? 1 : -1) * box[2] + ((v & 4) ? 1 : -1) * box[3];
    double a[8], b[8];
    bvh.nearest_in_list8(pts, n, list, 1e-9, a);
    bvh.nearest_in_list8(pts, n, list, 1e-9, b, nullptr, box);
    for (int v = 0; v < n; ++v) {
      double brute = std::numeric_limits<double>::infinity();
      for (const auto& t : m.faces)
        brute = std::min(brute, point_triangle_distance_sq(pts[v], m.vertices[t[0]], m.vertices[t[1]], m.vertices[t[2]]));
      mismatches += (a[v] != brute) + (b[v] != brute);
      ++lanes;
    }
  }
  EXPECT_EQ(lanes, 37 * 36 + 10);   // Σ (1 + trial % 8) over 300 trials
  EXPECT_EQ(mismatches, 0);
}

TEST(Shapes, ClosedAndOutward) {
  for (const TriangleMesh& m : {make_icosphere(3, 2), make_box(Vector3d(0, 0, 0), Vector3d(1, 2, 3)),
                                make_torus(3, 1, 24, 12)}) {
    const MeshTopology t = analyse_topology(m);
    EXPECT_TRUE(t.closed_manifold());
    EXPECT_EQ(t.inconsistent_edges, 0u);
    EXPECT_GT(m.signed_volume(), 0);
    EXPECT_TRUE(is_closed_cycle(m));
  }
  EXPECT_NEAR(make_box(Vector3d(0, 0, 0), Vector3d(1, 2, 3)).signed_volume(), 6.0, 1e-12);
  EXPECT_EQ(analyse_topology(make_torus(3, 1, 24, 12)).euler_characteristic, 0);
  EXPECT_EQ(analyse_topology(make_hemisphere(3, 6, 16)).boundary_edges, 16u);
}

TEST(Bvh, NearestAndWindingMatchBruteForce) {
  const TriangleMesh m = make_torus(4, 1.5, 40, 20);
  const TriangleBvh bvh(m);
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-7, 7);
  int hint = -1;
  for (int t = 0; t < 400; ++t) {
    const Vector3d p(u(rng), u(rng), 0.4 * u(rng));
    const TriangleBvh::Nearest n = bvh.nearest(p, hint);
    hint = (t % 3 == 0) ? -1 : n.face;
    EXPECT_NEAR(std::sqrt(n.distance_sq), ref_distance(m, p), 1e-12);
    const double w = ref_winding(m, p);
    EXPECT_NEAR(bvh.winding_number(p, 0.0), w, 1e-10);
    if (std::sqrt(n.distance_sq) > 0.2) {
      EXPECT_NEAR(bvh.winding_number(p, 2.0), w, 0.02);
    }
  }
}

TEST(MeshSdf, IcosphereExactAndSigned) {
  const TriangleMesh m = make_icosphere(6.0, 2, Vector3d(0.3, -0.2, 0.1));
  const Geometry g = cube_grid(16, 0.95, Vector3d(-7.1, -7.3, -6.9));
  const MeshSdfResult r = MeshDistanceField().run(m, g);
  int checked = 0;
  EXPECT_LE(check_field(m, r.distance, true, 0.05, &checked), 1e-4);
  EXPECT_GT(checked, 3500);
  EXPECT_TRUE(r.report.details["closed_cycle"].get<bool>());
  EXPECT_LT(r.report.details["winding_evaluations"].get<long>(), 200);
  // The faceted sphere lies within [r cos(max half-angle), r] of the centre.
  const Vector3d c(0.3, -0.2, 0.1);
  for (int k = 0; k < 16; k += 3)
    for (int i = 0; i < 16; i += 3) {
      const double analytic = (g.voxel_world(i, 8, k) - c).norm() - 6.0;
      EXPECT_NEAR(r.distance.at(i, 8, k), analytic, 0.35);
    }
}

TEST(MeshSdf, BoxMatchesAnalyticAndParityAgrees) {
  const Vector3d lo(-2.3, -1.7, -3.1), hi(2.9, 2.2, 1.4);
  const TriangleMesh m = make_box(lo, hi);
  Geometry g;
  g.size = {17, 14, 12};
  g.spacing = Vector3d(0.684, 0.684, 2.5);
  g.origin = Vector3d(-5, -4.5, -12);
  const ImageF w = MeshDistanceField().run(m, g).distance;
  MeshSdfParams pp;
  pp.sign = SignMethod::Parity;
  const ImageF p = MeshDistanceField(pp).run(m, g).distance;
  double err = 0;
  for (int k = 0; k < g.size[2]; ++k)
    for (int j = 0; j < g.size[1]; ++j)
      for (int i = 0; i < g.size[0]; ++i) {
        const double a = box_sdf(g.voxel_world(i, j, k), lo, hi);
        err = std::max({err, std::abs(w.at(i, j, k) - a), std::abs(p.at(i, j, k) - a)});
      }
  EXPECT_LE(err, 1e-4);
}

TEST(MeshSdf, GridAlignedCubeWithVerticesOnVoxelCentres) {
  // Faces, edges and vertices lie exactly on grid rows: the hard case for ray parity.
  const Vector3d lo(2, 2, 2), hi(8, 8, 8);
  const TriangleMesh m = make_box(lo, hi);
  const Geometry g = cube_grid(11, 1.0, Vector3d(0, 0, 0));
  for (SignMethod s : {SignMethod::Winding, SignMethod::Parity}) {
    MeshSdfParams p;
    p.sign = s;
    const ImageF f = MeshDistanceField(p).run(m, g).distance;
    for (int k = 0; k < 11; ++k)
      for (int j = 0; j < 11; ++j)
        for (int i = 0; i < 11; ++i)
          ASSERT_NEAR(f.at(i, j, k), box_sdf(g.voxel_world(i, j, k), lo, hi), 1e-6)
              << to_string(s) << " at " << i << "," << j << "," << k;
  }
}

TEST(MeshSdf, TorusExactAndSigned) {
  const TriangleMesh m = make_torus(5, 2, 24, 12);
  Geometry g;
  g.size = {16, 16, 8};
  g.spacing = Vector3d(0.95, 0.95, 1.1);
  g.origin = Vector3d(-7.1, -7.1, -3.85);
  for (SignMethod s : {SignMethod::Winding, SignMethod::Parity}) {
    MeshSdfParams p;
    p.sign = s;
    EXPECT_LE(check_field(m, MeshDistanceField(p).run(m, g).distance, true), 1e-4);
  }
}

// Radius 4 mm spheres with a 0.1 mm gap on a 1 mm grid: one voxel plane runs through the gap.
// Faceted spheres, placed so that their extreme vertices are exactly 0.1 mm apart.
namespace {
std::pair<TriangleMesh, Geometry> two_spheres_a_tenth_apart() {
  double ext = 0;
  for (const auto& v : make_icosphere(4, 3).vertices) ext = std::max(ext, v.x());
  TriangleMesh m = make_icosphere(4, 3, Vector3d(-ext - 0.05, 0.2, 0.3));
  const TriangleMesh b = make_icosphere(4, 3, Vector3d(ext + 0.05, 0.2, 0.3));
  const int off = static_cast<int>(m.vertices.size());
  m.vertices.insert(m.vertices.end(), b.vertices.begin(), b.vertices.end());
  for (const auto& f : b.faces) m.faces.emplace_back(f[0] + off, f[1] + off, f[2] + off);
  Geometry g;
  g.size = {21, 11, 11};
  g.origin = Vector3d(-10, -5, -5);
  return {m, g};
}
}  // namespace

TEST(MeshSdf, TwoSpheresPointOneMillimetreApart) {
  const auto [m, g] = two_spheres_a_tenth_apart();
  for (SignMethod s : {SignMethod::Winding, SignMethod::Parity}) {
    MeshSdfParams p;
    p.sign = s;
    const ImageF f = MeshDistanceField(p).run(m, g).distance;
    int checked = 0;
    EXPECT_LE(check_field(m, f, true, 0.05, &checked, 3), 1e-4);
    EXPECT_GT(checked, 700);
    EXPECT_GT(f.at(10, 5, 5), 0);  // the voxel in the gap is outside both
    EXPECT_LT(f.at(10, 5, 5), 0.1);
  }
}

TEST(MeshSdf, MeshWithHoleDuplicatedFacesAndSelfIntersection) {
  const TriangleMesh sphere = make_icosphere(5, 2);
  const Geometry g = cube_grid(13, 1.0, Vector3d(-6, -6, -6));
  // A hole: drop 12 faces near the north pole.
  TriangleMesh holed = sphere;
  holed.faces.clear();
  int dropped = 0;
  for (const auto& f : sphere.faces) {
    const Vector3d c = (sphere.vertices[f[0]] + sphere.vertices[f[1]] + sphere.vertices[f[2]]) / 3;
    if (c.z() > 4.6 && dropped < 6) {
      ++dropped;
      continue;
    }
    holed.faces.push_back(f);
  }
  ASSERT_GT(dropped, 3);
  EXPECT_FALSE(is_closed_cycle(holed));
  const MeshSdfResult rh = MeshDistanceField().run(holed, g);
  EXPECT_LE(check_field(holed, rh.distance, true, 0.05), 1e-4);
  EXPECT_LT(rh.distance.at(6, 6, 6), 0);  // the centre stays inside despite the hole
  MeshSdfParams parity;
  parity.sign = SignMethod::Parity;
  EXPECT_THROW(MeshDistanceField(parity).run(holed, g), Error);

  // Duplicated faces: the field is that of the sphere wherever w is well defined.
  TriangleMesh dup = sphere;
  for (std::size_t f = 0; f < sphere.faces.size(); f += 7) dup.faces.push_back(sphere.faces[f]);
  const ImageF plain = MeshDistanceField().run(sphere, g).distance;
  const ImageF fd = MeshDistanceField().run(dup, g).distance;
  EXPECT_LE(check_field(dup, fd, true, 0.05), 1e-4);
  int same = 0;
  for (std::size_t v = 0; v < plain.voxels.size(); ++v) same += plain.voxels[v] == fd.voxels[v];
  EXPECT_GT(same, static_cast<int>(plain.voxels.size()) - 20);

  // Self-intersecting: two overlapping spheres in one mesh (w = 2 in the overlap).
  TriangleMesh two = make_icosphere(4, 2, Vector3d(-1.5, 0, 0));
  const TriangleMesh other = make_icosphere(4, 2, Vector3d(1.5, 0, 0));
  const int off = static_cast<int>(two.vertices.size());
  two.vertices.insert(two.vertices.end(), other.vertices.begin(), other.vertices.end());
  for (const auto& f : other.faces) two.faces.emplace_back(f[0] + off, f[1] + off, f[2] + off);
  const ImageF fs = MeshDistanceField().run(two, g).distance;
  EXPECT_LE(check_field(two, fs, true, 0.05), 1e-4);
  EXPECT_LT(fs.at(6, 6, 6), 0);
}

// On closed cycles the sign is propagated between voxels joined by surface-free segments and w
// is evaluated once per set: the signs must be those of w at every voxel (winding_everywhere),
// on the robustness cases: a grid-aligned cube, two spheres 0.1 mm apart, overlapping spheres
// in one mesh (self-intersecting, w = 2 inside both) and a torus on an oblique grid.
TEST(MeshSdf, SignPropagationMatchesWindingEverywhere) {
  std::vector<std::pair<TriangleMesh, Geometry>> cases;
  cases.emplace_back(make_box(Vector3d(2, 2, 2), Vector3d(8, 8, 8)), cube_grid(11, 1.0, Vector3d(0, 0, 0)));
  cases.push_back(two_spheres_a_tenth_apart());
  {
    TriangleMesh two = make_icosphere(4, 2, Vector3d(-1.5, 0, 0));
    const TriangleMesh other = make_icosphere(4, 2, Vector3d(1.5, 0, 0));
    const int off = static_cast<int>(two.vertices.size());
    two.vertices.insert(two.vertices.end(), other.vertices.begin(), other.vertices.end());
    for (const auto& f : other.faces) two.faces.emplace_back(f[0] + off, f[1] + off, f[2] + off);
    cases.emplace_back(two, cube_grid(13, 1.0, Vector3d(-6, -6, -6)));
  }
  {
    Geometry g = cube_grid(34, 0.4, Vector3d(-6.5, -6.8, -6.1));
    g.direction = Eigen::AngleAxisd(0.4, Vector3d(1, 2, 3).normalized()).toRotationMatrix();
    cases.emplace_back(make_torus(4, 1.5, 30, 14), g);
  }
  for (const auto& [mesh, grid] : cases) {
    ASSERT_TRUE(is_closed_cycle(mesh));
    MeshSdfParams every;
    every.winding_everywhere = true;
    const MeshSdfResult a = MeshDistanceField().run(mesh, grid);
    const MeshSdfResult b = MeshDistanceField(every).run(mesh, grid);
    EXPECT_LT(a.report.details["winding_evaluations"].get<long>(), static_cast<long>(grid.voxel_count() / 4));
    EXPECT_EQ(b.report.details["winding_evaluations"].get<long>(), static_cast<long>(grid.voxel_count()));
    int inside = 0;
    for (const float v : b.distance.voxels) inside += v < 0;
    EXPECT_GT(inside, 20);
    EXPECT_EQ(a.distance.voxels, b.distance.voxels);   // same distances and the same signs
  }
}

TEST(MeshSdf, OpenHemisphereUnsignedOnAnisotropicGrid) {
  const TriangleMesh m = make_hemisphere(8, 6, 20, Vector3d(0.1, 0.2, -1));
  Geometry g;
  g.size = {30, 30, 8};
  g.spacing = Vector3d(0.684, 0.684, 2.5);
  g.origin = Vector3d(-10, -10, -8);
  MeshSdfParams p;
  p.sign = SignMethod::None;
  const ImageF f = MeshDistanceField(p).run(m, g).distance;
  EXPECT_LE(check_field(m, f, false, 0.05, nullptr, 2), 1e-4);
  for (float v : f.voxels) EXPECT_GE(v, 0.0f);
}

TEST(MeshSdf, ObliqueGridAndThreadCountIndependence) {
  // 34³ voxels: large enough for the parallel code paths.
  const TriangleMesh m = make_torus(4, 1.5, 30, 14);
  Geometry g = cube_grid(34, 0.4, Vector3d(-6.5, -6.8, -6.1));
  g.direction = Eigen::AngleAxisd(0.4, Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  const int threads = omp_get_max_threads();
  omp_set_num_threads(1);
  const ImageF a = MeshDistanceField().run(m, g).distance;
  MeshSdfParams pp;
  pp.sign = SignMethod::Parity;
  const ImageF pa = MeshDistanceField(pp).run(m, g).distance;
  omp_set_num_threads(3);
  const ImageF b = MeshDistanceField().run(m, g).distance;
  const ImageF pb = MeshDistanceField(pp).run(m, g).distance;
  omp_set_num_threads(threads);
  EXPECT_EQ(a.voxels, b.voxels);
  EXPECT_EQ(pa.voxels, pb.voxels);
  EXPECT_EQ(a.voxels, pa.voxels);
  EXPECT_LE(check_field(m, a, true, 0.05, nullptr, 11), 1e-4);
}

TEST(MeshSdf, Extremes) {
  const Geometry g = cube_grid(8, 1.0, Vector3d(0, 0, 0));
  EXPECT_THROW(MeshDistanceField().run(TriangleMesh{}, g), Error);
  TriangleMesh bad = make_box(Vector3d(1, 1, 1), Vector3d(2, 2, 2));
  bad.faces[0][1] = 99;
  EXPECT_THROW(MeshDistanceField().run(bad, g), Error);
  bad = make_box(Vector3d(1, 1, 1), Vector3d(2, 2, 2));
  bad.vertices[0].x() = std::nan("");
  EXPECT_THROW(MeshDistanceField().run(bad, g), Error);
  Geometry empty = g;
  empty.size = {0, 8, 8};
  EXPECT_THROW(MeshDistanceField().run(make_box(Vector3d(1, 1, 1), Vector3d(2, 2, 2)), empty), Error);

  // A single triangle: exact unsigned distance; signed by winding, everything is outside.
  TriangleMesh tri;
  tri.vertices = {Vector3d(1.2, 1.1, 3.5), Vector3d(6.3, 1.4, 3.5), Vector3d(2.1, 5.9, 4.2)};
  tri.faces = {Eigen::Vector3i(0, 1, 2)};
  const MeshSdfResult rt = MeshDistanceField().run(tri, g);
  EXPECT_LE(check_field(tri, rt.distance, false), 1e-5);
  for (float v : rt.distance.voxels) EXPECT_GE(v, 0.0f);
  MeshSdfParams parity;
  parity.sign = SignMethod::Parity;
  EXPECT_THROW(MeshDistanceField(parity).run(tri, g), Error);

  // Degenerate faces (zero area, repeated vertices) change nothing.
  TriangleMesh deg = make_icosphere(2.5, 2, Vector3d(3.5, 3.5, 3.5));
  const ImageF plain = MeshDistanceField().run(deg, g).distance;
  const Eigen::Vector3i f0 = deg.faces[0];
  deg.faces.emplace_back(f0[0], f0[0], f0[1]);   // repeated vertex
  deg.vertices.push_back(0.5 * (deg.vertices[f0[1]] + deg.vertices[f0[2]]));
  deg.faces.emplace_back(f0[1], f0[2], static_cast<int>(deg.vertices.size()) - 1);   // zero area on an edge
  const ImageF fd = MeshDistanceField().run(deg, g).distance;
  EXPECT_LE(check_field(deg, fd, true), 1e-5);
  for (std::size_t v = 0; v < plain.voxels.size(); ++v) EXPECT_NEAR(fd.voxels[v], plain.voxels[v], 1e-6);

  // A mesh far outside the grid: large positive distances, exact.
  const TriangleMesh far = make_icosphere(3, 1, Vector3d(1000, -500, 200));
  const ImageF ff = MeshDistanceField().run(far, g).distance;
  EXPECT_LE(check_field(far, ff, false), 2e-3);  // float32 storage of ~1 m distances
  for (float v : ff.voxels) EXPECT_GT(v, 1000.0f);
  MeshSdfParams par;
  par.sign = SignMethod::Parity;
  const ImageF fp = MeshDistanceField(par).run(make_icosphere(3, 1, Vector3d(0, 1e10, -1e10)), g).distance;
  for (float v : fp.voxels) EXPECT_GT(v, 1e10f);
}

TEST(Voxelize, SphereVolumeAndConsistency) {
  const TriangleMesh m = make_icosphere(6, 3, Vector3d(0.2, 0.1, -0.1));
  const Geometry g = cube_grid(18, 0.8, Vector3d(-7, -7, -7));
  const VoxelizeResult v = voxelize_mesh(m, g);
  const ImageF sdf = MeshDistanceField().run(m, g).distance;
  long count = 0;
  for (std::size_t i = 0; i < v.mask.voxels.size(); ++i) {
    EXPECT_EQ(v.mask.voxels[i] != 0, sdf.voxels[i] <= 0);
    count += v.mask.voxels[i];
  }
  EXPECT_NEAR(count * 0.512, m.signed_volume(), 0.05 * m.signed_volume());
  MeshSdfParams none;
  none.sign = SignMethod::None;
  EXPECT_THROW(voxelize_mesh(m, g, none), Error);
}

namespace {
// Brute-force cell distance, same per-axis costs and summation order as the library.
ImageF brute_mask_sdf(const Mask& m) {
  const Geometry& g = m.geometry;
  ImageF out(g);
  auto cost = [](int n, double h) { return n == 0 ? 0.0 : ((std::abs(n) - 0.5) * h) * ((std::abs(n) - 0.5) * h); };
  for (int k = 0; k < g.size[2]; ++k)
    for (int j = 0; j < g.size[1]; ++j)
      for (int i = 0; i < g.size[0]; ++i) {
        const bool in = m.at(i, j, k) != 0;
        double best = std::numeric_limits<double>::infinity();
        for (int c = 0; c < g.size[2]; ++c)
          for (int b = 0; b < g.size[1]; ++b)
            for (int a = 0; a < g.size[0]; ++a)
              if ((m.at(a, b, c) != 0) != in)
                best = std::min(best, (cost(i - a, g.spacing[0]) + cost(j - b, g.spacing[1])) + cost(k - c, g.spacing[2]));
        out.at(i, j, k) = static_cast<float>(in ? -std::sqrt(best) : std::sqrt(best));
      }
  return out;
}
}  // namespace

TEST(MaskSdf, MatchesBruteForceExactlyOn16Cubed) {
  // The 32³ case is tests/integration/sdf_exact_test.cpp.
  Geometry g = cube_grid(16, 1.0, Vector3d(0, 0, 0));
  g.spacing = Vector3d(0.684, 0.9, 2.5);
  Mask m(g);
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(0, 15);
  // A union of random balls (in index space) and a few isolated voxels.
  std::vector<Vector3d> c(6);
  for (auto& x : c) x = Vector3d(u(rng), u(rng), u(rng));
  for (int k = 0; k < 16; ++k)
    for (int j = 0; j < 16; ++j)
      for (int i = 0; i < 16; ++i) {
        bool in = false;
        for (const auto& x : c) in |= (Vector3d(i, j, k) - x).norm() < 3;
        m.at(i, j, k) = in;
      }
  m.at(1, 14, 2) = 1;
  m.at(14, 1, 13) = 1;
  const ImageF fast = mask_sdf(m).distance;
  const ImageF brute = brute_mask_sdf(m);
  int differ = 0;
  for (std::size_t v = 0; v < fast.voxels.size(); ++v) differ += fast.voxels[v] != brute.voxels[v];
  EXPECT_EQ(differ, 0);
  const int threads = omp_get_max_threads();
  omp_set_num_threads(1);
  const ImageF one = mask_sdf(m).distance;
  omp_set_num_threads(threads);
  EXPECT_EQ(one.voxels, fast.voxels);
}

TEST(MaskSdf, ZeroLevelHalfwayBetweenCentres) {
  // A slab i ≤ 4 inside on 12 voxels of 2 mm: boundary at index 4.5.
  Geometry g;
  g.size = {12, 3, 3};
  g.spacing = Vector3d(2.0, 1.0, 1.0);
  Mask m(g);
  for (int k = 0; k < 3; ++k)
    for (int j = 0; j < 3; ++j)
      for (int i = 0; i <= 4; ++i) m.at(i, j, k) = 1;
  const ImageF f = mask_sdf(m).distance;
  for (int i = 0; i < 12; ++i) EXPECT_DOUBLE_EQ(f.at(i, 1, 1), (i - 4.5) * 2.0) << i;
}

TEST(MaskSdf, Extremes) {
  const Geometry g = cube_grid(9, 1.0, Vector3d(0, 0, 0));
  Mask none(g);
  EXPECT_THROW(mask_sdf(none), Error);
  Mask all(g, 1);
  EXPECT_THROW(mask_sdf(all), Error);
  MaskSdfParams border;
  border.border_is_outside = true;
  const ImageF fa = mask_sdf(all, border).distance;
  EXPECT_FLOAT_EQ(fa.at(0, 4, 4), -0.5f);
  EXPECT_FLOAT_EQ(fa.at(4, 4, 4), -4.5f);
  // One-voxel-thick plane: ±h/2 on it, exact distance off it.
  Mask plane(g);
  for (int j = 0; j < 9; ++j)
    for (int i = 0; i < 9; ++i) plane.at(i, j, 3) = 1;
  const ImageF fp = mask_sdf(plane).distance;
  for (int k = 0; k < 9; ++k) EXPECT_FLOAT_EQ(fp.at(2, 5, k), k == 3 ? -0.5f : std::abs(k - 3) - 0.5f);
  // A single voxel and a one-voxel-thick grid (size 1 along z).
  Mask dot(g);
  dot.at(4, 4, 4) = 1;
  const ImageF fd = mask_sdf(dot).distance;
  EXPECT_FLOAT_EQ(fd.at(4, 4, 4), -0.5f);
  EXPECT_FLOAT_EQ(fd.at(6, 4, 4), 1.5f);
  EXPECT_FLOAT_EQ(fd.at(6, 6, 4), static_cast<float>(std::sqrt(2 * 1.5 * 1.5)));
  Geometry flat = g;
  flat.size = {9, 9, 1};
  Mask thin(flat);
  thin.at(2, 2, 0) = 1;
  const ImageF ft = mask_sdf(thin).distance;
  EXPECT_FLOAT_EQ(ft.at(2, 7, 0), 4.5f);
}

TEST(Isosurface, SphereMaskIsClosedManifoldWithEulerTwo) {
  const Geometry g = cube_grid(20, 1.0, Vector3d(-9.5, -9.5, -9.5));
  Mask m(g);
  for (int k = 0; k < 20; ++k)
    for (int j = 0; j < 20; ++j)
      for (int i = 0; i < 20; ++i) m.at(i, j, k) = g.voxel_world(i, j, k).norm() < 6.3;
  for (int smooth : {0, 10}) {
    const IsosurfaceResult r = mask_surface(m, smooth);
    const MeshTopology t = analyse_topology(r.mesh, -1.0);
    EXPECT_TRUE(t.closed_manifold()) << smooth;
    EXPECT_EQ(t.inconsistent_edges, 0u);
    EXPECT_EQ(t.euler_characteristic, 2);
    const double v = r.mesh.signed_volume();
    EXPECT_GT(v, 0);
    EXPECT_NEAR(v, 4.0 / 3.0 * kPi * 6.3 * 6.3 * 6.3, 0.08 * v);
    if (smooth > 0) {
      EXPECT_NEAR(v, r.report.details["volume_before_smoothing_mm3"].get<double>(), 1e-6 * v);
    }
  }
}

TEST(Isosurface, TorusAndBorderAndSdfRoundTrip) {
  // A torus mask touching the grid border: still closed (the border is padded), Euler 0.
  const TriangleMesh torus = make_torus(5, 2.2, 48, 24);
  Geometry g;
  g.size = {16, 16, 6};
  g.spacing = Vector3d(0.9, 0.9, 0.9);
  g.origin = Vector3d(-6.75, -6.75, -2.25);
  const Mask m = voxelize_mesh(torus, g).mask;
  const IsosurfaceResult r = mask_surface(m);
  const MeshTopology t = analyse_topology(r.mesh, -1.0);
  EXPECT_TRUE(t.closed_manifold());
  EXPECT_EQ(t.inconsistent_edges, 0u);
  EXPECT_EQ(t.euler_characteristic, 0);
  // The zero level of the mask SDF, contoured, encloses the same cells.
  const ImageF sdf = mask_sdf(m).distance;
  IsosurfaceParams p;
  const IsosurfaceResult rs = extract_isosurface(sdf, p);
  EXPECT_EQ(analyse_topology(rs.mesh, -1.0).euler_characteristic, 0);
  // Linear interpolation along Kuhn diagonals moves vertices off the cell faces: a few %.
  EXPECT_NEAR(rs.mesh.signed_volume(), r.mesh.signed_volume(), 0.05 * r.mesh.signed_volume());
  // Nothing inside: an empty mesh, reported as such. NaN voxels: an error.
  ImageF zero(g, 1.0f);
  EXPECT_TRUE(extract_isosurface(zero, p).mesh.faces.empty());
  zero.voxels[5] = std::nanf("");
  EXPECT_THROW(extract_isosurface(zero, p), Error);
  // All-true and all-false masks: the padded grid's box (closed, Euler 2), and no surface.
  const IsosurfaceResult full = mask_surface(Mask(g, 1));
  const MeshTopology tf = analyse_topology(full.mesh, -1.0);
  EXPECT_TRUE(tf.closed_manifold());
  EXPECT_EQ(tf.euler_characteristic, 2);
  EXPECT_GT(full.mesh.signed_volume(), 0.9 * 16 * 16 * 6 * 0.729);   // the box, edges cut by the Kuhn diagonals
  EXPECT_LE(full.mesh.signed_volume(), 16 * 16 * 6 * 0.729 * (1 + 1e-9));
  EXPECT_TRUE(mask_surface(Mask(g)).mesh.faces.empty());
}

TEST(LearningGrid, BoxOfTwoMeshesPlusMargin) {
  const TriangleMesh a = make_box(Vector3d(0, 0, 0), Vector3d(10, 4, 6));
  const TriangleMesh b = make_icosphere(2, 1, Vector3d(12, 2, 3));
  LearningGridParams p;
  p.margin_mm = 5;
  const LearningGrid lg = learning_grid({&a, &b}, p);
  EXPECT_EQ(lg.geometry.size, (std::array<int, 3>{64, 64, 64}));
  EXPECT_NEAR(lg.centre_mm.x(), 7.0, 1e-12);
  EXPECT_NEAR(lg.half_size_mm.x(), 12.0, 1e-12);
  EXPECT_NEAR(lg.geometry.spacing.x(), 24.0 / 63, 1e-12);
  Vector3d lo, hi;
  lg.geometry.world_bounds(lo, hi);
  EXPECT_NEAR(lo.y(), 2 - 12, 1e-9);
  EXPECT_NEAR(hi.z(), 3 + 12, 1e-9);
  ImageF f(lg.geometry, 6.0f);
  normalise_distances(f, lg);
  EXPECT_FLOAT_EQ(f.voxels[0], 0.5f);
  EXPECT_TRUE(lg.to_json(true)["normalised"].get<bool>());
  p.cubic = false;
  const LearningGrid box = learning_grid({&a}, p);
  EXPECT_NEAR(box.half_size_mm.y(), 7.0, 1e-12);
  p.size = 1;
  EXPECT_THROW(learning_grid({&a}, p), Error);
  EXPECT_THROW(learning_grid({}, LearningGridParams{}), Error);
}
