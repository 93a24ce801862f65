#include "aero2/rt/realtime_runner.hpp"

#include <fcntl.h>
#include <sys/eventfd.h>
#include <time.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <string>
#include <system_error>

#include "aero2/base/rt_thread.hpp"

namespace aero2::rt {

namespace {

constexpr std::int64_t kNsPerS = 1'000'000'000;
std::int64_t monotonic_ns() noexcept {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);  // vDSO: no syscall
  return static_cast<std::int64_t>(ts.tv_sec) * kNsPerS + ts.tv_nsec;
}

timespec to_timespec(std::int64_t ns) noexcept {
  timespec ts{};
  ts.tv_sec = static_cast<time_t>(ns / kNsPerS);
  ts.tv_nsec = static_cast<long>(ns % kNsPerS);
  return ts;
}

// Touches the loop thread's stack so that its pages are resident (and locked) before the first tick.
__attribute__((noinline)) void prefault_stack(std::size_t bytes) noexcept {
  constexpr std::size_t kChunk = 4096;
  volatile unsigned char page[kChunk];
  for (std::size_t i = 0; i < kChunk; i += 64) page[i] = 0;
  __asm__ __volatile__("" : : "r"(&page[0]) : "memory");  // keeps the frame: the touch is the point
  if (bytes > kChunk) prefault_stack(bytes - kChunk);
}

}  // namespace

const char* to_string(RunnerExit e) noexcept {
  switch (e) {
    case RunnerExit::running:
      return "running";
    case RunnerExit::stopped:
      return "stopped";
    case RunnerExit::duration:
      return "duration";
    case RunnerExit::faulted:
      return "faulted";
    case RunnerExit::aborted:
      return "aborted";
  }
  return "unknown";
}

RealtimeRunner::RealtimeRunner(ControlLoop& loop, ReferencePlayer& reference, const RealtimeParams& params,
                               std::span<TickSink* const> sinks, std::uint64_t stop_tick)
    : loop_(loop),
      reference_(reference),
      params_(params),
      sinks_(sinks.begin(), sinks.end()),
      stop_tick_(stop_tick),
      period_s_(loop.config().base_period_s),
      period_ns_(static_cast<std::int64_t>(std::llround(loop.config().base_period_s * 1e9))) {
  if (period_ns_ <= 0) throw std::invalid_argument("RealtimeRunner: base period must be > 0");
}

RealtimeRunner::~RealtimeRunner() {
  request_stop();
  if (thread_started_ && !joined_) {
    {
      std::lock_guard lock(start_mutex_);
      if (start_decision_ == 0) start_decision_ = -1;
    }
    start_cv_.notify_all();
    join();
  }
  if (dma_latency_fd_ >= 0) ::close(dma_latency_fd_);  // releases the latency request
  if (finished_fd_ >= 0) ::close(finished_fd_);
}

const RealtimeSetup& RealtimeRunner::start() {
  if (thread_started_) throw std::logic_error("RealtimeRunner::start() called twice");
  if (params_.clock == LoopClock::hardware) {
    if (sample_clock_ == nullptr)
      throw RealtimeSetupError("rt.clock: hardware needs a backend whose board has a sample clock (aero2)");
    sample_clock_->prepare_sample_clock(period_s_);  // the reader task exists; it starts at the first tick
  }

  if (params_.lock_memory) {
    if (const auto refused = base::lock_all_memory()) {
      setup_.problems.push_back(*refused + "; page faults may now delay the loop");
    } else {
      setup_.memory_locked = true;
    }
  }

  if (params_.hold_dma_latency) {
    dma_latency_fd_ = ::open("/dev/cpu_dma_latency", O_RDWR | O_CLOEXEC);
    if (dma_latency_fd_ >= 0) {
      setup_.dma_latency_present = true;
      const std::int32_t zero = 0;
      if (::write(dma_latency_fd_, &zero, sizeof zero) == static_cast<ssize_t>(sizeof zero)) {
        setup_.dma_latency_held = true;
      } else {
        setup_.problems.push_back(std::string("/dev/cpu_dma_latency: writing 0 failed: ") +
                                  std::strerror(errno));
      }
    } else if (errno != ENOENT) {
      setup_.dma_latency_present = true;
      setup_.problems.push_back(std::string("/dev/cpu_dma_latency cannot be held at 0 (") +
                                std::strerror(errno) +
                                "): deep C-states may add wake-up latency; the unit must not set "
                                "PrivateDevices=yes and the daemon needs write access to the device");
    }
  }

  finished_fd_ = ::eventfd(0, EFD_CLOEXEC | EFD_NONBLOCK);
  if (finished_fd_ < 0) throw std::system_error(errno, std::generic_category(), "eventfd");

  pthread_attr_t attr;
  pthread_attr_init(&attr);
  pthread_attr_setstacksize(&attr, params_.stack_bytes + std::size_t{64} * 1024);
  const int rc = pthread_create(&thread_, &attr, &RealtimeRunner::thread_entry, this);
  pthread_attr_destroy(&attr);
  if (rc != 0) throw std::system_error(rc, std::generic_category(), "pthread_create (loop thread)");
  thread_started_ = true;

  std::unique_lock lock(start_mutex_);
  start_cv_.wait(lock, [this] { return setup_done_; });
  const bool fatal = params_.require && setup_.degraded();
  start_decision_ = fatal ? -1 : 1;
  lock.unlock();
  start_cv_.notify_all();
  if (fatal) {
    join();
    std::string text = "real-time set-up failed and rt.require is true:";
    for (const auto& p : setup_.problems) text += "\n  " + p;
    throw RealtimeSetupError(text);
  }
  return setup_;
}

