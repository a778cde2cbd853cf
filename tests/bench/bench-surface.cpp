// bench-surface: Laplacian deformation and optimal-step NICP on ~50k-vertex surfaces.
// Goals (issue 6): Laplacian ≤ 0.2 s per solve after factorisation; NICP ≤ 5 s.
// No peer (libigl, CGAL, trimesh) is installed; anchors.md notes libigl re-factors on every
// call of its wrapper — the "factor" column is what a re-factoring peer would pay per solve.
// The machine is shared: medians of repeats, and still noisy.
#include <omp.h>
#include <sys/resource.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>

#include "reg/core/progress.hpp"
#include "reg/core/timer.hpp"
#include "reg/surface/laplacian_deformation.hpp"
#include "reg/surface/mesh_ops.hpp"
#include "reg/surface/nonrigid_icp.hpp"

namespace {

Eigen::Vector3d warp(const Eigen::Vector3d& p) {
  return p + Eigen::Vector3d(4 * std::sin(p[1] / 30.0), 3 * std::cos(p[0] / 25.0) - 3, -0.12 * p[2] + 2 * std::sin(p[0] / 40.0));
}

// Process CPU time (user + system, all threads), s.
double cpu_seconds() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return static_cast<double>(u.ru_utime.tv_sec + u.ru_stime.tv_sec) + 1e-6 * static_cast<double>(u.ru_utime.tv_usec + u.ru_stime.tv_usec);
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

}  // namespace

