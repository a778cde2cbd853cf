// Tetrahedral mesh formats: Gmsh .msh (2.2 and 4.1 ASCII read, 2.2 write) and VTK XML
// UnstructuredGrid .vtu (read and write), plus triangle surfaces as .vtu.
#include <zlib.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <set>
#include <unordered_map>

#include "reg/core/error.hpp"
#include "reg/io/atomic_file.hpp"
#include "reg/io/mesh_io.hpp"
#include "text_parse.hpp"

namespace reg {
using namespace io_detail;

namespace {

// Gmsh tet10 edge nodes are (0,1)(1,2)(0,2)(0,3)(2,3)(1,3); TetMesh/VTK use ...(1,3)(2,3).
// The permutation swaps local nodes 8 and 9 and is its own inverse.
constexpr int kGmshTet10[10] = {0, 1, 2, 3, 4, 5, 6, 7, 9, 8};

// Nodes per Gmsh element type (0 = unknown type).
int gmsh_nodes_per_element(int type) {
  static const std::map<int, int> n = {{1, 2},   {2, 3},   {3, 4},   {4, 4},   {5, 8},   {6, 6},   {7, 5},
                                       {8, 3},   {9, 6},   {10, 9},  {11, 10}, {12, 27}, {13, 18}, {14, 14},
                                       {15, 1},  {16, 8},  {17, 20}, {18, 15}, {19, 13}, {20, 9},  {21, 10},
                                       {22, 12}, {23, 15}, {24, 15}, {25, 21}, {26, 4},  {27, 5},  {28, 6},
                                       {29, 20}, {30, 35}, {31, 56}, {92, 64}, {93, 125}};
  const auto it = n.find(type);
  return it == n.end() ? 0 : it->second;
}
bool gmsh_is_volume(int type) {
  static const std::set<int> v = {4, 5, 6, 7, 11, 12, 13, 14, 17, 18, 19, 29, 30, 31, 92, 93};
  return v.count(type) > 0;
}

struct MshBuild {
  std::string path;
  std::vector<Eigen::Vector3d> node_pos;          // file order
  std::unordered_map<long long, int> node_index;  // Gmsh tag -> file-order index
  std::map<std::pair<int, int>, std::string> physical_names;  // (dim, tag) -> name
  int tet_nodes = 0;
  std::vector<std::vector<int>> tets;   // file-order node indices, TetMesh order
  std::vector<int> labels;
  std::map<int, std::vector<std::array<int, 3>>> triangles;   // physical tag -> triangles
  std::vector<int> triangle_tag_order;