void* RealtimeRunner::thread_entry(void* self) {
  static_cast<RealtimeRunner*>(self)->thread_main();
  return nullptr;
}

void RealtimeRunner::thread_setup() noexcept {
  // Runs on the loop thread before it is released, so the set-up can still allocate (problem strings).
  try {
    base::name_thread(pthread_self(), "aero2-loop");
    if (params_.cpu >= 0) {
      if (const auto refused = base::pin_to_cpu(pthread_self(), params_.cpu)) {
        setup_.problems.push_back(*refused);
      } else {
        setup_.affinity = true;
        setup_.cpu = params_.cpu;
      }
    }
    if (params_.priority > 0) {
      if (const auto refused = base::set_fifo_priority(pthread_self(), params_.priority)) {
        setup_.problems.push_back(*refused + "; the loop runs under SCHED_OTHER");
      } else {
        setup_.sched_fifo = true;
        setup_.priority = params_.priority;
      }
    } else {
      setup_.problems.push_back("rt.priority is 0: the loop runs under SCHED_OTHER, not real-time");
    }
  } catch (...) {
    setup_.problems.push_back("real-time set-up: out of memory while reporting");
  }
  prefault_stack(params_.stack_bytes / 2);
}

void RealtimeRunner::thread_main() noexcept {
  thread_setup();
  int decision = 0;
  {
    std::unique_lock lock(start_mutex_);
    setup_done_ = true;
    start_cv_.notify_all();
    start_cv_.wait(lock, [this] { return start_decision_ != 0; });
    decision = start_decision_;
  }
  if (decision > 0) {
    if (params_.clock == LoopClock::hardware) {
      run_loop_hardware();
    } else {
      run_loop();
    }
  } else {
    exit_.store(RunnerExit::aborted, std::memory_order_release);
  }
  finished_.store(true, std::memory_order_release);
  const std::uint64_t one = 1;
  (void)!::write(finished_fd_, &one, sizeof one);
}

bool RealtimeRunner::run_tick(std::uint64_t k, std::uint64_t seq, std::int64_t woke, std::int64_t latency,
                              std::uint64_t overruns) noexcept {
  const bool stop = stop_requested_.load(std::memory_order_acquire) || k >= stop_tick_;
  if (stop) loop_.request_arm(false);  // applied within this tick: it commands 0 V
  const double reference = reference_.reference_at(k);
  const LoopState state = loop_.tick(k, reference);

  TickRecord rec;
  rec.sample = loop_.last();
  rec.seq = seq;
  rec.wakeup_latency_us = static_cast<float>(static_cast<double>(latency) * 1e-3);
  rec.overruns = overruns;
  rec.final = stop || state == LoopState::faulted;

  stats_.wakeup.record(latency);
  stats_.read.record(std::llround(static_cast<double>(rec.sample.read_us) * 1e3));
  if (rec.sample.controller_ran)
    stats_.control.record(std::llround(static_cast<double>(rec.sample.control_us) * 1e3));
  stats_.write.record(std::llround(static_cast<double>(rec.sample.write_us) * 1e3));
  const std::int64_t worked = monotonic_ns();
  rec.tick_us = static_cast<float>(static_cast<double>(worked - woke) * 1e-3);
  stats_.tick.record(worked - woke);

  latest_.publish(rec);
  for (TickSink* sink : sinks_) sink->on_tick(rec);
  stats_.ticks.store(seq + 1, std::memory_order_release);

  if (state == LoopState::faulted) {
    exit_.store(RunnerExit::faulted, std::memory_order_release);
    return true;
  }
  if (stop) {
    exit_.store(k >= stop_tick_ && !stop_requested_.load(std::memory_order_acquire) ? RunnerExit::duration
                                                                                    : RunnerExit::stopped,
                std::memory_order_release);
    return true;
  }
  return false;
}

