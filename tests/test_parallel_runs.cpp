// The protocol's runs in worker processes (eval/src/parallel_runs.cpp, aero2-eval --runs-in process): the
// merged results are the in-process ones, bit for bit, and a worker's record is checked before it is used.
#include <algorithm>
#include <catch2/catch.hpp>
#include <chrono>
#include <cstring>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>

#include "aero2/eval/evaluation.hpp"
#include "aero2/eval/parallel_runs.hpp"
#include "aero2/system/system_config.hpp"
#include "test_eval_harness.hpp"

using namespace aero2;

namespace {

// summary.json without what depends on the machine's speed (compute and wall times).
nlohmann::json machine_independent(const std::filesystem::path& summary) {
  auto j = nlohmann::json::parse(test::read_text(summary));
  for (auto& [name, c] : j["controllers"].items()) {
    c.erase("compute_time_us");
    c.erase("wall_s");
  }
  return j;
}

// Every field of two records that the simulation determines (not the measured compute times).
void require_same_samples(const rt::VirtualRunResult& a, const rt::VirtualRunResult& b) {
  REQUIRE(a.samples.size() == b.samples.size());
  REQUIRE(a.faulted == b.faulted);
  REQUIRE(a.fallbacks == b.fallbacks);
  std::size_t differing = 0;
  for (std::size_t i = 0; i < a.samples.size(); ++i) {
    const auto& x = a.samples[i];
    const auto& y = b.samples[i];
    const bool same = x.tick == y.tick && x.time_s == y.time_s && x.reference_rad == y.reference_rad &&
                      x.pitch_rad == y.pitch_rad && x.truth_pitch_rad == y.truth_pitch_rad &&
                      x.voltage == y.voltage && x.controller_voltage == y.controller_voltage &&
                      x.controller_ran == y.controller_ran && x.update_status == y.update_status &&
                      x.state == y.state && x.fault == y.fault;
    if (!same) ++differing;
  }
  CHECK(differing == 0);
}

}  // namespace

TEST_CASE("aero2-eval gives the same numbers and CSVs with a process per run as in one thread",
          "[parallel_runs]") {
  test::EvalScratch s("parallel");
  const std::string common =
      "build/bin/aero2-eval --config configs/sim.yaml --controller lqi --no-figures --quiet --out ";
  const auto serial = s.run(common + "serial --runs-in thread --threads 1");
  REQUIRE(serial.status == 0);
  const auto parallel = s.run(common + "parallel --runs-in process --threads 2");
  INFO(parallel.out);
  REQUIRE(parallel.status == 0);
  CHECK(machine_independent(s.dir() / "serial/summary.json") ==
        machine_independent(s.dir() / "parallel/summary.json"));
  std::size_t csvs = 0;
  for (const auto& e : std::filesystem::directory_iterator(s.dir() / "serial")) {
    if (e.path().extension() != ".csv") continue;
    ++csvs;
    INFO(e.path().filename());
    CHECK(test::read_text(e.path()) == test::read_text(s.dir() / "parallel" / e.path().filename()));
  }
  CHECK(csvs == eval::protocol_run_count());
}

TEST_CASE("An MPC run in a worker process is the in-process run bit for bit", "[parallel_runs][mpc]") {
  // The MPC is the reason for the processes (Ipopt/MUMPS is not thread-safe); its record must not depend on
  // which process solved it, nor on the solvers this test process made before.
  const std::string config_path = std::string(AERO2_SOURCE_DIR) + "/configs/sim.yaml";
  const auto config = config::load_system_config(config_path);
  const std::size_t run = 3;  // the +20° step
  const auto here = eval::run_protocol_segment(config, "mpc", eval::protocol_run_profile(run));
  const auto runner = eval::process_runner(std::string(AERO2_BIN_DIR) + "/aero2-eval",
                                           {"--config", config_path, "--plant-variant", "nominal"});
  const auto there = runner("mpc", run);
  require_same_samples(here, there);
}

