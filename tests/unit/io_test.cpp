// Round trips and hand-written files of every format in reg/io, and bad inputs: each must
// throw reg::Error whose message names the file, leaving no output behind.
#include <gtest/gtest.h>
#include <zlib.h>
#include <nifti2_io.h>
#include <sys/stat.h>
#include <unistd.h>

#include <Eigen/Geometry>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <fstream>
#include <sstream>

#include "reg/core/error.hpp"
#include "reg/io/atomic_file.hpp"
#include "reg/io/hdf5_io.hpp"
#include "reg/io/landmark_io.hpp"
#include "reg/io/mesh_io.hpp"
#include "reg/io/nifti_io.hpp"
#include "reg/io/transform_io.hpp"
#include "reg/transform/field_transform.hpp"

using namespace reg;
namespace fs = std::filesystem;

namespace {

// A fresh scratch directory per test, removed afterwards.
class IoTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    dir_ = fs::temp_directory_path() / ("regfem_io_" + std::to_string(::getpid()) + "_" + info->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override {
    std::error_code ec;
    fs::permissions(dir_ / "ro", fs::perms::owner_all, ec);
    fs::remove_all(dir_, ec);
  }
  std::string path(const std::string& name) const { return (dir_ / name).string(); }
  std::string write(const std::string& name, const std::string& text) const {
    std::ofstream f(path(name), std::ios::binary);
    f << text;
    return path(name);
  }
  // Names of the files in the scratch directory (to check nothing is left behind).
  std::vector<std::string> files() const {
    std::vector<std::string> v;
    for (const auto& e : fs::directory_iterator(dir_)) v.push_back(e.path().filename().string());
    std::sort(v.begin(), v.end());
    return v;
  }
  fs::path dir_;
};

// Expects fn() to throw reg::Error whose message contains `file` (and `what` if given).
template <class F>
void expect_error(F&& fn, const std::string& file, const std::string& what = "") {
  try {
    fn();
    ADD_FAILURE() << "no error for " << file;
  } catch (const Error& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find(file), std::string::npos) << "message does not name the file: " << msg;
    if (!what.empty()) {
      EXPECT_NE(msg.find(what), std::string::npos) << "message lacks '" << what << "': " << msg;
    }
    EXPECT_EQ(msg.find('\n'), std::string::npos) << "message is not one line: " << msg;
  }
}

TriangleMesh tetrahedron_surface() {
  TriangleMesh m;
  m.vertices = {{0.1, 0.2, 0.3}, {10.5, 0, 0}, {0, 7.25, 0}, {0, 0, 3.0 / 7.0}};
  m.faces = {{0, 2, 1}, {0, 1, 3}, {1, 2, 3}, {0, 3, 2}};
  return m;
}

// Same faces by corner positions (STL stores no shared vertices, so indices renumber).
void expect_same_faces(const TriangleMesh& a, const TriangleMesh& b, double tol = 0) {
  ASSERT_EQ(a.faces.size(), b.faces.size());
  EXPECT_EQ(a.vertices.size(), b.vertices.size());   // duplicates merged
  for (std::size_t f = 0; f < a.faces.size(); ++f)
    for (int k = 0; k < 3; ++k) EXPECT_LE((a.vertices[a.faces[f][k]] - b.vertices[b.faces[f][k]]).norm(), tol) << f;
}

void expect_same_mesh(const TriangleMesh& a, const TriangleMesh& b, double tol = 0) {
  ASSERT_EQ(a.vertices.size(), b.vertices.size());
  ASSERT_EQ(a.faces.size(), b.faces.size());
  for (std::size_t i = 0; i < a.vertices.size(); ++i) EXPECT_LE((a.vertices[i] - b.vertices[i]).norm(), tol) << i;
  for (std::size_t f = 0; f < a.faces.size(); ++f) EXPECT_EQ(a.faces[f], b.faces[f]) << f;
}

// Two positively oriented tets sharing a face, with labels and a named surface.
TetMesh two_tets() {
  TetMesh m;
  m.nodes = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}, {1, 1, 1}};
  m.tets = {{0, 1, 2, 3}, {1, 2, 3, 4}};
  m.labels = {3, 7};
  m.surfaces = {{"skin", 5, {{0, 2, 1}, {1, 4, 3}}}, {"chest wall", 9, {{0, 1, 3}}}};
  for (std::size_t t = 0; t < m.tets.size(); ++t)
    if (m.tet_volume(t) < 0) std::swap(m.tets[t][0], m.tets[t][1]);
  return m;
}

// The same mesh with 10-node tets (edge midpoints appended, TetMesh edge order).
TetMesh two_tets10() {
  TetMesh m = two_tets();
  m.nodes_per_tet = 10;
  static const int edges[6][2] = {{0, 1}, {1, 2}, {0, 2}, {0, 3}, {1, 3}, {2, 3}};
  std::map<std::pair<int, int>, int> mid;
  for (auto& t : m.tets) {
    std::vector<int> q = t;
    for (const auto& e : edges) {
      const int a = std::min(t[e[0]], t[e[1]]), b = std::max(t[e[0]], t[e[1]]);
      auto it = mid.find({a, b});
      if (it == mid.end()) {
        it = mid.emplace(std::make_pair(a, b), static_cast<int>(m.nodes.size())).first;
        m.nodes.push_back(0.5 * (m.nodes[a] + m.nodes[b]));
      }
      q.push_back(it->second);
    }
    t = q;
  }
  return m;
}

void expect_same_tets(const TetMesh& a, const TetMesh& b) {
  ASSERT_EQ(a.nodes_per_tet, b.nodes_per_tet);
  ASSERT_EQ(a.nodes.size(), b.nodes.size());
  for (std::size_t i = 0; i < a.nodes.size(); ++i) EXPECT_EQ(a.nodes[i], b.nodes[i]) << i;
  ASSERT_EQ(a.tets, b.tets);
  EXPECT_EQ(a.labels, b.labels);
}

Geometry oblique_grid() {
  Geometry g;
  g.size = {5, 4, 3};
  g.spacing = {0.684, 0.75, 2.5};
  g.origin = {-10.5, 20.25, 3};
  g.direction = Eigen::AngleAxisd(0.4, Eigen::Vector3d(1, -2, 3).normalized()).toRotationMatrix();
  return g;
}

DisplacementField ramp_field(const Geometry& g) {
  DisplacementField u(g);
  for (std::size_t q = 0; q < u.voxels.size(); ++q)
    u.voxels[q] = Eigen::Vector3f(0.1f * q, -0.25f * q + 1.0f / 3.0f, std::sin(static_cast<float>(q)));
  return u;
}

}  // namespace

// ------------------------------------------------------------------------- triangle meshes
TEST_F(IoTest, TriangleMeshRoundTripsEveryFormat) {
  const TriangleMesh m = tetrahedron_surface();
  for (const char* name : {"a.ply", "b.obj", "c.off", "d.stl", "e.vtu", "f.PLY"}) {
    for (PlyEncoding enc : {PlyEncoding::Binary, PlyEncoding::Ascii}) {
      write_triangle_mesh(path(name), m, enc);
      const TriangleMesh r = read_triangle_mesh(path(name));
      // Binary STL stores float32; every other writer is exact.
      const bool stl = std::string(name) == "d.stl";
      if (stl) expect_same_faces(m, r, enc == PlyEncoding::Binary ? 1e-6 : 0.0);
      else expect_same_mesh(m, r);
    }
  }
}

TEST_F(IoTest, PlyAsciiWithQuadsAndExtraProperties) {
  const std::string p = write("q.ply",
                              "ply\r\nformat ascii 1.0\r\ncomment made by hand\r\n"
                              "element vertex 5\r\nproperty float x\r\nproperty float y\r\nproperty float z\r\n"
                              "property float nx\r\nproperty float ny\r\nproperty float nz\r\n"
                              "property uchar red\r\nproperty uchar green\r\nproperty uchar blue\r\n"
                              "element face 2\r\nproperty list uchar int vertex_indices\r\nproperty uchar flags\r\n"
                              "element edge 1\r\nproperty int vertex1\r\nproperty int vertex2\r\n"
                              "end_header\r\n"
                              "0 0 0 0 0 1 255 0 0\r\n1 0 0 0 0 1 0 255 0\r\n1 1 0 0 0 1 0 0 255\r\n0 1 0 0 0 1 1 2 3\r\n"
                              "0.5 0.5 1 0 0 1 4 5 6\r\n"
                              "4 0 1 2 3 7\r\n3 0 1 4 0\r\n0 1\r\n");
  const TriangleMesh m = read_triangle_mesh(p);
  ASSERT_EQ(m.vertices.size(), 5u);
  ASSERT_EQ(m.faces.size(), 3u);   // quad -> 2 fan triangles, + 1
  EXPECT_EQ(m.faces[0], Eigen::Vector3i(0, 1, 2));
  EXPECT_EQ(m.faces[1], Eigen::Vector3i(0, 2, 3));
  EXPECT_EQ(m.faces[2], Eigen::Vector3i(0, 1, 4));
  EXPECT_EQ(m.vertices[4], Eigen::Vector3d(0.5, 0.5, 1));
}