void RealtimeRunner::run_loop() noexcept {
  std::uint64_t k = 0;
  std::uint64_t seq = 0;
  std::uint64_t overruns = 0;
  std::int64_t deadline = monotonic_ns() + period_ns_;
  for (;;) {
    const timespec ts = to_timespec(deadline);
    while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, nullptr) == EINTR) {
    }
    const std::int64_t woke = monotonic_ns();
    if (run_tick(k, seq, woke, woke - deadline, overruns)) return;

    ++seq;
    ++k;
    deadline += period_ns_;
    const std::int64_t done = monotonic_ns();
    if (done >= deadline) {
      // Late: skip the periods whose deadlines have passed, keep the index in step with the clock.
      const auto missed = static_cast<std::uint64_t>((done - deadline) / period_ns_) + 1;
      deadline += static_cast<std::int64_t>(missed) * period_ns_;
      k += missed;
      ++overruns;
      stats_.overruns.store(overruns, std::memory_order_relaxed);
      stats_.skipped_periods.store(stats_.skipped_periods.load(std::memory_order_relaxed) + missed,
                                   std::memory_order_relaxed);
    }
  }
}

void RealtimeRunner::run_loop_hardware() noexcept {
  // The board's clock and CLOCK_MONOTONIC drift apart (crystal tolerances, tens of ppm): the phase estimate
  // may rise by this much per tick, so that a slower board clock does not show up as growing latency.
  const auto drift_allowance = static_cast<std::int64_t>(static_cast<double>(period_ns_) * 100e-6) + 1;
  std::uint64_t k = 0;
  std::uint64_t seq = 0;
  std::uint64_t overruns = 0;
  std::int64_t phase = 0;     // CLOCK_MONOTONIC time at which sample 0 arrived (earliest-arrival estimate)
  bool late_counted = false;  // the previous tick already counted the overrun these skipped samples belong to
  for (;;) {
    // Blocks until the board's next sample is in (real-time safe: the HIL calls only).
    const std::uint64_t skipped = sample_clock_->wait_sample();
    const std::int64_t woke = monotonic_ns();
    // Lateness against the sample this tick was waiting for (index k), as the real clock measures a late
    // wake-up against its deadline: a stall shows here, then as skipped periods.
    const std::int64_t expected_arrival = phase + static_cast<std::int64_t>(k) * period_ns_;
    if (skipped > 0) {
      k += skipped;
      stats_.skipped_periods.store(stats_.skipped_periods.load(std::memory_order_relaxed) + skipped,
                                   std::memory_order_relaxed);
      if (!late_counted) {
        ++overruns;  // late without the previous tick seeing it (the stall was before the read)
        stats_.overruns.store(overruns, std::memory_order_relaxed);
        late_counted = true;
      }
    }
    const std::int64_t arrival_k = woke - static_cast<std::int64_t>(k) * period_ns_;
    const std::int64_t latency = seq == 0 ? 0 : std::max<std::int64_t>(0, woke - expected_arrival);
    phase = seq == 0 ? arrival_k : std::min(phase + drift_allowance, arrival_k);
    if (run_tick(k, seq, woke, latency, overruns)) return;

    ++seq;
    ++k;
    // Overrun: the tick ended after the next sample arrived (the next read will not block). Counted once per
    // late episode, as the real clock counts one overrun and then skips: catching up on the samples still in
    // the buffer is the same episode.
    const std::int64_t done = monotonic_ns();
    const bool late = done >= phase + static_cast<std::int64_t>(k) * period_ns_;
    if (late && !late_counted) {
      ++overruns;
      stats_.overruns.store(overruns, std::memory_order_relaxed);
    }
    late_counted = late;
  }
}

RunnerExit RealtimeRunner::join() {
  if (thread_started_ && !joined_) {
    pthread_join(thread_, nullptr);
    joined_ = true;
  }
  return exit_reason();
}

}  // namespace aero2::rt