TEST_CASE("A worker's record is refused when truncated, foreign or padded", "[parallel_runs]") {
  rt::VirtualRunResult run;
  run.samples.resize(3);
  run.samples[1].pitch_rad = 0.25;
  run.faulted = true;
  run.fault.set(hal::FaultCode::pitch_limit, "beyond %d deg", 60);
  run.fallbacks = 7;
  std::FILE* f = std::tmpfile();
  REQUIRE(f != nullptr);
  REQUIRE(eval::write_run_record(f, run));
  std::string bytes(static_cast<std::size_t>(std::ftell(f)), '\0');
  std::rewind(f);
  REQUIRE(std::fread(bytes.data(), 1, bytes.size(), f) == bytes.size());
  std::fclose(f);

  const auto back = eval::read_run_record(bytes);
  CHECK(back.samples.size() == 3);
  CHECK(back.samples[1].pitch_rad == 0.25);
  CHECK(back.faulted);
  CHECK(std::string(back.fault.message()) == "beyond 60 deg");
  CHECK(back.fallbacks == 7);

  CHECK_THROWS_WITH(eval::read_run_record(bytes.substr(0, 10)), Catch::Contains("truncated"));
  CHECK_THROWS_WITH(eval::read_run_record(bytes.substr(0, bytes.size() - 1)), Catch::Contains("expected"));
  CHECK_THROWS_WITH(eval::read_run_record(bytes + "x"), Catch::Contains("expected"));
  std::string foreign = bytes;
  foreign[0] = 'X';
  CHECK_THROWS_WITH(eval::read_run_record(foreign), Catch::Contains("not a record"));
  // A sample count that would overflow the size check.
  std::string huge = bytes;
  const std::uint64_t count = ~std::uint64_t{0} / 2;
  std::memcpy(huge.data() + 16, &count, sizeof count);
  CHECK_THROWS(eval::read_run_record(huge));
}

TEST_CASE("A worker spec names a controller and a run of the protocol", "[parallel_runs]") {
  CHECK(eval::parse_worker_spec("mpc:0") == std::pair<std::string, std::size_t>{"mpc", 0});
  CHECK(eval::parse_worker_spec("lqi:8") == std::pair<std::string, std::size_t>{"lqi", 8});
  CHECK_THROWS_AS(eval::parse_worker_spec("lqi:9"), std::invalid_argument);
  CHECK_THROWS_AS(eval::parse_worker_spec("lqi"), std::invalid_argument);
  CHECK_THROWS_AS(eval::parse_worker_spec(":1"), std::invalid_argument);
  CHECK_THROWS_AS(eval::parse_worker_spec("lqi:-1"), std::invalid_argument);
  CHECK_THROWS_AS(eval::parse_worker_spec("lqi:99999999999999999999"), std::invalid_argument);
}

// Issue 25 item 2: the external controller binds one socket path per configuration, so its runs must never
// overlap, in threads or in worker processes (a runner that isolates runs). Before the fix the registry
// marked it "solver serialised", which processes lift: aero2-eval --runs-in process started its nine runs two
// at a time and the second replaced the first one's socket ("'python3' exited before it connected").
TEST_CASE("The external controller's runs never overlap, even with a process per run", "[parallel_runs]") {
  const auto config =
      config::load_system_config(std::filesystem::path(AERO2_SOURCE_DIR) / "configs/sim.yaml");
  std::mutex mutex;
  std::map<std::string, int> active, most;
  int active_all = 0, most_all = 0;
  eval::EvaluationOptions options;
  options.threads = 2;
  options.runner_isolates_runs = true;  // as with process_runner (--runs-in process)
  // Stands in for the worker process: counts the runs in flight, runs an LQI run (the record's contents do
  // not matter here; the runner never builds the controller it is named for).
  options.runner = [&](const std::string& controller, std::size_t run) {
    {
      const std::lock_guard<std::mutex> lock(mutex);
      most[controller] = std::max(most[controller], ++active[controller]);
      most_all = std::max(most_all, ++active_all);
    }
    // Long enough that two runs started together overlap even on a loaded machine (a sleep, not CPU).
    std::this_thread::sleep_for(std::chrono::milliseconds(30));
    auto result = eval::run_protocol_segment(config, "lqi", eval::protocol_run_profile(run));
    const std::lock_guard<std::mutex> lock(mutex);
    --active[controller];
    --active_all;
    return result;
  };
  const auto results = eval::evaluate(config, {"external", "lqi"}, options);
  REQUIRE(results.size() == 2);
  CHECK(most["external"] == 1);
  CHECK(most_all == 2);  // the LQI's runs went on beside it: the counter does see an overlap
}
