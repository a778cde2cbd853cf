// bench-lddmm: landmark LDDMM at the sizes. Prints time and accuracy side by side:
//  1. 5,000 landmarks → a 64³ forward field (optimisation + dense flow), goal ≤ 5 s on 2 cores;
//  2. dense flow by splat + FFT against exact kernel sums on the same 64³ grid: speed-up
//     (goal ≥ 20x) and field error (goal ≤ 1 % of the largest displacement).
// No peer tool (Deformetrica, greedy lmshoot) is installed; the anchors in
// ../shared/anchors.md give theirs. The machine is shared: medians of repeats, and still noisy.
#include <omp.h>
#include <sys/resource.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <random>
#include <string>

#include "reg/core/progress.hpp"
#include "reg/core/timer.hpp"
#include "reg/lddmm/dense_flow.hpp"
#include "reg/lddmm/landmark_lddmm.hpp"
#include "reg/transform/jacobian.hpp"

namespace {

Eigen::Vector3d warp(const Eigen::Vector3d& p) {
  return p + Eigen::Vector3d(8 * std::sin(p[1] / 40.0), 6 * std::cos(p[0] / 50.0) - 6, -0.1 * p[2] + 4 * std::sin(p[0] / 60.0));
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
  const int landmarks = argc > 1 ? std::atoi(argv[1]) : 5000;
  const int repeats = argc > 2 ? std::atoi(argv[2]) : 1;
  // Control-point spacing in units of σ: √2 = Deformetrica's default (its kernel width
  // σ_D = √2 σ, anchors.md); 1 = this library's default.
  const double spacing_sigma = argc > 3 ? std::atof(argv[3]) : std::sqrt(2.0);
  const int max_evaluations = argc > 4 ? std::atoi(argv[4]) : 30;
  const std::string integrator = argc > 5 ? argv[5] : "ralston";   // rk4 | ralston | euler
  std::printf("bench-lddmm: %d threads (machine shared with other jobs: wall figures are noisy, CPU figures less so; "
              "medians of %d)\n", omp_get_max_threads(), repeats);
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-60, 60);
  std::vector<Eigen::Vector3d> src, dst;
  for (int i = 0; i < landmarks; ++i) {
    const Eigen::Vector3d p(u(rng), u(rng), u(rng));
    src.push_back(p);
    dst.push_back(warp(p));
  }
  reg::LandmarkLddmmParams P;
  P.kernel = {{20.0, 1.0}};
  P.time_steps = 5;
  P.integrator = integrator == "ralston" ? reg::Integrator::Ralston
                 : integrator == "euler" ? reg::Integrator::Euler
                                         : reg::Integrator::RK4;
  P.control_points = reg::ControlPointMode::Grid;
  P.control_spacing_mm = spacing_sigma * 20.0;
  P.max_iterations = max_evaluations;
  P.tolerance = 1e-6;
  const reg::Geometry grid = reg::Geometry::covering({-70, -70, -70}, {70, 70, 70}, {64, 64, 64});
  std::vector<double> t_opt, t_flow, c_opt, c_flow;
  reg::LandmarkLddmmResult result;
  reg::DenseFlowResult fwd;
  for (int r = 0; r < repeats; ++r) {
    reg::Timer t;
    const double c0 = cpu_seconds();
    result = reg::LandmarkLddmm(P).run(src, dst, {}, reg::null_progress());
    t_opt.push_back(t.seconds());
    const double c1 = cpu_seconds();
    c_opt.push_back(c1 - c0);
    reg::Timer tf;
    reg::DenseFlowParams F;
    F.method = reg::FlowMethod::Fft;
    F.error_samples = 0;
    fwd = reg::flow_grid(result.geodesic, grid, reg::FlowDirection::Forward, F, reg::null_progress());
    t_flow.push_back(tf.seconds());
    c_flow.push_back(cpu_seconds() - c1);
  }
  double err_true = 0;
  for (std::size_t i = 0; i < src.size(); ++i) err_true += (result.deformed[i] - dst[i]).norm() / src.size();
  const auto js = reg::jacobian_stats(reg::jacobian_determinant(fwd.field));
  std::printf("\n[1] %d landmarks -> 64^3 forward field (sigma 20 mm, %d %s time steps, %s control points: %s at %.1f mm)\n",
              landmarks, P.time_steps, reg::integrator_name(P.integrator), result.report.details["control_mode"].get<std::string>().c_str(),
              result.report.details["control_points"].dump().c_str(), P.control_spacing_mm);
  std::printf("    wall: optimise %.2f s (%d evaluations, %s) + FFT flow %.2f s = %.2f s   [goal <= 5 s on 2 cores]\n",
              median(t_opt), result.report.iterations,
              result.report.converged ? "converged: relative energy change below the tolerance"
                                      : ("NOT converged: stopped at the evaluation cap " + std::to_string(P.max_iterations) +
                                         " before the tolerance " + std::to_string(P.tolerance))
                                            .c_str(),
              median(t_flow), median(t_opt) + median(t_flow));
  std::printf("    CPU:  optimise %.2f s + FFT flow %.2f s = %.2f s (all threads; /2 = the wall time on 2 idle cores)\n",
              median(c_opt), median(c_flow), median(c_opt) + median(c_flow));
  std::printf("    landmark error mean %.3f mm, max %.3f mm; H drift %.2e; det J min %.3f\n", err_true,
              result.report.details["max_error_mm"].get<double>(), result.report.details["hamiltonian_relative_drift"].get<double>(),
              js.min);

