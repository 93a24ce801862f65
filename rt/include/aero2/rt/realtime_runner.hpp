// The real-clock runner of the loop core (after cyclictest in rt-tests; docs/daemon.md): one dedicated thread
// with SCHED_FIFO, memory locked, optional CPU affinity and /dev/cpu_dma_latency held at 0, waking with
// clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME) every base period and calling ControlLoop::tick().
//
// Timing: tick k belongs to loop time k·period, and the deadline of tick k is start + k·period. When a tick
// ends after the next deadline the runner skips whole periods (the tick index advances with them, so a
// simulated plant stays in real time) and counts one overrun. Wake-up latency, per-stage compute time and
// overruns are measured in the product (RealtimeStats).
//
// Clocks (`rt.clock`): `real` sleeps on CLOCK_MONOTONIC as above. `hardware` lets the board time the loop
// (hal::SampleClock, Quanser's reader task on the board's clock): each tick starts when the board's next
// sample is in. Its deadline is that sample's arrival, estimated from the earliest arrivals seen (the board's
// phase against CLOCK_MONOTONIC, tracked with a 100 ppm drift allowance), so wake-up latency, overruns
// (a tick that ends after the next sample arrived) and skipped periods mean what they mean for the real
// clock; the skipped periods are the samples the board overwrote (OVERWRITE_ON_OVERFLOW), and the tick index
// advances with them.
//
// Set-up problems (no privilege for SCHED_FIFO, RLIMIT_MEMLOCK too low, an unavailable CPU, ...) are
// reported with their cause in RealtimeSetup::problems; with `require` they are fatal (start() throws before
// the first tick), otherwise the runner runs degraded and says so.
//
// start(), join() and the destructor are not real-time safe. request_stop(), latest(), stats() and
// heartbeat() may be called from any thread at any time and never block the RT thread.
#pragma once

#include <pthread.h>

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <limits>
#include <mutex>
#include <span>
#include <stdexcept>
#include <string>
#include <vector>

#include "aero2/base/seqlock_cell.hpp"
#include "aero2/hal/sample_clock.hpp"
#include "aero2/rt/control_loop.hpp"
#include "aero2/rt/realtime_reference.hpp"
#include "aero2/rt/realtime_stats.hpp"

namespace aero2::rt {

// What paces the loop.
enum class LoopClock : std::uint8_t {
  real,      // CLOCK_MONOTONIC, clock_nanosleep to absolute deadlines
  hardware,  // the board's sample clock (hal::SampleClock)
};

struct RealtimeParams {
  LoopClock clock = LoopClock::real;
  int priority = 80;             // SCHED_FIFO priority 1..99; 0 runs the loop under SCHED_OTHER (degraded)
  int cpu = -1;                  // pin the loop thread to this CPU; -1: no affinity
  bool require = false;          // a set-up problem is fatal instead of a degraded run
  bool lock_memory = true;       // mlockall(MCL_CURRENT | MCL_FUTURE)
  bool hold_dma_latency = true;  // hold /dev/cpu_dma_latency at 0 µs where it exists
  std::size_t stack_bytes = std::size_t{512} * 1024;  // loop thread stack, prefaulted
};

// What the real-time set-up achieved, and why not where it did not.
struct RealtimeSetup {
  bool sched_fifo = false;
  int priority = 0;
  bool memory_locked = false;
  bool affinity = false;
  int cpu = -1;
  bool dma_latency_present = false;
  bool dma_latency_held = false;
  std::vector<std::string> problems;  // one line each, naming the cause and the fix

  bool degraded() const noexcept { return !problems.empty(); }
};

class RealtimeSetupError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// One executed tick, as handed to the sinks (telemetry, recording) and published for status.
struct TickRecord {
  Sample sample;
  std::uint64_t seq = 0;  // executed ticks before this one: consecutive, unlike sample.tick after skips
  float wakeup_latency_us = 0.0F;
  float tick_us = 0.0F;        // wake-up to the end of the loop work
  std::uint64_t overruns = 0;  // so far
  bool final = false;          // the last tick: the stop tick (0 V commanded) or the fault tick
};

// Called on the RT thread after each tick: must be real-time safe (typically a base::SpscQueue::try_push).
class TickSink {
 public:
  virtual void on_tick(const TickRecord& record) noexcept = 0;

