// Benchmark of the distance-field filters (reg/sdf): dense mesh SDF, mask SDF, scaling.
//   bench-sdf [--runs N] [--out DIR] [--quick] [--no-scaling] [--mesh-only]
// --mesh-only: only the dense 128³ mesh SDF with the default (winding) sign (profiling).
// Prints medians of N runs (default 3) of wall-clock AND process CPU time (getrusage, all
// threads), the load average, and accuracy against brute force on a random sample of voxels.
// With --out DIR it writes the inputs and our fields as raw little-endian arrays (+ JSON) for
// tests/bench/sdf.sh, which runs the peers (OpenVDB, scipy) on the same data.
#include <omp.h>
#include <sys/resource.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <nlohmann/json.hpp>
#include <random>
#include <string>
#include <vector>

#include "reg/core/timer.hpp"
#include "reg/sdf/mask_sdf.hpp"
#include "reg/sdf/mesh_sdf.hpp"
#include "reg/sdf/shapes.hpp"
#include "reg/sdf/triangle_bvh.hpp"

using namespace reg;

namespace {

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.size() % 2 ? v[v.size() / 2] : 0.5 * (v[v.size() / 2 - 1] + v[v.size() / 2]);
}

double cpu_seconds() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return static_cast<double>(u.ru_utime.tv_sec + u.ru_stime.tv_sec) + 1e-6 * static_cast<double>(u.ru_utime.tv_usec + u.ru_stime.tv_usec);
}

std::string load_average() {
  std::ifstream f("/proc/loadavg");
  std::string a, b, c;
  f >> a >> b >> c;
  return a + " " + b + " " + c;
}

struct Times {
  double wall = 0, cpu = 0;   // medians, seconds
};

template <class F>
Times time_median(int runs, F&& f) {
  std::vector<double> w, c;
  for (int r = 0; r < runs; ++r) {
    const double c0 = cpu_seconds();
    Timer timer;
    f();
    w.push_back(timer.seconds());
    c.push_back(cpu_seconds() - c0);
  }
  return {median(w), median(c)};
}

Geometry cube(int n, double lo, double hi) {
  return Geometry::covering(Eigen::Vector3d::Constant(lo), Eigen::Vector3d::Constant(hi), {n, n, n});
}

// Torus with about `faces` triangles (aspect nu:nv = 5:1), R = 40 mm, r = 15 mm.
TriangleMesh torus(int faces) {
  const int nv = std::max(3, static_cast<int>(std::lround(std::sqrt(faces / 10.0))));
  const int nu = std::max(3, faces / (2 * nv));
  return make_torus(40, 15, nu, nv);
}

template <class T>
void write_raw(const std::string& path, const T* data, std::size_t n) {
  std::ofstream f(path, std::ios::binary);
  f.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(n * sizeof(T)));
}

}  // namespace

