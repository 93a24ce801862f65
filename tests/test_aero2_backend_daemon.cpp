// aero2d itself on the aero2 backend: without Quanser's SDK, and through the emulated libhil (start, SIGTERM,
// each injected fault, the paper's protocol compared with the sim backend). Skipped with a printed reason
// when build/bin/aero2d is not built.
#include <dlfcn.h>
#include <fcntl.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <catch2/catch.hpp>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <map>
#include <numbers>
#include <sstream>
#include <thread>

#include "aero2/daemon/commissioning.hpp"
#include "aero2/daemon/run_state_store.hpp"
#include "aero2/eval/metrics.hpp"
#include "aero2/rt/control_loop.hpp"
#include "aero2/rt/reference_profile.hpp"
#include "aero2/rt/virtual_run.hpp"
#include "aero2/system/system_config.hpp"
#include "emulated_hil/hil_test_support.hpp"
#include "test_daemon_harness.hpp"

using namespace aero2;
using aero2::hil_test::HilCall;
using aero2::hil_test::ScopedEnv;
using aero2::hil_test::TempDir;

namespace {

constexpr double kDeg = std::numbers::pi / 180.0;
constexpr double kPeriod = 0.002;
using Clock = std::chrono::steady_clock;

std::filesystem::path aero2d_path() {
  return std::filesystem::path(AERO2_BIN_DIR) / "aero2d";
}

bool have_aero2d() {
  if (std::filesystem::exists(aero2d_path())) return true;
  WARN("skipped: " << aero2d_path().string() << " is not built (daemon/ target aero2d)");
  return false;
}

std::string slurp(const std::filesystem::path& p) {
  std::ifstream in(p);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// aero2d as a child process, stdout/stderr to files; killed if the test leaves early.
class Daemon {
 public:
  Daemon(const TempDir& dir, const std::vector<std::string>& args)
      : out_(dir / "stdout"), err_(dir / "stderr") {
    std::fflush(nullptr);
    started_ = Clock::now();
    pid_ = fork();
    if (pid_ == 0) {
      prctl(PR_SET_PDEATHSIG, SIGKILL);
      const int o = open(out_.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
      const int e = open(err_.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
      dup2(o, 1);
      dup2(e, 2);
      std::vector<std::string> all{aero2d_path().string()};
      all.insert(all.end(), args.begin(), args.end());
      std::vector<char*> argv;
      for (auto& a : all) argv.push_back(a.data());
      argv.push_back(nullptr);
      execv(argv[0], argv.data());
      _exit(127);
    }
  }
  ~Daemon() {
    if (pid_ > 0 && !done_) {
      kill(pid_, SIGKILL);
      waitpid(pid_, nullptr, 0);
    }
  }
  Daemon(const Daemon&) = delete;
  Daemon& operator=(const Daemon&) = delete;

  void signal(int sig) { kill(pid_, sig); }
  // The exit status (WIFEXITED etc.), or -1 after killing it at the timeout.
  int wait(double timeout_s) {
    const auto deadline = Clock::now() + std::chrono::duration<double>(timeout_s);
    while (Clock::now() < deadline) {
      int status = 0;
      if (waitpid(pid_, &status, WNOHANG) == pid_) {
        done_ = true;
        wall_s_ = std::chrono::duration<double>(Clock::now() - started_).count();
        return status;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    kill(pid_, SIGKILL);
    waitpid(pid_, nullptr, 0);
    done_ = true;
    return -1;
  }
  double wall_s() const { return wall_s_; }
  std::string out() const { return slurp(out_); }
  std::string err() const { return slurp(err_); }

 private:
  std::filesystem::path out_, err_;
  pid_t pid_ = -1;
  bool done_ = false;
  Clock::time_point started_;
  double wall_s_ = 0.0;
};

int exit_code(int status) {
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

// The bench configuration through the emulated libhil with the daemon's sections for a test run.
std::string daemon_yaml(const TempDir& dir, const std::string& daemon_section,
                        const std::string& extra_aero2 = "") {
  return aero2::hil_test::bench_yaml("aero2", extra_aero2) +
         "telemetry: {enabled: false}\ncontrol_socket: {path: " + (dir / "aero2d.sock").string() +
         "}\nrecord: {path: " + (dir / "run.csv").string() + ", directory: " + dir.path().string() +
         "}\ndaemon: {state_directory: " + dir.path().string() + (daemon_section.empty() ? "" : ", ") +
         daemon_section + "}\n";
}

// What `aero2ctl commission` leaves when every check passed, for the configuration `cfg`: `arm` (and
// arm_at_start) on the aero2 backend needs it. These tests are about the run, not about commissioning.
void commissioned(const TempDir& dir, const std::filesystem::path& cfg) {
  (void)daemon::write_commissioning_report(dir.path(), cfg, "aero2", "0", {}, true, 0.0, 0.0);
}

// Polls the daemon's stderr for `text` (true) until it exits or the timeout passes (false).
bool wait_for_stderr(Daemon& d, const std::string& text, double timeout_s) {
  const auto deadline = Clock::now() + std::chrono::duration<double>(timeout_s);
  while (Clock::now() < deadline) {
    if (d.err().find(text) != std::string::npos) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  return d.err().find(text) != std::string::npos;
}

// A control-socket client once the daemon listens (it binds after the loop's first tick).
std::unique_ptr<aero2::test::ControlClient> connect_when_ready(const std::filesystem::path& socket,
                                                               double timeout_s) {
  const auto deadline = Clock::now() + std::chrono::duration<double>(timeout_s);
  while (Clock::now() < deadline) {
    if (std::filesystem::exists(socket)) {
      try {
        return std::make_unique<aero2::test::ControlClient>(socket);
      } catch (const std::exception&) {
      }
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  return nullptr;
}

// Polls status until pred(status) holds (true) or the timeout passes.
template <typename Pred>
bool wait_status(aero2::test::ControlClient& c, Pred pred, double timeout_s, nlohmann::json& last) {
  const auto deadline = Clock::now() + std::chrono::duration<double>(timeout_s);
  while (Clock::now() < deadline) {
    last = c.request(R"({"cmd":"status"})");
    if (pred(last)) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  return false;
}

// True when the emulator saw an amplifier-enable write with a line high.
bool amplifiers_were_enabled(const std::vector<HilCall>& calls) {
  for (const auto& c : calls) {
    if (c.name == "hil_write_digital" && c.ok() && !aero2::hil_test::all_zero(c.arg("v"))) return true;
  }
  return false;
}

std::vector<std::pair<std::string, std::string>> emulator_env(
    const TempDir& dir, std::vector<std::pair<std::string, std::string>> v) {
  v.emplace_back("AERO2_HIL_EMU_LOG", (dir / "calls.log").string());
  v.emplace_back("AERO2_HIL_EMU_LOG_READS", "0");
  v.emplace_back("AERO2_HIL_EMU_CONFIG", (dir / "bench.yaml").string());
  return v;
}

// Waits until the emulator has logged `cycles` analog writes after the amplifiers were enabled.
bool wait_running(const std::filesystem::path& log, int cycles, double timeout_s) {
  const auto deadline = Clock::now() + std::chrono::duration<double>(timeout_s);
  while (Clock::now() < deadline) {
    int writes = 0;
    bool enabled = false;
    for (const auto& c : aero2::hil_test::read_call_log(log)) {
      if (c.name == "hil_write_digital" && c.ok() && !aero2::hil_test::all_zero(c.arg("v"))) enabled = true;
      if (enabled && c.name == "hil_write_analog") ++writes;
    }
    if (writes >= cycles) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  return false;
}

struct RecordedRun {
  std::vector<double> t, reference_deg, pitch_deg;
  unsigned long long max_overruns = 0;
  unsigned long long last_tick = 0;
};

RecordedRun read_recording(const std::filesystem::path& csv) {
  RecordedRun r;
  std::ifstream in(csv);
  std::string line;
  std::getline(in, line);  // header: seq,tick,t_s,reference_deg,pitch_measured_deg,...,overruns,final
  while (std::getline(in, line)) {
    std::vector<std::string> f;
    std::stringstream ss(line);
    std::string item;
    while (std::getline(ss, item, ',')) f.push_back(item);
    if (f.size() < 19 || f[18] == "1") continue;  // the closing record repeats the last tick
    r.t.push_back(std::stod(f[2]));
    r.reference_deg.push_back(std::stod(f[3]));
    r.pitch_deg.push_back(std::stod(f[4]));
    r.max_overruns = std::max(r.max_overruns, std::stoull(f[17]));
    r.last_tick = std::stoull(f[1]);
  }
  return r;
}

// The first `duration_s` of the paper's 80-s run, on the simulated bench of the same file, virtual clock.
double sim_mean_abs_error_deg(const config::SystemConfig& sim_cfg, double duration_s, std::size_t samples) {
  std::vector<rt::ReferenceSegment> segs;
  double left = duration_s;
  const auto full = rt::ReferenceProfile::paper_80s();
  for (const auto& s : full.segments()) {
    if (left <= 1e-9) break;
    segs.push_back({std::min(s.duration_s, left), s.reference_rad});
    left -= s.duration_s;
  }
  auto backend = config::make_backend(sim_cfg);
  auto ctrl = config::make_controller(sim_cfg, "lqi");
  ctrl->prepare(ctl::ExecutionMode::virtual_clock);
  ctl::Controller* slots[] = {ctrl.get()};
  rt::ControlLoop loop(sim_cfg.loop, *backend, slots, 0);
  backend->configure();
  backend->activate();
  const auto run = rt::run_virtual(loop, rt::ReferenceProfile("part", segs));
  backend->cleanup();
  std::vector<double> y, r;
  for (std::size_t i = 0; i < run.samples.size() && i < samples; ++i) {
    y.push_back(run.samples[i].pitch_rad / kDeg);
    r.push_back(run.samples[i].reference_rad / kDeg);
  }
  return eval::mean_abs_error(y, r);
}

void protocol_through_daemon(double duration_s) {
  TempDir dir("d_proto");
  const auto cfg_path = aero2::hil_test::write_file(
      dir / "bench.yaml", daemon_yaml(dir, "arm_at_start: true, start_profile: paper_80s"));
  commissioned(dir, cfg_path);
  const auto sim_cfg = config::load_system_config(
      aero2::hil_test::write_file(dir / "sim.yaml", aero2::hil_test::bench_yaml("sim")));
  ScopedEnv env(emulator_env(dir, {}));
  char duration[32];
  std::snprintf(duration, sizeof duration, "%.3f", duration_s);
  Daemon d(dir, {"--config", cfg_path.string(), "--duration", duration});
  const int status = d.wait(duration_s + 60.0);
  INFO(d.err());
  REQUIRE(status != -1);
  CHECK(exit_code(status) == 0);
  const auto rec = read_recording(dir / "run.csv");
  // Ticks the loop skipped when it woke too late are missing from the record (the emulated plant then simply
  // sees fewer control cycles: its clock counts cycles, not wall time). A host stall just before the
  // duration ends takes the last ticks with it: the tail may miss as many periods as the longest wake-up
  // latency the daemon reports on its stop line ("max N us"; 10.3 ms seen under ASan beside a CI run).
  const std::string err = d.err();
  const auto at = err.find(" max ", err.find("wake-up latency"));
  const double max_latency_us = at == std::string::npos ? 0.0 : std::atof(err.c_str() + at + 5);
  const auto stall_ticks = static_cast<unsigned long long>(std::ceil(max_latency_us * 1e-6 / kPeriod));
  REQUIRE(rec.last_tick + 2 + stall_ticks >= static_cast<unsigned long long>(duration_s / kPeriod));
  const double daemon_mae = eval::mean_abs_error(rec.pitch_deg, rec.reference_deg);
  const double sim_mae = sim_mean_abs_error_deg(sim_cfg, duration_s, rec.pitch_deg.size());
  std::printf(
      "aero2d through the emulated libhil, %.0f s of the 80-s run: mean |e| %.4f deg (%zu ticks run, %llu "
      "skipped in %llu overruns); sim backend, virtual clock: %.4f deg\n",
      duration_s, daemon_mae, rec.pitch_deg.size(), rec.last_tick + 1 - rec.pitch_deg.size(),
      rec.max_overruns, sim_mae);
  CHECK(std::abs(daemon_mae - sim_mae) <= 0.1);
  const auto calls = aero2::hil_test::read_call_log(dir / "calls.log");
  CHECK(aero2::hil_test::check_safe_start(calls) == "");
  CHECK(aero2::hil_test::check_safe_end(calls) == "");
}

}  // namespace

TEST_CASE("aero2d: without Quanser's SDK the bench config stops within 2 s naming libhil",
          "[aero2][daemon]") {
  if (!have_aero2d()) return;
  if (void* h = dlopen("libhil.so", RTLD_LAZY | RTLD_LOCAL)) {
    dlclose(h);
    WARN("skipped: this machine has a libhil.so (Quanser's SDK is installed)");
    return;
  }
  TempDir dir("d_nosdk");
  Daemon d(dir, {"--config", AERO2_SOURCE_DIR "/configs/aero2.yaml"});
  const int status = d.wait(10.0);
  REQUIRE(status != -1);
  const std::string err = d.err();
  std::printf("aero2d --config configs/aero2.yaml: exit %d after %.2f s; stderr:\n%s", exit_code(status),
              d.wall_s(), err.c_str());
  CHECK(WIFEXITED(status));
  CHECK(exit_code(status) != 0);
  CHECK(d.wall_s() < 2.0);
  // One message names libhil and says how to get it.
  int lines_about_libhil = 0;
  std::stringstream ss(err);
  std::string line;
  while (std::getline(ss, line)) {
    if (line.find("libhil") != std::string::npos) {
      ++lines_about_libhil;
      CHECK_THAT(line, Catch::Contains("cannot load libhil") &&
                           Catch::Contains("Quanser's current SDK for Linux (the `quanser-sdk` package") &&
                           Catch::Contains("aero2.library"));
    }
  }
  CHECK(lines_about_libhil == 1);
}

TEST_CASE("aero2d: SIGTERM through the emulated libhil ends in the safe sequence", "[aero2][daemon]") {
  if (!have_aero2d()) return;
  TempDir dir("d_term");
  const auto cfg = aero2::hil_test::write_file(
      dir / "bench.yaml", daemon_yaml(dir, "arm_at_start: true, start_profile: paper_80s"));
  commissioned(dir, cfg);
  ScopedEnv env(emulator_env(dir, {}));
  Daemon d(dir, {"--config", cfg.string()});
  REQUIRE(wait_running(dir / "calls.log", 500, 30.0));
  d.signal(SIGTERM);
  const int status = d.wait(15.0);
  INFO(d.err());
  REQUIRE(status != -1);
  CHECK(exit_code(status) == 0);
  CHECK_THAT(d.err(), Catch::Contains("SIGTERM"));
  const auto calls = aero2::hil_test::read_call_log(dir / "calls.log");
  CHECK(aero2::hil_test::check_safe_start(calls) == "");
  CHECK(aero2::hil_test::check_safe_end(calls) == "");
}

TEST_CASE("aero2d: each injected fault ends in the latched safe state with the cause", "[aero2][daemon]") {
  if (!have_aero2d()) return;
  struct Case {
    const char* name;
    std::vector<std::pair<std::string, std::string>> env;
    const char* event;
    const char* cause;  // in aero2d's "fault: <code>: <message>" line
    std::string extra_aero2;
    bool device_gone = false;
  };
  const std::vector<Case> cases = {
      {"read error",
       {{"AERO2_HIL_EMU_READ_ERROR_AFTER", "400"}},
       "read_errors_start",
       "fault: device_error: aero2: hil_read failed: emulated libhil: a USB read transfer failed",
       ""},
      {"watchdog expiry",
       {{"AERO2_HIL_EMU_WATCHDOG_EXPIRE_AFTER", "400"}},
       "watchdog_expired",
       "fault: watchdog_expired: aero2: the hardware watchdog had expired",
       ""},
      // 12 A: the peak trip's 10-ms filter crosses 2 A at the first sample (the sustained 3-A case and its
      // bound: test_aero2_backend.cpp, "current spikes of one sample ...").
      {"over-current",
       {{"AERO2_HIL_EMU_OVERCURRENT_AFTER", "400"}, {"AERO2_HIL_EMU_OVERCURRENT_A", "12"}},
       "overcurrent",
       "fault: over_current: aero2: motor 0 current 12.",
       ""},
      {"stuck encoder",
       {{"AERO2_HIL_EMU_STUCK_ENCODER_AFTER", "100"}},
       "stuck_encoder",
       "fault: device_error: aero2: the pitch encoder and the rate channel (other 14002) disagree",
       "  rate_check: {tolerance_deg: 1.0}\n"},
      {"unplug (HIL errors)",
       {{"AERO2_HIL_EMU_UNPLUG_AFTER", "400"}},
       "unplugged",
       "the device was disconnected (injected unplug)",
       "",
       true},
  };
  for (const auto& c : cases) {
    DYNAMIC_SECTION(c.name) {
      TempDir dir("d_fault");
      // A 5° reference from the start: the beam is moving when the encoder sticks.
      const auto cfg = aero2::hil_test::write_file(
          dir / "bench.yaml", daemon_yaml(dir, "arm_at_start: true, start_reference_deg: 5", c.extra_aero2));
      commissioned(dir, cfg);
      ScopedEnv env(emulator_env(dir, c.env));
      Daemon d(dir, {"--config", cfg.string()});
      // A physical backend latches the fault: the daemon stays up in the safe state until told otherwise.
      const bool latched = wait_for_stderr(d, "fault latched", 60.0);
      INFO(d.err());
      REQUIRE(latched);
      auto client = connect_when_ready(dir / "aero2d.sock", 10.0);
      REQUIRE(client);
      const auto st = client->request(R"({"cmd":"status"})");
      CHECK(st["latched"] == true);
      CHECK(st["state"] == "faulted");
      CHECK(st["amplifiers"] == false);
      CHECK(st["voltage"] == 0.0);
      d.signal(SIGTERM);
      const int status = d.wait(20.0);
      const std::string err = d.err();
      INFO(err);
      REQUIRE(status != -1);
      CHECK(exit_code(status) == 0);
      CHECK_THAT(err, Catch::Contains(c.cause));
      const auto calls = aero2::hil_test::read_call_log(dir / "calls.log");
      const HilCall* ev = aero2::hil_test::find_event(calls, c.event);
      REQUIRE(ev != nullptr);
      CHECK(aero2::hil_test::check_safe_start(calls) == "");
      CHECK(aero2::hil_test::check_safe_end(calls, c.device_gone) == "");
      if (std::string(c.event) != "stuck_encoder") {
        // 0 V and amplifiers off in the cycle the fault appeared (emulated time; one cycle = one base tick).
        const double delay = aero2::hil_test::safe_stop_delay(calls, ev->t);
        CHECK(delay >= 0.0);
        CHECK(delay <= kPeriod + 1e-9);
      }
    }
  }
}

TEST_CASE("aero2d: 20 s of the paper's run through the emulated libhil match the sim backend",
          "[aero2][daemon]") {
  if (!have_aero2d()) return;
  protocol_through_daemon(20.0);
}

// 80 s of wall time: run by hand (docs/bench.md): aero2_tests "[daemon80]"
TEST_CASE("aero2d: the whole 80-s run through the emulated libhil matches the sim backend",
          "[.][aero2][daemon80]") {
  if (!have_aero2d()) return;
  protocol_through_daemon(80.0);
}

TEST_CASE("aero2d on the aero2 backend starts disarmed: 0 V and amplifiers off until arm",
          "[aero2][daemon]") {
  if (!have_aero2d()) return;
  TempDir dir("d_disarmed");
  const auto cfg = aero2::hil_test::write_file(dir / "bench.yaml", daemon_yaml(dir, ""));
  commissioned(dir, cfg);
  ScopedEnv env(emulator_env(dir, {}));
  Daemon d(dir, {"--config", cfg.string()});
  auto client = connect_when_ready(dir / "aero2d.sock", 30.0);
  INFO(d.err());
  REQUIRE(client);
  // Two seconds of disarmed running: the loop reads and writes, never enables an amplifier.
  nlohmann::json st;
  REQUIRE(wait_status(
      *client, [](const nlohmann::json& j) { return j["time_s"].get<double>() >= 2.0; }, 30.0, st));
  CHECK(st["state"] == "disarmed");
  CHECK(st["amplifiers"] == false);
  CHECK(st["voltage"] == 0.0);
  CHECK(st["physical"] == true);
  auto calls = aero2::hil_test::read_call_log(dir / "calls.log");
  CHECK_FALSE(amplifiers_were_enabled(calls));
  for (const auto& c : calls) {
    if (c.name == "hil_write_analog") CHECK(aero2::hil_test::all_zero(c.arg("v")));
  }
  // A reference before arm moves nothing either.
  CHECK(client->request(R"({"cmd":"set_reference","deg":10})")["ok"] == true);
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  CHECK_FALSE(amplifiers_were_enabled(aero2::hil_test::read_call_log(dir / "calls.log")));
  // `arm`: amplifiers on, the controller runs and lifts the beam.
  const auto arm = client->request(R"({"cmd":"arm"})");
  INFO(arm.dump());
  REQUIRE(arm["ok"] == true);
  const bool lifted = wait_status(
      *client,
      [](const nlohmann::json& j) { return j["state"] == "armed" && j["pitch_deg"].get<double>() > 2.0; },
      30.0, st);
  INFO(st.dump());
  REQUIRE(lifted);
  CHECK(st["amplifiers"] == true);
  CHECK(amplifiers_were_enabled(aero2::hil_test::read_call_log(dir / "calls.log")));
  d.signal(SIGTERM);
  REQUIRE(d.wait(20.0) != -1);
  calls = aero2::hil_test::read_call_log(dir / "calls.log");
  CHECK(aero2::hil_test::check_safe_end(calls) == "");
}

TEST_CASE("aero2d on the aero2 backend: a fault latches, arm is refused until reset, then reset + arm resume",
          "[aero2][daemon]") {
  if (!have_aero2d()) return;
  TempDir dir("d_latch");
  const auto cfg =
      aero2::hil_test::write_file(dir / "bench.yaml", daemon_yaml(dir, "start_reference_deg: 5"));
  commissioned(dir, cfg);
  // Motor 0 draws 2.5 A more from control cycle 2500 (5 s) after each hil_open: beyond the 2 A peak.
  ScopedEnv env(emulator_env(
      dir, {{"AERO2_HIL_EMU_OVERCURRENT_AFTER", "2500"}, {"AERO2_HIL_EMU_OVERCURRENT_A", "2.5"}}));
  Daemon d(dir, {"--config", cfg.string()});
  auto client = connect_when_ready(dir / "aero2d.sock", 30.0);
  INFO(d.err());
  REQUIRE(client);
  REQUIRE(client->request(R"({"cmd":"arm"})")["ok"] == true);
  nlohmann::json st;
  REQUIRE(wait_status(
      *client, [](const nlohmann::json& j) { return j["latched"] == true; }, 60.0, st));
  INFO(st.dump());
  CHECK(st["state"] == "faulted");
  CHECK(st["fault"]["code"] == "over_current");
  CHECK_THAT(st["fault"]["message"].get<std::string>(), Catch::Contains("beyond the peak limit"));
  CHECK(st["amplifiers"] == false);
  CHECK(st["voltage"] == 0.0);
  // Still up a second later, still faulted.
  std::this_thread::sleep_for(std::chrono::seconds(1));
  st = client->request(R"({"cmd":"status"})");
  CHECK(st["latched"] == true);
  // The LED shows the fault colour (aero2.led.fault, red by default) after the trip.
  const auto calls = aero2::hil_test::read_call_log(dir / "calls.log");
  const HilCall* ev = aero2::hil_test::find_event(calls, "overcurrent");
  REQUIRE(ev != nullptr);
  std::string led_after;
  for (const auto& c : calls) {
    if (c.seq > ev->seq && c.name == "hil_write_other" && c.ok()) led_after = c.arg("v");
  }
  CHECK(aero2::hil_test::numbers_of(led_after) == std::vector<double>{1.0, 0.0, 0.0});
  // arm without reset: refused, nothing changes.
  const auto refused = client->request(R"({"cmd":"arm"})");
  CHECK(refused["ok"] == false);
  CHECK_THAT(refused["error"].get<std::string>(), Catch::Contains("latched") && Catch::Contains("reset"));
  CHECK(client->request(R"({"cmd":"status"})")["amplifiers"] == false);
  // reset: configured again, disarmed, amplifiers still off.
  const auto reset = client->request(R"({"cmd":"reset"})");
  INFO(reset.dump());
  REQUIRE(reset["ok"] == true);
  st = client->request(R"({"cmd":"status"})");
  CHECK(st["latched"] == false);
  CHECK(st["state"] == "disarmed");
  CHECK(st["amplifiers"] == false);
  CHECK(st["fault"].is_null());
  // arm: the controller runs again (the emulator's over-current comes back 5 s after the new hil_open).
  REQUIRE(client->request(R"({"cmd":"arm"})")["ok"] == true);
  REQUIRE(wait_status(
      *client, [](const nlohmann::json& j) { return j["state"] == "armed"; }, 10.0, st));
  CHECK(st["amplifiers"] == true);
  d.signal(SIGTERM);
  const int status = d.wait(20.0);
  REQUIRE(status != -1);
  CHECK(exit_code(status) == 0);
}

TEST_CASE("aero2d restarted after a crash starts disarmed and shows the previous run", "[aero2][daemon]") {
  if (!have_aero2d()) return;
  TempDir dir("d_crash");
  // arm_at_start: true on purpose: even then, the start after a crash is disarmed.
  const auto cfg = aero2::hil_test::write_file(dir / "bench.yaml", daemon_yaml(dir, "arm_at_start: true"));
  commissioned(dir, cfg);
  {
    ScopedEnv env(emulator_env(dir, {}));
    Daemon first(dir, {"--config", cfg.string()});
    REQUIRE(wait_running(dir / "calls.log", 200, 30.0));
    first.signal(SIGKILL);  // a crash: no stop path runs
    REQUIRE(first.wait(10.0) != -1);
  }
  std::filesystem::remove(dir / "calls.log");
  std::filesystem::remove(dir / "aero2d.sock");
  ScopedEnv env(emulator_env(dir, {}));
  Daemon second(dir, {"--config", cfg.string()});
  auto client = connect_when_ready(dir / "aero2d.sock", 30.0);
  INFO(second.err());
  REQUIRE(client);
  nlohmann::json st;
  REQUIRE(wait_status(
      *client, [](const nlohmann::json& j) { return j["time_s"].get<double>() >= 1.0; }, 30.0, st));
  CHECK(st["state"] == "disarmed");
  CHECK(st["amplifiers"] == false);
  CHECK(st["previous_run"]["state"] == "running");  // it never reached its clean stop
  CHECK_THAT(st["not_moving"].get<std::string>(), Catch::Contains("previous run ended without a clean stop"));
  CHECK_THAT(second.err(),
             Catch::Contains("ended without a clean stop") && Catch::Contains("starting disarmed"));
  CHECK_FALSE(amplifiers_were_enabled(aero2::hil_test::read_call_log(dir / "calls.log")));
  second.signal(SIGTERM);
  REQUIRE(second.wait(20.0) != -1);
  // A clean stop is remembered: the next start is not warned about.
  const auto saved = nlohmann::json::parse(
      slurp(dir / aero2::daemon::RunStateStore::file_name((dir / "aero2d.sock").string())));
  CHECK(saved["state"] == "stopped");
}

namespace {

// aero2ctl commission's requests against aero2d on the emulated bench: begin, every step (the emulated hand
// lifts the nose when the test "sees" the encoder prompt), finish. Checks by name.
struct CommissionRun {
  std::map<std::string, nlohmann::json> checks;
  nlohmann::json finish;
  std::string err;
  std::vector<HilCall> calls;
  std::filesystem::path report;
};

CommissionRun commission_emulated(const std::string& name,
                                  std::vector<std::pair<std::string, std::string>> extra_env,
                                  const std::string& commissioning_section = "") {
  TempDir dir(name.c_str());
  std::string yaml = daemon_yaml(dir, "");
  if (!commissioning_section.empty()) yaml += "commissioning: {" + commissioning_section + "}\n";
  const auto cfg = aero2::hil_test::write_file(dir / "bench.yaml", yaml);
  extra_env.emplace_back("AERO2_HIL_EMU_HAND_LIFT_FILE", (dir / "hand").string());
  auto all_env = emulator_env(dir, {});
  all_env.insert(all_env.end(), extra_env.begin(), extra_env.end());  // later entries win
  ScopedEnv env(all_env);
  Daemon d(dir, {"--config", cfg.string()});
  CommissionRun run;
  auto client = connect_when_ready(dir / "aero2d.sock", 30.0);
  if (!client) {
    run.err = d.err();
    FAIL("aero2d did not serve its socket: " << run.err);
  }
  const auto begin = client->request(R"({"cmd":"commission","step":"begin"})", 60.0);
  INFO(begin.dump());
  REQUIRE(begin["ok"] == true);
  for (const auto& step : begin["steps"]) {
    const std::string s = step["name"];
    if (s == "encoder") aero2::hil_test::write_file(dir / "hand", "lift\n");  // the person at the bench
    const auto r = client->request_json({{"cmd", "commission"}, {"step", s}}, 120.0);
    INFO(s << ": " << r.dump());
    REQUIRE(r["ok"] == true);
    for (const auto& c : r["checks"]) run.checks[c["name"]] = c;
  }
  // While commissioning the loop's commands are refused.
  CHECK(client->request(R"({"cmd":"arm"})")["ok"] == false);
  run.finish = client->request(R"({"cmd":"commission","step":"finish"})", 60.0);
  INFO(run.finish.dump());
  REQUIRE(run.finish["ok"] == true);
  run.report = run.finish["report"].get<std::string>();
  // Back to the disarmed loop, amplifiers off.
  nlohmann::json st;
  CHECK(wait_status(
      *client, [](const nlohmann::json& j) { return j["state"] == "disarmed"; }, 10.0, st));
  CHECK(st["amplifiers"] == false);
  CHECK(st["commissioning"]["active"] == false);
  d.signal(SIGTERM);
  REQUIRE(d.wait(20.0) != -1);
  run.err = d.err();
  run.calls = aero2::hil_test::read_call_log(dir / "calls.log");
  if (std::filesystem::exists(run.report)) {
    const auto keep = std::filesystem::temp_directory_path() / ("aero2-" + name + "-report.yaml");
    std::filesystem::copy_file(run.report, keep, std::filesystem::copy_options::overwrite_existing);
    run.report = keep;
  }
  for (const auto& [k, v] : run.checks)
    std::printf("  %s %s: %s\n", v["pass"] == true ? "PASS" : "FAIL", k.c_str(),
                v["detail"].get<std::string>().c_str());
  return run;
}

void print_checks(const char* what, const CommissionRun& r) {
  std::printf("commissioning, %s: %zu checks, report %s\n", what, r.checks.size(), r.report.c_str());
}

}  // namespace

TEST_CASE("commissioning on the emulated bench: correct wiring passes every check and writes the report",
          "[aero2][daemon][commission]") {
  if (!have_aero2d()) return;
  const auto r = commission_emulated("c_ok", {});
  print_checks("correct wiring", r);
  for (const char* name :
       {"encoder_zero", "encoder_sign", "rate_channel", "motor0_direction", "motor0_current",
        "motor1_direction", "motor1_current", "one_dof_mode", "led", "watchdog_expiry"}) {
    INFO(name);
    REQUIRE(r.checks.count(name) == 1);
    CHECK(r.checks.at(name)["pass"] == true);
  }
  CHECK(r.checks.at("encoder_sign")["value"].get<double>() == Approx(20.0).margin(1.0));
  CHECK(r.checks.at("rate_channel")["value"].get<double>() == Approx(1.0).margin(0.05));
  CHECK(r.finish["passed"] == true);
  const std::string report = slurp(r.report);
  CHECK_THAT(report, Catch::Contains("passed: true") && Catch::Contains("config_hash: \"fnv1a64:") &&
                         Catch::Contains("date: \"20"));
}

TEST_CASE("commissioning detects motor 1 wired the other way", "[aero2][daemon][commission]") {
  if (!have_aero2d()) return;
  const auto r = commission_emulated("c_m1", {{"AERO2_HIL_EMU_MOTOR1_REVERSED", "1"}});
  print_checks("motor 1 reversed", r);
  CHECK(r.checks.at("motor0_direction")["pass"] == true);
  CHECK(r.checks.at("motor1_direction")["pass"] == false);
  CHECK(r.checks.at("motor1_direction")["value"].get<double>() < -0.3);
  CHECK_THAT(r.checks.at("motor1_direction")["detail"].get<std::string>(),
             Catch::Contains("motor 1 is wired the other way"));
  CHECK(r.checks.at("one_dof_mode")["pass"] == false);
  CHECK(r.finish["passed"] == false);
}

TEST_CASE("commissioning detects a reversed encoder sign", "[aero2][daemon][commission]") {
  if (!have_aero2d()) return;
  const auto r = commission_emulated("c_enc", {{"AERO2_HIL_EMU_ENCODER_REVERSED", "1"}});
  print_checks("encoder reversed", r);
  CHECK(r.checks.at("encoder_sign")["pass"] == false);
  CHECK(r.checks.at("encoder_sign")["value"].get<double>() == Approx(-20.0).margin(1.0));
  // The accelerometer saw the lift go up: the encoder, not the hand, is the other way round.
  CHECK_THAT(r.checks.at("encoder_sign")["detail"].get<std::string>(),
             Catch::Contains("the encoder counts the other way") && Catch::Contains("on the accelerometer"));
  CHECK(r.finish["passed"] == false);
}

TEST_CASE("commissioning detects a rate channel scaled wrong", "[aero2][daemon][commission]") {
  if (!have_aero2d()) return;
  const auto r = commission_emulated("c_rate", {{"AERO2_HIL_EMU_RATE_SCALE", "2.0"}});
  print_checks("rate channel ×2", r);
  CHECK(r.checks.at("encoder_sign")["pass"] == true);
  CHECK(r.checks.at("rate_channel")["pass"] == false);
  CHECK(r.checks.at("rate_channel")["value"].get<double>() == Approx(2.0).margin(0.1));
  CHECK_THAT(r.checks.at("rate_channel")["detail"].get<std::string>(), Catch::Contains("scale wrong"));
}

TEST_CASE("commissioning detects a watchdog that never expires", "[aero2][daemon][commission]") {
  if (!have_aero2d()) return;
  const auto r = commission_emulated("c_wd", {{"AERO2_HIL_EMU_WATCHDOG_NEVER_EXPIRES", "1"}});
  print_checks("watchdog never expires", r);
  CHECK(r.checks.at("watchdog_expiry")["pass"] == false);
  CHECK_THAT(r.checks.at("watchdog_expiry")["detail"].get<std::string>(), Catch::Contains("did not expire"));
  CHECK(r.checks.at("motor0_direction")["pass"] == true);
}

TEST_CASE("commissioning pulses stay within their voltage and pitch limits on the emulated beam",
          "[aero2][daemon][commission]") {
  if (!have_aero2d()) return;
  // A tight pitch limit (1°) and 2.5 V: every pulse is cut early and braked. The emulator logs every read.
  const auto r = commission_emulated("c_lim", {{"AERO2_HIL_EMU_LOG_READS", "1"}},
                                     "pulse_voltage: 2.5, pitch_limit_deg: 1.0, watchdog_voltage: 1.0");
  print_checks("limits 2.5 V, 1 deg", r);
  double vmax = 0.0;
  double pitch_max_deg = 0.0;
  double hand_t = -1.0;
  int encoder_reads = 0;
  for (const auto& c : r.calls) {
    if (c.name == "event" && c.what == "hand_lift") hand_t = c.t;
    const bool hand_over = hand_t >= 0.0 && c.t > hand_t + 2.1;  // the emulated hand's lift lasts 2 s
    if (c.name == "hil_write_analog" && c.ok()) {
      for (double v : aero2::hil_test::numbers_of(c.arg("v"))) vmax = std::max(vmax, std::abs(v));
    }
    // The beam's encoder after the hand lift is over (the hand moves it 20°, on purpose): t > hand + 2 s.
    if (hand_over && c.name == "hil_read_encoder" && c.ok() && c.arg("ch") == "2") {
      ++encoder_reads;
      pitch_max_deg =
          std::max(pitch_max_deg, std::abs(aero2::hil_test::numbers_of(c.arg("v"))[0]) * 360.0 / 2880.0);
    }
  }
  std::printf("largest motor voltage written %.3f V (limit 2.5), largest pitch %.3f deg (limit 1.0)\n", vmax,
              pitch_max_deg);
  REQUIRE(hand_t >= 0.0);
  REQUIRE(encoder_reads > 1000);  // the pulses' reads are in the log
  CHECK(pitch_max_deg <= 1.0);
  CHECK(vmax <= 2.5 + 1e-9);
  CHECK(vmax >= 2.4);  // the pulses did run
  CHECK(r.finish["max_abs_voltage"].get<double>() <= 2.5 + 1e-9);
  CHECK(r.checks.at("motor0_direction")["pass"] == true);
  CHECK(std::abs(r.checks.at("one_dof_mode")["value"].get<double>()) <= 1.0);
}

// ---- The bench's first hour (issue 28) ------------------------------------------------------------------

TEST_CASE("commissioning tells the other end lifted from a reversed encoder (the accelerometer)",
          "[aero2][daemon][commission]") {
  if (!have_aero2d()) return;
  // The person lifts motor 1's end: encoder and accelerometer both read -20 deg. Before, the prompt said
  // "lift the nose" and this read as "the encoder sign is reversed" on a correctly wired bench.
  const auto r = commission_emulated("c_other_end", {{"AERO2_HIL_EMU_HAND_LIFT_DEG", "-20"}});
  print_checks("the other end lifted", r);
  CHECK(r.checks.at("encoder_sign")["pass"] == false);
  CHECK(r.checks.at("encoder_sign")["value"].get<double>() == Approx(-20.0).margin(1.0));
  CHECK_THAT(r.checks.at("encoder_sign")["detail"].get<std::string>(),
             Catch::Contains("motor 1's end went up") && Catch::Contains("lift the other end"));
}

TEST_CASE("commissioning passes the watchdog check on a board that refuses reads after the expiry",
          "[aero2][daemon][commission]") {
  if (!have_aero2d()) return;
  // hil.h: an expired watchdog "prevents further access to the hardware". Before, the refused read was an I/O
  // failure: watchdog_expiry and a watchdog_io check failed and the session's I/O stopped.
  const auto r = commission_emulated("c_wd_reads", {{"AERO2_HIL_EMU_EXPIRY_REFUSES_READS", "1"}});
  print_checks("reads refused after expiry", r);
  REQUIRE(r.checks.count("watchdog_expiry") == 1);
  CHECK(r.checks.at("watchdog_expiry")["pass"] == true);
  CHECK_THAT(r.checks.at("watchdog_expiry")["detail"].get<std::string>(), Catch::Contains("refused reads"));
  // The refusal came after the timeout (100 ms), within 3 timeouts.
  const double at_ms = r.checks.at("watchdog_expiry")["value"].get<double>();
  CHECK(at_ms >= 100.0);
  CHECK(at_ms <= 300.0);
  CHECK(r.checks.count("watchdog_io") == 0);
  CHECK(r.finish["passed"] == true);
}

TEST_CASE("commissioning compares the zero with the accelerometer's level", "[aero2][daemon][commission]") {
  if (!have_aero2d()) return;
  const auto r = commission_emulated("c_level", {{"AERO2_HIL_EMU_REST_TILT_DEG", "2"}});
  CHECK(r.checks.at("encoder_zero")["pass"] == true);  // 2° is within aero2.level.max_deg 3
  CHECK_THAT(r.checks.at("encoder_zero")["detail"].get<std::string>(),
             Catch::Contains("the accelerometer puts the encoder's 0 at +2.0"));
}

TEST_CASE("aero2d on a beam resting off level stops before anything is powered, naming the angle",
          "[aero2][daemon][level]") {
  if (!have_aero2d()) return;
  TempDir dir("d_tilt");
  const auto cfg = aero2::hil_test::write_file(dir / "bench.yaml", daemon_yaml(dir, ""));
  ScopedEnv env(emulator_env(dir, {{"AERO2_HIL_EMU_REST_TILT_DEG", "8"}}));
  Daemon d(dir, {"--config", cfg.string()});
  const int status = d.wait(30.0);
  INFO(d.err());
  REQUIRE(status != -1);
  CHECK(exit_code(status) == 4);
  CHECK_THAT(d.err(), Catch::Contains("rests +8.0 deg off level"));
  const auto calls = aero2::hil_test::read_call_log(dir / "calls.log");
  CHECK_FALSE(amplifiers_were_enabled(calls));
  for (const auto& c : calls) CHECK(c.name != "hil_set_encoder_counts");
}

TEST_CASE("aero2d: arm on the aero2 backend needs a passed commissioning report, or force",
          "[aero2][daemon][arm]") {
  if (!have_aero2d()) return;
  TempDir dir("d_gate");
  const auto cfg = aero2::hil_test::write_file(dir / "bench.yaml", daemon_yaml(dir, "arm_at_start: true"));
  ScopedEnv env(emulator_env(dir, {}));
  Daemon d(dir, {"--config", cfg.string()});
  auto client = connect_when_ready(dir / "aero2d.sock", 30.0);
  INFO(d.err());
  REQUIRE(client);
  nlohmann::json st;
  REQUIRE(wait_status(
      *client, [](const nlohmann::json& j) { return j["time_s"].get<double>() >= 0.5; }, 30.0, st));
  // arm_at_start is an arm too: refused at start, the daemon runs disarmed.
  CHECK(st["state"] == "disarmed");
  CHECK(st["amplifiers"] == false);
  CHECK_THAT(d.err(), Catch::Contains("arm_at_start refused"));
  CHECK(st["commissioning"]["report"]["matches"] == false);
  // Before: `arm` was taken (only a warning at start).
  const auto refused = client->request(R"({"cmd":"arm"})");
  INFO(refused.dump());
  CHECK(refused["ok"] == false);
  CHECK_THAT(refused["error"].get<std::string>(), Catch::Contains("no passed commissioning report") &&
                                                      Catch::Contains("aero2ctl commission") &&
                                                      Catch::Contains("force"));
  std::this_thread::sleep_for(std::chrono::milliseconds(200));
  CHECK_FALSE(amplifiers_were_enabled(aero2::hil_test::read_call_log(dir / "calls.log")));
  CHECK(client->request(R"({"cmd":"arm","force":"yes"})")["ok"] == false);  // force is a boolean
  // With force: taken, logged and shown in the status.
  const auto forced = client->request(R"({"cmd":"arm","force":true})");
  INFO(forced.dump());
  REQUIRE(forced["ok"] == true);
  REQUIRE(wait_status(
      *client, [](const nlohmann::json& j) { return j["state"] == "armed"; }, 10.0, st));
  CHECK(st["amplifiers"] == true);
  CHECK(st["commissioning"]["report"]["forced_arms"] == 1);
  CHECK(st["commissioning"]["report"]["last_forced_arm_at"].is_string());
  CHECK(wait_for_stderr(d, "arm forced without a passed commissioning report", 5.0));
  d.signal(SIGTERM);
  REQUIRE(d.wait(20.0) != -1);
}

TEST_CASE("aero2d after a SIGKILL: the stale board lock is named with the command that clears it",
          "[aero2][daemon][lock]") {
  if (!have_aero2d()) return;
  TempDir dir("d_lock");
  const auto cfg = aero2::hil_test::write_file(dir / "bench.yaml", daemon_yaml(dir, ""));
  // The emulated HIL lock: a POSIX named semaphore with the board type in its name, unique to this test.
  const std::string lock = "quanser_aero2_usb-test-" + std::to_string(getpid());
  const std::filesystem::path lock_file = "/dev/shm/sem." + lock;
  std::filesystem::remove(lock_file);
  ScopedEnv env(emulator_env(dir, {{"AERO2_HIL_EMU_LOCK_NAME", lock}}));
  {
    Daemon first(dir, {"--config", cfg.string()});
    // The socket is bound before the backend is configured: the status answers only after (the lock taken).
    auto client = connect_when_ready(dir / "aero2d.sock", 30.0);
    REQUIRE(client);
    nlohmann::json st;
    REQUIRE(wait_status(
        *client, [](const nlohmann::json& j) { return j["time_s"].get<double>() > 0.0; }, 30.0, st));
    REQUIRE(std::filesystem::exists(lock_file));
    first.signal(SIGKILL);  // no hil_close: the lock stays taken
    REQUIRE(first.wait(10.0) != -1);
  }
  std::filesystem::remove(dir / "aero2d.sock");
  Daemon second(dir, {"--config", cfg.string()});
  const int status = second.wait(30.0);
  const std::string err = second.err();
  INFO(err);
  REQUIRE(status != -1);
  CHECK(exit_code(status) == 4);
  // Before: "... can leave it unopenable until it is replugged" (which does not clear it).
  CHECK_THAT(err, Catch::Contains("the board is already open") && Catch::Contains(lock_file.string()) &&
                      Catch::Contains("no live process holds it") &&
                      Catch::Contains("sudo rm " + lock_file.string()));
  // The command it names clears it: the next start opens the board.
  std::filesystem::remove(lock_file);  // what `sudo rm` does
  {
    Daemon third(dir, {"--config", cfg.string()});
    auto client = connect_when_ready(dir / "aero2d.sock", 30.0);
    INFO(third.err());
    REQUIRE(client);
    nlohmann::json st;
    REQUIRE(wait_status(
        *client, [](const nlohmann::json& j) { return j["time_s"].get<double>() > 0.0; }, 30.0, st));
    REQUIRE(std::filesystem::exists(lock_file));
    // A second daemon while it runs: the lock is held by a live process, and that is what it says.
    TempDir dir2("d_lock2");
    const auto cfg2 = aero2::hil_test::write_file(dir2 / "bench.yaml", daemon_yaml(dir2, ""));
    Daemon fourth(dir2, {"--config", cfg2.string()});
    REQUIRE(fourth.wait(30.0) != -1);
    CHECK_THAT(fourth.err(), Catch::Contains("held by pid") && Catch::Contains("aero2d"));
    third.signal(SIGTERM);
    REQUIRE(third.wait(20.0) != -1);
  }
  // A clean stop gives the lock back: nothing is left behind.
  CHECK_FALSE(std::filesystem::exists(lock_file));
}
