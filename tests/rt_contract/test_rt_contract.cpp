// The real-time contract as a test (issue 26 item 3; docs/architecture.md, "Real-time rules"): after
// activation the RT thread makes no heap allocation, no heap release and no lock operation — for every
// registered controller, the loop core with its safety filter, each backend's read and write (sim; aero2 on
// the emulated libhil; CAN over a socketpair) and the hand-offs the daemon makes every tick (the runner's
// seqlock, the telemetry and recording queues) — counted by the hooks of rt_watch.hpp on the RT thread only
// (the MPC's solver thread, the external controller's socket thread, the telemetry sender and the recorder
// run meanwhile, unwatched). The last cases break the contract on purpose and check that the same check
// counts it and names the function.
#include <netinet/in.h>
#include <semaphore.h>
#include <sys/socket.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <catch2/catch.hpp>
#include <chrono>
#include <condition_variable>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <fstream>
#include <functional>
#include <limits>
#include <mutex>
#include <numbers>
#include <optional>
#include <shared_mutex>
#include <sstream>
#include <string>
#include <thread>

#include "aero2/controllers/preview_tracking_controller.hpp"
#include "aero2/daemon/observed_backend.hpp"
#include "aero2/daemon/sample_recorder.hpp"
#include "aero2/daemon/telemetry_sender.hpp"
#include "aero2/hal/can_backend.hpp"
#include "aero2/rt/control_loop.hpp"
#include "aero2/rt/realtime_reference.hpp"
#include "aero2/rt/realtime_runner.hpp"
#include "aero2/system/controller_registry.hpp"
#include "aero2/system/system_config.hpp"
#include "emulated_hil/hil_test_support.hpp"
#include "rt_watch.hpp"
#include "syscall_watch.hpp"
#include "test_can_harness.hpp"

