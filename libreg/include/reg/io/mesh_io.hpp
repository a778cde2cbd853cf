#pragma once
// Triangle meshes by extension: .ply (ascii and binary little/big endian), .obj, .stl
// (ascii and binary), .off. Coordinates are taken as mm RAS+ as stored.
//   PLY: faces with more than 3 vertices are fan-triangulated; extra vertex properties
//        (normals, colours, ...) and extra elements are skipped. Written as double x,y,z and
//        `list uchar int vertex_indices`.
//   OBJ: `v x y z`, `f a b c ...` with a, a/t, a//n, a/t/n and negative (relative) indices;
//        other records (vt, vn, g, o, s, usemtl, ...) are ignored.
//   STL: ascii or binary (told apart by the binary size rule); vertices with exactly equal
//        positions are merged. Binary STL stores float32.
//   OFF: `OFF` (also COFF/NOFF), counts, vertices, `n i0 .. in-1 [colour]` faces.
// Tet meshes:
//   Gmsh .msh 2.2 and 4.1 ASCII (read): node tags of any numbering are compacted to 0-based
//        indices in file order, keeping only nodes used by tetrahedra; 4-node (type 4) and
//        10-node (type 11) tets — Gmsh lists the tet10 edge nodes (0,1)(1,2)(0,2)(0,3)(2,3)(1,3),
//        converted here to the TetMesh/VTK order; label = physical tag (elementary tag when
//        the element has none); triangles (type 2, or corners of type 9) become
//        TetMesh::surfaces grouped by physical tag and named from $PhysicalNames.
//        Other 3-D elements (hexahedra, prisms, pyramids) are an error.
//   VTK .vtu XML UnstructuredGrid (read and write) with point and cell data so ParaView
//        shows displacements and labels. Written with base64 "binary" data arrays
//        (Float64 points, Int64 connectivity, header_type UInt64); read accepts ascii, binary
//        (optionally zlib-compressed) and appended (raw or base64) arrays. Tets are
//        VTK_TETRA (10) or VTK_QUADRATIC_TETRA (24, whose edge order is the TetMesh one);
//        labels are the cell data array "region".
// Every parse error throws reg::Error "<file>: line N: <problem>" (or the byte offset for
// binary data).
#include <map>
#include <string>
#include <vector>

#include "reg/mesh/tet_mesh.hpp"
#include "reg/mesh/triangle_mesh.hpp"

namespace reg {

TriangleMesh read_triangle_mesh(const std::string& path);   // throws naming the file
enum class PlyEncoding { Binary, Ascii };
// .ply/.obj/.stl/.off. `ply` picks binary (little endian) or ascii for .ply and .stl;
// .obj and .off are text. Coordinates are written in shortest round-trip form (exact).
void write_triangle_mesh(const std::string& path, const TriangleMesh& mesh, PlyEncoding ply = PlyEncoding::Binary);

// Per-point or per-cell arrays for VTU: name -> (components, values row-major).
struct VtkArray {
  int components = 1;
  std::vector<double> values;   // size = count * components
};
struct VtkData {
  std::map<std::string, VtkArray> point_data;
  std::map<std::string, VtkArray> cell_data;
};

// .msh or .vtu. For .vtu, `data` receives every point/cell array except "region"
// (cell arrays restricted to the tetrahedra, in mesh order).
TetMesh read_tet_mesh(const std::string& path, VtkData* data = nullptr);
// VTU with labels as cell data "region" (Int32) when mesh.labels is set; `data` arrays must
// have node_count() (point) or tet_count() (cell) tuples.
void write_tet_mesh_vtu(const std::string& path, const TetMesh& mesh, const VtkData& data = {});
// Gmsh 2.2 ASCII: nodes 1..N, surfaces as triangles (type 2) whose physical tag is the
// surface's tag (a tag <= 0 is replaced by an unused positive one) with its name in
// $PhysicalNames, then tets (type 4 or 11, Gmsh node order) whose physical and elementary
// tags are the label (0 when mesh.labels is empty).
void write_tet_mesh_msh(const std::string& path, const TetMesh& mesh);
// A triangle surface as VTU/VTP-compatible unstructured grid (e.g. |T_r| on the skin).
void write_surface_vtu(const std::string& path, const TriangleMesh& mesh, const VtkData& data = {});

// Triangles of a .vtu (VTK_TRIANGLE cells, e.g. as written by write_surface_vtu).
TriangleMesh read_surface_vtu(const std::string& path, VtkData* data = nullptr);
// True when a .vtu holds triangles and no tetrahedra (a surface, not a volume mesh);
// false for tet meshes and for files that cannot be parsed (read_tet_mesh then says why).
bool vtu_holds_surface(const std::string& path);

bool is_triangle_mesh_path(const std::string& path);   // .ply .obj .stl .off (any case)
bool is_tet_mesh_path(const std::string& path);        // .msh .vtu

}  // namespace reg