  int node(long long tag, const LineReader& lines) const {
    const auto it = node_index.find(tag);
    if (it == node_index.end()) lines.error("element refers to node " + std::to_string(tag) + ", which is not in $Nodes");
    return it->second;
  }
  void add_node(long long tag, const Eigen::Vector3d& p, const LineReader& lines) {
    if (!p.allFinite()) lines.error("node " + std::to_string(tag) + " has a non-finite coordinate");
    if (!node_index.emplace(tag, static_cast<int>(node_pos.size())).second)
      lines.error("node tag " + std::to_string(tag) + " appears twice");
    node_pos.push_back(p);
  }
  // An element with Gmsh node tags `nodes` (already the right count for `type`).
  void add_element(int type, int label, const std::vector<long long>& nodes, const LineReader& lines) {
    if (type == 4 || type == 11) {
      const int n = type == 4 ? 4 : 10;
      if (tet_nodes != 0 && tet_nodes != n) lines.error("mixes 4-node and 10-node tetrahedra");
      tet_nodes = n;
      std::vector<int> t(n);
      for (int k = 0; k < n; ++k) t[k] = node(nodes[n == 10 ? kGmshTet10[k] : k], lines);
      tets.push_back(std::move(t));
      labels.push_back(label);
    } else if (type == 2 || type == 9) {
      if (!triangles.count(label)) triangle_tag_order.push_back(label);
      triangles[label].push_back({node(nodes[0], lines), node(nodes[1], lines), node(nodes[2], lines)});
    } else if (gmsh_is_volume(type)) {
      lines.error("element type " + std::to_string(type) +
                  " is a volume element other than a 4- or 10-node tetrahedron, which regfem does not support");
    }
    // points, lines, quads: not part of a tet mesh.
  }
  TetMesh finish() const {
    if (tets.empty()) fail_file(path, "mesh has no tetrahedra (element types 4 or 11)");
    // Keep the nodes used by tetrahedra, in file order.
    std::vector<int> remap(node_pos.size(), -1);
    for (const auto& t : tets)
      for (int v : t) remap[v] = 0;
    TetMesh mesh;
    mesh.nodes_per_tet = tet_nodes;
    for (std::size_t i = 0; i < node_pos.size(); ++i)
      if (remap[i] == 0) {
        remap[i] = static_cast<int>(mesh.nodes.size());
        mesh.nodes.push_back(node_pos[i]);
      }
    mesh.tets.reserve(tets.size());
    for (const auto& t : tets) {
      std::vector<int> c(t.size());
      for (std::size_t k = 0; k < t.size(); ++k) c[k] = remap[t[k]];
      mesh.tets.push_back(std::move(c));
    }
    mesh.labels = labels;
    for (int tag : triangle_tag_order) {
      TetMesh::Surface s;
      s.tag = tag;
      const auto it = physical_names.find({2, tag});
      s.name = it != physical_names.end() ? it->second : "surface_" + std::to_string(tag);
      for (const auto& tri : triangles.at(tag)) {
        Eigen::Vector3i f;
        for (int k = 0; k < 3; ++k) {
          f[k] = remap[tri[k]];
          if (f[k] < 0)
            fail_file(path, "surface '" + s.name + "' has a triangle on a node that belongs to no tetrahedron");
        }
        s.triangles.push_back(f);
      }
      mesh.surfaces.push_back(std::move(s));
    }
    return mesh;
  }
};

void skip_section(LineReader& lines, std::string_view name) {
  const std::string end = "$End" + std::string(name.substr(1));
  std::string_view l;
  while (lines.next(l))
    if (trim(l) == end) return;
  fail_file(lines.path(), "section " + std::string(name) + " has no " + end);
}

void expect_end(LineReader& lines, const char* end) {
  std::string_view l = lines.require(end);
  if (l != end) lines.error(std::string("expected ") + end + ", found '" + std::string(l.substr(0, 40)) + "'");
}

void read_physical_names(LineReader& lines, MshBuild& b) {
  const long long n = lines.integer(lines.require("the number of physical names"), "physical name count");
  for (long long i = 0; i < n; ++i) {
    std::string_view l = lines.require("a physical name");
    const auto tok = split_ws(l);
    if (tok.size() < 3) lines.error("expected 'dim tag \"name\"'");
    const int dim = static_cast<int>(lines.integer(tok[0], "dimension"));
    const int tag = static_cast<int>(lines.integer(tok[1], "physical tag"));
    const auto q0 = l.find('"'), q1 = l.rfind('"');
    std::string name = (q0 != std::string_view::npos && q1 > q0) ? std::string(l.substr(q0 + 1, q1 - q0 - 1)) : std::string(tok[2]);
    b.physical_names[{dim, tag}] = name;
  }
  expect_end(lines, "$EndPhysicalNames");
}

void read_msh22(LineReader& lines, MshBuild& b) {
  std::string_view l;
  while (lines.next_content(l)) {
    if (l == "$PhysicalNames") {
      read_physical_names(lines, b);
    } else if (l == "$Nodes") {
      const long long n = lines.integer(lines.require("the number of nodes"), "node count");
      if (n < 0) lines.error("negative node count");
      b.node_pos.reserve(static_cast<std::size_t>(n));
      for (long long i = 0; i < n; ++i) {
        const auto tok = split_ws(lines.require("node " + std::to_string(i + 1) + " of " + std::to_string(n)));
        if (tok.size() < 4) lines.error("expected 'tag x y z'");
        b.add_node(lines.integer(tok[0], "node tag"),
                   {lines.number(tok[1], "x"), lines.number(tok[2], "y"), lines.number(tok[3], "z")}, lines);
      }
      expect_end(lines, "$EndNodes");
    } else if (l == "$Elements") {
      const long long n = lines.integer(lines.require("the number of elements"), "element count");
      std::vector<long long> nodes;
      for (long long i = 0; i < n; ++i) {
        const auto tok = split_ws(lines.require("element " + std::to_string(i + 1) + " of " + std::to_string(n)));
        if (tok.size() < 3) lines.error("expected 'id type ntags tags... nodes...'");
        const int type = static_cast<int>(lines.integer(tok[1], "element type"));
        const long long ntags = lines.integer(tok[2], "tag count");
        const int nn = gmsh_nodes_per_element(type);
        if (nn == 0) lines.error("unknown element type " + std::to_string(type));
        if (ntags < 0 || static_cast<long long>(tok.size()) != 3 + ntags + nn)
          lines.error("element of type " + std::to_string(type) + " should have " + std::to_string(nn) +
                      " nodes after its " + std::to_string(ntags) + " tags");
        int physical = ntags >= 1 ? static_cast<int>(lines.integer(tok[3], "physical tag")) : 0;
        if (physical == 0 && ntags >= 2) physical = static_cast<int>(lines.integer(tok[4], "elementary tag"));
        nodes.resize(nn);
        for (int k = 0; k < nn; ++k) nodes[k] = lines.integer(tok[3 + ntags + k], "node tag");
        b.add_element(type, physical, nodes, lines);
      }
      expect_end(lines, "$EndElements");
    } else if (starts_with(l, "$")) {
      skip_section(lines, l);
    } else {
      lines.error("unexpected text outside a section: '" + std::string(l.substr(0, 40)) + "'");
    }
  }
}

void read_msh41(LineReader& lines, MshBuild& b) {
  std::map<std::pair<int, int>, int> entity_physical;   // (dim, entity tag) -> first physical tag
  std::string_view l;
  while (lines.next_content(l)) {
    if (l == "$PhysicalNames") {
      read_physical_names(lines, b);
    } else if (l == "$Entities") {
      auto tok = split_ws(lines.require("entity counts"));
      if (tok.size() < 4) lines.error("expected 'numPoints numCurves numSurfaces numVolumes'");
      long long count[4];
      for (int d = 0; d < 4; ++d) count[d] = lines.integer(tok[d], "entity count");
      for (int d = 0; d < 4; ++d)
        for (long long i = 0; i < count[d]; ++i) {
          tok = split_ws(lines.require("an entity of dimension " + std::to_string(d)));
          const std::size_t np_at = d == 0 ? 4 : 7;
          if (tok.size() < np_at + 1) lines.error("malformed entity line");
          const int tag = static_cast<int>(lines.integer(tok[0], "entity tag"));
          const long long np = lines.integer(tok[np_at], "physical tag count");
          if (np < 0 || tok.size() < np_at + 1 + np) lines.error("entity lists fewer physical tags than its count");
          if (np > 0) entity_physical[{d, tag}] = static_cast<int>(lines.integer(tok[np_at + 1], "physical tag"));
        }
      expect_end(lines, "$EndEntities");
    } else if (l == "$Nodes") {
      auto tok = split_ws(lines.require("node block counts"));
      if (tok.size() < 4) lines.error("expected 'numEntityBlocks numNodes minNodeTag maxNodeTag'");
      const long long blocks = lines.integer(tok[0], "block count");
      b.node_pos.reserve(static_cast<std::size_t>(std::max(0LL, lines.integer(tok[1], "node count"))));
      std::vector<long long> tags;
      for (long long bl = 0; bl < blocks; ++bl) {
        tok = split_ws(lines.require("a node block header"));
        if (tok.size() < 4) lines.error("expected 'entityDim entityTag parametric numNodesInBlock'");
        const int dim = static_cast<int>(lines.integer(tok[0], "entity dimension"));
        const bool parametric = lines.integer(tok[2], "parametric flag") != 0;
        const long long n = lines.integer(tok[3], "nodes in block");
        tags.resize(static_cast<std::size_t>(std::max(0LL, n)));
        for (auto& t : tags) t = lines.integer(lines.require("a node tag"), "node tag");
        const std::size_t ncoord = 3 + (parametric ? static_cast<std::size_t>(dim) : 0);
        for (long long i = 0; i < n; ++i) {
          tok = split_ws(lines.require("node coordinates"));
          if (tok.size() < ncoord) lines.error("expected node coordinates 'x y z'");
          b.add_node(tags[i], {lines.number(tok[0], "x"), lines.number(tok[1], "y"), lines.number(tok[2], "z")}, lines);
        }
      }
      expect_end(lines, "$EndNodes");
    } else if (l == "$Elements") {
      auto tok = split_ws(lines.require("element block counts"));
      if (tok.size() < 4) lines.error("expected 'numEntityBlocks numElements minElementTag maxElementTag'");
      const long long blocks = lines.integer(tok[0], "block count");
      std::vector<long long> nodes;
      for (long long bl = 0; bl < blocks; ++bl) {
        tok = split_ws(lines.require("an element block header"));
        if (tok.size() < 4) lines.error("expected 'entityDim entityTag elementType numElementsInBlock'");
        const int dim = static_cast<int>(lines.integer(tok[0], "entity dimension"));
        const int entity = static_cast<int>(lines.integer(tok[1], "entity tag"));
        const int type = static_cast<int>(lines.integer(tok[2], "element type"));
        const long long n = lines.integer(tok[3], "elements in block");
        const int nn = gmsh_nodes_per_element(type);
        if (nn == 0) lines.error("unknown element type " + std::to_string(type));
        const auto ph = entity_physical.find({dim, entity});
        const int label = ph != entity_physical.end() ? ph->second : entity;
        nodes.resize(nn);
        for (long long i = 0; i < n; ++i) {
          tok = split_ws(lines.require("an element"));
          if (static_cast<int>(tok.size()) != 1 + nn)
            lines.error("element of type " + std::to_string(type) + " should list " + std::to_string(nn) + " nodes");
          for (int k = 0; k < nn; ++k) nodes[k] = lines.integer(tok[1 + k], "node tag");
          b.add_element(type, label, nodes, lines);
        }
      }
      expect_end(lines, "$EndElements");
    } else if (starts_with(l, "$")) {
      skip_section(lines, l);
    } else {
      lines.error("unexpected text outside a section: '" + std::string(l.substr(0, 40)) + "'");
    }
  }
}

TetMesh read_msh(const std::string& path) {
  const std::string data = read_text_file(path);
  LineReader lines(data, path);
  if (lines.require("$MeshFormat") != "$MeshFormat") lines.error("not a Gmsh file (expected $MeshFormat)");
  const auto tok = split_ws(lines.require("the format line"));
  if (tok.size() < 3) lines.error("expected 'version file-type data-size'");
  const std::string version(tok[0]);
  if (lines.integer(tok[1], "file type") != 0) lines.error("binary .msh files are not supported (save as ASCII)");
  expect_end(lines, "$EndMeshFormat");
  MshBuild b;
  b.path = path;
  if (starts_with(version, "2.")) read_msh22(lines, b);
  else if (version == "4.1") read_msh41(lines, b);
  else fail_file(path, "line 2: MSH version " + version + " is not supported (2.2 and 4.1 ASCII are)");
  return b.finish();
}

std::string xml_escape(const std::string& s) {
  std::string o;
  for (char c : s) {
    if (c == '&') o += "&amp;";
    else if (c == '<') o += "&lt;";
    else if (c == '>') o += "&gt;";
    else if (c == '"') o += "&quot;";
    else o += c;
  }
  return o;
}

// ---------------------------------------------------------------------------------- base64
const char kB64[] = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";

std::string base64(const std::string& bytes) {
  std::string o;
  o.reserve((bytes.size() + 2) / 3 * 4);
  std::size_t i = 0;
  for (; i + 2 < bytes.size(); i += 3) {
    const unsigned v = (static_cast<unsigned char>(bytes[i]) << 16) | (static_cast<unsigned char>(bytes[i + 1]) << 8) |
                       static_cast<unsigned char>(bytes[i + 2]);
    o += kB64[(v >> 18) & 63];
    o += kB64[(v >> 12) & 63];
    o += kB64[(v >> 6) & 63];
    o += kB64[v & 63];
  }
  if (i < bytes.size()) {
    unsigned v = static_cast<unsigned char>(bytes[i]) << 16;
    if (i + 1 < bytes.size()) v |= static_cast<unsigned char>(bytes[i + 1]) << 8;
    o += kB64[(v >> 18) & 63];
    o += kB64[(v >> 12) & 63];
    o += i + 1 < bytes.size() ? kB64[(v >> 6) & 63] : '=';
    o += '=';
  }
  return o;
}

// Decodes base64 lazily. Padding may occur mid-stream: VTK encodes an array's header and
// its data as two separate base64 blocks, other writers as one; both decode the same.
class Base64Stream {
 public:
  Base64Stream(std::string_view text, std::string path) : text_(text), path_(std::move(path)) {}
  std::string take(std::size_t n) {
    while (buf_.size() - used_ < n) {
      if (!quad()) fail_file(path_, "base64 data of a VTU array ends early");
    }
    std::string o = buf_.substr(used_, n);
    used_ += n;
    if (used_ > 4096) {
      buf_.erase(0, used_);
      used_ = 0;
    }
    return o;
  }

