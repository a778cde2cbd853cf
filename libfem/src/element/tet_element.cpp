#include "fem/element/tet_element.hpp"

#include <Eigen/LU>
#include <array>
#include <utility>

#include "reg/core/error.hpp"

namespace fem {

void tet10_shape(double xi, double eta, double zeta, double N[10], double dN[10][3]) {
  const double L[4] = {1 - xi - eta - zeta, xi, eta, zeta};
  // dL_i/dξ_k
  static const double dL[4][3] = {{-1, -1, -1}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
  static const int edge[6][2] = {{0, 1}, {1, 2}, {0, 2}, {0, 3}, {1, 3}, {2, 3}};
  for (int i = 0; i < 4; ++i) {
    N[i] = L[i] * (2 * L[i] - 1);
    for (int k = 0; k < 3; ++k) dN[i][k] = (4 * L[i] - 1) * dL[i][k];
  }
  for (int e = 0; e < 6; ++e) {
    const int a = edge[e][0], b = edge[e][1];
    N[4 + e] = 4 * L[a] * L[b];
    for (int k = 0; k < 3; ++k) dN[4 + e][k] = 4 * (dL[a][k] * L[b] + L[a] * dL[b][k]);
  }
}

bool tet_quadrature(const std::vector<Eigen::Vector3d>& X, std::vector<QuadraturePoint>& points, double min_det,
                    int tet10_points) {
  points.clear();
  if (X.size() == 4) {
    Eigen::Matrix3d D;
    D << X[1] - X[0], X[2] - X[0], X[3] - X[0];
    const double det = D.determinant();
    if (!(det > min_det)) return false;
    const Eigen::Matrix3d Dinv = D.inverse();  // rows: ∂ξ_k/∂X
    QuadraturePoint q;
    q.weight_mm3 = det / 6.0;
    q.grad.resize(4);
    for (int a = 1; a < 4; ++a) q.grad[a] = Dinv.row(a - 1).transpose();
    q.grad[0] = -(q.grad[1] + q.grad[2] + q.grad[3]);
    q.N = {0.25, 0.25, 0.25, 0.25};
    points.push_back(q);
    return true;
  }
  reg::require(tet10_points == 4 || tet10_points == 14, "tet10 quadrature: use 4 or 14 points");
  // Barycentric (ξ, η, ζ) and weights on the unit tet (volume 1/6).
  std::vector<std::array<double, 4>> pts;  // ξ, η, ζ, weight
  if (tet10_points == 4) {
    // Keast/Gauss 4-point rule.
    const double a = 0.5854101966249685, b = 0.1381966011250105;
    pts = {{b, b, b, 1.0 / 24}, {a, b, b, 1.0 / 24}, {b, a, b, 1.0 / 24}, {b, b, a, 1.0 / 24}};
  } else {
    // Walkington's 14-point degree-5 rule: two orbits (a, b, b, b) and one (c, c, d, d).
    const double a1 = 0.06734224221008846, w1 = 0.01878132095300216;
    const double a2 = 0.7217942490673306, w2 = 0.012248840519393338;
    const double c = 0.045503704125658205, w3 = 0.007091003462847427;
    for (const auto& [a, w] : {std::pair{a1, w1}, std::pair{a2, w2}}) {
      const double b = (1 - a) / 3;
      for (int i = 0; i < 4; ++i) {
        double L[4] = {b, b, b, b};
        L[i] = a;
        pts.push_back({L[1], L[2], L[3], w});
      }
    }
    const double d = 0.5 - c;
    for (int i = 0; i < 4; ++i)
      for (int j = i + 1; j < 4; ++j) {
        double L[4] = {d, d, d, d};
        L[i] = L[j] = c;
        pts.push_back({L[1], L[2], L[3], w3});
      }
  }
  for (const auto& p : pts) {
    double N[10], dN[10][3];
    tet10_shape(p[0], p[1], p[2], N, dN);
    Eigen::Matrix3d Jm = Eigen::Matrix3d::Zero();  // ∂X/∂ξ
    for (int n = 0; n < 10; ++n)
      for (int k = 0; k < 3; ++k) Jm.col(k) += X[n] * dN[n][k];
    const double det = Jm.determinant();
    if (!(det > min_det)) return false;
    const Eigen::Matrix3d Jinv = Jm.inverse();
    QuadraturePoint q;
    q.weight_mm3 = det * p[3];
    q.grad.resize(10);
    q.N.assign(N, N + 10);
    for (int n = 0; n < 10; ++n) q.grad[n] = Jinv.transpose() * Eigen::Vector3d(dN[n][0], dN[n][1], dN[n][2]);
    points.push_back(q);
  }
  return true;
}

}  // namespace fem