int main(int argc, char** argv) {
  int runs = 3;
  bool quick = false, scaling = true, mesh_only = false;
  std::string out;
  for (int a = 1; a < argc; ++a) {
    if (!std::strcmp(argv[a], "--runs") && a + 1 < argc) runs = std::atoi(argv[++a]);
    else if (!std::strcmp(argv[a], "--out") && a + 1 < argc) out = argv[++a];
    else if (!std::strcmp(argv[a], "--quick")) quick = true;
    else if (!std::strcmp(argv[a], "--no-scaling")) scaling = false;
    else if (!std::strcmp(argv[a], "--mesh-only")) {
      mesh_only = true;
      scaling = false;
    }
    else {
      std::fprintf(stderr, "usage: bench-sdf [--runs N] [--out DIR] [--quick] [--no-scaling] [--mesh-only]\n");
      return 2;
    }
  }
  runs = std::max(1, runs);
  nlohmann::json j;
  j["threads"] = omp_get_max_threads();
  j["runs"] = runs;
  std::printf("bench-sdf: %d OpenMP threads, medians of %d runs (shared, noisy machine; load average %s)\n",
              omp_get_max_threads(), runs, load_average().c_str());
  std::printf("cpu = process CPU seconds (all threads); on an idle machine wall ~ cpu / threads\n\n");
  j["load_average_start"] = load_average();

  // 1. Dense 128³ SDF of a closed 100k-triangle mesh.
  const TriangleMesh mesh = torus(100000);
  const Geometry g128 = cube(quick ? 64 : 128, -60, 60);
  MeshSdfResult res;
  std::printf("%-44s %9s %9s %12s %12s\n", "case", "wall s", "cpu s", "voxels/cpu-s", "max err mm");
  for (SignMethod s : {SignMethod::Winding, SignMethod::Parity, SignMethod::None}) {
    MeshSdfParams p;
    p.sign = s;
    MeshSdfResult r;
    const Times t = time_median(runs, [&] { r = MeshDistanceField(p).run(mesh, g128); });
    // Accuracy on 400 random voxels against brute force (all faces) and the exact winding number.
    std::mt19937 rng(5);
    std::uniform_int_distribution<std::size_t> pick(0, g128.voxel_count() - 1);
    double err = 0;
    int sign_wrong = 0;
    const TriangleBvh bvh(mesh);
    for (int q = 0; q < 400; ++q) {
      const std::size_t v = pick(rng);
      const int i = static_cast<int>(v % g128.size[0]), jj = static_cast<int>((v / g128.size[0]) % g128.size[1]),
                k = static_cast<int>(v / (static_cast<std::size_t>(g128.size[0]) * g128.size[1]));
      const Eigen::Vector3d x = g128.voxel_world(i, jj, k);
      double d2 = 1e300;
      for (const auto& f : mesh.faces)
        d2 = std::min(d2, point_triangle_distance_sq(x, mesh.vertices[f[0]], mesh.vertices[f[1]], mesh.vertices[f[2]]));
      err = std::max(err, std::abs(std::abs(r.distance.voxels[v]) - std::sqrt(d2)));
      if (s != SignMethod::None && d2 > 1e-12) sign_wrong += (r.distance.voxels[v] < 0) != (bvh.winding_number(x, 0.0) > 0.5);
    }
    char name[96];
    std::snprintf(name, sizeof name, "mesh SDF %d^3, %zu tri, sign %s", g128.size[0], mesh.faces.size(),
                  to_string(s).c_str());
    std::fflush(stdout);
    std::printf("%-44s %9.3f %9.3f %12.3g %12.2e  (sign errors %d/400)\n", name, t.wall, t.cpu,
                g128.voxel_count() / t.cpu, err, sign_wrong);
    j["mesh_sdf"][to_string(s)] = {{"seconds", t.wall}, {"cpu_seconds", t.cpu}, {"grid", g128.size[0]}, {"faces", mesh.faces.size()},
                                   {"max_error_mm", err}, {"sign_errors_of_400", sign_wrong},
                                   {"winding_evaluations", r.report.details["winding_evaluations"]}};
    if (s == SignMethod::Winding) res = r;
    if (mesh_only) {
      std::printf("  (details: %s)\n", r.report.details.dump().c_str());
      return 0;
    }
  }

  // 2. Mask → SDF on 256³ (a torus mask, 0.5 mm voxels).
  const int nm = quick ? 128 : 256;
  const Geometry gm = cube(nm, -64, 64);
  Mask mask(gm);
  for (int k = 0; k < nm; ++k)
    for (int jj = 0; jj < nm; ++jj)
      for (int i = 0; i < nm; ++i) {
        const Eigen::Vector3d x = gm.voxel_world(i, jj, k);
        const double rho = std::hypot(x.x(), x.y()) - 40;
        mask.at(i, jj, k) = rho * rho + x.z() * x.z() < 15.0 * 15.0;
      }
  MaskSdfResult mres;
  const Times tm = time_median(runs, [&] { mres = mask_sdf(mask); });
  char name[96];
  std::snprintf(name, sizeof name, "mask SDF %d^3 (exact EDT)", nm);
  std::printf("%-44s %9.3f %9.3f %12.3g\n", name, tm.wall, tm.cpu, gm.voxel_count() / tm.cpu);
  j["mask_sdf"] = {{"seconds", tm.wall}, {"cpu_seconds", tm.cpu}, {"grid", nm}};

  // 3. Scaling: triangles at 64³, grid size at 100k triangles, mask size (one run each).
  if (scaling) {
    std::printf("\nscaling (winding sign, 1 run each):\n%-12s %-10s %9s %9s\n", "triangles", "grid", "wall s", "cpu s");
    for (int faces : {1000, 10000, 100000, 400000}) {
      if (quick && faces > 100000) continue;
      const TriangleMesh m = torus(faces);
      const Geometry g = cube(64, -60, 60);
      const Times t = time_median(1, [&] { MeshDistanceField().run(m, g); });
      std::printf("%-12zu %-10s %9.3f %9.3f\n", m.faces.size(), "64^3", t.wall, t.cpu);
      j["scaling_triangles"].push_back({{"faces", m.faces.size()}, {"grid", 64}, {"seconds", t.wall}, {"cpu_seconds", t.cpu}});
    }
    for (int n : {32, 64, 128, 192}) {
      if (quick && n > 64) continue;
      const Geometry g = cube(n, -60, 60);
      const Times t = time_median(1, [&] { MeshDistanceField().run(mesh, g); });
      std::printf("%-12zu %-10s %9.3f %9.3f\n", mesh.faces.size(), (std::to_string(n) + "^3").c_str(), t.wall, t.cpu);
      j["scaling_grid"].push_back({{"faces", mesh.faces.size()}, {"grid", n}, {"seconds", t.wall}, {"cpu_seconds", t.cpu}});
    }
    std::printf("\nmask SDF scaling (ball, 1 run each):\n%-12s %9s %9s\n", "grid", "wall s", "cpu s");
    for (int n : {64, 128, 256}) {
      if (quick && n > 128) continue;
      const Geometry g = cube(n, -64, 64);
      Mask m(g);
      for (int k = 0; k < n; ++k)
        for (int jj = 0; jj < n; ++jj)
          for (int i = 0; i < n; ++i) m.at(i, jj, k) = g.voxel_world(i, jj, k).norm() < 50;
      const Times t = time_median(1, [&] { mask_sdf(m); });
      std::printf("%-12s %9.3f %9.3f\n", (std::to_string(n) + "^3").c_str(), t.wall, t.cpu);
      j["scaling_mask"].push_back({{"grid", n}, {"seconds", t.wall}, {"cpu_seconds", t.cpu}});
    }
  }
  j["load_average_end"] = load_average();
  std::printf("\nload average at the end: %s\n", load_average().c_str());

  if (!out.empty()) {
    std::vector<float> pts;
    std::vector<int> tris;
    for (const auto& v : mesh.vertices)
      for (int d = 0; d < 3; ++d) pts.push_back(static_cast<float>(v[d]));
    for (const auto& f : mesh.faces)
      for (int d = 0; d < 3; ++d) tris.push_back(f[d]);
    write_raw(out + "/mesh_points.f32", pts.data(), pts.size());
    write_raw(out + "/mesh_triangles.i32", tris.data(), tris.size());
    write_raw(out + "/mesh_sdf.f32", res.distance.voxels.data(), res.distance.voxels.size());
    write_raw(out + "/mask.u8", mask.voxels.data(), mask.voxels.size());
    write_raw(out + "/mask_sdf.f32", mres.distance.voxels.data(), mres.distance.voxels.size());
    j["mesh_grid"] = {{"size", g128.size[0]}, {"origin", g128.origin[0]}, {"spacing", g128.spacing[0]}};
    j["mask_grid"] = {{"size", nm}, {"origin", gm.origin[0]}, {"spacing", gm.spacing[0]}};
    std::ofstream(out + "/regfem.json") << j.dump(2) << "\n";
  }
  return 0;
}
