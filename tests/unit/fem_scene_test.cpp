// fem scenes: strict keys and units, node sets, boundaries, end-to-end solve through files.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>

#include "fem/boundary/node_set.hpp"
#include "fem/mesh/structured_mesh.hpp"
#include "fem/scene/scene.hpp"
#include "reg/core/error.hpp"
#include "reg/io/atomic_file.hpp"
#include "reg/io/mesh_io.hpp"
#include "reg/io/report_io.hpp"

using namespace fem;
using nlohmann::json;

namespace {
json base_scene() {
  return json::parse(R"({
    "mesh": {"file": "breast.msh"},
    "materials": [{"region": "all", "model": "neo-hookean", "shear_modulus_pa": 240,
                   "bulk_modulus_pa": 12000, "density_kg_m3": 1000}],
    "loads": [{"type": "gravity", "acceleration_m_s2": [9.81, 0, 0]}],
    "boundaries": [{"type": "fixed",
                    "nodes": {"plane": {"point_mm": [0, 0, 0], "normal": [0, 0, 1]}, "tolerance_mm": 1e-6}}],
    "solver": {"element": "tet4-locking-free"},
    "output": {"mesh": "u.vtu", "nodal_displacement_csv": "u.csv", "report": "report.json"}
  })");
}
std::string error_of(const json& j) {
  try {
    parse_scene(j, "/data/scene.json");
  } catch (const reg::Error& e) {
    return e.what();
  }
  return "";
}
std::filesystem::path scratch(const std::string& name) {
  auto p = std::filesystem::temp_directory_path() / ("fem_scene_test_" + name + "_" + std::to_string(::getpid()));
  std::filesystem::create_directories(p);
  return p;
}
}  // namespace

TEST(FemScene, IssueExampleParsesWithPathsRelativeToScene) {
  const Scene s = parse_scene(base_scene(), "/data/case1/scene.json");
  EXPECT_EQ(s.mesh_file, "/data/case1/breast.msh");
  EXPECT_EQ(s.output_csv, "/data/case1/u.csv");
  EXPECT_EQ(s.element, ElementType::Tet4LockingFree);
}

TEST(FemScene, UnknownKeysAndWrongUnitsNameTheKey) {
  json j = base_scene();
  j["materials"][0]["shear_modulus_kpa"] = 0.24;
  j["materials"][0].erase("shear_modulus_pa");
  std::string e = error_of(j);
  EXPECT_NE(e.find("materials[0].shear_modulus_kpa: wrong unit"), std::string::npos) << e;
  EXPECT_NE(e.find("/data/scene.json"), std::string::npos) << e;

  j = base_scene();
  j["loads"][0]["acceleration_g"] = 1;
  e = error_of(j);
  EXPECT_NE(e.find("loads[0].acceleration_g: wrong unit"), std::string::npos) << e;

  j = base_scene();
  j["solver"]["linear_solver"] = "ilu";
  e = error_of(j);
  EXPECT_NE(e.find("solver.linear_solver: unknown key"), std::string::npos) << e;

  j = base_scene();
  j["solver"]["preconditioner"] = "ilu";
  e = error_of(j);
  EXPECT_NE(e.find("solver.preconditioner: use \"tangent\" or \"element\""), std::string::npos) << e;

  j = base_scene();
  j["contact"] = json::object();
  EXPECT_NE(error_of(j).find("contact: unknown key"), std::string::npos);

  j = base_scene();
  j["boundaries"][0]["nodes"]["tolerance_um"] = 1;
  EXPECT_NE(error_of(j).find("boundaries[0].nodes.tolerance_um: wrong unit"), std::string::npos);
}

