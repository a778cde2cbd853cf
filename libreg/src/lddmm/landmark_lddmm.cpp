#include "reg/lddmm/landmark_lddmm.hpp"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <nlopt.hpp>
#include <sstream>

#include "reg/core/error.hpp"
#include "reg/core/timer.hpp"
#include "reg/image/interpolate.hpp"
#include "reg/image/smooth.hpp"

namespace reg {

// ---- objective ---------------------------------------------------------------------------

LddmmObjective::LddmmObjective(GeodesicShooting shooting, FlatPoints control, FlatPoints passive,
                               bool match_controls, FlatPoints targets, std::vector<double> weights,
                               double regularity)
    : shooting_(std::move(shooting)),
      control_(std::move(control)),
      passive_(std::move(passive)),
      targets_(std::move(targets)),
      match_controls_(match_controls),
      weights_(std::move(weights)),
      regularity_(regularity) {}

void LddmmObjective::set_image_term(const ImageF* target, std::vector<double> source_values,
                                    std::size_t first_sample, double weight) {
  image_target_ = target;
  image_source_values_ = std::move(source_values);
  image_first_ = first_sample;
  image_weight_ = weight;
}

double LddmmObjective::terminal(const ShootingState& z1, ShootingState* lambda, Parts* parts) const {
  if (lambda) {
    lambda->c.assign(z1.c.size(), 0.0);
    lambda->p.assign(z1.p.size(), 0.0);
    lambda->x.assign(z1.x.size(), 0.0);
  }
  const FlatPoints& m = match_controls_ ? z1.c : z1.x;
  FlatPoints* lm = lambda ? (match_controls_ ? &lambda->c : &lambda->x) : nullptr;
  double landmarks = 0;
  for (std::size_t i = 0; i < weights_.size(); ++i) {
    const double r[3] = {m[3 * i] - targets_[3 * i], m[3 * i + 1] - targets_[3 * i + 1], m[3 * i + 2] - targets_[3 * i + 2]};
    const double* n = normals_.empty() ? nullptr : &normals_[3 * i];
    if (n && (n[0] != 0 || n[1] != 0 || n[2] != 0)) {   // sliding: the normal component only
      const double rn = r[0] * n[0] + r[1] * n[1] + r[2] * n[2];
      landmarks += weights_[i] * rn * rn;
      if (lm)
        for (int d = 0; d < 3; ++d) (*lm)[3 * i + d] = 2.0 * weights_[i] * rn * n[d];
      continue;
    }
    for (int d = 0; d < 3; ++d) {
      landmarks += weights_[i] * r[d] * r[d];
      if (lm) (*lm)[3 * i + d] = 2.0 * weights_[i] * r[d];
    }
  }
  double image = 0;
  if (image_target_ && !image_source_values_.empty()) {
    const double scale = image_weight_ / static_cast<double>(image_source_values_.size());
    const OutsidePolicy nearest{Outside::Nearest, 0};
    for (std::size_t s = 0; s < image_source_values_.size(); ++s) {
      const std::size_t a = image_first_ + s;
      const Eigen::Vector3d y(z1.x[3 * a], z1.x[3 * a + 1], z1.x[3 * a + 2]);
      const double r = sample_linear(*image_target_, y, nearest) - image_source_values_[s];
      image += scale * r * r;
      if (lambda) {
        const Eigen::Vector3d g = gradient_linear(*image_target_, y);
        for (int d = 0; d < 3; ++d) lambda->x[3 * a + d] = 2.0 * scale * r * g[d];
      }
    }
  }
  if (parts) {
    parts->landmarks = landmarks;
    parts->image = image;
  }
  return landmarks + image;
}

double LddmmObjective::evaluate(const FlatPoints& p0, FlatPoints* gradient) const {
  ++evaluations_;
  ShootingState z0{control_, p0, passive_};
  GeodesicShooting::Record record;
  const ShootingState z1 = shooting_.shoot(z0, gradient ? &record : nullptr);
  ShootingState lambda;
  const double data = terminal(z1, gradient ? &lambda : nullptr, nullptr);
  FlatPoints kp, fp;
  hamiltonian_rhs(shooting_.kernel(), control_, p0, kp, fp);
  double h = 0;
  for (std::size_t i = 0; i < p0.size(); ++i) h += p0[i] * kp[i];
  h *= 0.5;
  if (gradient) {
    const ShootingState l0 = shooting_.adjoint(record, lambda);
    gradient->resize(p0.size());
    for (std::size_t i = 0; i < p0.size(); ++i) (*gradient)[i] = l0.p[i] + regularity_ * kp[i];
  }
  return regularity_ * h + data;
}

LddmmObjective::Parts LddmmObjective::parts(const FlatPoints& p0) const {
  Parts out;
  const ShootingState z1 = shooting_.shoot(ShootingState{control_, p0, passive_});
  terminal(z1, nullptr, &out);
  out.regularity = regularity_ * hamiltonian(shooting_.kernel(), control_, p0);
  return out;
}

// ---- the filter --------------------------------------------------------------------------

LandmarkLddmm::LandmarkLddmm(LandmarkLddmmParams params) : params_(std::move(params)) {}

LandmarkLddmm& LandmarkLddmm::image_term(LddmmImageTerm term) {
  image_ = std::move(term);
  return *this;
}

LandmarkLddmm& LandmarkLddmm::sliding_normals(std::vector<Eigen::Vector3d> normals) {
  for (auto& v : normals) {
    require(v.allFinite(), "LDDMM: a sliding normal is not finite");
    if (v.norm() > 0) v.normalize();
  }
  normals_ = std::move(normals);
  return *this;
}

namespace {

bool finite(const Eigen::Vector3d& v) { return v.allFinite(); }

bool is_binary(const ImageF& image) {
  for (float v : image.voxels)
    if (v != 0.f && v != 1.f) return false;
  return true;
}

}  // namespace

LandmarkLddmmResult LandmarkLddmm::run(const std::vector<Eigen::Vector3d>& source,
                                       const std::vector<Eigen::Vector3d>& target,
                                       const std::vector<double>& weights_in, Progress& progress) const {
  Timer timer;
  const LandmarkLddmmParams& P = params_;
  require(!source.empty(), "LDDMM: no landmarks");
  require(source.size() == target.size(), "LDDMM: " + std::to_string(source.size()) + " source but " +
                                              std::to_string(target.size()) + " target landmarks");
  require(weights_in.empty() || weights_in.size() == source.size(),
          "LDDMM: " + std::to_string(weights_in.size()) + " weights for " + std::to_string(source.size()) +
              " landmarks");
  for (std::size_t i = 0; i < source.size(); ++i)
    require(finite(source[i]) && finite(target[i]), "LDDMM: landmark " + std::to_string(i) + " is not finite");
  std::vector<double> weights = weights_in.empty() ? std::vector<double>(source.size(), 1.0) : weights_in;
  double wsum = 0;
  for (double w : weights) {
    require(std::isfinite(w) && w >= 0, "LDDMM: landmark weights must be finite and >= 0");
    wsum += w;
  }
  require(wsum > 0 || image_.has_value(), "LDDMM: all landmark weights are zero");
  require(normals_.empty() || normals_.size() == source.size(),
          "LDDMM: " + std::to_string(normals_.size()) + " sliding normals for " + std::to_string(source.size()) + " landmarks");
  require(P.regularity >= 0 && std::isfinite(P.regularity), "LDDMM: regularity must be >= 0");
  require(P.max_iterations >= 1, "LDDMM: max_iterations must be >= 1");
  const GaussianKernel kernel(P.kernel);
  const GeodesicShooting shooting(kernel, P.time_steps, P.integrator);

  LandmarkLddmmResult result;
  result.report.filter = "landmark-lddmm";
  const std::size_t n = source.size();

  // Image-term samples: points of the source's boundary band.
  std::optional<ImageF> image_source, image_target;
  std::vector<Eigen::Vector3d> samples;
  std::vector<double> sample_values;
  if (image_) {
    require(!image_->source.empty() && !image_->target.empty(), "LDDMM: the mask term needs two images");
    require(image_->weight >= 0 && std::isfinite(image_->weight), "LDDMM: image weight must be >= 0");
    const bool binary = is_binary(image_->source) && is_binary(image_->target);
    if (binary) {
      image_source = gaussian_smooth(image_->source, image_->mask_smoothing_mm);
      image_target = gaussian_smooth(image_->target, image_->mask_smoothing_mm);
    } else {
      image_source = image_->source;
      image_target = image_->target;
    }
    std::vector<std::size_t> band;
    for (std::size_t q = 0; q < image_source->voxels.size(); ++q) {
      const double v = image_source->voxels[q];
      require(std::isfinite(v), "LDDMM: the source mask/SDF has non-finite voxels");
      if (binary ? (v > 0.02 && v < 0.98) : std::abs(v) < image_->sdf_band_mm) band.push_back(q);
    }
    const std::size_t cap = static_cast<std::size_t>(std::max(1, image_->max_samples));
    const std::size_t stride = std::max<std::size_t>(1, (band.size() + cap - 1) / cap);
    const auto& g = image_source->geometry;
    for (std::size_t b = 0; b < band.size(); b += stride) {
      const std::size_t q = band[b];
      const int i = static_cast<int>(q % static_cast<std::size_t>(g.size[0]));
      const int j = static_cast<int>((q / static_cast<std::size_t>(g.size[0])) % static_cast<std::size_t>(g.size[1]));
      const int k = static_cast<int>(q / (static_cast<std::size_t>(g.size[0]) * g.size[1]));
      samples.push_back(g.voxel_world(i, j, k));
      sample_values.push_back(image_source->voxels[q]);
    }
    result.report.details["image_samples"] = samples.size();
    result.report.details["image_kind"] = binary ? "smoothed-mask" : "sdf";
    if (samples.empty()) progress.message("LDDMM: the source mask has no boundary voxels; the mask term is inactive");
  }

  // Control points.
  ControlPointMode mode = P.control_points;
  if (mode == ControlPointMode::Auto)
    mode = static_cast<int>(n) > P.auto_grid_above ? ControlPointMode::Grid : ControlPointMode::Landmarks;
  const auto normal_of = [&](std::size_t i) { return normals_.empty() ? Eigen::Vector3d::Zero().eval() : normals_[i]; };
  FlatPoints control, passive, targets, normals;
  std::vector<double> wts;
  int mixed_normals = 0;
  std::vector<int> owner(n);   // input landmark -> matched index
  bool match_controls = mode == ControlPointMode::Landmarks;
  if (match_controls) {
    // Merge coincident sources: their momenta would make K singular.
    std::vector<Eigen::Vector3d> ms, mt, mn;
    std::vector<double> mw, mcount;
    for (std::size_t i = 0; i < n; ++i) {
      int found = -1;
      for (std::size_t j = 0; j < ms.size(); ++j)
        if ((ms[j] - source[i]).norm() < P.merge_distance_mm) {
          found = static_cast<int>(j);
          break;
        }
      if (found < 0) {
        owner[i] = static_cast<int>(ms.size());
        ms.push_back(source[i]);
        mt.push_back(target[i] * std::max(weights[i], 1e-300));
        mw.push_back(weights[i]);
        mcount.push_back(std::max(weights[i], 1e-300));
        mn.push_back(normal_of(i));
      } else {
        owner[i] = found;
        ++result.merged_landmarks;
        if (mn[static_cast<std::size_t>(found)] != normal_of(i)) {
          mn[static_cast<std::size_t>(found)].setZero();   // disagreeing normals: matched in full
          ++mixed_normals;
        }
        mt[static_cast<std::size_t>(found)] += target[i] * std::max(weights[i], 1e-300);
        mw[static_cast<std::size_t>(found)] += weights[i];
        mcount[static_cast<std::size_t>(found)] += std::max(weights[i], 1e-300);
      }
    }
    for (std::size_t j = 0; j < ms.size(); ++j) {
      const Eigen::Vector3d t = mt[j] / mcount[j];
      for (int d = 0; d < 3; ++d) {
        control.push_back(ms[j][d]);
        targets.push_back(t[d]);
        normals.push_back(mn[j][d]);
      }
    }
    wts = mw;
    if (mixed_normals > 0)
      progress.message("LDDMM: warning: " + std::to_string(mixed_normals) +
                       " merged landmark(s) had different sliding normals; matched in full");
    if (result.merged_landmarks > 0) {
      std::ostringstream o;
      o << "LDDMM: warning: merged " << result.merged_landmarks << " coincident source landmark(s) (closer than "
        << P.merge_distance_mm << " mm); their targets are averaged by weight";
      progress.message(o.str());
    }
  } else {
    Eigen::Vector3d lo = source[0], hi = source[0];
    for (const auto& s : source) {
      lo = lo.cwiseMin(s);
      hi = hi.cwiseMax(s);
    }
    for (const auto& s : samples) {
      lo = lo.cwiseMin(s);
      hi = hi.cwiseMax(s);
    }
    const double spacing = P.control_spacing_mm > 0 ? P.control_spacing_mm : kernel.min_sigma();
    lo.array() -= 0.5 * spacing;
    hi.array() += 0.5 * spacing;
    std::array<long, 3> count{};
    double total = 1;
    for (int d = 0; d < 3; ++d) {
      count[d] = std::max(1L, static_cast<long>(std::ceil((hi[d] - lo[d]) / spacing)) + 1);
      total *= static_cast<double>(count[d]);
    }
    require(total <= P.max_control_points,
            "LDDMM: a control grid of spacing " + std::to_string(spacing) + " mm would have " +
                std::to_string(static_cast<long>(total)) + " points (limit " + std::to_string(P.max_control_points) +
                "); raise the spacing or sigma");
    const Eigen::Vector3d centre = 0.5 * (lo + hi);
    for (long k = 0; k < count[2]; ++k)
      for (long j = 0; j < count[1]; ++j)
        for (long i = 0; i < count[0]; ++i) {
          const Eigen::Vector3d c = centre + spacing * Eigen::Vector3d(i - 0.5 * (count[0] - 1), j - 0.5 * (count[1] - 1),
                                                                      k - 0.5 * (count[2] - 1));
          for (int d = 0; d < 3; ++d) control.push_back(c[d]);
        }
    for (std::size_t i = 0; i < n; ++i) {
      owner[i] = static_cast<int>(i);
      const Eigen::Vector3d nv = normal_of(i);
      for (int d = 0; d < 3; ++d) {
        passive.push_back(source[i][d]);
        targets.push_back(target[i][d]);
        normals.push_back(nv[d]);
      }
    }
    wts = weights;
    result.report.details["control_spacing_mm"] = spacing;
  }
  const std::size_t image_first = passive.size() / 3;
  for (const auto& s : samples)
    for (int d = 0; d < 3; ++d) passive.push_back(s[d]);
  const std::size_t m = control.size() / 3;

  LddmmObjective objective(shooting, control, passive, match_controls, targets, wts, P.regularity);
  if (image_ && !samples.empty()) objective.set_image_term(&*image_target, sample_values, image_first, image_->weight);
  const bool sliding = std::any_of(normals.begin(), normals.end(), [](double v) { return v != 0; });
  if (sliding) objective.set_normals(normals);

  // Start: minimiser of the linearised energy, (2 AᵀWA + γK) p = 2 AᵀW d, with A the kernel
  // matrix from control points to matched points and d the landmark displacements (sliding
  // points enter it matched in full: a start, corrected by L-BFGS).
  FlatPoints p0(control.size(), 0.0);
  if (P.linearised_start && m <= 2500) {
    const std::size_t nm = wts.size();
    Eigen::MatrixXd A(nm, m), K(m, m);
    for (std::size_t i = 0; i < nm; ++i) {
      const double* xi = match_controls ? &control[3 * i] : &passive[3 * i];
      for (std::size_t j = 0; j < m; ++j) {
        const double d0 = xi[0] - control[3 * j], d1 = xi[1] - control[3 * j + 1], d2 = xi[2] - control[3 * j + 2];
        A(static_cast<long>(i), static_cast<long>(j)) = kernel.value(d0 * d0 + d1 * d1 + d2 * d2);
      }
    }
    for (std::size_t i = 0; i < m; ++i)
      for (std::size_t j = 0; j < m; ++j) {
        const double d0 = control[3 * i] - control[3 * j], d1 = control[3 * i + 1] - control[3 * j + 1],
                     d2 = control[3 * i + 2] - control[3 * j + 2];
        K(static_cast<long>(i), static_cast<long>(j)) = kernel.value(d0 * d0 + d1 * d1 + d2 * d2);
      }
    Eigen::MatrixXd D(nm, 3);
    for (std::size_t i = 0; i < nm; ++i)
      for (int d = 0; d < 3; ++d) {
        const double x = match_controls ? control[3 * i + d] : passive[3 * i + d];
        D(static_cast<long>(i), d) = targets[3 * i + d] - x;
      }
    const Eigen::VectorXd w = Eigen::Map<const Eigen::VectorXd>(wts.data(), static_cast<long>(nm));
    Eigen::MatrixXd S = 2.0 * A.transpose() * w.asDiagonal() * A + std::max(P.regularity, 1e-8) * K;
    S.diagonal().array() += 1e-10 * std::max(1.0, S.diagonal().maxCoeff());
    const Eigen::MatrixXd X = S.ldlt().solve(2.0 * A.transpose() * w.asDiagonal() * D);
    if (X.allFinite())
      for (std::size_t j = 0; j < m; ++j)
        for (int d = 0; d < 3; ++d) p0[3 * j + d] = X(static_cast<long>(j), d);
    const double e_lin = objective.evaluate(p0, nullptr);
    const double e_zero = objective.evaluate(FlatPoints(control.size(), 0.0), nullptr);
    if (!(e_lin <= e_zero)) std::fill(p0.begin(), p0.end(), 0.0);
  }

  // L-BFGS.
  const double e_initial = objective.evaluate(p0, nullptr);
  int iterations = 0;
  double best = e_initial;
  nlopt::opt opt(nlopt::LD_LBFGS, static_cast<unsigned>(p0.size()));
  struct Ctx {
    const LddmmObjective* objective;
    int* iterations;
    double* best;
    Progress* progress;
    int cap;
  } ctx{&objective, &iterations, &best, &progress, P.max_iterations};
  opt.set_min_objective(
      [](unsigned nx, const double* x, double* grad, void* data) -> double {
        auto* c = static_cast<Ctx*>(data);
        FlatPoints p(x, x + nx), g;
        const double e = c->objective->evaluate(p, grad ? &g : nullptr);
        if (grad) std::copy(g.begin(), g.end(), grad);
        ++*c->iterations;
        *c->best = std::min(*c->best, e);
        c->progress->update(std::min(1.0, static_cast<double>(*c->iterations) / c->cap), "lddmm L-BFGS");
        return e;
      },
      &ctx);
  opt.set_ftol_rel(P.tolerance);
  opt.set_ftol_abs(1e-14 * std::max(1.0, e_initial));
  opt.set_maxeval(P.max_iterations);
  opt.set_vector_storage(static_cast<unsigned>(std::max(1, P.lbfgs_memory)));
  double e_final = e_initial;
  std::string status;
  bool converged = false;
  try {
    const nlopt::result r = opt.optimize(p0, e_final);
    converged = r == nlopt::FTOL_REACHED || r == nlopt::XTOL_REACHED || r == nlopt::SUCCESS ||
                r == nlopt::STOPVAL_REACHED;
    status = r == nlopt::MAXEVAL_REACHED ? "max-evaluations" : (converged ? "tolerance" : "stopped");
  } catch (const nlopt::roundoff_limited&) {
    // L-BFGS cannot make progress in floating point: the optimum to rounding precision.
    converged = true;
    status = "roundoff-limited";
  } catch (const std::invalid_argument& e) {
    fail(std::string("LDDMM: NLopt rejected the problem: ") + e.what());
  }
  if (!std::isfinite(e_final)) fail("LDDMM: the energy became non-finite (kernel width or weights out of range?)");

  // Final figures.
  result.geodesic = LddmmGeodesic{kernel, P.time_steps, P.integrator, control, p0};
  std::vector<ShootingState> path;
  const ShootingState z1 = shooting.shoot(ShootingState{control, p0, passive}, nullptr, &path);
  result.hamiltonian_start = hamiltonian(kernel, path.front().c, path.front().p);
  result.hamiltonian_end = hamiltonian(kernel, z1.c, z1.p);
  const auto parts = objective.parts(p0);
  result.regularity_term = parts.regularity;
  result.landmark_term = parts.landmarks;
  result.image_term = parts.image;
  result.energy = parts.regularity + parts.landmarks + parts.image;
  result.deformed.resize(n);
  result.errors_mm.resize(n);
  double max_err = 0, mean_err = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const FlatPoints& mpts = match_controls ? z1.c : z1.x;
    const std::size_t o = static_cast<std::size_t>(owner[i]);
    result.deformed[i] = Eigen::Vector3d(mpts[3 * o], mpts[3 * o + 1], mpts[3 * o + 2]);
    const Eigen::Vector3d nv(normals[3 * o], normals[3 * o + 1], normals[3 * o + 2]);
    result.errors_mm[i] = nv.isZero() ? (result.deformed[i] - target[i]).norm() : std::abs((result.deformed[i] - target[i]).dot(nv));
    max_err = std::max(max_err, result.errors_mm[i]);
    mean_err += result.errors_mm[i] / static_cast<double>(n);
  }
  result.report.converged = converged;
  result.report.iterations = iterations;
  result.report.residual = mean_err;
  result.report.seconds = timer.seconds();
  auto& d = result.report.details;
  d["kernel"] = kernel.describe();
  d["sigma_convention"] = "k(x,y)=sum_s a_s exp(-|x-y|^2/(2 sigma_s^2)); Deformetrica width = sqrt(2) sigma";
  d["time_steps"] = P.time_steps;
  d["integrator"] = integrator_name(P.integrator);
  d["control_points"] = m;
  d["control_mode"] = match_controls ? "landmarks" : "grid";
  d["landmarks"] = n;
  d["merged_landmarks"] = result.merged_landmarks;
  d["sliding_landmarks"] = sliding ? std::count_if(normals_.begin(), normals_.end(), [](const Eigen::Vector3d& v) { return v.norm() > 0; }) : 0;
  d["energy_initial"] = e_initial;
  d["energy"] = result.energy;
  d["regularity_term"] = result.regularity_term;
  d["landmark_term"] = result.landmark_term;
  d["image_term"] = result.image_term;
  d["hamiltonian_start"] = result.hamiltonian_start;
  d["hamiltonian_end"] = result.hamiltonian_end;
  d["hamiltonian_relative_drift"] =
      result.hamiltonian_start > 0 ? std::abs(result.hamiltonian_end - result.hamiltonian_start) / result.hamiltonian_start : 0.0;
  d["mean_error_mm"] = mean_err;
  d["max_error_mm"] = max_err;
  d["stop"] = status;
  d["residual_units"] = "mean landmark distance after shooting, mm";
  return result;
}

}  // namespace reg