TEST_F(IoTest, PlyBinaryBigEndianWithNormals) {
  std::string s = "ply\nformat binary_big_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                  "property float z\nproperty double nx\nelement face 1\nproperty list uchar uint vertex_indices\nend_header\n";
  auto put_be = [&s](auto v) {
    unsigned char b[sizeof(v)];
    std::memcpy(b, &v, sizeof(v));
    for (int i = sizeof(v) - 1; i >= 0; --i) s += static_cast<char>(b[i]);
  };
  const float xyz[3][3] = {{1.5f, 2, 3}, {4, 5.25f, 6}, {7, 8, -9.5f}};
  for (const auto& v : xyz) {
    for (float c : v) put_be(c);
    put_be(1.0);
  }
  put_be(static_cast<unsigned char>(3));
  for (unsigned v : {2u, 1u, 0u}) put_be(v);
  const TriangleMesh m = read_triangle_mesh(write("be.ply", s));
  ASSERT_EQ(m.vertices.size(), 3u);
  EXPECT_EQ(m.vertices[1], Eigen::Vector3d(4, 5.25, 6));
  EXPECT_EQ(m.vertices[2], Eigen::Vector3d(7, 8, -9.5));
  ASSERT_EQ(m.faces.size(), 1u);
  EXPECT_EQ(m.faces[0], Eigen::Vector3i(2, 1, 0));
}

TEST_F(IoTest, ObjForms) {
  const std::string p = write("m.obj",
                              "# comment\nmtllib x.mtl\no thing\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\n"
                              "vt 0 0\nvt 1 0\nvt 1 1\nvn 0 0 1\ng group\nusemtl red\ns off\n"
                              "f 1/1/1 2/2/1 3/3/1\nf 1//1 3//1 4//1\nf -4 -3 -2 -1\nf 1/1 2/2 3/3\n");
  const TriangleMesh m = read_triangle_mesh(p);
  ASSERT_EQ(m.vertices.size(), 4u);
  ASSERT_EQ(m.faces.size(), 5u);
  EXPECT_EQ(m.faces[1], Eigen::Vector3i(0, 2, 3));
  EXPECT_EQ(m.faces[2], Eigen::Vector3i(0, 1, 2));   // negative indices, fan of the quad
  EXPECT_EQ(m.faces[3], Eigen::Vector3i(0, 2, 3));
}

TEST_F(IoTest, StlAsciiMergesVertices) {
  const std::string p = write("s.stl",
                              "solid two\n facet normal 0 0 1\n  outer loop\n   vertex 0 0 0\n   vertex 1 0 0\n"
                              "   vertex 0 1 0\n  endloop\n endfacet\n facet normal 0 0 1\n  outer loop\n"
                              "   vertex 1 0 0\n   vertex 1 1 0\n   vertex 0 1 0\n  endloop\n endfacet\nendsolid two\n");
  const TriangleMesh m = read_triangle_mesh(p);
  EXPECT_EQ(m.vertices.size(), 4u);
  ASSERT_EQ(m.faces.size(), 2u);
  EXPECT_EQ(m.faces[1], Eigen::Vector3i(1, 3, 2));
}

TEST_F(IoTest, StlBinaryWhoseHeaderSaysSolid) {
  // A binary STL whose 80-byte header starts with "solid" (as some exporters write).
  TriangleMesh m = tetrahedron_surface();
  write_triangle_mesh(path("x.stl"), m, PlyEncoding::Binary);
  std::string bytes = read_text_file(path("x.stl"));
  bytes.replace(0, 5, "solid");
  const TriangleMesh r = read_triangle_mesh(write("solid.stl", bytes));
  expect_same_faces(m, r, 1e-6);
}

TEST_F(IoTest, OffWithCommentsAndColours) {
  const std::string p = write("m.off", "OFF\n# a square\n4 1 0\n0 0 0\n1 0 0\n1 1 0\n\n0 1 0\n4 0 1 2 3 255 0 0\n");
  const TriangleMesh m = read_triangle_mesh(p);
  EXPECT_EQ(m.vertices.size(), 4u);
  EXPECT_EQ(m.faces.size(), 2u);
  const std::string q = write("n.off", "OFF 3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n");
  EXPECT_EQ(read_triangle_mesh(q).faces.size(), 1u);
}

// ------------------------------------------------------------------------- tet meshes
TEST_F(IoTest, TetMeshVtuRoundTripWithData) {
  for (const TetMesh& m : {two_tets(), two_tets10()}) {
    VtkData data;
    data.point_data["displacement"].components = 3;
    for (std::size_t i = 0; i < m.nodes.size(); ++i)
      for (int c = 0; c < 3; ++c) data.point_data["displacement"].values.push_back(0.1 * i + c / 3.0);
    data.cell_data["stress"].values = {1.5, -2.25};
    write_tet_mesh_vtu(path("m.vtu"), m, data);
    VtkData back;
    const TetMesh r = read_tet_mesh(path("m.vtu"), &back);
    expect_same_tets(m, r);
    ASSERT_EQ(back.point_data.count("displacement"), 1u);
    EXPECT_EQ(back.point_data["displacement"].components, 3);
    EXPECT_EQ(back.point_data["displacement"].values, data.point_data["displacement"].values);
    EXPECT_EQ(back.cell_data["stress"].values, data.cell_data["stress"].values);
    EXPECT_EQ(back.cell_data.count("region"), 0u);   // labels went to mesh.labels
  }
}

TEST_F(IoTest, TetMeshMshRoundTrip) {
  for (const TetMesh& m : {two_tets(), two_tets10()}) {
    write_tet_mesh_msh(path("m.msh"), m);
    const TetMesh r = read_tet_mesh(path("m.msh"));
    expect_same_tets(m, r);
    ASSERT_EQ(r.surfaces.size(), 2u);
    EXPECT_EQ(r.surfaces[0].name, "skin");
    EXPECT_EQ(r.surfaces[0].tag, 5);
    EXPECT_EQ(r.surfaces[1].name, "chest wall");
    EXPECT_EQ(r.surfaces[0].triangles, m.surfaces[0].triangles);
    EXPECT_EQ(r.surfaces[1].triangles, m.surfaces[1].triangles);
  }
}

TEST_F(IoTest, SurfaceVtuRoundTrip) {
  const TriangleMesh m = tetrahedron_surface();
  VtkData d;
  d.point_data["T"].values = {1, 2, 3, 4};
  write_surface_vtu(path("s.vtu"), m, d);
  VtkData back;
  expect_same_mesh(m, read_surface_vtu(path("s.vtu"), &back));
  EXPECT_EQ(back.point_data["T"].values, d.point_data["T"].values);
}

TEST_F(IoTest, VtuSurfaceOrVolumeIsTold) {
  write_surface_vtu(path("s.vtu"), tetrahedron_surface());
  write_tet_mesh_vtu(path("t.vtu"), two_tets());
  std::ofstream(path("bad.vtu")) << "<VTKFile type=\"UnstructuredGrid\"><Unstr";
  EXPECT_TRUE(vtu_holds_surface(path("s.vtu")));
  EXPECT_FALSE(vtu_holds_surface(path("t.vtu")));
  EXPECT_FALSE(vtu_holds_surface(path("bad.vtu")));
  EXPECT_FALSE(vtu_holds_surface(path("missing.vtu")));
}

// ------------------------------------------------------------------------- landmarks
TEST_F(IoTest, LandmarkRoundTrips) {
  PointSet ps;
  ps.add("nipple", {1.25, -2.5, 1.0 / 3.0});
  ps.add("tumour, centroid", {-10, 20, 30});
  ps.add("sternum \"lower\"", {0.1, 0.2, 0.3});
  for (const char* name : {"l.csv", "l.fcsv"}) {
    write_landmarks(path(name), ps);
    const PointSet r = read_landmarks(path(name));
    ASSERT_EQ(r.size(), ps.size());
    for (std::size_t i = 0; i < ps.size(); ++i) {
      EXPECT_EQ(r.points[i].name, ps.points[i].name);
      EXPECT_EQ(r.points[i].position, ps.points[i].position);
    }
  }
}

