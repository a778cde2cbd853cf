// reg-optimise: bounded derivative-free minimisation of an objective computed by a shell
// command — e.g. one FE solve + FE-warp + registration per evaluation (pipelines/mri2mri.sh).
// The chain itself stays in the pipeline script; this tool only chooses θ, runs the command,
// reads Φ from the JSON the command writes, caches and tabulates every evaluation.
#include <sys/wait.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>

#include "common/tool.hpp"
#include "reg/core/error.hpp"
#include "reg/io/atomic_file.hpp"
#include "reg/io/report_io.hpp"
#include "reg/optimise/bounded_search.hpp"

namespace fs = std::filesystem;

namespace {

reg::ParameterSpec parse_param(const std::string& text) {
  // NAME=LOWER:UPPER:INITIAL
  const auto eq = text.find('=');
  reg::require(eq != std::string::npos && eq > 0, "--param '" + text + "': expected NAME=LOWER:UPPER:INITIAL");
  reg::ParameterSpec s;
  s.name = text.substr(0, eq);
  std::stringstream rest(text.substr(eq + 1));
  std::string a, b, c, scale;
  std::getline(rest, a, ':');
  std::getline(rest, b, ':');
  std::getline(rest, c, ':');
  std::getline(rest, scale, ':');
  reg::require(scale.empty() || scale == "log" || scale == "linear",
               "--param '" + text + "': the fourth field must be log or linear");
  s.log_scale = scale == "log";
  try {
    s.lower = std::stod(a);
    s.upper = std::stod(b);
    s.initial = !c.empty() ? std::stod(c) : s.log_scale && s.lower > 0 ? std::sqrt(s.lower * s.upper)
                                                                       : 0.5 * (s.lower + s.upper);
  } catch (const std::exception&) {
    reg::fail("--param '" + text + "': bounds must be numbers (NAME=LOWER:UPPER:INITIAL)");
  }
  return s;
}

std::string substitute(std::string command, const std::map<std::string, std::string>& values) {
  for (const auto& [key, value] : values) {
    const std::string token = "{" + key + "}";
    for (std::size_t pos = command.find(token); pos != std::string::npos; pos = command.find(token, pos + value.size()))
      command.replace(pos, token.size(), value);
  }
  return command;
}

std::string quote(const std::string& s) {
  std::string q = "'";
  for (char ch : s) q += ch == '\'' ? std::string("'\\''") : std::string(1, ch);
  return q + "'";
}

std::string format_number(double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.10g", v);
  return buf;
}

}  // namespace

