// Edge refinement (longest-edge bisection) and face-point (barycentric) constraints of the
// Laplacian deformation: analytic answers and bad input.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>

#include "reg/core/error.hpp"
#include "reg/surface/edge_refine.hpp"
#include "reg/surface/laplacian_deformation.hpp"
#include "reg/surface/mesh_ops.hpp"

namespace {

double longest_edge(const reg::TriangleMesh& m) {
  double l = 0;
  for (const auto& [a, b] : reg::mesh_edges(m)) l = std::max(l, (m.vertices[static_cast<std::size_t>(a)] - m.vertices[static_cast<std::size_t>(b)]).norm());
  return l;
}
double area(const reg::TriangleMesh& m) {
  double s = 0;
  for (std::size_t f = 0; f < m.faces.size(); ++f) s += m.face_area(f);
  return s;
}
// Planar grid (z = 0) of nx × ny squares of size h (mm), each split into two triangles,
// counter-clockwise seen from +z.
reg::TriangleMesh grid(int nx, int ny, double hx, double hy) {
  reg::TriangleMesh m;
  for (int j = 0; j <= ny; ++j)
    for (int i = 0; i <= nx; ++i) m.vertices.emplace_back(i * hx, j * hy, 0);
  auto id = [&](int i, int j) { return j * (nx + 1) + i; };
  for (int j = 0; j < ny; ++j)
    for (int i = 0; i < nx; ++i) {
      m.faces.emplace_back(id(i, j), id(i + 1, j), id(i + 1, j + 1));
      m.faces.emplace_back(id(i, j), id(i + 1, j + 1), id(i, j + 1));
    }
  return m;
}
std::vector<int> boundary_list(const reg::TriangleMesh& m) {
  const auto b = reg::boundary_vertices(m);
  std::vector<int> out;
  for (int i = 0; i < static_cast<int>(b.size()); ++i)
    if (b[static_cast<std::size_t>(i)]) out.push_back(i);
  return out;
}

}  // namespace

TEST(EdgeRefine, KeepsShapeTopologyAndOrientation) {
  for (const bool closed : {true, false}) {
    const reg::TriangleMesh m = closed ? reg::make_icosphere(1, 40.0) : reg::make_hemisphere(1, 40.0);
    const auto before = reg::analyse_topology(m);
    const double target = 0.4 * longest_edge(m);
    reg::EdgeRefineParams p;
    p.max_edge_mm = target;
    const auto r = reg::refine_long_edges(m, p);
    EXPECT_TRUE(r.report.converged);
    EXPECT_GT(r.splits, 0u);
    EXPECT_LE(longest_edge(r.mesh), target + 1e-12);
    EXPECT_NEAR(r.longest_edge_after_mm, longest_edge(r.mesh), 1e-12);
    const auto after = reg::analyse_topology(r.mesh);
    EXPECT_EQ(after.euler_characteristic, before.euler_characteristic);   // 2 (sphere) / 1 (disc)
    EXPECT_EQ(after.inconsistent_edges, 0u);
    EXPECT_EQ(after.non_manifold_edges, 0u);
    EXPECT_EQ(after.degenerate_faces, 0u);
    EXPECT_EQ(after.closed_manifold(), closed);
    EXPECT_EQ(r.mesh.vertices.size(), m.vertices.size() + r.splits);
    // Same piecewise-linear surface: area and (closed) volume unchanged; input vertices kept.
    EXPECT_NEAR(area(r.mesh), area(m), 1e-9 * area(m));
    if (closed) {
      EXPECT_NEAR(r.mesh.signed_volume(), m.signed_volume(), 1e-9 * m.signed_volume());
    }
    for (std::size_t i = 0; i < m.vertices.size(); ++i) EXPECT_EQ(r.mesh.vertices[i], m.vertices[i]);
    // Orientation: every face normal still points outwards (away from the centre).
    for (std::size_t f = 0; f < r.mesh.faces.size(); ++f) {
      const auto& t = r.mesh.faces[f];
      const Eigen::Vector3d c = (r.mesh.vertices[static_cast<std::size_t>(t[0])] + r.mesh.vertices[static_cast<std::size_t>(t[1])] +
                                 r.mesh.vertices[static_cast<std::size_t>(t[2])]) / 3;
      EXPECT_GT(r.mesh.face_normal(f).dot(c), 0.0);
    }
    // Already fine: nothing to do.
    p.max_edge_mm = 2 * longest_edge(m);
    const auto none = reg::refine_long_edges(m, p);
    EXPECT_EQ(none.splits, 0u);
    EXPECT_EQ(none.mesh.faces, m.faces);
  }
}