// ------------------------------------------------------------------------- transforms
TEST_F(IoTest, AffineRoundTrips) {
  const AffineTransform a = AffineTransform::from_parameters({0.1, -0.2, 0.3}, {1, 2, 3}, {1.1, 0.9, 1.05}, {0.01, 0.02, 0.03},
                                                             {5, 6, 7});
  for (const char* name : {"a.txt", "a.mat", "a.tfm"}) {
    write_affine(path(name), a);
    const AffineTransform r = read_affine(path(name));
    EXPECT_LE((r.matrix() - a.matrix()).cwiseAbs().maxCoeff(), 1e-12) << name;
  }
}

// ------------------------------------------------------------------------- HDF5
TEST_F(IoTest, Hdf5FieldAndImageRoundTrip) {
  const Geometry g = oblique_grid();
  const DisplacementField u = ramp_field(g);
  write_field_h5(path("u.h5"), u);
  const DisplacementField r = read_field_h5(path("u.h5"));
  EXPECT_TRUE(r.geometry.congruent(g, 1e-12));
  EXPECT_EQ(r.voxels, u.voxels);
  ImageF img(g);
  for (std::size_t q = 0; q < img.voxels.size(); ++q) img.voxels[q] = 0.5f * q - 3;
  write_image_h5(path("i.h5"), img, "group/img");
  EXPECT_EQ(read_image_h5(path("i.h5"), "group/img").voxels, img.voxels);
}

// ------------------------------------------------------------------------- NIfTI by niftiio
namespace {
struct NimFree {
  void operator()(nifti_image* p) const { nifti_image_free(p); }
};
// A 4x3x2 image written by niftiio itself (not by regfem), to test our reader's rules.
struct RawNifti {
  std::unique_ptr<nifti_image, NimFree> nim;
  RawNifti(int datatype, int nt = 1, int nu = 1) {
    nifti_set_debug_level(0);
    int64_t dims[8] = {nu > 1 ? 5 : (nt > 1 ? 4 : 3), 4, 3, 2, nt, nu, 1, 1};
    nim.reset(nifti_make_new_nim(dims, datatype, 1));
    nim->pixdim[1] = nim->dx = 0.5;
    nim->pixdim[2] = nim->dy = 0.75;
    nim->pixdim[3] = nim->dz = 2.5;
    nim->qform_code = nim->sform_code = 0;
  }
  void sform(const Eigen::Matrix4d& m) {
    nim->sform_code = NIFTI_XFORM_SCANNER_ANAT;
    for (int r = 0; r < 4; ++r)
      for (int c = 0; c < 4; ++c) nim->sto_xyz.m[r][c] = m(r, c);
  }
  // qform: rotation about z by `angle`, offset (1,2,3), spacing from pixdim.
  void qform(double angle) {
    nim->qform_code = NIFTI_XFORM_SCANNER_ANAT;
    nim->quatern_b = 0;
    nim->quatern_c = 0;
    nim->quatern_d = std::sin(angle / 2);
    nim->qoffset_x = 1;
    nim->qoffset_y = 2;
    nim->qoffset_z = 3;
    nim->qfac = 1;
    nim->pixdim[0] = 1;
    nim->qto_xyz = nifti_quatern_to_dmat44(0, 0, nim->quatern_d, 1, 2, 3, nim->dx, nim->dy, nim->dz, 1);
  }
  template <class T>
  T* data() { return static_cast<T*>(nim->data); }
  std::string write(const std::string& path, int version = 1) {
    nifti_set_filenames(nim.get(), path.c_str(), 0, 1);
    if (version == 1) {
      nim->nifti_type = NIFTI_FTYPE_NIFTI1_1;
      nifti_image_write(nim.get());
      return path;
    }
    // niftiio 3.0.1's nifti_image_write drops the NIfTI-2 header, so let niftiio build the
    // header and write it ourselves: 540-byte header, 4-byte extension flag, data at 544.
    nim->nifti_type = NIFTI_FTYPE_NIFTI2_1;
    nifti_2_header h;
    EXPECT_EQ(nifti_convert_nim2n2hdr(nim.get(), &h), 0);
    h.vox_offset = 544;
    std::ofstream f(path, std::ios::binary);
    f.write(reinterpret_cast<const char*>(&h), sizeof(h));
    const char ext[4] = {0, 0, 0, 0};
    f.write(ext, 4);
    f.write(static_cast<const char*>(nim->data), static_cast<std::streamsize>(nim->nvox * nim->nbyper));
    return path;
  }
};
}  // namespace

TEST_F(IoTest, NiftiDatatypesAndScaling) {
  const int types[] = {NIFTI_TYPE_UINT8, NIFTI_TYPE_INT8, NIFTI_TYPE_INT16, NIFTI_TYPE_UINT16, NIFTI_TYPE_INT32,
                       NIFTI_TYPE_UINT32, NIFTI_TYPE_INT64, NIFTI_TYPE_UINT64, NIFTI_TYPE_FLOAT32, NIFTI_TYPE_FLOAT64};
  for (int dt : types) {
    RawNifti raw(dt);
    raw.nim->scl_slope = 0.5;
    raw.nim->scl_inter = -3;
    for (int q = 0; q < 24; ++q) {
      switch (dt) {
        case NIFTI_TYPE_UINT8: raw.data<uint8_t>()[q] = static_cast<uint8_t>(q * 10); break;
        case NIFTI_TYPE_INT8: raw.data<int8_t>()[q] = static_cast<int8_t>(q * 5 - 60); break;
        case NIFTI_TYPE_INT16: raw.data<int16_t>()[q] = static_cast<int16_t>(q * 1000 - 12000); break;
        case NIFTI_TYPE_UINT16: raw.data<uint16_t>()[q] = static_cast<uint16_t>(q * 2000); break;
        case NIFTI_TYPE_INT32: raw.data<int32_t>()[q] = q * 100000 - 1000000; break;
        case NIFTI_TYPE_UINT32: raw.data<uint32_t>()[q] = static_cast<uint32_t>(q) * 100000u; break;
        case NIFTI_TYPE_INT64: raw.data<int64_t>()[q] = q * 3 - 30; break;
        case NIFTI_TYPE_UINT64: raw.data<uint64_t>()[q] = static_cast<uint64_t>(q) * 7; break;
        case NIFTI_TYPE_FLOAT32: raw.data<float>()[q] = q * 0.25f - 1; break;
        case NIFTI_TYPE_FLOAT64: raw.data<double>()[q] = q * 0.125 - 2; break;
      }
    }
    const std::string p = raw.write(path(std::to_string(dt).append(".nii.gz")));
    const ImageF img = read_image(p);
    EXPECT_EQ(read_nifti_header(p).datatype, dt);
    ASSERT_EQ(img.voxels.size(), 24u);
    for (int q = 0; q < 24; ++q) {
      double v = 0;
      switch (dt) {
        case NIFTI_TYPE_UINT8: v = q * 10; break;
        case NIFTI_TYPE_INT8: v = q * 5 - 60; break;
        case NIFTI_TYPE_INT16: v = q * 1000 - 12000; break;
        case NIFTI_TYPE_UINT16: v = q * 2000; break;
        case NIFTI_TYPE_INT32: v = q * 100000 - 1000000; break;
        case NIFTI_TYPE_UINT32: v = q * 100000.0; break;
        case NIFTI_TYPE_INT64: v = q * 3 - 30; break;
        case NIFTI_TYPE_UINT64: v = q * 7; break;
        case NIFTI_TYPE_FLOAT32: v = q * 0.25 - 1; break;
        case NIFTI_TYPE_FLOAT64: v = q * 0.125 - 2; break;
      }
      EXPECT_FLOAT_EQ(img.voxels[q], static_cast<float>(v * 0.5 - 3)) << "datatype " << dt << " voxel " << q;
    }
  }
  // scl_slope 0 means "no scaling" (NIfTI rule).
  RawNifti raw(NIFTI_TYPE_INT16);
  raw.nim->scl_slope = 0;
  raw.nim->scl_inter = 100;
  raw.data<int16_t>()[5] = 42;
  EXPECT_EQ(read_image(raw.write(path("s0.nii"))).voxels[5], 42.0f);
}