int main(int argc, char** argv) {
  regtool::Tool tool("reg-optimise",
                     "Minimise an objective computed by a shell command over a box of parameters (NLopt BOBYQA by "
                     "default). Each evaluation runs COMMAND with {NAME} replaced by each parameter's value, {dir} by "
                     "a fresh evaluation folder and {report} by the JSON file the command must write; the objective is "
                     "read from the key given by --objective. Evaluations are cached in WORK/evaluations.json, so an "
                     "interrupted search resumes without redoing finished evaluations. A failed evaluation (non-zero exit, no "
                     "report) is recorded and, with --on-failure penalty, scored as 10x the worst objective so far so "
                     "the search steps away; with --on-failure stop the search ends cleanly with the best point so far.",
                     "reg-optimise --param theta_breast=50:500:200 --param theta_muscle=50:500:200 "
                     "--evaluate 'pipelines/mri2mri-eval.sh {theta_breast} {theta_muscle} {dir} {report}' "
                     "--objective phi_mse --work-dir out/fit --table out/fit/table.md --report out/fit/report.json");
  std::vector<std::string> param_texts;
  std::string command, objective_key = "objective", work_dir, table_path, algorithm = "bobyqa", on_failure = "penalty";
  reg::BoundedSearchParams params;
  tool.app.add_option("--param", param_texts, "NAME=LOWER:UPPER[:INITIAL[:log]] (repeat per parameter; log: search in log NAME)")->required();
  tool.app.add_option("--evaluate", command, "Shell command computing one evaluation")->required();
  tool.app.add_option("--objective", objective_key, "Key of the objective in the command's JSON report");
  tool.app.add_option("--work-dir", work_dir, "Folder for evaluation folders and the cache")->required();
  tool.app.add_option("--table", table_path, "Markdown table of every evaluation");
  tool.app.add_option("--algorithm", algorithm, "bobyqa | cobyla | neldermead | subplex");
  tool.app.add_option("--max-evaluations", params.max_evaluations, "Cap on fresh evaluations")->check(CLI::PositiveNumber);
  tool.app.add_option("--xtol-rel", params.xtol_rel,
                      "Relative parameter tolerance (BOBYQA: the final trust radius is this times the first step)");
  tool.app.add_option("--xtol-abs", params.xtol_abs,
                      "Absolute parameter tolerance in search coordinates (log NAME for log-scaled parameters; "
                      "BOBYQA: the smallest trust radius, keep it above the objective's noise scale; 0: off)")
      ->check(CLI::NonNegativeNumber);
  tool.app.add_option("--ftol-rel", params.ftol_rel, "Relative objective tolerance");
  tool.app.add_option("--initial-step", params.initial_step_fraction, "First step as a fraction of each range");
  tool.app.add_option("--on-failure", on_failure, "penalty (carry on away from failed points) | stop");

  return tool.run(argc, argv, [&] {
    std::vector<reg::ParameterSpec> specs;
    for (const auto& t : param_texts) specs.push_back(parse_param(t));
    params.algorithm = reg::parse_search_algorithm(algorithm);
    reg::require(on_failure == "penalty" || on_failure == "stop", "--on-failure must be penalty or stop");
    params.on_failure = on_failure == "stop" ? reg::FailurePolicy::Stop : reg::FailurePolicy::Penalty;
    std::error_code ec;
    fs::create_directories(work_dir, ec);
    if (ec) reg::fail_file(work_dir, "cannot create work folder (" + ec.message() + ")");
    if (!table_path.empty()) reg::require_writable(table_path);
    const std::string cache_path = (fs::path(work_dir) / "evaluations.json").string();
    nlohmann::json cache = nlohmann::json::array();
    if (fs::exists(cache_path)) cache = reg::read_json(cache_path);
    int counter = static_cast<int>(cache.size());

    auto objective = [&](const std::vector<double>& theta, std::string& message) -> std::optional<double> {
      std::map<std::string, std::string> values;
      for (std::size_t i = 0; i < specs.size(); ++i) values[specs[i].name] = format_number(theta[i]);
      // Resume: an earlier run's evaluation at the same θ (to printed precision) is reused.
      for (const auto& row : cache) {
        bool same = true;
        for (const auto& [k, v] : values) same &= row["theta"].value(k, std::string()) == v;
        if (!same) continue;
        if (!row.value("ok", false)) {
          message = row.value("message", std::string("failed earlier"));
          return std::nullopt;
        }
        return row["objective"].get<double>();
      }
      char name[32];
      std::snprintf(name, sizeof name, "eval-%03d", counter++);
      const fs::path dir = fs::path(work_dir) / name;
      fs::create_directories(dir);
      const std::string report = (dir / "objective.json").string();
      values["dir"] = dir.string();
      values["report"] = report;
      const std::string cmd = substitute(command, values) + " > " + quote((dir / "log.txt").string()) + " 2>&1";
      const int status = std::system(cmd.c_str());
      nlohmann::json row = {{"theta", nlohmann::json::object()}, {"dir", dir.string()}};
      for (std::size_t i = 0; i < specs.size(); ++i) row["theta"][specs[i].name] = values[specs[i].name];
      std::optional<double> phi;
      if (status != 0 || !WIFEXITED(status) || WEXITSTATUS(status) != 0) {
        message = "command exited with status " + std::to_string(WIFEXITED(status) ? WEXITSTATUS(status) : -1) +
                  " (log: " + (dir / "log.txt").string() + ")";
      } else if (!fs::exists(report)) {
        message = "command wrote no " + report;
      } else {
        const nlohmann::json j = reg::read_json(report);
        if (!j.contains(objective_key) || !j[objective_key].is_number())
          message = report + ": no numeric key '" + objective_key + "'";
        else
          phi = j[objective_key].get<double>();
      }
      row["ok"] = phi.has_value();
      if (phi) row["objective"] = *phi;
      else row["message"] = message;
      cache.push_back(row);
      reg::write_json(cache_path, cache);
      return phi;
    };

    const auto result = reg::minimise_bounded(specs, objective, params, tool.progress());
    if (!table_path.empty()) {
      std::ostringstream t;
      t << "| # |";
      for (const auto& s : specs) t << " " << s.name << " |";
      t << " objective | status | seconds |\n|---|";
      for (std::size_t i = 0; i < specs.size(); ++i) t << "---|";
      t << "---|---|---|\n";
      for (const auto& e : result.evaluations) {
        t << "| " << e.index << " |";
        for (double v : e.theta) t << " " << format_number(v) << " |";
        t << " " << (e.ok ? format_number(e.objective) : std::string("—")) << " | "
          << (e.ok ? (e.cached ? "cached" : "ok") : "failed: " + e.message) << " | " << format_number(e.seconds)
          << " |\n";
      }
      t << "\nBest:";
      for (std::size_t i = 0; i < result.best_theta.size(); ++i)
        t << " " << specs[i].name << " = " << format_number(result.best_theta[i]);
      t << (result.best_theta.empty() ? " none" : "") << "; objective " << format_number(result.best_objective)
        << "; stop: " << result.stop_reason << "\n";
      reg::write_text_file(table_path, t.str());
    }
    tool.report(result.report.to_json());
    if (result.best_theta.empty()) reg::fail("no evaluation succeeded (" + result.stop_reason + ")");
    for (std::size_t i = 0; i < specs.size(); ++i)
      std::printf("%s=%s\n", specs[i].name.c_str(), format_number(result.best_theta[i]).c_str());
  });
}
