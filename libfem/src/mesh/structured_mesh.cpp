#include "fem/mesh/structured_mesh.hpp"

#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cmath>

#include "reg/core/error.hpp"

namespace fem {

reg::TetMesh structured_tet_mesh(int nx, int ny, int nz,
                                 const std::function<Eigen::Vector3d(const Eigen::Vector3d&)>& map) {
  reg::require(nx > 0 && ny > 0 && nz > 0, "structured mesh: the number of cells must be positive");
  reg::TetMesh mesh;
  auto id = [&](int i, int j, int k) { return i + (nx + 1) * (j + (ny + 1) * k); };
  for (int k = 0; k <= nz; ++k)
    for (int j = 0; j <= ny; ++j)
      for (int i = 0; i <= nx; ++i)
        mesh.nodes.push_back(map(Eigen::Vector3d(double(i) / nx, double(j) / ny, double(k) / nz)));
  static const int perms[6][3] = {{0, 1, 2}, {0, 2, 1}, {1, 0, 2}, {1, 2, 0}, {2, 0, 1}, {2, 1, 0}};
  for (int k = 0; k < nz; ++k)
    for (int j = 0; j < ny; ++j)
      for (int i = 0; i < nx; ++i)
        for (const auto& p : perms) {
          std::array<int, 3> c{i, j, k};
          std::vector<int> tet{id(c[0], c[1], c[2])};
          for (int s = 0; s < 3; ++s) {
            ++c[p[s]];
            tet.push_back(id(c[0], c[1], c[2]));
          }
          const Eigen::Vector3d& x0 = mesh.nodes[tet[0]];
          const double v = (mesh.nodes[tet[1]] - x0).dot((mesh.nodes[tet[2]] - x0).cross(mesh.nodes[tet[3]] - x0));
          if (v < 0) std::swap(tet[2], tet[3]);
          mesh.tets.push_back(tet);
          mesh.labels.push_back(1);
        }
  return mesh;
}

reg::TetMesh box_tet_mesh(int nx, int ny, int nz, const Eigen::Vector3d& min, const Eigen::Vector3d& max) {
  return structured_tet_mesh(
      nx, ny, nz, [&](const Eigen::Vector3d& s) { return Eigen::Vector3d(min + (max - min).cwiseProduct(s)); });
}

reg::TetMesh cook_membrane_mesh(int n, double thickness_mm, int layers) {
  return structured_tet_mesh(n, n, layers, [&](const Eigen::Vector3d& p) {
    const double s = p[0], t = p[1];
    const Eigen::Vector2d P00(0, 0), P10(48, 44), P11(48, 60), P01(0, 44);
    const Eigen::Vector2d x = (1 - s) * (1 - t) * P00 + s * (1 - t) * P10 + s * t * P11 + (1 - s) * t * P01;
    return Eigen::Vector3d(x[0], x[1], p[2] * thickness_mm);
  });
}

reg::TetMesh half_ellipsoid_mesh(int n, double a, double b, double c) {
  const int nz = std::max(1, n / 2);
  return structured_tet_mesh(n, n, nz, [&](const Eigen::Vector3d& s) {
    const double x = 2 * s[0] - 1, y = 2 * s[1] - 1, z = s[2];
    // Cube-to-ball map (each face of the cube onto the sphere, volume-preserving in spirit).
    const double X = x * std::sqrt(std::max(0.0, 1 - y * y / 2 - z * z / 2 + y * y * z * z / 3));
    const double Y = y * std::sqrt(std::max(0.0, 1 - z * z / 2 - x * x / 2 + z * z * x * x / 3));
    const double Z = z * std::sqrt(std::max(0.0, 1 - x * x / 2 - y * y / 2 + x * x * y * y / 3));
    return Eigen::Vector3d(a * X, b * Y, c * Z);
  });
}

}  // namespace fem