TEST_F(IoTest, NiftiSformTakesPrecedenceOverQform) {
  Eigen::Matrix4d s = Eigen::Matrix4d::Identity();
  s.topLeftCorner<3, 3>() = Eigen::Vector3d(-0.5, 0.75, 2.5).asDiagonal();
  s.topRightCorner<3, 1>() = Eigen::Vector3d(10, -20, 30);
  {  // sform only
    RawNifti raw(NIFTI_TYPE_FLOAT32);
    raw.sform(s);
    const Geometry g = read_image(raw.write(path("s.nii"))).geometry;
    EXPECT_LE((g.index_to_world() - s).cwiseAbs().maxCoeff(), 1e-6);
  }
  {  // qform only: rotation about z by 30 degrees
    RawNifti raw(NIFTI_TYPE_FLOAT32);
    raw.qform(M_PI / 6);
    const Geometry g = read_image(raw.write(path("q.nii"))).geometry;
    const Eigen::Matrix3d R = Eigen::AngleAxisd(M_PI / 6, Eigen::Vector3d::UnitZ()).toRotationMatrix();
    EXPECT_LE((g.direction - R).cwiseAbs().maxCoeff(), 1e-6);
    EXPECT_LE((g.spacing - Eigen::Vector3d(0.5, 0.75, 2.5)).norm(), 1e-6);
    EXPECT_LE((g.origin - Eigen::Vector3d(1, 2, 3)).norm(), 1e-6);
  }
  {  // both: the sform wins
    RawNifti raw(NIFTI_TYPE_FLOAT32);
    raw.qform(M_PI / 6);
    raw.sform(s);
    const Geometry g = read_image(raw.write(path("b.nii"))).geometry;
    EXPECT_LE((g.index_to_world() - s).cwiseAbs().maxCoeff(), 1e-6);
  }
  {  // neither: spacing only (NIfTI method 1)
    RawNifti raw(NIFTI_TYPE_FLOAT32);
    const Geometry g = read_image(raw.write(path("n.nii"))).geometry;
    EXPECT_LE((g.spacing - Eigen::Vector3d(0.5, 0.75, 2.5)).norm(), 1e-6);
    EXPECT_EQ(g.direction, Eigen::Matrix3d::Identity());
    EXPECT_EQ(g.origin, Eigen::Vector3d::Zero());
  }
}

TEST_F(IoTest, Nifti2ReadAndFieldRoundTrip) {
  RawNifti raw(NIFTI_TYPE_FLOAT64);
  raw.qform(0.2);
  for (int q = 0; q < 24; ++q) raw.data<double>()[q] = q * 1.5;
  const std::string p = raw.write(path("v2.nii"), 2);
  EXPECT_EQ(read_nifti_header(p).nifti_version, 2);
  const ImageF img = read_image(p);
  EXPECT_EQ(img.voxels[23], 34.5f);
  EXPECT_LE((img.geometry.origin - Eigen::Vector3d(1, 2, 3)).norm(), 1e-6);

  // Our NIfTI-2 writer, plain and gzipped, int16 and float32.
  ImageF im(oblique_grid());
  for (std::size_t q = 0; q < im.voxels.size(); ++q) im.voxels[q] = static_cast<float>(q) - 7.0f;
  for (const char* name : {"w2.nii", "w2.nii.gz"})
    for (VoxelType t : {VoxelType::Float32, VoxelType::Int16}) {
      write_image_nifti2(path(name), im, t);
      EXPECT_EQ(read_nifti_header(path(name)).nifti_version, 2);
      const ImageF back = read_image(path(name));
      EXPECT_EQ(back.voxels, im.voxels);
      EXPECT_TRUE(back.geometry.congruent(im.geometry, 1e-5));
    }

  const DisplacementField u = ramp_field(oblique_grid());
  write_field(path("u.nii.gz"), u);
  const NiftiHeaderInfo h = read_nifti_header(path("u.nii.gz"));
  EXPECT_EQ(h.intent_code, NIFTI_INTENT_DISPVECT);
  EXPECT_EQ(h.dims[0], 5);
  EXPECT_EQ(h.dims[4], 1);
  EXPECT_EQ(h.dims[5], 3);
  const DisplacementField r = read_field(path("u.nii.gz"));
  EXPECT_EQ(r.voxels, u.voxels);   // bit-exact
  EXPECT_TRUE(r.geometry.congruent(u.geometry, 1e-5));
}

// ------------------------------------------------------------------------- hand-written tet meshes
TEST_F(IoTest, Gmsh22HandWrittenWithTagsAndNames) {
  // Node tags 10..50 (not 1..N), a node used by no tet (tag 99), a line element, physical names.
  const std::string p = write("h22.msh",
                              "$MeshFormat\n2.2 0 8\n$EndMeshFormat\n"
                              "$PhysicalNames\n3\n2 7 \"skin surface\"\n2 8 \"pectoral\"\n3 1 \"fat\"\n$EndPhysicalNames\n"
                              "$Nodes\n6\n10 0 0 0\n20 1 0 0\n99 5 5 5\n30 0 1 0\n40 0 0 1\n50 1 1 1\n$EndNodes\n"
                              "$Elements\n5\n1 1 2 0 1 10 20\n2 2 2 7 1 10 30 20\n3 2 2 8 2 20 50 40\n"
                              "4 4 2 1 1 10 20 30 40\n5 4 2 2 2 20 30 40 50\n$EndElements\n"
                              "$NodeData\n1\n\"ignored\"\n0\n0\n$EndNodeData\n");
  const TetMesh m = read_tet_mesh(p);
  ASSERT_EQ(m.nodes.size(), 5u);   // tag 99 dropped
  EXPECT_EQ(m.nodes[2], Eigen::Vector3d(0, 1, 0));
  ASSERT_EQ(m.tets.size(), 2u);
  EXPECT_EQ(m.tets[1], (std::vector<int>{1, 2, 3, 4}));
  EXPECT_EQ(m.labels, (std::vector<int>{1, 2}));
  ASSERT_EQ(m.surfaces.size(), 2u);
  EXPECT_EQ(m.surfaces[0].name, "skin surface");
  EXPECT_EQ(m.surfaces[0].tag, 7);
  EXPECT_EQ(m.surfaces[0].triangles[0], Eigen::Vector3i(0, 2, 1));
  EXPECT_EQ(m.surfaces[1].name, "pectoral");
}

TEST_F(IoTest, Gmsh41HandWrittenTet10) {
  // One 10-node tet in Gmsh order: edge nodes (0,1)(1,2)(0,2)(0,3)(2,3)(1,3).
  const std::string p = write("h41.msh",
                              "$MeshFormat\n4.1 0 8\n$EndMeshFormat\n"
                              "$PhysicalNames\n2\n2 4 \"skin\"\n3 12 \"gland\"\n$EndPhysicalNames\n"
                              "$Entities\n0 0 1 1\n"
                              "3 0 0 0 1 1 0 1 4 3 1 2 3\n"
                              "1 0 0 0 1 1 1 1 12 1 3\n$EndEntities\n"
                              "$Nodes\n1 10 101 110\n3 1 0 10\n"
                              "101\n102\n103\n104\n105\n106\n107\n108\n109\n110\n"
                              "0 0 0\n2 0 0\n0 2 0\n0 0 2\n1 0 0\n1 1 0\n0 1 0\n0 0 1\n0 1 1\n1 0 1\n"
                              "$EndNodes\n"
                              "$Elements\n2 2 1 2\n2 3 9 1\n1 101 103 102 107 106 105\n"
                              "3 1 11 1\n2 101 102 103 104 105 106 107 108 109 110\n$EndElements\n");
  const TetMesh m = read_tet_mesh(p);
  ASSERT_EQ(m.nodes_per_tet, 10);
  ASSERT_EQ(m.tets.size(), 1u);
  EXPECT_EQ(m.labels, (std::vector<int>{12}));   // physical tag of volume entity 1
  const auto& t = m.tets[0];
  // TetMesh order: edge nodes (0,1)(1,2)(0,2)(0,3)(1,3)(2,3) at the midpoints of those edges.
  static const int edges[6][2] = {{0, 1}, {1, 2}, {0, 2}, {0, 3}, {1, 3}, {2, 3}};
  for (int e = 0; e < 6; ++e)
    EXPECT_EQ(m.nodes[t[4 + e]], 0.5 * (m.nodes[t[edges[e][0]]] + m.nodes[t[edges[e][1]]])) << "edge " << e;
  ASSERT_EQ(m.surfaces.size(), 1u);
  EXPECT_EQ(m.surfaces[0].name, "skin");
  EXPECT_EQ(m.surfaces[0].triangles[0], Eigen::Vector3i(0, 2, 1));
  EXPECT_GT(m.tet_volume(0), 0);
}

