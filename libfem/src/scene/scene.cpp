#include "fem/scene/scene.hpp"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <set>
#include <sstream>

#include "fem/boundary/node_set.hpp"
#include "fem/load/traction.hpp"
#include "reg/core/error.hpp"
#include "reg/io/atomic_file.hpp"
#include "reg/io/mesh_io.hpp"
#include "reg/io/report_io.hpp"

namespace fem {

namespace {

using json = nlohmann::json;

struct Ctx {
  std::string file;
  [[noreturn]] void fail(const std::string& key, const std::string& problem) const {
    reg::fail_file(file, key + ": " + problem);
  }
};

const char* kUnits[] = {"_kg_m3", "_m_s2", "_mm3", "_mm", "_pa", "_kpa", "_mpa", "_n", "_m", "_s", "_g", "_cm"};

std::string stem(const std::string& key) {
  for (const char* u : kUnits) {
    const std::string s(u);
    if (key.size() > s.size() && key.compare(key.size() - s.size(), s.size(), s) == 0)
      return key.substr(0, key.size() - s.size());
  }
  return key;
}

// Unknown keys (or known stems with another unit) are errors naming the key.
void check_keys(const Ctx& c, const json& j, const std::string& where, std::initializer_list<const char*> allowed) {
  if (!j.is_object()) c.fail(where, "must be an object");
  for (const auto& [key, v] : j.items()) {
    bool ok = false;
    for (const char* a : allowed)
      if (key == a) ok = true;
    if (ok) continue;
    const std::string path = where.empty() ? key : where + "." + key;
    for (const char* a : allowed) {
      const std::string as(a);
      const std::string st = stem(as);
      if (st != as && key.size() > st.size() + 1 && key.compare(0, st.size() + 1, st + "_") == 0)
        c.fail(path, "wrong unit (this setting is " + as + "; units are part of the key name)");
    }
    std::string list;
    for (const char* a : allowed) list += (list.empty() ? "" : ", ") + std::string(a);
    c.fail(path, "unknown key (allowed here: " + list + ")");
  }
}

double number(const Ctx& c, const json& j, const std::string& key) {
  if (!j.is_number()) c.fail(key, "must be a number");
  const double v = j.get<double>();
  if (!std::isfinite(v)) c.fail(key, "must be finite");
  return v;
}
double positive(const Ctx& c, const json& j, const std::string& key) {
  const double v = number(c, j, key);
  if (!(v > 0)) c.fail(key, "must be positive");
  return v;
}
Eigen::Vector3d vec3(const Ctx& c, const json& j, const std::string& key) {
  if (!j.is_array() || j.size() != 3) c.fail(key, "must be an array of 3 numbers");
  return {number(c, j[0], key), number(c, j[1], key), number(c, j[2], key)};
}
std::string text(const Ctx& c, const json& j, const std::string& key) {
  if (!j.is_string()) c.fail(key, "must be a string");
  return j.get<std::string>();
}
bool boolean(const Ctx& c, const json& j, const std::string& key) {
  if (!j.is_boolean()) c.fail(key, "must be true or false");
  return j.get<bool>();
}
int integer(const Ctx& c, const json& j, const std::string& key) {
  if (!j.is_number_integer()) c.fail(key, "must be an integer");
  return j.get<int>();
}
const json& need(const Ctx& c, const json& j, const std::string& where, const char* key) {
  if (!j.contains(key)) c.fail(where, std::string("missing \"") + key + "\"");
  return j.at(key);
}

std::string resolve(const std::string& scene, const std::string& p) {
  namespace fs = std::filesystem;
  const fs::path path(p);
  if (path.is_absolute()) return p;
  return (fs::path(scene).parent_path() / path).lexically_normal().string();
}

void check_nodes(const Ctx& c, const json& n, const std::string& w) {
  check_keys(c, n, w, {"plane", "box", "label", "surface", "near_surface", "list", "boundary", "tolerance_mm"});
  int selectors = 0;
  for (const char* k : {"plane", "box", "label", "surface", "near_surface", "list", "boundary"})
    if (n.contains(k)) ++selectors;
  if (selectors != 1) c.fail(w, "name exactly one of plane, box, label, surface, near_surface, list, boundary");
  if (n.contains("tolerance_mm") && number(c, n["tolerance_mm"], w + ".tolerance_mm") < 0)
    c.fail(w + ".tolerance_mm", "must be non-negative");
  if (n.contains("plane")) {
    check_keys(c, n["plane"], w + ".plane", {"point_mm", "normal"});
    vec3(c, need(c, n["plane"], w + ".plane", "point_mm"), w + ".plane.point_mm");
    if (vec3(c, need(c, n["plane"], w + ".plane", "normal"), w + ".plane.normal").norm() == 0)
      c.fail(w + ".plane.normal", "must be non-zero");
  }
  if (n.contains("box")) {
    check_keys(c, n["box"], w + ".box", {"min_mm", "max_mm"});
    vec3(c, need(c, n["box"], w + ".box", "min_mm"), w + ".box.min_mm");
    vec3(c, need(c, n["box"], w + ".box", "max_mm"), w + ".box.max_mm");
  }
  if (n.contains("label")) integer(c, n["label"], w + ".label");
  if (n.contains("surface")) text(c, n["surface"], w + ".surface");
  if (n.contains("near_surface")) {
    check_keys(c, n["near_surface"], w + ".near_surface", {"surface", "distance_mm"});
    text(c, need(c, n["near_surface"], w + ".near_surface", "surface"), w + ".near_surface.surface");
    positive(c, need(c, n["near_surface"], w + ".near_surface", "distance_mm"), w + ".near_surface.distance_mm");
  }
  if (n.contains("list")) {
    if (!n["list"].is_array()) c.fail(w + ".list", "must be an array of node indices");
    for (const auto& v : n["list"]) integer(c, v, w + ".list");
  }
  if (n.contains("boundary") && !boolean(c, n["boundary"], w + ".boundary")) c.fail(w + ".boundary", "must be true");
}

std::vector<int> components(const Ctx& c, const json& b, const std::string& w) {
  if (!b.contains("components")) return {0, 1, 2};
  const json& j = b["components"];
  if (!j.is_array() || j.empty()) c.fail(w + ".components", "must be a non-empty array of \"x\", \"y\", \"z\"");
  std::vector<int> out;
  for (const auto& v : j) {
    const std::string s = text(c, v, w + ".components");
    if (s == "x")
      out.push_back(0);
    else if (s == "y")
      out.push_back(1);
    else if (s == "z")
      out.push_back(2);
    else
      c.fail(w + ".components", "unknown component \"" + s + "\" (use x, y, z)");
  }
  return out;
}

std::vector<int> select(const Ctx& c, const json& n, const std::string& w, const FeModel& m, const reg::TetMesh& mesh) {
  const double tol = n.value("tolerance_mm", 1e-6);
  std::vector<int> out;
  try {
    if (n.contains("plane"))
      out = nodes_on_plane(m, vec3(c, n["plane"]["point_mm"], ""), vec3(c, n["plane"]["normal"], ""), tol);
    else if (n.contains("box"))
      out = nodes_in_box(m, vec3(c, n["box"]["min_mm"], ""), vec3(c, n["box"]["max_mm"], ""), tol);
    else if (n.contains("label"))
      out = nodes_with_label(m, n["label"].get<int>());
    else if (n.contains("surface"))
      out = nodes_of_surface(m, mesh, n["surface"].get<std::string>());
    else if (n.contains("near_surface"))
      out = nodes_near_surface(m, mesh, n["near_surface"]["surface"].get<std::string>(),
                               n["near_surface"]["distance_mm"].get<double>() + tol);
    else if (n.contains("boundary"))
      out = boundary_nodes(m);
    else {
      for (const auto& v : n["list"]) {
        const int i = v.get<int>();
        if (i < 0 || i >= m.mesh_node_count)
          c.fail(w + ".list",
                 "node " + std::to_string(i) + " is not in the mesh (" + std::to_string(m.mesh_node_count) + " nodes)");
        out.push_back(i);
      }
      out = with_edge_midpoints(m, std::move(out));  // tet10: the midpoints of listed edges
    }
  } catch (const reg::Error& e) {
    if (std::string(e.what()).rfind(c.file, 0) == 0) throw;
    c.fail(w, e.what());
  }
  if (out.empty()) c.fail(w, "selects no node");
  return out;
}

}  // namespace

Scene parse_scene(const json& j, const std::string& path) {
  Ctx c{path};
  Scene s;
  s.path = path;
  s.json = j;
  check_keys(c, j, "", {"mesh", "materials", "loads", "boundaries", "solver", "output", "description"});
  const json& mesh = need(c, j, "scene", "mesh");
  check_keys(c, mesh, "mesh", {"file"});
  s.mesh_file = resolve(path, text(c, need(c, mesh, "mesh", "file"), "mesh.file"));

  const json& mats = need(c, j, "scene", "materials");
  if (!mats.is_array() || mats.empty()) c.fail("materials", "must be a non-empty array");
  for (std::size_t i = 0; i < mats.size(); ++i) {
    const std::string w = "materials[" + std::to_string(i) + "]";
    const json& m = mats[i];
    check_keys(c, m, w,
               {"region", "model", "shear_modulus_pa", "bulk_modulus_pa", "poisson_ratio", "youngs_modulus_pa",
                "density_kg_m3", "volumetric", "name"});
    const json& r = need(c, m, w, "region");
    if (r.is_string()) {
      if (r.get<std::string>() != "all") c.fail(w + ".region", "must be \"all\", a label or a list of labels");
    } else if (r.is_array()) {
      for (const auto& v : r) integer(c, v, w + ".region");
    } else {
      integer(c, r, w + ".region");
    }
    const std::string model = m.contains("model") ? text(c, m["model"], w + ".model") : "neo-hookean";
    if (model != "neo-hookean" && model != "linear-elastic")
      c.fail(w + ".model", "unknown model \"" + model + "\" (use neo-hookean or linear-elastic)");
    if (m.contains("volumetric")) {
      const std::string v = text(c, m["volumetric"], w + ".volumetric");
      if (v != "quadratic" && v != "log" && v != "ogden")
        c.fail(w + ".volumetric", "unknown form \"" + v + "\" (use quadratic, log or ogden)");
    }
    const bool has_mu = m.contains("shear_modulus_pa"), has_K = m.contains("bulk_modulus_pa"),
               has_nu = m.contains("poisson_ratio"), has_E = m.contains("youngs_modulus_pa");
    if (has_E && (has_mu || has_K || !has_nu)) c.fail(w, "give youngs_modulus_pa with poisson_ratio only");
    if (!has_E && (!has_mu || has_K == has_nu))
      c.fail(w, "give shear_modulus_pa and exactly one of bulk_modulus_pa, poisson_ratio");
    for (const char* k : {"shear_modulus_pa", "bulk_modulus_pa", "youngs_modulus_pa"})
      if (m.contains(k)) positive(c, m[k], w + "." + k);
    if (has_nu) {
      const double nu = number(c, m["poisson_ratio"], w + ".poisson_ratio");
      if (!(nu > -1 && nu < 0.5)) c.fail(w + ".poisson_ratio", "must lie in (-1, 0.5)");
    }
    if (m.contains("density_kg_m3") && number(c, m["density_kg_m3"], w + ".density_kg_m3") < 0)
      c.fail(w + ".density_kg_m3", "must be non-negative");
    if (m.contains("name")) text(c, m["name"], w + ".name");
  }

  if (j.contains("loads")) {
    if (!j["loads"].is_array()) c.fail("loads", "must be an array");
    for (std::size_t i = 0; i < j["loads"].size(); ++i) {
      const std::string w = "loads[" + std::to_string(i) + "]";
      const json& l = j["loads"][i];
      const std::string type = text(c, need(c, l, w, "type"), w + ".type");
      if (type == "gravity") {
        check_keys(c, l, w, {"type", "acceleration_m_s2"});
        vec3(c, need(c, l, w, "acceleration_m_s2"), w + ".acceleration_m_s2");
      } else if (type == "traction") {
        check_keys(c, l, w, {"type", "faces", "traction_pa", "total_force_n"});
        check_nodes(c, need(c, l, w, "faces"), w + ".faces");
        if (l.contains("traction_pa") == l.contains("total_force_n"))
          c.fail(w, "give exactly one of traction_pa, total_force_n");
        if (l.contains("traction_pa")) vec3(c, l["traction_pa"], w + ".traction_pa");
        if (l.contains("total_force_n")) vec3(c, l["total_force_n"], w + ".total_force_n");
      } else {
        c.fail(w + ".type", "unknown load \"" + type + "\" (use gravity or traction)");
      }
    }
  }

  const json& bcs = need(c, j, "scene", "boundaries");
  if (!bcs.is_array()) c.fail("boundaries", "must be an array");
  for (std::size_t i = 0; i < bcs.size(); ++i) {
    const std::string w = "boundaries[" + std::to_string(i) + "]";
    const json& b = bcs[i];
    const std::string type = text(c, need(c, b, w, "type"), w + ".type");
    if (type == "fixed") {
      check_keys(c, b, w, {"type", "nodes", "components"});
    } else if (type == "symmetry") {
      check_keys(c, b, w, {"type", "nodes", "normal"});
      Eigen::Vector3d n;
      if (b.contains("normal"))
        n = vec3(c, b["normal"], w + ".normal");
      else if (b.contains("nodes") && b["nodes"].contains("plane"))
        n = vec3(c, b["nodes"]["plane"]["normal"], w + ".nodes.plane.normal");
      else
        c.fail(w, "a symmetry boundary needs a normal (or a plane node set)");
      int axes = 0;
      for (int k = 0; k < 3; ++k) axes += std::abs(n[k]) > 1e-12 * n.norm();
      if (axes != 1) c.fail(w + ".normal", "must be along x, y or z (rotate the mesh for oblique symmetry planes)");
    } else if (type == "displacement") {
      check_keys(c, b, w, {"type", "nodes", "displacement_mm", "components"});
      vec3(c, need(c, b, w, "displacement_mm"), w + ".displacement_mm");
    } else if (type == "linear-displacement") {
      check_keys(c, b, w,
                 {"type", "nodes", "from_point_mm", "to_point_mm", "from_displacement_mm", "to_displacement_mm",
                  "components"});
      const Eigen::Vector3d a = vec3(c, need(c, b, w, "from_point_mm"), w + ".from_point_mm");
      const Eigen::Vector3d z = vec3(c, need(c, b, w, "to_point_mm"), w + ".to_point_mm");
      if ((z - a).norm() == 0) c.fail(w, "from_point_mm and to_point_mm coincide");
      vec3(c, need(c, b, w, "from_displacement_mm"), w + ".from_displacement_mm");
      vec3(c, need(c, b, w, "to_displacement_mm"), w + ".to_displacement_mm");
    } else {
      c.fail(w + ".type", "unknown boundary \"" + type + "\" (use fixed, symmetry, displacement, linear-displacement)");
    }
    check_nodes(c, need(c, b, w, "nodes"), w + ".nodes");
    if (type != "symmetry") components(c, b, w);
  }

  if (j.contains("solver")) {
    const json& sv = j["solver"];
    check_keys(c, sv, "solver",
               {"element", "method", "initial_load_step", "min_load_step", "max_load_step", "max_iterations",
                "target_iterations", "residual_tolerance", "intermediate_residual_tolerance", "line_search", "max_bfgs_updates", "reform_each_step",
                "extrapolate", "max_steps", "preconditioner", "preconditioner_volumetric_scale", "cg_refresh_iterations",
                "pressure_stabilisation", "trust_region", "trust_region_max_iterations", "tet10_quadrature", "linear_predictor"});
    auto& p = s.solver;
    try {
      if (sv.contains("element")) s.element = parse_element_type(text(c, sv["element"], "solver.element"));
      if (sv.contains("method")) p.method = parse_nonlinear_method(text(c, sv["method"], "solver.method"));
      if (sv.contains("trust_region"))
        p.trust_region = parse_trust_region_mode(text(c, sv["trust_region"], "solver.trust_region"));
    } catch (const reg::Error& e) {
      reg::fail_file(path, e.what());
    }
    if (sv.contains("initial_load_step"))
      p.initial_load_step = positive(c, sv["initial_load_step"], "solver.initial_load_step");
    if (sv.contains("min_load_step")) p.min_load_step = positive(c, sv["min_load_step"], "solver.min_load_step");
    if (sv.contains("max_load_step")) p.max_load_step = positive(c, sv["max_load_step"], "solver.max_load_step");
    if (p.initial_load_step > 1 || p.max_load_step > 1)
      c.fail("solver", "load steps are fractions of the full load, at most 1");
    if (sv.contains("max_iterations")) p.max_iterations = integer(c, sv["max_iterations"], "solver.max_iterations");
    if (sv.contains("target_iterations"))
      p.target_iterations = integer(c, sv["target_iterations"], "solver.target_iterations");
    if (sv.contains("residual_tolerance"))
      p.residual_tolerance = positive(c, sv["residual_tolerance"], "solver.residual_tolerance");
    if (sv.contains("intermediate_residual_tolerance"))
      p.intermediate_residual_tolerance =
          positive(c, sv["intermediate_residual_tolerance"], "solver.intermediate_residual_tolerance");
    if (sv.contains("line_search")) p.line_search = boolean(c, sv["line_search"], "solver.line_search");
    if (sv.contains("max_bfgs_updates"))
      p.max_bfgs_updates = integer(c, sv["max_bfgs_updates"], "solver.max_bfgs_updates");
    if (sv.contains("reform_each_step"))
      p.reform_each_step = boolean(c, sv["reform_each_step"], "solver.reform_each_step");
    if (sv.contains("extrapolate")) p.extrapolate = boolean(c, sv["extrapolate"], "solver.extrapolate");
    if (sv.contains("linear_predictor"))
      p.linear_predictor = boolean(c, sv["linear_predictor"], "solver.linear_predictor");
    if (sv.contains("max_steps")) p.max_steps = integer(c, sv["max_steps"], "solver.max_steps");
    if (sv.contains("preconditioner")) {
      const std::string pc = text(c, sv["preconditioner"], "solver.preconditioner");
      if (pc != "tangent" && pc != "element") c.fail("solver.preconditioner", "use \"tangent\" or \"element\"");
      p.element_preconditioner = pc == "element";
    }
    if (sv.contains("preconditioner_volumetric_scale"))
      p.preconditioner_volumetric_scale =
          positive(c, sv["preconditioner_volumetric_scale"], "solver.preconditioner_volumetric_scale");
    if (sv.contains("trust_region_max_iterations"))
      p.trust_region_max_iterations = integer(c, sv["trust_region_max_iterations"], "solver.trust_region_max_iterations");
    if (sv.contains("pressure_stabilisation")) {
      if (!sv["pressure_stabilisation"].is_number() || !(sv["pressure_stabilisation"].get<double>() >= 0))
        c.fail("solver.pressure_stabilisation", "must be a number ≥ 0 (units of the shear modulus)");
      s.pressure_stabilisation = sv["pressure_stabilisation"].get<double>();
    }
    if (sv.contains("tet10_quadrature")) {
      s.tet10_quadrature = integer(c, sv["tet10_quadrature"], "solver.tet10_quadrature");
      if (s.tet10_quadrature != 4 && s.tet10_quadrature != 14)
        c.fail("solver.tet10_quadrature", "use 4 or 14 (quadrature points of a tet10)");
    }
    if (sv.contains("cg_refresh_iterations"))
      p.cg_refresh_iterations = integer(c, sv["cg_refresh_iterations"], "solver.cg_refresh_iterations");
    if (p.max_iterations < 1 || p.target_iterations < 1 || p.max_bfgs_updates < 1 || p.max_steps < 1)
      c.fail("solver", "iteration and step counts must be at least 1");
  }
  if (j.contains("output")) {
    const json& o = j["output"];
    check_keys(c, o, "output", {"mesh", "nodal_displacement_csv", "report"});
    if (o.contains("mesh")) {
      s.output_mesh = resolve(path, text(c, o["mesh"], "output.mesh"));
      if (!reg::is_tet_mesh_path(s.output_mesh) || s.output_mesh.size() < 4 ||
          s.output_mesh.substr(s.output_mesh.size() - 4) != ".vtu")
        c.fail("output.mesh", "must be a .vtu file");
    }
    if (o.contains("nodal_displacement_csv"))
      s.output_csv = resolve(path, text(c, o["nodal_displacement_csv"], "output.nodal_displacement_csv"));
    if (o.contains("report")) s.output_report = resolve(path, text(c, o["report"], "output.report"));
  }
  return s;
}

Scene read_scene(const std::string& path) {
  json j;
  try {
    j = reg::read_json(path);
  } catch (const reg::Error&) {
    throw;
  } catch (const std::exception& e) {
    reg::fail_file(path, e.what());
  }
  return parse_scene(j, path);
}

FeModel build_model(const Scene& s, const reg::TetMesh& mesh) {
  Ctx c{s.path};
  const json& j = s.json;
  FeModel m = model_from_mesh(mesh, s.element, s.mesh_file);
  m.pressure_stabilisation = s.pressure_stabilisation;
  m.tet10_quadrature_points = s.tet10_quadrature;
  // Materials: later entries override earlier ones.
  std::vector<int> assigned(m.element_count(), -1);
  const json& mats = j["materials"];
  for (std::size_t i = 0; i < mats.size(); ++i) {
    const json& mj = mats[i];
    Material mat;
    mat.model = mj.value("model", std::string("neo-hookean")) == "linear-elastic" ? MaterialModel::LinearElastic
                                                                                  : MaterialModel::NeoHookean;
    const std::string vol = mj.value("volumetric", std::string("quadratic"));
    mat.volumetric = vol == "log"     ? VolumetricForm::Log
                     : vol == "ogden" ? VolumetricForm::Ogden
                                      : VolumetricForm::Quadratic;
    if (mj.contains("youngs_modulus_pa")) {
      const double E = mj["youngs_modulus_pa"].get<double>(), nu = mj["poisson_ratio"].get<double>();
      mat.shear_modulus_pa = E / (2 * (1 + nu));
      mat.bulk_modulus_pa = E / (3 * (1 - 2 * nu));
    } else {
      mat.shear_modulus_pa = mj["shear_modulus_pa"].get<double>();
      mat.bulk_modulus_pa = mj.contains("bulk_modulus_pa")
                                ? mj["bulk_modulus_pa"].get<double>()
                                : bulk_from_poisson(mat.shear_modulus_pa, mj["poisson_ratio"].get<double>());
    }
    mat.density_kg_m3 = mj.value("density_kg_m3", 0.0);
    mat.name = mj.value("name", "materials[" + std::to_string(i) + "]");
    std::set<int> labels;
    const json& r = mj["region"];
    const bool all = r.is_string();
    if (r.is_array())
      for (const auto& v : r) labels.insert(v.get<int>());
    else if (!all)
      labels.insert(r.get<int>());
    int hits = 0;
    for (std::size_t e = 0; e < m.element_count(); ++e)
      if (all || labels.count(m.element_label[e])) {
        assigned[e] = static_cast<int>(m.materials.size());
        ++hits;
      }
    if (hits == 0) c.fail("materials[" + std::to_string(i) + "].region", "matches no element of " + s.mesh_file);
    m.materials.push_back(mat);
  }
  for (std::size_t e = 0; e < m.element_count(); ++e) {
    if (assigned[e] < 0)
      c.fail("materials", "no material for region label " + std::to_string(m.element_label[e]) + " (tetrahedron " +
                              std::to_string(e) + ")");
    m.element_material[e] = assigned[e];
  }
  if (j.contains("loads"))
    for (std::size_t i = 0; i < j["loads"].size(); ++i) {
      const json& l = j["loads"][i];
      const std::string w = "loads[" + std::to_string(i) + "]";
      if (l["type"] == "gravity") {
        m.gravity_m_s2 += vec3(c, l["acceleration_m_s2"], w);
      } else {
        const auto faces = boundary_faces_within(m, select(c, l["faces"], w + ".faces", m, mesh));
        if (faces.empty()) c.fail(w + ".faces", "contains no boundary face");
        double area = 0;
        for (const auto& t : faces)
          area += 0.5 * (m.nodes[t[1]] - m.nodes[t[0]]).cross(m.nodes[t[2]] - m.nodes[t[0]]).norm();
        const Eigen::Vector3d t = l.contains("traction_pa")
                                      ? vec3(c, l["traction_pa"], w)
                                      : Eigen::Vector3d(vec3(c, l["total_force_n"], w) * 1e6 / area);
        add_surface_traction(m, faces, t);
      }
    }
  for (std::size_t i = 0; i < j["boundaries"].size(); ++i) {
    const json& b = j["boundaries"][i];
    const std::string w = "boundaries[" + std::to_string(i) + "]";
    const std::string type = b["type"];
    const auto nodes = select(c, b["nodes"], w + ".nodes", m, mesh);
    if (type == "symmetry") {
      const Eigen::Vector3d n =
          b.contains("normal") ? vec3(c, b["normal"], w) : vec3(c, b["nodes"]["plane"]["normal"], w);
      int axis = 0;
      n.cwiseAbs().maxCoeff(&axis);
      for (int node : nodes) set_constraint(m, 3 * node + axis, 0);
      continue;
    }
    const auto comps = components(c, b, w);
    for (int node : nodes) {
      Eigen::Vector3d u = Eigen::Vector3d::Zero();
      if (type == "displacement") {
        u = vec3(c, b["displacement_mm"], w);
      } else if (type == "linear-displacement") {
        const Eigen::Vector3d a = vec3(c, b["from_point_mm"], w), z = vec3(c, b["to_point_mm"], w);
        const double t = std::clamp((m.nodes[node] - a).dot(z - a) / (z - a).squaredNorm(), 0.0, 1.0);
        u = (1 - t) * vec3(c, b["from_displacement_mm"], w) + t * vec3(c, b["to_displacement_mm"], w);
      }
      for (int k : comps) set_constraint(m, 3 * node + k, u[k]);
    }
  }
  return m;
}

void write_outputs(const Scene& s, const reg::TetMesh& mesh, const FeModel& m, const SolveResult& r,
                   const nlohmann::json& report) {
  const int n = m.mesh_node_count;
  if (!s.output_csv.empty()) {
    std::ostringstream o;
    o.precision(10);
    o << "node,x,y,z,ux,uy,uz\n";
    for (int i = 0; i < n; ++i)
      o << i << ',' << mesh.nodes[i][0] << ',' << mesh.nodes[i][1] << ',' << mesh.nodes[i][2] << ',' << r.u[3 * i]
        << ',' << r.u[3 * i + 1] << ',' << r.u[3 * i + 2] << '\n';
    reg::write_text_file(s.output_csv, o.str());
  }
  if (!s.output_mesh.empty()) {
    reg::VtkData data;
    auto& d = data.point_data["displacement_mm"];
    d.components = 3;
    d.values.assign(r.u.data(), r.u.data() + 3 * n);
    auto& lab = data.cell_data["label"];
    lab.values.assign(m.element_label.begin(), m.element_label.end());
    reg::write_tet_mesh_vtu(s.output_mesh, mesh, data);
  }
  if (!s.output_report.empty()) reg::write_json(s.output_report, report);
}

}  // namespace fem
