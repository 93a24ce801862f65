// What aero2d's main thread decides while the loop runs (PlantService::run): when to feed systemd's
// watchdog, when to say the loop's heartbeat stopped, when to publish STATUS=, and when a stop the loop
// thread did not take means forcing the safe state from outside. Pure bookkeeping over the times and
// heartbeats it is shown, so that it is testable without a loop or systemd (tests/test_loop_supervisor.cpp);
// PlantService carries the decisions out.
//
// Not real-time safe (the main thread's, never the RT thread's).
#pragma once

#include <chrono>
#include <cstdint>

namespace aero2::daemon {

class LoopSupervisor {
 public:
  using Clock = std::chrono::steady_clock;

  // The loop thread has this long to take its stop tick before the safe state is forced from outside.
  static constexpr std::chrono::seconds kStopDeadline{1};
  // A heartbeat that has not advanced for this long (without a ping) is reported once.
  static constexpr std::chrono::milliseconds kStallReport{500};
  static constexpr std::chrono::seconds kStatusInterval{1};

  // watchdog: systemd's WatchdogSec (0: no watchdog). It is fed every quarter of it.
  LoopSupervisor(std::chrono::microseconds watchdog, Clock::time_point start);

  // How long the main thread may wait in poll() between looks: 100 ms, or an eighth of the watchdog.
  std::chrono::milliseconds poll_interval() const noexcept;

  struct Actions {
    bool feed_watchdog = false;   // sd_notify WATCHDOG=1
    bool report_stall = false;    // log once: the heartbeat stopped, systemd's watchdog is not fed
    bool publish_status = false;  // sd_notify STATUS=
  };
  // One look at the loop. `held`: no heartbeat is expected (a latched fault, commissioning) and the daemon
  // is healthy: the watchdog is fed all the same.
  Actions observe(Clock::time_point now, std::uint64_t heartbeat, bool held);
  // A look while the control thread holds the plant (a long commissioning step): feed the watchdog when
  // commissioning is what holds it.
  bool feed_while_busy(Clock::time_point now, bool commissioning);

  void stop_sent(Clock::time_point now) noexcept { stop_sent_at_ = now; }
  // A stop was sent more than kStopDeadline ago (and the loop thread has not finished).
  bool stop_overdue(Clock::time_point now) const noexcept { return now - stop_sent_at_ > kStopDeadline; }

 private:
  bool ping_due(Clock::time_point now) const noexcept;

  std::chrono::microseconds watchdog_;
  std::uint64_t last_beat_ = 0;
  Clock::time_point last_ping_;
  Clock::time_point last_status_;
  Clock::time_point stop_sent_at_{};
  bool stall_reported_ = false;
};

}  // namespace aero2::daemon
