// The regression gate (aero2-eval --baseline, eval/src/baseline.cpp) and the CI files that run it: both CI
// files run `make test`, `make run` and the same gate command and keep results/; that command passes on the
// unchanged tree; a worse LQI exits non-zero naming the metric.
#include <yaml-cpp/yaml.h>

#include <catch2/catch.hpp>
#include <fstream>
#include <string>
#include <vector>

#include "aero2/eval/baseline.hpp"
#include "nlohmann/json.hpp"
#include "test_eval_harness.hpp"

using namespace aero2;

namespace {

const std::filesystem::path kSource = AERO2_SOURCE_DIR;

// Every shell line a CI file runs, in order: GitHub's steps[].run, GitLab's before_script and script.
std::vector<std::string> github_commands(const YAML::Node& ci) {
  std::vector<std::string> out;
  for (const auto& job : ci["jobs"])
    for (const auto& step : job.second["steps"])
      if (step["run"]) out.push_back(step["run"].as<std::string>());
  return out;
}
std::vector<std::string> gitlab_commands(const YAML::Node& ci) {
  std::vector<std::string> out;
  for (const auto& job : ci) {
    if (!job.second.IsMap() || !job.second["script"]) continue;
    for (const auto& line : job.second["script"]) out.push_back(line.as<std::string>());
  }
  return out;
}

std::string gate_command(const std::vector<std::string>& commands) {
  std::string gate;
  for (const auto& c : commands)
    if (c.find("--baseline") != std::string::npos) gate = c;
  return gate;
}

bool runs(const std::vector<std::string>& commands, const std::string& what) {
  for (const auto& c : commands)
    if (c == what) return true;
  return false;
}

}  // namespace

TEST_CASE("The GitHub and GitLab CI files run make test, make run and one gate, and keep results/",
          "[baseline][ci]") {
  const YAML::Node github = YAML::LoadFile((kSource / ".github/workflows/ci.yml").string());
  const YAML::Node gitlab = YAML::LoadFile((kSource / ".gitlab-ci.yml").string());
  const auto gh = github_commands(github);
  const auto gl = gitlab_commands(gitlab);
  for (const auto* commands : {&gh, &gl}) {
    CHECK(runs(*commands, "make test"));
    CHECK(runs(*commands, "make run"));
  }
  CHECK_FALSE(gate_command(gh).empty());
  CHECK(gate_command(gh) == gate_command(gl));

  bool github_keeps = false;
  for (const auto& job : github["jobs"])
    for (const auto& step : job.second["steps"])
      if (step["uses"] && step["uses"].as<std::string>().rfind("actions/upload-artifact", 0) == 0 &&
          step["with"]["path"].as<std::string>() == "results/")
        github_keeps = step["if"] && step["if"].as<std::string>() == "always()";
  CHECK(github_keeps);
  bool gitlab_keeps = false;
  for (const auto& job : gitlab)
    if (job.second.IsMap() && job.second["artifacts"])
      for (const auto& p : job.second["artifacts"]["paths"])
        gitlab_keeps |= p.as<std::string>() == "results/";
  CHECK(gitlab_keeps);
}

TEST_CASE("The CI gate command passes on the baseline's numbers and fails on a worse MPC", "[baseline][ci]") {
  // The gate exactly as both CI files write it, run from a folder laid out like the repository root, on a
  // results/summary.json that is the committed baseline (exit 0), then on one whose MPC 80-s error is 0.5°
  // worse (exit 3, the metric named). That the unchanged tree reproduces the baseline is the next test's
  // (LQI) and CI's own job: the whole protocol is too slow for the test suite on a loaded machine.
  const auto gate =
      gate_command(github_commands(YAML::LoadFile((kSource / ".github/workflows/ci.yml").string())));
  REQUIRE_FALSE(gate.empty());
  test::EvalScratch s("gate");
  std::filesystem::create_directory(s.dir() / "results");
  auto summary = nlohmann::json::parse(test::read_text(kSource / "tests/data/baseline/summary.json"));
  const auto write_summary = [&] {
    std::ofstream out(s.dir() / "results/summary.json");
    out << summary.dump(2);
  };
  write_summary();
  const auto same = s.run(gate);
  INFO(same.out);
  CHECK(same.status == 0);
  CHECK(same.out.find("**No regression**") != std::string::npos);
  CHECK(test::read_text(s.dir() / "results/baseline.md").find("Nothing moved.") != std::string::npos);

  summary["controllers"]["mpc"]["profile"]["mean_abs_error_deg"] =
      summary["controllers"]["mpc"]["profile"]["mean_abs_error_deg"].get<double>() + 0.5;
  write_summary();
  const auto worse = s.run(gate);
  INFO(worse.out);
  CHECK(worse.status == 3);
  CHECK(worse.out.find("| ❌ worse | mpc | profile.mean_abs_error_deg |") != std::string::npos);

  summary["controllers"].erase("ppo");
  write_summary();
  const auto missing = s.run(gate);
  CHECK(missing.status == 3);
  CHECK(missing.out.find("| ❌ worse | ppo | (controller) (missing in the run) |") != std::string::npos);
}

