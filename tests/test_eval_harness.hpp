// Running aero2-eval from tests (test_parallel_runs.cpp, test_baseline_gate.cpp, test_robustness.cpp): a
// shell command with its output and exit status, a scratch folder laid out like the source tree (configs/,
// policies/, tests/ and build/bin/ as symlinks) so that commands written for the repository root run
// unchanged inside it, and file reading.
#pragma once

#include <sys/wait.h>
#include <unistd.h>

#include <catch2/catch.hpp>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

namespace aero2::test {

struct CommandOutput {
  std::string out;  // stdout, and stderr when the command merges it (2>&1)
  int status = -1;  // exit status, -1 when killed by a signal
};

inline CommandOutput run_command(const std::string& command) {
  CommandOutput o;
  std::FILE* p = ::popen(command.c_str(), "r");
  REQUIRE(p != nullptr);
  char buf[4096];
  std::size_t n = 0;
  while ((n = std::fread(buf, 1, sizeof buf, p)) > 0) o.out.append(buf, n);
  const int status = ::pclose(p);
  o.status = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return o;
}

inline std::string read_text(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  REQUIRE(in);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

// A fresh folder under the system temp dir, removed at scope exit, with the source tree's configs/,
// policies/ and tests/ and the build's bin/ (as build/bin) linked in.
class EvalScratch {
 public:
  explicit EvalScratch(const std::string& tag) {
    dir_ = std::filesystem::temp_directory_path() /
           ("aero2-" + tag + "-" + std::to_string(::getpid()) + "-" + std::to_string(counter()++));
    std::filesystem::remove_all(dir_);
    std::filesystem::create_directories(dir_ / "build");
    const std::filesystem::path src = AERO2_SOURCE_DIR;
    for (const char* d : {"configs", "policies", "tests"})
      std::filesystem::create_directory_symlink(src / d, dir_ / d);
    std::filesystem::create_directory_symlink(AERO2_BIN_DIR, dir_ / "build" / "bin");
  }
  ~EvalScratch() {
    std::error_code ec;
    std::filesystem::remove_all(dir_, ec);
  }
  EvalScratch(const EvalScratch&) = delete;
  EvalScratch& operator=(const EvalScratch&) = delete;

  const std::filesystem::path& dir() const { return dir_; }
  // `command` run from inside the scratch folder, stderr merged into the output.
  CommandOutput run(const std::string& command) const {
    return run_command("cd '" + dir_.string() + "' && " + command + " 2>&1");
  }

 private:
  static int& counter() {
    static int n = 0;
    return n;
  }
  std::filesystem::path dir_;
};

}  // namespace aero2::test