 private:
  static int value(char c) {
    if (c >= 'A' && c <= 'Z') return c - 'A';
    if (c >= 'a' && c <= 'z') return c - 'a' + 26;
    if (c >= '0' && c <= '9') return c - '0' + 52;
    if (c == '+') return 62;
    if (c == '/') return 63;
    return -1;
  }
  bool quad() {
    char q[4];
    int k = 0;
    while (k < 4 && pos_ < text_.size()) {
      const char c = text_[pos_++];
      if (c == ' ' || c == '\n' || c == '\r' || c == '\t') continue;
      if (c != '=' && value(c) < 0) fail_file(path_, "invalid base64 character in a VTU array");
      q[k++] = c;
    }
    if (k == 0) return false;
    if (k < 4) fail_file(path_, "base64 data of a VTU array ends mid-block");
    unsigned v = 0;
    int bytes = 3;
    for (int j = 0; j < 4; ++j) {
      if (q[j] == '=') {
        bytes = std::min(bytes, j - 1);
        v <<= 6;
      } else {
        v = (v << 6) | static_cast<unsigned>(value(q[j]));
      }
    }
    if (bytes < 1) fail_file(path_, "malformed base64 padding in a VTU array");
    const char b[3] = {static_cast<char>((v >> 16) & 255), static_cast<char>((v >> 8) & 255), static_cast<char>(v & 255)};
    buf_.append(b, static_cast<std::size_t>(bytes));
    return true;
  }
  std::string_view text_;
  std::string path_;
  std::size_t pos_ = 0;
  std::string buf_;
  std::size_t used_ = 0;
};

// ---------------------------------------------------------------------------------- VTU read
struct XmlTag {
  std::string name;
  std::map<std::string, std::string> attrs;
  bool closing = false, self_closing = false;
  std::size_t begin = 0, end = 0;   // byte range of the tag itself ('<' .. after '>')
};

std::string xml_unescape(std::string_view s) {
  std::string o;
  for (std::size_t i = 0; i < s.size(); ++i) {
    if (s[i] == '&') {
      const auto semi = s.find(';', i);
      const std::string_view ent = s.substr(i, semi == std::string_view::npos ? 1 : semi - i + 1);
      if (ent == "&amp;") o += '&';
      else if (ent == "&lt;") o += '<';
      else if (ent == "&gt;") o += '>';
      else if (ent == "&quot;") o += '"';
      else if (ent == "&apos;") o += '\'';
      else {
        o += '&';
        continue;
      }
      i = semi;
    } else {
      o += s[i];
    }
  }
  return o;
}

int line_of(const std::string& data, std::size_t pos) {
  return 1 + static_cast<int>(std::count(data.begin(), data.begin() + static_cast<long>(std::min(pos, data.size())), '\n'));
}

// The next tag at or after `pos`; false at the end of the text.
bool next_tag(const std::string& data, std::size_t& pos, XmlTag& tag, const std::string& path) {
  for (;;) {
    const auto lt = data.find('<', pos);
    if (lt == std::string::npos) return false;
    if (data.compare(lt, 4, "<!--") == 0) {
      const auto e = data.find("-->", lt);
      if (e == std::string::npos) fail_file(path, "line " + std::to_string(line_of(data, lt)) + ": unterminated XML comment");
      pos = e + 3;
      continue;
    }
    if (data.compare(lt, 2, "<?") == 0 || data.compare(lt, 2, "<!") == 0) {
      const auto e = data.find('>', lt);
      if (e == std::string::npos) fail_file(path, "line " + std::to_string(line_of(data, lt)) + ": unterminated XML declaration");
      pos = e + 1;
      continue;
    }
    const auto gt = data.find('>', lt);
    if (gt == std::string::npos) fail_file(path, "line " + std::to_string(line_of(data, lt)) + ": unterminated XML tag");
    std::string_view body = std::string_view(data).substr(lt + 1, gt - lt - 1);
    tag = XmlTag{};
    tag.begin = lt;
    tag.end = gt + 1;
    if (!body.empty() && body.front() == '/') {
      tag.closing = true;
      body.remove_prefix(1);
    }
    if (!body.empty() && body.back() == '/') {
      tag.self_closing = true;
      body.remove_suffix(1);
    }
    std::size_t i = 0;
    while (i < body.size() && !std::isspace(static_cast<unsigned char>(body[i]))) ++i;
    tag.name = std::string(body.substr(0, i));
    while (i < body.size()) {
      while (i < body.size() && std::isspace(static_cast<unsigned char>(body[i]))) ++i;
      if (i >= body.size()) break;
      const auto eq = body.find('=', i);
      if (eq == std::string_view::npos) fail_file(path, "line " + std::to_string(line_of(data, lt)) + ": malformed XML attribute");
      const std::string key(trim(body.substr(i, eq - i)));
      std::size_t q = eq + 1;
      while (q < body.size() && std::isspace(static_cast<unsigned char>(body[q]))) ++q;
      if (q >= body.size() || (body[q] != '"' && body[q] != '\''))
        fail_file(path, "line " + std::to_string(line_of(data, lt)) + ": XML attribute " + key + " is not quoted");
      const auto close = body.find(body[q], q + 1);
      if (close == std::string_view::npos)
        fail_file(path, "line " + std::to_string(line_of(data, lt)) + ": unterminated XML attribute " + key);
      tag.attrs[key] = xml_unescape(body.substr(q + 1, close - q - 1));
      i = close + 1;
    }
    pos = gt + 1;
    return true;
  }
}

struct RawArray {
  std::string section;   // Points, Cells, PointData, CellData
  std::map<std::string, std::string> attrs;
  std::string_view content;
  int line = 0;
};

struct VtuFile {
  long long n_points = 0, n_cells = 0;
  std::vector<double> points;              // 3 * n_points
  std::vector<long long> connectivity, offsets;
  std::vector<int> types;
  std::map<std::string, VtkArray> point_data, cell_data;
};

std::size_t vtk_type_size(const std::string& t) {
  if (t == "Int8" || t == "UInt8" || t == "Char") return 1;
  if (t == "Int16" || t == "UInt16") return 2;
  if (t == "Int32" || t == "UInt32" || t == "Float32") return 4;
  if (t == "Int64" || t == "UInt64" || t == "Float64") return 8;
  return 0;
}

enum class VtkType { I8, U8, I16, U16, I32, U32, I64, U64, F32, F64 };
VtkType vtk_type(const std::string& t) {
  if (t == "Int8" || t == "Char") return VtkType::I8;
  if (t == "UInt8") return VtkType::U8;
  if (t == "Int16") return VtkType::I16;
  if (t == "UInt16") return VtkType::U16;
  if (t == "Int32") return VtkType::I32;
  if (t == "UInt32") return VtkType::U32;
  if (t == "Int64") return VtkType::I64;
  if (t == "UInt64") return VtkType::U64;
  if (t == "Float32") return VtkType::F32;
  return VtkType::F64;
}
double vtk_get(BinaryCursor& c, VtkType t) {
  switch (t) {
    case VtkType::I8: return c.get<int8_t>("Int8");
    case VtkType::U8: return c.get<uint8_t>("UInt8");
    case VtkType::I16: return c.get<int16_t>("Int16");
    case VtkType::U16: return c.get<uint16_t>("UInt16");
    case VtkType::I32: return c.get<int32_t>("Int32");
    case VtkType::U32: return c.get<uint32_t>("UInt32");
    case VtkType::I64: return static_cast<double>(c.get<int64_t>("Int64"));
    case VtkType::U64: return static_cast<double>(c.get<uint64_t>("UInt64"));
    case VtkType::F32: return c.get<float>("Float32");
    case VtkType::F64: return c.get<double>("Float64");
  }
  return 0;
}

struct VtuDecoder {
  std::string path;
  bool little = true;
  bool header64 = false;
  bool zlib = false;
  std::string_view appended;   // after the '_' marker
  bool appended_base64 = false;