TEST_F(IoTest, VtuHandWrittenAsciiAndAppended) {
  const std::string ascii = write("a.vtu",
                                  "<?xml version=\"1.0\"?>\n<VTKFile type=\"UnstructuredGrid\" version=\"0.1\">\n"
                                  "<UnstructuredGrid><Piece NumberOfPoints=\"4\" NumberOfCells=\"2\">\n"
                                  "<CellData Scalars=\"region\"><DataArray type=\"Int32\" Name=\"region\" format=\"ascii\">4 9</DataArray></CellData>\n"
                                  "<Points><DataArray type=\"Float32\" NumberOfComponents=\"3\" format=\"ascii\">\n"
                                  "0 0 0 1 0 0 0 1 0 0 0 1</DataArray></Points>\n<Cells>\n"
                                  "<DataArray type=\"Int32\" Name=\"connectivity\" format=\"ascii\">0 1 2 3 0 1 2</DataArray>\n"
                                  "<DataArray type=\"Int32\" Name=\"offsets\" format=\"ascii\">4 7</DataArray>\n"
                                  "<DataArray type=\"UInt8\" Name=\"types\" format=\"ascii\">10 5</DataArray>\n"
                                  "</Cells></Piece></UnstructuredGrid></VTKFile>\n");
  const TetMesh m = read_tet_mesh(ascii);
  ASSERT_EQ(m.tets.size(), 1u);   // the triangle cell is not a tet
  EXPECT_EQ(m.labels, (std::vector<int>{4}));
  EXPECT_EQ(read_surface_vtu(ascii).faces.size(), 1u);

  // Appended raw data, UInt32 headers (what ParaView writes without compression).
  std::string app;
  auto block = [&app](const std::string& bytes) {
    const std::size_t off = app.size();
    const uint32_t n = static_cast<uint32_t>(bytes.size());
    app.append(reinterpret_cast<const char*>(&n), 4);
    app += bytes;
    return off;
  };
  auto bytes_of = [](const auto& v) { return std::string(reinterpret_cast<const char*>(v.data()), v.size() * sizeof(v[0])); };
  const std::vector<double> pts = {0, 0, 0, 2, 0, 0, 0, 2, 0, 0, 0, 2};
  const std::vector<int64_t> conn = {0, 1, 2, 3}, offs = {4};
  const std::vector<uint8_t> types = {10};
  const std::vector<float> temp = {1, 2, 3, 4};
  const auto o_pts = block(bytes_of(pts)), o_conn = block(bytes_of(conn)), o_offs = block(bytes_of(offs)),
             o_types = block(bytes_of(types)), o_temp = block(bytes_of(temp));
  const std::string xml = std::string("<VTKFile type=\"UnstructuredGrid\" version=\"1.0\" byte_order=\"LittleEndian\">\n") +
                          "<UnstructuredGrid><Piece NumberOfPoints=\"4\" NumberOfCells=\"1\">\n"
                          "<PointData><DataArray type=\"Float32\" Name=\"T\" format=\"appended\" offset=\"" + std::to_string(o_temp) + "\"/></PointData>\n"
                          "<Points><DataArray type=\"Float64\" NumberOfComponents=\"3\" format=\"appended\" offset=\"" + std::to_string(o_pts) + "\"/></Points>\n"
                          "<Cells><DataArray type=\"Int64\" Name=\"connectivity\" format=\"appended\" offset=\"" + std::to_string(o_conn) + "\"/>\n"
                          "<DataArray type=\"Int64\" Name=\"offsets\" format=\"appended\" offset=\"" + std::to_string(o_offs) + "\"/>\n"
                          "<DataArray type=\"UInt8\" Name=\"types\" format=\"appended\" offset=\"" + std::to_string(o_types) + "\"/>\n"
                          "</Cells></Piece></UnstructuredGrid>\n<AppendedData encoding=\"raw\">\n_" + app + "\n</AppendedData>\n</VTKFile>\n";
  VtkData d;
  const TetMesh a = read_tet_mesh(write("b.vtu", xml), &d);
  EXPECT_EQ(a.nodes[3], Eigen::Vector3d(0, 0, 2));
  EXPECT_EQ(d.point_data["T"].values, (std::vector<double>{1, 2, 3, 4}));
  EXPECT_TRUE(a.labels.empty());
}

// ------------------------------------------------------------------------- hand-written landmarks
TEST_F(IoTest, CsvLandmarksWithHeaderCommentsAndQuotes) {
  const std::string p = write("l.csv", "# landmarks\nname,x,y,z\n\nnipple, 1.5 ,2,3\r\n \"a, b\" ,-1e1,0,+4\n");
  const PointSet ps = read_landmarks(p);
  ASSERT_EQ(ps.size(), 2u);
  EXPECT_EQ(ps.points[0].position, Eigen::Vector3d(1.5, 2, 3));
  EXPECT_EQ(ps.points[1].name, "a, b");
  EXPECT_EQ(ps.points[1].position, Eigen::Vector3d(-10, 0, 4));
  const auto w = read_weights(write("w.csv", "name,weight\nnipple,2.5\ntumour,0\n"));
  ASSERT_EQ(w.size(), 2u);
  EXPECT_EQ(w[0].second, 2.5);
  EXPECT_EQ(w[1].first, "tumour");
}

TEST_F(IoTest, FcsvLpsAndRas) {
  const std::string body = "# columns = id,x,y,z,ow,ox,oy,oz,vis,sel,lock,label,desc,associatedNodeID\n"
                           "vtkMRMLMarkupsFiducialNode_0,10.5,-20,30,0,0,0,1,1,1,0,nipple,\"a, desc\",vtkMRMLScalarVolumeNode1\n"
                           "vtkMRMLMarkupsFiducialNode_1,-1,2,-3,0,0,0,1,1,1,0,,,\n";
  for (const char* cs : {"LPS", "1"}) {
    const PointSet ps = read_landmarks(write("lps.fcsv", std::string("# Markups fiducial file version = 4.11\n# CoordinateSystem = ") + cs + "\n" + body));
    ASSERT_EQ(ps.size(), 2u);
    EXPECT_EQ(ps.points[0].name, "nipple");
    EXPECT_EQ(ps.points[0].position, Eigen::Vector3d(-10.5, 20, 30));   // LPS -> RAS
    EXPECT_EQ(ps.points[1].name, "vtkMRMLMarkupsFiducialNode_1");        // empty label -> id
    EXPECT_EQ(ps.points[1].position, Eigen::Vector3d(1, -2, -3));
  }
  for (const char* cs : {"RAS", "0"}) {
    const PointSet ps = read_landmarks(write("ras.fcsv", std::string("# CoordinateSystem = ") + cs + "\n" + body));
    EXPECT_EQ(ps.points[0].position, Eigen::Vector3d(10.5, -20, 30));
  }
  // Slicer 4.10 files have no CoordinateSystem line and no columns line: RAS, default columns.
  const PointSet old = read_landmarks(write("old.fcsv", "# Markups fiducial file version = 4.10\n"
                                                        "vtkMRMLMarkupsFiducialNode_0,1,2,3,0,0,0,1,1,1,0,F-1,,\n"));
  EXPECT_EQ(old.points[0].name, "F-1");
  EXPECT_EQ(old.points[0].position, Eigen::Vector3d(1, 2, 3));
}

// ------------------------------------------------------------------------- ITK transforms
TEST_F(IoTest, ItkTfmOfKnownRotationAndTranslationMatchesHandComputation) {
  // RAS transform: rotate 30 degrees about x, then translate by (1, 2, 3) mm.
  const double a = M_PI / 6, c = std::cos(a), s = std::sin(a);
  Eigen::Matrix4d ras = Eigen::Matrix4d::Identity();
  ras.topLeftCorner<3, 3>() << 1, 0, 0, 0, c, -s, 0, s, c;
  ras.topRightCorner<3, 1>() << 1, 2, 3;
  write_affine(path("r.tfm"), AffineTransform(ras));
  // By hand, F = diag(-1,-1,1): A_lps = F A F = [1 0 0; 0 c s; 0 -s c], t_lps = F t = (-1, -2, 3).
  const double expected[12] = {1, 0, 0, 0, c, s, 0, -s, c, -1, -2, 3};
  const std::string text = read_text_file(path("r.tfm"));
  EXPECT_NE(text.find("#Insight Transform File V1.0"), std::string::npos);
  EXPECT_NE(text.find("Transform: AffineTransform_double_3_3"), std::string::npos);
  EXPECT_NE(text.find("FixedParameters: 0 0 0"), std::string::npos);
  const auto at = text.find("Parameters: ");
  ASSERT_NE(at, std::string::npos);
  std::istringstream in(text.substr(at + 12));
  for (int k = 0; k < 12; ++k) {
    double v;
    in >> v;
    EXPECT_NEAR(v, expected[k], 1e-15) << "parameter " << k;
  }
  // A point maps as by hand: x = (10, 20, 30) RAS -> (10, c*20 - s*30 + 2, s*20 + c*30 + 3) + (1,0,0).
  const AffineTransform r = read_affine(path("r.tfm"));
  const Eigen::Vector3d y = r.apply(Eigen::Vector3d(10, 20, 30));
  EXPECT_LE((y - Eigen::Vector3d(11, c * 20 - s * 30 + 2, s * 20 + c * 30 + 3)).norm(), 1e-12);
}