TEST_CASE(
    "aero2-eval --baseline passes for the unchanged LQI and fails naming the metric for a worse LQI weight",
    "[baseline]") {
  test::EvalScratch s("worse");
  const std::string base =
      " --controller lqi --no-figures --no-csv --quiet --baseline tests/data/baseline/summary.json";
  const auto same = s.run("build/bin/aero2-eval --config configs/sim.yaml --out same" + base);
  INFO(same.out);
  CHECK(same.status == 0);
  CHECK(same.out.find("**No regression**") != std::string::npos);

  // The integral weight cut tenfold (Q = diag(10, 1, 10) instead of diag(10, 1, 100)): slower removal of
  // the error, a larger 80-s mean |Δ|.
  std::string yaml = test::read_text(kSource / "configs/sim.yaml");
  const std::string weights = "Q: [10, 1, 100]";
  REQUIRE(yaml.find(weights) != std::string::npos);
  yaml.replace(yaml.find(weights), weights.size(), "Q: [10, 1, 10]");
  std::filesystem::create_directory(s.dir() / "worse-config");
  {
    std::ofstream out(s.dir() / "worse-config/sim.yaml");
    out << yaml;
  }
  // Its ../policies/ppo_paper.safetensors is the scratch folder's policies link.
  const auto worse = s.run("build/bin/aero2-eval --config worse-config/sim.yaml --out worse" + base);
  INFO(worse.out);
  CHECK(worse.status == 3);
  CHECK(worse.out.find("**Regression**") != std::string::npos);
  CHECK(worse.out.find("| ❌ worse | lqi | profile.mean_abs_error_deg |") != std::string::npos);
  CHECK(worse.out.find("regression: lqi profile.mean_abs_error_deg") != std::string::npos);
}

TEST_CASE("The gate compares within tolerances, flags faults and missing controllers", "[baseline]") {
  const auto summary = [](double profile, bool faulted) {
    nlohmann::json steps = nlohmann::json::array();
    steps.push_back({{"target_deg", 5.0},
                     {"steady_state_error_deg", -0.01},
                     {"overshoot_pct", 1.0},
                     {"rise_time_s", 0.8},
                     {"steady_voltage_std", 0.1}});
    return nlohmann::json{{"controllers",
                           {{"lqi",
                             {{"profile", {{"mean_abs_error_deg", profile}}},
                              {"mean_abs_steady_state_error_deg", 0.01},
                              {"mean_overshoot_pct", 1.0},
                              {"mean_rise_time_s", 0.8},
                              {"fallbacks", 0},
                              {"faulted", faulted},
                              {"steps", steps}}}}}};
  };
  const eval::Tolerances tol(nlohmann::json{
      {"default", {{"abs", 0.01}}},
      {"metrics",
       {{"profile.mean_abs_error_deg", {{"abs", 0.02}, {"rel", 0.01}}}, {"faulted", {{"abs", 0.0}}}}}});
  CHECK(tol.allowed("profile.mean_abs_error_deg", 2.0) == Approx(0.04));
  CHECK(tol.allowed("steps.+5.overshoot_pct", 1.0) == Approx(0.01));
  // Within: 2.93 → 2.96 (tolerance 0.02 + 1 % of 2.93). Beyond: → 2.98. Better beyond: → 2.80.
  CHECK_FALSE(eval::compare_with_baseline(summary(2.93, false), summary(2.96, false), tol).regression());
  const auto worse = eval::compare_with_baseline(summary(2.93, false), summary(2.98, false), tol);
  CHECK(worse.regression());
  const auto better = eval::compare_with_baseline(summary(2.93, false), summary(2.80, false), tol);
  CHECK_FALSE(better.regression());
  CHECK(eval::baseline_markdown(better, "b.json").find("✅ better") != std::string::npos);
  const auto fault = eval::compare_with_baseline(summary(2.93, false), summary(2.93, true), tol);
  CHECK(fault.regression());
  CHECK(eval::baseline_markdown(fault, "b.json").find("faulted (fault)") != std::string::npos);
  nlohmann::json none = {{"controllers", nlohmann::json::object()}};
  const auto missing = eval::compare_with_baseline(summary(2.93, false), none, tol);
  CHECK(missing.regression());
  CHECK(eval::baseline_markdown(missing, "b.json").find("missing in the run") != std::string::npos);
  // Restricted to a controller the baseline does not have: nothing compared, nothing missing.
  CHECK_FALSE(eval::compare_with_baseline(summary(2.93, false), none, tol, {"ppo"}).regression());
  CHECK_THROWS_WITH(eval::Tolerances(nlohmann::json{{"metrics", {{"x", {{"abs", -1}}}}}}),
                    Catch::Contains("metrics.x.abs"));
  CHECK_THROWS_WITH(eval::Tolerances(nlohmann::json{{"typo", 1}}), Catch::Contains("unknown key typo"));
}