TEST(EdgeRefine, SliverStripOfASteepWall) {
  // One 31 mm tall strip of two triangles, 3 mm wide (the phantom's lateral wall).
  const reg::TriangleMesh strip = grid(1, 1, 3.0, 31.0);
  reg::EdgeRefineParams p;
  p.max_edge_mm = 6.0;
  const auto r = reg::refine_long_edges(strip, p);
  EXPECT_LE(longest_edge(r.mesh), 6.0);
  EXPECT_NEAR(area(r.mesh), 93.0, 1e-9);
  EXPECT_EQ(reg::analyse_topology(r.mesh).euler_characteristic, 1);
  for (std::size_t f = 0; f < r.mesh.faces.size(); ++f) EXPECT_GT(r.mesh.face_normal(f)[2], 0.99);
  // The centre of the strip is now within 3 mm of a vertex (it was 15.6 mm from every one).
  const reg::SurfaceLocator loc(r.mesh);
  const Eigen::Vector3d centre(1.5, 15.5, 0);
  EXPECT_LT((r.mesh.vertices[static_cast<std::size_t>(loc.nearest_vertex(centre))] - centre).norm(), 3.0);
  // The vertex cap stops the refinement and says so.
  p.max_vertices = 5;
  const auto capped = reg::refine_long_edges(strip, p);
  EXPECT_FALSE(capped.report.converged);
  EXPECT_EQ(capped.mesh.vertices.size(), 5u);
}

TEST(EdgeRefineExtremes, BadInput) {
  const reg::TriangleMesh strip = grid(1, 1, 3.0, 31.0);
  reg::EdgeRefineParams p;
  p.max_edge_mm = 0;
  EXPECT_THROW(reg::refine_long_edges(strip, p), reg::Error);
  p.max_edge_mm = 6;
  auto nm = strip;   // a third face on the diagonal edge (0, 3): non-manifold
  nm.vertices.emplace_back(1, 1, 5);
  nm.faces.emplace_back(0, 3, 4);
  try {
    reg::refine_long_edges(nm, p);
    ADD_FAILURE() << "non-manifold edge accepted";
  } catch (const reg::Error& e) {
    EXPECT_NE(std::string(e.what()).find("non-manifold"), std::string::npos) << e.what();
  }
  auto rep = strip;
  rep.faces.emplace_back(0, 0, 1);
  EXPECT_THROW(reg::refine_long_edges(rep, p), reg::Error);
  auto out_of_range = strip;
  out_of_range.faces.emplace_back(0, 1, 17);
  EXPECT_THROW(reg::refine_long_edges(out_of_range, p), reg::Error);
}

TEST(LaplacianFacePoints, FaceCentroidOfAPlaneUnderATranslationIsExact) {
  const reg::TriangleMesh m = grid(8, 8, 5.0, 5.0);
  const std::vector<int> fixed = boundary_list(m);
  const Eigen::Vector3d t(3, -4, 7);
  for (const double weight : {1.0, 1e3}) {
    reg::FacePointConstraint c;
    c.face = 70;   // an interior face, its centroid
    c.weight = weight;
    const reg::LaplacianDeformation lap(m, {}, fixed, {}, {}, {}, {c});
    const auto& f = m.faces[70];
    const Eigen::Vector3d centroid = (m.vertices[static_cast<std::size_t>(f[0])] + m.vertices[static_cast<std::size_t>(f[1])] +
                                      m.vertices[static_cast<std::size_t>(f[2])]) / 3;
    std::vector<Eigen::Vector3d> ft;
    for (int v : fixed) ft.push_back(m.vertices[static_cast<std::size_t>(v)] + t);
    const auto r = lap.deform({}, ft, {}, {centroid + t});
    EXPECT_LT(r.face_point_error_mm, 1e-9);
    for (std::size_t i = 0; i < m.vertices.size(); ++i) EXPECT_LT((r.mesh.vertices[i] - (m.vertices[i] + t)).norm(), 1e-9);
  }
}

TEST(LaplacianFacePoints, RigidMotionOfFacePointsAloneIsRigidEverywhere) {
  // No control vertex at all: fixed boundary + points inside faces, all moved rigidly (and
  // with ARAP, which must keep the rigid answer).
  const auto h = reg::make_hemisphere(3, 50.0);
  const std::vector<int> fixed = boundary_list(h);
  std::vector<reg::FacePointConstraint> fp;
  for (int f : {3, 50, 120, 333, 500}) {
    reg::FacePointConstraint c;
    c.face = f;
    c.barycentric = Eigen::Vector3d(0.2, 0.5, 0.3);
    fp.push_back(c);
  }
  const Eigen::Matrix3d R = (Eigen::AngleAxisd(0.5, Eigen::Vector3d(1, 2, -1).normalized())).toRotationMatrix();
  const Eigen::Vector3d t(-6, 10, 2);
  std::vector<Eigen::Vector3d> ft, pt;
  for (int v : fixed) ft.push_back(R * h.vertices[static_cast<std::size_t>(v)] + t);
  for (const auto& c : fp) {
    const auto& f = h.faces[static_cast<std::size_t>(c.face)];
    Eigen::Vector3d p = Eigen::Vector3d::Zero();
    for (int k = 0; k < 3; ++k) p += c.barycentric[k] * h.vertices[static_cast<std::size_t>(f[k])];
    pt.push_back(R * p + t);
  }
  for (const int arap : {0, 5}) {
    reg::LaplacianParams P;
    P.arap_iterations = arap;
    const reg::LaplacianDeformation lap(h, {}, fixed, P, {}, {}, fp);
    const auto r = lap.deform({}, ft, {}, pt);
    double worst = 0;
    for (std::size_t i = 0; i < h.vertices.size(); ++i) worst = std::max(worst, (r.mesh.vertices[i] - (R * h.vertices[i] + t)).norm());
    EXPECT_LT(worst, 1e-7) << "arap " << arap;
    EXPECT_LT(r.face_point_error_mm, 1e-7);
    EXPECT_EQ(r.report.details["face_points"].get<int>(), 5);
  }
}

