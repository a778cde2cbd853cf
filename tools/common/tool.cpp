#include "common/tool.hpp"

#include <omp.h>

#include <climits>
#include <cstdio>
#include <exception>

#include "reg/core/error.hpp"
#include "reg/io/atomic_file.hpp"
#include "reg/io/report_io.hpp"

#if defined(__GLIBC__)
#include <malloc.h>
#endif

namespace regtool {

Tool::Tool(std::string name, const std::string& description, const std::string& example)
    : app(description + "\n\nExample:\n  " + example, name), name_(std::move(name)) {
  app.add_option("--threads", threads_, "OpenMP threads (0: all cores)")->check(CLI::NonNegativeNumber);
  app.add_flag("--quiet", quiet_, "No progress or notes on stderr");
  app.add_option("--report", report_path_, "Write machine-readable figures (JSON) to this file");
}

// Image-sized buffers (tens to hundreds of MB) are above glibc's largest mmap threshold (32 MB), so
// each is mapped afresh and every page of it faults again on first touch, and unmapped when freed.
// A one-shot run that allocates such buffers level after level keeps its heap instead: freed blocks
// are reused without new faults (reg-ffd on the 0.684 mm phantom pair: 3.5 % less CPU, 5 % less
// wall, the same peak memory and the same bits). No effect under the sanitizers, whose allocator
// ignores mallopt. Opt-in per tool: measured on reg-ffd only.
void Tool::keep_freed_memory() {
#if defined(__GLIBC__)
  mallopt(M_MMAP_MAX, 0);
  mallopt(M_TRIM_THRESHOLD, INT_MAX);
#endif
}

int Tool::run(int argc, char** argv, const std::function<void()>& body) {
  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    std::printf("%s", app.help().c_str());
    return 0;
  } catch (const CLI::CallForAllHelp& e) {
    std::printf("%s", app.help().c_str());
    return 0;
  } catch (const CLI::ParseError& e) {
    std::fprintf(stderr, "%s: %s (see --help)\n", name_.c_str(), e.what());
    return 2;
  }
  try {
    if (threads_ > 0) omp_set_num_threads(threads_);
    // A report path that cannot be written should fail before hours of work, not after.
    if (!report_path_.empty()) reg::require_writable(report_path_);
    body();
    progress_.reset();  // finish the bar line before exit
    return 0;
  } catch (const reg::Error& e) {
    progress_.reset();
    std::fprintf(stderr, "%s: %s\n", name_.c_str(), e.what());
  } catch (const std::bad_alloc&) {
    progress_.reset();
    std::fprintf(stderr, "%s: out of memory\n", name_.c_str());
  } catch (const std::exception& e) {
    progress_.reset();
    std::fprintf(stderr, "%s: %s\n", name_.c_str(), e.what());
  }
  return 1;
}

reg::Progress& Tool::progress() {
  if (quiet_) return reg::null_progress();
  if (!progress_) progress_ = std::make_unique<reg::StderrProgress>(name_);
  return *progress_;
}

void Tool::report(const nlohmann::json& figures) {
  if (report_path_.empty()) return;
  nlohmann::json j = figures;
  j["tool"] = name_;
  j["version"] = REGFEM_VERSION;
  reg::write_json(report_path_, j);
}

void Tool::note(const std::string& line) {
  if (!quiet_) progress().message(line);
}

}  // namespace regtool
