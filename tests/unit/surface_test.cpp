// Surface correspondence: mesh operations, landmark alignment, Laplacian deformation and
// non-rigid ICP on synthetic surfaces (icosphere, hemisphere), with the extremes.
#include <gtest/gtest.h>
#include <omp.h>

#include <Eigen/Geometry>
#include <cmath>
#include <cstdio>

#include "reg/core/error.hpp"
#include "reg/core/progress.hpp"
#include "reg/core/umeyama.hpp"
#include "reg/register/landmark_align.hpp"
#include "reg/surface/breast_axes.hpp"
#include "reg/surface/laplacian_deformation.hpp"
#include "reg/surface/mesh_ops.hpp"
#include "reg/surface/nonrigid_icp.hpp"
#include "reg/surface/rigid_align.hpp"

namespace {

Eigen::Matrix3d rotation(double ax, double ay, double az) {
  return (Eigen::AngleAxisd(az, Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(ay, Eigen::Vector3d::UnitY()) *
          Eigen::AngleAxisd(ax, Eigen::Vector3d::UnitX()))
      .toRotationMatrix();
}

// A smooth, non-affine warp of a ~50 mm dome (max ~8 mm): "prone to supine" in miniature.
Eigen::Vector3d warp(const Eigen::Vector3d& p) {
  return p + Eigen::Vector3d(4 * std::sin(p[1] / 30.0), 3 * std::cos(p[0] / 25.0) - 3, -0.12 * p[2] + 2 * std::sin(p[0] / 40.0));
}

TEST(MeshOps, SyntheticSurfacesAreWellFormed) {
  const auto s = reg::make_icosphere(2, 10.0);
  EXPECT_EQ(s.vertices.size(), 162u);
  const auto topo = reg::analyse_topology(s);
  EXPECT_TRUE(topo.closed_manifold());
  EXPECT_EQ(topo.euler_characteristic, 2);
  EXPECT_GT(s.signed_volume(), 0.95 * 4.0 / 3.0 * M_PI * 1000);
  const auto h = reg::make_hemisphere(3, 50.0);
  const auto ht = reg::analyse_topology(h);
  EXPECT_EQ(ht.non_manifold_edges, 0u);
  EXPECT_EQ(ht.inconsistent_edges, 0u);
  EXPECT_EQ(ht.boundary_edges, 6u * 16u);
  EXPECT_EQ(ht.euler_characteristic, 1);   // a disc
  const auto normals = reg::vertex_normals(h);
  for (std::size_t i = 0; i < h.vertices.size(); ++i) EXPECT_GT(normals[i].dot(h.vertices[i]), 0.0);
  const auto b = reg::boundary_vertices(h);
  EXPECT_EQ(std::count(b.begin(), b.end(), true), 96);
}

TEST(MeshOps, CotangentLaplacianIsSymmetricWithZeroRowSums) {
  const auto s = reg::make_icosphere(2, 10.0);
  reg::CotangentStats st;
  const Eigen::SparseMatrix<double> L = reg::cotangent_laplacian(s, false, {}, &st);
  const Eigen::VectorXd ones = Eigen::VectorXd::Ones(L.rows());
  EXPECT_LT((L * ones).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_LT((Eigen::SparseMatrix<double>(L.transpose()) - L).norm(), 1e-12);
  // On a sphere the cotangent Laplacian of the positions is along the normals (mean curvature).
  Eigen::MatrixXd V(s.vertices.size(), 3);
  for (std::size_t i = 0; i < s.vertices.size(); ++i) V.row(static_cast<long>(i)) = s.vertices[i].transpose();
  const Eigen::MatrixXd d = L * V;
  for (std::size_t i = 0; i < s.vertices.size(); ++i) {
    const Eigen::Vector3d di = d.row(static_cast<long>(i)).transpose();
    EXPECT_GT(std::abs(di.normalized().dot(s.vertices[i].normalized())), 0.99);
  }
  EXPECT_EQ(st.skipped_faces, 0u);
}

TEST(MeshOps, ClosestPointOnTriangleAndLocator) {
  const Eigen::Vector3d a(0, 0, 0), b(1, 0, 0), c(0, 1, 0);
  EXPECT_LT((reg::closest_point_on_triangle({0.2, 0.2, 5}, a, b, c) - Eigen::Vector3d(0.2, 0.2, 0)).norm(), 1e-15);
  EXPECT_LT((reg::closest_point_on_triangle({-1, -1, 0}, a, b, c) - a).norm(), 1e-15);
  EXPECT_LT((reg::closest_point_on_triangle({1, 1, 0}, a, b, c) - Eigen::Vector3d(0.5, 0.5, 0)).norm(), 1e-15);
  // Degenerate triangle: no NaN.
  EXPECT_TRUE(reg::closest_point_on_triangle({1, 1, 1}, a, a, a).allFinite());
  const auto s = reg::make_icosphere(3, 10.0);
  const reg::SurfaceLocator loc(s);
  const auto hit = loc.closest({0, 0, 25});
  EXPECT_NEAR(hit.distance, 15.0, 0.05);
  EXPECT_FALSE(hit.on_boundary);
  const auto h = reg::make_hemisphere(2, 10.0);
  const reg::SurfaceLocator hl(h);
  EXPECT_TRUE(hl.closest({20, 0, -5}).on_boundary);
  EXPECT_FALSE(hl.closest({0, 0, 20}).on_boundary);
}

TEST(LandmarkAlignment, RecoversRigidAndSimilarity) {
  const Eigen::Matrix3d R = rotation(0.3, -0.5, 1.1);
  const Eigen::Vector3d t(5, -3, 12);
  std::vector<Eigen::Vector3d> a{{0, 0, 0}, {10, 0, 0}, {0, 20, 0}, {0, 0, 30}, {5, 5, 5}}, b, bs;
  for (const auto& p : a) {
    b.push_back(R * p + t);
    bs.push_back(1.5 * R * p + t);
  }
  const auto r = reg::surface_landmark_alignment(a, b);
  EXPECT_LT((r.rotation - R).norm(), 1e-12);
  EXPECT_LT((r.translation - t).norm(), 1e-10);
  EXPECT_LT(r.rms_mm, 1e-10);
  const auto s = reg::surface_landmark_alignment(a, bs, true);
  EXPECT_NEAR(s.scale, 1.5, 1e-12);
  // Collinear points: flagged, still finite; coincident: finite; errors for bad input.
  const auto c = reg::surface_landmark_alignment({{0, 0, 0}, {1, 0, 0}, {2, 0, 0}}, {{1, 0, 0}, {2, 0, 0}, {3, 0, 0}});
  EXPECT_TRUE(c.degenerate);
  EXPECT_LT(c.rms_mm, 1e-12);
  EXPECT_TRUE(reg::surface_landmark_alignment({{1, 1, 1}}, {{2, 2, 2}}).transform.matrix().allFinite());
  EXPECT_THROW(reg::surface_landmark_alignment({{0, 0, 0}}, {}), reg::Error);
}

TEST(LandmarkAlignment, OneUmeyamaBehindBothApis) {
  // surface_landmark_alignment and register's align_landmarks share reg::umeyama: on noisy
  // pairs they give the same similarity to rounding.
  const Eigen::Matrix3d R = rotation(-0.2, 0.4, 0.7);
  std::vector<Eigen::Vector3d> a{{0, 0, 0}, {30, 2, 1}, {-4, 25, 3}, {2, -3, 40}, {12, 14, -9}, {-20, -5, 7}}, b;
  for (std::size_t i = 0; i < a.size(); ++i)
    b.push_back(1.2 * R * a[i] + Eigen::Vector3d(3, 1, -2) + 0.3 * Eigen::Vector3d(std::sin(3.0 * i), std::cos(5.0 * i), std::sin(7.0 * i)));
  const auto s = reg::surface_landmark_alignment(a, b, true);
  const auto r = reg::align_landmarks(a, b, reg::LandmarkModel::Similarity);
  const auto u = reg::umeyama(a, b, true);
  EXPECT_LT((s.transform.matrix() - r.transform.matrix()).norm(), 1e-12);
  EXPECT_LT((s.rotation - u.rotation).norm(), 1e-15);
  EXPECT_GT(s.rms_mm, 0.05);   // noisy: not an exact fit
  EXPECT_NEAR(s.rms_mm, r.rms_mm, 1e-12);
}

TEST(LaplacianDeformation, RigidMotionOfAllConstraintsIsRigidEverywhere) {
  const auto h = reg::make_hemisphere(3, 50.0);
  const auto boundary = reg::boundary_vertices(h);
  std::vector<int> fixed, control;
  for (int i = 0; i < static_cast<int>(h.vertices.size()); ++i)
    if (boundary[static_cast<std::size_t>(i)]) fixed.push_back(i);
  control = {0, 40, 100, 200, 300};
  const reg::LaplacianDeformation lap(h, control, fixed);
  const Eigen::Matrix3d R = rotation(0.4, 0.2, -0.7);
  const Eigen::Vector3d t(10, -20, 5);
  std::vector<Eigen::Vector3d> ct, ft;
  for (int c : control) ct.push_back(R * h.vertices[static_cast<std::size_t>(c)] + t);
  for (int f : fixed) ft.push_back(R * h.vertices[static_cast<std::size_t>(f)] + t);
  const auto r = lap.deform(ct, ft);
  double worst = 0;
  for (std::size_t i = 0; i < h.vertices.size(); ++i)
    worst = std::max(worst, (r.mesh.vertices[i] - (R * h.vertices[i] + t)).norm());
  EXPECT_LT(worst, 1e-8);
  EXPECT_LT(r.laplacian_change, 1e-9);
}

TEST(LaplacianDeformation, ControlTargetsReachedDetailsKeptFactorOnce) {
  const auto h = reg::make_hemisphere(3, 50.0);
  const auto boundary = reg::boundary_vertices(h);
  std::vector<int> fixed;
  for (int i = 0; i < static_cast<int>(h.vertices.size()); ++i)
    if (boundary[static_cast<std::size_t>(i)]) fixed.push_back(i);
  const std::vector<int> control{0};
  const reg::LaplacianDeformation lap(h, control, fixed);
  // Pull the apex ("nipple") 10 mm sideways and down: many solves, one factorisation.
  for (double s : {2.0, 5.0, 10.0}) {
    const auto r = lap.deform({h.vertices[0] + Eigen::Vector3d(s, 0, -s)});
    EXPECT_LT(r.constraint_error_mm, 1e-12);
    EXPECT_LT((r.mesh.vertices[0] - (h.vertices[0] + Eigen::Vector3d(s, 0, -s))).norm(), 1e-12);
    for (int f : fixed) EXPECT_EQ(r.mesh.vertices[static_cast<std::size_t>(f)], h.vertices[static_cast<std::size_t>(f)]);
    // Neighbours of the apex follow it smoothly; the change of Laplacian coordinates is modest.
    EXPECT_GT(r.mesh.vertices[1][0] - h.vertices[1][0], 0.5 * s);
    EXPECT_LT(r.laplacian_change, 0.5);
    EXPECT_GT(r.laplacian_change, 0.0);
  }
  // Soft constraints approach hard ones as the weight grows.
  const reg::LaplacianDeformation soft(h, {}, fixed, {}, {0}, {1e6});
  const auto rs = soft.deform({}, {}, {h.vertices[0] + Eigen::Vector3d(5, 0, -5)});
  EXPECT_LT((rs.mesh.vertices[0] - (h.vertices[0] + Eigen::Vector3d(5, 0, -5))).norm(), 1e-2);
  const reg::LaplacianDeformation weak(h, {}, fixed, {}, {0}, {1e-3});
  const auto rw = weak.deform({}, {}, {h.vertices[0] + Eigen::Vector3d(5, 0, -5)});
  EXPECT_GT((rw.mesh.vertices[0] - (h.vertices[0] + Eigen::Vector3d(5, 0, -5))).norm(), 1.0);
  // ARAP refinement keeps the constraints and stays finite.
  reg::LaplacianParams ap;
  ap.arap_iterations = 3;
  const reg::LaplacianDeformation arap(h, control, fixed, ap);
  const auto ra = arap.deform({h.vertices[0] + Eigen::Vector3d(10, 0, -10)});
  EXPECT_LT(ra.constraint_error_mm, 1e-12);
  EXPECT_EQ(ra.report.iterations, 4);   // the cap: 3 steps move more than 1e-3 mm
  EXPECT_FALSE(ra.report.converged);
  // With a high cap ARAP stops at its tolerance (motion of an iteration < 1e-3 mm RMS).
  ap.arap_iterations = 500;
  const auto rc = reg::LaplacianDeformation(h, control, fixed, ap).deform({h.vertices[0] + Eigen::Vector3d(10, 0, -10)});
  EXPECT_TRUE(rc.report.converged);
  EXPECT_LT(rc.report.iterations, 501);
  EXPECT_LT(rc.report.details["arap_last_motion_mm"].get<double>(), 1e-3);
}

TEST(LaplacianDeformationExtremes, DegenerateTrianglesAndMissingConstraints) {
  auto h = reg::make_hemisphere(2, 30.0);
  // A sliver: move a vertex onto the midpoint of a neighbour edge (zero-area faces), and a
  // face with a repeated index.
  const auto& f = h.faces[40];
  h.vertices[static_cast<std::size_t>(f[0])] = 0.5 * (h.vertices[static_cast<std::size_t>(f[1])] + h.vertices[static_cast<std::size_t>(f[2])]);
  h.faces.emplace_back(f[1], f[1], f[2]);
  const auto boundary = reg::boundary_vertices(h);
  std::vector<int> fixed;
  for (int i = 0; i < static_cast<int>(h.vertices.size()); ++i)
    if (boundary[static_cast<std::size_t>(i)]) fixed.push_back(i);
  const reg::LaplacianDeformation lap(h, {0}, fixed);
  EXPECT_GT(lap.cotangent_stats().skipped_faces, 0u);
  const auto r = lap.deform({h.vertices[0] + Eigen::Vector3d(0, 0, 5)});
  for (const auto& v : r.mesh.vertices) ASSERT_TRUE(v.allFinite());
  // No constraint on a component, a vertex in two sets, an index out of range: clear errors.
  EXPECT_THROW(reg::LaplacianDeformation(h, {}, {}), reg::Error);
  EXPECT_THROW(reg::LaplacianDeformation(h, {0}, {0}), reg::Error);
  EXPECT_THROW(reg::LaplacianDeformation(h, {100000}, {}), reg::Error);
  EXPECT_THROW(lap.deform({}), reg::Error);
}

TEST(NonrigidIcp, RecoversASmoothWarpOfADome) {
  const auto src = reg::make_hemisphere(3, 50.0);
  auto dst = src;
  for (auto& v : dst.vertices) v = warp(v);
  // Fiducial-like landmarks: the apex and a ring of eight (as the breast axes provide).
  std::vector<reg::NicpLandmark> lms{{0, warp(src.vertices[0])}};
  const int ring = 8;   // ring r has 6r vertices starting at 1 + 3r(r-1)
  for (int k = 0; k < 6 * ring; k += 6) {
    const int v = 1 + 3 * ring * (ring - 1) + k;
    lms.push_back({v, warp(src.vertices[static_cast<std::size_t>(v)])});
  }
  const auto r = reg::nonrigid_icp(src, dst, lms, {}, reg::null_progress());
  EXPECT_LT(r.mean_distance_mm, 0.5);
  double corr = 0;
  for (std::size_t i = 0; i < src.vertices.size(); ++i) corr += (r.deformed.vertices[i] - warp(src.vertices[i])).norm();
  corr /= static_cast<double>(src.vertices.size());
  EXPECT_LT(corr, 2.0) << "mean correspondence error";
  EXPECT_GT(r.valid_fraction, 0.8);
  EXPECT_GT(r.report.iterations, 3);
}

TEST(NonrigidIcp, EmbeddedNodesMatchPerVertexAndReproduceAnAffine) {
  // hemisphere(3): 817 vertices; force the embedded-node mode with ~150 nodes.
  const auto src = reg::make_hemisphere(3, 50.0);
  auto dst = src;
  for (auto& v : dst.vertices) v = warp(v);
  std::vector<reg::NicpLandmark> lms{{0, warp(src.vertices[0])}};
  const int ring = 8;
  for (int k = 0; k < 6 * ring; k += 6) {
    const int v = 1 + 3 * ring * (ring - 1) + k;
    lms.push_back({v, warp(src.vertices[static_cast<std::size_t>(v)])});
  }
  reg::NicpParams full, emb;
  emb.max_full_vertices = 300;
  emb.target_nodes = 150;
  const auto rf = reg::nonrigid_icp(src, dst, lms, full, reg::null_progress());
  const auto re = reg::nonrigid_icp(src, dst, lms, emb, reg::null_progress());
  EXPECT_EQ(rf.report.details["mode"], "per-vertex");
  EXPECT_EQ(re.report.details["mode"], "embedded-nodes");
  EXPECT_LT(re.report.details["nodes"].get<long>(), 250);
  double cf = 0, ce = 0;
  for (std::size_t i = 0; i < src.vertices.size(); ++i) {
    cf += (rf.deformed.vertices[i] - warp(src.vertices[i])).norm() / static_cast<double>(src.vertices.size());
    ce += (re.deformed.vertices[i] - warp(src.vertices[i])).norm() / static_cast<double>(src.vertices.size());
  }
  EXPECT_LT(re.mean_distance_mm, 0.5);
  EXPECT_LT(ce, 2.0);
  EXPECT_LT(ce, cf + 0.5) << "per-vertex " << cf << " mm, embedded " << ce << " mm";
  std::printf("NICP per-vertex %.3f s: correspondence error %.3f mm; embedded (%ld nodes) %.3f s: %.3f mm\n",
              rf.report.seconds, cf, re.report.details["nodes"].get<long>(), re.report.seconds, ce);
  // An affine target (every vertex its exact correspondence as a landmark): the node blend
  // is a partition of unity, so one affine for all nodes is representable and found.
  Eigen::Matrix3d Am;
  Am << 1.05, 0.02, 0.0, -0.03, 0.97, 0.01, 0.0, 0.02, 1.1;
  const Eigen::Vector3d tv(2, -1, 3);
  auto dst2 = src;
  for (auto& v : dst2.vertices) v = Am * v + tv;
  std::vector<reg::NicpLandmark> all;
  for (std::size_t i = 0; i < src.vertices.size(); i += 7) all.push_back({static_cast<int>(i), dst2.vertices[i]});
  const auto ra = reg::nonrigid_icp(src, dst2, all, emb, reg::null_progress());
  double worst = 0;
  for (std::size_t i = 0; i < src.vertices.size(); ++i) worst = std::max(worst, (ra.deformed.vertices[i] - dst2.vertices[i]).norm());
  EXPECT_LT(worst, 0.05) << "affine target, max vertex error";
  // Results do not depend on the OpenMP thread count.
  const int threads = omp_get_max_threads();
  omp_set_num_threads(1);
  const auto r1 = reg::nonrigid_icp(src, dst, lms, emb, reg::null_progress());
  omp_set_num_threads(2);
  const auto r2 = reg::nonrigid_icp(src, dst, lms, emb, reg::null_progress());
  omp_set_num_threads(threads);
  for (std::size_t i = 0; i < src.vertices.size(); ++i) ASSERT_EQ(r1.deformed.vertices[i], r2.deformed.vertices[i]) << i;
}

TEST(NonrigidIcpExtremes, TargetWithHolesAndBadInput) {
  const auto src = reg::make_hemisphere(3, 50.0);
  auto dst = src;
  for (auto& v : dst.vertices) v = warp(v);
  // Punch a hole: drop the faces near one flank.
  std::vector<Eigen::Vector3i> kept;
  for (const auto& f : dst.faces)
    if ((src.vertices[static_cast<std::size_t>(f[0])] - Eigen::Vector3d(30, 0, 35)).norm() > 12) kept.push_back(f);
  ASSERT_LT(kept.size(), dst.faces.size());
  dst.faces = kept;
  const auto r = reg::nonrigid_icp(src, dst, {{0, warp(src.vertices[0])}}, {}, reg::null_progress());
  EXPECT_LT(r.mean_distance_mm, 0.5);
  EXPECT_LT(r.valid_fraction, 1.0);    // the hole's vertices were rejected (target boundary)
  double worst_hole = 0;
  for (std::size_t i = 0; i < src.vertices.size(); ++i)
    if ((src.vertices[i] - Eigen::Vector3d(30, 0, 35)).norm() < 8)
      worst_hole = std::max(worst_hole, (r.deformed.vertices[i] - warp(src.vertices[i])).norm());
  EXPECT_LT(worst_hole, 4.0);   // stiffness carries the surface across the hole
  EXPECT_THROW(reg::nonrigid_icp(src, dst, {{-1, {0, 0, 0}}}, {}, reg::null_progress()), reg::Error);
  reg::NicpParams bad;
  bad.stiffness = {0.0};
  EXPECT_THROW(reg::nonrigid_icp(src, dst, {}, bad, reg::null_progress()), reg::Error);
  // The same hole with embedded deformation nodes (the large-mesh mode).
  reg::NicpParams emb;
  emb.max_full_vertices = 300;
  emb.target_nodes = 150;
  const auto re = reg::nonrigid_icp(src, dst, {{0, warp(src.vertices[0])}}, emb, reg::null_progress());
  EXPECT_EQ(re.report.details["mode"], "embedded-nodes");
  EXPECT_LT(re.mean_distance_mm, 0.5);
  EXPECT_LT(re.valid_fraction, 1.0);
}

TEST(NonrigidIcpExtremes, DegenerateTrianglesInSourceAndTarget) {
  // A zero-area sliver (a vertex duplicated onto an edge's midpoint) in both surfaces: the
  // closest points, normals and solve stay finite and the fit is unharmed.
  auto src = reg::make_hemisphere(2, 50.0);
  const auto& f0 = src.faces.front();
  const Eigen::Vector3d mid = 0.5 * (src.vertices[static_cast<std::size_t>(f0[0])] + src.vertices[static_cast<std::size_t>(f0[1])]);
  src.vertices.push_back(mid);
  src.faces.push_back(Eigen::Vector3i(f0[0], f0[1], static_cast<int>(src.vertices.size() - 1)));
  auto dst = src;
  for (auto& v : dst.vertices) v = warp(v);
  const auto r = reg::nonrigid_icp(src, dst, {{0, warp(src.vertices[0])}}, {}, reg::null_progress());
  for (const auto& v : r.deformed.vertices) ASSERT_TRUE(v.allFinite());
  EXPECT_LT(r.mean_distance_mm, 0.5);
}

TEST(BreastAxes, QuarterGreatCirclesOnADome) {
  const double R = 50;
  const auto h = reg::make_hemisphere(4, R);
  const std::array<Eigen::Vector3d, 4> base{Eigen::Vector3d(-R, 0, 0), Eigen::Vector3d(R, 0, 0), Eigen::Vector3d(0, R, 0),
                                            Eigen::Vector3d(0, -R, 0)};
  for (auto curve : {reg::AxisCurve::PlaneSection, reg::AxisCurve::Geodesic}) {
    reg::BreastAxesParams P;
    P.samples_per_axis = 4;
    P.curve = curve;
    const auto axes = reg::breast_axes(h, Eigen::Vector3d(0, 0, R + 3), base, P);
    ASSERT_EQ(axes.fiducials.size(), 17u);
    EXPECT_LT((*axes.fiducials.find("nipple") - Eigen::Vector3d(0, 0, R)).norm(), 1e-9);
    for (int d = 0; d < 4; ++d) {
      const double tol = curve == reg::AxisCurve::PlaneSection ? 0.005 : 0.09;
      EXPECT_NEAR(axes.lengths_mm[d], M_PI * R / 2, tol * M_PI * R / 2) << reg::kBreastAxisNames[d];
      for (int k = 1; k <= 4; ++k) {
        const Eigen::Vector3d p = *axes.fiducials.find(std::string(reg::kBreastAxisNames[d]) + "_" + std::to_string(k));
        const double theta = 0.5 * M_PI * k / 4;
        const Eigen::Vector3d dir = base[d] / R;
        const Eigen::Vector3d expect = R * (std::sin(theta) * dir + std::cos(theta) * Eigen::Vector3d::UnitZ());
        if (curve == reg::AxisCurve::PlaneSection)
          EXPECT_LT((p - expect).norm(), 0.5) << reg::kBreastAxisNames[d] << k;
        else   // edge paths zig-zag sideways, but the arc-length fraction still fixes the height
          EXPECT_NEAR(p[2], expect[2], 4.0) << reg::kBreastAxisNames[d] << k;
      }
    }
  }
  EXPECT_THROW(reg::breast_axes(h, Eigen::Vector3d(0, 0, R), {Eigen::Vector3d(0, 0, R), base[1], base[2], base[3]}), reg::Error);
  const auto s = reg::sample_polyline({{0, 0, 0}, {1, 0, 0}, {1, 3, 0}}, 4);
  EXPECT_LT((s[0] - Eigen::Vector3d(1, 0, 0)).norm(), 1e-12);
  EXPECT_LT((s[3] - Eigen::Vector3d(1, 3, 0)).norm(), 1e-12);
}

}  // namespace