TEST_F(IoTest, ItkTfmVariantsWithCentre) {
  // Euler3D (ZXY order), angle about z only, centre (10, 0, 0) LPS, translation (0, 5, 0) LPS.
  const double a = 0.25;
  const std::string p = write("e.tfm", "#Insight Transform File V1.0\n#Transform 0\nTransform: Euler3DTransform_double_3_3\n"
                                       "Parameters: 0 0 0.25 0 5 0\nFixedParameters: 10 0 0 0\n");
  const AffineTransform e = read_affine(p);
  // LPS point (20, 0, 7) = RAS (-20, 0, 7): y_lps = R (x - c) + c + t = (10 + 10cos a, 10 sin a + 5, 7).
  const Eigen::Vector3d y_lps(10 + 10 * std::cos(a), 10 * std::sin(a) + 5, 7);
  const Eigen::Vector3d y = e.apply(Eigen::Vector3d(-20, 0, 7));
  EXPECT_LE((y - Eigen::Vector3d(-y_lps[0], -y_lps[1], y_lps[2])).norm(), 1e-12);
  // The same as a MatrixOffsetTransformBase and as a VersorRigid3D.
  const double cz = std::cos(a), sz = std::sin(a);
  std::ostringstream mo;
  mo.precision(17);
  mo << "#Insight Transform File V1.0\nTransform: MatrixOffsetTransformBase_double_3_3\nParameters: " << cz << " " << -sz
     << " 0 " << sz << " " << cz << " 0 0 0 1 0 5 0\nFixedParameters: 10 0 0\n";
  EXPECT_LE((read_affine(write("m.tfm", mo.str())).matrix() - e.matrix()).cwiseAbs().maxCoeff(), 1e-12);
  std::ostringstream vr;
  vr.precision(17);
  vr << "#Insight Transform File V1.0\nTransform: VersorRigid3DTransform_double_3_3\nParameters: 0 0 " << std::sin(a / 2)
     << " 0 5 0\nFixedParameters: 10 0 0\n";
  EXPECT_LE((read_affine(write("v.tfm", vr.str())).matrix() - e.matrix()).cwiseAbs().maxCoeff(), 1e-12);
  // Composite: T0 ∘ T1 (T1 first).
  const std::string comp = write("c.tfm", "#Insight Transform File V1.0\n#Transform 0\nTransform: CompositeTransform_double_3\n"
                                          "#Transform 1\nTransform: TranslationTransform_double_3_3\nParameters: 1 2 3\nFixedParameters:\n"
                                          "#Transform 2\nTransform: ScaleTransform_double_3_3\nParameters: 2 2 2\nFixedParameters: 0 0 0\n");
  // LPS: y = 2x + (1,2,3); RAS point (1,1,1) = LPS (-1,-1,1) -> (-1, 0, 5) LPS = (1, 0, 5) RAS.
  EXPECT_LE((read_affine(comp).apply(Eigen::Vector3d(1, 1, 1)) - Eigen::Vector3d(1, 0, 5)).norm(), 1e-12);
}

TEST_F(IoTest, ReadTransformByExtension) {
  const Geometry g = oblique_grid();
  const DisplacementField u = ramp_field(g);
  write_field(path("u.nii.gz"), u);
  write_field_h5(path("u.h5"), u);
  write_affine(path("a.txt"), AffineTransform::from_parameters({0, 0, 0.1}, {1, 2, 3}));
  const Eigen::Vector3d x = g.voxel_world(2, 1, 1);
  const Eigen::Vector3d expect = x + u.at(2, 1, 1).cast<double>();
  EXPECT_LE((read_transform(path("u.nii.gz"))->apply(x) - expect).norm(), 1e-4);
  EXPECT_LE((read_transform(path("u.h5"))->apply(x) - expect).norm(), 1e-4);
  EXPECT_NE(dynamic_cast<const AffineTransform*>(read_transform(path("a.txt")).get()), nullptr);
}

// ------------------------------------------------------------------------- HDF5 writer
TEST_F(IoTest, H5WriterGroupsAttributesAndAppend) {
  const Geometry g = oblique_grid();
  {
    H5Writer w(path("bulk.h5"));
    w.set_compression(4);
    w.write_field("case_0001/u_gt", ramp_field(g));
    Mask m(g, 1);
    w.write_mask("case_0001/mask_p", m);
    w.set_attribute("case_0001", "seed", std::int64_t{17});
    w.set_attribute("case_0001", "note", std::string("prone→supine"));
    w.set_attribute("", "version", 2.5);
    EXPECT_FALSE(fs::exists(path("bulk.h5")));   // nothing at the final path before commit
    w.commit();
  }
  {
    H5Writer w(path("bulk.h5"), H5Writer::Mode::Append);
    ImageF img(g, 2.0f);
    w.write_image("case_0002/sdf_p", img);
    expect_error([&] { w.write_image("case_0002/sdf_p", img); }, path("bulk.h5"), "already exists");
    w.commit();
  }
  H5Reader r(path("bulk.h5"));
  EXPECT_EQ(r.list(), (std::vector<std::string>{"case_0001", "case_0002"}));
  EXPECT_EQ(r.shape("case_0001/u_gt"), (std::vector<std::uint64_t>{3, 3, 4, 5}));
  EXPECT_EQ(r.attribute_double("case_0001", "seed"), 17);
  EXPECT_EQ(r.attribute_string("case_0001", "note"), "prone→supine");
  EXPECT_EQ(r.attribute_string("case_0001/u_gt", "convention"), "F(x)=M(x+u(x)) mm RAS");
  EXPECT_EQ(r.attribute_double("", "version"), 2.5);
  EXPECT_EQ(r.read_field("case_0001/u_gt").voxels, ramp_field(g).voxels);
  EXPECT_EQ(r.read_image("case_0002/sdf_p").voxels[7], 2.0f);
  EXPECT_TRUE(r.geometry("case_0001/mask_p").congruent(g, 1e-12));
  expect_error([&] { r.read_field("case_0009/u"); }, path("bulk.h5"), "case_0009/u");
  expect_error([&] { r.read_field("case_0002/sdf_p"); }, path("bulk.h5"), "case_0002/sdf_p");
  // A writer dropped without commit leaves the file untouched and no temporary behind.
  const auto before = files();
  {
    H5Writer w(path("bulk.h5"), H5Writer::Mode::Append);
    w.write_image("case_0003/sdf_p", ImageF(g));
  }
  EXPECT_EQ(files(), before);
  EXPECT_FALSE(H5Reader(path("bulk.h5")).exists("case_0003"));
}

// ------------------------------------------------------------------------- bad inputs
TEST_F(IoTest, BadNifti) {
  const Geometry g = oblique_grid();
  ImageF img(g, 1.0f);
  write_image(path("ok.nii.gz"), img);
  const std::string gz = read_text_file(path("ok.nii.gz"));
  const std::string trunc = write("trunc.nii.gz", gz.substr(0, gz.size() / 2));
  expect_error([&] { read_image(trunc); }, trunc);
  const std::string corrupt = write("corrupt.nii", std::string(400, '\x7f'));
  expect_error([&] { read_image(corrupt); }, corrupt, "header");
  for (float bad : {0.0f, -1.0f, std::nanf("")}) {
    // niftiio repairs pixdim on writing, so patch the stored header: pixdim[2] at byte 84.
    RawNifti raw(NIFTI_TYPE_FLOAT32);
    std::string bytes = read_text_file(raw.write(path("spacing.nii")));
    std::memcpy(bytes.data() + 76 + 4 * 2, &bad, 4);
    const std::string p = write("spacing.nii", bytes);
    SCOPED_TRACE("pixdim " + std::to_string(bad));
    expect_error([&] { read_image(p); }, p, "spacing");
  }
  {
    RawNifti raw(NIFTI_TYPE_FLOAT32);
    Eigen::Matrix4d s = Eigen::Matrix4d::Identity();
    s(2, 2) = 0;   // sform with a zero column
    raw.sform(s);
    const std::string p = raw.write(path("sform0.nii"));
    expect_error([&] { read_image(p); }, p, "spacing");
  }
  {
    RawNifti raw(NIFTI_TYPE_FLOAT32);
    raw.data<float>()[7] = std::nanf("");
    const std::string p = raw.write(path("nan.nii"));
    expect_error([&] { read_image(p); }, p, "NaN");
    EXPECT_TRUE(std::isnan(read_image(p, true).voxels[7]));
  }
  {
    RawNifti raw(NIFTI_TYPE_FLOAT32, 2);   // 4-D, two volumes
    const std::string p = raw.write(path("4d.nii"));
    expect_error([&] { read_image(p); }, p, "volumes");
    expect_error([&] { read_field(p); }, p, "displacement");
  }
  expect_error([&] { read_field(path("ok.nii.gz")); }, path("ok.nii.gz"), "displacement");
  expect_error([&] { read_image(path("missing.nii")); }, path("missing.nii"), "no such file");
  fs::create_directories(path("dir.nii"));
  expect_error([&] { read_image(path("dir.nii")); }, path("dir.nii"), "directory");
}

