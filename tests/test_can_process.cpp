// The CAN stack across processes: the aero2-plant executable on an inherited socketpair end, aero2d and
// aero2-plant over a named seqpacket socket (kill the plant: the daemon must reach the safe state and exit
// non-zero naming the cause), the start-up message on a kernel without CAN, and the same over vcan0 where
// the machine has it (skipped with the reason where it does not).
#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <catch2/catch.hpp>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <optional>
#include <regex>
#include <sstream>
#include <thread>

#include "aero2/eval/metrics.hpp"
#include "test_can_harness.hpp"

extern char** environ;

using namespace aero2;
using namespace aero2::hal;
namespace fs = std::filesystem;

namespace {

constexpr double kDeg = 180.0 / 3.14159265358979323846;

std::string read_text(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// configs/can.yaml with keys of its can: section replaced (each "  key: value" line by the given lines) and
// telemetry off. Both aero2d (rt: defaults) and aero2-plant (--rt-priority) ask for SCHED_FIFO so that a
// loaded CI machine does not stall them for the 10 ms that lost_plant_ticks allows; without the privilege
// both run degraded.
std::string can_yaml(const std::vector<std::pair<std::string, std::string>>& replace) {
  std::string s = read_text(AERO2_SOURCE_DIR "/configs/can.yaml");
  for (const auto& [key, lines] : replace) {
    const std::regex line("^  " + key + ":.*$", std::regex::multiline);
    REQUIRE(std::regex_search(s, line));
    s = std::regex_replace(s, line, lines, std::regex_constants::format_first_only);
  }
  return s + "\ntelemetry:\n  enabled: false\n";
}

struct TempDir {
  fs::path path;
  TempDir() {
    char dir[] = "/tmp/aero2-canproc-XXXXXX";
    REQUIRE(::mkdtemp(dir) != nullptr);
    path = dir;
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path, ec);
  }
  fs::path write(const std::string& name, const std::string& text) const {
    std::ofstream(path / name) << text;
    return path / name;
  }
};

// A child process with stdout and stderr in files; killed and reaped on destruction if still running.
class Child {
 public:
  Child(const std::vector<std::string>& args, const fs::path& out, const fs::path& err,
        int close_in_child = -1)
      : out_(out), err_(err) {
    posix_spawn_file_actions_t fa;
    posix_spawn_file_actions_init(&fa);
    posix_spawn_file_actions_addopen(&fa, 1, out.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    posix_spawn_file_actions_addopen(&fa, 2, err.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    if (close_in_child >= 0) posix_spawn_file_actions_addclose(&fa, close_in_child);
    std::vector<char*> argv;
    for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    const int rc = posix_spawn(&pid_, argv[0], &fa, nullptr, argv.data(), environ);
    posix_spawn_file_actions_destroy(&fa);
    REQUIRE(rc == 0);
  }
  ~Child() {
    if (pid_ > 0 && !exited_) {
      ::kill(pid_, SIGKILL);
      int st = 0;
      ::waitpid(pid_, &st, 0);
    }
  }
  Child(const Child&) = delete;
  Child& operator=(const Child&) = delete;

  // Waits up to timeout_s; true when it exited (status() then valid).
  bool wait(double timeout_s) {
    const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
    while (!exited_) {
      int st = 0;
      const pid_t r = ::waitpid(pid_, &st, WNOHANG);
      if (r == pid_) {
        exited_ = true;
        status_ = st;
        break;
      }
      if (std::chrono::steady_clock::now() >= end) return false;
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    return true;
  }
  void kill(int sig) const { ::kill(pid_, sig); }
  bool running() { return !wait(0.0); }
  int exit_code() const { return WIFEXITED(status_) ? WEXITSTATUS(status_) : -1; }
  bool signalled() const { return WIFSIGNALED(status_); }
  std::string out() const { return read_text(out_); }
  std::string err() const { return read_text(err_); }

 private:
  pid_t pid_ = -1;
  bool exited_ = false;
  int status_ = 0;
  fs::path out_, err_;
};

bool have(const fs::path& exe, std::string& why) {
  if (fs::exists(exe)) return true;
  why = exe.string() + " is not built";
  return false;
}

const fs::path kPlant = fs::path(AERO2_BIN_DIR) / "aero2-plant";
const fs::path kDaemon = fs::path(AERO2_BIN_DIR) / "aero2d";

int count_lines(const std::string& s) {
  int n = 0;
  for (char c : s) n += c == '\n';
  return n;
}

// The kill-the-plant acceptance run over a plant link given by the plant's arguments and the can: section.
struct KillResult {
  int ticks = 0;
  std::string cause;
};

// sig: SIGKILL (the socket closes: a seqpacket link sees the end at once) or SIGSTOP (a hung node: the
// socket stays open and only the missing measurements tell). Returns nullopt when the daemon tripped before
// the kill: on a machine shared by several builds a process can be descheduled for tens of ms, and tripping
// then is the backend doing its job, not the behaviour under test; the caller retries.
std::optional<KillResult> kill_plant_once(const TempDir& tmp, const std::vector<std::string>& plant_link_args,
                                          const std::vector<std::pair<std::string, std::string>>& can_keys,
                                          int sig) {
  const fs::path cfg = tmp.write("kill.yaml", can_yaml(can_keys));
  std::vector<std::string> pargs{kPlant.string(), "--config",      cfg.string(),
                                 "--realtime",    "--rt-priority", "70"};
  pargs.insert(pargs.end(), plant_link_args.begin(), plant_link_args.end());
  Child plant(pargs, tmp.path / "plant.out", tmp.path / "plant.err");
  Child daemon({kDaemon.string(), "--config", cfg.string(), "--control-socket",
                (tmp.path / "d.sock").string(), "--duration", "60"},
               tmp.path / "d.out", tmp.path / "d.err");
  // Let the daemon connect, hand-shake and run the loop for a while (its configure waits for the plant).
  std::this_thread::sleep_for(std::chrono::milliseconds(2500));
  INFO("plant stderr: " << plant.err() << "\ndaemon stderr: " << daemon.err());
  REQUIRE(plant.running());
  // The can backend is physical: a trip latches (the daemon stays up in the safe state, docs/daemon.md).
  if (!daemon.running() || daemon.err().find("fault latched") != std::string::npos) {
    const std::string err = daemon.err();
    REQUIRE_THAT(err, Catch::Contains("lost plant"));  // anything else is a real failure
    WARN("aero2d tripped before the kill (the machine stalled it or the plant): " << err);
    return std::nullopt;
  }
  const auto killed_at = std::chrono::steady_clock::now();
  plant.kill(sig);
  if (sig == SIGKILL) {
    REQUIRE(plant.wait(10.0));
    CHECK(plant.signalled());
  }
  const auto latch_deadline = std::chrono::steady_clock::now() + std::chrono::seconds(20);
  while (daemon.err().find("fault latched") == std::string::npos &&
         std::chrono::steady_clock::now() < latch_deadline && daemon.running()) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  const double exit_after =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - killed_at).count();
  CHECK(daemon.running());  // latched, not exited
  daemon.kill(SIGTERM);
  REQUIRE(daemon.wait(20.0));
  const std::string err = daemon.err();
  INFO("daemon stderr after the kill: " << err);
  CHECK(daemon.exit_code() == 0);  // stopped as asked, after the latched fault
  CHECK_THAT(err, Catch::Contains("lost plant") && Catch::Contains("fault latched"));
  // The fault text counts the base ticks between the last measurement and the trip (the tick in which the
  // loop commands 0 V and deactivates the backend).
  std::smatch m;
  REQUIRE(std::regex_search(err, m, std::regex(R"(\((\d+) ticks, ([0-9.]+) ms since the last measurement)")));
  KillResult r;
  r.ticks = std::stoi(m[1]);
  const std::string before = m.prefix().str();
  r.cause = before.substr(before.rfind("can: "));
  std::printf(
      "%s the plant (%s): aero2d latched the fault after %.3f s (exit code %d on SIGTERM), safe state %d "
      "ticks (%s ms) after the last "
      "measurement: %s\n",
      sig == SIGKILL ? "SIGKILL" : "SIGSTOP", plant_link_args.front().c_str(), exit_after, daemon.exit_code(),
      r.ticks, m[2].str().c_str(), r.cause.c_str());
  CHECK(r.ticks >= 1);
  CHECK(r.ticks <= 10);
  return r;
}

KillResult kill_plant_and_check(const TempDir& tmp, const std::vector<std::string>& plant_link_args,
                                const std::vector<std::pair<std::string, std::string>>& can_keys,
                                int sig = SIGKILL) {
  for (int attempt = 1; attempt <= 3; ++attempt) {
    if (auto r = kill_plant_once(tmp, plant_link_args, can_keys, sig)) return *r;
  }
  FAIL("aero2d tripped before the kill in 3 attempts: the machine is too loaded for a 2 ms real-time run");
  return {};
}

}  // namespace

TEST_CASE("aero2-plant on an inherited socketpair end: the 80-s LQI protocol matches the sim backend",
          "[can][process][acceptance]") {
  std::string why;
  if (!have(kPlant, why)) {
    WARN("skipped: " << why);
    return;
  }
  TempDir tmp;
  const auto config = test::can_test_config();
  const fs::path cfg = tmp.write("lockstep.yaml", can_yaml({{"timing", "  timing: lockstep"}}));
  const auto fds = make_seqpacket_pair(/*inheritable=*/true);
  Child plant({kPlant.string(), "--config", cfg.string(), "--seqpacket-fd", std::to_string(fds[1])},
              tmp.path / "plant.out", tmp.path / "plant.err", /*close_in_child=*/fds[0]);
  ::close(fds[1]);
  ::fcntl(fds[0], F_SETFD, FD_CLOEXEC);
  CanBackend backend(
      config.can, config.loop.base_period_s,
      SeqpacketLink::adopt(fds[0], {wire_id(config.can.map, config.can.map.ids.measurement),
                                    wire_id(config.can.map, config.can.map.ids.plant_heartbeat)}));
  const auto profile = rt::ReferenceProfile::paper_80s();
  const auto run = test::run_segment(config, backend, profile);  // cleanup() closes our end
  REQUIRE(plant.wait(20.0));
  INFO("plant: " << plant.out() << plant.err() << "\nfault: " << run.fault.message());
  CHECK(plant.exit_code() == 0);
  REQUIRE_FALSE(run.faulted);
  auto sim = config::make_sim_backend(config);
  const auto ref = test::run_segment(config, *sim, profile);
  std::vector<double> y_ref, y_can, r;
  for (std::size_t i = 0; i < ref.samples.size() && i < run.samples.size(); ++i) {
    y_ref.push_back(ref.samples[i].pitch_rad * kDeg);
    y_can.push_back(run.samples[i].pitch_rad * kDeg);
    r.push_back(ref.samples[i].reference_rad * kDeg);
  }
  REQUIRE(run.samples.size() == ref.samples.size());
  const double a = eval::mean_abs_error(y_ref, r);
  const double b = eval::mean_abs_error(y_can, r);
  std::printf(
      "80-s profile, LQI, aero2-plant process over a socketpair: sim %.4f°, CAN %.4f°, |difference| %.5f°\n",
      a, b, std::abs(a - b));
  CHECK(std::abs(a - b) <= 0.2);
  // One command per tick (40001) and deactivate()'s 0 V, amplifiers off.
  CHECK_THAT(plant.out(), Catch::Contains("40002 commands"));
}

TEST_CASE("aero2-plant (lockstep) serves controllers one after another at a named socket, resetting for each",
          "[can][process]") {
  std::string why;
  if (!have(kPlant, why)) {
    WARN("skipped: " << why);
    return;
  }
  TempDir tmp;
  const std::string sock = (tmp.path / "plant.sock").string();
  const fs::path cfg = tmp.write("serve.yaml", can_yaml({{"timing", "  timing: lockstep"}}));
  Child plant({kPlant.string(), "--config", cfg.string(), "--seqpacket", sock}, tmp.path / "plant.out",
              tmp.path / "plant.err");
  auto config = test::can_test_config();
  config.can.link.kind = CanLinkKind::seqpacket;
  config.can.link.seqpacket_path = sock;
  const auto profile = rt::ReferenceProfile::step(20.0 / kDeg, 1.0, 3.0);
  auto sim = config::make_sim_backend(config);
  const auto ref = test::run_segment(config, *sim, profile);
  for (int session = 1; session <= 2; ++session) {
    CanBackend backend(config.can, config.loop.base_period_s);  // connects (retrying until the plant listens)
    const auto run = test::run_segment(config, backend, profile);
    INFO("session " << session << ": " << run.fault.message() << plant.err());
    REQUIRE_FALSE(run.faulted);
    REQUIRE(run.samples.size() == ref.samples.size());
    double max_diff = 0.0;
    for (std::size_t k = 0; k < ref.samples.size(); ++k) {
      max_diff = std::max(max_diff, std::abs(run.samples[k].pitch_rad - ref.samples[k].pitch_rad) * kDeg);
    }
    // The second session starts from rest again (the boot-up reset), so both follow the sim backend within
    // an encoder count or two (1 mV command resolution).
    CHECK(max_diff <= 2.0 * 360.0 / config.sim.plant.encoder_counts_per_rev + 1e-9);
  }
  plant.kill(SIGTERM);
  REQUIRE(plant.wait(10.0));
  CHECK(plant.exit_code() == 0);
  CHECK_THAT(plant.out(), Catch::Contains("2 sessions"));
}

TEST_CASE(
    "Killing aero2-plant (named seqpacket socket) makes aero2d reach the safe state in <= 10 ticks and latch "
    "the fault naming the cause",
    "[can][process][acceptance]") {
  std::string why;
  if (!have(kPlant, why) || !have(kDaemon, why)) {
    WARN("skipped: " << why);
    return;
  }
  TempDir tmp;
  const std::string sock = (tmp.path / "plant.sock").string();
  kill_plant_and_check(tmp, {"--seqpacket", sock},
                       {{"link", "  link: seqpacket\n  seqpacket_path: " + sock},
                        {"connect_timeout_ms", "  connect_timeout_ms: 10000"}});
}

TEST_CASE("A hung aero2-plant (SIGSTOP, link open) trips aero2d after lost_plant_ticks ticks",
          "[can][process]") {
  std::string why;
  if (!have(kPlant, why) || !have(kDaemon, why)) {
    WARN("skipped: " << why);
    return;
  }
  TempDir tmp;
  const std::string sock = (tmp.path / "plant.sock").string();
  const KillResult r = kill_plant_and_check(tmp, {"--seqpacket", sock},
                                            {{"link", "  link: seqpacket\n  seqpacket_path: " + sock},
                                             {"connect_timeout_ms", "  connect_timeout_ms: 10000"}},
                                            SIGSTOP);
  if (r.cause.find("no plant heartbeat") != std::string::npos) {
    // The daemon itself was descheduled for longer than heartbeat_timeout right after the stop: the
    // heartbeat check fired first. Still a lost-plant trip within the bound.
    WARN("tripped on the heartbeat timeout: " << r.cause);
  } else {
    CHECK_THAT(r.cause, Catch::Contains("no measurement"));
    CHECK(r.ticks == 5);  // lost_plant_ticks in configs/can.yaml
  }
}

TEST_CASE("Killing aero2-plant on vcan0 makes aero2d trip in <= 10 ticks (skipped without vcan0)",
          "[can][process][vcan]") {
  std::string why;
  if (!test::vcan_usable("vcan0", why) || !have(kPlant, why) || !have(kDaemon, why)) {
    WARN("skipped: " << why);
    return;
  }
  TempDir tmp;
  kill_plant_and_check(tmp, {"--can", "vcan0"}, {{"connect_timeout_ms", "  connect_timeout_ms: 10000"}});
}

TEST_CASE("Selecting the can backend on a kernel without CAN fails at start-up with one line",
          "[can][process][acceptance]") {
  std::string why;
  if (!have(kDaemon, why) || !have(kPlant, why)) {
    WARN("skipped: " << why);
    return;
  }
  TempDir tmp;
  // An interface that does not exist: without kernel CAN the socket() step fails first ("no CAN support"),
  // with it the lookup fails ("no interface named"). Either way: one line, the interface, the fix.
  const fs::path cfg = tmp.write("nocan.yaml", can_yaml({{"interface", "  interface: aero2nocan0"}}));
  Child daemon({kDaemon.string(), "--config", cfg.string(), "--control-socket",
                (tmp.path / "d.sock").string(), "--duration", "5"},
               tmp.path / "d.out", tmp.path / "d.err");
  REQUIRE(daemon.wait(20.0));
  const std::string err = daemon.err();
  INFO("aero2d stderr: " << err);
  CHECK(daemon.exit_code() != 0);
  const bool kernel_has_can =
      test::vcan_usable("vcan0", why) || why.find("no kernel CAN") == std::string::npos;
  std::string line;
  for (std::istringstream in(err); std::getline(in, line);) {
    if (line.find("can:") != std::string::npos) break;
  }
  std::printf("aero2d, backend: can on this kernel: exit %d: %s\n", daemon.exit_code(), line.c_str());
  if (kernel_has_can) {
    CHECK_THAT(line,
               Catch::Contains("no interface named 'aero2nocan0'") && Catch::Contains("ip link add dev"));
  } else {
    CHECK_THAT(line, Catch::Contains("aero2nocan0") && Catch::Contains("no CAN support") &&
                         Catch::Contains("modprobe can can_raw vcan"));
  }
  // The plant node says the same in one line and exits 1.
  Child plant({kPlant.string(), "--config", cfg.string(), "--can", "aero2nocan0"}, tmp.path / "p.out",
              tmp.path / "p.err");
  REQUIRE(plant.wait(10.0));
  CHECK(plant.exit_code() == 1);
  CHECK(count_lines(plant.err()) == 1);
  CHECK_THAT(plant.err(), Catch::Contains("aero2nocan0"));
}

TEST_CASE("80-s LQI protocol over vcan0 matches the sim backend (skipped without vcan0)", "[can][vcan]") {
  std::string why;
  if (!test::vcan_usable("vcan0", why)) {
    WARN("skipped: " << why);
    return;
  }
  auto config = test::can_test_config();
  const auto ids_plant = sim::CanPlantNode::accepted_ids(config.can.map);
  test::PlantThread plant(config.can, config.sim.plant, SocketCanLink::open("vcan0", ids_plant));
  config.can.link.kind = CanLinkKind::socketcan;
  config.can.link.interface = "vcan0";
  CanBackend backend(config.can, config.loop.base_period_s);
  const auto profile = rt::ReferenceProfile::paper_80s();
  const auto run = test::run_segment(config, backend, profile);
  plant.stop();
  INFO(run.fault.message());
  REQUIRE_FALSE(run.faulted);
  auto sim = config::make_sim_backend(config);
  const auto ref = test::run_segment(config, *sim, profile);
  std::vector<double> y_ref, y_can, r;
  for (std::size_t i = 0; i < ref.samples.size(); ++i) {
    y_ref.push_back(ref.samples[i].pitch_rad * kDeg);
    y_can.push_back(run.samples[i].pitch_rad * kDeg);
    r.push_back(ref.samples[i].reference_rad * kDeg);
  }
  const double a = eval::mean_abs_error(y_ref, r);
  const double b = eval::mean_abs_error(y_can, r);
  std::printf("80-s profile over vcan0: sim %.4f°, CAN %.4f°\n", a, b);
  CHECK(std::abs(a - b) <= 0.2);
}