  // Reads `n` header words of the header type from a byte source.
  template <class Take>
  std::vector<uint64_t> header_words(Take&& take, std::size_t n) const {
    const std::size_t w = header64 ? 8 : 4;
    const std::string bytes = take(n * w);
    BinaryCursor c(bytes, 0, little, path);
    std::vector<uint64_t> out(n);
    for (auto& v : out) v = header64 ? c.get<uint64_t>("header") : c.get<uint32_t>("header");
    return out;
  }
  // The raw bytes of one array from a byte source (base64 stream or raw appended bytes).
  template <class Take>
  std::string payload(Take&& take, const std::string& name) const {
    if (!zlib) {
      const uint64_t n = header_words(take, 1)[0];
      if (n > (1ull << 40)) fail_file(path, "VTU array '" + name + "' has an implausible size (corrupt header)");
      return take(static_cast<std::size_t>(n));
    }
    const auto h = header_words(take, 3);
    const uint64_t blocks = h[0], block_size = h[1], last = h[2];
    if (blocks > (1ull << 32)) fail_file(path, "VTU array '" + name + "' has a corrupt compression header");
    const auto sizes = header_words(take, static_cast<std::size_t>(blocks));
    std::string out;
    for (uint64_t b = 0; b < blocks; ++b) {
      const std::string comp = take(static_cast<std::size_t>(sizes[b]));
      uLongf dest = static_cast<uLongf>((b + 1 == blocks && last != 0) ? last : block_size);
      std::string block(dest, '\0');
      if (uncompress(reinterpret_cast<Bytef*>(block.data()), &dest, reinterpret_cast<const Bytef*>(comp.data()),
                     static_cast<uLong>(comp.size())) != Z_OK)
        fail_file(path, "VTU array '" + name + "': zlib data is corrupt");
      block.resize(dest);
      out += block;
    }
    return out;
  }