TEST(FemScene, BadValuesNameTheKey) {
  json j = base_scene();
  j["solver"]["element"] = "hex8";
  EXPECT_NE(error_of(j).find("solver.element: unknown element"), std::string::npos);
  j = base_scene();
  j["solver"]["intermediate_residual_tolerance"] = 1e-3;
  EXPECT_DOUBLE_EQ(parse_scene(j, "/x/scene.json").solver.intermediate_residual_tolerance, 1e-3);
  j["solver"]["intermediate_residual_tolerance"] = -1;
  EXPECT_NE(error_of(j).find("solver.intermediate_residual_tolerance: must be positive"), std::string::npos);
  j = base_scene();
  j["solver"]["trust_region"] = "always";
  j["solver"]["pressure_stabilisation"] = 2.5;
  j["solver"]["trust_region_max_iterations"] = 80;
  {
    const Scene sc = parse_scene(j, "/x/scene.json");
    EXPECT_EQ(sc.solver.trust_region, TrustRegionMode::Always);
    EXPECT_DOUBLE_EQ(sc.pressure_stabilisation, 2.5);
    EXPECT_EQ(sc.solver.trust_region_max_iterations, 80);
  }
  EXPECT_EQ(parse_scene(base_scene(), "/x/scene.json").solver.trust_region, TrustRegionMode::Auto);
  j["solver"]["trust_region"] = "sometimes";
  EXPECT_NE(error_of(j).find("solver.trust_region: unknown mode"), std::string::npos) << error_of(j);
  j["solver"]["trust_region"] = "never";
  j["solver"]["pressure_stabilisation"] = -1;
  EXPECT_NE(error_of(j).find("solver.pressure_stabilisation: must be a number"), std::string::npos) << error_of(j);
  j = base_scene();
  j["materials"][0]["shear_modulus_pa"] = -1;
  EXPECT_NE(error_of(j).find("materials[0].shear_modulus_pa: must be positive"), std::string::npos);
  j = base_scene();
  j["materials"][0]["poisson_ratio"] = 0.3;
  EXPECT_NE(error_of(j).find("exactly one of bulk_modulus_pa, poisson_ratio"), std::string::npos);
  j = base_scene();
  j["loads"][0]["acceleration_m_s2"] = {1, 2};
  EXPECT_NE(error_of(j).find("loads[0].acceleration_m_s2: must be an array of 3 numbers"), std::string::npos);
  j = base_scene();
  j["boundaries"][0] = json::parse(
      R"({"type": "symmetry", "nodes": {"box": {"min_mm": [0,0,0], "max_mm": [1,1,1]}}, "normal": [1, 1, 0]})");
  EXPECT_NE(error_of(j).find("boundaries[0].normal: must be along x, y or z"), std::string::npos);
}

TEST(FemScene, BuildsNodeSetsAndLinearDisplacement) {
  reg::TetMesh mesh = box_tet_mesh(4, 4, 4, {0, 0, 0}, {40, 40, 40});
  reg::TetMesh::Surface back;
  back.name = "back";
  for (const auto& t : mesh.boundary_surface().faces) (void)t;
  // Name the z = 0 faces "back".
  {
    FeModel lin = model_from_mesh(mesh, ElementType::Tet4, "m");
    for (const auto& f : boundary_faces_within(lin, nodes_on_plane(lin, {0, 0, 0}, {0, 0, 1}, 1e-9)))
      back.triangles.push_back(f);
  }
  mesh.surfaces.push_back(back);
  json j = base_scene();
  j["boundaries"] = json::parse(R"([
    {"type": "linear-displacement", "nodes": {"surface": "back"}, "from_point_mm": [0, 0, 0], "to_point_mm": [40, 0, 0],
     "from_displacement_mm": [0, 0, 0], "to_displacement_mm": [0, 4, 0], "components": ["y"]},
    {"type": "fixed", "nodes": {"surface": "back"}, "components": ["x", "z"]},
    {"type": "symmetry", "nodes": {"plane": {"point_mm": [0, 0, 0], "normal": [0, 1, 0]}}}
  ])");
  j["solver"]["element"] = "tet10";
  Scene s = parse_scene(j, "/x/scene.json");
  FeModel m = build_model(s, mesh);
  EXPECT_EQ(m.nodes_per_element, 10);
  int checked = 0;
  for (const auto& c : m.constraints) {
    const int node = c.dof / 3, comp = c.dof % 3;
    const auto& x = m.nodes[node];
    if (x[2] == 0 && comp == 1 && x[1] != 0) {
      EXPECT_NEAR(c.value_mm, 4 * x[0] / 40, 1e-12);
      ++checked;
    }
  }
  EXPECT_GT(checked, 20);  // corner and midpoint nodes of the back surface
  // Unknown surface names are reported with the available ones.
  j["boundaries"][0]["nodes"]["surface"] = "chest";
  try {
    build_model(parse_scene(j, "/x/scene.json"), mesh);
    FAIL();
  } catch (const reg::Error& e) {
    EXPECT_NE(std::string(e.what()).find("surface \"chest\" is not in the mesh (its named surfaces: back)"),
              std::string::npos)
        << e.what();
  }
  // A node set that selects nothing names the boundary.
  j = base_scene();
  j["boundaries"][0]["nodes"] = json::parse(R"({"box": {"min_mm": [100, 100, 100], "max_mm": [101, 101, 101]}})");
  try {
    build_model(parse_scene(j, "/x/scene.json"), mesh);
    FAIL();
  } catch (const reg::Error& e) {
    EXPECT_NE(std::string(e.what()).find("boundaries[0].nodes: selects no node"), std::string::npos) << e.what();
  }
}