  // [2] FFT against exact sums on the same grid and geodesic.
  reg::DenseFlowParams E;
  E.method = reg::FlowMethod::Exact;
  reg::Timer te;
  const double ce0 = cpu_seconds();
  const auto exact = reg::flow_grid(result.geodesic, grid, reg::FlowDirection::Forward, E, reg::null_progress());
  const double t_exact = te.seconds(), c_exact = cpu_seconds() - ce0;
  std::printf("    exact kernel sums: wall %.2f s, CPU %.2f s\n", t_exact, c_exact);
  std::printf("\n[2] dense flow, 64^3 grid, %s control points\n", result.report.details["control_points"].dump().c_str());
  const double default_padding = reg::DenseFlowParams{}.fft_padding_sigma;
  for (auto [spacing, padding] : std::vector<std::pair<double, double>>{
           {0.5, default_padding}, {0.35, default_padding}, {0.35, 2.0}, {0.4, 2.0}, {0.25, default_padding}}) {
    reg::DenseFlowParams F;
    F.method = reg::FlowMethod::Fft;
    F.fft_spacing_sigma = spacing;
    F.fft_padding_sigma = padding;
    F.error_samples = 0;
    std::vector<double> tf, cf;
    reg::DenseFlowResult fft;
    for (int r = 0; r < std::max(3, repeats); ++r) {
      reg::Timer t;
      const double c0 = cpu_seconds();
      fft = reg::flow_grid(result.geodesic, grid, reg::FlowDirection::Forward, F, reg::null_progress());
      tf.push_back(t.seconds());
      cf.push_back(cpu_seconds() - c0);
    }
    double max_err = 0, max_mag = 0, sum2 = 0;
    for (std::size_t q = 0; q < exact.field.voxels.size(); ++q) {
      max_err = std::max(max_err, static_cast<double>((exact.field.voxels[q] - fft.field.voxels[q]).norm()));
      max_mag = std::max(max_mag, static_cast<double>(exact.field.voxels[q].norm()));
      sum2 += (exact.field.voxels[q] - fft.field.voxels[q]).squaredNorm();
    }
    std::printf("    fft spacing %.2f sigma, padding %.1f sigma (grid %s): wall %.3f s (%.0fx faster), CPU %.3f s (%.0fx); max error %.4f mm = %.3f %% of "
                "max |u| %.2f mm, RMS %.4f mm   [goal >= 20x at <= 1 %%]\n",
                spacing, padding, fft.report.details["fft_grid"].dump().c_str(), median(tf), t_exact / median(tf), median(cf),
                c_exact / median(cf), max_err, 100 * max_err / max_mag, max_mag, std::sqrt(sum2 / exact.field.voxels.size()));
  }
  return 0;
}

int main(int argc, char** argv) {
  for (int i = 1; i < argc; ++i)
    if (argv[i][0] == '-') {   // positional arguments only
      std::puts("Usage: bench-lddmm [LANDMARKS=5000] [REPEATS=1] [CONTROL_SPACING_SIGMA=1.414] [MAX_EVALUATIONS=30] [INTEGRATOR=ralston|rk4|euler]");
      return std::string(argv[i]) == "--help" || std::string(argv[i]) == "-h" ? 0 : 2;
    }
  try {
    return run(argc, argv);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "bench-lddmm: %s\n", e.what());
    return 1;
  }
}