TEST_F(IoTest, BadTriangleMeshes) {
  const TriangleMesh m = tetrahedron_surface();
  write_triangle_mesh(path("ok.ply"), m, PlyEncoding::Binary);
  write_triangle_mesh(path("ok.stl"), m, PlyEncoding::Binary);
  const std::string ply = read_text_file(path("ok.ply")), stl = read_text_file(path("ok.stl"));
  const std::string tp = write("trunc.ply", ply.substr(0, ply.size() - 7));
  expect_error([&] { read_triangle_mesh(tp); }, tp, "truncated");
  const std::string ts = write("trunc.stl", stl.substr(0, stl.size() - 20));
  expect_error([&] { read_triangle_mesh(ts); }, ts, "truncated");
  const std::string ts2 = write("tiny.stl", stl.substr(0, 40));
  expect_error([&] { read_triangle_mesh(ts2); }, ts2, "truncated");
  const std::string obj = write("bad.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n");
  expect_error([&] { read_triangle_mesh(obj); }, obj, "line 4");
  const std::string obj2 = write("neg.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf -1 -2 -4\n");
  expect_error([&] { read_triangle_mesh(obj2); }, obj2, "out of range");
  const std::string objn = write("nan.obj", "v 0 nan 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n");
  expect_error([&] { read_triangle_mesh(objn); }, objn, "line 1");
  const std::string off = write("bad.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n");
  expect_error([&] { read_triangle_mesh(off); }, off, "line 6");
  const std::string offs = write("short.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n");
  expect_error([&] { read_triangle_mesh(offs); }, offs, "ends early");
  const std::string plya = write("bad.ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                                            "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
                                            "0 0 0\n1 0 0\n0 1 0\n3 0 1 5\n");
  expect_error([&] { read_triangle_mesh(plya); }, plya, "vertex 5");
  const std::string plyh = write("hdr.ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n");
  expect_error([&] { read_triangle_mesh(plyh); }, plyh, "end_header");
  const std::string stla = write("bad.stl", "solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 zero\n");
  expect_error([&] { read_triangle_mesh(stla); }, stla, "line 4");
  const std::string empty = write("empty.obj", "# nothing\n");
  expect_error([&] { read_triangle_mesh(empty); }, empty, "no vertices");
  expect_error([&] { read_triangle_mesh(path("missing.ply")); }, path("missing.ply"), "no such file");
  fs::create_directories(path("dir.stl"));
  expect_error([&] { read_triangle_mesh(path("dir.stl")); }, path("dir.stl"), "directory");
  expect_error([&] { read_triangle_mesh(path("x.foo")); }, path("x.foo"), "format");
}

TEST_F(IoTest, BadTetMeshes) {
  const std::string head = "$MeshFormat\n2.2 0 8\n$EndMeshFormat\n";
  const std::string nodes = "$Nodes\n4\n1 0 0 0\n2 1 0 0\n3 0 1 0\n4 0 0 1\n$EndNodes\n";
  const std::string bin = write("bin.msh", "$MeshFormat\n2.2 1 8\n$EndMeshFormat\n");
  expect_error([&] { read_tet_mesh(bin); }, bin, "binary");
  const std::string v3 = write("v3.msh", "$MeshFormat\n3.0 0 8\n$EndMeshFormat\n");
  expect_error([&] { read_tet_mesh(v3); }, v3, "version");
  const std::string missing = write("node.msh", head + nodes + "$Elements\n1\n1 4 2 1 1 1 2 3 9\n$EndElements\n");
  expect_error([&] { read_tet_mesh(missing); }, missing, "line 13");
  const std::string hex = write("hex.msh", head + nodes + "$Elements\n1\n1 5 2 1 1 1 2 3 4 1 2 3 4\n$EndElements\n");
  expect_error([&] { read_tet_mesh(hex); }, hex, "volume element");
  const std::string trunc = write("trunc.msh", head + "$Nodes\n4\n1 0 0 0\n2 1 0 0\n");
  expect_error([&] { read_tet_mesh(trunc); }, trunc, "ends early");
  const std::string notets = write("notets.msh", head + nodes + "$Elements\n1\n1 2 2 1 1 1 2 3\n$EndElements\n");
  expect_error([&] { read_tet_mesh(notets); }, notets, "no tetrahedra");
  const std::string count = write("count.msh", head + nodes + "$Elements\n1\n1 4 2 1 1 1 2 3\n$EndElements\n");
  expect_error([&] { read_tet_mesh(count); }, count, "line 13");
  // VTU: truncated base64, wrong value count, broken XML.
  write_tet_mesh_vtu(path("ok.vtu"), two_tets());
  std::string vtu = read_text_file(path("ok.vtu"));
  const auto at = vtu.find("format=\"binary\">");
  std::string cut = vtu;
  cut.erase(at + 30, 40);
  const std::string tv = write("trunc.vtu", cut);
  expect_error([&] { read_tet_mesh(tv); }, tv);
  const std::string half = write("half.vtu", vtu.substr(0, vtu.size() / 2));
  expect_error([&] { read_tet_mesh(half); }, half);
  const std::string np = write("np.vtu", std::string(vtu).replace(vtu.find("NumberOfPoints=\"5\""), 18, "NumberOfPoints=\"6\""));
  expect_error([&] { read_tet_mesh(np); }, np, "expected 18");
  expect_error([&] { read_tet_mesh(path("none.vtu")); }, path("none.vtu"), "no such file");
  // Writers refuse data arrays of the wrong length.
  VtkData d;
  d.point_data["u"].values = {1, 2};
  expect_error([&] { write_tet_mesh_vtu(path("w.vtu"), two_tets(), d); }, path("w.vtu"), "'u'");
  EXPECT_FALSE(fs::exists(path("w.vtu")));
}

TEST_F(IoTest, BadLandmarksAndTransforms) {
  const std::string f1 = write("bad.fcsv", "# CoordinateSystem = LPS\nvtkMRMLMarkupsFiducialNode_0,1,two,3,0,0,0,1,1,1,0,A,,\n");
  expect_error([&] { read_landmarks(f1); }, f1, "line 2");
  const std::string f2 = write("cs.fcsv", "# CoordinateSystem = IJK\n");
  expect_error([&] { read_landmarks(f2); }, f2, "CoordinateSystem");
  const std::string f3 = write("few.fcsv", "# CoordinateSystem = RAS\nid0,1,2\n");
  expect_error([&] { read_landmarks(f3); }, f3, "fields");
  const std::string f4 = write("dup.fcsv", "a,1,2,3,0,0,0,1,1,1,0,X,,\nb,1,2,3,0,0,0,1,1,1,0,X,,\n");
  expect_error([&] { read_landmarks(f4); }, f4, "duplicate");
  const std::string c1 = write("few.csv", "name,x,y,z\nnipple,1,2\n");
  expect_error([&] { read_landmarks(c1); }, c1, "line 2");
  const std::string c2 = write("nan.csv", "nipple,1,nan,3\n");
  expect_error([&] { read_landmarks(c2); }, c2, "not finite");
  const std::string c3 = write("dup.csv", "a,1,2,3\na,4,5,6\n");
  expect_error([&] { read_landmarks(c3); }, c3, "duplicate");
  const std::string c4 = write("num.csv", "a,1,2,3\nb,4,5,x\n");
  expect_error([&] { read_landmarks(c4); }, c4, "line 2");
  const std::string c5 = write("empty.csv", "name,x,y,z\n");
  expect_error([&] { read_landmarks(c5); }, c5, "no landmarks");
  const std::string w1 = write("w.csv", "a,-1\n");
  expect_error([&] { read_weights(w1); }, w1, "negative");
  expect_error([&] { read_landmarks(path("missing.csv")); }, path("missing.csv"), "no such file");
  const std::string t1 = write("bad.tfm", "#Insight Transform File V1.0\nTransform: AffineTransform_double_3_3\nParameters: 1 0 0\n"
                                          "FixedParameters: 0 0 0\n");
  expect_error([&] { read_affine(t1); }, t1, "12 parameters");
  const std::string t2 = write("type.tfm", "#Insight Transform File V1.0\nTransform: BSplineTransform_double_3_3\nParameters: 1\n");
  expect_error([&] { read_affine(t2); }, t2, "BSplineTransform");
  const std::string t3 = write("hdr.tfm", "Transform: AffineTransform_double_3_3\n");
  expect_error([&] { read_affine(t3); }, t3, "line 1");
  const std::string m1 = write("m.txt", "1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 1 1\n");
  expect_error([&] { read_affine(m1); }, m1, "last row");
  const std::string m2 = write("m2.txt", "1 0 0 0\n0 1 0 0\n0 0 1 0\n");
  expect_error([&] { read_affine(m2); }, m2, "16 numbers");
  const std::string h1 = write("bad.h5", "not an hdf5 file at all");
  expect_error([&] { read_field_h5(h1); }, h1, "HDF5");
  write_field_h5(path("ok.h5"), ramp_field(oblique_grid()));
  const std::string h5 = read_text_file(path("ok.h5"));
  const std::string h2 = write("trunc.h5", h5.substr(0, h5.size() / 2));
  expect_error([&] { read_field_h5(h2); }, h2);
  expect_error([&] { read_field_h5(path("ok.h5"), "v"); }, path("ok.h5"), "'v'");
}