  std::vector<double> decode(const RawArray& a, std::size_t expected_values) const {
    const std::string name = a.attrs.count("Name") ? a.attrs.at("Name") : a.section;
    const std::string type = a.attrs.count("type") ? a.attrs.at("type") : "";
    const std::size_t ts = vtk_type_size(type);
    if (ts == 0) fail_file(path, "line " + std::to_string(a.line) + ": VTU array '" + name + "' has unsupported type '" + type + "'");
    const std::string format = a.attrs.count("format") ? a.attrs.at("format") : "ascii";
    std::vector<double> values;
    if (format == "ascii") {
      const auto tok = split_ws(a.content);
      values.resize(tok.size());
      for (std::size_t i = 0; i < tok.size(); ++i)
        if (!parse_double(tok[i], values[i]))
          fail_file(path, "line " + std::to_string(a.line) + ": VTU array '" + name + "' has a non-number '" +
                              std::string(tok[i].substr(0, 20)) + "'");
    } else {
      std::string bytes;
      if (format == "binary") {
        Base64Stream s(a.content, path);
        bytes = payload([&](std::size_t n) { return s.take(n); }, name);
      } else if (format == "appended") {
        long long off = 0;
        if (!a.attrs.count("offset") || !parse_long(a.attrs.at("offset"), off) || off < 0 ||
            static_cast<std::size_t>(off) > appended.size())
          fail_file(path, "line " + std::to_string(a.line) + ": VTU array '" + name + "' has a bad appended offset");
        if (appended_base64) {
          Base64Stream s(appended.substr(static_cast<std::size_t>(off)), path);
          bytes = payload([&](std::size_t n) { return s.take(n); }, name);
        } else {
          std::size_t p = static_cast<std::size_t>(off);
          bytes = payload(
              [&](std::size_t n) {
                if (p + n > appended.size()) fail_file(path, "VTU appended data is truncated (array '" + name + "')");
                std::string o(appended.substr(p, n));
                p += n;
                return o;
              },
              name);
        }
      } else {
        fail_file(path, "line " + std::to_string(a.line) + ": VTU array '" + name + "' has unknown format '" + format + "'");
      }
      if (bytes.size() % ts != 0) fail_file(path, "VTU array '" + name + "' byte count is not a multiple of its type size");
      BinaryCursor c(bytes, 0, little, path);
      values.resize(bytes.size() / ts);
      const VtkType vt = vtk_type(type);
      for (auto& v : values) v = vtk_get(c, vt);
    }
    if (expected_values != static_cast<std::size_t>(-1) && values.size() != expected_values)
      fail_file(path, "line " + std::to_string(a.line) + ": VTU array '" + name + "' has " + std::to_string(values.size()) +
                          " values, expected " + std::to_string(expected_values));
    return values;
  }
};

VtuFile parse_vtu(const std::string& path) {
  const std::string data = read_text_file(path);
  VtuFile f;
  VtuDecoder dec;
  dec.path = path;
  std::vector<RawArray> arrays;
  std::vector<std::string> stack;
  bool have_vtkfile = false, have_piece = false;
  std::size_t pos = 0;
  XmlTag tag;
  while (next_tag(data, pos, tag, path)) {
    const int line = line_of(data, tag.begin);
    auto err = [&](const std::string& what) { fail_file(path, "line " + std::to_string(line) + ": " + what); };
    if (tag.closing) {
      if (stack.empty() || stack.back() != tag.name) err("unexpected </" + tag.name + ">");
      stack.pop_back();
      continue;
    }
    if (tag.name == "VTKFile") {
      have_vtkfile = true;
      if (tag.attrs["type"] != "UnstructuredGrid") err("VTK file type is '" + tag.attrs["type"] + "', expected UnstructuredGrid");
      dec.little = tag.attrs.count("byte_order") == 0 || tag.attrs["byte_order"] == "LittleEndian";
      dec.header64 = tag.attrs.count("header_type") && tag.attrs["header_type"] == "UInt64";
      if (tag.attrs.count("compressor")) {
        if (tag.attrs["compressor"] != "vtkZLibDataCompressor") err("unsupported compressor " + tag.attrs["compressor"]);
        dec.zlib = true;
      }
    } else if (tag.name == "Piece") {
      if (have_piece) err("VTU files with several pieces are not supported");
      have_piece = true;
      long long np = -1, nc = -1;
      if (!parse_long(tag.attrs["NumberOfPoints"], np) || !parse_long(tag.attrs["NumberOfCells"], nc) || np < 0 || nc < 0)
        err("Piece needs NumberOfPoints and NumberOfCells");
      f.n_points = np;
      f.n_cells = nc;
    } else if (tag.name == "DataArray") {
      RawArray a;
      a.section = stack.empty() ? "" : stack.back();
      a.attrs = tag.attrs;
      a.line = line;
      if (!tag.self_closing) {
        const auto close = data.find("</DataArray>", tag.end);
        if (close == std::string::npos) err("DataArray has no </DataArray>");
        a.content = std::string_view(data).substr(tag.end, close - tag.end);
        // VTK may nest <InformationKey> elements after the values: keep the text before them.
        const auto nested = a.content.find('<');
        if (nested != std::string_view::npos) a.content = a.content.substr(0, nested);
        pos = close + std::string("</DataArray>").size();
      }
      arrays.push_back(a);
      continue;   // the closing tag was consumed
    } else if (tag.name == "AppendedData") {
      const auto underscore = data.find('_', tag.end);
      if (underscore == std::string::npos) err("AppendedData has no '_' marker");
      const auto close = data.rfind("</AppendedData>");
      dec.appended = std::string_view(data).substr(underscore + 1, (close == std::string::npos || close < underscore ? data.size() : close) - underscore - 1);
      dec.appended_base64 = tag.attrs["encoding"] == "base64";
      break;   // the rest is binary data
    }
    if (!tag.self_closing) stack.push_back(tag.name);
  }
  if (!have_vtkfile) fail_file(path, "not a VTK XML file (no <VTKFile>)");
  if (!have_piece) fail_file(path, "VTU file has no <Piece>");
  const std::size_t any = static_cast<std::size_t>(-1);
  bool have_points = false, have_conn = false, have_off = false, have_types = false;
  std::vector<std::pair<const RawArray*, bool>> data_arrays;
  for (const RawArray& a : arrays) {
    const std::string name = a.attrs.count("Name") ? a.attrs.at("Name") : "";
    if (a.section == "Points") {
      f.points = dec.decode(a, static_cast<std::size_t>(3 * f.n_points));
      have_points = true;
    } else if (a.section == "Cells") {
      const std::vector<double> v = dec.decode(a, name == "offsets" || name == "types" ? static_cast<std::size_t>(f.n_cells) : any);
      if (name == "connectivity") {
        f.connectivity.assign(v.begin(), v.end());
        have_conn = true;
      } else if (name == "offsets") {
        f.offsets.assign(v.begin(), v.end());
        have_off = true;
      } else if (name == "types") {
        f.types.assign(v.begin(), v.end());
        have_types = true;
      }
    } else if (a.section == "PointData" || a.section == "CellData") {
      data_arrays.emplace_back(&a, a.section == "PointData");
    }
  }
  if (!have_points && f.n_points > 0) fail_file(path, "VTU file has no <Points> array");
  if (!have_conn || !have_off || !have_types) fail_file(path, "VTU <Cells> needs connectivity, offsets and types arrays");
  long long prev = 0;
  for (std::size_t c = 0; c < f.offsets.size(); ++c) {
    if (f.offsets[c] < prev || f.offsets[c] > static_cast<long long>(f.connectivity.size()))
      fail_file(path, "VTU cell offsets are not increasing or exceed the connectivity (cell " + std::to_string(c) + ")");
    prev = f.offsets[c];
  }
  for (long long v : f.connectivity)
    if (v < 0 || v >= f.n_points)
      fail_file(path, "VTU connectivity refers to point " + std::to_string(v) + " of " + std::to_string(f.n_points));
  for (std::size_t i = 0; i < f.points.size(); ++i)
    if (!std::isfinite(f.points[i])) fail_file(path, "VTU point " + std::to_string(i / 3) + " is not finite");
  for (const auto& [a, is_point] : data_arrays) {
    VtkArray arr;
    long long comps = 1;
    if (a->attrs.count("NumberOfComponents") && (!parse_long(a->attrs.at("NumberOfComponents"), comps) || comps < 1))
      fail_file(path, "line " + std::to_string(a->line) + ": bad NumberOfComponents");
    arr.components = static_cast<int>(comps);
    const long long tuples = is_point ? f.n_points : f.n_cells;
    arr.values = dec.decode(*a, static_cast<std::size_t>(tuples * comps));
    const std::string name = a->attrs.count("Name") ? a->attrs.at("Name") : (is_point ? "point_array" : "cell_array");
    (is_point ? f.point_data : f.cell_data)[name] = std::move(arr);
  }
  return f;
}

// Cells of the given VTK types, with the cell data arrays restricted to them.
std::vector<std::size_t> select_cells(const VtuFile& f, const std::set<int>& types) {
  std::vector<std::size_t> out;
  for (std::size_t c = 0; c < f.types.size(); ++c)
    if (types.count(f.types[c])) out.push_back(c);
  return out;
}

void restrict_cell_data(const VtuFile& f, const std::vector<std::size_t>& cells, VtkData* data, const std::string& skip) {
  if (!data) return;
  data->point_data = f.point_data;
  data->cell_data.clear();
  for (const auto& [name, arr] : f.cell_data) {
    if (name == skip) continue;
    VtkArray r;
    r.components = arr.components;
    r.values.reserve(cells.size() * arr.components);
    for (std::size_t c : cells)
      for (int k = 0; k < arr.components; ++k) r.values.push_back(arr.values[c * arr.components + k]);
    data->cell_data[name] = std::move(r);
  }
}

long long cell_begin(const VtuFile& f, std::size_t c) { return c == 0 ? 0 : f.offsets[c - 1]; }

TetMesh read_vtu_tets(const std::string& path, VtkData* data) {
  const VtuFile f = parse_vtu(path);
  std::set<int> three_d;
  for (std::size_t c = 0; c < f.types.size(); ++c) {
    const int t = f.types[c];
    if (t == 12 || t == 13 || t == 14 || t == 25 || t == 26 || t == 27 || t == 29 || t == 42)
      fail_file(path, "VTU cell " + std::to_string(c) + " has VTK type " + std::to_string(t) +
                          ", a volume cell other than a tetrahedron, which regfem does not support");
  }
  const bool has4 = std::count(f.types.begin(), f.types.end(), 10) > 0, has10 = std::count(f.types.begin(), f.types.end(), 24) > 0;
  if (has4 && has10) fail_file(path, "VTU file mixes linear and quadratic tetrahedra");
  if (!has4 && !has10) fail_file(path, "VTU file has no tetrahedra (VTK types 10 or 24)");
  const auto cells = select_cells(f, {has4 ? 10 : 24});
  TetMesh mesh;
  mesh.nodes_per_tet = has4 ? 4 : 10;
  for (long long i = 0; i < f.n_points; ++i) mesh.nodes.emplace_back(f.points[3 * i], f.points[3 * i + 1], f.points[3 * i + 2]);
  for (std::size_t c : cells) {
    const long long b = cell_begin(f, c), e = f.offsets[c];
    if (e - b != mesh.nodes_per_tet)
      fail_file(path, "VTU cell " + std::to_string(c) + " has " + std::to_string(e - b) + " points, expected " +
                          std::to_string(mesh.nodes_per_tet));
    mesh.tets.emplace_back(f.connectivity.begin() + b, f.connectivity.begin() + e);
  }
  const auto region = f.cell_data.find("region");
  if (region != f.cell_data.end()) {
    if (region->second.components != 1) fail_file(path, "VTU cell array 'region' must have one component");
    for (std::size_t c : cells) mesh.labels.push_back(static_cast<int>(std::lround(region->second.values[c])));
  }
  restrict_cell_data(f, cells, data, "region");
  return mesh;
}

// ---------------------------------------------------------------------------------- VTU write
std::string b64_array(const std::string& raw) {
  std::string header;
  put_binary<uint64_t>(header, raw.size());
  return base64(header) + base64(raw);
}

std::string data_array(const std::string& type, const std::string& name, int components, const std::string& raw) {
  std::string s = "        <DataArray type=\"" + type + "\"";
  if (!name.empty()) s += " Name=\"" + xml_escape(name) + "\"";
  if (components != 1) s += " NumberOfComponents=\"" + std::to_string(components) + "\"";
  s += " format=\"binary\">\n          " + b64_array(raw) + "\n        </DataArray>\n";
  return s;
}

std::string float64_array(const std::string& name, int components, const std::vector<double>& v) {
  std::string raw;
  raw.reserve(v.size() * 8);
  for (double x : v) put_binary<double>(raw, x);
  return data_array("Float64", name, components, raw);
}

std::string data_section(const char* tag, const std::map<std::string, VtkArray>& arrays, std::size_t tuples,
                         const std::string& path, const char* what, const std::string& extra = {}) {
  if (arrays.empty() && extra.empty()) return {};
  std::string s = std::string("      <") + tag + ">\n" + extra;
  for (const auto& [name, arr] : arrays) {
    if (arr.components < 1 || arr.values.size() != tuples * static_cast<std::size_t>(arr.components))
      fail_file(path, std::string(what) + " array '" + name + "' has " + std::to_string(arr.values.size()) + " values, expected " +
                          std::to_string(tuples) + " x " + std::to_string(arr.components));
    s += float64_array(name, arr.components, arr.values);
  }
  s += std::string("      </") + tag + ">\n";
  return s;
}

void write_vtu(const std::string& path, const std::vector<Eigen::Vector3d>& points,
               const std::vector<const int*>& cells, int nodes_per_cell, int vtk_type, const std::vector<int>* labels,
               const VtkData& data) {
  if (!ends_with_ci(path, ".vtu")) fail_file(path, "output must end in .vtu");
  if (labels && data.cell_data.count("region")) fail_file(path, "cell data 'region' clashes with the mesh labels");
  require_writable(path);
  std::string raw;
  std::vector<double> pts;
  pts.reserve(points.size() * 3);
  for (const auto& p : points)
    for (int d = 0; d < 3; ++d) pts.push_back(p[d]);
  std::string s = "<?xml version=\"1.0\"?>\n<!-- regfem " REGFEM_VERSION ": coordinates in mm RAS+ -->\n";
  s += "<VTKFile type=\"UnstructuredGrid\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\">\n";
  s += "  <UnstructuredGrid>\n    <Piece NumberOfPoints=\"" + std::to_string(points.size()) + "\" NumberOfCells=\"" +
       std::to_string(cells.size()) + "\">\n";
  s += data_section("PointData", data.point_data, points.size(), path, "point");
  std::string region;
  if (labels) {
    raw.clear();
    for (int l : *labels) put_binary<int32_t>(raw, l);
    region = data_array("Int32", "region", 1, raw);
  }
  s += data_section("CellData", data.cell_data, cells.size(), path, "cell", region);
  s += "      <Points>\n" + float64_array("Points", 3, pts) + "      </Points>\n";
  s += "      <Cells>\n";
  raw.clear();
  for (const int* c : cells)
    for (int k = 0; k < nodes_per_cell; ++k) put_binary<int64_t>(raw, c[k]);
  s += data_array("Int64", "connectivity", 1, raw);
  raw.clear();
  for (std::size_t c = 0; c < cells.size(); ++c) put_binary<int64_t>(raw, static_cast<int64_t>((c + 1) * nodes_per_cell));
  s += data_array("Int64", "offsets", 1, raw);
  raw.assign(cells.size(), static_cast<char>(vtk_type));
  s += data_array("UInt8", "types", 1, raw);
  s += "      </Cells>\n    </Piece>\n  </UnstructuredGrid>\n</VTKFile>\n";
  write_text_file(path, s);
}

}  // namespace

TetMesh read_tet_mesh(const std::string& path, VtkData* data) {
  TetMesh mesh;
  if (ends_with_ci(path, ".msh")) {
    mesh = read_msh(path);
    if (data) *data = VtkData{};
  } else if (ends_with_ci(path, ".vtu")) {
    mesh = read_vtu_tets(path, data);
  } else {
    fail_file(path, "unknown tet mesh format (expected .msh or .vtu)");
  }
  // Indices and finiteness (orientation is left to the caller: validate_tet_mesh).
  const int n = static_cast<int>(mesh.nodes.size());
  for (std::size_t t = 0; t < mesh.tets.size(); ++t)
    for (int v : mesh.tets[t])
      if (v < 0 || v >= n) fail_file(path, "tetrahedron " + std::to_string(t) + " refers to node " + std::to_string(v) + " of " + std::to_string(n));
  return mesh;
}

bool vtu_holds_surface(const std::string& path) {
  VtuFile f;
  try {
    f = parse_vtu(path);
  } catch (const Error&) {
    return false;  // the tet reader then names the problem
  }
  const auto has = [&](int type) { return std::count(f.types.begin(), f.types.end(), type) > 0; };
  return !has(10) && !has(24) && has(5);
}

TriangleMesh read_surface_vtu(const std::string& path, VtkData* data) {
  const VtuFile f = parse_vtu(path);
  const auto cells = select_cells(f, {5});
  if (cells.empty()) fail_file(path, "VTU file has no triangles (VTK type 5)");
  TriangleMesh mesh;
  for (long long i = 0; i < f.n_points; ++i) mesh.vertices.emplace_back(f.points[3 * i], f.points[3 * i + 1], f.points[3 * i + 2]);
  for (std::size_t c : cells) {
    const long long b = cell_begin(f, c);
    if (f.offsets[c] - b != 3) fail_file(path, "VTU triangle cell " + std::to_string(c) + " does not have 3 points");
    mesh.faces.emplace_back(static_cast<int>(f.connectivity[b]), static_cast<int>(f.connectivity[b + 1]),
                            static_cast<int>(f.connectivity[b + 2]));
  }
  restrict_cell_data(f, cells, data, "");
  validate_mesh(mesh, path);
  return mesh;
}

void write_tet_mesh_vtu(const std::string& path, const TetMesh& mesh, const VtkData& data) {
  // Indices and finiteness only: a deformed mesh with inverted tets must still be viewable.
  if (mesh.tets.empty()) fail_file(path, "mesh has no tetrahedra");
  if (mesh.nodes_per_tet != 4 && mesh.nodes_per_tet != 10) fail_file(path, "tetrahedra must have 4 or 10 nodes");
  if (!mesh.labels.empty() && mesh.labels.size() != mesh.tets.size()) fail_file(path, "labels do not match the tetrahedra");
  for (std::size_t i = 0; i < mesh.nodes.size(); ++i)
    if (!mesh.nodes[i].allFinite()) fail_file(path, "node " + std::to_string(i) + " is not finite");
  for (std::size_t t = 0; t < mesh.tets.size(); ++t) {
    if (static_cast<int>(mesh.tets[t].size()) != mesh.nodes_per_tet)
      fail_file(path, "tetrahedron " + std::to_string(t) + " has the wrong number of nodes");
    for (int v : mesh.tets[t])
      if (v < 0 || v >= static_cast<int>(mesh.nodes.size()))
        fail_file(path, "tetrahedron " + std::to_string(t) + " refers to node " + std::to_string(v) + " out of range");
  }
  std::vector<const int*> cells;
  cells.reserve(mesh.tets.size());
  for (const auto& t : mesh.tets) cells.push_back(t.data());
  write_vtu(path, mesh.nodes, cells, mesh.nodes_per_tet, mesh.nodes_per_tet == 10 ? 24 : 10,
            mesh.labels.empty() ? nullptr : &mesh.labels, data);
}

void write_surface_vtu(const std::string& path, const TriangleMesh& mesh, const VtkData& data) {
  validate_mesh(mesh, path);
  std::vector<const int*> cells;
  cells.reserve(mesh.faces.size());
  for (const auto& f : mesh.faces) cells.push_back(f.data());
  write_vtu(path, mesh.vertices, cells, 3, 5, nullptr, data);
}

void write_tet_mesh_msh(const std::string& path, const TetMesh& mesh) {
  if (!ends_with_ci(path, ".msh")) fail_file(path, "output must end in .msh");
  if (mesh.tets.empty()) fail_file(path, "mesh has no tetrahedra");
  if (mesh.nodes_per_tet != 4 && mesh.nodes_per_tet != 10) fail_file(path, "tetrahedra must have 4 or 10 nodes");
  if (!mesh.labels.empty() && mesh.labels.size() != mesh.tets.size()) fail_file(path, "labels do not match the tetrahedra");
  require_writable(path);
  const int n = static_cast<int>(mesh.nodes.size());
  // Surface tags: keep positive unique ones, give the others unused positive tags.
  std::set<int> used;
  for (const auto& s : mesh.surfaces)
    if (s.tag > 0) used.insert(s.tag);
  std::vector<int> tags;
  std::set<int> taken;
  int next = 1;
  for (const auto& s : mesh.surfaces) {
    int t = s.tag;
    if (t <= 0 || taken.count(t)) {
      while (used.count(next) || taken.count(next)) ++next;
      t = next;
    }
    taken.insert(t);
    tags.push_back(t);
  }
  std::string o = "$MeshFormat\n2.2 0 8\n$EndMeshFormat\n";
  if (!mesh.surfaces.empty()) {
    o += "$PhysicalNames\n" + std::to_string(mesh.surfaces.size()) + "\n";
    for (std::size_t s = 0; s < mesh.surfaces.size(); ++s) {
      std::string name = mesh.surfaces[s].name;
      std::replace(name.begin(), name.end(), '"', '\'');
      o += "2 " + std::to_string(tags[s]) + " \"" + name + "\"\n";
    }
    o += "$EndPhysicalNames\n";
  }
  o += "$Nodes\n" + std::to_string(n) + "\n";
  for (int i = 0; i < n; ++i) {
    if (!mesh.nodes[i].allFinite()) fail_file(path, "node " + std::to_string(i) + " is not finite");
    o += std::to_string(i + 1) + " " + fmt(mesh.nodes[i]) + "\n";
  }
  o += "$EndNodes\n";
  std::size_t count = mesh.tets.size();
  for (const auto& s : mesh.surfaces) count += s.triangles.size();
  o += "$Elements\n" + std::to_string(count) + "\n";
  std::size_t id = 1;
  for (std::size_t s = 0; s < mesh.surfaces.size(); ++s)
    for (const auto& t : mesh.surfaces[s].triangles) {
      for (int k = 0; k < 3; ++k)
        if (t[k] < 0 || t[k] >= n) fail_file(path, "surface '" + mesh.surfaces[s].name + "' refers to a node out of range");
      o += std::to_string(id++) + " 2 2 " + std::to_string(tags[s]) + " " + std::to_string(tags[s]) + " " +
           std::to_string(t[0] + 1) + " " + std::to_string(t[1] + 1) + " " + std::to_string(t[2] + 1) + "\n";
    }
  const int type = mesh.nodes_per_tet == 10 ? 11 : 4;
  for (std::size_t t = 0; t < mesh.tets.size(); ++t) {
    const auto& tet = mesh.tets[t];
    if (static_cast<int>(tet.size()) != mesh.nodes_per_tet) fail_file(path, "tetrahedron " + std::to_string(t) + " has the wrong node count");
    const int label = mesh.labels.empty() ? 0 : mesh.labels[t];
    o += std::to_string(id++) + " " + std::to_string(type) + " 2 " + std::to_string(label) + " " + std::to_string(label);
    for (int k = 0; k < mesh.nodes_per_tet; ++k) {
      const int v = tet[mesh.nodes_per_tet == 10 ? kGmshTet10[k] : k];
      if (v < 0 || v >= n) fail_file(path, "tetrahedron " + std::to_string(t) + " refers to a node out of range");
      o += " " + std::to_string(v + 1);
    }
    o += "\n";
  }
  o += "$EndElements\n";
  write_text_file(path, o);
}

}  // namespace reg
