// Every class of configuration error is one ConfigError naming the file, the line and the key.
#include <stdlib.h>
#include <unistd.h>

#include <catch2/catch.hpp>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include "aero2/config/config_node.hpp"
#include "aero2/controllers/lqi_controller.hpp"
#include "aero2/controllers/ppo_controller.hpp"
#include "aero2/system/controller_registry.hpp"
#include "aero2/system/system_config.hpp"

using aero2::config::ConfigError;
using aero2::config::load_system_config;
using aero2::config::load_system_config_string;

namespace {

// The message of the ConfigError thrown for this YAML text ("" when none is thrown).
std::string error_for(const std::string& yaml) {
  try {
    (void)load_system_config_string(yaml, "test.yaml");
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "";
}

}  // namespace

TEST_CASE("the shipped default configuration loads", "[config]") {
  const auto c = load_system_config(AERO2_SOURCE_DIR "/configs/sim.yaml");
  CHECK(c.backend == "sim");
  CHECK(c.controller == "lqi");
  CHECK(c.loop.base_period_s == Approx(0.002));
  CHECK(c.sim.plant.encoder_counts_per_rev == 2048);
  CHECK(c.section<aero2::ctl::LqiParams>("lqi").r == Approx(0.001));
}

TEST_CASE("an empty file means all defaults", "[config]") {
  const auto c = load_system_config_string("", "empty.yaml");
  CHECK(c.model.gravity == Approx(0.8185));
  CHECK(c.section<aero2::ctl::LqiParams>("lqi").q[2] == Approx(100.0));
}

TEST_CASE("unknown keys are errors with file, line and key", "[config]") {
  CHECK(error_for("loop:\n  base_period_ms: 2\n  voltage_limt: 20\n") ==
        "test.yaml:3:3: loop.voltage_limt: unknown key");
  CHECK(error_for("model: {gravity: 0.8}\ncontrolers: {}\n") == "test.yaml:2:1: controlers: unknown key");
  CHECK(error_for("controllers:\n  lqi:\n    Qq: [1, 2, 3]\n") ==
        "test.yaml:3:5: controllers.lqi.Qq: unknown key");
}

TEST_CASE("wrong types are errors", "[config]") {
  CHECK(error_for("loop:\n  voltage_limit: high\n") ==
        "test.yaml:2:18: loop.voltage_limit: expected a finite number, got 'high'");
  CHECK(error_for("plant:\n  encoder_counts_per_rev: 20.5\n") ==
        "test.yaml:2:27: plant.encoder_counts_per_rev: expected an integer, got '20.5'");
  CHECK(error_for("controllers:\n  lqi:\n    Q: 10\n") ==
        "test.yaml:3:8: controllers.lqi.Q: expected a list of numbers, got '10'");
  CHECK(error_for("loop: 5\n") == "test.yaml:1:7: loop: expected a mapping, got '5'");
  CHECK(error_for("model:\n  gravity: .nan\n") ==
        "test.yaml:2:12: model.gravity: expected a finite number, got '.nan'");
}

TEST_CASE("out-of-range values are errors", "[config]") {
  CHECK(error_for("loop:\n  voltage_limit: 30\n") ==
        "test.yaml:2:18: loop.voltage_limit: must be within [0.1, 24], got 30");
  CHECK(error_for("controllers:\n  lqi:\n    R: 0\n") ==
        "test.yaml:3:8: controllers.lqi.R: must be > 0 (R is positive definite)");
  CHECK(error_for("controllers:\n  lqi:\n    Q: [10, 1]\n") ==
        "test.yaml:3:8: controllers.lqi.Q: expected 3 numbers, got 2");
  CHECK(error_for("controllers:\n  lqi:\n    observer_poles: [-4, 5, -6]\n")
            .find("controllers.lqi.observer_poles: poles must be real and < 0") != std::string::npos);
  CHECK(error_for("plant:\n  stops_deg: [-30, 62]\n")
            .find("plant.stops_deg: the mechanical stops must lie outside") != std::string::npos);
  CHECK(error_for("backend: usb\n") == "test.yaml:1:10: backend: must be one of sim, aero2, can, got 'usb'");
  CHECK(error_for("controller: pd\n").find("test.yaml:1:13: controller: must be one of lqi") == 0);
  CHECK(error_for("plant:\n  voltage_limit: 12\n")
            .find("plant.voltage_limit: the amplifier's limit must not be below") != std::string::npos);
}

TEST_CASE("YAML syntax errors carry the line", "[config]") {
  const std::string e = error_for("loop:\n  base_period_ms: [2\n");
  CHECK(e.rfind("test.yaml:", 0) == 0);
  CHECK(e.find("YAML syntax error") != std::string::npos);
}

TEST_CASE("missing and unreadable configuration files are errors", "[config]") {
  CHECK_THROWS_WITH(load_system_config("/nonexistent/aero2.yaml"),
                    "/nonexistent/aero2.yaml: cannot read configuration file");
  CHECK_THROWS_AS(load_system_config("/tmp"), ConfigError);
  const auto dir = std::filesystem::temp_directory_path();
  const auto path = dir / "aero2_test_top_level_list.yaml";
  {
    std::ofstream f(path);
    f << "- a\n- b\n";
  }
  CHECK_THROWS_WITH(load_system_config(path), Catch::Contains("the top level must be a mapping"));
  std::filesystem::remove(path);
}

TEST_CASE("file keys resolve relative to the configuration file and must exist", "[config]") {
  auto doc = aero2::config::ConfigDocument::load_string("policy: missing.bin\n", "/etc/aero2/x.yaml");
  CHECK_THROWS_WITH(doc.root().file("policy", true),
                    Catch::StartsWith("/etc/aero2/x.yaml:1:9: policy: file not found: missing.bin (tried "
                                      "/etc/aero2/missing.bin, ") &&
                        Catch::Contains("/share/aero2/missing.bin"));
}

TEST_CASE("a relative file path falls back to the installed share folder, leading ../ dropped", "[config]") {
  // An installed layout in a temporary prefix: PREFIX/etc/aero2/x.yaml names ../policies/p.bin, which is in
  // PREFIX/share/aero2/policies/ (relative_file_candidates() with the share folder of a program in
  // PREFIX/bin).
  char tmpl[] = "/tmp/aero2-share-XXXXXX";
  REQUIRE(::mkdtemp(tmpl) != nullptr);
  const std::filesystem::path prefix(tmpl);
  const auto candidates =
      aero2::config::relative_file_candidates(prefix / "etc/aero2/x.yaml", "../policies/p.bin");
  REQUIRE(candidates.size() >= 2);
  CHECK(candidates[0] == prefix / "etc/policies/p.bin");
  // The second place: beside the running program's PREFIX/share/aero2 (the test binary is in build/bin).
  const auto shares = aero2::config::installed_share_folders();
  REQUIRE_FALSE(shares.empty());
  CHECK(candidates[1] == shares[0] / "policies/p.bin");
  // A file that exists only in the share folder is found there and nowhere else.
  std::filesystem::create_directories(shares[0] / "policies");
  const auto probe = shares[0] / "policies" / ("probe-" + prefix.filename().string() + ".bin");
  std::ofstream(probe) << "x";
  const auto text = "policy: ../policies/" + probe.filename().string() + "\n";
  auto doc = aero2::config::ConfigDocument::load_string(text, prefix / "etc/aero2/x.yaml");
  CHECK(doc.root().file("policy", true) == probe.lexically_normal());
  std::filesystem::remove(probe);
  std::error_code ec;
  std::filesystem::remove(shares[0] / "policies", ec);  // only when empty
  std::filesystem::remove(shares[0], ec);
  std::filesystem::remove(shares[0].parent_path(), ec);
  std::filesystem::remove_all(prefix);
}

// Issue 25 item 5: `cp configs/sim.yaml /tmp/x.yaml; aero2-eval --config /tmp/x.yaml --controller lqi` failed
// with "controllers.ppo.policy: file not found" (the relative policy path no longer resolves), a message with
// no fix in it that also hid a misspelt key further down. The policy's error now waits for whoever builds
// the PPO: LQI runs, a later typo is reported, and the PPO — alone, in "all" and in aero2d's set — still
// stops on it, with its file:line and the fix.
TEST_CASE("a copied configuration runs the controllers whose files it does not need", "[config]") {
  const auto dir = std::filesystem::temp_directory_path() / ("aero2_copied_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const auto copy = dir / "x.yaml";
  std::filesystem::copy_file(AERO2_SOURCE_DIR "/configs/sim.yaml", copy,
                             std::filesystem::copy_options::overwrite_existing);
  const auto config = load_system_config(copy);
  CHECK(config.section<aero2::ctl::PpoParams>("ppo").policy == nullptr);
  CHECK(config.section<aero2::ctl::PpoParams>("ppo").load_error.find(copy.string() + ":") == 0);
  CHECK(config.section<aero2::ctl::PpoParams>("ppo").load_error.find(
            "controllers.ppo.policy: file not found") != std::string::npos);
  CHECK(config.section<aero2::ctl::PpoParams>("ppo").load_error.find("give an absolute path") !=
        std::string::npos);
  CHECK(aero2::config::make_controller(config, "lqi") != nullptr);
  using aero2::config::ControllerChoice;
  CHECK_THROWS_WITH(aero2::config::make_controller(config, "ppo"), Catch::Contains("file not found"));
  CHECK_THROWS_WITH(aero2::config::build_controller_set(config, ControllerChoice::named("all"),
                                                        aero2::ctl::ExecutionMode::virtual_clock),
                    Catch::Contains("controllers.ppo.policy: file not found"));
  // aero2d's set skips controllers that fail to build, but not a configuration error.
  CHECK_THROWS_WITH(aero2::config::build_controller_set(config, {"all", "lqi", true},
                                                        aero2::ctl::ExecutionMode::virtual_clock),
                    Catch::Contains("controllers.ppo.policy: file not found"));
  // A misspelt key below the policy is reported, not hidden by it.
  std::string text;
  {
    std::ifstream in(copy);
    std::ostringstream all;
    all << in.rdbuf();
    text = all.str();
  }
  const std::string key = "\n  imbalance:";
  const auto at = text.find(key);
  REQUIRE(at != std::string::npos);
  text.replace(at, key.size(), "\n  imbalence:");
  std::ofstream(copy) << text;
  CHECK_THROWS_WITH(load_system_config(copy), Catch::Contains("plant.imbalence: unknown key"));
  // Selected as `controller: ppo`, the missing file stops the load itself.
  CHECK_THROWS_WITH(load_system_config_string("controller: ppo\ncontrollers:\n  ppo:\n    policy: nope.bin\n",
                                              (dir / "p.yaml").string()),
                    Catch::Contains("controllers.ppo.policy: file not found"));
  std::filesystem::remove_all(dir);
}