TEST(LaplacianFacePoints, ApproachTheHardConstraintAndPullInsideAFace) {
  const auto h = reg::make_hemisphere(3, 50.0);
  const std::vector<int> fixed = boundary_list(h);
  const Eigen::Vector3d d(8, 0, -8);
  // A face point at a corner (barycentric (1,0,0)) with a large weight ≈ the hard vertex constraint.
  int face0 = -1;
  int corner = 0;
  for (std::size_t f = 0; f < h.faces.size() && face0 < 0; ++f)
    for (int k = 0; k < 3; ++k)
      if (h.faces[f][k] == 0) {
        face0 = static_cast<int>(f);
        corner = k;
      }
  reg::FacePointConstraint c;
  c.face = face0;
  c.barycentric = Eigen::Vector3d::Zero();
  c.barycentric[corner] = 1;
  c.weight = 1e7;
  const auto hard = reg::LaplacianDeformation(h, {0}, fixed).deform({h.vertices[0] + d});
  const auto soft = reg::LaplacianDeformation(h, {}, fixed, {}, {}, {}, {c}).deform({}, {}, {}, {h.vertices[0] + d});
  double worst = 0;
  for (std::size_t i = 0; i < h.vertices.size(); ++i) worst = std::max(worst, (hard.mesh.vertices[i] - soft.mesh.vertices[i]).norm());
  EXPECT_LT(worst, 1e-3);
  // A point inside a face, pulled 11 mm: met within a small fraction of the pull at the
  // default weight (ARAP on), and the face's vertices move with it.
  reg::FacePointConstraint in;
  in.face = 200;
  in.barycentric = Eigen::Vector3d(0.6, 0.3, 0.1);
  const auto& f = h.faces[200];
  Eigen::Vector3d p = Eigen::Vector3d::Zero();
  for (int k = 0; k < 3; ++k) p += in.barycentric[k] * h.vertices[static_cast<std::size_t>(f[k])];
  reg::LaplacianParams P;
  P.arap_iterations = 30;
  const auto r = reg::LaplacianDeformation(h, {}, fixed, P, {}, {}, {in}).deform({}, {}, {}, {p + d});
  EXPECT_LT(r.face_point_error_mm, 0.05 * d.norm());
  for (int k = 0; k < 3; ++k)
    EXPECT_GT((r.mesh.vertices[static_cast<std::size_t>(f[k])] - h.vertices[static_cast<std::size_t>(f[k])]).dot(d.normalized()), 0.5 * d.norm());
}

TEST(LaplacianFacePointsExtremes, BadInput) {
  const reg::TriangleMesh m = grid(4, 4, 5.0, 5.0);
  const std::vector<int> fixed = boundary_list(m);
  auto message = [&](reg::FacePointConstraint c) -> std::string {
    try {
      reg::LaplacianDeformation(m, {}, fixed, {}, {}, {}, {c});
    } catch (const reg::Error& e) {
      return e.what();
    }
    return "";
  };
  reg::FacePointConstraint c;
  c.face = 32;   // the grid has 32 faces
  EXPECT_NE(message(c).find("face 32 out of range"), std::string::npos) << message(c);
  c.face = -1;
  EXPECT_NE(message(c).find("out of range"), std::string::npos);
  c.face = 3;
  c.barycentric = Eigen::Vector3d(0.7, 0.7, -0.4);   // sums to 1, not on the face
  EXPECT_NE(message(c).find("not a point of face 3"), std::string::npos) << message(c);
  c.barycentric = Eigen::Vector3d(0.5, 0.5, 0.5);    // sum 1.5
  EXPECT_NE(message(c).find("not a point of face 3"), std::string::npos);
  c.barycentric = Eigen::Vector3d(0.2, 0.3, 0.5);
  c.weight = 0;
  EXPECT_NE(message(c).find("weight"), std::string::npos);
  c.weight = 1e3;
  const reg::LaplacianDeformation ok(m, {}, fixed, {}, {}, {}, {c});
  EXPECT_THROW(ok.deform({}, {}, {}, {}), reg::Error);   // one target per face point
  EXPECT_THROW(ok.deform({}, {}, {}, {Eigen::Vector3d(NAN, 0, 0)}), reg::Error);
  // A face point anchors its component: without it (and without fixed vertices) the system is singular.
  EXPECT_THROW(reg::LaplacianDeformation(m, {}, {}), reg::Error);
  EXPECT_NO_THROW(reg::LaplacianDeformation(m, {}, {}, {}, {}, {}, {c}));
}
