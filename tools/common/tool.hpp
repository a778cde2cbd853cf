#pragma once
// Plumbing shared by every regfem tool: the common flags (--threads, --quiet, --report),
// one-line error reporting with a non-zero exit, and progress on stderr.
//
//   int main(int argc, char** argv) {
//     regtool::Tool tool("reg-foo", "What it does.", "reg-foo in.nii.gz -o out.nii.gz");
//     std::string in, out;
//     tool.app.add_option("input", in)->required();
//     tool.app.add_option("-o,--output", out)->required();
//     return tool.run(argc, argv, [&] { ... tool.progress() ... tool.report(json); });
//   }
#include <CLI/CLI.hpp>
#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>

#include "reg/core/progress.hpp"

namespace regtool {

class Tool {
 public:
  Tool(std::string name, const std::string& description, const std::string& example);
  // Parses, sets the thread count, runs body; reg::Error and std::exception become
  // "<name>: <message>" on stderr and exit status 1; usage errors exit 2.
  int run(int argc, char** argv, const std::function<void()>& body);

  reg::Progress& progress();                       // stderr bar, or silent under --quiet
  void report(const nlohmann::json& figures);      // written to --report FILE if given
  void note(const std::string& line);              // a line on stderr unless --quiet
  bool quiet() const { return quiet_; }
  // Freed heap memory stays mapped for reuse (no mmap for large blocks, no trimming): for tools
  // that allocate and free image-sized buffers repeatedly (tool.cpp says what it measured).
  static void keep_freed_memory();
  const std::string& name() const { return name_; }

  CLI::App app;

 private:
  std::string name_;
  int threads_ = 0;
  bool quiet_ = false;
  std::string report_path_;
  std::unique_ptr<reg::Progress> progress_;
};

}  // namespace regtool