TEST_F(IoTest, UnwritableOutputsLeaveNothingAndKeepExistingFiles) {
  const TriangleMesh m = tetrahedron_surface();
  const std::string nodir = path("no/such/dir/out.ply");
  expect_error([&] { write_triangle_mesh(nodir, m); }, nodir, "directory");
  expect_error([&] { write_image(path("no/x.nii.gz"), ImageF(oblique_grid())); }, path("no/x.nii.gz"), "directory");
  expect_error([&] { write_field_h5(path("no/x.h5"), ramp_field(oblique_grid())); }, path("no/x.h5"), "directory");
  expect_error([&] { write_landmarks(path("no/x.csv"), PointSet{{{"a", {1, 2, 3}}}}); }, path("no/x.csv"), "directory");
  expect_error([&] { write_landmarks(path("empty.csv"), PointSet{}); }, path("empty.csv"), "empty");
  fs::create_directories(path("adir.obj"));
  expect_error([&] { write_triangle_mesh(path("adir.obj"), m); }, path("adir.obj"), "directory");
  if (::geteuid() != 0) {   // root ignores permissions
    fs::create_directories(path("ro"));
    fs::permissions(path("ro"), fs::perms::owner_read | fs::perms::owner_exec);
    expect_error([&] { write_tet_mesh_vtu(path("ro/m.vtu"), two_tets()); }, path("ro/m.vtu"), "writable");
  }
  // Failing writes over existing files leave them byte-identical, with no temporaries.
  write_triangle_mesh(path("keep.ply"), m);
  write_field(path("keep.nii.gz"), ramp_field(oblique_grid()));
  write_landmarks(path("keep.csv"), PointSet{{{"a", {1, 2, 3}}}});
  write_tet_mesh_msh(path("keep.msh"), two_tets());
  write_field_h5(path("keep.h5"), ramp_field(oblique_grid()));
  const auto before = files();
  std::map<std::string, std::string> content;
  for (const auto& f : before) {
    if (fs::is_regular_file(path(f))) content[f] = read_text_file(path(f));
  }
  TriangleMesh bad = m;
  bad.vertices[1][0] = std::nan("");
  expect_error([&] { write_triangle_mesh(path("keep.ply"), bad); }, path("keep.ply"));
  DisplacementField nanu = ramp_field(oblique_grid());
  nanu.voxels[3][1] = std::nanf("");
  expect_error([&] { write_field(path("keep.nii.gz"), nanu); }, path("keep.nii.gz"));
  expect_error([&] { write_field_h5(path("keep.h5"), nanu); }, path("keep.h5"));
  expect_error([&] { write_landmarks(path("keep.csv"), PointSet{{{"a", {1, 2, 3}}, {"a", {4, 5, 6}}}}); }, path("keep.csv"));
  TetMesh badt = two_tets();
  badt.tets[1][2] = 99;
  expect_error([&] { write_tet_mesh_msh(path("keep.msh"), badt); }, path("keep.msh"));
  EXPECT_EQ(files(), before);
  for (const auto& [f, text] : content) EXPECT_EQ(read_text_file(path(f)), text) << f;
}

// VTU arrays as other writers encode them: zlib-compressed blocks (ParaView's default,
// header_type UInt64), and header + data base64-encoded as one stream (UInt32 header).
namespace {
std::string b64(const std::string& in) {
  static const char* t = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string o;
  for (std::size_t i = 0; i < in.size(); i += 3) {
    unsigned v = static_cast<unsigned char>(in[i]) << 16;
    if (i + 1 < in.size()) v |= static_cast<unsigned char>(in[i + 1]) << 8;
    if (i + 2 < in.size()) v |= static_cast<unsigned char>(in[i + 2]);
    o += t[(v >> 18) & 63];
    o += t[(v >> 12) & 63];
    o += i + 1 < in.size() ? t[(v >> 6) & 63] : '=';
    o += i + 2 < in.size() ? t[v & 63] : '=';
  }
  return o;
}
template <class T>
std::string bytes_of(const std::vector<T>& v) {
  return std::string(reinterpret_cast<const char*>(v.data()), v.size() * sizeof(T));
}
// zlib blocks of 32 bytes, UInt64 header, header and data encoded separately (as VTK does).
std::string zlib_array(const std::string& raw) {
  const std::size_t bs = 32, nb = (raw.size() + bs - 1) / bs;
  std::vector<uint64_t> header = {nb, bs, raw.size() % bs};
  std::string data;
  for (std::size_t b = 0; b < nb; ++b) {
    const std::string block = raw.substr(b * bs, bs);
    uLongf len = compressBound(static_cast<uLong>(block.size()));
    std::string c(len, '\0');
    compress2(reinterpret_cast<Bytef*>(c.data()), &len, reinterpret_cast<const Bytef*>(block.data()), static_cast<uLong>(block.size()), 6);
    c.resize(len);
    header.push_back(len);
    data += c;
  }
  return b64(bytes_of(header)) + b64(data);
}
std::string joint_array(const std::string& raw) {
  const uint32_t n = static_cast<uint32_t>(raw.size());
  return b64(std::string(reinterpret_cast<const char*>(&n), 4) + raw);
}
std::string vtu_with(const std::string& attrs, const std::function<std::string(const std::string&)>& enc) {
  const std::vector<double> pts = {0, 0, 0, 3, 0, 0, 0, 3, 0, 0, 0, 3, 3, 3, 3};
  const std::vector<int64_t> conn = {0, 1, 2, 3, 1, 2, 3, 4}, offs = {4, 8};
  const std::vector<uint8_t> types = {10, 10};
  const std::vector<int32_t> region = {2, 5};
  auto da = [&](const std::string& type, const std::string& name, int nc, const std::string& raw) {
    return "<DataArray type=\"" + type + "\" Name=\"" + name + "\" NumberOfComponents=\"" + std::to_string(nc) +
           "\" format=\"binary\">\n" + enc(raw) + "\n</DataArray>\n";
  };
  return "<?xml version=\"1.0\"?>\n<VTKFile type=\"UnstructuredGrid\" version=\"1.0\" byte_order=\"LittleEndian\" " + attrs +
         ">\n<UnstructuredGrid>\n<Piece NumberOfPoints=\"5\" NumberOfCells=\"2\">\n<CellData>" +
         da("Int32", "region", 1, bytes_of(region)) + "</CellData>\n<Points>" + da("Float64", "Points", 3, bytes_of(pts)) +
         "</Points>\n<Cells>" + da("Int64", "connectivity", 1, bytes_of(conn)) + da("Int64", "offsets", 1, bytes_of(offs)) +
         da("UInt8", "types", 1, bytes_of(types)) + "</Cells>\n</Piece>\n</UnstructuredGrid>\n</VTKFile>\n";
}
}  // namespace

TEST_F(IoTest, VtuCompressedAndJointBase64) {
  const std::string z = write("z.vtu", vtu_with("header_type=\"UInt64\" compressor=\"vtkZLibDataCompressor\"", zlib_array));
  const std::string j = write("j.vtu", vtu_with("", joint_array));
  for (const std::string& p : {z, j}) {
    const TetMesh m = read_tet_mesh(p);
    ASSERT_EQ(m.tets.size(), 2u) << p;
    EXPECT_EQ(m.nodes[4], Eigen::Vector3d(3, 3, 3));
    EXPECT_EQ(m.tets[1], (std::vector<int>{1, 2, 3, 4}));
    EXPECT_EQ(m.labels, (std::vector<int>{2, 5}));
  }
  // A corrupt compressed block names the file.
  std::string bad = read_text_file(z);
  const auto at = bad.find("Float64");
  const auto data_at = bad.find('\n', at) + 40;
  bad[data_at] = bad[data_at] == 'A' ? 'B' : 'A';
  const std::string bz = write("bad.vtu", bad);
  expect_error([&] { read_tet_mesh(bz); }, bz);
}