 protected:
  ~TickSink() = default;
};

enum class RunnerExit : std::uint8_t {
  running,
  stopped,   // request_stop(): the stop tick commanded 0 V
  duration,  // the stop tick was reached: 0 V commanded
  faulted,   // the loop entered its safe state (0 V, backend deactivated)
  aborted,   // set-up was fatal (require) or the runner was destroyed before start: no tick ran
};

const char* to_string(RunnerExit e) noexcept;

class RealtimeRunner {
 public:
  static constexpr std::uint64_t kNoStopTick = std::numeric_limits<std::uint64_t>::max();

  // stop_tick: the tick index at which the runner disarms (0 V) and exits by itself (kNoStopTick: never).
  RealtimeRunner(ControlLoop& loop, ReferencePlayer& reference, const RealtimeParams& params,
                 std::span<TickSink* const> sinks, std::uint64_t stop_tick = kNoStopTick);
  ~RealtimeRunner();
  RealtimeRunner(const RealtimeRunner&) = delete;
  RealtimeRunner& operator=(const RealtimeRunner&) = delete;

  // The board that paces the loop when params.clock is hardware (must outlive the runner). Before start().
  void use_sample_clock(hal::SampleClock& clock) noexcept { sample_clock_ = &clock; }

  // Locks memory, opens /dev/cpu_dma_latency, starts the loop thread and waits for its set-up. With the
  // hardware clock it first prepares the board's reader task (hal::Error on failure; RealtimeSetupError when
  // no sample clock was given). Throws
  // RealtimeSetupError when params.require and a problem occurred (no tick has run, the thread is joined),
  // std::system_error when the thread cannot be created. Call once.
  const RealtimeSetup& start();
  const RealtimeSetup& setup() const noexcept { return setup_; }

  // Any thread, async-signal-safe: the next tick is the stop tick (disarm → 0 V), then the thread exits.
  void request_stop() noexcept { stop_requested_.store(true, std::memory_order_release); }
  // True once the loop thread has left its loop (after its final tick).
  bool finished() const noexcept { return finished_.load(std::memory_order_acquire); }
  // An eventfd that becomes readable when the loop thread finishes (for poll()); -1 before start().
  int finished_fd() const noexcept { return finished_fd_; }
  // Waits for the loop thread; returns why it ended. Not real-time safe.
  RunnerExit join();
  RunnerExit exit_reason() const noexcept { return exit_.load(std::memory_order_acquire); }

  // Executed ticks so far: advances every period while the loop is alive.
  std::uint64_t heartbeat() const noexcept { return stats_.ticks.load(std::memory_order_acquire); }
  TickRecord latest() const noexcept { return latest_.read(); }
  const RealtimeStats& stats() const noexcept { return stats_; }
  double period_s() const noexcept { return period_s_; }

 private:
  static void* thread_entry(void* self);
  void thread_main() noexcept;
  void thread_setup() noexcept;  // affinity and scheduling, on the loop thread itself
  void run_loop() noexcept;
  void run_loop_hardware() noexcept;
  // One tick of loop index k (both clocks): the loop's work, stats, sinks. True when the runner must exit.
  bool run_tick(std::uint64_t k, std::uint64_t seq, std::int64_t woke, std::int64_t latency,
                std::uint64_t overruns) noexcept;

  ControlLoop& loop_;
  ReferencePlayer& reference_;
  RealtimeParams params_;
  std::vector<TickSink*> sinks_;
  std::uint64_t stop_tick_;
  hal::SampleClock* sample_clock_ = nullptr;
  double period_s_;
  std::int64_t period_ns_;

  RealtimeSetup setup_;
  RealtimeStats stats_;
  base::SeqlockCell<TickRecord> latest_;

  pthread_t thread_{};
  bool thread_started_ = false;
  bool joined_ = false;
  int dma_latency_fd_ = -1;
  int finished_fd_ = -1;

  // Start handshake (before the first tick only; the loop itself never locks).
  std::mutex start_mutex_;
  std::condition_variable start_cv_;
  bool setup_done_ = false;
  int start_decision_ = 0;  // 0 pending, 1 run, -1 abort

  std::atomic<bool> stop_requested_{false};
  std::atomic<bool> finished_{false};
  std::atomic<RunnerExit> exit_{RunnerExit::running};
};

}  // namespace aero2::rt