// Not in an anonymous namespace: the report names functions through the dynamic symbol table (-rdynamic),
// which holds external symbols only.
namespace aero2::rt_contract {

using rtwatch::Op;

constexpr std::uint64_t kTicks = 10'000;
constexpr double kDeg = std::numbers::pi / 180.0;
// Ticks follow each other at this wall period (a busy wait on CLOCK_MONOTONIC, which the vDSO reads without a
// system call): 20 times the loop's speed, so that the MPC's solver thread and the external controller's
// process answer some of the requests and the paths that apply an answer run too, not only the fallbacks.
constexpr auto kPace = std::chrono::microseconds(100);

// 20 s of set-points 2 s apart, up to ±30°: every controller moves, brakes and settles several times, and
// the fast ones reach the safety filter's envelope.
rt::ReferenceProfile contract_profile() {
  std::vector<rt::ReferenceSegment> segments;
  for (double deg : {0.0, 20.0, -20.0, 30.0, -30.0, 10.0, -10.0, 0.0, 15.0, 0.0})
    segments.push_back({2.0, deg * kDeg});
  return rt::ReferenceProfile("rt_contract", std::move(segments));
}

std::string read_text(const std::filesystem::path& path) {
  std::ifstream in(path);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

// configs/sim.yaml — every controller it configures — with the external controller of
// configs/sim-external.yaml (the Python PD) added on a socket of this process's own.
config::SystemConfig contract_config(const std::filesystem::path& socket) {
  const std::filesystem::path file = AERO2_SOURCE_DIR "/configs/sim.yaml";
  std::string text = read_text(file);
  const std::string key = "\ncontrollers:\n";
  const auto at = text.find(key);
  REQUIRE(at != std::string::npos);
  std::string sections = "  external:\n    socket: " + socket.string() +
                         "\n    period_ms: 10\n    deadline_fraction: 0.5\n    on_miss: lqi\n"
                         "    command: [python3, " AERO2_SOURCE_DIR
                         "/examples/external/pd.py, --kp, \"200\", --kd, \"60\"]\n";
  // A registered controller that sim.yaml does not configure and whose every key has a default (an example
  // controller, configured by its section alone) gets an empty section: every registered controller runs.
  const auto plain = config::load_system_config(file);
  for (const auto& p : config::registered_controllers()) {
    const bool required_key = std::any_of(p.schema.begin(), p.schema.end(), [](const ctl::SchemaKey& k) {
      return k.default_value.rfind("—", 0) == 0;
    });
    if (p.name != "external" && !required_key && p.section_path() == "controllers." + p.name &&
        !config::controller_configured(plain, p.name))
      sections += "  " + p.name + ": {}\n";
  }
  text.insert(at + key.size(), sections);
  return config::load_system_config_string(text, file);
}

// What the daemon hands every tick's record to (RealtimeRunner::run_tick and PlantService::on_tick): the
// runner's seqlock (status), the telemetry sender's queue and the recorder's queue, each consumer on its own
// thread as in aero2d. Telemetry goes to a UDP socket of the test that nobody reads: a full socket buffer is
// the sender's business (counted drops), never the RT thread's.
class Handoffs {
 public:
  Handoffs(const config::SystemConfig& config, const std::vector<std::string>& names)
      : receiver_(bound_udp_socket()),
        telemetry_(telemetry_params(receiver_), names),
        recorder_(daemon::RecordParams{}, names, config.loop.base_period_s) {
    telemetry_.start();
    recorder_.start();
  }
  ~Handoffs() {
    if (receiver_ >= 0) ::close(receiver_);  // the members' destructors stop their threads
  }
  Handoffs(const Handoffs&) = delete;
  Handoffs& operator=(const Handoffs&) = delete;

  // RT thread.
  void hand_off(const rt::TickRecord& record, bool amplifiers) noexcept {
    latest_.publish(record);
    telemetry_.offer(record, amplifiers);
    recorder_.offer(record);
  }
  void stop() {
    telemetry_.stop();
    recorder_.stop();
  }
  daemon::TelemetrySender::Counters telemetry() const { return telemetry_.counters(); }
  std::uint64_t published() const { return latest_.version(); }

 private:
  static int bound_udp_socket() {
    const int fd = ::socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0);
    REQUIRE(fd >= 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    REQUIRE(::bind(fd, reinterpret_cast<const sockaddr*>(&a), sizeof a) == 0);
    return fd;
  }
  static daemon::TelemetryParams telemetry_params(int fd) {
    sockaddr_in a{};
    socklen_t len = sizeof a;
    REQUIRE(::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len) == 0);
    daemon::TelemetryParams p;
    p.port = ntohs(a.sin_port);
    return p;
  }

  int receiver_;
  daemon::TelemetrySender telemetry_;
  daemon::SampleRecorder recorder_;
  base::SeqlockCell<rt::TickRecord> latest_;
};

// Keeps a value alive against the optimiser (an allocation whose result is unused may be elided).
template <class T>
T* escaped(T* p) {
  __asm__ __volatile__("" : : "r"(p) : "memory");
  return p;
}

struct TickRun {
  rtwatch::Report report;
  hal::FaultCode fault_code = hal::FaultCode::none;
  syswatch::Counts syscalls;
  std::string syscalls_unwatched;  // why the system calls were not counted ("" when they were)
  std::uint64_t ticks = 0;
  bool faulted = false;
  std::string fault;
};

// Runs body on a new thread whose system calls the kernel hands to `supervisor` (the filter stays on that
// thread and the threads it creates), and joins it. Without seccomp's user notification (an old kernel, a
// container that forbids seccomp()) body runs unfiltered and `why` says so.
void on_filtered_thread(syswatch::Supervisor& supervisor, std::string& why,
                        const std::function<void()>& body) {
  std::exception_ptr error;
  std::thread thread([&] {
    try {
      supervisor.install();
    } catch (const std::exception& e) {
      why = e.what();
    }
    // glibc attaches a thread to a malloc arena at its first allocation, creating one with mmap, mprotect
    // and munmap — once per thread, not per tick. Done here, before the watch: without it the emulated
    // libhil's first allocation (its own, exempt) made those three system calls in the first tick.
    std::free(escaped(std::malloc(1)));
    try {
      body();
    } catch (...) {
      error = std::current_exception();
    }
  });
  thread.join();
  if (error) std::rethrow_exception(error);
}

// Arms the loop and runs `ticks` ticks on a thread of its own — the RT thread of this test — watched from the
// first tick (the arming tick, reset() included) to the last, each followed by the daemon's hand-offs. The
// last tick is a fault tick (an operator's stop, requested as aero2d does on SIGTERM): the fault path —
// 0 V, the backend's deactivate(), the cause written — runs on the RT thread too. The backend is configured
// and active.
TickRun watched_ticks(rt::ControlLoop& loop, hal::Backend& backend, rt::ReferencePlayer& reference,
                      Handoffs& handoffs, std::uint64_t ticks) {
  using Clock = std::chrono::steady_clock;
  TickRun run;
  // What aero2d's sinks are told about the amplifiers (its backends are ObservedBackends).
  const auto* observed = dynamic_cast<const daemon::ObservedBackend*>(&backend);
  syswatch::Supervisor supervisor;
  on_filtered_thread(supervisor, run.syscalls_unwatched, [&] {
    loop.request_arm(true);
    auto next = Clock::now();
    supervisor.start();
    rtwatch::start();
    for (std::uint64_t k = 0; k < ticks; ++k) {
      while (Clock::now() < next) {
      }
      next += kPace;
      if (k + 1 == ticks) loop.request_fault(hal::FaultCode::requested);
      const rt::LoopState state = loop.tick(k, reference.reference_at(k));
      rt::TickRecord record;
      record.sample = loop.last();
      record.seq = k;
      record.final = state == rt::LoopState::faulted;
      handoffs.hand_off(record, observed == nullptr || observed->amplifiers_enabled());
      ++run.ticks;
      if (state == rt::LoopState::faulted) {
        run.faulted = true;
        break;
      }
    }
    run.report = rtwatch::stop();
    run.syscalls = supervisor.stop();
  });
  if (run.faulted) {
    run.fault = loop.fault().message();
    run.fault_code = loop.fault().code;
  }
  return run;
}

// A controller set as aero2d builds it (every configured controller, real-time mode: the MPC solves and the
// external controller talks on their own threads), after the external process has connected.
config::ControllerSet daemon_controller_set(const config::SystemConfig& config, const std::string& which) {
  // With the experiments (identify) in the set, as aero2d builds it: they run on the RT thread too.
  auto choice = config::ControllerChoice::named(which);
  choice.experiments = true;
  auto set = config::build_controller_set(config, choice, ctl::ExecutionMode::real_time);
  for (int i = 0; i < 500; ++i) {
    bool waiting = false;
    for (const auto* c : set.slots) waiting = waiting || c->condition().find("waiting") != std::string::npos;
    if (!waiting) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  return set;
}

// kTicks ticks with `slot` in charge (the others tracking), on `inner` wrapped as aero2d wraps every backend,
// with the daemon's hand-offs. after_configure runs between configure() and activate().
TickRun run_contract(const config::SystemConfig& config, config::ControllerSet& set, std::size_t slot,
                     std::unique_ptr<hal::Backend> inner, const std::function<void()>& after_configure = {}) {
  daemon::ObservedBackend backend(std::move(inner));
  rt::ControlLoop loop(config.loop, backend, set.slots, slot);
  rt::ReferencePlayer reference({contract_profile()}, config.loop.base_period_s);
  REQUIRE(reference.request_profile(0));
  Handoffs handoffs(config, set.names);
  backend.configure();
  if (after_configure) after_configure();
  backend.activate();
  TickRun run = watched_ticks(loop, backend, reference, handoffs, kTicks);
  backend.deactivate();
  backend.cleanup();
  handoffs.stop();
  // The hand-offs carried every tick (a check that the watched path is the one that does the work).
  CHECK(handoffs.telemetry().offered == run.ticks);
  CHECK(handoffs.published() >= run.ticks);
  return run;
}

void print_run(const std::string& what, const TickRun& run, const ctl::Controller* c) {
  std::printf("%-44s %5llu ticks: %s; %s", what.c_str(), static_cast<unsigned long long>(run.ticks),
              run.report.summary().c_str(),
              run.syscalls_unwatched.empty()
                  ? run.syscalls.describe().c_str()
                  : ("system calls not watched: " + run.syscalls_unwatched).c_str());
  if (c != nullptr) {
    std::printf("  [fallbacks %llu", static_cast<unsigned long long>(c->fallback_count()));
    const std::string condition = c->condition();
    if (!condition.empty()) std::printf("; %s", condition.c_str());
    std::printf("]");
  }
  std::printf("%s\n", run.report.stacks().c_str());
}

// The real-clock runner's own loop thread is the RT thread: this sink, the runner's only one (as PlantService
// is aero2d's), watches it from the first tick's hand-off to the final tick's — every clock_nanosleep
// wake-up, tick, stats update and seqlock publish in between — and hands each record on as aero2d does.
class WatchingSink final : public rt::TickSink {
 public:
  WatchingSink(Handoffs& handoffs, daemon::ObservedBackend& backend, syswatch::Supervisor& supervisor)
      : handoffs_(handoffs), backend_(backend), supervisor_(supervisor) {}

  void on_tick(const rt::TickRecord& record) noexcept override {
    if (!started_) {
      supervisor_.start();
      rtwatch::start();
      started_ = true;
    }
    handoffs_.hand_off(record, backend_.amplifiers_enabled());
    if (record.sample.controller_slot < ticks_by_slot.size()) ++ticks_by_slot[record.sample.controller_slot];
    ++ticks;
    if (record.final) {
      report = rtwatch::stop();
      syscalls = supervisor_.stop();
      watched = true;
    }
  }

  // Read after the runner's join().
  std::array<std::uint64_t, 16> ticks_by_slot{};
  std::uint64_t ticks = 0;
  rtwatch::Report report;
  syswatch::Counts syscalls;
  bool watched = false;  // the final tick came and ended the watch

 private:
  Handoffs& handoffs_;
  daemon::ObservedBackend& backend_;
  syswatch::Supervisor& supervisor_;
  bool started_ = false;
};

// All kTicks ran, the last one the requested stop's fault tick (no other fault before it).
void check_ran_to_the_stop(const TickRun& run) {
  INFO("fault: " << run.fault);
  CHECK(run.ticks == kTicks);
  CHECK(run.fault_code == hal::FaultCode::requested);
}

// The system calls outside `allowed` (the HAL's own I/O) must be none. Where the kernel could not watch them,
// a warning says why (the allocation and lock counts still hold).
void check_syscalls(const TickRun& run, std::initializer_list<long> allowed) {
  if (!run.syscalls_unwatched.empty()) {
    WARN("system calls on the RT thread not counted: " << run.syscalls_unwatched);
    return;
  }
  INFO("system calls on the RT thread: " << run.syscalls.describe());
  CHECK(run.syscalls.total_except(allowed) == 0);
}

// ---- controllers that break the contract on purpose --------------------------------------------------

// The parts the test's own controllers share: a name, the loop's 2-ms period (one update per tick) and no
// state to reset.
class TestController : public ctl::Controller {
 public:
  explicit TestController(std::string_view name) : name_(name) {}
  std::string_view name() const noexcept override { return name_; }
  double period_s() const noexcept override { return 0.002; }
  void reset(const ctl::ControlInput& /*input*/) noexcept override {}

 private:
  std::string_view name_;
};

// update() builds a string longer than the small-string buffer: one heap allocation and one release per
// update, the kind of slip (a log line, a growing container) the contract test exists to catch.
class AllocatingController final : public TestController {
 public:
  AllocatingController() : TestController("rt_contract_allocating") {}
  ctl::ControlOutput update(const ctl::ControlInput& input) noexcept override;
  std::size_t written = 0;
};

ctl::ControlOutput AllocatingController::update(const ctl::ControlInput& input) noexcept {
  try {
    const std::string line(64, input.pitch_rad > 0.0 ? '+' : '-');
    (void)escaped(line.data());  // the string must exist (GCC may elide an allocation nobody looks at)
    written += line.size();
  } catch (...) {
  }
  return {0.0, ctl::UpdateStatus::ok};
}

// update() takes a mutex: a lock and an unlock per update.
class LockingController final : public TestController {
 public:
  LockingController() : TestController("rt_contract_locking") {}
  ctl::ControlOutput update(const ctl::ControlInput& input) noexcept override;

 private:
  std::mutex mutex_;
  double last_ = 0.0;
};

ctl::ControlOutput LockingController::update(const ctl::ControlInput& input) noexcept {
  const std::lock_guard lock(mutex_);
  last_ = input.pitch_rad;
  return {0.0, ctl::UpdateStatus::ok};
}

// A plug-in that makes a T (which needs nothing from the configuration): no section, configured always.
template <class T>
ctl::ControllerPlugin test_entry(const std::string& name, const std::string& description) {
  ctl::ControllerPlugin e;
  e.name = name;
  e.description = description;
  e.make = [](const ctl::ControllerSettings*, const ctl::LoopFacts&) -> std::unique_ptr<ctl::Controller> {
    return std::make_unique<T>();
  };
  return e;
}

// Registers the two for a scope (one registration line each, as docs/controllers.md adds a controller).
struct DeliberateControllers {
  DeliberateControllers() {
    config::register_controller(test_entry<AllocatingController>(
        "rt_contract_allocating", "allocates in update() (tests/rt_contract)"));
    config::register_controller(test_entry<LockingController>(
        "rt_contract_locking", "locks a mutex in update() (tests/rt_contract)"));
  }
  ~DeliberateControllers() {
    (void)config::unregister_controller("rt_contract_allocating");
    (void)config::unregister_controller("rt_contract_locking");
  }
  DeliberateControllers(const DeliberateControllers&) = delete;
  DeliberateControllers& operator=(const DeliberateControllers&) = delete;
};

// ---- faults injected into one tick -------------------------------------------------------------------

// A backend around another whose read() reports, from read `at` on, what the loop must turn into its safe
// state in that very tick: a pitch beyond the soft limit, or a failed read with its cause written as a
// backend writes it (hal::Fault::set on the RT thread).
class InjectingBackend final : public hal::Backend {
 public:
  enum class Inject : std::uint8_t { pitch_beyond_limit, read_error };
  InjectingBackend(std::unique_ptr<hal::Backend> inner, Inject what, std::uint64_t at)
      : inner_(std::move(inner)), what_(what), at_(at) {}

  std::string_view name() const noexcept override { return "injecting"; }
  bool physical() const noexcept override { return false; }
  void configure() override { inner_->configure(); }
  void activate() override { inner_->activate(); }
  hal::IoStatus read(double now_s, hal::Measurement& out) noexcept override;
  hal::IoStatus write(const hal::Command& command) noexcept override { return inner_->write(command); }
  void deactivate() noexcept override { inner_->deactivate(); }
  void cleanup() noexcept override { inner_->cleanup(); }
  const hal::Fault& fault() const noexcept override { return fault_.active() ? fault_ : inner_->fault(); }
  int pitch_counts_per_rev() const noexcept override { return inner_->pitch_counts_per_rev(); }

 private:
  std::unique_ptr<hal::Backend> inner_;
  Inject what_;
  std::uint64_t at_;
  std::uint64_t reads_ = 0;
  hal::Fault fault_;
};

hal::IoStatus InjectingBackend::read(double now_s, hal::Measurement& out) noexcept {
  const hal::IoStatus status = inner_->read(now_s, out);
  if (reads_++ < at_) return status;
  if (what_ == Inject::pitch_beyond_limit) {
    out.pitch_rad = 1.5;  // 86°, beyond the 60° soft limit
    return status;
  }
  fault_.set(hal::FaultCode::device_error, "injected read error at read %llu",
             static_cast<unsigned long long>(reads_ - 1));
  return hal::IoStatus::fault;
}

// Holds 0 V, and returns a non-finite voltage from update `at` on (period 2 ms: one update per tick).
class NanController final : public TestController {
 public:
  explicit NanController(std::uint64_t at) : TestController("rt_contract_nan"), at_(at) {}
  ctl::ControlOutput update(const ctl::ControlInput& input) noexcept override;

 private:
  std::uint64_t at_;
  std::uint64_t updates_ = 0;
};

ctl::ControlOutput NanController::update(const ctl::ControlInput&) noexcept {
  return {updates_++ < at_ ? 0.0 : std::numeric_limits<double>::quiet_NaN(), ctl::UpdateStatus::ok};
}

std::filesystem::path socket_path(const std::string& tag);

// kTicks ticks with the deliberate controller `name` alone in charge, on the sim backend.
TickRun run_deliberate(const std::string& name) {
  const DeliberateControllers deliberate;
  const auto config = contract_config(socket_path("deliberate"));
  auto set = daemon_controller_set(config, name);
  const TickRun run = run_contract(config, set, 0, config::make_sim_backend(config));
  print_run(name + " (sim backend)", run, set.slots[0]);
  return run;
}

std::filesystem::path socket_path(const std::string& tag) {
  return std::filesystem::temp_directory_path() /
         ("aero2-rt-contract-" + tag + "-" + std::to_string(::getpid()) + ".sock");
}

}  // namespace aero2::rt_contract

using namespace aero2;
using namespace aero2::rt_contract;

TEST_CASE("RT contract: the hooks count each kind of call, on the watched thread only", "[rt_contract]") {
  std::mutex m;
  std::recursive_mutex rm;
  std::timed_mutex tm;
  std::shared_mutex sm;
  std::condition_variable cv;
  sem_t sem;
  REQUIRE(::sem_init(&sem, 0, 0) == 0);
  // Another thread allocates and locks while this one is watched: not counted.
  std::atomic<int> phase{0};
  std::thread other([&] {
    while (phase.load() == 0) {
    }
    for (int i = 0; i < 100; ++i) {
      std::string s(100, 'x');
      (void)escaped(s.data());
      const std::lock_guard lock(m);
    }
    phase.store(2);
  });

  rtwatch::start();
  phase.store(1);
  {
    const std::lock_guard lock(m);  // std::mutex → pthread_mutex_lock/unlock (inline, in this executable)
  }
  { const std::lock_guard lock(rm); }
  if (tm.try_lock_for(std::chrono::milliseconds(1))) tm.unlock();  // pthread_mutex_clocklock in libstdc++
  {
    const std::shared_lock lock(sm);  // pthread_rwlock_rdlock/unlock
  }
  {
    const std::unique_lock lock(sm);  // pthread_rwlock_wrlock/unlock
  }
  cv.notify_one();  // pthread_cond_signal, inside libstdc++.so
  (void)::sem_post(&sem);
  {
    const std::string s(100, 'x');  // operator new from libstdc++.so's std::string
    (void)escaped(s.data());
  }
  void* p = std::malloc(32);
  (void)escaped(p);
  std::free(p);
  char* dup = ::strdup("a string glibc copies with its own malloc call");
  (void)escaped(dup);
  std::free(dup);
  void* q = nullptr;
  REQUIRE(::posix_memalign(&q, 64, 128) == 0);
  (void)escaped(q);
  q = std::realloc(q, 256);
  (void)escaped(q);
  std::free(q);
  auto* aligned = new (std::align_val_t{128}) double[4];
  (void)escaped(aligned);
  ::operator delete[](aligned, std::align_val_t{128});
  while (phase.load() != 2) {
  }
  const rtwatch::Report r = rtwatch::stop();
  other.join();
  (void)::sem_destroy(&sem);

  INFO(r.describe());
  CHECK(r.count(Op::mutex) == 6);
  CHECK(r.count(Op::rwlock) == 4);
  CHECK(r.count(Op::condition) == 1);
  CHECK(r.count(Op::semaphore) == 1);
  // std::string, malloc, strdup (glibc's own call), posix_memalign, realloc, aligned new[].
  CHECK(r.count(Op::allocate) == 6);
  CHECK(r.count(Op::release) == 5);  // std::string, free ×3, aligned delete[] (realloc moved q: not counted)
  CHECK(r.recorded == rtwatch::Report::kEvents);
  // The first counted call is the std::mutex lock, made from this test case.
  CHECK(std::string(r.first[0].call) == "pthread_mutex_lock");
}

TEST_CASE(
    "RT contract: every registered controller, 10,000 ticks on the sim backend with the daemon's hand-offs",
    "[rt_contract]") {
  // AERO2_RT_CONTRACT_DELIBERATE=1 adds the two controllers that break the contract to the registry: the
  // ctest entry rt_contract.fails_on_deliberate_allocation runs this case so and expects it to fail.
  std::optional<DeliberateControllers> deliberate;
  if (const char* d = std::getenv("AERO2_RT_CONTRACT_DELIBERATE"); d != nullptr && *d != '\0')
    deliberate.emplace();

  const auto socket = socket_path("controllers");
  const auto config = contract_config(socket);
  // Every controller of the registry runs here, so that a new one cannot pass unchecked: the test's
  // configuration must configure it.
  const auto registered = config::registered_controllers();
  for (const auto& e : registered) {
    INFO("controller '" << e.name
                        << "' is registered but not configured by the test's configuration "
                           "(tests/rt_contract/test_rt_contract.cpp, contract_config): add its section");
    REQUIRE(config::controller_configured(config, e.name));
  }
  // "all" is the daemon's set; an opt-in controller (plugin.hpp: by name only) runs in a set of its own.
  std::vector<config::ControllerSet> sets;
  sets.push_back(daemon_controller_set(config, "all"));
  std::size_t opt_in = 0;
  for (const auto& e : registered) {
    if (!e.opt_in) continue;
    ++opt_in;
    sets.push_back(daemon_controller_set(config, e.name));
  }
  REQUIRE(sets.front().names.size() + opt_in == registered.size());
  for (auto& set : sets) {
    for (std::size_t slot = 0; slot < set.slots.size(); ++slot) {
      const TickRun run = run_contract(config, set, slot, config::make_sim_backend(config));
      print_run(set.names[slot] + " (sim backend)", run, set.slots[slot]);
      INFO(set.names[slot] << " on the sim backend: " << run.report.describe());
      check_ran_to_the_stop(run);
      CHECK(run.report.total() == 0);
      check_syscalls(run, {});
    }
  }
  std::filesystem::remove(socket);
}

TEST_CASE("RT contract: preview on its plan and past it, 10,000 ticks on the sim backend", "[rt_contract]") {
  // `preview` is opt-in (left out of "all", which the registry case runs): here it runs with the contract
  // profile previewed (planned before activation, not watched), so that the watched ticks follow the plan;
  // then without a plan, where it is `fast`.
  const auto config = contract_config(socket_path("preview"));
  for (const bool with_plan : {true, false}) {
    ctl::PreviewTrackingParams params;
    params.fast = config.section<ctl::FastTrackingParams>("fast");
    auto controller = std::make_unique<ctl::PreviewTrackingController>(params);
    if (with_plan) {
      const rt::ReferenceProfile profile = contract_profile();
      ctl::ReferencePreview preview;
      preview.step_s = config.loop.base_period_s;
      preview.reference_rad.resize(
          static_cast<std::size_t>(std::llround(profile.duration_s() / preview.step_s)) + 1);
      profile.sample(0.0, preview.step_s, preview.reference_rad);
      controller->set_preview(preview);
      REQUIRE(controller->has_plan());
    }
    controller->prepare(ctl::ExecutionMode::real_time);
    config::ControllerSet set;
    set.names.emplace_back("preview");
    set.slots.push_back(controller.get());
    set.controllers.push_back(std::move(controller));
    const TickRun run = run_contract(config, set, 0, config::make_sim_backend(config));
    print_run(with_plan ? "preview on its plan (sim backend)" : "preview without a plan (sim backend)", run,
              set.slots[0]);
    INFO("preview " << (with_plan ? "on its plan" : "without a plan") << ": " << run.report.describe());
    check_ran_to_the_stop(run);
    CHECK(run.report.total() == 0);
    check_syscalls(run, {});
    const auto* p = dynamic_cast<const ctl::PreviewTrackingController*>(set.slots[0]);
    CHECK(p->following_plan() == with_plan);  // the watched ticks were the plan's, to the last one
  }
}

TEST_CASE("RT contract: the selected controller of each shipped simulated configuration, 10,000 ticks",
          "[rt_contract]") {
  // The variants the registry case does not run: NMPC (configs/sim-nmpc.yaml) and the MPC with state
  // constraints on its sparse formulation (configs/sim-mpc-constrained.yaml), and whatever is added later.
  std::vector<std::filesystem::path> files;
  for (const auto& entry : std::filesystem::directory_iterator(AERO2_SOURCE_DIR "/configs")) {
    if (entry.path().extension() == ".yaml") files.push_back(entry.path());
  }
  std::sort(files.begin(), files.end());
  std::size_t ran = 0;
  for (const auto& file : files) {
    const auto config = config::load_system_config(file);
    // Physical backends are the cases below; a one-instance controller (external: a fixed socket path the
    // examples' tests share) runs in the registry case on a socket of its own.
    if (config.backend != "sim" || config::controller_one_instance(config.controller)) continue;
    auto set = daemon_controller_set(config, config.controller);
    const TickRun run = run_contract(config, set, 0, config::make_sim_backend(config));
    print_run(file.filename().string() + ": " + config.controller, run, set.slots[0]);
    INFO(file.filename().string() << ": " << config.controller << ": " << run.report.describe());
    check_ran_to_the_stop(run);
    CHECK(run.report.total() == 0);
    check_syscalls(run, {});
    ++ran;
  }
  CHECK(ran >= 3);  // sim.yaml, sim-nmpc.yaml, sim-mpc-constrained.yaml
}

TEST_CASE("RT contract: the aero2 backend on the emulated libhil, 10,000 ticks", "[rt_contract][aero2]") {
  hil_test::TempDir dir("rt_contract");
  const auto file = hil_test::write_file(dir / "bench.yaml", hil_test::bench_yaml("aero2"));
  const hil_test::ScopedEnv env({{"AERO2_HIL_EMU_CONFIG", file.string()}});
  const auto config = config::load_system_config(file);
  auto set = daemon_controller_set(config, "all");
  const std::size_t slot = set.slot_of(config.controller).value();
  // configure() dlopen()s the emulated libhil: what happens inside it is the HAL's own I/O (Quanser's
  // library on the bench), which the contract allows; it is counted apart.
  const TickRun run = run_contract(config, set, slot, config::make_backend(config),
                                   [] { rtwatch::exempt_library("libhil_emulated.so"); });
  rtwatch::clear_exemptions();
  print_run(config.controller + " (aero2 backend, emulated libhil)", run, set.slots[slot]);
  INFO(run.report.describe());
  check_ran_to_the_stop(run);
  CHECK(run.report.total() == 0);
  check_syscalls(run, {});
  // The emulator locks its own mutex in every HIL call: seen, and counted as the I/O library's.
  CHECK(run.report.exempt_count(Op::mutex) > 0);
}

TEST_CASE("RT contract: the CAN backend over the socketpair link, 10,000 ticks", "[rt_contract][can]") {
  const auto config = test::can_test_config();
  auto set = daemon_controller_set(config, "all");
  const std::size_t slot = set.slot_of(config.controller).value();
  const auto fds = hal::make_seqpacket_pair();
  test::PlantThread plant(config.can, config.sim.plant,
                          hal::SeqpacketLink::adopt(fds[1], sim::CanPlantNode::accepted_ids(config.can.map)));
  auto backend = std::make_unique<hal::CanBackend>(
      config.can, config.loop.base_period_s,
      hal::SeqpacketLink::adopt(fds[0],
                                {hal::wire_id(config.can.map, config.can.map.ids.measurement),
                                 hal::wire_id(config.can.map, config.can.map.ids.plant_heartbeat)},
                                "socketpair"));
  const TickRun run = run_contract(config, set, slot, std::move(backend));
  plant.stop();
  print_run(config.controller + " (CAN backend, socketpair, lockstep)", run, set.slots[slot]);
  INFO(run.report.describe());
  check_ran_to_the_stop(run);
  CHECK(run.report.total() == 0);
  // The link's own I/O (can/src/can_link.cpp: send, recvmsg, poll for the lockstep answer) and nothing else.
  check_syscalls(run, {SYS_sendto, SYS_recvmsg, SYS_poll});
}

TEST_CASE("RT contract: a controller that allocates in update() is counted and named", "[rt_contract]") {
  const TickRun run = run_deliberate("rt_contract_allocating");
  // One update per tick but the last (the stop's fault tick runs no controller), one allocation and one
  // release per update: exactly, and nothing else.
  CHECK(run.report.count(Op::allocate) == kTicks - 1);
  CHECK(run.report.count(Op::release) == kTicks - 1);
  CHECK(run.report.count(Op::mutex) == 0);
  const std::string where = run.report.describe();
  CHECK(where.find("9999 heap allocations") != std::string::npos);
  CHECK(where.find("aero2::rt_contract::AllocatingController::update") != std::string::npos);
  CHECK(where.find("aero2::rt::ControlLoop::tick") != std::string::npos);
}

TEST_CASE("RT contract: a controller that locks a mutex in update() is counted and named", "[rt_contract]") {
  const TickRun run = run_deliberate("rt_contract_locking");
  CHECK(run.report.count(Op::mutex) == 2 * (kTicks - 1));  // lock and unlock in every update
  CHECK(run.report.count(Op::allocate) == 0);
  const std::string where = run.report.describe();
  CHECK(where.find("19998 mutex operations") != std::string::npos);
  CHECK(where.find("aero2::rt_contract::LockingController::update") != std::string::npos);
}

TEST_CASE("RT contract: the real-clock runner with the daemon's hand-offs, each controller selected in turn",
          "[rt_contract][realtime]") {
  const auto socket = socket_path("realtime");
  const auto config = contract_config(socket);
  auto set = daemon_controller_set(config, "all");
  daemon::ObservedBackend backend(config::make_sim_backend(config));
  rt::ControlLoop loop(config.loop, backend, set.slots, 0);
  rt::ReferencePlayer reference({contract_profile()}, config.loop.base_period_s);
  REQUIRE(reference.request_profile(0));
  Handoffs handoffs(config, set.names);
  syswatch::Supervisor supervisor;  // outlives the loop thread, which inherits the filter
  WatchingSink sink(handoffs, backend, supervisor);
  rt::TickSink* sinks[] = {&sink};
  // SCHED_OTHER and no memory locking: this checks what the loop thread calls, not its latency (the test
  // machine is shared); the set-up's refusals are strings built before the first tick.
  rt::RealtimeParams params;
  params.priority = 0;
  params.lock_memory = false;
  params.hold_dma_latency = false;
  backend.configure();
  backend.activate();
  loop.request_arm(true);
  rt::RealtimeRunner runner(loop, reference, params, sinks);
  // Started from a filtered thread: the loop thread it creates inherits the filter.
  std::string unwatched;
  on_filtered_thread(supervisor, unwatched, [&] { (void)runner.start(); });
  // 250 ticks (0.5 s) with each controller in charge; a select is refused while the beam turns fast
  // (LoopConfig::switch_max_rate_rad_s), so it is asked again until it is taken.
  constexpr std::uint64_t kTicksEach = 250;
  for (std::size_t slot = 0; slot < set.slots.size(); ++slot) {
    const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(10);
    while (runner.latest().sample.controller_slot != slot && !runner.finished() &&
           std::chrono::steady_clock::now() < until) {
      loop.request_select(slot);
      std::this_thread::sleep_for(std::chrono::milliseconds(4));
    }
    const std::uint64_t from = runner.heartbeat();
    while (runner.heartbeat() < from + kTicksEach && !runner.finished())
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  runner.request_stop();
  const rt::RunnerExit exit = runner.join();
  backend.deactivate();
  backend.cleanup();
  handoffs.stop();
  std::filesystem::remove(socket);

  std::printf("real-clock runner, %llu ticks, by controller:", static_cast<unsigned long long>(sink.ticks));
  for (std::size_t slot = 0; slot < set.slots.size(); ++slot) {
    std::printf(" %s %llu (fallbacks %llu)", set.names[slot].c_str(),
                static_cast<unsigned long long>(sink.ticks_by_slot[slot]),
                static_cast<unsigned long long>(set.slots[slot]->fallback_count()));
  }
  std::printf("; overruns %llu\n  %s; %s\n", static_cast<unsigned long long>(runner.stats().overruns.load()),
              sink.report.describe().c_str(),
              unwatched.empty() ? sink.syscalls.describe().c_str()
                                : ("system calls not watched: " + unwatched).c_str());
  INFO(sink.report.describe());
  CHECK(exit == rt::RunnerExit::stopped);
  REQUIRE(sink.watched);
  for (std::size_t slot = 0; slot < set.slots.size(); ++slot) {
    INFO(set.names[slot]);
    CHECK(sink.ticks_by_slot[slot] >= kTicksEach);
  }
  CHECK(sink.report.total() == 0);
  // The runner's clock_nanosleep to each period's deadline, and nothing else.
  TickRun as_run;
  as_run.syscalls = sink.syscalls;
  as_run.syscalls_unwatched = unwatched;
  check_syscalls(as_run, {SYS_clock_nanosleep});
}

TEST_CASE("RT contract: the loop's own fault paths, each in a watched tick", "[rt_contract]") {
  const auto config = config::load_system_config(AERO2_SOURCE_DIR "/configs/sim.yaml");
  constexpr std::uint64_t kAt = 100;  // the fault tick
  struct Case {
    const char* what;
    hal::FaultCode code;
  };
  for (const Case c : {Case{"pitch beyond the soft limit", hal::FaultCode::pitch_limit},
                       Case{"backend read error", hal::FaultCode::device_error},
                       Case{"controller's non-finite output", hal::FaultCode::controller_error}}) {
    auto lqi = config::make_controller(config, "lqi");
    lqi->prepare(ctl::ExecutionMode::real_time);
    NanController nan(c.code == hal::FaultCode::controller_error ? kAt
                                                                 : std::numeric_limits<std::uint64_t>::max());
    ctl::Controller* slots[] = {
        c.code == hal::FaultCode::controller_error ? static_cast<ctl::Controller*>(&nan) : lqi.get()};
    const auto inject = c.code == hal::FaultCode::pitch_limit ? InjectingBackend::Inject::pitch_beyond_limit
                                                              : InjectingBackend::Inject::read_error;
    const bool backend_fault = c.code != hal::FaultCode::controller_error;
    InjectingBackend backend(config::make_sim_backend(config), inject,
                             backend_fault ? kAt : std::numeric_limits<std::uint64_t>::max());
    rt::ControlLoop loop(config.loop, backend, slots, 0);
    rt::ReferencePlayer reference({contract_profile()}, config.loop.base_period_s);
    REQUIRE(reference.request_profile(0));
    Handoffs handoffs(config, {"lqi"});
    backend.configure();
    backend.activate();
    const TickRun run = watched_ticks(loop, backend, reference, handoffs, 2 * kAt);
    backend.cleanup();
    handoffs.stop();
    print_run(std::string("fault: ") + c.what, run, nullptr);
    INFO(c.what << ": " << run.fault << "; " << run.report.describe());
    CHECK(run.faulted);
    CHECK(run.fault_code == c.code);
    CHECK(run.ticks == kAt + 1);
    CHECK(run.report.total() == 0);
    check_syscalls(run, {});
  }
}