int run(int argc, char** argv) {
  std::setvbuf(stdout, nullptr, _IOLBF, 0);   // figures appear as they are measured
  const int subdiv = argc > 1 ? std::atoi(argv[1]) : 6;
  const int repeats = argc > 2 ? std::atoi(argv[2]) : 5;
  const int nicp_subdiv = argc > 3 ? std::atoi(argv[3]) : subdiv;   // NICP size (default: the same)
  const int nodes = argc > 4 ? std::atoi(argv[4]) : reg::NicpParams{}.target_nodes;   // NICP embedded nodes
  std::printf("bench-surface: %d threads (machine shared with other jobs: figures are noisy; medians of %d)\n",
              omp_get_max_threads(), repeats);
  const auto h = reg::make_hemisphere(subdiv, 50.0);
  std::printf("hemisphere: %zu vertices, %zu faces\n", h.vertices.size(), h.faces.size());

  // Laplacian: fixed base loop, 17 control vertices (nipple + 4 axes x 4), many solves.
  const auto border = reg::boundary_vertices(h);
  std::vector<int> fixed, control;
  for (int v = 0; v < static_cast<int>(h.vertices.size()); ++v)
    if (border[static_cast<std::size_t>(v)]) fixed.push_back(v);
  const int R = 1 << (subdiv + 1);
  control.push_back(0);
  for (int ring : {R / 5, 2 * R / 5, 3 * R / 5, 4 * R / 5})
    for (int q = 0; q < 4; ++q) control.push_back(1 + 3 * ring * (ring - 1) + q * (6 * ring / 4));
  reg::Timer tf;
  const reg::LaplacianDeformation lap(h, control, fixed);
  const double t_factor = tf.seconds();
  std::vector<double> ts;
  reg::LaplacianResult lr;
  for (int r = 0; r < repeats; ++r) {
    std::vector<Eigen::Vector3d> targets;
    for (int c : control) targets.push_back(warp(h.vertices[static_cast<std::size_t>(c)]) + Eigen::Vector3d(0, 0, 0.1 * r));
    reg::Timer t;
    lr = lap.deform(targets);
    ts.push_back(t.seconds());
  }
  std::printf("\n[1] Laplacian deformation, %zu vertices: factor %.3f s once; solve %.3f s per target set   [goal <= 0.2 s]\n",
              h.vertices.size(), t_factor, median(ts));
  std::printf("    (a peer that re-factors per call pays %.3f s per solve); change of Laplacian coordinates %.4f\n",
              t_factor + median(ts), lr.laplacian_change);

  // NICP: the hemisphere onto its warped copy (a different tessellation: the same level,
  // rotated about the axis by a fraction of a cell).
  const auto hn = reg::make_hemisphere(nicp_subdiv, 50.0);
  auto target = reg::make_hemisphere(nicp_subdiv, 50.0);
  for (auto& v : target.vertices) {
    const double c = std::cos(0.004), s = std::sin(0.004);
    v = warp(Eigen::Vector3d(c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]));
  }
  const int Rn = 1 << (nicp_subdiv + 1);
  std::vector<reg::NicpLandmark> lms{{0, warp(hn.vertices[0])}};
  for (int ring : {Rn / 5, 2 * Rn / 5, 3 * Rn / 5, 4 * Rn / 5})
    for (int q = 0; q < 4; ++q) {
      const int v = 1 + 3 * ring * (ring - 1) + q * (6 * ring / 4);
      lms.push_back({v, warp(hn.vertices[static_cast<std::size_t>(v)])});
    }
  const int nicp_repeats = std::max(1, repeats / 3);
  for (reg::NicpSolver solver : {reg::NicpSolver::Direct, reg::NicpSolver::ConjugateGradient}) {
    if (solver == reg::NicpSolver::ConjugateGradient && hn.vertices.size() > 2000) continue;   // far slower
    reg::NicpParams P;
    P.solver = solver;
    P.target_nodes = nodes;
    std::vector<double> tn, cn;
    reg::NicpResult nr;
    for (int r = 0; r < nicp_repeats; ++r) {
      reg::Timer t;
      const double c0 = cpu_seconds();
      nr = reg::nonrigid_icp(hn, target, lms, P, reg::null_progress());
      tn.push_back(t.seconds());
      cn.push_back(cpu_seconds() - c0);
    }
    double corr = 0;
    for (std::size_t v = 0; v < hn.vertices.size(); ++v) corr += (nr.deformed.vertices[v] - warp(hn.vertices[v])).norm();
    corr /= static_cast<double>(hn.vertices.size());
    std::printf("\n[2] NICP (Amberg 2007), %zu vertices, %s, %zu stiffnesses: wall %.2f s, CPU %.2f s, %d iterations   [goal <= 5 s]\n",
                hn.vertices.size(), nr.report.details["solver"].get<std::string>().c_str(), P.stiffness.size(), median(tn),
                median(cn), nr.report.iterations);
    std::printf("    mode %s, %ld nodes\n", nr.report.details["mode"].get<std::string>().c_str(), nr.report.details["nodes"].get<long>());
    if (nr.report.details.contains("factorisations"))
      std::printf("    %s: %ld factorisations %.2f s (L non-zeros %ld), %ld Woodbury updates (rank <= %ld)\n",
                  nr.report.details["solver"].get<std::string>().c_str(), nr.report.details["factorisations"].get<long>(),
                  nr.report.details["factor_seconds"].get<double>(), nr.report.details["factor_nonzeros"].get<long>(),
                  nr.report.details["low_rank_updates"].get<long>(), nr.report.details["max_update_rank"].get<long>());
    if (nr.report.details.contains("cpu_seconds")) {
      const auto& c = nr.report.details["cpu_seconds"];
      std::printf("    CPU s: setup %.2f, closest points %.2f, assemble+solve %.2f (of which assemble+factor %.2f)\n",
                  c["setup"].get<double>(), c["correspondence"].get<double>(), c["assemble_solve"].get<double>(),
                  c["assemble_factor"].get<double>());
    }
    std::printf("    mean surface distance %.3f mm, correspondence error %.3f mm, valid %.1f %%; closest points %.2f s, "
                "assemble+solve %.2f s\n",
                nr.mean_distance_mm, corr, 100 * nr.valid_fraction, nr.report.details["correspondence_seconds"].get<double>(),
                nr.report.details["solve_seconds"].get<double>());
  }
  return 0;
}

int main(int argc, char** argv) {
  for (int i = 1; i < argc; ++i)
    if (argv[i][0] == '-') {   // positional arguments only
      std::puts("Usage: bench-surface [SUBDIVISIONS=6] [REPEATS=5] [NICP_SUBDIVISIONS=SUBDIVISIONS] [NICP_NODES]");
      return std::string(argv[i]) == "--help" || std::string(argv[i]) == "-h" ? 0 : 2;
    }
  try {
    return run(argc, argv);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "bench-surface: %s\n", e.what());
    return 1;
  }
}