// A "list" of mesh (corner) node indices on a tet10 model also prescribes the midpoints of the
// edges joining two listed nodes (the motion the linear element gives that edge), and no other
// midpoint: without them a prescribed corner motion bent the edges (docs/fem.md, session 6).
TEST(FemScene, ListSelectionOnTet10AddsTheMidpointsOfListedEdges) {
  const reg::TetMesh mesh = box_tet_mesh(3, 3, 3, {0, 0, 0}, {30, 30, 30});
  std::vector<int> corners;
  for (std::size_t i = 0; i < mesh.nodes.size(); ++i)
    if (mesh.nodes[i][2] == 0) corners.push_back(static_cast<int>(i));
  json j = base_scene();
  j["boundaries"] = json::array();
  j["boundaries"].push_back({{"type", "linear-displacement"},
                             {"nodes", {{"list", corners}}},
                             {"from_point_mm", {0, 0, 0}},
                             {"to_point_mm", {30, 0, 0}},
                             {"from_displacement_mm", {0, 0, 0}},
                             {"to_displacement_mm", {3, -6, 0}}});
  j["solver"]["element"] = "tet10";
  const FeModel m = build_model(parse_scene(j, "/x/scene.json"), mesh);
  std::map<int, Eigen::Vector3d> value;
  for (const auto& c : m.constraints) value[c.dof / 3][c.dof % 3] = c.value_mm;
  int mids = 0;
  for (const auto& [node, u] : value) {
    const Eigen::Vector3d& x = m.nodes[node];
    EXPECT_EQ(x[2], 0.0) << "node " << node << " is not on the listed face";
    EXPECT_NEAR(u[0], 3 * x[0] / 30, 1e-12);
    EXPECT_NEAR(u[1], -6 * x[0] / 30, 1e-12);
    mids += node >= m.mesh_node_count;
  }
  // Every midpoint of the z = 0 face's triangle edges (the face's 3x3 grid, 2 triangles per
  // square: 24 grid edges + 9 diagonals) and only those.
  EXPECT_EQ(mids, 33);
  EXPECT_EQ(value.size(), corners.size() + 33);
  // The linear model is unchanged: the list as given.
  j["solver"]["element"] = "tet4";
  EXPECT_EQ(build_model(parse_scene(j, "/x/scene.json"), mesh).constraints.size(), 3 * corners.size());
}

TEST(FemScene, EndToEndThroughFiles) {
  const auto dir = scratch("e2e");
  reg::TetMesh mesh = half_ellipsoid_mesh(6, 70, 70, 80);
  reg::write_tet_mesh_msh((dir / "breast.msh").string(), mesh);
  reg::write_json((dir / "scene.json").string(), base_scene());
  Scene s = read_scene((dir / "scene.json").string());
  const reg::TetMesh read = reg::read_tet_mesh(s.mesh_file);
  ASSERT_EQ(read.nodes.size(), mesh.nodes.size());
  FeModel m = build_model(s, read);
  const SolveResult r = solve(m, s.solver, reg::null_progress());
  ASSERT_TRUE(r.converged) << r.failure;
  write_outputs(s, read, m, r, r.report.to_json());
  std::ifstream csv(dir / "u.csv");
  std::string header, line;
  std::getline(csv, header);
  EXPECT_EQ(header, "node,x,y,z,ux,uy,uz");
  int rows = 0;
  double max_ux = 0;
  while (std::getline(csv, line)) {
    ++rows;
    double v[7];
    char c;
    std::istringstream in(line);
    in >> v[0] >> c >> v[1] >> c >> v[2] >> c >> v[3] >> c >> v[4] >> c >> v[5] >> c >> v[6];
    max_ux = std::max(max_ux, v[4]);
    if (v[3] == 0) {
      EXPECT_EQ(v[4], 0);  // base fixed
    }
  }
  EXPECT_EQ(rows, static_cast<int>(mesh.nodes.size()));
  EXPECT_GT(max_ux, 10);  // very soft tissue sags far along +x
  reg::VtkData data;
  reg::read_tet_mesh((dir / "u.vtu").string(), &data);
  ASSERT_TRUE(data.point_data.count("displacement_mm"));
  EXPECT_TRUE(std::filesystem::exists(dir / "report.json"));
  std::filesystem::remove_all(dir);
}
