// The installed tree: `cmake --install` of this build into a temporary prefix, then the installed aero2d on
// every installed configuration. Simulated ones run 1 s and stop cleanly; physical ones (aero2, can) fail
// only because this machine has no Quanser SDK / Aero 2 / CAN interface, with one line and exit 4. The
// relative policy path of the sim configurations (../policies/...) must resolve to share/aero2/policies.
#include <sys/wait.h>

#include <algorithm>
#include <catch2/catch.hpp>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

namespace {

namespace fs = std::filesystem;

std::string read_all(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

int run(const std::string& command) {
  const int status = std::system(command.c_str());
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

std::string yaml_backend(const fs::path& config) {
  std::ifstream in(config);
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind("backend:", 0) == 0) {
      std::string v = line.substr(8);
      v = v.substr(0, v.find('#'));
      v.erase(0, v.find_first_not_of(" \t"));
      v.erase(v.find_last_not_of(" \t") + 1);
      return v;
    }
  }
  return "sim";
}

}  // namespace

TEST_CASE("the installed aero2d starts on every installed configuration", "[install]") {
  const fs::path build = fs::path(AERO2_BIN_DIR).parent_path();
  char tmpl[] = "/tmp/aero2-install-XXXXXX";
  REQUIRE(::mkdtemp(tmpl) != nullptr);
  const fs::path prefix(tmpl);
  const fs::path log = prefix / "install.log";
  REQUIRE(run("cmake --install '" + build.string() + "' --prefix '" + prefix.string() + "' >'" +
              log.string() + "' 2>&1") == 0);
  // What a lab needs is there.
  for (const char* p :
       {"bin/aero2d", "bin/aero2ctl", "bin/aero2-plant", "share/aero2/policies/ppo_paper.safetensors",
        "share/aero2/docs/bench.md", "share/aero2/docs/daemon.md", "etc/aero2/sim.yaml",
        "etc/aero2/aero2.yaml", "lib/systemd/system/aero2d.service", "lib/udev/rules.d/99-aero2.rules",
        "lib/sysusers.d/aero2.conf"}) {
    INFO(p);
    CHECK(fs::exists(prefix / p));
  }
  CHECK_THAT(read_all(prefix / "lib/systemd/system/aero2d.service"),
             Catch::Contains("RestartPreventExitStatus=2 4") && Catch::Contains("Documentation=file:"));
  // Issue 25 items 3 and 4: only committed configurations are shipped, not sim-external.yaml (its example
  // controller is not installed), and the importer runs Debian's python3, not the first on PATH.
  CHECK_FALSE(fs::exists(prefix / "etc/aero2/sim-external.yaml"));
  CHECK(fs::exists(prefix / "etc/aero2/sweeps/robustness.yaml"));
  CHECK(read_all(prefix / "bin/aero2-import-sb3").rfind("#!/usr/bin/python3\n", 0) == 0);
  int configs = 0;
  for (const auto& entry : fs::directory_iterator(prefix / "etc/aero2")) {
    if (entry.path().extension() != ".yaml") continue;
    ++configs;
    const std::string name = entry.path().stem().string();
    const std::string backend = yaml_backend(entry.path());
    const fs::path err = prefix / (name + ".err");
    const std::string cmd = "STATE_DIRECTORY='" + prefix.string() + "/state' timeout 60 '" + prefix.string() +
                            "/bin/aero2d' --config '" + entry.path().string() + "' --control-socket '" +
                            prefix.string() + "/" + name + ".sock' --duration 1 >/dev/null 2>'" +
                            err.string() + "'";
    const int code = run(cmd);
    const std::string text = read_all(err);
    std::printf("installed aero2d --config etc/aero2/%s.yaml (backend %s): exit %d\n%s", name.c_str(),
                backend.c_str(), code, text.c_str());
    INFO(name << " (" << backend << "): exit " << code << "\n" << text);
    if (backend == "sim") {
      CHECK(code == 0);
      CHECK_THAT(text, Catch::Contains("aero2d: stopped (duration reached)"));
    } else {
      // No SDK / device / interface here: exit 4 and exactly one line, naming what is missing.
      CHECK(code == 4);
      CHECK(std::count(text.begin(), text.end(), '\n') == 1);
      CHECK_THAT(text, Catch::StartsWith("aero2d: error: backend unavailable: " + backend + ":"));
    }
  }
  CHECK(configs >= 5);
  fs::remove_all(prefix);
}
